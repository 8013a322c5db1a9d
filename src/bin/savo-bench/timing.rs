//! How `bench` times: medians of repeated runs, paired runs for ratios, a job's own clock.

use super::BenchOptions;
use anyhow::Result;
use savo::train::{EvalRecord, JobSpec, train};
use std::time::{Duration, Instant};

pub(super) fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Wall seconds of `job` from its evaluation at env step `from` to the one at `to`, over up to
/// two runs.
pub(super) fn timed_runs(
    job: &JobSpec,
    options: &BenchOptions,
    from: u64,
    to: u64,
) -> Result<Vec<f64>> {
    (0..options.repeats.min(2))
        .map(|_| {
            let mut curve: Vec<EvalRecord> = Vec::new();
            train(job, options.device, &mut curve)?;
            let at = |step: u64| {
                curve
                    .iter()
                    .find(|r| r.step >= step)
                    .map_or(0.0, |r| r.wall_seconds)
            };
            Ok(at(to) - at(from))
        })
        .collect()
}

/// Rate of `f` in calls per second: the median of `repeats` runs of `seconds`.
pub(super) fn rate_of(options: &BenchOptions, per_call: usize, mut f: impl FnMut()) -> f64 {
    median(
        (0..options.repeats)
            .map(|_| one_rate(options, per_call, &mut f))
            .collect(),
    )
}

/// The rates of `base` and `other` measured back to back in every repeat, in alternating
/// order, so that the machine's drift cancels out of their ratio: the median rate of each and
/// the median of the repeats' ratios (other / base).
pub(super) fn paired_rates(
    options: &BenchOptions,
    per_call: usize,
    mut base: impl FnMut(),
    mut other: impl FnMut(),
) -> (f64, f64, f64) {
    let pairs: Vec<(f64, f64)> = (0..options.repeats)
        .map(|repeat| {
            if repeat % 2 == 0 {
                let a = one_rate(options, per_call, &mut base);
                (a, one_rate(options, per_call, &mut other))
            } else {
                let b = one_rate(options, per_call, &mut other);
                (one_rate(options, per_call, &mut base), b)
            }
        })
        .collect();
    (
        median(pairs.iter().map(|p| p.0).collect()),
        median(pairs.iter().map(|p| p.1).collect()),
        median(pairs.iter().map(|p| p.1 / p.0).collect()),
    )
}

/// Calls per second of `f` over one run of `seconds`.
fn one_rate(options: &BenchOptions, per_call: usize, f: &mut impl FnMut()) -> f64 {
    let (start, mut n) = (Instant::now(), 0usize);
    while start.elapsed() < Duration::from_secs_f64(options.seconds) {
        f();
        n += per_call;
    }
    n as f64 / start.elapsed().as_secs_f64()
}
