//! An inverted-file (IVF) index for approximate nearest items: the items are split into
//! k-means cells, and a query scans only the items of its `probe` nearest cells (more where
//! those hold fewer than the k items asked for), then re-ranks them exactly like the exact
//! search. Deterministic: the cells come from a fixed-seed k-means.
//!
//! A batch is scanned cell by cell, every query probing a cell in turn while the cell is in
//! cache. A cell holds few items and few queries probe it, too few for a matrix product to
//! pay for packing its operands, so the cells are stored packed (`LANES` items at a time,
//! dimension-major) and scanned by a small multiply-add kernel.

use super::{ActionSet, Candidates, row_min};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Lloyd iterations of the k-means.
const ITERATIONS: usize = 8;
/// Items per cell the k-means trains on (a sample; faiss uses up to 256).
const TRAIN_PER_CELL: usize = 64;
/// Items per block: one AVX-512 vector (two AVX2 ones) of f32 per dimension. Up to 4 queries
/// are scanned against a block together, so that each row loaded serves several and their
/// sums are independent chains of multiply-adds.
const LANES: usize = 16;

pub(super) struct Ivf {
    /// The cells' centroids, searched exactly.
    centroids: ActionSet,
    /// Every item's [-2 x, |x|^2] row, cell after cell, in blocks of `LANES` items stored
    /// dimension-major (d + 1 rows of `LANES` values); a cell's last block is padded.
    blocks: Vec<f32>,
    /// The item in each block slot (`u32::MAX` in padding, which is never offered).
    ids: Vec<u32>,
    /// Cell c holds blocks starts[c]..starts[c + 1], and sizes[c] items.
    starts: Vec<usize>,
    sizes: Vec<usize>,
    pub(super) probe: usize,
}

impl Ivf {
    pub fn build(set: &ActionSet, cells: usize, probe: usize) -> Self {
        let (n, d) = (set.len(), set.dim);
        let mut order: Vec<u32> = (0..n as u32).collect();
        order.shuffle(&mut ChaCha8Rng::seed_from_u64(0));
        let train: Vec<u32> = order[..n.min(cells * TRAIN_PER_CELL)].to_vec();
        let rows = |items: &[u32]| -> Vec<f32> {
            items
                .iter()
                .flat_map(|i| set.rep(*i as usize).to_vec())
                .collect()
        };
        let mut centroids = rows(&order[..cells]);
        let sample = rows(&train);
        for _ in 0..ITERATIONS {
            let assigned = ActionSet::new(centroids.clone(), d).nearest(&sample, 1);
            let mut sums = vec![0.0f64; cells * d];
            let mut counts = vec![0usize; cells];
            for (x, c) in sample.chunks_exact(d).zip(&assigned) {
                counts[*c] += 1;
                for (s, v) in sums[c * d..(c + 1) * d].iter_mut().zip(x) {
                    *s += f64::from(*v);
                }
            }
            // An empty cell keeps its centroid.
            for (c, count) in counts.iter().enumerate().filter(|(_, n)| **n > 0) {
                for (m, s) in centroids[c * d..(c + 1) * d]
                    .iter_mut()
                    .zip(&sums[c * d..(c + 1) * d])
                {
                    *m = (*s / *count as f64) as f32;
                }
            }
        }
        let centroids = ActionSet::new(centroids, d);
        let assigned = centroids.nearest(&set.reps, 1);
        let mut by_cell: Vec<u32> = (0..n as u32).collect();
        by_cell.sort_by_key(|i| (assigned[*i as usize], *i));
        let mut sizes = vec![0usize; cells];
        for c in &assigned {
            sizes[*c] += 1;
        }
        let d1 = d + 1;
        let (mut blocks, mut ids, mut starts) = (Vec::new(), Vec::new(), vec![0]);
        let mut members = by_cell.as_slice();
        for size in &sizes {
            let (cell, rest) = members.split_at(*size);
            members = rest;
            for chunk in cell.chunks(LANES) {
                // Padding: no direction and an infinite norm, so its products are +inf.
                let mut block = vec![0.0f32; d1 * LANES];
                block[d * LANES..].fill(f32::INFINITY);
                for (l, i) in chunk.iter().enumerate() {
                    let row = &set.augmented[*i as usize * d1..(*i as usize + 1) * d1];
                    for (j, v) in row.iter().enumerate() {
                        block[j * LANES + l] = *v;
                    }
                }
                blocks.extend(block);
                ids.extend(chunk);
                ids.resize(ids.len() + LANES - chunk.len(), u32::MAX);
            }
            starts.push(ids.len() / LANES);
        }
        Self {
            centroids,
            blocks,
            ids,
            starts,
            sizes,
            probe: probe.max(1),
        }
    }

    fn cells(&self) -> usize {
        self.sizes.len()
    }

    /// Candidates of every query (rows of [q, 1]) among the
    /// items of its nearest cells; a query whose ranked cells cannot supply k items is
    /// searched exactly.
    pub fn candidates(
        &self,
        set: &ActionSet,
        queries: &[f32],
        k: usize,
        margin: &[f32],
    ) -> Vec<Candidates> {
        let (d, d1) = (set.dim, set.dim + 1);
        let raw: Vec<f32> = queries
            .chunks_exact(d1)
            .flat_map(|q| q[..d].to_vec())
            .collect();
        let rows = margin.len();
        // The probed cells, or enough ranked cells for k items at twice the average size.
        let typical = (set.len() / self.cells()).max(1);
        let ranked_len = self
            .cells()
            .min(self.probe.max(2 * k.div_ceil(typical) + 1));
        let ranked = self.centroids.nearest(&raw, ranked_len);
        // (cell, query) for every probe, then grouped by cell.
        let mut probes: Vec<(u32, u32)> = Vec::with_capacity(rows * self.probe);
        let mut exact_rows = Vec::new();
        for (r, cells) in ranked.chunks_exact(ranked_len).enumerate() {
            let (mut taken, mut items) = (0, 0);
            // Empty cells (duplicate items can leave some) are neither scanned nor counted.
            for &c in cells.iter().filter(|c| self.sizes[**c] > 0) {
                if taken >= self.probe && items >= k {
                    break;
                }
                probes.push((c as u32, r as u32));
                taken += 1;
                items += self.sizes[c];
            }
            if items < k {
                exact_rows.push(r);
            }
        }
        probes.sort_unstable();
        let fresh =
            || -> Vec<Candidates> { margin.iter().map(|m| Candidates::new(k, *m)).collect() };
        let mut out = probes
            .par_chunk_by(|a, b| a.0 == b.0)
            .fold(fresh, |mut out, probes| {
                let cell = probes[0].0 as usize;
                let rows: Vec<usize> = probes.iter().map(|(_, r)| *r as usize).collect();
                self.scan(cell, &rows, queries, d1, k, &mut out);
                out
            })
            .reduce(fresh, |mut all, part| {
                for (a, p) in all.iter_mut().zip(&part) {
                    a.extend(p);
                }
                all
            });
        if !exact_rows.is_empty() {
            let picked: Vec<f32> = exact_rows
                .iter()
                .flat_map(|r| queries[r * d1..(r + 1) * d1].to_vec())
                .collect();
            let margins: Vec<f32> = exact_rows.iter().map(|r| margin[*r]).collect();
            for (r, c) in exact_rows
                .iter()
                .zip(set.exact_candidates(&picked, k, &margins))
            {
                out[*r] = c;
            }
        }
        debug_assert_eq!(out.len(), rows);
        out
    }

    /// Offers the items of `cell` to the candidates of each of `rows` (queries of `d1`),
    /// block by block, so that each block is loaded once for all of them.
    fn scan(
        &self,
        cell: usize,
        rows: &[usize],
        queries: &[f32],
        d1: usize,
        k: usize,
        out: &mut [Candidates],
    ) {
        let first = self.starts[cell];
        for b in first..self.starts[cell + 1] {
            let block = &self.blocks[b * d1 * LANES..][..d1 * LANES];
            let valid = (self.sizes[cell] - (b - first) * LANES).min(LANES);
            let ids = &self.ids[b * LANES..][..valid];
            // Groups of 4 queries, then of 2 and 1 for the rest. (Groups of 8 hold more sums
            // than there are registers, and compile to 128-bit code.)
            let mut rest = rows;
            while !rest.is_empty() {
                let (offer, size): (OfferFn, usize) = match rest.len() {
                    4.. => (offer_products::<4>, 4),
                    2.. => (offer_products::<2>, 2),
                    _ => (offer_products::<1>, 1),
                };
                let (group, tail) = rest.split_at(size);
                offer(block, ids, group, queries, d1, k, out);
                rest = tail;
            }
        }
    }
}

type OfferFn = fn(&[f32], &[u32], &[usize], &[f32], usize, usize, &mut [Candidates]);

/// Offers the items of one block (`ids`, its real items) to the candidates of `Q` queries.
fn offer_products<const Q: usize>(
    block: &[f32],
    ids: &[u32],
    rows: &[usize],
    queries: &[f32],
    d1: usize,
    k: usize,
    out: &mut [Candidates],
) {
    let group: [&[f32]; Q] = std::array::from_fn(|i| &queries[rows[i] * d1..][..d1]);
    let dots = match Q {
        1 => [one_product(block, group[0]); Q],
        _ => products(block, group),
    };
    for (r, values) in rows.iter().zip(&dots) {
        let c = &mut out[*r];
        if k == 1 {
            // Tighten first: few offers then pass the bound. Padding is +inf.
            c.bound = c.bound.min(row_min(values) + c.margin);
        }
        let values = &values[..ids.len()];
        if values.iter().filter(|v| **v <= c.bound).count() > 0 {
            for (v, id) in values.iter().zip(ids) {
                c.offer(*v, *id);
            }
        }
    }
}

/// `products` of one query. The compiler makes 128-bit code of the generic loop for a single
/// query, a quarter of the machine's width, so on AVX2 it is written out: four chains of
/// 256-bit multiply-adds, even and odd dimensions apart.
#[inline(always)]
fn one_product(block: &[f32], query: &[f32]) -> [f32; LANES] {
    #[cfg(all(
        target_arch = "x86_64",
        target_feature = "avx2",
        target_feature = "fma"
    ))]
    {
        use std::arch::x86_64::*;
        let rows = block.len() / LANES;
        assert!(query.len() >= rows && block.len() == rows * LANES);
        let mut out = [0.0f32; LANES];
        // SAFETY: the features are enabled at compile time (cfg above); every load reads
        // LANES values of a row inside `block` (asserted), every store `out`'s own lanes.
        unsafe {
            let p = block.as_ptr();
            let mut sums = [_mm256_setzero_ps(); 4];
            for j in 0..rows {
                let q = _mm256_set1_ps(*query.get_unchecked(j));
                let part = 2 * (j % 2);
                let row = p.add(j * LANES);
                sums[part] = _mm256_fmadd_ps(q, _mm256_loadu_ps(row), sums[part]);
                sums[part + 1] = _mm256_fmadd_ps(q, _mm256_loadu_ps(row.add(8)), sums[part + 1]);
            }
            _mm256_storeu_ps(out.as_mut_ptr(), _mm256_add_ps(sums[0], sums[2]));
            _mm256_storeu_ps(out.as_mut_ptr().add(8), _mm256_add_ps(sums[1], sums[3]));
        }
        out
    }
    #[cfg(not(all(
        target_arch = "x86_64",
        target_feature = "avx2",
        target_feature = "fma"
    )))]
    {
        products(block, [query])[0]
    }
}

/// The products of `Q` queries with the `LANES` items of a block (dimension-major): one
/// vector multiply-add per dimension and query.
#[inline(always)]
fn products<const Q: usize>(block: &[f32], queries: [&[f32]; Q]) -> [[f32; LANES]; Q] {
    let mut sums = [[0.0f32; LANES]; Q];
    for (j, row) in block.chunks_exact(LANES).enumerate() {
        // Fixed-size rows and sums: the lanes compile to whole vectors.
        let row: &[f32; LANES] = row.try_into().expect("a block row holds LANES values");
        for (sum, q) in sums.iter_mut().zip(&queries) {
            let qj = q[j];
            for l in 0..LANES {
                sum[l] = qj.mul_add(row[l], sum[l]);
            }
        }
    }
    sums
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    /// Items clustered like RecSim's (30 categories, spread 0.35), in 16 dimensions.
    fn clustered(n: usize, d: usize) -> ActionSet {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let centres: Vec<f32> = (0..30 * d).map(|_| rng.random_range(-1.0..1.0)).collect();
        let reps = (0..n)
            .flat_map(|i| {
                let c = i % 30;
                (0..d)
                    .map(|j| {
                        (centres[c * d + j] + rng.random_range(-0.35..0.35f32)).clamp(-1.0, 1.0)
                    })
                    .collect::<Vec<_>>()
            })
            .collect();
        ActionSet::new(reps, d)
    }

    #[test]
    fn finds_most_true_nearest_items_and_always_k_of_them() {
        let exact = clustered(20_000, 16);
        let approximate = exact.exact().with_ivf(0, 16);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let queries: Vec<f32> = (0..500 * 16).map(|_| rng.random_range(-1.0..1.0)).collect();
        let truth = exact.nearest(&queries, 1);
        let found = approximate.nearest(&queries, 1);
        let recall = truth.iter().zip(&found).filter(|(a, b)| a == b).count() as f64 / 500.0;
        assert!(recall >= 0.95, "recall@1 {recall}");
        // More than the probed cells hold: the answer still has k items, the nearest first.
        let k = 3000;
        let many = approximate.nearest(&queries[..16], k);
        assert_eq!(many.len(), k);
        let mut unique = many.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), k);
        // Deterministic: the same index gives the same answers.
        assert_eq!(exact.exact().with_ivf(0, 16).nearest(&queries, 1), found);
    }

    #[test]
    fn probing_every_cell_is_exact() {
        // 1003 items: cells end in part-filled blocks, whose padding must never be found.
        let exact = clustered(1003, 7);
        let approximate = exact.exact().with_ivf(13, 13);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // 1 to 37 queries: every group size of the scan, and several groups per cell.
        for rows in [1, 2, 3, 5, 8, 13, 37] {
            let queries: Vec<f32> = (0..rows * 7).map(|_| rng.random_range(-1.0..1.0)).collect();
            for k in [1, 4, 40] {
                assert_eq!(
                    approximate.nearest(&queries, k),
                    exact.nearest(&queries, k),
                    "{rows} queries, k = {k}"
                );
            }
        }
    }

    #[test]
    fn duplicate_items_leave_empty_cells_that_are_skipped() {
        // 20 distinct items, each 10 times: most of the 40 cells start on a duplicate and end
        // empty.
        let distinct = clustered(20, 4);
        let reps: Vec<f32> = (0..200)
            .flat_map(|i| distinct.rep(i % 20).to_vec())
            .collect();
        let exact = ActionSet::new(reps, 4);
        let approximate = exact.exact().with_ivf(40, 2);
        let queries: Vec<f32> = (0..20).flat_map(|i| distinct.rep(i).to_vec()).collect();
        let found = approximate.nearest(&queries, 3);
        assert_eq!(found.len(), 60);
        assert_eq!(found, exact.nearest(&queries, 3));
    }
}
