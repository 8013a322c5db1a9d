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

pub use catalog::Catalog;
use catalog::{cached, indexed, keyed};
pub use movielens::MovieLens;
use movielens::data_error;
pub use simulator::{RecSim, UserModel};

use super::discrete::{TASK_SEED, TASK_VARIANT, vectorize};
use super::{EnvEntry, EnvError, copy_seed};
use crate::config::{Key, TaskVariant, TrainConfig, check};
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

pub const ITEMS: Key = Key {
    name: "items",
    default: || json!(10_000),
    check: |value| match value.as_u64() {
        Some(n) if n >= CATEGORIES as u64 => Ok(()),
        _ => Err("must be an integer of at least 30 (one item per category)".into()),
    },
    meaning: "RecSim's number of items (the env names set 10K, 100K and 500K)",
};

pub const ITEM_NOISE: Key = Key {
    name: "item_noise",
    default: || json!(1.0),
    check: check::non_negative,
    meaning: "RecSim: std of the per-item noise on the true embedding in the representation",
};

pub const EXTRA_DIMS: Key = Key {
    name: "extra_dims",
    default: || json!(15),
    check: check::count,
    meaning: "RecSim: random N(0, 1) dimensions appended to the representation",
};

pub const CLICK_MODEL: Key = Key {
    name: "click_model",
    default: || json!("softmax"),
    check: check::parses::<ClickModel>,
    meaning: "RecSim: softmax over [<e_u, e_i>, score_skip], or `\"proportional\"` (softplus(s) / (softplus(s) + 2), the authors' code)",
};

pub const SCORE_SKIP: Key = Key {
    name: "score_skip",
    default: || json!(0.0),
    check: check::finite,
    meaning: "RecSim: the skip option's score in the softmax click model",
};

pub const INTEREST_STEP: Key = Key {
    name: "interest_step",
    default: || json!(0.3),
    check: check::unit,
    meaning: "RecSim: the interest dynamics' step y",
};

pub const EPISODE_LEN: Key = Key {
    name: "episode_len",
    default: || json!(20),
    check: check::positive_count,
    meaning: "RecSim: steps per episode",
};

pub const KNN_INDEX: Key = Key {
    name: "knn_index",
    default: || json!("exact"),
    check: check::parses::<KnnIndex>,
    meaning: "RecSim: nearest-item search, `\"exact\"` or the approximate `\"ivf\"` (k-means cells, `ivf_cells` and `ivf_probe`)",
};

pub const IVF_CELLS: Key = Key {
    name: "ivf_cells",
    default: || json!(0),
    check: check::count,
    meaning: "RecSim with `knn_index = \"ivf\"`: k-means cells (0: sqrt(items))",
};

pub const IVF_PROBE: Key = Key {
    name: "ivf_probe",
    default: || json!(48),
    check: check::positive_count,
    meaning: "RecSim with `knn_index = \"ivf\"`: the cells each query scans",
};

pub const DATA_DIR: Key = Key {
    name: "data_dir",
    default: || json!(""),
    check: check::parses::<String>,
    meaning: "`recsim-data`: the MovieLens directory (ml-100k or ml-latest-small layout)",
};

pub const FACTOR_RANK: Key = Key {
    name: "factor_rank",
    default: || json!(16),
    check: check::positive_count,
    meaning: "`recsim-data`: the rank of the ratings factorization (the item and user embeddings)",
};

/// The keys of the synthetic catalogs, and of the MovieLens one.
const SYNTHETIC_KEYS: &[Key] = &[
    TASK_SEED,
    TASK_VARIANT,
    ITEMS,
    ITEM_NOISE,
    EXTRA_DIMS,
    CLICK_MODEL,
    SCORE_SKIP,
    INTEREST_STEP,
    EPISODE_LEN,
    KNN_INDEX,
    IVF_CELLS,
    IVF_PROBE,
];
const DATA_KEYS: &[Key] = &[
    TASK_SEED,
    CLICK_MODEL,
    SCORE_SKIP,
    INTEREST_STEP,
    EPISODE_LEN,
    DATA_DIR,
    FACTOR_RANK,
    KNN_INDEX,
    IVF_CELLS,
    IVF_PROBE,
];

pub(super) const ENTRIES: &[EnvEntry] = &[
    EnvEntry {
        name: "recsim",
        discrete: true,
        summary: "RecSim: 10K items in 30 categories, 45-dim noisy representations, 20 steps",
        defaults: || defaults(10_000),
        episode_limit: |config| EPISODE_LEN.read(config),
        keys: SYNTHETIC_KEYS,
        make: make_synthetic,
    },
    EnvEntry {
        name: "recsim-100k",
        discrete: true,
        summary: "RecSim with 100K items",
        defaults: || defaults(100_000),
        episode_limit: |config| EPISODE_LEN.read(config),
        keys: SYNTHETIC_KEYS,
        make: make_synthetic,
    },
    EnvEntry {
        name: "recsim-500k",
        discrete: true,
        summary: "RecSim with 500K items",
        defaults: || defaults(500_000),
        episode_limit: |config| EPISODE_LEN.read(config),
        keys: SYNTHETIC_KEYS,
        make: make_synthetic,
    },
    EnvEntry {
        name: "recsim-data",
        discrete: true,
        summary: "RecSim on MovieLens movies (--set data_dir=PATH: ml-100k or ml-latest-small)",
        defaults: || defaults(10_000),
        episode_limit: |config| EPISODE_LEN.read(config),
        keys: DATA_KEYS,
        make: make_data,
    },
];

fn env_of(catalog: Arc<Catalog>, config: &TrainConfig, n: usize) -> Box<dyn super::VecEnv> {
    let model = UserModel::of(config);
    let authors = !catalog.quality.is_empty();
    let task_seed: u64 = TASK_SEED.read(config);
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
    let (items, noise, extra_dims): (usize, f64, usize) = (
        ITEMS.read(config),
        ITEM_NOISE.read(config),
        EXTRA_DIMS.read(config),
    );
    let key = format!(
        "synthetic {items} {noise} {extra_dims} {} {:?}",
        TASK_SEED.read::<u64>(config),
        TASK_VARIANT.read::<TaskVariant>(config)
    );
    let catalog = cached(keyed(key, config), || {
        let build = match TASK_VARIANT.read::<TaskVariant>(config) {
            TaskVariant::Paper => Catalog::synthetic,
            TaskVariant::Authors => Catalog::synthetic_authors,
        };
        let catalog = build(items, noise, extra_dims, TASK_SEED.read::<u64>(config));
        Ok(indexed(catalog, config))
    })?;
    Ok(env_of(catalog, config, n))
}

fn make_data(config: &TrainConfig, n: usize) -> Result<Box<dyn super::VecEnv>, EnvError> {
    if TASK_VARIANT.read::<TaskVariant>(config) == TaskVariant::Authors {
        return Err(data_error(
            "task_variant = \"authors\" is defined for the synthetic catalogs (recsim, \
             recsim-100k, recsim-500k) only"
                .into(),
        ));
    }
    let dir = PathBuf::from(DATA_DIR.read::<String>(config));
    let rank: usize = FACTOR_RANK.read(config);
    let key = format!("movielens {} {rank}", dir.display());
    let catalog = cached(keyed(key, config), || {
        let data = MovieLens::load(&dir)?;
        Ok(indexed(data.catalog(rank), config))
    })?;
    Ok(env_of(catalog, config, n))
}
