//! The PG-ELLA coefficient step: one Gram-form Lasso `min_s μ‖s‖₁ + (α − Ls)ᵀΓ(α − Ls)` with
//! `Q = LᵀΓL`, `c = LᵀΓα`, for `k ∈ {2, 4, 8, 16, 32, 64}` latent components at `d = 16`, a
//! penalty of a tenth of the critical one (a typical sparse solution), solved cold to the
//! default tolerance. This is the per-session cost the lasso adds to the basis update.

use benches::{block_hessian, criterion_config, rng};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use faer::Mat;
use lasso::{GramLasso, Options};
use rand::RngExt;

fn bench_gram(c: &mut Criterion) {
    let d = 16;
    let mut group = c.benchmark_group("lasso/gram");
    for k in [2, 4, 8, 16, 32, 64] {
        let mut r = rng(k as u64);
        let basis = Mat::<f64>::from_fn(d, k, |_, _| r.random_range(-1.0..1.0));
        let gamma = block_hessian(&mut r, d, 1);
        let alpha = Mat::<f64>::from_fn(d, 1, |_, _| r.random_range(-1.0..1.0));
        let lg = basis.transpose() * &gamma;
        let q_mat = &lg * &basis;
        let c_mat = &lg * &alpha;
        let y_sq = (alpha.transpose() * &gamma * &alpha)[(0, 0)];
        let q: Vec<f64> = (0..k * k).map(|i| q_mat[(i % k, i / k)]).collect();
        let cv: Vec<f64> = (0..k).map(|i| c_mat[(i, 0)]).collect();
        let probe = GramLasso::new(&q, &cv, y_sq, 0.0).unwrap();
        let problem = probe.with_penalty(0.1 * probe.critical_penalty()).unwrap();
        let options = Options::default();
        group.bench_function(BenchmarkId::from_parameter(format!("k{k}")), |b| {
            b.iter(|| std::hint::black_box(problem.solve(&options).unwrap()));
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = criterion_config(20);
    targets = bench_gram
}
criterion_main!(benches);
