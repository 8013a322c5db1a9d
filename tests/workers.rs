//! Several `savo-sweep run` processes on one database: every job runs exactly once, a killed
//! run's jobs are taken over after the lease and give the curves of an uninterrupted run, and
//! a live run's jobs are never taken.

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
        finish(run);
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

#[test]
fn a_killed_runs_jobs_are_taken_over_after_the_lease_with_the_same_curves() {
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

    // Within the lease, another run leaves them alone: nothing is claimed or deleted.
    let text = finish(spawn(cwd, &args));
    assert!(text.contains("running in another live run"), "{text}");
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
    let args = [
        "run",
        "long.toml",
        "--db",
        "r.sqlite",
        "--quiet",
        "--jobs",
        "1",
    ];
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
