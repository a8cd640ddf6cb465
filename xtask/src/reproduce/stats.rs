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

/// Two-sided 97.5% quantiles of Student's t for 1 to 30 degrees of freedom.
const T975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
    2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
];

impl Interval {
    /// The mean and 95% interval of `values` (a single value has a zero-width interval).
    pub fn of(values: &[f64]) -> Self {
        let n = values.len();
        let mean = values.iter().sum::<f64>() / n as f64;
        if n < 2 {
            return Self { mean, low: mean, high: mean, n };
        }
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        let t = T975.get(n - 2).copied().unwrap_or(1.96);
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
}
