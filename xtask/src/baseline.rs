//! `cargo xtask baseline`: standard eNAC alone on a domain's tasks, from the default initial
//! policy, with the experiment's settings (the `pg` curve of `reproduce`, the same tasks and
//! random streams, without the learning phase). It reports how far eNAC gets from its start,
//! and lets the step rule or the number of iterations be overridden to study the base learner.

use std::path::PathBuf;
use std::time::Instant;

use dynamics::Domain;

use crate::experiment::progress::Progress;
use crate::experiment::stats::Interval;
use anyhow::Context;

use crate::experiment::{
    CurveInputs, Experiment, Start, StepKind, ValidExperiment, evaluate_tasks, experiment_path, seed_tasks,
};

/// Arguments of `baseline`.
#[derive(Debug, clap::Args)]
pub struct BaselineArgs {
    /// The domain.
    #[arg(value_parser = crate::cli::domain())]
    domain: Domain,
    /// Number of seeds (default: the experiment file's).
    #[arg(long)]
    seeds: Option<usize>,
    /// Tasks per seed (default: the experiment file's).
    #[arg(long)]
    tasks: Option<usize>,
    /// Base seed (default: the experiment file's).
    #[arg(long)]
    seed: Option<u64>,
    /// eNAC iterations (default: the experiment file's `evaluation.iterations`).
    #[arg(long)]
    iterations: Option<usize>,
    /// Step rule, `kl` or `fixed` (default: the experiment file's).
    #[arg(long, value_enum)]
    step: Option<StepKind>,
    /// Step size: `ε` for `kl`, `α` for `fixed` (default: the experiment file's).
    #[arg(long)]
    step_size: Option<f64>,
    /// Read the experiment from this file instead of `experiments/<domain>.toml`.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Also print every task's parameters, start, final performance and share of final
    /// episodes in bounds (to find which tasks eNAC fails on).
    #[arg(long)]
    per_task: bool,
}

pub fn run(args: &BaselineArgs) -> anyhow::Result<()> {
    let path = args.config.clone().unwrap_or_else(|| experiment_path(args.domain));
    let mut experiment = ValidExperiment::load(&path)?.into_inner();
    override_settings(&mut experiment, args);
    let experiment = experiment.check().context("with the settings of the command line")?;
    let ev = &experiment.evaluation;
    println!(
        "{}: eNAC from the default initial policy, {} tasks × {} seeds, {} iterations of {} trajectories × {} steps, step {:?} {}",
        experiment.domain,
        experiment.tasks,
        experiment.seeds,
        ev.iterations,
        ev.trajectories,
        ev.horizon,
        experiment.base.step,
        experiment.base.step_size
    );
    let progress = Progress::new();
    let start = Instant::now();
    let (mut initial, mut last, mut best, mut gain) = (vec![], vec![], vec![], vec![]);
    let (mut improved, mut total) = (0, 0);
    let (mut in_bounds_start, mut in_bounds_end) = (vec![], vec![]);
    for seed_index in 0..experiment.seeds {
        let (seed, tasks, starts) = seed_tasks(&experiment, seed_index)?;
        progress.phase(&format!("seed {} of {}", seed_index + 1, experiment.seeds), tasks.len() as u64);
        let starts = Start::Parameters(starts);
        let (_, evaluations) =
            evaluate_tasks(&CurveInputs::new(&experiment, &tasks, &starts, seed), &|| progress.advance(1))?;
        let per_task: Vec<Vec<f64>> =
            evaluations.iter().map(|v| v.iter().map(|e| e.average_reward).collect()).collect();
        let share = |i: &dyn Fn(usize) -> usize| {
            evaluations.iter().map(|v| v[i(v.len())].in_bounds).sum::<f64>() / evaluations.len() as f64
        };
        if args.per_task {
            for (index, (task, curve)) in tasks.iter().zip(&evaluations).enumerate() {
                let (first, last) = (&curve[0], &curve[curve.len() - 1]);
                println!(
                    "  seed {seed_index} task {index:>2}: {} initial {:.3} final {:.3}, in bounds {:.2} → {:.2}",
                    serde_json::to_string(task)?,
                    first.average_reward,
                    last.average_reward,
                    first.in_bounds,
                    last.in_bounds
                );
            }
        }
        in_bounds_start.push(share(&|_| 0));
        in_bounds_end.push(share(&|n| n - 1));
        let mean = |f: &dyn Fn(&Vec<f64>) -> f64| per_task.iter().map(f).sum::<f64>() / per_task.len() as f64;
        initial.push(mean(&|v| v[0]));
        last.push(mean(&|v| v[v.len() - 1]));
        best.push(mean(&|v| v.iter().copied().fold(f64::NEG_INFINITY, f64::max)));
        gain.push(mean(&|v| v[v.len() - 1] - v[0]));
        improved += per_task.iter().filter(|v| v[v.len() - 1] > v[0]).count();
        total += per_task.len();
    }
    progress.finish();
    let print =
        |name: &str, i: Interval| println!("  {name:<28} {:>10.4}  [{:.4}, {:.4}]", i.mean, i.low, i.high);
    let show = |name: &str, values: &[f64]| print(name, Interval::of(values));
    // A share of each seed's episodes: Wilson's interval, within [0, 1] (stats::Interval::of_share).
    let episodes = experiment.tasks * experiment.evaluation.episodes;
    let share_of = |name: &str, values: &[f64]| print(name, Interval::of_share(values, episodes));
    println!("mean over tasks, then mean and 95% interval over seeds:");
    show("initial", &initial);
    show("final", &last);
    show("final − initial", &gain);
    show("best along the curve", &best);
    share_of("episodes in bounds, initial", &in_bounds_start);
    share_of("episodes in bounds, final", &in_bounds_end);
    println!(
        "  tasks whose final performance is above their start: {improved} of {total}; wall time {:.1} s",
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The command line's settings in place of the file's; [`Experiment::check`] then validates
/// them as it validates the file's keys (`--seeds` is `seeds`, `--iterations` is
/// `evaluation.iterations`, `--step-size` is `base.step_size`).
fn override_settings(experiment: &mut Experiment, args: &BaselineArgs) {
    if let Some(seeds) = args.seeds {
        experiment.seeds = seeds;
    }
    if let Some(tasks) = args.tasks {
        experiment.tasks = tasks;
    }
    if let Some(seed) = args.seed {
        experiment.seed = seed;
    }
    if let Some(iterations) = args.iterations {
        experiment.evaluation.iterations = iterations;
    }
    if let Some(step) = args.step {
        experiment.base.step = step;
    }
    if let Some(size) = args.step_size {
        experiment.base.step_size = size;
    }
    experiment.evaluation.every =
        experiment.evaluation.every.clamp(1, experiment.evaluation.iterations.max(1));
}
