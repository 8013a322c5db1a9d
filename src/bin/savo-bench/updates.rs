//! Gradient updates per second of the agents' own `update`, on replayed random transitions,
//! each with the matrix-product FLOPs it runs (counted by the nets themselves, `nn::flops`) and
//! the share of the core's measured peak that this makes.

use super::timing::median;
use super::{BenchOptions, BenchRow};
use anyhow::Result;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use savo::agent::AgentContext;
use savo::config::TrainConfig;
use savo::nn::{Compute, flops};
use savo::replay::ReplayBuffer;
use std::time::{Duration, Instant};

const WARMUP_UPDATES: usize = 10;

/// An update's rate and its arithmetic.
struct Rated {
    rate: f64,
    flop: f64,
}

impl Rated {
    fn row(&self, name: impl Into<String>, peak: f64) -> BenchRow {
        BenchRow::new(name, self.rate, "updates/s").of_peak(self.flop, peak)
    }
}

/// The `updates` group: TD3 and SAVO (K = 1, 3, 5) at HalfCheetah's dimensions (17
/// observations, 6 actions), against `peak` GFLOP/s.
pub(super) fn rows(options: &BenchOptions, peak: f64) -> Result<Vec<BenchRow>> {
    let td3_400 = updates("td3", 1, &[400, 300], options)?;
    let td3_64 = updates("td3", 1, &[64, 32], options)?;
    let mut rows = vec![
        td3_400
            .row("td3 update, 400-300 nets, batch 256", peak)
            .at_least(70.0),
        td3_64
            .row("td3 update, 64-32 nets, batch 256", peak)
            .at_least(800.0),
    ];
    let mut savo = Vec::new();
    for k in [1, 3, 5] {
        let rated = updates("savo", k, &[256, 256], options)?;
        rows.push(rated.row(
            format!("savo update, K = {k}, 256-256 nets, batch 256"),
            peak,
        ));
        savo.push(rated);
    }
    // Over the `td3` agent's own update at the same nets (SAVO's K = 1 path gives the same
    // numbers, not necessarily at the same speed). Its arithmetic ratio is what the cost
    // would be if both ran at the same share of the peak.
    let td3 = updates("td3", 1, &[256, 256], options)?;
    rows.push(td3.row("td3 update, 256-256 nets, batch 256", peak));
    rows.push(
        BenchRow::new(
            "savo K = 3 update, cost over td3's (256-256)",
            td3.rate / savo[1].rate,
            "x",
        )
        .at_most(2.5),
    );
    let arithmetic = savo[1].flop / td3.flop;
    rows.push(BenchRow::new(
        "savo K = 3 update, FLOPs over td3's (256-256)",
        arithmetic,
        "x",
    ));
    rows.push(
        BenchRow::new(
            "savo K = 3 update, cost over its FLOPs ratio (256-256)",
            td3.rate / savo[1].rate / arithmetic,
            "x",
        )
        .at_most(1.2),
    );
    Ok(rows)
}

/// One row per registered method (K = 3 but for td3): its update at 256-256 nets, against
/// `peak` GFLOP/s.
pub(super) fn method_row(
    method: &str,
    list_len: usize,
    options: &BenchOptions,
    peak: f64,
) -> Result<BenchRow> {
    let name = format!("{method} update, K = {list_len}, 256-256 nets, batch 256");
    Ok(updates(method, list_len, &[256, 256], options)?.row(name, peak))
}

/// Gradient updates per second (one critic step each, actors every second), batch 256, and the
/// matrix-product FLOPs of an update (the mean over 10 warm-up updates, so that the actors'
/// every-second step is counted at its share).
fn updates(
    method: &str,
    list_len: usize,
    hidden: &[usize],
    options: &BenchOptions,
) -> Result<Rated> {
    let (obs_dim, act_dim, batch) = (17, 6, 256);
    let config = TrainConfig {
        actor_hidden: hidden.to_vec(),
        critic_hidden: hidden.to_vec(),
        batch_size: batch,
        list_len,
        ..TrainConfig::default()
    }
    .check()?;
    let mut agent = options.catalog.agent(
        method,
        AgentContext {
            config: &config,
            obs_dim,
            act_dim,
            compute: Compute::new(options.device)?,
            seed: 0,
            action_set: None,
        },
    )?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut replay = ReplayBuffer::new(20_000, obs_dim, act_dim, agent.replay_extras());
    for _ in 0..20_000 {
        let o: Vec<f32> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let a: Vec<f32> = (0..act_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let extras = agent.warmup_extras(&a);
        replay.push(&o, &a, rng.random_range(-1.0..1.0), &o, false, &extras);
    }
    let batches: Vec<_> = (0..64).map(|_| replay.sample(batch, &mut rng)).collect();
    let before = flops::counted();
    for b in batches.iter().take(WARMUP_UPDATES) {
        agent.update(b);
    }
    let flop = (flops::counted() - before) as f64 / WARMUP_UPDATES as f64;
    let rates = (0..options.repeats)
        .map(|_| {
            let (start, mut n) = (Instant::now(), 0usize);
            while start.elapsed() < Duration::from_secs_f64(options.seconds) {
                agent.update(&batches[n % batches.len()]);
                n += 1;
            }
            agent.diagnostics(); // waits for queued work on asynchronous devices
            n as f64 / start.elapsed().as_secs_f64()
        })
        .collect();
    Ok(Rated {
        rate: median(rates),
        flop,
    })
}
