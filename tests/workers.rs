//! Several `savo-sweep run` processes on one database: every job runs exactly once, a killed
//! run's jobs are taken over (at once when it ran on this host, after the lease otherwise) and
//! give the curves of an uninterrupted run, a live run's jobs are never taken, and a run whose
//! disk fills gives its jobs back.

mod common;

use common::{curves, finish, query, spawn, wait};
use rusqlite::{Connection, OpenFlags};
use std::path::Path;
use std::process::Child;
use std::time::Duration;

/// Two jobs of a few seconds each, long enough to be killed in the middle.
const TWO_LONG_JOBS: &str = r#"
[sweep]
name = "long"
methods = ["td3"]
envs = ["pendulum"]
seeds = 2

[defaults]
total_steps = 6000
eval_every = 500
warmup_steps = 200
batch_size = 64
eval_episodes = 2
actor_hidden = [64, 64]
critic_hidden = [64, 64]
"#;

/// `long.toml` into `r.sqlite`, one job at a time.
const ONE_WORKER: [&str; 7] = [
    "run",
    "long.toml",
    "--db",
    "r.sqlite",
    "--quiet",
    "--jobs",
    "1",
];

/// How many checkpoints the runs of `r.sqlite` in `cwd` have saved.
fn checkpoints_saved(cwd: &Path) -> usize {
    std::fs::read_dir(cwd.join("r.checkpoints"))
        .map(|d| {
            d.filter_map(Result::ok)
                .filter(|e| e.path().extension().is_some_and(|x| x == "ckpt"))
                .count()
        })
        .unwrap_or(0)
}

/// A run resumes the jobs it finds checkpointed before it starts any other, and claims the rest
/// in the sweep's order, so that a run cut short finishes what was started.
#[test]
fn a_run_resumes_checkpointed_jobs_first_and_claims_the_others_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    let three = TWO_LONG_JOBS.replace("seeds = 2", "seeds = 3");
    std::fs::write(cwd.join("long.toml"), three).unwrap();
    let db = cwd.join("r.sqlite");
    let args = ONE_WORKER;
    // The last job alone, killed once it has a checkpoint.
    let mut first = spawn(
        cwd,
        &[
            &args[..],
            &["--filter", "seed=2", "--checkpoint-every", "1000"],
        ]
        .concat(),
    );
    common::poll("a checkpoint", Duration::from_millis(50), || {
        (checkpoints_saved(cwd) >= 1).then_some(())
    });
    first.kill().unwrap();
    first.wait().unwrap();
    let (status, text) = wait(spawn(cwd, &args));
    assert_eq!(status.code(), Some(0), "{text}");
    assert!(text.contains("1 job(s) resumed"), "{text}");
    let order: Vec<i64> = {
        let conn = Connection::open_with_flags(&db, OpenFlags::SQLITE_OPEN_READ_ONLY).unwrap();
        let mut stmt = conn
            .prepare(
                "SELECT j.seed FROM attempts a JOIN jobs j USING (job_key)
                 WHERE a.attempt = (SELECT MAX(attempt) FROM attempts b
                                    WHERE b.job_key = a.job_key)
                 ORDER BY a.rowid",
            )
            .unwrap();
        stmt.query_map([], |r| r.get(0))
            .unwrap()
            .map(Result::unwrap)
            .collect()
    };
    assert_eq!(
        order,
        [2, 0, 1],
        "the checkpointed job first, then sweep order"
    );
}

#[test]
fn four_runs_on_one_database_run_each_job_once() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    std::fs::write(cwd.join("shared.toml"), common::td3_sweep("shared", 4, 600)).unwrap();
    let args = [
        "run",
        "shared.toml",
        "--db",
        "same.sqlite",
        "--jobs",
        "1",
        "--quiet",
    ];
    let runs: Vec<Child> = (0..4).map(|_| spawn(cwd, &args)).collect();
    for run in runs {
        // Complete, or (exit code 3) some jobs left to the other runs, which finish them.
        let (status, text) = wait(run);
        assert!(matches!(status.code(), Some(0 | 3)), "{text}");
    }
    let db = cwd.join("same.sqlite");
    assert_eq!(
        query::<i64>(&db, "SELECT COUNT(*) FROM jobs WHERE status = 'done'"),
        8
    );
    assert_eq!(
        query::<i64>(&db, "SELECT MAX(attempts) FROM jobs"),
        1,
        "a job ran twice"
    );
    assert_eq!(query::<i64>(&db, "SELECT COUNT(*) FROM attempts"), 8);
    assert_eq!(
        query::<i64>(&db, "SELECT COUNT(*) FROM attempts WHERE outcome = 'done'"),
        8
    );
}

/// A run of another host cannot be seen to die: its jobs wait out the lease, then are taken
/// over and give the curves of an uninterrupted run. (The run is killed here and its jobs
/// renamed to another host's run.)
#[test]
fn another_hosts_dead_runs_jobs_are_taken_over_after_the_lease_with_the_same_curves() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    std::fs::write(cwd.join("long.toml"), TWO_LONG_JOBS).unwrap();
    let db = cwd.join("shared.sqlite");
    let lease = ["--lease", "2", "--quiet", "--jobs", "2"];
    let with = |db: &str| -> Vec<String> {
        ["run", "long.toml", "--db", db]
            .into_iter()
            .chain(lease)
            .map(String::from)
            .collect()
    };
    let args = with("shared.sqlite");
    let args: Vec<&str> = args.iter().map(String::as_str).collect();

    // The first run is killed once both jobs have stored an evaluation beyond step 0.
    let mut first = spawn(cwd, &args);
    wait_for_progress(&db, 2);
    first.kill().unwrap();
    first.wait().unwrap();
    let stored_before = curves(&db);
    assert!(
        query::<i64>(&db, "SELECT COUNT(*) FROM jobs WHERE status = 'done'") < 2,
        "the jobs finished before the kill: make them longer"
    );
    let elsewhere = "UPDATE jobs SET worker = 'elsewhere.example:1:0' WHERE status = 'running';
                     UPDATE attempts SET worker = 'elsewhere.example:1:0'";
    Connection::open(&db)
        .unwrap()
        .execute_batch(elsewhere)
        .unwrap();

    // Within the lease, another run leaves them alone: nothing is claimed or deleted, and the
    // exit code says the sweep is not complete.
    let (status, text) = wait(spawn(cwd, &args));
    assert_eq!(status.code(), Some(3), "{text}");
    assert!(
        text.contains("2 job(s) are running in another live run and are left to it")
            && text.contains("its lease runs out in at most"),
        "{text}"
    );
    assert_eq!(query::<i64>(&db, "SELECT MAX(attempts) FROM jobs"), 1);
    assert!(
        curves(&db).len() >= stored_before.len(),
        "rows of live jobs were deleted"
    );

    // After the lease, the next run takes them over and finishes them.
    std::thread::sleep(Duration::from_millis(2500));
    let text = finish(spawn(cwd, &args));
    assert!(text.contains("done now"), "{text}");
    assert_eq!(
        query::<i64>(&db, "SELECT COUNT(*) FROM jobs WHERE status = 'done'"),
        2
    );
    assert_eq!(query::<i64>(&db, "SELECT MIN(attempts) FROM jobs"), 2);

    // Their curves are those of a run that was never interrupted.
    let clean = with("clean.sqlite");
    finish(spawn(
        cwd,
        &clean.iter().map(String::as_str).collect::<Vec<_>>(),
    ));
    assert_eq!(curves(&db), curves(&cwd.join("clean.sqlite")));
}

/// `kill -9` of a run, then the same command at once (the default 300 s lease): the holder
/// was this host's and is gone, so its jobs are claimed at once, resume from their
/// checkpoints and end with the curves of an uninterrupted run.
#[test]
fn a_killed_run_on_this_host_is_picked_up_at_once_from_its_checkpoints() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    std::fs::write(cwd.join("long.toml"), TWO_LONG_JOBS).unwrap();
    let db = cwd.join("r.sqlite");
    let args = [
        "run",
        "long.toml",
        "--db",
        "r.sqlite",
        "--quiet",
        "--jobs",
        "2",
        "--checkpoint-every",
        "1000",
    ];
    let mut first = spawn(cwd, &args);
    common::poll(
        "a checkpoint of each job",
        Duration::from_millis(50),
        || (checkpoints_saved(cwd) >= 2).then_some(()),
    );
    first.kill().unwrap();
    first.wait().unwrap();
    assert_eq!(
        query::<i64>(&db, "SELECT COUNT(*) FROM jobs WHERE status = 'running'"),
        2,
        "the jobs finished before the kill: make them longer"
    );
    let text = finish(spawn(cwd, &["--db", "r.sqlite", "status"]));
    assert_eq!(text.matches("holder gone (process").count(), 2, "{text}");

    let started = std::time::Instant::now();
    let (status, text) = wait(spawn(cwd, &args[..7]));
    assert_eq!(status.code(), Some(0), "{text}");
    assert!(
        text.contains("2 done now") && text.contains("2 job(s) resumed"),
        "{text}"
    );
    // The log says once what became of the dead run's jobs, in plain text (stderr is a pipe).
    assert!(
        text.contains("2 job(s) are held by run") && !text.contains("marked running"),
        "{text}"
    );
    assert!(
        !text.contains('\u{1b}'),
        "colour codes in a piped log: {text:?}"
    );
    assert!(
        started.elapsed() < Duration::from_secs(120),
        "waited out the lease"
    );
    assert_eq!(query::<i64>(&db, "SELECT MIN(attempts) FROM jobs"), 2);
    assert_eq!(
        query::<i64>(&db, "SELECT COUNT(*) FROM attempts WHERE resumed_from > 0"),
        2
    );
    finish(spawn(
        cwd,
        &["run", "long.toml", "--db", "clean.sqlite", "--quiet"],
    ));
    assert_eq!(
        common::results(&db),
        common::results(&cwd.join("clean.sqlite"))
    );
}

/// A job evaluated only at its start and end still shows its live step while it runs: the
/// heartbeat carries it.
#[test]
fn status_shows_the_live_step_between_sparse_evaluations() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    let sparse = TWO_LONG_JOBS.replace("eval_every = 500", "eval_every = 6000");
    std::fs::write(cwd.join("sparse.toml"), sparse).unwrap();
    let db = cwd.join("r.sqlite");
    let mut run = spawn(
        cwd,
        &[
            "run",
            "sparse.toml",
            "--db",
            "r.sqlite",
            "--quiet",
            "--jobs",
            "1",
            "--lease",
            "0.8",
        ],
    );
    let step = common::poll("a live step in status", Duration::from_millis(100), || {
        let text = finish(spawn(cwd, &["--db", "r.sqlite", "status", "--json"]));
        let status: serde_json::Value = serde_json::from_str(text.trim()).ok()?;
        let job = status["running"].as_array()?.first()?.clone();
        let step = job["step"].as_u64()?;
        let evals: i64 = query(&db, "SELECT COUNT(*) FROM evals WHERE step > 0");
        (step > 0 && step < 6000 && evals == 0).then_some((step, job["eta_seconds"].clone()))
    });
    assert!(step.1.is_number(), "an eta from the live step: {step:?}");
    let text = finish(spawn(cwd, &["--db", "r.sqlite", "status"]));
    assert!(text.contains("eta ") && !text.contains("eta -"), "{text}");
    run.kill().unwrap();
    run.wait().unwrap();
}

/// Returns once `jobs` jobs of `db` have stored an evaluation beyond step 0.
fn wait_for_progress(db: &Path, jobs: i64) {
    common::poll("progress of the jobs", Duration::from_millis(50), || {
        let conn = Connection::open_with_flags(db, OpenFlags::SQLITE_OPEN_READ_ONLY).ok()?;
        let progressed: i64 = conn
            .query_row(
                "SELECT COUNT(DISTINCT job_key) FROM evals WHERE step > 0",
                [],
                |r| r.get(0),
            )
            .ok()?;
        (progressed >= jobs).then_some(())
    })
}

#[test]
fn ctrl_c_stops_a_run_cleanly_and_the_next_run_resumes_it_with_the_same_curves() {
    stops_cleanly_on(libc::SIGINT);
}

/// What Slurm sends two minutes before a time limit (`--signal=B:TERM@120`).
#[test]
fn sigterm_stops_a_run_cleanly_and_the_next_run_resumes_it_with_the_same_curves() {
    stops_cleanly_on(libc::SIGTERM);
}

fn stops_cleanly_on(signal: libc::c_int) {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    std::fs::write(cwd.join("long.toml"), TWO_LONG_JOBS).unwrap();
    let db = cwd.join("r.sqlite");
    let args = ONE_WORKER;
    let run = spawn(cwd, &args);
    wait_for_progress(&db, 1);
    // SAFETY: signalling a child process this test started and still owns.
    assert_eq!(unsafe { libc::kill(run.id() as i32, signal) }, 0);
    let (status, text) = wait(run);
    assert_eq!(status.code(), Some(130), "{text}");
    assert!(
        text.contains("1 job(s) interrupted (each saved a checkpoint), 1 not started"),
        "{text}"
    );
    assert_eq!(
        query::<i64>(&db, "SELECT COUNT(*) FROM jobs WHERE status = 'pending'"),
        2,
        "both jobs are pending again"
    );
    assert_eq!(
        query::<String>(&db, "SELECT group_concat(outcome) FROM attempts"),
        "interrupted"
    );
    // The interrupted job saved a checkpoint as it stopped, and the next run resumes from it.
    let text = finish(spawn(cwd, &["--db", "r.sqlite", "status"]));
    assert!(
        text.contains("1 pending job(s) resume from their checkpoints"),
        "{text}"
    );
    let stopped_at: i64 = query(&db, "SELECT MAX(step) FROM evals");
    let text = finish(spawn(cwd, &args));
    assert!(text.contains("2 done now"), "{text}");
    assert!(text.contains("1 job(s) resumed"), "{text}");
    let resumed: i64 = query(&db, "SELECT resumed_from FROM attempts WHERE attempt = 2");
    assert!(
        resumed >= stopped_at && resumed > 0,
        "{resumed} {stopped_at}"
    );
    finish(spawn(
        cwd,
        &["run", "long.toml", "--db", "clean.sqlite", "--quiet"],
    ));
    assert_eq!(curves(&db), curves(&cwd.join("clean.sqlite")));
}

/// A tmpfs mounted for a test, unmounted when dropped.
struct Tmpfs(std::path::PathBuf);

impl Tmpfs {
    /// `None` (with the reason) where mounting is not allowed.
    fn mount(at: &Path, size: &str) -> Result<Self, String> {
        std::fs::create_dir_all(at).map_err(|e| e.to_string())?;
        let out = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(at)
            .output()
            .map_err(|e| e.to_string())?;
        if out.status.success() {
            Ok(Self(at.to_path_buf()))
        } else {
            Err(String::from_utf8_lossy(&out.stderr).trim().to_string())
        }
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

/// A run whose database's disk fills up stops, says what it left and what the next run does,
/// and leaves no job marked running by a live run: the next run (space freed) finishes them.
#[test]
fn a_run_on_a_full_disk_gives_its_jobs_back() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    let full = cwd.join("full");
    let _tmpfs = match Tmpfs::mount(&full, "32m") {
        Ok(t) => t,
        Err(why) => {
            common::skipped(
                "a_run_on_a_full_disk_gives_its_jobs_back",
                &format!("cannot mount a tmpfs here ({why})"),
            );
            return;
        }
    };
    let chatty = TWO_LONG_JOBS.replace("eval_every = 500", "eval_every = 50");
    std::fs::write(cwd.join("long.toml"), chatty).unwrap();
    std::fs::write(cwd.join("first.toml"), common::td3_sweep("first", 1, 200)).unwrap();
    let db = "full/r.sqlite";
    // The database exists with its schema; then the disk is filled but for a little.
    finish(spawn(cwd, &["run", "first.toml", "--db", db, "--quiet"]));
    let filler = full.join("filler");
    let free = || {
        let out = std::process::Command::new("df")
            .args(["--output=avail", "-B1"])
            .arg(&full)
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .nth(1)
            .unwrap()
            .trim()
            .parse::<u64>()
            .unwrap()
    };
    let leave = 96 * 1024;
    std::fs::write(&filler, vec![0u8; (free() - leave) as usize]).unwrap();

    let args = [
        "run",
        "long.toml",
        "--db",
        db,
        "--quiet",
        "--jobs",
        "2",
        "--checkpoint-minutes",
        "0",
    ];
    let (status, text) = wait(spawn(cwd, &args));
    assert_eq!(status.code(), Some(1), "{text}");
    assert!(text.contains("disk is full"), "{text}");
    let released = text.contains("gave 2 of them back (pending)");
    let stranded = text.contains("the next run on this host claims them at once");
    assert!(released || stranded, "{text}");
    let running: i64 = query(
        &full.join("r.sqlite"),
        "SELECT COUNT(*) FROM jobs WHERE status = 'running'",
    );
    if released {
        assert_eq!(running, 0, "{text}");
    } else {
        let shown = finish(spawn(cwd, &["--db", db, "status"]));
        assert_eq!(
            shown.matches("holder gone").count() as i64,
            running,
            "{shown}"
        );
    }

    // Space freed, the next run finishes both jobs at once (no lease to wait out).
    std::fs::remove_file(&filler).unwrap();
    let started = std::time::Instant::now();
    let text = finish(spawn(cwd, &args));
    assert!(text.contains("2 done now"), "{text}");
    assert!(
        started.elapsed() < Duration::from_secs(120),
        "waited out the lease"
    );
}
