//! The PG-ELLA basis update: one session's change to `(A/T + λI) vec(L) = b/T` and the solve
//! for `L`, on the incremental system of `linalg-kron`.
//!
//! * `revisit`: remove a task's old contribution, add its new one, solve. This is the
//!   `O(k²d³)` path the paper claims (rank-`2d` update of the Cholesky factor), measured
//!   against `dense_refactor`, the same session with a full `O(k³d³)` refactorization of the
//!   unsplit `dk × dk` system, as public implementations do it.
//! * `new_task`: add a contribution and increment `T` (which moves the diagonal shift `λT`),
//!   solve. Averaged over many sessions, this includes the refactor on every doubling of `T`.
//! * `rank_update`: the factor update alone, `N = 1024`, rank 32 (a revisit at `d = 16, k = 64`):
//!   `linalg_kron::update::rank_update` against faer's `rank_r_update_clobber`.
//! * `tasks`: the revisit session at `d = 16, k = 8` with `T` from 10 to 10,000 tasks already
//!   in the system, to show the cost does not depend on `T`.
//!
//! Grid: `d ∈ {4, 8, 16, 32, 64}`, `k ∈ {2, 4, 8, 16, 32, 64}` with `dk ≤ 2048`, and
//! `m ∈ {1, 4}` action blocks (`m = 4` splits the system into four of size `dk/4`).

use benches::{criterion_config, rng, task};
use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use linalg_kron::{BasisSystem, Contribution, Structure, UpdateStrategy};

const LAMBDA: f64 = 1e-2;
const WARM_TASKS: usize = 20;

/// A system holding `tasks` tasks, solved once, plus two alternative contributions for the
/// revisited task.
fn setup(
    d: usize,
    k: usize,
    m: usize,
    tasks: usize,
    structure: Structure,
    strategy: UpdateStrategy,
) -> (BasisSystem, [Contribution; 2]) {
    let mut r = rng(((d * 131 + k) * 7 + m) as u64);
    let mut system =
        BasisSystem::new(d, k, LAMBDA).unwrap().with_structure(structure).with_strategy(strategy);
    let first = task(&mut r, d, k, m);
    system.add(&first).unwrap();
    for _ in 1..tasks {
        system.add(&task(&mut r, d, k, m)).unwrap();
    }
    system.set_task_count(tasks);
    system.solve().unwrap();
    (system, [first, task(&mut r, d, k, m)])
}

fn revisit(system: &mut BasisSystem, pair: &mut [Contribution; 2]) {
    system.remove(&pair[0]).unwrap();
    system.add(&pair[1]).unwrap();
    std::hint::black_box(system.solve().unwrap());
    pair.swap(0, 1);
}

fn grid() -> Vec<(usize, usize)> {
    let mut cells = Vec::new();
    for d in [4, 8, 16, 32, 64] {
        for k in [2, 4, 8, 16, 32, 64] {
            if d * k <= 2048 {
                cells.push((d, k));
            }
        }
    }
    cells
}

fn bench_revisit(c: &mut Criterion) {
    for m in [1, 4] {
        let mut group = c.benchmark_group(benches::ids::basis_revisit(m));
        for (d, k) in grid() {
            let (mut system, mut pair) =
                setup(d, k, m, WARM_TASKS, Structure::ActionBlocks(m), UpdateStrategy::CostModel);
            group.bench_function(BenchmarkId::from_parameter(benches::ids::basis_cell(d, k)), |b| {
                b.iter(|| revisit(&mut system, &mut pair));
            });
        }
        group.finish();
    }
}

/// The two exact paths of one block side by side, without the cost model choosing: where
/// they cross is what the solver's internal cost constant `UPDATE_TO_FACTOR_COST` encodes.
fn bench_crossover(c: &mut Criterion) {
    for (name, strategy) in
        [("update", UpdateStrategy::AlwaysUpdate), ("refactor", UpdateStrategy::AlwaysRefactor)]
    {
        let mut group = c.benchmark_group(format!("basis_update/crossover_{name}"));
        for d in [4, 16] {
            for k in [2, 4, 8, 16, 32] {
                let (mut system, mut pair) = setup(d, k, 1, WARM_TASKS, Structure::Dense, strategy);
                group.bench_function(BenchmarkId::from_parameter(benches::ids::basis_cell(d, k)), |b| {
                    b.iter(|| revisit(&mut system, &mut pair));
                });
            }
        }
        group.finish();
    }
}

fn bench_dense_refactor(c: &mut Criterion) {
    for m in [1, 4] {
        let mut group = c.benchmark_group(benches::ids::basis_dense(m));
        for (d, k) in grid() {
            let (mut system, mut pair) =
                setup(d, k, m, WARM_TASKS, Structure::Dense, UpdateStrategy::AlwaysRefactor);
            group.bench_function(BenchmarkId::from_parameter(benches::ids::basis_cell(d, k)), |b| {
                b.iter(|| revisit(&mut system, &mut pair));
            });
        }
        group.finish();
    }
}

fn bench_new_task(c: &mut Criterion) {
    for m in [1, 4] {
        let mut group = c.benchmark_group(format!("basis_update/new_task/m{m}"));
        for (d, k) in grid() {
            let (mut system, _) =
                setup(d, k, m, WARM_TASKS, Structure::ActionBlocks(m), UpdateStrategy::CostModel);
            let mut r = rng(99);
            let fresh: Vec<Contribution> = (0..64).map(|_| task(&mut r, d, k, m)).collect();
            let mut next = 0usize;
            group.bench_function(BenchmarkId::from_parameter(benches::ids::basis_cell(d, k)), |b| {
                b.iter(|| {
                    system.add(&fresh[next % fresh.len()]).unwrap();
                    next += 1;
                    system.set_task_count(system.task_count() + 1);
                    std::hint::black_box(system.solve().unwrap());
                });
            });
        }
        group.finish();
    }
}

fn bench_tasks(c: &mut Criterion) {
    let (d, k, m) = (16, 8, 1);
    let mut group = c.benchmark_group(benches::ids::BASIS_TASKS);
    for tasks in [10, 100, 1000, 10_000] {
        let (mut system, mut pair) =
            setup(d, k, m, tasks, Structure::ActionBlocks(m), UpdateStrategy::CostModel);
        group.bench_function(BenchmarkId::from_parameter(format!("T{tasks}")), |b| {
            b.iter(|| revisit(&mut system, &mut pair));
        });
    }
    group.finish();
}

/// The factor update alone: rank 32 (16 updates, then the same 16 columns downdated with half
/// their weight) of an `N = 1024` factor, each kernel on its preferred layout.
fn bench_rank_update(c: &mut Criterion) {
    use linalg_kron::update::{leading_dimension, rank_update, rank_update_faer};
    let (n, rank) = (1024, 32);
    let mut r = rng(5);
    let mut l = vec![0.0; n * n];
    for j in 0..n {
        l[j * n + j] = 3.0;
        for i in j + 1..n {
            l[j * n + i] = (rand::RngExt::random::<f64>(&mut r) - 0.5) / (n as f64).sqrt();
        }
    }
    // The downdates remove half of what the updates add, so the result is definite.
    let half: Vec<f64> = (0..n * rank / 2).map(|_| rand::RngExt::random::<f64>(&mut r) - 0.5).collect();
    let w: Vec<f64> = half.iter().chain(&half).copied().collect();
    let alpha: Vec<f64> = (0..rank).map(|t| if t < rank / 2 { 1.0 } else { -0.5 }).collect();
    // Each iteration starts from the same factor (copied outside the measurement).
    let mut group = c.benchmark_group(benches::ids::RANK_UPDATE);
    group.bench_function(BenchmarkId::from_parameter(benches::ids::RANK_UPDATE_FAER), |b| {
        b.iter_batched_ref(
            || (l.clone(), w.clone(), alpha.clone()),
            |(l, w, alpha)| rank_update_faer(l, w, alpha).unwrap(),
            BatchSize::LargeInput,
        );
    });
    let ld = leading_dimension(n);
    let pad = |v: &[f64], cols: usize| {
        let mut out = vec![0.0; ld * cols];
        for c in 0..cols {
            out[c * ld..c * ld + n].copy_from_slice(&v[c * n..(c + 1) * n]);
        }
        out
    };
    let (lp, wp) = (pad(&l, n), pad(&w, rank));
    group.bench_function(BenchmarkId::from_parameter(benches::ids::RANK_UPDATE_OWN), |b| {
        b.iter_batched_ref(
            || (lp.clone(), wp.clone(), alpha.clone()),
            |(l, w, alpha)| rank_update(l, w, alpha, n, ld).unwrap(),
            BatchSize::LargeInput,
        );
    });
    group.finish();
}

criterion_group! {
    name = benches;
    config = criterion_config(10);
    targets = bench_revisit, bench_crossover, bench_dense_refactor, bench_new_task, bench_tasks, bench_rank_update
}
criterion_main!(benches);
