//! Logged trajectories (sampled elsewhere) read into a batch, for the estimators.

use super::batch::{Batch, Trajectory, TrajectorySummary, check_sizes};
use super::engine::Record;
use super::summarize::{Discounting, Sums, summarize};
use crate::policy::{FeatureMap, LinearGaussianPolicy};

impl Batch {
    /// The estimators' input from logged trajectories of `policy` (states, actions, rewards,
    /// termination; nothing of this crate's internal conventions): each summary's features
    /// `φ(x_h)` relative to `goal`, scores `ψ_h = φ (a_h − μ_h)/σ²`, `Σφφᵀ`, and returns over
    /// `horizon` steps at discount `gamma`, where every step after a trajectory left earns
    /// `worst_reward` (as [`rollout`](super::rollout) does; for this crate's systems,
    /// `Environment::worst_reward`). The same numbers as a [`rollout`](super::rollout) that sampled those
    /// trajectories, to rounding: `rollout` forms `ψ` from its noise `ε/σ`, this from the
    /// actions.
    ///
    /// # Errors
    /// [`Error::Dimension`](crate::Error) if a trajectory's rows do not fit the policy and the
    /// goal, is longer than `horizon` or has no step; [`Error::InvalidPolicy`](crate::Error) if
    /// a value is not finite.
    pub fn from_trajectories<F: FeatureMap>(
        policy: &LinearGaussianPolicy<F>,
        goal: &[f64],
        trajectories: &[Trajectory],
        horizon: usize,
        gamma: f64,
        worst_reward: f64,
    ) -> crate::Result<Self> {
        policy.check()?;
        let (n, m, p) = (policy.n, policy.m, goal.len());
        if policy.features.dim(p) != n {
            return Err(crate::Error::Dimension { what: "the goal (state dimension)", got: p, expected: n });
        }
        if !(gamma.is_finite() && worst_reward.is_finite()) {
            return Err(crate::Error::InvalidPolicy { what: "γ and the worst reward must be finite" });
        }
        check_sizes(trajectories.len(), horizon, policy.dim(), n, m)?;
        let mut batch = Self::new(trajectories.len(), horizon, gamma);
        let mut record = Record { features: vec![0.0; n * horizon], weights: vec![0.0; m * horizon] };
        let mut discounting = Discounting::new(gamma, horizon);
        let (mut phi, mut w) = (vec![0.0; n], vec![0.0; m]);
        for t in trajectories {
            let steps = t.steps();
            if steps == 0 || steps > horizon {
                return Err(crate::Error::Dimension {
                    what: "a trajectory's steps (1 to the horizon)",
                    got: steps,
                    expected: horizon,
                });
            }
            if t.states.len() != steps * p {
                return Err(crate::Error::Dimension {
                    what: "a trajectory's states (steps × p)",
                    got: t.states.len(),
                    expected: steps * p,
                });
            }
            if t.actions.len() != steps * m {
                return Err(crate::Error::Dimension {
                    what: "a trajectory's actions (steps × m)",
                    got: t.actions.len(),
                    expected: steps * m,
                });
            }
            if t.states.iter().chain(&t.actions).chain(&t.rewards).any(|v| !v.is_finite()) {
                return Err(crate::Error::InvalidPolicy {
                    what: "a logged state, action or reward is not finite",
                });
            }
            let mut sums = Sums::ZERO;
            let mut discount = 1.0;
            for h in 0..steps {
                policy.features.write(&t.states[h * p..(h + 1) * p], goal, &mut phi);
                for (i, &f) in phi.iter().enumerate() {
                    record.features[i * horizon + h] = f;
                }
                policy.score_weights(&phi, &t.actions[h * m..(h + 1) * m], &mut w);
                for (j, &w) in w.iter().enumerate() {
                    record.weights[j * horizon + h] = w;
                }
                let terminated = (t.terminated && h + 1 == steps).then_some(dynamics::Termination::NonFinite);
                let outcome = dynamics::StepOutcome { reward: t.rewards[h], terminated };
                sums.add_with(worst_reward, h, horizon, gamma, discount, outcome);
                discount *= gamma;
            }
            let mut summary = TrajectorySummary::new(policy.dim(), n);
            summarize(&record, sums, n, m, &batch.spec, &mut discounting, &mut summary);
            batch.trajectories.push(summary);
        }
        Ok(batch)
    }
}
