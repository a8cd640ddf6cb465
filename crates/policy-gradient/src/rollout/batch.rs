//! A batch of trajectory summaries, its settings and sums, and logged trajectories read into one.

use super::engine::{Record, RolloutSpec, Sums};
use super::summarize::summarize;
use crate::policy::{FeatureMap, LinearGaussianPolicy};

/// What an estimator needs of one trajectory, accumulated during the rollout.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectorySummary {
    /// `Σ_h ψ_h`, `ψ_h = ∇_θ log π(a_h | x_h)` (length `d`).
    pub score_sum: Vec<f64>,
    /// `Σ_h γ^h ψ_h` (length `d`).
    pub discounted_score_sum: Vec<f64>,
    /// `Σ_h φ_h φ_hᵀ` (`n × n`, column-major).
    pub feature_outer: Vec<f64>,
    /// The discounted return `Σ_h γ^h r_{h+1}` over the full horizon.
    pub discounted_return: f64,
    /// The paper's performance measure, the average reward `R(τ) = (1/H) Σ_h r_{h+1}` (Eq. 1).
    pub average_reward: f64,
    /// Actions taken (`H` unless the trajectory left the domain).
    pub steps: usize,
    /// Whether the trajectory left the domain (at its last step taken).
    pub terminated: bool,
}

/// The most numbers a batch's summaries, or one trajectory's records, may hold: 2²⁸ (2 GiB of
/// `f64`). A rollout or a batch from logs that would need more is [`crate::Error::TooLarge`],
/// checked with overflow-free products before anything is allocated.
pub const MAX_BATCH_ENTRIES: usize = 1 << 28;

/// Whether `factors` multiply to at most [`MAX_BATCH_ENTRIES`] (in `u128`, so no product wraps).
pub(crate) fn bounded(what: &'static str, factors: &[usize]) -> crate::Result<()> {
    let value = factors.iter().fold(1u128, |acc, &f| acc.saturating_mul(f as u128));
    if value <= MAX_BATCH_ENTRIES as u128 {
        Ok(())
    } else {
        Err(crate::Error::TooLarge { what, value, limit: MAX_BATCH_ENTRIES })
    }
}

/// The sizes a batch of `count` trajectories of `horizon` steps allocates for a policy of `d`
/// parameters over `n` features and `m` actions: the summaries (`2d + n²` each) and the
/// per-trajectory records (`n + 2m` per step).
pub(crate) fn check_sizes(count: usize, horizon: usize, d: usize, n: usize, m: usize) -> crate::Result<()> {
    let per_summary = (2 * d as u128 + (n as u128) * (n as u128)).min(usize::MAX as u128) as usize;
    bounded("trajectories × (2d + n²)", &[count, per_summary])?;
    bounded("horizon × (n + 2m)", &[horizon, n.saturating_add(m.saturating_mul(2))])?;
    bounded("trajectories × horizon", &[count, horizon])
}

impl TrajectorySummary {
    pub(crate) fn new(d: usize, n: usize) -> Self {
        Self {
            score_sum: vec![0.0; d],
            discounted_score_sum: vec![0.0; d],
            feature_outer: vec![0.0; n * n],
            discounted_return: 0.0,
            average_reward: 0.0,
            steps: 0,
            terminated: false,
        }
    }
}

/// One trajectory as a user logs it: the state each action was taken in, the actions, the
/// rewards, and whether it left the domain (at its last step). Row `h` of `states` (length
/// `p`) and of `actions` (length `m`) belong to step `h`; all three hold `steps` rows.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trajectory {
    /// `x_h`, row-major, `steps × p`.
    pub states: Vec<f64>,
    /// `a_h`, row-major, `steps × m`.
    pub actions: Vec<f64>,
    /// `r_{h+1} = R(x_h, a_h)`.
    pub rewards: Vec<f64>,
    /// Whether the trajectory left the domain at its last step.
    pub terminated: bool,
}

impl Trajectory {
    /// The number of steps taken.
    pub fn steps(&self) -> usize {
        self.rewards.len()
    }
}

/// What a rollout accumulates of each trajectory besides its rewards, steps and termination.
/// What is not accumulated is left empty (length 0) in every [`TrajectorySummary`], so a
/// reader that needs it gets a dimension error, never stale numbers.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Summaries {
    /// The score sums and `Σ_h φ_h φ_hᵀ`: everything, for PG-ELLA's Hessian
    /// ([`hessian`](crate::hessian)). The default.
    #[default]
    Full,
    /// The score sums, without `Σ_h φ_h φ_hᵀ`: what REINFORCE and eNAC read.
    Scores,
    /// Neither: the rewards alone, for evaluation episodes.
    Rewards,
}

/// `N` trajectory summaries of horizon `H`, reused from iteration to iteration.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// One summary per trajectory.
    pub trajectories: Vec<TrajectorySummary>,
    /// The horizon `H`.
    pub horizon: usize,
    /// The discount `γ` of the returns and discounted scores.
    pub gamma: f64,
    /// Whether to step [`Environment::lanes`] trajectories in lockstep where the environment
    /// supports it (the default); `false` simulates one trajectory at a time, with the same
    /// bits.
    pub lockstep: bool,
    /// What each trajectory's summary holds ([`Summaries::Full`] unless set); the sums left
    /// out are not computed, and the rest have the same bits either way.
    pub summaries: Summaries,
    /// The lane-steps the last lockstep [`rollout`] into this batch simulated (the lanes per
    /// step of each lockstep loop, whether or not every lane held a trajectory, and one per
    /// step of the last few trajectories, which finish one at a time); 0 if it ran one
    /// trajectory at a time or none has run. Set by [`rollout`].
    pub lane_steps: usize,
}

impl Batch {
    /// The settings every trajectory of a rollout into this batch shares, with `env` and
    /// `policy`.
    pub(crate) fn spec<'a, E: ?Sized, F>(
        &self,
        env: &'a E,
        policy: &'a LinearGaussianPolicy<F>,
    ) -> RolloutSpec<'a, E, F> {
        RolloutSpec { env, policy, horizon: self.horizon, gamma: self.gamma, summaries: self.summaries }
    }

    /// An empty batch for `count` trajectories of `horizon` steps.
    pub fn new(count: usize, horizon: usize, gamma: f64) -> Self {
        Self {
            // A capacity hint only: a count past the limits is refused by the rollout, not here.
            trajectories: Vec::with_capacity(count.min(1 << 16)),
            horizon,
            gamma,
            lockstep: true,
            summaries: Summaries::Full,
            lane_steps: 0,
        }
    }

    /// Number of trajectories.
    pub fn len(&self) -> usize {
        self.trajectories.len()
    }

    /// Whether the batch is empty.
    pub fn is_empty(&self) -> bool {
        self.trajectories.is_empty()
    }

    /// The mean of the trajectories' average rewards, the paper's performance.
    pub fn mean_average_reward(&self) -> f64 {
        self.trajectories.iter().map(|t| t.average_reward).sum::<f64>() / self.len() as f64
    }

    /// The fraction of trajectories that reached the horizon without leaving the domain.
    pub fn in_bounds_fraction(&self) -> f64 {
        self.trajectories.iter().filter(|t| !t.terminated).count() as f64 / self.len() as f64
    }

    /// The share of the lane-steps of the last lockstep [`rollout`] that simulated a
    /// trajectory still in its domain: actions taken over [`Batch::lane_steps`]. A lane whose
    /// trajectory ends takes the next one not yet started, so lanes idle only at the end of a
    /// rollout, once no trajectory is left to start (and the last two finish one at a time).
    /// NaN if the batch was not filled in lockstep.
    pub fn lane_utilization(&self) -> f64 {
        let taken: usize = self.trajectories.iter().map(|t| t.steps).sum();
        if self.lane_steps == 0 { f64::NAN } else { taken as f64 / self.lane_steps as f64 }
    }

    /// The estimators' input from logged trajectories of `policy` (states, actions, rewards,
    /// termination; nothing of this crate's internal conventions): each summary's features
    /// `φ(x_h)` relative to `goal`, scores `ψ_h = φ (a_h − μ_h)/σ²`, `Σφφᵀ`, and returns over
    /// `horizon` steps at discount `gamma`, where every step after a trajectory left earns
    /// `worst_reward` (as [`rollout`] does; for this crate's systems,
    /// `Environment::worst_reward`). The same numbers as a [`rollout`] that sampled those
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
        let mut record = Record {
            features: vec![0.0; n * horizon],
            weights: vec![0.0; m * horizon],
            discounted_weights: vec![0.0; m * horizon],
        };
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
                    record.discounted_weights[j * horizon + h] = discount * w;
                }
                let terminated = (t.terminated && h + 1 == steps).then_some(dynamics::Termination::NonFinite);
                let outcome = dynamics::StepOutcome { reward: t.rewards[h], terminated };
                sums.add_with(worst_reward, h, horizon, gamma, discount, outcome);
                discount *= gamma;
            }
            let mut summary = TrajectorySummary::new(policy.dim(), n);
            summarize(&record, sums, (n, m, horizon, Summaries::Full), &mut summary);
            batch.trajectories.push(summary);
        }
        Ok(batch)
    }
}
