//! Four-way verdicts on paired differences over seeds (SPEC.md §5, "Verdicts").
//!
//! A difference (one curve minus another, per seed) gets one of four verdicts, decided on
//! Holm-adjusted p-values over the family of tests it belongs to (a run's, or a study's):
//! - `transfer`: above zero (the two-sided t-test of a zero mean rejects, the mean positive);
//! - `negative`: below zero (the same test rejects, the mean negative);
//! - `equivalent`: within `±δ`, the smallest effect of interest declared before the run, by two
//!   one-sided t-tests (TOST) at 5%;
//! - `inconclusive`: none of these, with the effect the data could have detected (80% power,
//!   two-sided 5%, unadjusted) and the seeds that `δ` would need.
//!
//! An interval that contains zero is not evidence of no effect: only `equivalent` says that, and
//! only against a margin. The tests are Student's t on `n − 1` degrees of freedom with the
//! standard error of the interval (`(high − mean)/t(0.975, n − 1)`), so a verdict is a function of
//! the reported interval alone and anyone can recompute it (`scripts/check_results.py` does).

use serde::Serialize;

use super::stats::{Interval, t975};

/// The level of every test.
pub const LEVEL: f64 = 0.05;
/// The power the minimum detectable effect is stated at.
pub const POWER: f64 = 0.8;
/// The most seeds a "seeds needed" answer counts to.
pub const MAX_SEEDS: usize = 100_000;

/// One of the four outcomes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Above zero.
    Transfer,
    /// Below zero.
    Negative,
    /// Within `±δ`.
    Equivalent,
    /// None of these.
    Inconclusive,
}

impl Verdict {
    /// The verdict's word.
    pub fn word(self) -> &'static str {
        match self {
            Self::Transfer => "transfer",
            Self::Negative => "negative",
            Self::Equivalent => "equivalent",
            Self::Inconclusive => "inconclusive",
        }
    }
}

/// A difference's tests and verdict.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Judged {
    /// The verdict.
    pub verdict: Verdict,
    /// The margin `δ` it was judged against, if one was declared.
    pub margin: Option<f64>,
    /// The two-sided p-value of a zero mean, and its Holm adjustment over the family.
    pub p_zero: f64,
    /// Holm-adjusted `p_zero`.
    pub p_zero_holm: f64,
    /// TOST's p-value for `|mean| < δ` (the larger of the two one-sided ones), with a margin.
    pub p_equivalence: Option<f64>,
    /// Holm-adjusted `p_equivalence` over the family's equivalence tests.
    pub p_equivalence_holm: Option<f64>,
    /// The smallest effect the data could have detected (80% power, two-sided 5%).
    pub minimum_detectable: f64,
    /// The seeds with which an effect of `δ` would be detected (80% power, two-sided 5%), at
    /// the spread seen; `None` without a margin, or past [`MAX_SEEDS`].
    pub seeds_needed: Option<usize>,
}

/// Student's t CDF with `df` degrees of freedom.
fn t_cdf(t: f64, df: usize) -> f64 {
    use statrs::distribution::{ContinuousCDF, StudentsT};
    StudentsT::new(0.0, 1.0, df as f64).expect("df ≥ 1").cdf(t)
}

/// Student's t quantile.
fn t_quantile(p: f64, df: usize) -> f64 {
    use statrs::distribution::{ContinuousCDF, StudentsT};
    StudentsT::new(0.0, 1.0, df as f64).expect("df ≥ 1").inverse_cdf(p)
}

/// The standard error behind a reported interval (0 for one seed).
fn standard_error(d: &Interval) -> f64 {
    if d.n < 2 { 0.0 } else { (d.high - d.mean) / t975(d.n - 1) }
}

/// `(p_zero, p_equivalence)` of one difference.
fn p_values(d: &Interval, margin: Option<f64>) -> (f64, Option<f64>) {
    if d.n < 2 {
        return (1.0, margin.map(|_| 1.0));
    }
    let (se, df) = (standard_error(d), d.n - 1);
    if se == 0.0 {
        // Every seed gave the same difference: certain, at the size it has.
        let zero = if d.mean == 0.0 { 1.0 } else { 0.0 };
        return (zero, margin.map(|m| if d.mean.abs() < m { 0.0 } else { 1.0 }));
    }
    let zero = 2.0 * (1.0 - t_cdf((d.mean / se).abs(), df));
    let equivalence = margin.map(|m| {
        let lower = 1.0 - t_cdf((d.mean + m) / se, df);
        let upper = 1.0 - t_cdf((m - d.mean) / se, df);
        lower.max(upper)
    });
    (zero, equivalence)
}

/// Holm's step-down adjustment of `p` (in their order).
pub fn holm(p: &[f64]) -> Vec<f64> {
    let m = p.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let mut adjusted = vec![0.0; m];
    let mut running = 0.0f64;
    for (rank, &i) in order.iter().enumerate() {
        running = running.max(((m - rank) as f64 * p[i]).min(1.0));
        adjusted[i] = running;
    }
    adjusted
}

/// The seeds needed to detect `margin` at the spread of `d` (80% power, two-sided 5%).
fn seeds_needed(d: &Interval, margin: f64) -> Option<usize> {
    if d.n < 2 {
        return None;
    }
    let sd = standard_error(d) * (d.n as f64).sqrt();
    let detects = |n: usize| (t975(n - 1) + t_quantile(POWER, n - 1)) * sd / (n as f64).sqrt() <= margin;
    if !detects(MAX_SEEDS) {
        return None;
    }
    // The detectable effect falls with n: bisect for the smallest n that detects the margin.
    let (mut lo, mut hi) = (2, MAX_SEEDS);
    while lo < hi {
        let mid = usize::midpoint(lo, hi);
        if detects(mid) { hi = mid } else { lo = mid + 1 }
    }
    Some(lo)
}

/// Judges a family of differences against `margin`: every verdict's tests Holm-adjusted over
/// the family (the zero tests among themselves, the equivalence tests among themselves).
pub fn judge(family: &[Interval], margin: Option<f64>) -> Vec<Judged> {
    let p: Vec<(f64, Option<f64>)> = family.iter().map(|d| p_values(d, margin)).collect();
    let zero = holm(&p.iter().map(|x| x.0).collect::<Vec<_>>());
    let equivalence = margin.map(|_| holm(&p.iter().map(|x| x.1.unwrap_or(1.0)).collect::<Vec<_>>()));
    family
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let p_equivalence_holm = equivalence.as_ref().map(|e| e[i]);
            let verdict = if d.n >= 2 && zero[i] < LEVEL && d.mean > 0.0 {
                Verdict::Transfer
            } else if d.n >= 2 && zero[i] < LEVEL && d.mean < 0.0 {
                Verdict::Negative
            } else if d.n >= 2 && p_equivalence_holm.is_some_and(|p| p < LEVEL) {
                Verdict::Equivalent
            } else {
                Verdict::Inconclusive
            };
            let df = d.n.max(2) - 1;
            Judged {
                verdict,
                margin,
                p_zero: p[i].0,
                p_zero_holm: zero[i],
                p_equivalence: p[i].1,
                p_equivalence_holm,
                minimum_detectable: (t975(df) + t_quantile(POWER, df)) * standard_error(d),
                seeds_needed: margin.and_then(|m| seeds_needed(d, m)),
            }
        })
        .collect()
}

/// A verdict in words, with what an inconclusive one could have seen.
pub fn text(j: &Judged) -> String {
    match j.verdict {
        Verdict::Inconclusive => {
            let seeds = match (j.margin, j.seeds_needed) {
                (Some(m), Some(n)) => format!(", {n} seeds for δ = {m}"),
                (Some(m), None) => format!(", more than {MAX_SEEDS} seeds for δ = {m}"),
                (None, _) => String::new(),
            };
            format!("inconclusive (detectable: {}{seeds})", significant(j.minimum_detectable))
        }
        v => v.word().to_string(),
    }
}

/// `x` to three significant digits, in plain notation.
fn significant(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let decimals = (2 - x.abs().log10().floor() as i32).clamp(0, 12) as usize;
    format!("{x:.decimals$}")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The interval over seeds of `values` shifted to mean `mean`.
    fn sample(mean: f64, spread: &[f64]) -> Interval {
        let centre = spread.iter().sum::<f64>() / spread.len() as f64;
        Interval::of(&spread.iter().map(|v| v - centre + mean).collect::<Vec<_>>())
    }

    const SPREAD: [f64; 5] = [-0.02, 0.01, 0.015, -0.01, 0.005];

    #[test]
    fn each_of_the_four_outcomes_and_their_boundaries() {
        let one = |d: Interval, margin: Option<f64>| judge(&[d], margin)[0];
        // Far above and far below zero.
        assert_eq!(one(sample(0.1, &SPREAD), Some(0.05)).verdict, Verdict::Transfer);
        assert_eq!(one(sample(-0.1, &SPREAD), Some(0.05)).verdict, Verdict::Negative);
        // Around zero and well inside the margin: equivalent; without a margin: inconclusive.
        assert_eq!(one(sample(0.0, &SPREAD), Some(0.05)).verdict, Verdict::Equivalent);
        let no_margin = one(sample(0.0, &SPREAD), None);
        assert_eq!(no_margin.verdict, Verdict::Inconclusive);
        assert!(no_margin.seeds_needed.is_none() && no_margin.p_equivalence.is_none());
        // Around zero but the margin too narrow for this spread: inconclusive, with the seeds
        // the margin would need.
        let narrow = one(sample(0.0, &SPREAD), Some(0.005));
        assert_eq!(narrow.verdict, Verdict::Inconclusive);
        let needed = narrow.seeds_needed.unwrap();
        assert!(needed > 5, "{needed}");
        // That many seeds at the same spread detect δ: the MDE is at most δ there.
        let sd = standard_error(&sample(0.0, &SPREAD)) * 5f64.sqrt();
        let mde = |n: usize| (t975(n - 1) + t_quantile(POWER, n - 1)) * sd / (n as f64).sqrt();
        assert!(mde(needed) <= 0.005 && mde(needed - 1) > 0.005);
        // The zero test's boundary: a mean at exactly t(0.975)·se is p = 0.05, not below.
        let d = sample(0.0, &SPREAD);
        let se = standard_error(&d);
        let at = |t: f64| Interval {
            mean: t * se,
            low: t * se - (d.high - d.mean),
            high: t * se + (d.high - d.mean),
            n: 5,
        };
        let edge = t975(4);
        assert!((one(at(edge), None).p_zero - 0.05).abs() < 1e-12);
        assert_eq!(one(at(edge * 1.001), None).verdict, Verdict::Transfer);
        assert_eq!(one(at(edge * 0.999), None).verdict, Verdict::Inconclusive);
        assert_eq!(one(at(-edge * 1.001), None).verdict, Verdict::Negative);
        // The equivalence boundary: TOST at 5% is the 90% interval inside ±δ, so with
        // δ = |mean| + t(0.95)·se the p-value is 0.05 exactly.
        let tost_edge = d.mean.abs() + t_quantile(0.95, 4) * se;
        assert!((one(d, Some(tost_edge)).p_equivalence.unwrap() - 0.05).abs() < 1e-9);
        assert_eq!(one(d, Some(tost_edge * 1.01)).verdict, Verdict::Equivalent);
        assert_eq!(one(d, Some(tost_edge * 0.99)).verdict, Verdict::Inconclusive);
        // One seed: never a verdict but inconclusive.
        let single = Interval { mean: 5.0, low: 5.0, high: 5.0, n: 1 };
        assert_eq!(one(single, Some(100.0)).verdict, Verdict::Inconclusive);
    }

    #[test]
    fn numbers_in_words_keep_three_significant_digits() {
        assert_eq!(significant(0.3071), "0.307");
        assert_eq!(significant(6.47), "6.47");
        assert_eq!(significant(18.14), "18.1");
        assert_eq!(significant(2.514e-5), "0.0000251");
        assert_eq!(significant(1234.5), "1234");
    }

    #[test]
    fn holm_adjusts_step_down_and_a_family_can_lose_a_verdict() {
        // p = (0.01, 0.04, 0.03): sorted 0.01·3, 0.03·2, 0.04·1 → 0.03, 0.06, 0.06 (monotone).
        let adjusted = holm(&[0.01, 0.04, 0.03]);
        for (a, b) in adjusted.iter().zip([0.03, 0.06, 0.06]) {
            assert!((a - b).abs() < 1e-12, "{adjusted:?}");
        }
        // A difference significant alone is not once nineteen null ones join its family.
        let d = sample(0.0, &SPREAD);
        let se = standard_error(&d);
        let alone = Interval {
            mean: 3.5 * se,
            low: 3.5 * se - (d.high - d.mean),
            high: 3.5 * se + (d.high - d.mean),
            n: 5,
        };
        assert_eq!(judge(&[alone], None)[0].verdict, Verdict::Transfer);
        let mut family = vec![alone];
        family.extend(std::iter::repeat_n(sample(0.0, &SPREAD), 19));
        assert_eq!(judge(&family, None)[0].verdict, Verdict::Inconclusive);
    }
}
