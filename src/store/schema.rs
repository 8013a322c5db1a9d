//! The schema, newest version, and the migrations that bring older databases to it.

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
CREATE TABLE IF NOT EXISTS job_key_renames (
    old_key    TEXT PRIMARY KEY,
    job_key    TEXT NOT NULL REFERENCES jobs (job_key) ON DELETE CASCADE,
    scheme     INTEGER NOT NULL,
    renamed_at TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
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

pub(super) const SCHEMA: &str = schema!();

/// One step of an upgrade.
pub(super) enum Migration {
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
pub(super) const MIGRATIONS: [Migration; 6] = [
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
    // 6 -> 7: the keys jobs had before a rekeying (`job_key_renames`, in SCHEMA); the
    // rekeying itself is `rekey`'s, which any version runs when the key scheme is older.
    Migration::Sql(""),
];

impl Migration {
    pub(super) fn apply(&self, tx: &rusqlite::Transaction) -> rusqlite::Result<()> {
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
