//! The experiment layer under the subcommands (`reproduce`, `study`, `baseline`, `tune`,
//! `simulate`): an experiment file validated (`config`), its protocol run unit by unit and
//! resumable (`protocol`, `state`, `claim`), its statistics (`stats`), progress and outputs
//! (`outputs`: curves, learned policies, summary, figure, report).

pub mod claim;
pub mod config;
pub mod diagnostics;
#[cfg(test)]
mod diagnostics_tests;
pub mod earlier;
#[cfg(test)]
mod lq_tests;
pub mod outputs;
pub mod progress;
pub mod protocol;
mod state;
pub mod stats;
pub mod verdict;

use std::path::Path;

use anyhow::Context;

pub use claim::Shard;
pub use config::StepKind;
pub use config::{Experiment, ValidExperiment};
pub use outputs::{CurveSummary, Summary, decimals, reading_text};
pub use protocol::Timing;
pub use protocol::{CurveInputs, Start, evaluate_tasks, experiment_path, initial_policy, seed_tasks};

/// A fresh (removed, not created) scratch folder for a test: `pgella-<module>-<name>-<pid>` in
/// the system's temporary folder.
#[cfg(test)]
pub(crate) fn scratch(module: &str, name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("pgella-{module}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Sizes the global thread pool (`None`: all cores). The results do not depend on it.
pub fn configure_threads(threads: Option<usize>) -> anyhow::Result<()> {
    if let Some(threads) = threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build_global()
            .context("configuring the thread pool")?;
    }
    Ok(())
}

/// How one experiment runs: the title of its figure (the paper's protocol, a config, a study's
/// variant), whether it is a `--quick` run, whether it resumes, the shard it runs, and a
/// study's folder of curves shared by its variants (see [`protocol::run_shard`]).
#[derive(Debug, Clone, Copy)]
pub struct RunOptions<'a> {
    pub name: &'a str,
    pub quick: bool,
    pub resume: bool,
    pub shard: Option<Shard>,
    pub shared: Option<&'a Path>,
}

#[cfg(test)]
impl<'a> RunOptions<'a> {
    /// A quick run from scratch, whole, titled `name` (the tests').
    pub fn test(name: &'a str) -> Self {
        Self { name, quick: true, resume: false, shard: None, shared: None }
    }
}

/// Runs one validated experiment into `out` (resumable) and writes its `curves.csv`,
/// `curves_by_task.csv`, `learned.json`, `summary.json`, `figure.svg` and `report.md`.
pub fn run_experiment(
    experiment: &ValidExperiment,
    out: &Path,
    options: RunOptions<'_>,
    progress: &progress::Progress,
) -> anyhow::Result<Option<(Summary, Timing)>> {
    let RunOptions { name, quick, resume, shard, shared } = options;
    let _lock = lock(out, if shard.is_some() { LockedBy::Shard } else { LockedBy::Run })?;
    let Some(protocol::Outcome { curves, timing, learning, learned }) =
        protocol::run_shard(experiment, out, resume, shard, shared, progress)?
    else {
        progress.finish();
        return Ok(None);
    };
    progress.finish();
    let mut summary = outputs::summarize(experiment, &curves, &learning);
    summary.diagnostics = outputs::summarize_diagnostics(experiment, &curves, &learned);
    outputs::write_curves(out, &curves)?;
    outputs::write_curves_by_task(out, &curves)?;
    outputs::write_learned(out, experiment, &learned)?;
    outputs::write_summary(out, experiment, &summary, &timing, quick)?;
    outputs::write_figure(out, experiment, &curves, name, quick)?;
    outputs::write_report(out, experiment, &summary, &timing, quick)?;
    Ok(Some((summary, timing)))
}

/// Who holds an output folder's lock ([`lock`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LockedBy {
    /// A run without shards: the lock is exclusive.
    Run,
    /// One shard of a run: the lock is shared with the run's other shards.
    Shard,
}

/// A lock on `out` for the whole run: exclusive for a run without shards, so that two such runs
/// never share an output folder, and shared by the shards of one run, so that a run without
/// shards is refused while shards are at work (and the other way round). The operating system
/// releases it when the process ends, how ever it ends, so a killed run can be resumed at
/// once. Across machines, where the filesystem may not share such locks, the per-unit claims
/// (`state/locks/`) keep the units apart.
///
/// # Errors
/// When `out` cannot be created, or a run it excludes holds it.
pub fn lock(out: &Path, holder: LockedBy) -> anyhow::Result<std::fs::File> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let path = out.join(".lock");
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    let attempt = match holder {
        LockedBy::Shard => file.try_lock_shared(),
        LockedBy::Run => file.try_lock(),
    };
    match attempt {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => anyhow::bail!(
            "{} is in use by another run{} (it holds {}); wait for it to finish or choose another --out",
            out.display(),
            if holder == LockedBy::Shard { " without --shard" } else { "" },
            path.display()
        ),
        Err(std::fs::TryLockError::Error(e)) => Err(e).with_context(|| format!("locking {}", path.display())),
    }
}

#[cfg(test)]
mod tests {
    use super::LockedBy;

    #[test]
    fn a_second_run_on_the_same_folder_is_refused_until_the_first_ends() {
        let dir = std::env::temp_dir().join(format!("pgella-lock-{}", std::process::id()));
        let first = super::lock(&dir, LockedBy::Run).unwrap();
        let message = format!("{:#}", super::lock(&dir, LockedBy::Run).unwrap_err());
        assert!(message.contains("is in use by another run"), "{message}");
        let message = format!("{:#}", super::lock(&dir, LockedBy::Shard).unwrap_err());
        assert!(message.contains("in use by another run without --shard"), "{message}");
        drop(first);
        // Shards share the folder, and keep a run without shards out.
        let (a, b) =
            (super::lock(&dir, LockedBy::Shard).unwrap(), super::lock(&dir, LockedBy::Shard).unwrap());
        assert!(super::lock(&dir, LockedBy::Run).is_err());
        drop((a, b));
        let again = super::lock(&dir, LockedBy::Run).unwrap();
        drop(again);
        let _ = std::fs::remove_dir_all(dir);
    }
}
