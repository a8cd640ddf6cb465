//! Means and 95% confidence intervals over seeds: Student's t for a difference or a
//! performance, Wilson's score interval for a share (which then stays within [0, 1]), and a
//! plain range for counts and times.

use serde::Serialize;

/// A mean with its 95% confidence interval (Student's t over the seeds).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Interval {
    /// The mean.
    pub mean: f64,
    /// Lower end of the 95% interval.
    pub low: f64,
    /// Upper end of the 95% interval.
    pub high: f64,
    /// Number of seeds.
    pub n: usize,
}

/// The 97.5% quantile of Student's t with `df` degrees of freedom (two-sided 95%).
pub fn t975(df: usize) -> f64 {
    use statrs::distribution::{ContinuousCDF, StudentsT};
    StudentsT::new(0.0, 1.0, df as f64).expect("df ≥ 1 is a valid Student's t").inverse_cdf(0.975)
}

impl Interval {
    /// The mean and 95% interval of `values` (a single value has a zero-width interval).
    pub fn of(values: &[f64]) -> Self {
        let n = values.len();
        let mean = values.iter().sum::<f64>() / n as f64;
        if n < 2 {
            return Self { mean, low: mean, high: mean, n };
        }
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        let t = t975(n - 1);
        let half = t * (var / n as f64).sqrt();
        Self { mean, low: mean - half, high: mean + half, n }
    }

    /// The mean and 95% interval of a share over seeds, each of `values` a share in [0, 1] of
    /// `count` events (episodes) of its seed. Wilson's score interval, which stays within
    /// [0, 1], on the effective number of events `n_eff = p(1 − p) / v` (`p` the mean, `v` the
    /// variance of the mean over seeds, `s² / n`), at most the events counted (`n · count`, also
    /// where `v = 0`), with Student's t quantile on `n − 1` degrees of freedom in place of the
    /// normal one: Korn and Graubard's (1998) effective sample size and degrees of freedom for a
    /// share of clustered events (here episodes clustered in seeds), applied to Wilson's interval. A single value has a zero-width interval, as in [`Interval::of`].
    pub fn of_share(values: &[f64], count: usize) -> Self {
        let n = values.len();
        let p = values.iter().sum::<f64>() / n as f64;
        if n < 2 {
            return Self { mean: p, low: p, high: p, n };
        }
        let var = values.iter().map(|v| (v - p).powi(2)).sum::<f64>() / ((n - 1) * n) as f64;
        let events = (n * count.max(1)) as f64;
        let n_eff = if var > 0.0 { (p * (1.0 - p) / var).min(events) } else { events };
        let t = t975(n - 1);
        let (n_eff, t2) = (n_eff.max(f64::MIN_POSITIVE), t * t);
        let centre = (p + t2 / (2.0 * n_eff)) / (1.0 + t2 / n_eff);
        let half = t / (1.0 + t2 / n_eff) * (p * (1.0 - p) / n_eff + t2 / (4.0 * n_eff * n_eff)).sqrt();
        // Wilson's interval holds `p` and lies in [0, 1]; the bounds only keep rounding there.
        Self { mean: p, low: (centre - half).clamp(0.0, p), high: (centre + half).clamp(p, 1.0), n }
    }

    /// Whether this interval lies entirely above `other`. Never with fewer than two seeds on
    /// either side: a single value has no interval, and its zero width is no evidence.
    pub fn above(&self, other: &Self) -> bool {
        self.n >= 2 && other.n >= 2 && self.low > other.high
    }
}

/// The mean and range of a nonnegative count or time over seeds (a t-interval could reach
/// below zero).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    /// The mean.
    pub mean: f64,
    /// The smallest value.
    pub min: f64,
    /// The largest value.
    pub max: f64,
    /// Number of seeds.
    pub n: usize,
}

impl Spread {
    /// The mean and range of `values`.
    pub fn of(values: &[f64]) -> Self {
        let n = values.len();
        let mean = values.iter().sum::<f64>() / n as f64;
        let min = values.iter().copied().fold(f64::INFINITY, f64::min);
        let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Self { mean, min, max, n }
    }
}

#[cfg(test)]
mod tests {
    use super::{Interval, Spread};

    #[test]
    fn a_share_interval_stays_within_zero_and_one() {
        // The case that read 99.3% [97.5, 101.2] as a t-interval.
        let values = [1.0, 1.0, 0.965, 1.0, 1.0];
        let t = Interval::of(&values);
        assert!(t.high > 1.0, "the t-interval leaves the range: {t:?}");
        let w = Interval::of_share(&values, 1500);
        assert!(w.low >= 0.0 && w.high <= 1.0 && w.low < w.mean && w.mean < w.high, "{w:?}");
        // Everything in bounds, or nothing: Wilson's interval on all the episodes counted,
        // one-sided at the end of the range. With t(4) = 2.776 and 5 · 10 episodes, the lower
        // end is n / (n + t²) = 50 / 57.71 = 0.8664.
        let all = Interval::of_share(&[1.0; 5], 10);
        assert_eq!((all.mean, all.high), (1.0, 1.0));
        assert!((all.low - 50.0 / (50.0 + super::t975(4).powi(2))).abs() < 1e-12, "{all:?}");
        let none = Interval::of_share(&[0.0; 5], 10);
        assert_eq!((none.mean, none.low), (0.0, 0.0));
        assert!((none.high - (1.0 - all.low)).abs() < 1e-12, "{none:?}");
        // A share spread widely over seeds: n_eff from the spread, well under the cap.
        let spread = [0.0, 0.2, 0.9, 0.05, 0.6];
        let s = Interval::of_share(&spread, 1000);
        assert!(s.low >= 0.0 && s.high <= 1.0, "{s:?}");
        let mean = 0.35;
        let var = spread.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / 20.0;
        let (n_eff, t2) = (mean * (1.0 - mean) / var, super::t975(4).powi(2));
        let centre = (mean + t2 / (2.0 * n_eff)) / (1.0 + t2 / n_eff);
        let half = t2.sqrt() / (1.0 + t2 / n_eff)
            * (mean * (1.0 - mean) / n_eff + t2 / (4.0 * n_eff * n_eff)).sqrt();
        assert!((s.low - (centre - half)).abs() < 1e-12 && (s.high - (centre + half)).abs() < 1e-12, "{s:?}");
        // As wide as the t-interval where that fits in the range: within 30% here.
        let t = Interval::of(&spread);
        assert!(((s.high - s.low) / (t.high - t.low) - 1.0).abs() < 0.3, "{s:?} {t:?}");
    }

    #[test]
    fn a_spread_is_the_mean_and_range() {
        let s = Spread::of(&[3.0, 1.0, 2.0]);
        assert_eq!((s.mean, s.min, s.max, s.n), (2.0, 1.0, 3.0, 3));
    }

    #[test]
    fn one_seed_is_never_significant() {
        let (a, b) = (Interval::of(&[2.0]), Interval::of(&[1.0]));
        assert!(!a.above(&b));
        let (a, b) = (Interval::of(&[2.0, 2.1, 1.9, 2.05, 1.95]), Interval::of(&[1.0, 1.1, 0.9, 1.05, 0.95]));
        assert!(a.above(&b) && !b.above(&a));
        // Student's t with 4 degrees of freedom: 2.776 · 0.079 / √5 ≈ 0.098.
        assert!((a.high - a.mean - 0.0982).abs() < 1e-3, "{a:?}");
    }

    #[test]
    fn t_quantiles_match_the_published_table() {
        // Student's t, two-sided 95%, as tabulated (e.g. NIST/SEMATECH e-Handbook 1.3.6.7.2).
        for (df, t) in [(1, 12.706), (2, 4.303), (4, 2.776), (9, 2.262), (29, 2.045), (120, 1.980)] {
            assert!((super::t975(df) - t).abs() < 5e-4, "df {df}: {} vs {t}", super::t975(df));
        }
    }
}
