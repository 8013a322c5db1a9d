//! What a running job writes: evaluations, Q-landscape probes, its end, and cost rates.

use super::{Outcome, PeakMemory, Rates, Store, StoreError};
use crate::agent::QProbe;
use crate::train::EvalRecord;
use rusqlite::params;
use std::collections::BTreeMap;

impl Store {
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
}
