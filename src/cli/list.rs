//! `list`: a sweep's jobs with their status, and what the sweep would cost here.

use super::{Db, Select};
use crate::store::{Status, Store};
use crate::train::JobSpec;
use anyhow::Result;
use serde_json::Map;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args)]
pub(super) struct ListArgs {
    pub(super) spec: PathBuf,
    #[command(flatten)]
    pub(super) select: Select,
    /// One JSON object per job (key, status, method, env, seed, config).
    #[arg(long)]
    pub(super) json: bool,
    /// Time each distinct job shape on this machine for this many seconds (one shape per
    /// core at a time) and store the rates in the database; `list` prices the sweep at the
    /// stored rates.
    #[arg(long, value_name = "SECONDS")]
    pub(super) cost: Option<f64>,
}

pub(super) fn list_command(args: ListArgs, db: Db) -> Result<ExitCode> {
    let ListArgs {
        spec,
        select,
        json,
        cost,
    } = args;
    let sweep = select.load(&db.catalog, &spec)?;
    list(&sweep, &db.db, json)?;
    if !json {
        print_cost(&sweep, &db.db, cost)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The sweep's estimated cost at this machine's rates: timed now for `seconds` per shape (and
/// stored), or read from the database's earlier timings.
pub(super) fn print_cost(
    sweep: &crate::sweep::Sweep,
    db: &Path,
    seconds: Option<f64>,
) -> Result<()> {
    use crate::sweep::cost;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let host = crate::sweep::holder::host_name();
    let (rates, timed) = match seconds {
        Some(seconds) => {
            let rates = cost::measure_all(&sweep.jobs, seconds, cores)?;
            Store::open(db, &sweep.catalog)?.save_cost_rates(&host, &rates)?;
            (rates, format!("timed now for {seconds} s each"))
        }
        None if db.exists() => {
            let (rates, oldest) = Store::open(db, &sweep.catalog)?.cost_rates(&host)?;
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
pub(super) fn duration(hours: f64, unit: &str) -> String {
    if hours >= 1.0 {
        format!("{hours:.1} {unit}hours")
    } else {
        format!("{:.1} {unit}minutes", hours * 60.0)
    }
}

/// The stored status of `sweep`'s jobs (none when there is no database yet).
pub(super) fn statuses(
    sweep: &crate::sweep::Sweep,
    db: &Path,
) -> Result<std::collections::HashMap<String, Status>> {
    let keys: Vec<String> = sweep.jobs.iter().map(JobSpec::key).collect();
    Ok(if db.exists() {
        Store::open(db, &sweep.catalog)?.statuses(&keys)?
    } else {
        Default::default()
    })
}

pub(super) fn list(sweep: &crate::sweep::Sweep, db: &Path, json: bool) -> Result<()> {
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
        // Only what the job reads: a key it does not read is not part of it (nor of its key).
        let settings: Vec<String> = varying
            .iter()
            .filter(|k| sweep.catalog.reads_key(&job.method, &job.env, k))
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_in_minutes_below_an_hour() {
        assert_eq!(duration(2.25, "core-"), "2.2 core-hours");
        assert_eq!(duration(0.5, ""), "30.0 minutes");
    }
}
