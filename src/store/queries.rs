//! What reports, `status` and `list` read.

use super::{
    CurvePoint, JobFinal, ProbeRow, Rates, RunningJob, Status, Store, StoreError, parse_json,
};
use rusqlite::OptionalExtension;
use rusqlite::types::FromSql;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet, HashMap};

impl Store {
    /// Job counts by status name (`pending`, `running`, `done`, `failed`, those present
    /// only), for one sweep or all jobs.
    pub fn summary(&self, sweep: Option<&str>) -> Result<BTreeMap<String, i64>, StoreError> {
        let mut stmt = self
            .conn
            .prepare(
                "SELECT j.status, COUNT(*) FROM jobs j
                 WHERE ?1 IS NULL OR j.job_key IN (SELECT job_key FROM sweep_jobs WHERE sweep = ?1)
                 GROUP BY j.status ORDER BY j.status",
            )
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map([sweep], |r| Ok((r.get(0)?, r.get(1)?)))
            .map_err(|e| self.err(e))?;
        rows.collect::<Result<_, _>>().map_err(|e| self.err(e))
    }

    /// The cost rates timed on `host` (`list --cost`), by job shape, with the oldest
    /// measurement's time.
    pub fn cost_rates(
        &self,
        host: &str,
    ) -> Result<(BTreeMap<String, Rates>, Option<String>), StoreError> {
        let e = |e| self.err(e);
        let mut stmt = self
            .conn
            .prepare(
                "SELECT shape, transition, update_step, eval_step, eval_rules FROM cost_rates
                 WHERE host = ?1",
            )
            .map_err(e)?;
        let rows = stmt
            .query_map([host], |r| {
                Ok((
                    r.get(0)?,
                    Rates {
                        transition: r.get(1)?,
                        update: r.get(2)?,
                        eval_step: r.get(3)?,
                        eval_rules: r.get::<_, i64>(4)? as usize,
                    },
                ))
            })
            .map_err(e)?;
        let rates = rows.collect::<Result<_, _>>().map_err(e)?;
        let oldest = self
            .conn
            .query_row(
                "SELECT MIN(measured_at) FROM cost_rates WHERE host = ?1",
                [host],
                |r| r.get(0),
            )
            .map_err(e)?;
        Ok((rates, oldest))
    }

    /// Running jobs with their progress, oldest first, for one sweep or all.
    pub fn running(&self, sweep: Option<&str>) -> Result<Vec<RunningJob>, StoreError> {
        let mut stmt = self
            .conn
            .prepare(
                "SELECT j.job_key, j.method, j.env, j.seed, COALESCE(j.worker, ''),
                        json_extract(j.config, '$.total_steps'),
                        MAX(COALESCE(j.env_steps, 0),
                            COALESCE((SELECT MAX(step) FROM evals e WHERE e.job_key = j.job_key), 0)),
                        (julianday('now') - julianday(j.started_at)) * 86400.0,
                        (julianday('now') - julianday(j.heartbeat_at)) * 86400.0
                 FROM jobs j
                 WHERE j.status = 'running'
                   AND (?1 IS NULL OR j.job_key IN (SELECT job_key FROM sweep_jobs WHERE sweep = ?1))
                 ORDER BY j.started_at",
            )
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map([sweep], |r| {
                Ok(RunningJob {
                    job_key: r.get(0)?,
                    method: r.get(1)?,
                    env: r.get(2)?,
                    seed: r.get::<_, i64>(3)? as u64,
                    worker: r.get(4)?,
                    total_steps: r.get::<_, Option<i64>>(5)?.unwrap_or(0) as u64,
                    step: r.get::<_, Option<i64>>(6)?.unwrap_or(0) as u64,
                    elapsed_seconds: r.get::<_, Option<f64>>(7)?.unwrap_or(0.0),
                    heartbeat_age_seconds: r.get(8)?,
                })
            })
            .map_err(|e| self.err(e))?;
        rows.collect::<Result<_, _>>().map_err(|e| self.err(e))
    }

    /// The commits the done jobs ran on (`git_commit`), for one sweep or all, sorted.
    pub fn commits(&self, sweep: Option<&str>) -> Result<Vec<String>, StoreError> {
        let e = |e| self.err(e);
        let mut stmt = self
            .conn
            .prepare(
                "SELECT DISTINCT git_commit FROM jobs j
                 WHERE j.status = 'done' AND git_commit IS NOT NULL
                   AND (?1 IS NULL OR j.job_key IN (SELECT job_key FROM sweep_jobs WHERE sweep = ?1))
                 ORDER BY git_commit",
            )
            .map_err(e)?;
        let rows = stmt.query_map([sweep], |r| r.get(0)).map_err(e)?;
        rows.collect::<Result<_, _>>().map_err(e)
    }

    /// Failed jobs with their errors, for one sweep or all.
    pub fn failures(&self, sweep: Option<&str>) -> Result<Vec<FailedJob>, StoreError> {
        let mut stmt = self
            .conn
            .prepare(
                "SELECT j.job_key, j.method, j.env, COALESCE(j.error, '') FROM jobs j
                 WHERE j.status = 'failed'
                   AND (?1 IS NULL OR j.job_key IN (SELECT job_key FROM sweep_jobs WHERE sweep = ?1))
                 ORDER BY j.method, j.env, j.seed",
            )
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map([sweep], |r| {
                Ok(FailedJob {
                    job_key: r.get(0)?,
                    method: r.get(1)?,
                    env: r.get(2)?,
                    error: r.get(3)?,
                })
            })
            .map_err(|e| self.err(e))?;
        rows.collect::<Result<_, _>>().map_err(|e| self.err(e))
    }

    /// Every evaluation's metric `name` of finished jobs, as curve points (the value in
    /// `return_mean`), ordered by env, job and step.
    pub fn metric_curves(
        &self,
        sweep: Option<&str>,
        name: &str,
    ) -> Result<Vec<CurvePoint>, StoreError> {
        self.points(
            "SELECT j.job_key, j.method, j.env, j.seed, j.config, m.step, m.value
             FROM jobs j JOIN eval_metrics m ON m.job_key = j.job_key AND m.name = ?2
             WHERE j.status = 'done'
               AND (?1 IS NULL OR j.job_key IN (SELECT job_key FROM sweep_jobs WHERE sweep = ?1))
             ORDER BY j.env, j.method, j.job_key, m.step",
            rusqlite::params![sweep, name],
        )
    }

    /// Every evaluation of finished jobs, ordered by env, job and step.
    pub fn curves(&self, sweep: Option<&str>) -> Result<Vec<CurvePoint>, StoreError> {
        self.points(
            "SELECT j.job_key, j.method, j.env, j.seed, j.config, e.step, e.return_mean
             FROM jobs j JOIN evals e ON e.job_key = j.job_key
             WHERE j.status = 'done'
               AND (?1 IS NULL OR j.job_key IN (SELECT job_key FROM sweep_jobs WHERE sweep = ?1))
             ORDER BY j.env, j.method, j.job_key, e.step",
            rusqlite::params![sweep],
        )
    }

    /// Curve points from `sql` (selecting key, method, env, seed, config, step, value).
    fn points(
        &self,
        sql: &str,
        params: &[&dyn rusqlite::ToSql],
    ) -> Result<Vec<CurvePoint>, StoreError> {
        let mut stmt = self.conn.prepare(sql).map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map(params, |r| {
                let point = CurvePoint {
                    job_key: r.get(0)?,
                    method: r.get(1)?,
                    env: r.get(2)?,
                    seed: r.get::<_, i64>(3)? as u64,
                    config: Value::Null,
                    step: r.get::<_, i64>(5)? as u64,
                    return_mean: r.get(6)?,
                };
                Ok((point, r.get::<_, String>(4)?))
            })
            .map_err(|e| self.err(e))?;
        rows.map(|row| {
            let (mut point, config) = row.map_err(|e| self.err(e))?;
            point.config = parse_json(&self.path, &point.job_key, "config", &config)?;
            Ok(point)
        })
        .collect()
    }

    /// Per done job: its wall time and the metrics of its last evaluation.
    pub fn final_metrics(
        &self,
        sweep: Option<&str>,
    ) -> Result<HashMap<String, JobFinal>, StoreError> {
        let mut stmt = self
            .conn
            .prepare(
                "SELECT j.job_key, j.wall_seconds, j.env_steps, j.param_count, j.peak_job_mb,
                        m.name, m.value
                 FROM jobs j LEFT JOIN eval_metrics m ON m.job_key = j.job_key
                   AND m.step = (SELECT MAX(step) FROM evals e WHERE e.job_key = j.job_key)
                 WHERE j.status = 'done'
                   AND (?1 IS NULL OR j.job_key IN (SELECT job_key FROM sweep_jobs WHERE sweep = ?1))",
            )
            .map_err(|e| self.err(e))?;
        let mut finals: HashMap<String, JobFinal> = HashMap::new();
        let rows = stmt
            .query_map([sweep], |r| {
                let key: String = r.get(0)?;
                let job = JobFinal {
                    wall_seconds: r.get::<_, Option<f64>>(1)?.unwrap_or(f64::NAN),
                    env_steps: r.get::<_, Option<i64>>(2)?.map(|v| v as u64),
                    param_count: r.get::<_, Option<i64>>(3)?.map(|v| v as u64),
                    peak_job_mb: r.get(4)?,
                    metrics: Vec::new(),
                };
                Ok((
                    key,
                    job,
                    r.get::<_, Option<String>>(5)?,
                    r.get::<_, Option<f64>>(6)?,
                ))
            })
            .map_err(|e| self.err(e))?;
        for row in rows {
            let (key, job, name, value) = row.map_err(|e| self.err(e))?;
            let entry = finals.entry(key).or_insert(job);
            if let (Some(name), Some(value)) = (name, value) {
                entry.metrics.push((name, value));
            }
        }
        Ok(finals)
    }

    /// Every Q-landscape probe of finished jobs, ordered by env, job, step and critic.
    pub fn probes(&self, sweep: Option<&str>) -> Result<Vec<ProbeRow>, StoreError> {
        let mut stmt = self
            .conn
            .prepare(
                "SELECT j.job_key, j.method, j.env, j.seed, j.config, p.step, p.critic, p.grid,
                        p.dims, p.baseline, p.q_values, p.proposals
                 FROM jobs j JOIN q_probes p ON p.job_key = j.job_key
                 WHERE j.status = 'done'
                   AND (?1 IS NULL OR j.job_key IN (SELECT job_key FROM sweep_jobs WHERE sweep = ?1))
                 ORDER BY j.env, j.method, j.job_key, p.step, p.critic",
            )
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map([sweep], |r| {
                let probe = ProbeRow {
                    job_key: r.get(0)?,
                    method: r.get(1)?,
                    env: r.get(2)?,
                    seed: r.get::<_, i64>(3)? as u64,
                    config: Value::Null,
                    step: r.get::<_, i64>(5)? as u64,
                    critic: r.get(6)?,
                    grid: r.get::<_, i64>(7)? as usize,
                    dims: r.get::<_, i64>(8)? as usize,
                    baseline: r.get(9)?,
                    values: Vec::new(),
                    proposals: Vec::new(),
                };
                let texts: (String, Option<String>, Option<String>) =
                    (r.get(4)?, r.get(10)?, r.get(11)?);
                Ok((probe, texts))
            })
            .map_err(|e| self.err(e))?;
        rows.map(|row| {
            let (mut probe, (config, values, proposals)) = row.map_err(|e| self.err(e))?;
            let key = &probe.job_key;
            probe.config = parse_json(&self.path, key, "config", &config)?;
            if let Some(text) = values {
                probe.values = parse_json(&self.path, key, "q_values", &text)?;
            }
            if let Some(text) = proposals {
                probe.proposals = parse_json(&self.path, key, "proposals", &text)?;
            }
            Ok(probe)
        })
        .collect()
    }

    /// One job's row, as `show` prints it; `None` when no job has the key.
    pub fn job(&self, key: &str) -> Result<Option<JobRow>, StoreError> {
        self.conn
            .query_row(
                "SELECT method, env, seed, status, config, error, attempts,
                        COALESCE(wall_seconds, 0), worker
                 FROM jobs WHERE job_key = ?1",
                [key],
                |r| {
                    let row = JobRow {
                        method: r.get(0)?,
                        env: r.get(1)?,
                        seed: r.get::<_, i64>(2)? as u64,
                        status: Status::parse(&r.get::<_, String>(3)?),
                        config: Value::Null,
                        error: r.get(5)?,
                        attempts: r.get(6)?,
                        wall_seconds: r.get(7)?,
                        worker: r.get(8)?,
                    };
                    Ok((row, r.get::<_, String>(4)?))
                },
            )
            .optional()
            .map_err(|e| self.err(e))?
            .map(|(mut row, config)| {
                row.config = parse_json(&self.path, key, "config", &config)?;
                Ok(row)
            })
            .transpose()
    }

    /// A job's evaluations, in step order.
    /// The key job `old` has now, where a rekeying gave it another (`job_key_renames`).
    pub fn renamed(&self, old: &str) -> Result<Option<String>, StoreError> {
        self.conn
            .query_row(
                "SELECT job_key FROM job_key_renames WHERE old_key = ?1",
                [old],
                |r| r.get(0),
            )
            .optional()
            .map_err(|e| self.err(e))
    }

    pub fn evals(&self, key: &str) -> Result<Vec<StoredEval>, StoreError> {
        let mut stmt = self
            .conn
            .prepare(
                "SELECT step, return_mean, return_std, wall_seconds FROM evals
                 WHERE job_key = ?1 ORDER BY step",
            )
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map([key], |r| {
                Ok(StoredEval {
                    step: r.get::<_, i64>(0)? as u64,
                    return_mean: r.get(1)?,
                    return_std: r.get(2)?,
                    wall_seconds: r.get(3)?,
                })
            })
            .map_err(|e| self.err(e))?;
        rows.collect::<Result<_, _>>().map_err(|e| self.err(e))
    }

    /// Every done job's stored numbers (evaluations and metrics, without wall times), by job
    /// key: what two runs of the same jobs must agree on (`compare`).
    pub fn done_numbers(&self) -> Result<BTreeMap<String, StoredNumbers>, StoreError> {
        let e = |e| self.err(e);
        let mut out: BTreeMap<String, StoredNumbers> = BTreeMap::new();
        let done = "SELECT job_key FROM jobs WHERE status = 'done'";
        let mut stmt = self
            .conn
            .prepare("SELECT job_key, method, env FROM jobs WHERE status = 'done'")
            .map_err(e)?;
        let rows = stmt
            .query_map([], |r| Ok((r.get::<_, String>(0)?, r.get(1)?, r.get(2)?)))
            .map_err(e)?;
        for row in rows {
            let (key, method, env) = row.map_err(e)?;
            out.insert(
                key,
                StoredNumbers {
                    method,
                    env,
                    evals: Vec::new(),
                    metrics: Vec::new(),
                },
            );
        }
        let evals = self.keyed_steps::<f64, f64>(&format!(
            "SELECT job_key, step, return_mean, return_std FROM evals
             WHERE job_key IN ({done}) ORDER BY job_key, step"
        ))?;
        for (key, step, mean, std) in evals {
            if let Some(job) = out.get_mut(&key) {
                job.evals.push((step, mean, std));
            }
        }
        let metrics = self.keyed_steps::<String, f64>(&format!(
            "SELECT job_key, step, name, value FROM eval_metrics
             WHERE job_key IN ({done}) ORDER BY job_key, step, name"
        ))?;
        for (key, step, name, value) in metrics {
            if let Some(job) = out.get_mut(&key) {
                job.metrics.push((step, name, value));
            }
        }
        Ok(out)
    }

    /// The rows (job key, step, a, b) that `sql` selects.
    fn keyed_steps<A: FromSql, B: FromSql>(
        &self,
        sql: &str,
    ) -> Result<Vec<(String, u64, A, B)>, StoreError> {
        let e = |e| self.err(e);
        let mut stmt = self.conn.prepare(sql).map_err(e)?;
        let rows = stmt
            .query_map([], |r| {
                Ok((r.get(0)?, r.get::<_, i64>(1)? as u64, r.get(2)?, r.get(3)?))
            })
            .map_err(e)?;
        rows.collect::<Result<_, _>>().map_err(e)
    }

    /// The done jobs of `sweep` (or all), ordered by env, method, seed and key.
    pub fn done_jobs(&self, sweep: Option<&str>) -> Result<Vec<DoneJob>, StoreError> {
        let mut stmt = self
            .conn
            .prepare(
                "SELECT j.job_key, COALESCE(?1, j.sweep), j.method, j.env, j.seed, j.config
                 FROM jobs j
                 WHERE j.status = 'done'
                   AND (?1 IS NULL OR j.job_key IN (SELECT job_key FROM sweep_jobs WHERE sweep = ?1))
                 ORDER BY j.env, j.method, j.seed, j.job_key",
            )
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map([sweep], |r| {
                let job = DoneJob {
                    job_key: r.get(0)?,
                    sweep: r.get(1)?,
                    method: r.get(2)?,
                    env: r.get(3)?,
                    seed: r.get::<_, i64>(4)? as u64,
                    config: Value::Null,
                };
                Ok((job, r.get::<_, String>(5)?))
            })
            .map_err(|e| self.err(e))?;
        rows.map(|row| {
            let (mut job, config) = row.map_err(|e| self.err(e))?;
            job.config = parse_json(&self.path, &job.job_key, "config", &config)?;
            Ok(job)
        })
        .collect()
    }

    /// A job's rows of `values`, each value as JSON (SQL NULL as null), in
    /// [`JobValues::columns`]' order.
    pub fn job_values(&self, key: &str, values: JobValues) -> Result<Vec<Vec<Value>>, StoreError> {
        let sql = match values {
            JobValues::Evals => {
                "SELECT e.step, e.return_mean, e.return_std, e.wall_seconds
                 FROM evals e WHERE e.job_key = ?1 ORDER BY e.step"
            }
            JobValues::Final => {
                "SELECT e.step, e.return_mean, e.return_std, j.wall_seconds, j.env_steps,
                        j.steps_per_second, j.param_count, j.peak_job_mb
                 FROM jobs j JOIN evals e ON e.job_key = j.job_key
                 WHERE j.job_key = ?1 ORDER BY e.step DESC LIMIT 1"
            }
            JobValues::Metrics => {
                "SELECT m.step, m.name, m.value FROM eval_metrics m WHERE m.job_key = ?1
                 ORDER BY m.step, m.name"
            }
        };
        let width = values.columns().len();
        let mut stmt = self.conn.prepare_cached(sql).map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map([key], |r| {
                (0..width)
                    .map(|i| {
                        use rusqlite::types::ValueRef;
                        Ok(match r.get_ref(i)? {
                            ValueRef::Null | ValueRef::Blob(_) => Value::Null,
                            ValueRef::Integer(v) => Value::from(v),
                            ValueRef::Real(v) => Value::from(v),
                            ValueRef::Text(t) => {
                                Value::from(String::from_utf8_lossy(t).into_owned())
                            }
                        })
                    })
                    .collect::<rusqlite::Result<Vec<Value>>>()
            })
            .map_err(|e| self.err(e))?;
        rows.collect::<Result<_, _>>().map_err(|e| self.err(e))
    }
}

/// A failed job with the error it was recorded with (`jobs.error`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FailedJob {
    pub job_key: String,
    pub method: String,
    pub env: String,
    pub error: String,
}

/// One job's row (`jobs`), as `show` prints it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct JobRow {
    pub method: String,
    pub env: String,
    pub seed: u64,
    pub status: Status,
    pub config: Value,
    pub error: Option<String>,
    pub attempts: i64,
    pub wall_seconds: f64,
    /// The run holding it, while one does.
    pub worker: Option<String>,
}

/// One stored evaluation (`evals`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct StoredEval {
    pub step: u64,
    pub return_mean: f64,
    pub return_std: f64,
    pub wall_seconds: f64,
}

/// A done job's stored numbers: (step, mean return, its spread) per evaluation and (step,
/// name, value) per metric value, in step and name order.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredNumbers {
    pub method: String,
    pub env: String,
    pub evals: Vec<(u64, f64, f64)>,
    pub metrics: Vec<(u64, String, f64)>,
}

impl StoredNumbers {
    /// The names of the metrics stored.
    pub fn metric_names(&self) -> BTreeSet<&str> {
        self.metrics
            .iter()
            .map(|(_, name, _)| name.as_str())
            .collect()
    }

    /// Whether `other` holds the same numbers, bit for bit (NaN equal to itself): the same
    /// evaluations, and the same values of every metric whose name both store (a build that
    /// records a new diagnostic still agrees with one that did not; `metric_names` tells).
    pub fn same_bits(&self, other: &Self) -> bool {
        let evals = |n: &Self| -> Vec<(u64, u64, u64)> {
            n.evals
                .iter()
                .map(|(s, m, d)| (*s, m.to_bits(), d.to_bits()))
                .collect()
        };
        let (ours, theirs) = (self.metric_names(), other.metric_names());
        fn shared<'a>(n: &'a StoredNumbers, both: &BTreeSet<&str>) -> Vec<(u64, &'a str, u64)> {
            n.metrics
                .iter()
                .filter(|(_, name, _)| both.contains(name.as_str()))
                .map(|(step, name, v)| (*step, name.as_str(), v.to_bits()))
                .collect()
        }
        let both: BTreeSet<&str> = ours.intersection(&theirs).copied().collect();
        evals(self) == evals(other) && shared(self, &both) == shared(other, &both)
    }
}

/// A done job's identity and configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct DoneJob {
    pub job_key: String,
    /// The sweep asked for, or the job's first sweep.
    pub sweep: String,
    pub method: String,
    pub env: String,
    pub seed: u64,
    pub config: Value,
}

/// Which of a job's stored values [`Store::job_values`] reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JobValues {
    /// Every evaluation.
    Evals,
    /// The last evaluation with the job's totals.
    Final,
    /// Every metric of every evaluation.
    Metrics,
}

impl JobValues {
    pub fn columns(self) -> &'static [&'static str] {
        match self {
            Self::Evals => &["step", "return_mean", "return_std", "wall_seconds"],
            Self::Final => &[
                "step",
                "return_mean",
                "return_std",
                "wall_seconds",
                "env_steps",
                "steps_per_second",
                "param_count",
                "peak_job_mb",
            ],
            Self::Metrics => &["step", "metric", "value"],
        }
    }
}
