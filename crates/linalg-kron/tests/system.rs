//! The incremental basis system against an independent dense solve.
//!
//! The reference rebuilds `A = Σ_t (s_t s_tᵀ) ⊗ Γ_t` and `b = Σ_t s_t ⊗ (Γ_t α_t)` from the
//! live tasks with faer's Kronecker product and solves `(A/T + λI) vec(L) = b/T` with faer's
//! dense Cholesky. It shares no code with the block, update or PCG paths.

use faer::linalg::solvers::Solve;
use faer::{Mat, MatRef, Side};
use linalg_kron::{BasisSystem, Contribution, Error, Structure, UpdateStrategy};
use proptest::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(Clone)]
struct Task {
    s: Vec<f64>,
    gamma: Mat<f64>,
    alpha: Vec<f64>,
}

fn dense_reference(tasks: &[&Task], d: usize, k: usize, lambda: f64, t: usize) -> Mat<f64> {
    let mut a = Mat::<f64>::zeros(d * k, d * k);
    let mut b = Mat::<f64>::zeros(d * k, 1);
    for task in tasks {
        let s = Mat::from_fn(k, 1, |i, _| task.s[i]);
        let sst = &s * s.transpose();
        a += linalg_kron::kron(sst.as_ref(), task.gamma.as_ref());
        let ga = &task.gamma * Mat::from_fn(d, 1, |i, _| task.alpha[i]);
        b += linalg_kron::kron(s.as_ref(), ga.as_ref());
    }
    let t = t as f64;
    let lhs = Mat::from_fn(d * k, d * k, |i, j| a[(i, j)] / t + if i == j { lambda } else { 0.0 });
    let rhs = Mat::from_fn(d * k, 1, |i, _| b[(i, 0)] / t);
    // Dense Cholesky plus two steps of iterative refinement.
    let llt = lhs.llt(Side::Lower).expect("reference system is SPD");
    let mut x = llt.solve(&rhs);
    for _ in 0..2 {
        let r = &rhs - &lhs * &x;
        x += llt.solve(&r);
    }
    Mat::from_fn(d, k, |i, j| x[(j * d + i, 0)])
}

fn rel_err(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    let diff = (a - b).norm_l2();
    diff / b.norm_l2().max(1e-300)
}

/// A random symmetric PSD `Γ`, block-diagonal with `m` blocks unless `dense`, of random rank
/// per block (possibly zero) and random scale.
fn random_gamma(rng: &mut ChaCha8Rng, n: usize, m: usize, dense: bool) -> Mat<f64> {
    let d = n * m;
    if dense {
        let r = rng.random_range(1..=d);
        let g = Mat::from_fn(d, r, |_, _| rng.random_range(-1.0..1.0));
        return &g * g.transpose();
    }
    let mut gamma = Mat::zeros(d, d);
    for a in 0..m {
        let r = rng.random_range(0..=n);
        let scale = 10f64.powf(rng.random_range(-1.0..1.0));
        let g = Mat::from_fn(n, r, |_, _| scale * rng.random_range(-1.0..1.0));
        let block = &g * g.transpose();
        gamma.as_mut().submatrix_mut(a * n, a * n, n, n).copy_from(&block);
    }
    gamma
}

fn random_task(rng: &mut ChaCha8Rng, n: usize, m: usize, k: usize, dense: bool) -> Task {
    // Sparse coefficients, as the lasso produces them.
    let s = (0..k).map(|_| if rng.random_bool(0.3) { 0.0 } else { rng.random_range(-2.0..2.0) }).collect();
    let alpha = (0..n * m).map(|_| rng.random_range(-3.0..3.0)).collect();
    Task { s, gamma: random_gamma(rng, n, m, dense), alpha }
}

fn contribution(task: &Task) -> Contribution {
    Contribution::new(&task.s, task.gamma.as_ref(), &task.alpha).expect("valid task")
}

/// Adds `count` random tasks (block-diagonal `Γ`) to `system`, sets `T` and solves once.
fn add_solved_tasks(
    system: &mut BasisSystem,
    rng: &mut ChaCha8Rng,
    (n, m, k): (usize, usize, usize),
    count: usize,
) -> Vec<(Task, Contribution)> {
    let tasks: Vec<(Task, Contribution)> = (0..count)
        .map(|_| {
            let t = random_task(rng, n, m, k, false);
            let c = contribution(&t);
            system.add(&c).unwrap();
            (t, c)
        })
        .collect();
    system.set_task_count(tasks.len());
    system.solve().unwrap();
    tasks
}

/// Runs a random sequence of new tasks, revisits, `T` changes and solves, comparing every
/// solve with the dense reference. Returns the worst relative error.
fn run_sequence(
    seed: u64,
    structure: Structure,
    strategy: UpdateStrategy,
    n: usize,
    m: usize,
    k: usize,
    ops: usize,
) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let d = n * m;
    let lambda = 10f64.powf(rng.random_range(-3.0..0.0));
    let structure = match structure {
        Structure::ActionBlocks(_) => Structure::ActionBlocks(m),
        other => other,
    };
    let allow_dense = matches!(structure, Structure::Auto | Structure::Dense);
    let mut system =
        BasisSystem::new(d, k, lambda).unwrap().with_structure(structure).with_strategy(strategy);
    let mut tasks: Vec<(Task, Contribution)> = Vec::new();
    let mut worst = 0.0f64;
    let mut t_override = None;
    for _ in 0..ops {
        let roll: f64 = rng.random();
        if tasks.is_empty() || roll < 0.3 {
            let dense = allow_dense && rng.random_bool(0.1);
            let task = random_task(&mut rng, n, m, k, dense);
            let c = contribution(&task);
            system.add(&c).unwrap();
            tasks.push((task, c));
            system.set_task_count(t_override.unwrap_or(tasks.len()));
        } else if roll < 0.85 {
            // Revisit: often the same task many times.
            let i = if rng.random_bool(0.5) { 0 } else { rng.random_range(0..tasks.len()) };
            system.remove(&tasks[i].1).unwrap();
            let dense = allow_dense && rng.random_bool(0.05);
            let task = random_task(&mut rng, n, m, k, dense);
            let c = contribution(&task);
            system.add(&c).unwrap();
            tasks[i] = (task, c);
        } else {
            // An arbitrary change of T, up or down.
            let t = rng.random_range(1..=3 * tasks.len() + 1);
            t_override = Some(t);
            system.set_task_count(t);
        }
        if rng.random_bool(0.7) {
            let got = system.solve().unwrap();
            let live: Vec<&Task> = tasks.iter().map(|(t, _)| t).collect();
            let want = dense_reference(&live, d, k, lambda, system.task_count());
            worst = worst.max(rel_err(got.as_ref(), want.as_ref()));
        }
    }
    worst
}

const TOL: f64 = 1e-9;

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn cost_model_auto_matches_dense(seed in any::<u64>(), n in 1usize..5, m in 1usize..4, k in 1usize..6) {
        let e = run_sequence(seed, Structure::Auto, UpdateStrategy::CostModel, n, m, k, 40);
        prop_assert!(e <= TOL, "relative error {e:e}");
    }

    #[test]
    fn rank_updates_match_dense(seed in any::<u64>(), n in 1usize..5, m in 1usize..4, k in 1usize..6) {
        let e = run_sequence(seed, Structure::ActionBlocks(0), UpdateStrategy::AlwaysUpdate, n, m, k, 40);
        prop_assert!(e <= TOL, "relative error {e:e}");
    }

    #[test]
    fn dense_structure_updates_match_dense(seed in any::<u64>(), n in 1usize..5, m in 1usize..4, k in 1usize..6) {
        let e = run_sequence(seed, Structure::Dense, UpdateStrategy::AlwaysUpdate, n, m, k, 40);
        prop_assert!(e <= TOL, "relative error {e:e}");
    }

    #[test]
    fn refactor_path_matches_dense(seed in any::<u64>(), n in 1usize..5, m in 1usize..4, k in 1usize..6) {
        let e = run_sequence(seed, Structure::Auto, UpdateStrategy::AlwaysRefactor, n, m, k, 30);
        prop_assert!(e <= TOL, "relative error {e:e}");
    }
}

#[test]
fn thousands_of_revisits_of_one_task_stay_exact() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (n, m, k) = (4, 2, 6);
    let d = n * m;
    let lambda = 0.05;
    let mut system = BasisSystem::new(d, k, lambda).unwrap().with_strategy(UpdateStrategy::AlwaysUpdate);
    let mut tasks = add_solved_tasks(&mut system, &mut rng, (n, m, k), 5);
    let mut worst = 0.0f64;
    for step in 0..3000 {
        system.remove(&tasks[0].1).unwrap();
        let t = random_task(&mut rng, n, m, k, false);
        let c = contribution(&t);
        system.add(&c).unwrap();
        tasks[0] = (t, c);
        let got = system.solve().unwrap();
        if step % 100 == 99 {
            let live: Vec<&Task> = tasks.iter().map(|(t, _)| t).collect();
            let want = dense_reference(&live, d, k, lambda, tasks.len());
            worst = worst.max(rel_err(got.as_ref(), want.as_ref()));
        }
    }
    assert!(worst <= TOL, "relative error {worst:e}");
    let stats = system.stats();
    // The factor was kept up to date by rank updates, not rebuilt every session.
    assert!(stats.rank_updates >= 3000, "{stats:?}");
    assert!(stats.refactors <= 10, "{stats:?}");
}

#[test]
fn new_tasks_refactor_only_when_the_shift_doubles() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (n, m, k) = (3, 1, 4);
    let mut system = BasisSystem::new(n * m, k, 0.1).unwrap().with_strategy(UpdateStrategy::AlwaysUpdate);
    let mut live = Vec::new();
    for t in 1..=1000usize {
        let task = random_task(&mut rng, n, m, k, false);
        system.add(&contribution(&task)).unwrap();
        live.push(task);
        system.set_task_count(t);
        let got = system.solve().unwrap();
        if t % 97 == 0 || t == 1000 {
            let refs: Vec<&Task> = live.iter().collect();
            let want = dense_reference(&refs, n * m, k, 0.1, t);
            assert!(rel_err(got.as_ref(), want.as_ref()) <= TOL);
        }
    }
    // ⌈log₂ 1000⌉ = 10 doublings of the shift, plus the first factorization.
    let stats = system.stats();
    assert!(stats.refactors <= 12, "{stats:?}");
    assert_eq!(stats.pcg_fallbacks, 0, "{stats:?}");
}

#[test]
fn downdate_losing_definiteness_falls_back_to_refactor() {
    // Two small tasks (Γ = 1e-5·I) and a huge one (a dense Γ of norm ~1e10) on a tiny shift.
    // Removing the huge one leaves a matrix of size 1e-5, about the rounding error of the
    // factor it is downdated from, so the downdate loses positive definiteness and must fall
    // back to a refactor (seen to happen for this case; 1e-5 stays well above the threshold
    // at which the first factorization itself would fail).
    let (hv, tv) = (1e9, 1e-5);

    // Two small tasks and a huge one, on a tiny shift. Removing the huge one leaves a matrix
    // of size 1e-6, below the rounding error (1e12 · ε ≈ 1e-4) of the factor it is downdated
    // from, so the downdate cannot keep positive definiteness and must fall back.
    let (d, k) = (3, 2);
    let lambda = 1e-12;
    let mut system = BasisSystem::new(d, k, lambda)
        .unwrap()
        .with_structure(Structure::Dense)
        .with_strategy(UpdateStrategy::AlwaysUpdate);
    let tiny = || Mat::from_fn(d, d, |i, j| if i == j { tv } else { 0.0 });
    let small = Task { s: vec![1.0, 0.5], gamma: tiny(), alpha: vec![1.0, -1.0, 2.0] };
    let other = Task { s: vec![0.3, -1.0], gamma: tiny(), alpha: vec![0.0, 2.0, 1.0] };
    let r = Mat::from_fn(d, d, |i, j| ((i * 7 + j * 3) % 5) as f64 - 2.0 + if i == j { 3.0 } else { 0.0 });
    let g = (&r * r.transpose()) * faer::Scale(hv);
    let huge = Task { s: vec![1.0, -1.0], gamma: g, alpha: vec![0.5, 0.5, 0.5] };
    let (cs, co, ch) = (contribution(&small), contribution(&other), contribution(&huge));
    system.add(&cs).unwrap();
    system.add(&co).unwrap();
    system.add(&ch).unwrap();
    system.set_task_count(3);
    system.solve().unwrap();
    system.remove(&ch).unwrap();
    system.set_task_count(2);
    let got = system.solve().unwrap();
    let want = dense_reference(&[&small, &other], d, k, lambda, 2);
    let err = rel_err(got.as_ref(), want.as_ref());
    assert!(err <= TOL, "relative error {err:e}");
    let stats = system.stats();
    assert_eq!(stats.downdate_fallbacks, 1, "{stats:?}");
}

#[test]
fn structure_is_detected_and_coarsened() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (n, m, k) = (3, 4, 2);
    let mut system = BasisSystem::new(n * m, k, 0.5).unwrap();
    let block = random_task(&mut rng, n, m, k, false);
    // Full-rank blocks, so the finest structure is exactly m blocks.
    let mut block = block;
    for a in 0..m {
        for i in 0..n {
            block.gamma[(a * n + i, a * n + i)] += 1.0;
            if i + 1 < n {
                block.gamma[(a * n + i, a * n + i + 1)] += 0.1;
                block.gamma[(a * n + i + 1, a * n + i)] += 0.1;
            }
        }
    }
    system.add(&contribution(&block)).unwrap();
    assert_eq!(system.block_count(), m);
    let dense = random_task(&mut rng, n, m, k, true);
    system.add(&contribution(&dense)).unwrap();
    assert_eq!(system.block_count(), 1);
    system.set_task_count(2);
    let got = system.solve().unwrap();
    let want = dense_reference(&[&block, &dense], n * m, k, 0.5, 2);
    assert!(rel_err(got.as_ref(), want.as_ref()) <= TOL);
}

#[test]
fn bad_input_is_a_typed_error_and_leaves_the_system_unchanged() {
    let (d, k) = (4, 2);
    assert_eq!(BasisSystem::new(d, k, 0.0).unwrap_err(), Error::InvalidLambda(0.0));
    assert!(matches!(BasisSystem::new(d, k, f64::NAN), Err(Error::InvalidLambda(_))));
    assert!(matches!(BasisSystem::new(d, k, -1.0), Err(Error::InvalidLambda(_))));

    let mut system = BasisSystem::new(d, k, 0.1).unwrap().with_structure(Structure::ActionBlocks(2));
    assert_eq!(system.solve().unwrap_err(), Error::NoTasks);
    let eye = Mat::<f64>::identity(d, d);
    system.add(&Contribution::new(&[1.0, 2.0], eye.as_ref(), &[1.0; 4]).unwrap()).unwrap();
    system.set_task_count(1);
    let before = (system.a_dense(), system.b_dense(), system.solve().unwrap());

    let err = Contribution::new(&[f64::NAN, 1.0], eye.as_ref(), &[1.0; 4]).unwrap_err();
    assert!(matches!(err, Error::NonFinite { what: "s", index: 0, value } if value.is_nan()));
    let err = Contribution::new(&[1.0, 1.0], eye.as_ref(), &[1.0, f64::INFINITY, 0.0, 0.0]).unwrap_err();
    assert!(matches!(err, Error::NonFinite { what: "alpha", index: 1, .. }));
    let mut g = eye.clone();
    g[(2, 1)] = f64::NAN;
    assert!(matches!(
        Contribution::new(&[1.0, 1.0], g.as_ref(), &[0.0; 4]),
        Err(Error::NonFinite { what: "gamma", .. })
    ));
    let mut g = eye.clone();
    g[(0, 1)] = 0.5;
    assert!(matches!(
        Contribution::new(&[1.0, 1.0], g.as_ref(), &[0.0; 4]),
        Err(Error::NotSymmetric { row: 1, col: 0, .. })
    ));
    let mut g = eye.clone();
    g[(3, 3)] = -0.5;
    assert!(matches!(
        Contribution::new(&[1.0, 1.0], g.as_ref(), &[0.0; 4]),
        Err(Error::NotPositiveSemiDefinite { eigenvalue, .. }) if (eigenvalue + 0.5).abs() < 1e-12
    ));
    // Valid, but not of the declared structure.
    let mut g = eye.clone();
    g[(0, 3)] = 0.25;
    g[(3, 0)] = 0.25;
    let c = Contribution::new(&[1.0, 1.0], g.as_ref(), &[0.0; 4]).unwrap();
    assert!(matches!(system.add(&c), Err(Error::NotBlockDiagonal { blocks: 2, block_size: 2, .. })));
    assert!(matches!(system.remove(&c), Err(Error::NotBlockDiagonal { .. })));

    assert_eq!(system.a_dense(), before.0);
    assert_eq!(system.b_dense(), before.1);
    assert_eq!(system.solve().unwrap(), before.2);
}

#[test]
fn removing_what_was_never_added_is_reported() {
    let d = 2;
    let mut system = BasisSystem::new(d, 1, 1e-3).unwrap();
    let eye = Mat::<f64>::identity(d, d);
    system.add(&Contribution::new(&[1.0], eye.as_ref(), &[1.0, 1.0]).unwrap()).unwrap();
    system.set_task_count(1);
    system.solve().unwrap();
    let big = Mat::from_fn(d, d, |i, j| if i == j { 10.0 } else { 0.0 });
    system.remove(&Contribution::new(&[1.0], big.as_ref(), &[0.0, 0.0]).unwrap()).unwrap();
    assert!(matches!(system.solve(), Err(Error::NotPositiveDefinite { .. })));
}

#[test]
fn a_failed_solve_keeps_the_stored_sums_exact() {
    // Two action blocks; a removal of something never added makes the first block indefinite.
    // Every block must still hold the exact sums, so adding it back restores the solution.
    let d = 4;
    let mut system = BasisSystem::new(d, 2, 1e-3).unwrap().with_structure(Structure::ActionBlocks(2));
    let gamma = Mat::from_fn(d, d, |i, j| if i == j { 1.0 + i as f64 } else { 0.0 });
    system.add(&Contribution::new(&[1.0, 0.5], gamma.as_ref(), &[1.0, 2.0, 3.0, 4.0]).unwrap()).unwrap();
    system.set_task_count(1);
    let before = system.solve().unwrap();
    let big = Mat::from_fn(d, d, |i, j| if i == j { 10.0 } else { 0.0 });
    let ghost = Contribution::new(&[1.0, 1.0], big.as_ref(), &[1.0, -1.0, 0.5, 2.0]).unwrap();
    system.remove(&ghost).unwrap();
    assert!(matches!(system.solve(), Err(Error::NotPositiveDefinite { .. })));
    system.add(&ghost).unwrap();
    let after = system.solve().unwrap();
    assert!(rel_err(after.as_ref(), before.as_ref()) < 1e-12, "{after:?} vs {before:?}");
}

#[test]
fn a_restored_snapshot_continues_bit_identically() {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let (n, m, k) = (3, 2, 4);
    let mut system = BasisSystem::new(n * m, k, 0.05).unwrap();
    let mut tasks: Vec<Contribution> =
        (0..4).map(|_| contribution(&random_task(&mut rng, n, m, k, false))).collect();
    for c in &tasks {
        system.add(c).unwrap();
    }
    system.set_task_count(4);
    system.solve().unwrap();
    let snapshot = system.snapshot();
    let mut restored = BasisSystem::restore(&snapshot).unwrap();
    for step in 0..50 {
        let i = step % tasks.len();
        let next = contribution(&random_task(&mut rng, n, m, k, false));
        for s in [&mut system, &mut restored] {
            s.remove(&tasks[i]).unwrap();
            s.add(&next).unwrap();
        }
        tasks[i] = next;
        let (a, b) = (system.solve().unwrap(), restored.solve().unwrap());
        assert_eq!(a, b, "step {step}");
    }
    assert_eq!(system.snapshot(), restored.snapshot());
}

#[test]
fn a_drifted_factor_is_rebuilt_and_revisits_stay_exact() {
    // Sizes where the cost model updates the factor on a revisit (k above the crossover), so
    // the factor accumulates the rounding of thousands of updates and downdates.
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let (n, m, k) = (2, 1, 48);
    let d = n * m;
    let lambda = 1e-3;
    let mut system = BasisSystem::new(d, k, lambda).unwrap();
    let mut tasks = add_solved_tasks(&mut system, &mut rng, (n, m, k), 6);
    let start = system.stats();
    let mut worst = 0.0f64;
    let mut restored = None;
    let revisits = 3000;
    for step in 0..revisits {
        let i = step % 2;
        let t = random_task(&mut rng, n, m, k, false);
        let c = contribution(&t);
        for s in std::iter::once(&mut system).chain(restored.as_mut()) {
            s.remove(&tasks[i].1).unwrap();
            s.add(&c).unwrap();
        }
        tasks[i] = (t, c);
        let got = system.solve().unwrap();
        if let Some(r) = restored.as_mut() {
            assert_eq!(r.solve().unwrap(), got, "restored system, step {step}");
        }
        if step == revisits / 2 {
            // The drift flag is part of the state: a restored system makes the same choices.
            restored = BasisSystem::restore(&system.snapshot());
        }
        if step % 50 == 49 {
            let live: Vec<&Task> = tasks.iter().map(|(t, _)| t).collect();
            let want = dense_reference(&live, d, k, lambda, tasks.len());
            worst = worst.max(rel_err(got.as_ref(), want.as_ref()));
        }
    }
    assert!(worst <= TOL, "relative error {worst:e}");
    let stats = system.stats();
    let (updates, refactors, iterations) = (
        stats.rank_updates - start.rank_updates,
        stats.refactors - start.refactors,
        stats.pcg_iterations - start.pcg_iterations,
    );
    // The factor drifted (a direct solve missed the tolerance) and was rebuilt: each PCG step
    // is followed by a refactor at the next revisit, instead of a PCG step on every revisit
    // from then on. Without the rebuild the steps would number in the thousands.
    assert!(refactors >= 1, "updates {updates}, refactors {refactors}, PCG iterations {iterations}");
    assert!(
        iterations <= 2 * refactors + 2,
        "updates {updates}, refactors {refactors}, PCG iterations {iterations}"
    );
    // Most revisits still update the factor (here it drifts past the tolerance about every
    // fifteen revisits: at this size a refactor is cheap, and the rebuild is what keeps the
    // direct solve within it).
    assert!(updates >= revisits * 3 / 4, "updates {updates}, refactors {refactors}");
}

#[test]
fn products_that_overflow_are_refused_and_no_basis_is_ever_non_finite() {
    // Finite inputs whose product Γα overflows.
    let big = Mat::from_fn(2, 2, |i, j| if i == j { 1e300 } else { 0.0 });
    let err = Contribution::new(&[1.0], big.as_ref(), &[1e10, 1.0]).unwrap_err();
    assert!(matches!(err, Error::NonFinite { what: "gamma * alpha", index: 0, .. }), "{err}");
    // s sᵀ ⊗ Γ overflowing.
    let eye = Mat::<f64>::identity(2, 2);
    let err = Contribution::new(&[1e200], eye.as_ref(), &[0.0, 0.0]).unwrap_err();
    assert!(matches!(err, Error::NonFinite { .. }), "{err}");
    // Each contribution is finite, their sum would not be: the add that would overflow the
    // stored sums is refused, and the system stays as it was.
    let mut system = BasisSystem::new(2, 1, 1e-3).unwrap();
    let c = Contribution::new(&[1e144], eye.as_ref(), &[1e144, 1.0]).unwrap();
    system.add(&c).unwrap();
    let mut refused = 0;
    for _ in 0..100 {
        if let Err(err) = system.add(&c) {
            assert!(
                matches!(err, Error::NonFinite { what: "the sums A and b (they would overflow)", .. }),
                "{err}"
            );
            refused += 1;
        }
    }
    assert!(refused > 0, "a hundred adds of 1e288 never reached the bound");
    system.set_task_count(101 - refused);
    let basis = system.solve().unwrap();
    assert!((0..2).all(|i| basis[(i, 0)].is_finite()), "{basis:?}");
    // Finite sums whose solution overflows: L = b/A = α/s = 1e308/1e-100.
    let mut system = BasisSystem::new(1, 1, 1e-300).unwrap();
    let one = Mat::<f64>::identity(1, 1);
    system.add(&Contribution::new(&[1e-100], one.as_ref(), &[1e308]).unwrap()).unwrap();
    system.set_task_count(1);
    let err = system.solve().unwrap_err();
    assert!(matches!(err, Error::NonFinite { what: "basis", index: 0, .. }), "{err}");
}
