//! Candidate actions around a proposal, shared by the methods that score several actions with
//! the primary critic: nearest items on discrete tasks, Gaussian samples on continuous ones.

use crate::env::ActionSet;
use crate::metrics;
use crate::nn::{matrix, values};
use burn::tensor::Tensor;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// The representations of the k nearest items of each row of `rows` (d per row): candidate c
/// of every row is `out[c]`, nearest first.
pub(super) fn nearest_reps(set: &ActionSet, rows: &[f32], k: usize) -> Vec<Vec<f32>> {
    let k = k.min(set.len());
    let index = set.nearest(rows, k);
    (0..k)
        .map(|c| {
            index
                .chunks(k)
                .flat_map(|row| set.rep(row[c]).to_vec())
                .collect()
        })
        .collect()
}

/// Each row of `rows` replaced by its nearest item's representation.
pub(super) fn nearest_item_reps(set: &ActionSet, rows: &[f32]) -> Vec<f32> {
    nearest_reps(set, rows, 1).swap_remove(0)
}

/// Discrete tasks: every row of every proposal replaced by its nearest item's representation,
/// in one search over the items for all of them (continuous tasks: unchanged).
pub(super) fn items_of_each(set: Option<&ActionSet>, proposals: Vec<Tensor<2>>) -> Vec<Tensor<2>> {
    let Some(set) = set else { return proposals };
    let Some([n, d]) = proposals.first().map(Tensor::dims) else {
        return proposals;
    };
    let device = proposals[0].device();
    let k = proposals.len();
    let all = nearest_item_reps(set, &values(Tensor::cat(proposals, 0)));
    all.chunks(n * d)
        .take(k)
        .map(|rows| matrix(rows.to_vec(), n, d, &device))
        .collect()
}

/// Discrete tasks: each row of `a` replaced by its nearest item's representation.
pub(super) fn items_of(set: Option<&ActionSet>, a: Tensor<2>) -> Tensor<2> {
    items_of_each(set, vec![a]).swap_remove(0)
}

/// k candidates per row of `proto` (d per row): its k nearest items (discrete), or the row
/// itself and k - 1 Gaussian samples N(row, sigma^2) clipped to [-1, 1] (continuous).
/// Candidate 0 is the proposal's own action either way.
pub(super) fn around(
    set: Option<&ActionSet>,
    proto: &[f32],
    k: usize,
    sigma: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<Vec<f32>> {
    match set {
        Some(set) => nearest_reps(set, proto, k),
        None => (0..k)
            .map(|c| {
                if c == 0 {
                    return proto.to_vec();
                }
                proto
                    .iter()
                    .map(|a| {
                        let z: f64 = rng.sample(StandardNormal);
                        (f64::from(*a) + sigma * z).clamp(-1.0, 1.0) as f32
                    })
                    .collect()
            })
            .collect(),
    }
}

/// The candidate count of `wolpertinger` and `td3-sampling`: `list_len`, or `k_frac` of the
/// items on a discrete task.
pub(super) fn count(list_len: usize, k_frac: f64, set: Option<&ActionSet>) -> usize {
    match set {
        Some(set) if k_frac > 0.0 => ((k_frac * set.len() as f64).ceil() as usize).max(1),
        _ => list_len,
    }
}

/// What the candidate methods' evaluation variant writes: candidate 0 alone.
pub(super) const VARIANT_METRICS: &[metrics::Writes] = &[
    metrics::Writes::when(
        metrics::RETURN_VARIANT,
        "more than one candidate: `return_actor0`",
    ),
    metrics::Writes::when(
        metrics::LENGTH_VARIANT,
        "more than one candidate: `length_actor0`",
    ),
];
