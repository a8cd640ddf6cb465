//! A trajectory's per-step sums into its summary.

use super::batch::{Summaries, TrajectorySummary};
use super::engine::{Record, Sums, dot, dots, row};

/// The sums over the steps taken that `summaries` asks for: `Σ_h φ_h w_hj`, `Σ_h φ_h γ^h w_hj`
/// and `Σ_h φ_h φ_hᵀ`; the others are left empty.
pub(crate) fn summarize(
    record: &Record,
    sums: Sums,
    (n, m, horizon, summaries): (usize, usize, usize, Summaries),
    out: &mut TrajectorySummary,
) {
    let steps = sums.steps;
    if summaries == Summaries::Rewards {
        out.score_sum.clear();
        out.discounted_score_sum.clear();
    } else {
        out.score_sum.resize(m * n, 0.0);
        out.discounted_score_sum.resize(m * n, 0.0);
        for j in 0..m {
            let w = row(&record.weights, j, horizon, steps);
            let dw = row(&record.discounted_weights, j, horizon, steps);
            for i in 0..n {
                let [s, ds] = dots(row(&record.features, i, horizon, steps), [w, dw]);
                out.score_sum[j * n + i] = s;
                out.discounted_score_sum[j * n + i] = ds;
            }
        }
    }
    if summaries == Summaries::Full {
        out.feature_outer.resize(n * n, 0.0);
        let feature = |i| row(&record.features, i, horizon, steps);
        for c in 0..n {
            // Four rows at a time against row `c`, then the rest one by one.
            let mut r = 0;
            while r + 4 <= c + 1 {
                let v = dots(feature(c), [feature(r), feature(r + 1), feature(r + 2), feature(r + 3)]);
                for (k, v) in v.into_iter().enumerate() {
                    out.feature_outer[r + k + c * n] = v;
                    out.feature_outer[c + (r + k) * n] = v;
                }
                r += 4;
            }
            for r in r..=c {
                let v = dot(feature(r), feature(c));
                out.feature_outer[r + c * n] = v;
                out.feature_outer[c + r * n] = v;
            }
        }
    } else {
        out.feature_outer.clear();
    }
    out.discounted_return = sums.discounted_return;
    out.average_reward = sums.total / horizon as f64;
    out.steps = steps;
    out.terminated = sums.terminated;
}
