//! The result database: SQLite, WAL mode, a schema users query directly (docs/reference/database.md).
//!
//! Opening never drops or rewrites stored rows; the schema is created if missing and its
//! version checked. Timestamps are UTC ISO-8601 text written by SQLite itself.

use crate::agent::QProbe;
use crate::sweep::cost::Rates;
use crate::train::{EvalRecord, JobSpec, TrainSummary};
use rusqlite::{Connection, OptionalExtension, TransactionBehavior, params};
use serde_json::Value;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::time::Duration;
use thiserror::Error;

mod merge;
pub use merge::MergeReport;

pub const SCHEMA_VERSION: i64 = 6;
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
    #[error("cannot merge {path} into itself")]
    MergeIntoItself { path: PathBuf },
    #[error(
        "{path}: {} job key(s) stored with a different configuration here (nothing was merged): {}",
        keys.len(),
        keys.join(", ")
    )]
    ConfigConflict { path: PathBuf, keys: Vec<String> },
}

/// One row per sweep a done job belongs to, with its last evaluation.
macro_rules! final_evals_view {
    () => {
        "CREATE VIEW IF NOT EXISTS final_evals AS
    SELECT sj.sweep, j.job_key, j.method, j.env, j.seed, j.config, e.step, e.return_mean,
           e.return_std
    FROM sweep_jobs sj JOIN jobs j ON j.job_key = sj.job_key
    JOIN evals e ON e.job_key = j.job_key
    WHERE j.status = 'done'
      AND e.step = (SELECT MAX(step) FROM evals WHERE job_key = j.job_key);
"
    };
}

/// The newest schema, created where missing.
macro_rules! schema {
    () => {
        concat!(
            "
CREATE TABLE IF NOT EXISTS meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS jobs (
    job_key          TEXT PRIMARY KEY,
    sweep            TEXT NOT NULL,
    method           TEXT NOT NULL,
    env              TEXT NOT NULL,
    seed             INTEGER NOT NULL,
    config           TEXT NOT NULL,
    status           TEXT NOT NULL DEFAULT 'pending'
                     CHECK (status IN ('pending', 'running', 'done', 'failed')),
    error            TEXT,
    created_at       TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    started_at       TEXT,
    finished_at      TEXT,
    wall_seconds     REAL,
    env_steps        INTEGER,
    steps_per_second REAL,
    param_count      INTEGER,
    peak_rss_mb      REAL,
    peak_job_mb      REAL,
    device           TEXT,
    git_commit       TEXT,
    worker           TEXT,
    heartbeat_at     TEXT,
    attempts         INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS jobs_by_method_env ON jobs (method, env);
CREATE INDEX IF NOT EXISTS jobs_by_status ON jobs (status);
CREATE TABLE IF NOT EXISTS sweeps (
    name        TEXT PRIMARY KEY,
    description TEXT,
    file        TEXT,
    spec        TEXT,
    created_at  TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    updated_at  TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
CREATE TABLE IF NOT EXISTS sweep_jobs (
    sweep   TEXT NOT NULL,
    job_key TEXT NOT NULL REFERENCES jobs (job_key) ON DELETE CASCADE,
    PRIMARY KEY (sweep, job_key)
);
CREATE INDEX IF NOT EXISTS sweep_jobs_by_job ON sweep_jobs (job_key);
CREATE TABLE IF NOT EXISTS attempts (
    job_key     TEXT NOT NULL REFERENCES jobs (job_key) ON DELETE CASCADE,
    attempt     INTEGER NOT NULL,
    worker      TEXT NOT NULL,
    started_at  TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    finished_at TEXT,
    outcome     TEXT CHECK (outcome IN ('done', 'failed', 'interrupted')),
    resumed_from INTEGER,
    PRIMARY KEY (job_key, attempt)
);
CREATE TABLE IF NOT EXISTS evals (
    job_key      TEXT NOT NULL REFERENCES jobs (job_key) ON DELETE CASCADE,
    step         INTEGER NOT NULL,
    return_mean  REAL NOT NULL,
    return_std   REAL NOT NULL,
    wall_seconds REAL NOT NULL,
    PRIMARY KEY (job_key, step)
);
CREATE TABLE IF NOT EXISTS eval_metrics (
    job_key TEXT NOT NULL REFERENCES jobs (job_key) ON DELETE CASCADE,
    step    INTEGER NOT NULL,
    name    TEXT NOT NULL,
    value   REAL NOT NULL,
    PRIMARY KEY (job_key, step, name)
);
CREATE INDEX IF NOT EXISTS eval_metrics_by_name ON eval_metrics (name, job_key);
CREATE TABLE IF NOT EXISTS cost_rates (
    host        TEXT NOT NULL,
    shape       TEXT NOT NULL,
    transition  REAL NOT NULL,
    update_step REAL NOT NULL,
    eval_step   REAL NOT NULL,
    eval_rules  INTEGER NOT NULL,
    measured_at TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    PRIMARY KEY (host, shape)
);
CREATE TABLE IF NOT EXISTS q_probes (
    job_key   TEXT NOT NULL REFERENCES jobs (job_key) ON DELETE CASCADE,
    step      INTEGER NOT NULL,
    critic    TEXT NOT NULL,
    grid      INTEGER NOT NULL,
    dims      INTEGER NOT NULL,
    baseline  REAL,
    obs       TEXT NOT NULL,
    q_values  TEXT NOT NULL,
    proposals TEXT,
    PRIMARY KEY (job_key, step, critic)
);
",
            final_evals_view!()
        )
    };
}

const SCHEMA: &str = schema!();

/// One step of an upgrade.
enum Migration {
    Sql(&'static str),
    /// A column of the newest schema, added unless an earlier step's rebuild of the table
    /// (from the newest schema) already has it.
    AddColumn {
        table: &'static str,
        column: &'static str,
        declaration: &'static str,
    },
}

/// What upgrades a database of version `i + 1` to `i + 2`, in order; [`SCHEMA`] itself is
/// always the newest version, for new databases.
const MIGRATIONS: [Migration; 5] = [
    // 1 -> 2: the job's own peak heap (Fig. 4d) and the proposals a_i of each Q-landscape probe.
    Migration::Sql(
        "ALTER TABLE jobs ADD COLUMN peak_job_mb REAL;
         ALTER TABLE q_probes ADD COLUMN proposals TEXT;",
    ),
    // 2 -> 3: claims by workers with heartbeats, and every attempt (the table is in SCHEMA).
    Migration::Sql(
        "ALTER TABLE jobs ADD COLUMN worker TEXT;
         ALTER TABLE jobs ADD COLUMN heartbeat_at TEXT;
         ALTER TABLE jobs ADD COLUMN attempts INTEGER NOT NULL DEFAULT 0;",
    ),
    // 3 -> 4: final_evals gets a row per sweep a job belongs to (the sweeps table and the new
    // indexes are in SCHEMA).
    Migration::Sql(concat!(
        "DROP VIEW IF EXISTS final_evals;",
        final_evals_view!()
    )),
    // 4 -> 5: deleting a job deletes its rows (ON DELETE CASCADE), and attempts may end
    // 'interrupted'. SQLite cannot alter a constraint: the tables that reference jobs are
    // rebuilt from the newest schema, their rows copied.
    Migration::Sql(concat!(
        "DROP VIEW IF EXISTS final_evals;
         DROP INDEX IF EXISTS sweep_jobs_by_job;
         DROP INDEX IF EXISTS eval_metrics_by_name;
         ALTER TABLE sweep_jobs RENAME TO v4_sweep_jobs;
         ALTER TABLE attempts RENAME TO v4_attempts;
         ALTER TABLE evals RENAME TO v4_evals;
         ALTER TABLE eval_metrics RENAME TO v4_eval_metrics;
         ALTER TABLE q_probes RENAME TO v4_q_probes;",
        schema!(),
        "INSERT INTO sweep_jobs (sweep, job_key) SELECT sweep, job_key FROM v4_sweep_jobs;
         INSERT INTO attempts (job_key, attempt, worker, started_at, finished_at, outcome)
           SELECT job_key, attempt, worker, started_at, finished_at, outcome FROM v4_attempts;
         INSERT INTO evals (job_key, step, return_mean, return_std, wall_seconds)
           SELECT job_key, step, return_mean, return_std, wall_seconds FROM v4_evals;
         INSERT INTO eval_metrics (job_key, step, name, value)
           SELECT job_key, step, name, value FROM v4_eval_metrics;
         INSERT INTO q_probes (job_key, step, critic, grid, dims, baseline, obs, q_values,
                               proposals)
           SELECT job_key, step, critic, grid, dims, baseline, obs, q_values, proposals
           FROM v4_q_probes;
         DROP TABLE v4_sweep_jobs;
         DROP TABLE v4_attempts;
         DROP TABLE v4_evals;
         DROP TABLE v4_eval_metrics;
         DROP TABLE v4_q_probes;"
    )),
    // 5 -> 6: the env step an attempt resumed from (its checkpoint's), NULL from the start.
    Migration::AddColumn {
        table: "attempts",
        column: "resumed_from",
        declaration: "INTEGER",
    },
];

impl Migration {
    fn apply(&self, tx: &rusqlite::Transaction) -> rusqlite::Result<()> {
        match self {
            Self::Sql(sql) => tx.execute_batch(sql),
            Self::AddColumn {
                table,
                column,
                declaration,
            } => {
                let exists: bool = tx.query_row(
                    &format!(
                        "SELECT COUNT(*) > 0 FROM pragma_table_info('{table}') WHERE name = ?1"
                    ),
                    [column],
                    |r| r.get(0),
                )?;
                if exists {
                    Ok(())
                } else {
                    tx.execute_batch(&format!(
                        "ALTER TABLE {table} ADD COLUMN {column} {declaration}"
                    ))
                }
            }
        }
    }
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

/// A finished job's peak memory.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PeakMemory {
    /// The whole process's resident peak (every job in it), where the OS reports it.
    pub process_mb: Option<f64>,
    /// The job's own peak heap, counted on its thread ([`crate::memory`]).
    pub job_mb: Option<f64>,
}

/// Status of a job row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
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
}

impl Store {
    /// Opens (creating if needed) the database at `path`, in WAL mode.
    pub fn open(path: &Path) -> Result<Self, StoreError> {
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
        conn.busy_timeout(Duration::from_secs(60)).map_err(sql)?;
        conn.pragma_update(None, "journal_mode", "WAL")
            .map_err(sql)?;
        conn.pragma_update(None, "synchronous", "NORMAL")
            .map_err(sql)?;
        conn.pragma_update(None, "foreign_keys", "ON")
            .map_err(sql)?;
        // One transaction, so that runs opening a new or old database at once create or
        // upgrade it once. The version first: a newer database is refused before anything is
        // written to it.
        let tx = rusqlite::Transaction::new_unchecked(&conn, TransactionBehavior::Immediate)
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
        tx.commit().map_err(sql)?;
        Ok(Self {
            conn,
            path: path.to_path_buf(),
        })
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
        self.conn
            .execute_batch("BEGIN IMMEDIATE")
            .map_err(|e| self.err(e))?;
        match f(self) {
            Ok(v) => {
                self.conn.execute_batch("COMMIT").map_err(|e| self.err(e))?;
                Ok(v)
            }
            Err(e) => {
                let _ = self.conn.execute_batch("ROLLBACK");
                Err(e)
            }
        }
    }

    /// Adds every job not yet stored as pending, and links all of them to `sweep`.
    pub fn register(&mut self, sweep: &str, jobs: &[JobSpec]) -> Result<(), StoreError> {
        self.transaction(|store| {
            for job in jobs {
                let key = job.key();
                let config =
                    serde_json::to_string(&job.config.to_map()).expect("config serializes");
                store
                    .conn
                    .execute(
                        "INSERT OR IGNORE INTO jobs (job_key, sweep, method, env, seed, config)
                         VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                        params![key, sweep, job.method, job.env, job.seed as i64, config],
                    )
                    .map_err(|e| store.err(e))?;
                store
                    .conn
                    .execute(
                        "INSERT OR IGNORE INTO sweep_jobs (sweep, job_key) VALUES (?1, ?2)",
                        params![sweep, key],
                    )
                    .map_err(|e| store.err(e))?;
            }
            Ok(())
        })
    }

    /// Status of each stored job among `keys` (absent keys are not stored).
    pub fn statuses(&self, keys: &[String]) -> Result<HashMap<String, Status>, StoreError> {
        let mut stmt = self
            .conn
            .prepare_cached("SELECT status FROM jobs WHERE job_key = ?1")
            .map_err(|e| self.err(e))?;
        let mut out = HashMap::new();
        for key in keys {
            let status: Option<String> = stmt
                .query_row([key], |r| r.get(0))
                .optional()
                .map_err(|e| self.err(e))?;
            if let Some(s) = status {
                out.insert(key.clone(), Status::parse(&s));
            }
        }
        Ok(out)
    }

    /// Marks a job running and clears what an interrupted or failed earlier attempt left.
    /// Claims `key` for `worker` if it is pending, or running with a heartbeat older than
    /// `lease_seconds` (its worker died): atomically, clearing what an earlier attempt stored.
    /// Returns the attempt number, or `None` when the job is done, failed or alive elsewhere.
    pub fn claim(
        &mut self,
        key: &str,
        claim: &Claim,
        lease_seconds: f64,
        resume_from: Option<u64>,
    ) -> Result<Option<i64>, StoreError> {
        self.transaction(|s| {
            let e = |e| s.err(e);
            let attempt: Option<i64> = s
                .conn
                .query_row(
                    "UPDATE jobs SET status = 'running', error = NULL, finished_at = NULL,
                     started_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now'),
                     heartbeat_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now'), env_steps = NULL,
                     worker = ?2, device = ?3, git_commit = ?4, attempts = attempts + 1
                     WHERE job_key = ?1
                       AND (status = 'pending'
                            OR (status = 'running'
                                AND (heartbeat_at IS NULL
                                     OR julianday(heartbeat_at) < julianday('now') - ?5 / 86400.0)))
                     RETURNING attempts",
                    params![
                        key,
                        claim.worker,
                        claim.device,
                        claim.git_commit,
                        lease_seconds
                    ],
                    |r| r.get(0),
                )
                .optional()
                .map_err(e)?;
            if let Some(attempt) = attempt {
                s.clear_results(key, resume_from)?;
                s.conn
                    .execute(
                        "INSERT INTO attempts (job_key, attempt, worker, resumed_from)
                         VALUES (?1, ?2, ?3, ?4)",
                        params![key, attempt, claim.worker, resume_from.map(|s| s as i64)],
                    )
                    .map_err(e)?;
            }
            Ok(attempt)
        })
    }

    /// Deletes what earlier attempts of job `key` recorded after env step `kept_through`
    /// (everything, for `None`): an attempt resuming from a checkpoint keeps what came before.
    pub fn clear_results(&self, key: &str, kept_through: Option<u64>) -> Result<(), StoreError> {
        let after = kept_through.map_or(-1, |s| s as i64);
        for table in RESULT_TABLES {
            self.conn
                .execute(
                    &format!("DELETE FROM {table} WHERE job_key = ?1 AND step > ?2"),
                    params![key, after],
                )
                .map_err(|e| self.err(e))?;
        }
        Ok(())
    }

    /// Attempt `attempt` of job `key`, claimed to resume from a checkpoint that proved
    /// unreadable, starts from step 0 instead: every earlier row goes.
    pub fn start_over(&self, key: &str, attempt: i64) -> Result<(), StoreError> {
        self.clear_results(key, None)?;
        self.conn
            .execute(
                "UPDATE attempts SET resumed_from = NULL WHERE job_key = ?1 AND attempt = ?2",
                params![key, attempt],
            )
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// Marks `keys`' failed jobs pending again (a new run retries them).
    pub fn retry_failed(&mut self, keys: &[String]) -> Result<usize, StoreError> {
        self.transaction(|s| {
            let mut stmt = s
                .conn
                .prepare_cached(
                    "UPDATE jobs SET status = 'pending' WHERE job_key = ?1 AND status = 'failed'",
                )
                .map_err(|e| s.err(e))?;
            let mut n = 0;
            for key in keys {
                n += stmt.execute([key]).map_err(|e| s.err(e))?;
            }
            Ok(n)
        })
    }

    /// Every commit synced to disk (`synchronous = FULL`; WAL's default NORMAL can lose the
    /// last commits in a power loss), for a writer whose commits checkpoint files rely on.
    pub fn set_synchronous_full(&self) -> Result<(), StoreError> {
        self.conn
            .pragma_update(None, "synchronous", "FULL")
            .map_err(|e| self.err(e))
    }

    /// Whether `worker` holds job `key` in state `status` (a worker whose job was taken over
    /// must not touch the new holder's checkpoint).
    pub fn held(&self, key: &str, worker: &str, status: &str) -> Result<bool, StoreError> {
        self.conn
            .query_row(
                "SELECT COUNT(*) > 0 FROM jobs WHERE job_key = ?1 AND worker = ?2 AND status = ?3",
                params![key, worker, status],
                |r| r.get(0),
            )
            .map_err(|e| self.err(e))
    }

    /// Renews the heartbeat of every job `worker` is running, with the env step each of
    /// `steps` has reached (a running job's `env_steps`).
    pub fn heartbeat(&mut self, worker: &str, steps: &[(String, u64)]) -> Result<(), StoreError> {
        self.transaction(|s| {
            let e = |e| s.err(e);
            s.conn
                .execute(
                    "UPDATE jobs SET heartbeat_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now')
                     WHERE worker = ?1 AND status = 'running'",
                    [worker],
                )
                .map_err(e)?;
            for (key, step) in steps {
                s.conn
                    .execute(
                        "UPDATE jobs SET env_steps = ?3
                         WHERE job_key = ?1 AND worker = ?2 AND status = 'running'",
                        params![key, worker, *step as i64],
                    )
                    .map_err(e)?;
            }
            Ok(())
        })
    }

    /// The runs holding running jobs, each with its jobs' keys.
    pub fn holders(&self) -> Result<BTreeMap<String, Vec<String>>, StoreError> {
        let e = |e| self.err(e);
        let mut stmt = self
            .conn
            .prepare(
                "SELECT worker, job_key FROM jobs
                 WHERE status = 'running' AND worker IS NOT NULL ORDER BY job_key",
            )
            .map_err(e)?;
        let rows = stmt
            .query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, String>(1)?)))
            .map_err(e)?;
        let mut holders: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for row in rows {
            let (worker, key) = row.map_err(e)?;
            holders.entry(worker).or_default().push(key);
        }
        Ok(holders)
    }

    /// Lets the next claim take `worker`'s running jobs at once, as if their lease had run out
    /// (the run is known to be gone); returns how many.
    pub fn expire(&self, worker: &str) -> Result<usize, StoreError> {
        self.conn
            .execute(
                "UPDATE jobs SET heartbeat_at = NULL WHERE worker = ?1 AND status = 'running'",
                [worker],
            )
            .map_err(|e| self.err(e))
    }

    /// Gives `worker`'s running jobs back (pending, their attempts ended `interrupted`), for a
    /// run that cannot go on; returns how many.
    pub fn release(&mut self, worker: &str) -> Result<usize, StoreError> {
        self.transaction(|s| {
            let e = |e| s.err(e);
            s.conn
                .execute(
                    "UPDATE attempts SET finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now'),
                     outcome = 'interrupted'
                     WHERE worker = ?1 AND finished_at IS NULL
                       AND job_key IN (SELECT job_key FROM jobs
                                       WHERE worker = ?1 AND status = 'running')",
                    [worker],
                )
                .map_err(e)?;
            s.conn
                .execute(
                    "UPDATE jobs SET status = 'pending', worker = NULL, heartbeat_at = NULL
                     WHERE worker = ?1 AND status = 'running'",
                    [worker],
                )
                .map_err(e)
        })
    }

    pub fn add_eval(&self, key: &str, record: &EvalRecord) -> Result<(), StoreError> {
        let e = |e| self.err(e);
        self.conn
            .prepare_cached(
                "INSERT OR REPLACE INTO evals (job_key, step, return_mean, return_std, wall_seconds)
                 VALUES (?1, ?2, ?3, ?4, ?5)",
            )
            .map_err(e)?
            .execute(params![
                key,
                record.step as i64,
                record.return_mean,
                record.return_std,
                record.wall_seconds
            ])
            .map_err(e)?;
        let mut stmt = self
            .conn
            .prepare_cached(
                "INSERT OR REPLACE INTO eval_metrics (job_key, step, name, value) VALUES (?1, ?2, ?3, ?4)",
            )
            .map_err(e)?;
        for (name, value) in &record.metrics {
            stmt.execute(params![key, record.step as i64, name, value])
                .map_err(e)?;
        }
        Ok(())
    }

    pub fn add_probe(
        &self,
        key: &str,
        step: u64,
        obs: &[f32],
        probe: &QProbe,
    ) -> Result<(), StoreError> {
        let e = |e| self.err(e);
        let json = |v: &[f32]| serde_json::to_string(v).expect("floats serialize");
        self.conn
            .prepare_cached(
                "INSERT OR REPLACE INTO q_probes
                 (job_key, step, critic, grid, dims, baseline, obs, q_values, proposals)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
            )
            .map_err(e)?
            .execute(params![
                key,
                step as i64,
                probe.critic,
                probe.grid as i64,
                probe.dims as i64,
                probe.baseline.map(f64::from),
                json(obs),
                json(&probe.values),
                serde_json::to_string(&probe.proposals).expect("floats serialize")
            ])
            .map_err(e)?;
        Ok(())
    }

    /// Ends `worker`'s attempt at `key` (a job reclaimed by another worker meanwhile is left
    /// to it).
    pub fn finish(
        &self,
        key: &str,
        worker: &str,
        outcome: &Outcome,
        memory: &PeakMemory,
    ) -> Result<(), StoreError> {
        let e = |e| self.err(e);
        let name = match outcome {
            Outcome::Done(_) => "done",
            Outcome::Failed(_) => "failed",
            Outcome::Interrupted => "interrupted",
        };
        self.conn
            .execute(
                "UPDATE attempts SET finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now'), outcome = ?3
                 WHERE job_key = ?1 AND worker = ?2 AND finished_at IS NULL",
                params![key, worker, name],
            )
            .map_err(e)?;
        match outcome {
            Outcome::Done(s) => self.conn.execute(
                "UPDATE jobs SET status = 'done', error = NULL,
                 finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now'), wall_seconds = ?2,
                 env_steps = ?3, steps_per_second = ?4, param_count = ?5, peak_rss_mb = ?6,
                 peak_job_mb = ?7
                 WHERE job_key = ?1 AND worker = ?8",
                params![
                    key,
                    s.wall_seconds,
                    s.env_steps as i64,
                    s.steps_per_second,
                    s.param_count as i64,
                    memory.process_mb,
                    memory.job_mb,
                    worker
                ],
            ),
            Outcome::Failed(message) => self.conn.execute(
                "UPDATE jobs SET status = 'failed', error = ?2,
                 finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now'),
                 wall_seconds = (julianday('now') - julianday(started_at)) * 86400.0
                 WHERE job_key = ?1 AND worker = ?3",
                params![key, message, worker],
            ),
            Outcome::Interrupted => self.conn.execute(
                "UPDATE jobs SET status = 'pending', worker = NULL, heartbeat_at = NULL
                 WHERE job_key = ?1 AND worker = ?2",
                params![key, worker],
            ),
        }
        .map_err(e)?;
        Ok(())
    }

    /// Job counts per status, for one sweep or all jobs.
    pub fn summary(&self, sweep: Option<&str>) -> Result<Vec<(String, i64)>, StoreError> {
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

    /// Stores rates timed on `host`, replacing earlier ones of the same shapes.
    pub fn save_cost_rates(
        &mut self,
        host: &str,
        rates: &BTreeMap<String, Rates>,
    ) -> Result<(), StoreError> {
        self.transaction(|s| {
            for (shape, r) in rates {
                s.conn
                    .execute(
                        "INSERT OR REPLACE INTO cost_rates
                         (host, shape, transition, update_step, eval_step, eval_rules)
                         VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                        params![
                            host,
                            shape,
                            r.transition,
                            r.update,
                            r.eval_step,
                            r.eval_rules as i64
                        ],
                    )
                    .map_err(|e| s.err(e))?;
            }
            Ok(())
        })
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
    pub fn failures(
        &self,
        sweep: Option<&str>,
    ) -> Result<Vec<(String, String, String, String)>, StoreError> {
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
                Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?))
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
                let config: String = r.get(4)?;
                Ok(CurvePoint {
                    job_key: r.get(0)?,
                    method: r.get(1)?,
                    env: r.get(2)?,
                    seed: r.get::<_, i64>(3)? as u64,
                    config: serde_json::from_str(&config).unwrap_or(Value::Null),
                    step: r.get::<_, i64>(5)? as u64,
                    return_mean: r.get(6)?,
                })
            })
            .map_err(|e| self.err(e))?;
        rows.collect::<Result<_, _>>().map_err(|e| self.err(e))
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
                let json = |i: usize| -> rusqlite::Result<Option<String>> { r.get(i) };
                Ok(ProbeRow {
                    job_key: r.get(0)?,
                    method: r.get(1)?,
                    env: r.get(2)?,
                    seed: r.get::<_, i64>(3)? as u64,
                    config: serde_json::from_str(&r.get::<_, String>(4)?).unwrap_or(Value::Null),
                    step: r.get::<_, i64>(5)? as u64,
                    critic: r.get(6)?,
                    grid: r.get::<_, i64>(7)? as usize,
                    dims: r.get::<_, i64>(8)? as usize,
                    baseline: r.get(9)?,
                    values: json(10)?
                        .and_then(|s| serde_json::from_str(&s).ok())
                        .unwrap_or_default(),
                    proposals: json(11)?
                        .and_then(|s| serde_json::from_str(&s).ok())
                        .unwrap_or_default(),
                })
            })
            .map_err(|e| self.err(e))?;
        rows.collect::<Result<_, _>>().map_err(|e| self.err(e))
    }

    /// Raw access for queries the API does not cover (tests, ad-hoc reports).
    pub fn connection(&self) -> &Connection {
        &self.conn
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Map;

    fn claim(worker: &str) -> Claim {
        Claim {
            worker: worker.into(),
            device: "flex".into(),
            git_commit: "abc".into(),
        }
    }

    fn job(seed: u64) -> JobSpec {
        JobSpec::resolve("td3", "pendulum", seed, &Map::new()).unwrap()
    }

    #[test]
    fn round_trips_jobs_evals_and_outcomes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/results.sqlite");
        let mut store = Store::open(&path).unwrap();
        let jobs = [job(0), job(1)];
        store.register("s", &jobs).unwrap();
        store.register("s", &jobs).unwrap();
        let keys: Vec<String> = jobs.iter().map(JobSpec::key).collect();
        assert!(
            store
                .statuses(&keys)
                .unwrap()
                .values()
                .all(|s| *s == Status::Pending)
        );

        assert_eq!(
            store.claim(&keys[0], &claim("w"), 60.0, None).unwrap(),
            Some(1)
        );
        let record = EvalRecord {
            step: 10,
            return_mean: -5.5,
            return_std: 1.25,
            wall_seconds: 0.5,
            metrics: vec![("regret".into(), 0.25)],
        };
        store.add_eval(&keys[0], &record).unwrap();
        let summary = TrainSummary {
            env_steps: 10,
            wall_seconds: 1.0,
            steps_per_second: 10.0,
            param_count: 7,
            final_return: -5.5,
        };
        store
            .finish(
                &keys[0],
                "w",
                &Outcome::Done(summary),
                &PeakMemory {
                    process_mb: Some(12.0),
                    job_mb: Some(3.0),
                },
            )
            .unwrap();
        assert_eq!(
            store.claim(&keys[1], &claim("w"), 60.0, None).unwrap(),
            Some(1)
        );
        store
            .finish(
                &keys[1],
                "w",
                &Outcome::Failed("boom".into()),
                &PeakMemory::default(),
            )
            .unwrap();
        drop(store);

        let store = Store::open(&path).unwrap();
        let statuses = store.statuses(&keys).unwrap();
        assert_eq!(statuses[&keys[0]], Status::Done);
        assert_eq!(statuses[&keys[1]], Status::Failed);
        let curves = store.curves(Some("s")).unwrap();
        assert_eq!(curves.len(), 1);
        assert_eq!((curves[0].step, curves[0].return_mean), (10, -5.5));
        assert_eq!(curves[0].config["gamma"], serde_json::json!(0.99));
        let (name, value): (String, f64) = store
            .connection()
            .query_row("SELECT name, value FROM eval_metrics", [], |r| {
                Ok((r.get(0)?, r.get(1)?))
            })
            .unwrap();
        assert_eq!((name.as_str(), value), ("regret", 0.25));
        assert_eq!(store.failures(None).unwrap()[0].3, "boom");
        // A job shared by two sweeps has a final_evals row in each.
        let mut store = store;
        store.register("t", &jobs[..1]).unwrap();
        let sweeps: Vec<String> = store
            .connection()
            .prepare("SELECT sweep FROM final_evals ORDER BY sweep")
            .unwrap()
            .query_map([], |r| r.get(0))
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(sweeps, ["s", "t"]);
        store
            .record_sweep("s", Some("d"), Path::new("s.toml"), "[sweep]")
            .unwrap();
        store
            .record_sweep("s", Some("d2"), Path::new("s.toml"), "[sweep]\n")
            .unwrap();
        let (description, spec): (String, String) = store
            .connection()
            .query_row("SELECT description, spec FROM sweeps", [], |r| {
                Ok((r.get(0)?, r.get(1)?))
            })
            .unwrap();
        assert_eq!((description.as_str(), spec.as_str()), ("d2", "[sweep]\n"));
        let version: i64 = store
            .connection()
            .query_row("PRAGMA user_version", [], |r| r.get(0))
            .unwrap();
        assert_eq!(version, SCHEMA_VERSION);
        let mut summary = store.summary(Some("s")).unwrap();
        summary.sort();
        assert_eq!(summary, vec![("done".into(), 1), ("failed".into(), 1)]);
    }

    #[test]
    fn a_claim_resuming_from_a_checkpoint_keeps_the_rows_up_to_its_step() {
        let dir = tempfile::tempdir().unwrap();
        let mut store = Store::open(&dir.path().join("r.sqlite")).unwrap();
        let j = job(0);
        store.register("s", std::slice::from_ref(&j)).unwrap();
        store.claim(&j.key(), &claim("a"), 60.0, None).unwrap();
        for step in [0, 100, 200, 300] {
            let record = EvalRecord {
                step,
                return_mean: step as f64,
                return_std: 0.0,
                wall_seconds: 0.0,
                metrics: vec![("updates".into(), 1.0)],
            };
            store.add_eval(&j.key(), &record).unwrap();
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
        assert_eq!(
            store.claim(&j.key(), &claim("b"), 0.0, Some(150)).unwrap(),
            Some(2)
        );
        let steps = |table: &str| -> Vec<i64> {
            store
                .connection()
                .prepare(&format!("SELECT step FROM {table} ORDER BY step"))
                .unwrap()
                .query_map([], |r| r.get(0))
                .unwrap()
                .collect::<Result<_, _>>()
                .unwrap()
        };
        assert_eq!(steps("evals"), [0, 100]);
        assert_eq!(steps("eval_metrics"), [0, 100]);
        let resumed: Vec<Option<i64>> = store
            .connection()
            .prepare("SELECT resumed_from FROM attempts ORDER BY attempt")
            .unwrap()
            .query_map([], |r| r.get(0))
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(resumed, [None, Some(150)]);
    }

    #[test]
    fn a_version_5_database_gets_the_resumed_from_column() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.sqlite");
        let mut store = Store::open(&path).unwrap();
        let j = job(0);
        store.register("s", std::slice::from_ref(&j)).unwrap();
        store.claim(&j.key(), &claim("a"), 60.0, None).unwrap();
        // What a version-5 database looked like.
        store
            .connection()
            .execute_batch(
                "ALTER TABLE attempts DROP COLUMN resumed_from;
                 UPDATE meta SET value = '5' WHERE key = 'schema_version';
                 PRAGMA user_version = 5;",
            )
            .unwrap();
        drop(store);
        let store = Store::open(&path).unwrap();
        let (attempts, resumed): (i64, Option<i64>) = store
            .connection()
            .query_row(
                "SELECT COUNT(*), MAX(resumed_from) FROM attempts",
                [],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .unwrap();
        assert_eq!((attempts, resumed), (1, None));
    }

    #[test]
    fn claims_are_exclusive_until_the_lease_runs_out() {
        let dir = tempfile::tempdir().unwrap();
        let mut store = Store::open(&dir.path().join("r.sqlite")).unwrap();
        let j = job(0);
        store.register("s", std::slice::from_ref(&j)).unwrap();
        assert_eq!(
            store.claim(&j.key(), &claim("a"), 60.0, None).unwrap(),
            Some(1)
        );
        let record = EvalRecord {
            step: 0,
            return_mean: 1.0,
            return_std: 0.0,
            wall_seconds: 0.0,
            metrics: vec![],
        };
        store.add_eval(&j.key(), &record).unwrap();
        let progress = |store: &Store| store.running(Some("s")).unwrap();
        assert_eq!(
            progress(&store)[0].eta_seconds(),
            None,
            "no step past 0 yet"
        );
        store
            .add_eval(
                &j.key(),
                &EvalRecord {
                    step: j.config.total_steps / 4,
                    ..record.clone()
                },
            )
            .unwrap();
        let running = progress(&store);
        assert_eq!(
            (running.len(), running[0].worker.as_str(), running[0].step),
            (1, "a", j.config.total_steps / 4)
        );
        let eta = running[0].eta_seconds().unwrap();
        assert!(
            (eta - 3.0 * running[0].elapsed_seconds).abs() < 1e-9,
            "{eta}"
        );
        store
            .connection()
            .execute("DELETE FROM evals WHERE step > 0", [])
            .unwrap();
        // A live claim is not taken, and its rows stay.
        assert_eq!(
            store.claim(&j.key(), &claim("b"), 60.0, None).unwrap(),
            None
        );
        // The heartbeat carries the live step, which the progress shows past the evaluations.
        store
            .heartbeat("a", &[(j.key(), j.config.total_steps / 2)])
            .unwrap();
        assert_eq!(progress(&store)[0].step, j.config.total_steps / 2);
        let evals = |store: &Store| -> i64 {
            store
                .connection()
                .query_row("SELECT COUNT(*) FROM evals", [], |r| r.get(0))
                .unwrap()
        };
        assert_eq!(evals(&store), 1);
        // Past the lease (here: a lease of zero), the job is reclaimed and restarted clean.
        std::thread::sleep(std::time::Duration::from_millis(20));
        assert_eq!(
            store.claim(&j.key(), &claim("b"), 0.0, None).unwrap(),
            Some(2)
        );
        assert_eq!(evals(&store), 0);
        // The first worker's late finish does not overwrite the second's attempt.
        store
            .finish(
                &j.key(),
                "a",
                &Outcome::Failed("late".into()),
                &PeakMemory::default(),
            )
            .unwrap();
        assert_eq!(
            store.statuses(&[j.key()]).unwrap()[&j.key()],
            Status::Running
        );
        let attempts: Vec<(i64, String)> = store
            .connection()
            .prepare("SELECT attempt, worker FROM attempts ORDER BY attempt")
            .unwrap()
            .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(attempts, [(1, "a".to_string()), (2, "b".to_string())]);
    }

    #[test]
    fn upgrades_a_version_1_database_in_place() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("old.sqlite");
        {
            // Version 1's tables, as release 1 wrote them, with one job.
            let conn = Connection::open(&path).unwrap();
            let v1 = SCHEMA
                .replace(" ON DELETE CASCADE", "")
                .replace(", 'interrupted'", "")
                .replace("    peak_job_mb      REAL,\n", "")
                .replace("    proposals TEXT,\n", "")
                .replace(
                    "    git_commit       TEXT,\n    worker           TEXT,\n    heartbeat_at     TEXT,\n    attempts         INTEGER NOT NULL DEFAULT 0\n",
                    "    git_commit       TEXT\n",
                );
            conn.execute_batch(&v1).unwrap();
            conn.execute(
                "INSERT INTO meta (key, value) VALUES ('schema_version', '1')",
                [],
            )
            .unwrap();
            conn.execute_batch(
                "INSERT INTO jobs (job_key, sweep, method, env, seed, config) \
                 VALUES ('k', 's', 'td3', 'pendulum', 0, '{}');
                 INSERT INTO sweep_jobs VALUES ('s', 'k');
                 INSERT INTO evals VALUES ('k', 0, -1.5, 0.1, 2.0);
                 INSERT INTO eval_metrics VALUES ('k', 0, 'updates', 0);",
            )
            .unwrap();
        }
        let store = Store::open(&path).unwrap();
        let version: String = store
            .connection()
            .query_row(
                "SELECT value FROM meta WHERE key = 'schema_version'",
                [],
                |r| r.get(0),
            )
            .unwrap();
        assert_eq!(version, SCHEMA_VERSION.to_string());
        let kept: (String, Option<f64>) = store
            .connection()
            .query_row("SELECT job_key, peak_job_mb FROM jobs", [], |r| {
                Ok((r.get(0)?, r.get(1)?))
            })
            .unwrap();
        assert_eq!(kept, ("k".to_string(), None));
        store
            .connection()
            .execute_batch("SELECT proposals FROM q_probes")
            .unwrap();
        let count = |store: &Store, table: &str| -> i64 {
            store
                .connection()
                .query_row(&format!("SELECT COUNT(*) FROM {table}"), [], |r| r.get(0))
                .unwrap()
        };
        assert_eq!(
            ["sweep_jobs", "evals", "eval_metrics"].map(|t| count(&store, t)),
            [1, 1, 1],
            "rows kept through the rebuild of version 5"
        );
        assert_eq!(
            count(&store, "final_evals"),
            0,
            "the view is back (the job is pending)"
        );
        drop(store);
        let store = Store::open(&path).expect("an upgraded database opens again");
        store
            .connection()
            .execute_batch(
                "INSERT INTO attempts (job_key, attempt, worker, outcome)
                   VALUES ('k', 1, 'w', 'interrupted');
                 DELETE FROM jobs WHERE job_key = 'k';",
            )
            .unwrap();
        for table in ["sweep_jobs", "evals", "eval_metrics", "attempts"] {
            assert_eq!(
                count(&store, table),
                0,
                "{table}: a deleted job's rows go with it"
            );
        }
    }

    #[test]
    fn refuses_a_newer_schema_without_touching_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.sqlite");
        let store = Store::open(&path).unwrap();
        store
            .connection()
            .execute(
                "UPDATE meta SET value = '99' WHERE key = 'schema_version'",
                [],
            )
            .unwrap();
        drop(store);
        let err = Store::open(&path).err().unwrap();
        assert!(err.to_string().contains("schema version 99"), "{err}");
    }
}
