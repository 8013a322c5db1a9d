//! The job queue: registering a sweep's jobs, claiming them under a lease, heartbeats, and
//! handing back what a run leaves.

use super::{Claim, RESULT_TABLES, Status, Store, StoreError};
use crate::train::JobSpec;
use rusqlite::{OptionalExtension, params};
use std::collections::{BTreeMap, HashMap};

impl Store {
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
}
