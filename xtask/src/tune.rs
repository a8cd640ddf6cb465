//! `cargo xtask tune`: the paper's procedures for the step size (a line search on 10
//! trajectories of 150 steps) and for `k` (cross-validation over 10 tasks), printing the values
//! to put in the experiment file.

use records::derive_seed;
use std::path::PathBuf;

use anyhow::Context;
use dynamics::Domain;
use pgella::{FirstVisit, Learner};
use policy_gradient::{
    AnyEstimator, Enac, Features, LinearGaussianPolicy, PolicyGradient, StepRule, Stream, evaluate,
    line_search,
};
use rayon::prelude::*;

use crate::experiment::{ValidExperiment, experiment_path};

/// The random streams of `tune`, under its own seed `derive_seed(experiment seed, TUNE, 0)` (the tag is
/// ASCII "tune"): its task draws, each task's line search, and each fold's learner.
const TUNE: u64 = 0x7475_6e65;
const TASK_DRAWS: u64 = 1;
const LINE_SEARCH: u64 = 2;
const FOLDS: u64 = 3;

/// Arguments of `tune`.
#[derive(Debug, clap::Args)]
pub struct TuneArgs {
    /// The domain.
    #[arg(value_parser = crate::cli::domain())]
    domain: Domain,
    /// eNAC iterations per step-size candidate (at least 1).
    #[arg(long, default_value_t = 100, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    iterations: usize,
    /// Read the experiment from this file instead of `experiments/<domain>.toml`.
    #[arg(long)]
    config: Option<PathBuf>,
}

pub fn run(args: &TuneArgs) -> anyhow::Result<()> {
    let path = args.config.clone().unwrap_or_else(|| experiment_path(args.domain));
    let experiment = ValidExperiment::load(&path)?;
    let seed = derive_seed(experiment.seed, TUNE, 0);
    let tasks: Vec<_> = (0..10)
        .map(|i| experiment.ranges().sample(derive_seed(seed, TASK_DRAWS, i)))
        .collect::<Result<_, _>>()?;
    let p = dynamics::Environment::state_dim(&tasks[0]);
    let template =
        LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, p, experiment.policy.sigma.clone())?;
    let initial: Vec<Vec<f64>> = tasks
        .iter()
        .map(|t| crate::experiment::initial_policy(&experiment, t))
        .collect::<anyhow::Result<_>>()?;

    // Step size: the paper's line search on 10 trajectories of 150 steps, on three tasks.
    let candidates: Vec<StepRule> =
        [0.01, 0.03, 0.1, 0.3, 1.0, 3.0].iter().map(|&epsilon| StepRule::KlBounded { epsilon }).collect();
    // With at least eNAC's default ridge: 10 trajectories may not determine d + 1 unknowns.
    let estimator = match experiment.base.estimator() {
        AnyEstimator::Enac(Enac { ridge }) => AnyEstimator::Enac(Enac { ridge: ridge.max(1e-6) }),
        reinforce @ AnyEstimator::Reinforce(_) => reinforce,
    };
    let learner = PolicyGradient { estimator, step: candidates[0], ..experiment.base.learner(10, 150) };
    let searches: Vec<_> = (0..3)
        .into_par_iter()
        .map(|t| {
            let mut start = template.clone();
            start.theta.clone_from(&initial[t]);
            line_search(
                &learner,
                &tasks[t],
                &start,
                &candidates,
                args.iterations,
                20,
                derive_seed(seed, LINE_SEARCH, t as u64),
            )
        })
        .collect();
    println!(
        "step size (KL trust region ε), mean final performance over 3 tasks after {} iterations:",
        args.iterations
    );
    let mut best = (f64::NEG_INFINITY, 0.0);
    for (i, rule) in candidates.iter().enumerate() {
        let score = searches.iter().map(|s| s.scores[i].1).sum::<f64>() / searches.len() as f64;
        let StepRule::KlBounded { epsilon } = rule else { unreachable!() };
        println!("  ε = {epsilon:<6} → {score:.4}");
        if score > best.0 {
            best = (score, *epsilon);
        }
    }

    // k: 5-fold cross-validation over the 10 tasks. Learn a basis on 8 tasks (three sessions
    // each), give each held-out task one session, and score its θ = L s.
    let base = PolicyGradient {
        step: StepRule::KlBounded { epsilon: best.1 },
        ..experiment.base.learner(experiment.learning.trajectories, experiment.learning.horizon)
    };
    println!("k, mean held-out performance of θ = L s over 5 folds:");
    let mut best_k = (f64::NEG_INFINITY, 1);
    for k in 1..=5usize {
        let folds: anyhow::Result<Vec<f64>> = (0..5usize)
            .into_par_iter()
            .map(|fold| -> anyhow::Result<f64> {
                let config =
                    experiment.learner_config(k, FirstVisit::Initial, derive_seed(seed, FOLDS, fold as u64));
                let mut learner = Learner::new(config.check()?, template.dim())?;
                let held = [2 * fold, 2 * fold + 1];
                for round in 0..3 {
                    for t in (0..10).filter(|t| !held.contains(t)) {
                        learner
                            .session(&format!("t{t}"), &tasks[t], &base, &template, Some(&initial[t]))
                            .with_context(|| format!("round {round}"))?;
                    }
                }
                let mut score = 0.0;
                for &t in &held {
                    learner.session(&format!("t{t}"), &tasks[t], &base, &template, Some(&initial[t]))?;
                    let mut policy = template.clone();
                    policy.theta = learner.policy_or_zero(&format!("t{t}"));
                    score += evaluate(
                        &tasks[t],
                        &policy,
                        Stream { seed, task: t as u64, iteration: u64::MAX },
                        20,
                        150,
                    )? / 2.0;
                }
                Ok(score)
            })
            .collect::<anyhow::Result<_>>();
        let folds = match folds {
            Ok(folds) => folds,
            Err(e) => {
                println!("  k = {k} → failed: {e:#}");
                continue;
            }
        };
        let score = folds.iter().sum::<f64>() / folds.len() as f64;
        println!("  k = {k} → {score:.4}");
        if score > best_k.0 {
            best_k = (score, k);
        }
    }
    println!(
        "\nput in {}:\n[base]\nstep = \"kl\"\nstep_size = {}\n[learning]\nk = {}",
        path.display(),
        best.1,
        best_k.1
    );
    Ok(())
}
