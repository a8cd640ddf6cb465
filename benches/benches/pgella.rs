//! One PG-ELLA session (`Learner::update`: validation, coefficient lasso, basis update) with
//! `T` = 10, 100, 1000 and 10,000 tasks already observed, at `d = 8` (two action blocks of
//! four features) and `k = 4`: the paper's claim is that this cost does not depend on `T`.

use benches::{block_hessian, criterion_config, rng};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use pgella::{Config, Learner};
use rand::RngExt;

fn bench_session(c: &mut Criterion) {
    let (d, k, m) = (8, 4, 2);
    let mut group = c.benchmark_group("pgella/session");
    for tasks in [10usize, 100, 1000, 10_000] {
        let mut r = rng(tasks as u64);
        let config = Config { k, mu: 1e-3, lambda: 1e-3, ..Config::default() }.check().unwrap();
        let mut learner = Learner::new(config, d).unwrap();
        for t in 0..tasks {
            let alpha: Vec<f64> = (0..d).map(|_| r.random_range(-1.0..1.0)).collect();
            learner.update(&format!("t{t}"), &alpha, block_hessian(&mut r, d, m).as_ref()).unwrap();
        }
        let sessions: Vec<(Vec<f64>, faer::Mat<f64>)> = (0..16)
            .map(|_| ((0..d).map(|_| r.random_range(-1.0..1.0)).collect(), block_hessian(&mut r, d, m)))
            .collect();
        let mut i = 0usize;
        group.bench_function(BenchmarkId::from_parameter(format!("T{tasks}")), |b| {
            b.iter(|| {
                let (alpha, gamma) = &sessions[i % sessions.len()];
                let key = format!("t{}", i % tasks);
                i += 1;
                std::hint::black_box(learner.update(&key, alpha, gamma.as_ref()).unwrap())
            });
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = criterion_config(20);
    targets = bench_session
}
criterion_main!(benches);
