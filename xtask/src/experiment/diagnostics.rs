//! What explains a verdict (SPEC.md §6, "Diagnostics"): measured at the end of each seed's
//! learning phase, from the final learner, and saved with it.
//!
//! Per task `t`, with `α = α(t)` and `Γ = Γ(t)` as the final learner holds them:
//! - `Γ(t)` itself;
//! - `ĝ(t)`, the gradient of the measured objective `J` (the average reward per step, with the
//!   worst reward after leaving, as the curves measure it) at `α(t)`: REINFORCE with the
//!   optimal baseline on each trajectory's average reward, over [`GRADIENT_BATCHES`] batches of
//!   `evaluation.episodes` episodes of `evaluation.horizon` steps, averaged;
//! - `J(α(t))`, on the stream of the curves' first measurement (so it equals `own_alpha`'s
//!   first value on that task, bit for bit);
//! - the **noise** of `α(t)`: how much `J` the spread of `α(t)` over repeated productions with
//!   other streams costs. [`REPEATS`] copies `α_r` are produced again (`alpha = "one_step"`: a
//!   further session from `α(t)`, as the next one would be; `alpha = "trained"`: the task's
//!   training again at its kept rate), all measured on one stream (common random numbers), and
//!   `noise = R/(R−1) · (J(ᾱ) − mean_r J(α_r))`. Under a quadratic `J` with Hessian `−H` this
//!   estimates `½ tr(H Cov α)` without bias, in reward units: the most that removing `α(t)`'s
//!   noise, and nothing else, could gain.
//!
//! From these and a basis, [`projection`] and [`first_order`] give `‖α − L s‖²_Γ` and
//! `ĝᵀ(L s − α)` per task (`learned.json`).

use anyhow::Context;
use dynamics::AnyTask;
use policy_gradient::{
    AnyEstimator, Batch, Estimator, Features, LinearGaussianPolicy, PolicyGradient, Reinforce, Stream,
    Summaries, evaluate_detailed, rollout,
};
use rayon::prelude::*;
use records::derive_seed;
use serde::{Deserialize, Serialize};

use super::config::ValidExperiment;
use super::progress::Progress;
use super::stats::Interval;

/// Repeated productions of `α(t)` per task (the noise estimate is unbiased for any number
/// of at least 2; its mean over a run's tasks and seeds is what the summary reports).
pub const REPEATS: usize = 4;
/// Batches of `evaluation.episodes` episodes at `α(t)` whose REINFORCE estimates `ĝ(t)` averages.
pub const GRADIENT_BATCHES: usize = 8;

/// One seed's diagnostics, per task in task order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Diagnostics {
    /// `Γ(t)`, `d × d` column-major.
    pub hessians: Vec<Vec<f64>>,
    /// `ĝ(t)` at `α(t)`, length `d`.
    pub gradients: Vec<Vec<f64>>,
    /// `J(α(t))`.
    pub values: Vec<f64>,
    /// The noise of `α(t)` in reward units; `None` when a repeat failed (diverged).
    pub noise: Vec<Option<f64>>,
}

/// How `α(t)` is produced again, per task.
pub enum Production<'a> {
    /// A further session from `α(t)`: `inner_steps` steps of the task's base learner.
    Session { base: &'a [PolicyGradient<AnyEstimator>], inner_steps: usize },
    /// The task's training again, from its initial policy at its kept rate.
    Training { learners: Vec<PolicyGradient<AnyEstimator>>, initial: &'a [Vec<f64>], iterations: usize },
}

/// The random streams of the diagnostics, under the seed's run seed (tags the protocol and the
/// few-shot command do not use).
const SESSIONS: u64 = 10;
const TRAINING: u64 = 11;
const GRADIENT: u64 = 12;

/// What [`measure`] reads of a seed besides the experiment.
pub struct Inputs<'a> {
    pub experiment: &'a ValidExperiment,
    pub tasks: &'a [AnyTask],
    /// The seed's run seed.
    pub seed: u64,
    /// The policy's features and exploration.
    pub template: &'a LinearGaussianPolicy<Features>,
    /// `α(t)` and `Γ(t)` per task.
    pub alpha: &'a [Vec<f64>],
    pub hessians: Vec<Vec<f64>>,
    /// The stream seed of the curves' first measurement.
    pub measurement: u64,
    pub progress: &'a Progress,
}

/// Measures every task's diagnostics (in parallel over tasks; the same bits on any thread count).
pub fn measure(inputs: Inputs<'_>, production: &Production<'_>) -> anyhow::Result<Diagnostics> {
    let per_task: Vec<(Vec<f64>, f64, Option<f64>)> = inputs
        .tasks
        .par_iter()
        .enumerate()
        .map(|(t, task)| {
            let result = task_diagnostics(&inputs, production, t, task);
            inputs.progress.advance(1);
            result
        })
        .collect::<anyhow::Result<_>>()?;
    let mut diagnostics = Diagnostics {
        hessians: inputs.hessians,
        gradients: Vec::new(),
        values: Vec::new(),
        noise: Vec::new(),
    };
    for (gradient, value, noise) in per_task {
        diagnostics.gradients.push(gradient);
        diagnostics.values.push(value);
        diagnostics.noise.push(noise);
    }
    Ok(diagnostics)
}

fn task_diagnostics(
    inputs: &Inputs<'_>,
    production: &Production<'_>,
    t: usize,
    task: &AnyTask,
) -> anyhow::Result<(Vec<f64>, f64, Option<f64>)> {
    let ev = &inputs.experiment.evaluation;
    let alpha = &inputs.alpha[t];
    let with = |theta: &[f64]| {
        let mut policy = inputs.template.clone();
        policy.theta = theta.to_vec();
        policy
    };
    let measure = |theta: &[f64]| -> anyhow::Result<f64> {
        let policy = with(theta);
        Ok(match (ev.exact, task) {
            (true, AnyTask::Lq(lq)) => {
                lq.expected_average_reward_of(&policy.theta, &policy.sigma, ev.horizon)
            }
            _ => {
                let stream = Stream { seed: inputs.measurement, task: t as u64, iteration: 0 };
                evaluate_detailed(task, &policy, stream, ev.episodes, ev.horizon)?.average_reward
            }
        })
    };
    let batches = gradient_batches(inputs, task, t, &with(alpha))?;
    let gradient = mean(&batches);
    let value = measure(alpha)?;
    let repeats: Option<Vec<Vec<f64>>> =
        (0..REPEATS).map(|r| produce(inputs, production, t, task, r)).collect();
    let noise = match repeats {
        None => None,
        Some(repeats) => {
            let values: Vec<f64> = repeats.iter().map(|a| measure(a)).collect::<anyhow::Result<_>>()?;
            Some(noise_loss(measure(&mean(&repeats))?, &values))
        }
    };
    Ok((gradient, value, noise.filter(|n| n.is_finite())))
}

/// The [`GRADIENT_BATCHES`] estimates of `ĝ(t)` at `policy`: REINFORCE on each trajectory's
/// average reward (the measured `J`), not on its discounted return (the objective the base
/// learner climbs), from batches of `evaluation.episodes` episodes of `evaluation.horizon` steps.
pub fn gradient_batches(
    inputs: &Inputs<'_>,
    task: &AnyTask,
    t: usize,
    policy: &LinearGaussianPolicy<Features>,
) -> anyhow::Result<Vec<Vec<f64>>> {
    let ev = &inputs.experiment.evaluation;
    let mut batch = Batch::new(ev.episodes, ev.horizon, 1.0).with_summaries(Summaries::Scores);
    (0..GRADIENT_BATCHES)
        .map(|r| {
            let stream =
                Stream { seed: derive_seed(inputs.seed, GRADIENT, 0), task: t as u64, iteration: r as u64 };
            rollout(task, policy, stream, ev.episodes, &mut batch).with_context(|| format!("task {t}: ĝ"))?;
            for trajectory in &mut batch.trajectories {
                trajectory.discounted_return = trajectory.average_reward;
            }
            Ok(Reinforce.estimate(&batch).with_context(|| format!("task {t}: ĝ"))?.direction)
        })
        .collect()
}

/// `α_r`, the `r`-th production of task `t`'s `α(t)` again; `None` if it failed (diverged).
fn produce(
    inputs: &Inputs<'_>,
    production: &Production<'_>,
    t: usize,
    task: &AnyTask,
    r: usize,
) -> Option<Vec<f64>> {
    let mut policy = inputs.template.clone();
    match production {
        Production::Session { base, inner_steps } => {
            let base = &base[t];
            policy.theta.clone_from(&inputs.alpha[t]);
            let mut batch = base.batch();
            for step in 0..*inner_steps {
                let stream = Stream {
                    seed: derive_seed(inputs.seed, SESSIONS, 0),
                    task: t as u64,
                    iteration: (r * inner_steps + step) as u64,
                };
                base.iterate(task, &mut policy, stream, &mut batch).ok()?;
            }
        }
        Production::Training { learners, initial, iterations } => {
            policy.theta.clone_from(&initial[t]);
            let pg = &learners[t];
            let mut batch = pg.batch();
            for it in 0..*iterations {
                let stream = Stream {
                    seed: derive_seed(inputs.seed, TRAINING, r as u64),
                    task: t as u64,
                    iteration: it as u64,
                };
                pg.iterate(task, &mut policy, stream, &mut batch).ok()?;
            }
        }
    }
    policy.theta.iter().all(|v| v.is_finite()).then_some(policy.theta)
}

/// The mean of equal-length vectors.
fn mean(vectors: &[Vec<f64>]) -> Vec<f64> {
    let n = vectors.len() as f64;
    (0..vectors[0].len()).map(|i| vectors.iter().map(|v| v[i]).sum::<f64>() / n).collect()
}

/// `R/(R−1) · (J(ᾱ) − mean_r J(α_r))` from `J(ᾱ)` and the `R` values `J(α_r)`: under a
/// quadratic `J` the unbiased estimate of `½ tr(H Cov α)` (the mean of `J(α_r)` falls short of
/// `J(E α)` by it, and `J(ᾱ)` keeps `1/R` of it).
pub fn noise_loss(at_mean: f64, values: &[f64]) -> f64 {
    let r = values.len() as f64;
    r / (r - 1.0) * (at_mean - values.iter().sum::<f64>() / r)
}

/// `‖α − θ‖²_Γ = (α − θ)ᵀ Γ (α − θ)`, `Γ` column-major `d × d`: what PG-ELLA's fit of `s(t)`
/// weighs the projection `θ = L s(t)` of `α(t)` by.
pub fn projection(alpha: &[f64], gamma: &[f64], theta: &[f64]) -> f64 {
    let d = alpha.len();
    let e: Vec<f64> = alpha.iter().zip(theta).map(|(a, b)| a - b).collect();
    (0..d).map(|c| e[c] * (0..d).map(|r| gamma[r + c * d] * e[r]).sum::<f64>()).sum()
}

/// `ĝᵀ(θ − α)`: the first-order change of `J` from `α(t)` to `θ = L s(t)`, which the paper's
/// second-order approximation drops (it takes `α(t)` to be an optimum, where `ĝ = 0`).
pub fn first_order(gradient: &[f64], alpha: &[f64], theta: &[f64]) -> f64 {
    gradient.iter().zip(theta.iter().zip(alpha)).map(|(g, (b, a))| g * (b - a)).sum()
}

/// One seed's inputs to [`summarize`]: its diagnostics, `α(t)`, the reference `α(t)`'s gap is
/// measured from per task, and the starts `θ(t)` of the transfer curve and of the random basis.
pub struct SeedInputs<'a> {
    pub diagnostics: &'a Diagnostics,
    pub alpha: &'a [Vec<f64>],
    /// Per task, `J` at its optimum where it has a closed form (`lq` with `evaluation.exact`),
    /// or standard eNAC's final value.
    pub reference: Vec<f64>,
    pub transfer_start: Vec<Vec<f64>>,
    pub random_start: Vec<Vec<f64>>,
}

/// A run's diagnostics (`summary.json`'s `diagnostics`): each a mean over tasks per seed, then
/// the mean and 95% interval over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    /// The noise of `α(t)` (over the tasks whose repeats all ran).
    pub alpha_noise: Interval,
    /// The reference minus `J(α(t))`: `α(t)`'s distance to the optimum (`lq`, exact) or to
    /// the best the protocol's budget of standard eNAC reaches (a lower bound on that distance;
    /// negative where `α(t)` is better than that end).
    pub gap: Interval,
    /// What `gap` is measured from: `optimum` or `enac_end`.
    pub gap_reference: &'static str,
    /// Per seed, `alpha_noise`'s mean over `gap`'s: the share of the gap that removing
    /// `α(t)`'s noise could close at most (meaningful where the gap is positive).
    pub noise_share: Interval,
    /// `‖α(t) − θ(t)‖²_Γ(t)` and `ĝ(t)ᵀ(θ(t) − α(t))` for the transfer curve's start `θ(t)`.
    pub projection: Interval,
    pub first_order: Interval,
    /// The same for the random basis's start.
    pub random_projection: Interval,
    pub random_first_order: Interval,
    /// Tasks (over all seeds) whose noise is missing because a repeat diverged.
    pub tasks_without_noise: usize,
}

/// The run's [`RunSummary`] over its seeds.
pub fn summarize(seeds: &[SeedInputs<'_>], gap_reference: &'static str) -> RunSummary {
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let per_seed =
        |f: &dyn Fn(&SeedInputs<'_>) -> f64| Interval::of(&seeds.iter().map(f).collect::<Vec<_>>());
    let noise = |s: &SeedInputs<'_>| mean(&s.diagnostics.noise.iter().flatten().copied().collect::<Vec<_>>());
    let gap = |s: &SeedInputs<'_>| {
        mean(&s.reference.iter().zip(&s.diagnostics.values).map(|(e, v)| e - v).collect::<Vec<_>>())
    };
    let over_tasks = |s: &SeedInputs<'_>,
                      starts: &[Vec<f64>],
                      f: fn(&Diagnostics, usize, &[f64], &[f64]) -> f64| {
        mean(&(0..s.alpha.len()).map(|t| f(s.diagnostics, t, &s.alpha[t], &starts[t])).collect::<Vec<_>>())
    };
    let quad: fn(&Diagnostics, usize, &[f64], &[f64]) -> f64 =
        |d, t, a, th| projection(a, &d.hessians[t], th);
    let linear: fn(&Diagnostics, usize, &[f64], &[f64]) -> f64 =
        |d, t, a, th| first_order(&d.gradients[t], a, th);
    RunSummary {
        alpha_noise: per_seed(&noise),
        gap: per_seed(&gap),
        gap_reference,
        noise_share: per_seed(&|s| noise(s) / gap(s)),
        projection: per_seed(&|s| over_tasks(s, &s.transfer_start, quad)),
        first_order: per_seed(&|s| over_tasks(s, &s.transfer_start, linear)),
        random_projection: per_seed(&|s| over_tasks(s, &s.random_start, quad)),
        random_first_order: per_seed(&|s| over_tasks(s, &s.random_start, linear)),
        tasks_without_noise: seeds
            .iter()
            .map(|s| s.diagnostics.noise.iter().filter(|n| n.is_none()).count())
            .sum(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    #[test]
    fn projection_and_first_order_are_the_quadratic_and_linear_forms() {
        // Γ = [[2, 1], [1, 3]] (column-major the same), α − θ = (1, −2).
        let gamma = [2.0, 1.0, 1.0, 3.0];
        let (alpha, theta) = ([1.0, 0.0], [0.0, 2.0]);
        // (1, −2) Γ (1, −2)ᵀ = 2 − 2 − 2 + 12 = 10.
        assert_eq!(projection(&alpha, &gamma, &theta), 10.0);
        // ĝ = (3, 0.5): ĝᵀ(θ − α) = −3 + 1 = −2.
        assert_eq!(first_order(&[3.0, 0.5], &alpha, &theta), -2.0);
    }

    /// On `J(θ) = −½ (θ − θ*)ᵀ H (θ − θ*)` with `α_r ~ N(m, C)`, the noise estimate averages
    /// to `½ tr(H C)` (here 0.5 · (2 · 0.09 + 0.5 · 0.04) = 0.1), whatever the distance of `m`
    /// to `θ*`: 4000 draws of 8 repeats hold its mean within 4 standard errors.
    #[test]
    fn the_noise_estimate_is_half_the_trace_of_h_times_the_covariance_and_ignores_the_distance() {
        let h = [2.0, 0.5];
        let sd = [0.3, 0.2];
        let optimum = [1.0, -1.0];
        let j = |x: &[f64]| -0.5 * (0..2).map(|i| h[i] * (x[i] - optimum[i]).powi(2)).sum::<f64>();
        let expected = 0.5 * (h[0] * sd[0] * sd[0] + h[1] * sd[1] * sd[1]);
        for m in [[1.0, -1.0], [4.0, 3.0]] {
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            let estimates: Vec<f64> = (0..4000)
                .map(|_| {
                    let draws: Vec<Vec<f64>> = (0..REPEATS)
                        .map(|_| {
                            (0..2)
                                .map(|i| {
                                    m[i] + sd[i] * Distribution::<f64>::sample(&StandardNormal, &mut rng)
                                })
                                .collect()
                        })
                        .collect();
                    let values: Vec<f64> = draws.iter().map(|a| j(a)).collect();
                    noise_loss(j(&mean(&draws)), &values)
                })
                .collect();
            let n = estimates.len() as f64;
            let avg = estimates.iter().sum::<f64>() / n;
            let se = (estimates.iter().map(|e| (e - avg).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt();
            assert!((avg - expected).abs() < 4.0 * se, "m = {m:?}: {avg} against {expected} (se {se})");
        }
    }
}
