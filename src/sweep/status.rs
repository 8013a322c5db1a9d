//! What a database holds, as reports that serialize (`status --json`, `show --json`,
//! `compare --json`) and print (`status`, `show`, `compare`): the command line only chooses
//! between the two.

use crate::catalog::Catalog;
use crate::checkpoint::{self, Checkpoint};
use crate::store::{FailedJob, JobRow, RunningJob, Status, Store, StoredEval, StoredNumbers};
use crate::sweep::holder;
use anyhow::{Result, bail};
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::Path;
use std::sync::Arc;

/// Jobs by status, the running ones with their progress, and the failures with their errors.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StatusReport {
    pub database: String,
    pub sweep: Option<String>,
    pub total: i64,
    /// Jobs per status (`pending`, `running`, `done`, `failed`), those present only.
    pub counts: BTreeMap<String, i64>,
    /// Pending jobs the next run resumes from their checkpoints rather than starts.
    pub pending_with_checkpoint: usize,
    pub running: Vec<RunningProgress>,
    pub failed: Vec<FailedJob>,
}

/// A running job's progress, and what would become of it were its run to die now.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunningProgress {
    #[serde(flatten)]
    pub job: RunningJob,
    /// Seconds left at the pace so far.
    pub eta_seconds: Option<f64>,
    /// Why the run holding it is known to be gone (then the next run claims it at once).
    pub holder_gone: Option<String>,
    /// The env step its checkpoint resumes from.
    pub checkpoint_step: Option<u64>,
}

impl StatusReport {
    /// The report for the database at `db`, for one sweep's jobs or all.
    pub fn of(catalog: &Arc<Catalog>, db: &Path, sweep: Option<&str>) -> Result<Self> {
        let store = open(catalog, db)?;
        let counts = store.summary(sweep)?;
        let checkpoints = checkpoint::dir_of(db);
        let pending_with_checkpoint = {
            let keys = checkpoint::keys_in(&checkpoints);
            let statuses = store.statuses(&keys)?;
            keys.iter()
                .filter(|k| statuses.get(*k) == Some(&Status::Pending))
                .count()
        };
        let running = store
            .running(sweep)?
            .into_iter()
            .map(|job| RunningProgress {
                eta_seconds: job.eta_seconds(),
                holder_gone: holder::gone(&job.worker),
                checkpoint_step: Checkpoint::step_of(
                    &checkpoint::path_of(&checkpoints, &job.job_key),
                    &job.job_key,
                )
                .ok()
                .flatten(),
                job,
            })
            .collect();
        let failed = store.failures(sweep)?;
        Ok(Self {
            database: db.display().to_string(),
            sweep: sweep.map(str::to_string),
            total: counts.values().sum(),
            counts,
            pending_with_checkpoint,
            running,
            failed,
        })
    }
}

impl fmt::Display for StatusReport {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        writeln!(f, "{}: {} job(s)", self.database, self.total)?;
        for (status, n) in &self.counts {
            writeln!(f, "  {status:<8} {n}")?;
        }
        if self.pending_with_checkpoint > 0 {
            writeln!(
                f,
                "  {} pending job(s) resume from their checkpoints",
                self.pending_with_checkpoint
            )?;
        }
        for RunningProgress {
            job,
            eta_seconds,
            holder_gone,
            checkpoint_step,
        } in &self.running
        {
            let eta = match holder_gone {
                Some(why) => format!("holder gone ({why}): the next run claims it at once"),
                None => eta_seconds.map_or("eta -".into(), |s| format!("eta {}", clock(s))),
            };
            let beat = job
                .heartbeat_age_seconds
                .map_or(String::new(), |s| format!(", heartbeat {s:.0}s ago"));
            let saved =
                checkpoint_step.map_or(String::new(), |s| format!(", checkpoint at step {s}"));
            writeln!(
                f,
                "  running {} {} {} seed {}: step {}/{} ({:.0}%), {} elapsed, {eta}{beat}{saved} ({})",
                job.job_key,
                job.method,
                job.env,
                job.seed,
                job.step,
                job.total_steps,
                100.0 * job.step as f64 / job.total_steps.max(1) as f64,
                clock(job.elapsed_seconds),
                job.worker
            )?;
        }
        for FailedJob {
            job_key,
            method,
            env,
            error,
        } in &self.failed
        {
            writeln!(f, "  failed {job_key} ({method} on {env}): {error}")?;
        }
        Ok(())
    }
}

/// One job: its row and its learning curve.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JobReport {
    pub job_key: String,
    #[serde(flatten)]
    pub job: JobRow,
    pub evals: Vec<StoredEval>,
}

impl JobReport {
    /// Job `key` of the database at `db`, or the job a rekeying gave the key `key` had.
    pub fn of(catalog: &Arc<Catalog>, db: &Path, key: &str) -> Result<Self> {
        let store = open(catalog, db)?;
        let key = match store.job(key)? {
            Some(_) => key.to_string(),
            None => store.renamed(key)?.unwrap_or_else(|| key.to_string()),
        };
        let Some(job) = store.job(&key)? else {
            bail!(
                "no job `{key}` in {} (savo-sweep list SPEC shows keys)",
                db.display()
            )
        };
        Ok(Self {
            evals: store.evals(&key)?,
            job_key: key,
            job,
        })
    }
}

impl fmt::Display for JobReport {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        let job = &self.job;
        writeln!(
            f,
            "job {}: {} on {}, seed {}, {} (attempts: {}, {:.1} s)",
            self.job_key,
            job.method,
            job.env,
            job.seed,
            job.status.as_str(),
            job.attempts,
            job.wall_seconds
        )?;
        if let Some(worker) = job.worker.as_deref().filter(|w| !w.is_empty()) {
            writeln!(f, "worker: {worker}")?;
        }
        if let Some(error) = job.error.as_deref().filter(|e| !e.is_empty()) {
            writeln!(f, "error: {error}")?;
        }
        writeln!(f, "config: {}", job.config)?;
        write!(f, "{}", Curve(&self.evals))
    }
}

/// A learning curve as a table of step, mean return and its spread.
pub struct Curve<'a>(pub &'a [StoredEval]);

impl fmt::Display for Curve<'_> {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        writeln!(f, "{:>10}  {:>12}  {:>10}", "step", "return", "std")?;
        for e in self.0 {
            writeln!(
                f,
                "{:>10}  {:>12.2}  {:>10.2}",
                e.step, e.return_mean, e.return_std
            )?;
        }
        Ok(())
    }
}

/// Two databases' done jobs compared by key, their numbers bit for bit: what a refactor or
/// another build must leave unchanged (`sweeps/check.toml` run with each build).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CompareReport {
    pub database: String,
    pub other: String,
    /// Done in both, with the same evaluations and metric values.
    pub identical: usize,
    /// Done in both, with some number different: "key (method on env)".
    pub differing: Vec<String>,
    /// Done in one database only.
    pub only_in_database: Vec<String>,
    pub only_in_other: Vec<String>,
    /// Metrics stored for a job done in both by one database only (a newer build's
    /// diagnostics): not compared, named.
    pub metrics_only_in_database: BTreeSet<String>,
    pub metrics_only_in_other: BTreeSet<String>,
    /// Evaluations and metric values compared.
    pub evals: usize,
    pub metric_values: usize,
}

impl CompareReport {
    pub fn of(catalog: &Arc<Catalog>, db: &Path, other: &Path) -> Result<Self> {
        let (a, b) = (
            open(catalog, db)?.done_numbers()?,
            open(catalog, other)?.done_numbers()?,
        );
        let label = |key: &str, n: &StoredNumbers| format!("{key} ({} on {})", n.method, n.env);
        let only = |x: &BTreeMap<String, StoredNumbers>, y: &BTreeMap<String, StoredNumbers>| {
            x.iter()
                .filter(|(k, _)| !y.contains_key(*k))
                .map(|(k, n)| label(k, n))
                .collect()
        };
        let mut report = Self {
            database: db.display().to_string(),
            other: other.display().to_string(),
            identical: 0,
            differing: Vec::new(),
            only_in_database: only(&a, &b),
            only_in_other: only(&b, &a),
            metrics_only_in_database: BTreeSet::new(),
            metrics_only_in_other: BTreeSet::new(),
            evals: 0,
            metric_values: 0,
        };
        for (key, numbers) in &a {
            let Some(theirs) = b.get(key) else { continue };
            let (ours, their_names) = (numbers.metric_names(), theirs.metric_names());
            let one_sided = |x: &BTreeSet<&str>, y: &BTreeSet<&str>| -> Vec<String> {
                x.difference(y).map(|n| n.to_string()).collect()
            };
            report
                .metrics_only_in_database
                .extend(one_sided(&ours, &their_names));
            report
                .metrics_only_in_other
                .extend(one_sided(&their_names, &ours));
            report.evals += numbers.evals.len();
            report.metric_values += numbers
                .metrics
                .iter()
                .filter(|(_, name, _)| their_names.contains(name.as_str()))
                .count();
            if numbers.same_bits(theirs) {
                report.identical += 1;
            } else {
                report.differing.push(label(key, numbers));
            }
        }
        Ok(report)
    }

    /// True when every job done in both holds the same numbers.
    pub fn agrees(&self) -> bool {
        self.differing.is_empty()
    }
}

impl fmt::Display for CompareReport {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        writeln!(
            f,
            "{} against {}: {} job(s) done in both, {} identical bit for bit, {} differing \
             ({} evaluations and {} metric values compared)",
            self.database,
            self.other,
            self.identical + self.differing.len(),
            self.identical,
            self.differing.len(),
            self.evals,
            self.metric_values
        )?;
        for (what, keys) in [
            ("differs", &self.differing),
            ("done only in the first", &self.only_in_database),
            ("done only in the second", &self.only_in_other),
        ] {
            for key in keys {
                writeln!(f, "  {what}: {key}")?;
            }
        }
        for (which, names) in [
            ("first", &self.metrics_only_in_database),
            ("second", &self.metrics_only_in_other),
        ] {
            if !names.is_empty() {
                let names: Vec<&str> = names.iter().map(String::as_str).collect();
                writeln!(
                    f,
                    "  metrics stored by the {which} only (not compared): {}",
                    names.join(", ")
                )?;
            }
        }
        Ok(())
    }
}

/// The store at `db`, which must exist: a report never creates a database.
fn open(catalog: &Arc<Catalog>, db: &Path) -> Result<Store> {
    if !db.exists() {
        bail!("no database at {}", db.display());
    }
    Ok(Store::open(db, catalog)?)
}

/// `seconds` as h:mm:ss.
fn clock(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_database_or_job_is_named_and_an_empty_one_reports_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("r.sqlite");
        let catalog = Catalog::builtin();
        let err = JobReport::of(&catalog, &db, "abc").unwrap_err().to_string();
        assert!(
            err.contains("no database") && err.contains("r.sqlite"),
            "{err}"
        );
        assert!(!db.exists(), "a report created the database");
        Store::open(&db, &catalog).unwrap();
        let err = JobReport::of(&catalog, &db, "abc").unwrap_err().to_string();
        assert!(err.contains("`abc`"), "{err}");
        let report = StatusReport::of(&catalog, &db, None).unwrap();
        assert_eq!((report.total, report.failed.len()), (0, 0));
        let json = serde_json::to_value(&report).unwrap();
        assert_eq!(json["total"], 0);
        assert!(json["counts"].as_object().unwrap().is_empty(), "{json}");
    }

    #[test]
    fn clock_reads_hours_minutes_seconds() {
        assert_eq!(clock(3725.4), "1:02:05");
        assert_eq!(clock(-3.0), "0:00:00");
    }
}
