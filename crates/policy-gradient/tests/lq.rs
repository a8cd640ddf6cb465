//! The estimators against the closed forms of a linear-quadratic system (SPEC.md §2).
//!
//! `x⁺ = Ax + Ba`, `r = −(xᵀQx + aᵀRa)`, `a = Kx + ε` with `K = Θᵀ` (features `φ = x`),
//! `x₀ ~ N(μ₀, S₀)`. With `A_K = A + BK`, `Q_K = Q + KᵀRK`, `X₀ = S₀ + μ₀μ₀ᵀ`,
//! `X_{t+1} = A_K X_t A_Kᵀ + BΣBᵀ`, `P_H = 0`, `P_t = Q_K + γA_KᵀP_{t+1}A_K`:
//! `J = −Σ_t γ^t [tr(Q_K X_t) + tr(RΣ)]`,
//! `∇_K J = −2 Σ_t γ^t [(R + γBᵀP_{t+1}B)K + γBᵀP_{t+1}A] X_t`, and the Fisher of the
//! trajectory is `blockdiag_j(Σ_t X_t / σ_j²)`.
//!
//! Monte Carlo comparisons are z-tests on the per-component standard error with a Bonferroni
//! correction: each test's false-failure rate is at most 1e-3 (the seeds are fixed, so a run
//! either always passes or always fails; these passed and were seen to fail on deliberately
//! wrong estimators).

use dynamics::lqr::dlqr;
use dynamics::{Environment, StepOutcome};
use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use policy_gradient::{
    Batch, Enac, Error, Estimator, Features, HessianForm, LinearGaussianPolicy, Reinforce, Stream, hessian,
    rollout,
};
use proptest::prelude::*;

struct Lq {
    a: Mat<f64>,
    b: Mat<f64>,
    q: Mat<f64>,
    r: Mat<f64>,
    mu0: Vec<f64>,
    std0: Vec<f64>,
    goal: Vec<f64>,
}

impl Environment for Lq {
    type Scratch = ();
    fn scratch(&self) {}
    fn state_dim(&self) -> usize {
        self.a.nrows()
    }
    fn action_dim(&self) -> usize {
        self.b.ncols()
    }
    fn goal(&self) -> &[f64] {
        &self.goal
    }
    fn reset(&self, xi: &[f64], x: &mut [f64]) {
        for i in 0..x.len() {
            x[i] = self.mu0[i] + self.std0[i] * xi[i];
        }
    }
    fn step(&self, x: &mut [f64], a: &[f64], (): &mut ()) -> StepOutcome {
        let (p, m) = (self.state_dim(), self.action_dim());
        let xq: f64 = (0..p).map(|i| (0..p).map(|j| x[i] * self.q[(i, j)] * x[j]).sum::<f64>()).sum();
        let ar: f64 = (0..m).map(|i| (0..m).map(|j| a[i] * self.r[(i, j)] * a[j]).sum::<f64>()).sum();
        let next: Vec<f64> = (0..p)
            .map(|i| {
                (0..p).map(|j| self.a[(i, j)] * x[j]).sum::<f64>()
                    + (0..m).map(|j| self.b[(i, j)] * a[j]).sum::<f64>()
            })
            .collect();
        x.copy_from_slice(&next);
        StepOutcome { reward: -(xq + ar), terminated: None }
    }
    fn worst_reward(&self) -> f64 {
        // The system has no bounds and never leaves; the value is never used.
        f64::MIN
    }
}

fn scalar_system() -> Lq {
    Lq {
        a: faer::mat![[1.0, 0.1], [-0.2, 0.9]],
        b: faer::mat![[0.0], [0.5]],
        q: faer::mat![[1.0, 0.0], [0.0, 0.5]],
        r: faer::mat![[0.1]],
        mu0: vec![1.0, -0.5],
        std0: vec![0.3, 0.2],
        goal: vec![0.0, 0.0],
    }
}

fn vector_system() -> Lq {
    Lq {
        a: faer::mat![[0.95, 0.2], [0.0, 0.9]],
        b: faer::mat![[0.3, 0.0], [0.1, 0.4]],
        q: faer::mat![[1.0, 0.2], [0.2, 0.6]],
        r: faer::mat![[0.2, 0.0], [0.0, 0.1]],
        mu0: vec![0.8, 0.6],
        std0: vec![0.2, 0.3],
        goal: vec![0.0, 0.0],
    }
}

fn policy(env: &Lq, k: &Mat<f64>, sigma: Vec<f64>) -> LinearGaussianPolicy {
    // θ = vec(Θ) with Θ = Kᵀ (p × m): column j of Θ is row j of K.
    let (p, m) = (env.state_dim(), env.action_dim());
    let mut pol = LinearGaussianPolicy::zeros(Features::GoalRelative, p, sigma).unwrap();
    for j in 0..m {
        for i in 0..p {
            pol.theta[j * p + i] = k[(j, i)];
        }
    }
    pol
}

/// The second moments `X_t` of the state for `t < H`, and the value matrices `P_t` for
/// `t ≤ H` (`P_H = 0`), of the closed loop under `K` with noise covariance `Σ = diag(σ²)`.
fn moments(
    env: &Lq,
    k: &Mat<f64>,
    sigma: &[f64],
    gamma: f64,
    horizon: usize,
) -> (Vec<Mat<f64>>, Vec<Mat<f64>>) {
    let (p, m) = (env.state_dim(), env.action_dim());
    let cov = Mat::from_fn(m, m, |i, j| if i == j { sigma[i] * sigma[i] } else { 0.0 });
    let ak = &env.a + &env.b * k;
    let qk = &env.q + k.transpose() * &env.r * k;
    let mut xs = Vec::with_capacity(horizon);
    let mut x = Mat::from_fn(p, p, |i, j| {
        env.mu0[i] * env.mu0[j] + if i == j { env.std0[i] * env.std0[i] } else { 0.0 }
    });
    for _ in 0..horizon {
        xs.push(x.clone());
        x = &ak * &x * ak.transpose() + &env.b * &cov * env.b.transpose();
    }
    let mut ps = vec![Mat::<f64>::zeros(p, p); horizon + 1];
    for t in (0..horizon).rev() {
        ps[t] = &qk + (ak.transpose() * &ps[t + 1] * &ak) * faer::Scale(gamma);
    }
    (xs, ps)
}

/// Step `t`'s term of `∇_K J`, without its weight: `−2[(R + γBᵀP_{t+1}B)K + γBᵀP_{t+1}A] X_t`.
fn gradient_term(env: &Lq, k: &Mat<f64>, gamma: f64, p_next: &Mat<f64>, x: &Mat<f64>) -> Mat<f64> {
    (((&env.r + (env.b.transpose() * p_next * &env.b) * faer::Scale(gamma)) * k
        + (env.b.transpose() * p_next * &env.a) * faer::Scale(gamma))
        * x)
        * faer::Scale(-2.0)
}

/// `vec` of an `m × p` matrix of gradients `∂/∂K` as `θ = vec(Kᵀ)`.
fn vec_of_gain(grad_k: &Mat<f64>) -> Vec<f64> {
    let (m, p) = (grad_k.nrows(), grad_k.ncols());
    (0..m).flat_map(|j| (0..p).map(move |i| grad_k[(j, i)])).collect()
}

/// The natural gradient `F⁻¹g` for `F = blockdiag_j(S/σ_j²)`, block by block.
fn natural_gradient(grad: &[f64], s: &Mat<f64>, sigma: &[f64]) -> Vec<f64> {
    let p = s.nrows();
    let llt = s.llt(Side::Lower).unwrap();
    let mut natural = vec![0.0; grad.len()];
    for (j, sj) in sigma.iter().enumerate() {
        let g = Mat::from_fn(p, 1, |i, _| grad[j * p + i] * sj * sj);
        let v = llt.solve(&g);
        for i in 0..p {
            natural[j * p + i] = v[(i, 0)];
        }
    }
    natural
}

/// The closed forms: `J`, `∇_θ J` (as `vec(Kᵀ)`) and `Σ_{t<H} X_t`.
fn closed_form(
    env: &Lq,
    k: &Mat<f64>,
    sigma: &[f64],
    gamma: f64,
    horizon: usize,
) -> (f64, Vec<f64>, Mat<f64>) {
    let (p, m) = (env.state_dim(), env.action_dim());
    let cov = Mat::from_fn(m, m, |i, j| if i == j { sigma[i] * sigma[i] } else { 0.0 });
    let qk = &env.q + k.transpose() * &env.r * k;
    let (xs, ps) = moments(env, k, sigma, gamma, horizon);
    let trace = |m: &Mat<f64>| (0..m.nrows()).map(|i| m[(i, i)]).sum::<f64>();
    let mut j = 0.0;
    let mut g = 1.0;
    let mut grad_k = Mat::<f64>::zeros(m, p);
    let mut sum_x = Mat::<f64>::zeros(p, p);
    for t in 0..horizon {
        j -= g * (trace(&(&qk * &xs[t])) + trace(&(&env.r * &cov)));
        grad_k += gradient_term(env, k, gamma, &ps[t + 1], &xs[t]) * faer::Scale(g);
        sum_x += &xs[t];
        g *= gamma;
    }
    (j, vec_of_gain(&grad_k), sum_x)
}

/// What eNAC estimates at discount `γ`, in closed form: regressing `R_γ` on `Ψ_γ = Σ_h γ^h ψ_h`
/// gives `w* = F_γ⁻¹ g̃` with `F_γ = E[Ψ_γΨ_γᵀ] = blockdiag_j(Σ_t γ^{2t} X_t / σ_j²)` (the
/// cross terms vanish: `ε_h` is independent of everything before it) and
/// `g̃ = E[Ψ_γ R_γ] = Σ_h γ^{2h} E[ψ_h Q_γ(x_h, a_h)]`, the closed-form gradient with the state
/// weights `γ^{2t}` in place of `γ^t`. At `γ = 1` both are the plain natural gradient.
fn enac_target(env: &Lq, k: &Mat<f64>, sigma: &[f64], gamma: f64, horizon: usize) -> Vec<f64> {
    let (p, m) = (env.state_dim(), env.action_dim());
    let (xs, ps) = moments(env, k, sigma, gamma, horizon);
    let (mut g_tilde, mut fisher) = (Mat::<f64>::zeros(m, p), Mat::<f64>::zeros(p, p));
    let mut weight = 1.0;
    for t in 0..horizon {
        g_tilde += gradient_term(env, k, gamma, &ps[t + 1], &xs[t]) * faer::Scale(weight);
        fisher += &xs[t] * faer::Scale(weight);
        weight *= gamma * gamma;
    }
    natural_gradient(&vec_of_gain(&g_tilde), &fisher, sigma)
}

#[test]
fn enac_equals_its_closed_form_target_in_magnitude_with_and_without_discount() {
    for (env, k, sigma) in [
        (scalar_system(), faer::mat![[-0.3, -0.5]], vec![0.3]),
        (vector_system(), faer::mat![[-0.2, 0.1], [0.0, -0.4]], vec![0.3, 0.2]),
    ] {
        for gamma in [1.0, 0.9] {
            let horizon = 15;
            let pol = policy(&env, &k, sigma.clone());
            let batch = sample(&env, &pol, 20_000, horizon, gamma, 17);
            let w = Enac::default().estimate(&batch).unwrap().direction;
            let want = enac_target(&env, &k, &sigma, gamma, horizon);
            let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
            let error: Vec<f64> = w.iter().zip(&want).map(|(a, b)| a - b).collect();
            let relative = norm(&error) / norm(&want);
            // 20,000 episodes: the measured relative error is 1.5–6.6% over these four cases
            // (fixed seeds); the target with the other discount (0.9 for 1, 1 for 0.9) differs
            // from the right one by 38–91%, so 10% separates them.
            assert!(relative < 0.1, "γ = {gamma}: eNAC {w:?} vs closed form {want:?} ({relative:.3})");
        }
    }
}

/// Two-sided z critical value for a family of `count` tests at total false-failure rate 1e-3
/// (Bonferroni), from the inverse normal CDF by bisection on erfc.
fn z_critical(count: usize) -> f64 {
    let alpha = 1e-3 / count as f64;
    let (mut lo, mut hi) = (0.0f64, 10.0f64);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        // P(|Z| > mid) = erfc(mid/√2).
        if erfc(mid / std::f64::consts::SQRT_2) > alpha { lo = mid } else { hi = mid }
    }
    hi
}

/// Complementary error function (Numerical Recipes' Chebyshev fit, relative error < 1.2e-7).
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = t
        * (-z * z - 1.265_512_23
            + t * (1.000_023_68
                + t * (0.374_091_96
                    + t * (0.096_784_18
                        + t * (-0.186_288_06
                            + t * (0.278_868_07
                                + t * (-1.135_203_98
                                    + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77)))))))))
            .exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

/// The standard error of the mean of `samples`.
fn standard_error(samples: &[f64]) -> f64 {
    let n = samples.len() as f64;
    let mean = samples.iter().sum::<f64>() / n;
    (samples.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt()
}

fn sample(
    env: &Lq,
    pol: &LinearGaussianPolicy,
    count: usize,
    horizon: usize,
    gamma: f64,
    seed: u64,
) -> Batch {
    let mut batch = Batch::new(count, horizon, gamma);
    rollout(env, pol, Stream { seed, task: 0, iteration: 0 }, count, &mut batch).unwrap();
    batch
}

/// z-test of REINFORCE's gradient against the closed form.
fn reinforce_z(env: &Lq, k: &Mat<f64>, sigma: &[f64], gamma: f64, seed: u64) -> (f64, f64) {
    let horizon = 15;
    let pol = policy(env, k, sigma.to_vec());
    let batch = sample(env, &pol, 20_000, horizon, gamma, seed);
    let est = Reinforce.estimate(&batch).unwrap();
    let (_, grad, _) = closed_form(env, k, sigma, gamma, horizon);
    let mut worst = 0.0f64;
    for j in 0..grad.len() {
        let samples: Vec<f64> = batch
            .trajectories
            .iter()
            .map(|t| t.score_sum[j] * (t.discounted_return - est.baseline[j]))
            .collect();
        worst = worst.max(((est.direction[j] - grad[j]) / standard_error(&samples)).abs());
    }
    (worst, z_critical(grad.len()))
}

#[test]
fn closed_form_gradient_matches_finite_differences_of_the_closed_form() {
    for (env, k) in
        [(scalar_system(), faer::mat![[-0.3, -0.5]]), (vector_system(), faer::mat![[-0.2, 0.1], [0.0, -0.4]])]
    {
        let m = env.action_dim();
        let sigma = vec![0.3; m];
        for gamma in [1.0, 0.9] {
            let (_, grad, _) = closed_form(&env, &k, &sigma, gamma, 15);
            let p = env.state_dim();
            for j in 0..m {
                for i in 0..p {
                    let h = 1e-6;
                    let mut kp = k.clone();
                    kp[(j, i)] += h;
                    let mut km = k.clone();
                    km[(j, i)] -= h;
                    let fd = (closed_form(&env, &kp, &sigma, gamma, 15).0
                        - closed_form(&env, &km, &sigma, gamma, 15).0)
                        / (2.0 * h);
                    assert!(
                        (fd - grad[j * p + i]).abs() < 1e-5 * (1.0 + fd.abs()),
                        "{fd} vs {}",
                        grad[j * p + i]
                    );
                }
            }
        }
    }
}

#[test]
fn reinforce_is_unbiased_scalar_and_vector_with_and_without_discount() {
    let cases = [
        (scalar_system(), faer::mat![[-0.3, -0.5]], vec![0.3]),
        (vector_system(), faer::mat![[-0.2, 0.1], [0.0, -0.4]], vec![0.3, 0.2]),
    ];
    for (index, (env, k, sigma)) in cases.into_iter().enumerate() {
        for (g, gamma) in [1.0, 0.9].into_iter().enumerate() {
            let (z, critical) = reinforce_z(&env, &k, &sigma, gamma, 100 + (index * 2 + g) as u64);
            assert!(z < critical, "case {index}, γ = {gamma}: |z| = {z} ≥ {critical}");
        }
    }
}

#[test]
fn enac_points_along_the_exact_natural_gradient() {
    for (env, k, sigma) in [
        (scalar_system(), faer::mat![[-0.3, -0.5]], vec![0.3]),
        (vector_system(), faer::mat![[-0.2, 0.1], [0.0, -0.4]], vec![0.3, 0.2]),
    ] {
        let horizon = 15;
        let pol = policy(&env, &k, sigma.clone());
        let batch = sample(&env, &pol, 20_000, horizon, 1.0, 7);
        let w = Enac::default().estimate(&batch).unwrap().direction;
        let (_, grad, sum_x) = closed_form(&env, &k, &sigma, 1.0, horizon);
        // Exact natural gradient F⁻¹∇J with F = blockdiag_j(Σ_t X_t/σ_j²).
        let natural = natural_gradient(&grad, &sum_x, &sigma);
        let dot: f64 = w.iter().zip(&natural).map(|(a, b)| a * b).sum();
        let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let angle = (dot / (norm(&w) * norm(&natural))).clamp(-1.0, 1.0).acos().to_degrees();
        // 20,000 episodes put the estimate within a couple of degrees; 5° leaves room.
        assert!(angle < 5.0, "angle {angle}° between eNAC {w:?} and F⁻¹∇J {natural:?}");
    }
}

#[test]
fn fisher_and_hessian_estimates_match_sum_of_state_second_moments() {
    let env = vector_system();
    let k = faer::mat![[-0.2, 0.1], [0.0, -0.4]];
    let sigma = vec![0.3, 0.2];
    let horizon = 15;
    let pol = policy(&env, &k, sigma.clone());
    let batch = sample(&env, &pol, 20_000, horizon, 1.0, 11);
    let (_, _, sum_x) = closed_form(&env, &k, &sigma, 1.0, horizon);
    let (p, m) = (2, 2);
    let gamma_hat = hessian(&batch, &pol, HessianForm::Fisher, 0.0).unwrap();
    let fisher_hat = Enac::default().estimate(&batch).unwrap().fisher;
    let critical = z_critical(2 * p * p * m + 1);
    for j in 0..m {
        let s2 = sigma[j] * sigma[j];
        for r in 0..p {
            for c in 0..p {
                let want = sum_x[(r, c)] / s2;
                // Γ·H estimates Σ_t X_t/σ²: per-trajectory samples of Σ_h φφᵀ/σ².
                let samples: Vec<f64> =
                    batch.trajectories.iter().map(|t| t.feature_outer[r + c * p] / s2).collect();
                let se = standard_error(&samples);
                let got = gamma_hat[(j * p + r, j * p + c)] * horizon as f64;
                assert!(((got - want) / se).abs() < critical, "Γ[{j}]({r},{c}): {got} vs {want} (se {se})");
                // The trajectory Fisher E[ΨΨᵀ] has the same expectation; its samples are ΨᵢΨᵢᵀ.
                let samples: Vec<f64> = batch
                    .trajectories
                    .iter()
                    .map(|t| t.discounted_score_sum[j * p + r] * t.discounted_score_sum[j * p + c])
                    .collect();
                let se = standard_error(&samples);
                let got = fisher_hat[(j * p + r, j * p + c)];
                assert!(((got - want) / se).abs() < critical, "F[{j}]({r},{c}): {got} vs {want} (se {se})");
            }
        }
        // Off-diagonal action blocks of Γ are exactly zero.
        for r in 0..p {
            for c in 0..p {
                assert_eq!(gamma_hat[(r, p + c)], 0.0);
            }
        }
    }
    assert!(gamma_hat.self_adjoint_eigenvalues(Side::Lower).unwrap()[0] >= 0.0);
}

/// The return-weighted Hessian's expectation in closed form,
/// `E[(−R(τ)) Σ_{h<H} x_h x_hᵀ]` with `R(τ) = (1/H) Σ_t r_t` (paper Sec. 4.2.1).
///
/// The whole trajectory is linear in one standard normal vector `ξ = (ξ₀, ξ_ε,0, …, ξ_ε,H−1)`:
/// `x_t = c_t + G_t ξ` and `ε_t = E_t ξ`. So `−R = ξᵀAξ + 2bᵀξ + c₀`, a quadratic form, and
/// with `E[ξᵀAξ ξξᵀ] = tr(A) I + 2A` (Isserlis) each term is
/// `(tr A + c₀)(c_h c_hᵀ + G_h G_hᵀ) + 2(c_h (G_h b)ᵀ + G_h b c_hᵀ) + 2 G_h A G_hᵀ`.
fn return_weighted_moment(env: &Lq, k: &Mat<f64>, sigma: &[f64], horizon: usize) -> Mat<f64> {
    let (p, m) = (env.state_dim(), env.action_dim());
    let dim = p + horizon * m;
    let ak = &env.a + &env.b * k;
    // W is the reward's quadratic form in u_t = (x_t, ε_t): −r_t = u_tᵀ W u_t for a = Kx + ε.
    let rk = &env.r * k;
    let w = Mat::from_fn(p + m, p + m, |i, j| match (i < p, j < p) {
        (true, true) => (&env.q + k.transpose() * &rk)[(i, j)],
        (true, false) => rk[(j - p, i)],
        (false, true) => rk[(i - p, j)],
        (false, false) => env.r[(i - p, j - p)],
    });
    let mut c = Mat::from_fn(p, 1, |i, _| env.mu0[i]);
    let mut g = Mat::from_fn(p, dim, |i, j| if i == j { env.std0[i] } else { 0.0 });
    let (mut a, mut b, mut c0) = (Mat::<f64>::zeros(dim, dim), Mat::<f64>::zeros(dim, 1), 0.0);
    let mut states = Vec::with_capacity(horizon);
    for t in 0..horizon {
        let e = Mat::from_fn(m, dim, |i, j| if j == p + t * m + i { sigma[i] } else { 0.0 });
        let big = Mat::from_fn(p + m, dim, |i, j| if i < p { g[(i, j)] } else { e[(i - p, j)] });
        let d = Mat::from_fn(p + m, 1, |i, _| if i < p { c[(i, 0)] } else { 0.0 });
        let scale = faer::Scale(1.0 / horizon as f64);
        a += (big.transpose() * &w * &big) * scale;
        b += (big.transpose() * &w * &d) * scale;
        c0 += (d.transpose() * &w * &d)[(0, 0)] / horizon as f64;
        states.push((c.clone(), g.clone()));
        c = &ak * &c;
        g = &ak * &g + &env.b * &e;
    }
    let trace_a: f64 = (0..dim).map(|i| a[(i, i)]).sum();
    let mut moment = Mat::<f64>::zeros(p, p);
    for (c, g) in &states {
        let gb = g * &b;
        moment += (c * c.transpose() + g * g.transpose()) * faer::Scale(trace_a + c0)
            + (c * gb.transpose() + &gb * c.transpose()) * faer::Scale(2.0)
            + (g * &a * g.transpose()) * faer::Scale(2.0);
    }
    moment
}

#[test]
fn return_weighted_hessian_matches_its_closed_form() {
    // Wide start and noise, so that the fluctuation terms (the 2 G_h A G_hᵀ above) are a
    // measurable part of the moment, not only the mean's.
    let env = Lq { mu0: vec![0.3, -0.2], std0: vec![0.6, 0.5], ..vector_system() };
    let k = faer::mat![[-0.2, 0.1], [0.0, -0.4]];
    let sigma = vec![0.5, 0.4];
    let horizon = 15;
    let pol = policy(&env, &k, sigma.clone());
    let batch = sample(&env, &pol, 200_000, horizon, 1.0, 13);
    let want = return_weighted_moment(&env, &k, &sigma, horizon);
    let gamma_hat = hessian(&batch, &pol, HessianForm::ReturnWeighted, 0.0).unwrap();
    let fisher_hat = hessian(&batch, &pol, HessianForm::Fisher, 0.0).unwrap();
    let (p, m) = (2, 2);
    let critical = z_critical(p * p * m);
    let mut fisher_worst = 0.0f64;
    for (j, sj) in sigma.iter().enumerate() {
        let s2 = sj * sj;
        for r in 0..p {
            for c in 0..p {
                // Γ·H estimates E[(−R) Σ_h φφᵀ]/σ²: per-trajectory samples (−Rᵢ) Σ_h φφᵀ/σ².
                let samples: Vec<f64> = batch
                    .trajectories
                    .iter()
                    .map(|t| -t.average_reward * t.feature_outer[r + c * p] / s2)
                    .collect();
                let se = standard_error(&samples);
                let target = want[(r, c)] / s2;
                let got = gamma_hat[(j * p + r, j * p + c)] * horizon as f64;
                assert!(
                    ((got - target) / se).abs() < critical,
                    "Γ[{j}]({r},{c}): {got} vs {target} (se {se})"
                );
                let fisher = fisher_hat[(j * p + r, j * p + c)] * horizon as f64;
                fisher_worst = fisher_worst.max(((fisher - target) / se).abs());
            }
        }
    }
    // The test can tell the weight apart: the unweighted Γ is far outside the same band. (It
    // was also seen to fail with the weight scaled by 1.05, and with the closed form's
    // fluctuation term 2 G_h A G_hᵀ halved.)
    assert!(fisher_worst > 10.0 * critical, "Fisher Γ within {fisher_worst} standard errors");
}

#[test]
fn the_gradient_vanishes_at_the_lqr_optimum() {
    // Discounted so the horizon is effectively infinite (0.8^200 ≈ 4e-20): the optimal static
    // gain is the discounted LQR gain, i.e. the LQR of (√γA, √γB).
    let env = scalar_system();
    let gamma: f64 = 0.8;
    let horizon = 200;
    let lqr =
        dlqr(&(&env.a * faer::Scale(gamma.sqrt())), &(&env.b * faer::Scale(gamma.sqrt())), &env.q, &env.r)
            .unwrap();
    let k = -&lqr.gain;
    let sigma = vec![0.3];
    let (_, grad, _) = closed_form(&env, &k, &sigma, gamma, horizon);
    assert!(grad.iter().all(|g| g.abs() < 1e-9), "closed-form gradient at the optimum: {grad:?}");
    let pol = policy(&env, &k, sigma);
    let batch = sample(&env, &pol, 20_000, 40, gamma, 3);
    let est = Reinforce.estimate(&batch).unwrap();
    // Over 40 steps the truncation changes J by 0.8^40 ≈ 1e-4 relative: well inside the noise.
    for j in 0..2 {
        let samples: Vec<f64> = batch
            .trajectories
            .iter()
            .map(|t| t.score_sum[j] * (t.discounted_return - est.baseline[j]))
            .collect();
        let se = standard_error(&samples);
        assert!(
            (est.direction[j] / se).abs() < z_critical(2),
            "component {j}: {} (se {se})",
            est.direction[j]
        );
    }
}

#[test]
fn enac_least_squares_equals_the_closed_form_of_peters_and_schaal() {
    let env = vector_system();
    let pol = policy(&env, &faer::mat![[-0.2, 0.1], [0.0, -0.4]], vec![0.3, 0.2]);
    let batch = sample(&env, &pol, 200, 15, 0.95, 5);
    let w = Enac::default().estimate(&batch).unwrap().direction;
    // Table 4: F = ΣΨΨᵀ, g = ΣΨR, ψ̄ = ΣΨ, R̄ = ΣR, b = (R̄ − ψ̄ᵀF⁻¹g)/(N − ψ̄ᵀF⁻¹ψ̄), w = F⁻¹(g − ψ̄b).
    let d = pol.dim();
    let mut f = Mat::<f64>::zeros(d, d);
    let mut g = Mat::<f64>::zeros(d, 1);
    let mut psi_bar = Mat::<f64>::zeros(d, 1);
    let mut r_bar = 0.0;
    for t in &batch.trajectories {
        let psi = &t.discounted_score_sum;
        for r in 0..d {
            for c in 0..d {
                f[(r, c)] += psi[r] * psi[c];
            }
            g[(r, 0)] += psi[r] * t.discounted_return;
            psi_bar[(r, 0)] += psi[r];
        }
        r_bar += t.discounted_return;
    }
    let llt = f.llt(Side::Lower).unwrap();
    let (fg, fpsi) = (llt.solve(&g), llt.solve(&psi_bar));
    let dot = |a: &Mat<f64>, b: &Mat<f64>| (0..d).map(|i| a[(i, 0)] * b[(i, 0)]).sum::<f64>();
    let b = (r_bar - dot(&psi_bar, &fg)) / (batch.len() as f64 - dot(&psi_bar, &fpsi));
    let want = llt.solve(&(&g - &psi_bar * faer::Scale(b)));
    for i in 0..d {
        assert!((w[i] - want[(i, 0)]).abs() < 1e-8 * (1.0 + want[(i, 0)].abs()), "{w:?} vs {want:?}");
    }
}

proptest! {
    #[test]
    fn score_matches_finite_differences(theta in proptest::collection::vec(-2.0f64..2.0, 6), x in proptest::collection::vec(-2.0f64..2.0, 2), a in proptest::collection::vec(-2.0f64..2.0, 2)) {
        // n = 3 features (with bias), m = 2 actions, so k-dependent layout bugs show.
        let mut pol = LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, 2, vec![0.5, 1.3]).unwrap();
        pol.theta = theta;
        let mut phi = vec![0.0; 3];
        pol.features.write(&x, &[0.2, -0.1], &mut phi);
        let mut score = vec![0.0; 6];
        pol.score(&phi, &a, &mut score);
        let hessian = pol.hessian(&phi);
        for i in 0..6 {
            let h = 1e-6;
            let mut up = pol.clone();
            up.theta[i] += h;
            let mut down = pol.clone();
            down.theta[i] -= h;
            let fd = (up.log_density(&phi, &a) - down.log_density(&phi, &a)) / (2.0 * h);
            prop_assert!((fd - score[i]).abs() < 1e-6 * (1.0 + fd.abs()));
            // And the Hessian column against differences of the score.
            let (mut su, mut sd) = (vec![0.0; 6], vec![0.0; 6]);
            up.score(&phi, &a, &mut su);
            down.score(&phi, &a, &mut sd);
            for r in 0..6 {
                prop_assert!(((su[r] - sd[r]) / (2.0 * h) - hessian[r + i * 6]).abs() < 1e-6);
            }
        }
    }
}

#[test]
fn rollouts_are_bit_identical_on_one_thread_or_many() {
    let env = vector_system();
    let pol = policy(&env, &faer::mat![[-0.2, 0.1], [0.0, -0.4]], vec![0.3, 0.2]);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| sample(&env, &pol, 257, 30, 0.9, 42))
    };
    assert_eq!(run(1), run(4));
    assert_ne!(run(1), sample(&env, &pol, 257, 30, 0.9, 43));
}

#[test]
fn bad_input_is_a_typed_error() {
    let env = vector_system();
    let pol = policy(&env, &faer::mat![[-0.2, 0.1], [0.0, -0.4]], vec![0.3, 0.2]);
    let batch = sample(&env, &pol, 4, 10, 1.0, 1);
    assert_eq!(
        Enac::default().estimate(&batch).unwrap_err(),
        Error::TooFewTrajectories { got: 4, needed: 5 }
    );
    assert!(Enac { ridge: 1e-3 }.estimate(&batch).is_ok());
    let mut broken = batch.clone();
    broken.trajectories[2].discounted_return = f64::NAN;
    assert_eq!(Reinforce.estimate(&broken).unwrap_err(), Error::NonFinite { trajectory: 2, what: "return" });
    let mut positive = batch.clone();
    positive.trajectories[1].average_reward = 0.5;
    assert!(matches!(
        hessian(&positive, &pol, HessianForm::ReturnWeighted, 0.0),
        Err(Error::PositiveReturn { trajectory: 1, .. })
    ));
    assert!(hessian(&batch, &pol, HessianForm::ReturnWeighted, 0.0).is_ok());
    assert_eq!(Reinforce.estimate(&Batch::new(0, 10, 1.0)).unwrap_err(), Error::EmptyBatch);
    assert!(LinearGaussianPolicy::zeros(Features::GoalRelative, 2, vec![0.0]).is_err());
    // A σ so small that the Fisher's 1/σ² overflows is named as the cause.
    let tiny = LinearGaussianPolicy::zeros(Features::GoalRelative, 2, vec![1e-200]).unwrap_err();
    assert!(tiny.to_string().contains("σ is below 1e-150"), "{tiny}");
    assert!(LinearGaussianPolicy::zeros(Features::GoalRelative, 2, vec![1e-150]).is_ok());
}

#[test]
fn batches_and_policies_of_the_wrong_size_are_typed_errors_not_panics() {
    let env = vector_system();
    let pol = policy(&env, &faer::mat![[-0.2, 0.1], [0.0, -0.4]], vec![0.3, 0.2]);
    let batch = sample(&env, &pol, 10, 5, 1.0, 3);
    // A sampling policy of another dimension (one action instead of two) for the Hessian,
    // and summaries of unequal sizes (mixed from two policies) for the estimators.
    let other = LinearGaussianPolicy::zeros(Features::GoalRelative, 2, vec![0.3]).unwrap();
    assert!(matches!(hessian(&batch, &other, HessianForm::Fisher, 0.0), Err(Error::Dimension { .. })));
    // A trajectory summarized for a policy of two parameters, among ones of four.
    let mut mixed = batch.clone();
    mixed.trajectories[5].score_sum.truncate(2);
    mixed.trajectories[5].discounted_score_sum.truncate(2);
    for result in [Enac { ridge: 1e-3 }.estimate(&mixed).map(|_| ()), Reinforce.estimate(&mixed).map(|_| ())]
    {
        assert!(matches!(result, Err(Error::Dimension { got: 2, expected: 4, .. })), "{result:?}");
    }
    // Score sums cut short, as a hand-built summary might have them.
    let mut short = batch.clone();
    short.trajectories[3].discounted_score_sum.pop();
    assert!(matches!(
        Enac { ridge: 1e-3 }.estimate(&short),
        Err(Error::Dimension { what: "a trajectory's discounted score sum", got: 3, expected: 4 })
    ));
    // A horizon of zero.
    let mut flat = batch.clone();
    flat.spec.horizon = 0;
    assert!(matches!(hessian(&flat, &pol, HessianForm::Fisher, 0.0), Err(Error::Dimension { got: 0, .. })));
    // A policy that does not fit the environment: an error, and the batch untouched.
    let mut untouched = batch.clone();
    let three = LinearGaussianPolicy::zeros(Features::GoalRelative, 3, vec![0.3, 0.2]).unwrap();
    let result = rollout(&env, &three, Stream { seed: 1, task: 0, iteration: 0 }, 10, &mut untouched);
    assert!(matches!(result, Err(Error::Dimension { what: "the policy's features", got: 3, expected: 2 })));
    assert_eq!(untouched, batch);
}

#[test]
fn the_kl_step_is_never_a_silent_zero_for_huge_returns() {
    use policy_gradient::{Estimate, StepRule};
    let estimate = |scale: f64| Estimate {
        direction: vec![3.0 * scale, -scale],
        fisher: faer::mat![[2.0, 0.5], [0.5, 1.0]],
        baseline: vec![0.0; 2],
    };
    let rule = StepRule::KlBounded { epsilon: 0.1 };
    let small = rule.step(&estimate(1.0)).unwrap();
    // dᵀF̂d overflows at 1e200 (it once made the step zero); the KL step does not depend on
    // the direction's length, so it must be the same step.
    let huge = rule.step(&estimate(1e200)).unwrap();
    for (a, b) in small.iter().zip(&huge) {
        assert!((a - b).abs() <= 1e-14 * a.abs(), "{small:?} vs {huge:?}");
    }
    assert!(small.iter().any(|v| *v != 0.0));
    // A fixed step whose product overflows is an error, not an infinity.
    let fixed = StepRule::Fixed { size: 1e300 }.step(&estimate(1e10));
    assert!(matches!(fixed, Err(Error::Overflow { .. })), "{fixed:?}");
    // A zero direction is a zero step (no information), not an error.
    assert_eq!(rule.step(&estimate(0.0)).unwrap(), vec![0.0, 0.0]);
}

/// A bad ridge is reported as the estimator setting it is, naming it and its value.
#[test]
fn a_bad_ridge_is_an_estimator_setting_error() {
    let env = scalar_system();
    let k = faer::mat![[-0.5, -0.5]];
    let policy = policy(&env, &k, vec![0.5]);
    let mut batch = Batch::new(8, 20, 0.99);
    rollout(&env, &policy, Stream { seed: 1, task: 0, iteration: 0 }, 8, &mut batch).unwrap();
    for ridge in [-1.0, f64::NAN, f64::INFINITY] {
        let error = Enac { ridge }.estimate(&batch).unwrap_err();
        assert!(matches!(error, Error::InvalidEstimator { what: "eNAC ridge", .. }), "{error:?}");
        assert!(error.to_string().contains("eNAC ridge"), "{error}");
        let error = hessian(&batch, &policy, HessianForm::Fisher, ridge).unwrap_err();
        assert!(matches!(error, Error::InvalidEstimator { what: "Hessian ridge", .. }), "{error:?}");
    }
}
