//! What a set of episode returns says: mean, spread, the interquartile mean
//! and a bootstrap confidence interval of the mean.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use serde::Serialize;

use crate::run::metrics::summary;

/// Resamples of the percentile bootstrap.
pub const BOOTSTRAP_RESAMPLES: usize = 10_000;
/// The bootstrap RNG's seed: the same returns always give the same interval.
pub const BOOTSTRAP_SEED: u64 = 0;
/// The interval's coverage.
pub const CONFIDENCE: f64 = 0.95;

/// The statistics of one (checkpoint, env) evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Stats {
    pub episodes: usize,
    pub mean: f64,
    /// Population standard deviation (divides by n), as training's eval records.
    pub std: f64,
    pub min: f64,
    pub max: f64,
    pub iqm: f64,
    /// The 95% percentile-bootstrap interval of the mean, `[low, high]`.
    pub ci95: [f64; 2],
}

impl Stats {
    pub fn of(returns: &[f64]) -> Stats {
        let (mean, std, min, max) = summary(returns);
        Stats {
            episodes: returns.len(),
            mean,
            std,
            min,
            max,
            iqm: iqm(returns),
            ci95: bootstrap_ci(returns, BOOTSTRAP_RESAMPLES, CONFIDENCE, BOOTSTRAP_SEED),
        }
    }
}

/// The interquartile mean: the mean of what is left once the lowest and the
/// highest `floor(n / 4)` values are dropped (scipy's `trim_mean(x, 0.25)`,
/// which is rliable's IQM).
pub fn iqm(xs: &[f64]) -> f64 {
    let sorted = sorted(xs);
    let cut = sorted.len() / 4;
    mean(&sorted[cut..sorted.len() - cut])
}

/// The percentile bootstrap interval of the mean: `resamples` means of `n`
/// values drawn with replacement (a `Pcg64` seeded `seed`), and their
/// `(1 - confidence) / 2` and `(1 + confidence) / 2` quantiles, linearly
/// interpolated (numpy's default).
pub fn bootstrap_ci(xs: &[f64], resamples: usize, confidence: f64, seed: u64) -> [f64; 2] {
    if xs.is_empty() {
        return [f64::NAN, f64::NAN];
    }
    let mut rng = Pcg64::seed_from_u64(seed);
    let n = xs.len();
    let means: Vec<f64> = (0..resamples)
        .map(|_| (0..n).map(|_| xs[rng.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    let means = sorted(&means);
    let tail = (1.0 - confidence) / 2.0;
    [quantile(&means, tail), quantile(&means, 1.0 - tail)]
}

/// The `q` quantile of sorted values, linearly interpolated.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let at = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (at.floor() as usize, at.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (at - lo as f64)
}

fn sorted(xs: &[f64]) -> Vec<f64> {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    v
}

fn mean(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    xs.iter().sum::<f64>() / xs.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iqm_drops_a_quarter_at_each_end() {
        // n = 8: drop 2 each side, mean of 3, 4, 5, 6.
        assert_eq!(iqm(&[8.0, 1.0, 7.0, 2.0, 6.0, 3.0, 5.0, 4.0]), 4.5);
        // n = 10: drop 2 each side; the outliers do not count.
        let xs = [-1000.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 1000.0];
        assert_eq!(iqm(&xs), (2.0 + 3.0 + 4.0 + 5.0 + 6.0 + 7.0) / 6.0);
        // n = 5: drop 1 each side.
        assert_eq!(iqm(&[10.0, 0.0, 2.0, 4.0, 3.0]), 3.0);
        // n < 4 drops nothing.
        assert_eq!(iqm(&[1.0, 2.0, 6.0]), 3.0);
        assert_eq!(iqm(&[7.0]), 7.0);
    }

    #[test]
    fn quantiles_interpolate_like_numpy() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&v, 1.0), 4.0);
        // numpy.quantile([1, 2, 3, 4], 0.025) = 1.075
        assert!((quantile(&v, 0.025) - 1.075).abs() < 1e-12);
    }

    /// Returns of a fixed spread, `n` of them.
    fn returns(n: usize) -> Vec<f64> {
        (0..n).map(|i| ((i * 37) % 101) as f64).collect()
    }

    #[test]
    fn bootstrap_ci_holds_the_mean_and_is_the_same_for_a_seed() {
        let xs = returns(20);
        let stats = Stats::of(&xs);
        let [lo, hi] = stats.ci95;
        assert!(lo < stats.mean && stats.mean < hi, "{stats:?}");
        assert!(stats.min <= lo && hi <= stats.max, "{stats:?}");
        assert_eq!(Stats::of(&xs).ci95, stats.ci95);
        let other = bootstrap_ci(&xs, BOOTSTRAP_RESAMPLES, CONFIDENCE, BOOTSTRAP_SEED + 1);
        assert_ne!(other, stats.ci95, "the seed is what fixes the draws");
        // One value: no spread to resample.
        assert_eq!(Stats::of(&[3.5]).ci95, [3.5, 3.5]);
    }

    #[test]
    fn bootstrap_ci_narrows_with_more_episodes() {
        let width = |n: usize| {
            let [lo, hi] = Stats::of(&returns(n)).ci95;
            hi - lo
        };
        let (w10, w100, w1000) = (width(10), width(100), width(1000));
        assert!(w100 < w10 && w1000 < w100, "{w10} {w100} {w1000}");
        // About 1 / sqrt(n): ten times the episodes, about a third as wide.
        assert!(w1000 < 0.5 * w100, "{w100} {w1000}");
    }
}
