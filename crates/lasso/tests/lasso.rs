//! The Lasso solvers against independent references: scikit-learn's solutions, exhaustive
//! active-set enumeration, the KKT conditions, and each other.

use lasso::{ElasticNet, Error, GramLasso, Options, Status, geometric_penalties};
use proptest::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn tight() -> Options {
    Options::new(1e-13, 100_000)
}

/// A random problem with `n` samples and `p` features (some correlated).
fn random_design(rng: &mut ChaCha8Rng, n: usize, p: usize) -> (Vec<f64>, Vec<f64>) {
    let mut x: Vec<f64> = (0..n * p).map(|_| rng.random_range(-1.0..1.0)).collect();
    if p > 1 && rng.random_bool(0.3) {
        for i in 0..n {
            x[n + i] = x[i] + 0.05 * rng.random_range(-1.0..1.0);
        }
    }
    let w: Vec<f64> =
        (0..p).map(|_| if rng.random_bool(0.5) { rng.random_range(-2.0..2.0) } else { 0.0 }).collect();
    let y = (0..n)
        .map(|i| (0..p).map(|j| x[i + j * n] * w[j]).sum::<f64>() + 0.2 * rng.random_range(-1.0..1.0))
        .collect();
    (x, y)
}

/// `Q = XᵀX`, `c = Xᵀy`, `‖y‖²`.
fn gram_of(x: &[f64], y: &[f64], n: usize, p: usize) -> (Vec<f64>, Vec<f64>, f64) {
    let col = |j: usize| &x[j * n..(j + 1) * n];
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(u, v)| u * v).sum::<f64>();
    let q = (0..p * p).map(|idx| dot(col(idx % p), col(idx / p))).collect();
    let c = (0..p).map(|j| dot(col(j), y)).collect();
    (q, c, dot(y, y))
}

/// The KKT conditions of `μ‖s‖₁ + sᵀQs − 2cᵀs`, checked independently of the solver.
fn kkt_violation(q: &[f64], c: &[f64], mu: f64, s: &[f64]) -> f64 {
    let k = c.len();
    (0..k)
        .map(|j| {
            let grad = 2.0 * ((0..k).map(|i| q[j + i * k] * s[i]).sum::<f64>() - c[j]);
            if s[j] > 0.0 {
                (grad + mu).abs()
            } else if s[j] < 0.0 {
                (grad - mu).abs()
            } else {
                (grad.abs() - mu).max(0.0)
            }
        })
        .fold(0.0, f64::max)
}

/// Solves the dense system `a x = b` by Gaussian elimination with partial pivoting.
fn solve_dense(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    for col in 0..n {
        let pivot = (col..n).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-12 {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        let (top, rest) = a.split_at_mut(col + 1);
        let pivot_row = &top[col];
        for (offset, row) in rest.iter_mut().enumerate() {
            let f = row[col] / pivot_row[col];
            for (x, p) in row[col..].iter_mut().zip(&pivot_row[col..]) {
                *x -= f * p;
            }
            b[col + 1 + offset] -= f * b[col];
        }
    }
    let mut x = vec![0.0; n];
    for row in (0..n).rev() {
        x[row] = (b[row] - (row + 1..n).map(|k| a[row][k] * x[k]).sum::<f64>()) / a[row][row];
    }
    Some(x)
}

/// The exact Lasso solution by enumerating every sign pattern `σ ∈ {−1, 0, 1}^k`: on the active
/// set, `Q_AA s_A = c_A − (μ/2) σ_A`; keep candidates whose signs match and that satisfy the
/// KKT conditions off the active set; return the one of least objective.
fn enumerate(q: &[f64], c: &[f64], mu: f64) -> Vec<f64> {
    let k = c.len();
    let objective = |s: &[f64]| {
        let quad: f64 = (0..k).map(|i| (0..k).map(|j| s[i] * q[i + j * k] * s[j]).sum::<f64>()).sum();
        quad - 2.0 * (0..k).map(|j| c[j] * s[j]).sum::<f64>() + mu * s.iter().map(|v| v.abs()).sum::<f64>()
    };
    let mut best: Option<(f64, Vec<f64>)> = None;
    for code in 0..3usize.pow(k as u32) {
        let signs: Vec<f64> = (0..k).map(|j| (code / 3usize.pow(j as u32) % 3) as f64 - 1.0).collect();
        let active: Vec<usize> = (0..k).filter(|&j| signs[j] != 0.0).collect();
        let a = active.iter().map(|&i| active.iter().map(|&j| q[i + j * k]).collect()).collect();
        let b = active.iter().map(|&i| c[i] - 0.5 * mu * signs[i]).collect();
        let Some(sa) = solve_dense(a, b) else { continue };
        let mut s = vec![0.0; k];
        for (&j, &v) in active.iter().zip(&sa) {
            s[j] = v;
        }
        let consistent = active.iter().all(|&j| signs[j] * s[j] > 0.0);
        if consistent && kkt_violation(q, c, mu, &s) <= 1e-9 {
            let f = objective(&s);
            if best.as_ref().is_none_or(|(g, _)| f < *g) {
                best = Some((f, s));
            }
        }
    }
    best.expect("a strictly convex Lasso has a solution").1
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn gram_solution_satisfies_kkt(seed in any::<u64>(), n in 3usize..30, p in 1usize..12, frac in 0.01f64..1.2) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (x, y) = random_design(&mut rng, n, p);
        let (q, c, y_sq) = gram_of(&x, &y, n, p);
        let probe = GramLasso::new(&q, &c, y_sq, 0.0).unwrap();
        let mu = frac * probe.critical_penalty();
        let solution = probe.with_penalty(mu).unwrap().solve(&tight()).unwrap();
        prop_assert!(solution.converged(), "{solution:?}");
        prop_assert!(kkt_violation(&q, &c, mu, &solution.coefficients) <= 1e-8);
        prop_assert!(solution.duality_gap.unwrap() <= 1e-12 * y_sq.max(1.0));
    }

    #[test]
    fn gram_matches_enumeration(seed in any::<u64>(), k in 1usize..6, frac in 0.01f64..1.0) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = k + 3;
        let (x, y) = random_design(&mut rng, n, k);
        let (q, c, y_sq) = gram_of(&x, &y, n, k);
        let mu = frac * GramLasso::new(&q, &c, y_sq, 0.0).unwrap().critical_penalty();
        let got = GramLasso::new(&q, &c, y_sq, mu).unwrap().solve(&tight()).unwrap();
        let want = enumerate(&q, &c, mu);
        for (g, w) in got.coefficients.iter().zip(&want) {
            prop_assert!((g - w).abs() <= 1e-7 * (1.0 + w.abs()), "{:?} vs {:?}", got.coefficients, want);
        }
    }

    #[test]
    fn gram_and_design_forms_agree(seed in any::<u64>(), n in 3usize..30, p in 1usize..10, frac in 0.02f64..1.0) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (x, y) = random_design(&mut rng, n, p);
        let design = ElasticNet::lasso(&x, n, p, &y, 0.0).unwrap();
        let alpha = frac * design.critical_penalty();
        let w = design.with_alpha(alpha).unwrap().solve(&tight()).unwrap();
        // (1/(2n))‖y − Xw‖² + α‖w‖₁ is (1/(2n)) times the Gram objective with μ = 2nα.
        let (q, c, y_sq) = gram_of(&x, &y, n, p);
        let s = GramLasso::new(&q, &c, y_sq, 2.0 * n as f64 * alpha).unwrap().solve(&tight()).unwrap();
        prop_assert!(w.converged() && s.converged(), "{w:?} {s:?}");
        for (a, b) in w.coefficients.iter().zip(&s.coefficients) {
            prop_assert!((a - b).abs() <= 1e-7 * (1.0 + b.abs()));
        }
        prop_assert!((w.objective - s.objective / (2.0 * n as f64)).abs() <= 1e-10 * (1.0 + w.objective));
    }

    #[test]
    fn warm_start_gives_the_cold_solution(seed in any::<u64>(), k in 1usize..10) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = k + 5;
        let (x, y) = random_design(&mut rng, n, k);
        let (q, c, y_sq) = gram_of(&x, &y, n, k);
        let problem = GramLasso::new(&q, &c, y_sq, 0.0).unwrap();
        let problem = problem.with_penalty(0.1 * problem.critical_penalty()).unwrap();
        let cold = problem.solve(&tight()).unwrap();
        let start: Vec<f64> = (0..k).map(|_| rng.random_range(-5.0..5.0)).collect();
        let warm = problem.solve_warm(&start, &tight()).unwrap();
        for (a, b) in warm.coefficients.iter().zip(&cold.coefficients) {
            prop_assert!((a - b).abs() <= 1e-7 * (1.0 + b.abs()));
        }
    }
}

#[derive(serde::Deserialize)]
struct Reference {
    sklearn_version: String,
    cases: Vec<Case>,
}

#[derive(serde::Deserialize)]
struct Case {
    n_samples: usize,
    n_features: usize,
    x_column_major: Vec<f64>,
    y: Vec<f64>,
    alpha: f64,
    l1_ratio: f64,
    coef: Vec<f64>,
}

#[test]
fn matches_scikit_learn() {
    let text = include_str!("data/sklearn_reference.json");
    let reference: Reference = serde_json::from_str(text).unwrap();
    assert!(!reference.sklearn_version.is_empty());
    assert_eq!(reference.cases.len(), 40);
    for (index, case) in reference.cases.iter().enumerate() {
        let problem = ElasticNet::new(
            &case.x_column_major,
            case.n_samples,
            case.n_features,
            &case.y,
            case.alpha,
            case.l1_ratio,
        )
        .unwrap();
        let solution = problem.solve(&tight()).unwrap();
        assert!(solution.converged(), "case {index}: {solution:?}");
        for (j, (got, want)) in solution.coefficients.iter().zip(&case.coef).enumerate() {
            assert!(
                (got - want).abs() <= 1e-6,
                "case {index}, coefficient {j}: {got} vs scikit-learn {want}"
            );
        }
        assert!(solution.kkt_violation <= 1e-8, "case {index}: KKT violation {:e}", solution.kkt_violation);
    }
}

#[test]
fn zero_at_and_above_the_critical_penalty() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (n, p) = (20, 6);
    let (x, y) = random_design(&mut rng, n, p);
    let (q, c, y_sq) = gram_of(&x, &y, n, p);
    let gram = GramLasso::new(&q, &c, y_sq, 0.0).unwrap();
    let mu_max = gram.critical_penalty();
    for mu in [mu_max, 1.5 * mu_max] {
        let s = gram.with_penalty(mu).unwrap().solve(&tight()).unwrap();
        assert!(s.coefficients.iter().all(|&v| v == 0.0), "{s:?}");
        assert_eq!(s.iterations, 0, "zero is certified optimal without a sweep");
    }
    let s = gram.with_penalty(0.99 * mu_max).unwrap().solve(&tight()).unwrap();
    assert_eq!(s.coefficients.iter().filter(|&&v| v != 0.0).count(), 1);

    let design = ElasticNet::new(&x, n, p, &y, 0.0, 0.7).unwrap();
    let alpha_max = design.critical_penalty();
    let w = design.with_alpha(alpha_max).unwrap().solve(&tight()).unwrap();
    assert!(w.coefficients.iter().all(|&v| v == 0.0));
    let w = design.with_alpha(0.99 * alpha_max).unwrap().solve(&tight()).unwrap();
    assert!(w.coefficients.iter().any(|&v| v != 0.0));
}

#[test]
fn path_is_warm_started_and_matches_single_solves() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (n, p) = (30, 8);
    let (x, y) = random_design(&mut rng, n, p);
    let design = ElasticNet::lasso(&x, n, p, &y, 0.0).unwrap();
    let alphas = geometric_penalties(design.critical_penalty(), 1e-3, 20);
    let path = design.path(&alphas, &tight()).unwrap();
    for (alpha, solution) in alphas.iter().zip(&path) {
        let single = design.with_alpha(*alpha).unwrap().solve(&tight()).unwrap();
        for (a, b) in solution.coefficients.iter().zip(&single.coefficients) {
            assert!((a - b).abs() <= 1e-8);
        }
    }
    // The support grows along a decreasing path, from empty.
    assert!(path[0].coefficients.iter().all(|&v| v == 0.0));
    assert!(path[19].coefficients.iter().filter(|&&v| v != 0.0).count() >= 3);
}

#[test]
fn zero_columns_give_zero_coefficients() {
    // A basis column that is zero: Q's row and column and c's entry vanish.
    let q = [2.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.5, 0.0, 1.0];
    let c = [1.0, 0.0, -0.4];
    let s = GramLasso::new(&q, &c, 4.0, 0.1).unwrap().solve(&tight()).unwrap();
    assert!(s.converged());
    assert_eq!(s.coefficients[1], 0.0);
    assert!(s.coefficients.iter().all(|v| v.is_finite()));
    // Zero penalty, well posed (Q singular but c in its range).
    let s = GramLasso::new(&q, &c, 4.0, 0.0).unwrap().solve(&tight()).unwrap();
    assert!(s.converged() && s.duality_gap.is_none());
    assert_eq!(s.coefficients[1], 0.0);
    assert!(kkt_violation(&q, &c, 0.0, &s.coefficients) <= 1e-10);
    // The same for the design form.
    let x = [1.0, 2.0, 3.0, 0.0, 0.0, 0.0];
    let w = ElasticNet::lasso(&x, 3, 2, &[1.0, 2.0, 2.0], 0.01).unwrap().solve(&tight()).unwrap();
    assert_eq!(w.coefficients[1], 0.0);
}

#[test]
fn the_iteration_limit_is_reported_not_hidden() {
    // Strongly correlated features make coordinate descent slow.
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let (n, p) = (40, 6);
    let mut x: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    for j in 1..p {
        for i in 0..n {
            let v = x[i] + 1e-3 * (j as f64) * rng.random_range(-1.0..1.0);
            x.push(v);
        }
    }
    let y: Vec<f64> = (0..n).map(|i| x[i] + rng.random_range(-0.1..0.1)).collect();
    let design = ElasticNet::lasso(&x, n, p, &y, 1e-4).unwrap();
    let options = Options::new(1e-15, 2);
    let solution = design.solve(&options).unwrap();
    assert_eq!(solution.status, Status::MaxIterations);
    assert!(!solution.converged());
    assert!(matches!(solution.into_converged(&options), Err(Error::NotConverged { iterations: 2, .. })));
}

#[test]
fn bad_input_is_a_typed_error() {
    let q = [1.0, 0.0, 0.0, 1.0];
    assert!(matches!(
        GramLasso::new(&q, &[1.0], 1.0, 0.1),
        Err(Error::DimensionMismatch { what: "q", got: 4, expected: 1 })
    ));
    assert!(matches!(
        GramLasso::new(&q, &[1.0, f64::NAN], 1.0, 0.1),
        Err(Error::NonFinite { what: "c", index: 1, .. })
    ));
    assert!(matches!(
        GramLasso::new(&q, &[1.0, 0.0], 1.0, -0.1),
        Err(Error::InvalidPenalty { what: "mu", .. })
    ));
    assert!(matches!(
        GramLasso::new(&q, &[1.0, 0.0], f64::INFINITY, 0.1),
        Err(Error::InvalidPenalty { what: "y_sq", .. })
    ));
    let indefinite = [1.0, 2.0, 2.0, 1.0];
    assert!(matches!(
        GramLasso::new(&indefinite, &[1.0, 0.0], 1.0, 0.1),
        Err(Error::NotPositiveSemiDefinite { .. })
    ));
    let negative = [-1.0, 0.0, 0.0, 1.0];
    assert!(matches!(
        GramLasso::new(&negative, &[1.0, 0.0], 1.0, 0.1),
        Err(Error::NotPositiveSemiDefinite { reason: "negative diagonal", .. })
    ));
    let asymmetric = [1.0, 0.5, 0.0, 1.0];
    assert!(matches!(
        GramLasso::new(&asymmetric, &[1.0, 0.0], 1.0, 0.1),
        Err(Error::NotPositiveSemiDefinite { reason: "not symmetric", .. })
    ));
    let flat = [1.0, 0.0, 0.0, 0.0];
    assert!(matches!(
        GramLasso::new(&flat, &[0.0, 1.0], 1.0, 0.5),
        Err(Error::Unbounded { coordinate: 1, .. })
    ));
    // An indefinite Q that passes every 2×2 test is caught at construction by the Cholesky test.
    let q3 = [1.0, 0.9, -0.9, 0.9, 1.0, 0.9, -0.9, 0.9, 1.0];
    let result = GramLasso::new(&q3, &[1.0, 1.0, 1.0], 3.0, 0.01).and_then(|p| p.solve(&tight()));
    assert!(matches!(result, Err(Error::NotPositiveSemiDefinite { row: 2, .. })), "{result:?}");

    let x = [1.0, 2.0];
    assert!(matches!(
        ElasticNet::lasso(&x, 2, 1, &[1.0], 0.1),
        Err(Error::DimensionMismatch { what: "y", .. })
    ));
    assert!(matches!(
        ElasticNet::lasso(&x, 2, 1, &[1.0, f64::NAN], 0.1),
        Err(Error::NonFinite { what: "y", .. })
    ));
    assert!(matches!(
        ElasticNet::new(&x, 2, 1, &[1.0, 1.0], 0.1, 0.0),
        Err(Error::InvalidL1Ratio { value: 0.0 })
    ));
    let p = ElasticNet::lasso(&x, 2, 1, &[1.0, 1.0], 0.1).unwrap();
    assert!(matches!(
        p.solve_warm(&[1.0, 2.0], &tight()),
        Err(Error::DimensionMismatch { what: "warm_start", .. })
    ));
}

#[test]
fn nearly_collinear_columns_converge_by_active_set_steps() {
    // Two columns equal up to 1e-6: coordinate descent alone zig-zags for ~1e12 sweeps.
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let (n, p) = (30, 4);
    let mut x: Vec<f64> = (0..n * p).map(|_| rng.random_range(-1.0..1.0)).collect();
    for i in 0..n {
        x[n + i] = x[i] + 1e-6 * rng.random_range(-1.0..1.0);
    }
    let y: Vec<f64> = (0..n).map(|i| x[i] + 0.5 * x[2 * n + i] + 0.1 * rng.random_range(-1.0..1.0)).collect();
    let (q, c, y_sq) = gram_of(&x, &y, n, p);
    let problem = GramLasso::new(&q, &c, y_sq, 1e-3).unwrap();
    let solution = problem.solve(&Options::new(1e-12, 1000)).unwrap();
    assert!(solution.converged(), "{solution:?}");
    assert!(kkt_violation(&q, &c, 1e-3, &solution.coefficients) <= 1e-6);
}

/// A coefficient step PG-ELLA met after ten passes of SM: the basis's columns nearly collinear
/// in the Γ metric, so `Q` is nearly singular and the solution is large (`s ≈ (428, 262, 7)`
/// against `‖y‖² ≈ 2.8`). The computed gap then carries rounding of about `ε·sᵀ|Q|s ≈ 3e-10`,
/// above `1e-10 · ‖y‖²`: before the gap's rounding bound was part of the test, 100,000 sweeps
/// ended in "not converged". The solution must still be the enumerated optimum's.
#[test]
#[allow(clippy::unreadable_literal)] // the exact values the learner produced, as it printed them
fn a_nearly_singular_gram_converges_to_the_enumerated_optimum() {
    let q = [
        1.8505302376139239,
        -3.1224727388919553,
        3.7599585660778403,
        -3.1224727388919558,
        5.268707092154736,
        -6.344470242330132,
        3.7599585660778403,
        -6.344470242330132,
        7.640365376111614,
    ];
    let c = [0.1780258905475675, -0.29073090757590864, 0.3289764377283732];
    let (y_sq, mu) = (2.843789052302437, 1e-3);
    let warm = [364.5840189080716, 218.64197504076273, 2.1296067859795937];
    let options = Options::new(1e-10, 100_000);
    let problem = GramLasso::new(&q, &c, y_sq, mu).unwrap();
    for start in [&warm[..], &[0.0; 3][..]] {
        let solution = problem.solve_warm(start, &options).unwrap();
        assert_eq!(solution.status, Status::Converged, "{solution:?}");
        let exact = enumerate(&q, &c, mu);
        let objective = |s: &[f64]| {
            let quad: f64 = (0..3).map(|i| (0..3).map(|j| s[i] * q[i + j * 3] * s[j]).sum::<f64>()).sum();
            quad - 2.0 * (0..3).map(|j| c[j] * s[j]).sum::<f64>()
                + mu * s.iter().map(|v| v.abs()).sum::<f64>()
        };
        // Both objectives are computed with the same cancellation; 1e-8 is 30 of its ulps.
        let (got, want) = (objective(&solution.coefficients), objective(&exact));
        assert!((got - want).abs() <= 1e-8, "objective {got} vs enumerated {want}");
        for (a, b) in solution.coefficients.iter().zip(&exact) {
            assert!((a - b).abs() <= 1e-4 * b.abs().max(1.0), "{:?} vs {exact:?}", solution.coefficients);
        }
    }
}

#[test]
fn an_indefinite_gram_or_an_empty_design_is_an_error_not_a_converged_zero() {
    // 1.6 I − 0.6·11ᵀ in three dimensions: every 2 × 2 minor is positive, the eigenvalue
    // 1.6 − 1.8 = −0.2 is not, and the objective is unbounded below along (1, 1, 1).
    let q: Vec<f64> = (0..9).map(|i| if i % 4 == 0 { 1.0 } else { -0.6 }).collect();
    let error = GramLasso::new(&q, &[0.0; 3], 0.0, 0.1).unwrap_err();
    assert!(matches!(error, Error::NotPositiveSemiDefinite { .. }), "{error}");
    assert!(error.to_string().contains("negative eigenvalue"), "{error}");
    // The same with +0.6 off the diagonal is PSD (eigenvalues 2.8, 0.4, 0.4) and solves; so
    // does a singular PSD matrix (11ᵀ: eigenvalues 3, 0, 0).
    let q: Vec<f64> = (0..9).map(|i| if i % 4 == 0 { 1.0 } else { 0.6 }).collect();
    assert!(GramLasso::new(&q, &[0.1; 3], 1.0, 0.01).unwrap().solve(&tight()).unwrap().converged());
    let ones = vec![1.0; 9];
    assert!(GramLasso::new(&ones, &[0.1; 3], 1.0, 0.01).unwrap().solve(&tight()).unwrap().converged());
    // No samples: no objective.
    assert_eq!(ElasticNet::new(&[], 0, 3, &[], 0.1, 1.0).unwrap_err(), Error::NoSamples);
}

#[test]
fn a_bad_mixing_parameter_is_named_as_such() {
    for ratio in [0.0, -0.5, 1.5, f64::NAN] {
        let error = ElasticNet::new(&[1.0, 2.0], 2, 1, &[1.0, 0.0], 0.1, ratio).unwrap_err();
        assert!(matches!(error, Error::InvalidL1Ratio { .. }), "{error}");
        assert!(error.to_string().contains("must lie in (0, 1]"), "{error}");
    }
}
