//! The quadrotor's attitude dynamics (Bouabdallah 2007), with the four rotor speeds as actions.
//!
//! State `(φ, θ, ψ, φ̇, θ̇, ψ̇)`; actions `w_i`, the rotor speeds' deviations from hover,
//! `ω_i = ω_h + w_i` with `ω_h = sqrt(m g / (4b))` (SPEC.md §4):
//!
//! ```text
//! φ̈ = a₁ θ̇ψ̇ + a₂ θ̇ Ω_r + (l/I_xx) U₂,   θ̈ = a₃ φ̇ψ̇ − a₄ φ̇ Ω_r + (l/I_yy) U₃,   ψ̈ = a₅ φ̇θ̇ + U₄/I_zz,
//! a₁ = (I_yy − I_zz)/I_xx, a₂ = J_r/I_xx, a₃ = (I_zz − I_xx)/I_yy, a₄ = J_r/I_yy, a₅ = (I_xx − I_yy)/I_zz,
//! U₂ = b(ω₄² − ω₂²), U₃ = b(ω₃² − ω₁²), U₄ = d(ω₂² + ω₄² − ω₁² − ω₃²), Ω_r = ω₂ + ω₄ − ω₁ − ω₃.
//! ```

use faer::Mat;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::GRAVITY;
use crate::lanes::Real;
use crate::system::{System, derivative_from_eval, names};
use crate::task::Task;

/// Parameters (SPEC.md §4 names; OS4 defaults for those the paper does not vary).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Quadrotor {
    /// Mass, kg.
    pub m: f64,
    /// Arm length, m.
    pub l: f64,
    /// Inertia about the body x axis, kg m².
    pub ixx: f64,
    /// Inertia about the body y axis, kg m².
    pub iyy: f64,
    /// Inertia about the body z axis, kg m².
    pub izz: f64,
    /// Rotor inertia, kg m².
    pub jr: f64,
    /// Thrust factor, N s².
    pub b: f64,
    /// Drag factor, N m s².
    pub d: f64,
}

impl Quadrotor {
    /// The rotor speed at which the four rotors' thrust `b Σ ω²` carries the weight `m g`.
    pub fn hover_speed(&self) -> f64 {
        (self.m * GRAVITY / (4.0 * self.b)).sqrt()
    }

    /// The analytic linearization `(A, B)` about hover (`x = 0`, `w = 0`): the gyroscopic
    /// terms are products of rates and vanish to first order, leaving a double integrator per
    /// axis driven by the rotors' differential thrust and drag.
    pub fn hover_linearization(&self) -> (Mat<f64>, Mat<f64>) {
        let wh = self.hover_speed();
        let mut a = Mat::zeros(6, 6);
        for i in 0..3 {
            a[(i, i + 3)] = 1.0;
        }
        let mut b = Mat::zeros(6, 4);
        let roll = 2.0 * self.l * self.b * wh / self.ixx;
        let pitch = 2.0 * self.l * self.b * wh / self.iyy;
        let yaw = 2.0 * self.d * wh / self.izz;
        b[(3, 1)] = -roll;
        b[(3, 3)] = roll;
        b[(4, 0)] = -pitch;
        b[(4, 2)] = pitch;
        b[(5, 0)] = -yaw;
        b[(5, 1)] = yaw;
        b[(5, 2)] = -yaw;
        b[(5, 3)] = yaw;
        (a, b)
    }
}

impl Quadrotor {
    #[allow(clippy::inline_always)] // inlined into each RK4 stage
    #[inline(always)]
    fn eval<T: Real>(&self, x: &[T], u: &[T], dx: &mut [T]) {
        let p = T::splat;
        let wh = p(self.hover_speed());
        let w = [wh + u[0], wh + u[1], wh + u[2], wh + u[3]];
        let sq = [w[0] * w[0], w[1] * w[1], w[2] * w[2], w[3] * w[3]];
        let u2 = p(self.b) * (sq[3] - sq[1]);
        let u3 = p(self.b) * (sq[2] - sq[0]);
        let u4 = p(self.d) * (sq[1] + sq[3] - sq[0] - sq[2]);
        let omega_r = w[1] + w[3] - w[0] - w[2];
        let (pd, td, yd) = (x[3], x[4], x[5]);
        let a1 = p((self.iyy - self.izz) / self.ixx);
        let a2 = p(self.jr / self.ixx);
        let a3 = p((self.izz - self.ixx) / self.iyy);
        let a4 = p(self.jr / self.iyy);
        let a5 = p((self.ixx - self.iyy) / self.izz);
        dx[0] = pd;
        dx[1] = td;
        dx[2] = yd;
        dx[3] = a1 * td * yd + a2 * td * omega_r + p(self.l / self.ixx) * u2;
        dx[4] = a3 * pd * yd - a4 * pd * omega_r + p(self.l / self.iyy) * u3;
        dx[5] = a5 * pd * td + u4 / p(self.izz);
    }
}

impl System for Quadrotor {
    #[inline]
    fn state_dim(&self) -> usize {
        6
    }
    #[inline]
    fn action_dim(&self) -> usize {
        4
    }
    derivative_from_eval!();
    fn state_names(&self) -> Vec<String> {
        names(&["phi", "theta", "psi", "phi_dot", "theta_dot", "psi_dot"])
    }
    fn action_names(&self) -> Vec<String> {
        names(&["w1", "w2", "w3", "w4"])
    }
}

/// Parameter ranges (paper Sec. 7.2) and the choices the paper leaves open.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QuadrotorRanges {
    /// `I_xx ∈ [4.5e−3, 6.5e−3]`.
    pub ixx: [f64; 2],
    /// `I_yy ∈ [4.2e−3, 5.2e−3]`.
    pub iyy: [f64; 2],
    /// `I_zz ∈ [1.5e−2, 2.1e−2]`.
    pub izz: [f64; 2],
    /// `l ∈ [0.27, 0.30]`.
    pub l: [f64; 2],
    /// Mass (OS4: 0.65 kg).
    pub m: f64,
    /// Thrust factor (OS4: 3.13e−5 N s²).
    pub b: f64,
    /// Drag factor (OS4: 7.5e−7 N m s²).
    pub d: f64,
    /// Rotor inertia (OS4: 6e−5 kg m²).
    pub jr: f64,
    /// Time step (choice: 0.01 s).
    pub dt: f64,
}

impl Default for QuadrotorRanges {
    fn default() -> Self {
        Self {
            ixx: [4.5e-3, 6.5e-3],
            iyy: [4.2e-3, 5.2e-3],
            izz: [1.5e-2, 2.1e-2],
            l: [0.27, 0.30],
            m: 0.65,
            b: 3.13e-5,
            d: 7.5e-7,
            jr: 6e-5,
            dt: 0.01,
        }
    }
}

impl QuadrotorRanges {
    /// Draws a task, deterministically from `seed`.
    ///
    /// Choices where the paper is silent: the goal is level hover, `g = 0`; the attitude starts
    /// off level, `μ_0 = (φ₀, θ₀, ψ₀, 0, 0, 0)` with each angle `~ U[−0.2, 0.2]` rad,
    /// `σ_0 = 0.02` for every component; the episode ends when roll or pitch passes `π/2`, yaw
    /// passes `π`, or a rate exceeds 20 rad/s.
    ///
    /// # Errors
    /// As [`QuadrotorRanges::check`].
    pub fn sample(&self, seed: u64) -> crate::Result<Task<Quadrotor>> {
        self.check()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let ixx = rng.random_range(self.ixx[0]..=self.ixx[1]);
        let iyy = rng.random_range(self.iyy[0]..=self.iyy[1]);
        let izz = rng.random_range(self.izz[0]..=self.izz[1]);
        let l = rng.random_range(self.l[0]..=self.l[1]);
        let angles = [(); 3].map(|()| rng.random_range(-0.2..=0.2));
        let half = std::f64::consts::FRAC_PI_2;
        Ok(Task {
            system: Quadrotor { m: self.m, l, ixx, iyy, izz, jr: self.jr, b: self.b, d: self.d },
            dt: self.dt,
            substeps: 1,
            goal: vec![0.0; 6],
            initial_mean: vec![angles[0], angles[1], angles[2], 0.0, 0.0, 0.0],
            initial_std: vec![0.02; 6],
            bounds: vec![half, half, std::f64::consts::PI, 20.0, 20.0, 20.0],
            reward: crate::task::NegativeDistance,
        })
    }

    /// Checks the ranges: inertias, arm length, mass and thrust factor `> 0` (a zero thrust
    /// factor leaves the rotors without effect and the hover undefined), drag factor and rotor
    /// inertia `≥ 0`, each finite with `low ≤ high`, and `0 < dt ≤` [`MAX_DT`](crate::MAX_DT).
    ///
    /// # Errors
    /// The first range or parameter that fails, by name.
    pub fn check(&self) -> crate::Result<()> {
        use crate::error::{Sign, parameter, range, time_step};
        range("ixx", self.ixx, Sign::Positive)?;
        range("iyy", self.iyy, Sign::Positive)?;
        range("izz", self.izz, Sign::Positive)?;
        range("l", self.l, Sign::Positive)?;
        parameter("m", self.m, Sign::Positive)?;
        parameter("b", self.b, Sign::Positive)?;
        parameter("d", self.d, Sign::NonNegative)?;
        parameter("jr", self.jr, Sign::NonNegative)?;
        time_step(self.dt, crate::MAX_DT)
    }
}
