//! A large discrete action set (SPEC section 3): N items with fixed representations in
//! [-1, 1]^d, and exact L2 nearest-neighbour search for batches of proposals.
//!
//! Brute force over blocked dot products: |q - x|^2 = |q|^2 + (|x|^2 - 2 q.x), the bracket
//! from one f32 matrix product per block of items ([q, 1] . [-2 x, |x|^2]). Candidates within
//! the product's rounding bound of the k-th best are then re-ranked by the exact f64 distance,
//! so the answer is the true k nearest (ties to the lower index), not an approximation.
//!
//! Optionally (`knn_index = "ivf"`), an inverted-file index answers instead: the search scans
//! only the items of each query's nearest k-means cells (`ivf.rs`), trading exactness for speed
//! on very large sets.

mod ivf;

use gemm::{Parallelism, gemm};
use rayon::prelude::*;
use std::collections::HashMap;

/// Items per block: one block's products for a block of queries stay in cache.
const ITEM_BLOCK: usize = 1024;
/// Queries per matrix product (the items of a block are packed once per product).
const QUERY_BLOCK: usize = 256;
/// Values checked against the bound at once, so that the check is vectorized.
const LANES: usize = 64;

pub struct ActionSet {
    /// N x d, row-major.
    reps: Vec<f32>,
    /// N x (d + 1): [-2 x, |x|^2] per item, so that one product gives |x|^2 - 2 q.x.
    augmented: Vec<f32>,
    /// The largest |x|^2 of an item (for the rounding bound).
    max_norm: f32,
    dim: usize,
    /// Bits of a representation -> its first item, to map an item's own vector back to it.
    by_bits: HashMap<u64, u32>,
    /// Set for approximate search: the index that answers `nearest`.
    index: Option<Box<ivf::Ivf>>,
}

impl std::fmt::Debug for ActionSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ActionSet({} items x {} dims)", self.len(), self.dim)
    }
}

impl ActionSet {
    /// `reps` holds N rows of `dim` values.
    pub fn new(reps: Vec<f32>, dim: usize) -> Self {
        assert!(
            dim > 0 && reps.len().is_multiple_of(dim),
            "reps are rows of dim"
        );
        assert!(reps.len() / dim < u32::MAX as usize, "too many items");
        let norms: Vec<f32> = reps
            .chunks_exact(dim)
            .map(|x| x.iter().map(|v| v * v).sum())
            .collect();
        let max_norm = norms.iter().copied().fold(0.0, f32::max);
        let mut by_bits = HashMap::with_capacity(reps.len() / dim);
        for (i, x) in reps.chunks_exact(dim).enumerate() {
            by_bits.entry(bits_hash(x)).or_insert(i as u32);
        }
        let augmented = reps
            .chunks_exact(dim)
            .zip(&norms)
            .flat_map(|(x, n)| x.iter().map(|v| -2.0 * v).chain(std::iter::once(*n)))
            .collect();
        Self {
            reps,
            augmented,
            max_norm,
            dim,
            by_bits,
            index: None,
        }
    }

    /// The set searched approximately through an inverted-file index of `cells` k-means
    /// cells (0: sqrt(N)), each query scanning the items of its `probe` nearest cells.
    pub fn with_ivf(mut self, cells: usize, probe: usize) -> Self {
        let cells = if cells == 0 {
            (self.len() as f64).sqrt().round() as usize
        } else {
            cells
        };
        self.index = Some(Box::new(ivf::Ivf::build(
            &self,
            cells.clamp(1, self.len()),
            probe,
        )));
        self
    }

    /// With an index: its queries scan the items of their `probe` nearest cells from now on
    /// (what `ivf_probe` sets when it is built).
    pub fn set_ivf_probe(&mut self, probe: usize) {
        if let Some(index) = &mut self.index {
            index.probe = probe.max(1);
        }
    }

    /// The same items searched exactly (what an approximate search is measured against).
    pub fn exact(&self) -> Self {
        Self::new(self.reps.clone(), self.dim)
    }

    /// Items from raw feature columns: each column min-max scaled to [-1, 1] (a constant
    /// column becomes 0), as SPEC section 3 builds every task's representations.
    pub fn min_max_scaled(mut features: Vec<f32>, dim: usize) -> Self {
        min_max_columns(&mut features, dim);
        Self::new(features, dim)
    }

    pub fn len(&self) -> usize {
        self.reps.len() / self.dim
    }

    pub fn is_empty(&self) -> bool {
        self.reps.is_empty()
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The representation of `item`.
    pub fn rep(&self, item: usize) -> &[f32] {
        &self.reps[item * self.dim..(item + 1) * self.dim]
    }

    /// The item a vector stands for: the item whose representation it is exactly, else its
    /// nearest neighbour.
    pub fn item_of(&self, a: &[f32]) -> usize {
        match self.by_bits.get(&bits_hash(a)) {
            Some(&i) if self.rep(i as usize) == a => i as usize,
            _ => self.nearest(a, 1)[0],
        }
    }

    /// Exact squared L2 distance, in f64.
    pub fn distance(&self, a: &[f32], item: usize) -> f64 {
        a.iter()
            .zip(self.rep(item))
            .map(|(q, x)| {
                let d = f64::from(*q) - f64::from(*x);
                d * d
            })
            .sum()
    }

    /// The k nearest items of each query row (row-major, d per row), nearest first, ties to
    /// the lower index: `rows * k` indices (approximately, with an index). Uses the current
    /// rayon pool.
    pub fn nearest(&self, queries: &[f32], k: usize) -> Vec<usize> {
        let d = self.dim;
        assert!(queries.len().is_multiple_of(d), "queries are rows of dim");
        let k = k.min(self.len());
        let rows = queries.len() / d;
        if rows == 0 || k == 0 {
            return Vec::new();
        }
        // Rounding bound of (|x|^2 - 2 q.x) in f32, doubled: a candidate whose approximate
        // value is within `margin` of the k-th best may truly be among the k nearest.
        let margin: Vec<f32> = queries
            .chunks_exact(d)
            .map(|q| {
                let qn: f32 = q.iter().map(|v| v * v).sum();
                let scale = self.max_norm + 2.0 * (self.max_norm * qn).sqrt();
                4.0 * (d + 2) as f32 * f32::EPSILON * scale
            })
            .collect();
        let augmented: Vec<f32> = queries
            .chunks_exact(d)
            .flat_map(|q| q.iter().copied().chain(std::iter::once(1.0)))
            .collect();
        let candidates = match &self.index {
            Some(index) => index.candidates(self, &augmented, k, &margin),
            None => self.exact_candidates(&augmented, k, &margin),
        };
        let mut out = Vec::with_capacity(rows * k);
        for (q, found) in queries.chunks_exact(d).zip(candidates) {
            let mut exact: Vec<(f64, u32)> = found
                .finish()
                .into_iter()
                .map(|(_, i)| (self.distance(q, i as usize), i))
                .collect();
            exact.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            out.extend(exact[..k].iter().map(|(_, i)| *i as usize));
        }
        out
    }

    /// Candidates of every query (rows of [q, 1]) among all items, block by block.
    fn exact_candidates(&self, queries: &[f32], k: usize, margin: &[f32]) -> Vec<Candidates> {
        let d1 = self.dim + 1;
        let blocks = self.len().div_ceil(ITEM_BLOCK);
        let partial: Vec<Vec<Candidates>> = (0..blocks)
            .into_par_iter()
            .map(|b| {
                let start = b * ITEM_BLOCK;
                let end = (start + ITEM_BLOCK).min(self.len());
                let items = &self.augmented[start * d1..end * d1];
                scan(items, d1, |j| (start + j) as u32, queries, k, margin)
            })
            .collect();
        (0..margin.len())
            .map(|r| {
                let mut all = Candidates::new(k, margin[r]);
                for block in &partial {
                    all.extend(&block[r]);
                }
                all
            })
            .collect()
    }
}

/// Candidates of every query (rows of [q, 1], `d1` = d + 1 wide) among `items` (rows of
/// [-2 x, |x|^2]), the j-th of which is item `id(j)`.
fn scan(
    items: &[f32],
    d1: usize,
    id: impl Fn(usize) -> u32,
    queries: &[f32],
    k: usize,
    margin: &[f32],
) -> Vec<Candidates> {
    let n = items.len() / d1;
    let rows = queries.len() / d1;
    let mut out: Vec<Candidates> = margin.iter().map(|m| Candidates::new(k, *m)).collect();
    if n == 0 {
        return out;
    }
    // Sized for this call: acting asks for one row at a time.
    let mut dots = vec![0.0f32; QUERY_BLOCK.min(rows) * n];
    for q0 in (0..rows).step_by(QUERY_BLOCK) {
        let m = QUERY_BLOCK.min(rows - q0);
        products(&mut dots[..m * n], &queries[q0 * d1..][..m * d1], items, d1);
        for (r, row) in dots.chunks_exact(n).take(m).enumerate() {
            let c = &mut out[q0 + r];
            c.tighten(row);
            for (ci, chunk) in row.chunks(LANES).enumerate() {
                let bound = c.bound;
                if chunk.iter().filter(|v| **v <= bound).count() == 0 {
                    continue;
                }
                for (j, value) in chunk.iter().enumerate() {
                    c.offer(*value, id(ci * LANES + j));
                }
            }
        }
    }
    out
}

/// `dots` (m x n, row-major) = the m rows of `queries` times the n rows of `items`, all
/// `d1` wide, in one single-threaded matrix product.
fn products(dots: &mut [f32], queries: &[f32], items: &[f32], d1: usize) {
    let (m, n) = (queries.len() / d1, items.len() / d1);
    assert!(dots.len() == m * n && queries.len() == m * d1 && items.len() == n * d1);
    // SAFETY: dst is m x n (row stride n), lhs m x d1 (row stride d1), rhs the d1 x n
    // transpose of the items (column stride d1); all within their slices (asserted).
    unsafe {
        gemm(
            m,
            n,
            d1,
            dots.as_mut_ptr(),
            1,
            n as isize,
            false,
            queries.as_ptr(),
            1,
            d1 as isize,
            items.as_ptr(),
            d1 as isize,
            1,
            0.0,
            1.0,
            false,
            false,
            false,
            Parallelism::None,
        );
    }
}

/// The items within `margin` of the k-th best approximate value seen so far.
#[derive(Debug, Clone)]
struct Candidates {
    k: usize,
    margin: f32,
    /// Offers above this cannot be among the k nearest.
    bound: f32,
    items: Vec<(f32, u32)>,
}

impl Candidates {
    fn new(k: usize, margin: f32) -> Self {
        Self {
            k,
            margin,
            bound: f32::INFINITY,
            items: Vec::new(),
        }
    }

    /// For k = 1, first tightens the bound to the minimum of `values` (vectorized), so that
    /// few of their offers pass it.
    #[inline]
    fn tighten(&mut self, values: &[f32]) {
        if self.k == 1 {
            self.bound = self.bound.min(row_min(values) + self.margin);
        }
    }

    #[inline]
    fn offer(&mut self, value: f32, item: u32) {
        if value <= self.bound {
            self.items.push((value, item));
            if self.items.len() >= 4 * self.k + 32 {
                self.prune();
            }
        }
    }

    fn extend(&mut self, other: &Candidates) {
        for &(v, i) in &other.items {
            self.offer(v, i);
        }
    }

    /// Tightens the bound to the k-th best plus the margin and drops what lies above it.
    fn prune(&mut self) {
        if self.items.len() >= self.k {
            let (_, kth, _) = self
                .items
                .select_nth_unstable_by(self.k - 1, |a, b| a.0.total_cmp(&b.0));
            self.bound = self.bound.min(kth.0 + self.margin);
        }
        let bound = self.bound;
        self.items.retain(|(v, _)| *v <= bound);
    }

    fn finish(mut self) -> Vec<(f32, u32)> {
        self.prune();
        self.items
    }
}

/// The minimum of `row`, in 16 independent lanes so that it compiles to vector instructions.
fn row_min(row: &[f32]) -> f32 {
    let mut lanes = [f32::INFINITY; 16];
    let chunks = row.chunks_exact(16);
    let rest = chunks.remainder();
    for chunk in chunks {
        for (l, v) in lanes.iter_mut().zip(chunk) {
            *l = if *v < *l { *v } else { *l };
        }
    }
    rest.iter()
        .chain(&lanes)
        .fold(f32::INFINITY, |a, b| a.min(*b))
}

/// Each column of `values` (rows of `dim`) min-max scaled to [-1, 1] in place; a constant
/// column becomes 0.
pub fn min_max_columns(values: &mut [f32], dim: usize) {
    for c in 0..dim {
        let column = values.iter().skip(c).step_by(dim);
        let (lo, hi) = column.fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), v| {
            (l.min(*v), h.max(*v))
        });
        for v in values.iter_mut().skip(c).step_by(dim) {
            *v = if hi > lo {
                2.0 * (*v - lo) / (hi - lo) - 1.0
            } else {
                0.0
            };
        }
    }
}

fn bits_hash(a: &[f32]) -> u64 {
    // FNV-1a over the bit patterns: cheap, and collisions are checked by the caller.
    a.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, v| {
        (h ^ u64::from(v.to_bits())).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn brute_force(set: &ActionSet, q: &[f32], k: usize) -> Vec<usize> {
        let mut all: Vec<(f64, usize)> = (0..set.len()).map(|i| (set.distance(q, i), i)).collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        all[..k].iter().map(|(_, i)| *i).collect()
    }

    fn random_set(n: usize, d: usize, rng: &mut ChaCha8Rng) -> ActionSet {
        ActionSet::new(
            (0..n * d).map(|_| rng.random_range(-1.0..=1.0)).collect(),
            d,
        )
    }

    #[test]
    fn nearest_matches_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        // Several item blocks and query blocks, a partial last block of each.
        let set = random_set(3 * ITEM_BLOCK + 77, 45, &mut rng);
        let rows = QUERY_BLOCK + 9;
        let queries: Vec<f32> = (0..rows * 45)
            .map(|_| rng.random_range(-1.2..=1.2))
            .collect();
        for k in [1, 5] {
            let got = set.nearest(&queries, k);
            for (r, q) in queries.chunks_exact(45).enumerate() {
                assert_eq!(
                    &got[r * k..(r + 1) * k],
                    brute_force(&set, q, k),
                    "row {r} k {k}"
                );
            }
        }
    }

    #[test]
    fn near_ties_and_duplicates_resolve_exactly() {
        // Items on a fine lattice: many distances agree to f32 rounding, some exactly.
        let d = 8;
        let mut reps = Vec::new();
        for i in 0..5000 {
            for c in 0..d {
                reps.push(((i * (c + 3)) % 41) as f32 / 40.0 - 0.5);
            }
        }
        let set = ActionSet::new(reps, d);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let queries: Vec<f32> = (0..50 * d)
            .map(|_| (rng.random_range(0..41) as f32) / 40.0 - 0.5)
            .collect();
        let got = set.nearest(&queries, 3);
        for (r, q) in queries.chunks_exact(d).enumerate() {
            assert_eq!(&got[r * 3..(r + 1) * 3], brute_force(&set, q, 3), "row {r}");
        }
    }

    #[test]
    fn an_items_own_vector_maps_back_to_it_and_others_to_their_nearest() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let set = random_set(1000, 6, &mut rng);
        for i in [0, 17, 999] {
            assert_eq!(set.item_of(set.rep(i)), i);
        }
        let q = [0.3f32, -0.2, 0.9, 0.0, 0.1, -0.7];
        assert_eq!(set.item_of(&q), brute_force(&set, &q, 1)[0]);
    }

    #[test]
    fn min_max_scaling_spans_minus_one_to_one_per_column() {
        let set = ActionSet::min_max_scaled(vec![0.0, 5.0, 2.0, 5.0, 4.0, 5.0], 2);
        assert_eq!(set.rep(0), &[-1.0, 0.0]);
        assert_eq!(set.rep(1), &[0.0, 0.0]);
        assert_eq!(set.rep(2), &[1.0, 0.0]);
    }
}
