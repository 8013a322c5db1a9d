//! `report` and `export`: figures, tables and tidy rows from the database.

use super::{Db, Look};
use crate::agent::PAPER_CLAIMANT;
use crate::report::export;
use crate::store::Store;
use anyhow::{Result, bail};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args)]
pub(super) struct ReportArgs {
    #[arg(long, default_value = "figures")]
    pub(super) out: PathBuf,
    /// Only this sweep's jobs.
    #[arg(long)]
    pub(super) sweep: Option<String>,
    #[command(flatten)]
    pub(super) look: Look,
}

pub(super) fn report_command(args: ReportArgs, db: Db) -> Result<ExitCode> {
    let ReportArgs { out, sweep, look } = args;
    render(&db, sweep.as_deref(), &out, look)?;
    Ok(ExitCode::SUCCESS)
}

#[derive(clap::Args)]
pub(super) struct ExportArgs {
    /// Only this sweep's jobs.
    #[arg(long)]
    pub(super) sweep: Option<String>,
    #[arg(long, value_enum, default_value_t = export::Table::Evals)]
    pub(super) table: export::Table,
    #[arg(long, value_enum, default_value_t = export::Format::Csv)]
    pub(super) format: export::Format,
    /// Write here instead of standard output.
    #[arg(long)]
    pub(super) out: Option<PathBuf>,
    /// `--table aggregates`: the method whose probabilities of improvement over each other
    /// method are written.
    #[arg(long, value_name = "METHOD", default_value = PAPER_CLAIMANT)]
    pub(super) claimant: String,
}

pub(super) fn export_command(args: ExportArgs, db: Db) -> Result<ExitCode> {
    let ExportArgs {
        sweep,
        table,
        format,
        out,
        claimant,
    } = args;
    let claimant = super::method_name(&db.catalog, "--claimant", &claimant)?;
    if !db.db.exists() {
        bail!("no database at {}", db.db.display());
    }
    let store = Store::open(&db.db, &db.catalog)?;
    let write =
        |to: &mut dyn Write| export::export(&store, sweep.as_deref(), table, &claimant, format, to);
    match out {
        Some(path) => {
            let mut file = std::io::BufWriter::new(std::fs::File::create(&path)?);
            write(&mut file)?;
            file.flush()?;
        }
        None => write(&mut std::io::stdout().lock())?,
    }
    Ok(ExitCode::SUCCESS)
}

pub(super) fn render(db: &Db, sweep: Option<&str>, out: &Path, look: Look) -> Result<()> {
    let options = look.options(&db.catalog)?;
    let figures = crate::report::render(&db.catalog, &db.db, sweep, out, &options)?;
    for path in &figures.written {
        println!("wrote {}", path.display());
    }
    for skipped in &figures.skipped {
        println!("skipped {skipped}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::cli::Cli;
    use clap::Parser;

    #[test]
    fn export_and_report_name_a_missing_database() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("none.sqlite");
        for args in [&["export"][..], &["report", "--out", "figs"][..]] {
            let cli = Cli::try_parse_from(
                [&["savo-sweep", "--db", db.to_str().unwrap()][..], args].concat(),
            )
            .unwrap();
            let err = super::super::dispatch(cli, crate::catalog::Catalog::builtin())
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("no database") && err.contains("none.sqlite"),
                "{args:?}: {err}"
            );
        }
        assert!(!db.exists(), "nothing created");
    }

    #[test]
    fn a_claimant_or_reference_must_be_a_method_of_the_catalog() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("none.sqlite");
        let run = |args: &[&str]| {
            let all = [&["savo-sweep", "--db", db.to_str().unwrap()][..], args].concat();
            let cli = Cli::try_parse_from(all).unwrap();
            super::super::dispatch(cli, crate::catalog::Catalog::builtin())
        };
        for args in [
            &["report", "--claimant", "savoo"][..],
            &["report", "--reference", "savoo"],
            &["export", "--claimant", "savoo"],
        ] {
            let err = run(args).unwrap_err().to_string();
            assert!(
                err.contains(&format!("{}: unknown method `savoo`", args[1]))
                    && err.contains("did you mean `savo`"),
                "{args:?}: {err}"
            );
        }
        // A method of the catalog passes, and the missing database is named next.
        let err = run(&["export", "--claimant", "td3"])
            .unwrap_err()
            .to_string();
        assert!(err.contains("no database"), "{err}");
        assert!(!db.exists(), "nothing created");
    }
}
