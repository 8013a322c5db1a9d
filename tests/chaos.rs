//! Chaos on one database (issue 39): in each round, three workers run one shard of a sweep on
//! one database and a fourth runs the other shard into a database of its own; every worker is
//! killed with `kill -9` once, at a random time, and started again at once; the shard is merged
//! into the shared database while its workers may still be writing. After each round every job
//! is done exactly once, no evaluation is stored twice, every curve equals an uninterrupted
//! run's to the last bit, `integrity_check` is ok and no job is left running.
//!
//! The kill times come from a seeded generator, printed with each round, so a failure can be
//! replayed: `SAVO_CHAOS_SEED=S SAVO_CHAOS_ROUNDS=N cargo test --release --test chaos --
//! --nocapture`. CI runs 8 rounds; `docs/guide/commands.md` reports a longer run.

mod common;

use common::{finish, query, spawn, wait};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::process::Child;
use std::time::{Duration, Instant};

/// Eight TD3 jobs of about a second each, checkpointed every 300 steps (a kill loses little).
fn sweep() -> String {
    common::td3_sweep("chaos", 4, 2400)
}

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// `run chaos.toml` on `db`'s shard `shard` of 2, one job at a time.
fn worker(cwd: &Path, db: &str, shard: &str) -> Child {
    spawn(
        cwd,
        &[
            "run",
            "chaos.toml",
            "--db",
            db,
            "--shard",
            shard,
            "--jobs",
            "1",
            "--checkpoint-every",
            "300",
            "--quiet",
        ],
    )
}

/// A worker that is killed once at `kill_at` after the round's start and then started again.
struct Victim {
    db: &'static str,
    shard: &'static str,
    child: Child,
    kill_at: Duration,
    killed: bool,
}

/// Whether a worker's exit is a clean one: all done, or (3) jobs left to another live worker.
fn clean_exit(child: Child, who: &str) {
    let (status, text) = wait(child);
    assert!(matches!(status.code(), Some(0 | 3)), "{who}: {text}");
}

#[test]
fn killed_workers_and_a_merge_lose_nothing() {
    let seed = env_or("SAVO_CHAOS_SEED", 39);
    let rounds = env_or("SAVO_CHAOS_ROUNDS", 8);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    std::fs::write(cwd.join("chaos.toml"), sweep()).unwrap();
    finish(spawn(
        cwd,
        &["run", "chaos.toml", "--db", "clean.sqlite", "--quiet"],
    ));
    let clean = common::results(&cwd.join("clean.sqlite"));
    let jobs: i64 = query(&cwd.join("clean.sqlite"), "SELECT COUNT(*) FROM jobs");
    let evals: i64 = query(&cwd.join("clean.sqlite"), "SELECT COUNT(*) FROM evals");
    let (mut kills, mut resumed) = (0, 0);
    let started = Instant::now();
    for round in 0..rounds {
        // Each round on new files, so that every round starts from nothing.
        for name in ["shared.sqlite", "shard.sqlite"] {
            let _ = std::fs::remove_file(cwd.join(name));
        }
        let _ = std::fs::remove_dir_all(cwd.join("shared.checkpoints"));
        let _ = std::fs::remove_dir_all(cwd.join("shard.checkpoints"));
        let places = [
            ("shared.sqlite", "0/2"),
            ("shared.sqlite", "0/2"),
            ("shared.sqlite", "0/2"),
            ("shard.sqlite", "1/2"),
        ];
        let t0 = Instant::now();
        let mut victims: Vec<Victim> = places
            .iter()
            .map(|&(db, shard)| Victim {
                db,
                shard,
                child: worker(cwd, db, shard),
                kill_at: Duration::from_millis(rng.random_range(200..2500)),
                killed: false,
            })
            .collect();
        let times: Vec<u128> = victims.iter().map(|v| v.kill_at.as_millis()).collect();
        println!("round {round} (seed {seed}): kills at {times:?} ms");
        while victims.iter().any(|v| !v.killed) {
            for v in victims.iter_mut().filter(|v| !v.killed) {
                if t0.elapsed() >= v.kill_at {
                    // A worker that ended before its kill time is started again all the same.
                    let _ = v.child.kill();
                    v.child.wait().unwrap();
                    v.child = worker(cwd, v.db, v.shard);
                    v.killed = true;
                    kills += 1;
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let shard_worker = victims.pop().unwrap();
        clean_exit(shard_worker.child, "the shard's worker");
        // Merged while the shared database's workers may still be writing to it.
        finish(spawn(
            cwd,
            &["merge", "shard.sqlite", "--into", "shared.sqlite"],
        ));
        for (i, v) in victims.into_iter().enumerate() {
            clean_exit(v.child, &format!("worker {i}"));
        }
        let db = cwd.join("shared.sqlite");
        let count = |sql: &str| query::<i64>(&db, sql);
        let context = format!("round {round} (seed {seed}, kills at {times:?} ms)");
        assert_eq!(
            count("SELECT COUNT(*) FROM jobs WHERE status = 'done'"),
            jobs,
            "{context}: every job done"
        );
        assert_eq!(
            count("SELECT COUNT(*) FROM attempts WHERE outcome = 'done'"),
            jobs,
            "{context}: each job done exactly once"
        );
        assert_eq!(
            count("SELECT COUNT(*) FROM (SELECT DISTINCT job_key, step FROM evals)"),
            evals,
            "{context}: every evaluation stored"
        );
        assert_eq!(
            count("SELECT COUNT(*) FROM evals"),
            evals,
            "{context}: no evaluation stored twice"
        );
        assert_eq!(
            query::<String>(&db, "PRAGMA integrity_check"),
            "ok",
            "{context}"
        );
        assert_eq!(
            common::results(&db),
            clean,
            "{context}: curves of an uninterrupted run"
        );
        let resumes = count("SELECT COUNT(*) FROM attempts WHERE resumed_from > 0");
        let attempts = count("SELECT COUNT(*) FROM attempts");
        println!("  {attempts} attempts for {jobs} jobs, {resumes} resumed from a checkpoint");
        resumed += resumes;
        // Nothing is left for another run to do.
        let again = finish(spawn(
            cwd,
            &["run", "chaos.toml", "--db", "shared.sqlite", "--quiet"],
        ));
        assert_eq!(
            count("SELECT COUNT(*) FROM attempts WHERE outcome = 'done'"),
            jobs,
            "{context}: a run after the round ran something: {again}"
        );
    }
    println!(
        "{rounds} rounds, {kills} kills, {rounds} merges, {resumed} attempts resumed from a \
         checkpoint, in {:.0} s: nothing lost",
        started.elapsed().as_secs_f64()
    );
}
