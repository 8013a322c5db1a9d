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

use super::action_set::min_max_columns;
use super::discrete::{DiscreteTask, TASK_SEED, TASK_VARIANT, vectorize};
use super::vectorized::Outcome;
use super::{ActionSet, EnvEntry, EnvError, copy_seed};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::{Key, TaskVariant, TrainConfig, check};
use crate::metrics;
use nalgebra::{DMatrix, SymmetricEigen};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, Weak};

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

/// The items of one simulator: what users respond to and what the agent sees.
pub struct Catalog {
    /// N x dim: the true embeddings e_i.
    embeddings: Vec<f32>,
    dim: usize,
    pub set: Arc<ActionSet>,
    /// Starting interests to draw from (rows of `dim`); empty: uniform on [-1, 1]^dim.
    users: Vec<f32>,
    /// The authors' variant: each item's quality, which a click's cost in budget reads.
    quality: Vec<f32>,
}

/// The authors' user: budget 20, 0.5 per skipped item, at most 4 per click.
const BUDGET: f64 = 20.0;
const SKIP_COST: f64 = 0.5;
const CLICK_COST: f64 = 4.0;

/// The centre c_k of category k: the unit vector along axis k, negated for k >= 15.
fn centre(k: usize, axis: usize) -> f32 {
    match (axis == k, k < CATEGORIES / 2) {
        (true, true) => 1.0,
        (true, false) => -1.0,
        _ => 0.0,
    }
}

impl Catalog {
    /// Synthetic items from `task_seed`.
    pub fn synthetic(items: usize, noise: f64, extra_dims: usize, task_seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(task_seed);
        rng.set_stream(2);
        let mut embeddings = Vec::with_capacity(items * CATEGORIES);
        let width = CATEGORIES + extra_dims;
        let mut features = Vec::with_capacity(items * width);
        for _ in 0..items {
            let k = rng.random_range(0..CATEGORIES);
            let start = embeddings.len();
            for axis in 0..CATEGORIES {
                embeddings
                    .push(centre(k, axis) + ITEM_SPREAD * rng.sample::<f32, _>(StandardNormal));
            }
            for e in &embeddings[start..] {
                features.push(e + noise as f32 * rng.sample::<f32, _>(StandardNormal));
            }
            features.extend((0..extra_dims).map(|_| rng.sample::<f32, _>(StandardNormal)));
        }
        Self {
            embeddings,
            dim: CATEGORIES,
            set: Arc::new(ActionSet::min_max_scaled(features, width)),
            users: Vec::new(),
            quality: Vec::new(),
        }
    }

    /// The authors' synthetic items: balanced categories, true embeddings min-max scaled,
    /// the representation (scaled e_i + N(0, noise^2), `extra_dims` N(0, 1) columns) min-max
    /// scaled again, and a quality per item.
    pub fn synthetic_authors(items: usize, noise: f64, extra_dims: usize, task_seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(task_seed);
        rng.set_stream(5);
        let mut categories: Vec<usize> = (0..items).map(|i| i % CATEGORIES).collect();
        categories.shuffle(&mut rng);
        let mut embeddings: Vec<f32> = categories
            .iter()
            .flat_map(|k| (0..CATEGORIES).map(move |axis| centre(*k, axis)))
            .map(|c| c + ITEM_SPREAD * rng.sample::<f32, _>(StandardNormal))
            .collect();
        min_max_columns(&mut embeddings, CATEGORIES);
        let width = CATEGORIES + extra_dims;
        let mut features = Vec::with_capacity(items * width);
        for e in embeddings.chunks(CATEGORIES) {
            features.extend(
                e.iter()
                    .map(|x| x + noise as f32 * rng.sample::<f32, _>(StandardNormal)),
            );
            features.extend((0..extra_dims).map(|_| rng.sample::<f32, _>(StandardNormal)));
        }
        // m_k: linspace(-3, 0, 21) then linspace(0, 3, 9).
        let mean = |k: usize| {
            if k < 21 {
                -3.0 + 0.15 * k as f32
            } else {
                0.375 * (k - 21) as f32
            }
        };
        let quality = categories
            .iter()
            .map(|k| mean(*k) + 0.1 * rng.sample::<f32, _>(StandardNormal))
            .collect();
        Self {
            embeddings,
            dim: CATEGORIES,
            set: Arc::new(ActionSet::min_max_scaled(features, width)),
            users: Vec::new(),
            quality,
        }
    }

    pub fn len(&self) -> usize {
        self.embeddings.len() / self.dim
    }

    pub fn is_empty(&self) -> bool {
        self.embeddings.is_empty()
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    pub fn embedding(&self, item: usize) -> &[f32] {
        &self.embeddings[item * self.dim..(item + 1) * self.dim]
    }

    /// The authors' variant: the item's quality.
    pub fn quality(&self, item: usize) -> Option<f32> {
        self.quality.get(item).copied()
    }
}

/// How a user responds to a recommendation.
#[derive(Debug, Clone, Copy)]
pub struct UserModel {
    pub click_model: ClickModel,
    pub score_skip: f64,
    pub interest_step: f32,
    pub episode_len: usize,
}

impl UserModel {
    fn of(config: &TrainConfig) -> Self {
        Self {
            click_model: CLICK_MODEL.read(config),
            score_skip: SCORE_SKIP.read(config),
            interest_step: INTEREST_STEP.read::<f64>(config) as f32,
            episode_len: EPISODE_LEN.read(config),
        }
    }

    /// Probability of a click on an item of score <e_u, e_i>.
    pub fn click_probability(&self, score: f64) -> f64 {
        match self.click_model {
            ClickModel::Softmax => 1.0 / (1.0 + (self.score_skip - score).exp()),
            ClickModel::Proportional => {
                let s = softplus(score);
                s / (s + 2.0)
            }
        }
    }
}

/// One user session.
pub struct RecSim {
    catalog: Arc<Catalog>,
    model: UserModel,
    pub interest: Vec<f32>,
    t: usize,
    /// The authors' variant: this copy's user.
    pub budgeted: Option<BudgetedUser>,
}

/// The authors' user: one initial interest per copy, an update rate drawn at each reset, and a
/// time budget that ends the session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BudgetedUser {
    pub initial: Vec<f32>,
    pub alpha: f64,
    pub budget: f64,
}

impl RecSim {
    pub fn new(catalog: Arc<Catalog>, model: UserModel) -> Self {
        Self {
            interest: vec![0.0; catalog.dim],
            catalog,
            model,
            t: 0,
            budgeted: None,
        }
    }

    /// The authors' user for this copy, its initial interest clip(c_0 + 0.35 z) drawn from
    /// `seed`.
    pub fn with_budgeted_user(mut self, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(4);
        let initial = (0..self.catalog.dim)
            .map(|axis| {
                let z: f32 = rng.sample(StandardNormal);
                (centre(0, axis) + ITEM_SPREAD * z).clamp(-1.0, 1.0)
            })
            .collect();
        self.budgeted = Some(BudgetedUser {
            initial,
            alpha: 0.0,
            budget: BUDGET,
        });
        self
    }

    pub fn score(&self, item: usize) -> f64 {
        dot(&self.interest, self.catalog.embedding(item))
    }
}

fn dot(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| f64::from(*x) * f64::from(*y))
        .sum()
}

/// The catalog is shared and fixed; the session is the user's interest, the time and the
/// authors' budgeted user.
impl Persist for RecSim {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.interest)?;
        snapshot.value(&mut self.t)?;
        snapshot.value(&mut self.budgeted)
    }
}

impl DiscreteTask for RecSim {
    const METRICS: &'static [&'static str] = &[metrics::CLICK_PROBABILITY.name];

    fn obs_dim(&self) -> usize {
        self.catalog.dim
    }

    fn reset(&mut self, rng: &mut ChaCha8Rng, obs: &mut [f32]) {
        let d = self.catalog.dim;
        let users = &self.catalog.users;
        if let Some(user) = &mut self.budgeted {
            self.interest.copy_from_slice(&user.initial);
            user.alpha = rng.random_range(0.0..1.0);
            user.budget = BUDGET;
        } else if users.is_empty() {
            for v in &mut self.interest {
                *v = rng.random_range(-1.0..=1.0);
            }
        } else {
            let u = rng.random_range(0..users.len() / d);
            self.interest.copy_from_slice(&users[u * d..(u + 1) * d]);
        }
        self.t = 0;
        obs.copy_from_slice(&self.interest);
    }

    fn step(
        &mut self,
        item: usize,
        rng: &mut ChaCha8Rng,
        obs: &mut [f32],
        metrics: &mut Vec<f64>,
    ) -> Outcome {
        if self.budgeted.is_some() {
            return self.budgeted_step(item, rng, obs, metrics);
        }
        let score = self.score(item);
        let p = self.model.click_probability(score);
        let clicked = rng.random_bool(p.clamp(0.0, 1.0));
        if clicked {
            let e = self.catalog.embedding(item);
            let norms = dot(&self.interest, &self.interest).sqrt() * dot(e, e).sqrt();
            let cos = if norms > 0.0 { score / norms } else { 0.0 };
            let sign = if rng.random_bool(((1.0 + cos) / 2.0).clamp(0.0, 1.0)) {
                1.0
            } else {
                -1.0
            };
            let y = self.model.interest_step;
            for (u, x) in self.interest.iter_mut().zip(e) {
                *u = (*u + sign * y * (1.0 - u.abs()) * (x - *u)).clamp(-1.0, 1.0);
            }
        }
        self.t += 1;
        metrics.push(p);
        obs.copy_from_slice(&self.interest);
        Outcome {
            reward: f64::from(u8::from(clicked)),
            terminated: false,
            truncated: self.t >= self.model.episode_len,
        }
    }
}

impl RecSim {
    /// A step of the authors' user (see the module's documentation).
    fn budgeted_step(
        &mut self,
        item: usize,
        rng: &mut ChaCha8Rng,
        obs: &mut [f32],
        metrics: &mut Vec<f64>,
    ) -> Outcome {
        let d = self.score(item);
        let s = softplus(if d < 0.0 { d - 1.5 } else { d });
        let p = s / (s + 2.0);
        let clicked = rng.random_bool(p.clamp(0.0, 1.0));
        let user = self.budgeted.as_mut().expect("a budgeted user");
        if clicked {
            let e = self.catalog.embedding(item);
            let (lo, hi) = self
                .interest
                .iter()
                .fold((f32::INFINITY, 0.0f32), |(l, h), u| {
                    (l.min(u.abs()), h.max(u.abs()))
                });
            let towards = rng.random_bool(1.0 / (1.0 + (-d).exp()));
            let sign = if towards { 1.0 } else { -1.0 };
            for (u, x) in self.interest.iter_mut().zip(e) {
                let alpha = if hi > lo {
                    (u.abs() - lo) / (hi - lo)
                } else {
                    0.0
                };
                *u = (*u + sign * alpha * (x - *u)).clamp(-1.0, 1.0);
            }
            let spent = user.budget.min(CLICK_COST);
            user.budget += -spent + user.alpha * spent * f64::from(self.catalog.quality[item]);
        } else {
            user.budget -= SKIP_COST;
        }
        let terminated = user.budget <= 0.0;
        self.t += 1;
        metrics.push(p);
        obs.copy_from_slice(&self.interest);
        Outcome {
            reward: f64::from(u8::from(clicked)),
            terminated,
            truncated: !terminated && self.t >= self.model.episode_len,
        }
    }
}

fn softplus(x: f64) -> f64 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

/// Catalogs are large (500K items) and every job builds two envs: share them while alive.
fn cached(
    key: String,
    build: impl FnOnce() -> Result<Catalog, EnvError>,
) -> Result<Arc<Catalog>, EnvError> {
    static CACHE: Mutex<Vec<(String, Weak<Catalog>)>> = Mutex::new(Vec::new());
    let mut cache = CACHE.lock().unwrap_or_else(|e| e.into_inner());
    cache.retain(|(_, c)| c.strong_count() > 0);
    if let Some(c) = cache
        .iter()
        .find(|(k, _)| *k == key)
        .and_then(|(_, c)| c.upgrade())
    {
        return Ok(c);
    }
    let catalog = Arc::new(build()?);
    cache.push((key, Arc::downgrade(&catalog)));
    Ok(catalog)
}

/// The IVF index's cells and probes, where `config` asks for one.
fn ivf_of(config: &TrainConfig) -> Option<(usize, usize)> {
    (KNN_INDEX.read::<KnnIndex>(config) == KnnIndex::Ivf)
        .then(|| (IVF_CELLS.read(config), IVF_PROBE.read(config)))
}

/// The catalog's key in the cache, with the search its items are indexed for.
fn keyed(catalog: String, config: &TrainConfig) -> String {
    match ivf_of(config) {
        None => catalog,
        Some((cells, probe)) => format!("{catalog} ivf {cells} {probe}"),
    }
}

/// The catalog with its items indexed as `config` asks.
fn indexed(mut catalog: Catalog, config: &TrainConfig) -> Catalog {
    if let Some((cells, probe)) = ivf_of(config) {
        let set = Arc::try_unwrap(catalog.set).unwrap_or_else(|shared| shared.exact());
        catalog.set = Arc::new(set.with_ivf(cells, probe));
    }
    catalog
}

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

fn data_error(message: String) -> EnvError {
    EnvError::Invalid {
        env: "recsim-data".into(),
        message,
    }
}

const EXPECTED: &str = "a MovieLens directory holding u.item and u.data (ml-100k) or movies.csv \
                        and ratings.csv (ml-latest-small)";

/// Movies with their genres, and ratings, from a MovieLens directory.
pub struct MovieLens {
    /// Per movie, a 0/1 flag per genre.
    genres: Vec<Vec<f32>>,
    /// (user, movie, rating), dense indices.
    ratings: Vec<(usize, usize, f32)>,
    users: usize,
}

impl MovieLens {
    pub fn load(dir: &Path) -> Result<Self, EnvError> {
        if dir.as_os_str().is_empty() {
            return Err(data_error(format!("needs --set data_dir=PATH, {EXPECTED}")));
        }
        let has = |f: &str| dir.join(f).is_file();
        if has("u.item") && has("u.data") {
            Self::load_100k(dir)
        } else if has("movies.csv") && has("ratings.csv") {
            Self::load_latest(dir)
        } else {
            Err(data_error(format!(
                "data_dir {} is not {EXPECTED}",
                dir.display()
            )))
        }
    }

    fn read(path: &Path) -> Result<String, EnvError> {
        // ml-100k is Latin-1: read bytes, keep what is not UTF-8 as replacement characters
        // (only titles have any, and titles are not used).
        std::fs::read(path)
            .map(|b| String::from_utf8_lossy(&b).into_owned())
            .map_err(|e| data_error(format!("{}: {e}", path.display())))
    }

    fn load_100k(dir: &Path) -> Result<Self, EnvError> {
        let items_path = dir.join("u.item");
        let mut ids = HashMap::new();
        let mut genres = Vec::new();
        for (line_no, line) in Self::read(&items_path)?.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let fields: Vec<&str> = line.split('|').collect();
            let bad = || {
                data_error(format!(
                    "{}:{}: expected `id|title|date|video date|url|` and 19 genre flags",
                    items_path.display(),
                    line_no + 1
                ))
            };
            if fields.len() < 6 {
                return Err(bad());
            }
            let id: u64 = fields[0].trim().parse().map_err(|_| bad())?;
            let flags = fields[5..]
                .iter()
                .map(|f| f.trim().parse::<f32>().map_err(|_| bad()))
                .collect::<Result<Vec<_>, _>>()?;
            ids.insert(id, genres.len());
            genres.push(flags);
        }
        let ratings_path = dir.join("u.data");
        let ratings = Self::ratings(&ratings_path, '\t', false, &ids)?;
        Self::new(genres, ratings)
    }

    fn load_latest(dir: &Path) -> Result<Self, EnvError> {
        let movies_path = dir.join("movies.csv");
        let mut ids = HashMap::new();
        let mut names: Vec<String> = Vec::new();
        let mut movie_genres: Vec<Vec<usize>> = Vec::new();
        for (line_no, line) in Self::read(&movies_path)?.lines().enumerate().skip(1) {
            if line.trim().is_empty() {
                continue;
            }
            // movieId,title,genres: the title may hold quoted commas, the others cannot.
            let (id, rest) = line.split_once(',').unwrap_or((line, ""));
            let genre_field = rest.rsplit_once(',').map(|(_, g)| g);
            let id: Option<u64> = id.trim().parse().ok();
            let (Some(id), Some(genre_field)) = (id, genre_field) else {
                return Err(data_error(format!(
                    "{}:{}: expected `movieId,title,genres`",
                    movies_path.display(),
                    line_no + 1
                )));
            };
            let mut list = Vec::new();
            for g in genre_field.trim().split('|') {
                let index = match names.iter().position(|n| n == g) {
                    Some(i) => i,
                    None => {
                        names.push(g.to_string());
                        names.len() - 1
                    }
                };
                list.push(index);
            }
            ids.insert(id, movie_genres.len());
            movie_genres.push(list);
        }
        let genres = movie_genres
            .iter()
            .map(|list| {
                let mut flags = vec![0.0; names.len()];
                for g in list {
                    flags[*g] = 1.0;
                }
                flags
            })
            .collect();
        let ratings_path = dir.join("ratings.csv");
        let ratings = Self::ratings(&ratings_path, ',', true, &ids)?;
        Self::new(genres, ratings)
    }

    /// `user<sep>movie<sep>rating<sep>...` lines; users get dense indices in order of appearance.
    fn ratings(
        path: &Path,
        sep: char,
        header: bool,
        ids: &HashMap<u64, usize>,
    ) -> Result<Vec<(u64, usize, f32)>, EnvError> {
        let mut out = Vec::new();
        for (line_no, line) in Self::read(path)?
            .lines()
            .enumerate()
            .skip(usize::from(header))
        {
            if line.trim().is_empty() {
                continue;
            }
            let mut fields = line.split(sep).map(str::trim);
            let parsed = (|| {
                let user: u64 = fields.next()?.parse().ok()?;
                let movie: u64 = fields.next()?.parse().ok()?;
                let rating: f32 = fields.next()?.parse().ok()?;
                Some((user, movie, rating))
            })();
            let Some((user, movie, rating)) = parsed else {
                return Err(data_error(format!(
                    "{}:{}: expected user, movie and rating",
                    path.display(),
                    line_no + 1
                )));
            };
            let Some(&movie) = ids.get(&movie) else {
                return Err(data_error(format!(
                    "{}:{}: movie {movie} is not in the movie list",
                    path.display(),
                    line_no + 1
                )));
            };
            out.push((user, movie, rating));
        }
        Ok(out)
    }

    fn new(genres: Vec<Vec<f32>>, raw: Vec<(u64, usize, f32)>) -> Result<Self, EnvError> {
        if genres.len() < 2 || raw.is_empty() {
            return Err(data_error(
                "the data has fewer than 2 movies or no ratings".into(),
            ));
        }
        let mut users = HashMap::new();
        let ratings = raw
            .into_iter()
            .map(|(u, m, r)| {
                let next = users.len();
                (*users.entry(u).or_insert(next), m, r)
            })
            .collect();
        Ok(Self {
            genres,
            ratings,
            users: users.len(),
        })
    }

    pub fn movies(&self) -> usize {
        self.genres.len()
    }

    /// Items and users from a rank-`rank` factorization of the centred ratings (zero where
    /// unrated): R ~ P Q^T with P = U sqrt(S), Q = V sqrt(S), from the eigenvectors of R R^T;
    /// both scaled together into [-1, 1].
    pub fn catalog(&self, rank: usize) -> Catalog {
        let (u, m) = (self.users, self.movies());
        let mean =
            self.ratings.iter().map(|r| f64::from(r.2)).sum::<f64>() / self.ratings.len() as f64;
        let mut r = DMatrix::<f64>::zeros(u, m);
        for &(user, movie, rating) in &self.ratings {
            r[(user, movie)] = f64::from(rating) - mean;
        }
        let eigen = SymmetricEigen::new(&r * r.transpose());
        let mut order: Vec<usize> = (0..u).collect();
        order.sort_by(|a, b| eigen.eigenvalues[*b].total_cmp(&eigen.eigenvalues[*a]));
        let rank = rank.min(u);
        let mut users = DMatrix::<f64>::zeros(u, rank);
        let mut items = DMatrix::<f64>::zeros(m, rank);
        for (c, &k) in order.iter().take(rank).enumerate() {
            let sigma = eigen.eigenvalues[k].max(0.0).sqrt();
            if sigma <= 1e-12 {
                continue;
            }
            let uk = eigen.eigenvectors.column(k);
            let vk = r.transpose() * uk / sigma;
            users.set_column(c, &(uk * sigma.sqrt()));
            items.set_column(c, &(vk * sigma.sqrt()));
        }
        let scale = users.amax().max(items.amax()).max(1e-12);
        let to_f32 = |x: &DMatrix<f64>| -> Vec<f32> {
            // Row-major rows of `rank`.
            (0..x.nrows())
                .flat_map(|i| (0..rank).map(move |c| (x[(i, c)] / scale) as f32))
                .collect()
        };
        let embeddings = to_f32(&items);
        let genre_dims = self.genres[0].len();
        let mut features = Vec::with_capacity(m * (genre_dims + rank));
        for (movie, flags) in self.genres.iter().enumerate() {
            features.extend_from_slice(flags);
            features.extend_from_slice(&embeddings[movie * rank..(movie + 1) * rank]);
        }
        Catalog {
            dim: rank,
            set: Arc::new(ActionSet::min_max_scaled(features, genre_dims + rank)),
            users: to_f32(&users),
            embeddings,
            quality: Vec::new(),
        }
    }
}
