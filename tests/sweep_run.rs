//! Running sweeps: resume, failures, parallel writes, determinism, and the CLI end to end.

mod common;

use anyhow::bail;
use rusqlite::Connection;
use savo::catalog::Catalog;
use savo::nn::DeviceKind;
use savo::store::{Status, Store};
use savo::sweep::{self, RunOptions, run_jobs, run_sweep};
use savo::train::{EvalRecord, JobSpec, TrainSummary, train};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Tiny budgets: each job takes well under a second.
fn tiny() -> String {
    common::td3_sweep("tiny", 2, 400)
}

fn options(db: &Path, jobs: usize) -> RunOptions {
    RunOptions {
        jobs,
        ..RunOptions::new(db)
    }
}

fn count(db: &Path, table: &str) -> i64 {
    Connection::open(db)
        .unwrap()
        .query_row(&format!("SELECT COUNT(*) FROM {table}"), [], |r| r.get(0))
        .unwrap()
}

#[test]
fn second_run_does_no_work_and_adds_no_rows() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("r.sqlite");
    let sweep = sweep::parse(&Catalog::builtin(), &tiny(), Path::new("tiny.toml")).unwrap();
    let first = run_sweep(&sweep, &options(&db, 2)).unwrap();
    assert_eq!(
        (first.total, first.skipped, first.done),
        (4, 0, 4),
        "{first:?}"
    );
    assert!(first.failed.is_empty());
    let rows = (
        count(&db, "jobs"),
        count(&db, "evals"),
        count(&db, "eval_metrics"),
    );
    assert_eq!(rows.0, 4);
    assert_eq!(rows.1, 4 * 3, "evaluations at 0, 200 and 400");
    // This test program keeps the system allocator: no job's own heap is counted, and none is
    // made up.
    assert_eq!(
        count(&db, "jobs WHERE peak_job_mb IS NULL"),
        4,
        "peak_job_mb without the counting allocator"
    );

    let second = run_sweep(&sweep, &options(&db, 2)).unwrap();
    assert_eq!((second.skipped, second.done), (4, 0));
    assert_eq!(
        rows,
        (
            count(&db, "jobs"),
            count(&db, "evals"),
            count(&db, "eval_metrics")
        )
    );

    // A grown grid runs only the new jobs.
    let grown = sweep::parse(
        &Catalog::builtin(),
        &tiny().replace("seeds = 2", "seeds = 3"),
        Path::new("tiny.toml"),
    )
    .unwrap();
    let third = run_sweep(&grown, &options(&db, 2)).unwrap();
    assert_eq!((third.total, third.skipped, third.done), (6, 4, 2));
}

#[test]
fn failing_jobs_are_recorded_and_the_sweep_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("r.sqlite");
    let sweep = sweep::parse(&Catalog::builtin(), &tiny(), Path::new("tiny.toml")).unwrap();
    let jobs = sweep.jobs.clone();
    let (panics, errs) = (jobs[0].key(), jobs[1].key());
    let report = run_jobs(
        &sweep.catalog,
        &sweep.name,
        &jobs,
        &options(&db, 2),
        |job, rec| {
            if job.key() == panics {
                rec.eval(EvalRecord {
                    step: 0,
                    return_mean: 1.0,
                    return_std: 0.0,
                    wall_seconds: 0.0,
                    metrics: vec![],
                });
                panic!("index out of bounds in a test job");
            }
            if job.key() == errs {
                bail!("diverged at step 7: critic_loss is NaN");
            }
            Ok(train(job, DeviceKind::Flex, rec)?)
        },
    )
    .unwrap();
    assert_eq!(report.done, 2);
    assert_eq!(report.failed.len(), 2);
    let store = Store::open(&db, &Catalog::builtin()).unwrap();
    let keys: Vec<String> = jobs.iter().map(JobSpec::key).collect();
    let statuses = store.statuses(&keys).unwrap();
    assert_eq!(statuses[&panics], Status::Failed);
    assert_eq!(statuses[&errs], Status::Failed);
    assert_eq!(statuses[&keys[2]], Status::Done);
    assert_eq!(statuses[&keys[3]], Status::Done);
    let errors: Vec<String> = store
        .failures(None)
        .unwrap()
        .into_iter()
        .map(|f| f.error)
        .collect();
    assert!(
        errors
            .iter()
            .any(|e| e == "panicked: index out of bounds in a test job"),
        "{errors:?}"
    );
    assert!(
        errors.iter().any(|e| e.contains("critic_loss is NaN")),
        "{errors:?}"
    );

    // Rerunning retries the failed jobs only, clearing what the failed attempt left.
    let rerun = run_sweep(&sweep, &options(&db, 2)).unwrap();
    assert_eq!((rerun.skipped, rerun.done), (2, 2));
    assert_eq!(count(&db, "evals"), 4 * 3);
}

#[test]
fn a_diverging_learning_rate_is_caught_as_failed() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("r.sqlite");
    let text = tiny().replace(
        "critic_hidden = [16]",
        "critic_hidden = [16]\ncritic_lr = 1e30\nactor_lr = 1e30\ngrad_clip = 0.0",
    );
    let sweep = sweep::parse(&Catalog::builtin(), &text, Path::new("tiny.toml")).unwrap();
    let report = run_sweep(&sweep, &options(&db, 2)).unwrap();
    assert_eq!(report.failed.len(), 4, "{report:?}");
    assert!(
        report
            .failed
            .iter()
            .all(|(_, e)| e.starts_with("diverged at step")),
        "{report:?}"
    );
}

#[test]
fn same_config_and_seed_give_the_same_curve_alone_or_in_parallel() {
    let sweep = sweep::parse(&Catalog::builtin(), &tiny(), Path::new("tiny.toml")).unwrap();
    let job = &sweep.jobs[0];
    let run = || {
        let mut curve: Vec<EvalRecord> = Vec::new();
        let summary: TrainSummary = train(job, DeviceKind::Flex, &mut curve)
            .and_then(savo::train::Trained::finished)
            .unwrap();
        assert_eq!(summary.env_steps, 400);
        curve
            .into_iter()
            .map(|r| (r.step, r.return_mean, r.return_std))
            .collect::<Vec<_>>()
    };
    let alone = run();
    assert_eq!(alone, run());
    let parallel: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..3).map(|_| s.spawn(run)).collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert!(parallel.iter().all(|c| *c == alone));
    // And through the sweep runner's database.
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("r.sqlite");
    run_sweep(&sweep, &options(&db, 2)).unwrap();
    let stored: Vec<(i64, f64, f64)> = Connection::open(&db)
        .unwrap()
        .prepare("SELECT step, return_mean, return_std FROM evals WHERE job_key = ?1 ORDER BY step")
        .unwrap()
        .query_map([job.key()], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    let alone: Vec<(i64, f64, f64)> = alone
        .into_iter()
        .map(|(s, m, d)| (s as i64, m, d))
        .collect();
    assert_eq!(stored, alone);
}

#[test]
fn the_readme_query_answers_mean_final_return_per_method_and_env() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("r.sqlite");
    let sweep = sweep::parse(&Catalog::builtin(), &tiny(), Path::new("tiny.toml")).unwrap();
    run_sweep(&sweep, &options(&db, 2)).unwrap();
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    let start = readme
        .find("-- mean final return per method and env")
        .expect("query in README");
    let query = &readme[start..readme[start..].find(";").unwrap() + start];
    let conn = Connection::open(&db).unwrap();
    let rows: Vec<(String, String, f64, i64)> = conn
        .prepare(query)
        .unwrap()
        .query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(rows.len(), 2);
    assert!(
        rows.iter()
            .all(|r| r.0 == "td3" && r.3 == 2 && r.2.is_finite())
    );
}

fn savo(args: &[&str], cwd: &Path) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_savo-sweep"))
        .args(args)
        .current_dir(cwd)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

#[test]
fn cli_list_run_status_report_train() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    std::fs::write(cwd.join("tiny.toml"), tiny()).unwrap();

    let (ok, out) = savo(&["list", "tiny.toml"], cwd);
    assert!(ok, "{out}");
    assert_eq!(out.matches(" new ").count(), 4, "{out}");

    let (ok, out) = savo(
        &[
            "run",
            "tiny.toml",
            "--jobs",
            "2",
            "--quiet",
            "--report",
            "figs",
        ],
        cwd,
    );
    assert!(ok, "{out}");
    assert!(out.contains("4 done now"), "{out}");
    assert!(
        cwd.join("results/results.sqlite").exists(),
        "default database path"
    );
    // The commit stored is the binary's own build commit (build.rs, which also builds this
    // test), though it runs outside any checkout (a temporary folder, where asking git at run
    // time would give nothing).
    let built = env!("SAVO_BUILD_COMMIT");
    let commit = built.trim_end_matches("-dirty");
    assert!(
        commit.len() == 12 && commit.chars().all(|c| c.is_ascii_hexdigit()),
        "a build from this checkout names its commit: {built}"
    );
    let stored: Vec<String> = Connection::open(cwd.join("results/results.sqlite"))
        .unwrap()
        .prepare("SELECT DISTINCT git_commit FROM jobs")
        .unwrap()
        .query_map([], |r| r.get(0))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(stored, [built]);
    for env in ["pendulum", "landscape"] {
        let svg: PathBuf = cwd.join(format!("figs/learning_curves_{env}.svg"));
        assert!(std::fs::read_to_string(&svg).unwrap().contains("td3"));
    }
    // The final-return table: one row per env for td3 over its 2 seeds.
    let table = std::fs::read_to_string(cwd.join("figs/final_returns.md")).unwrap();
    for env in ["pendulum", "landscape"] {
        assert!(table.contains(&format!("| {env} | td3 | 2 |")), "{table}");
    }
    let csv = std::fs::read_to_string(cwd.join("figs/final_returns.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");

    let (ok, out) = savo(&["list", "tiny.toml"], cwd);
    assert!(ok && out.matches(" done ").count() == 4, "{out}");
    let (ok, out) = savo(&["status"], cwd);
    assert!(ok && out.contains("done     4"), "{out}");
    // `show` prints one job, and with --json the same report as data: the row and the curve.
    let key: String = Connection::open(cwd.join("results/results.sqlite"))
        .unwrap()
        .query_row("SELECT job_key FROM jobs LIMIT 1", [], |r| r.get(0))
        .unwrap();
    let (ok, out) = savo(&["show", &key], cwd);
    assert!(ok && out.contains(&format!("job {key}: td3 on")), "{out}");
    let (ok, out) = savo(&["show", &key, "--json"], cwd);
    let shown: serde_json::Value =
        serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}"));
    assert!(ok && shown["job_key"] == key.as_str(), "{out}");
    assert_eq!(
        (shown["method"].as_str(), shown["status"].as_str()),
        (Some("td3"), Some("done"))
    );
    let steps: Vec<u64> = shown["evals"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["step"].as_u64().unwrap())
        .collect();
    assert_eq!(steps, [0, 200, 400], "{out}");
    assert_eq!(shown["config"]["total_steps"], 400, "{out}");
    let (ok, out) = savo(&["run", "tiny.toml", "--quiet"], cwd);
    assert!(ok && out.contains("4 already done, 0 done now"), "{out}");

    let (ok, out) = savo(
        &[
            "train",
            "--method",
            "td3",
            "--env",
            "landscape",
            "--steps",
            "300",
            "--set",
            "warmup_steps=100",
            "--set",
            "actor_hidden=[8]",
            "--set",
            "critic_hidden=[8]",
            "--set",
            "batch_size=16",
            "--quiet",
        ],
        cwd,
    );
    assert!(ok, "{out}");
    assert!(out.contains("1 done now") && out.contains("300"), "{out}");
    let (ok, out) = savo(&["status", "--sweep", "train"], cwd);
    assert!(ok && out.contains("1 job(s)"), "{out}");
    let (ok, out) = savo(&["report", "--out", "all"], cwd);
    assert!(ok && out.contains("learning_curves_landscape.svg"), "{out}");
}

#[test]
fn cli_errors_are_clear_and_lose_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    std::fs::write(cwd.join("bad.toml"), "[sweep]\nname = \"b\"\nmethods = [\"td3\"]\nenvs = [\"pendulum\"]\nseeds = 1\n[defaults]\ngama = 0.9\n").unwrap();
    let (ok, out) = savo(&["run", "bad.toml"], cwd);
    assert!(!ok);
    assert!(
        out.contains("bad.toml:7:1: in [defaults]: unknown hyperparameter `gama`"),
        "{out}"
    );
    assert!(
        !cwd.join("results").exists(),
        "a bad file touches no database"
    );

    let (ok, out) = savo(
        &[
            "train", "--method", "td3", "--env", "pendulum", "--set", "gamma=2",
        ],
        cwd,
    );
    assert!(
        !ok && out.contains("hyperparameter `gamma`: must be in [0, 1]"),
        "{out}"
    );
    let (ok, out) = savo(
        &[
            "train", "--method", "td3", "--env", "pendulum", "--set", "gamma",
        ],
        cwd,
    );
    assert!(!ok && out.contains("expected KEY=VALUE"), "{out}");
    std::fs::write(cwd.join("notes.txt"), "not a database").unwrap();
    std::fs::write(cwd.join("good.toml"), tiny()).unwrap();
    let (ok, out) = savo(&["run", "good.toml", "--db", "notes.txt", "--quiet"], cwd);
    assert!(
        !ok && out.contains("database notes.txt: file is not a database"),
        "{out}"
    );
    assert_eq!(
        std::fs::read_to_string(cwd.join("notes.txt")).unwrap(),
        "not a database"
    );
    let (ok, out) = savo(&["report", "--db", "none.sqlite"], cwd);
    assert!(!ok && out.contains("no database at none.sqlite"), "{out}");
    let (ok, out) = savo(
        &[
            "train", "--method", "td3", "--env", "pendulum", "--device", "wgpu", "--steps", "10",
            "--quiet",
        ],
        cwd,
    );
    if !cfg!(feature = "wgpu") {
        assert!(!ok && out.contains("--features wgpu"), "{out}");
        assert!(
            !cwd.join("results").exists(),
            "a missing device touches no database"
        );
    }
}

#[test]
fn cli_selects_overrides_lists_and_explains() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    std::fs::write(cwd.join("tiny.toml"), tiny()).unwrap();
    // A dry run writes nothing; --filter and --set pick and change jobs.
    let (ok, out) = savo(
        &[
            "run",
            "tiny.toml",
            "--dry-run",
            "--filter",
            "env=pendulum,seed=1",
            "--set",
            "gamma=0.9",
        ],
        cwd,
    );
    assert!(ok && out.contains("1 of 1 job(s) would run"), "{out}");
    assert!(!cwd.join("results").exists(), "a dry run writes nothing");
    let (ok, out) = savo(&["run", "tiny.toml", "--filter", "gama=1"], cwd);
    assert!(
        !ok && out.contains("--filter: unknown hyperparameter `gama`"),
        "{out}"
    );

    // SAVO_DB names the database for every command; --json gives one object per job.
    let db = cwd.join("env.sqlite");
    let run = Command::new(env!("CARGO_BIN_EXE_savo-sweep"))
        .args([
            "run",
            "tiny.toml",
            "--quiet",
            "--filter",
            "env=pendulum",
            "--set",
            "gamma=0.9",
        ])
        .current_dir(cwd)
        .env("SAVO_DB", &db)
        .output()
        .unwrap();
    assert!(run.status.success());
    let (ok, out) = savo(
        &[
            "list",
            "tiny.toml",
            "--json",
            "--db",
            "env.sqlite",
            "--filter",
            "env=pendulum",
            "--set",
            "gamma=0.9",
        ],
        cwd,
    );
    assert!(ok, "{out}");
    let rows: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 2);
    assert!(
        rows.iter()
            .all(|r| r["status"] == "done" && r["config"]["gamma"] == 0.9)
    );
    let key = rows[0]["job_key"].as_str().unwrap();
    let (ok, out) = savo(&["show", key, "--db", "env.sqlite"], cwd);
    assert!(
        ok && out.contains("td3 on pendulum") && out.contains("attempts: 1"),
        "{out}"
    );
    let (ok, out) = savo(&["status", "--json", "--db", "env.sqlite"], cwd);
    assert!(ok, "{out}");
    let status: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(status["counts"]["done"], 2);

    // Listings from the registries, and completions.
    let (ok, out) = savo(&["methods"], cwd);
    assert!(
        ok && out.contains("savo ") && out.contains("keys: list_len"),
        "{out}"
    );
    let (ok, out) = savo(&["envs"], cwd);
    assert!(
        ok && out.contains("recsim-500k") && out.contains("keys: landscape_seed"),
        "{out}"
    );
    let (ok, out) = savo(&["params"], cwd);
    assert!(
        ok && out.contains("cem_population") && out.contains("read by: cem"),
        "{out}"
    );
    let (ok, out) = savo(&["completions", "bash"], cwd);
    assert!(ok && out.contains("savo-sweep"), "{out}");
}

#[test]
fn status_exits_non_zero_when_jobs_failed() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("r.sqlite");
    let sweep = sweep::parse(&Catalog::builtin(), &tiny(), Path::new("tiny.toml")).unwrap();
    run_jobs(
        &sweep.catalog,
        &sweep.name,
        &sweep.jobs[..1],
        &options(&db, 1),
        |_, _| bail!("boom"),
    )
    .unwrap();
    let (ok, out) = savo(&["status", "--db", db.to_str().unwrap()], dir.path());
    assert!(
        !ok && out.contains("failed") && out.contains("boom"),
        "{out}"
    );
}

/// The book's reference pages are what `savo-sweep docs` generates, byte for byte.
#[test]
fn the_committed_reference_pages_are_generated() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, text) = savo(&["docs", "--out", "pages"], dir.path());
    assert!(ok, "{text}");
    let committed = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/reference");
    let names = savo::cli::reference_pages(&Catalog::builtin())
        .into_iter()
        .map(|(name, _)| name);
    for name in names {
        let generated = std::fs::read_to_string(dir.path().join("pages").join(name)).unwrap();
        let page = std::fs::read_to_string(committed.join(name)).unwrap_or_default();
        assert!(
            page == generated,
            "docs/reference/{name} is stale: run `savo-sweep docs` (cargo run --release -- docs)"
        );
    }
}

#[test]
fn params_explains_every_key_and_the_reference_page_holds_its_markdown() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, listing) = savo(&["params"], dir.path());
    assert!(ok, "{listing}");
    assert!(
        listing.contains("K, the number of successive actors"),
        "{listing}"
    );
    let (ok, table) = savo(&["params", "--markdown"], dir.path());
    assert!(ok, "{table}");
    let page = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/reference/hyperparameters.md"),
    )
    .unwrap();
    assert!(
        page.contains(&table),
        "docs/reference/hyperparameters.md is stale: run `savo-sweep docs`"
    );
}

#[test]
fn list_prices_a_sweep_at_the_rates_stored_by_list_cost() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    std::fs::write(cwd.join("tiny.toml"), tiny()).unwrap();
    let (ok, out) = savo(&["list", "tiny.toml"], cwd);
    assert!(ok && out.contains("not timed on this machine yet"), "{out}");
    let (ok, timed) = savo(&["list", "tiny.toml", "--cost", "0.1"], cwd);
    assert!(ok && timed.contains("timed now for 0.1 s each"), "{timed}");
    let (ok, stored) = savo(&["list", "tiny.toml"], cwd);
    assert!(ok && stored.contains("rates timed on"), "{stored}");
    let estimate = |text: &str| {
        text.lines()
            .find(|l| l.contains("estimated"))
            .and_then(|l| l.split("estimated ").nth(1))
            .map(|l| l.split(" (").next().unwrap().to_string())
            .unwrap()
    };
    assert_eq!(estimate(&timed), estimate(&stored), "the same rates");
}

/// Typos on the command line get the likely name: `--set` keys, `train`'s method and env, and
/// (clap's own suggestion) `export`'s table.
#[test]
fn command_line_typos_get_a_did_you_mean() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    std::fs::write(cwd.join("tiny.toml"), tiny()).unwrap();
    let cases: [(&[&str], &str); 4] = [
        (
            &["run", "tiny.toml", "--dry-run", "--set", "gama=0.9"],
            "unknown hyperparameter `gama`; did you mean `gamma`?",
        ),
        (
            &[
                "train", "--method", "td3", "--env", "hoper", "--steps", "10",
            ],
            "unknown env `hoper`; did you mean `hopper`?",
        ),
        (
            &[
                "train", "--method", "savoo", "--env", "pendulum", "--steps", "10",
            ],
            "unknown method `savoo`; did you mean `savo`?",
        ),
        (
            &["export", "--table", "eval"],
            "a similar value exists: 'evals'",
        ),
    ];
    for (args, hint) in cases {
        let (ok, out) = savo(args, cwd);
        assert!(!ok && out.contains(hint), "{args:?}: {out}");
    }
}

#[test]
fn compare_finds_one_changed_number_between_two_runs() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    std::fs::write(cwd.join("tiny.toml"), tiny()).unwrap();
    for db in ["a.sqlite", "b.sqlite"] {
        let (ok, out) = savo(&["--db", db, "run", "tiny.toml", "--quiet"], cwd);
        assert!(ok, "{out}");
    }
    // The same jobs run twice give the same numbers, bit for bit (wall times aside).
    let (ok, out) = savo(&["--db", "a.sqlite", "compare", "b.sqlite"], cwd);
    assert!(
        ok && out.contains("4 job(s) done in both, 4 identical"),
        "{out}"
    );

    let changed: String = {
        let b = Connection::open(cwd.join("b.sqlite")).unwrap();
        b.execute(
            "UPDATE eval_metrics SET value = value * (1 + 1e-15)
             WHERE rowid = (SELECT MAX(rowid) FROM eval_metrics WHERE value != 0)",
            [],
        )
        .unwrap();
        b.query_row(
            "SELECT job_key FROM eval_metrics WHERE rowid = (SELECT MAX(rowid) FROM eval_metrics WHERE value != 0)",
            [],
            |r| r.get(0),
        )
        .unwrap()
    };
    let (ok, out) = savo(&["--db", "a.sqlite", "compare", "b.sqlite", "--json"], cwd);
    assert!(!ok, "a changed number must fail the comparison: {out}");
    let report: serde_json::Value =
        serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}"));
    assert_eq!(report["identical"], 3, "{out}");
    let differing = report["differing"].as_array().unwrap();
    assert!(
        differing.len() == 1 && differing[0].as_str().unwrap().starts_with(&changed),
        "{out}"
    );

    let (ok, out) = savo(&["--db", "a.sqlite", "compare", "none.sqlite"], cwd);
    assert!(!ok && out.contains("no database at none.sqlite"), "{out}");
}
