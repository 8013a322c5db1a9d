//! Who holds a running job, and whether that run is known to be gone.
//!
//! A run names itself `host:pid:start` (start in nanoseconds since the Unix epoch, taken when
//! the run begins). A run of this host whose process no longer exists, or whose process id now
//! belongs to a process that started after the run did (the id was reused), is gone: its jobs
//! are claimed at once instead of after the lease. Runs of other hosts are judged by the lease
//! alone, and so is every run where `/proc` cannot tell (not Linux).

use std::time::{SystemTime, UNIX_EPOCH};

/// Slack between a process's start as `/proc` gives it (the boot time is whole seconds) and the
/// start a run records a moment later.
const START_SLACK_NS: u128 = 2_000_000_000;

/// This run's name in claims: host, process id and start time, unique across machines.
pub fn this_run() -> String {
    let started = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    format!("{}:{}:{started}", host_name(), std::process::id())
}

/// This machine's name (runs and cost rates are per machine).
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .or_else(|_| std::env::var("HOSTNAME"))
        .unwrap_or_else(|_| "host".into())
}

/// A worker id's parts: host, process id, start (ns since the epoch).
fn parse(worker: &str) -> Option<(&str, u32, u128)> {
    let mut parts = worker.rsplitn(3, ':');
    let started = parts.next()?.parse().ok()?;
    let pid = parts.next()?.parse().ok()?;
    Some((parts.next()?, pid, started))
}

/// Why the run `worker` is known to be gone (it ran on this host and its process is not
/// running), or `None`: alive, on another host, or not knowable here.
pub fn gone(worker: &str) -> Option<String> {
    let (host, pid, started) = parse(worker)?;
    if host != host_name() || !std::path::Path::new("/proc/self/stat").exists() {
        return None;
    }
    match process_start_ns(pid) {
        None => Some(format!("process {pid} is not running")),
        Some(start) if start > started + START_SLACK_NS => Some(format!(
            "process {pid} is another program, started after that run (the id was reused)"
        )),
        Some(_) => None,
    }
}

/// When process `pid` started (ns since the epoch), or `None` when it does not exist or has
/// exited (a zombie).
fn process_start_ns(pid: u32) -> Option<u128> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold spaces: count after it.
    let after_name = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = after_name.split_whitespace().collect();
    // Fields 3 (state) and 22 (start time in clock ticks since boot), counted from 1.
    if fields.first() == Some(&"Z") || fields.first() == Some(&"X") {
        return None;
    }
    let ticks: u128 = fields.get(22 - 3)?.parse().ok()?;
    let boot_seconds: u128 = std::fs::read_to_string("/proc/stat")
        .ok()?
        .lines()
        .find_map(|l| l.strip_prefix("btime "))?
        .trim()
        .parse()
        .ok()?;
    // SAFETY: sysconf reads a constant of the system and has no preconditions.
    let per_second = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    let per_second = u128::try_from(per_second).ok().filter(|t| *t > 0)?;
    Some(boot_seconds * 1_000_000_000 + ticks * 1_000_000_000 / per_second)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn now_ns() -> u128 {
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap()
            .as_nanos()
    }

    #[test]
    fn a_live_run_of_this_host_is_not_gone() {
        let me = this_run();
        assert_eq!(gone(&me), None, "{me}");
        let (host, pid, _) = parse(&me).unwrap();
        assert_eq!((host, pid), (host_name().as_str(), std::process::id()));
    }

    #[test]
    fn a_missing_process_or_a_reused_id_is_gone_and_other_hosts_are_left_to_the_lease() {
        let host = host_name();
        // Process ids are below 2^22 on Linux.
        let missing = format!("{host}:4194304:{}", now_ns());
        assert!(gone(&missing).unwrap().contains("not running"));
        // This test's own process, named with a start long before it began: a reused id.
        let reused = format!("{host}:{}:1000", std::process::id());
        assert!(gone(&reused).unwrap().contains("reused"), "{reused}");
        assert_eq!(
            gone(&format!("elsewhere.example:4194304:{}", now_ns())),
            None
        );
        assert_eq!(gone("not a worker id"), None);
        // Host names may hold colons; the last two fields are the process and its start.
        assert_eq!(parse("a:b:12:34"), Some(("a:b", 12, 34)));
    }
}
