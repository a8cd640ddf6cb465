//! `cargo xtask reproduce`: an experiment (the paper's, by default) run through the experiment
//! layer, with its figure, summary and report.

use std::path::{Path, PathBuf};

use dynamics::Domain;

use crate::cli::{RunArgs, Target};
use crate::experiment::{
    RunOptions, ValidExperiment, configure_threads, earlier, outputs, progress, protocol, run_experiment,
};

/// Where runs go by default (ignored by git).
pub const RUNS: &str = "runs";

/// What `reproduce --help` says of the outputs (docs/outputs.md says more).
const OUTPUTS: &str = "\
Writes into the output folder:
  curves.csv          per curve, seed and evaluation point: iteration, avg_reward, in_bounds
  curves_by_task.csv  the same per task
  learned.json        per seed: the basis L, each task's s(t), θ(t) = L s(t) and α(t), the tasks
  summary.json        means and 95% intervals over seeds, paired differences, configuration
  figure.svg          the curves, and each one's paired difference from standard eNAC
  report.md           the tables in words
and its saved results (one file per curve and seed, and per seed's learning phase) in state/.
Curves: pg (standard eNAC), pgella_<percent of tasks observed>, and the controls own_alpha and
random_basis. See docs/outputs.md.";

/// Arguments of `reproduce`.
#[derive(Debug, clap::Args)]
#[command(after_help = OUTPUTS)]
pub struct ReproduceArgs {
    /// The domain, or `all`.
    #[arg(value_parser = crate::cli::target())]
    target: Target,
    #[command(flatten)]
    run: RunArgs,
    /// Output directory (default: `runs/<domain>/`, or `runs/<domain>-quick/`). A folder that
    /// already holds the complete run of the same configuration gets its outputs written again,
    /// to the same bytes; one that holds anything else is refused unless `--resume`d.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Read the experiment from this file instead of `experiments/<domain>.toml` (one domain).
    #[arg(long)]
    config: Option<PathBuf>,
}

pub fn run(args: &ReproduceArgs) -> anyhow::Result<()> {
    configure_threads(args.run.threads)?;
    let domains = args.target.domains();
    if args.config.is_some() && domains.len() > 1 {
        anyhow::bail!("--config needs a single domain");
    }
    for domain in domains {
        let path = args.config.clone().unwrap_or_else(|| protocol::experiment_path(domain));
        let mut experiment = ValidExperiment::load(&path)?;
        if experiment.domain != domain {
            anyhow::bail!(
                "{}: key `domain` = \"{}\", expected \"{}\"",
                path.display(),
                experiment.domain,
                domain
            );
        }
        experiment = args.run.apply(experiment)?;
        let out = args.out.clone().map_or_else(
            || default_out(domain, args.config.as_deref(), args.run.seed, args.run.quick),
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
            || {
                if domain.in_paper() {
                    "the paper's protocol".to_string()
                } else {
                    format!("the protocol of experiments/{domain}.toml")
                }
            },
            |s| format!("config {}", s.to_string_lossy()),
        );
        // For `all`, starting again elsewhere means another folder for every domain.
        let root = match (&args.out, args.target) {
            (Some(o), Target::All) => o.clone(),
            (None, Target::All) => PathBuf::from(RUNS),
            _ => out.clone(),
        };
        if args.run.merge {
            earlier::require_complete([(&*experiment, out.as_path())])?;
        }
        let resume = earlier::resumes(&experiment, &root, &out, args.run.asked(), &progress)?;
        let options =
            RunOptions { name: &name, quick: args.run.quick, resume, shard: args.run.shard, shared: None };
        match run_experiment(&experiment, &out, options, &progress)? {
            Some((summary, timing)) => {
                println!("{}", outputs::report(&experiment, &summary, &timing, args.run.quick));
                eprintln!(
                    "wrote {}/{{curves.csv, curves_by_task.csv, learned.json, summary.json, figure.svg, report.md}}",
                    out.display()
                );
            }
            None => eprintln!(
                "shard {} of {domain}: its units are in {}/state; `--resume` without `--shard` writes the outputs once every shard is done",
                args.run.shard.map_or_else(String::new, |s| s.to_string()),
                out.display()
            ),
        }
    }
    Ok(())
}

/// The default output folder: `runs/<domain>`, or `runs/<config file stem>` for a `--config`,
/// then `-seed<S>` for a `--seed` and `-quick` for `--quick`, so that a variant, a seed or a
/// smoke test never lands on the paper's run. `runs/` is not tracked by git; the reference runs
/// the documentation cites are committed under `results/`, where no default run writes.
fn default_out(domain: Domain, config: Option<&Path>, seed: Option<u64>, quick: bool) -> PathBuf {
    let stem = config
        .and_then(|c| c.file_stem())
        .map_or_else(|| domain.name().to_string(), |s| s.to_string_lossy().into_owned());
    let seed = seed.map_or_else(String::new, |s| format!("-seed{s}"));
    PathBuf::from(format!("{RUNS}/{stem}{seed}{}", if quick { "-quick" } else { "" }))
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
        assert_eq!(out(None, None, false), PathBuf::from("runs/cp"));
        assert_eq!(
            out(Some("experiments/variants/cp-balances.toml"), None, false),
            PathBuf::from("runs/cp-balances")
        );
        assert_eq!(out(None, Some(2026), true), PathBuf::from("runs/cp-seed2026-quick"));
    }
}
