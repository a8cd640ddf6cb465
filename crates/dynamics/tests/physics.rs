//! Tests that fail if the physics is wrong.

use dynamics::cart_pole::{CartPole, CartPoleRanges};
use dynamics::linear::LinearSystem;
use dynamics::lqr::{dlqr, linearize};
use dynamics::mass_spring::{MassSpringDamper, MassSpringRanges};
use dynamics::quadrotor::QuadrotorRanges;
use dynamics::three_link::{ThreeLinkCartPole, ThreeLinkRanges};
use dynamics::{Domain, Environment, GRAVITY, Rk4, System, Termination, discretize};
use faer::{Mat, Side};
use proptest::prelude::*;

fn simulate<S: System>(
    system: &S,
    x0: &[f64],
    u: impl Fn(usize) -> Vec<f64>,
    dt: f64,
    steps: usize,
) -> Vec<Vec<f64>> {
    let mut rk4 = Rk4::new(system.state_dim());
    let mut x = x0.to_vec();
    let mut out = vec![x.clone()];
    for h in 0..steps {
        rk4.step(system, &mut x, &u(h), dt);
        out.push(x.clone());
    }
    out
}

#[test]
fn rk4_is_fourth_order_against_the_exact_flow() {
    // The mass-spring-damper is linear: with a constant force its exact flow over one step is
    // the zero-order-hold discretization exp([[A, B], [0, 0]] dt).
    let sm = MassSpringDamper { k: 4.0, d: 0.3, m: 1.5 };
    let a = faer::mat![[0.0, 1.0], [-sm.k / sm.m, -sm.d / sm.m]];
    let b = faer::mat![[0.0], [1.0 / sm.m]];
    let horizon = 5.0;
    let force = 0.7;
    let error_at = |dt: f64| {
        let steps = (horizon / dt).round() as usize;
        let (ad, bd) = discretize(&a, &b, dt).unwrap();
        let mut exact = Mat::from_fn(2, 1, |i, _| [1.0, -0.5][i]);
        for _ in 0..steps {
            exact = &ad * &exact + &bd * faer::Scale(force);
        }
        let rk = simulate(&sm, &[1.0, -0.5], |_| vec![force], dt, steps);
        let last = rk.last().unwrap();
        ((last[0] - exact[(0, 0)]).powi(2) + (last[1] - exact[(1, 0)]).powi(2)).sqrt()
    };
    let (e1, e2, e3) = (error_at(0.1), error_at(0.05), error_at(0.025));
    for ratio in [e1 / e2, e2 / e3] {
        assert!((14.0..18.0).contains(&ratio), "error ratios {e1:e} {e2:e} {e3:e}");
    }
}

#[test]
fn cart_pole_conserves_energy_without_damping_and_loses_it_with() {
    let free = CartPole { mc: 1.0, mp: 0.15, l: 0.5, i: 0.15 * 0.25 / 3.0, d: 0.0 };
    let x0 = [0.0, 0.3, 0.8, -0.5];
    let traj = simulate(&free, &x0, |_| vec![0.0], 0.005, 2000);
    let e0 = free.energy(&x0);
    let drift = traj.iter().map(|x| (free.energy(x) - e0).abs()).fold(0.0, f64::max);
    assert!(drift < 1e-7 * e0.abs().max(1.0), "energy drift {drift:e}");

    let damped = CartPole { d: 0.5, ..free };
    let traj = simulate(&damped, &x0, |_| vec![0.0], 0.005, 2000);
    for w in traj.windows(2) {
        assert!(damped.energy(&w[1]) <= damped.energy(&w[0]) + 1e-10);
    }
    assert!(damped.energy(traj.last().unwrap()) < e0 - 1e-3);
}

fn three_link() -> ThreeLinkCartPole {
    ThreeLinkCartPole {
        mc: 1.0,
        dc: 0.0,
        m: [0.2, 0.15, 0.1],
        l: [0.4, 0.3, 0.2],
        a: [0.2, 0.15, 0.1],
        i: [5e-5, 2e-5, 1e-5],
        d: [0.0, 0.0, 0.0],
    }
}

#[test]
fn three_link_conserves_energy_without_damping_and_loses_it_with() {
    let free = three_link();
    let x0 = [0.0, 0.1, -0.2, 0.3, 0.2, 0.0, 0.5, -0.3];
    let e0 = free.energy(&x0);
    // The light tip link makes the system stiff: the drift is integration error, and it must
    // shrink like dt⁴ (a non-conservative term in the model would not).
    let drift = |dt: f64| {
        let traj = simulate(&free, &x0, |_| vec![0.0], dt, (1.0 / dt).round() as usize);
        traj.iter().map(|x| (free.energy(x) - e0).abs()).fold(0.0, f64::max)
    };
    let (coarse, fine) = (drift(0.0005), drift(0.00025));
    assert!(fine < coarse / 10.0, "energy drift {coarse:e} → {fine:e}");
    assert!(fine < 1e-6 * e0.abs(), "energy drift {fine:e}");

    let damped = ThreeLinkCartPole { dc: 0.1, d: [0.1, 0.015, 0.1], ..free };
    let traj = simulate(&damped, &x0, |_| vec![0.0], 0.0005, 2000);
    for w in traj.windows(2) {
        assert!(damped.energy(&w[1]) <= damped.energy(&w[0]) + 1e-10);
    }
    assert!(damped.energy(traj.last().unwrap()) < e0 - 1e-3);
}

#[test]
fn three_link_reduces_to_the_cart_pole_when_links_two_and_three_vanish() {
    let cp = CartPole { mc: 0.9, mp: 0.15, l: 0.35, i: 2e-3, d: 0.04 };
    let tl = ThreeLinkCartPole {
        mc: cp.mc,
        dc: cp.d,
        m: [cp.mp, 0.0, 0.0],
        l: [0.7, 0.3, 0.2],
        a: [cp.l, 0.15, 0.1],
        i: [cp.i, 1e-4, 1e-4],
        d: [0.0, 0.0, 0.0],
    };
    let force = |h: usize| vec![(h as f64 * 0.07).sin() * 2.0];
    let a = simulate(&cp, &[0.1, 0.0, 0.2, -0.1], force, 0.01, 300);
    let b = simulate(&tl, &[0.1, 0.2, 0.5, -0.4, 0.0, -0.1, 0.3, 0.2], force, 0.01, 300);
    for (x, y) in a.iter().zip(&b) {
        // (x, ẋ, θ, θ̇) against (x, ẋ, φ₁, φ̇₁).
        for (u, v) in [(x[0], y[0]), (x[1], y[4]), (x[2], y[1]), (x[3], y[5])] {
            assert!((u - v).abs() < 1e-10, "{x:?} vs {y:?}");
        }
    }
}

proptest! {
    #[test]
    fn mass_matrix_is_symmetric_positive_definite(seed in any::<u64>(), q in proptest::array::uniform4(-3.0f64..3.0)) {
        let system = ThreeLinkRanges::default().sample(seed).unwrap().system;
        let m = system.mass_matrix(&q);
        let mm = Mat::from_fn(4, 4, |i, j| m[i][j]);
        for i in 0..4 {
            for j in 0..4 {
                prop_assert_eq!(m[i][j], m[j][i]);
            }
        }
        let eig = mm.self_adjoint_eigenvalues(Side::Lower).unwrap();
        prop_assert!(eig[0] > 0.0, "{eig:?}");
    }

    #[test]
    fn samplers_stay_in_range_and_are_deterministic(seed in any::<u64>()) {
        let sm = MassSpringRanges::default();
        let t = sm.sample(seed).unwrap();
        prop_assert_eq!(&t, &sm.sample(seed).unwrap());
        let s = t.system;
        prop_assert!((sm.k[0]..=sm.k[1]).contains(&s.k) && (sm.d[0]..=sm.d[1]).contains(&s.d) && (sm.m[0]..=sm.m[1]).contains(&s.m));
        prop_assert!(t.goal[0] >= 0.0 && t.goal[0] <= 5.0 && t.goal[0].fract() == 0.0 && t.goal[1] == 0.0);

        let cp = CartPoleRanges::default();
        let t = cp.sample(seed).unwrap();
        prop_assert_eq!(&t, &cp.sample(seed).unwrap());
        let s = t.system;
        prop_assert!((cp.mc[0]..=cp.mc[1]).contains(&s.mc) && (cp.mp[0]..=cp.mp[1]).contains(&s.mp));
        prop_assert!((cp.l[0]..=cp.l[1]).contains(&s.l) && (cp.d[0]..=cp.d[1]).contains(&s.d));
        prop_assert!((s.i - s.mp * s.l * s.l / 3.0).abs() < 1e-15);

        let tl = ThreeLinkRanges::default();
        let t = tl.sample(seed).unwrap();
        prop_assert_eq!(&t, &tl.sample(seed).unwrap());
        let s = t.system;
        prop_assert!((tl.mc[0]..=tl.mc[1]).contains(&s.mc));
        for k in 0..3 {
            prop_assert!((tl.l[k][0]..=tl.l[k][1]).contains(&s.l[k]));
            prop_assert!((tl.d[k][0]..=tl.d[k][1]).contains(&s.d[k]));
            prop_assert!((tl.i[0]..=tl.i[1]).contains(&s.i[k]));
        }

        let qr = QuadrotorRanges::default();
        let t = qr.sample(seed).unwrap();
        prop_assert_eq!(&t, &qr.sample(seed).unwrap());
        let s = t.system;
        prop_assert!((qr.ixx[0]..=qr.ixx[1]).contains(&s.ixx) && (qr.iyy[0]..=qr.iyy[1]).contains(&s.iyy));
        prop_assert!((qr.izz[0]..=qr.izz[1]).contains(&s.izz) && (qr.l[0]..=qr.l[1]).contains(&s.l));
    }

    #[test]
    fn quadrotor_jacobians_match_finite_differences(seed in any::<u64>()) {
        let q = QuadrotorRanges::default().sample(seed).unwrap().system;
        let (a, b) = q.hover_linearization();
        let (fa, fb) = linearize(&q, &[0.0; 6], &[0.0; 4], 1e-4).unwrap();
        prop_assert!((&a - &fa).norm_max() < 1e-8);
        prop_assert!((&b - &fb).norm_max() < 1e-6 * b.norm_max(), "{:?} vs {:?}", b, fb);
    }
}

#[test]
fn different_seeds_give_different_tasks() {
    let a = CartPoleRanges::default().sample(1).unwrap();
    let b = CartPoleRanges::default().sample(2).unwrap();
    assert_ne!(a, b);
}

#[test]
fn quadrotor_hovers_at_the_hover_speed() {
    let q = QuadrotorRanges::default().sample(3).unwrap().system;
    let wh = q.hover_speed();
    assert!((4.0 * q.b * wh * wh - q.m * GRAVITY).abs() < 1e-12);
    // Level or tilted, at rest with all rotors at ω_h, nothing accelerates.
    for x in [[0.0; 6], [0.3, -0.2, 1.0, 0.0, 0.0, 0.0]] {
        let mut dx = [1.0; 6];
        q.derivative(&x, &[0.0; 4], &mut dx);
        assert_eq!(dx, [0.0; 6]);
    }
    // Rotor 4 faster than rotor 2 rolls it positively.
    let mut dx = [0.0; 6];
    q.derivative(&[0.0; 6], &[0.0, -1.0, 0.0, 1.0], &mut dx);
    assert!(dx[3] > 0.0);
}

#[test]
fn cart_pole_jacobian_matches_finite_differences_of_the_closed_form() {
    // About upright: ẍ and θ̈ are linear in (θ, ẋ, F) with known coefficients.
    let cp = CartPole { mc: 1.0, mp: 0.2, l: 0.5, i: 0.2 * 0.25 / 3.0, d: 0.05 };
    let (a, b) = linearize(&cp, &[0.0; 4], &[0.0], 1e-5).unwrap();
    let (m11, m12, m22) = (cp.mc + cp.mp, cp.mp * cp.l, cp.i + cp.mp * cp.l * cp.l);
    let det = m11 * m22 - m12 * m12;
    let g = cp.mp * GRAVITY * cp.l;
    let want_a = faer::mat![
        [0.0, 1.0, 0.0, 0.0],
        [0.0, -m22 * cp.d / det, -m12 * g / det, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [0.0, m12 * cp.d / det, m11 * g / det, 0.0],
    ];
    let want_b = faer::mat![[0.0], [m22 / det], [0.0], [-m12 / det]];
    assert!((&a - &want_a).norm_max() < 1e-7, "{a:?}");
    assert!((&b - &want_b).norm_max() < 1e-7, "{b:?}");
}

#[test]
fn lqr_stabilizes_every_quadrotor_task() {
    for seed in 0..15 {
        let task = QuadrotorRanges::default().sample(seed).unwrap();
        let (a, b) = task.system.hover_linearization();
        let (ad, bd) = discretize(&a, &b, task.dt).unwrap();
        let q = Mat::from_fn(6, 6, |i, j| if i == j { if i < 3 { 1.0 } else { 0.1 } } else { 0.0 });
        let r = Mat::from_fn(4, 4, |i, j| if i == j { 1e-4 } else { 0.0 });
        let lqr = dlqr(&ad, &bd, &q, &r).unwrap();
        assert!(lqr.spectral_radius < 1.0 && lqr.residual < 1e-8);
        // On the nonlinear model from the initial mean, the attitude settles.
        let mut x = task.initial_mean.clone();
        let mut scratch = task.scratch();
        let start = x.iter().map(|v| v * v).sum::<f64>().sqrt();
        for _ in 0..300 {
            let u: Vec<f64> = (0..4).map(|i| -(0..6).map(|j| lqr.gain[(i, j)] * x[j]).sum::<f64>()).collect();
            let out = task.step(&mut x, &u, &mut scratch);
            assert!(out.terminated.is_none());
        }
        let end = x.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!(end < 0.05 * start, "seed {seed}: {start} → {end}");
    }
}

#[test]
fn lqr_rejects_an_uncontrollable_unstable_pair() {
    // x⁺ = 2x with no input: no gain can stabilize it; the iteration diverges.
    let a = faer::mat![[2.0]];
    let b = faer::mat![[0.0]];
    let result = dlqr(&a, &b, &faer::mat![[1.0]], &faer::mat![[1.0]]);
    assert!(result.is_err());
}

#[test]
fn leaving_the_domain_is_reported_and_the_state_stays_finite() {
    let task = CartPoleRanges::default().sample(0).unwrap();
    let mut scratch = task.scratch();
    let mut x = task.initial_mean.clone();
    let mut ended = None;
    for _ in 0..150 {
        let out = task.step(&mut x, &[50.0], &mut scratch);
        assert!(out.reward.is_finite() && x.iter().all(|v| v.is_finite()));
        if out.terminated.is_some() {
            ended = out.terminated;
            break;
        }
    }
    assert!(matches!(ended, Some(Termination::OutOfBounds { .. })), "{ended:?}");
    let out = task.step(&mut x, &[f64::NAN], &mut scratch);
    assert_eq!(out.terminated, Some(Termination::NonFinite));
    assert!(x.iter().all(|v| v.is_finite()));
}

#[test]
fn every_domain_resets_from_its_initial_distribution() {
    for domain in Domain::ALL {
        let task = domain.sample(5);
        let mut x = vec![0.0; task.state_dim()];
        task.reset(&vec![0.0; task.state_dim()], &mut x);
        assert_eq!(x, task.initial_mean());
        assert_eq!(task.state_names().len(), task.state_dim());
        assert_eq!(task.action_names().len(), task.action_dim());
        assert_eq!(Domain::from_name(domain.name()), Some(domain));
    }
}

#[test]
fn the_linear_system_is_its_matrices() {
    let a = faer::mat![[0.0, 1.0], [-2.0, -0.3]];
    let b = faer::mat![[0.0], [1.0]];
    let sys = LinearSystem::from_matrices(&a, &b);
    let mut dx = [0.0; 2];
    sys.derivative(&[0.5, -1.0], &[2.0], &mut dx);
    assert_eq!(dx, [-1.0, -2.0 * 0.5 + 0.3 + 2.0]);
    assert_eq!(sys.a_matrix(), a);
    assert_eq!(sys.b_matrix(), b);
}

#[test]
fn three_link_substeps_resolve_the_stiff_joint_damping() {
    // Each task's substeps keep h·λ_max ≤ 1.5. Over sampled tasks and the stiffest corner of
    // the ranges (shortest, lightest tip link with the strongest damper), that integration
    // agrees with one four times finer to 1e-3 relative (measured: 1.6e-4, the RK4 error of the
    // fast damped transient, which shrinks like (hλ)^5), while a fixed 1 ms step, stable for
    // most tasks, diverges on the corner (its λ_max h exceeds RK4's stability limit 2.785).
    let run = |task: &dynamics::Task<ThreeLinkCartPole>| {
        let mut scratch = task.scratch();
        let mut x = task.initial_mean.clone();
        let mut out = Vec::new();
        for h in 0..40 {
            let f = [(f64::from(h) * 0.3).sin() * 0.5];
            if task.step(&mut x, &f, &mut scratch).terminated.is_some() {
                break;
            }
            out.push(x.clone());
        }
        out
    };
    let ranges = ThreeLinkRanges::default();
    let mut corner = ranges.sample(11).unwrap();
    corner.system.l[2] = 0.1;
    corner.system.a[2] = 0.05;
    corner.system.d[2] = 0.2;
    corner.system.i[2] = 1e-6;
    corner.substeps = corner.system.substeps(corner.dt, ranges.stiffness);
    assert!(corner.system.damping_rate() * 1e-3 > 2.785, "the corner is stiffer than a 1 ms step resolves");
    let mut tasks: Vec<_> = (0..60).map(|seed| ranges.sample(seed).unwrap()).collect();
    tasks.push(corner.clone());
    for task in &tasks {
        assert!(task.system.damping_rate() * task.dt / task.substeps as f64 <= ranges.stiffness);
        let default = run(task);
        let fine = run(&dynamics::Task { substeps: 4 * task.substeps, ..task.clone() });
        assert_eq!(default.len(), 40);
        assert_eq!(fine.len(), 40);
        for (a, b) in default.iter().zip(&fine) {
            for (u, v) in a.iter().zip(b) {
                assert!((u - v).abs() < 1e-3 * (1.0 + v.abs()), "{a:?} vs {b:?}");
            }
        }
    }
    let fine = run(&dynamics::Task { substeps: 4 * corner.substeps, ..corner.clone() });
    let fixed = run(&dynamics::Task { substeps: 10, ..corner });
    assert!(fixed.len() < 40 || fixed.iter().zip(&fine).any(|(a, b)| (a[7] - b[7]).abs() > 1.0));
}

#[test]
fn three_link_damping_is_fastest_upright() {
    // The substeps are set from λ_max at q = 0; no other configuration damps faster.
    let ranges = ThreeLinkRanges::default();
    for seed in 0..50 {
        let system = ranges.sample(seed).unwrap().system;
        let upright = system.damping_rate();
        assert!(upright > 100.0 && upright.is_finite());
        for k in 0..40 {
            let a = f64::from(k) * 0.77 + seed as f64;
            let q = [0.0, 1.5 * a.sin(), 2.0 * (1.3 * a).cos(), 3.0 * (2.1 * a).sin()];
            assert!(system.damping_rate_at(&q) <= upright * (1.0 + 1e-12), "seed {seed}, q = {q:?}");
        }
    }
}
