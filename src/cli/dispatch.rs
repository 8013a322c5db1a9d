//! The entry points a program calls, and the dispatch of a parsed command line to its
//! command.

use super::command::{Cli, Command};
use super::{Db, catalog, list, report, run, slurm, status};
use crate::catalog::Catalog;
use anyhow::Result;
use clap::Parser;
use std::process::ExitCode;
use std::sync::Arc;

/// The command line on this process's arguments, with the crate's own methods and tasks.
pub fn main() -> ExitCode {
    main_with(Catalog::builtin())
}

/// The command line on this process's arguments, logging to stderr, over `catalog`'s methods
/// and tasks: what the `main` of a program that adds its own calls.
pub fn main_with(catalog: Arc<Catalog>) -> ExitCode {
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
    exit_with(dispatch(Cli::parse(), catalog))
}

/// On a machine without a desktop session (a server, CI), Mesa's Vulkan drivers look for a
/// Wayland display and print "XDG_RUNTIME_DIR is invalid or not set" several times per run;
/// a private empty folder in its place answers them quietly (there is no display either way).
#[cfg(all(unix, feature = "wgpu"))]
pub(super) fn quiet_headless_vulkan() {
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
pub(super) fn colour_logs() -> bool {
    use std::io::IsTerminal;
    std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty())
}

/// The command line on `args` (the first is the program's name) over `catalog`, in this
/// process: what a test of a program built on the crate runs.
pub fn run_args<I, T>(catalog: &Arc<Catalog>, args: I) -> ExitCode
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    match Cli::try_parse_from(args) {
        Ok(cli) => exit_with(dispatch(cli, catalog.clone())),
        Err(e) => {
            // Help and version are not errors (clap's own exit codes: 0, or 2 for misuse).
            let _ = e.print();
            ExitCode::from(u8::try_from(e.exit_code()).unwrap_or(2))
        }
    }
}

pub(super) fn exit_with(result: Result<ExitCode>) -> ExitCode {
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

pub(super) fn dispatch(cli: Cli, catalog: Arc<Catalog>) -> Result<ExitCode> {
    let db = Db {
        db: cli.db.db,
        catalog,
    };
    match cli.command {
        Command::Run(args) => run::run_command(args, db),
        Command::List(args) => list::list_command(args, db),
        Command::Slurm(args) => slurm::slurm_command(args, db),
        Command::Merge(args) => slurm::merge_command(args, db),
        Command::Status(args) => status::status_command(args, db),
        Command::Show(args) => status::show_command(args, db),
        Command::Compare(args) => status::compare_command(args, db),
        Command::Methods => catalog::methods_command(&db.catalog),
        Command::Envs => catalog::envs_command(&db.catalog),
        Command::Metrics { markdown } => catalog::metrics_command(&db.catalog, markdown),
        Command::Docs { out, root } => catalog::docs_command(&db.catalog, &out, &root),
        Command::Params { markdown } => catalog::params_command(&db.catalog, markdown),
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
    }
}
