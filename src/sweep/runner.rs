//! Runs jobs N at a time in a rayon pool, each on one thread, writing through one writer.
//!
//! Jobs never touch the database: they send records over a channel to a single writer thread
//! that commits them in batched transactions, so parallel jobs cannot meet "database is
//! locked". A job that panics or diverges is stored as failed with its message; the rest go on.
//!
//! Several runs (processes, machines on one file system's database) may work on one sweep:
//! each job is claimed atomically before it starts, the writer renews the heartbeat of this
//! run's jobs, and a job whose heartbeat is older than the lease (its run died) is claimed
//! again by the next run that reaches it. A live job is never taken, nor its rows deleted.

use crate::agent::QProbe;
use crate::memory::JobMemory;
use crate::nn::DeviceKind;
use crate::store::{Claim, Outcome, PeakMemory, Status, Store, StoreError};
use crate::train::{EvalRecord, Interrupted, JobSpec, Recorder, TrainSummary, train};
use anyhow::{Context, Result};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::Sweep;

#[derive(Debug, Clone)]
pub struct RunOptions {
    pub db: PathBuf,
    /// Jobs run at once (each single-threaded).
    pub jobs: usize,
    pub device: DeviceKind,
    pub progress: bool,
    /// A running job whose heartbeat is older than this (seconds) belongs to a dead run and is
    /// claimed again.
    pub lease_seconds: f64,
    /// Set (by a signal handler, say) to stop: no job starts any more, running jobs end
    /// `interrupted` and go back to pending.
    pub stop: Arc<AtomicBool>,
}

impl RunOptions {
    /// One job at a time on the CPU into `db`, no progress bars, the default lease.
    pub fn new(db: &Path) -> Self {
        Self {
            db: db.to_path_buf(),
            jobs: 1,
            device: DeviceKind::Flex,
            progress: false,
            lease_seconds: DEFAULT_LEASE_SECONDS,
            stop: Arc::default(),
        }
    }
}

/// The default lease: heartbeats come every lease / 4.
pub const DEFAULT_LEASE_SECONDS: f64 = 300.0;

/// What a run did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunReport {
    pub total: usize,
    /// Jobs already done before this run.
    pub skipped: usize,
    pub done: usize,
    /// (job key, error) of the jobs that failed in this run.
    pub failed: Vec<(String, String)>,
    /// Jobs another live run was running: left to it.
    pub elsewhere: usize,
    /// Jobs stopped on request while running, and jobs not started because of it.
    pub interrupted: usize,
    pub not_started: usize,
}

enum Msg {
    Eval {
        key: String,
        record: EvalRecord,
    },
    Probe {
        key: String,
        step: u64,
        obs: Vec<f32>,
        probe: QProbe,
    },
    Finish {
        key: String,
        outcome: Outcome,
        memory: PeakMemory,
    },
}

struct ChannelRecorder<'a> {
    key: &'a str,
    tx: &'a Sender<Msg>,
    /// The job's own bar: env steps done at each evaluation, its rate and ETA.
    bar: &'a ProgressBar,
    stop: &'a AtomicBool,
}

impl Recorder for ChannelRecorder<'_> {
    fn eval(&mut self, record: EvalRecord) {
        self.bar.set_position(record.step);
        self.bar
            .set_message(format!("return {:.1}", record.return_mean));
        let _ = self.tx.send(Msg::Eval {
            key: self.key.to_string(),
            record,
        });
    }

    fn probe(&mut self, step: u64, obs: &[f32], probe: QProbe) {
        let _ = self.tx.send(Msg::Probe {
            key: self.key.to_string(),
            step,
            obs: obs.to_vec(),
            probe,
        });
    }

    fn stop_requested(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}

/// Runs every job of `sweep` not already done.
pub fn run_sweep(sweep: &Sweep, options: &RunOptions) -> Result<RunReport> {
    Store::open(&options.db)?.record_sweep(
        &sweep.name,
        sweep.description.as_deref(),
        &sweep.file,
        &sweep.text,
    )?;
    let device = options.device;
    run_jobs(&sweep.name, &sweep.jobs, options, move |job, recorder| {
        train(job, device, recorder)
    })
}

/// Runs every job of `jobs` not already done in the database, with `execute` doing the work
/// (the trainer, or a stand-in in tests).
pub fn run_jobs<F>(
    sweep: &str,
    jobs: &[JobSpec],
    options: &RunOptions,
    execute: F,
) -> Result<RunReport>
where
    F: Fn(&JobSpec, &mut dyn Recorder) -> Result<TrainSummary> + Sync,
{
    let mut store = Store::open(&options.db)?;
    store.register(sweep, jobs)?;
    let keys: Vec<String> = jobs.iter().map(JobSpec::key).collect();
    let statuses = store.statuses(&keys)?;
    let todo: Vec<(&JobSpec, &String)> = jobs
        .iter()
        .zip(&keys)
        .filter(|(_, k)| statuses.get(*k) != Some(&Status::Done))
        .collect();
    // Failed jobs run again; each run gives them one attempt.
    let failed: Vec<String> = todo
        .iter()
        .filter(|(_, k)| statuses.get(*k) == Some(&Status::Failed))
        .map(|(_, k)| k.to_string())
        .collect();
    store.retry_failed(&failed)?;
    let running = todo
        .iter()
        .filter(|(_, k)| statuses.get(*k) == Some(&Status::Running))
        .count();
    if running > 0 {
        tracing::info!(
            "{running} job(s) are marked running: those whose heartbeat is older than the \
             {}s lease are run again, the others are left to their run",
            options.lease_seconds
        );
    }
    let mut report = RunReport {
        total: jobs.len(),
        skipped: jobs.len() - todo.len(),
        ..RunReport::default()
    };
    if todo.is_empty() {
        return Ok(report);
    }
    tracing::info!(
        "{}: {} job(s) to run, {} already done, {} at a time on {}",
        sweep,
        todo.len(),
        report.skipped,
        options.jobs,
        options.device
    );

    let claim = Claim {
        worker: worker_id(),
        device: options.device.to_string(),
        git_commit: git_commit(),
    };
    let claims = Mutex::new(Store::open(&options.db)?);
    let (tx, rx) = channel::<Msg>();
    let (worker, beat) = (
        claim.worker.clone(),
        Duration::from_secs_f64(options.lease_seconds / 4.0),
    );
    let writer = std::thread::spawn(move || write_all(store, rx, &worker, beat));
    // A sweep total, and under it one bar per running job.
    let bars = MultiProgress::with_draw_target(if options.progress {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    });
    let progress = bars.add(ProgressBar::new(todo.len() as u64));
    progress.set_style(
        ProgressStyle::with_template(
            "{bar:30} {pos}/{len} jobs  {elapsed_precise} (eta {eta})  {msg}",
        )
        .expect("valid template"),
    );
    let job_style = ProgressStyle::with_template(
        "  {prefix:40} {bar:20} {pos}/{len} steps  {per_sec}  eta {eta}  {msg}",
    )
    .expect("valid template");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(options.jobs.max(1))
        .thread_name(|i| format!("savo-job-{i}"))
        .build()?;
    let outcomes: Vec<(String, Ended)> = pool.install(|| {
        todo.par_iter()
            .with_max_len(1)
            .map(|(job, key)| -> Result<(String, Ended)> {
                if options.stop.load(Ordering::Relaxed) {
                    return Ok((key.to_string(), Ended::NotStarted));
                }
                let attempt = claims
                    .lock()
                    .map_err(|_| anyhow::anyhow!("a job panicked while claiming"))?
                    .claim(key, &claim, options.lease_seconds)?;
                if attempt.is_none() {
                    progress.inc(1);
                    return Ok((key.to_string(), Ended::Elsewhere));
                }
                let tx = tx.clone();
                let label = format!("{} {} seed {}", job.method, job.env, job.seed);
                let bar = bars.add(ProgressBar::new(job.config.total_steps));
                bar.set_style(job_style.clone());
                bar.set_prefix(label.clone());
                let job_memory = JobMemory::start();
                let outcome = run_one(job, key, &tx, &bar, &options.stop, &execute);
                bar.finish_and_clear();
                bars.remove(&bar);
                let _ = tx.send(Msg::Finish {
                    key: key.to_string(),
                    outcome: outcome.clone(),
                    memory: PeakMemory {
                        process_mb: peak_rss_mb(),
                        job_mb: Some(job_memory.peak_mb()),
                    },
                });
                match &outcome {
                    Outcome::Done(s) => {
                        progress.set_message(format!("{label}: {:.1}", s.final_return))
                    }
                    Outcome::Failed(e) => {
                        bars.println(format!("job {key} ({label}) failed: {e}"))?
                    }
                    Outcome::Interrupted => {
                        bars.println(format!("job {key} ({label}) interrupted"))?
                    }
                }
                progress.inc(1);
                Ok((key.to_string(), Ended::Ran(outcome)))
            })
            .collect::<Result<_>>()
    })?;
    drop(tx);
    progress.finish_and_clear();
    writer
        .join()
        .map_err(|_| anyhow::anyhow!("the database writer panicked"))?
        .context("writing results")?;
    for (key, ended) in outcomes {
        match ended {
            Ended::Elsewhere => report.elsewhere += 1,
            Ended::NotStarted => report.not_started += 1,
            Ended::Ran(Outcome::Done(_)) => report.done += 1,
            Ended::Ran(Outcome::Failed(e)) => report.failed.push((key, e)),
            Ended::Ran(Outcome::Interrupted) => report.interrupted += 1,
        }
    }
    Ok(report)
}

/// What became of a job this run meant to run.
enum Ended {
    /// Another live run holds it.
    Elsewhere,
    /// A stop was requested before it started.
    NotStarted,
    Ran(Outcome),
}

/// Runs one job, turning an error or a panic into a failed outcome with its message.
fn run_one<F>(
    job: &JobSpec,
    key: &str,
    tx: &Sender<Msg>,
    bar: &ProgressBar,
    stop: &AtomicBool,
    execute: &F,
) -> Outcome
where
    F: Fn(&JobSpec, &mut dyn Recorder) -> Result<TrainSummary> + Sync,
{
    match catch_unwind(AssertUnwindSafe(|| {
        execute(job, &mut ChannelRecorder { key, tx, bar, stop })
    })) {
        Ok(Ok(summary)) => Outcome::Done(summary),
        Ok(Err(e)) if e.is::<Interrupted>() => Outcome::Interrupted,
        Ok(Err(e)) => Outcome::Failed(format!("{e:#}")),
        Err(panic) => Outcome::Failed(format!("panicked: {}", panic_message(panic.as_ref()))),
    }
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(no message)".into())
}

/// The writer: commits whatever has arrived as one transaction, then waits for more; renews
/// `worker`'s heartbeats every `beat`.
fn write_all(
    mut store: Store,
    rx: Receiver<Msg>,
    worker: &str,
    beat: Duration,
) -> Result<(), StoreError> {
    let mut last_beat = Instant::now();
    loop {
        if last_beat.elapsed() >= beat {
            store.heartbeat(worker)?;
            last_beat = Instant::now();
        }
        let first = match rx.recv_timeout(beat) {
            Ok(msg) => msg,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => return Ok(()),
        };
        let mut batch = vec![first];
        while batch.len() < 1024 {
            match rx.try_recv() {
                Ok(msg) => batch.push(msg),
                Err(_) => break,
            }
        }
        store.transaction(|s| {
            for msg in &batch {
                match msg {
                    Msg::Eval { key, record } => s.add_eval(key, record)?,
                    Msg::Probe {
                        key,
                        step,
                        obs,
                        probe,
                    } => s.add_probe(key, *step, obs, probe)?,
                    Msg::Finish {
                        key,
                        outcome,
                        memory,
                    } => s.finish(key, worker, outcome, memory)?,
                }
            }
            Ok(())
        })?;
    }
}

/// This run's name in claims: host, process and start time, unique across machines.
fn worker_id() -> String {
    let host = host_name();
    let started = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    format!("{host}:{}:{started}", std::process::id())
}

/// This machine's name (cost rates are per machine).
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .or_else(|_| std::env::var("HOSTNAME"))
        .unwrap_or_else(|_| "host".into())
}

/// Peak resident memory of this process (all jobs in it), from /proc on Linux.
fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// The commit of the working tree the run starts from (`SAVO_GIT_COMMIT` overrides), with
/// `-dirty` when it has uncommitted changes.
fn git_commit() -> String {
    if let Ok(commit) = std::env::var("SAVO_GIT_COMMIT") {
        return commit;
    }
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match git(&["rev-parse", "--short=12", "HEAD"]) {
        Some(head) => match git(&["status", "--porcelain", "--untracked-files=no"]) {
            Some(changes) if !changes.is_empty() => format!("{head}-dirty"),
            _ => head,
        },
        None => "unknown".into(),
    }
}
