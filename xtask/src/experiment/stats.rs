//! Means and 95% confidence intervals over seeds.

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

    /// Whether this interval lies entirely above `other`. Never with fewer than two seeds on
    /// either side: a single value has no interval, and its zero width is no evidence.
    pub fn above(&self, other: &Self) -> bool {
        self.n >= 2 && other.n >= 2 && self.low > other.high
    }
}

#[cfg(test)]
mod tests {
    use super::Interval;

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
