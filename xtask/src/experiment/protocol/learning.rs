//! The science of a seed's learning phase, as functions of their inputs: the training of
//! `alpha = "trained"`, the session schedule, the loop (paper Algorithm 1 over the session
//! order, [`learn`]), its snapshots of the basis, and the controls' own α(t) and random basis.
//! No file, claim or progress bar is here: `checkpoints` runs the phase as a unit.

use records::derive_seed;

use anyhow::Context;
use dynamics::AnyTask;
use pgella::{Learner, fit_coefficients};
use policy_gradient::{AnyEstimator, LinearGaussianPolicy, PolicyGradient, StepRule, Stream};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::super::config::{AlphaKind, Experiment, SpaceKind, ValidExperiment};
use super::super::diagnostics::Diagnostics;
use super::tasks::{random_basis, session_order, template};
use super::{PRETRAINING, Start, Tick, UnitTime};
use pgella::FirstVisit;

/// `θ = L s` for a basis `L` (`d × k`, column-major) and coefficients `s`, summed in the
/// learner's order (the same bits as `Learner::policy`).
pub(crate) fn combine(basis: &[f64], s: &[f64], d: usize) -> Vec<f64> {
    (0..d).map(|i| (0..s.len()).map(|j| basis[i + j * d] * s[j]).sum()).collect()
}

/// A basis and every task's coefficients on it (`None`: the task was not observed yet).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BasisSnapshot {
    /// The fraction of tasks observed when it was taken (1 for the random basis).
    pub fraction: f64,
    /// `L`, `d × k`, column-major.
    pub basis: Vec<f64>,
    /// `s(t)` per task.
    pub coefficients: Vec<Option<Vec<f64>>>,
}

impl BasisSnapshot {
    fn k(&self) -> usize {
        self.coefficients.iter().flatten().next().map_or(0, Vec::len)
    }

    /// `θ(t) = L s(t)` per task, and `initial[t]` for a task not observed.
    pub fn parameters(&self, initial: &[Vec<f64>]) -> Vec<Vec<f64>> {
        let d = initial.first().map_or(0, Vec::len);
        self.coefficients
            .iter()
            .zip(initial)
            .map(|(s, init)| match s {
                Some(s) => combine(&self.basis, s, d),
                None => init.clone(),
            })
            .collect()
    }

    /// The start of eNAC in this basis's coefficients: `s(t)`, or `s = 0` for a task not
    /// observed (the paper's "the recent L with a zero initialization of s(t)").
    fn coefficient_start(&self) -> Start {
        let k = self.k();
        Start::Coefficients {
            basis: self.basis.clone(),
            coefficients: self
                .coefficients
                .iter()
                .map(|s| s.clone().unwrap_or_else(|| vec![0.0; k]))
                .collect(),
        }
    }

    pub(crate) fn start(&self, space: SpaceKind, initial: &[Vec<f64>]) -> Start {
        match space {
            SpaceKind::Parameters => Start::Parameters(self.parameters(initial)),
            SpaceKind::Coefficients => self.coefficient_start(),
        }
    }
}

/// The learning phase's result: the basis and coefficients at each fraction, what the final
/// learner holds of each task, and the random basis of the control.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Snapshots {
    /// One per fraction, in the experiment's order.
    pub bases: Vec<BasisSnapshot>,
    /// `α(t)` of every task as the final learner holds it.
    pub own_alpha: Vec<Vec<f64>>,
    /// The random basis `L_r` with each task's `s_r(t)` fitted to its `α(t)`, `Γ(t)`.
    pub random: BasisSnapshot,
    /// Learning sessions.
    pub sessions: usize,
    /// Trajectories the learning phase sampled, the training of `alpha = "trained"` included.
    pub trajectories: u64,
    pub(crate) time: UnitTime,
    /// What explains the verdicts: per task `Γ(t)`, `ĝ(t)`, `J(α(t))` and `α(t)`'s noise.
    /// Absent from state written before diagnostics existed; [`run_shard`](super::run_shard) then computes the
    /// learning phase again, checks it gives the saved result, and adds them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diagnostics: Option<Diagnostics>,
}

impl Snapshots {
    /// Whether two learning phases learned the same (their diagnostics and times aside).
    pub(crate) fn same_learning(&self, other: &Self) -> bool {
        self.bases == other.bases
            && self.own_alpha == other.own_alpha
            && self.random == other.random
            && self.sessions == other.sessions
            && self.trajectories == other.trajectories
    }
}

/// Each task's trained policy and training rate (`alpha = "trained"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Pretraining {
    pub(crate) policies: Vec<Vec<f64>>,
    pub(crate) rates: Vec<f64>,
    pub(crate) trajectories: u64,
    pub(crate) seconds: f64,
}

/// `alpha = "trained"`, as the first author's code does it: for every task and every candidate
/// rate, `training_iterations` eNAC iterations with that fixed step from the task's default
/// initial policy `initial[t]` (every rate on the same random streams); the task keeps the rate
/// with the best mean sampled reward over the iterations, and the policy that rate reached.
/// `tick` is called once per task trained. Returns the policies, the rates and the trajectories
/// sampled.
pub(crate) fn train_policies(
    experiment: &ValidExperiment,
    tasks: &[AnyTask],
    initial: &[Vec<f64>],
    seed: u64,
    tick: Tick<'_>,
) -> anyhow::Result<(Vec<Vec<f64>>, Vec<f64>, u64)> {
    let learning = &experiment.learning;
    let template = template(&experiment.policy.sigma, &tasks[0])?;
    let trained: Vec<(Vec<f64>, f64)> = tasks
        .par_iter()
        .enumerate()
        .map(|(t, task)| -> anyhow::Result<(Vec<f64>, f64)> {
            let mut best: Option<(f64, Vec<f64>, f64)> = None;
            for &rate in &learning.training_rates {
                let pg = training_learner(experiment, rate);
                let mut policy = template.clone();
                policy.theta.clone_from(&initial[t]);
                let mut batch = pg.batch();
                let mut total = 0.0;
                let mut failed = false;
                for it in 0..learning.training_iterations {
                    let stream = Stream {
                        seed: derive_seed(seed, PRETRAINING, 0),
                        task: t as u64,
                        iteration: it as u64,
                    };
                    match pg.iterate(task, &mut policy, stream, &mut batch) {
                        Ok(iteration) => total += iteration.average_reward,
                        Err(_) => {
                            failed = true;
                            break;
                        }
                    }
                }
                let score = total / learning.training_iterations as f64;
                if !failed && best.as_ref().is_none_or(|b| score > b.0) {
                    best = Some((score, policy.theta, rate));
                }
            }
            tick();
            let (_, theta, rate) =
                best.with_context(|| format!("task {t}: training failed at every rate"))?;
            Ok((theta, rate))
        })
        .collect::<anyhow::Result<_>>()?;
    let (policies, rates) = trained.into_iter().unzip();
    let trajectories = (tasks.len()
        * learning.training_rates.len()
        * learning.training_iterations
        * learning.training_trajectories) as u64;
    Ok((policies, rates, trajectories))
}

/// The base learner of `alpha = "trained"`'s training at `rate`.
pub(crate) fn training_learner(experiment: &Experiment, rate: f64) -> PolicyGradient<AnyEstimator> {
    let learning = &experiment.learning;
    let step = match learning.training_max_step {
        None => StepRule::Fixed { size: rate },
        Some(max_norm) => StepRule::FixedClipped { size: rate, max_norm },
    };
    PolicyGradient {
        step,
        ..experiment.base.learner(learning.training_trajectories, learning.training_horizon)
    }
}

/// The basis, and every task's coefficients, as the learner holds them now: the `s(t)` of each
/// task's last session, or with `refit` (`evaluation.refit_s`) `s(t)` fitted again to its
/// `α(t)`, `Γ(t)` against this basis, by the learner's own lasso.
pub(crate) fn snapshot(
    learner: &Learner,
    fraction: f64,
    tasks: usize,
    refit: bool,
) -> anyhow::Result<BasisSnapshot> {
    let basis = linalg_kron::column_major(learner.basis());
    let mu = learner.config().get().mu;
    let options = learner.config().get().lasso_options();
    let d = learner.dim();
    let coefficients = (0..tasks)
        .map(|t| {
            let Some(state) = learner.task(&format!("task{t}")) else { return Ok(None) };
            if !refit {
                return Ok(Some(state.coefficients.clone()));
            }
            fit_coefficients(
                learner.basis(),
                &state.alpha,
                faer::MatRef::from_column_major_slice(&state.hessian, d, d),
                mu,
                Some(&state.coefficients),
                &options,
            )
            .map(Some)
            .with_context(|| format!("refitting task {t}'s s(t) against the basis (evaluation.refit_s)"))
        })
        .collect::<anyhow::Result<_>>()?;
    Ok(BasisSnapshot { fraction, basis, coefficients })
}

/// What the learning loop tells whoever runs it, after each session: the runner saves the
/// learner there (its checkpoints) and reports progress. The loop itself writes no file.
pub(crate) trait Observer {
    /// Session `done` (counted from 1) has updated `learner`; `bases` are the snapshots taken
    /// so far.
    fn session_done(
        &mut self,
        learner: &mut Learner,
        done: usize,
        bases: &[BasisSnapshot],
    ) -> anyhow::Result<()>;
}

/// A learning phase's sessions: per task its base learner and the policy its first visit
/// samples with (where the first visit is given), the session order, and when each fraction's
/// snapshot is taken.
pub(crate) struct Schedule<'a> {
    pub(crate) tasks: &'a [AnyTask],
    pub(crate) base: Vec<PolicyGradient<AnyEstimator>>,
    pub(crate) first_visit: Option<&'a [Vec<f64>]>,
    pub(crate) template: LinearGaussianPolicy,
    pub(crate) order: Vec<usize>,
    /// `(fraction, tasks observed)`: a fraction is taken when that many tasks have been
    /// observed, or, for all of them, at the end of the last pass.
    pub(crate) thresholds: Vec<(f64, usize)>,
    pub(crate) refit: bool,
}

/// Paper Algorithm 1 over the session order, from session `start` on (a resumed learner has
/// done the ones before): each session samples its task, steps the base learner to `α(t)`,
/// takes `Γ(t)` and updates the basis; each fraction's snapshot is taken when it is reached,
/// into `bases`.
pub(crate) fn learn(
    schedule: &Schedule<'_>,
    learner: &mut Learner,
    start: usize,
    bases: &mut Vec<BasisSnapshot>,
    observer: &mut dyn Observer,
) -> anyhow::Result<()> {
    let (tasks, order) = (schedule.tasks, &schedule.order);
    for done in start + 1..=order.len() {
        let t = order[done - 1];
        let init = schedule.first_visit.map(|policies| policies[t].as_slice());
        learner
            .session(&format!("task{t}"), &tasks[t], &schedule.base[t], &schedule.template, init)
            .with_context(|| format!("learning session {}", done - 1))?;
        let observed = learner.task_count();
        for &(fraction, needed) in &schedule.thresholds {
            let reached = if needed == tasks.len() { done == order.len() } else { observed >= needed };
            if reached && !bases.iter().any(|b| b.fraction == fraction) {
                bases.push(snapshot(learner, fraction, tasks.len(), schedule.refit)?);
            }
        }
        observer.session_done(learner, done, bases)?;
    }
    Ok(())
}

/// The schedule of a seed's learning phase: the sessions' base learners (a fraction of each
/// task's training rate with `alpha = "trained"`), the first visits, the order, the fractions.
pub(crate) fn schedule<'a>(
    experiment: &ValidExperiment,
    tasks: &'a [AnyTask],
    initial: &'a [Vec<f64>],
    seed: u64,
    pretraining: Option<&'a Pretraining>,
) -> anyhow::Result<Schedule<'a>> {
    let learning = &experiment.learning;
    let base = experiment.base.learner(learning.trajectories, learning.horizon);
    let visit_base: Vec<PolicyGradient<AnyEstimator>> = match pretraining {
        None => vec![base; tasks.len()],
        Some(p) => p
            .rates
            .iter()
            .map(|rate| PolicyGradient {
                step: match learning.training_max_step {
                    None => StepRule::Fixed { size: learning.visit_rate * rate },
                    // A session's step is a fraction of a training step, and so is its limit.
                    Some(max) => StepRule::FixedClipped {
                        size: learning.visit_rate * rate,
                        max_norm: learning.visit_rate * max,
                    },
                },
                ..base.clone()
            })
            .collect(),
    };
    let first_policies: &[Vec<f64>] = pretraining.map_or(initial, |p| &p.policies);
    let given = learning.alpha == AlphaKind::Trained || experiment.pgella.first_visit == FirstVisit::Initial;
    // A fraction of all tasks is taken at the end of the phase (after every pass); the others
    // when their share of tasks has first been observed.
    let thresholds = experiment
        .evaluation
        .fractions
        .iter()
        .map(|&f| (f, ((f * tasks.len() as f64).ceil() as usize).clamp(1, tasks.len())))
        .collect();
    Ok(Schedule {
        tasks,
        base: visit_base,
        first_visit: given.then_some(first_policies),
        template: template(&experiment.policy.sigma, &tasks[0])?,
        order: session_order(tasks.len(), seed, learning.passes),
        thresholds,
        refit: experiment.evaluation.refit_s,
    })
}

/// The controls from the final learner: each task's own `α(t)`, and a random basis of the same
/// `k` with each task's `s_r(t)` fitted to the same `α(t)`, `Γ(t)`.
pub(crate) fn controls(
    learner: &Learner,
    tasks: usize,
    k: usize,
    mu: f64,
    seed: u64,
) -> anyhow::Result<(Vec<Vec<f64>>, BasisSnapshot)> {
    let d = learner.dim();
    let basis_r = random_basis(d, k, seed);
    let mut own_alpha = Vec::with_capacity(tasks);
    let mut coefficients_r = Vec::with_capacity(tasks);
    for t in 0..tasks {
        let state = learner.task(&format!("task{t}")).context("every task is observed by the end")?;
        own_alpha.push(state.alpha.clone());
        let s = fit_coefficients(
            faer::MatRef::from_column_major_slice(&basis_r, d, k),
            &state.alpha,
            faer::MatRef::from_column_major_slice(&state.hessian, d, d),
            mu,
            None,
            &learner.config().get().lasso_options(),
        )
        .with_context(|| format!("fitting task {t} to the random basis"))?;
        coefficients_r.push(Some(s));
    }
    Ok((own_alpha, BasisSnapshot { fraction: 1.0, basis: basis_r, coefficients: coefficients_r }))
}
