//! Standard policy gradients: the loop of rollouts, estimates and steps, evaluation, and the
//! paper's line search over step sizes.

use dynamics::Environment;

use crate::error::Result;
use crate::estimator::Estimator;
use crate::policy::LinearGaussianPolicy;
use crate::rollout::{Batch, Stream, rollout};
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

impl<E: Estimator> PolicyGradient<E> {
    /// A batch buffer sized for this learner.
    pub fn batch(&self) -> Batch {
        Batch::new(self.trajectories, self.horizon, self.gamma)
    }

    /// One iteration: roll out, estimate, step `policy` in place.
    ///
    /// # Errors
    /// The estimator's or step rule's [`crate::Error`]; the policy is unchanged then.
    pub fn iterate<Env: Environment + ?Sized>(
        &self,
        env: &Env,
        policy: &mut LinearGaussianPolicy,
        stream: Stream,
        batch: &mut Batch,
    ) -> Result<Iteration> {
        policy.check()?;
        rollout(env, policy, stream, self.trajectories, batch);
        let estimate = self.estimator.estimate(batch, policy)?;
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

/// The paper's performance measure: the mean over `episodes` episodes of the average reward
/// `R(τ)`, with the (stochastic) policy, from its own random stream.
pub fn evaluate<Env: Environment + ?Sized>(
    env: &Env,
    policy: &LinearGaussianPolicy,
    stream: Stream,
    episodes: usize,
    horizon: usize,
) -> f64 {
    let mut batch = Batch::new(episodes, horizon, 1.0);
    rollout(env, policy, stream, episodes, &mut batch);
    batch.mean_average_reward()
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
pub fn line_search<E: Estimator + Clone, Env: Environment + ?Sized>(
    learner: &PolicyGradient<E>,
    env: &Env,
    initial: &LinearGaussianPolicy,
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
        } else {
            f64::NEG_INFINITY
        };
        scores.push((rule, score));
    }
    let best = scores.iter().max_by(|a, b| a.1.total_cmp(&b.1)).map_or(candidates[0], |s| s.0);
    LineSearch { best, scores }
}
