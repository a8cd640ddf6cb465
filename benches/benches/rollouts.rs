//! Policy-gradient throughput on each system:
//!
//! * `rollouts/single/<system>` and `rollouts/parallel/<system>`: 50 trajectories of 150 steps
//!   of a linear-Gaussian policy (features, Gaussian noise, RK4 step, reward and score
//!   accumulation included) into a reused batch, on one thread and on all cores, the
//!   environment's lanes in lockstep; the throughput is environment steps per second, and
//!   their ratio is the parallel speedup. Each is measured from inside its thread pool, as a
//!   learner's rollouts run, so the timing holds no hand-off of the batch to the pool.
//! * `rollouts/portable/<system>`: the same on one thread, one trajectory at a time (the
//!   portable path, `spec.lockstep = false`, with the same bits).
//! * `rollouts/parts/<system>/{rollout,simulation,draws}`: one batch of `rollouts/single` and
//!   two of its parts alone, back to back, so that the report can say where a rollout's time
//!   goes: its simulation (the same trajectories' initial states and actions, drawn beforehand
//!   and replayed through the same lockstep steps, the batch's last trajectories one at a time
//!   as the rollout takes them) and its standard normal draws (each trajectory's stream seeded
//!   and drawn from as often as the rollout draws). What is left is the policy, the records,
//!   the sums and the bookkeeping. Only the systems that step in lockstep.
//! * `rollouts/reference/cp`: a plain hand-written RK4 loop of the same cart-pole equations on
//!   stack arrays, with a fixed linear feedback and no noise, no features, no score and no
//!   bookkeeping: the ceiling the full rollout is measured against.
//! * `estimator/enac/<system>` and `estimator/reinforce/<system>`: one estimate from such a
//!   batch (eNAC: the column-scaled QR least squares).

use benches::ids::{
    PART_DRAWS, PART_ROLLOUT, PART_SIMULATION, REFERENCE_SYSTEM, ROLLOUT_HORIZON as HORIZON,
    ROLLOUT_TRAJECTORIES as TRAJECTORIES, ROLLOUTS_PARALLEL, ROLLOUTS_PARTS, ROLLOUTS_PORTABLE,
    ROLLOUTS_REFERENCE, ROLLOUTS_SINGLE,
};
use benches::{criterion_config, rollout_workload};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use dynamics::{AnyTask, Domain, Environment, Lanes, Width};
use policy_gradient::{
    Batch, Enac, Estimator, LinearGaussianPolicy, Reinforce, Stream, rollout, rollout_recorded,
};
use rand_distr::{Distribution, StandardNormal};

fn bench_rollouts(c: &mut Criterion) {
    // Inside the pool, as a learner calls its rollouts: no hand-off per batch (module docs).
    let single = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let all = rayon::ThreadPoolBuilder::new().build().unwrap();
    for (name, pool, lockstep) in [
        (ROLLOUTS_SINGLE, &single, true),
        (ROLLOUTS_PARALLEL, &all, true),
        (ROLLOUTS_PORTABLE, &single, false),
    ] {
        let mut group = c.benchmark_group(name);
        group.throughput(Throughput::Elements((TRAJECTORIES * HORIZON) as u64));
        for domain in Domain::ALL {
            let (task, policy) = rollout_workload(domain);
            let mut batch = Batch::new(TRAJECTORIES, HORIZON, 0.99);
            batch.spec.lockstep = lockstep;
            let mut iteration = 0u64;
            group.bench_function(BenchmarkId::from_parameter(domain.name()), |b| {
                pool.install(|| {
                    b.iter(|| {
                        iteration += 1;
                        let stream = Stream { seed: 1, task: 0, iteration };
                        rollout(&task, &policy, stream, TRAJECTORIES, &mut batch).unwrap();
                        debug_assert!(batch.trajectories.iter().all(|t| t.steps == HORIZON));
                        std::hint::black_box(batch.mean_average_reward())
                    });
                });
            });
        }
        group.finish();
    }
}

/// The stream of `rollouts/single`'s first batch.
const STREAM: Stream = Stream { seed: 1, task: 0, iteration: 1 };

/// A batch's trajectories as the zero policy's rollout draws them: each one's initial state
/// and its actions `σ_j ε_hj` (the zero policy's mean is zero), from its own stream.
struct Replay {
    starts: Vec<Vec<f64>>,
    actions: Vec<Vec<f64>>,
}

impl Replay {
    /// The trajectories of `policy`'s (the zero policy's) batch; checked against the rollout's
    /// own records of them, bit for bit.
    fn new(task: &AnyTask, policy: &LinearGaussianPolicy) -> Self {
        let (p, m, sigma) = (task.state_dim(), task.action_dim(), &policy.sigma);
        let mut starts = Vec::new();
        let mut actions = Vec::new();
        for t in 0..TRAJECTORIES {
            let mut rng = STREAM.trajectory_rng(t as u64);
            let noise: Vec<f64> = (0..p).map(|_| StandardNormal.sample(&mut rng)).collect();
            let mut x = vec![0.0; p];
            task.reset(&noise, &mut x);
            starts.push(x);
            actions.push(
                (0..HORIZON * m)
                    .map(|k| {
                        let eps: f64 = StandardNormal.sample(&mut rng);
                        sigma[k % m] * eps
                    })
                    .collect::<Vec<f64>>(),
            );
        }
        let mut batch = Batch::new(TRAJECTORIES, HORIZON, 0.99);
        let recorded = rollout_recorded(task, policy, STREAM, TRAJECTORIES, &mut batch).unwrap();
        for (t, r) in recorded.iter().enumerate() {
            let same = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(
                same(&r.states[..p], &starts[t]) && same(&r.actions, &actions[t]),
                "trajectory {t} replays"
            );
        }
        Self { starts, actions }
    }

    /// Every trajectory's steps, `N` at a time in lockstep while a whole vector of them is left,
    /// then one at a time (as the rollout finishes its last few); the summed reward.
    fn simulate<const N: usize>(&self, task: &AnyTask) -> f64
    where
        Lanes<N>: Width,
    {
        let (p, m) = (task.state_dim(), task.action_dim());
        let mut scratch = task.scratch();
        let mut total = 0.0;
        let whole = TRAJECTORIES / N * N;
        let mut x = vec![Lanes::<N>::default(); p];
        let mut a = vec![Lanes::<N>::default(); m];
        for first in (0..whole).step_by(N) {
            for (i, v) in x.iter_mut().enumerate() {
                *v = Lanes::from_fn(|l| self.starts[first + l][i]);
            }
            for h in 0..HORIZON {
                for (j, v) in a.iter_mut().enumerate() {
                    *v = Lanes::from_fn(|l| self.actions[first + l][h * m + j]);
                }
                let outcomes = task.step_lanes(&mut x, &a, [true; N], &mut scratch);
                total += outcomes.iter().map(|o| o.reward).sum::<f64>();
            }
        }
        for t in whole..TRAJECTORIES {
            let mut x = self.starts[t].clone();
            for h in 0..HORIZON {
                total += task.step(&mut x, &self.actions[t][h * m..(h + 1) * m], &mut scratch).reward;
            }
        }
        total
    }
}

/// `rollouts/parts` (module docs): per system, the whole rollout, its simulation alone and its
/// draws alone, back to back, so that the three are measured within seconds of each other on a
/// machine whose speed drifts.
fn bench_parts(c: &mut Criterion) {
    let mut group = c.benchmark_group(ROLLOUTS_PARTS);
    group.throughput(Throughput::Elements((TRAJECTORIES * HORIZON) as u64));
    let single = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    for domain in Domain::ALL {
        let (task, policy) = rollout_workload(domain);
        // As `rollout` decides: an environment with process noise steps one at a time.
        if !(task.lockstep() && task.disturbance_dim() == 0) {
            continue;
        }
        let part = |name: &str| BenchmarkId::from_parameter(format!("{}/{name}", domain.name()));
        let mut batch = Batch::new(TRAJECTORIES, HORIZON, 0.99);
        group.bench_function(part(PART_ROLLOUT), |b| {
            single.install(|| {
                b.iter(|| {
                    rollout(&task, &policy, STREAM, TRAJECTORIES, &mut batch).unwrap();
                    std::hint::black_box(batch.mean_average_reward())
                });
            });
        });
        let replay = Replay::new(&task, &policy);
        group.bench_function(part(PART_SIMULATION), |b| match task.lanes() {
            16 => b.iter(|| std::hint::black_box(replay.simulate::<16>(&task))),
            _ => b.iter(|| std::hint::black_box(replay.simulate::<8>(&task))),
        });
        // The start's draws, then each step's action noise.
        let per_trajectory = task.state_dim() + HORIZON * task.action_dim();
        group.bench_function(part(PART_DRAWS), |b| {
            b.iter(|| {
                let mut total = 0.0;
                for t in 0..TRAJECTORIES {
                    let mut rng = STREAM.trajectory_rng(t as u64);
                    for _ in 0..per_trajectory {
                        let v: f64 = StandardNormal.sample(&mut rng);
                        total += v;
                    }
                }
                std::hint::black_box(total)
            });
        });
    }
    group.finish();
}

fn bench_reference(c: &mut Criterion) {
    let reference = benches::Reference::new();
    let mut group = c.benchmark_group(ROLLOUTS_REFERENCE);
    group.throughput(Throughput::Elements((TRAJECTORIES * HORIZON) as u64));
    group.bench_function(REFERENCE_SYSTEM, |b| b.iter(|| std::hint::black_box(reference.batch())));
    group.finish();
}

fn bench_estimators(c: &mut Criterion) {
    let mut group = c.benchmark_group("estimator");
    for domain in Domain::ALL {
        let (task, policy) = rollout_workload(domain);
        let mut batch = Batch::new(TRAJECTORIES, HORIZON, 0.99);
        rollout(&task, &policy, Stream { seed: 1, task: 0, iteration: 0 }, TRAJECTORIES, &mut batch).unwrap();
        group.bench_function(BenchmarkId::new("enac", domain.name()), |b| {
            b.iter(|| std::hint::black_box(Enac { ridge: 1e-6 }.estimate(&batch).unwrap()));
        });
        group.bench_function(BenchmarkId::new("reinforce", domain.name()), |b| {
            b.iter(|| std::hint::black_box(Reinforce.estimate(&batch).unwrap()));
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = criterion_config(20);
    targets = bench_rollouts, bench_parts, bench_reference, bench_estimators
}
criterion_main!(benches);
