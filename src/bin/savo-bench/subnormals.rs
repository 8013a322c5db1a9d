//! When Adam's moments fall into the subnormals in a run (`nn::optim` flushes them to zero, so
//! that no step runs x86's slow path for them).

use super::e2e::{WARMUP, cleanrl_shaped};
use super::{BenchOptions, BenchRow};
use anyhow::{Context, Result};
use savo::nn::{MomentCensus, count_moments, moment_census};
use savo::sweep::spec;
use savo::train::{EvalRecord, JobSpec, Recorder, train};
use std::path::Path;

/// Per evaluation window of two runs, the share of Adam's first moments held at zero where
/// plain arithmetic would have kept them subnormal (a stock, counted on every step), and the
/// share of moment values (first and second) flushed as they fell below the normals (events):
/// TD3 on Hopper at CleanRL's shape for 30K steps, and `sweeps/evidence-mine.toml`'s SAVO
/// seed 9 for its first 1M steps, a seed whose successive actors reach the edge of their tanh
/// by 250K steps (`docs/results/mine-diagnosis.md`). A first moment reaches the subnormals
/// about 830 steps after its gradient turned exactly zero (`0.9^k` from 1), a second one after
/// about 87K (`0.999^k`).
pub(super) fn rows(options: &BenchOptions) -> Result<Vec<BenchRow>> {
    let hopper = cleanrl_shaped(&options.catalog, 30_000, 5_000, false)?;
    let mut rows = windows("hopper td3", &hopper, WARMUP, options)?;
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/evidence-mine.toml");
    let mine = spec::load(&options.catalog, &file)?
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

/// Two rows per evaluation window of `job`: first moments held at zero, moment values flushed.
fn windows(
    label: &str,
    job: &JobSpec,
    first_update: u64,
    options: &BenchOptions,
) -> Result<Vec<BenchRow>> {
    count_moments(true);
    let mut recorder = Windows {
        last: moment_census(),
        windows: Vec::new(),
    };
    let trained = train(job, options.device, &mut recorder);
    count_moments(false);
    trained?;
    let mut from = first_update;
    let mut rows = Vec::new();
    for (step, census) in recorder.windows {
        let span = format!("steps {}K-{}K", from / 1_000, step / 1_000);
        from = step;
        let share = |count: u64, of: u64| 100.0 * count as f64 / of.max(1) as f64;
        rows.push(BenchRow::new(
            format!("{label}, {span}: Adam first moments held at zero (subnormal before)"),
            share(census.held, census.updated / 2),
            "%",
        ));
        rows.push(BenchRow::new(
            format!("{label}, {span}: moment values flushed as they went subnormal"),
            share(census.flushed, census.updated),
            "%",
        ));
    }
    Ok(rows)
}

/// The census of each evaluation window.
struct Windows {
    last: MomentCensus,
    windows: Vec<(u64, MomentCensus)>,
}

impl Recorder for Windows {
    fn eval(&mut self, record: EvalRecord) {
        let now = moment_census();
        let window = now.since(self.last);
        self.last = now;
        if window.updated > 0 {
            self.windows.push((record.step, window));
        }
    }
}
