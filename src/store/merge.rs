//! Merging shard databases (one per Slurm array task) into one: idempotent, and refused
//! before anything is written when a job key's configuration differs between the two.

use super::{RESULT_TABLES, Store, StoreError, parse_json};
use crate::config::same_value;
use rusqlite::params;
use serde_json::Value;
use std::path::Path;

/// What one merge did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MergeReport {
    /// Jobs in the shard.
    pub jobs: usize,
    /// Jobs copied in, by the status they arrived with.
    pub done: usize,
    pub failed: usize,
    pub pending: usize,
    /// Jobs the target already had as far along (done, or failed where the shard's failed or
    /// never ran): left as they were.
    pub unchanged: usize,
}

/// How far the status in column `status` is: a job moves into the target only where the
/// shard's is further. Running counts as pending: a shard's running job belongs to a task
/// that died.
fn rank(status: &str) -> String {
    format!("(CASE {status} WHEN 'done' THEN 2 WHEN 'failed' THEN 1 ELSE 0 END)")
}

impl Store {
    /// Copies `shard`'s sweeps and jobs in: a job absent here, or further along in the shard
    /// (done over failed over pending), arrives with its rows, replacing this one's; a running
    /// job arrives pending. Running it again changes nothing.
    pub fn merge(&mut self, shard: &Path) -> Result<MergeReport, StoreError> {
        if !shard.exists() {
            return Err(StoreError::Missing {
                path: shard.to_path_buf(),
            });
        }
        let same_file = std::fs::canonicalize(shard).ok() == std::fs::canonicalize(&self.path).ok();
        if same_file {
            return Err(StoreError::MergeIntoItself {
                path: shard.to_path_buf(),
            });
        }
        // Brings an older shard to this schema (a newer one is refused).
        drop(Store::open(shard, &self.catalog)?);
        let e = |source| StoreError::Sqlite {
            path: shard.to_path_buf(),
            source,
        };
        self.conn
            .execute("ATTACH DATABASE ?1 AS shard", [shard.display().to_string()])
            .map_err(e)?;
        let merged = self.merge_attached(shard);
        let detached = self.conn.execute_batch("DETACH DATABASE shard").map_err(e);
        let report = merged?;
        detached?;
        Ok(report)
    }

    fn merge_attached(&mut self, shard: &Path) -> Result<MergeReport, StoreError> {
        let conflicts = self.config_conflicts(shard)?;
        if !conflicts.is_empty() {
            return Err(StoreError::ConfigConflict {
                path: shard.to_path_buf(),
                keys: conflicts,
            });
        }
        self.transaction(|s| {
            let e = |e| s.err(e);
            let run = |sql: &str| s.conn.execute_batch(sql).map_err(e);
            run(&format!(
                "DROP TABLE IF EXISTS temp.merge_keys;
                 CREATE TEMP TABLE merge_keys AS
                   SELECT s.job_key, s.status FROM shard.jobs s
                   LEFT JOIN main.jobs m ON m.job_key = s.job_key
                   WHERE m.job_key IS NULL
                      OR {shard_rank} > {main_rank};",
                shard_rank = rank("s.status"),
                main_rank = rank("m.status"),
            ))?;
            let count = |sql: &str| -> Result<usize, StoreError> {
                s.conn
                    .query_row(sql, [], |r| r.get::<_, i64>(0))
                    .map(|n| n as usize)
                    .map_err(e)
            };
            let jobs = count("SELECT COUNT(*) FROM shard.jobs")?;
            let arrived = |condition: &str| {
                count(&format!(
                    "SELECT COUNT(*) FROM temp.merge_keys WHERE status {condition}"
                ))
            };
            let report = MergeReport {
                jobs,
                done: arrived("= 'done'")?,
                failed: arrived("= 'failed'")?,
                pending: arrived("NOT IN ('done', 'failed')")?,
                unchanged: jobs - count("SELECT COUNT(*) FROM temp.merge_keys")?,
            };
            let cols = s.columns("sweeps")?.join(", ");
            run(&format!(
                "INSERT OR IGNORE INTO main.sweeps ({cols}) SELECT {cols} FROM shard.sweeps;"
            ))?;
            let columns = s.columns("jobs")?;
            let updates: Vec<String> = columns
                .iter()
                .filter(|c| *c != "job_key")
                .map(|c| format!("{c} = excluded.{c}"))
                .collect();
            run(&format!(
                "INSERT INTO main.jobs ({cols}) SELECT {cols} FROM shard.jobs
                   WHERE job_key IN (SELECT job_key FROM temp.merge_keys)
                 ON CONFLICT (job_key) DO UPDATE SET {updates};
                 UPDATE main.jobs SET status = 'pending', worker = NULL, heartbeat_at = NULL
                   WHERE status = 'running'
                     AND job_key IN (SELECT job_key FROM temp.merge_keys);",
                cols = columns.join(", "),
                updates = updates.join(", "),
            ))?;
            // The rows that belong to a job, copied with it.
            for table in RESULT_TABLES.into_iter().chain(["attempts"]) {
                let cols = s.columns(table)?.join(", ");
                run(&format!(
                    "DELETE FROM main.{table}
                       WHERE job_key IN (SELECT job_key FROM temp.merge_keys);
                     INSERT INTO main.{table} ({cols}) SELECT {cols} FROM shard.{table}
                       WHERE job_key IN (SELECT job_key FROM temp.merge_keys
                                         WHERE status IN ('done', 'failed'));"
                ))?;
            }
            run("INSERT OR IGNORE INTO main.sweep_jobs (sweep, job_key)
                   SELECT sweep, job_key FROM shard.sweep_jobs;
                 INSERT OR IGNORE INTO main.job_key_renames (old_key, job_key, scheme, renamed_at)
                   SELECT old_key, job_key, scheme, renamed_at FROM shard.job_key_renames
                   WHERE job_key IN (SELECT job_key FROM main.jobs);
                 DROP TABLE temp.merge_keys;")?;
            Ok(report)
        })
    }

    /// Keys stored in both databases whose method, env, seed or a configuration value both
    /// hold and the job reads differ (a key present in only one config, from another savo
    /// version, is not a difference, nor one the job does not read, which its key leaves out).
    /// A config that is not JSON, in either, is an error naming its job.
    fn config_conflicts(&self, shard: &Path) -> Result<Vec<String>, StoreError> {
        let mut stmt = self
            .conn
            .prepare(
                "SELECT s.job_key, s.method, s.env, s.seed, s.config,
                        m.method, m.env, m.seed, m.config
                 FROM shard.jobs s JOIN main.jobs m ON m.job_key = s.job_key",
            )
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map([], |r| {
                let identity = |i: usize| -> rusqlite::Result<(String, String, i64)> {
                    Ok((r.get(i)?, r.get(i + 1)?, r.get(i + 2)?))
                };
                let theirs = identity(1)?;
                Ok((
                    r.get::<_, String>(0)?,
                    theirs == identity(5)?,
                    (theirs.0, theirs.1),
                    r.get::<_, String>(4)?,
                    r.get::<_, String>(8)?,
                ))
            })
            .map_err(|e| self.err(e))?;
        let mut conflicts = Vec::new();
        for row in rows {
            let (key, same_identity, (method, env), theirs, ours) = row.map_err(|e| self.err(e))?;
            let theirs: Value = parse_json(shard, &key, "config", &theirs)?;
            let ours: Value = parse_json(&self.path, &key, "config", &ours)?;
            let agree = match (theirs.as_object(), ours.as_object()) {
                (Some(a), Some(b)) => a.iter().all(|(k, v)| {
                    !self.catalog.reads_key(&method, &env, k)
                        || b.get(k).is_none_or(|w| same_value(v, w))
                }),
                _ => theirs == ours,
            };
            if !(same_identity && agree) {
                conflicts.push(key);
            }
        }
        Ok(conflicts)
    }

    /// The column names of `table` in this database, in its order.
    fn columns(&self, table: &str) -> Result<Vec<String>, StoreError> {
        let mut stmt = self
            .conn
            .prepare(&format!(
                "SELECT name FROM pragma_table_info('{table}', 'main')"
            ))
            .map_err(|e| self.err(e))?;
        let names = stmt
            .query_map(params![], |r| r.get(0))
            .map_err(|e| self.err(e))?;
        names.collect::<Result<_, _>>().map_err(|e| self.err(e))
    }
}
