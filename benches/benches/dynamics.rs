//! Simulation speed of each system: one environment step (reward, RK4 with zero-order hold,
//! bounds check) with a fixed small action, in steps per second on one core. This is the
//! innermost loop of every rollout; the 3CP step includes its 10 RK4 substeps.

use benches::criterion_config;
use benches::ids::{DYNAMICS_STEP, DYNAMICS_STEPS_PER_ITERATION};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use dynamics::{Domain, Environment};

const STEPS: u64 = DYNAMICS_STEPS_PER_ITERATION as u64;

fn bench_steps(c: &mut Criterion) {
    let mut group = c.benchmark_group(DYNAMICS_STEP);
    group.throughput(Throughput::Elements(STEPS));
    for domain in Domain::ALL {
        let task = domain.sample(1);
        let (p, m) = (task.state_dim(), task.action_dim());
        let mut scratch = task.scratch();
        let mut x = vec![0.0; p];
        let action = vec![0.01; m];
        group.bench_function(BenchmarkId::from_parameter(domain.name()), |b| {
            b.iter(|| {
                task.reset(&vec![0.0; p], &mut x);
                let mut total = 0.0;
                for _ in 0..STEPS {
                    let out = task.step(&mut x, &action, &mut scratch);
                    total += out.reward;
                    if out.terminated.is_some() {
                        task.reset(&vec![0.0; p], &mut x);
                    }
                }
                std::hint::black_box(total)
            });
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = criterion_config(20);
    targets = bench_steps
}
criterion_main!(benches);
