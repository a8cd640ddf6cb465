//! A trajectory's per-step sums into its summary.

use super::batch::{RolloutSpec, Summaries, TrajectorySummary};
use dynamics::Environment;

use super::engine::{Record, dot, dots, row};

/// `γ^h` for each step `h < H`, formed as a trajectory's running discount is (from 1, times
/// `γ` at each step, so the same bits), and a row in which the sums form `γ^h w_hj`.
///
/// The rollouts used to record `γ^h w_hj` at each step beside `w_hj`; a lockstep step stored
/// it lane by lane, one store per lane and action. Formed here, once a trajectory has ended, it
/// is one vector multiplication per four steps (docs/performance.md).
pub(crate) struct Discounting {
    gamma: f64,
    powers: Vec<f64>,
    row: Vec<f64>,
}

impl Discounting {
    /// The discounts `γ^h` of `horizon` steps.
    pub(crate) fn new(gamma: f64, horizon: usize) -> Self {
        let mut discount = 1.0;
        let powers = (0..horizon)
            .map(|_| {
                let d = discount;
                discount *= gamma;
                d
            })
            .collect();
        Self { gamma, powers, row: vec![0.0; horizon] }
    }

    /// `γ^h w_h` for each of the steps of `w`.
    fn discounted(&mut self, w: &[f64]) -> &[f64] {
        let row = &mut self.row[..w.len()];
        for ((d, &p), &w) in row.iter_mut().zip(&self.powers).zip(w) {
            *d = p * w;
        }
        row
    }
}

/// The sums over the `n` features' and `m` actions' steps taken that `spec.summaries` asks for: `Σ_h φ_h w_hj`, `Σ_h φ_h γ^h w_hj`
/// and `Σ_h φ_h φ_hᵀ`; the others are left empty. `discounting` holds the discounts of
/// `spec`'s `γ` over its horizon.
pub(crate) fn summarize<S: AsRef<[f64]>>(
    record: &Record<S>,
    sums: Sums,
    n: usize,
    m: usize,
    spec: &RolloutSpec,
    discounting: &mut Discounting,
    out: &mut TrajectorySummary,
) {
    let RolloutSpec { horizon, gamma, summaries, .. } = *spec;
    assert!(
        discounting.gamma.to_bits() == gamma.to_bits() && discounting.powers.len() == horizon,
        "the discounts are of γ = {} over {} steps, the rollout's γ = {gamma} over {horizon}",
        discounting.gamma,
        discounting.powers.len()
    );
    let (features, weights) = (record.features.as_ref(), record.weights.as_ref());
    let steps = sums.steps;
    if summaries == Summaries::Rewards {
        out.score_sum.clear();
        out.discounted_score_sum.clear();
    } else {
        out.score_sum.resize(m * n, 0.0);
        out.discounted_score_sum.resize(m * n, 0.0);
        for j in 0..m {
            let w = row(weights, j, horizon, steps);
            let dw = discounting.discounted(w);
            for i in 0..n {
                let [s, ds] = dots(row(features, i, horizon, steps), [w, dw]);
                out.score_sum[j * n + i] = s;
                out.discounted_score_sum[j * n + i] = ds;
            }
        }
    }
    if summaries == Summaries::Full {
        out.feature_outer.resize(n * n, 0.0);
        let feature = |i| row(features, i, horizon, steps);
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

/// The running sums of one trajectory.
#[derive(Clone, Copy)]
pub(crate) struct Sums {
    pub(crate) discounted_return: f64,
    pub(crate) total: f64,
    pub(crate) steps: usize,
    pub(crate) terminated: bool,
}

impl Sums {
    pub(crate) const ZERO: Self = Self { discounted_return: 0.0, total: 0.0, steps: 0, terminated: false };

    /// Adds step `h`'s reward at discount `γ^h`; if the step left the domain, also the
    /// environment's worst reward for each remaining step.
    #[inline]
    pub(crate) fn add<E: Environment + ?Sized>(
        &mut self,
        env: &E,
        h: usize,
        horizon: usize,
        gamma: f64,
        discount: f64,
        outcome: dynamics::StepOutcome,
    ) {
        let worst = if outcome.terminated.is_some() { env.worst_reward() } else { 0.0 };
        self.add_with(worst, h, horizon, gamma, discount, outcome);
    }

    /// Adds the reward of a step that stayed in the domain, at its discount.
    #[inline]
    pub(crate) fn add_reward(&mut self, discount: f64, reward: f64) {
        self.discounted_return += discount * reward;
        self.total += reward;
        self.steps += 1;
    }

    /// [`Sums::add`] with the worst reward given.
    #[inline]
    pub(crate) fn add_with(
        &mut self,
        worst: f64,
        h: usize,
        horizon: usize,
        gamma: f64,
        discount: f64,
        outcome: dynamics::StepOutcome,
    ) {
        self.add_reward(discount, outcome.reward);
        if outcome.terminated.is_some() {
            // The remaining steps earn the worst reward inside the bounds.
            let mut discount = discount * gamma;
            for _ in h + 1..horizon {
                self.discounted_return += discount * worst;
                self.total += worst;
                discount *= gamma;
            }
            self.terminated = true;
        }
    }
}
