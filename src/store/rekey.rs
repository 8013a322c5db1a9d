//! Rekeying a database stored under an earlier key scheme ([`KEY_SCHEME`]): every job whose
//! key the current scheme makes differently takes the new key in every table, and
//! `job_key_renames` keeps the old one, so that a rerun of its sweep finds it done and a user
//! who wrote the old key down finds it still.
//!
//! A job keeps its key where the current code cannot tell what it computed: its method or task
//! is not registered, its config no longer reads as one, or its stored key is not the one its
//! config gives under the old scheme (a key made by an earlier `DEFAULTS_VERSION`). Two stored
//! jobs that the new scheme finds the same keep theirs too, rather than one of them being
//! dropped. Each case is logged. A rekeyed job's checkpoint moves to its new key.

use super::StoreError;
use crate::train::{JobSpec, KEY_SCHEME};
use rusqlite::{OptionalExtension, Transaction, params};
use std::collections::HashMap;
use std::path::Path;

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

/// What rekeying a database did.
#[derive(Debug, Clone, PartialEq)]
pub struct Rekeyed {
    /// The scheme the database was stored under.
    pub from_scheme: u32,
    /// (old key, new key) of every job rekeyed.
    pub renamed: Vec<(String, String)>,
    /// (key, why) of every job left under its key.
    pub kept: Vec<(String, String)>,
}

impl Rekeyed {
    /// Logs what was done (nothing where the database was already under the current scheme).
    pub(super) fn log(this: Option<&Self>, path: &Path) {
        let Some(this) = this else { return };
        tracing::info!(
            "database {}: job keys moved from scheme {} to {KEY_SCHEME} (a key hashes only the \
             hyperparameters its job reads): {} job(s) rekeyed, the old keys kept in \
             job_key_renames; {} left as they were",
            path.display(),
            this.from_scheme,
            this.renamed.len(),
            this.kept.len()
        );
        for (key, why) in &this.kept {
            tracing::warn!(
                "database {}: job {key} keeps its key: {why}",
                path.display()
            );
        }
    }

    /// Moves the checkpoints of the jobs rekeyed to their new keys (after the database's
    /// commit: a crash in between leaves a checkpoint under an old key, whose job starts
    /// over). A checkpoint that cannot be moved is left, with a warning.
    pub(super) fn move_checkpoints(this: Option<&Self>, path: &Path) {
        let Some(this) = this else { return };
        let dir = crate::checkpoint::dir_of(path);
        for (old, new) in &this.renamed {
            match crate::checkpoint::rename_job(&dir, old, new) {
                Ok(true) => tracing::info!(
                    "database {}: job {new}'s checkpoint moved from its old key {old}",
                    path.display()
                ),
                Ok(false) => {}
                Err(e) => tracing::warn!(
                    "database {}: job {new}'s checkpoint under its old key {old} stays there \
                     ({e}); the job starts over when next run",
                    path.display()
                ),
            }
        }
    }
}

/// Rekeys the database of `tx` to [`KEY_SCHEME`] where it is older (a database without
/// `meta.job_key_scheme` that holds jobs is scheme 1), and records the scheme. `None` where
/// there was nothing to do.
pub(super) fn to_current_scheme(
    tx: &Transaction,
    path: &Path,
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
    let outcome = if from_scheme < KEY_SCHEME {
        let plan = plan(tx, from_scheme).map_err(sql)?;
        apply(tx, &plan.renamed).map_err(sql)?;
        Some(plan)
    } else {
        None
    };
    tx.execute(
        "INSERT INTO meta (key, value) VALUES ('job_key_scheme', ?1)
         ON CONFLICT (key) DO UPDATE SET value = excluded.value",
        [from_scheme.max(KEY_SCHEME).to_string()],
    )
    .map_err(sql)?;
    Ok(outcome)
}

/// The new key of every stored job whose key the current scheme changes, and why the others
/// that cannot be rekeyed keep theirs.
fn plan(tx: &Transaction, from_scheme: u32) -> rusqlite::Result<Rekeyed> {
    let mut statement =
        tx.prepare("SELECT job_key, method, env, seed, config FROM jobs ORDER BY rowid")?;
    let rows = statement.query_map([], |r| {
        Ok((
            r.get::<_, String>(0)?,
            r.get::<_, String>(1)?,
            r.get::<_, String>(2)?,
            r.get::<_, i64>(3)?,
            r.get::<_, String>(4)?,
        ))
    })?;
    let mut kept = Vec::new();
    let mut moves: Vec<(String, String)> = Vec::new();
    let mut unmoved: Vec<String> = Vec::new();
    for row in rows {
        let (key, method, env, seed, config) = row?;
        let job = serde_json::from_str(&config)
            .map_err(|e| format!("its stored config is not JSON ({e})"))
            .and_then(|config| {
                JobSpec::stored(&method, &env, seed as u64, &config)
                    .map_err(|e| format!("it cannot be read as a job of this savo ({e})"))
            });
        let new_key = job.and_then(|job| {
            let old = job.key_under(from_scheme);
            if old == key {
                Ok(job.key())
            } else {
                Err(format!(
                    "its config gives {old} under scheme {from_scheme}, not its key (stored by \
                     another DEFAULTS_VERSION)"
                ))
            }
        });
        match new_key {
            Ok(new_key) if new_key != key => moves.push((key, new_key)),
            Ok(_) => unmoved.push(key),
            Err(why) => {
                unmoved.push(key.clone());
                kept.push((key, why));
            }
        }
    }
    // A new key that another job holds or takes too: both keep theirs.
    let mut takers: HashMap<&str, Vec<&str>> = HashMap::new();
    for (old, new) in &moves {
        takers.entry(new.as_str()).or_default().push(old.as_str());
    }
    for key in &unmoved {
        takers.entry(key.as_str()).or_default().push(key.as_str());
    }
    let shared = |new: &str| takers[new].len() > 1;
    let mut renamed = Vec::new();
    for (old, new) in &moves {
        if shared(new) {
            let others: Vec<&str> = takers[new.as_str()]
                .iter()
                .copied()
                .filter(|k| *k != old)
                .collect();
            kept.push((
                old.clone(),
                format!(
                    "it would share the key {new} with job(s) {} (the same computation stored \
                     twice)",
                    others.join(", ")
                ),
            ));
        } else {
            renamed.push((old.clone(), new.clone()));
        }
    }
    Ok(Rekeyed {
        from_scheme,
        renamed,
        kept,
    })
}

/// Gives every job of `renamed` its new key in every table, and records the old one. The
/// foreign keys are checked at the commit, when every table has moved.
fn apply(tx: &Transaction, renamed: &[(String, String)]) -> rusqlite::Result<()> {
    if renamed.is_empty() {
        return Ok(());
    }
    tx.pragma_update(None, "defer_foreign_keys", "ON")?;
    let updates =
        KEYED_TABLES.map(|table| format!("UPDATE {table} SET job_key = ?2 WHERE job_key = ?1"));
    for (old, new) in renamed {
        for update in &updates {
            tx.execute(update, params![old, new])?;
        }
        tx.execute(
            "INSERT INTO job_key_renames (old_key, job_key, scheme) VALUES (?1, ?2, ?3)",
            params![old, new, KEY_SCHEME],
        )?;
    }
    Ok(())
}
