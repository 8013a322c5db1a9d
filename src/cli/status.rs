//! `status`, `show` and `compare`: what a database holds, by job status, one job at a time,
//! or against another database. The reports are built in `sweep::status`; here they are only
//! rendered, as text or JSON.

use super::Db;
use crate::sweep::status::{CompareReport, JobReport, StatusReport};
use anyhow::Result;
use serde::Serialize;
use std::fmt::Display;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub(super) struct StatusArgs {
    /// Counts, running jobs and failures as one JSON object.
    #[arg(long)]
    pub(super) json: bool,
    /// Only this sweep's jobs.
    #[arg(long)]
    pub(super) sweep: Option<String>,
}

pub(super) fn status_command(args: StatusArgs, db: Db) -> Result<ExitCode> {
    let report = StatusReport::of(&db.catalog, &db.db, args.sweep.as_deref())?;
    render(&report, args.json)?;
    Ok(if report.failed.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

#[derive(clap::Args)]
pub(super) struct ShowArgs {
    key: String,
    /// The job's row and curve as one JSON object.
    #[arg(long)]
    json: bool,
}

pub(super) fn show_command(args: ShowArgs, db: Db) -> Result<ExitCode> {
    render(&JobReport::of(&db.catalog, &db.db, &args.key)?, args.json)?;
    Ok(ExitCode::SUCCESS)
}

#[derive(clap::Args)]
pub(super) struct CompareArgs {
    /// The other database (the first is --db).
    other: PathBuf,
    /// The comparison as one JSON object.
    #[arg(long)]
    json: bool,
}

pub(super) fn compare_command(args: CompareArgs, db: Db) -> Result<ExitCode> {
    let report = CompareReport::of(&db.catalog, &db.db, &args.other)?;
    render(&report, args.json)?;
    Ok(if report.agrees() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// `report` on stdout, as one line of JSON or as its text.
fn render(report: &(impl Serialize + Display), json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string(report)?);
    } else {
        print!("{report}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Show {
        #[command(flatten)]
        args: ShowArgs,
    }

    #[test]
    fn show_takes_a_key_and_json() {
        let show = Show::try_parse_from(["show", "0123abcd", "--json"]).unwrap();
        assert_eq!(show.args.key, "0123abcd");
        assert!(show.args.json);
        assert!(
            Show::try_parse_from(["show"]).is_err(),
            "the key is required"
        );
    }
}
