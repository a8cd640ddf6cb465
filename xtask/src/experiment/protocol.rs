//! The protocol of the paper's experiments (Sec. 7.1.1 and 7.2; SPEC.md §5), resumable unit by
//! unit: each seed's learning phase and each (seed, curve) evaluation is a unit whose result is
//! saved under `DIR/state/`; the learning phase also checkpoints the learner as it goes.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use dynamics::lqr::dlqr;
use dynamics::{AnyTask, Domain, Environment, discretize};
use faer::Mat;
use pgella::{Learner, fit_coefficients};
use policy_gradient::{
    AnyEstimator, Features, LinearGaussianPolicy, PolicyGradient, StepRule, Stream, evaluate_detailed,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::claim::{self, Shard};
use super::config::{
    AlphaKind, BaseSection, Experiment, FirstVisitKind, InitialPolicy, SpaceKind, ValidExperiment,
    fraction_names,
};
use super::diagnostics::{self, Diagnostics, Production};
use super::progress::Progress;
use super::state::{self, load, save};

pub use policy_gradient::derive_seed as mix;

/// The random streams of a run, each `mix(seed, TAG, index)`: each seed index's own base seed
/// (from the experiment's), and under it the task draws, the session order, the learner, the
/// evaluation curves' training and evaluation streams, the pre-training and the random basis.
const SEEDS: u64 = 0;
const TASK_DRAWS: u64 = 1;
const SESSION_ORDER: u64 = 2;
const LEARNING: u64 = 3;
const TRAINING: u64 = 4;
const EVALUATION: u64 = 5;
const PRETRAINING: u64 = 6;
const RANDOM_BASIS: u64 = 7;

/// The control curve of eNAC from each task's own `α(t)`.
pub const OWN_ALPHA: &str = "own_alpha";
/// The control curve of eNAC from a random basis of the same `k`.
pub const RANDOM_BASIS_CURVE: &str = "random_basis";

/// One curve of one seed: performance (mean over tasks of the average reward) at iterations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Curve {
    /// `pg`, `pgella_<percent>`, `own_alpha` or `random_basis`.
    pub name: String,
    /// Seed index.
    pub seed: usize,
    /// `(iteration, performance)`.
    pub points: Vec<(usize, f64)>,
    /// At each point, the mean over tasks of the fraction of evaluation episodes that reached
    /// the horizon in bounds.
    pub in_bounds: Vec<f64>,
    /// Per task, its average reward at each point.
    pub by_task: Vec<Vec<f64>>,
    /// Per task, its fraction of evaluation episodes in bounds at each point.
    pub by_task_in_bounds: Vec<Vec<f64>>,
}

/// The curve names, in order: standard eNAC, PG-ELLA per fraction, then the controls.
pub fn curve_names(experiment: &Experiment) -> Vec<String> {
    let mut names = vec!["pg".to_string()];
    names.extend(fraction_names(&experiment.evaluation.fractions));
    if experiment.evaluation.controls {
        names.push(OWN_ALPHA.to_string());
        names.push(RANDOM_BASIS_CURVE.to_string());
    }
    names
}

/// The policy template of a task: features `[x − g, 1]`, the exploration `sigma`, `θ = 0`.
pub(crate) fn template(sigma: &[f64], task: &AnyTask) -> anyhow::Result<LinearGaussianPolicy> {
    Ok(LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, task.state_dim(), sigma.to_vec())?)
}

/// The default initial policy of a task: zero, or the LQR `a = −K(x − g)` on the exact
/// zero-order-hold discretization of the task's linearization about its goal (the quadrotor's
/// hover; a linear system's own matrices).
pub fn initial_policy(experiment: &Experiment, task: &AnyTask) -> anyhow::Result<Vec<f64>> {
    let (p, m) = (task.state_dim(), task.action_dim());
    let n = p + 1;
    let mut theta = vec![0.0; n * m];
    if experiment.policy.initial == InitialPolicy::Lqr {
        let domain = task.domain();
        let (a, b) = task
            .linearization()
            .with_context(|| format!("`{domain}` has no linearization for an LQR initial policy"))?;
        let (ad, bd) = discretize(&a, &b, task.dt())
            .with_context(|| format!("discretizing `{domain}`'s linearization"))?;
        let q = Mat::from_fn(p, p, |i, j| if i == j { experiment.policy.lqr_q[i] } else { 0.0 });
        let r = Mat::from_fn(m, m, |i, j| if i == j { experiment.policy.lqr_r } else { 0.0 });
        let lqr = dlqr(&ad, &bd, &q, &r).with_context(|| format!("computing `{domain}`'s LQR"))?;
        for j in 0..m {
            for i in 0..p {
                theta[j * n + i] = -lqr.gain[(j, i)];
            }
        }
    }
    Ok(theta)
}

/// Where a curve's eNAC starts, and in which space it runs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Start {
    /// eNAC on `θ` from these parameters, one vector per task.
    Parameters(Vec<Vec<f64>>),
    /// eNAC on the coefficients `s` of a fixed basis (`d × k`, column-major), from these
    /// coefficients, one vector per task.
    Coefficients { basis: Vec<f64>, coefficients: Vec<Vec<f64>> },
}

/// `θ = L s` for a basis `L` (`d × k`, column-major) and coefficients `s`, summed in the
/// learner's order (the same bits as `Learner::policy`).
fn combine(basis: &[f64], s: &[f64], d: usize) -> Vec<f64> {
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

    fn start(&self, space: SpaceKind, initial: &[Vec<f64>]) -> Start {
        match space {
            SpaceKind::Parameters => Start::Parameters(self.parameters(initial)),
            SpaceKind::Coefficients => self.coefficient_start(),
        }
    }
}

/// The wall time a unit of the protocol took to compute, and on how many worker threads. A unit
/// interrupted and resumed adds up the time of each invocation that worked on it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UnitTime {
    pub seconds: f64,
    pub threads: usize,
}

/// The wall time of a whole protocol: the sum of its units' times, over however many
/// invocations computed them (so a resumed run reports its full cost, not the last part's).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Timing {
    /// Summed wall time of the units that recorded it.
    pub seconds: f64,
    /// The distinct thread counts the units ran on, ascending.
    pub threads: Vec<usize>,
    /// The summed wall time of each seed's units, by seed index.
    pub per_seed: Vec<f64>,
}

impl Timing {
    fn add(&mut self, seed_index: usize, time: UnitTime) {
        if self.per_seed.len() <= seed_index {
            self.per_seed.resize(seed_index + 1, 0.0);
        }
        self.seconds += time.seconds;
        self.per_seed[seed_index] += time.seconds;
        if let Err(at) = self.threads.binary_search(&time.threads) {
            self.threads.insert(at, time.threads);
        }
    }
}

/// Every curve of every seed, and what computing them cost.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub curves: Vec<Curve>,
    pub timing: Timing,
    /// Each seed's learning phase.
    pub learning: Vec<LearningSummary>,
    /// What each seed learned: its run seed, every task's initial policy, and the snapshots.
    pub learned: Vec<Learned>,
}

/// What one seed's learning phase left: the bases and coefficients per fraction, each task's
/// `α(t)`, the random basis of the control, and the tasks' initial policies (the start of a
/// task not observed).
#[derive(Debug, Clone)]
pub struct Learned {
    /// The seed the seed's tasks and streams derive from.
    pub seed: u64,
    /// `θ` of the default initial policy, per task.
    pub initial: Vec<Vec<f64>>,
    /// The tasks.
    pub tasks: Vec<AnyTask>,
    pub snapshots: Snapshots,
}

/// What one seed's learning phase did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearningSummary {
    /// Learning sessions.
    pub sessions: usize,
    /// Trajectories sampled, the training of `alpha = "trained"` included.
    pub trajectories: u64,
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
    time: UnitTime,
    /// What explains the verdicts: per task `Γ(t)`, `ĝ(t)`, `J(α(t))` and `α(t)`'s noise.
    /// Absent from state written before diagnostics existed; [`run_shard`] then computes the
    /// learning phase again, checks it gives the saved result, and adds them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diagnostics: Option<Diagnostics>,
}

impl Snapshots {
    /// Whether two learning phases learned the same (their diagnostics and times aside).
    fn same_learning(&self, other: &Self) -> bool {
        self.bases == other.bases
            && self.own_alpha == other.own_alpha
            && self.random == other.random
            && self.sessions == other.sessions
            && self.trajectories == other.trajectories
    }
}

/// Each task's trained policy and training rate (`alpha = "trained"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Pretraining {
    policies: Vec<Vec<f64>>,
    rates: Vec<f64>,
    trajectories: u64,
    seconds: f64,
}

/// Progress of a learning phase, saved beside the learner's checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct LearningProgress {
    done: usize,
    /// CRC-32 of the learner's checkpoint written with this progress.
    checkpoint_crc32: u32,
    bases: Vec<BasisSnapshot>,
    /// Wall time spent on the sessions done so far.
    seconds: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct SavedCurve {
    curve: Curve,
    time: UnitTime,
}

fn unit_time(seconds: f64) -> UnitTime {
    UnitTime { seconds, threads: rayon::current_num_threads() }
}

/// Runs the whole protocol and returns every curve of every seed.
#[cfg(test)]
pub fn run(
    experiment: &ValidExperiment,
    out: &Path,
    resume: bool,
    progress: &Progress,
) -> anyhow::Result<Outcome> {
    let outcome = run_shard(experiment, out, resume, None, None, progress)?;
    Ok(outcome.expect("a run without shards computes every unit"))
}

/// One seed's tasks, initial policies and learning phase.
struct SeedRun {
    seed: u64,
    tasks: Vec<AnyTask>,
    initial: Vec<Vec<f64>>,
    snapshots: Snapshots,
}

/// Runs shard `shard` of the protocol (every unit if `None`). Units are numbered seed by seed,
/// curve by curve (`u = seed · curves + curve`); each is computed under its claim
/// (`state/locks/`), so that shards running at once into one directory, on one machine or
/// many, never compute the same unit twice; each seed's learning phase is computed by the
/// first shard that needs it while the others wait for it. A shard implies `resume` and
/// returns `None`; without a shard, the units other processes hold are waited for, and every
/// curve is returned.
///
/// With `shared` (a study's folder of shared curves), a curve whose [`CurveInputs`] equal those
/// of a curve already there is taken from it instead of computed (with that curve's recorded
/// time, so the run still reports what it costs alone), and a curve computed is added to it:
/// standard eNAC's curve, for one, is the same in every variant that changes only the learning
/// phase.
pub fn run_shard(
    experiment: &ValidExperiment,
    out: &Path,
    resume: bool,
    shard: Option<Shard>,
    shared: Option<&Path>,
    progress: &Progress,
) -> anyhow::Result<Option<Outcome>> {
    let state = out.join("state");
    if resume && std::fs::read_dir(&state).map_or(true, |mut d| d.next().is_none()) {
        progress
            .log(&format!("--resume: no saved state in {}, starting from the beginning", state.display()));
    }
    let resume = resume || shard.is_some();
    if !resume {
        let earlier = std::fs::read_dir(&state).map_or(0, |d| {
            d.filter_map(Result::ok).filter(|e| e.path().extension().is_some_and(|x| x == "json")).count()
        });
        if earlier > 0 {
            bail!(
                "{} holds {earlier} saved units of an earlier run; pass --resume to continue it (the same configuration and seed), or remove {} or choose another --out to start again",
                state.display(),
                state.display()
            );
        }
    }
    std::fs::create_dir_all(&state).with_context(|| format!("creating {}", state.display()))?;
    let locks = claim::lock_dir(&state)?;
    let shared = match shared {
        Some(dir) => {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            Some((dir.to_path_buf(), claim::lock_dir(dir)?))
        }
        None => None,
    };
    let fingerprint = fingerprint(experiment);
    let names = curve_names(experiment);
    let mut seeds: Vec<Option<SeedRun>> = Vec::with_capacity(experiment.seeds);
    let mut units: Vec<Option<SavedCurve>> = vec![None; experiment.seeds * names.len()];
    let unit_path = |seed_index: usize, name: &str| state.join(format!("seed{seed_index}-{name}.json"));
    let evaluate = |run: &SeedRun, seed_index: usize, index: usize, wait: bool| {
        let name = &names[index];
        let path = unit_path(seed_index, name);
        let lock = locks.join(format!("seed{seed_index}-{name}.lock"));
        claim::exclusive(
            &lock,
            wait,
            || load::<SavedCurve>(&path, resume, fingerprint),
            || {
                let space = experiment.evaluation.space;
                let starts = match name.as_str() {
                    "pg" => Start::Parameters(run.initial.clone()),
                    OWN_ALPHA => Start::Parameters(run.snapshots.own_alpha.clone()),
                    RANDOM_BASIS_CURVE => run.snapshots.random.start(space, &run.initial),
                    _ => run.snapshots.bases[index - 1].start(space, &run.initial),
                };
                let inputs = CurveInputs::new(experiment, &run.tasks, &starts, run.seed);
                let what = format!("seed {} of {}: evaluating {name}", seed_index + 1, experiment.seeds);
                let compute = || -> anyhow::Result<SavedCurve> {
                    // The tasks that start where standard eNAC does (in θ, from the same
                    // parameters: a task not yet observed when a basis was taken) have eNAC's
                    // values, if its unit is done.
                    let pg = match &starts {
                        Start::Parameters(theta) if name != "pg" => {
                            load::<SavedCurve>(&unit_path(seed_index, "pg"), true, fingerprint)?
                                .map(|pg| (theta, pg.curve))
                        }
                        _ => None,
                    };
                    let known: Vec<Known> = match pg {
                        Some((theta, pg)) => (0..run.tasks.len())
                            .map(|t| {
                                same_bits(&theta[t], &run.initial[t]).then(|| {
                                    (pg.by_task[t].iter().zip(&pg.by_task_in_bounds[t]))
                                        .map(|(&average_reward, &in_bounds)| policy_gradient::Evaluation {
                                            average_reward,
                                            in_bounds,
                                        })
                                        .collect()
                                })
                            })
                            .collect(),
                        None => vec![None; run.tasks.len()],
                    };
                    let reused = known.iter().flatten().count();
                    if reused > 0 {
                        progress.log(&format!(
                            "{what}: {reused} of {} tasks start where standard eNAC does, and take its values",
                            run.tasks.len()
                        ));
                    }
                    progress.phase(&what, experiment.tasks as u64);
                    let clock = Instant::now();
                    let CurvePoints { points, in_bounds, by_task, by_task_in_bounds } =
                        evaluate_curve(&inputs, &known, progress)?;
                    Ok(SavedCurve {
                        curve: Curve {
                            name: name.clone(),
                            seed: seed_index,
                            points,
                            in_bounds,
                            by_task,
                            by_task_in_bounds,
                        },
                        time: unit_time(clock.elapsed().as_secs_f64()),
                    })
                };
                let saved = match &shared {
                    None => compute()?,
                    Some((dir, shared_locks)) => {
                        // Under the inputs' own claim, so that no two variants compute it.
                        let key = inputs.key();
                        let file = dir.join(format!("{key:016x}.json"));
                        let mut computed = false;
                        let found = claim::exclusive(
                            &shared_locks.join(format!("{key:016x}.lock")),
                            true,
                            || load::<SavedCurve>(&file, true, key),
                            || {
                                let saved = compute()?;
                                save(&file, key, &saved)?;
                                computed = true;
                                Ok(saved)
                            },
                        )?
                        .expect("waited for");
                        if !computed {
                            progress.log(&format!(
                                "{what}: its inputs equal a curve already computed for another variant ({}), reused",
                                file.display()
                            ));
                        }
                        // The name and seed index are this unit's; the values and the time the
                        // curve took are the shared one's.
                        SavedCurve {
                            curve: Curve { name: name.clone(), seed: seed_index, ..found.curve },
                            time: found.time,
                        }
                    }
                };
                save(&path, fingerprint, &saved)?;
                Ok(saved)
            },
        )
    };
    for seed_index in 0..experiment.seeds {
        let mine: Vec<usize> = (0..names.len())
            .filter(|&c| shard.is_none_or(|s| s.owns(seed_index * names.len() + c)))
            .collect();
        if mine.is_empty() {
            seeds.push(None);
            continue;
        }
        let (seed, tasks, initial) = seed_tasks(experiment, seed_index)?;
        let prefix = state.join(format!("seed{seed_index}-learning"));
        let done = with_suffix(&prefix, ".json");
        let phase = Phase {
            experiment,
            tasks: &tasks,
            initial: &initial,
            seed,
            prefix,
            fingerprint,
            resume,
            progress,
        };
        let snapshots = claim::exclusive(
            &locks.join(format!("seed{seed_index}-learning.lock")),
            true,
            // A saved phase without diagnostics is not done: `learning_phase` adds them.
            || Ok(load::<Snapshots>(&done, resume, fingerprint)?.filter(|s| s.diagnostics.is_some())),
            || learning_phase(&phase),
        )?
        .expect("waited for");
        let run = SeedRun { seed, tasks, initial, snapshots };
        for index in mine {
            units[seed_index * names.len() + index] = evaluate(&run, seed_index, index, false)?;
        }
        seeds.push(Some(run));
    }
    if shard.is_some() {
        return Ok(None);
    }
    // Units another process holds: wait for them (or take them over if it is gone).
    for (unit, slot) in units.iter_mut().enumerate() {
        if slot.is_none() {
            let (seed_index, index) = (unit / names.len(), unit % names.len());
            let run = seeds[seed_index].as_ref().expect("a run without shards prepares every seed");
            progress.log(&format!("waiting for seed{seed_index}-{}, held by another process", names[index]));
            *slot = evaluate(run, seed_index, index, true)?;
        }
    }
    let mut curves = Vec::new();
    let mut timing = Timing::default();
    let mut learning = Vec::new();
    let mut learned = Vec::new();
    for (seed_index, run) in seeds.iter().enumerate() {
        let run = run.as_ref().expect("a run without shards prepares every seed");
        learned.push(Learned {
            seed: run.seed,
            initial: run.initial.clone(),
            tasks: run.tasks.clone(),
            snapshots: run.snapshots.clone(),
        });
        timing.add(seed_index, run.snapshots.time);
        learning.push(LearningSummary {
            sessions: run.snapshots.sessions,
            trajectories: run.snapshots.trajectories,
        });
        for saved in &units[seed_index * names.len()..(seed_index + 1) * names.len()] {
            let saved = saved.as_ref().expect("waited for");
            timing.add(seed_index, saved.time);
            curves.push(saved.curve.clone());
        }
    }
    Ok(Some(Outcome { curves, timing, learning, learned }))
}

/// Whether two parameter vectors are equal bit for bit (so `-0.0` and `0.0` differ).
fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// The fingerprint of an experiment: its every key, the base seed included. Every state file
/// of a run records it, and only files of the same fingerprint are resumed from.
pub fn fingerprint(experiment: &Experiment) -> u64 {
    let text = serde_json::to_string(experiment).expect("the experiment serializes");
    pgella::fnv1a(text.as_bytes())
}

/// The session order: `passes` rounds, each drawing tasks uniformly with repetition until every
/// task has had a session in it (round 0 is the paper's whole learning phase).
fn session_order(tasks: usize, seed: u64, passes: usize) -> Vec<usize> {
    use rand::RngExt;
    let mut order = Vec::new();
    for pass in 0..passes {
        let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, SESSION_ORDER, pass as u64));
        let mut seen = vec![false; tasks];
        let mut count = 0;
        while count < tasks {
            let t = rng.random_range(0..tasks);
            if !seen[t] {
                seen[t] = true;
                count += 1;
            }
            order.push(t);
        }
    }
    order
}

/// A random basis of `k` columns for `d` parameters: each column an independent standard
/// normal vector scaled to unit length (uniform on the sphere, like the learner's own
/// reinitialized columns), seeded by the run seed.
pub fn random_basis(d: usize, k: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, RANDOM_BASIS, 0));
    let mut basis = Vec::with_capacity(d * k);
    for _ in 0..k {
        let column: Vec<f64> = (0..d).map(|_| StandardNormal.sample(&mut rng)).collect();
        let norm = column.iter().map(|v| v * v).sum::<f64>().sqrt().max(f64::MIN_POSITIVE);
        basis.extend(column.iter().map(|v| v / norm));
    }
    basis
}

/// The setup shared by a seed's learning phase: the experiment, the tasks and their default
/// initial policies, the seed, and where its state lives.
struct Phase<'a> {
    experiment: &'a ValidExperiment,
    tasks: &'a [AnyTask],
    initial: &'a [Vec<f64>],
    seed: u64,
    prefix: PathBuf,
    fingerprint: u64,
    resume: bool,
    progress: &'a Progress,
}

/// `alpha = "trained"`, as the first author's code does it: for every task and every candidate
/// rate, `training_iterations` eNAC iterations with that fixed step from the task's default
/// initial policy (every rate on the same random streams); the task keeps the rate with the
/// best mean sampled reward over the iterations, and the policy that rate reached.
fn pretrain(phase: &Phase<'_>) -> anyhow::Result<Pretraining> {
    let path = with_suffix(&phase.prefix, "-pretraining.json");
    if let Some(p) = load::<Pretraining>(&path, phase.resume, phase.fingerprint)? {
        return Ok(p);
    }
    let experiment = phase.experiment;
    let learning = &experiment.learning;
    let clock = Instant::now();
    let template = template(&experiment.policy.sigma, &phase.tasks[0])?;
    phase.progress.phase("training every task's policy (alpha = trained)", phase.tasks.len() as u64);
    let trained: Vec<(Vec<f64>, f64)> = phase
        .tasks
        .par_iter()
        .enumerate()
        .map(|(t, task)| -> anyhow::Result<(Vec<f64>, f64)> {
            let mut best: Option<(f64, Vec<f64>, f64)> = None;
            for &rate in &learning.training_rates {
                let pg = training_learner(experiment, rate);
                let mut policy = template.clone();
                policy.theta.clone_from(&phase.initial[t]);
                let mut batch = pg.batch();
                let mut total = 0.0;
                let mut failed = false;
                for it in 0..learning.training_iterations {
                    let stream = Stream {
                        seed: mix(phase.seed, PRETRAINING, 0),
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
            phase.progress.advance(1);
            let (_, theta, rate) =
                best.with_context(|| format!("task {t}: training failed at every rate"))?;
            Ok((theta, rate))
        })
        .collect::<anyhow::Result<_>>()?;
    let (policies, rates) = trained.into_iter().unzip();
    let trajectories = (phase.tasks.len()
        * learning.training_rates.len()
        * learning.training_iterations
        * learning.training_trajectories) as u64;
    let result = Pretraining { policies, rates, trajectories, seconds: clock.elapsed().as_secs_f64() };
    save(&path, phase.fingerprint, &result)?;
    Ok(result)
}

/// The base learner of `alpha = "trained"`'s training at `rate`.
fn training_learner(experiment: &Experiment, rate: f64) -> PolicyGradient<AnyEstimator> {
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
fn snapshot(learner: &Learner, fraction: f64, tasks: usize, refit: bool) -> anyhow::Result<BasisSnapshot> {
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

/// A seed's learning phase, from its saved result if there is one. A saved result of state
/// written before diagnostics existed is computed again (from the saved pre-training, if any),
/// checked to be the same learning bit for bit, and saved with its diagnostics and its first
/// computation's time.
fn learning_phase(phase: &Phase<'_>) -> anyhow::Result<Snapshots> {
    let done_path = with_suffix(&phase.prefix, ".json");
    let earlier = load::<Snapshots>(&done_path, phase.resume, phase.fingerprint)?;
    if let Some(s) = earlier.as_ref().filter(|s| s.diagnostics.is_some()) {
        return Ok(s.clone());
    }
    if earlier.is_some() {
        phase.progress.log(&format!(
            "{}: saved before diagnostics existed; computing the learning phase again for them",
            done_path.display()
        ));
    }
    let mut snapshots = compute_learning_phase(phase)?;
    if let Some(earlier) = earlier {
        if !earlier.same_learning(&snapshots) {
            bail!(
                "{}: the learning phase computed again for its diagnostics differs from the saved one; the code no longer reproduces this run (remove the folder, or run it with the version that wrote it)",
                done_path.display()
            );
        }
        snapshots.time = earlier.time;
    }
    save(&done_path, phase.fingerprint, &snapshots)?;
    let _ = std::fs::remove_file(with_suffix(&phase.prefix, ".ckpt"));
    let _ = std::fs::remove_file(with_suffix(&phase.prefix, "-progress.json"));
    Ok(snapshots)
}

fn compute_learning_phase(phase: &Phase<'_>) -> anyhow::Result<Snapshots> {
    let (experiment, tasks, seed) = (phase.experiment, phase.tasks, phase.seed);
    let learning = &experiment.learning;
    let pretraining = match learning.alpha {
        AlphaKind::OneStep => None,
        AlphaKind::Trained => Some(pretrain(phase)?),
    };
    let config = experiment.pgella_config(mix(seed, LEARNING, 0))?;
    let base = experiment.base.learner(learning.trajectories, learning.horizon);
    // Per task: the base learner of its sessions and its first visit's sampling policy.
    let visit_base: Vec<PolicyGradient<AnyEstimator>> = match &pretraining {
        None => vec![base.clone(); tasks.len()],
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
    let first_policies: &[Vec<f64>] = pretraining.as_ref().map_or(phase.initial, |p| &p.policies);
    let template = template(&experiment.policy.sigma, &tasks[0])?;
    let order = session_order(tasks.len(), seed, learning.passes);
    // A fraction of all tasks is taken at the end of the phase (after every pass); the others
    // when their share of tasks has first been observed.
    let thresholds: Vec<(f64, usize)> = experiment
        .evaluation
        .fractions
        .iter()
        .map(|&f| (f, ((f * tasks.len() as f64).ceil() as usize).clamp(1, tasks.len())))
        .collect();

    let checkpoint = with_suffix(&phase.prefix, ".ckpt");
    let progress_path = with_suffix(&phase.prefix, "-progress.json");
    // The learner's checkpoint and the progress file are written one after the other; resume
    // from them only if they describe the same session (an interruption between the two
    // writes leaves them apart, and then the phase restarts, which gives the same result).
    let saved = match load::<LearningProgress>(&progress_path, phase.resume, phase.fingerprint)? {
        Some(p) if checkpoint.exists() => {
            if state::file_crc(&checkpoint)? != p.checkpoint_crc32 {
                bail!(
                    "{} is not the checkpoint {} was written with (copied from another run?); remove both or rerun without --resume",
                    checkpoint.display(),
                    progress_path.display()
                );
            }
            let learner = Learner::restore(&checkpoint)?;
            (usize::try_from(learner.sessions()).ok() == Some(p.done))
                .then_some((learner, p.done, p.bases, p.seconds))
        }
        _ => None,
    };
    let clock = Instant::now();
    let (mut learner, mut start, mut bases, earlier) = match saved {
        Some(s) => s,
        None => (Learner::new(config, experiment.dim())?, 0, Vec::new(), 0.0),
    };
    let seconds = || earlier + clock.elapsed().as_secs_f64();
    let progress = phase.progress;
    progress.phase(&format!("learning phase: {} sessions", order.len()), order.len() as u64);
    progress.advance(start as u64);
    while start < order.len() {
        let t = order[start];
        let key = format!("task{t}");
        let first_visit_is_given =
            learning.alpha == AlphaKind::Trained || learning.first_visit == FirstVisitKind::Initial;
        let init = first_visit_is_given.then_some(first_policies[t].as_slice());
        learner
            .session(&key, &tasks[t], &visit_base[t], &template, init)
            .with_context(|| format!("learning session {start}"))?;
        start += 1;
        let observed = learner.task_count();
        for &(fraction, needed) in &thresholds {
            let reached = if needed == tasks.len() { start == order.len() } else { observed >= needed };
            if reached && !bases.iter().any(|b: &BasisSnapshot| b.fraction == fraction) {
                bases.push(snapshot(&learner, fraction, tasks.len(), experiment.evaluation.refit_s)?);
            }
        }
        progress.advance(1);
        if start % 10 == 0 && start < order.len() {
            learner.checkpoint(&checkpoint)?;
            save(
                &progress_path,
                phase.fingerprint,
                &LearningProgress {
                    done: start,
                    checkpoint_crc32: state::file_crc(&checkpoint)?,
                    bases: bases.clone(),
                    seconds: seconds(),
                },
            )?;
        }
    }
    let mut ordered = Vec::new();
    for &f in &experiment.evaluation.fractions {
        let basis = bases.iter().find(|b| b.fraction == f).context("a fraction was never reached")?;
        ordered.push(basis.clone());
    }
    // The controls: each task's own α(t), and a random basis fitted to the same α(t), Γ(t).
    let d = experiment.dim();
    let k = learning.k;
    let mut own_alpha = Vec::with_capacity(tasks.len());
    let basis_r = random_basis(d, k, seed);
    let mut coefficients_r = Vec::with_capacity(tasks.len());
    for t in 0..tasks.len() {
        let state = learner.task(&format!("task{t}")).context("every task is observed by the end")?;
        own_alpha.push(state.alpha.clone());
        let s = fit_coefficients(
            faer::MatRef::from_column_major_slice(&basis_r, d, k),
            &state.alpha,
            faer::MatRef::from_column_major_slice(&state.hessian, d, d),
            learning.mu,
            None,
            &learner.config().get().lasso_options(),
        )
        .with_context(|| format!("fitting task {t} to the random basis"))?;
        coefficients_r.push(Some(s));
    }
    let trajectories = (order.len() * learning.inner_steps * learning.trajectories) as u64
        + pretraining.as_ref().map_or(0, |p| p.trajectories);
    progress.phase("diagnostics: Γ(t), ĝ(t) and the noise of α(t)", tasks.len() as u64);
    let production = match &pretraining {
        None => Production::Session { base: &visit_base, inner_steps: learning.inner_steps },
        Some(p) => Production::Training {
            learners: p.rates.iter().map(|&rate| training_learner(experiment, rate)).collect(),
            initial: phase.initial,
            iterations: learning.training_iterations,
        },
    };
    let hessians = (0..tasks.len())
        .map(|t| learner.task(&format!("task{t}")).map(|s| s.hessian.clone()))
        .collect::<Option<_>>()
        .context("every task is observed by the end")?;
    let inputs = diagnostics::Inputs {
        experiment,
        tasks,
        seed,
        template: &template,
        alpha: &own_alpha,
        hessians,
        measurement: mix(seed, EVALUATION, 0),
        progress,
    };
    let diagnostics = diagnostics::measure(inputs, &production)?;
    Ok(Snapshots {
        bases: ordered,
        own_alpha,
        random: BasisSnapshot { fraction: 1.0, basis: basis_r, coefficients: coefficients_r },
        sessions: order.len(),
        trajectories,
        time: unit_time(seconds() + pretraining.as_ref().map_or(0.0, |p| p.seconds)),
        diagnostics: Some(diagnostics),
    })
}

fn with_suffix(prefix: &Path, suffix: &str) -> PathBuf {
    let mut s = prefix.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

/// The tasks of seed `seed_index` and their default initial policies, as `run` draws them.
/// The seed task `index` of a seed with run seed `seed` is drawn with (from the ranges).
pub fn task_seed(seed: u64, index: usize) -> u64 {
    mix(seed, TASK_DRAWS, index as u64)
}

pub fn seed_tasks(
    experiment: &ValidExperiment,
    seed_index: usize,
) -> anyhow::Result<(u64, Vec<AnyTask>, Vec<Vec<f64>>)> {
    let seed = mix(experiment.seed, SEEDS, seed_index as u64);
    let tasks: Vec<AnyTask> = (0..experiment.tasks)
        .map(|i| experiment.ranges().sample_in_run(seed, task_seed(seed, i)))
        .collect::<Result<_, _>>()?;
    let initial = tasks.iter().map(|t| initial_policy(experiment, t)).collect::<anyhow::Result<_>>()?;
    Ok((seed, tasks, initial))
}

/// Everything the evaluation of one curve reads, and nothing else: [`evaluate_tasks`] sees the
/// experiment only through it, so two curves with equal inputs are the same curve, bit for bit,
/// and [`CurveInputs::key`] names it. A study computes such a curve once for all its variants
/// (see [`run_shard`]'s `shared`).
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
        pgella::fnv1a(serde_json::to_string(self).expect("the inputs serialize").as_bytes())
    }
}

/// A curve's `(iteration, performance)` points and the share of episodes in bounds at each,
/// as means over tasks and per task.
struct CurvePoints {
    points: Vec<(usize, f64)>,
    in_bounds: Vec<f64>,
    by_task: Vec<Vec<f64>>,
    by_task_in_bounds: Vec<Vec<f64>>,
}

/// eNAC on every task from its start, measuring the mean over tasks of the average reward and
/// of the fraction of episodes in bounds every `every` iterations. All curves of a seed share
/// the same random streams, so they differ only by their starts (and the space eNAC runs in).
fn evaluate_curve(
    inputs: &CurveInputs<'_>,
    known: &[Known],
    progress: &Progress,
) -> anyhow::Result<CurvePoints> {
    let tasks = inputs.tasks;
    let (checkpoints, per_task) = evaluate_tasks_knowing(inputs, known, progress)?;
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
type Known = Option<Vec<policy_gradient::Evaluation>>;

/// The per-task values behind [`evaluate_curve`]: the checkpoint iterations and, for each
/// task, its evaluation at each of them.
pub fn evaluate_tasks(
    inputs: &CurveInputs<'_>,
    progress: &Progress,
) -> anyhow::Result<(Vec<usize>, Vec<Vec<policy_gradient::Evaluation>>)> {
    evaluate_tasks_knowing(inputs, &vec![None; inputs.tasks.len()], progress)
}

/// [`evaluate_tasks`], taking task `t`'s values from `known[t]` where they are given (eNAC on
/// a task depends only on its start and its own streams, so a task that starts where it does
/// in another curve of the seed has that curve's values, bit for bit).
fn evaluate_tasks_knowing(
    inputs: &CurveInputs<'_>,
    known: &[Known],
    progress: &Progress,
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
                progress.advance(1);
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
                    let stream =
                        Stream { seed: mix(seed, EVALUATION, it as u64), task: t as u64, iteration: 0 };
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
                        Stream { seed: mix(seed, TRAINING, 0), task: t as u64, iteration: it as u64 };
                    match &mut coefficients {
                        None => base.iterate(task, &mut policy, stream, &mut batch).map(|_| ()),
                        Some((basis, s)) => base
                            .iterate_coefficients(task, &mut policy, basis, s, stream, &mut buffers)
                            .map(|_| ()),
                    }
                    .with_context(|| format!("task {t}, iteration {it}"))?;
                }
            }
            progress.advance(1);
            Ok(values)
        })
        .collect::<anyhow::Result<_>>()?;
    Ok((checkpoints, per_task))
}

/// The experiment file of a domain.
pub fn experiment_path(domain: Domain) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("experiments")
        .join(format!("{}.toml", domain.name()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quick_sm() -> ValidExperiment {
        ValidExperiment::load(&experiment_path(Domain::MassSpring)).expect("sm.toml loads").quick().unwrap()
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("pgella-protocol-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    /// `learned.json` holds the policies the curves started from, and `curves_by_task.csv`
    /// the per-task values whose means are `curves.csv`: evaluating the file's `θ(t)` of the
    /// 100% basis on the evaluation stream of iteration 0 gives the `pgella_100` value of that
    /// task at iteration 0, bit for bit, and each curve point is the mean of its tasks'.
    #[test]
    fn learned_json_holds_the_starting_policies_and_by_task_values_average_to_the_curves() {
        let experiment = quick_sm();
        let dir = scratch("learned");
        let outcome = run(&experiment, &dir, false, &Progress::new()).unwrap();
        super::super::outputs::write_learned(&dir, &experiment, &outcome.learned).unwrap();
        super::super::outputs::write_curves_by_task(&dir, &outcome.curves).unwrap();
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("learned.json")).unwrap()).unwrap();
        let (seed, tasks, _) = seed_tasks(&experiment, 0).unwrap();
        assert_eq!(json["seeds"][0]["seed"].as_u64(), Some(seed));
        let full = json["seeds"][0]["fractions"].as_array().unwrap().last().unwrap().clone();
        assert_eq!(full["fraction"].as_f64(), Some(1.0));
        let curve = outcome.curves.iter().find(|c| c.name == "pgella_100" && c.seed == 0).unwrap();
        for (t, task) in tasks.iter().enumerate() {
            let entry = &full["tasks"][t];
            assert_eq!(entry["observed"].as_bool(), Some(true));
            let theta: Vec<f64> = serde_json::from_value(entry["theta"].clone()).unwrap();
            let mut policy = template(&experiment.policy.sigma, task).unwrap();
            policy.theta = theta;
            let stream = Stream { seed: mix(seed, EVALUATION, 0), task: t as u64, iteration: 0 };
            let ev = &experiment.evaluation;
            let value = evaluate_detailed(task, &policy, stream, ev.episodes, ev.horizon).unwrap();
            assert_eq!(value.average_reward.to_bits(), curve.by_task[t][0].to_bits(), "task {t}");
        }
        for c in &outcome.curves {
            assert_eq!(c.by_task.len(), experiment.tasks);
            for (i, (_, v)) in c.points.iter().enumerate() {
                let mean = c.by_task.iter().map(|v| v[i]).sum::<f64>() / experiment.tasks as f64;
                assert_eq!(mean.to_bits(), v.to_bits(), "{} point {i}", c.name);
            }
        }
        let csv = std::fs::read_to_string(dir.join("curves_by_task.csv")).unwrap();
        let points: usize = outcome.curves.iter().map(|c| c.points.len()).sum();
        assert_eq!(csv.lines().count(), 1 + points * experiment.tasks);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The tasks of a curve that start where standard eNAC does take eNAC's values instead of
    /// being run again, and every curve is still what running each task from its start gives:
    /// each curve of a seed, recomputed here from the learned starts with nothing taken over,
    /// equals the run's bit for bit.
    #[test]
    fn tasks_that_start_where_enac_does_take_its_values_and_change_nothing() {
        let experiment = quick_sm();
        let dir = scratch("reused-tasks");
        let outcome = run(&experiment, &dir, false, &Progress::new()).unwrap();
        let learned = &outcome.learned[0];
        let (seed, tasks) = (learned.seed, &learned.tasks);
        let space = experiment.evaluation.space;
        let mut reused = 0;
        for curve in outcome.curves.iter().filter(|c| c.seed == 0) {
            let starts = match curve.name.as_str() {
                "pg" => Start::Parameters(learned.initial.clone()),
                OWN_ALPHA => Start::Parameters(learned.snapshots.own_alpha.clone()),
                RANDOM_BASIS_CURVE => learned.snapshots.random.start(space, &learned.initial),
                name => {
                    let names = fraction_names(&experiment.evaluation.fractions);
                    let snapshot = &learned.snapshots.bases[names.iter().position(|n| n == name).unwrap()];
                    let start = snapshot.start(space, &learned.initial);
                    if let Start::Parameters(theta) = &start {
                        reused +=
                            (0..tasks.len()).filter(|&t| same_bits(&theta[t], &learned.initial[t])).count();
                    }
                    start
                }
            };
            let (_, values) =
                evaluate_tasks(&CurveInputs::new(&experiment, tasks, &starts, seed), &Progress::new())
                    .unwrap();
            for (t, v) in values.iter().enumerate() {
                let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                let fresh: Vec<f64> = v.iter().map(|e| e.average_reward).collect();
                assert_eq!(bits(&fresh), bits(&curve.by_task[t]), "{} task {t}", curve.name);
                let fresh: Vec<f64> = v.iter().map(|e| e.in_bounds).collect();
                assert_eq!(bits(&fresh), bits(&curve.by_task_in_bounds[t]), "{} task {t}", curve.name);
            }
        }
        // The bases of 10, 30 and 50% of 6 tasks leave 5, 4 and 3 of them unobserved.
        assert!(reused >= 5, "{reused} tasks took eNAC's values");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The base learner is the config's: REINFORCE runs the same protocol with its own
    /// estimates (other curves than eNAC's on the same streams), its fingerprint differs from
    /// eNAC's, and an eNAC file's fingerprint is that of the file without the key.
    #[test]
    fn the_base_learner_is_chosen_in_the_config() {
        let enac = quick_sm();
        let text = std::fs::read_to_string(experiment_path(Domain::MassSpring)).unwrap();
        assert!(text.contains("estimator = \"enac\"\n"));
        let with = |line: &str| {
            let text = text.replacen("estimator = \"enac\"\n", line, 1);
            ValidExperiment::parse(&text).and_then(|e| e.quick())
        };
        let without = with("").unwrap();
        assert_eq!(*without, *enac);
        assert_eq!(fingerprint(&without), fingerprint(&enac));
        let reinforce = with("estimator = \"reinforce\"\n").unwrap();
        assert_eq!(reinforce.base.estimator(), AnyEstimator::Reinforce(policy_gradient::Reinforce));
        assert_ne!(fingerprint(&reinforce), fingerprint(&enac));
        let (dir_a, dir_b) = (scratch("enac"), scratch("reinforce"));
        let a = run(&enac, &dir_a, false, &Progress::new()).unwrap();
        let b = run(&reinforce, &dir_b, false, &Progress::new()).unwrap();
        let start =
            |o: &Outcome| o.curves.iter().find(|c| c.name == "pg" && c.seed == 0).unwrap().points.clone();
        // The same start (iteration 0, before any step), different learning after it.
        assert_eq!(start(&a)[0], start(&b)[0]);
        assert_ne!(start(&a)[1..], start(&b)[1..]);
        let summary = super::super::outputs::summarize(&reinforce, &b.curves, &b.learning);
        let report = super::super::outputs::report(&reinforce, &summary, &b.timing, true);
        assert!(report.contains("Standard REINFORCE") && !report.contains("eNAC"), "{report}");
        let message = format!("{:#}", with("estimator = \"npg\"\n").unwrap_err());
        assert!(message.contains("npg"), "{message}");
        let _ = (std::fs::remove_dir_all(dir_a), std::fs::remove_dir_all(dir_b));
    }

    /// The recorded seconds of the units in `dir/state` whose file names start with `prefix`.
    fn unit_seconds(dir: &Path, prefix: &str) -> f64 {
        std::fs::read_dir(dir.join("state"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with(prefix))
            .map(|p| {
                let text = std::fs::read_to_string(p).unwrap();
                let value: serde_json::Value =
                    serde_json::from_str(text.split_once('\n').unwrap().1).unwrap();
                value["time"]["seconds"].as_f64().unwrap()
            })
            .sum()
    }

    #[test]
    fn passes_repeat_the_round_and_the_first_round_is_the_papers() {
        let one = session_order(30, 7, 1);
        let three = session_order(30, 7, 3);
        assert_eq!(three[..one.len()], one[..]);
        // Three rounds, each ending at the session that completes it.
        let mut rounds = 0;
        let mut seen = [false; 30];
        for &t in &three {
            seen[t] = true;
            if seen.iter().all(|s| *s) {
                rounds += 1;
                seen = [false; 30];
            }
        }
        assert_eq!(rounds, 3);
        assert!(seen.iter().all(|s| !*s), "the order ends with a completed round");
    }

    #[test]
    fn trained_alpha_keeps_each_tasks_best_rate_and_the_policy_it_reached() {
        let mut experiment = quick_sm().into_inner();
        experiment.tasks = 2;
        experiment.learning.alpha = AlphaKind::Trained;
        experiment.learning.training_iterations = 4;
        experiment.learning.training_trajectories = 10;
        experiment.learning.training_rates = vec![0.01, 0.3, 30.0];
        let experiment = experiment.check().unwrap();
        let (seed, tasks, initial) = seed_tasks(&experiment, 0).unwrap();
        let dir = scratch("pretrain");
        let progress = Progress::new();
        let phase = Phase {
            experiment: &experiment,
            tasks: &tasks,
            initial: &initial,
            seed,
            prefix: dir.join("seed0-learning"),
            fingerprint: fingerprint(&experiment),
            resume: false,
            progress: &progress,
        };
        let trained = pretrain(&phase).unwrap();
        assert_eq!(trained.trajectories, 2 * 3 * 4 * 10);
        // Independently: every rate from the default policy on the same streams, scored by the
        // mean sampled reward over its iterations.
        for (t, task) in tasks.iter().enumerate() {
            let mut results = Vec::new();
            for &rate in &experiment.learning.training_rates {
                let pg = PolicyGradient {
                    estimator: experiment.base.estimator(),
                    step: StepRule::Fixed { size: rate },
                    trajectories: 10,
                    horizon: experiment.learning.training_horizon,
                    gamma: experiment.base.gamma,
                };
                let mut policy =
                    LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, 2, vec![1.0]).unwrap();
                let mut batch = pg.batch();
                let mut rewards = Vec::new();
                for it in 0..4 {
                    let stream = Stream { seed: mix(seed, PRETRAINING, 0), task: t as u64, iteration: it };
                    rewards.push(pg.iterate(task, &mut policy, stream, &mut batch).unwrap().average_reward);
                }
                results.push((rewards.iter().sum::<f64>() / 4.0, policy.theta, rate));
            }
            let best = results.iter().max_by(|a, b| a.0.total_cmp(&b.0)).unwrap();
            assert_eq!(trained.rates[t], best.2, "task {t}");
            assert_eq!(trained.policies[t], best.1, "task {t}");
        }
        // The learning phase then counts the training in its budget, and its first visits
        // start from the trained policies with one small fixed step.
        let snapshots = learning_phase(&phase).unwrap();
        assert_eq!(
            snapshots.trajectories,
            trained.trajectories + (snapshots.sessions * experiment.learning.trajectories) as u64
        );
        for t in 0..2 {
            let moved: f64 = snapshots.own_alpha[t]
                .iter()
                .zip(&trained.policies[t])
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt();
            assert!(moved > 0.0, "task {t} did not move from its trained policy");
        }
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn an_interrupted_run_resumes_to_the_same_curves_and_counts_all_its_time() {
        let experiment = quick_sm();
        let progress = Progress::new();
        let dir = scratch("resumed");
        let original = run(&experiment, &dir, false, &progress).unwrap();
        assert!(original.timing.seconds > 0.0);
        // Nothing is recomputed on a complete state, and the time reported is the original run's.
        let again = run(&experiment, &dir, true, &progress).unwrap();
        assert_eq!(again.timing, original.timing);

        // Interrupt after the first seed: drop the second seed's units, then resume.
        let dropped = unit_seconds(&dir, "seed1-");
        for entry in std::fs::read_dir(dir.join("state")).unwrap() {
            let path = entry.unwrap().path();
            if path.file_name().unwrap().to_string_lossy().starts_with("seed1-") {
                std::fs::remove_file(path).unwrap();
            }
        }
        let resumed = run(&experiment, &dir, true, &progress).unwrap();
        assert_eq!(resumed.curves, original.curves);
        // The kept units keep their recorded time; the recomputed ones add their new time.
        let expected = original.timing.seconds - dropped + unit_seconds(&dir, "seed1-");
        assert!(
            (resumed.timing.seconds - expected).abs() <= 1e-9 * expected,
            "{} vs {expected}",
            resumed.timing.seconds
        );
        assert_eq!(resumed.timing.threads, vec![rayon::current_num_threads()]);
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn state_without_a_required_field_is_refused_by_name() {
        let experiment = quick_sm();
        let progress = Progress::new();
        let dir = scratch("missing-field");
        run(&experiment, &dir, false, &progress).unwrap();
        let path = dir.join("state").join("seed0-pg.json");
        let fp = fingerprint(&experiment);
        let mut value: serde_json::Value = load(&path, true, fp).unwrap().unwrap();
        value.as_object_mut().unwrap().remove("time");
        save(&path, fp, &value).unwrap();
        let message = format!("{:#}", run(&experiment, &dir, true, &progress).unwrap_err());
        assert!(message.contains("seed0-pg.json") && message.contains("missing field `time`"), "{message}");
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn state_from_another_unit_another_run_or_edited_is_refused_on_resume() {
        let experiment = quick_sm();
        let progress = Progress::new();
        let dir = scratch("foreign");
        run(&experiment, &dir, false, &progress).unwrap();
        let state = dir.join("state");
        let refused = |what: &str| {
            let message = format!("{:#}", run(&experiment, &dir, true, &progress).unwrap_err());
            assert!(message.contains(what), "expected {what:?} in {message}");
        };
        // Swapped seeds: each file holds the other's unit.
        let (a, b) = (state.join("seed0-learning.json"), state.join("seed1-learning.json"));
        let (text_a, text_b) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        std::fs::write(&a, &text_b).unwrap();
        std::fs::write(&b, &text_a).unwrap();
        refused("holds unit `seed1-learning`, not `seed0-learning`");
        std::fs::write(&a, &text_a).unwrap();
        std::fs::write(&b, &text_b).unwrap();
        // A copied curve (this used to crash the summary).
        let pg0 = std::fs::read(state.join("seed0-pg.json")).unwrap();
        std::fs::write(state.join("seed1-pg.json"), &pg0).unwrap();
        refused("holds unit `seed0-pg`, not `seed1-pg`");
        // One digit edited in a curve.
        let other = scratch("foreign-other");
        run(&experiment, &other, false, &progress).unwrap();
        let pg1 = std::fs::read(other.join("state/seed1-pg.json")).unwrap();
        let text = String::from_utf8(pg1.clone()).unwrap();
        let at = text.find("\"points\":[[0,-").unwrap() + 14;
        let mut edited = pg1.clone();
        edited[at] = if edited[at] == b'1' { b'2' } else { b'1' };
        std::fs::write(state.join("seed1-pg.json"), &edited).unwrap();
        refused("checksum does not match");
        std::fs::write(state.join("seed1-pg.json"), &pg1).unwrap();
        // The same unit from a run with another base seed.
        let seed9 = experiment.clone().with_seed(9);
        let other = scratch("foreign-seed9");
        run(&seed9, &other, false, &progress).unwrap();
        std::fs::copy(other.join("state/seed1-pg.json"), state.join("seed1-pg.json")).unwrap();
        refused("another configuration or base seed");
        std::fs::write(state.join("seed1-pg.json"), &pg1).unwrap();
        // Restored, the run resumes.
        run(&experiment, &dir, true, &progress).unwrap();
        let _ = std::fs::remove_dir_all(dir);
        let _ = std::fs::remove_dir_all(other);
        let _ = std::fs::remove_dir_all(scratch("foreign-other"));
    }

    #[test]
    fn a_second_run_without_resume_is_refused_and_destroys_nothing() {
        let experiment = quick_sm();
        let progress = Progress::new();
        let dir = scratch("again");
        let first = run(&experiment, &dir, false, &progress).unwrap();
        let before = std::fs::read(dir.join("state/seed0-pg.json")).unwrap();
        let message = format!("{:#}", run(&experiment, &dir, false, &progress).unwrap_err());
        assert!(message.contains("saved units of an earlier run; pass --resume"), "{message}");
        assert_eq!(std::fs::read(dir.join("state/seed0-pg.json")).unwrap(), before);
        assert_eq!(run(&experiment, &dir, true, &progress).unwrap().curves, first.curves);
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn a_checkpoint_that_is_not_the_one_the_progress_was_written_with_is_refused() {
        let experiment = quick_sm();
        let (seed, tasks, initial) = seed_tasks(&experiment, 0).unwrap();
        let dir = scratch("checkpoint");
        std::fs::create_dir_all(&dir).unwrap();
        let progress = Progress::new();
        let phase = Phase {
            experiment: &experiment,
            tasks: &tasks,
            initial: &initial,
            seed,
            prefix: dir.join("seed0-learning"),
            fingerprint: fingerprint(&experiment),
            resume: true,
            progress: &progress,
        };
        // A learner's checkpoint from elsewhere, beside a progress file that names another.
        let mut learner =
            Learner::new(experiment.pgella_config(mix(seed, LEARNING, 0)).unwrap(), experiment.dim())
                .unwrap();
        learner.checkpoint(&dir.join("seed0-learning.ckpt")).unwrap();
        let saved = LearningProgress { done: 0, checkpoint_crc32: 0, bases: Vec::new(), seconds: 0.0 };
        save(&dir.join("seed0-learning-progress.json"), phase.fingerprint, &saved).unwrap();
        let message = format!("{:#}", learning_phase(&phase).unwrap_err());
        assert!(message.contains("is not the checkpoint"), "{message}");
        // With the right checksum it resumes (from zero sessions, to the same result).
        let right = LearningProgress {
            checkpoint_crc32: state::file_crc(&dir.join("seed0-learning.ckpt")).unwrap(),
            ..saved
        };
        save(&dir.join("seed0-learning-progress.json"), phase.fingerprint, &right).unwrap();
        let resumed = learning_phase(&phase).unwrap();
        let fresh = learning_phase(&Phase { resume: false, ..phase }).unwrap();
        // Equal but for their wall times.
        let time = UnitTime { seconds: 0.0, threads: 0 };
        assert_eq!(Snapshots { time, ..resumed }, Snapshots { time, ..fresh });
        let _ = std::fs::remove_dir_all(dir);
    }
}
