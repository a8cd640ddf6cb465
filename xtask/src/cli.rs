//! Command-line values shared by the subcommands, drawn from `dynamics::Domain`'s registry so
//! that a new domain needs no edit here.

use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use dynamics::Domain;

use crate::experiment::{Shard, ValidExperiment};

/// The domains as clap's possible values, each with its description for `--help`.
fn domain_values() -> Vec<PossibleValue> {
    Domain::ALL.iter().map(|d| PossibleValue::new(d.name()).help(d.description())).collect()
}

/// clap's parser of a domain's short name (`sm`, `cp`, …).
pub fn domain() -> impl TypedValueParser<Value = Domain> {
    PossibleValuesParser::new(domain_values())
        .map(|name| name.parse::<Domain>().expect("one of the possible values"))
}

/// One domain, or every domain in [`Domain::ALL`]'s order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// This domain.
    One(Domain),
    /// All of them.
    All,
}

impl Target {
    /// The domains to run, in order.
    pub fn domains(self) -> Vec<Domain> {
        match self {
            Self::One(domain) => vec![domain],
            Self::All => Domain::ALL.to_vec(),
        }
    }
}

/// clap's parser of a domain's short name or `all`.
pub fn target() -> impl TypedValueParser<Value = Target> {
    let mut values = domain_values();
    values.push(PossibleValue::new("all").help("every domain, one after the other"));
    PossibleValuesParser::new(values).map(|name| match name.as_str() {
        "all" => Target::All,
        name => Target::One(name.parse::<Domain>().expect("one of the possible values")),
    })
}

/// How a protocol runs, shared by `reproduce` and `study`: its scale, seeds, threads, and
/// whether it continues saved state or computes one shard of it.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// A scaled-down protocol that finishes in under a minute per domain (a smoke test).
    #[arg(long)]
    pub quick: bool,
    /// Number of seeds (default: the experiment file's; in a study, the study file's if it
    /// sets one).
    #[arg(long)]
    pub seeds: Option<usize>,
    /// Base seed from which the task draws and all other randomness derive (default: the
    /// experiment file's; in a study, the study file's if it sets one).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads, at least 1 (default: all cores). The results do not depend on it.
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub threads: Option<usize>,
    /// Continue an interrupted run from the state saved in the output directory.
    #[arg(long)]
    pub resume: bool,
    /// Compute only shard `I` of `N` (`I/N`, from `0/N`) of the units, into the state folder
    /// of `--out`; shards may run at the same time, on one machine or on many sharing the
    /// folder. A shard implies `--resume` and writes no outputs: a final `--resume` without
    /// `--shard` does, byte for byte those of one process.
    // A value that starts with `-` (`-1/2`) still reaches the shard syntax and its message.
    #[arg(long, allow_hyphen_values = true)]
    pub shard: Option<Shard>,
    /// Write the outputs of a run whose shards have saved every unit (the merge step of a job
    /// array), computing nothing: if any unit is missing, fail naming each one and write
    /// nothing (rerun the shards that left them, or `--resume` to compute them here).
    #[arg(long, conflicts_with_all = ["shard", "resume"])]
    pub merge: bool,
}

impl RunArgs {
    /// What the run is asked to do with its folder's earlier state.
    pub fn asked(&self) -> crate::experiment::earlier::Asked {
        use crate::experiment::earlier::Asked;
        match (self.shard, self.resume || self.merge) {
            (Some(_), _) => Asked::Shard,
            (None, true) => Asked::Resume,
            (None, false) => Asked::Fresh,
        }
    }

    /// `experiment` as these arguments change it (`--quick`, `--seeds`, `--seed`), validated.
    pub fn apply(&self, mut experiment: ValidExperiment) -> anyhow::Result<ValidExperiment> {
        if self.quick {
            experiment = experiment.quick()?;
        }
        if let Some(seeds) = self.seeds {
            experiment = experiment.with_seeds(seeds)?;
        }
        if let Some(seed) = self.seed {
            experiment = experiment.with_seed(seed);
        }
        Ok(experiment)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Args {
        #[arg(value_parser = target())]
        target: Target,
    }

    #[derive(Debug, Parser)]
    struct Run {
        #[command(flatten)]
        run: RunArgs,
    }

    /// The shared run flags change the experiment as `reproduce` and `study` document, and a
    /// value the experiment refuses is an error naming the flag.
    #[test]
    fn the_run_flags_apply_to_the_experiment_and_are_validated() {
        let sm = ValidExperiment::load(&crate::experiment::experiment_path(Domain::MassSpring)).unwrap();
        let parse = |args: &[&str]| Run::try_parse_from([&["x"], args].concat()).unwrap().run;
        let applied = parse(&["--quick", "--seeds", "3", "--seed", "9"]).apply(sm.clone()).unwrap();
        assert_eq!((applied.seeds, applied.seed), (3, 9));
        assert_eq!(applied.tasks, sm.quick().unwrap().tasks);
        let unchanged = parse(&[]).apply(sm.clone()).unwrap();
        assert_eq!(*unchanged, *sm);
        let message = format!("{:#}", parse(&["--seeds", "0"]).apply(sm).unwrap_err());
        assert!(message.contains("--seeds") && message.contains("`seeds` = 0"), "{message}");
        assert!(Run::try_parse_from(["x", "--threads", "0"]).is_err());
    }

    #[test]
    fn a_negative_shard_is_named_by_the_shard_syntax() {
        for bad in ["-1/2", "-0/2", "2/2", "x"] {
            let message = Run::try_parse_from(["x", "--shard", bad]).unwrap_err().to_string();
            assert!(message.contains("expected I/N with 0 ≤ I < N"), "{bad}: {message}");
        }
        assert_eq!(
            Run::try_parse_from(["x", "--shard", "1/2"]).unwrap().run.shard.unwrap().to_string(),
            "1/2"
        );
    }

    #[test]
    fn every_domain_and_all_parse_and_nothing_else_does() {
        for domain in Domain::ALL {
            assert_eq!(Args::try_parse_from(["x", domain.name()]).unwrap().target, Target::One(domain));
        }
        assert_eq!(Args::try_parse_from(["x", "all"]).unwrap().target, Target::All);
        assert_eq!(Target::All.domains(), Domain::ALL.to_vec());
        let message = Args::try_parse_from(["x", "cartpole"]).unwrap_err().to_string();
        assert!(message.contains("invalid value 'cartpole'"), "{message}");
        assert!(message.contains("[possible values: sm, cp, 3cp, quad, linear, lq, all]"), "{message}");
    }
}
