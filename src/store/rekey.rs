//! Rekeying a database stored under an earlier key scheme ([`KEY_SCHEME`]): every job whose
//! key the current scheme makes differently takes the new key in every table, and
//! `job_key_renames` keeps the old one, so that a rerun of its sweep finds it done and an old
//! key written down still finds its job (`savo-sweep show`).
//!
//! - A job keeps its key where this savo cannot tell what it computed: its stored key is not
//!   the one its config gives under the old scheme (a key of an earlier `DEFAULTS_VERSION`),
//!   or its method or task is not in this program's catalog, or its config no longer reads as one. In
//!   the last two cases the database stays at the old scheme, so that a savo that knows them
//!   (a program whose catalog holds its own methods) rekeys them when it opens it.
//! - Jobs that the new scheme finds the same (stored twice, under keys that differed only in
//!   keys they do not read): one takes the new key (a done one first, then the first stored);
//!   the others keep their rows under their old keys, recorded in `job_key_renames` as
//!   replaced by it, and their sweeps link to it instead, so that nothing runs or counts twice
//!   and no row is dropped.
//! - While a job runs (a heartbeat within the default lease), the rekeying waits: the run's
//!   writes name its job by the old key. The database stays at the old scheme until a later
//!   open finds no job running.
//!
//! A rekeyed job's checkpoint is copied to its new key before the commit (the file names its
//! job inside) and the old file removed after it, so a job stopped before the upgrade resumes
//! after it.

use super::StoreError;
use crate::catalog::Catalog;
use crate::checkpoint;
use crate::train::{JobSpec, KEY_SCHEME};
use rusqlite::{OptionalExtension, Transaction, params};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The tables that name a job by its key, `jobs` first.
const KEYED_TABLES: [&str; 7] = [
    "jobs",
    "sweep_jobs",
    "attempts",
    "evals",
    "eval_metrics",
    "q_probes",
    "job_key_renames",
];

/// A heartbeat at most this old marks a job as running (the runner's default lease).
const RUNNING_HEARTBEAT_SECONDS: f64 = 300.0;

/// What rekeying a database did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Rekeyed {
    /// The scheme the database was stored under.
    pub from_scheme: u32,
    /// (old key, new key) of every job rekeyed.
    pub renamed: Vec<(String, String)>,
    /// (key, the job that holds the new key): jobs stored twice, left under their keys.
    pub replaced: Vec<(String, String)>,
    /// (key, why) of every job left under its key.
    pub kept: Vec<(String, String)>,
    /// Why the database stays at its scheme, if it does.
    pub waiting: Option<String>,
    /// Checkpoint files written under new keys, and the old ones to remove after the commit.
    moved_checkpoints: Vec<(String, PathBuf)>,
}

impl Rekeyed {
    /// After the commit: removes the checkpoints that moved, and logs what was done (nothing
    /// where the database was under the current scheme already).
    pub(super) fn finish(this: Option<&Self>, path: &Path) {
        let Some(this) = this else { return };
        let db = path.display();
        for (new, old_file) in &this.moved_checkpoints {
            if let Err(e) = std::fs::remove_file(old_file) {
                tracing::warn!("database {db}: {} stays ({e})", old_file.display());
            }
            tracing::info!("database {db}: job {new}'s checkpoint moved to its new key");
        }
        if !this.renamed.is_empty() || !this.replaced.is_empty() || !this.kept.is_empty() {
            tracing::info!(
                "database {db}: job keys from scheme {} to {KEY_SCHEME} (a key hashes only the \
                 hyperparameters its job reads): {} job(s) rekeyed, the old keys kept in \
                 job_key_renames; {} stored twice and replaced by their twin; {} left as they \
                 were",
                this.from_scheme,
                this.renamed.len(),
                this.replaced.len(),
                this.kept.len()
            );
        }
        for (key, holder) in &this.replaced {
            tracing::warn!(
                "database {db}: job {key} computes what job {holder} does (it was stored twice, \
                 under keys that differ in keys they do not read): {holder} takes the new key, \
                 {key} keeps its rows and leaves its sweeps to {holder}"
            );
        }
        for (key, why) in &this.kept {
            tracing::warn!("database {db}: job {key} keeps its key: {why}");
        }
        if let Some(why) = &this.waiting {
            tracing::warn!(
                "database {db}: stays at key scheme {} ({why}); a later open rekeys it",
                this.from_scheme
            );
        }
    }
}

/// Rekeys the database of `tx` (at `path`) to [`KEY_SCHEME`] where it is older (a database
/// without `meta.job_key_scheme` that holds jobs is scheme 1), and records the scheme. `None`
/// where there was nothing to do.
pub(super) fn to_current_scheme(
    tx: &Transaction,
    path: &Path,
    catalog: &Arc<Catalog>,
) -> Result<Option<Rekeyed>, StoreError> {
    let sql = |source| StoreError::Sqlite {
        path: path.to_path_buf(),
        source,
    };
    let stored: Option<String> = tx
        .query_row(
            "SELECT value FROM meta WHERE key = 'job_key_scheme'",
            [],
            |r| r.get(0),
        )
        .optional()
        .map_err(sql)?;
    let jobs: i64 = tx
        .query_row("SELECT COUNT(*) FROM jobs", [], |r| r.get(0))
        .map_err(sql)?;
    let from_scheme = match stored.and_then(|s| s.parse::<u32>().ok()) {
        Some(scheme) => scheme,
        None if jobs == 0 => KEY_SCHEME,
        None => 1,
    };
    if from_scheme >= KEY_SCHEME {
        mark(tx, from_scheme).map_err(sql)?;
        return Ok(None);
    }
    let running: i64 = tx
        .query_row(
            "SELECT COUNT(*) FROM jobs WHERE status = 'running'
               AND (julianday('now') - julianday(heartbeat_at)) * 86400.0 < ?1",
            [RUNNING_HEARTBEAT_SECONDS],
            |r| r.get(0),
        )
        .map_err(sql)?;
    if running > 0 {
        return Ok(Some(Rekeyed {
            from_scheme,
            waiting: Some(format!("{running} job(s) running")),
            ..Rekeyed::default()
        }));
    }
    let mut plan = plan(tx, from_scheme, catalog).map_err(sql)?;
    apply(tx, &plan).map_err(sql)?;
    plan.moved_checkpoints = copy_checkpoints(path, &plan.renamed);
    if plan.waiting.is_none() {
        mark(tx, KEY_SCHEME).map_err(sql)?;
    }
    Ok(Some(plan))
}

/// Records `scheme` as the database's key scheme.
fn mark(tx: &Transaction, scheme: u32) -> rusqlite::Result<usize> {
    tx.execute(
        "INSERT INTO meta (key, value) VALUES ('job_key_scheme', ?1)
         ON CONFLICT (key) DO UPDATE SET value = excluded.value",
        [scheme.to_string()],
    )
}

/// A stored job as the plan sees it.
struct Stored {
    key: String,
    /// Its key under the current scheme, or why it has none here.
    now: Result<String, Unread>,
}

/// Why a stored job gets no key under the current scheme.
enum Unread {
    /// Its method or task is unknown here, or its config does not read: a later savo may.
    Unknown(String),
    /// Its key is not its config's under the old scheme: no savo can rekey it.
    OtherDefaults(String),
}

/// The new key of every stored job whose key the current scheme changes, the twins among them,
/// and why the others keep theirs.
fn plan(tx: &Transaction, from_scheme: u32, catalog: &Arc<Catalog>) -> rusqlite::Result<Rekeyed> {
    let mut statement = tx.prepare(
        "SELECT job_key, method, env, seed, config FROM jobs ORDER BY status != 'done', rowid",
    )?;
    let rows = statement.query_map([], |r| {
        let (key, method, env): (String, String, String) = (r.get(0)?, r.get(1)?, r.get(2)?);
        let (seed, config): (i64, String) = (r.get(3)?, r.get(4)?);
        let now = serde_json::from_str(&config)
            .map_err(|e| Unread::Unknown(format!("its stored config is not JSON ({e})")))
            .and_then(|config| {
                JobSpec::stored(catalog, &method, &env, seed as u64, &config).map_err(|e| {
                    Unread::Unknown(format!("it cannot be read as a job of this savo ({e})"))
                })
            })
            .and_then(|job| {
                let (now, then) = (job.key(), job.key_under(from_scheme));
                if now == key || then == key {
                    Ok(now)
                } else {
                    Err(Unread::OtherDefaults(format!(
                        "its config gives {then} under scheme {from_scheme}, not its key (stored \
                         by another DEFAULTS_VERSION)"
                    )))
                }
            });
        Ok(Stored { key, now })
    })?;
    let stored: Vec<Stored> = rows.collect::<rusqlite::Result<_>>()?;
    let mut plan = Rekeyed {
        from_scheme,
        ..Rekeyed::default()
    };
    // The keys taken once rekeyed: a job's already under its new key, else the first to move
    // to it (done ones first); whoever takes a key has it afterwards.
    let mut taken: HashSet<&str> = stored
        .iter()
        .filter_map(|job| job.now.as_ref().ok().filter(|now| **now == job.key))
        .map(String::as_str)
        .collect();
    for job in &stored {
        match &job.now {
            Ok(now) if *now == job.key => {}
            Ok(now) if !taken.insert(now) => plan.replaced.push((job.key.clone(), now.clone())),
            Ok(now) => plan.renamed.push((job.key.clone(), now.clone())),
            Err(Unread::OtherDefaults(why)) => plan.kept.push((job.key.clone(), why.clone())),
            Err(Unread::Unknown(why)) => {
                plan.kept.push((job.key.clone(), why.clone()));
                plan.waiting = Some("jobs this savo cannot read".into());
            }
        }
    }
    Ok(plan)
}

/// Gives every renamed job its new key in every table, records the old one, and hands the
/// sweeps of each replaced job to the job that holds its new key. The foreign keys are
/// checked at the commit, when every table has moved.
fn apply(tx: &Transaction, plan: &Rekeyed) -> rusqlite::Result<()> {
    if plan.renamed.is_empty() && plan.replaced.is_empty() {
        return Ok(());
    }
    tx.pragma_update(None, "defer_foreign_keys", "ON")?;
    let updates =
        KEYED_TABLES.map(|table| format!("UPDATE {table} SET job_key = ?2 WHERE job_key = ?1"));
    let record = "INSERT OR IGNORE INTO job_key_renames (old_key, job_key, scheme) \
                  VALUES (?1, ?2, ?3)";
    for (old, new) in &plan.renamed {
        for update in &updates {
            tx.execute(update, params![old, new])?;
        }
        tx.execute(record, params![old, new, KEY_SCHEME])?;
    }
    for (key, holder) in &plan.replaced {
        tx.execute(
            "INSERT OR IGNORE INTO sweep_jobs (sweep, job_key)
             SELECT sweep, ?2 FROM sweep_jobs WHERE job_key = ?1",
            params![key, holder],
        )?;
        tx.execute("DELETE FROM sweep_jobs WHERE job_key = ?1", [key])?;
        tx.execute(record, params![key, holder, KEY_SCHEME])?;
    }
    Ok(())
}

/// Writes the checkpoint of every renamed job that has one under its new key; returns the new
/// keys and the old files, for removal once the database commits.
fn copy_checkpoints(path: &Path, renamed: &[(String, String)]) -> Vec<(String, PathBuf)> {
    let dir = checkpoint::dir_of(path);
    let mut moved = Vec::new();
    for (old, new) in renamed {
        match checkpoint::copy_job(&dir, old, new) {
            Ok(true) => moved.push((new.clone(), checkpoint::path_of(&dir, old))),
            Ok(false) => {}
            Err(e) => tracing::warn!(
                "database {}: job {new}'s checkpoint under its old key {old} cannot be moved \
                 ({e}); the job starts over when next run",
                path.display()
            ),
        }
    }
    moved
}
