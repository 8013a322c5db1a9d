//! An inverted-file (IVF) index for approximate nearest items: the items are split into
//! k-means cells, and a query scans only the items of its `probe` nearest cells (more where
//! those hold fewer than the k items asked for), then re-ranks them exactly like the exact
//! search. Deterministic: the cells come from a fixed-seed k-means.

use super::{ActionSet, Candidates, scan};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Lloyd iterations of the k-means.
const ITERATIONS: usize = 8;
/// Items per cell the k-means trains on (a sample; faiss uses up to 256).
const TRAIN_PER_CELL: usize = 64;

pub(super) struct Ivf {
    /// The cells' centroids, searched exactly.
    centroids: ActionSet,
    /// Every item's [-2 x, |x|^2] row, cell after cell, and the item each row is.
    augmented: Vec<f32>,
    ids: Vec<u32>,
    /// Cell c holds rows offsets[c]..offsets[c + 1].
    offsets: Vec<usize>,
    probe: usize,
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
        let mut offsets = vec![0usize; cells + 1];
        for c in &assigned {
            offsets[c + 1] += 1;
        }
        for c in 0..cells {
            offsets[c + 1] += offsets[c];
        }
        let d1 = d + 1;
        let augmented = by_cell
            .iter()
            .flat_map(|i| {
                let i = *i as usize;
                set.augmented[i * d1..(i + 1) * d1].to_vec()
            })
            .collect();
        Self {
            centroids,
            augmented,
            ids: by_cell,
            offsets,
            probe: probe.max(1),
        }
    }

    fn cells(&self) -> usize {
        self.offsets.len() - 1
    }

    fn size(&self, cell: usize) -> usize {
        self.offsets[cell + 1] - self.offsets[cell]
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
        let mut probes: Vec<Vec<usize>> = vec![Vec::new(); self.cells()];
        let mut exact_rows = Vec::new();
        for (r, cells) in ranked.chunks_exact(ranked_len).enumerate() {
            let (mut taken, mut items) = (0, 0);
            // Empty cells (duplicate items can leave some) are neither scanned nor counted.
            for &c in cells.iter().filter(|c| self.size(**c) > 0) {
                if taken >= self.probe && items >= k {
                    break;
                }
                probes[c].push(r);
                taken += 1;
                items += self.size(c);
            }
            if items < k {
                exact_rows.push(r);
            }
        }
        let found: Vec<(usize, Candidates)> = probes
            .par_iter()
            .enumerate()
            .filter(|(_, rows)| !rows.is_empty())
            .flat_map_iter(|(c, rows)| {
                let (start, end) = (self.offsets[c], self.offsets[c + 1]);
                let picked: Vec<f32> = rows
                    .iter()
                    .flat_map(|r| queries[r * d1..(r + 1) * d1].to_vec())
                    .collect();
                let margins: Vec<f32> = rows.iter().map(|r| margin[*r]).collect();
                let items = &self.augmented[start * d1..end * d1];
                let ids = &self.ids[start..end];
                let found = scan(items, d1, |j| ids[j], &picked, k, &margins);
                rows.clone().into_iter().zip(found)
            })
            .collect();
        let mut out: Vec<Candidates> = margin.iter().map(|m| Candidates::new(k, *m)).collect();
        for (r, c) in &found {
            out[*r].extend(c);
        }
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
