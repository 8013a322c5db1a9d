//! `savo-sweep`, the command line, as a library function: the binary calls [`main`], and a
//! program that adds its own methods or tasks (`agent::register`, `env::register`) calls it
//! after them to get the whole command line with them in it (CONTRIBUTING.md).

mod catalog;
mod list;
mod report;
mod run;
mod slurm;
mod status;

pub use catalog::{BookRegion, book_regions, reference_pages};
pub use run::LEFT_TO_OTHERS;

use crate::agent::{PAPER_CLAIMANT, PAPER_REFERENCE};
use crate::bench::{self, BenchOptions};
use crate::config::parse_cli_value;
use crate::nn::DeviceKind;
use crate::report::formats::{Copies, Format};
use crate::report::{Band, ReportOptions, Roles};
use crate::store::DEFAULT_DB;
use crate::sweep::{self, Shard};
use anyhow::{Result, bail};
use clap::{Parser, Subcommand};
use serde_json::Map;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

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
    /// The method whose lead over each other method the verdicts and the probabilities of
    /// improvement test.
    #[arg(long, value_name = "METHOD", default_value = PAPER_CLAIMANT, value_parser = method_name)]
    claimant: String,
    /// The baseline of the final-returns table's `vs` column.
    #[arg(long, value_name = "METHOD", default_value = PAPER_REFERENCE, value_parser = method_name)]
    reference: String,
}

impl Look {
    fn options(&self) -> ReportOptions {
        ReportOptions {
            band: self.band,
            rliable_exact: self.rliable_exact,
            copies: Copies::of(&self.format),
            roles: Roles {
                claimant: self.claimant.clone(),
                reference: self.reference.clone(),
            },
        }
    }
}

/// A method of the registry, or an error that lists them.
fn method_name(name: &str) -> Result<String, String> {
    crate::agent::lookup(name)
        .map(|entry| entry.name.to_string())
        .map_err(|e| e.to_string())
}

#[derive(Subcommand)]
enum Command {
    /// Run every job of a sweep file that is not done yet.
    Run(run::RunArgs),
    /// Print the jobs a sweep file expands to, with key and status.
    List(list::ListArgs),
    /// Write a Slurm job array for a sweep (one shard and database per task) and the job that
    /// merges the shards and renders the figures after it; submit both with --submit.
    Slurm(slurm::SlurmArgs),
    /// Merge shard databases into one (idempotent; refuses job keys whose configs differ).
    Merge(slurm::MergeArgs),
    /// Count jobs by status and show the failures (exit code 1 when some failed).
    Status(status::StatusArgs),
    /// Render the paper's figures (SVG) and statistics tables from the database.
    Report(report::ReportArgs),
    /// Write results in tidy long form (CSV or JSON) for pandas, duckdb or a spreadsheet.
    Export(report::ExportArgs),
    /// Train one job without a sweep file (stored under the sweep name `train`).
    Train(run::TrainArgs),
    /// One job: its config, status, attempts and curve.
    Show(status::ShowArgs),
    /// Compare the done jobs of --db and another database by job key, every evaluation and
    /// metric value bit for bit (exit code 1 when one differs): a build's no-regression check.
    Compare(status::CompareArgs),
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
    /// line) into DIR, and the generated regions of the README and the book (the method
    /// tables, the methods' pages in the book's contents) under ROOT.
    Docs {
        #[arg(long, default_value = "docs/reference")]
        out: PathBuf,
        /// The checkout whose README.md and docs/ hold the generated regions.
        #[arg(long, value_name = "ROOT", default_value = ".")]
        root: PathBuf,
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
        /// Only these groups of rows (repeatable): roofline, updates, pendulum, mujoco, knn,
        /// methods, discrete, checkpoint, e2e, subnormals.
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
    #[cfg(all(unix, feature = "wgpu"))]
    quiet_headless_vulkan();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,mujoco=warn".into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(colour_logs())
        .init();
    exit_with(run(Cli::parse()))
}

/// On a machine without a desktop session (a server, CI), Mesa's Vulkan drivers look for a
/// Wayland display and print "XDG_RUNTIME_DIR is invalid or not set" several times per run;
/// a private empty folder in its place answers them quietly (there is no display either way).
#[cfg(all(unix, feature = "wgpu"))]
fn quiet_headless_vulkan() {
    use std::os::unix::fs::PermissionsExt;
    if std::env::var_os("XDG_RUNTIME_DIR").is_some() {
        return;
    }
    // SAFETY: getuid has no preconditions.
    let dir = std::env::temp_dir().join(format!("savo-runtime-{}", unsafe { libc::getuid() }));
    let private = std::fs::create_dir_all(&dir)
        .and_then(|()| std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)));
    if private.is_ok() {
        // SAFETY: called from `main` before any thread starts, so nothing reads the
        // environment meanwhile.
        unsafe { std::env::set_var("XDG_RUNTIME_DIR", dir) };
    }
}

/// Colours in the log only on a terminal, and never with `NO_COLOR` set (no-color.org): a log
/// written to a file or a pipe stays plain text.
fn colour_logs() -> bool {
    use std::io::IsTerminal;
    std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty())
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
        Command::Run(args) => run::run_command(args, db),
        Command::List(args) => list::list_command(args, db),
        Command::Slurm(args) => slurm::slurm_command(args, db),
        Command::Merge(args) => slurm::merge_command(args, db),
        Command::Status(args) => status::status_command(args, db),
        Command::Show(args) => status::show_command(args, db),
        Command::Compare(args) => status::compare_command(args, db),
        Command::Methods => catalog::methods_command(),
        Command::Envs => catalog::envs_command(),
        Command::Metrics { markdown } => catalog::metrics_command(markdown),
        Command::Docs { out, root } => catalog::docs_command(&out, &root),
        Command::Params { markdown } => catalog::params_command(markdown),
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
        Command::Report(args) => report::report_command(args, db),
        Command::Export(args) => report::export_command(args, db),
        Command::Train(args) => run::train_command(args, db),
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
