//! Shards and their merge, as Slurm array tasks make them: `run --shard I/N` into one database
//! per shard, then `merge`, give the database of one run; merging again changes nothing, and
//! a job key whose configuration differs is refused before anything is written.

mod common;

use common::{curves, finish, query, spawn, wait};
use savo::catalog::Catalog;
use savo::sweep;
use std::path::Path;

fn six_jobs() -> String {
    common::td3_sweep("sharded", 3, 400)
}

fn run(cwd: &Path, args: &[&str]) -> String {
    finish(spawn(cwd, args))
}

fn shard_dbs(cwd: &Path) -> [String; 2] {
    std::fs::write(cwd.join("s.toml"), six_jobs()).unwrap();
    for i in 0..2 {
        let db = format!("shards/{i}.sqlite");
        let shard = format!("{i}/2");
        run(
            cwd,
            &["--db", &db, "run", "s.toml", "--shard", &shard, "--quiet"],
        );
    }
    ["shards/0.sqlite".into(), "shards/1.sqlite".into()]
}

#[test]
fn shards_split_the_jobs_into_disjoint_parts_that_cover_them() {
    let sweep = sweep::parse(&Catalog::builtin(), &six_jobs(), Path::new("s.toml")).unwrap();
    let keys = |s: &sweep::Sweep| -> Vec<String> { s.jobs.iter().map(|j| j.key()).collect() };
    let all = keys(&sweep);
    let parts: Vec<Vec<String>> = (0..4)
        .map(|index| keys(&sweep.clone().sharded(sweep::Shard { index, count: 4 })))
        .collect();
    assert_eq!(parts.iter().map(Vec::len).collect::<Vec<_>>(), [2, 2, 1, 1]);
    let mut union: Vec<String> = parts.concat();
    union.sort();
    let mut sorted = all.clone();
    sorted.sort();
    assert_eq!(union, sorted, "every job in exactly one shard");
    assert_eq!(parts[1], [all[1].clone(), all[5].clone()]);
    for bad in ["2/2", "1", "a/3", "0/0"] {
        let err = bad.parse::<sweep::Shard>().unwrap_err();
        assert!(err.contains("INDEX/COUNT"), "{bad}: {err}");
    }
}

#[test]
fn merged_shards_equal_one_run_and_merging_again_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    let shards = shard_dbs(cwd);
    let db = |p: &str| cwd.join(p);
    assert_eq!(
        query::<i64>(&db(&shards[0]), "SELECT COUNT(*) FROM jobs"),
        3
    );
    let merge = ["merge", &shards[0], &shards[1], "--into", "merged.sqlite"];
    let text = run(cwd, &merge);
    assert!(
        text.contains("3 done, 0 failed, 0 pending copied"),
        "{text}"
    );
    run(cwd, &["--db", "one.sqlite", "run", "s.toml", "--quiet"]);
    assert_eq!(curves(&db("merged.sqlite")), curves(&db("one.sqlite")));
    // Rows per table: jobs, evals, eval_metrics, attempts, sweep_jobs, sweeps.
    let rows = || {
        [
            "jobs",
            "evals",
            "eval_metrics",
            "attempts",
            "sweep_jobs",
            "sweeps",
        ]
        .map(|table| {
            query::<i64>(
                &db("merged.sqlite"),
                &format!("SELECT COUNT(*) FROM {table}"),
            )
        })
    };
    let before = rows();
    assert_eq!(before[0], 6);
    assert_eq!(before[3], 6, "one attempt per job");
    let text = run(cwd, &merge);
    assert!(text.contains("3 unchanged"), "{text}");
    let after = rows();
    assert_eq!(before, after, "a second merge changed rows");
    // The merged database is a whole one: rerunning the sweep on it runs nothing.
    let text = run(cwd, &["--db", "merged.sqlite", "run", "s.toml", "--quiet"]);
    assert!(text.contains("6 already done, 0 done now"), "{text}");
}

#[test]
fn a_done_job_replaces_a_failed_one_and_a_changed_config_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    let shards = shard_dbs(cwd);
    let merged = cwd.join("merged.sqlite");
    std::fs::copy(cwd.join(&shards[0]), &merged).unwrap();
    let key: String = query(&merged, "SELECT job_key FROM jobs ORDER BY job_key LIMIT 1");
    let conn = rusqlite::Connection::open(&merged).unwrap();
    conn.execute_batch(&format!(
        "UPDATE jobs SET status = 'failed', error = 'boom' WHERE job_key = '{key}';
         DELETE FROM evals WHERE job_key = '{key}';"
    ))
    .unwrap();
    let text = run(cwd, &["merge", &shards[0], "--into", "merged.sqlite"]);
    assert!(
        text.contains("1 done, 0 failed, 0 pending copied; 2 unchanged"),
        "{text}"
    );
    assert_eq!(
        query::<String>(
            &merged,
            &format!("SELECT status FROM jobs WHERE job_key = '{key}'")
        ),
        "done"
    );
    assert_eq!(curves(&merged), curves(&cwd.join(&shards[0])));

    // A job of the other shard stored here under its key with another critic_lr: refused,
    // nothing written.
    let shard1 = cwd.join(&shards[1]);
    let other: String = query(&shard1, "SELECT job_key FROM jobs ORDER BY job_key LIMIT 1");
    conn.execute_batch(&format!(
        "ATTACH '{}' AS t;
         INSERT INTO jobs (job_key, sweep, method, env, seed, config)
           SELECT job_key, sweep, method, env, seed, json_set(config, '$.critic_lr', 0.5)
           FROM t.jobs WHERE job_key = '{other}';
         DETACH t;",
        shard1.display()
    ))
    .unwrap();
    let rows = || query::<i64>(&merged, "SELECT COUNT(*) FROM evals");
    let before = rows();
    let (status, text) = wait(spawn(
        cwd,
        &["merge", &shards[1], "--into", "merged.sqlite"],
    ));
    assert!(!status.success(), "{text}");
    assert!(
        text.contains(&other)
            && text.contains("different configuration")
            && text.contains("nothing was merged"),
        "{text}"
    );
    assert_eq!(rows(), before);
    // A shard that is not there is named, after the others are merged.
    std::fs::remove_file(&merged).unwrap();
    let (status, text) = wait(spawn(
        cwd,
        &[
            "merge",
            "absent.sqlite",
            &shards[0],
            "--into",
            "merged.sqlite",
        ],
    ));
    assert!(
        !status.success() && text.contains("no database at absent.sqlite"),
        "{text}"
    );
    assert_eq!(curves(&merged), curves(&cwd.join(&shards[0])));
}
