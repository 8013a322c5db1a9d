//! `run` and `train`: jobs run into the database, with their exit codes and end-of-run reports.

use super::list::statuses;
use super::report::render;
use super::{Db, Exec, Look, Select, pairs};
use crate::store::Status;
use crate::sweep::runner::CheckpointPolicy;
use crate::sweep::{self, RunOptions, RunReport};
use crate::train::JobSpec;
use anyhow::Result;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

#[derive(clap::Args)]
pub(super) struct RunArgs {
    pub(super) spec: PathBuf,
    #[command(flatten)]
    pub(super) select: Select,
    /// Print the jobs that would run, and run nothing.
    #[arg(long)]
    pub(super) dry_run: bool,
    #[command(flatten)]
    pub(super) exec: Exec,
    /// Render the sweep's figures into this folder afterwards.
    #[arg(long)]
    pub(super) report: Option<PathBuf>,
    #[command(flatten)]
    pub(super) look: Look,
}

pub(super) fn run_command(args: RunArgs, db: Db) -> Result<ExitCode> {
    let RunArgs {
        spec,
        select,
        dry_run,
        exec,
        report,
        look,
    } = args;
    // The report's methods are checked before any job runs, not after the sweep.
    look.options(&db.catalog)?;
    let sweep = select.load(&db.catalog, &spec)?;
    if dry_run {
        let statuses = statuses(&sweep, &db.db)?;
        let todo: Vec<&JobSpec> = sweep
            .jobs
            .iter()
            .filter(|j| statuses.get(&j.key()) != Some(&Status::Done))
            .collect();
        println!(
            "{}: {} of {} job(s) would run (dry run: nothing runs, nothing is written)",
            sweep.name,
            todo.len(),
            sweep.jobs.len()
        );
        for job in todo {
            println!(
                "  {}  {} {} seed {}",
                job.key(),
                job.method,
                job.env,
                job.seed
            );
        }
        return Ok(ExitCode::SUCCESS);
    }
    let outcome = sweep::run_sweep(&sweep, &run_options(&db, &exec)?)?;
    print_report(&sweep.name, &outcome);
    if let Some(out) = report {
        render(&db, Some(&sweep.name), &out, look)?;
    }
    Ok(exit_code(&outcome))
}

#[derive(clap::Args)]
pub(super) struct TrainArgs {
    #[arg(long)]
    pub(super) method: String,
    #[arg(long)]
    pub(super) env: String,
    #[arg(long, default_value_t = 0)]
    pub(super) seed: u64,
    /// Environment steps (sets total_steps).
    #[arg(long)]
    pub(super) steps: Option<u64>,
    /// Any hyperparameter, repeatable: --set critic_lr=1e-3 --set actor_hidden=[64,64].
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub(super) set: Vec<String>,
    #[command(flatten)]
    pub(super) exec: Exec,
}

pub(super) fn train_command(args: TrainArgs, db: Db) -> Result<ExitCode> {
    let TrainArgs {
        method,
        env,
        seed,
        steps,
        set,
        exec,
    } = args;
    let mut overrides = pairs(&set)?;
    if let Some(steps) = steps {
        overrides.insert("total_steps".into(), steps.into());
    }
    let job = JobSpec::resolve(&db.catalog, &method, &env, seed, &overrides)?;
    let outcome = sweep::run_jobs(
        &db.catalog,
        "train",
        std::slice::from_ref(&job),
        &run_options(&db, &exec)?,
        |job, rec| Ok(crate::train::train(job, exec.device, rec)?),
    )?;
    print_report("train", &outcome);
    if outcome.skipped == 1 {
        println!(
            "job {} was already done in {}; its curve:",
            job.key(),
            db.db.display()
        );
    }
    let curve = crate::store::Store::open(&db.db, &db.catalog)?.evals(&job.key())?;
    print!("{}", crate::sweep::status::Curve(&curve));
    Ok(exit_code(&outcome))
}

/// Run options, after checking that the device can be used at all. Ctrl-C or SIGTERM (as
/// Slurm sends before a time limit) stops the run cleanly; a second Ctrl-C quits at once.
pub(super) fn run_options(db: &Db, exec: &Exec) -> Result<RunOptions> {
    crate::nn::Compute::new(exec.device)?;
    let options = RunOptions {
        stop: stop_on_signals()?,
        jobs: exec
            .jobs
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        device: exec.device,
        progress: !exec.quiet,
        lease_seconds: exec.lease,
        checkpoints: CheckpointPolicy {
            every_steps: exec.checkpoint_every.filter(|n| *n > 0),
            every_minutes: Some(exec.checkpoint_minutes).filter(|m| *m > 0.0),
            keep: exec.keep_checkpoints,
        },
        ..RunOptions::new(&db.db)
    };
    Ok(options)
}

/// The flag Ctrl-C and SIGTERM raise, lowered for a new run. The handlers are registered once
/// per process: a program that runs several sweeps keeps one pair, so a stop in one run does
/// not make the next run's first Ctrl-C quit at once.
pub(super) fn stop_on_signals() -> Result<Arc<AtomicBool>> {
    static STOP: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    if let Some(stop) = STOP.get() {
        stop.store(false, Ordering::SeqCst);
        return Ok(stop.clone());
    }
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        // Registered first, so it sees the flag as the previous signal left it.
        signal_hook::flag::register_conditional_shutdown(signal, 130, stop.clone())?;
        signal_hook::flag::register(signal, stop.clone())?;
    }
    Ok(STOP.get_or_init(|| stop).clone())
}

/// A run's exit code (docs/guide/commands.md): 0 when every job is done, 1 when some failed (or
/// the run itself did), 3 when some were left to another live run, 130 when it was stopped.
pub(super) fn exit_code(report: &RunReport) -> ExitCode {
    if report.interrupted + report.not_started > 0 {
        ExitCode::from(130)
    } else if !report.failed.is_empty() {
        ExitCode::FAILURE
    } else if report.elsewhere > 0 {
        ExitCode::from(LEFT_TO_OTHERS)
    } else {
        ExitCode::SUCCESS
    }
}

/// The exit code of a run that left jobs to another live run.
pub const LEFT_TO_OTHERS: u8 = 3;

pub(super) fn print_report(sweep: &str, report: &RunReport) {
    println!(
        "{sweep}: {} job(s): {} already done, {} done now, {} failed",
        report.total,
        report.skipped,
        report.done,
        report.failed.len()
    );
    if report.resumed > 0 {
        println!("  {} job(s) resumed from their checkpoints", report.resumed);
    }
    if report.elsewhere > 0 {
        let lease = report.elsewhere_lease_left.map_or(String::new(), |s| {
            format!(
                "; were that run to have died, its lease runs out in at most {s:.0}s (run \
                 again then, or with a shorter --lease)"
            )
        });
        println!(
            "  {} job(s) are running in another live run and are left to it{lease}: the sweep \
             is not complete (exit code {LEFT_TO_OTHERS})",
            report.elsewhere
        );
    }
    for (key, error) in &report.failed {
        println!("  failed {key}: {error}");
    }
    if report.interrupted + report.not_started > 0 {
        println!(
            "  stopped on request: {} job(s) interrupted (each saved a checkpoint), {} not \
             started; they are pending, and the next run resumes them",
            report.interrupted, report.not_started
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::Cli;
    use clap::Parser;

    #[test]
    fn exit_codes_put_a_stop_before_failures_before_jobs_left_to_others() {
        let report = |f: fn(&mut RunReport)| {
            let mut r = RunReport::default();
            f(&mut r);
            exit_code(&r)
        };
        assert_eq!(report(|_| {}), ExitCode::SUCCESS);
        assert_eq!(report(|r| r.elsewhere = 1), ExitCode::from(LEFT_TO_OTHERS));
        let failed = |r: &mut RunReport| r.failed.push(("k".into(), "boom".into()));
        assert_eq!(report(failed), ExitCode::FAILURE);
        assert_eq!(
            report(|r| {
                r.failed.push(("k".into(), "boom".into()));
                r.not_started = 1;
            }),
            ExitCode::from(130)
        );
    }

    #[test]
    fn train_refuses_an_unknown_method_before_touching_the_database() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("r.sqlite");
        let cli = Cli::try_parse_from([
            "savo-sweep",
            "--db",
            db.to_str().unwrap(),
            "train",
            "--method",
            "sav0",
            "--env",
            "pendulum",
        ])
        .unwrap();
        let err = super::super::dispatch(cli, crate::catalog::Catalog::builtin())
            .unwrap_err()
            .to_string();
        assert!(err.contains("sav0") && err.contains("savo"), "{err}");
        assert!(!db.exists());
    }

    #[test]
    fn run_refuses_an_unknown_report_method_before_any_job_runs() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("r.sqlite");
        let spec = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/smoke.toml");
        let cli = Cli::try_parse_from([
            "savo-sweep",
            "--db",
            db.to_str().unwrap(),
            "run",
            spec.to_str().unwrap(),
            "--report",
            dir.path().join("figures").to_str().unwrap(),
            "--claimant",
            "savoo",
        ])
        .unwrap();
        let err = super::super::dispatch(cli, crate::catalog::Catalog::builtin())
            .unwrap_err()
            .to_string();
        assert!(err.contains("--claimant: unknown method `savoo`"), "{err}");
        assert!(!db.exists(), "no job ran");
    }
}
