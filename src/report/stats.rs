//! Statistics over seeds: means with percentile-bootstrap confidence intervals.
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

fn mean(values: &[f64]) -> f64 {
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

#[cfg(test)]
mod tests {
    use super::*;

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
