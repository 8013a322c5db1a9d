//! The items of a simulator: synthetic catalogs and the share cache, with their search index.

use super::{CATEGORIES, ITEM_SPREAD, KnnIndex};
use crate::config::{TrainConfig, check, params};
use crate::env::action_set::min_max_columns;
use crate::env::{ActionSet, EnvError};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::sync::{Arc, Mutex, Weak};

params! {
    /// The synthetic catalogs' items: how many, and how noisy their representations are.
    pub struct SyntheticParams {
        items: usize = 10_000, items_check,
            "RecSim's number of items (the env names set 10K, 100K and 500K)";
        item_noise: f64 = 1.0, check::non_negative,
            "RecSim: std of the per-item noise on the true embedding in the representation";
        extra_dims: usize = 15, check::count,
            "RecSim: random N(0, 1) dimensions appended to the representation";
    }
}

fn items_check(value: &serde_json::Value) -> Result<(), String> {
    match value.as_u64() {
        Some(n) if n >= CATEGORIES as u64 => Ok(()),
        _ => Err("must be an integer of at least 30 (one item per category)".into()),
    }
}

params! {
    /// How a catalog's items are searched for the nearest to a vector.
    pub struct KnnParams {
        knn_index: KnnIndex = KnnIndex::Exact, check::type_only,
            "RecSim: nearest-item search, `\"exact\"` or the approximate `\"ivf\"` (k-means cells, `ivf_cells` and `ivf_probe`)";
        ivf_cells: usize = 0, check::count,
            "RecSim with `knn_index = \"ivf\"`: k-means cells (0: sqrt(items))";
        ivf_probe: usize = 48, check::positive_count,
            "RecSim with `knn_index = \"ivf\"`: the cells each query scans";
    }
}

/// The items of one simulator: what users respond to and what the agent sees.
pub struct ItemCatalog {
    /// N x dim: the true embeddings e_i.
    pub(super) embeddings: Vec<f32>,
    pub(super) dim: usize,
    pub set: Arc<ActionSet>,
    /// Starting interests to draw from (rows of `dim`); empty: uniform on [-1, 1]^dim.
    pub(super) users: Vec<f32>,
    /// The authors' variant: each item's quality, which a click's cost in budget reads.
    pub(super) quality: Vec<f32>,
}

/// The centre c_k of category k: the unit vector along axis k, negated for k >= 15.
pub(super) fn centre(k: usize, axis: usize) -> f32 {
    match (axis == k, k < CATEGORIES / 2) {
        (true, true) => 1.0,
        (true, false) => -1.0,
        _ => 0.0,
    }
}

impl ItemCatalog {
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

/// Catalogs are large (500K items) and every job builds two envs: share them while alive.
pub(super) fn cached(
    key: String,
    build: impl FnOnce() -> Result<ItemCatalog, EnvError>,
) -> Result<Arc<ItemCatalog>, EnvError> {
    static CACHE: Mutex<Vec<(String, Weak<ItemCatalog>)>> = Mutex::new(Vec::new());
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
pub(super) fn ivf_of(config: &TrainConfig) -> Option<(usize, usize)> {
    let knn = KnnParams::of(config);
    (knn.knn_index == KnnIndex::Ivf).then_some((knn.ivf_cells, knn.ivf_probe))
}

/// The catalog's key in the cache, with the search its items are indexed for.
pub(super) fn keyed(catalog: String, config: &TrainConfig) -> String {
    match ivf_of(config) {
        None => catalog,
        Some((cells, probe)) => format!("{catalog} ivf {cells} {probe}"),
    }
}

/// The catalog with its items indexed as `config` asks.
pub(super) fn indexed(mut catalog: ItemCatalog, config: &TrainConfig) -> ItemCatalog {
    if let Some((cells, probe)) = ivf_of(config) {
        let set = Arc::try_unwrap(catalog.set).unwrap_or_else(|shared| shared.exact());
        catalog.set = Arc::new(set.with_ivf(cells, probe));
    }
    catalog
}
