//! The result database: SQLite, WAL mode, a schema users query directly (docs/reference/database.md).
//!
//! Opening never drops or rewrites stored rows; the schema is created if missing and its
//! version checked. Timestamps are UTC ISO-8601 text written by SQLite itself.

use crate::catalog::Catalog;
use crate::train::TrainSummary;
use rusqlite::{Connection, TransactionBehavior, params};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};
use thiserror::Error;

mod merge;
mod queries;
mod queue;
mod rekey;
mod schema;
mod writes;

pub use merge::MergeReport;
pub use queries::{DoneJob, FailedJob, JobRow, JobValues, StoredEval, StoredNumbers};
use rekey::Rekeyed;
use schema::{MIGRATIONS, SCHEMA};

pub const SCHEMA_VERSION: i64 = 7;
pub const DEFAULT_DB: &str = "results/results.sqlite";

#[derive(Debug, Error)]
pub enum StoreError {
    #[error("database {path}")]
    Sqlite {
        path: PathBuf,
        #[source]
        source: rusqlite::Error,
    },
    #[error("cannot create the folder of database {path}")]
    Folder {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "database {path} has schema version {found}, newer than this savo's {SCHEMA_VERSION}: upgrade savo"
    )]
    NewerSchema { path: PathBuf, found: i64 },
    #[error("no database at {path}")]
    Missing { path: PathBuf },
    #[error("database {path}: job {job_key}'s stored {column} is not valid JSON of its kind")]
    CorruptJson {
        path: PathBuf,
        job_key: String,
        column: &'static str,
        #[source]
        source: serde_json::Error,
    },
    #[error("cannot merge {path} into itself")]
    MergeIntoItself { path: PathBuf },
    #[error(
        "{path}: {} job key(s) stored with a different configuration here (nothing was merged): {}",
        keys.len(),
        keys.join(", ")
    )]
    ConfigConflict { path: PathBuf, keys: Vec<String> },
}

/// A value stored as JSON text in column `column` of job `job_key`'s rows in the database at
/// `path`, parsed: an error naming the job and the column when the text is not JSON of that
/// shape, rather than a default that a report would draw.
fn parse_json<T: serde::de::DeserializeOwned>(
    path: &Path,
    job_key: &str,
    column: &'static str,
    text: &str,
) -> Result<T, StoreError> {
    serde_json::from_str(text).map_err(|source| StoreError::CorruptJson {
        path: path.to_path_buf(),
        job_key: job_key.to_string(),
        column,
        source,
    })
}

/// The tables of what a job's attempt produced, cleared when another attempt starts.
const RESULT_TABLES: [&str; 3] = ["eval_metrics", "q_probes", "evals"];

/// Who claims a job: a worker (one `run` process) and what it runs with.
#[derive(Debug, Clone, PartialEq)]
pub struct Claim {
    /// Unique per process: host, pid and start time.
    pub worker: String,
    pub device: String,
    pub git_commit: String,
}

/// Seconds per unit of work of one job shape, measured on one thread by `sweep::cost`: a
/// `cost_rates` row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rates {
    /// One transition while learning: acting on every copy and stepping them, per copy.
    pub transition: f64,
    /// One gradient update.
    pub update: f64,
    /// One evaluation step (a single copy, noise-free).
    pub eval_step: f64,
    /// Acting rules evaluated at each evaluation: the agent's own and its variants (SAVO's
    /// actor 0 alone).
    pub eval_rules: usize,
}

/// A finished job's peak memory.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PeakMemory {
    /// The whole process's resident peak (every job in it), where the OS reports it.
    pub process_mb: Option<f64>,
    /// The job's own peak heap, counted on its thread ([`crate::memory`]).
    pub job_mb: Option<f64>,
}

/// Status of a job row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Pending,
    Running,
    Done,
    Failed,
}

impl Status {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Pending => "pending",
            Self::Running => "running",
            Self::Done => "done",
            Self::Failed => "failed",
        }
    }

    fn parse(text: &str) -> Self {
        match text {
            "running" => Self::Running,
            "done" => Self::Done,
            "failed" => Self::Failed,
            _ => Self::Pending,
        }
    }
}

/// How a job's attempt ended.
#[derive(Debug, Clone)]
pub enum Outcome {
    Done(TrainSummary),
    Failed(String),
    /// Stopped on request (Ctrl-C, SIGTERM): pending again, for any run to take up.
    Interrupted,
}

/// One point of a stored learning curve, with its job's identity (for reports).
#[derive(Debug, Clone)]
pub struct CurvePoint {
    pub job_key: String,
    pub method: String,
    pub env: String,
    pub seed: u64,
    pub config: Value,
    pub step: u64,
    pub return_mean: f64,
}

/// What a done job ended with, beside its last return.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JobFinal {
    pub wall_seconds: f64,
    pub env_steps: Option<u64>,
    pub param_count: Option<u64>,
    /// The job's own peak heap (`peak_job_mb`), where it was recorded (schema 2 on).
    pub peak_job_mb: Option<f64>,
    /// The metrics of its last evaluation.
    pub metrics: Vec<(String, f64)>,
}

/// A running job's progress, as its stored evaluations and heartbeat tell it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RunningJob {
    pub job_key: String,
    pub method: String,
    pub env: String,
    pub seed: u64,
    pub worker: String,
    /// The env step it has reached: its run's last heartbeat's, or its latest stored
    /// evaluation's when that is later.
    pub step: u64,
    pub total_steps: u64,
    /// Since the attempt started.
    pub elapsed_seconds: f64,
    /// Since the worker last renewed its claim: past the lease, the worker is gone.
    pub heartbeat_age_seconds: Option<f64>,
}

impl RunningJob {
    /// Seconds left at the pace so far, once an evaluation past step 0 is stored.
    pub fn eta_seconds(&self) -> Option<f64> {
        (self.step > 0).then(|| {
            self.elapsed_seconds * (self.total_steps.saturating_sub(self.step)) as f64
                / self.step as f64
        })
    }
}

/// One stored Q-landscape probe with its job.
#[derive(Debug, Clone, PartialEq)]
pub struct ProbeRow {
    pub job_key: String,
    pub method: String,
    pub env: String,
    pub seed: u64,
    pub config: Value,
    pub step: u64,
    pub critic: String,
    pub grid: usize,
    pub dims: usize,
    pub baseline: Option<f64>,
    pub values: Vec<f64>,
    /// The list's proposals at the probe state (empty in databases from before schema 2).
    pub proposals: Vec<Vec<f64>>,
}

pub struct Store {
    conn: Connection,
    path: PathBuf,
    /// The catalog its jobs are read against: rekeying them, comparing shards' configs.
    catalog: Arc<Catalog>,
}

/// How long a statement waits for another connection's lock: SQLite's busy handler, and the
/// retries of [`retry_busy`] where SQLite does not call that handler.
const BUSY_TIMEOUT: Duration = Duration::from_secs(60);

/// Runs `statement` again while SQLite answers SQLITE_BUSY (or SQLITE_LOCKED), backing off
/// from 2 ms to at most 250 ms between tries, for up to [`BUSY_TIMEOUT`] in all; each retry is
/// logged. SQLite returns SQLITE_BUSY at once, without calling the busy handler, where a
/// connection must upgrade a lock it already holds, since waiting could deadlock: the case
/// met here (issue 39) is `PRAGMA journal_mode = WAL` on a brand-new database, whose switch
/// (`sqlite3BtreeSetVersion`) reads page 1 under a shared lock and then asks for an exclusive
/// one, while another connection opening the same file holds its own shared lock. Primary
/// code 5, no extended code: "database is locked".
fn retry_busy<T>(
    path: &Path,
    what: &str,
    mut statement: impl FnMut() -> rusqlite::Result<T>,
) -> rusqlite::Result<T> {
    let started = Instant::now();
    let mut pause = Duration::from_millis(2);
    let mut tries = 1u32;
    loop {
        match statement() {
            Err(e) if is_busy(&e) && started.elapsed() < BUSY_TIMEOUT => {
                tracing::debug!(
                    "database {}: {what} found it busy (try {tries}, {e}); again in {pause:?}",
                    path.display()
                );
                std::thread::sleep(pause);
                pause = (pause * 2).min(Duration::from_millis(250));
                tries += 1;
            }
            result => return result,
        }
    }
}

fn is_busy(error: &rusqlite::Error) -> bool {
    matches!(
        error.sqlite_error_code(),
        Some(rusqlite::ErrorCode::DatabaseBusy | rusqlite::ErrorCode::DatabaseLocked)
    )
}

impl Store {
    /// Opens (creating if needed) the database at `path`, in WAL mode, its jobs read against
    /// `catalog` (a database stored under an older key scheme is rekeyed by it).
    pub fn open(path: &Path, catalog: &Arc<Catalog>) -> Result<Self, StoreError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| StoreError::Folder {
                path: path.to_path_buf(),
                source,
            })?;
        }
        let sql = |source| StoreError::Sqlite {
            path: path.to_path_buf(),
            source,
        };
        let conn = Connection::open(path).map_err(sql)?;
        conn.busy_timeout(BUSY_TIMEOUT).map_err(sql)?;
        // The one statement seen to return SQLITE_BUSY past the busy handler (`retry_busy`).
        retry_busy(path, "switching to WAL", || {
            conn.pragma_update(None, "journal_mode", "WAL")
        })
        .map_err(sql)?;
        conn.pragma_update(None, "synchronous", "NORMAL")
            .map_err(sql)?;
        conn.pragma_update(None, "foreign_keys", "ON")
            .map_err(sql)?;
        // One transaction, so that runs opening a new or old database at once create or
        // upgrade it once. The version first: a newer database is refused before anything is
        // written to it.
        let tx = retry_busy(path, "BEGIN IMMEDIATE", || {
            rusqlite::Transaction::new_unchecked(&conn, TransactionBehavior::Immediate)
        })
        .map_err(sql)?;
        let found: Option<i64> = tx
            .query_row(
                "SELECT value FROM meta WHERE key = 'schema_version'",
                [],
                |r| r.get::<_, String>(0),
            )
            .ok()
            .and_then(|v| v.parse().ok());
        if let Some(v) = found.filter(|v| *v > SCHEMA_VERSION) {
            return Err(StoreError::NewerSchema {
                path: path.to_path_buf(),
                found: v,
            });
        }
        if found != Some(SCHEMA_VERSION) {
            tx.execute_batch(SCHEMA).map_err(sql)?;
            if let Some(v) = found {
                for migration in &MIGRATIONS[(v - 1) as usize..] {
                    migration.apply(&tx).map_err(sql)?;
                }
            }
            tx.execute(
                "INSERT INTO meta (key, value) VALUES ('schema_version', ?1)
                 ON CONFLICT (key) DO UPDATE SET value = excluded.value",
                [SCHEMA_VERSION.to_string()],
            )
            .map_err(sql)?;
            // Mirrored where SQLite tools look for it.
            tx.pragma_update(None, "user_version", SCHEMA_VERSION)
                .map_err(sql)?;
        }
        let rekeyed = rekey::to_current_scheme(&tx, path, catalog)?;
        // Committed by hand, so that a busy COMMIT can be retried; dropping `tx` afterwards
        // finds no transaction open and rolls nothing back.
        retry_busy(path, "COMMIT", || tx.execute_batch("COMMIT")).map_err(sql)?;
        drop(tx);
        Rekeyed::finish(rekeyed.as_ref(), path);
        Ok(Self {
            conn,
            path: path.to_path_buf(),
            catalog: catalog.clone(),
        })
    }

    /// The catalog this database's jobs are read against.
    pub fn catalog(&self) -> &Arc<Catalog> {
        &self.catalog
    }

    /// Records a sweep file as run: its name, description, path and text (the latest run's).
    pub fn record_sweep(
        &self,
        name: &str,
        description: Option<&str>,
        file: &Path,
        spec: &str,
    ) -> Result<(), StoreError> {
        self.conn
            .execute(
                "INSERT INTO sweeps (name, description, file, spec) VALUES (?1, ?2, ?3, ?4)
                 ON CONFLICT (name) DO UPDATE SET description = excluded.description,
                   file = excluded.file, spec = excluded.spec,
                   updated_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now')",
                params![name, description, file.display().to_string(), spec],
            )
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn err(&self, source: rusqlite::Error) -> StoreError {
        StoreError::Sqlite {
            path: self.path.clone(),
            source,
        }
    }

    /// Runs `f` in one transaction (the writer batches many records per commit).
    pub fn transaction<T>(
        &mut self,
        f: impl FnOnce(&Self) -> Result<T, StoreError>,
    ) -> Result<T, StoreError> {
        let busy = |what| retry_busy(&self.path, what, || self.conn.execute_batch(what));
        busy("BEGIN IMMEDIATE").map_err(|e| self.err(e))?;
        match f(self) {
            Ok(v) => {
                if let Err(e) = busy("COMMIT") {
                    let _ = self.conn.execute_batch("ROLLBACK");
                    return Err(self.err(e));
                }
                Ok(v)
            }
            Err(e) => {
                let _ = self.conn.execute_batch("ROLLBACK");
                Err(e)
            }
        }
    }
}

#[cfg(test)]
mod tests;
