//! Tests of the paper's claims about PG-ELLA, not only that the code runs.

use dynamics::Domain;
use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use lasso::{GramLasso, Options};
use pgella::{CheckpointError, Config, Error, FirstVisit, Learner};
use policy_gradient::{Enac, Features, HessianForm, LinearGaussianPolicy, PolicyGradient, StepRule};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A random symmetric positive definite `Γ` with eigenvalues in `[0.5, 2]` (a compact set).
fn random_gamma(rng: &mut ChaCha8Rng, d: usize) -> Mat<f64> {
    let g = Mat::from_fn(d, d, |_, _| rng.random_range(-1.0..1.0));
    let q = g.qr().compute_Q();
    let e = Mat::from_fn(d, d, |i, j| if i == j { rng.random_range(0.5..2.0) } else { 0.0 });
    let m = &q * &e * q.transpose();
    Mat::from_fn(d, d, |i, j| 0.5 * (m[(i, j)] + m[(j, i)]))
}

fn learner(d: usize, k: usize, mu: f64, lambda: f64) -> Learner {
    let config = Config::new(k, mu, lambda).with_seed(3);
    Learner::new(config.check().unwrap(), d).unwrap()
}

/// Eq. 6's minimizer over `L` for the stored `α`, `Γ`, `s`, densely and independently:
/// `(A/T + λI) vec(L) = b/T` with `A = Σ (s sᵀ) ⊗ Γ`, `b = Σ s ⊗ Γα`.
fn dense_minimizer(l: &Learner) -> Mat<f64> {
    let (d, k) = (l.dim(), l.basis().ncols());
    let lambda = l.config().get().lambda;
    let mut a = Mat::<f64>::zeros(d * k, d * k);
    let mut b = Mat::<f64>::zeros(d * k, 1);
    for (_, t) in l.tasks() {
        let s = Mat::from_fn(k, 1, |i, _| t.coefficients[i]);
        let g = Mat::from_fn(d, d, |i, j| t.hessian[i + j * d]);
        a += linalg_kron::kron((&s * s.transpose()).as_ref(), g.as_ref());
        let ga = &g * Mat::from_fn(d, 1, |i, _| t.alpha[i]);
        b += linalg_kron::kron(s.as_ref(), ga.as_ref());
    }
    let t = l.task_count() as f64;
    let lhs = Mat::from_fn(d * k, d * k, |i, j| a[(i, j)] / t + if i == j { lambda } else { 0.0 });
    let x = lhs.llt(Side::Lower).unwrap().solve(&(b * faer::Scale(1.0 / t)));
    Mat::from_fn(d, k, |i, j| x[(j * d + i, 0)])
}

/// The per-task loss with stored coefficients, `g_T(L) = (1/T) Σ_t [μ‖s_t‖₁ + ‖α_t − L s_t‖²_Γt] + λ‖L‖²_F`,
/// and the same with each `s_t` re-optimized for `L`.
fn objectives(l: &Learner) -> (f64, f64) {
    let (d, k) = (l.dim(), l.basis().ncols());
    let c = l.config().get();
    let basis = l.basis().to_owned();
    let (mut stored, mut best) = (0.0, 0.0);
    for (_, t) in l.tasks() {
        let g = Mat::from_fn(d, d, |i, j| t.hessian[i + j * d]);
        let alpha = Mat::from_fn(d, 1, |i, _| t.alpha[i]);
        let loss = |s: &[f64]| {
            let r = &alpha - &basis * Mat::from_fn(k, 1, |i, _| s[i]);
            c.mu * s.iter().map(|v| v.abs()).sum::<f64>() + (r.transpose() * &g * &r)[(0, 0)]
        };
        stored += loss(&t.coefficients);
        let lg = basis.transpose() * &g;
        let q = &lg * &basis;
        let cv = &lg * &alpha;
        let qf: Vec<f64> = (0..k * k).map(|i| q[(i % k, i / k)]).collect();
        let cf: Vec<f64> = (0..k).map(|i| cv[(i, 0)]).collect();
        let y = (alpha.transpose() * &g * &alpha)[(0, 0)];
        let s = GramLasso::new(&qf, &cf, y, c.mu).unwrap().solve(&Options::default()).unwrap().coefficients;
        best += loss(&s);
    }
    let t = l.task_count() as f64;
    let ridge = c.lambda * basis.squared_norm_l2();
    (stored / t + ridge, best / t + ridge)
}

/// Tasks whose optimal parameters lie in the span of a planted basis `L*` (`d × k`).
struct Planted {
    basis: Mat<f64>,
    rng: ChaCha8Rng,
    noise: f64,
}

impl Planted {
    fn new(d: usize, k: usize, noise: f64, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let basis = Mat::from_fn(d, k, |_, _| rng.random_range(-1.0..1.0));
        Self { basis, rng, noise }
    }
    fn task(&mut self) -> (Vec<f64>, Mat<f64>) {
        let (d, k) = (self.basis.nrows(), self.basis.ncols());
        let s = Mat::from_fn(k, 1, |_, _| self.rng.random_range(-1.0..1.0));
        let alpha = &self.basis * &s;
        let a = (0..d).map(|i| alpha[(i, 0)] + self.noise * self.rng.random_range(-1.0..1.0)).collect();
        (a, random_gamma(&mut self.rng, d))
    }
}

#[test]
fn the_basis_is_the_minimizer_of_eq_6_after_any_sessions() {
    let (d, k) = (5, 3);
    let mut l = learner(d, k, 1e-2, 1e-2);
    let mut world = Planted::new(d, k, 0.1, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for session in 0..120 {
        let key = format!("task{}", rng.random_range(0..15));
        let (alpha, gamma) = world.task();
        l.update(&key, &alpha, gamma.as_ref()).unwrap();
        if session % 10 == 9 {
            let want = dense_minimizer(&l);
            let err = (l.basis() - &want).norm_l2() / want.norm_l2();
            assert!(err < 1e-9, "session {session}: relative difference {err:e}");
        }
    }
}

fn slope(xs: &[f64], ys: &[f64]) -> f64 {
    let lx: Vec<f64> = xs.iter().map(|x| x.ln()).collect();
    let ly: Vec<f64> = ys.iter().map(|y| y.ln()).collect();
    let (mx, my) = (lx.iter().sum::<f64>() / lx.len() as f64, ly.iter().sum::<f64>() / ly.len() as f64);
    lx.iter().zip(&ly).map(|(a, b)| (a - mx) * (b - my)).sum::<f64>()
        / lx.iter().map(|a| (a - mx).powi(2)).sum::<f64>()
}

#[test]
fn proposition_1_the_basis_changes_like_one_over_t() {
    // A stream of i.i.d. tasks from a compact distribution; a third of the sessions revisit an
    // earlier task with fresh estimates. Prop. 1 is about T, the number of distinct tasks: the
    // change of L at each new task falls like 1/T, revisits do not count as tasks, and L stays
    // the minimizer of Eq. 6 normalized by that T (with a ridge λ large enough that holding T
    // at 1 moves the minimizer by far more than the tolerance).
    let (d, k) = (4, 2);
    let mut l = learner(d, k, 1e-2, 0.5);
    let mut world = Planted::new(d, k, 0.3, 2);
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let (mut ts, mut changes) = (Vec::new(), Vec::new());
    let (mut tasks, mut revisits) = (0usize, 0usize);
    while tasks < 1000 {
        let (alpha, gamma) = world.task();
        let revisit = tasks > 0 && rng.random_range(0.0..1.0) < 1.0 / 3.0;
        let key =
            if revisit { format!("t{}", rng.random_range(1..=tasks)) } else { format!("t{}", tasks + 1) };
        let report = l.update(&key, &alpha, gamma.as_ref()).unwrap();
        assert_eq!(report.new_task, !revisit);
        if revisit {
            revisits += 1;
        } else {
            tasks += 1;
            if tasks >= 10 {
                ts.push(tasks as f64);
                changes.push(report.basis_change);
            }
        }
        assert_eq!(l.task_count(), tasks);
        if (tasks % 250 == 0 && !revisit) || (revisit && revisits % 200 == 0) {
            let want = dense_minimizer(&l);
            let err = (l.basis() - &want).norm_l2() / want.norm_l2();
            assert!(err < 1e-9, "T = {tasks}: relative difference from Eq. 6's minimizer {err:e}");
        }
    }
    assert!(revisits > 300, "{revisits} revisits");
    let fitted = slope(&ts, &changes);
    assert!((-1.3..=-0.7).contains(&fitted), "log-log slope of ‖L_(T+1) − L_T‖ is {fitted}");
}

#[test]
fn proposition_2_the_loss_converges_and_the_coefficient_gap_vanishes() {
    let (d, k) = (4, 2);
    let mut l = learner(d, k, 1e-2, 1e-2);
    let mut world = Planted::new(d, k, 0.3, 4);
    let mut record = Vec::new();
    for t in 1..=1600usize {
        let (alpha, gamma) = world.task();
        l.update(&format!("t{t}"), &alpha, gamma.as_ref()).unwrap();
        if [25, 50, 100, 200, 400, 800, 1600].contains(&t) {
            let (g, g_best) = objectives(&l);
            record.push((t, g, g - g_best));
        }
    }
    for w in record.windows(2) {
        // e_T = g_T(L_T) − min_s g_T(L_T) shrinks at every doubling of T.
        assert!(w[1].2 < w[0].2, "e_T grew: {record:?}");
        assert!(w[1].2 >= -1e-9, "re-optimized coefficients cannot be worse: {record:?}");
    }
    let (first, last) = (record[0], record[record.len() - 1]);
    assert!(last.2 < 0.25 * first.2, "e_T did not shrink toward 0: {record:?}");
    // g_T(L_T) settles: over each of the last two doublings of T it moves by under 5%.
    for w in record[record.len() - 3..].windows(2) {
        assert!((w[1].1 - w[0].1).abs() < 0.05 * w[0].1, "g_T did not settle: {record:?}");
    }
}

/// Principal angles (radians) between the column spans of `a` and `b`.
fn principal_angles(a: &Mat<f64>, b: &Mat<f64>) -> Vec<f64> {
    let qa = a.qr().compute_thin_Q();
    let qb = b.qr().compute_thin_Q();
    let m = qa.transpose() * &qb;
    let s = m.singular_values().unwrap();
    s.iter().map(|c| c.clamp(-1.0, 1.0).acos()).collect()
}

#[test]
fn a_planted_basis_is_recovered_and_early_tasks_improve_without_retraining() {
    // Each task observes its true parameters θ*_t = L* s*_t through a noisy single-task
    // estimate α_t = θ*_t + noise, as a policy-gradient step would give them.
    let (d, k) = (8, 2);
    let mut l = learner(d, k, 1e-3, 1e-4);
    let mut world = Planted::new(d, k, 0.0, 6);
    let mut noise = ChaCha8Rng::seed_from_u64(60);
    let mut early: Vec<(String, Vec<f64>, f64)> = Vec::new();
    for t in 0..300usize {
        let (truth, gamma) = world.task();
        let alpha: Vec<f64> = truth.iter().map(|v| v + 0.2 * noise.random_range(-1.0..1.0)).collect();
        let key = format!("t{t}");
        l.update(&key, &alpha, gamma.as_ref()).unwrap();
        if t < 5 {
            early.push((key, truth, 0.0));
        }
        if t == 4 {
            for e in &mut early {
                e.2 = dist(&l.policy(&e.0).unwrap(), &e.1);
            }
        }
    }
    let angles = principal_angles(&l.basis().to_owned(), &world.basis);
    assert!(angles.iter().all(|a| *a < 0.1), "principal angles {angles:?}");
    // Reverse transfer: the first five tasks, never revisited, end closer to their true
    // parameters than right after they were learned.
    let after: Vec<(f64, f64)> =
        early.iter().map(|(key, truth, before)| (*before, dist(&l.policy(key).unwrap(), truth))).collect();
    let improved = after.iter().filter(|(b, a)| a < b).count();
    assert!(improved >= 4, "errors before and after: {after:?}");
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt()
}

#[test]
fn thousands_of_revisits_neither_collapse_nor_blow_up_the_basis() {
    let (d, k) = (4, 2);
    let mut l = learner(d, k, 1e-2, 1e-2);
    let mut world = Planted::new(d, k, 0.2, 8);
    for t in 0..5 {
        let (alpha, gamma) = world.task();
        l.update(&format!("t{t}"), &alpha, gamma.as_ref()).unwrap();
    }
    let start = l.basis().norm_l2();
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for _ in 0..3000 {
        let (alpha, gamma) = world.task();
        l.update("t0", &alpha, gamma.as_ref()).unwrap();
        let norm = l.basis().norm_l2();
        lo = lo.min(norm);
        hi = hi.max(norm);
    }
    assert_eq!(l.task_count(), 5);
    assert!(lo > 0.2 * start && hi < 5.0 * start, "‖L‖ ranged over [{lo}, {hi}] from {start}");
    let want = dense_minimizer(&l);
    assert!((l.basis() - &want).norm_l2() / want.norm_l2() < 1e-9);
}

#[test]
fn a_failed_session_leaves_the_learner_exactly_as_it_was() {
    let (d, k) = (3, 2);
    let mut l = learner(d, k, 1e-2, 1e-2);
    let mut world = Planted::new(d, k, 0.1, 10);
    for t in 0..4 {
        let (alpha, gamma) = world.task();
        l.update(&format!("t{t}"), &alpha, gamma.as_ref()).unwrap();
    }
    let before = l.to_checkpoint_bytes();
    let (alpha, gamma) = world.task();
    assert!(matches!(l.update("t1", &[f64::NAN, 0.0, 0.0], gamma.as_ref()), Err(Error::Basis { .. })));
    let mut indefinite = gamma.clone();
    indefinite[(0, 0)] = -5.0;
    assert!(matches!(l.update("t2", &alpha, indefinite.as_ref()), Err(Error::Basis { .. })));
    assert!(matches!(l.update("t9", &alpha[..2], gamma.as_ref()), Err(Error::Input { .. })));
    assert_eq!(l.to_checkpoint_bytes(), before);
    // And the learner still works.
    l.update("t1", &alpha, gamma.as_ref()).unwrap();
}

#[test]
fn sizes_past_the_limits_are_refused_before_anything_is_allocated() {
    let message = Config::new(1 << 20, 1e-3, 1e-5).check().unwrap_err().to_string();
    assert!(message.contains("field `k` = 1048576") && message.contains("MAX_K"), "{message}");
    let config = Config::new(pgella::MAX_K, 1e-3, 1e-5).check().unwrap();
    let message = Learner::new(config, 3).unwrap_err().to_string();
    assert!(message.contains("field `d` = 3 (with k = 4096)") && message.contains("MAX_DK"), "{message}");
    let config = Config::new(2, 1e-3, 1e-5).check().unwrap();
    assert!(Learner::new(config, usize::MAX).is_err(), "d · k overflows: refused, not wrapped");
    assert!(Learner::new(config, 64).is_ok());
}

#[test]
fn a_lasso_that_fails_on_an_inputs_scale_names_the_input() {
    let mut learner = learner(3, 2, 1e-3, 1e-5);
    let alpha = [0.3, -0.2, 0.5];
    let plain = Mat::<f64>::identity(3, 3);
    for t in 0..3 {
        learner.update(&format!("warm{t}"), &[0.1 * f64::from(t), 0.2, -0.3], plain.as_ref()).unwrap();
    }
    let huge = Mat::from_fn(3, 3, |i, j| if i == j { 1e300 } else { 0.0 });
    let message = learner.update("t", &alpha, huge.as_ref()).unwrap_err().to_string();
    assert!(
        message.contains("coefficient lasso failed") && message.contains("Γ's largest entry is 1e300"),
        "{message}"
    );
    assert!(message.contains("rescale Γ"), "{message}");
    // A Γ of ordinary scale gives no such words, and the session goes through.
    learner.update("t", &alpha, plain.as_ref()).unwrap();
}

/// Where the lasso copes with a huge Γ (one column, `s` small) but the basis system's sums
/// `(s sᵀ) ⊗ Γ` overflow, the failure names Γ's scale too, not the sums alone; the learner is
/// unchanged, and takes the same task at an ordinary scale.
#[test]
fn a_basis_update_that_overflows_on_an_inputs_scale_names_the_input() {
    let mut learner = learner(3, 1, 0.1, 0.1);
    let plain = Mat::<f64>::identity(3, 3);
    learner.update("warm", &[1.0, 1.0, 1.0], plain.as_ref()).unwrap();
    let basis = linalg_kron::column_major(learner.basis());
    let huge = Mat::from_fn(3, 3, |i, j| if i == j { 1e300 } else { 0.0 });
    let message = learner.update("t", &[1.0, 1.0, 1.0], huge.as_ref()).unwrap_err().to_string();
    assert!(message.contains("basis update failed"), "{message}");
    assert!(
        message.contains("Γ's largest entry is 1e300")
            && message.contains("the basis system's sums overflow"),
        "{message}"
    );
    assert_eq!(linalg_kron::column_major(learner.basis()), basis);
    assert_eq!(learner.task_count(), 1);
    learner.update("t", &[1.0, 1.0, 1.0], plain.as_ref()).unwrap();
}

#[test]
fn configuration_errors_name_the_field() {
    let err = |c: Config| c.check().unwrap_err().to_string();
    assert!(err(Config::new(0, 1e-3, 1e-5)).contains("`k`"));
    assert!(err(Config::new(2, -1.0, 1e-5)).contains("`mu` = -1"));
    assert!(err(Config::new(2, 1e-3, 0.0)).contains("`lambda`"));
    assert!(err(Config::default().with_inner_steps(0)).contains("`inner_steps`"));
    assert!(
        err(Config::default().with_first_visit(FirstVisit::Random { scale: f64::NAN }))
            .contains("first_visit.scale")
    );
    assert!(err(Config::default().with_hessian_ridge(-1e-3)).contains("hessian_ridge"));
    // A scale whose draws overflow the basis system is refused as the cause.
    let huge = err(Config::default().with_first_visit(FirstVisit::Random { scale: 1e300 }));
    assert!(huge.contains("first_visit.scale") && huge.contains("at most 1e100"), "{huge}");
    assert!(Config::default().with_first_visit(FirstVisit::Random { scale: 1e100 }).check().is_ok());
    assert!(err(Config::default().with_lasso(0.0, 10)).contains("`lasso_tolerance` = 0"));
    assert!(err(Config::default().with_lasso(f64::NAN, 10)).contains("lasso_tolerance"));
    assert!(err(Config::default().with_lasso(1e-10, 0)).contains("`lasso_max_iterations` = 0"));
}

/// The lasso options in the configuration are the ones the coefficient step runs with: a
/// sweep limit too small for the certificate fails the session as a lasso error, naming the
/// task, and leaves the learner unchanged; the defaults solve the same session.
#[test]
fn the_configured_lasso_options_are_the_coefficient_steps() {
    let (d, k) = (4, 3);
    let mut world = Planted::new(d, k, 0.1, 5);
    let sessions: Vec<_> = (0..4).map(|_| world.task()).collect();
    let config = Config::new(k, 1e-3, 1e-5).with_seed(3);
    assert_eq!(config.lasso_options(), Options::new(1e-10, 100_000));
    let mut strict = Learner::new(config.with_lasso(1e-14, 1).check().unwrap(), d).unwrap();
    let mut default = Learner::new(config.check().unwrap(), d).unwrap();
    let mut refused = 0;
    for (t, (alpha, gamma)) in sessions.iter().enumerate() {
        let key = format!("t{t}");
        default.update(&key, alpha, gamma.as_ref()).unwrap();
        let before = strict.to_checkpoint_bytes();
        match strict.update(&key, alpha, gamma.as_ref()) {
            Ok(_) => {}
            Err(Error::Lasso { task, .. }) => {
                assert_eq!(task, key);
                assert_eq!(strict.to_checkpoint_bytes(), before);
                refused += 1;
            }
            Err(other) => panic!("{other}"),
        }
    }
    assert!(refused > 0, "one sweep certified every session to 1e-14");
}

#[test]
fn checkpoints_detect_truncation_corruption_and_newer_versions() {
    let (d, k) = (3, 2);
    let mut l = learner(d, k, 1e-2, 1e-2);
    let mut world = Planted::new(d, k, 0.1, 12);
    for t in 0..6 {
        let (alpha, gamma) = world.task();
        l.update(&format!("t{}", t % 4), &alpha, gamma.as_ref()).unwrap();
    }
    let bytes = l.to_checkpoint_bytes();
    let mut back = Learner::from_checkpoint_bytes(&bytes).unwrap();
    assert_eq!(back.to_checkpoint_bytes(), bytes);
    let truncated = &bytes[..bytes.len() - 10];
    assert!(matches!(Learner::from_checkpoint_bytes(truncated), Err(CheckpointError::Truncated(_))));
    let mut corrupted = bytes.clone();
    let at = corrupted.len() - 30;
    corrupted[at] = if corrupted[at] == b'1' { b'2' } else { b'1' };
    assert!(matches!(Learner::from_checkpoint_bytes(&corrupted), Err(CheckpointError::Corrupted(_))));
    let text = String::from_utf8(bytes.clone()).unwrap();
    let (header, body) = text.split_once('\n').unwrap();
    assert!(header.starts_with("pgella-checkpoint v4 crc32="), "{header}");
    let newer = text.replacen("pgella-checkpoint v4 ", "pgella-checkpoint v5 ", 1);
    assert_eq!(
        Learner::from_checkpoint_bytes(newer.as_bytes()).unwrap_err(),
        CheckpointError::Newer { version: 5 }
    );
    // Any language checks it with a line split and a CRC-32: the header holds the body's.
    assert!(header.contains(&format!("crc32={:08x} bytes={}", crc32fast::hash(body.as_bytes()), body.len())));
    let state: serde_json::Value = serde_json::from_str(body).unwrap();
    assert_eq!(state["basis"].as_array().unwrap().len(), d * k);
    // Version 3, one JSON document holding the same state as text, still reads, to the same learner.
    let payload = body.trim_end();
    let document = |version: u32| {
        serde_json::to_vec_pretty(&serde_json::json!({
            "format": "pgella-checkpoint",
            "version": version,
            "crc32": format!("{:08x}", crc32fast::hash(payload.as_bytes())),
            "payload": payload,
        }))
        .unwrap()
    };
    assert_eq!(Learner::from_checkpoint_bytes(&document(3)).unwrap().to_checkpoint_bytes(), bytes);
    // A file of the first format (a header line, then the payload) is refused as older, and
    // so is a document of version 2; a document of a version after 3 is not one this build wrote.
    assert_eq!(
        Learner::from_checkpoint_bytes(&version_one(payload.as_bytes())).unwrap_err(),
        CheckpointError::Older { version: 1 }
    );
    assert_eq!(
        Learner::from_checkpoint_bytes(&document(2)).unwrap_err(),
        CheckpointError::Older { version: 2 }
    );
    assert_eq!(
        Learner::from_checkpoint_bytes(&document(4)).unwrap_err(),
        CheckpointError::Newer { version: 4 }
    );
    // Version 3 added the lasso options to the configuration.
    assert_eq!(state["config"]["lasso_tolerance"].as_f64(), Some(1e-10));
    assert_eq!(state["config"]["lasso_max_iterations"].as_u64(), Some(100_000));
    assert!(matches!(
        Learner::from_checkpoint_bytes(b"hello\nworld"),
        Err(CheckpointError::NotACheckpoint(_))
    ));

    let dir = std::env::temp_dir().join(format!("pgella-ckpt-{}", std::process::id()));
    let path = dir.join("learner.ckpt");
    l.checkpoint(&path).unwrap();
    assert_eq!(Learner::restore(&path).unwrap().to_checkpoint_bytes(), bytes);
    std::fs::write(&path, truncated).unwrap();
    assert!(matches!(Learner::restore(&path), Err(Error::Checkpoint { .. })));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_resumed_run_on_real_tasks_continues_bit_identically() {
    // PG-ELLA sessions on mass-spring tasks, simulated and learned with eNAC: stop after 12
    // sessions, checkpoint to disk, resume, and compare with the run that never stopped.
    let tasks: Vec<_> = (0..4).map(|i| Domain::MassSpring.sample(100 + i)).collect();
    let template = LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, 2, vec![0.5]).unwrap();
    let base = PolicyGradient {
        estimator: Enac::default(),
        step: StepRule::KlBounded { epsilon: 0.02 },
        trajectories: 10,
        horizon: 50,
        gamma: 0.99,
    };
    let config = Config::new(2, 1e-3, 1e-4).with_hessian(HessianForm::Fisher).with_seed(5);
    let order: Vec<usize> = (0..24).map(|i| (i * 7 + i / 3) % 4).collect();
    let run = |learner: &mut Learner, sessions: &[usize]| {
        for &t in sessions {
            learner.session(&format!("sm{t}"), &tasks[t], &base, &template, None).unwrap();
        }
    };
    let mut straight = Learner::new(config.check().unwrap(), 3).unwrap();
    run(&mut straight, &order);

    let mut first = Learner::new(config.check().unwrap(), 3).unwrap();
    run(&mut first, &order[..12]);
    let dir = std::env::temp_dir().join(format!("pgella-resume-{}", std::process::id()));
    let path = dir.join("run.ckpt");
    first.checkpoint(&path).unwrap();
    drop(first);
    let mut resumed = Learner::restore(&path).unwrap();
    run(&mut resumed, &order[12..]);
    std::fs::remove_dir_all(&dir).unwrap();

    assert_eq!(resumed.to_checkpoint_bytes(), straight.to_checkpoint_bytes());
    for t in 0..4 {
        assert_eq!(resumed.policy(&format!("sm{t}")).unwrap(), straight.policy(&format!("sm{t}")).unwrap());
    }
}

/// A version 1 checkpoint file of `json`: a header line with its FNV-1a hash and length.
fn version_one(json: &[u8]) -> Vec<u8> {
    let hash =
        json.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3));
    let mut out = format!("pgella-checkpoint v1 fnv1a64={hash:016x} bytes={}\n", json.len()).into_bytes();
    out.extend_from_slice(json);
    out
}

/// A checkpoint whose payload was edited and whose checksum was then recomputed: it passes the
/// checksum, so only validation of the content can refuse it.
fn resealed(bytes: &[u8], edit: impl FnOnce(&mut serde_json::Value)) -> Vec<u8> {
    let text = std::str::from_utf8(bytes).unwrap();
    let (_, body) = text.split_once('\n').unwrap();
    let mut value: serde_json::Value = serde_json::from_str(body).unwrap();
    edit(&mut value);
    let json = serde_json::to_string(&value).unwrap() + "\n";
    let mut out =
        format!("pgella-checkpoint v4 crc32={:08x} bytes={}\n", crc32fast::hash(json.as_bytes()), json.len())
            .into_bytes();
    out.extend_from_slice(json.as_bytes());
    out
}

#[test]
fn checkpoints_with_a_valid_checksum_but_inconsistent_content_are_refused() {
    let (d, k) = (3, 2);
    let mut l = learner(d, k, 1e-2, 1e-2);
    let mut world = Planted::new(d, k, 0.1, 12);
    for t in 0..4 {
        let (alpha, gamma) = world.task();
        l.update(&format!("t{t}"), &alpha, gamma.as_ref()).unwrap();
    }
    let bytes = l.to_checkpoint_bytes();
    // The unedited, resealed body is accepted (the helper is right).
    assert!(Learner::from_checkpoint_bytes(&resealed(&bytes, |_| ())).is_ok());
    let refused = |edit: &dyn Fn(&mut serde_json::Value), what: &str| {
        let error = Learner::from_checkpoint_bytes(&resealed(&bytes, edit)).unwrap_err();
        let message = error.to_string();
        assert!(
            matches!(error, CheckpointError::Corrupted(_) | CheckpointError::Inconsistent(_)),
            "{error:?}"
        );
        assert!(message.contains(what), "expected {what:?} in {message}");
    };
    refused(&|v| v["config"]["inner_steps"] = 0.into(), "inner_steps");
    refused(&|v| v["config"]["k"] = 0.into(), "`k`");
    refused(&|v| v["config"]["lambda"] = (-1.0).into(), "lambda");
    refused(
        &|v| {
            v["tasks"]["t1"]["coefficients"].as_array_mut().unwrap().pop();
        },
        "task `t1`",
    );
    refused(
        &|v| {
            v["tasks"]["t2"]["hessian"].as_array_mut().unwrap().pop();
        },
        "task `t2`",
    );
    refused(
        &|v| {
            v["tasks"]["t0"]["alpha"].as_array_mut().unwrap().push(1.0.into());
        },
        "task `t0`",
    );
}
