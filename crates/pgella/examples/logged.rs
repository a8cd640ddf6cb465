//! A lifelong run from logged trajectories, stopped half way, checkpointed, restored and
//! finished: the resumed learner ends bit-identical to one that never stopped.
//!
//! The "logs" are recorded rollouts of eight sampled mass-spring-damper tasks (state, action,
//! reward and termination per step, as a robot would log them). Each session turns one task's
//! log into the estimator's input with `Batch::from_trajectories`, knowing nothing of this
//! workspace's internal conventions, and hands it to `Learner::session_from_batch`.
//!
//! `cargo run -p pgella --example logged`

use dynamics::{Domain, Environment};
use pgella::{Config, Learner};
use policy_gradient::{
    Batch, Features, LinearGaussianPolicy, PolicyGradient, StepRule, Stream, rollout_recorded,
};

const TASKS: usize = 8;
const ROUNDS: usize = 4;
const HORIZON: usize = 100;

/// Session `round` of every task, in order, on `learner`.
fn run_round(learner: &mut Learner, round: usize) -> Result<(), Box<dyn std::error::Error>> {
    let base = PolicyGradient::enac(30, HORIZON).with_step(StepRule::KlBounded { epsilon: 0.05 });
    for t in 0..TASKS {
        let task = Domain::MassSpring.sample(t as u64);
        let key = format!("spring {t}");
        // The policy the robot ran: the learner's current θ(t) = L s(t) (zero on a first visit).
        let mut sampling = LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, 2, vec![1.0])?;
        sampling.theta = learner.policy_or_zero(&key);
        let stream = Stream { seed: 11, task: t as u64, iteration: round as u64 };
        let logs = rollout_recorded(&task, &sampling, stream, 30, &mut Batch::new(30, HORIZON, 0.99))?;
        // From the logs alone: states, actions, rewards, termination; and the task's goal.
        let batch =
            Batch::from_trajectories(&sampling, task.goal(), &logs, HORIZON, 0.99, task.worst_reward())?;
        let report = learner.session_from_batch(&key, &batch, &sampling, &base)?;
        if t == 0 {
            println!(
                "round {round}: {key} sampled average reward {:.4}, ‖ΔL‖ {:.3e}",
                report.sampled_reward.unwrap_or(f64::NAN),
                report.basis_change
            );
        }
    }
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let config = Config::new(2, 1e-3, 1e-4).with_seed(5).check()?;
    let mut uninterrupted = Learner::new(config, 3)?;
    for round in 0..ROUNDS {
        run_round(&mut uninterrupted, round)?;
    }

    let folder = tempfile::tempdir()?;
    let path = folder.path().join("learner.ckpt");
    let mut first = Learner::new(config, 3)?;
    for round in 0..ROUNDS / 2 {
        run_round(&mut first, round)?;
    }
    first.checkpoint(&path)?;
    drop(first);
    println!(
        "checkpointed after {} rounds to {} ({} bytes)",
        ROUNDS / 2,
        path.display(),
        std::fs::metadata(&path)?.len()
    );
    let mut resumed = Learner::restore(&path)?;
    for round in ROUNDS / 2..ROUNDS {
        run_round(&mut resumed, round)?;
    }

    let basis = |l: &Learner| {
        let b = l.basis();
        (0..b.ncols()).flat_map(|j| (0..b.nrows()).map(move |i| b[(i, j)].to_bits())).collect::<Vec<_>>()
    };
    assert_eq!(basis(&resumed), basis(&uninterrupted), "the resumed basis is bit-identical");
    for t in 0..TASKS {
        let key = format!("spring {t}");
        assert_eq!(resumed.policy(&key), uninterrupted.policy(&key));
    }
    println!(
        "resumed run: {} tasks, {} sessions, L bit-identical to the uninterrupted run",
        resumed.task_count(),
        resumed.sessions()
    );
    println!("θ(spring 0) = L s = {:?}", resumed.policy("spring 0").expect("a task it has seen"));
    Ok(())
}
