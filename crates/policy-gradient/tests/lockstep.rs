//! Lockstep rollouts (8 or 16 trajectories per vector of lanes) are bit-identical to the
//! portable path that simulates one trajectory at a time, on every system, at both widths, on
//! one thread or many.

use dynamics::Real;
use dynamics::{AnyTask, Domain, Environment, LANES, Lanes, StepOutcome, TaskScratch, Width};
use policy_gradient::{
    Batch, FeatureMap, Features, LinearGaussianPolicy, RolloutSpec, Stream, Summaries, TrajectorySummary,
    rollout,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const HORIZON: usize = 150;

fn bits(t: &TrajectorySummary) -> Vec<u64> {
    let mut v: Vec<u64> = t
        .score_sum
        .iter()
        .chain(&t.discounted_score_sum)
        .chain(&t.feature_outer)
        .chain([&t.discounted_return, &t.average_reward])
        .map(|x| x.to_bits())
        .collect();
    v.extend([t.steps as u64, u64::from(t.terminated)]);
    v
}

/// A task stepped in lockstep at the width `lanes` instead of its own.
struct AtWidth<'a> {
    task: &'a AnyTask,
    lanes: usize,
}

impl Environment for AtWidth<'_> {
    type Scratch = TaskScratch;
    fn scratch(&self) -> TaskScratch {
        self.task.scratch()
    }
    fn state_dim(&self) -> usize {
        self.task.state_dim()
    }
    fn action_dim(&self) -> usize {
        self.task.action_dim()
    }
    fn goal(&self) -> &[f64] {
        self.task.goal()
    }
    fn reset(&self, standard_normal: &[f64], x: &mut [f64]) {
        self.task.reset(standard_normal, x);
    }
    fn step(&self, x: &mut [f64], a: &[f64], scratch: &mut TaskScratch) -> StepOutcome {
        self.task.step(x, a, scratch)
    }
    fn worst_reward(&self) -> f64 {
        self.task.worst_reward()
    }
    fn lockstep(&self) -> bool {
        self.task.lockstep()
    }
    fn lanes(&self) -> usize {
        self.lanes
    }
    fn step_lanes<const N: usize>(
        &self,
        x: &mut [Lanes<N>],
        a: &[Lanes<N>],
        active: [bool; N],
        scratch: &mut TaskScratch,
    ) -> [StepOutcome; N]
    where
        Lanes<N>: Width,
    {
        self.task.step_lanes(x, a, active, scratch)
    }
}

fn run<E: Environment, F: FeatureMap>(
    task: &E,
    policy: &LinearGaussianPolicy<F>,
    count: usize,
    lockstep: bool,
    threads: usize,
) -> Batch {
    run_with(task, policy, count, lockstep, threads, Summaries::Full)
}

fn run_with<E: Environment, F: FeatureMap>(
    task: &E,
    policy: &LinearGaussianPolicy<F>,
    count: usize,
    lockstep: bool,
    threads: usize,
    summaries: Summaries,
) -> Batch {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    let mut batch = Batch::new(count, HORIZON, 0.99).with_summaries(summaries);
    batch.spec.lockstep = lockstep;
    let stream = Stream { seed: 42, task: 3, iteration: 7 };
    pool.install(|| rollout(task, policy, stream, count, &mut batch)).unwrap();
    batch
}

/// For each system: the zero policy, and random policies from gentle to ones that leave the
/// domain within a few steps, so that lanes end at different steps and are masked; batch sizes
/// that fill the last group of lanes and ones that do not; eight lanes and sixteen (whichever
/// the system's own width, `System::lanes`, is on this machine).
#[test]
fn lockstep_is_bit_identical_to_one_trajectory_at_a_time() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    // `lq` steps one trajectory at a time: its process noise is drawn per step from each
    // trajectory's stream (`a_disturbed_environment_steps_one_trajectory_at_a_time` below).
    for domain in Domain::ALL.into_iter().filter(|&d| d != Domain::Lq) {
        let task = domain.sample(11);
        assert!(task.lockstep(), "{domain}: this crate's systems step in lockstep");
        let wide = domain == Domain::ThreeLink && cfg!(target_feature = "avx512f");
        assert_eq!(task.lanes(), if wide { 16 } else { LANES }, "{domain}");
        let p = task.state_dim();
        let mut terminated = 0;
        let mut mixed = 0;
        for (k, scale) in [0.0, 0.3, 3.0, 30.0].into_iter().enumerate() {
            let mut policy =
                LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, p, vec![1.0; task.action_dim()])
                    .unwrap();
            for t in &mut policy.theta {
                *t = scale * rng.random_range(-1.0..=1.0);
            }
            for count in [1, 8, 13, 16, 20, 21, 32, 50] {
                let reference = run(&task, &policy, count, false, 1);
                for (width, threads) in [(8, 1), (8, 2), (16, 1), (16, 2)] {
                    let lanes = run(&AtWidth { task: &task, lanes: width }, &policy, count, true, threads);
                    assert!(lanes.lane_steps > 0, "{domain}: {width} lanes ran in lockstep");
                    for (i, (a, b)) in lanes.trajectories.iter().zip(&reference.trajectories).enumerate() {
                        assert_eq!(
                            bits(a),
                            bits(b),
                            "{domain}, policy {k}, {count} trajectories, trajectory {i}, {width} lanes, {threads} threads"
                        );
                    }
                }
                // The other summaries: without `Σφφᵀ`, and without any score sum (where the
                // lanes record nothing).
                for summaries in [Summaries::Scores, Summaries::Rewards] {
                    let reference = run_with(&task, &policy, count, false, 1, summaries);
                    for (width, threads) in [(8, 1), (16, 2)] {
                        let task = AtWidth { task: &task, lanes: width };
                        let lanes = run_with(&task, &policy, count, true, threads, summaries);
                        for (i, (a, b)) in lanes.trajectories.iter().zip(&reference.trajectories).enumerate()
                        {
                            let at = format!("{domain}, policy {k}, {count}, trajectory {i}, {width} lanes");
                            assert_eq!(bits(a), bits(b), "{summaries:?}: {at}");
                        }
                    }
                }
                terminated += reference.trajectories.iter().filter(|t| t.terminated).count();
                let steps: Vec<usize> = reference.trajectories.iter().map(|t| t.steps).collect();
                mixed += usize::from(steps.iter().any(|&s| s != steps[0]));
            }
        }
        // The comparison covered masked lanes: trajectories that left early, next to ones that
        // did not (the linear system's bounds are wide, so it may have neither).
        if domain != Domain::Linear {
            assert!(
                terminated > 0 && mixed > 0,
                "{domain}: {terminated} left, {mixed} batches of mixed lengths"
            );
        }
    }
}

/// An environment that does not vectorize runs the portable path whatever the batch asks.
#[test]
fn an_environment_without_lanes_runs_one_trajectory_at_a_time() {
    struct Drift;
    impl Environment for Drift {
        type Scratch = ();
        fn scratch(&self) {}
        fn state_dim(&self) -> usize {
            1
        }
        fn action_dim(&self) -> usize {
            1
        }
        fn goal(&self) -> &[f64] {
            &[0.0]
        }
        fn reset(&self, xi: &[f64], x: &mut [f64]) {
            x[0] = xi[0];
        }
        fn step(&self, x: &mut [f64], a: &[f64], (): &mut ()) -> dynamics::StepOutcome {
            let reward = -x[0].abs();
            x[0] += 0.1 * a[0];
            dynamics::StepOutcome { reward, terminated: None }
        }
        fn worst_reward(&self) -> f64 {
            -1e3
        }
    }
    let policy = LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, 1, vec![0.5]).unwrap();
    let stream = Stream { seed: 1, task: 0, iteration: 0 };
    let mut a = Batch::new(6, 20, 0.9);
    let mut b = Batch::new(6, 20, 0.9);
    b.spec.lockstep = false;
    rollout(&Drift, &policy, stream, 6, &mut a).unwrap();
    rollout(&Drift, &policy, stream, 6, &mut b).unwrap();
    assert_eq!(a.trajectories, b.trajectories);
    // The default lane step is the one-state step per active lane; inactive lanes keep their
    // state.
    let lanes = |v: [f64; 4]| dynamics::F64x8::from_fn(|l| v[l % 4]);
    let mut x = [lanes([1.0, -2.0, 3.0, 0.5])];
    let u = [lanes([0.5, 0.5, -1.0, 2.0])];
    let active = std::array::from_fn(|l| l % 4 != 1);
    let out = Drift.step_lanes(&mut x, &u, active, &mut ());
    assert_eq!(x[0], lanes([1.05, -2.0, 2.9, 0.7]));
    for l in (0..LANES).filter(|l| l % 4 != 1) {
        assert_eq!(out[l].reward, [-1.0, -2.0, -3.0, -0.5][l % 4]);
    }
}

/// Recorded trajectories: the same batch as a plain rollout, bit for bit; and the batch built
/// from them as logged data gives the same eNAC estimate as the direct rollout, to rounding
/// (the scores come from the actions, `(a − μ)/σ²`, instead of the noise, `ε/σ`: relative
/// differences of a few ulps per score, so 1e-9 on the estimate, whose least squares amplify
/// them by its condition number, is a bound with room; a wrong sign, factor or goal moves it
/// by order one).
#[test]
fn recorded_trajectories_rebuild_the_batch_and_the_estimate() {
    use policy_gradient::rollout_recorded;
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for domain in [Domain::MassSpring, Domain::CartPole, Domain::Quadrotor] {
        let task = domain.sample(4);
        let p = task.state_dim();
        let mut policy =
            LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, p, vec![0.7; task.action_dim()])
                .unwrap();
        for t in &mut policy.theta {
            *t = 0.5 * rng.random_range(-1.0..=1.0);
        }
        let stream = Stream { seed: 3, task: 1, iteration: 2 };
        let count = 4 * policy.dim() + 3;
        let mut direct = Batch::new(count, HORIZON, 0.99);
        rollout(&task, &policy, stream, count, &mut direct).unwrap();
        let mut again = Batch::new(count, HORIZON, 0.99);
        let recorded = rollout_recorded(&task, &policy, stream, count, &mut again).unwrap();
        assert_eq!(again.trajectories, direct.trajectories, "{domain}");
        assert_eq!(recorded.len(), count);
        for (t, s) in recorded.iter().zip(&direct.trajectories) {
            assert_eq!((t.steps(), t.terminated), (s.steps, s.terminated), "{domain}");
            assert_eq!(t.states.len(), t.steps() * p);
        }
        let rebuilt =
            Batch::from_trajectories(&policy, task.goal(), &recorded, HORIZON, 0.99, task.worst_reward())
                .unwrap();
        assert_same_enac(&direct, &rebuilt, domain);
        for (s, r) in direct.trajectories.iter().zip(&rebuilt.trajectories) {
            assert_eq!(
                (s.discounted_return, s.average_reward, s.steps),
                (r.discounted_return, r.average_reward, r.steps)
            );
        }
    }
    // Logged data that does not fit is refused, naming what.
    let task = Domain::CartPole.sample(1);
    let policy = LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, 4, vec![1.0]).unwrap();
    let short = policy_gradient::Trajectory {
        states: vec![0.0; 3],
        actions: vec![0.0],
        rewards: vec![-1.0],
        terminated: false,
    };
    let err = Batch::from_trajectories(&policy, task.goal(), &[short], HORIZON, 0.99, -1.0).unwrap_err();
    assert!(err.to_string().contains("states"), "{err}");
}

/// A batch that leaves `Σφφᵀ` out (or the scores too) holds the rest with the same bits as a
/// full one, and leaves what it skips empty, also when its buffers held a full batch before:
/// an estimator or the Hessian then reports a dimension error, never stale numbers.
#[test]
fn partial_summaries_keep_the_bits_of_what_they_hold() {
    use policy_gradient::{Enac, Estimator, HessianForm, Summaries, hessian};
    let task = Domain::CartPole.sample(3);
    let p = task.state_dim();
    let mut policy = LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, p, vec![1.0]).unwrap();
    policy.theta.iter_mut().enumerate().for_each(|(i, t)| *t = 0.1 * i as f64);
    let stream = Stream { seed: 9, task: 1, iteration: 2 };
    let full = run(&task, &policy, 13, true, 1);
    for summaries in [Summaries::Scores, Summaries::Rewards] {
        for lockstep in [true, false] {
            let mut batch = full.clone();
            batch.spec.summaries = summaries;
            batch.spec.lockstep = lockstep;
            rollout(&task, &policy, stream, 13, &mut batch).unwrap();
            let mut want = Batch {
                spec: RolloutSpec { lockstep, ..full.spec.with_summaries(Summaries::Full) },
                ..full.clone()
            };
            rollout(&task, &policy, stream, 13, &mut want).unwrap();
            for (t, w) in batch.trajectories.iter().zip(&want.trajectories) {
                assert!(t.feature_outer.is_empty());
                assert_eq!(t.score_sum.is_empty(), summaries == Summaries::Rewards);
                let mut w = w.clone();
                w.feature_outer.clear();
                if summaries == Summaries::Rewards {
                    w.score_sum.clear();
                    w.discounted_score_sum.clear();
                }
                assert_eq!(bits(t), bits(&w));
            }
            assert!(matches!(
                hessian(&batch, &policy, HessianForm::Fisher, 0.0),
                Err(policy_gradient::Error::Dimension { .. })
            ));
            let estimate = Enac { ridge: 1e-6 }.estimate(&batch);
            assert_eq!(estimate.is_err(), summaries == Summaries::Rewards, "{summaries:?}");
        }
    }
}

/// A task built with `Task::new` and a custom reward rolls out in lockstep with the same bits
/// as one trajectory at a time, and `PolicyGradient::enac(…).train` is the loop of `iterate`
/// over the streams it documents.
#[test]
fn a_custom_task_and_reward_train_with_the_builders() {
    use dynamics::{NegativeQuadratic, Task};
    use policy_gradient::{Enac, PolicyGradient, StepRule};
    let system = dynamics::cart_pole::CartPoleRanges::default().sample(2).unwrap().system;
    let task = Task::new(system, 0.02, vec![5.0, 20.0, 1.0, 20.0])
        .unwrap()
        .with_initial(vec![0.0, 0.0, 0.1, 0.0], vec![0.05; 4])
        .unwrap()
        .with_reward(NegativeQuadratic { weights: vec![1.0, 0.1, 10.0, 0.1] })
        .unwrap();
    let mut policy = LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, 4, vec![1.0]).unwrap();
    policy.theta.copy_from_slice(&[0.5, 0.2, 3.0, 0.3, 0.0]);
    let stream = Stream { seed: 1, task: 0, iteration: 0 };
    let (mut a, mut b) = (Batch::new(11, 100, 0.99), Batch::new(11, 100, 0.99));
    b.spec.lockstep = false;
    rollout(&task, &policy, stream, 11, &mut a).unwrap();
    rollout(&task, &policy, stream, 11, &mut b).unwrap();
    assert_eq!(
        a.trajectories.iter().map(bits).collect::<Vec<_>>(),
        b.trajectories.iter().map(bits).collect::<Vec<_>>()
    );
    assert!(a.trajectories.iter().any(|t| t.terminated), "some trajectories leave");

    let pg = PolicyGradient::enac(20, 100).with_step(StepRule::KlBounded { epsilon: 0.05 });
    assert_eq!((pg.estimator, pg.gamma), (Enac { ridge: 1e-6 }, 0.99));
    let mut trained = policy.clone();
    let iterations = pg.train(&task, &mut trained, 7, 5).unwrap();
    let mut by_hand = policy.clone();
    let mut batch = pg.batch();
    for (i, it) in iterations.iter().enumerate() {
        let stream = Stream { seed: 7, task: 0, iteration: i as u64 };
        assert_eq!(pg.iterate(&task, &mut by_hand, stream, &mut batch).unwrap(), *it);
    }
    assert_eq!(trained, by_hand);
    assert_ne!(trained, policy);
}

/// A feature map of the user's: `[x − g, sin(x − g), 1]`, written once over `Real`.
#[derive(Debug, Clone, Copy)]
struct WithSines;

impl FeatureMap for WithSines {
    fn dim(&self, p: usize) -> usize {
        2 * p + 1
    }
    fn write<T: Real>(&self, x: &[T], goal: &[f64], out: &mut [T]) {
        let p = x.len();
        for i in 0..p {
            let e = x[i] - T::splat(goal[i]);
            out[i] = e;
            out[p + i] = e.sincos().0;
        }
        out[2 * p] = T::splat(1.0);
    }
}

/// A custom feature map runs in lockstep with the bits of the portable path on every system,
/// the rollout's features are the map's, and a batch rebuilt from recorded trajectories gives
/// the direct rollout's estimate.
#[test]
fn a_custom_feature_map_is_bit_identical_in_lockstep_and_rebuilds_from_logs() {
    use policy_gradient::rollout_recorded;
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    for domain in Domain::ALL {
        let task = domain.sample(6);
        let p = task.state_dim();
        let mut policy = LinearGaussianPolicy::zeros(WithSines, p, vec![0.8; task.action_dim()]).unwrap();
        assert_eq!(policy.n, 2 * p + 1);
        for t in &mut policy.theta {
            *t = 0.5 * rng.random_range(-1.0..=1.0);
        }
        let count = 2 * policy.dim() + 3;
        let reference = run(&task, &policy, count, false, 1);
        let lanes = run(&task, &policy, count, true, 2);
        for (i, (a, b)) in lanes.trajectories.iter().zip(&reference.trajectories).enumerate() {
            assert_eq!(bits(a), bits(b), "{domain}, trajectory {i}");
        }
        // Σφφᵀ is the map's: its bias-by-bias entry counts the steps.
        let first = &reference.trajectories[0];
        let n = policy.n;
        assert_eq!(first.feature_outer[n * n - 1], first.steps as f64, "{domain}");
        let stream = Stream { seed: 42, task: 3, iteration: 7 };
        let mut again = Batch::new(count, HORIZON, 0.99);
        let recorded = rollout_recorded(&task, &policy, stream, count, &mut again).unwrap();
        let rebuilt =
            Batch::from_trajectories(&policy, task.goal(), &recorded, HORIZON, 0.99, task.worst_reward())
                .unwrap();
        assert_same_enac(&reference, &rebuilt, domain);
    }
}

/// eNAC gives the same direction from a direct rollout and from its recorded trajectories, to
/// 1e-9 of its largest entry (`from_trajectories` forms ψ from the actions, the rollout from
/// its noise, so the two differ by rounding only).
fn assert_same_enac(direct: &Batch, rebuilt: &Batch, domain: Domain) {
    use policy_gradient::{Enac, Estimator};
    let (a, b) =
        (Enac { ridge: 1e-6 }.estimate(direct).unwrap(), Enac { ridge: 1e-6 }.estimate(rebuilt).unwrap());
    let scale = a.direction.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    for (x, y) in a.direction.iter().zip(&b.direction) {
        assert!((x - y).abs() <= 1e-9 * scale, "{domain}: {x} against {y}");
    }
}

/// A lane whose trajectory ends starts the next one: the lockstep loop runs exactly as long as
/// list scheduling of the trajectories' lengths, in index order, on the lanes (8 on the
/// cart-pole, 16 on 3CP, set here; fixed groups would take the sum of each group's longest),
/// until every trajectory has started and at most two still run, which then finish one at a
/// time. On one thread, with trajectories that leave at different steps; and an empty batch
/// simulates nothing.
#[test]
fn lanes_take_the_next_trajectory_when_theirs_ends() {
    for (domain, width) in [(Domain::CartPole, 8), (Domain::ThreeLink, 16)] {
        let sampled = domain.sample(11);
        let task = AtWidth { task: &sampled, lanes: width };
        let mut policy =
            LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, task.state_dim(), vec![1.0]).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for t in &mut policy.theta {
            *t = 3.0 * rng.random_range(-1.0..=1.0);
        }
        let count = 37;
        let batch = run(&task, &policy, count, true, 1);
        let steps: Vec<usize> = batch.trajectories.iter().map(|t| t.steps).collect();
        assert!(steps.iter().any(|&s| s != steps[0]), "{domain}: lengths {steps:?} should differ");
        // List scheduling: each trajectory starts on the lane that is free first (the lowest
        // such lane), at the step it is free.
        let (mut free, mut last_start) = (vec![0usize; width], 0);
        for &s in &steps {
            let lane = (0..width).min_by_key(|&l| free[l]).unwrap();
            last_start = free[lane];
            free[lane] += s;
        }
        // Once every trajectory has started and at most two lanes still run, the rest finish
        // one at a time: one lane-step per step they take.
        let makespan = *free.iter().max().unwrap();
        let tail = (last_start..=makespan).find(|&t| free.iter().filter(|&&f| f > t).count() <= 2).unwrap();
        let after: usize = free.iter().map(|&f| f.saturating_sub(tail)).sum();
        assert!(tail < makespan && after > 0, "{domain}: the batch should end with a tail: {steps:?}");
        assert_eq!(batch.lane_steps, width * tail + after, "{domain}: lengths {steps:?}");
        let groups: usize = steps.chunks(width).map(|g| g.iter().max().unwrap()).sum();
        assert!(makespan < groups, "{domain}: {makespan} lockstep steps, fixed groups {groups}");
        let taken: usize = steps.iter().sum();
        assert_eq!(batch.lane_utilization(), taken as f64 / (width * tail + after) as f64);
        if width == 8 {
            // A width other than 8 or 16 steps eight (`Environment::lanes`), to the same bits.
            let other = run(&AtWidth { task: &sampled, lanes: 5 }, &policy, count, true, 1);
            assert_eq!(other.lane_steps, batch.lane_steps, "{domain}: 5 lanes asked, 8 stepped");
            let bits_of = |b: &Batch| b.trajectories.iter().map(bits).collect::<Vec<_>>();
            assert_eq!(bits_of(&other), bits_of(&batch));
        }
    }
    let task = Domain::CartPole.sample(11);
    let policy =
        LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, task.state_dim(), vec![1.0]).unwrap();
    let count = 37;
    let empty = run(&task, &policy, 0, true, 2);
    assert!(empty.trajectories.is_empty() && empty.lane_steps == 0 && empty.lane_utilization().is_nan());
    // A horizon of no steps ends at once, as one trajectory at a time does.
    let stream = Stream { seed: 42, task: 3, iteration: 7 };
    let (mut lanes, mut one) = (Batch::new(count, 0, 0.99), Batch::new(count, 0, 0.99));
    one.spec.lockstep = false;
    rollout(&task, &policy, stream, count, &mut lanes).unwrap();
    rollout(&task, &policy, stream, count, &mut one).unwrap();
    assert!(lanes.trajectories.iter().all(|t| t.steps == 0));
    let bits_of = |b: &Batch| b.trajectories.iter().map(bits).collect::<Vec<_>>();
    assert_eq!(bits_of(&lanes), bits_of(&one));
}

#[test]
fn a_disturbed_environment_steps_one_trajectory_at_a_time() {
    let task = Domain::Lq.sample(3);
    assert!(task.disturbance_dim() > 0 && !task.lockstep());
    let policy = LinearGaussianPolicy::zeros(
        Features::GoalRelativeWithBias,
        task.state_dim(),
        vec![0.5; task.action_dim()],
    )
    .unwrap();
    let (scalar, asked) = (run(&task, &policy, 20, false, 1), run(&task, &policy, 20, true, 2));
    assert_eq!(asked.lane_steps, 0, "no lanes where the environment draws process noise");
    for (a, b) in asked.trajectories.iter().zip(&scalar.trajectories) {
        assert_eq!(bits(a), bits(b));
    }
}
