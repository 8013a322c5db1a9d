//! When Adam's moments fall into the subnormals in a run (`nn::optim` flushes them to zero, so
//! that no step runs x86's slow path for them).

use super::e2e::{WARMUP, cleanrl_shaped};
use super::{BenchOptions, BenchRow};
use crate::nn::flushed_moments;
use crate::sweep::spec;
use crate::train::{EvalRecord, JobSpec, Recorder, train};
use anyhow::{Context, Result};
use std::path::Path;

/// The share of Adam's moment values (first and second, every parameter of every network)
/// that came out subnormal and were flushed, per evaluation window of two runs: TD3 on
/// Hopper at CleanRL's shape for 30K steps, and `sweeps/evidence-mine.toml`'s SAVO seed 9 for
/// its first 1M steps, a seed whose successive actors reach the edge of their tanh by 250K
/// steps (`docs/results/mine-diagnosis.md`). A first moment reaches the subnormals about 830
/// steps after its gradient turned exactly zero (`0.9^k`), a second one after about 64K
/// (`0.999^k`).
pub(super) fn rows(options: &BenchOptions) -> Result<Vec<BenchRow>> {
    let hopper = cleanrl_shaped(30_000, 5_000, false)?;
    let mut rows = windows("hopper td3", &hopper, WARMUP, options)?;
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/evidence-mine.toml");
    let mine = spec::load(&file)?
        .jobs
        .into_iter()
        .find(|job| job.method == "savo" && job.seed == 9)
        .with_context(|| format!("{} has no savo job of seed 9", file.display()))?;
    let mine = JobSpec {
        config: mine.config.with(|c| c.total_steps = 1_000_000)?,
        ..mine
    };
    rows.extend(windows("mine savo seed 9", &mine, 0, options)?);
    Ok(rows)
}

/// One row per evaluation window of `job`: the share of Adam's moment values flushed in it.
fn windows(
    label: &str,
    job: &JobSpec,
    first_update: u64,
    options: &BenchOptions,
) -> Result<Vec<BenchRow>> {
    let mut recorder = Windows {
        last: flushed_moments(),
        shares: Vec::new(),
    };
    train(job, options.device, &mut recorder)?;
    let mut from = first_update;
    Ok(recorder
        .shares
        .into_iter()
        .map(|(step, share)| {
            let name = format!(
                "{label}, Adam moments flushed as subnormal, steps {}K-{}K",
                from / 1_000,
                step / 1_000
            );
            from = step;
            BenchRow::new(name, 100.0 * share, "%")
        })
        .collect())
}

/// At each evaluation, the share of the moment values updated since the last one that were
/// flushed.
struct Windows {
    last: (u64, u64),
    shares: Vec<(u64, f64)>,
}

impl Recorder for Windows {
    fn eval(&mut self, record: EvalRecord) {
        let now = flushed_moments();
        let (flushed, updated) = (now.0 - self.last.0, now.1 - self.last.1);
        self.last = now;
        if updated > 0 {
            self.shares
                .push((record.step, flushed as f64 / updated as f64));
        }
    }
}
