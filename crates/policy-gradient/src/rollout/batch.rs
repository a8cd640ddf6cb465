//! A rollout's settings, and the batch of trajectory summaries they produce.

use super::engine::Run;
use crate::policy::LinearGaussianPolicy;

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

/// The settings every trajectory of a rollout shares: its horizon, its discount, whether it
/// runs in lockstep and which sums it keeps. A [`Batch`] holds them beside its output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RolloutSpec {
    /// The horizon `H`.
    pub horizon: usize,
    /// The discount `γ` of the returns and discounted scores.
    pub gamma: f64,
    /// Whether to step [`Environment::lanes`](dynamics::Environment::lanes) trajectories in
    /// lockstep where the environment supports it (the default); `false` simulates one
    /// trajectory at a time, with the same bits.
    pub lockstep: bool,
    /// What each trajectory's summary holds ([`Summaries::Full`] unless set); the sums left
    /// out are not computed, and the rest have the same bits either way.
    pub summaries: Summaries,
}

impl RolloutSpec {
    /// Trajectories of `horizon` steps discounted by `gamma`, in lockstep, with every sum.
    pub fn new(horizon: usize, gamma: f64) -> Self {
        Self { horizon, gamma, lockstep: true, summaries: Summaries::Full }
    }

    /// With the sums `summaries` kept.
    #[must_use]
    pub fn with_summaries(self, summaries: Summaries) -> Self {
        Self { summaries, ..self }
    }
}

/// `N` trajectory summaries of horizon `H`, reused from iteration to iteration: the output of a
/// [`rollout`](super::rollout) and the settings it ran with.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// The settings of the rollouts into this batch.
    pub spec: RolloutSpec,
    /// One summary per trajectory (the output).
    pub trajectories: Vec<TrajectorySummary>,
    /// The lane-steps the last lockstep [`rollout`](super::rollout) into this batch simulated (the lanes per
    /// step of each lockstep loop, whether or not every lane held a trajectory, and one per
    /// step of the last few trajectories, which finish one at a time); 0 if it ran one
    /// trajectory at a time or none has run. Set by [`rollout`](super::rollout).
    pub lane_steps: usize,
}

impl Batch {
    /// The rollout of `env` and `policy` into this batch, with its settings.
    pub(crate) fn run<'a, E: ?Sized, F>(
        &self,
        env: &'a E,
        policy: &'a LinearGaussianPolicy<F>,
    ) -> Run<'a, E, F> {
        Run { env, policy, spec: self.spec }
    }

    /// An empty batch for `count` trajectories of `horizon` steps discounted by `gamma`
    /// ([`RolloutSpec::new`]).
    pub fn new(count: usize, horizon: usize, gamma: f64) -> Self {
        Self::with_spec(count, RolloutSpec::new(horizon, gamma))
    }

    /// An empty batch for `count` trajectories with settings `spec`.
    pub fn with_spec(count: usize, spec: RolloutSpec) -> Self {
        // A capacity hint only: a count past the limits is refused by the rollout, not here.
        Self { spec, trajectories: Vec::with_capacity(count.min(1 << 16)), lane_steps: 0 }
    }

    /// With the sums `summaries` kept.
    #[must_use]
    pub fn with_summaries(self, summaries: Summaries) -> Self {
        Self { spec: self.spec.with_summaries(summaries), ..self }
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

    /// The share of the lane-steps of the last lockstep [`rollout`](super::rollout) that simulated a
    /// trajectory still in its domain: actions taken over [`Batch::lane_steps`]. A lane whose
    /// trajectory ends takes the next one not yet started, so lanes idle only at the end of a
    /// rollout, once no trajectory is left to start (and the last two finish one at a time).
    /// NaN if the batch was not filled in lockstep.
    pub fn lane_utilization(&self) -> f64 {
        let taken: usize = self.trajectories.iter().map(|t| t.steps).sum();
        if self.lane_steps == 0 { f64::NAN } else { taken as f64 / self.lane_steps as f64 }
    }
}
