//! An inverted-file (IVF) index for approximate nearest items: the items are split into
//! k-means cells, and a query scans only the items of its `probe` nearest cells (more where
//! those hold fewer than the k items asked for), then re-ranks them exactly like the exact
//! search. Deterministic: the cells come from a fixed-seed k-means.
//!
//! A batch is scanned cell by cell, every query probing a cell in turn while the cell is in
//! cache. A cell holds few items and few queries probe it, too few for a matrix product to
//! pay for packing its operands, so the cells are stored packed (`LANES` items at a time,
//! dimension-major) and scanned by a small multiply-add kernel.

mod kernel;

use super::{ActionSet, Candidates, products};
use kernel::{Kernel, Portable, block_sums, prefetch};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Lloyd iterations of the k-means.
const ITERATIONS: usize = 8;
/// Items per cell the k-means trains on (a sample; faiss uses up to 256).
const TRAIN_PER_CELL: usize = 64;
/// Items per block: one AVX-512 vector (two AVX2 ones) of f32 per dimension. Up to [`GROUP`]
/// queries are scanned against a block together, so that each row loaded serves several and
/// their sums are independent chains of multiply-adds.
const LANES: usize = 16;

pub(super) struct Ivf {
    /// The cells' centroids: the k-means assigns items by exact search, queries rank them by
    /// f32 products (`ranked_cells`).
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
        let d1 = set.dim + 1;
        let rows = margin.len();
        // The probed cells, or enough ranked cells for k items at twice the average size.
        let typical = (set.len() / self.cells()).max(1);
        let ranked_len = self
            .cells()
            .min(self.probe.max(2 * k.div_ceil(typical) + 1));
        let ranked = self.ranked_cells(queries, d1, ranked_len);
        // The queries probing each cell.
        let mut queries_of: Vec<Vec<u32>> = vec![Vec::new(); self.cells()];
        let mut exact_rows = Vec::new();
        for (r, cells) in ranked.chunks_exact(ranked_len).enumerate() {
            let (mut taken, mut items) = (0, 0);
            // Empty cells (duplicate items can leave some) are neither scanned nor counted.
            for c in cells
                .iter()
                .map(|c| *c as usize)
                .filter(|c| self.sizes[*c] > 0)
            {
                if taken >= self.probe && items >= k {
                    break;
                }
                queries_of[c].push(r as u32);
                taken += 1;
                items += self.sizes[c];
            }
            if items < k {
                exact_rows.push(r);
            }
        }
        let fresh =
            || -> Vec<Candidates> { margin.iter().map(|m| Candidates::new(k, *m)).collect() };
        let mut out = queries_of
            .par_iter()
            .enumerate()
            .filter(|(_, rows)| !rows.is_empty())
            .fold(fresh, |mut out, (cell, rows)| {
                self.scan(cell, rows, queries, d1, &mut out);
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

    /// The `len` nearest cells of each query (rows of [q, 1], `d1` wide), nearest first, ties
    /// to the lower cell. Ranked by the centroids' f32 products, as faiss ranks them: which
    /// cells are probed needs a fixed order, not an exact one. It differs from an exact
    /// ranking only where two centroids lie within f32 rounding of each other.
    fn ranked_cells(&self, queries: &[f32], d1: usize, len: usize) -> Vec<u32> {
        let cells = self.cells();
        debug_assert!((1..=cells).contains(&len));
        let rows = queries.len() / d1;
        let mut dots = vec![0.0f32; rows * cells];
        products(&mut dots, queries, &self.centroids.augmented, d1);
        let mut ranked = Vec::with_capacity(rows * len);
        let mut order: Vec<u64> = Vec::with_capacity(cells);
        for row in dots.chunks_exact(cells) {
            // One integer per cell, ordered as (value, cell): sorted faster than pairs.
            order.clear();
            order.extend(
                row.iter()
                    .zip(0u64..)
                    .map(|(v, c)| (u64::from(ordered_bits(*v)) << 32) | c),
            );
            if len < cells {
                order.select_nth_unstable(len - 1);
            }
            order[..len].sort_unstable();
            ranked.extend(order[..len].iter().map(|key| *key as u32));
        }
        ranked
    }

    /// Offers the items of `cell` to the candidates of each of `rows` (queries of `d1`), with
    /// the fastest kernel this CPU has: AVX2 with FMA where present (detected here, once per
    /// cell, so one binary serves every x86-64), portable code elsewhere. Both give the same
    /// candidates (`kernel`'s test).
    fn scan(&self, cell: usize, rows: &[u32], queries: &[f32], d1: usize, out: &mut [Candidates]) {
        #[cfg(target_arch = "x86_64")]
        if let Some(avx2) = kernel::Avx2::detect() {
            // SAFETY: the CPU has AVX2 and FMA (`avx2` exists).
            return unsafe { self.scan_avx2(avx2, cell, rows, queries, d1, out) };
        }
        self.scan_with(Portable, cell, rows, queries, d1, out);
    }

    /// [`Ivf::scan_with`] compiled with AVX2 and FMA enabled, so the whole block loop and the
    /// kernel's intrinsics inline.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn scan_avx2(
        &self,
        kernel: kernel::Avx2,
        cell: usize,
        rows: &[u32],
        queries: &[f32],
        d1: usize,
        out: &mut [Candidates],
    ) {
        self.scan_with(kernel, cell, rows, queries, d1, out);
    }

    /// The scan with `kernel`: block by block, each block against groups of up to [`GROUP`]
    /// queries, as even as they divide: each row loaded serves a whole group, and the block
    /// stays in cache for the next.
    #[inline(always)]
    fn scan_with<K: Kernel>(
        &self,
        kernel: K,
        cell: usize,
        rows: &[u32],
        queries: &[f32],
        d1: usize,
        out: &mut [Candidates],
    ) {
        let count = rows.len().div_ceil(GROUP);
        let mut groups: Vec<&[u32]> = Vec::with_capacity(count);
        let mut rest = rows;
        while !rest.is_empty() {
            let (group, tail) = rest.split_at(rest.len().div_ceil(count - groups.len()));
            groups.push(group);
            rest = tail;
        }
        let first = self.starts[cell];
        for b in first..self.starts[cell + 1] {
            let block = &self.blocks[b * d1 * LANES..][..d1 * LANES];
            let valid = (self.sizes[cell] - (b - first) * LANES).min(LANES);
            let ids = &self.ids[b * LANES..][..valid];
            // The next block in memory, usually the next scanned, loads while this one is
            // scanned, where a whole group makes that long enough to pay for the requests.
            if rows.len() >= GROUP
                && let Some(next) = self.blocks.get((b + 1) * d1 * LANES..(b + 2) * d1 * LANES)
            {
                prefetch(next);
            }
            for group in &groups {
                scan_group(kernel, block, ids, group, queries, d1, out);
            }
        }
    }
}

/// `v`'s bits, as an integer ordered as [`f32::total_cmp`] orders the values.
fn ordered_bits(v: f32) -> u32 {
    let bits = v.to_bits();
    // Negative values count down from the sign bit, positive ones up from it.
    if bits >> 31 == 1 {
        !bits
    } else {
        bits | (1 << 31)
    }
}

/// Offers the items of one block (`ids`, its real items) to the candidates of `Q` queries.
/// The block's sums stay in registers unless one of them is within a query's bound, which
/// after the first few blocks is rare.
#[inline(always)]
fn scan_block<K: Kernel, const Q: usize>(
    kernel: K,
    block: &[f32],
    ids: &[u32],
    rows: &[u32],
    queries: &[f32],
    d1: usize,
    out: &mut [Candidates],
) {
    let group: [&[f32]; Q] = std::array::from_fn(|i| &queries[rows[i] as usize * d1..][..d1]);
    let sums = block_sums(kernel, block, group);
    for (q, r) in rows.iter().enumerate() {
        let c = &mut out[*r as usize];
        if !kernel.any_within(&sums, q, c.bound) {
            continue;
        }
        let values = kernel.lanes(&sums, q);
        c.tighten(&values); // padding is +inf
        for (v, id) in values.iter().zip(ids) {
            c.offer(*v, *id);
        }
    }
}

/// Queries scanned against a block together: 6 queries of 16 lanes are 12 vector sums, the
/// shape of gemm's own AVX2 micro-kernel, which leaves registers for a block row and a
/// broadcast.
const GROUP: usize = 6;

/// [`scan_block`] for a group of 1 to [`GROUP`] queries, its size a constant in each arm so
/// that the sums stay in registers.
#[inline(always)]
fn scan_group<K: Kernel>(
    kernel: K,
    block: &[f32],
    ids: &[u32],
    rows: &[u32],
    queries: &[f32],
    d1: usize,
    out: &mut [Candidates],
) {
    match rows.len() {
        1 => scan_block::<K, 1>(kernel, block, ids, rows, queries, d1, out),
        2 => scan_block::<K, 2>(kernel, block, ids, rows, queries, d1, out),
        3 => scan_block::<K, 3>(kernel, block, ids, rows, queries, d1, out),
        4 => scan_block::<K, 4>(kernel, block, ids, rows, queries, d1, out),
        5 => scan_block::<K, 5>(kernel, block, ids, rows, queries, d1, out),
        GROUP => scan_block::<K, GROUP>(kernel, block, ids, rows, queries, d1, out),
        n => unreachable!("groups hold 1 to {GROUP} queries, not {n}"),
    }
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

    /// On data without near-ties (random queries), the f32 ranking is the exact one.
    #[test]
    fn cells_are_ranked_as_the_exact_search_ranks_the_centroids() {
        let set = clustered(5000, 9);
        let index = Ivf::build(&set, 40, 7);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let raw: Vec<f32> = (0..50 * 9).map(|_| rng.random_range(-1.0..1.0)).collect();
        let queries: Vec<f32> = raw
            .chunks_exact(9)
            .flat_map(|q| q.iter().copied().chain([1.0]))
            .collect();
        for len in [1, 7, 40] {
            let ranked: Vec<usize> = index
                .ranked_cells(&queries, 10, len)
                .iter()
                .map(|c| *c as usize)
                .collect();
            assert_eq!(ranked, index.centroids.nearest(&raw, len), "{len} cells");
        }
    }

    #[test]
    fn ordered_bits_order_values_as_total_cmp_does() {
        let values = [
            f32::NEG_INFINITY,
            -3.5,
            -f32::MIN_POSITIVE,
            -0.0,
            0.0,
            1e-40,
            2.0,
            f32::INFINITY,
            f32::NAN,
            -f32::NAN,
        ];
        for a in values {
            for b in values {
                assert_eq!(
                    ordered_bits(a).cmp(&ordered_bits(b)),
                    a.total_cmp(&b),
                    "{a} {b}"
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
