//! RecSim (the paper's appendix B.2, SPEC section 3) and RecSim on MovieLens data.
//!
//! A user with interest e_u in [-1, 1]^e (the observation, fully observable) is shown one item
//! per step and clicks with a probability from the score <e_u, e_i>: softmax over
//! [score, score_skip] (`click_model = "softmax"`) or softplus(score) / (softplus(score) + 2)
//! (`"proportional"`). Reward 1 per click. On a click the interest moves toward the item with
//! probability (1 + cos(e_u, e_i)) / 2 and away otherwise, by y (1 - |e_u|) (e_i - e_u)
//! elementwise, clipped to [-1, 1]. Episodes last `episode_len` steps.
//!
//! `recsim*`: 30 categories with centres +-(unit axis), e_i ~ N(c_k, 0.35^2 I); the agent sees
//! e_i + N(0, item_noise^2) with `extra_dims` random dimensions appended, each column min-max
//! scaled to [-1, 1]. `recsim-data`: MovieLens movies; e_i and the users' starting interests
//! come from a rank-`factor_rank` factorization of the centred ratings, the representation is
//! [genres, e_i], and each episode starts from a real user.
//!
//! `task_variant = "authors"` (synthetic catalogs) is the authors' code (`large_rl/envs/recsim/`):
//! categories balanced (N/30 items each, shuffled) and the true embeddings min-max scaled per
//! column before anything reads them; items carry a quality ~ N(m_k, 0.1), m the 30 values
//! linspace(-3, 0, 21) ++ linspace(0, 3, 9); each copy keeps one initial user, clip(c_0 +
//! 0.35 z) (their one-sample `make_blobs` always draws from centre 0), and draws an update rate
//! alpha ~ U(0, 1) at each reset. Clicks with p = s / (s + 2), s = softplus(d - 1.5 [d < 0]),
//! d = <e_u, e_i>. On a click, with alpha_j = (|u_j| - min |u|) / (max |u| - min |u|), the
//! interest moves by +-alpha (e_i - e_u) (towards with probability sigmoid(d)), clipped. A time
//! budget of 20 loses 0.5 per skipped item, and min(budget, 4) (1 - alpha quality_i) per click;
//! the episode terminates when it is spent (and is truncated at `episode_len`).

mod catalog;
mod movielens;
mod simulator;

pub use catalog::{ItemCatalog, KnnParams, SyntheticParams};
use catalog::{cached, indexed, keyed};
use movielens::data_error;
pub use movielens::{MovieLens, MovieLensParams};
pub use simulator::{RecSim, UserModel, UserParams};

use super::discrete::{TaskParams, vectorize};
use super::{EnvEntry, EnvError, copy_seed};
use crate::config::{Key, TaskVariant, TrainConfig};
use crate::metrics;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use std::path::PathBuf;
use std::sync::Arc;

pub const CATEGORIES: usize = 30;
const ITEM_SPREAD: f32 = 0.35;

fn defaults(items: usize) -> Vec<(&'static str, Value)> {
    vec![
        ("items", json!(items)),
        ("warmup_steps", json!(1000)),
        ("eval_episodes", json!(50)),
        // The paper's table (appendix E) for RecSim.
        ("actor_hidden", json!([64, 32, 32, 16])),
        ("critic_hidden", json!([64, 32])),
    ]
}

/// RecSim's click model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClickModel {
    /// Softmax over [<e_u, e_i>, score_skip] (the paper).
    Softmax,
    /// softplus(score) / (softplus(score) + 2) (the authors' code).
    Proportional,
}

/// How a discrete task finds the items nearest a vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum KnnIndex {
    /// Brute force, exact (the default).
    Exact,
    /// An inverted-file index over k-means cells (`ivf_cells`, `ivf_probe`): approximate.
    Ivf,
}

/// The keys of the synthetic catalogs, and of the MovieLens one.
const SYNTHETIC_KEYS: &[&[Key]] = &[
    TaskParams::KEYS,
    SyntheticParams::KEYS,
    UserParams::KEYS,
    KnnParams::KEYS,
];
const DATA_KEYS: &[&[Key]] = &[
    TaskParams::KEYS,
    UserParams::KEYS,
    MovieLensParams::KEYS,
    KnnParams::KEYS,
];

pub(super) const ENTRIES: &[EnvEntry] = &[
    EnvEntry {
        name: "recsim",
        discrete: true,
        docs: "environments/recsim.md",
        summary: "RecSim: 10K items in 30 categories, 45-dim noisy representations, 20 steps",
        defaults: || defaults(10_000),
        episode_limit: |config| UserParams::of(config).episode_len,
        keys: SYNTHETIC_KEYS,
        metrics: &[metrics::Writes::always(metrics::CLICK_PROBABILITY)],
        make: make_synthetic,
    },
    EnvEntry {
        name: "recsim-100k",
        discrete: true,
        docs: "environments/recsim.md",
        summary: "RecSim with 100K items",
        defaults: || defaults(100_000),
        episode_limit: |config| UserParams::of(config).episode_len,
        keys: SYNTHETIC_KEYS,
        metrics: &[metrics::Writes::always(metrics::CLICK_PROBABILITY)],
        make: make_synthetic,
    },
    EnvEntry {
        name: "recsim-500k",
        discrete: true,
        docs: "environments/recsim.md",
        summary: "RecSim with 500K items",
        defaults: || defaults(500_000),
        episode_limit: |config| UserParams::of(config).episode_len,
        keys: SYNTHETIC_KEYS,
        metrics: &[metrics::Writes::always(metrics::CLICK_PROBABILITY)],
        make: make_synthetic,
    },
    EnvEntry {
        name: "recsim-data",
        discrete: true,
        docs: "environments/recsim.md",
        summary: "RecSim on MovieLens movies (--set data_dir=PATH: ml-100k or ml-latest-small)",
        defaults: || defaults(10_000),
        episode_limit: |config| UserParams::of(config).episode_len,
        keys: DATA_KEYS,
        metrics: &[metrics::Writes::always(metrics::CLICK_PROBABILITY)],
        make: make_data,
    },
];

fn env_of(catalog: Arc<ItemCatalog>, config: &TrainConfig, n: usize) -> Box<dyn super::VecEnv> {
    let model = UserModel::of(config);
    let authors = !catalog.quality.is_empty();
    let task_seed = TaskParams::of(config).task_seed;
    let copies = (0..n)
        .map(|i| {
            let copy = RecSim::new(catalog.clone(), model);
            if authors {
                copy.with_budgeted_user(copy_seed(task_seed, i))
            } else {
                copy
            }
        })
        .collect();
    Box::new(vectorize(copies, catalog.set.clone(), -1.0, 1.0))
}

fn make_synthetic(config: &TrainConfig, n: usize) -> Result<Box<dyn super::VecEnv>, EnvError> {
    let SyntheticParams {
        items,
        item_noise: noise,
        extra_dims,
    } = SyntheticParams::of(config);
    let task = TaskParams::of(config);
    let key = format!(
        "synthetic {items} {noise} {extra_dims} {} {:?}",
        task.task_seed, task.task_variant
    );
    let catalog = cached(keyed(key, config), || {
        let build = match task.task_variant {
            TaskVariant::Paper => ItemCatalog::synthetic,
            TaskVariant::Authors => ItemCatalog::synthetic_authors,
        };
        let catalog = build(items, noise, extra_dims, task.task_seed);
        Ok(indexed(catalog, config))
    })?;
    Ok(env_of(catalog, config, n))
}

fn make_data(config: &TrainConfig, n: usize) -> Result<Box<dyn super::VecEnv>, EnvError> {
    if TaskParams::of(config).task_variant == TaskVariant::Authors {
        return Err(data_error(
            "task_variant = \"authors\" is defined for the synthetic catalogs (recsim, \
             recsim-100k, recsim-500k) only"
                .into(),
        ));
    }
    let MovieLensParams {
        data_dir,
        factor_rank: rank,
    } = MovieLensParams::of(config);
    let dir = PathBuf::from(data_dir);
    let key = format!("movielens {} {rank}", dir.display());
    let catalog = cached(keyed(key, config), || {
        let data = MovieLens::load(&dir)?;
        Ok(indexed(data.catalog(rank), config))
    })?;
    Ok(env_of(catalog, config, n))
}
