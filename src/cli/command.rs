//! The command line's tree: the top-level parser and its subcommands, each with its arguments
//! (the files beside this one own those).

use super::{DbArg, list, report, run, slurm, status};
use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "savo-sweep",
    version,
    about = "Run SAVO experiment sweeps into SQLite and plot them"
)]
pub(super) struct Cli {
    #[command(flatten)]
    pub(super) db: DbArg,
    #[command(subcommand)]
    pub(super) command: Command,
}

#[derive(Subcommand)]
pub(super) enum Command {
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
}
