//! The `lq` domain's planted family (SPEC.md §4): its closed-form expected average reward
//! against Monte Carlo rollouts, the optimality of `θ* = −A`, and that every task lies in its
//! run's planted span.
//!
//! The Monte Carlo comparison is a z-test on the standard error of the mean over trajectories,
//! with `|z| ≤ 4.5` (a false-failure rate below 1e-5 per comparison; the seeds are fixed, so a
//! run either always passes or always fails). It fails when the process noise is left out of
//! either side, which the test checks.

use dynamics::lq::{LqRanges, LqTask};
use dynamics::{AnyRanges, AnyTask, Domain, Environment};
use policy_gradient::{Batch, Features, LinearGaussianPolicy, Stream, Summaries, rollout};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const HORIZON: usize = 20;

fn lq(task: &AnyTask) -> &LqTask {
    let AnyTask::Lq(t) = task else { panic!("an lq task") };
    t
}

/// Mean and standard error of the per-trajectory average reward of `theta` over `count`
/// trajectories.
fn monte_carlo(task: &AnyTask, theta: &[f64], sigma: f64, count: usize) -> (f64, f64) {
    let p = task.state_dim();
    let mut policy = LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, p, vec![sigma; p]).unwrap();
    policy.theta = theta.to_vec();
    let mut batch = Batch::new(count, HORIZON, 1.0).with_summaries(Summaries::Rewards);
    rollout(task, &policy, Stream { seed: 9, task: 1, iteration: 0 }, count, &mut batch).unwrap();
    let values: Vec<f64> = batch.trajectories.iter().map(|t| t.average_reward).collect();
    let mean = values.iter().sum::<f64>() / count as f64;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (count - 1) as f64;
    (mean, (var / count as f64).sqrt())
}

#[test]
fn the_closed_form_agrees_with_monte_carlo_and_the_noise_matters() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let task = Domain::Lq.sample(2);
    let t = lq(&task);
    let p = task.state_dim();
    let d = p * (p + 1);
    for (k, scale) in [0.0, 0.2, 0.5].into_iter().enumerate() {
        // Around θ* (a stable closed loop) and at θ = 0 (A's own dynamics, ‖A‖_F ≤ 0.9).
        let mut theta = if k == 0 { vec![0.0; d] } else { t.system.theta_star() };
        for v in &mut theta {
            *v += scale * rng.random_range(-0.3..=0.3);
        }
        let exact = t.expected_average_reward_of(&theta, &[0.5; 4][..p], HORIZON);
        let (mean, se) = monte_carlo(&task, &theta, 0.5, 40_000);
        let z = (mean - exact) / se;
        assert!(z.abs() <= 4.5, "θ {k}: Monte Carlo {mean} ± {se}, closed form {exact} (z = {z:.2})");
        // Without the process noise the closed form is far off: the test can see it.
        let quiet = LqTask::new(dynamics::lq::LqSystem { w: 0.0, ..t.system.clone() });
        let without = quiet.expected_average_reward_of(&theta, &[0.5; 4][..p], HORIZON);
        assert!(((mean - without) / se).abs() > 4.5, "θ {k}: the process noise made no difference");
    }
}

#[test]
fn theta_star_is_optimal_and_its_value_is_the_noise_alone() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let ranges = LqRanges::default();
    let sigma = [0.5, 0.4, 0.3, 0.2];
    for seed in 0..5 {
        let task = Domain::Lq.sample(seed);
        let t = lq(&task);
        let star = t.system.theta_star();
        let best = t.expected_average_reward_of(&star, &sigma, HORIZON);
        // With x⁺ = ε + w from the first step on: E‖x⁺‖² = Σσ² + p w² at every step.
        let noise = sigma.iter().map(|s| s * s).sum::<f64>() + ranges.p as f64 * ranges.w * ranges.w;
        assert!((best + noise).abs() < 1e-12 + 1e-12 * noise, "J* = {best}, −(Σσ² + p w²) = {}", -noise);
        for _ in 0..50 {
            let moved: Vec<f64> = star.iter().map(|v| v + 0.05 * rng.random_range(-1.0..=1.0)).collect();
            assert!(t.expected_average_reward_of(&moved, &sigma, HORIZON) < best);
        }
    }
}

#[test]
fn every_task_lies_in_its_runs_planted_span_and_is_stable() {
    for rank in [1, 2, 4, 16] {
        let ranges = LqRanges { rank, ..LqRanges::default() };
        let any = AnyRanges::Lq(ranges);
        for run in [0_u64, 7] {
            let family = ranges.family(run).unwrap();
            assert_eq!(any.family(run).unwrap(), Some(family.clone()));
            // Orthonormal under the Frobenius inner product.
            let dot = |a: &[Vec<f64>], b: &[Vec<f64>]| -> f64 {
                a.iter().flatten().zip(b.iter().flatten()).map(|(x, y)| x * y).sum()
            };
            for (i, u) in family.u.iter().enumerate() {
                for (j, v) in family.u.iter().enumerate() {
                    assert!((dot(u, v) - f64::from(u8::from(i == j))).abs() < 1e-12);
                }
            }
            for seed in 0..10 {
                let task = any.sample_in_run(run, seed).unwrap();
                let a = &lq(&task).system.a;
                let norm = dot(a, a).sqrt();
                assert!((0.5 - 1e-12..=0.9 + 1e-12).contains(&norm), "‖A‖_F = {norm}");
                // The residual of A's projection onto the span.
                let mut residual = a.clone();
                for u in &family.u {
                    let c = dot(a, u);
                    residual.iter_mut().flatten().zip(u.iter().flatten()).for_each(|(r, x)| *r -= c * x);
                }
                assert!(
                    dot(&residual, &residual).sqrt() < 1e-12 * norm.max(1.0),
                    "rank {rank}: A leaves the span"
                );
            }
        }
        // Another run, another span (for a rank below p²).
        if rank < 16 {
            assert_ne!(ranges.family(0).unwrap(), ranges.family(1).unwrap());
        }
    }
}

#[test]
fn bad_ranges_are_named() {
    let message = |r: LqRanges| r.check().unwrap_err().to_string();
    assert!(message(LqRanges { p: 0, ..LqRanges::default() }).contains("`p` = 0"));
    assert!(message(LqRanges { rank: 17, ..LqRanges::default() }).contains("`rank` = 17"));
    assert!(message(LqRanges { radius: [0.5, 1.2], ..LqRanges::default() }).contains("range `radius`"));
    assert!(message(LqRanges { w: -1.0, ..LqRanges::default() }).contains("`w` = -1"));
}

#[test]
fn a_diverging_policy_ends_at_a_non_finite_state_and_earns_the_floor_after() {
    // A gain of 1e100 on every state: x grows by about 1e100 a step and leaves f64 by step 4.
    let task = Domain::Lq.sample(1);
    let p = task.state_dim();
    let mut theta = vec![0.0; p * (p + 1)];
    for j in 0..p {
        theta[j * (p + 1) + j] = 1e100;
    }
    let mut policy = LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, p, vec![0.5; p]).unwrap();
    policy.theta = theta;
    let mut batch = Batch::new(8, HORIZON, 1.0).with_summaries(Summaries::Rewards);
    rollout(&task, &policy, Stream { seed: 3, task: 0, iteration: 0 }, 8, &mut batch).unwrap();
    let worst = dynamics::lq::LQ_WORST_REWARD;
    assert_eq!(task.worst_reward(), worst);
    for t in &batch.trajectories {
        assert!(t.terminated && t.steps < HORIZON, "steps {}", t.steps);
        // Every step earns at least the floor, and the steps after the end earn it exactly.
        let after = (HORIZON - t.steps) as f64 * worst / HORIZON as f64;
        assert!(
            t.average_reward.is_finite() && t.average_reward >= worst && t.average_reward <= after,
            "{}",
            t.average_reward
        );
    }
}
