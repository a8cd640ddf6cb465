//! 3CP: a three-link inverted pendulum on a cart, from its Lagrangian (SPEC.md §4).
//!
//! `q = (x, φ₁, φ₂, φ₃)` with absolute link angles from upright. Link `i` has length `l_i`,
//! mass `m_i`, centre of mass `a_i` from its lower joint and inertia `I_i` about it; with
//! `h_i = m_i a_i + l_i Σ_{j>i} m_j` the equations are `M(q) q̈ + C(q, q̇) q̇ + G(q) = Bu − Dq̇`:
//!
//! ```text
//! M₀₀ = m_c + Σ m_i,  M₀ᵢ = h_i cos φ_i,  Mᵢᵢ = I_i + m_i a_i² + l_i² Σ_{j>i} m_j,
//! Mᵢⱼ = l_i h_j cos(φ_i − φ_j) (i < j),
//! cart row:  −Σ_i h_i sin φ_i φ̇_i²,   link rows:  Σ_{j≠i} l_min(i,j) h_max(i,j) sin(φ_i − φ_j) φ̇_j²,
//! gravity:   −g h_i sin φ_i,
//! damping:   cart −d_c ẋ;  τ₁ = −d₁φ̇₁ + d₂(φ̇₂ − φ̇₁),  τ₂ = −d₂(φ̇₂ − φ̇₁) + d₃(φ̇₃ − φ̇₂),  τ₃ = −d₃(φ̇₃ − φ̇₂).
//! ```
//!
//! `M q̈ = rhs` is solved by a stack-allocated Cholesky at each RK4 stage.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::GRAVITY;
use crate::lanes::Real;
use crate::linalg::solve_spd;
use crate::system::{System, derivative_from_eval, names};
use crate::task::Task;

/// Parameters (SPEC.md §4 names).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ThreeLinkCartPole {
    /// Cart mass, kg.
    pub mc: f64,
    /// Cart damping, N s/m.
    pub dc: f64,
    /// Link masses, kg.
    pub m: [f64; 3],
    /// Link lengths, m.
    pub l: [f64; 3],
    /// Centre of mass of each link from its lower joint, m.
    pub a: [f64; 3],
    /// Link inertias about their centres of mass, kg m².
    pub i: [f64; 3],
    /// Joint damping, N m s.
    pub d: [f64; 3],
}

/// `sin φ_i` and `cos φ_i` of the three link angles: one `sincos` each, and the differences
/// `φ_i − φ_j` by the addition formulas (3 trigonometric evaluations per derivative instead of
/// 18).
struct Trig<T> {
    sin: [T; 3],
    cos: [T; 3],
}

impl<T: Real> Trig<T> {
    #[inline]
    fn new(phi: &[T]) -> Self {
        let (mut sin, mut cos) = ([T::splat(0.0); 3], [T::splat(0.0); 3]);
        for i in 0..3 {
            (sin[i], cos[i]) = phi[i].sincos();
        }
        Self { sin, cos }
    }

    /// `cos(φ_i − φ_j)`.
    #[inline]
    fn cos_diff(&self, i: usize, j: usize) -> T {
        self.cos[i] * self.cos[j] + self.sin[i] * self.sin[j]
    }

    /// `sin(φ_i − φ_j)`.
    #[inline]
    fn sin_diff(&self, i: usize, j: usize) -> T {
        self.sin[i] * self.cos[j] - self.cos[i] * self.sin[j]
    }
}

impl ThreeLinkCartPole {
    #[inline]
    fn h(&self) -> [f64; 3] {
        let m = self.m;
        [m[0] * self.a[0] + self.l[0] * (m[1] + m[2]), m[1] * self.a[1] + self.l[1] * m[2], m[2] * self.a[2]]
    }

    /// The mass matrix `M(q)` for `q = (x, φ₁, φ₂, φ₃)`.
    pub fn mass_matrix(&self, q: &[f64]) -> [[f64; 4]; 4] {
        self.mass_matrix_from(&self.h(), &Trig::new(&q[1..4]))
    }

    #[allow(clippy::inline_always)] // inlined into each RK4 stage of the derivative
    #[inline(always)]
    fn mass_matrix_from<T: Real>(&self, h: &[f64; 3], t: &Trig<T>) -> [[T; 4]; 4] {
        let p = T::splat;
        let mut mm = [[p(0.0); 4]; 4];
        mm[0][0] = p(self.mc + self.m.iter().sum::<f64>());
        for i in 0..3 {
            // `Σ_{j>i} m_j` from `−0.0`, as `f64`'s `Sum` adds, over a fixed range (so that the
            // loop unrolls).
            let mut beyond = -0.0;
            for j in 0..3 {
                if j > i {
                    beyond += self.m[j];
                }
            }
            mm[0][i + 1] = p(h[i]) * t.cos[i];
            mm[i + 1][0] = mm[0][i + 1];
            mm[i + 1][i + 1] =
                p(self.i[i] + self.m[i] * self.a[i] * self.a[i] + self.l[i] * self.l[i] * beyond);
            for j in 0..3 {
                if j > i {
                    let v = p(self.l[i] * h[j]) * t.cos_diff(i, j);
                    mm[i + 1][j + 1] = v;
                    mm[j + 1][i + 1] = v;
                }
            }
        }
        mm
    }

    /// The damping matrix `D` of `M q̈ + … = Bu − D q̇`: `d_c` on the cart, and the joint
    /// dampers on the relative rates of the links.
    pub fn damping_matrix(&self) -> [[f64; 4]; 4] {
        let d = self.d;
        [
            [self.dc, 0.0, 0.0, 0.0],
            [0.0, d[0] + d[1], -d[1], 0.0],
            [0.0, -d[1], d[1] + d[2], -d[2]],
            [0.0, 0.0, -d[2], d[2]],
        ]
    }

    /// The fastest damping rate `λ_max`, the largest eigenvalue of `M(0)⁻¹ D` (s⁻¹): the stiff
    /// mode an explicit integrator must resolve. Upright, where the links' coupling is largest,
    /// gives the largest rate (checked over random configurations in the tests).
    pub fn damping_rate(&self) -> f64 {
        self.damping_rate_at(&[0.0; 4])
    }

    /// The largest eigenvalue of `M(q)⁻¹ D` at configuration `q` (s⁻¹).
    pub fn damping_rate_at(&self, q: &[f64]) -> f64 {
        let mm = self.mass_matrix(q);
        let dd = self.damping_matrix();
        let m = faer::Mat::from_fn(4, 4, |i, j| mm[i][j]);
        let Ok(llt) = m.llt(faer::Side::Lower) else { return f64::NAN };
        // L⁻¹ D L⁻ᵀ is symmetric with the eigenvalues of M⁻¹ D.
        let mut c = faer::Mat::from_fn(4, 4, |i, j| dd[i][j]);
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(llt.L(), c.as_mut(), faer::Par::Seq);
        let mut c = c.transpose().to_owned();
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(llt.L(), c.as_mut(), faer::Par::Seq);
        c.self_adjoint_eigenvalues(faer::Side::Lower)
            .map_or(f64::NAN, |ev| ev.iter().copied().fold(f64::NEG_INFINITY, f64::max))
    }

    /// RK4 steps per control period `dt` that keep `h λ_max ≤ stiffness` for the integration
    /// step `h = dt / substeps` (RK4 is stable on a decaying mode for `h λ < 2.785`).
    pub fn substeps(&self, dt: f64, stiffness: f64) -> usize {
        ((dt * self.damping_rate() / stiffness).ceil() as usize).max(1)
    }

    /// Kinetic plus potential energy, `½ q̇ᵀ M q̇ + g Σ h_i cos φ_i`.
    pub fn energy(&self, x: &[f64]) -> f64 {
        let mm = self.mass_matrix(&x[..4]);
        let qd = &x[4..8];
        let kinetic: f64 =
            (0..4).map(|i| (0..4).map(|j| qd[i] * mm[i][j] * qd[j]).sum::<f64>()).sum::<f64>() * 0.5;
        let h = self.h();
        kinetic + GRAVITY * (0..3).map(|i| h[i] * libm::cos(x[i + 1])).sum::<f64>()
    }
}

impl ThreeLinkCartPole {
    #[inline]
    fn eval<T: Real>(&self, x: &[T], u: &[T], dx: &mut [T]) {
        let p = T::splat;
        let (q, qd) = (&x[..4], &x[4..8]);
        let h = self.h();
        let t = Trig::new(&q[1..4]);
        let mm = self.mass_matrix_from(&h, &t);
        let rate = [qd[1], qd[2], qd[3]];
        let d = self.d;
        let torque = [
            p(-d[0]) * rate[0] + p(d[1]) * (rate[1] - rate[0]),
            p(-d[1]) * (rate[1] - rate[0]) + p(d[2]) * (rate[2] - rate[1]),
            p(-d[2]) * (rate[2] - rate[1]),
        ];
        let mut rhs = [p(0.0); 4];
        let centripetal = (0..3).fold(p(-0.0), |acc, i| acc + p(h[i]) * t.sin[i] * rate[i] * rate[i]);
        rhs[0] = u[0] - p(self.dc) * qd[0] + centripetal;
        for i in 0..3 {
            let mut v = torque[i] + p(GRAVITY * h[i]) * t.sin[i];
            for j in 0..3 {
                if j != i {
                    let (lo, hi) = (i.min(j), i.max(j));
                    v = v - p(self.l[lo] * h[hi]) * t.sin_diff(i, j) * rate[j] * rate[j];
                }
            }
            rhs[i + 1] = v;
        }
        // Only non-finite states make M lose definiteness; the solve then gives NaN, which
        // the episode layer reports.
        solve_spd(&mm, &mut rhs);
        dx[..4].copy_from_slice(qd);
        dx[4..8].copy_from_slice(&rhs);
    }
}

impl System for ThreeLinkCartPole {
    #[inline]
    fn state_dim(&self) -> usize {
        8
    }
    #[inline]
    fn action_dim(&self) -> usize {
        1
    }
    derivative_from_eval!();
    /// Sixteen where the build targets AVX-512, eight elsewhere. One vector's derivative is a
    /// long chain (three `sincos`, the mass matrix, its solve with a division per pivot); with
    /// AVX-512's 32 registers a second vector runs beside it while the first waits, 1.8–2.3× the
    /// steps per second of eight lanes on the rollout benchmark's task (AMD Zen 5). With
    /// AVX2's 16 registers sixteen lanes spill and run about 10% slower than eight. The same
    /// bits either way.
    fn lanes(&self) -> usize {
        if cfg!(target_feature = "avx512f") { 16 } else { crate::LANES }
    }
    fn state_names(&self) -> Vec<String> {
        names(&["x", "phi1", "phi2", "phi3", "x_dot", "phi1_dot", "phi2_dot", "phi3_dot"])
    }
    fn action_names(&self) -> Vec<String> {
        names(&["F"])
    }
}

/// Parameter ranges (paper Table 1) and the choices the paper leaves open.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThreeLinkRanges {
    /// `m_c ∈ [0.5, 1.5]`.
    pub mc: [f64; 2],
    /// `l₁ ∈ [0.3, 0.5]`, `l₂ ∈ [0.2, 0.4]`, `l₃ ∈ [0.1, 0.3]`.
    pub l: [[f64; 2]; 3],
    /// `d₁ ∈ [0.1, 0.2]`, `d₂ ∈ [0.01, 0.02]`, `d₃ ∈ [0.1, 0.2]`.
    pub d: [[f64; 2]; 3],
    /// `I_i ∈ [1e−6, 1e−4]`.
    pub i: [f64; 2],
    /// Link masses (choice, the paper gives none: 0.2, 0.15 and 0.1 kg, lighter towards the tip).
    pub m: [f64; 3],
    /// Cart damping (choice: 0.05 N s/m, the middle of the cart-pole's range).
    pub dc: f64,
    /// Control period (choice: 0.01 s; the links fall in a few tenths of a second).
    pub dt: f64,
    /// The bound on `h λ_max` that sets each task's RK4 substeps (choice: 1.5, see
    /// [`ThreeLinkCartPole::substeps`]). The paper's joint damping on light links relaxes in
    /// 0.2–2 ms (`λ_max` from 500 to 6000 s⁻¹ over the ranges), so the system is stiff: one RK4
    /// step of 10 ms is unstable, and so is a fixed 1 ms step on about 4% of the tasks.
    pub stiffness: f64,
}

impl Default for ThreeLinkRanges {
    fn default() -> Self {
        Self {
            mc: [0.5, 1.5],
            l: [[0.3, 0.5], [0.2, 0.4], [0.1, 0.3]],
            d: [[0.1, 0.2], [0.01, 0.02], [0.1, 0.2]],
            i: [1e-6, 1e-4],
            m: [0.2, 0.15, 0.1],
            dc: 0.05,
            dt: 0.01,
            stiffness: 1.5,
        }
    }
}

impl ThreeLinkRanges {
    /// Draws a task, deterministically from `seed`.
    ///
    /// Choices where the paper is silent: uniform links, `a_i = l_i/2`; the goal is the upright
    /// equilibrium at the origin; `μ_0 = (x₀, φ₀₁, φ₀₂, φ₀₃, 0, 0, 0, 0)` with `x₀ ~ U[−0.2, 0.2]`
    /// m and `φ₀ᵢ ~ U[−0.05, 0.05]` rad, `σ_0 = 0.01` for every component; the episode ends when
    /// a link passes horizontal, the cart leaves `|x| ≤ 5` m, or a speed exceeds 30.
    ///
    /// # Errors
    /// As [`ThreeLinkRanges::check`].
    pub fn sample(&self, seed: u64) -> crate::Result<Task<ThreeLinkCartPole>> {
        self.check()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mc = rng.random_range(self.mc[0]..=self.mc[1]);
        let l = self.l.map(|r| rng.random_range(r[0]..=r[1]));
        let d = self.d.map(|r| rng.random_range(r[0]..=r[1]));
        let i = [(); 3].map(|()| rng.random_range(self.i[0]..=self.i[1]));
        let x0 = rng.random_range(-0.2..=0.2);
        let phi0 = [(); 3].map(|()| rng.random_range(-0.05..=0.05));
        let half = std::f64::consts::FRAC_PI_2;
        let system = ThreeLinkCartPole { mc, dc: self.dc, m: self.m, l, a: l.map(|v| v / 2.0), i, d };
        Ok(Task {
            system,
            dt: self.dt,
            substeps: system.substeps(self.dt, self.stiffness),
            goal: vec![0.0; 8],
            initial_mean: vec![x0, phi0[0], phi0[1], phi0[2], 0.0, 0.0, 0.0, 0.0],
            initial_std: vec![0.01; 8],
            bounds: vec![5.0, half, half, half, 30.0, 30.0, 30.0, 30.0],
            reward: crate::task::NegativeDistance,
        })
    }

    /// Checks the ranges: cart mass, lengths, inertias and link masses `> 0`, damping `≥ 0`,
    /// each finite with `low ≤ high`; `stiffness` in `(0, 2.785)`, RK4's stability interval;
    /// and `0 < dt ≤` [`ThreeLinkRanges::MAX_DT`] (the stiff links need up to
    /// `dt · 6000 s⁻¹ / stiffness` RK4 substeps per step).
    ///
    /// # Errors
    /// The first range or parameter that fails, by name.
    pub fn check(&self) -> crate::Result<()> {
        use crate::error::{Error, Sign, parameter, range, time_step};
        range("mc", self.mc, Sign::Positive)?;
        for (j, r) in self.l.iter().enumerate() {
            range(&format!("l[{j}]"), *r, Sign::Positive)?;
        }
        for (j, r) in self.d.iter().enumerate() {
            range(&format!("d[{j}]"), *r, Sign::NonNegative)?;
        }
        range("i", self.i, Sign::Positive)?;
        for (j, m) in self.m.iter().enumerate() {
            parameter(&format!("m[{j}]"), *m, Sign::Positive)?;
        }
        parameter("dc", self.dc, Sign::NonNegative)?;
        if !(self.stiffness > 0.0 && self.stiffness < 2.785) {
            return Err(Error::InvalidParameter {
                key: "stiffness".into(),
                value: self.stiffness,
                why: "must lie in (0, 2.785), RK4's stability interval",
            });
        }
        time_step(self.dt, Self::MAX_DT)
    }

    /// The longest control period accepted, s (the paper's systems use 0.01).
    pub const MAX_DT: f64 = 0.05;
}
