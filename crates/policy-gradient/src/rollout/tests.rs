//! The rollouts' own tests.

use super::batch::RolloutSpec;
use super::engine::{Record, dot, dots, row};
use super::summarize::summarize;
use super::summarize::{Discounting, Sums};
use super::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The order the summaries have always been summed in, written out: four partial sums over
/// the chunks of four, then `(s₀ + s₂) + (s₁ + s₃)` plus the remainder's sum. The curves
/// of every saved run depend on these bits.
fn reference(a: &[f64], b: &[f64]) -> f64 {
    let full = a.len() / 4 * 4;
    let mut s = [0.0; 4];
    for h in 0..full {
        s[h % 4] += a[h] * b[h];
    }
    let mut tail = -0.0;
    for h in full..a.len() {
        tail += a[h] * b[h];
    }
    (s[0] + s[2]) + (s[1] + s[3]) + tail
}

#[test]
fn dots_sum_each_product_in_the_order_of_one_dot() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for n in 0..41 {
        let mut v = || (0..n).map(|_| rng.random_range(-1e3..1e3)).collect::<Vec<f64>>();
        let (a, b): (Vec<f64>, Vec<[Vec<f64>; 4]>) = (v(), vec![[v(), v(), v(), v()]]);
        let b = &b[0];
        let four = dots(&a, [&b[0], &b[1], &b[2], &b[3]]);
        let two = dots(&a, [&b[2], &b[3]]);
        for k in 0..4 {
            let want = reference(&a, &b[k]).to_bits();
            assert_eq!(four[k].to_bits(), want, "n = {n}, k = {k}");
            assert_eq!(dot(&a, &b[k]).to_bits(), want, "n = {n}, k = {k}");
            assert_eq!(dot(&b[k], &a).to_bits(), want, "n = {n}, k = {k}: products commute");
        }
        assert_eq!([two[0].to_bits(), two[1].to_bits()], [four[2].to_bits(), four[3].to_bits()]);
    }
}

/// Every sum of a summary lands in its own place, for each kind of summary, with the bits of
/// one [`dot`] at a time; the discounted sums with the weights times `γ^h`, formed as a
/// trajectory's running discount is (from 1, times `γ` at each step).
#[test]
fn summaries_hold_each_sum_in_its_place() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let gamma = 0.97;
    for (n, m, horizon, steps) in [(1, 1, 5, 5), (2, 1, 9, 4), (5, 1, 20, 13), (7, 4, 30, 30), (3, 2, 11, 1)]
    {
        let mut v = |len| (0..len).map(|_| rng.random_range(-10.0..10.0)).collect::<Vec<f64>>();
        let record = Record { features: v(n * horizon), weights: v(m * horizon) };
        let sums = Sums { steps, ..Sums::ZERO };
        let feature = |i| row(&record.features, i, horizon, steps);
        let mut discounting = Discounting::new(gamma, horizon);
        for summaries in [Summaries::Full, Summaries::Scores, Summaries::Rewards] {
            let mut out = TrajectorySummary::new(m * n, n);
            summarize(
                &record,
                sums,
                n,
                m,
                &RolloutSpec::new(horizon, gamma).with_summaries(summaries),
                &mut discounting,
                &mut out,
            );
            let scores = summaries != Summaries::Rewards;
            assert_eq!(out.score_sum.len(), if scores { m * n } else { 0 });
            assert_eq!(out.discounted_score_sum.len(), if scores { m * n } else { 0 });
            assert_eq!(out.feature_outer.len(), if summaries == Summaries::Full { n * n } else { 0 });
            assert_eq!(out.steps, steps);
            for (j, i) in (0..m).flat_map(|j| (0..n).map(move |i| (j, i))).filter(|_| scores) {
                let w = row(&record.weights, j, horizon, steps);
                let mut discount = 1.0;
                let dw: Vec<f64> = w
                    .iter()
                    .map(|w| {
                        let dw = discount * w;
                        discount *= gamma;
                        dw
                    })
                    .collect();
                let at = format!("n = {n}, m = {m}, action {j}, feature {i}");
                assert_eq!(out.score_sum[j * n + i].to_bits(), reference(feature(i), w).to_bits(), "{at}");
                let want = reference(feature(i), &dw).to_bits();
                assert_eq!(out.discounted_score_sum[j * n + i].to_bits(), want, "{at}");
            }
            let outer = (0..n).flat_map(|r| (0..n).map(move |c| (r, c)));
            for (r, c) in outer.filter(|_| summaries == Summaries::Full) {
                let want = reference(feature(r), feature(c)).to_bits();
                assert_eq!(out.feature_outer[r + c * n].to_bits(), want, "n = {n}: ({r}, {c})");
            }
        }
    }
}
