//! A seed's learning phase as a unit, apart from its science (`learning`): its saved result
//! and its pre-training's, the learner's checkpoint and the progress file beside it, written
//! every ten sessions as the loop's [`Observer`], the resume from them, and the progress bar.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use dynamics::AnyTask;
use pgella::Learner;
use records::derive_seed;
use serde::{Deserialize, Serialize};

use super::super::config::{AlphaKind, ValidExperiment};
use super::super::diagnostics::{self, Production};
use super::super::progress::Progress;
use super::super::state::{self, load, save};
use super::learning::{
    BasisSnapshot, Observer, Pretraining, Snapshots, controls, learn, schedule, train_policies,
    training_learner,
};
use super::{EVALUATION, LEARNING, unit_time, with_suffix};

/// Sessions between two checkpoints.
const EVERY: usize = 10;

/// Progress of a learning phase, saved beside the learner's checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct LearningProgress {
    pub(crate) done: usize,
    /// CRC-32 of the learner's checkpoint written with this progress.
    pub(crate) checkpoint_crc32: u32,
    pub(crate) bases: Vec<BasisSnapshot>,
    /// Wall time spent on the sessions done so far.
    pub(crate) seconds: f64,
}

/// The runner of a learning phase's loop: it checkpoints the learner with its progress and
/// reports each session, and it knows the wall time the sessions took, resumed ones included.
pub(crate) struct Checkpoints<'a> {
    checkpoint: PathBuf,
    progress_path: PathBuf,
    fingerprint: state::Fingerprint,
    resume: bool,
    sessions: usize,
    progress: &'a Progress,
    clock: Instant,
    earlier: f64,
}

impl<'a> Checkpoints<'a> {
    pub(crate) fn new(phase: &Phase<'a>, sessions: usize) -> Self {
        Self {
            checkpoint: with_suffix(&phase.prefix, ".ckpt"),
            progress_path: with_suffix(&phase.prefix, "-progress.json"),
            fingerprint: phase.fingerprint,
            resume: phase.resume,
            sessions,
            progress: phase.progress,
            clock: Instant::now(),
            earlier: 0.0,
        }
    }

    /// The learner, the sessions it has done and the bases it took, from the checkpoint and the
    /// progress file, where both are there and describe the same session. They are written one
    /// after the other, and an interruption between the two writes leaves them apart: the
    /// phase then restarts, which gives the same result. Also starts the progress report.
    pub(crate) fn resume(&mut self) -> anyhow::Result<Option<(Learner, usize, Vec<BasisSnapshot>)>> {
        let saved = match load::<LearningProgress>(&self.progress_path, self.resume, self.fingerprint)? {
            Some(p) if self.checkpoint.exists() => {
                if state::file_crc(&self.checkpoint)? != p.checkpoint_crc32 {
                    bail!(
                        "{} is not the checkpoint {} was written with (copied from another run?); remove both or rerun without --resume",
                        self.checkpoint.display(),
                        self.progress_path.display()
                    );
                }
                let learner = Learner::restore(&self.checkpoint)?;
                (usize::try_from(learner.sessions()).ok() == Some(p.done))
                    .then_some((learner, p.done, p.bases, p.seconds))
            }
            _ => None,
        };
        self.clock = Instant::now();
        self.progress.phase(&format!("learning phase: {} sessions", self.sessions), self.sessions as u64);
        Ok(saved.map(|(learner, done, bases, seconds)| {
            self.earlier = seconds;
            self.progress.advance(done as u64);
            (learner, done, bases)
        }))
    }

    /// The wall time of the sessions, those before a resume included.
    pub(crate) fn seconds(&self) -> f64 {
        self.earlier + self.clock.elapsed().as_secs_f64()
    }
}

impl Observer for Checkpoints<'_> {
    fn session_done(
        &mut self,
        learner: &mut Learner,
        done: usize,
        bases: &[BasisSnapshot],
    ) -> anyhow::Result<()> {
        self.progress.advance(1);
        if done.is_multiple_of(EVERY) && done < self.sessions {
            learner.checkpoint(&self.checkpoint)?;
            let progress = LearningProgress {
                done,
                checkpoint_crc32: state::file_crc(&self.checkpoint)?,
                bases: bases.to_vec(),
                seconds: self.seconds(),
            };
            save(&self.progress_path, self.fingerprint, &progress)?;
        }
        Ok(())
    }
}

/// The setup shared by a seed's learning phase: the experiment, the tasks and their default
/// initial policies, the seed, and where its state lives.
pub(crate) struct Phase<'a> {
    pub(crate) experiment: &'a ValidExperiment,
    pub(crate) tasks: &'a [AnyTask],
    pub(crate) initial: &'a [Vec<f64>],
    pub(crate) seed: u64,
    pub(crate) prefix: PathBuf,
    pub(crate) fingerprint: state::Fingerprint,
    pub(crate) resume: bool,
    pub(crate) progress: &'a Progress,
}

/// `alpha = "trained"`'s training of every task's policy ([`train_policies`]), from its saved
/// result if there is one.
pub(crate) fn pretrain(phase: &Phase<'_>) -> anyhow::Result<Pretraining> {
    let path = with_suffix(&phase.prefix, "-pretraining.json");
    if let Some(p) = load::<Pretraining>(&path, phase.resume, phase.fingerprint)? {
        return Ok(p);
    }
    let clock = Instant::now();
    phase.progress.phase("training every task's policy (alpha = trained)", phase.tasks.len() as u64);
    let tick = || phase.progress.advance(1);
    let (policies, rates, trajectories) =
        train_policies(phase.experiment, phase.tasks, phase.initial, phase.seed, &tick)?;
    let result = Pretraining { policies, rates, trajectories, seconds: clock.elapsed().as_secs_f64() };
    save(&path, phase.fingerprint, &result)?;
    Ok(result)
}

/// A seed's learning phase, from its saved result if there is one. A saved result of state
/// written before diagnostics existed is computed again (from the saved pre-training, if any),
/// checked to be the same learning bit for bit, and saved with its diagnostics and its first
/// computation's time.
pub(crate) fn learning_phase(phase: &Phase<'_>) -> anyhow::Result<Snapshots> {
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

/// A seed's learning phase computed: the pre-training (`alpha = "trained"`), the sessions
/// (resumed from the runner's checkpoint where there is one), the snapshots in the
/// experiment's order, the controls and the diagnostics.
fn compute_learning_phase(phase: &Phase<'_>) -> anyhow::Result<Snapshots> {
    let (experiment, tasks, seed) = (phase.experiment, phase.tasks, phase.seed);
    let learning = &experiment.learning;
    let pretraining = match learning.alpha {
        AlphaKind::OneStep => None,
        AlphaKind::Trained => Some(pretrain(phase)?),
    };
    let schedule = schedule(experiment, tasks, phase.initial, seed, pretraining.as_ref())?;
    let config = experiment.pgella_config(derive_seed(seed, LEARNING, 0))?;
    let mut runner = Checkpoints::new(phase, schedule.order.len());
    let (mut learner, start, mut bases) = match runner.resume()? {
        Some(resumed) => resumed,
        None => (Learner::new(config, experiment.dim())?, 0, Vec::new()),
    };
    learn(&schedule, &mut learner, start, &mut bases, &mut runner)?;
    let mut ordered = Vec::new();
    for &f in &experiment.evaluation.fractions {
        let basis = bases.iter().find(|b| b.fraction == f).context("a fraction was never reached")?;
        ordered.push(basis.clone());
    }
    let (own_alpha, random) =
        controls(&learner, tasks.len(), experiment.pgella.k, experiment.pgella.mu, seed)?;
    let trajectories = (schedule.order.len() * experiment.pgella.inner_steps * learning.trajectories) as u64
        + pretraining.as_ref().map_or(0, |p| p.trajectories);
    let progress = phase.progress;
    progress.phase("diagnostics: Γ(t), ĝ(t) and the noise of α(t)", tasks.len() as u64);
    let production = match &pretraining {
        None => Production::Session { base: &schedule.base, inner_steps: experiment.pgella.inner_steps },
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
        template: &schedule.template,
        alpha: &own_alpha,
        hessians,
        measurement: derive_seed(seed, EVALUATION, 0),
        progress,
    };
    let diagnostics = diagnostics::measure(inputs, &production)?;
    Ok(Snapshots {
        bases: ordered,
        own_alpha,
        random,
        sessions: schedule.order.len(),
        trajectories,
        time: unit_time(runner.seconds() + pretraining.as_ref().map_or(0.0, |p| p.seconds)),
        diagnostics: Some(diagnostics),
    })
}
