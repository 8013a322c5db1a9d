//! `savo-sweep`: the command line over the savo library.

use anyhow::{Result, bail};
use clap::{Parser, Subcommand};
use savo::bench::{self, BenchOptions};
use savo::config::parse_cli_value;
use savo::nn::DeviceKind;
use savo::report::{Band, ReportOptions, export};
use savo::store::{DEFAULT_DB, Status, Store};
use savo::sweep::{self, RunOptions, RunReport};
use savo::train::JobSpec;
use serde_json::Map;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "savo-sweep",
    version,
    about = "Run SAVO experiment sweeps into SQLite and plot them"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args, Clone)]
struct Db {
    /// Result database (SQLite).
    #[arg(long, default_value = DEFAULT_DB)]
    db: PathBuf,
}

#[derive(clap::Args, Clone)]
struct Exec {
    /// Jobs run at once, each on one thread [default: one per core].
    #[arg(long)]
    jobs: Option<usize>,
    /// Compute backend for the networks.
    #[arg(long, value_enum, default_value_t = DeviceKind::Flex)]
    device: DeviceKind,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Seconds after which a running job whose run stopped renewing its heartbeat is taken
    /// over by another run (several runs may work on one database).
    #[arg(long, value_name = "SECONDS", default_value_t = sweep::runner::DEFAULT_LEASE_SECONDS)]
    lease: f64,
}

#[derive(clap::Args, Clone, Copy)]
struct Look {
    /// The band around mean curves.
    #[arg(long, value_enum, default_value_t = Band::Ci)]
    band: Band,
    /// Bootstrap the statistics with rliable's own index stream (NumPy's MT19937 seeded 42),
    /// reproducing its confidence intervals; the default draws from the crate's generator.
    #[arg(long)]
    rliable_exact: bool,
}

impl Look {
    fn options(self) -> ReportOptions {
        ReportOptions {
            band: self.band,
            rliable_exact: self.rliable_exact,
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Run every job of a sweep file that is not done yet.
    Run {
        spec: PathBuf,
        #[command(flatten)]
        db: Db,
        #[command(flatten)]
        exec: Exec,
        /// Render the sweep's figures into this folder afterwards.
        #[arg(long)]
        report: Option<PathBuf>,
        #[command(flatten)]
        look: Look,
    },
    /// Print the jobs a sweep file expands to, with key and status.
    List {
        spec: PathBuf,
        #[command(flatten)]
        db: Db,
        /// Also estimate the sweep's cost in core-hours: each distinct job shape is timed on
        /// this machine for this many seconds (one shape per core at a time).
        #[arg(long, value_name = "SECONDS")]
        cost: Option<f64>,
    },
    /// Count jobs by status and show the failures.
    Status {
        #[command(flatten)]
        db: Db,
        /// Only this sweep's jobs.
        #[arg(long)]
        sweep: Option<String>,
    },
    /// Render the paper's figures (SVG) and statistics tables from the database.
    Report {
        #[command(flatten)]
        db: Db,
        #[arg(long, default_value = "figures")]
        out: PathBuf,
        /// Only this sweep's jobs.
        #[arg(long)]
        sweep: Option<String>,
        #[command(flatten)]
        look: Look,
    },
    /// Write results in tidy long form (CSV or JSON) for pandas, duckdb or a spreadsheet.
    Export {
        #[command(flatten)]
        db: Db,
        /// Only this sweep's jobs.
        #[arg(long)]
        sweep: Option<String>,
        #[arg(long, value_enum, default_value_t = export::Table::Evals)]
        table: export::Table,
        #[arg(long, value_enum, default_value_t = export::Format::Csv)]
        format: export::Format,
        /// Write here instead of standard output.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Train one job without a sweep file (stored under the sweep name `train`).
    Train {
        #[arg(long)]
        method: String,
        #[arg(long)]
        env: String,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Environment steps (sets total_steps).
        #[arg(long)]
        steps: Option<u64>,
        /// Any hyperparameter, repeatable: --set critic_lr=1e-3 --set actor_hidden=[64,64].
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        #[command(flatten)]
        db: Db,
        #[command(flatten)]
        exec: Exec,
    },
    /// Measure training throughput (single thread) against the targets.
    Bench {
        /// Seconds per measurement.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Repeats per measurement (the median is printed).
        #[arg(long, default_value_t = 3)]
        repeats: usize,
        #[arg(long, value_enum, default_value_t = DeviceKind::Flex)]
        device: DeviceKind,
        /// Only these groups of rows (repeatable): updates, pendulum, mujoco, knn, methods, discrete.
        #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(bench::GROUPS))]
        only: Vec<String>,
    },
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,mujoco=warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Run {
            spec,
            db,
            exec,
            report,
            look,
        } => {
            let sweep = sweep::load(&spec)?;
            for w in &sweep.warnings {
                tracing::warn!("{w}");
            }
            let outcome = sweep::run_sweep(&sweep, &run_options(&db, &exec)?)?;
            print_report(&sweep.name, &outcome);
            if let Some(out) = report {
                render(&db.db, Some(&sweep.name), &out, look)?;
            }
            Ok(exit_code(&outcome))
        }
        Command::List { spec, db, cost } => {
            let sweep = sweep::load(&spec)?;
            if let Err(e) = list(&sweep, &db.db) {
                return quiet_on_broken_pipe(e);
            }
            if let Some(seconds) = cost {
                print_cost(&sweep, seconds)?;
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Status { db, sweep } => {
            status(&db.db, sweep.as_deref())?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Report {
            db,
            out,
            sweep,
            look,
        } => {
            render(&db.db, sweep.as_deref(), &out, look)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Export {
            db,
            sweep,
            table,
            format,
            out,
        } => {
            if !db.db.exists() {
                bail!("no database at {}", db.db.display());
            }
            let store = Store::open(&db.db)?;
            match out {
                Some(path) => {
                    let mut file = std::io::BufWriter::new(std::fs::File::create(&path)?);
                    export::export(&store, sweep.as_deref(), table, format, &mut file)?;
                    file.flush()?;
                }
                None => {
                    let mut stdout = std::io::stdout().lock();
                    export::export(&store, sweep.as_deref(), table, format, &mut stdout)?;
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Train {
            method,
            env,
            seed,
            steps,
            set,
            db,
            exec,
        } => {
            let mut overrides = Map::new();
            if let Some(steps) = steps {
                overrides.insert("total_steps".into(), steps.into());
            }
            for item in &set {
                let Some((key, value)) = item.split_once('=') else {
                    bail!("--set {item}: expected KEY=VALUE");
                };
                overrides.insert(key.trim().to_string(), parse_cli_value(value.trim()));
            }
            let job = JobSpec::resolve(&method, &env, seed, &overrides)?;
            let outcome = sweep::run_jobs(
                "train",
                std::slice::from_ref(&job),
                &run_options(&db, &exec)?,
                |job, rec| savo::train::train(job, exec.device, rec),
            )?;
            print_report("train", &outcome);
            if outcome.skipped == 1 {
                println!(
                    "job {} was already done in {}; its curve:",
                    job.key(),
                    db.db.display()
                );
            }
            print_curve(&db.db, &job.key())?;
            Ok(exit_code(&outcome))
        }
        Command::Bench {
            seconds,
            repeats,
            device,
            only,
        } => {
            println!(
                "savo bench: single thread, median of {repeats} x {seconds}s, device {device}"
            );
            bench::run(&BenchOptions {
                seconds,
                repeats,
                device,
                only,
            })?;
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// Run options, after checking that the device can be used at all.
fn run_options(db: &Db, exec: &Exec) -> Result<RunOptions> {
    savo::nn::Compute::new(exec.device).map_err(anyhow::Error::msg)?;
    Ok(RunOptions {
        db: db.db.clone(),
        jobs: exec
            .jobs
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        device: exec.device,
        progress: !exec.quiet,
        lease_seconds: exec.lease,
    })
}

fn exit_code(report: &RunReport) -> ExitCode {
    if report.failed.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

fn print_report(sweep: &str, report: &RunReport) {
    println!(
        "{sweep}: {} job(s): {} already done, {} done now, {} failed",
        report.total,
        report.skipped,
        report.done,
        report.failed.len()
    );
    if report.elsewhere > 0 {
        println!(
            "  {} job(s) were running in another live run and are left to it",
            report.elsewhere
        );
    }
    for (key, error) in &report.failed {
        println!("  failed {key}: {error}");
    }
}

fn render(db: &Path, sweep: Option<&str>, out: &Path, look: Look) -> Result<()> {
    let figures = savo::report::render(db, sweep, out, &look.options())?;
    for path in &figures.written {
        println!("wrote {}", path.display());
    }
    for skipped in &figures.skipped {
        println!("skipped {skipped}");
    }
    Ok(())
}

/// A closed pipe (`list | head`) ends the listing quietly; other errors are errors.
fn quiet_on_broken_pipe(e: anyhow::Error) -> Result<ExitCode> {
    match e.downcast_ref::<std::io::Error>() {
        Some(io) if io.kind() == std::io::ErrorKind::BrokenPipe => Ok(ExitCode::SUCCESS),
        _ => Err(e),
    }
}

fn print_cost(sweep: &savo::sweep::Sweep, seconds: f64) -> Result<()> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let estimate = savo::sweep::cost::estimate(&sweep.jobs, seconds, cores)?;
    let mut by_method: Vec<(&str, f64)> = Vec::new();
    for (job, s) in sweep.jobs.iter().zip(&estimate.job_seconds) {
        match by_method.iter_mut().find(|(m, _)| *m == job.method) {
            Some((_, total)) => *total += s,
            None => by_method.push((&job.method, *s)),
        }
    }
    let hours = estimate.core_hours();
    println!(
        "{}: {} job(s), estimated {} ({} on this machine's {cores} cores; {} job shapes timed \
         for {seconds} s each, evaluations priced at full-length episodes)",
        sweep.name,
        sweep.jobs.len(),
        duration(hours, "core-"),
        duration(hours / cores as f64, ""),
        estimate.shapes
    );
    for (method, s) in by_method {
        println!("  {method:<14} {:>12}", duration(s / 3600.0, "core-"));
    }
    Ok(())
}

/// Hours as "N.N {unit}hours", or minutes below one hour.
fn duration(hours: f64, unit: &str) -> String {
    if hours >= 1.0 {
        format!("{hours:.1} {unit}hours")
    } else {
        format!("{:.1} {unit}minutes", hours * 60.0)
    }
}

fn list(sweep: &savo::sweep::Sweep, db: &Path) -> Result<()> {
    let mut out = std::io::stdout().lock();
    let keys: Vec<String> = sweep.jobs.iter().map(JobSpec::key).collect();
    let statuses = if db.exists() {
        Store::open(db)?.statuses(&keys)?
    } else {
        Default::default()
    };
    let defaults: Vec<Map<String, serde_json::Value>> =
        sweep.jobs.iter().map(|j| j.config.to_map()).collect();
    let varying: Vec<&String> = defaults[0]
        .keys()
        .filter(|k| {
            defaults
                .iter()
                .any(|m| m[k.as_str()] != defaults[0][k.as_str()])
        })
        .collect();
    writeln!(out, "{}: {} job(s)", sweep.name, sweep.jobs.len())?;
    writeln!(
        out,
        "{:<16}  {:<8}  {:<12}  {:<12}  {:>4}  settings",
        "job_key", "status", "method", "env", "seed"
    )?;
    for (job, key) in sweep.jobs.iter().zip(&keys) {
        let status = statuses.get(key).map_or("new", |s: &Status| s.as_str());
        let config = job.config.to_map();
        let settings: Vec<String> = varying
            .iter()
            .map(|k| format!("{k}={}", config[k.as_str()]))
            .collect();
        writeln!(
            out,
            "{key:<16}  {status:<8}  {:<12}  {:<12}  {:>4}  {}",
            job.method,
            job.env,
            job.seed,
            settings.join(" ")
        )?;
    }
    Ok(())
}

fn status(db: &Path, sweep: Option<&str>) -> Result<()> {
    if !db.exists() {
        bail!("no database at {}", db.display());
    }
    let store = Store::open(db)?;
    let counts = store.summary(sweep)?;
    let total: i64 = counts.iter().map(|(_, n)| n).sum();
    println!("{}: {total} job(s)", db.display());
    for (status, n) in &counts {
        println!("  {status:<8} {n}");
    }
    for (key, method, env, error) in store.failures(sweep)? {
        println!("  failed {key} ({method} on {env}): {error}");
    }
    Ok(())
}

fn print_curve(db: &Path, key: &str) -> Result<()> {
    let store = Store::open(db)?;
    let mut stmt = store.connection().prepare(
        "SELECT step, return_mean, return_std FROM evals WHERE job_key = ?1 ORDER BY step",
    )?;
    let rows = stmt.query_map([key], |r| {
        Ok((
            r.get::<_, i64>(0)?,
            r.get::<_, f64>(1)?,
            r.get::<_, f64>(2)?,
        ))
    })?;
    println!("{:>10}  {:>12}  {:>10}", "step", "return", "std");
    for row in rows {
        let (step, mean, std) = row?;
        println!("{step:>10}  {mean:>12.2}  {std:>10.2}");
    }
    Ok(())
}
