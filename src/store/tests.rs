use super::*;
use crate::train::{EvalRecord, JobSpec};
use serde_json::Map;

fn claim(worker: &str) -> Claim {
    Claim {
        worker: worker.into(),
        device: "flex".into(),
        git_commit: "abc".into(),
    }
}

fn job(seed: u64) -> JobSpec {
    JobSpec::resolve(
        &crate::catalog::Catalog::builtin(),
        "td3",
        "pendulum",
        seed,
        &Map::new(),
    )
    .unwrap()
}

#[test]
fn round_trips_jobs_evals_and_outcomes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sub/results.sqlite");
    let mut store = Store::open(&path, &crate::catalog::Catalog::builtin()).unwrap();
    let jobs = [job(0), job(1)];
    store.register("s", &jobs).unwrap();
    store.register("s", &jobs).unwrap();
    let keys: Vec<String> = jobs.iter().map(JobSpec::key).collect();
    assert!(
        store
            .statuses(&keys)
            .unwrap()
            .values()
            .all(|s| *s == Status::Pending)
    );

    assert_eq!(
        store.claim(&keys[0], &claim("w"), 60.0, None).unwrap(),
        Some(1)
    );
    let record = EvalRecord {
        step: 10,
        return_mean: -5.5,
        return_std: 1.25,
        wall_seconds: 0.5,
        metrics: vec![("regret".into(), 0.25)],
    };
    store.add_eval(&keys[0], &record).unwrap();
    let summary = TrainSummary {
        env_steps: 10,
        wall_seconds: 1.0,
        steps_per_second: 10.0,
        param_count: 7,
        final_return: -5.5,
    };
    store
        .finish(
            &keys[0],
            "w",
            &Outcome::Done(summary),
            &PeakMemory {
                process_mb: Some(12.0),
                job_mb: Some(3.0),
            },
        )
        .unwrap();
    assert_eq!(
        store.claim(&keys[1], &claim("w"), 60.0, None).unwrap(),
        Some(1)
    );
    store
        .finish(
            &keys[1],
            "w",
            &Outcome::Failed("boom".into()),
            &PeakMemory::default(),
        )
        .unwrap();
    drop(store);

    let store = Store::open(&path, &crate::catalog::Catalog::builtin()).unwrap();
    let statuses = store.statuses(&keys).unwrap();
    assert_eq!(statuses[&keys[0]], Status::Done);
    assert_eq!(statuses[&keys[1]], Status::Failed);
    let curves = store.curves(Some("s")).unwrap();
    assert_eq!(curves.len(), 1);
    assert_eq!((curves[0].step, curves[0].return_mean), (10, -5.5));
    assert_eq!(curves[0].config["gamma"], serde_json::json!(0.99));
    let (name, value): (String, f64) = store
        .conn
        .query_row("SELECT name, value FROM eval_metrics", [], |r| {
            Ok((r.get(0)?, r.get(1)?))
        })
        .unwrap();
    assert_eq!((name.as_str(), value), ("regret", 0.25));
    assert_eq!(store.failures(None).unwrap()[0].error, "boom");
    // A job shared by two sweeps has a final_evals row in each.
    let mut store = store;
    store.register("t", &jobs[..1]).unwrap();
    let sweeps: Vec<String> = store
        .conn
        .prepare("SELECT sweep FROM final_evals ORDER BY sweep")
        .unwrap()
        .query_map([], |r| r.get(0))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(sweeps, ["s", "t"]);
    store
        .record_sweep("s", Some("d"), Path::new("s.toml"), "[sweep]")
        .unwrap();
    store
        .record_sweep("s", Some("d2"), Path::new("s.toml"), "[sweep]\n")
        .unwrap();
    let (description, spec): (String, String) = store
        .conn
        .query_row("SELECT description, spec FROM sweeps", [], |r| {
            Ok((r.get(0)?, r.get(1)?))
        })
        .unwrap();
    assert_eq!((description.as_str(), spec.as_str()), ("d2", "[sweep]\n"));
    let version: i64 = store
        .conn
        .query_row("PRAGMA user_version", [], |r| r.get(0))
        .unwrap();
    assert_eq!(version, SCHEMA_VERSION);
    let summary = store.summary(Some("s")).unwrap();
    let summary: Vec<(&str, i64)> = summary.iter().map(|(s, n)| (s.as_str(), *n)).collect();
    assert_eq!(summary, [("done", 1), ("failed", 1)]);
}

#[test]
fn a_claim_resuming_from_a_checkpoint_keeps_the_rows_up_to_its_step() {
    let dir = tempfile::tempdir().unwrap();
    let mut store = Store::open(
        &dir.path().join("r.sqlite"),
        &crate::catalog::Catalog::builtin(),
    )
    .unwrap();
    let j = job(0);
    store.register("s", std::slice::from_ref(&j)).unwrap();
    store.claim(&j.key(), &claim("a"), 60.0, None).unwrap();
    for step in [0, 100, 200, 300] {
        let record = EvalRecord {
            step,
            return_mean: step as f64,
            return_std: 0.0,
            wall_seconds: 0.0,
            metrics: vec![("updates".into(), 1.0)],
        };
        store.add_eval(&j.key(), &record).unwrap();
    }
    std::thread::sleep(std::time::Duration::from_millis(20));
    assert_eq!(
        store.claim(&j.key(), &claim("b"), 0.0, Some(150)).unwrap(),
        Some(2)
    );
    let steps = |table: &str| -> Vec<i64> {
        store
            .conn
            .prepare(&format!("SELECT step FROM {table} ORDER BY step"))
            .unwrap()
            .query_map([], |r| r.get(0))
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap()
    };
    assert_eq!(steps("evals"), [0, 100]);
    assert_eq!(steps("eval_metrics"), [0, 100]);
    let resumed: Vec<Option<i64>> = store
        .conn
        .prepare("SELECT resumed_from FROM attempts ORDER BY attempt")
        .unwrap()
        .query_map([], |r| r.get(0))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(resumed, [None, Some(150)]);
}

#[test]
fn a_version_5_database_gets_the_resumed_from_column() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.sqlite");
    let mut store = Store::open(&path, &crate::catalog::Catalog::builtin()).unwrap();
    let j = job(0);
    store.register("s", std::slice::from_ref(&j)).unwrap();
    store.claim(&j.key(), &claim("a"), 60.0, None).unwrap();
    // What a version-5 database looked like.
    store
        .conn
        .execute_batch(
            "ALTER TABLE attempts DROP COLUMN resumed_from;
             UPDATE meta SET value = '5' WHERE key = 'schema_version';
             PRAGMA user_version = 5;",
        )
        .unwrap();
    drop(store);
    let store = Store::open(&path, &crate::catalog::Catalog::builtin()).unwrap();
    let (attempts, resumed): (i64, Option<i64>) = store
        .conn
        .query_row(
            "SELECT COUNT(*), MAX(resumed_from) FROM attempts",
            [],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .unwrap();
    assert_eq!((attempts, resumed), (1, None));
}

#[test]
fn claims_are_exclusive_until_the_lease_runs_out() {
    let dir = tempfile::tempdir().unwrap();
    let mut store = Store::open(
        &dir.path().join("r.sqlite"),
        &crate::catalog::Catalog::builtin(),
    )
    .unwrap();
    let j = job(0);
    store.register("s", std::slice::from_ref(&j)).unwrap();
    assert_eq!(
        store.claim(&j.key(), &claim("a"), 60.0, None).unwrap(),
        Some(1)
    );
    let record = EvalRecord {
        step: 0,
        return_mean: 1.0,
        return_std: 0.0,
        wall_seconds: 0.0,
        metrics: vec![],
    };
    store.add_eval(&j.key(), &record).unwrap();
    let progress = |store: &Store| store.running(Some("s")).unwrap();
    assert_eq!(
        progress(&store)[0].eta_seconds(),
        None,
        "no step past 0 yet"
    );
    store
        .add_eval(
            &j.key(),
            &EvalRecord {
                step: j.config.total_steps / 4,
                ..record.clone()
            },
        )
        .unwrap();
    let running = progress(&store);
    assert_eq!(
        (running.len(), running[0].worker.as_str(), running[0].step),
        (1, "a", j.config.total_steps / 4)
    );
    let eta = running[0].eta_seconds().unwrap();
    assert!(
        (eta - 3.0 * running[0].elapsed_seconds).abs() < 1e-9,
        "{eta}"
    );
    store
        .conn
        .execute("DELETE FROM evals WHERE step > 0", [])
        .unwrap();
    // A live claim is not taken, and its rows stay.
    assert_eq!(
        store.claim(&j.key(), &claim("b"), 60.0, None).unwrap(),
        None
    );
    // The heartbeat carries the live step, which the progress shows past the evaluations.
    store
        .heartbeat("a", &[(j.key(), j.config.total_steps / 2)])
        .unwrap();
    assert_eq!(progress(&store)[0].step, j.config.total_steps / 2);
    let evals = |store: &Store| -> i64 {
        store
            .conn
            .query_row("SELECT COUNT(*) FROM evals", [], |r| r.get(0))
            .unwrap()
    };
    assert_eq!(evals(&store), 1);
    // Past the lease (here: a lease of zero), the job is reclaimed and restarted clean.
    std::thread::sleep(std::time::Duration::from_millis(20));
    assert_eq!(
        store.claim(&j.key(), &claim("b"), 0.0, None).unwrap(),
        Some(2)
    );
    assert_eq!(evals(&store), 0);
    // The first worker's late finish does not overwrite the second's attempt.
    store
        .finish(
            &j.key(),
            "a",
            &Outcome::Failed("late".into()),
            &PeakMemory::default(),
        )
        .unwrap();
    assert_eq!(
        store.statuses(&[j.key()]).unwrap()[&j.key()],
        Status::Running
    );
    let attempts: Vec<(i64, String)> = store
        .conn
        .prepare("SELECT attempt, worker FROM attempts ORDER BY attempt")
        .unwrap()
        .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(attempts, [(1, "a".to_string()), (2, "b".to_string())]);
}

#[test]
fn upgrades_a_version_1_database_in_place() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("old.sqlite");
    {
        // Version 1's tables, as release 1 wrote them, with one job.
        let conn = Connection::open(&path).unwrap();
        let v1 = SCHEMA
            .replace(" ON DELETE CASCADE", "")
            .replace(", 'interrupted'", "")
            .replace("    peak_job_mb      REAL,\n", "")
            .replace("    proposals TEXT,\n", "")
            .replace(
                "    git_commit       TEXT,\n    worker           TEXT,\n    heartbeat_at     TEXT,\n    attempts         INTEGER NOT NULL DEFAULT 0\n",
                "    git_commit       TEXT\n",
            );
        conn.execute_batch(&v1).unwrap();
        conn.execute(
            "INSERT INTO meta (key, value) VALUES ('schema_version', '1')",
            [],
        )
        .unwrap();
        conn.execute_batch(
            "INSERT INTO jobs (job_key, sweep, method, env, seed, config) \
             VALUES ('k', 's', 'td3', 'pendulum', 0, '{}');
             INSERT INTO sweep_jobs VALUES ('s', 'k');
             INSERT INTO evals VALUES ('k', 0, -1.5, 0.1, 2.0);
             INSERT INTO eval_metrics VALUES ('k', 0, 'updates', 0);",
        )
        .unwrap();
    }
    let store = Store::open(&path, &crate::catalog::Catalog::builtin()).unwrap();
    let version: String = store
        .conn
        .query_row(
            "SELECT value FROM meta WHERE key = 'schema_version'",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(version, SCHEMA_VERSION.to_string());
    let kept: (String, Option<f64>) = store
        .conn
        .query_row("SELECT job_key, peak_job_mb FROM jobs", [], |r| {
            Ok((r.get(0)?, r.get(1)?))
        })
        .unwrap();
    assert_eq!(kept, ("k".to_string(), None));
    store
        .conn
        .execute_batch("SELECT proposals FROM q_probes")
        .unwrap();
    let count = |store: &Store, table: &str| -> i64 {
        store
            .conn
            .query_row(&format!("SELECT COUNT(*) FROM {table}"), [], |r| r.get(0))
            .unwrap()
    };
    assert_eq!(
        ["sweep_jobs", "evals", "eval_metrics"].map(|t| count(&store, t)),
        [1, 1, 1],
        "rows kept through the rebuild of version 5"
    );
    assert_eq!(
        count(&store, "final_evals"),
        0,
        "the view is back (the job is pending)"
    );
    drop(store);
    let store = Store::open(&path, &crate::catalog::Catalog::builtin())
        .expect("an upgraded database opens again");
    store
        .conn
        .execute_batch(
            "INSERT INTO attempts (job_key, attempt, worker, outcome)
               VALUES ('k', 1, 'w', 'interrupted');
             DELETE FROM jobs WHERE job_key = 'k';",
        )
        .unwrap();
    for table in ["sweep_jobs", "evals", "eval_metrics", "attempts"] {
        assert_eq!(
            count(&store, table),
            0,
            "{table}: a deleted job's rows go with it"
        );
    }
}

#[test]
fn refuses_a_newer_schema_without_touching_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.sqlite");
    let store = Store::open(&path, &crate::catalog::Catalog::builtin()).unwrap();
    store
        .conn
        .execute(
            "UPDATE meta SET value = '99' WHERE key = 'schema_version'",
            [],
        )
        .unwrap();
    drop(store);
    let err = Store::open(&path, &crate::catalog::Catalog::builtin())
        .err()
        .unwrap();
    assert!(err.to_string().contains("schema version 99"), "{err}");
}

/// Issue 39's regression test at the store: 8 processes open one brand-new database at the same
/// instant, 50 rounds, while two threads keep both cores busy. Each opener is this test binary
/// again, running only this test in its child role (`SAVO_OPEN_CHILD`), so that the openers
/// are separate processes with separate locks, as runs are. Without `retry_busy`, rounds fail
/// with "database is locked" from `PRAGMA journal_mode = WAL` (docs/guide/commands.md).
#[test]
fn eight_processes_opening_a_new_database_at_once_never_find_it_locked() {
    use std::process::Command;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::time::{SystemTime, UNIX_EPOCH};
    const TEST: &str =
        "store::tests::eight_processes_opening_a_new_database_at_once_never_find_it_locked";
    let now_micros = || {
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap()
            .as_micros()
    };
    if let Some(path) = std::env::var_os("SAVO_OPEN_CHILD") {
        let at: u128 = std::env::var("SAVO_OPEN_AT").unwrap().parse().unwrap();
        while now_micros() < at {
            std::hint::spin_loop();
        }
        if let Err(e) = Store::open(Path::new(&path), &crate::catalog::Catalog::builtin()) {
            let code = match &e {
                StoreError::Sqlite { source, .. } => source.sqlite_error().map(|c| c.extended_code),
                _ => None,
            };
            panic!("OPEN FAILED: {e} (extended code {code:?})");
        }
        return;
    }
    const OPENERS: usize = 8;
    const ROUNDS: usize = 50;
    let dir = tempfile::tempdir().unwrap();
    let exe = std::env::current_exe().unwrap();
    let stop = AtomicBool::new(false);
    let failures = std::thread::scope(|scope| {
        for _ in 0..2 {
            scope.spawn(|| {
                let mut x = 1u64;
                while !stop.load(Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_mul(6_364_136_223_846_793_005) | 1);
                }
            });
        }
        let mut failures = Vec::new();
        for round in 0..ROUNDS {
            let path = dir.path().join(format!("round{round}.sqlite"));
            // Far enough ahead for every opener to have started and be waiting.
            let at = now_micros() + 300_000;
            let openers: Vec<_> = (0..OPENERS)
                .map(|_| {
                    Command::new(&exe)
                        .args(["--exact", TEST, "--test-threads", "1", "--nocapture"])
                        .env("SAVO_OPEN_CHILD", &path)
                        .env("SAVO_OPEN_AT", at.to_string())
                        .stdout(std::process::Stdio::piped())
                        .stderr(std::process::Stdio::piped())
                        .spawn()
                        .unwrap()
                })
                .collect();
            for opener in openers {
                let out = opener.wait_with_output().unwrap();
                let text = String::from_utf8_lossy(&out.stdout).to_string()
                    + &String::from_utf8_lossy(&out.stderr);
                if let Some(line) = text.lines().find(|l| l.contains("OPEN FAILED")) {
                    failures.push(format!("round {round}: {line}"));
                } else {
                    assert!(out.status.success(), "round {round}: {text}");
                }
            }
        }
        stop.store(true, Ordering::Relaxed);
        failures
    });
    assert!(
        failures.is_empty(),
        "{} of {} opens failed: {failures:#?}",
        failures.len(),
        OPENERS * ROUNDS
    );
}

#[test]
fn a_stored_config_that_is_not_json_is_an_error_naming_the_job() {
    let dir = tempfile::tempdir().unwrap();
    let (main, shard) = (
        dir.path().join("main.sqlite"),
        dir.path().join("shard.sqlite"),
    );
    let j = job(0);
    let key = j.key();
    for path in [&main, &shard] {
        let mut store = Store::open(path, &crate::catalog::Catalog::builtin()).unwrap();
        store.register("s", std::slice::from_ref(&j)).unwrap();
        store
            .conn
            .execute("UPDATE jobs SET status = 'done'", [])
            .unwrap();
    }
    Store::open(&shard, &crate::catalog::Catalog::builtin())
        .unwrap()
        .conn
        .execute("UPDATE jobs SET config = '{\"gamma\": 0.9' ", [])
        .unwrap();
    // Merging the shard in names the shard's job and keeps the main database as it was.
    let mut store = Store::open(&main, &crate::catalog::Catalog::builtin()).unwrap();
    let before = store.done_jobs(None).unwrap();
    let err = store.merge(&shard).unwrap_err();
    assert!(
        matches!(err, StoreError::CorruptJson { ref path, ref job_key, column: "config", .. }
        if *path == shard && *job_key == key),
        "{err:?}"
    );
    assert_eq!(store.done_jobs(None).unwrap(), before);
    // Every reader of a corrupt config in the database itself says which job it is.
    store
        .conn
        .execute("UPDATE jobs SET config = 'null x'", [])
        .unwrap();
    let message = store.done_jobs(None).unwrap_err().to_string();
    assert!(
        message.contains(&key) && message.contains("config"),
        "{message}"
    );
    assert!(store.job(&key).is_err());
}

/// `store`'s jobs put back under their scheme-1 keys, as a database stored before scheme 2
/// holds them (the scheme's mark removed too).
fn as_scheme_1(store: &Store, jobs: &[JobSpec]) {
    store
        .conn
        .execute_batch("BEGIN; PRAGMA defer_foreign_keys = ON;")
        .unwrap();
    for job in jobs {
        for table in ["jobs", "sweep_jobs", "attempts", "evals", "eval_metrics"] {
            store
                .conn
                .execute(
                    &format!("UPDATE {table} SET job_key = ?2 WHERE job_key = ?1"),
                    [job.key(), job.key_under(1)],
                )
                .unwrap();
        }
    }
    store
        .conn
        .execute_batch("DELETE FROM meta WHERE key = 'job_key_scheme'; COMMIT;")
        .unwrap();
}

fn overrides(pairs: &[(&str, serde_json::Value)]) -> Map<String, serde_json::Value> {
    pairs
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect()
}

/// A td3 job with SAVO's `summary_lr` set: a key it does not read, in its scheme-1 key only.
fn td3_with_summary_lr(summary_lr: f64) -> JobSpec {
    JobSpec::resolve(
        &crate::catalog::Catalog::builtin(),
        "td3",
        "pendulum",
        0,
        &overrides(&[("summary_lr", summary_lr.into())]),
    )
    .unwrap()
}

/// Every job's run gone: heartbeats older than the lease.
fn runs_gone(store: &Store) {
    store
        .conn
        .execute(
            "UPDATE jobs SET heartbeat_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now', '-1 hour')",
            [],
        )
        .unwrap();
}

#[test]
fn a_scheme_1_database_is_rekeyed_in_place_once_its_old_keys_kept() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("old.sqlite");
    // summary_lr is SAVO's, not td3's: it was in td3's scheme-1 key, not in its scheme-2 one.
    let td3 = td3_with_summary_lr(1e-3);
    let savo = JobSpec::resolve(
        &crate::catalog::Catalog::builtin(),
        "savo",
        "pendulum",
        0,
        &overrides(&[("summary_lr", 1e-3.into()), ("list_len", 3.into())]),
    )
    .unwrap();
    assert_ne!(td3.key_under(1), td3.key());
    assert_eq!(
        savo.key_under(1),
        savo.key(),
        "savo reads every key it sets"
    );
    {
        let mut store = Store::open(&path, &crate::catalog::Catalog::builtin()).unwrap();
        store.register("s", &[td3.clone(), savo.clone()]).unwrap();
        store.claim(&td3.key(), &claim("w"), 60.0, None).unwrap();
        let record = EvalRecord {
            step: 0,
            return_mean: -5.5,
            return_std: 1.0,
            wall_seconds: 0.5,
            metrics: vec![("updates".into(), 0.0)],
        };
        store.add_eval(&td3.key(), &record).unwrap();
        // Its run stopped (a heartbeat older than the lease), at a checkpoint (below).
        runs_gone(&store);
        as_scheme_1(&store, &[td3.clone(), savo.clone()]);
    }
    // td3's checkpoint, under its old key.
    let checkpoints = crate::checkpoint::dir_of(&path);
    std::fs::create_dir_all(&checkpoints).unwrap();
    let old_checkpoint = crate::checkpoint::path_of(&checkpoints, &td3.key_under(1));
    let mut bytes = Vec::new();
    crate::checkpoint::Checkpoint::write(&mut bytes, &td3.key_under(1), 7, &mut |w| {
        w.write_all(b"state").map_err(|e| panic!("{e}"))
    })
    .unwrap();
    std::fs::write(&old_checkpoint, bytes).unwrap();
    let store = Store::open(&path, &crate::catalog::Catalog::builtin()).unwrap();
    let moved =
        crate::checkpoint::Checkpoint::read(&crate::checkpoint::path_of(&checkpoints, &td3.key()))
            .unwrap()
            .expect("the checkpoint moved to the new key");
    assert_eq!((moved.key, moved.step), (td3.key(), 7));
    assert!(!old_checkpoint.exists());
    let keys: Vec<String> = store
        .conn
        .prepare("SELECT job_key FROM jobs ORDER BY method DESC")
        .unwrap()
        .query_map([], |r| r.get(0))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(keys, [td3.key(), savo.key()]);
    let renames: Vec<(String, String, i64)> = store
        .conn
        .prepare("SELECT old_key, job_key, scheme FROM job_key_renames")
        .unwrap()
        .query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(renames, [(td3.key_under(1), td3.key(), 2)]);
    assert_eq!(
        store.evals(&td3.key()).unwrap().len(),
        1,
        "its curve follows it"
    );
    for table in ["sweep_jobs", "attempts", "eval_metrics"] {
        let rows: i64 = store
            .conn
            .query_row(
                &format!("SELECT COUNT(*) FROM {table} WHERE job_key = ?1"),
                [td3.key()],
                |r| r.get(0),
            )
            .unwrap();
        assert!(rows > 0, "{table}");
    }
    drop(store);
    // Once: a database under the current scheme is left as it is.
    let store = Store::open(&path, &crate::catalog::Catalog::builtin()).unwrap();
    let renames: i64 = store
        .conn
        .query_row("SELECT COUNT(*) FROM job_key_renames", [], |r| r.get(0))
        .unwrap();
    assert_eq!(renames, 1);
}

#[test]
fn of_two_stored_jobs_that_rekey_to_one_key_one_takes_it_and_the_other_its_sweeps_leave() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("twice.sqlite");
    let (a, b) = (td3_with_summary_lr(1e-3), td3_with_summary_lr(2e-3));
    assert_eq!(a.key(), b.key(), "the same computation now");
    {
        let mut store = Store::open(&path, &crate::catalog::Catalog::builtin()).unwrap();
        store.register("s", std::slice::from_ref(&a)).unwrap();
        as_scheme_1(&store, std::slice::from_ref(&a));
        // The second stored under its own scheme-1 key beside the first, in the same sweep.
        store
            .conn
            .execute_batch(&format!(
                "INSERT INTO jobs (job_key, sweep, method, env, seed, config)
                 SELECT '{}', sweep, method, env, seed, '{}' FROM jobs;
                 INSERT INTO sweep_jobs VALUES ('s', '{}');",
                b.key_under(1),
                serde_json::to_string(&b.config).unwrap(),
                b.key_under(1),
            ))
            .unwrap();
    }
    let store = Store::open(&path, &crate::catalog::Catalog::builtin()).unwrap();
    let rows = |sql: &str| -> Vec<String> {
        store
            .conn
            .prepare(sql)
            .unwrap()
            .query_map([], |r| r.get(0))
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap()
    };
    let mut keys = rows("SELECT job_key FROM jobs");
    keys.sort();
    let mut expected = vec![a.key(), b.key_under(1)];
    expected.sort();
    assert_eq!(
        keys, expected,
        "the first takes the new key, the second keeps its rows"
    );
    assert_eq!(
        rows("SELECT job_key FROM sweep_jobs"),
        [a.key()],
        "counted once"
    );
    let mut renames = rows("SELECT old_key || ' ' || job_key FROM job_key_renames");
    renames.sort();
    let mut expected = vec![
        format!("{} {}", a.key_under(1), a.key()),
        format!("{} {}", b.key_under(1), a.key()),
    ];
    expected.sort();
    assert_eq!(renames, expected);
}

#[test]
fn a_database_with_a_job_running_is_rekeyed_once_it_stops() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("running.sqlite");
    let td3 = td3_with_summary_lr(1e-3);
    {
        let mut store = Store::open(&path, &crate::catalog::Catalog::builtin()).unwrap();
        store.register("s", std::slice::from_ref(&td3)).unwrap();
        store.claim(&td3.key(), &claim("w"), 60.0, None).unwrap();
        as_scheme_1(&store, std::slice::from_ref(&td3));
    }
    let key = |store: &Store| -> String {
        store
            .conn
            .query_row("SELECT job_key FROM jobs", [], |r| r.get(0))
            .unwrap()
    };
    let store = Store::open(&path, &crate::catalog::Catalog::builtin()).unwrap();
    assert_eq!(
        key(&store),
        td3.key_under(1),
        "its run names it by the old key"
    );
    // Its run is gone: the heartbeat is older than the lease.
    runs_gone(&store);
    drop(store);
    assert_eq!(
        key(&Store::open(&path, &crate::catalog::Catalog::builtin()).unwrap()),
        td3.key()
    );
}
