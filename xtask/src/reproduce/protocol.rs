//! The protocol of the paper's experiments (Sec. 7.1.1 and 7.2; SPEC.md §5), resumable unit by
//! unit: each seed's learning phase and each (seed, curve) evaluation is a unit whose result is
//! saved under `DIR/state/`; the learning phase also checkpoints the learner as it goes.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use dynamics::lqr::dlqr;
use dynamics::{AnyTask, Domain, Environment, discretize};
use faer::Mat;
use pgella::{Config, FirstVisit, Learner};
use policy_gradient::{Enac, Features, LinearGaussianPolicy, PolicyGradient, Stream, evaluate};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::config::{Experiment, FirstVisitKind, InitialPolicy, Ranges};
use super::progress::Progress;
use crate::io::write_atomic;

pub use policy_gradient::derive_seed as mix;

const TASK_DRAWS: u64 = 1;
const SESSION_ORDER: u64 = 2;
const LEARNING: u64 = 3;
const TRAINING: u64 = 4;
const EVALUATION: u64 = 5;

/// One curve of one seed: performance (mean over tasks of the average reward) at iterations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Curve {
    /// `pg` or `pgella_<percent>`.
    pub name: String,
    /// Seed index.
    pub seed: usize,
    /// `(iteration, performance)`.
    pub points: Vec<(usize, f64)>,
}

/// The curve names, in order: standard eNAC, then PG-ELLA per fraction.
pub fn curve_names(experiment: &Experiment) -> Vec<String> {
    let mut names = vec!["pg".to_string()];
    names.extend(experiment.evaluation.fractions.iter().map(|f| format!("pgella_{}", (f * 100.0).round())));
    names
}

/// The policy template of a domain: features `[x − g, 1]` and the configured `σ`.
fn template(experiment: &Experiment, task: &AnyTask) -> anyhow::Result<LinearGaussianPolicy> {
    Ok(LinearGaussianPolicy::zeros(
        Features::GoalRelativeWithBias,
        task.state_dim(),
        experiment.policy.sigma.clone(),
    )?)
}

/// The default initial policy of a task: zero, or the hover LQR `a = −K(x − g)` for the
/// quadrotor, on the exact zero-order-hold discretization of its analytic linearization.
pub fn initial_policy(experiment: &Experiment, task: &AnyTask) -> anyhow::Result<Vec<f64>> {
    let n = task.state_dim() + 1;
    let m = task.action_dim();
    let mut theta = vec![0.0; n * m];
    if experiment.policy.initial == InitialPolicy::Lqr {
        let AnyTask::Quadrotor(quad) = task else {
            bail!("the LQR initial policy exists only for the quadrotor")
        };
        let (a, b) = quad.system.hover_linearization();
        let (ad, bd) = discretize(&a, &b, quad.dt);
        let q = Mat::from_fn(6, 6, |i, j| if i == j { experiment.policy.lqr_q[i] } else { 0.0 });
        let r = Mat::from_fn(4, 4, |i, j| if i == j { experiment.policy.lqr_r } else { 0.0 });
        let lqr = dlqr(&ad, &bd, &q, &r).context("computing the quadrotor's LQR")?;
        for j in 0..m {
            for i in 0..n - 1 {
                theta[j * n + i] = -lqr.gain[(j, i)];
            }
        }
    }
    Ok(theta)
}

fn base_learner(experiment: &Experiment, trajectories: usize, horizon: usize) -> PolicyGradient<Enac> {
    PolicyGradient {
        estimator: Enac { ridge: experiment.base.ridge },
        step: experiment.step_rule(),
        trajectories,
        horizon,
        gamma: experiment.base.gamma,
    }
}

/// The wall time a unit of the protocol took to compute, and on how many worker threads. A unit
/// interrupted and resumed adds up the time of each invocation that worked on it. `None` in
/// state files written before units recorded their time.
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
    /// Units whose state predates time recording (their time is not in `seconds`).
    pub untimed: usize,
}

impl Timing {
    fn add(&mut self, time: Option<UnitTime>) {
        match time {
            Some(t) => {
                self.seconds += t.seconds;
                if let Err(at) = self.threads.binary_search(&t.threads) {
                    self.threads.insert(at, t.threads);
                }
            }
            None => self.untimed += 1,
        }
    }
}

/// Every curve of every seed, and what computing them cost.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub curves: Vec<Curve>,
    pub timing: Timing,
}

/// The learning phase's result: for each fraction, every task's initial policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Snapshots {
    config: u64,
    /// `(fraction, policies per task)`.
    bases: Vec<(f64, Vec<Vec<f64>>)>,
    sessions: usize,
    #[serde(default)]
    time: Option<UnitTime>,
}

/// Progress of a learning phase, saved beside the learner's checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct LearningProgress {
    config: u64,
    done: usize,
    bases: Vec<(f64, Vec<Vec<f64>>)>,
    /// Wall time spent on the sessions done so far.
    #[serde(default)]
    seconds: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct SavedCurve {
    config: u64,
    curve: Curve,
    #[serde(default)]
    time: Option<UnitTime>,
}

fn unit_time(seconds: f64) -> UnitTime {
    UnitTime { seconds, threads: rayon::current_num_threads() }
}

/// Runs the whole protocol and returns every curve of every seed.
pub fn run(
    experiment: &Experiment,
    ranges: &Ranges,
    out: &Path,
    resume: bool,
    progress: &Progress,
) -> anyhow::Result<Outcome> {
    let state = out.join("state");
    std::fs::create_dir_all(&state).with_context(|| format!("creating {}", state.display()))?;
    let fingerprint = fingerprint(experiment);
    let names = curve_names(experiment);
    let mut curves = Vec::new();
    let mut timing = Timing::default();
    for seed_index in 0..experiment.seeds {
        let (seed, tasks, initial) = seed_tasks(experiment, ranges, seed_index)?;
        let snapshots = learning_phase(
            experiment,
            &tasks,
            &initial,
            seed,
            &state.join(format!("seed{seed_index}-learning")),
            fingerprint,
            resume,
            progress,
        )?;
        timing.add(snapshots.time);
        for (index, name) in names.iter().enumerate() {
            let path = state.join(format!("seed{seed_index}-{name}.json"));
            let starts = if index == 0 { initial.clone() } else { snapshots.bases[index - 1].1.clone() };
            let saved = match load::<SavedCurve>(&path, resume, fingerprint)? {
                Some(saved) => saved,
                None => {
                    progress.phase(
                        &format!("seed {} of {}: evaluating {name}", seed_index + 1, experiment.seeds),
                        experiment.tasks as u64,
                    );
                    let clock = Instant::now();
                    let points = evaluate_curve(experiment, &tasks, &starts, seed, progress)?;
                    let saved = SavedCurve {
                        config: fingerprint,
                        curve: Curve { name: name.clone(), seed: seed_index, points },
                        time: Some(unit_time(clock.elapsed().as_secs_f64())),
                    };
                    save(&path, &saved)?;
                    saved
                }
            };
            timing.add(saved.time);
            curves.push(saved.curve);
        }
    }
    Ok(Outcome { curves, timing })
}

fn fingerprint(experiment: &Experiment) -> u64 {
    let text = serde_json::to_string(experiment).expect("the experiment serializes");
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

fn load<T: for<'de> Deserialize<'de> + HasFingerprint>(
    path: &Path,
    resume: bool,
    fingerprint: u64,
) -> anyhow::Result<Option<T>> {
    if !resume || !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let value: T = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a valid state file", path.display()))?;
    if value.fingerprint() != fingerprint {
        bail!("{} was written with a different configuration; rerun without --resume", path.display());
    }
    Ok(Some(value))
}

trait HasFingerprint {
    fn fingerprint(&self) -> u64;
}
impl HasFingerprint for SavedCurve {
    fn fingerprint(&self) -> u64 {
        self.config
    }
}
impl HasFingerprint for Snapshots {
    fn fingerprint(&self) -> u64 {
        self.config
    }
}
impl HasFingerprint for LearningProgress {
    fn fingerprint(&self) -> u64 {
        self.config
    }
}

fn save<T: Serialize>(path: &Path, value: &T) -> anyhow::Result<()> {
    write_atomic(path, serde_json::to_string(value)?.as_bytes())
}

/// The session order: tasks drawn uniformly with repetition until every task has had one.
fn session_order(tasks: usize, seed: u64) -> Vec<usize> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(mix(seed, SESSION_ORDER, 0));
    let mut seen = vec![false; tasks];
    let (mut order, mut count) = (Vec::new(), 0);
    while count < tasks {
        let t = rng.random_range(0..tasks);
        if !seen[t] {
            seen[t] = true;
            count += 1;
        }
        order.push(t);
    }
    order
}

#[allow(clippy::too_many_arguments)]
fn learning_phase(
    experiment: &Experiment,
    tasks: &[AnyTask],
    initial: &[Vec<f64>],
    seed: u64,
    prefix: &Path,
    fingerprint: u64,
    resume: bool,
    progress: &Progress,
) -> anyhow::Result<Snapshots> {
    let done_path = with_suffix(prefix, ".json");
    if let Some(s) = load::<Snapshots>(&done_path, resume, fingerprint)? {
        return Ok(s);
    }
    let learning = &experiment.learning;
    let config = Config {
        k: learning.k,
        mu: learning.mu,
        lambda: learning.lambda,
        hessian: experiment.hessian_form(),
        hessian_ridge: learning.hessian_ridge,
        inner_steps: learning.inner_steps,
        first_visit: match learning.first_visit {
            FirstVisitKind::Random => FirstVisit::Random { scale: learning.first_visit_scale },
            FirstVisitKind::Initial => FirstVisit::Initial,
        },
        reinit_tolerance: 1e-12,
        seed: mix(seed, LEARNING, 0),
    }
    .check()?;
    let base = base_learner(experiment, learning.trajectories, learning.horizon);
    let template = template(experiment, &tasks[0])?;
    let order = session_order(tasks.len(), seed);
    let thresholds: Vec<(f64, usize)> = experiment
        .evaluation
        .fractions
        .iter()
        .map(|&f| (f, ((f * tasks.len() as f64).ceil() as usize).max(1)))
        .collect();

    let checkpoint = with_suffix(prefix, ".ckpt");
    let progress_path = with_suffix(prefix, "-progress.json");
    // The learner's checkpoint and the progress file are written one after the other; resume
    // from them only if they describe the same session (an interruption between the two
    // writes leaves them apart, and then the phase restarts, which gives the same result).
    let saved = match load::<LearningProgress>(&progress_path, resume, fingerprint)? {
        Some(p) if checkpoint.exists() => {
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
    progress.phase(&format!("learning phase: {} sessions", order.len()), order.len() as u64);
    progress.advance(start as u64);
    let take_snapshot = |learner: &Learner| -> Vec<Vec<f64>> {
        (0..tasks.len())
            .map(|t| {
                let key = format!("task{t}");
                // Observed tasks start from θ = L s(t); unobserved ones from the default policy
                // (which for a zero default is exactly L·0).
                if learner.task(&key).is_some() { learner.policy(&key) } else { initial[t].clone() }
            })
            .collect()
    };
    while start < order.len() {
        let t = order[start];
        let key = format!("task{t}");
        let init = (learning.first_visit == FirstVisitKind::Initial).then_some(initial[t].as_slice());
        learner
            .session(&key, &tasks[t], &base, &template, init)
            .with_context(|| format!("learning session {start}"))?;
        start += 1;
        let observed = learner.task_count();
        for &(fraction, needed) in &thresholds {
            if observed >= needed && !bases.iter().any(|(f, _)| *f == fraction) {
                bases.push((fraction, take_snapshot(&learner)));
            }
        }
        progress.advance(1);
        if start % 10 == 0 && start < order.len() {
            learner.checkpoint(&checkpoint)?;
            save(
                &progress_path,
                &LearningProgress {
                    config: fingerprint,
                    done: start,
                    bases: bases.clone(),
                    seconds: seconds(),
                },
            )?;
        }
    }
    // Every threshold is reached once all tasks are observed.
    bases.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut ordered = Vec::new();
    for &f in &experiment.evaluation.fractions {
        let (_, policies) = bases.iter().find(|(g, _)| *g == f).context("a fraction was never reached")?;
        ordered.push((f, policies.clone()));
    }
    let snapshots = Snapshots {
        config: fingerprint,
        bases: ordered,
        sessions: order.len(),
        time: Some(unit_time(seconds())),
    };
    save(&done_path, &snapshots)?;
    let _ = std::fs::remove_file(&checkpoint);
    let _ = std::fs::remove_file(&progress_path);
    Ok(snapshots)
}

fn with_suffix(prefix: &Path, suffix: &str) -> PathBuf {
    let mut s = prefix.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

/// The tasks of seed `seed_index` and their default initial policies, as `run` draws them.
pub fn seed_tasks(
    experiment: &Experiment,
    ranges: &Ranges,
    seed_index: usize,
) -> anyhow::Result<(u64, Vec<AnyTask>, Vec<Vec<f64>>)> {
    let seed = mix(experiment.seed, 0, seed_index as u64);
    let tasks: Vec<AnyTask> =
        (0..experiment.tasks).map(|i| ranges.sample(mix(seed, TASK_DRAWS, i as u64))).collect();
    let initial = tasks.iter().map(|t| initial_policy(experiment, t)).collect::<anyhow::Result<_>>()?;
    Ok((seed, tasks, initial))
}

/// eNAC on every task from `starts`, measuring the mean average reward over tasks every
/// `every` iterations. All curves of a seed share the same random streams, so they differ only
/// by their starting policies.
fn evaluate_curve(
    experiment: &Experiment,
    tasks: &[AnyTask],
    starts: &[Vec<f64>],
    seed: u64,
    progress: &Progress,
) -> anyhow::Result<Vec<(usize, f64)>> {
    let (checkpoints, per_task) = evaluate_tasks(experiment, tasks, starts, seed, progress)?;
    Ok(checkpoints
        .iter()
        .enumerate()
        .map(|(i, &it)| (it, per_task.iter().map(|v| v[i]).sum::<f64>() / tasks.len() as f64))
        .collect())
}

/// The per-task values behind [`evaluate_curve`]: the checkpoint iterations and, for each
/// task, its performance at each of them.
pub fn evaluate_tasks(
    experiment: &Experiment,
    tasks: &[AnyTask],
    starts: &[Vec<f64>],
    seed: u64,
    progress: &Progress,
) -> anyhow::Result<(Vec<usize>, Vec<Vec<f64>>)> {
    let ev = &experiment.evaluation;
    let base = base_learner(experiment, ev.trajectories, ev.horizon);
    let template = template(experiment, &tasks[0])?;
    let checkpoints: Vec<usize> =
        (0..=ev.iterations).filter(|i| i % ev.every == 0 || *i == ev.iterations).collect();
    let per_task: Vec<Vec<f64>> = tasks
        .par_iter()
        .enumerate()
        .map(|(t, task)| -> anyhow::Result<Vec<f64>> {
            let mut policy = template.clone();
            policy.theta.clone_from(&starts[t]);
            let mut batch = base.batch();
            let mut values = Vec::with_capacity(checkpoints.len());
            for it in 0..=ev.iterations {
                if checkpoints.contains(&it) {
                    let stream =
                        Stream { seed: mix(seed, EVALUATION, it as u64), task: t as u64, iteration: 0 };
                    values.push(evaluate(task, &policy, stream, ev.episodes, ev.horizon));
                }
                if it < ev.iterations {
                    let stream =
                        Stream { seed: mix(seed, TRAINING, 0), task: t as u64, iteration: it as u64 };
                    base.iterate(task, &mut policy, stream, &mut batch)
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

    fn quick_sm() -> (Experiment, Ranges) {
        let (experiment, ranges) =
            Experiment::load(&experiment_path(Domain::MassSpring)).expect("sm.toml loads");
        (experiment.quick(), ranges)
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("pgella-protocol-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    /// The recorded seconds of the units in `dir/state` whose file names start with `prefix`.
    fn unit_seconds(dir: &Path, prefix: &str) -> f64 {
        std::fs::read_dir(dir.join("state"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with(prefix))
            .map(|p| {
                let value: serde_json::Value =
                    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
                value["time"]["seconds"].as_f64().unwrap()
            })
            .sum()
    }

    #[test]
    fn an_interrupted_run_resumes_to_the_same_curves_and_counts_all_its_time() {
        let (experiment, ranges) = quick_sm();
        let progress = Progress::new();
        let dir = scratch("resumed");
        let original = run(&experiment, &ranges, &dir, false, &progress).unwrap();
        assert!(original.timing.seconds > 0.0 && original.timing.untimed == 0);
        // Nothing is recomputed on a complete state, and the time reported is the original run's.
        let again = run(&experiment, &ranges, &dir, true, &progress).unwrap();
        assert_eq!(again.timing, original.timing);

        // Interrupt after the first seed: drop the second seed's units, then resume.
        let dropped = unit_seconds(&dir, "seed1-");
        for entry in std::fs::read_dir(dir.join("state")).unwrap() {
            let path = entry.unwrap().path();
            if path.file_name().unwrap().to_string_lossy().starts_with("seed1-") {
                std::fs::remove_file(path).unwrap();
            }
        }
        let resumed = run(&experiment, &ranges, &dir, true, &progress).unwrap();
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
    fn state_without_recorded_time_still_resumes_and_is_counted_as_untimed() {
        let (experiment, ranges) = quick_sm();
        let progress = Progress::new();
        let dir = scratch("untimed");
        let whole = run(&experiment, &ranges, &dir, false, &progress).unwrap();
        let path = dir.join("state").join("seed0-pg.json");
        let mut value: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        value.as_object_mut().unwrap().remove("time");
        std::fs::write(&path, value.to_string()).unwrap();
        let resumed = run(&experiment, &ranges, &dir, true, &progress).unwrap();
        assert_eq!(resumed.curves, whole.curves);
        assert_eq!(resumed.timing.untimed, 1);
        let _ = std::fs::remove_dir_all(dir);
    }
}
