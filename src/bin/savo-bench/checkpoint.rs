//! Checkpoint size and write and resume throughput, through the trainer's own path.

use super::{BenchOptions, BenchRow};
use anyhow::Result;
use savo::checkpoint::{Checkpoint, CheckpointError};
use savo::train::{EvalRecord, JobSpec, Recorder, WriteBody, train};
use serde_json::{Map, json};
use std::path::PathBuf;
use std::time::Instant;

/// Saves the job's checkpoint at each of `at` (to `path`, sizes and write times kept), stops
/// after the last; or hands `resume` over.
struct Checkpointing {
    key: String,
    path: PathBuf,
    at: Vec<u64>,
    written: Vec<(u64, f64)>,
    resume: Option<Checkpoint>,
}

impl Recorder for Checkpointing {
    fn eval(&mut self, _record: EvalRecord) {}
    fn stop_requested(&self) -> bool {
        self.at.is_empty() && !self.written.is_empty()
    }
    fn resume(&mut self) -> Option<Checkpoint> {
        self.resume.take()
    }
    fn checkpoint_due(&mut self, step: u64, _stopping: bool) -> bool {
        self.at.first().is_some_and(|at| step >= *at)
    }
    fn save_checkpoint(&mut self, step: u64, write: &mut WriteBody) -> Result<(), CheckpointError> {
        self.at.remove(0);
        let started = Instant::now();
        let temporary = Checkpoint::write_temporary(&self.path, &self.key, step, write)?;
        let io = |source| CheckpointError::Io {
            path: temporary.clone(),
            source,
        };
        let bytes = std::fs::metadata(&temporary).map_err(io)?.len();
        std::fs::rename(&temporary, &self.path).map_err(io)?;
        self.written.push((bytes, started.elapsed().as_secs_f64()));
        Ok(())
    }
}

/// Checkpoints of a Humanoid TD3 job (256-256 nets) through the trainer's own path: bytes per
/// replay transition (from two checkpoints 10K transitions apart), a 1M-transition replay's
/// checkpoint (networks, optimizers and envs included), and write and resume throughput.
pub(super) fn checkpoint_rows(options: &BenchOptions) -> Result<Vec<BenchRow>> {
    const FIRST: u64 = 10_000;
    const SECOND: u64 = 20_000;
    let overrides: Map<String, serde_json::Value> = [
        // Random warm-up actions only: what is timed is the checkpoint, not learning.
        // Stopped one step after the second checkpoint; resumed, two steps to its end.
        ("total_steps", json!(SECOND + 2)),
        ("warmup_steps", json!(SECOND + 2)),
        ("eval_every", json!(SECOND + 2)),
        ("eval_episodes", json!(1)),
        ("buffer_size", json!(1_000_000)),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let job = JobSpec::resolve(&options.catalog, "td3", "humanoid", 0, &overrides)?;
    let dir = std::env::temp_dir().join(format!("savo-bench-{}", std::process::id()));
    let mut recorder = Checkpointing {
        key: job.key(),
        path: savo::checkpoint::path_of(&dir, &job.key()),
        at: vec![FIRST, SECOND],
        written: Vec::new(),
        resume: None,
    };
    let stopped = train(&job, options.device, &mut recorder)?;
    anyhow::ensure!(
        matches!(stopped, savo::train::Trained::Stopped { .. }),
        "the benchmark job was meant to stop at its checkpoint"
    );
    // Taken out, so that the resumed run is not asked to stop.
    let written = std::mem::take(&mut recorder.written);
    let [(small, _), (large, write_seconds)] = written[..] else {
        anyhow::bail!(
            "the benchmark job saved {} checkpoints, not 2",
            written.len()
        );
    };
    let per_row = (large - small) as f64 / (SECOND - FIRST) as f64;
    let fixed = small as f64 - FIRST as f64 * per_row;
    let started = Instant::now();
    recorder.resume = Checkpoint::read(&recorder.path)?;
    train(&job, options.device, &mut recorder)?;
    let resume_seconds = started.elapsed().as_secs_f64();
    std::fs::remove_dir_all(&dir)?;
    let mb = large as f64 / 1e6;
    Ok(vec![
        BenchRow::new(
            "checkpoint: bytes per humanoid replay transition",
            per_row,
            "B",
        ),
        BenchRow::new(
            "checkpoint without replay: nets, targets, Adam, envs",
            fixed / 1e6,
            "MB",
        ),
        BenchRow::new(
            "checkpoint of a 1M-transition humanoid td3 job (256-256)",
            (fixed + 1e6 * per_row) / 1e9,
            "GB",
        ),
        BenchRow::new(
            format!("checkpoint write, humanoid, {SECOND} transitions ({mb:.0} MB)"),
            mb / write_seconds,
            "MB/s",
        ),
        BenchRow::new(
            format!("checkpoint resume (read, verify, restore), {mb:.0} MB"),
            mb / resume_seconds,
            "MB/s",
        ),
    ])
}
