//! Standard policy gradients: the loop of rollouts, estimates and steps, evaluation, and the
//! paper's line search over step sizes.

use dynamics::Environment;

use crate::error::Result;
use crate::estimator::{Enac, Estimator};
use crate::policy::{FeatureMap, LinearGaussianPolicy};
use crate::rollout::{Batch, Stream, Summaries, rollout};
use crate::step::StepRule;

/// A policy-gradient learner: `trajectories` rollouts of `horizon` steps per iteration,
/// discount `gamma`, an estimator and a step rule.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyGradient<E> {
    /// The estimator.
    pub estimator: E,
    /// The step rule.
    pub step: StepRule,
    /// Trajectories per iteration, `N`.
    pub trajectories: usize,
    /// Horizon, `H`.
    pub horizon: usize,
    /// Discount of the returns the estimator sees.
    pub gamma: f64,
}

/// What one iteration did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Iteration {
    /// Mean average reward of the iteration's trajectories (sampled before the step).
    pub average_reward: f64,
    /// `‖Δθ‖₂`.
    pub step_norm: f64,
}

impl PolicyGradient<Enac> {
    /// eNAC with `trajectories` rollouts of `horizon` steps per iteration and the defaults of
    /// [`PolicyGradient::new`].
    pub fn enac(trajectories: usize, horizon: usize) -> Self {
        Self::new(Enac { ridge: Self::DEFAULT_RIDGE }, trajectories, horizon)
    }

    /// eNAC's default regression ridge (this workspace's experiments use it on every domain).
    pub const DEFAULT_RIDGE: f64 = 1e-6;
}

impl<E: Estimator> PolicyGradient<E> {
    /// The estimator's learner with `trajectories` rollouts of `horizon` steps per iteration.
    /// Defaults: the KL-bounded step with `ε = 0.01`
    /// ([`StepRule::KlBounded`]) and discount `γ = 0.99` (the paper's experiments); change
    /// them with [`PolicyGradient::with_step`] and [`PolicyGradient::with_gamma`]. Checked
    /// when it iterates, not here.
    pub fn new(estimator: E, trajectories: usize, horizon: usize) -> Self {
        Self { estimator, step: StepRule::KlBounded { epsilon: 0.01 }, trajectories, horizon, gamma: 0.99 }
    }

    /// With step rule `step`.
    #[must_use]
    pub fn with_step(self, step: StepRule) -> Self {
        Self { step, ..self }
    }

    /// With discount `gamma` of the returns the estimator sees.
    #[must_use]
    pub fn with_gamma(self, gamma: f64) -> Self {
        Self { gamma, ..self }
    }

    /// `iterations` iterations of `policy` on `env`, iteration `i` drawing from
    /// `Stream { seed, task: 0, iteration: i }` (so the same seed gives the same run), with one
    /// batch buffer for all: what [`PolicyGradient::iterate`] does, without keeping the
    /// streams by hand. Returns what each iteration did.
    ///
    /// # Errors
    /// As [`PolicyGradient::iterate`], at the first iteration that fails; `policy` is then as
    /// the iterations before left it.
    pub fn train<Env: Environment + ?Sized, F: FeatureMap>(
        &self,
        env: &Env,
        policy: &mut LinearGaussianPolicy<F>,
        seed: u64,
        iterations: usize,
    ) -> Result<Vec<Iteration>> {
        let mut batch = self.batch();
        (0..iterations)
            .map(|i| self.iterate(env, policy, Stream { seed, task: 0, iteration: i as u64 }, &mut batch))
            .collect()
    }

    /// A batch buffer sized for this learner, holding what its estimator reads
    /// ([`Summaries::Scores`]: the score sums, not `Σφφᵀ`; set [`crate::RolloutSpec::summaries`] (with [`Batch::with_summaries`]) to
    /// [`Summaries::Full`] to take PG-ELLA's [`hessian`](crate::hessian) from it too).
    pub fn batch(&self) -> Batch {
        Batch::new(self.trajectories, self.horizon, self.gamma).with_summaries(Summaries::Scores)
    }

    /// One iteration: roll out, estimate, step `policy` in place.
    ///
    /// # Errors
    /// The estimator's or step rule's [`crate::Error`]; the policy is unchanged then.
    pub fn iterate<Env: Environment + ?Sized, F: FeatureMap>(
        &self,
        env: &Env,
        policy: &mut LinearGaussianPolicy<F>,
        stream: Stream,
        batch: &mut Batch,
    ) -> Result<Iteration> {
        policy.check()?;
        rollout(env, policy, stream, self.trajectories, batch)?;
        let estimate = self.estimator.estimate(batch)?;
        let delta = self.step.step(&estimate)?;
        for (t, dt) in policy.theta.iter_mut().zip(&delta) {
            *t += dt;
        }
        Ok(Iteration {
            average_reward: batch.mean_average_reward(),
            step_norm: delta.iter().map(|v| v * v).sum::<f64>().sqrt(),
        })
    }
}

/// Scratch for [`PolicyGradient::iterate_coefficients`]: the rollout's batch and its
/// projection onto the basis.
#[derive(Debug, Clone)]
pub struct CoefficientBatch {
    /// The trajectories, with scores in the parameters `θ`.
    pub batch: Batch,
    projected: Batch,
}

impl<E: Estimator> PolicyGradient<E> {
    /// Buffers for [`PolicyGradient::iterate_coefficients`].
    pub fn coefficient_batch(&self) -> CoefficientBatch {
        CoefficientBatch { batch: self.batch(), projected: self.batch() }
    }

    /// One iteration in the coefficients `s` of a fixed basis `L` (`d × k`, column-major in
    /// `basis`): the policy acts with `θ = L s`, the scores become `∂ log π/∂s = Lᵀψ`, so the
    /// estimator's regression, its Fisher `LᵀF̂L` and the step rule all work in `s`; then
    /// `s` moves by the step and `policy.theta` is set to the new `L s`.
    ///
    /// # Errors
    /// [`crate::Error::InvalidPolicy`] if the sizes do not fit, and the estimator's or step
    /// rule's errors; `coefficients` are unchanged then, and `policy.theta` is their `L s`.
    pub fn iterate_coefficients<Env: Environment + ?Sized, F: FeatureMap>(
        &self,
        env: &Env,
        policy: &mut LinearGaussianPolicy<F>,
        basis: &[f64],
        coefficients: &mut [f64],
        stream: Stream,
        buffers: &mut CoefficientBatch,
    ) -> Result<Iteration> {
        let (d, k) = (policy.dim(), coefficients.len());
        if k == 0 || basis.len() != d * k {
            return Err(crate::Error::InvalidPolicy { what: "the basis must be d × k for k coefficients" });
        }
        let combine = |s: &[f64], theta: &mut [f64]| {
            for (i, t) in theta.iter_mut().enumerate() {
                *t = (0..k).map(|j| basis[i + j * d] * s[j]).sum();
            }
        };
        combine(coefficients, &mut policy.theta);
        policy.check()?;
        rollout(env, policy, stream, self.trajectories, &mut buffers.batch)?;
        let project = |v: &[f64], out: &mut Vec<f64>| {
            out.clear();
            out.extend((0..k).map(|j| (0..d).map(|i| basis[i + j * d] * v[i]).sum::<f64>()));
        };
        let projected = &mut buffers.projected;
        projected.spec.horizon = buffers.batch.spec.horizon;
        projected.spec.gamma = buffers.batch.spec.gamma;
        projected.trajectories.resize_with(buffers.batch.len(), || buffers.batch.trajectories[0].clone());
        for (p, t) in projected.trajectories.iter_mut().zip(&buffers.batch.trajectories) {
            project(&t.score_sum, &mut p.score_sum);
            project(&t.discounted_score_sum, &mut p.discounted_score_sum);
            p.feature_outer.clone_from(&t.feature_outer);
            p.discounted_return = t.discounted_return;
            p.average_reward = t.average_reward;
            p.steps = t.steps;
            p.terminated = t.terminated;
        }
        // The projected scores have k entries, so the estimate is in the coefficients.
        let estimate = self.estimator.estimate(projected)?;
        let delta = self.step.step(&estimate)?;
        for (s, ds) in coefficients.iter_mut().zip(&delta) {
            *s += ds;
        }
        combine(coefficients, &mut policy.theta);
        Ok(Iteration {
            average_reward: buffers.batch.mean_average_reward(),
            step_norm: delta.iter().map(|v| v * v).sum::<f64>().sqrt(),
        })
    }
}

/// The paper's performance measure: the mean over `episodes` episodes of the average reward
/// `R(τ)`, with the (stochastic) policy, from its own random stream.
///
/// # Errors
/// [`Error::Dimension`](crate::Error) if the policy does not fit the environment.
pub fn evaluate<Env: Environment + ?Sized, F: FeatureMap>(
    env: &Env,
    policy: &LinearGaussianPolicy<F>,
    stream: Stream,
    episodes: usize,
    horizon: usize,
) -> Result<f64> {
    Ok(evaluate_detailed(env, policy, stream, episodes, horizon)?.average_reward)
}

/// The paper's performance and how many episodes stayed in the domain, from one set of
/// evaluation episodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluation {
    /// The mean over episodes of the average reward `R(τ)`, as [`evaluate`] returns it.
    pub average_reward: f64,
    /// The fraction of episodes that reached the horizon without leaving the domain.
    pub in_bounds: f64,
}

/// [`evaluate`] together with the fraction of episodes that stayed in bounds, from the same
/// episodes.
///
/// # Errors
/// As [`evaluate`].
pub fn evaluate_detailed<Env: Environment + ?Sized, F: FeatureMap>(
    env: &Env,
    policy: &LinearGaussianPolicy<F>,
    stream: Stream,
    episodes: usize,
    horizon: usize,
) -> Result<Evaluation> {
    let mut batch = Batch::new(episodes, horizon, 1.0).with_summaries(Summaries::Rewards);
    rollout(env, policy, stream, episodes, &mut batch)?;
    Ok(Evaluation { average_reward: batch.mean_average_reward(), in_bounds: batch.in_bounds_fraction() })
}

/// The result of a line search.
#[derive(Debug, Clone, PartialEq)]
pub struct LineSearch {
    /// The best step rule found.
    pub best: StepRule,
    /// Each candidate with its final evaluated performance (`NaN`-free: failed candidates score
    /// `−∞`).
    pub scores: Vec<(StepRule, f64)>,
}

/// The paper's procedure for the step size: for each candidate step rule, run `iterations`
/// iterations of `learner` (which the paper ran with 10 trajectories of 150 steps) from
/// `initial` and score the final policy by [`evaluate`] over `episodes` episodes; return the
/// best. Every candidate sees the same random streams.
pub fn line_search<E: Estimator + Clone, Env: Environment + ?Sized, F: FeatureMap>(
    learner: &PolicyGradient<E>,
    env: &Env,
    initial: &LinearGaussianPolicy<F>,
    candidates: &[StepRule],
    iterations: usize,
    episodes: usize,
    seed: u64,
) -> LineSearch {
    let mut scores = Vec::with_capacity(candidates.len());
    for &rule in candidates {
        let pg = PolicyGradient { step: rule, ..learner.clone() };
        let mut policy = initial.clone();
        let mut batch = pg.batch();
        let mut ok = true;
        for k in 0..iterations {
            if pg
                .iterate(env, &mut policy, Stream { seed, task: 0, iteration: k as u64 }, &mut batch)
                .is_err()
            {
                ok = false;
                break;
            }
        }
        let score = if ok {
            evaluate(env, &policy, Stream { seed, task: 1, iteration: u64::MAX }, episodes, learner.horizon)
                .unwrap_or(f64::NEG_INFINITY)
        } else {
            f64::NEG_INFINITY
        };
        scores.push((rule, score));
    }
    let best = scores.iter().max_by(|a, b| a.1.total_cmp(&b.1)).map_or(candidates[0], |s| s.0);
    LineSearch { best, scores }
}
