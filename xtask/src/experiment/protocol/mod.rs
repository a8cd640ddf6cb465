//! The protocol of the paper's experiments (Sec. 7.1.1 and 7.2; SPEC.md §5), resumable unit by
//! unit: each seed's learning phase and each (seed, curve) evaluation is a unit whose result is
//! saved under `DIR/state/`; the learning phase also checkpoints the learner as it goes.
//!
//! This module runs the units (`run_shard`: claims, resume, the shared-curve cache); the
//! science is in its parts: `tasks` (the tasks, their initial policies, the session order),
//! `learning` (the learning phase, whose loop is `learning::learn`, and its snapshots) and
//! `evaluation` (a curve from its inputs), functions of their inputs with no file, claim or
//! progress bar in them (they report work done through a [`Tick`]); `checkpoints` runs a seed's
//! learning phase as a unit (its saved results, the learner's checkpoints and progress file
//! as the loop's observer, the resume, the progress bar).

mod checkpoints;
mod evaluation;
mod learning;
mod tasks;
#[cfg(test)]
mod tests;

use checkpoints::{Phase, learning_phase};
pub use evaluation::{CurveInputs, evaluate_tasks};
use evaluation::{CurvePoints, Known, evaluate_curve};
pub use learning::{BasisSnapshot, Snapshots};
#[cfg(test)]
pub(crate) use tasks::template;
pub use tasks::{initial_policy, seed_tasks, task_seed};

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use dynamics::{AnyTask, Domain};
use serde::{Deserialize, Serialize};

use super::claim::{self, Shard, WhenHeld};
use super::config::{Experiment, ValidExperiment, fraction_names};
use super::progress::Progress;
use super::state::{Fingerprint, load, save};

/// The random streams of a run, each `derive_seed(seed, TAG, index)`: each seed index's own base seed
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

/// Where a curve's eNAC starts, and in which space it runs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Start {
    /// eNAC on `θ` from these parameters, one vector per task.
    Parameters(Vec<Vec<f64>>),
    /// eNAC on the coefficients `s` of a fixed basis (`d × k`, column-major), from these
    /// coefficients, one vector per task.
    Coefficients { basis: Vec<f64>, coefficients: Vec<Vec<f64>> },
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
    let evaluate = |run: &SeedRun, seed_index: usize, index: usize, when_held: WhenHeld| {
        let name = &names[index];
        let path = unit_path(seed_index, name);
        let lock = locks.join(format!("seed{seed_index}-{name}.lock"));
        claim::exclusive(
            &lock,
            when_held,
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
                        evaluate_curve(&inputs, &known, &|| progress.advance(1))?;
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
                        // The inputs are keyed alike in every state version.
                        let key = Fingerprint { current: key, v2: Some(key) };
                        let mut computed = false;
                        let found = claim::exclusive(
                            &shared_locks.join(format!("{:016x}.lock", key.current)),
                            WhenHeld::Wait,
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
            WhenHeld::Wait,
            // A saved phase without diagnostics is not done: `learning_phase` adds them.
            || Ok(load::<Snapshots>(&done, resume, fingerprint)?.filter(|s| s.diagnostics.is_some())),
            || learning_phase(&phase),
        )?
        .expect("waited for");
        let run = SeedRun { seed, tasks, initial, snapshots };
        for index in mine {
            units[seed_index * names.len() + index] = evaluate(&run, seed_index, index, WhenHeld::Skip)?;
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
            *slot = evaluate(run, seed_index, index, WhenHeld::Wait)?;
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

/// Called by the science once per piece of work done (a task trained or evaluated), so that
/// its runner can report progress; the science itself holds no progress bar.
pub type Tick<'a> = &'a (dyn Fn() + Sync);

/// The fingerprint of an experiment: its every key, the base seed included. Every state file
/// of a run records it, and only files of the same fingerprint are resumed from (or, for a file
/// of state format v2, of the same experiment in that version's shape).
pub fn fingerprint(experiment: &Experiment) -> Fingerprint {
    let text = serde_json::to_string(experiment).expect("the experiment serializes");
    Fingerprint {
        current: records::fnv1a(text.as_bytes()),
        v2: super::config::v2::json(experiment).map(|json| records::fnv1a(json.as_bytes())),
    }
}

fn with_suffix(prefix: &Path, suffix: &str) -> PathBuf {
    let mut s = prefix.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

/// The experiment file of a domain.
pub fn experiment_path(domain: Domain) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("experiments")
        .join(format!("{}.toml", domain.name()))
}
