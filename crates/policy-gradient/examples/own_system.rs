//! eNAC on your own system: a damped pendulum that a linear-Gaussian policy learns to move from
//! hanging at rest towards 0.5 rad (60 iterations; the reward rises from about −0.26 to
//! −0.07), then one learned trajectory recorded and printed.
//!
//! `cargo run -p policy-gradient --example own_system`

use dynamics::{NegativeQuadratic, System, Task};
use policy_gradient::{
    Batch, Features, LinearGaussianPolicy, PolicyGradient, StepRule, Stream, evaluate, rollout_recorded,
};

/// `θ̈ = −(g/l) sin θ − c θ̇ + u`.
struct Pendulum {
    /// `g/l`, s⁻².
    stiffness: f64,
    /// `c`, s⁻¹.
    damping: f64,
}

impl System for Pendulum {
    fn state_dim(&self) -> usize {
        2
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn derivative(&self, x: &[f64], u: &[f64], dx: &mut [f64]) {
        dx[0] = x[1];
        dx[1] = -self.stiffness * x[0].sin() - self.damping * x[1] + u[0];
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // Bounds |θ − 0.5| ≤ 3 rad and |θ̇| ≤ 10 rad/s; 50 ms control period, two RK4 substeps;
    // starts near hanging at rest; the reward weighs the angle error above the rate's.
    let task = Task::new(Pendulum { stiffness: 9.81, damping: 0.5 }, 0.05, vec![3.0, 10.0])?
        .with_goal(vec![0.5, 0.0])?
        .with_initial(vec![0.0, 0.0], vec![0.05, 0.05])?
        .with_substeps(2)?
        .with_reward(NegativeQuadratic { weights: vec![1.0, 0.1] })?;
    let mut policy = LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, 2, vec![1.0])?;
    let learner = PolicyGradient::enac(20, 100).with_step(StepRule::KlBounded { epsilon: 0.05 });
    let score =
        |p: &LinearGaussianPolicy| evaluate(&task, p, Stream { seed: 9, task: 0, iteration: 0 }, 100, 100);

    let before = score(&policy)?;
    let iterations = learner.train(&task, &mut policy, 1, 60)?;
    let after = score(&policy)?;
    for (i, it) in iterations.iter().enumerate().filter(|(i, _)| i % 10 == 0) {
        println!("iteration {i:>2}: average reward {:.4}", it.average_reward);
    }
    println!("evaluated over 100 episodes: {before:.4} before, {after:.4} after");
    println!("θ = {:?} (weights of θ − 0.5, θ̇ and the bias)", policy.theta);
    assert!(after > before, "eNAC improved the policy");

    // One trajectory of the learned policy, recorded: states, actions, rewards, termination.
    let mut batch = Batch::new(1, 100, 0.99);
    let recorded =
        rollout_recorded(&task, &policy, Stream { seed: 2, task: 0, iteration: 0 }, 1, &mut batch)?;
    let trajectory = &recorded[0];
    println!("t (s)    θ (rad)   θ̇ (rad/s)   u");
    for h in (0..trajectory.steps()).step_by(10) {
        let (x, u) = (&trajectory.states[2 * h..2 * h + 2], trajectory.actions[h]);
        println!("{:<6.2} {:>9.3} {:>11.3} {:>7.3}", h as f64 * task.dt, x[0], x[1], u);
    }
    println!("left the bounds: {}", trajectory.terminated);
    Ok(())
}
