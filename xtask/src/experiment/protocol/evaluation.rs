//! A curve: eNAC on every task from its start, measured every `every` iterations; a function
//! of its inputs alone.

use anyhow::Context;
use dynamics::AnyTask;
use policy_gradient::{Stream, evaluate_detailed};
use rayon::prelude::*;
use records::derive_seed;
use serde::Serialize;

use super::super::config::{BaseSection, Experiment};
use super::learning::combine;
use super::tasks::template;
use super::{EVALUATION, Start, TRAINING, Tick};

/// Everything the evaluation of one curve reads, and nothing else: [`evaluate_tasks`] sees the
/// experiment only through it, so two curves with equal inputs are the same curve, bit for bit,
/// and [`CurveInputs::key`] names it. A study computes such a curve once for all its variants
/// (see [`run_shard`](super::run_shard)'s `shared`).
#[derive(Debug, Clone, Serialize)]
pub struct CurveInputs<'a> {
    /// eNAC iterations per task.
    iterations: usize,
    /// Trajectories per iteration.
    trajectories: usize,
    /// Horizon of the iterations' trajectories and of the evaluation episodes.
    horizon: usize,
    /// Episodes per measurement.
    episodes: usize,
    /// Measure every this many iterations.
    every: usize,
    /// The base learner's settings.
    base: &'a BaseSection,
    /// The policy's exploration.
    sigma: &'a [f64],
    /// The tasks.
    tasks: &'a [AnyTask],
    /// Where eNAC starts on each task, and in which space it runs.
    starts: &'a Start,
    /// The seed whose training and evaluation streams the curve uses.
    seed: u64,
    /// Measurements from the closed form (`lq`), not Monte Carlo; left out of the key when false.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    exact: bool,
}

impl<'a> CurveInputs<'a> {
    /// The inputs of the curve of `experiment` from `starts` on `tasks`, with the streams of `seed`.
    pub fn new(experiment: &'a Experiment, tasks: &'a [AnyTask], starts: &'a Start, seed: u64) -> Self {
        let ev = &experiment.evaluation;
        Self {
            iterations: ev.iterations,
            trajectories: ev.trajectories,
            horizon: ev.horizon,
            episodes: ev.episodes,
            every: ev.every,
            base: &experiment.base,
            sigma: &experiment.policy.sigma,
            tasks,
            starts,
            seed,
            exact: ev.exact,
        }
    }

    /// FNV-1a of the inputs as JSON (every float by its shortest round-trip text, so distinct
    /// values give distinct text).
    pub fn key(&self) -> u64 {
        records::fnv1a(serde_json::to_string(self).expect("the inputs serialize").as_bytes())
    }
}

/// A curve's `(iteration, performance)` points and the share of episodes in bounds at each,
/// as means over tasks and per task.
pub(crate) struct CurvePoints {
    pub(crate) points: Vec<(usize, f64)>,
    pub(crate) in_bounds: Vec<f64>,
    pub(crate) by_task: Vec<Vec<f64>>,
    pub(crate) by_task_in_bounds: Vec<Vec<f64>>,
}

/// eNAC on every task from its start, measuring the mean over tasks of the average reward and
/// of the fraction of episodes in bounds every `every` iterations. All curves of a seed share
/// the same random streams, so they differ only by their starts (and the space eNAC runs in).
pub(crate) fn evaluate_curve(
    inputs: &CurveInputs<'_>,
    known: &[Known],
    tick: Tick<'_>,
) -> anyhow::Result<CurvePoints> {
    let tasks = inputs.tasks;
    let (checkpoints, per_task) = evaluate_tasks_knowing(inputs, known, tick)?;
    let mean = |f: &dyn Fn(&policy_gradient::Evaluation) -> f64, i: usize| {
        per_task.iter().map(|v| f(&v[i])).sum::<f64>() / tasks.len() as f64
    };
    let points =
        checkpoints.iter().enumerate().map(|(i, &it)| (it, mean(&|e| e.average_reward, i))).collect();
    let in_bounds = (0..checkpoints.len()).map(|i| mean(&|e| e.in_bounds, i)).collect();
    let by_task = per_task.iter().map(|v| v.iter().map(|e| e.average_reward).collect()).collect();
    let by_task_in_bounds = per_task.iter().map(|v| v.iter().map(|e| e.in_bounds).collect()).collect();
    Ok(CurvePoints { points, in_bounds, by_task, by_task_in_bounds })
}

/// One task's evaluations at every checkpoint, when they are already known.
pub(crate) type Known = Option<Vec<policy_gradient::Evaluation>>;

/// The per-task values behind [`evaluate_curve`]: the checkpoint iterations and, for each
/// task, its evaluation at each of them.
pub fn evaluate_tasks(
    inputs: &CurveInputs<'_>,
    tick: Tick<'_>,
) -> anyhow::Result<(Vec<usize>, Vec<Vec<policy_gradient::Evaluation>>)> {
    evaluate_tasks_knowing(inputs, &vec![None; inputs.tasks.len()], tick)
}

/// [`evaluate_tasks`], taking task `t`'s values from `known[t]` where they are given (eNAC on
/// a task depends only on its start and its own streams, so a task that starts where it does
/// in another curve of the seed has that curve's values, bit for bit).
pub(crate) fn evaluate_tasks_knowing(
    inputs: &CurveInputs<'_>,
    known: &[Known],
    tick: Tick<'_>,
) -> anyhow::Result<(Vec<usize>, Vec<Vec<policy_gradient::Evaluation>>)> {
    let &CurveInputs {
        iterations,
        trajectories,
        horizon,
        episodes,
        every,
        base,
        sigma,
        tasks,
        starts,
        seed,
        exact,
    } = inputs;
    assert_eq!(known.len(), tasks.len(), "one entry of `known` per task");
    let base = base.learner(trajectories, horizon);
    let template = template(sigma, &tasks[0])?;
    let checkpoints: Vec<usize> = (0..=iterations).filter(|i| i % every == 0 || *i == iterations).collect();
    let per_task: Vec<Vec<policy_gradient::Evaluation>> = tasks
        .par_iter()
        .enumerate()
        .map(|(t, task)| -> anyhow::Result<Vec<policy_gradient::Evaluation>> {
            if let Some(values) = &known[t] {
                tick();
                return Ok(values.clone());
            }
            let mut policy = template.clone();
            // In coefficient space: the basis and this task's coefficients.
            let mut coefficients = match starts {
                Start::Parameters(theta) => {
                    policy.theta.clone_from(&theta[t]);
                    None
                }
                Start::Coefficients { basis, coefficients } => {
                    let s = coefficients[t].clone();
                    policy.theta = combine(basis, &s, policy.theta.len());
                    Some((basis.as_slice(), s))
                }
            };
            let mut batch = base.batch();
            let mut buffers = base.coefficient_batch();
            let mut values = Vec::with_capacity(checkpoints.len());
            for it in 0..=iterations {
                if checkpoints.contains(&it) {
                    let stream = Stream {
                        seed: derive_seed(seed, EVALUATION, it as u64),
                        task: t as u64,
                        iteration: 0,
                    };
                    values.push(match (exact, task) {
                        (true, AnyTask::Lq(lq)) => policy_gradient::Evaluation {
                            average_reward: lq.expected_average_reward_of(
                                &policy.theta,
                                &policy.sigma,
                                horizon,
                            ),
                            in_bounds: 1.0,
                        },
                        _ => evaluate_detailed(task, &policy, stream, episodes, horizon)
                            .with_context(|| format!("evaluating task {t}"))?,
                    });
                }
                if it < iterations {
                    let stream =
                        Stream { seed: derive_seed(seed, TRAINING, 0), task: t as u64, iteration: it as u64 };
                    match &mut coefficients {
                        None => base.iterate(task, &mut policy, stream, &mut batch).map(|_| ()),
                        Some((basis, s)) => base
                            .iterate_coefficients(task, &mut policy, basis, s, stream, &mut buffers)
                            .map(|_| ()),
                    }
                    .with_context(|| format!("task {t}, iteration {it}"))?;
                }
            }
            tick();
            Ok(values)
        })
        .collect::<anyhow::Result<_>>()?;
    Ok((checkpoints, per_task))
}
