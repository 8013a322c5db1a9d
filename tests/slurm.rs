//! A real Slurm: `savo-sweep slurm --submit --wait` runs a 2-task job array of a tiny sweep
//! on the one-node cluster `scripts/slurm-local.sh` starts (Debian's slurm-wlm and munge, as
//! root), then its merge job; the merged database equals one local run's. Where Slurm cannot
//! start, this test fails: it does not skip.

mod common;

use common::{curves, finish, query, spawn};
use std::path::Path;
use std::process::Command;

#[test]
fn a_job_array_runs_the_shards_and_its_merge_job_joins_them() {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/slurm-local.sh");
    let started = Command::new(&script).output().unwrap();
    assert!(
        started.status.success(),
        "Slurm did not start (scripts/slurm-local.sh needs root and apt or an installed \
         slurm-wlm): {}{}",
        String::from_utf8_lossy(&started.stdout),
        String::from_utf8_lossy(&started.stderr)
    );
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    std::fs::write(cwd.join("s.toml"), common::td3_sweep("on-slurm", 2, 400)).unwrap();
    let text = finish(spawn(
        cwd,
        &[
            "--db",
            "merged.sqlite",
            "slurm",
            "s.toml",
            "--array",
            "2",
            "--time",
            "00:10:00",
            "--shards",
            "shards",
            "--report",
            "figures",
            "--submit",
            "--wait",
        ],
    ));
    assert!(text.contains("submitted array"), "{text}");
    let log = || {
        std::fs::read_dir(cwd.join("shards/logs"))
            .map(|d| {
                d.flatten()
                    .map(|e| std::fs::read_to_string(e.path()).unwrap_or_default())
                    .collect::<Vec<_>>()
                    .join("\n")
            })
            .unwrap_or_default()
    };
    for i in 0..2 {
        let shard = cwd.join(format!("shards/{i}.sqlite"));
        assert!(shard.exists(), "task {i} wrote no shard; logs:\n{}", log());
        assert_eq!(
            query::<i64>(&shard, "SELECT COUNT(*) FROM jobs WHERE status = 'done'"),
            2,
            "shard {i}; logs:\n{}",
            log()
        );
    }
    let merged = cwd.join("merged.sqlite");
    assert_eq!(
        query::<i64>(&merged, "SELECT COUNT(*) FROM jobs WHERE status = 'done'"),
        4,
        "logs:\n{}",
        log()
    );
    assert!(
        cwd.join("figures/fig2_learning_curves.svg").exists(),
        "the merge job rendered no figures; logs:\n{}",
        log()
    );
    finish(spawn(
        cwd,
        &["--db", "one.sqlite", "run", "s.toml", "--quiet"],
    ));
    assert_eq!(curves(&merged), curves(&cwd.join("one.sqlite")));
}
