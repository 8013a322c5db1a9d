//! `savo-sweep`, the command line, as a library function: the binary calls [`main`], and a
//! program that adds its own methods or tasks (`agent::register`, `env::register`) calls it
//! after them to get the whole command line with them in it (CONTRIBUTING.md).

use crate::bench::{self, BenchOptions};
use crate::config::parse_cli_value;
use crate::nn::DeviceKind;
use crate::report::formats::{Copies, Format};
use crate::report::{Band, ReportOptions, export};
use crate::store::{DEFAULT_DB, Status, Store};
use crate::sweep::runner::CheckpointPolicy;
use crate::sweep::slurm::{self, SlurmOptions};
use crate::sweep::{self, RunOptions, RunReport, Shard};
use crate::train::JobSpec;
use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use serde_json::Map;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

#[derive(Parser)]
#[command(
    name = "savo-sweep",
    version,
    about = "Run SAVO experiment sweeps into SQLite and plot them"
)]
struct Cli {
    #[command(flatten)]
    db: Db,
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args, Clone)]
struct Db {
    /// Result database (SQLite), for every command.
    #[arg(long, global = true, env = "SAVO_DB", hide_env_values = true, default_value = DEFAULT_DB)]
    db: PathBuf,
}

/// Which jobs of a sweep file, and with what over them.
#[derive(clap::Args, Clone)]
struct Select {
    /// Only jobs matching every KEY=VALUE (method, env, seed or any hyperparameter), e.g.
    /// --filter method=savo,env=mine.
    #[arg(long, value_name = "KEY=VALUE,..")]
    filter: Option<String>,
    /// A hyperparameter over every job, repeatable: --set total_steps=1000.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Only shard I of N (every N-th job from the I-th, after --filter), as a Slurm array
    /// task runs it: --shard 0/4.
    #[arg(long, value_name = "I/N")]
    shard: Option<Shard>,
}

impl Select {
    fn load(&self, spec: &Path) -> Result<sweep::Sweep> {
        let mut sweep = sweep::load(spec)?.with_overrides(&pairs(&self.set)?)?;
        for w in &sweep.warnings {
            tracing::warn!("{w}");
        }
        if let Some(filter) = &self.filter {
            let items: Vec<String> = filter.split(',').map(str::to_string).collect();
            let filter: Vec<(String, serde_json::Value)> = pairs(&items)?.into_iter().collect();
            sweep = sweep.filtered(&filter)?;
        }
        Ok(match self.shard {
            Some(shard) => sweep.sharded(shard),
            None => sweep,
        })
    }

    /// The same selection as `run` arguments, shard aside (for the Slurm tasks).
    fn run_args(&self) -> Vec<String> {
        let mut args = Vec::new();
        if let Some(filter) = &self.filter {
            args.extend(["--filter".to_string(), filter.clone()]);
        }
        for set in &self.set {
            args.extend(["--set".to_string(), set.clone()]);
        }
        args
    }
}

/// KEY=VALUE items as a map, values parsed as JSON where they parse.
fn pairs(items: &[String]) -> Result<Map<String, serde_json::Value>> {
    let mut map = Map::new();
    for item in items {
        let Some((key, value)) = item.split_once('=') else {
            bail!("`{item}`: expected KEY=VALUE");
        };
        map.insert(key.trim().to_string(), parse_cli_value(value.trim()));
    }
    Ok(map)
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
    /// Each running job saves a checkpoint every this many env steps (beside the database, in
    /// DB.checkpoints/); a job claimed again resumes from it. Jobs also checkpoint when
    /// stopped by Ctrl-C or SIGTERM.
    #[arg(long, value_name = "STEPS")]
    checkpoint_every: Option<u64>,
    /// ... and every this many minutes of a job's wall time; 0 turns the timed ones off.
    #[arg(long, value_name = "MINUTES", default_value_t = 10.0)]
    checkpoint_minutes: f64,
    /// Keep the checkpoints of done jobs (removed by default).
    #[arg(long)]
    keep_checkpoints: bool,
}

#[derive(clap::Args, Clone)]
struct Look {
    /// The band around mean curves.
    #[arg(long, value_enum, default_value_t = Band::Ci)]
    band: Band,
    /// Bootstrap the statistics with rliable's own index stream (NumPy's MT19937 seeded 42),
    /// reproducing its confidence intervals; the default draws from the crate's generator.
    #[arg(long)]
    rliable_exact: bool,
    /// The figures' formats, comma-separated: SVG is always written (index.html shows it),
    /// PNG (at twice the size) and PDF (vector, fonts embedded) are copies of it.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "svg")]
    format: Vec<Format>,
}

impl Look {
    fn options(&self) -> ReportOptions {
        ReportOptions {
            band: self.band,
            rliable_exact: self.rliable_exact,
            copies: Copies::of(&self.format),
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Run every job of a sweep file that is not done yet.
    Run {
        spec: PathBuf,
        #[command(flatten)]
        select: Select,
        /// Print the jobs that would run, and run nothing.
        #[arg(long)]
        dry_run: bool,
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
        select: Select,
        /// One JSON object per job (key, status, method, env, seed, config).
        #[arg(long)]
        json: bool,
        /// Time each distinct job shape on this machine for this many seconds (one shape per
        /// core at a time) and store the rates in the database; `list` prices the sweep at the
        /// stored rates.
        #[arg(long, value_name = "SECONDS")]
        cost: Option<f64>,
    },
    /// Write a Slurm job array for a sweep (one shard and database per task) and the job that
    /// merges the shards and renders the figures after it; submit both with --submit.
    Slurm {
        spec: PathBuf,
        #[command(flatten)]
        select: Select,
        /// Array tasks (shards) [default: one per job, at most 64].
        #[arg(long)]
        array: Option<usize>,
        #[arg(long)]
        partition: Option<String>,
        /// Time limit per task (Slurm's format, e.g. 12:00:00); jobs stop cleanly 2 minutes
        /// before it and resume when the array is submitted again.
        #[arg(long)]
        time: Option<String>,
        /// Cores per task: each task runs this many jobs at once.
        #[arg(long, default_value_t = 1)]
        cpus_per_task: usize,
        /// Memory per task (Slurm's format, e.g. 8G).
        #[arg(long)]
        mem: Option<String>,
        /// Folder of the shards' databases and the tasks' logs.
        #[arg(long, default_value = "results/shards")]
        shards: PathBuf,
        /// Where the merge job renders the figures.
        #[arg(long, default_value = "figures")]
        report: PathBuf,
        /// Where the scripts go [default: the shards folder].
        #[arg(long)]
        scripts: Option<PathBuf>,
        /// Submit the array and the merge job with sbatch.
        #[arg(long)]
        submit: bool,
        /// With --submit: return only once the merge job has run.
        #[arg(long, requires = "submit")]
        wait: bool,
    },
    /// Merge shard databases into one (idempotent; refuses job keys whose configs differ).
    Merge {
        #[arg(required = true)]
        shards: Vec<PathBuf>,
        /// The database merged into [default: --db].
        #[arg(long)]
        into: Option<PathBuf>,
    },
    /// Count jobs by status and show the failures (exit code 1 when some failed).
    Status {
        /// Counts and failures as one JSON object.
        #[arg(long)]
        json: bool,
        /// Only this sweep's jobs.
        #[arg(long)]
        sweep: Option<String>,
    },
    /// Render the paper's figures (SVG) and statistics tables from the database.
    Report {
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
        exec: Exec,
    },
    /// One job: its config, status, attempts and curve.
    Show { key: String },
    /// The methods, with their own keys.
    Methods,
    /// The environments, with their own keys.
    Envs,
    /// Every metric a job stores: its unit, meaning and which jobs write it.
    Metrics {
        /// As a Markdown table (the book's metric reference).
        #[arg(long)]
        markdown: bool,
    },
    /// Every hyperparameter with its default, who reads it and what it means.
    Params {
        /// As a Markdown table (defaults with each task's own; the book's hyperparameter
        /// reference).
        #[arg(long)]
        markdown: bool,
    },
    /// Writes the book's generated reference pages (hyperparameters, metrics, the command
    /// line) into DIR.
    Docs {
        #[arg(long, default_value = "docs/reference")]
        out: PathBuf,
    },
    /// Shell completions for bash, zsh, fish, elvish or powershell.
    Completions { shell: clap_complete::Shell },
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
        /// Only these groups of rows (repeatable): updates, pendulum, mujoco, knn, methods,
        /// discrete, checkpoint, e2e.
        #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(bench::GROUPS))]
        only: Vec<String>,
    },
}

/// The command line on this process's arguments, logging to stderr.
pub fn main() -> ExitCode {
    // Output piped into `head` ends quietly, as other command-line tools do.
    // SAFETY: restoring a signal's default disposition before any thread starts.
    #[cfg(unix)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,mujoco=warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    exit_with(run(Cli::parse()))
}

/// The command line on `args` (the first is the program's name), in this process: what a
/// test of a program built on the crate runs.
pub fn run_args<I, T>(args: I) -> ExitCode
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    match Cli::try_parse_from(args) {
        Ok(cli) => exit_with(run(cli)),
        Err(e) => {
            // Help and version are not errors (clap's own exit codes: 0, or 2 for misuse).
            let _ = e.print();
            ExitCode::from(u8::try_from(e.exit_code()).unwrap_or(2))
        }
    }
}

fn exit_with(result: Result<ExitCode>) -> ExitCode {
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<ExitCode> {
    let db = cli.db;
    match cli.command {
        Command::Run {
            spec,
            select,
            dry_run,
            exec,
            report,
            look,
        } => {
            let sweep = select.load(&spec)?;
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
                render(&db.db, Some(&sweep.name), &out, look)?;
            }
            Ok(exit_code(&outcome))
        }
        Command::List {
            spec,
            select,
            json,
            cost,
        } => {
            let sweep = select.load(&spec)?;
            list(&sweep, &db.db, json)?;
            if !json {
                print_cost(&sweep, &db.db, cost)?;
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Slurm {
            spec,
            select,
            array,
            partition,
            time,
            cpus_per_task,
            mem,
            shards,
            report,
            scripts,
            submit,
            wait,
        } => {
            let sweep = select.load(&spec)?;
            if select.shard.is_some() {
                bail!("--shard is for `run`: each array task gets its own");
            }
            let array = array.unwrap_or(sweep.jobs.len().clamp(1, 64));
            if array == 0 || cpus_per_task == 0 {
                bail!("--array and --cpus-per-task must be at least 1");
            }
            let workdir = std::env::current_dir()?;
            let options = SlurmOptions {
                array,
                partition,
                time,
                cpus_per_task,
                mem,
                shards: shards.clone(),
                into: db.db.clone(),
                report: Some(report),
                run_args: select.run_args(),
            };
            let text = slurm::scripts(
                &spec,
                &sweep.name,
                &options,
                &std::env::current_exe()?,
                &workdir,
            );
            if let Some(warning) = slurm::portability_warning(&slurm::cpu_specific_features()) {
                eprintln!("{warning}");
            }
            let folder = scripts.unwrap_or(shards);
            let (array_script, merge_script) = slurm::write(&text, &sweep.name, &options, &folder)?;
            println!(
                "{}: {} job(s) in {array} array task(s); wrote {} and {}",
                sweep.name,
                sweep.jobs.len(),
                array_script.display(),
                merge_script.display()
            );
            if submit {
                let (array_id, merge_id) = slurm::submit(&array_script, &merge_script, wait)?;
                println!("submitted array {array_id} and merge {merge_id} (after the array)");
            } else {
                println!(
                    "submit: sbatch {} && sbatch --dependency=afterany:<array id> {}",
                    array_script.display(),
                    merge_script.display()
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Merge { shards, into } => {
            let into = into.unwrap_or(db.db);
            let mut store = Store::open(&into)?;
            // A shard whose task never started is named at the end; the others still merge.
            let (present, missing): (Vec<&PathBuf>, Vec<&PathBuf>) =
                shards.iter().partition(|s| s.exists());
            for shard in present {
                let r = store.merge(shard)?;
                println!(
                    "{}: {} job(s): {} done, {} failed, {} pending copied; {} unchanged",
                    shard.display(),
                    r.jobs,
                    r.done,
                    r.failed,
                    r.pending,
                    r.unchanged
                );
            }
            println!(
                "merged {} shard(s) into {}",
                shards.len() - missing.len(),
                into.display()
            );
            if !missing.is_empty() {
                let names: Vec<String> = missing.iter().map(|m| m.display().to_string()).collect();
                bail!("no database at {}", names.join(", "));
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Status { json, sweep } => status(&db.db, sweep.as_deref(), json),
        Command::Show { key } => show(&db.db, &key),
        Command::Methods => {
            for m in crate::agent::entries() {
                let tasks = if m.discrete {
                    "all tasks"
                } else {
                    "continuous tasks"
                };
                println!("{:<14} {} ({tasks})", m.name, m.summary);
                if !m.key_names().is_empty() {
                    println!("{:<14}   keys: {}", "", m.key_names().join(", "));
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Envs => {
            for e in crate::env::registry() {
                let kind = if e.discrete { "discrete" } else { "continuous" };
                println!("{:<28} {kind:<10} {}", e.name, e.summary);
                if !e.key_names().is_empty() {
                    println!("{:<28}   keys: {}", "", e.key_names().join(", "));
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Metrics { markdown } => {
            if markdown {
                print!("{}", crate::metrics::markdown());
                return Ok(ExitCode::SUCCESS);
            }
            for m in crate::metrics::REGISTRY {
                println!(
                    "{:<26} {:<16} written by: {}",
                    m.display_name(),
                    m.unit,
                    m.writers
                );
                println!("{:<26} {}", "", m.meaning);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Docs { out } => {
            std::fs::create_dir_all(&out)
                .with_context(|| format!("cannot create {}", out.display()))?;
            for (name, page) in reference_pages() {
                let path = out.join(name);
                std::fs::write(&path, page)
                    .with_context(|| format!("cannot write {}", path.display()))?;
                println!("wrote {}", path.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Params { markdown } => {
            if markdown {
                print!("{}", params_markdown());
                return Ok(ExitCode::SUCCESS);
            }
            for (key, default) in crate::config::TrainConfig::default_map() {
                let owners: Vec<&str> = crate::agent::entries()
                    .into_iter()
                    .filter(|m| m.key_names().contains(&key.as_str()))
                    .map(|m| m.name)
                    .chain(
                        crate::env::registry()
                            .filter(|e| e.key_names().contains(&key.as_str()))
                            .map(|e| e.name),
                    )
                    .collect();
                let read_by = if owners.is_empty() {
                    "every job".to_string()
                } else {
                    owners.join(", ")
                };
                println!("{key:<26} {:<22} read by: {read_by}", default.to_string());
                if let Some(meaning) = crate::config::meaning(&key) {
                    println!("{:<26} {meaning}", "");
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Completions { shell } => {
            use clap::CommandFactory;
            clap_complete::generate(
                shell,
                &mut Cli::command(),
                "savo-sweep",
                &mut std::io::stdout(),
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Report { out, sweep, look } => {
            render(&db.db, sweep.as_deref(), &out, look)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Export {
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
            exec,
        } => {
            let mut overrides = pairs(&set)?;
            if let Some(steps) = steps {
                overrides.insert("total_steps".into(), steps.into());
            }
            let job = JobSpec::resolve(&method, &env, seed, &overrides)?;
            let outcome = sweep::run_jobs(
                "train",
                std::slice::from_ref(&job),
                &run_options(&db, &exec)?,
                |job, rec| crate::train::train(job, exec.device, rec),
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

/// Run options, after checking that the device can be used at all. Ctrl-C or SIGTERM (as
/// Slurm sends before a time limit) stops the run cleanly; a second Ctrl-C quits at once.
fn run_options(db: &Db, exec: &Exec) -> Result<RunOptions> {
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
fn stop_on_signals() -> Result<Arc<AtomicBool>> {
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
fn exit_code(report: &RunReport) -> ExitCode {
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

fn print_report(sweep: &str, report: &RunReport) {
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

fn render(db: &Path, sweep: Option<&str>, out: &Path, look: Look) -> Result<()> {
    let figures = crate::report::render(db, sweep, out, &look.options())?;
    for path in &figures.written {
        println!("wrote {}", path.display());
    }
    for skipped in &figures.skipped {
        println!("skipped {skipped}");
    }
    Ok(())
}

/// The sweep's estimated cost at this machine's rates: timed now for `seconds` per shape (and
/// stored), or read from the database's earlier timings.
fn print_cost(sweep: &crate::sweep::Sweep, db: &Path, seconds: Option<f64>) -> Result<()> {
    use crate::sweep::cost;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let host = crate::sweep::holder::host_name();
    let (rates, timed) = match seconds {
        Some(seconds) => {
            let rates = cost::measure_all(&sweep.jobs, seconds, cores)?;
            Store::open(db)?.save_cost_rates(&host, &rates)?;
            (rates, format!("timed now for {seconds} s each"))
        }
        None if db.exists() => {
            let (rates, oldest) = Store::open(db)?.cost_rates(&host)?;
            let when = oldest.map_or(String::new(), |t| {
                format!(" since {}", t.get(..10).unwrap_or(&t))
            });
            (rates, format!("rates timed on {host}{when}"))
        }
        None => (Default::default(), String::new()),
    };
    let estimate = match cost::estimate(&sweep.jobs, &rates) {
        Ok(estimate) => estimate,
        Err(missing) => {
            println!(
                "{}: {} job(s); {missing} job shape(s) not timed on this machine yet: \
                 `list {} --cost 1` times them and prints the cost",
                sweep.name,
                sweep.jobs.len(),
                sweep.file.display()
            );
            return Ok(());
        }
    };
    let mut by_method: Vec<(&str, f64)> = Vec::new();
    for (job, s) in sweep.jobs.iter().zip(&estimate.job_seconds) {
        match by_method.iter_mut().find(|(m, _)| *m == job.method) {
            Some((_, total)) => *total += s,
            None => by_method.push((&job.method, *s)),
        }
    }
    let hours = estimate.core_hours();
    println!(
        "{}: {} job(s), estimated {} ({} on this machine's {cores} cores; {} job shapes, {timed}; \
         evaluations priced at full-length episodes)",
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

/// The stored status of `sweep`'s jobs (none when there is no database yet).
fn statuses(
    sweep: &crate::sweep::Sweep,
    db: &Path,
) -> Result<std::collections::HashMap<String, Status>> {
    let keys: Vec<String> = sweep.jobs.iter().map(JobSpec::key).collect();
    Ok(if db.exists() {
        Store::open(db)?.statuses(&keys)?
    } else {
        Default::default()
    })
}

fn list(sweep: &crate::sweep::Sweep, db: &Path, json: bool) -> Result<()> {
    let mut out = std::io::stdout().lock();
    let keys: Vec<String> = sweep.jobs.iter().map(JobSpec::key).collect();
    let statuses = statuses(sweep, db)?;
    if json {
        for (job, key) in sweep.jobs.iter().zip(&keys) {
            let status = statuses.get(key).map_or("new", |s: &Status| s.as_str());
            let row = serde_json::json!({
                "job_key": key, "status": status, "method": job.method, "env": job.env,
                "seed": job.seed, "config": job.config.to_map(),
            });
            writeln!(out, "{row}")?;
        }
        return Ok(());
    }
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

fn status(db: &Path, sweep: Option<&str>, json: bool) -> Result<ExitCode> {
    if !db.exists() {
        bail!("no database at {}", db.display());
    }
    let store = Store::open(db)?;
    let counts = store.summary(sweep)?;
    let failures = store.failures(sweep)?;
    let running = store.running(sweep)?;
    let total: i64 = counts.iter().map(|(_, n)| n).sum();
    // The env step each running job would resume from, were its run to die now.
    let checkpoints = crate::checkpoint::dir_of(db);
    // Pending jobs that the next run resumes rather than starts.
    let resumable = {
        let keys = crate::checkpoint::keys_in(&checkpoints);
        let statuses = store.statuses(&keys)?;
        keys.iter()
            .filter(|k| statuses.get(*k) == Some(&crate::store::Status::Pending))
            .count()
    };
    let saved_at = |key: &str| {
        crate::checkpoint::Checkpoint::step_of(&crate::checkpoint::path_of(&checkpoints, key), key)
            .ok()
            .flatten()
    };
    if json {
        let row = serde_json::json!({
            "database": db.display().to_string(),
            "sweep": sweep,
            "total": total,
            "counts": counts.iter().cloned().collect::<std::collections::BTreeMap<String, i64>>(),
            "pending_with_checkpoint": resumable,
            "running": running.iter().map(|job| {
                let mut row = serde_json::to_value(job).expect("serializes");
                row["eta_seconds"] = serde_json::json!(job.eta_seconds());
                row["holder_gone"] = serde_json::json!(crate::sweep::holder::gone(&job.worker));
                row["checkpoint_step"] = serde_json::json!(saved_at(&job.job_key));
                row
            }).collect::<Vec<_>>(),
            "failed": failures.iter().map(|(key, method, env, error)| serde_json::json!({
                "job_key": key, "method": method, "env": env, "error": error,
            })).collect::<Vec<_>>(),
        });
        println!("{row}");
    } else {
        println!("{}: {total} job(s)", db.display());
        for (status, n) in &counts {
            println!("  {status:<8} {n}");
        }
        if resumable > 0 {
            println!("  {resumable} pending job(s) resume from their checkpoints");
        }
        for job in &running {
            let eta = match crate::sweep::holder::gone(&job.worker) {
                Some(why) => format!("holder gone ({why}): the next run claims it at once"),
                None => job
                    .eta_seconds()
                    .map_or("eta -".into(), |s| format!("eta {}", clock(s))),
            };
            let beat = job
                .heartbeat_age_seconds
                .map_or(String::new(), |s| format!(", heartbeat {s:.0}s ago"));
            let saved = saved_at(&job.job_key)
                .map_or(String::new(), |s| format!(", checkpoint at step {s}"));
            println!(
                "  running {} {} {} seed {}: step {}/{} ({:.0}%), {} elapsed, {eta}{beat}{saved} ({})",
                job.job_key,
                job.method,
                job.env,
                job.seed,
                job.step,
                job.total_steps,
                100.0 * job.step as f64 / job.total_steps.max(1) as f64,
                clock(job.elapsed_seconds),
                job.worker
            );
        }
        for (key, method, env, error) in &failures {
            println!("  failed {key} ({method} on {env}): {error}");
        }
    }
    Ok(if failures.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn show(db: &Path, key: &str) -> Result<ExitCode> {
    if !db.exists() {
        bail!("no database at {}", db.display());
    }
    let store = Store::open(db)?;
    let conn = store.connection();
    let row = conn.query_row(
        "SELECT method, env, seed, status, config, COALESCE(error, ''), attempts,
                COALESCE(wall_seconds, 0), COALESCE(worker, '')
         FROM jobs WHERE job_key = ?1",
        [key],
        |r| {
            Ok((
                r.get::<_, String>(0)?,
                r.get::<_, String>(1)?,
                r.get::<_, i64>(2)?,
                r.get::<_, String>(3)?,
                r.get::<_, String>(4)?,
                r.get::<_, String>(5)?,
                r.get::<_, i64>(6)?,
                r.get::<_, f64>(7)?,
                r.get::<_, String>(8)?,
            ))
        },
    );
    let (method, env, seed, status, config, error, attempts, wall, worker) = match row {
        Ok(row) => row,
        Err(rusqlite::Error::QueryReturnedNoRows) => {
            bail!(
                "no job `{key}` in {} (savo-sweep list SPEC shows keys)",
                db.display()
            )
        }
        Err(e) => return Err(e.into()),
    };
    println!(
        "job {key}: {method} on {env}, seed {seed}, {status} (attempts: {attempts}, {wall:.1} s)"
    );
    if !worker.is_empty() {
        println!("worker: {worker}");
    }
    if !error.is_empty() {
        println!("error: {error}");
    }
    let config: serde_json::Value = serde_json::from_str(&config)?;
    println!("config: {config}");
    print_curve(db, key)?;
    Ok(ExitCode::SUCCESS)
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

/// Seconds as h:mm:ss.
fn clock(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

/// The hyperparameter reference's table: each key, its default (and the tasks whose own defaults
/// differ) and its meaning, from its declaration.
/// The book's generated reference pages: file name and text. A test fails when the committed
/// pages under `docs/reference/` differ (run `savo-sweep docs` to regenerate them).
pub fn reference_pages() -> Vec<(&'static str, String)> {
    let page = |title: &str, intro: &str, table: String| {
        format!(
            "# {title}\n\n<!-- Generated by `savo-sweep docs`: edit the declarations, not this page. -->\n\n{intro}\n\n{table}"
        )
    };
    vec![
        (
            "hyperparameters.md",
            page(
                "Hyperparameters",
                "Every key a sweep file, `--set` or the database's `config` column speaks, with its \
                 default (and the tasks whose own defaults differ) and its meaning. Run keys, the \
                 TD3 base and the keys several methods share are declared in `src/config.rs`; a \
                 method's or a task's own keys in its file.",
                params_markdown(),
            ),
        ),
        (
            "cli.md",
            page(
                "The command line",
                "`savo-sweep --help` and each subcommand's `--help`, as the program prints them. \
                 [The command-line guide](../guide/commands.md) says what they do together.",
                cli_markdown(),
            ),
        ),
        (
            "metrics.md",
            page(
                "Metrics",
                "Every name a job stores in `eval_metrics`, declared once in `src/metrics.rs`. \
                 Task metrics are per-step averages over an evaluation episode (`success`: per \
                 episode), then averaged over the evaluation's episodes.",
                crate::metrics::markdown(),
            ),
        ),
    ]
}

/// Every subcommand's `--help`, each under its own heading.
fn cli_markdown() -> String {
    use clap::CommandFactory;
    let mut top = Cli::command().term_width(100);
    // Built, the subcommands carry the binary's name in their usage lines.
    top.build();
    let mut out = format!("```text\n{}```\n", top.render_long_help());
    for sub in top.get_subcommands_mut() {
        let name = sub.get_name().to_string();
        if name == "help" {
            continue;
        }
        let help = sub.clone().term_width(100).render_long_help().to_string();
        out.push_str(&format!("\n## `savo-sweep {name}`\n\n```text\n{help}```\n"));
    }
    out
}

fn params_markdown() -> String {
    let defaults = crate::config::TrainConfig::default_map();
    let show = |v: &serde_json::Value| match v {
        serde_json::Value::String(s) => format!("`\"{s}\"`"),
        serde_json::Value::Array(items) => format!(
            "[{}]",
            items
                .iter()
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
        other => other.to_string(),
    };
    // A key's default, and the tasks whose own defaults differ, grouped by value.
    let default_of = |key: &str| {
        let default = &defaults[key];
        let mut own: Vec<(String, Vec<&str>)> = Vec::new();
        for env in crate::env::registry() {
            let own_default = (env.defaults)().into_iter().find(|(k, _)| *k == key);
            if let Some((_, v)) = own_default.filter(|(_, v)| v != default) {
                let v = show(&v);
                match own.iter_mut().find(|(value, _)| *value == v) {
                    Some((_, envs)) => envs.push(env.name),
                    None => own.push((v, vec![env.name])),
                }
            }
        }
        let own: Vec<String> = own
            .into_iter()
            .map(|(v, envs)| format!("{} {v}", envs.join(", ")))
            .collect();
        if own.is_empty() {
            show(default)
        } else {
            format!("{} ({})", show(default), own.join("; "))
        }
    };
    let mut out = String::from("| key | default | meaning |\n|---|---|---|\n");
    for key in crate::config::all_keys() {
        out.push_str(&format!(
            "| `{}` | {} | {} |\n",
            key.name,
            default_of(key.name),
            key.meaning
        ));
    }
    out
}
