//! `cargo xtask reproduce`: an experiment (the paper's, by default) run through the experiment
//! layer, with its figure, summary and report.

use std::path::{Path, PathBuf};

use dynamics::Domain;

use crate::cli::{RunArgs, Target};
use crate::experiment::{ValidExperiment, configure_threads, outputs, progress, protocol, run_experiment};

/// Arguments of `reproduce`.
#[derive(Debug, clap::Args)]
pub struct ReproduceArgs {
    /// The domain, or `all`.
    #[arg(value_parser = crate::cli::target())]
    target: Target,
    #[command(flatten)]
    run: RunArgs,
    /// Output directory (default: `results/<domain>/`, or `results/<domain>-quick/`).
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
        match run_experiment(
            &experiment,
            &out,
            (&name, args.run.quick),
            (args.run.resume, args.run.shard),
            None,
            &progress,
        )? {
            Some((summary, timing)) => {
                println!("{}", outputs::report(&experiment, &summary, &timing, args.run.quick));
                eprintln!("wrote {}/{{curves.csv, summary.json, figure.svg, report.md}}", out.display());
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
}
