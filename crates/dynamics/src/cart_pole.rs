//! CP: the cart-pole with cart damping, balanced upright.
//!
//! With `θ` measured from upright, `l` from the pivot to the pole's centre of mass and `I` the
//! pole's inertia about its centre of mass (SPEC.md §4):
//!
//! ```text
//! (m_c + m_p) ẍ + m_p l cosθ θ̈ − m_p l sinθ θ̇² = F − d ẋ
//! m_p l cosθ ẍ + (I + m_p l²) θ̈ − m_p g l sinθ = 0
//! ```

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::GRAVITY;
use crate::lanes::Real;
use crate::system::{System, derivative_from_eval, names};
use crate::task::Task;

/// Parameters (SPEC.md §4 names).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CartPole {
    /// Cart mass, kg.
    pub mc: f64,
    /// Pole mass, kg.
    pub mp: f64,
    /// Pivot to the pole's centre of mass, m.
    pub l: f64,
    /// Pole inertia about its centre of mass, kg m².
    pub i: f64,
    /// Cart damping, N s/m.
    pub d: f64,
}

impl CartPole {
    /// Kinetic plus potential energy, `½ q̇ᵀ M q̇ + m_p g l cosθ` (for the energy tests).
    pub fn energy(&self, x: &[f64]) -> f64 {
        let (c, xd, td) = (libm::cos(x[2]), x[1], x[3]);
        let kinetic = 0.5 * (self.mc + self.mp) * xd * xd
            + self.mp * self.l * c * xd * td
            + 0.5 * (self.i + self.mp * self.l * self.l) * td * td;
        kinetic + self.mp * GRAVITY * self.l * c
    }
}

impl CartPole {
    // Inlined into each RK4 stage, the stage values stay in registers: measured 2% more rollout
    // steps per second than with a call per stage (`rollouts/single/cp`).
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn eval<T: Real>(&self, x: &[T], u: &[T], dx: &mut [T]) {
        let p = T::splat;
        let (xd, th, thd) = (x[1], x[2], x[3]);
        let (s, c) = th.sincos();
        let ml = self.mp * self.l;
        // The 2 × 2 mass matrix, solved by Cramer's rule (its determinant is positive).
        let m11 = p(self.mc + self.mp);
        let m12 = p(ml) * c;
        let m22 = p(self.i + ml * self.l);
        let r1 = u[0] - p(self.d) * xd + p(ml) * s * thd * thd;
        let r2 = p(ml * GRAVITY) * s;
        let inv_det = p(1.0) / (m11 * m22 - m12 * m12);
        dx[0] = xd;
        dx[1] = (m22 * r1 - m12 * r2) * inv_det;
        dx[2] = thd;
        dx[3] = (m11 * r2 - m12 * r1) * inv_det;
    }
}

impl System for CartPole {
    #[inline]
    fn state_dim(&self) -> usize {
        4
    }
    #[inline]
    fn action_dim(&self) -> usize {
        1
    }
    derivative_from_eval!();
    fn state_names(&self) -> Vec<String> {
        names(&["x", "x_dot", "theta", "theta_dot"])
    }
    fn action_names(&self) -> Vec<String> {
        names(&["F"])
    }
}

/// Parameter ranges (paper Table 1) and the choices the paper leaves open.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CartPoleRanges {
    /// `m_c ∈ [0.5, 1.5]`.
    pub mc: [f64; 2],
    /// `m_p ∈ [0.1, 0.2]`.
    pub mp: [f64; 2],
    /// `l ∈ [0.2, 0.8]`.
    pub l: [f64; 2],
    /// `d ∈ [0.01, 0.09]`.
    pub d: [f64; 2],
    /// Time step (choice: 0.02 s; 150 steps span 3 s).
    pub dt: f64,
}

impl Default for CartPoleRanges {
    fn default() -> Self {
        Self { mc: [0.5, 1.5], mp: [0.1, 0.2], l: [0.2, 0.8], d: [0.01, 0.09], dt: 0.02 }
    }
}

impl CartPoleRanges {
    /// Draws a task, deterministically from `seed`.
    ///
    /// Choices where the paper is silent: the pole is a uniform rod, `I = m_p l²/3`; the goal
    /// is the upright equilibrium at the origin; `μ_0 = (x₀, 0, θ₀, 0)` with `x₀ ~ U[−0.5, 0.5]`
    /// m and `θ₀ ~ U[−0.2, 0.2]` rad, `σ_0 = (0.05, 0.05, 0.02, 0.02)`; the episode ends when
    /// the pole passes horizontal (`|θ| > π/2`), the cart leaves `|x| ≤ 5` m, or a speed exceeds
    /// 20 (m/s or rad/s).
    ///
    /// # Errors
    /// As [`CartPoleRanges::check`].
    pub fn sample(&self, seed: u64) -> crate::Result<Task<CartPole>> {
        self.check()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mc = rng.random_range(self.mc[0]..=self.mc[1]);
        let mp = rng.random_range(self.mp[0]..=self.mp[1]);
        let l = rng.random_range(self.l[0]..=self.l[1]);
        let d = rng.random_range(self.d[0]..=self.d[1]);
        let x0 = rng.random_range(-0.5..=0.5);
        let th0 = rng.random_range(-0.2..=0.2);
        Ok(Task {
            system: CartPole { mc, mp, l, i: mp * l * l / 3.0, d },
            dt: self.dt,
            substeps: 1,
            goal: vec![0.0; 4],
            initial_mean: vec![x0, 0.0, th0, 0.0],
            initial_std: vec![0.05, 0.05, 0.02, 0.02],
            bounds: vec![5.0, 20.0, std::f64::consts::FRAC_PI_2, 20.0],
            reward: crate::task::NegativeDistance,
        })
    }

    /// Checks the ranges: masses and length `> 0`, damping `≥ 0`, each finite with
    /// `low ≤ high`, and `0 < dt ≤` [`MAX_DT`](crate::MAX_DT).
    ///
    /// # Errors
    /// The first range or parameter that fails, by name.
    pub fn check(&self) -> crate::Result<()> {
        use crate::error::{Sign, range, time_step};
        range("mc", self.mc, Sign::Positive)?;
        range("mp", self.mp, Sign::Positive)?;
        range("l", self.l, Sign::Positive)?;
        range("d", self.d, Sign::NonNegative)?;
        time_step(self.dt, crate::MAX_DT)
    }
}
