//! `savo-sweep`, the command line, as a library function: the binary calls [`main`], and a
//! program that adds its own methods or tasks (`agent::register`, `env::register`) calls it
//! after them to get the whole command line with them in it (CONTRIBUTING.md).

mod list;
mod report;
mod run;
mod slurm;
mod status;

pub use run::LEFT_TO_OTHERS;

use crate::bench::{self, BenchOptions};
use crate::config::parse_cli_value;
use crate::nn::DeviceKind;
use crate::report::formats::{Copies, Format};
use crate::report::{Band, ReportOptions};
use crate::store::DEFAULT_DB;
use crate::sweep::{self, Shard};
use anyhow::{Context, Result, bail};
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
            let metrics = crate::catalog::metrics();
            if markdown {
                print!("{}", crate::metrics::markdown(&metrics));
                return Ok(ExitCode::SUCCESS);
            }
            for (m, writers) in &metrics {
                println!(
                    "{:<26} {:<16} written by: {}",
                    m.display_name(),
                    m.unit,
                    writers
                );
                println!("{:<26} {}", "", m.meaning);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Docs { out, root } => {
            std::fs::create_dir_all(&out)
                .with_context(|| format!("cannot create {}", out.display()))?;
            for (name, page) in reference_pages() {
                let path = out.join(name);
                std::fs::write(&path, page)
                    .with_context(|| format!("cannot write {}", path.display()))?;
                println!("wrote {}", path.display());
            }
            for region in book_regions() {
                let path = root.join(region.file);
                let Ok(page) = std::fs::read_to_string(&path) else {
                    continue; // not a checkout of the book
                };
                let page = region.write_into(&page).with_context(|| {
                    format!(
                        "{} has no generated region `{}`",
                        path.display(),
                        region.name
                    )
                })?;
                std::fs::write(&path, page)
                    .with_context(|| format!("cannot write {}", path.display()))?;
                println!("wrote {}'s region `{}`", path.display(), region.name);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Params { markdown } => {
            if markdown {
                print!("{}", params_markdown());
                return Ok(ExitCode::SUCCESS);
            }
            let schema = crate::catalog::schema();
            for (key, default) in schema.default_map() {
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
                let declared = schema.key(&key).expect("a key of the schema");
                println!(
                    "{key:<26} {:<8} {:<22} read by: {read_by}",
                    declared.kind(),
                    default.to_string()
                );
                println!("{:<26} {}", "", declared.meaning);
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
                "Every name a job stores in `eval_metrics`, declared once in `src/metrics.rs`; \
                 who writes each comes from the methods' and tasks' registry entries. Task \
                 metrics are per-step averages over an evaluation episode (`success`: per \
                 episode), then averaged over the evaluation's episodes.",
                crate::metrics::markdown(&crate::catalog::metrics()),
            ),
        ),
        (
            "registry.md",
            page(
                "Methods and tasks",
                "Every method and task of the registries, from its entry: what it is, the keys it \
                 declares (and, for a method, the shared keys it reads beyond the TD3 base), the \
                 metrics it writes beyond the trainer's own, and its page in this book.",
                registry_markdown(),
            ),
        ),
    ]
}

/// A region of a hand-written page that `savo-sweep docs` writes from the registry, between
/// `<!-- generated by savo-sweep docs: NAME -->` and `<!-- end of generated NAME -->`, so that
/// a method added to the registry needs no edit there.
pub struct BookRegion {
    /// The page, from the root of a checkout.
    pub file: &'static str,
    pub name: &'static str,
    pub text: String,
}

impl BookRegion {
    /// `page` with this region's text between its markers; `None` where they are missing.
    pub fn write_into(&self, page: &str) -> Option<String> {
        let start = format!("<!-- generated by savo-sweep docs: {} -->\n", self.name);
        let end = format!("<!-- end of generated {} -->", self.name);
        let from = page.find(&start)? + start.len();
        let end_at = from + page[from..].find(&end)?;
        // From the end marker's line, so that its indentation stays.
        let to = page[..end_at].rfind('\n').map_or(from, |i| i + 1).max(from);
        Some(format!("{}{}{}", &page[..from], self.text, &page[to..]))
    }
}

/// The generated regions of the README and the book: the two method tables and the methods'
/// pages in the book's contents, each from `agent::REGISTRY` (the built-in methods) in its
/// order.
pub fn book_regions() -> Vec<BookRegion> {
    let methods = crate::agent::REGISTRY;
    let tasks = |discrete: bool| {
        if discrete {
            "continuous, discrete"
        } else {
            "continuous only"
        }
    };
    let mut readme = String::from("| method | what it does | tasks | page |\n|---|---|---|---|\n");
    let mut index = readme.clone();
    let mut contents = String::new();
    for m in methods {
        let page = m.docs.strip_prefix("methods/").unwrap_or(m.docs);
        let link = |path: &str| match m.docs {
            "" => String::new(),
            _ => format!("[{}]({path})", m.name),
        };
        let (summary, tasks) = (m.summary, tasks(m.discrete));
        let (name, docs) = (m.name, m.docs);
        readme.push_str(&format!(
            "| `{name}` | {summary} | {tasks} | {} |\n",
            link(&format!("docs/{docs}"))
        ));
        index.push_str(&format!(
            "| `{name}` | {summary} | {tasks} | {} |\n",
            link(page)
        ));
        if !docs.is_empty() {
            contents.push_str(&format!("  - [{name}]({docs})\n"));
        }
    }
    vec![
        BookRegion {
            file: "README.md",
            name: "methods",
            text: readme,
        },
        BookRegion {
            file: "docs/methods/index.md",
            name: "methods",
            text: index,
        },
        BookRegion {
            file: "docs/SUMMARY.md",
            name: "method pages",
            text: contents,
        },
    ]
}

/// The registry page: every method and every task, from its entry (what it is, its own keys,
/// the metrics it writes, its page).
fn registry_markdown() -> String {
    let names = |names: Vec<String>| {
        let mut unique: Vec<String> = Vec::new();
        for name in names {
            if !unique.contains(&name) {
                unique.push(name);
            }
        }
        unique
            .iter()
            .map(|n| format!("`{n}`"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let page = |docs: &str| match docs {
        "" => String::new(),
        docs => format!("[{docs}](../{docs})"),
    };
    let tasks = |discrete: bool| if discrete { "discrete" } else { "continuous" };
    let mut out = String::from(
        "## Methods\n\n| method | what it does | tasks | keys | metrics | page |\n\
         |---|---|---|---|---|---|\n",
    );
    for m in crate::agent::entries() {
        let metrics = m.metrics.iter().flat_map(|group| group.iter());
        out.push_str(&format!(
            "| `{}` | {} | {} | {} | {} | {} |\n",
            m.name,
            m.summary,
            if m.discrete {
                "continuous, discrete"
            } else {
                "continuous"
            },
            names(m.key_names().into_iter().map(String::from).collect()),
            names(metrics.map(|w| w.metric.display_name()).collect()),
            page(m.docs),
        ));
    }
    out.push_str(
        "\n## Tasks\n\n| task | what it is | actions | keys | metrics | page |\n\
         |---|---|---|---|---|---|\n",
    );
    for e in crate::env::registry() {
        out.push_str(&format!(
            "| `{}` | {} | {} | {} | {} | {} |\n",
            e.name,
            e.summary,
            tasks(e.discrete),
            names(e.key_names().into_iter().map(String::from).collect()),
            names(e.metrics.iter().map(|w| w.metric.display_name()).collect()),
            page(e.docs),
        ));
    }
    out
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
    let defaults = crate::catalog::schema().default_map();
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
    let mut out = String::from("| key | type | default | meaning |\n|---|---|---|---|\n");
    for key in crate::catalog::schema().keys().iter().copied() {
        out.push_str(&format!(
            "| `{}` | {} | {} | {} |\n",
            key.name,
            key.kind(),
            default_of(key.name),
            key.meaning
        ));
    }
    out
}
