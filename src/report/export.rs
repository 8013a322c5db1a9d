//! `savo-sweep export`: results in tidy long form (CSV or JSON) for pandas, duckdb or a
//! spreadsheet, without SQL. Every row carries the job's method, env and seed and the
//! hyperparameters that vary among the exported jobs, one column each, empty where the job's
//! method and task do not read the key.

use super::curves::{setting, varying_keys};
use super::rliable::{AGGREGATES, task_sets};
use crate::agent;
use crate::config::TrainConfig;
use crate::store::Store;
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

/// Writes `table` of `sweep` (or every job) from `store` to `out`.
pub fn export(
    store: &Store,
    sweep: Option<&str>,
    table: Table,
    format: Format,
    out: &mut dyn Write,
) -> Result<()> {
    let rows = match table {
        Table::Aggregates => aggregates(store, sweep)?,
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
    let (extra, sql) = match table {
        Table::Evals => (
            vec!["step", "return_mean", "return_std", "wall_seconds"],
            "SELECT e.step, e.return_mean, e.return_std, e.wall_seconds
             FROM evals e WHERE e.job_key = ?1 ORDER BY e.step",
        ),
        Table::Final => (
            vec![
                "step",
                "return_mean",
                "return_std",
                "wall_seconds",
                "env_steps",
                "steps_per_second",
                "param_count",
                "peak_job_mb",
            ],
            "SELECT e.step, e.return_mean, e.return_std, j.wall_seconds, j.env_steps,
                    j.steps_per_second, j.param_count, j.peak_job_mb
             FROM jobs j JOIN evals e ON e.job_key = j.job_key
             WHERE j.job_key = ?1 ORDER BY e.step DESC LIMIT 1",
        ),
        Table::Metrics => (
            vec!["step", "metric", "value"],
            "SELECT m.step, m.name, m.value FROM eval_metrics m WHERE m.job_key = ?1
             ORDER BY m.step, m.name",
        ),
        Table::Aggregates => unreachable!("aggregates are not per job"),
    };
    let conn = store.connection();
    let mut jobs = conn.prepare(
        "SELECT j.job_key, COALESCE(?1, j.sweep), j.method, j.env, j.seed, j.config FROM jobs j
         WHERE j.status = 'done'
           AND (?1 IS NULL OR j.job_key IN (SELECT job_key FROM sweep_jobs WHERE sweep = ?1))
         ORDER BY j.env, j.method, j.seed, j.job_key",
    )?;
    let jobs: Vec<(Vec<Value>, Value)> = jobs
        .query_map([sweep], |r| {
            let ids = vec![
                Value::from(r.get::<_, String>(0)?),
                Value::from(r.get::<_, String>(1)?),
                Value::from(r.get::<_, String>(2)?),
                Value::from(r.get::<_, String>(3)?),
                Value::from(r.get::<_, i64>(4)?),
            ];
            let config: String = r.get(5)?;
            Ok((ids, serde_json::from_str(&config).unwrap_or(Value::Null)))
        })?
        .collect::<Result<_, _>>()?;
    if jobs.is_empty() {
        bail!(
            "no done jobs{} in {}",
            sweep
                .map(|s| format!(" of sweep `{s}`"))
                .unwrap_or_default(),
            store.path().display()
        );
    }
    let configs: Vec<&Value> = jobs.iter().map(|(_, c)| c).collect();
    let varying = varying_keys(&configs);
    let defaults = TrainConfig::default_map();
    let mut columns: Vec<String> = JOB_COLUMNS.iter().map(|c| c.to_string()).collect();
    columns.extend(varying.iter().cloned());
    columns.extend(extra.iter().map(|c| c.to_string()));
    let mut stmt = conn.prepare(sql)?;
    let mut rows = Vec::new();
    for (ids, config) in &jobs {
        let mut prefix = ids.clone();
        // A key the job's method and task do not read is empty (null), not its unused value.
        let (method, env) = (ids[2].as_str().unwrap_or(""), ids[3].as_str().unwrap_or(""));
        prefix.extend(varying.iter().map(|k| {
            if agent::reads_key(method, env, k) {
                setting(config, k, &defaults)
            } else {
                Value::Null
            }
        }));
        let values = stmt.query_map([ids[0].as_str()], |r| {
            (0..extra.len())
                .map(|i| {
                    Ok(match r.get_ref(i)? {
                        rusqlite::types::ValueRef::Null => Value::Null,
                        rusqlite::types::ValueRef::Integer(v) => Value::from(v),
                        rusqlite::types::ValueRef::Real(v) => Value::from(v),
                        rusqlite::types::ValueRef::Text(t) => {
                            Value::from(String::from_utf8_lossy(t).into_owned())
                        }
                        rusqlite::types::ValueRef::Blob(_) => Value::Null,
                    })
                })
                .collect::<rusqlite::Result<Vec<Value>>>()
        })?;
        for row in values {
            let mut full = prefix.clone();
            full.extend(row?);
            rows.push(full);
        }
    }
    Ok(Rows { columns, rows })
}

fn aggregates(store: &Store, sweep: Option<&str>) -> Result<Rows> {
    let sets = task_sets(&store.curves(sweep)?, false);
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
                Value::from("P(savo > method)"),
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
