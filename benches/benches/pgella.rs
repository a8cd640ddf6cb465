//! PG-ELLA sessions.
//!
//! * `pgella/session/T<T>`: one `Learner::update` (validation, coefficient lasso, basis update)
//!   with `T` = 10, 100, 1000 and 10,000 tasks already observed, at `d = 8` (two action blocks
//!   of four features) and `k = 4`: the paper's claim is that this cost does not depend on `T`.
//! * `pgella/domain_session/<system>`: one whole learning session of `cargo xtask reproduce` on
//!   each system, with its experiment's settings (`N` trajectories of 150 steps, eNAC, the
//!   Fisher `Γ`, `k`), on a learner that has seen every task of a 30-task draw once; and
//!   `pgella/domain_update/<system>` the same session's `Learner::update` alone, from the
//!   session's `(α, Γ)`. Their difference is the simulation and estimation share.

use benches::{Settings, block_hessian, criterion_config, experiment_settings, rng};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use dynamics::{AnyTask, Domain, Environment};
use pgella::{Config, Learner};
use policy_gradient::{
    Enac, Estimator, Features, HessianForm, LinearGaussianPolicy, PolicyGradient, StepRule, Stream,
    Summaries, hessian, rollout,
};
use rand::RngExt;

fn bench_session(c: &mut Criterion) {
    let (d, k, m) = (8, 4, 2);
    let mut group = c.benchmark_group(benches::ids::PGELLA_SESSION);
    for tasks in [10usize, 100, 1000, 10_000] {
        let mut r = rng(tasks as u64);
        let config = Config::new(k, 1e-3, 1e-3).check().unwrap();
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

fn bench_domain_sessions(c: &mut Criterion) {
    let mut sessions = c.benchmark_group(benches::ids::PGELLA_DOMAIN_SESSION);
    let mut updates = Vec::new();
    for domain in Domain::ALL {
        let Settings { trajectories, k, sigma, epsilon } = experiment_settings(domain);
        let tasks: Vec<AnyTask> = (0..30).map(|i| domain.sample(i)).collect();
        let template =
            LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, tasks[0].state_dim(), sigma).unwrap();
        let base = PolicyGradient {
            estimator: Enac { ridge: 1e-6 },
            step: StepRule::KlBounded { epsilon },
            trajectories,
            horizon: 150,
            gamma: 0.99,
        };
        let config = Config::new(k, 1e-3, 1e-5).check().unwrap();
        let mut learner = Learner::new(config, template.dim()).unwrap();
        for (t, task) in tasks.iter().enumerate() {
            learner.session(&format!("t{t}"), task, &base, &template, None).unwrap();
        }
        let mut i = 0usize;
        sessions.bench_function(BenchmarkId::from_parameter(domain.name()), |b| {
            b.iter(|| {
                let t = i % tasks.len();
                i += 1;
                std::hint::black_box(
                    learner.session(&format!("t{t}"), &tasks[t], &base, &template, None).unwrap(),
                )
            });
        });
        // The same session's (α, Γ), for the update alone (Γ needs the batch's Σφφᵀ, which the
        // base learner's own batch leaves out).
        let mut batch = base.batch().with_summaries(Summaries::Full);
        let mut policy = template.clone();
        policy.theta = learner.policy("t0").expect("t0 was observed");
        rollout(&tasks[0], &policy, Stream { seed: 9, task: 0, iteration: 0 }, trajectories, &mut batch)
            .unwrap();
        let estimate = base.estimator.estimate(&batch).unwrap();
        let gamma = hessian(&batch, &policy, HessianForm::Fisher, 1e-6).unwrap();
        let mut alpha = policy.theta.clone();
        for (a, s) in alpha.iter_mut().zip(base.step.step(&estimate).unwrap()) {
            *a += s;
        }
        updates.push((domain, learner, alpha, gamma, tasks.len()));
    }
    sessions.finish();
    let mut group = c.benchmark_group(benches::ids::PGELLA_DOMAIN_UPDATE);
    for (domain, mut learner, alpha, gamma, tasks) in updates {
        let mut i = 0usize;
        group.bench_function(BenchmarkId::from_parameter(domain.name()), |b| {
            b.iter(|| {
                let key = format!("t{}", i % tasks);
                i += 1;
                std::hint::black_box(learner.update(&key, &alpha, gamma.as_ref()).unwrap())
            });
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = criterion_config(20);
    targets = bench_session, bench_domain_sessions
}
criterion_main!(benches);
