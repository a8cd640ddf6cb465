//! `cargo xtask fewshot DIR`: does a learned basis help a task it has never seen?
//!
//! After a run (`reproduce`, or a study's variant folder), each seed's final basis `L` (the
//! largest fraction's, from `learned.json`) meets held-out tasks of the same family: task
//! indices `T, T + 1, …` of the run's seed, drawn as the run drew its own (for `lq`, in the run's
//! planted span). Each gets one session, as PG-ELLA's first visit would: `N` trajectories of the
//! default initial policy `θ₀`, one step of the base learner giving `α`, the session batch's `Γ`,
//! and `s = argmin μ‖s‖₁ + (α − L s)ᵀ Γ (α − L s)` against the fixed `L` (the learner's own
//! coefficient step). At equal trajectories, it compares `L s` with the task's own `α` (which
//! is one iteration of standard eNAC from `θ₀`) and with `θ₀`: the mean over tasks per seed,
//! then the paired differences over seeds. Exact on `lq` with `evaluation.exact`; elsewhere
//! `evaluation.episodes` Monte Carlo episodes from streams of their own. Writes
//! `DIR/fewshot.json`.

use records::derive_seed;
use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context;
use dynamics::{AnyTask, Environment};
use faer::Mat;
use policy_gradient::{Features, LinearGaussianPolicy, Stream, Summaries, evaluate_detailed, hessian};

use crate::experiment::stats::Interval;
use crate::experiment::{Experiment, ValidExperiment, initial_policy};
use crate::io::write_atomic;

/// The streams of the held-out sessions and of their evaluation (apart from every stream a
/// run uses).
const FEWSHOT: u64 = 8;
const FEWSHOT_EVALUATION: u64 = 9;

/// Arguments of `fewshot`.
#[derive(Debug, clap::Args)]
pub struct FewShotArgs {
    /// A finished run's folder (its `summary.json` and `learned.json`).
    dir: PathBuf,
    /// Held-out tasks per seed.
    #[arg(long, default_value_t = 30, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=10_000))]
    tasks: usize,
}

/// One seed's mean over its held-out tasks of `J(θ₀)`, `J(α)` and `J(L s)`.
fn seed_means(
    experiment: &ValidExperiment,
    seed: &serde_json::Value,
    count: usize,
) -> anyhow::Result<[f64; 3]> {
    let run_seed = seed["seed"].as_u64().context("learned.json: a seed without its run seed")?;
    let last = seed["fractions"].as_array().and_then(|f| f.last()).context("learned.json: no fractions")?;
    let rows: Vec<Vec<f64>> =
        serde_json::from_value(last["basis"].clone()).context("learned.json: a basis")?;
    let d = experiment.dim();
    let k = rows.first().map_or(0, Vec::len);
    anyhow::ensure!(
        rows.len() == d && k > 0,
        "learned.json: the basis is {}×{k}, the experiment's d is {d}",
        rows.len()
    );
    let basis = Mat::from_fn(d, k, |i, j| rows[i][j]);
    let learning = &experiment.learning;
    let pg = experiment.base.learner(learning.trajectories, learning.horizon);
    let options = experiment.pgella_config(0)?.get().lasso_options();
    let mut sums = [0.0; 3];
    for i in 0..count {
        let task = experiment.ranges().sample_in_run(
            run_seed,
            crate::experiment::protocol::task_seed(run_seed, experiment.tasks + i),
        )?;
        let mut template = LinearGaussianPolicy::zeros(
            Features::GoalRelativeWithBias,
            task.state_dim(),
            experiment.policy.sigma.clone(),
        )?;
        template.theta = initial_policy(experiment, &task)?;
        let mut policy = template.clone();
        let mut batch = pg.batch().with_summaries(Summaries::Full);
        let stream = Stream { seed: derive_seed(run_seed, FEWSHOT, 0), task: i as u64, iteration: 0 };
        pg.iterate(&task, &mut policy, stream, &mut batch).with_context(|| format!("held-out task {i}"))?;
        let gamma = hessian(&batch, &template, experiment.pgella.hessian, experiment.pgella.hessian_ridge)?;
        let s = pgella::fit_coefficients(
            basis.as_ref(),
            &policy.theta,
            gamma.as_ref(),
            experiment.pgella.mu,
            None,
            &options,
        )
        .with_context(|| format!("held-out task {i}: the coefficients"))?;
        let encoded: Vec<f64> = (0..d).map(|r| (0..k).map(|c| basis[(r, c)] * s[c]).sum()).collect();
        for (slot, theta) in [&template.theta, &policy.theta, &encoded].into_iter().enumerate() {
            sums[slot] += measure(experiment, &task, &template, theta, run_seed, i)?;
        }
    }
    Ok(sums.map(|s| s / count as f64))
}

/// `J(θ)` on `task`: the closed form on `lq` with `evaluation.exact`, Monte Carlo otherwise.
fn measure(
    experiment: &Experiment,
    task: &AnyTask,
    template: &LinearGaussianPolicy,
    theta: &[f64],
    run_seed: u64,
    index: usize,
) -> anyhow::Result<f64> {
    let horizon = experiment.evaluation.horizon;
    if let (true, AnyTask::Lq(lq)) = (experiment.evaluation.exact, task) {
        return Ok(lq.expected_average_reward_of(theta, &template.sigma, horizon));
    }
    let mut policy = template.clone();
    policy.theta = theta.to_vec();
    let stream =
        Stream { seed: derive_seed(run_seed, FEWSHOT_EVALUATION, 0), task: index as u64, iteration: 0 };
    Ok(evaluate_detailed(task, &policy, stream, experiment.evaluation.episodes, horizon)?.average_reward)
}

pub fn run(args: &FewShotArgs) -> anyhow::Result<()> {
    let read = |name: &str| -> anyhow::Result<serde_json::Value> {
        let path = args.dir.join(name);
        let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("{} is not JSON", path.display()))
    };
    let summary = read("summary.json")?;
    let learned = read("learned.json")?;
    let experiment: Experiment = serde_json::from_value(summary["configuration"].clone())
        .with_context(|| format!("{}/summary.json: its configuration", args.dir.display()))?;
    let experiment = experiment
        .check()
        .with_context(|| format!("{}/summary.json: its configuration", args.dir.display()))?;
    let seeds = learned["seeds"].as_array().context("learned.json without seeds")?;
    let means: Vec<[f64; 3]> =
        seeds.iter().map(|s| seed_means(&experiment, s, args.tasks)).collect::<anyhow::Result<_>>()?;
    let column = |f: &dyn Fn(&[f64; 3]) -> f64| Interval::of(&means.iter().map(f).collect::<Vec<_>>());
    let rows = [
        ("start θ₀ (eNAC before any trajectory)", column(&|m| m[0])),
        ("own α (eNAC after one iteration of N)", column(&|m| m[1])),
        ("L s (the basis, from the same N)", column(&|m| m[2])),
        ("L s − own α", column(&|m| m[2] - m[1])),
        ("L s − θ₀", column(&|m| m[2] - m[0])),
        ("own α − θ₀", column(&|m| m[1] - m[0])),
    ];
    let mut text = String::new();
    writeln!(
        text,
        "{} held-out tasks per seed, {} seeds, one session of {} trajectories each ({}): mean over tasks, then mean and 95% interval over seeds",
        args.tasks,
        means.len(),
        experiment.learning.trajectories,
        if experiment.evaluation.exact { "closed-form J" } else { "Monte Carlo J" }
    )?;
    for (name, iv) in &rows {
        writeln!(text, "  {name:<40} {:+.5} [{:+.5}, {:+.5}]", iv.mean, iv.low, iv.high)?;
    }
    print!("{text}");
    let json = serde_json::json!({
        "held_out_tasks": args.tasks,
        "trajectories": experiment.learning.trajectories,
        "exact": experiment.evaluation.exact,
        "per_seed": means,
        "rows": rows.iter().map(|(name, iv)| serde_json::json!({ "what": name, "interval": iv })).collect::<Vec<_>>(),
        "method": "per seed, held-out task indices T.. of the run's seed; one session of N trajectories of θ₀: α = one base-learner step, Γ of the session batch, s fitted against the final basis L by the learner's lasso; J of θ₀, α and L s (mean over tasks); then paired differences over seeds with Student's t",
    });
    write_atomic(&args.dir.join("fewshot.json"), serde_json::to_string_pretty(&json)?.as_bytes())?;
    eprintln!("wrote {}/fewshot.json", args.dir.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynamics::Domain;

    fn lq(mu: f64) -> ValidExperiment {
        let mut e =
            ValidExperiment::load(&crate::experiment::experiment_path(Domain::Lq)).unwrap().into_inner();
        e.pgella.mu = mu;
        e.check().unwrap()
    }

    /// A learned.json seed entry whose final basis is `rows` (d rows of k columns).
    fn seed_with(rows: &[Vec<f64>]) -> serde_json::Value {
        serde_json::json!({ "seed": 11, "fractions": [{ "fraction": 1.0, "basis": rows }] })
    }

    #[test]
    fn with_the_identity_as_basis_the_encoding_is_the_tasks_own_alpha() {
        let e = lq(1e-12);
        let d = e.dim();
        let identity: Vec<Vec<f64>> =
            (0..d).map(|i| (0..d).map(|j| f64::from(u8::from(i == j))).collect()).collect();
        let [start, own, encoded] = seed_means(&e, &seed_with(&identity), 4).unwrap();
        assert!((encoded - own).abs() <= 1e-6 * own.abs(), "L = I: L s {encoded} vs α {own}");
        assert!(own > start, "one eNAC step from θ₀ improves it: {own} vs {start}");
        // A basis of the wrong size is refused, naming both.
        let message = format!("{:#}", seed_means(&e, &seed_with(&identity[..3]), 1).unwrap_err());
        assert!(message.contains("the basis is 3×20, the experiment's d is 20"), "{message}");
    }

    #[test]
    fn a_planted_basis_removes_the_noise_outside_its_span() {
        // The run's planted span in θ's layout (θ*'s coordinates: −U_j, no bias), as a basis.
        // With little shrinkage: at lq.toml's μ = 1e-2 the lasso shrinks a step this small
        // (½ αᵀΓα ≈ ε = 0.01 from θ₀ = 0) by more than the projection gains, and L s ends
        // below α even with the true span (measured: −1.57329 against −1.57300).
        let e = lq(1e-5);
        let (p, d) = (4, e.dim());
        let family = e.ranges().family(11).unwrap().unwrap();
        let rows: Vec<Vec<f64>> = (0..d)
            .map(|r| {
                let (j, i) = (r / (p + 1), r % (p + 1));
                family.u.iter().map(|u| if i == p { 0.0 } else { -u[j][i] }).collect()
            })
            .collect();
        let [_, own, encoded] = seed_means(&e, &seed_with(&rows), 30).unwrap();
        assert!(encoded > own, "the planted span: L s {encoded} vs own α {own}");
    }
}
