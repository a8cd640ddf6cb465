//! The learning phase's bookkeeping, apart from its science: the learner's checkpoint and the
//! progress file beside it, written every ten sessions as the loop's [`Observer`], and the
//! resume from them.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::bail;
use pgella::Learner;
use serde::{Deserialize, Serialize};

use super::super::progress::Progress;
use super::super::state::{self, load, save};
use super::learning::{BasisSnapshot, Observer, Phase};
use super::with_suffix;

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
    fingerprint: super::super::state::Fingerprint,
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
