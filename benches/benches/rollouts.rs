//! Policy-gradient throughput on each system:
//!
//! * `rollouts/single/<system>` and `rollouts/parallel/<system>`: 50 trajectories of 150 steps
//!   of a linear-Gaussian policy (features, Gaussian noise, RK4 step, reward and score
//!   accumulation included) into a reused batch, on one thread and on all cores; the throughput
//!   is environment steps per second, and their ratio is the parallel speedup.
//! * `estimator/enac/<system>` and `estimator/reinforce/<system>`: one estimate from such a
//!   batch (eNAC: the column-scaled QR least squares).

use benches::criterion_config;
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use dynamics::{Domain, Environment};
use policy_gradient::{Batch, Enac, Estimator, Features, LinearGaussianPolicy, Reinforce, Stream, rollout};

const TRAJECTORIES: usize = 50;
const HORIZON: usize = 150;

/// A task whose bounds are lifted, so that every trajectory simulates all `H` steps (a
/// trajectory that leaves the domain would stop simulating and inflate the step count).
fn setup(domain: Domain) -> (dynamics::AnyTask, LinearGaussianPolicy) {
    let mut task = domain.sample(1);
    match &mut task {
        dynamics::AnyTask::MassSpring(t) => t.bounds.fill(f64::INFINITY),
        dynamics::AnyTask::CartPole(t) => t.bounds.fill(f64::INFINITY),
        dynamics::AnyTask::ThreeLink(t) => t.bounds.fill(f64::INFINITY),
        dynamics::AnyTask::Quadrotor(t) => t.bounds.fill(f64::INFINITY),
        dynamics::AnyTask::Linear(t) => t.bounds.fill(f64::INFINITY),
    }
    let policy = LinearGaussianPolicy::zeros(
        Features::GoalRelativeWithBias,
        task.state_dim(),
        vec![0.5; task.action_dim()],
    )
    .unwrap();
    (task, policy)
}

const DOMAINS: [Domain; 4] = [Domain::MassSpring, Domain::CartPole, Domain::ThreeLink, Domain::Quadrotor];

fn bench_rollouts(c: &mut Criterion) {
    let single = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    for (name, pool) in [("single", Some(&single)), ("parallel", None)] {
        let mut group = c.benchmark_group(format!("rollouts/{name}"));
        group.throughput(Throughput::Elements((TRAJECTORIES * HORIZON) as u64));
        for domain in DOMAINS {
            let (task, policy) = setup(domain);
            let mut batch = Batch::new(TRAJECTORIES, HORIZON, 0.99);
            let mut iteration = 0u64;
            group.bench_function(BenchmarkId::from_parameter(domain.name()), |b| {
                b.iter(|| {
                    iteration += 1;
                    let stream = Stream { seed: 1, task: 0, iteration };
                    if let Some(pool) = pool {
                        pool.install(|| rollout(&task, &policy, stream, TRAJECTORIES, &mut batch));
                    } else {
                        rollout(&task, &policy, stream, TRAJECTORIES, &mut batch);
                    }
                    debug_assert!(batch.trajectories.iter().all(|t| t.steps == HORIZON));
                    std::hint::black_box(batch.mean_average_reward())
                });
            });
        }
        group.finish();
    }
}

fn bench_estimators(c: &mut Criterion) {
    let mut group = c.benchmark_group("estimator");
    for domain in DOMAINS {
        let (task, policy) = setup(domain);
        let mut batch = Batch::new(TRAJECTORIES, HORIZON, 0.99);
        rollout(&task, &policy, Stream { seed: 1, task: 0, iteration: 0 }, TRAJECTORIES, &mut batch);
        group.bench_function(BenchmarkId::new("enac", domain.name()), |b| {
            b.iter(|| std::hint::black_box(Enac { ridge: 1e-6 }.estimate(&batch, &policy).unwrap()));
        });
        group.bench_function(BenchmarkId::new("reinforce", domain.name()), |b| {
            b.iter(|| std::hint::black_box(Reinforce.estimate(&batch, &policy).unwrap()));
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = criterion_config(20);
    targets = bench_rollouts, bench_estimators
}
criterion_main!(benches);
