//! Statistics over seeds: means with percentile-bootstrap confidence intervals, the
//! permutation test of a difference of means, and the verdict rule they decide together.
//!
//! Resampling draws from the crate's own seeded generator, so a table is the same on every run.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Bootstrap resamples of each interval.
pub const BOOTSTRAP_REPS: usize = 10_000;

/// A mean with its 95% percentile-bootstrap confidence interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub mean: f64,
    pub low: f64,
    pub high: f64,
}

impl Estimate {
    /// Whether the interval lies wholly above zero (for a difference: a clear improvement).
    pub fn above_zero(&self) -> bool {
        self.low > 0.0
    }
}

/// The mean of `values` (NaN when there are none).
pub fn mean(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len() as f64
}

/// The mean of a resample of `values` (with replacement).
fn resampled_mean(values: &[f64], rng: &mut impl Rng) -> f64 {
    let n = values.len();
    (0..n).map(|_| values[rng.random_range(0..n)]).sum::<f64>() / n as f64
}

/// The (2.5%, 97.5%) percentiles of `stats`, linearly interpolated as NumPy's default.
fn percentile_interval(mut stats: Vec<f64>) -> (f64, f64) {
    stats.sort_by(f64::total_cmp);
    (percentile(&stats, 2.5), percentile(&stats, 97.5))
}

/// NumPy's linear percentile of ascending `sorted` at `q` in [0, 100] (its `_lerp`, both
/// branches, so that values agree to the bit).
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    let n = sorted.len();
    let vi = (n - 1) as f64 * (q / 100.0);
    if vi >= (n - 1) as f64 {
        return sorted[n - 1];
    }
    let lo = vi.floor();
    let (g, i) = (vi - lo, lo as usize);
    let (a, b) = (sorted[i], sorted[i + 1]);
    let d = b - a;
    if g >= 0.5 {
        b - d * (1.0 - g)
    } else {
        a + d * g
    }
}

/// The mean of `values` with a 95% bootstrap interval (resampling seeds).
pub fn mean_ci(values: &[f64], seed: u64) -> Estimate {
    assert!(!values.is_empty(), "no values to estimate from");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let stats = (0..BOOTSTRAP_REPS)
        .map(|_| resampled_mean(values, &mut rng))
        .collect();
    let (low, high) = percentile_interval(stats);
    Estimate {
        mean: mean(values),
        low,
        high,
    }
}

/// mean(a) - mean(b) with a 95% bootstrap interval, resampling each group's seeds on its own
/// (the runs are independent: seed i of one method has nothing to do with seed i of another).
pub fn difference_ci(a: &[f64], b: &[f64], seed: u64) -> Estimate {
    assert!(!a.is_empty() && !b.is_empty(), "no values to compare");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let stats = (0..BOOTSTRAP_REPS)
        .map(|_| resampled_mean(a, &mut rng) - resampled_mean(b, &mut rng))
        .collect();
    let (low, high) = percentile_interval(stats);
    Estimate {
        mean: mean(a) - mean(b),
        low,
        high,
    }
}

/// Splits of two groups enumerated exactly up to this many (10 v 10 has 184,756); beyond it,
/// the permutation test draws [`PERMUTATION_DRAWS`] random splits.
pub const EXACT_SPLITS: u64 = 184_756;
/// Random splits of a permutation test too large to enumerate.
pub const PERMUTATION_DRAWS: usize = 100_000;
/// The significance level of the verdict rule.
pub const ALPHA: f64 = 0.05;

/// A permutation test's result: the two-sided p of a difference of means, and whether every
/// split was enumerated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Permutation {
    pub p: f64,
    pub exact: bool,
}

/// The two-sided permutation test of mean(a) - mean(b): the share of the splits of the pooled
/// values into groups of a's and b's sizes whose |difference of means| is at least the
/// observed one (the observed split included). Exact where there are at most
/// [`EXACT_SPLITS`] splits, else over [`PERMUTATION_DRAWS`] random ones (the observed split
/// counted once more, so that p > 0).
pub fn permutation_test(a: &[f64], b: &[f64], seed: u64) -> Permutation {
    assert!(!a.is_empty() && !b.is_empty(), "no values to compare");
    let split = Split::of(a, b);
    let (n, total) = (a.len(), split.pooled.len());
    let splits = binomial(total as u64, n as u64);
    if total <= 63 && splits <= EXACT_SPLITS {
        Permutation {
            p: split.exact_p(splits),
            exact: true,
        }
    } else {
        Permutation {
            p: split.sampled_p(seed),
            exact: false,
        }
    }
}

/// Two groups pooled, the first's size and its observed |difference of means|.
struct Split {
    pooled: Vec<f64>,
    n: usize,
    sum: f64,
    observed: f64,
    /// Sums rounded differently must not split a tie: a tolerance relative to the values.
    tolerance: f64,
}

impl Split {
    fn of(a: &[f64], b: &[f64]) -> Self {
        let pooled: Vec<f64> = a.iter().chain(b).copied().collect();
        let tolerance = 1e-9 * pooled.iter().map(|v| v.abs()).fold(1.0, f64::max);
        let mut split = Self {
            sum: pooled.iter().sum(),
            pooled,
            n: a.len(),
            observed: 0.0,
            tolerance,
        };
        split.observed = split.gap(a.iter().sum());
        split
    }

    /// |mean(x) - mean(rest)| from the sum of the n values drawn as `x`.
    fn gap(&self, drawn: f64) -> f64 {
        let rest = (self.pooled.len() - self.n) as f64;
        (drawn / self.n as f64 - (self.sum - drawn) / rest).abs()
    }

    fn extreme(&self, drawn: f64) -> bool {
        self.gap(drawn) >= self.observed - self.tolerance
    }

    /// Over all `splits` n-subsets of the pooled indices, as bit masks in increasing order
    /// (Gosper's hack).
    fn exact_p(&self, splits: u64) -> f64 {
        let total = self.pooled.len();
        let mut mask: u64 = (1 << self.n) - 1;
        let mut hits = 0u64;
        for _ in 0..splits {
            let drawn: f64 = (0..total)
                .filter(|i| mask >> i & 1 == 1)
                .map(|i| self.pooled[i])
                .sum();
            hits += u64::from(self.extreme(drawn));
            let low = mask & mask.wrapping_neg();
            let ripple = mask + low;
            mask = (((ripple ^ mask) >> 2) / low) | ripple;
        }
        hits as f64 / splits as f64
    }

    /// Over [`PERMUTATION_DRAWS`] uniformly random splits and the observed one.
    fn sampled_p(&self, seed: u64) -> f64 {
        let total = self.pooled.len();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut order: Vec<usize> = (0..total).collect();
        let mut hits = 1u64;
        for _ in 0..PERMUTATION_DRAWS {
            // A partial Fisher-Yates shuffle: the first n places are a uniform n-subset.
            for i in 0..self.n {
                let j = rng.random_range(i..total);
                order.swap(i, j);
            }
            let drawn = order[..self.n].iter().map(|&i| self.pooled[i]).sum();
            hits += u64::from(self.extreme(drawn));
        }
        hits as f64 / (PERMUTATION_DRAWS + 1) as f64
    }
}

/// n choose k, saturating.
fn binomial(n: u64, k: u64) -> u64 {
    let k = k.min(n - k);
    (0..k).fold(1u64, |c, i| c.saturating_mul(n - i) / (i + 1))
}

/// What a comparison of SAVO with another method says about the paper's ordering (SAVO ahead).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// SAVO ahead: the difference interval above zero and the permutation p under [`ALPHA`].
    Reproduced,
    /// The other method ahead, by the same two tests.
    NotReproduced,
    /// Anything else.
    Inconclusive,
}

impl Verdict {
    /// The rule of `docs/results/index.md`, fixed before the 10-seed runs (issue 37), on
    /// mean(SAVO) - mean(other) with its interval and its permutation test.
    pub fn of(difference: &Estimate, test: &Permutation) -> Self {
        let significant = test.p < ALPHA;
        if significant && difference.low > 0.0 {
            Self::Reproduced
        } else if significant && difference.high < 0.0 {
            Self::NotReproduced
        } else {
            Self::Inconclusive
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Self::Reproduced => "reproduced",
            Self::NotReproduced => "not reproduced",
            Self::Inconclusive => "inconclusive",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 5 v 5 has 252 splits: fully separated groups reach the smallest two-sided p, 2 / 252.
    #[test]
    fn the_exact_test_enumerates_every_split() {
        let low = [1.0, 2.0, 3.0, 4.0, 5.0];
        let high = [11.0, 12.0, 13.0, 14.0, 15.0];
        let test = permutation_test(&high, &low, 0);
        assert!(test.exact);
        assert_eq!(test.p, 2.0 / 252.0);
        // Identical groups: every split is as extreme as the observed one.
        assert_eq!(permutation_test(&low, &low, 0).p, 1.0);
        // The order within a group does not matter, and the test is symmetric.
        let mixed = [3.0, 12.0, 5.0, 1.0, 14.0];
        let other = [2.0, 4.0, 11.0, 13.0, 15.0];
        let p = permutation_test(&mixed, &other, 0).p;
        assert_eq!(permutation_test(&other, &mixed, 0).p, p);
        let reversed: Vec<f64> = mixed.iter().rev().copied().collect();
        assert_eq!(permutation_test(&reversed, &other, 0).p, p);
    }

    /// The exact p of a small case, counted by hand: a = [0, 1], b = [2, 3] has 6 splits
    /// whose |difference of means| is 2, 1, 0, 0, 1, 2; the observed split is 2.
    #[test]
    fn the_exact_p_matches_a_count_by_hand() {
        assert_eq!(permutation_test(&[0.0, 1.0], &[2.0, 3.0], 0).p, 2.0 / 6.0);
        // a = [0, 3], b = [1, 2]: equal means, so every split is as extreme.
        assert_eq!(permutation_test(&[0.0, 3.0], &[1.0, 2.0], 0).p, 1.0);
    }

    /// Past 10 v 10 the test samples splits: 11 v 10 is sampled, and on a 5 v 5 case the
    /// sampled p is within sampling error (about 0.0015 here) of the exact one.
    #[test]
    fn the_sampled_test_agrees_with_the_exact_one() {
        let a: Vec<f64> = (0..11).map(|i| f64::from(i) * 1.3 + 2.0).collect();
        let b: Vec<f64> = (0..10).map(|i| f64::from(i) * 1.1).collect();
        assert!(!permutation_test(&a, &b, 7).exact);
        assert!(permutation_test(&a[..10], &b, 7).exact, "10 v 10 is exact");
        let split = Split::of(&[3.0, 12.0, 5.0, 7.5, 14.0], &[2.0, 4.0, 6.0, 1.0, 9.0]);
        let exact = split.exact_p(252);
        let sampled = split.sampled_p(7);
        assert!(
            exact > 0.05 && exact < 0.5,
            "a p between the extremes: {exact}"
        );
        assert!((sampled - exact).abs() < 0.01, "{sampled} against {exact}");
    }

    #[test]
    fn a_verdict_needs_both_tests() {
        let ahead = Estimate {
            mean: 2.0,
            low: 0.5,
            high: 3.5,
        };
        let behind = Estimate {
            mean: -2.0,
            low: -3.5,
            high: -0.5,
        };
        let tie = Estimate {
            mean: 1.0,
            low: -0.5,
            high: 2.5,
        };
        let significant = Permutation {
            p: 0.01,
            exact: true,
        };
        let not = Permutation {
            p: 0.08,
            exact: true,
        };
        assert_eq!(Verdict::of(&ahead, &significant), Verdict::Reproduced);
        assert_eq!(Verdict::of(&ahead, &not), Verdict::Inconclusive);
        assert_eq!(Verdict::of(&behind, &significant), Verdict::NotReproduced);
        assert_eq!(Verdict::of(&tie, &significant), Verdict::Inconclusive);
    }

    #[test]
    fn intervals_cover_the_mean_and_shrink_with_agreement() {
        let spread = mean_ci(&[0.0, 1.0, 2.0, 3.0, 4.0], 0);
        assert_eq!(spread.mean, 2.0);
        assert!(spread.low < 2.0 && spread.high > 2.0);
        assert!(spread.low >= 0.0 && spread.high <= 4.0);
        let tight = mean_ci(&[2.0; 5], 0);
        assert_eq!((tight.low, tight.high), (2.0, 2.0));
        assert_eq!(
            mean_ci(&[0.0, 1.0, 2.0, 3.0, 4.0], 0),
            spread,
            "deterministic"
        );
    }

    #[test]
    fn a_clear_difference_is_above_zero_and_an_overlap_is_not() {
        let clear = difference_ci(&[10.0, 11.0, 12.0], &[1.0, 2.0, 3.0], 0);
        assert_eq!(clear.mean, 9.0);
        assert!(clear.above_zero() && clear.low >= 7.0 && clear.high <= 11.0);
        let overlap = difference_ci(&[1.0, 5.0, 9.0], &[2.0, 4.0, 8.0], 0);
        assert!(!overlap.above_zero());
    }

    #[test]
    fn percentiles_interpolate_as_numpy() {
        // numpy.percentile(range(11), [2.5, 97.5]) == [0.25, 9.75]
        let (low, high) = percentile_interval((0..11).map(f64::from).collect());
        assert!((low - 0.25).abs() < 1e-12 && (high - 9.75).abs() < 1e-12);
    }
}
