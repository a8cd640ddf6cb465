//! `cargo xtask reproduce`: the paper's experiments, with figures and a summary.

mod claim;
mod config;
mod outputs;
pub mod progress;
mod protocol;
mod state;
pub mod stats;

use std::path::{Path, PathBuf};

use anyhow::Context;
use dynamics::{AnyRanges, Domain};

use crate::cli::Target;

pub use claim::Shard;
pub use config::Experiment;
pub use config::StepKind;
pub use outputs::{CurveSummary, Summary, decimals, reading_text};
pub use protocol::Timing;
pub use protocol::{Start, evaluate_tasks, experiment_path, initial_policy, learner_config, mix, seed_tasks};

/// Arguments of `reproduce`.
#[derive(Debug, clap::Args)]
pub struct ReproduceArgs {
    /// The domain, or `all`.
    #[arg(value_parser = crate::cli::target())]
    target: Target,
    /// A scaled-down protocol that finishes in under a minute per domain (a smoke test).
    #[arg(long)]
    quick: bool,
    /// Number of seeds (default: the experiment file's).
    #[arg(long)]
    seeds: Option<usize>,
    /// Base seed from which the task draws and all other randomness derive (default: the
    /// experiment file's).
    #[arg(long)]
    seed: Option<u64>,
    /// Worker threads, at least 1 (default: all cores). The results do not depend on it.
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    threads: Option<usize>,
    /// Output directory (default: `results/<domain>/`, or `results/<domain>-quick/`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue an interrupted run from the state saved in the output directory.
    #[arg(long)]
    resume: bool,
    /// Compute only shard `I` of `N` (`I/N`, from `0/N`) of the units, into the state folder
    /// of `--out`; shards may run at the same time, on one machine or on many sharing the
    /// folder. A shard implies `--resume` and writes no outputs: a final `--resume` without
    /// `--shard` does, byte for byte those of one process.
    #[arg(long)]
    shard: Option<Shard>,
    /// Read the experiment from this file instead of `experiments/<domain>.toml` (one domain).
    #[arg(long)]
    config: Option<PathBuf>,
}

pub fn run(args: &ReproduceArgs) -> anyhow::Result<()> {
    configure_threads(args.threads)?;
    let domains = args.target.domains();
    if args.config.is_some() && domains.len() > 1 {
        anyhow::bail!("--config needs a single domain");
    }
    for domain in domains {
        let path = args.config.clone().unwrap_or_else(|| protocol::experiment_path(domain));
        let (mut experiment, ranges) = Experiment::load(&path)?;
        if experiment.domain != domain {
            anyhow::bail!(
                "{}: key `domain` = \"{}\", expected \"{}\"",
                path.display(),
                experiment.domain,
                domain
            );
        }
        if args.quick {
            experiment = experiment.quick();
        }
        if let Some(seeds) = args.seeds {
            anyhow::ensure!(seeds >= 1, "--seeds must be at least 1");
            experiment.seeds = seeds;
        }
        if let Some(seed) = args.seed {
            experiment.seed = seed;
        }
        let out = args.out.clone().map_or_else(
            || default_out(domain, args.config.as_deref(), args.seed, args.quick),
            |o| if args.target == Target::All { o.join(domain.name()) } else { o },
        );
        let progress = progress::Progress::new();
        progress.log(&format!(
            "{}: {} tasks × {} seeds → {}",
            domain,
            experiment.tasks,
            experiment.seeds,
            out.display()
        ));
        let name = args.config.as_deref().and_then(|c| c.file_stem()).map_or_else(
            || "the paper's protocol".to_string(),
            |s| format!("config {}", s.to_string_lossy()),
        );
        match run_experiment(
            &experiment,
            &ranges,
            &out,
            (&name, args.quick),
            args.resume,
            args.shard,
            &progress,
        )? {
            Some((summary, timing)) => {
                println!("{}", outputs::report(&experiment, &summary, &timing, args.quick));
                eprintln!("wrote {}/{{curves.csv, summary.json, figure.svg, report.md}}", out.display());
            }
            None => eprintln!(
                "shard {} of {domain}: its units are in {}/state; `--resume` without `--shard` writes the outputs once every shard is done",
                args.shard.map_or_else(String::new, |s| s.to_string()),
                out.display()
            ),
        }
    }
    Ok(())
}

/// Sizes the global thread pool (`None`: all cores). The results do not depend on it.
/// The default output folder: `results/<domain>`, or `results/<config file stem>` for a
/// `--config`, then `-seed<S>` for a `--seed` and `-quick` for `--quick`, so that a variant, a
/// seed or a smoke test never lands on the paper's run.
fn default_out(domain: Domain, config: Option<&Path>, seed: Option<u64>, quick: bool) -> PathBuf {
    let stem = config
        .and_then(|c| c.file_stem())
        .map_or_else(|| domain.name().to_string(), |s| s.to_string_lossy().into_owned());
    let seed = seed.map_or_else(String::new, |s| format!("-seed{s}"));
    PathBuf::from(format!("results/{stem}{seed}{}", if quick { "-quick" } else { "" }))
}

pub fn configure_threads(threads: Option<usize>) -> anyhow::Result<()> {
    if let Some(threads) = threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build_global()
            .context("configuring the thread pool")?;
    }
    Ok(())
}

/// Runs one validated experiment into `out` (resumable) and writes its `curves.csv`,
/// `curves_by_task.csv`, `learned.json`, `summary.json`, `figure.svg` and `report.md`; `name`
/// titles the figure (the paper's protocol, a config, a study's variant).
pub fn run_experiment(
    experiment: &Experiment,
    ranges: &AnyRanges,
    out: &Path,
    (name, quick): (&str, bool),
    resume: bool,
    shard: Option<Shard>,
    progress: &progress::Progress,
) -> anyhow::Result<Option<(Summary, Timing)>> {
    let _lock = lock(out, shard.is_some())?;
    let Some(protocol::Outcome { curves, timing, learning, learned }) =
        protocol::run_shard(experiment, ranges, out, resume, shard, progress)?
    else {
        progress.finish();
        return Ok(None);
    };
    progress.finish();
    let summary = outputs::summarize(experiment, &curves, &learning);
    outputs::write_curves(out, &curves)?;
    outputs::write_curves_by_task(out, &curves)?;
    outputs::write_learned(out, experiment, &learned)?;
    outputs::write_summary(out, experiment, &summary, &timing, quick)?;
    outputs::write_figure(out, experiment, &curves, name, quick)?;
    outputs::write_report(out, experiment, &summary, &timing, quick)?;
    Ok(Some((summary, timing)))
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
pub fn lock(out: &Path, shared: bool) -> anyhow::Result<std::fs::File> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let path = out.join(".lock");
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    let attempt = if shared { file.try_lock_shared() } else { file.try_lock() };
    match attempt {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => anyhow::bail!(
            "{} is in use by another run{} (it holds {}); wait for it to finish or choose another --out",
            out.display(),
            if shared { " without --shard" } else { "" },
            path.display()
        ),
        Err(std::fs::TryLockError::Error(e)) => Err(e).with_context(|| format!("locking {}", path.display())),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_default_folder_names_the_variant_the_seed_and_quick() {
        use dynamics::Domain;
        use std::path::{Path, PathBuf};
        let out = |config: Option<&str>, seed, quick| {
            super::default_out(Domain::CartPole, config.map(Path::new), seed, quick)
        };
        assert_eq!(out(None, None, false), PathBuf::from("results/cp"));
        assert_eq!(
            out(Some("experiments/variants/cp-balances.toml"), None, false),
            PathBuf::from("results/cp-balances")
        );
        assert_eq!(out(None, Some(2026), true), PathBuf::from("results/cp-seed2026-quick"));
    }

    #[test]
    fn a_second_run_on_the_same_folder_is_refused_until_the_first_ends() {
        let dir = std::env::temp_dir().join(format!("pgella-lock-{}", std::process::id()));
        let first = super::lock(&dir, false).unwrap();
        let message = format!("{:#}", super::lock(&dir, false).unwrap_err());
        assert!(message.contains("is in use by another run"), "{message}");
        let message = format!("{:#}", super::lock(&dir, true).unwrap_err());
        assert!(message.contains("in use by another run without --shard"), "{message}");
        drop(first);
        // Shards share the folder, and keep a run without shards out.
        let (a, b) = (super::lock(&dir, true).unwrap(), super::lock(&dir, true).unwrap());
        assert!(super::lock(&dir, false).is_err());
        drop((a, b));
        let again = super::lock(&dir, false).unwrap();
        drop(again);
        let _ = std::fs::remove_dir_all(dir);
    }
}
