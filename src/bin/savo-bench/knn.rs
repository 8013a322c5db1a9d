//! Nearest-item search over large action sets: exact 1-NN, and the IVF index's recall and
//! speed-up over exact on RecSim's own items.

use super::timing::{paired_rates, rate_of};
use super::{BenchOptions, BenchRow};
use anyhow::Result;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use savo::env::{self, ActionSet};
use std::time::Instant;

/// Exact 1-NN queries per second over 500K items x 45 dimensions (RecSim-500k's size), in
/// batches of 256 proposals: one thread, then every core.
pub(super) fn knn_rows(options: &BenchOptions) -> Result<Vec<BenchRow>> {
    let (items, dim, batch) = (500_000, 45, 256);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let set = ActionSet::new(
        (0..items * dim)
            .map(|_| rng.random_range(-1.0..=1.0))
            .collect(),
        dim,
    );
    let queries: Vec<f32> = (0..batch * dim)
        .map(|_| rng.random_range(-1.0..=1.0))
        .collect();
    let mut query = || {
        std::hint::black_box(set.nearest(&queries, 1));
    };
    let single = rate_of(options, batch, &mut query);
    let all = rayon::ThreadPoolBuilder::new().build()?;
    let threads = all.current_num_threads();
    let parallel = all.install(|| rate_of(options, batch, &mut query));
    Ok(vec![
        BenchRow::new(
            format!("1-NN, {items} x {dim} items, one thread"),
            single,
            "queries/s",
        ),
        BenchRow::new(
            format!("1-NN, {items} x {dim} items, {threads} threads"),
            parallel,
            "queries/s",
        )
        .at_least(2000.0),
    ])
}

/// The approximate index on RecSim's own items against exact search, one thread: recall@1
/// for queries near items (an item plus N(0, 0.1^2) noise per dimension, where trained
/// proposals land; 4096 of them) and uniform in the box (the worst case: far from every cell),
/// and the speed-up of 256-query batches, at the default `ivf_probe` and at the fewest probes
/// of [`PROBE_LADDER`] that reach recall 0.99 (the target). That operating point is
/// chosen on those queries, so its recall is measured again on 4096 fresh ones.
pub(super) fn ivf_rows(env_name: &str, options: &BenchOptions) -> Result<Vec<BenchRow>> {
    let catalog = &options.catalog;
    let config = catalog.schema().resolve(
        &(catalog.task(env_name)?.defaults)()
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
    )?;
    let env = catalog.env(env_name, &config, 1)?;
    let exact = env.action_set().expect("a discrete task").exact();
    let (n, d, batch) = (exact.len(), exact.dim(), 256);
    let started = Instant::now();
    let knn = env::KnnParams::of(&config);
    let probe = knn.ivf_probe;
    let mut approximate = exact.exact().with_ivf(knn.ivf_cells, probe);
    let build = started.elapsed().as_secs_f64();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut near_items = || -> Vec<f32> {
        (0..16 * batch)
            .flat_map(|_| {
                let item = rng.random_range(0..n);
                exact
                    .rep(item)
                    .iter()
                    .map(|x| {
                        (x + 0.1 * rng.sample::<f32, _>(rand_distr::StandardNormal))
                            .clamp(-1.0, 1.0)
                    })
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    let near = near_items();
    let fresh = near_items();
    let uniform: Vec<f32> = (0..batch * d)
        .map(|_| rng.random_range(-1.0..=1.0))
        .collect();
    let truth_near = exact.nearest(&near, 1);
    let truth_uniform = exact.nearest(&uniform, 1);
    let recall = |index: &ActionSet, queries: &[f32], truth: &[usize]| {
        let found = index.nearest(queries, 1);
        let hits = truth.iter().zip(&found).filter(|(a, b)| a == b).count();
        hits as f64 / truth.len() as f64
    };
    // The speed-ups over exact of `queries` (rows) at a time: exact's rate, the index's and
    // their ratio.
    let speed_up = |index: &ActionSet, queries: &[f32]| {
        paired_rates(
            options,
            queries.len() / d,
            || {
                std::hint::black_box(exact.nearest(queries, 1));
            },
            || {
                std::hint::black_box(index.nearest(queries, 1));
            },
        )
    };
    let timed = &near[..batch * d];
    let label = format!("ivf 1-NN, {n} x {d} RecSim items");
    let at_default = format!("{label}, probe {probe} (default)");
    let (exact_rate, rate, default_speed_up) = speed_up(&approximate, timed);
    let mut rows = vec![
        BenchRow::new(
            format!("{at_default}: recall@1, queries near items"),
            recall(&approximate, &near, &truth_near),
            "recall",
        )
        .at_least(0.99),
        BenchRow::new(
            format!("{at_default}: recall@1, uniform queries"),
            recall(&approximate, &uniform, &truth_uniform),
            "recall",
        ),
        BenchRow::new(
            format!("{at_default}: queries/s, median (exact's median {exact_rate:.0})"),
            rate,
            "queries/s",
        ),
        BenchRow::new(
            format!("{at_default}: speed-up over exact (index built in {build:.1} s)"),
            default_speed_up,
            "x",
        ),
    ];
    // Acting asks for one query at a time.
    rows.push(
        BenchRow::new(
            format!("{at_default}: speed-up, one query at a time (acting)"),
            speed_up(&approximate, &near[..d]).2,
            "x",
        )
        .at_least(10.0),
    );
    let ladder: Vec<(usize, f64)> = PROBE_LADDER
        .iter()
        .map(|p| {
            approximate.set_ivf_probe(*p);
            (*p, recall(&approximate, &near, &truth_near))
        })
        .collect();
    let listed: Vec<String> = ladder.iter().map(|(p, r)| format!("{p}: {r:.3}")).collect();
    match ladder.iter().find(|(_, r)| *r >= 0.99) {
        Some((fewest, reached)) => {
            approximate.set_ivf_probe(*fewest);
            // The default's measurement where the default is the fewest.
            let speed_up = if *fewest == probe {
                default_speed_up
            } else {
                speed_up(&approximate, timed).2
            };
            let at_fewest = format!(
                "{label}, fewest probes for recall@1 0.99 near items (by probe, {}): {fewest} \
                 (recall {reached:.3})",
                listed.join(", ")
            );
            let truth_fresh = exact.nearest(&fresh, 1);
            rows.push(
                BenchRow::new(
                    format!(
                        "{at_fewest}: recall@1, {} fresh queries near items",
                        fresh.len() / d
                    ),
                    recall(&approximate, &fresh, &truth_fresh),
                    "recall",
                )
                .at_least(0.99),
            );
            rows.push(
                BenchRow::new(format!("{at_fewest}: speed-up over exact"), speed_up, "x")
                    .at_least(10.0),
            );
        }
        None => rows.push(
            BenchRow::new(
                format!(
                    "{label}: no probe count of the ladder reaches recall@1 0.99 near items ({})",
                    listed.join(", ")
                ),
                0.0,
                "x",
            )
            .at_least(10.0),
        ),
    }
    Ok(rows)
}

/// The probe counts `bench` tries for the fewest that reach recall 0.99: every 4 from 8 to 48.
const PROBE_LADDER: [usize; 11] = [8, 12, 16, 20, 24, 28, 32, 36, 40, 44, 48];
