//! `savo-sweep export`: results in tidy long form (CSV or JSON) for pandas, duckdb or a
//! spreadsheet, without SQL. Every row carries the job's method, env and seed and the
//! hyperparameters that vary among the exported jobs, one column each, empty where the job's
//! method and task do not read the key.

use super::curves::{setting, varying_keys};
use super::rliable::{AGGREGATES, task_sets};
use crate::store::{JobValues, Store};
use anyhow::{Result, bail};
use serde_json::{Map, Value};
use std::io::Write;

/// Which table to export.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Table {
    /// One row per job and evaluation step.
    Evals,
    /// One row per done job: its last evaluation, time, size and memory.
    Final,
    /// One row per job, evaluation step and metric.
    Metrics,
    /// rliable's aggregates and SAVO's probability of improvement, per task set.
    Aggregates,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    Csv,
    /// An array of objects, one per row.
    Json,
}

/// Rows as (column names, values).
struct Rows {
    columns: Vec<String>,
    rows: Vec<Vec<Value>>,
}

const JOB_COLUMNS: [&str; 5] = ["job_key", "sweep", "method", "env", "seed"];

/// Writes `table` of `sweep` (or every job) from `store` to `out`; the aggregates'
/// probabilities of improvement are `claimant`'s over each other method.
pub fn export(
    store: &Store,
    sweep: Option<&str>,
    table: Table,
    claimant: &str,
    format: Format,
    out: &mut dyn Write,
) -> Result<()> {
    let rows = match table {
        Table::Aggregates => aggregates(store, sweep, claimant)?,
        _ => job_rows(store, sweep, table)?,
    };
    match format {
        Format::Csv => write_csv(&rows, out),
        Format::Json => {
            let objects: Vec<Map<String, Value>> = rows
                .rows
                .iter()
                .map(|r| {
                    rows.columns
                        .iter()
                        .cloned()
                        .zip(r.iter().cloned())
                        .collect()
                })
                .collect();
            serde_json::to_writer_pretty(&mut *out, &objects)?;
            writeln!(out)?;
            Ok(())
        }
    }
}

fn job_rows(store: &Store, sweep: Option<&str>, table: Table) -> Result<Rows> {
    let values = match table {
        Table::Evals => JobValues::Evals,
        Table::Final => JobValues::Final,
        Table::Metrics => JobValues::Metrics,
        Table::Aggregates => unreachable!("aggregates are not per job"),
    };
    let jobs = store.done_jobs(sweep)?;
    if jobs.is_empty() {
        bail!(
            "no done jobs{} in {}",
            sweep
                .map(|s| format!(" of sweep `{s}`"))
                .unwrap_or_default(),
            store.path().display()
        );
    }
    let configs: Vec<&Value> = jobs.iter().map(|j| &j.config).collect();
    let catalog = store.catalog();
    let defaults = catalog.defaults();
    let varying = varying_keys(defaults, &configs);
    let mut columns: Vec<String> = JOB_COLUMNS.iter().map(|c| c.to_string()).collect();
    columns.extend(varying.iter().cloned());
    columns.extend(values.columns().iter().map(|c| c.to_string()));
    let mut rows = Vec::new();
    for job in &jobs {
        let mut prefix = vec![
            Value::from(job.job_key.as_str()),
            Value::from(job.sweep.as_str()),
            Value::from(job.method.as_str()),
            Value::from(job.env.as_str()),
            Value::from(job.seed),
        ];
        // A key the job's method and task do not read is empty (null), not its unused value.
        prefix.extend(varying.iter().map(|k| {
            if catalog.reads_key(&job.method, &job.env, k) {
                setting(&job.config, k, defaults)
            } else {
                Value::Null
            }
        }));
        for row in store.job_values(&job.job_key, values)? {
            let mut full = prefix.clone();
            full.extend(row);
            rows.push(full);
        }
    }
    Ok(Rows { columns, rows })
}

fn aggregates(store: &Store, sweep: Option<&str>, claimant: &str) -> Result<Rows> {
    let sets = task_sets(store.catalog(), &store.curves(sweep)?, false, claimant);
    let columns = [
        "tasks",
        "method",
        "runs",
        "statistic",
        "point",
        "low",
        "high",
    ];
    let mut rows = Vec::new();
    for set in &sets {
        let tasks = Value::from(set.tasks.join(" "));
        for (method, runs, values) in &set.methods {
            for (name, v) in AGGREGATES.iter().zip(values) {
                rows.push(vec![
                    tasks.clone(),
                    Value::from(method.as_str()),
                    Value::from(*runs),
                    Value::from(*name),
                    Value::from(v.point),
                    Value::from(v.low),
                    Value::from(v.high),
                ]);
            }
        }
        for (other, v) in &set.improvement {
            rows.push(vec![
                tasks.clone(),
                Value::from(other.as_str()),
                Value::Null,
                Value::from(format!("P({claimant} > method)")),
                Value::from(v.point),
                Value::from(v.low),
                Value::from(v.high),
            ]);
        }
    }
    Ok(Rows {
        columns: columns.iter().map(|c| c.to_string()).collect(),
        rows,
    })
}

fn write_csv(rows: &Rows, out: &mut dyn Write) -> Result<()> {
    let field = |v: &Value| -> String {
        let text = match v {
            Value::Null => String::new(),
            Value::String(s) => s.clone(),
            other => other.to_string(),
        };
        if text.contains([',', '"', '\n']) {
            format!("\"{}\"", text.replace('"', "\"\""))
        } else {
            text
        }
    };
    writeln!(out, "{}", rows.columns.join(","))?;
    for row in &rows.rows {
        let cells: Vec<String> = row.iter().map(field).collect();
        writeln!(out, "{}", cells.join(","))?;
    }
    Ok(())
}
