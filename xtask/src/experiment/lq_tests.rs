//! The `lq` domain through the experiment layer: its optional keys, its exact measurements
//! against the closed form and against Monte Carlo, and what `learned.json` records of it.

use dynamics::{AnyTask, Domain};
use policy_gradient::{Batch, Features, LinearGaussianPolicy, Stream, Summaries, rollout};

use super::progress::Progress;
use super::protocol::{CurveInputs, Start, evaluate_tasks, experiment_path, seed_tasks};
use super::{Experiment, ValidExperiment};

fn lq() -> ValidExperiment {
    ValidExperiment::load(&experiment_path(Domain::Lq)).expect("lq.toml loads")
}

fn sm_text() -> String {
    std::fs::read_to_string(experiment_path(Domain::MassSpring)).unwrap()
}

#[test]
fn the_optional_keys_are_checked_and_stay_out_of_other_experiments_fingerprints() {
    let text = sm_text().replace("controls = true", "controls = true\nexact = true");
    let message = format!("{:#}", ValidExperiment::parse(&text).unwrap_err());
    assert!(message.contains("key `evaluation.exact` = true: only `lq`"), "{message}");
    let text = sm_text().replace("visit_rate = 0.1", "visit_rate = 0.1\ntraining_max_step = -1");
    let message = format!("{:#}", ValidExperiment::parse(&text).unwrap_err());
    assert!(message.contains("key `learning.training_max_step` = -1"), "{message}");
    // Unset, they are not serialized: every earlier run's fingerprint and shared-curve key holds.
    let sm = ValidExperiment::parse(&sm_text()).unwrap();
    let json = serde_json::to_string(&*sm).unwrap();
    assert!(!json.contains("exact") && !json.contains("training_max_step"), "{json}");
    let lq = lq();
    assert!(lq.evaluation.exact && lq.learning.training_max_step == Some(0.2));
    assert_eq!((lq.state_dim(), lq.action_dim(), lq.dim()), (4, 4, 20));
}

/// An experiment of `tasks` lq tasks whose evaluation measures once, at iteration 0.
fn at_start(exact: bool, episodes: usize) -> ValidExperiment {
    let mut e: Experiment = lq().into_inner();
    e.tasks = 4;
    e.seeds = 1;
    e.evaluation.iterations = 1;
    e.evaluation.every = 1;
    e.evaluation.episodes = episodes;
    e.evaluation.exact = exact;
    e.check().unwrap()
}

#[test]
fn exact_measurements_are_the_closed_form_and_monte_carlo_agrees_with_them() {
    let exact = at_start(true, 1);
    let (seed, tasks, _) = seed_tasks(&exact, 0).unwrap();
    // From θ* moved a little, so that the start is neither zero nor the optimum.
    let starts: Vec<Vec<f64>> = tasks
        .iter()
        .map(|t| {
            let AnyTask::Lq(lq) = t else { panic!("an lq task") };
            lq.system.theta_star().iter().enumerate().map(|(i, v)| v + 0.05 * (i % 3) as f64 - 0.05).collect()
        })
        .collect();
    let start = Start::Parameters(starts.clone());
    let progress = Progress::new();
    let (_, values) =
        evaluate_tasks(&CurveInputs::new(&exact, &tasks, &start, seed), &|| progress.advance(1)).unwrap();
    let sigma = &exact.policy.sigma;
    let horizon = exact.evaluation.horizon;
    for (t, task) in tasks.iter().enumerate() {
        let AnyTask::Lq(lq) = task else { unreachable!() };
        let closed = lq.expected_average_reward_of(&starts[t], sigma, horizon);
        assert_eq!(values[t][0].average_reward.to_bits(), closed.to_bits(), "task {t}");
        assert_eq!(values[t][0].in_bounds, 1.0);
    }
    // Monte Carlo with 4000 episodes: within 4.5 standard errors (the episodes' spread measured
    // on a batch of the same size).
    let monte_carlo = at_start(false, 4000);
    let (_, sampled) =
        evaluate_tasks(&CurveInputs::new(&monte_carlo, &tasks, &start, seed), &|| progress.advance(1))
            .unwrap();
    for (t, task) in tasks.iter().enumerate() {
        let mut policy =
            LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, 4, sigma.clone()).unwrap();
        policy.theta.clone_from(&starts[t]);
        let mut batch = Batch::new(4000, horizon, 1.0).with_summaries(Summaries::Rewards);
        rollout(task, &policy, Stream { seed: 77, task: t as u64, iteration: 0 }, 4000, &mut batch).unwrap();
        let r: Vec<f64> = batch.trajectories.iter().map(|x| x.average_reward).collect();
        let mean = r.iter().sum::<f64>() / r.len() as f64;
        let se = (r.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (r.len() - 1) as f64 / r.len() as f64)
            .sqrt();
        let z = (sampled[t][0].average_reward - values[t][0].average_reward) / se;
        assert!(
            z.abs() <= 4.5,
            "task {t}: Monte Carlo {} vs exact {} (z = {z:.2})",
            sampled[t][0].average_reward,
            values[t][0].average_reward
        );
    }
}

#[test]
fn a_runs_tasks_lie_in_the_span_its_learned_json_records() {
    let e = at_start(true, 1);
    let (seed, tasks, _) = seed_tasks(&e, 0).unwrap();
    let family = e.ranges().family(seed).unwrap().expect("lq has a planted span");
    for task in &tasks {
        let AnyTask::Lq(lq) = task else { unreachable!() };
        let a: Vec<f64> = lq.system.a.iter().flatten().copied().collect();
        let mut residual = a.clone();
        for u in &family.u {
            let u: Vec<f64> = u.iter().flatten().copied().collect();
            let c: f64 = a.iter().zip(&u).map(|(x, y)| x * y).sum();
            residual.iter_mut().zip(&u).for_each(|(r, y)| *r -= c * y);
        }
        assert!(residual.iter().map(|r| r * r).sum::<f64>().sqrt() < 1e-12);
    }
    // Another base seed, another span.
    let other = e.clone().with_seed(e.seed + 1);
    let (other_seed, _, _) = seed_tasks(&other, 0).unwrap();
    assert_ne!(other.ranges().family(other_seed).unwrap(), Some(family));
}

/// The dotted keys of a serialized experiment's tables (not `ranges`, which is the domain's; a
/// table's values, such as `pgella.first_visit`, are leaves).
fn keys(value: &serde_json::Value, prefix: &str, out: &mut Vec<String>) {
    if let serde_json::Value::Object(map) = value {
        for (k, v) in map {
            let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            if v.is_object() && prefix.is_empty() && key != "ranges" {
                keys(v, &key, out);
            } else {
                out.push(key);
            }
        }
    }
}

/// `OPTIONAL_KEYS` is exactly the keys the serialized experiment drops at their defaults: an
/// `lq` experiment with every option set serializes them all, and the SM file without them.
#[test]
fn the_optional_keys_are_the_ones_left_out_at_their_defaults() {
    let mut all: Experiment = lq().into_inner();
    all.base.estimator = super::config::EstimatorKind::Reinforce;
    all.evaluation.refit_s = true;
    let mut with = Vec::new();
    keys(&serde_json::to_value(&all).unwrap(), "", &mut with);
    let mut without = Vec::new();
    keys(&serde_json::to_value(&*ValidExperiment::parse(&sm_text()).unwrap()).unwrap(), "", &mut without);
    let mut dropped: Vec<String> = with.into_iter().filter(|k| !without.contains(k)).collect();
    dropped.sort();
    let mut listed: Vec<String> = super::config::OPTIONAL_KEYS.iter().map(|k| (*k).to_string()).collect();
    listed.sort();
    assert_eq!(dropped, listed);
}
