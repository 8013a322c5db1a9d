//! Whole training loops through the trainer (`train`): Pendulum end to end, and RecSim per
//! 1K steps at 10K to 500K items.

use super::timing::{median, timed_runs};
use super::{BenchOptions, BenchRow};
use anyhow::Result;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use savo::config::Checked;
use savo::train::{EvalRecord, JobSpec, train};
use serde_json::{Map, json};
use std::time::{Duration, Instant};

/// The `pendulum` group: the raw env, then TD3 and SAVO (K = 3) end to end and their ratio.
pub(super) fn pendulum_rows(options: &BenchOptions) -> Result<Vec<BenchRow>> {
    let raw = env_steps(options);
    let td3 = end_to_end("td3", 1, options)?;
    let savo = end_to_end("savo", 3, options)?;
    let name = "pendulum savo K = 3 end to end, cost over td3's";
    let ratio = BenchRow::new(name, td3.rate / savo.rate, "x").at_most(3.0);
    Ok(vec![raw, td3, savo, ratio])
}

/// Raw Pendulum-v1 steps per second (one copy, random actions).
fn env_steps(options: &BenchOptions) -> BenchRow {
    let mut env = (options.catalog)
        .env("pendulum", &Checked::default(), 1)
        .expect("pendulum builds");
    env.reset(0);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let actions: Vec<f32> = (0..1024).map(|_| rng.random_range(-2.0..2.0)).collect();
    let rates = (0..options.repeats)
        .map(|_| {
            let (start, mut n) = (Instant::now(), 0usize);
            while start.elapsed() < Duration::from_secs_f64(options.seconds) {
                for a in actions.chunks(1) {
                    std::hint::black_box(env.step(a));
                }
                n += actions.len();
            }
            n as f64 / start.elapsed().as_secs_f64()
        })
        .collect();
    BenchRow::new("pendulum env.step, raw", median(rates), "steps/s")
}

/// Whole training loop on Pendulum (64-32 nets, one update per step, evaluation included).
pub(super) fn end_to_end(
    method: &str,
    list_len: usize,
    options: &BenchOptions,
) -> Result<BenchRow> {
    let overrides: Map<String, serde_json::Value> = [
        ("total_steps", json!(4_000)),
        ("eval_every", json!(2_000)),
        ("warmup_steps", json!(1_000)),
        ("actor_hidden", json!([64, 32])),
        ("critic_hidden", json!([64, 32])),
        ("list_len", json!(list_len)),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let job = JobSpec::resolve(&options.catalog, method, "pendulum", 0, &overrides)?;
    let rates = (0..options.repeats)
        .map(|_| {
            let mut curve: Vec<EvalRecord> = Vec::new();
            train(&job, options.device, &mut curve)?
                .finished()
                .map(|s| s.steps_per_second)
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(BenchRow::new(
        format!("pendulum {method} training, end to end (64-32, K = {list_len})"),
        median(rates),
        "env steps/s",
    ))
}

/// Seconds per 1K training steps (act, env step, one update) of td3 and savo (K = 3) on RecSim
/// at 10K, 100K and 500K items with the paper's RecSim nets, timed over fewer steps where one
/// step is slow (1-NN at every proposal, on one thread, dominates at 500K items).
pub(super) fn discrete_rows(options: &BenchOptions) -> Result<Vec<BenchRow>> {
    let mut rows = Vec::new();
    let runs = [
        ("recsim", 1000, "exact"),
        ("recsim-100k", 200, "exact"),
        ("recsim-500k", 40, "exact"),
        ("recsim-500k", 200, "ivf"),
    ];
    for (env, steps, index) in runs {
        for (method, k) in [("td3", 1), ("savo", 3)] {
            let warmup = 200u64;
            let overrides: Map<String, serde_json::Value> = [
                ("total_steps", json!(warmup + steps)),
                ("eval_every", json!(warmup)),
                ("warmup_steps", json!(warmup)),
                ("eval_episodes", json!(1)),
                ("list_len", json!(k)),
                ("knn_index", json!(index)),
            ]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect();
            let job = JobSpec::resolve(&options.catalog, method, env, 0, &overrides)?;
            // From the end of warm-up (after the env and its items are built) to the end.
            let seconds = timed_runs(&job, options, warmup, warmup + steps)?
                .into_iter()
                .map(|s| s * 1000.0 / steps as f64)
                .collect();
            let name = format!(
                "{method} (K = {k}) on {env}, {index} 1-NN, per 1K steps (timed over {steps})"
            );
            rows.push(BenchRow::new(name, median(seconds), "s"));
        }
    }
    Ok(rows)
}
