//! The protocol's own tests: the learned starts and per-task values, resume, refusals.

use pgella::Learner;
use policy_gradient::{
    AnyEstimator, Features, LinearGaussianPolicy, PolicyGradient, StepRule, Stream, evaluate_detailed,
};
use records::derive_seed;

use super::super::config::AlphaKind;
use super::super::state;
use super::checkpoints::LearningProgress;
use super::checkpoints::pretrain;
use super::tasks::session_order;
use super::*;

fn quick_sm() -> ValidExperiment {
    ValidExperiment::load(&experiment_path(Domain::MassSpring)).expect("sm.toml loads").quick().unwrap()
}

fn scratch(name: &str) -> PathBuf {
    super::super::scratch("protocol", name)
}

/// `learned.json` holds the policies the curves started from, and `curves_by_task.csv`
/// the per-task values whose means are `curves.csv`: evaluating the file's `θ(t)` of the
/// 100% basis on the evaluation stream of iteration 0 gives the `pgella_100` value of that
/// task at iteration 0, bit for bit, and each curve point is the mean of its tasks'.
#[test]
fn learned_json_holds_the_starting_policies_and_by_task_values_average_to_the_curves() {
    let experiment = quick_sm();
    let dir = scratch("learned");
    let outcome = run(&experiment, &dir, false, &Progress::new()).unwrap();
    super::super::outputs::write_learned(&dir, &experiment, &outcome.learned).unwrap();
    super::super::outputs::write_curves_by_task(&dir, &outcome.curves).unwrap();
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("learned.json")).unwrap()).unwrap();
    let (seed, tasks, _) = seed_tasks(&experiment, 0).unwrap();
    assert_eq!(json["seeds"][0]["seed"].as_u64(), Some(seed));
    let full = json["seeds"][0]["fractions"].as_array().unwrap().last().unwrap().clone();
    assert_eq!(full["fraction"].as_f64(), Some(1.0));
    let curve = outcome.curves.iter().find(|c| c.name == "pgella_100" && c.seed == 0).unwrap();
    for (t, task) in tasks.iter().enumerate() {
        let entry = &full["tasks"][t];
        assert_eq!(entry["observed"].as_bool(), Some(true));
        let theta: Vec<f64> = serde_json::from_value(entry["theta"].clone()).unwrap();
        let mut policy = template(&experiment.policy.sigma, task).unwrap();
        policy.theta = theta;
        let stream = Stream { seed: derive_seed(seed, EVALUATION, 0), task: t as u64, iteration: 0 };
        let ev = &experiment.evaluation;
        let value = evaluate_detailed(task, &policy, stream, ev.episodes, ev.horizon).unwrap();
        assert_eq!(value.average_reward.to_bits(), curve.by_task[t][0].to_bits(), "task {t}");
    }
    for c in &outcome.curves {
        assert_eq!(c.by_task.len(), experiment.tasks);
        for (i, (_, v)) in c.points.iter().enumerate() {
            let mean = c.by_task.iter().map(|v| v[i]).sum::<f64>() / experiment.tasks as f64;
            assert_eq!(mean.to_bits(), v.to_bits(), "{} point {i}", c.name);
        }
    }
    let csv = std::fs::read_to_string(dir.join("curves_by_task.csv")).unwrap();
    let points: usize = outcome.curves.iter().map(|c| c.points.len()).sum();
    assert_eq!(csv.lines().count(), 1 + points * experiment.tasks);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The tasks of a curve that start where standard eNAC does take eNAC's values instead of
/// being run again, and every curve is still what running each task from its start gives:
/// each curve of a seed, recomputed here from the learned starts with nothing taken over,
/// equals the run's bit for bit.
#[test]
fn tasks_that_start_where_enac_does_take_its_values_and_change_nothing() {
    let experiment = quick_sm();
    let dir = scratch("reused-tasks");
    let outcome = run(&experiment, &dir, false, &Progress::new()).unwrap();
    let learned = &outcome.learned[0];
    let (seed, tasks) = (learned.seed, &learned.tasks);
    let space = experiment.evaluation.space;
    let mut reused = 0;
    for curve in outcome.curves.iter().filter(|c| c.seed == 0) {
        let starts = match curve.name.as_str() {
            "pg" => Start::Parameters(learned.initial.clone()),
            OWN_ALPHA => Start::Parameters(learned.snapshots.own_alpha.clone()),
            RANDOM_BASIS_CURVE => learned.snapshots.random.start(space, &learned.initial),
            name => {
                let names = fraction_names(&experiment.evaluation.fractions);
                let snapshot = &learned.snapshots.bases[names.iter().position(|n| n == name).unwrap()];
                let start = snapshot.start(space, &learned.initial);
                if let Start::Parameters(theta) = &start {
                    reused += (0..tasks.len()).filter(|&t| same_bits(&theta[t], &learned.initial[t])).count();
                }
                start
            }
        };
        let (_, values) =
            evaluate_tasks(&CurveInputs::new(&experiment, tasks, &starts, seed), &|| ()).unwrap();
        for (t, v) in values.iter().enumerate() {
            let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            let fresh: Vec<f64> = v.iter().map(|e| e.average_reward).collect();
            assert_eq!(bits(&fresh), bits(&curve.by_task[t]), "{} task {t}", curve.name);
            let fresh: Vec<f64> = v.iter().map(|e| e.in_bounds).collect();
            assert_eq!(bits(&fresh), bits(&curve.by_task_in_bounds[t]), "{} task {t}", curve.name);
        }
    }
    // The bases of 10, 30 and 50% of 6 tasks leave 5, 4 and 3 of them unobserved.
    assert!(reused >= 5, "{reused} tasks took eNAC's values");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The base learner is the config's: REINFORCE runs the same protocol with its own
/// estimates (other curves than eNAC's on the same streams), its fingerprint differs from
/// eNAC's, and an eNAC file's fingerprint is that of the file without the key.
#[test]
fn the_base_learner_is_chosen_in_the_config() {
    let enac = quick_sm();
    let text = std::fs::read_to_string(experiment_path(Domain::MassSpring)).unwrap();
    assert!(text.contains("estimator = \"enac\"\n"));
    let with = |line: &str| {
        let text = text.replacen("estimator = \"enac\"\n", line, 1);
        ValidExperiment::parse(&text).and_then(|e| e.quick())
    };
    let without = with("").unwrap();
    assert_eq!(*without, *enac);
    assert_eq!(fingerprint(&without), fingerprint(&enac));
    let reinforce = with("estimator = \"reinforce\"\n").unwrap();
    assert_eq!(reinforce.base.estimator(), AnyEstimator::Reinforce(policy_gradient::Reinforce));
    assert_ne!(fingerprint(&reinforce), fingerprint(&enac));
    let (dir_a, dir_b) = (scratch("enac"), scratch("reinforce"));
    let a = run(&enac, &dir_a, false, &Progress::new()).unwrap();
    let b = run(&reinforce, &dir_b, false, &Progress::new()).unwrap();
    let start = |o: &Outcome| o.curves.iter().find(|c| c.name == "pg" && c.seed == 0).unwrap().points.clone();
    // The same start (iteration 0, before any step), different learning after it.
    assert_eq!(start(&a)[0], start(&b)[0]);
    assert_ne!(start(&a)[1..], start(&b)[1..]);
    let summary = super::super::outputs::summarize(&reinforce, &b.curves, &b.learning);
    let report = super::super::outputs::report(&reinforce, &summary, &b.timing, true);
    assert!(report.contains("Standard REINFORCE") && !report.contains("eNAC"), "{report}");
    let message = format!("{:#}", with("estimator = \"npg\"\n").unwrap_err());
    assert!(message.contains("npg"), "{message}");
    let _ = (std::fs::remove_dir_all(dir_a), std::fs::remove_dir_all(dir_b));
}

/// The recorded seconds of the units in `dir/state` whose file names start with `prefix`.
fn unit_seconds(dir: &Path, prefix: &str) -> f64 {
    std::fs::read_dir(dir.join("state"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with(prefix))
        .map(|p| {
            let text = std::fs::read_to_string(p).unwrap();
            let value: serde_json::Value = serde_json::from_str(text.split_once('\n').unwrap().1).unwrap();
            value["time"]["seconds"].as_f64().unwrap()
        })
        .sum()
}

#[test]
fn passes_repeat_the_round_and_the_first_round_is_the_papers() {
    let one = session_order(30, 7, 1);
    let three = session_order(30, 7, 3);
    assert_eq!(three[..one.len()], one[..]);
    // Three rounds, each ending at the session that completes it.
    let mut rounds = 0;
    let mut seen = [false; 30];
    for &t in &three {
        seen[t] = true;
        if seen.iter().all(|s| *s) {
            rounds += 1;
            seen = [false; 30];
        }
    }
    assert_eq!(rounds, 3);
    assert!(seen.iter().all(|s| !*s), "the order ends with a completed round");
}

#[test]
fn trained_alpha_keeps_each_tasks_best_rate_and_the_policy_it_reached() {
    let mut experiment = quick_sm().into_inner();
    experiment.tasks = 2;
    experiment.learning.alpha = AlphaKind::Trained;
    experiment.learning.training_iterations = 4;
    experiment.learning.training_trajectories = 10;
    experiment.learning.training_rates = vec![0.01, 0.3, 30.0];
    let experiment = experiment.check().unwrap();
    let (seed, tasks, initial) = seed_tasks(&experiment, 0).unwrap();
    let dir = scratch("pretrain");
    let progress = Progress::new();
    let phase = Phase {
        experiment: &experiment,
        tasks: &tasks,
        initial: &initial,
        seed,
        prefix: dir.join("seed0-learning"),
        fingerprint: fingerprint(&experiment),
        resume: false,
        progress: &progress,
    };
    let trained = pretrain(&phase).unwrap();
    assert_eq!(trained.trajectories, 2 * 3 * 4 * 10);
    // Independently: every rate from the default policy on the same streams, scored by the
    // mean sampled reward over its iterations.
    for (t, task) in tasks.iter().enumerate() {
        let mut results = Vec::new();
        for &rate in &experiment.learning.training_rates {
            let pg = PolicyGradient {
                estimator: experiment.base.estimator(),
                step: StepRule::Fixed { size: rate },
                trajectories: 10,
                horizon: experiment.learning.training_horizon,
                gamma: experiment.base.gamma,
            };
            let mut policy =
                LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, 2, vec![1.0]).unwrap();
            let mut batch = pg.batch();
            let mut rewards = Vec::new();
            for it in 0..4 {
                let stream =
                    Stream { seed: derive_seed(seed, PRETRAINING, 0), task: t as u64, iteration: it };
                rewards.push(pg.iterate(task, &mut policy, stream, &mut batch).unwrap().average_reward);
            }
            results.push((rewards.iter().sum::<f64>() / 4.0, policy.theta, rate));
        }
        let best = results.iter().max_by(|a, b| a.0.total_cmp(&b.0)).unwrap();
        assert_eq!(trained.rates[t], best.2, "task {t}");
        assert_eq!(trained.policies[t], best.1, "task {t}");
    }
    // The learning phase then counts the training in its budget, and its first visits
    // start from the trained policies with one small fixed step.
    let snapshots = learning_phase(&phase).unwrap();
    assert_eq!(
        snapshots.trajectories,
        trained.trajectories + (snapshots.sessions * experiment.learning.trajectories) as u64
    );
    for t in 0..2 {
        let moved: f64 = snapshots.own_alpha[t]
            .iter()
            .zip(&trained.policies[t])
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt();
        assert!(moved > 0.0, "task {t} did not move from its trained policy");
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn an_interrupted_run_resumes_to_the_same_curves_and_counts_all_its_time() {
    let experiment = quick_sm();
    let progress = Progress::new();
    let dir = scratch("resumed");
    let original = run(&experiment, &dir, false, &progress).unwrap();
    assert!(original.timing.seconds > 0.0);
    // Nothing is recomputed on a complete state, and the time reported is the original run's.
    let again = run(&experiment, &dir, true, &progress).unwrap();
    assert_eq!(again.timing, original.timing);

    // Interrupt after the first seed: drop the second seed's units, then resume.
    let dropped = unit_seconds(&dir, "seed1-");
    for entry in std::fs::read_dir(dir.join("state")).unwrap() {
        let path = entry.unwrap().path();
        if path.file_name().unwrap().to_string_lossy().starts_with("seed1-") {
            std::fs::remove_file(path).unwrap();
        }
    }
    let resumed = run(&experiment, &dir, true, &progress).unwrap();
    assert_eq!(resumed.curves, original.curves);
    // The kept units keep their recorded time; the recomputed ones add their new time.
    let expected = original.timing.seconds - dropped + unit_seconds(&dir, "seed1-");
    assert!(
        (resumed.timing.seconds - expected).abs() <= 1e-9 * expected,
        "{} vs {expected}",
        resumed.timing.seconds
    );
    assert_eq!(resumed.timing.threads, vec![rayon::current_num_threads()]);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn state_without_a_required_field_is_refused_by_name() {
    let experiment = quick_sm();
    let progress = Progress::new();
    let dir = scratch("missing-field");
    run(&experiment, &dir, false, &progress).unwrap();
    let path = dir.join("state").join("seed0-pg.json");
    let fp = fingerprint(&experiment);
    let mut value: serde_json::Value = load(&path, true, fp).unwrap().unwrap();
    value.as_object_mut().unwrap().remove("time");
    save(&path, fp, &value).unwrap();
    let message = format!("{:#}", run(&experiment, &dir, true, &progress).unwrap_err());
    assert!(message.contains("seed0-pg.json") && message.contains("missing field `time`"), "{message}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn state_from_another_unit_another_run_or_edited_is_refused_on_resume() {
    let experiment = quick_sm();
    let progress = Progress::new();
    let dir = scratch("foreign");
    run(&experiment, &dir, false, &progress).unwrap();
    let state = dir.join("state");
    let refused = |what: &str| {
        let message = format!("{:#}", run(&experiment, &dir, true, &progress).unwrap_err());
        assert!(message.contains(what), "expected {what:?} in {message}");
    };
    // Swapped seeds: each file holds the other's unit.
    let (a, b) = (state.join("seed0-learning.json"), state.join("seed1-learning.json"));
    let (text_a, text_b) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    std::fs::write(&a, &text_b).unwrap();
    std::fs::write(&b, &text_a).unwrap();
    refused("holds unit `seed1-learning`, not `seed0-learning`");
    std::fs::write(&a, &text_a).unwrap();
    std::fs::write(&b, &text_b).unwrap();
    // A copied curve (this used to crash the summary).
    let pg0 = std::fs::read(state.join("seed0-pg.json")).unwrap();
    std::fs::write(state.join("seed1-pg.json"), &pg0).unwrap();
    refused("holds unit `seed0-pg`, not `seed1-pg`");
    // One digit edited in a curve.
    let other = scratch("foreign-other");
    run(&experiment, &other, false, &progress).unwrap();
    let pg1 = std::fs::read(other.join("state/seed1-pg.json")).unwrap();
    let text = String::from_utf8(pg1.clone()).unwrap();
    let at = text.find("\"points\":[[0,-").unwrap() + 14;
    let mut edited = pg1.clone();
    edited[at] = if edited[at] == b'1' { b'2' } else { b'1' };
    std::fs::write(state.join("seed1-pg.json"), &edited).unwrap();
    refused("checksum does not match");
    std::fs::write(state.join("seed1-pg.json"), &pg1).unwrap();
    // The same unit from a run with another base seed.
    let seed9 = experiment.clone().with_seed(9);
    let other = scratch("foreign-seed9");
    run(&seed9, &other, false, &progress).unwrap();
    std::fs::copy(other.join("state/seed1-pg.json"), state.join("seed1-pg.json")).unwrap();
    refused("another configuration or base seed");
    std::fs::write(state.join("seed1-pg.json"), &pg1).unwrap();
    // Restored, the run resumes.
    run(&experiment, &dir, true, &progress).unwrap();
    let _ = std::fs::remove_dir_all(dir);
    let _ = std::fs::remove_dir_all(other);
    let _ = std::fs::remove_dir_all(scratch("foreign-other"));
}

#[test]
fn a_second_run_without_resume_is_refused_and_destroys_nothing() {
    let experiment = quick_sm();
    let progress = Progress::new();
    let dir = scratch("again");
    let first = run(&experiment, &dir, false, &progress).unwrap();
    let before = std::fs::read(dir.join("state/seed0-pg.json")).unwrap();
    let message = format!("{:#}", run(&experiment, &dir, false, &progress).unwrap_err());
    assert!(message.contains("saved units of an earlier run; pass --resume"), "{message}");
    assert_eq!(std::fs::read(dir.join("state/seed0-pg.json")).unwrap(), before);
    assert_eq!(run(&experiment, &dir, true, &progress).unwrap().curves, first.curves);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_checkpoint_that_is_not_the_one_the_progress_was_written_with_is_refused() {
    let experiment = quick_sm();
    let (seed, tasks, initial) = seed_tasks(&experiment, 0).unwrap();
    let dir = scratch("checkpoint");
    std::fs::create_dir_all(&dir).unwrap();
    let progress = Progress::new();
    let phase = Phase {
        experiment: &experiment,
        tasks: &tasks,
        initial: &initial,
        seed,
        prefix: dir.join("seed0-learning"),
        fingerprint: fingerprint(&experiment),
        resume: true,
        progress: &progress,
    };
    // A learner's checkpoint from elsewhere, beside a progress file that names another.
    let mut learner =
        Learner::new(experiment.pgella_config(derive_seed(seed, LEARNING, 0)).unwrap(), experiment.dim())
            .unwrap();
    learner.checkpoint(&dir.join("seed0-learning.ckpt")).unwrap();
    let saved = LearningProgress { done: 0, checkpoint_crc32: 0, bases: Vec::new(), seconds: 0.0 };
    save(&dir.join("seed0-learning-progress.json"), phase.fingerprint, &saved).unwrap();
    let message = format!("{:#}", learning_phase(&phase).unwrap_err());
    assert!(message.contains("is not the checkpoint"), "{message}");
    // With the right checksum it resumes (from zero sessions, to the same result).
    let right = LearningProgress {
        checkpoint_crc32: state::file_crc(&dir.join("seed0-learning.ckpt")).unwrap(),
        ..saved
    };
    save(&dir.join("seed0-learning-progress.json"), phase.fingerprint, &right).unwrap();
    let resumed = learning_phase(&phase).unwrap();
    let fresh = learning_phase(&Phase { resume: false, ..phase }).unwrap();
    // Equal but for their wall times.
    let time = UnitTime { seconds: 0.0, threads: 0 };
    assert_eq!(Snapshots { time, ..resumed }, Snapshots { time, ..fresh });
    let _ = std::fs::remove_dir_all(dir);
}
