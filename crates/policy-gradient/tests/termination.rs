//! Leaving the domain never pays (SPEC.md §4): on every system, a policy that leaves at the
//! first step scores below the zero policy and below a policy that stays in bounds, on the
//! same episodes.

use dynamics::lqr::{dlqr, linearize};
use dynamics::{AnyTask, Domain, Environment, System, discretize};
use faer::Mat;
use policy_gradient::{Evaluation, Features, LinearGaussianPolicy, Stream, evaluate_detailed};

const EPISODES: usize = 20;
const HORIZON: usize = 150;
/// Exploration of the policies compared (the experiments' σ).
const SIGMA: f64 = 1.0;

/// A discrete LQR about the goal on the exact zero-order-hold discretization of the system's
/// linearization, as policy parameters for features `[x − g, 1]` (zero bias).
fn lqr_policy<S: System>(system: &S, goal: &[f64], dt: f64, q: f64, r: f64) -> Vec<f64> {
    let (p, m) = (system.state_dim(), system.action_dim());
    let (a, b) = linearize(system, goal, &vec![0.0; m], 1e-6).unwrap();
    let (ad, bd) = discretize(&a, &b, dt).unwrap();
    let q = Mat::from_fn(p, p, |i, j| if i == j { q } else { 0.0 });
    let r = Mat::from_fn(m, m, |i, j| if i == j { r } else { 0.0 });
    let gain = dlqr(&ad, &bd, &q, &r).expect("the linearization is stabilizable").gain;
    let n = p + 1;
    let mut theta = vec![0.0; n * m];
    for j in 0..m {
        for i in 0..p {
            theta[j * n + i] = -gain[(j, i)];
        }
    }
    theta
}

/// A policy that stays in bounds: zero where the system is stable at its goal, an LQR on the
/// cart-pole and the quadrotor. None is known for the three-link cart-pole: its upright
/// linearization has an unstable mode (about 0.27 s⁻¹) that the cart force barely reaches, the
/// Riccati iteration stalls, and the gains a finite-horizon LQR gives (about 5·10⁴) leave the
/// rate bounds at the first step. There the zero policy is the comparison.
fn staying(task: &AnyTask) -> Option<Vec<f64>> {
    match task {
        AnyTask::MassSpring(_) | AnyTask::Linear(_) => Some(vec![0.0; task.state_dim() + 1]),
        AnyTask::CartPole(t) => Some(lqr_policy(&t.system, &t.goal, t.dt, 1.0, 0.1)),
        AnyTask::Quadrotor(t) => Some(lqr_policy(&t.system, &t.goal, t.dt, 1.0, 1e-4)),
        AnyTask::ThreeLink(_) => None,
        AnyTask::Lq(t) => Some(t.system.theta_star()),
    }
}

/// A constant action far beyond anything the system tolerates (on the quadrotor one rotor
/// only, so that it tips).
fn leaving(task: &AnyTask) -> Vec<f64> {
    let n = task.state_dim() + 1;
    let mut theta = vec![0.0; n * task.action_dim()];
    theta[n - 1] = 1e6;
    theta
}

fn score(task: &AnyTask, theta: Vec<f64>, seed: u64) -> Evaluation {
    let sigma = vec![SIGMA; task.action_dim()];
    let mut policy =
        LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, task.state_dim(), sigma).unwrap();
    policy.theta = theta;
    evaluate_detailed(task, &policy, Stream { seed, task: 0, iteration: 0 }, EPISODES, HORIZON).unwrap()
}

#[test]
fn leaving_at_once_scores_below_the_zero_policy_and_below_staying_on_every_system() {
    // `lq` has no bounds, so nothing leaves it (only a non-finite state ends a trajectory).
    for domain in Domain::ALL.into_iter().filter(|&d| d != Domain::Lq) {
        for seed in 0..4 {
            let task = domain.sample(seed);
            let zero = score(&task, vec![0.0; (task.state_dim() + 1) * task.action_dim()], seed);
            let leave = score(&task, leaving(&task), seed);
            assert_eq!(leave.in_bounds, 0.0, "{domain} task {seed}: the leaving policy stayed");
            assert!(
                leave.average_reward < zero.average_reward,
                "{domain} task {seed}: leaving {} vs zero {}",
                leave.average_reward,
                zero.average_reward
            );
            if let Some(theta) = staying(&task) {
                let stay = score(&task, theta, seed);
                assert_eq!(stay.in_bounds, 1.0, "{domain} task {seed}: the staying policy left");
                assert!(
                    leave.average_reward < stay.average_reward,
                    "{domain} task {seed}: leaving {} vs staying {}",
                    leave.average_reward,
                    stay.average_reward
                );
            }
            // After the first step, every step of the leaving policy earns the worst reward
            // inside the bounds.
            let worst = task.worst_reward();
            assert!(
                worst.is_finite() && leave.average_reward <= (worst * (HORIZON - 1) as f64) / HORIZON as f64
            );
        }
    }
}

#[test]
fn the_worst_reward_is_below_every_state_inside_the_bounds() {
    // `lq` has no bounds to have corners (its reward is bounded below by its worst, by a clamp).
    for domain in Domain::ALL.into_iter().filter(|&d| d != Domain::Lq) {
        let task = domain.sample(11);
        let goal = task.goal().to_vec();
        let worst = task.worst_reward();
        // Every corner of the box and random points inside it earn at least the worst reward;
        // the corners earn exactly it.
        let p = goal.len();
        let bounds = bounds_of(&task);
        for corner in 0..(1u32 << p) {
            let x: Vec<f64> =
                (0..p).map(|i| goal[i] + if corner >> i & 1 == 1 { bounds[i] } else { -bounds[i] }).collect();
            let r = task.reward(&x);
            assert!((r - worst).abs() <= 1e-12 * worst.abs(), "{domain}: corner {r} vs worst {worst}");
        }
        let mut u = 0.123_f64;
        for _ in 0..1000 {
            let x: Vec<f64> = (0..p)
                .map(|i| {
                    u = (u * 9301.0 + 0.49297).fract();
                    goal[i] + (2.0 * u - 1.0) * bounds[i]
                })
                .collect();
            assert!(task.reward(&x) >= worst, "{domain}");
        }
    }
}

fn bounds_of(task: &AnyTask) -> Vec<f64> {
    match task {
        AnyTask::MassSpring(t) => t.bounds.clone(),
        AnyTask::CartPole(t) => t.bounds.clone(),
        AnyTask::ThreeLink(t) => t.bounds.clone(),
        AnyTask::Quadrotor(t) => t.bounds.clone(),
        AnyTask::Linear(t) => t.bounds.clone(),
        AnyTask::Lq(t) => t.bounds.clone(),
    }
}

/// eNAC in the coefficients of a basis: with `L = I` it is eNAC on `θ`, bit for bit; with a
/// thinner basis `θ` never leaves the basis's span and the step is the natural gradient of the
/// projected scores.
#[test]
fn coefficient_space_iterations_are_enac_on_the_projected_scores() {
    use policy_gradient::{Enac, Estimator, PolicyGradient, StepRule};
    let task = Domain::CartPole.sample(3);
    let pg = PolicyGradient {
        estimator: Enac { ridge: 1e-6 },
        step: StepRule::KlBounded { epsilon: 0.05 },
        trajectories: 20,
        horizon: 100,
        gamma: 0.99,
    };
    let template = LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, 4, vec![1.0]).unwrap();
    let d = template.dim();
    let identity: Vec<f64> = (0..d * d).map(|i| if i % d == i / d { 1.0 } else { 0.0 }).collect();
    let (mut direct, mut projected) = (template.clone(), template.clone());
    let mut s = vec![0.0; d];
    let (mut batch, mut buffers) = (pg.batch(), pg.coefficient_batch());
    for it in 0..5 {
        let stream = Stream { seed: 4, task: 0, iteration: it };
        pg.iterate(&task, &mut direct, stream, &mut batch).unwrap();
        pg.iterate_coefficients(&task, &mut projected, &identity, &mut s, stream, &mut buffers).unwrap();
        assert_eq!(direct.theta, projected.theta, "iteration {it}");
        assert_eq!(s, projected.theta);
    }

    // Two columns: θ = L s stays in their span, and the step equals eNAC's on Lᵀψ.
    let k = 2;
    let basis: Vec<f64> = (0..d * k).map(|i| ((i * 7 % 5) as f64 - 2.0) / 3.0).collect();
    let mut policy = template.clone();
    let mut s = vec![0.1, -0.2];
    let before = s.clone();
    let stream = Stream { seed: 5, task: 0, iteration: 0 };
    pg.iterate_coefficients(&task, &mut policy, &basis, &mut s, stream, &mut buffers).unwrap();
    for (i, theta) in policy.theta.iter().enumerate() {
        let want: f64 = (0..k).map(|j| basis[i + j * d] * s[j]).sum();
        assert!((theta - want).abs() <= 1e-15 * want.abs().max(1.0));
    }
    // The same rollout, projected by hand, through the estimator and the step rule.
    let mut sampled = template.clone();
    sampled.theta = (0..d).map(|i| (0..k).map(|j| basis[i + j * d] * before[j]).sum()).collect();
    let mut raw = pg.batch();
    policy_gradient::rollout(&task, &sampled, stream, pg.trajectories, &mut raw).unwrap();
    for t in &mut raw.trajectories {
        let project = |v: &[f64]| -> Vec<f64> {
            (0..k).map(|j| (0..d).map(|i| basis[i + j * d] * v[i]).sum()).collect()
        };
        t.score_sum = project(&t.score_sum);
        t.discounted_score_sum = project(&t.discounted_score_sum);
    }
    let estimate = pg.estimator.estimate(&raw).unwrap();
    let step = pg.step.step(&estimate).unwrap();
    for j in 0..k {
        assert!((s[j] - before[j] - step[j]).abs() <= 1e-12, "coefficient {j}");
    }
    assert!(step.iter().any(|v| v.abs() > 1e-6), "the step moved");
}
