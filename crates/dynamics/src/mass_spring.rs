//! SM: the mass-spring-damper `m p̈ = F − k p − d ṗ`, driven to a goal `⟨i, 0⟩`.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::lanes::Real;
use crate::system::{System, derivative_from_eval, names};
use crate::task::Task;

/// Parameters (SPEC.md §4 names): spring `k` (N/m), damping `d` (N s/m), mass `m` (kg). The
/// goal `⟨i, 0⟩`, drawn with them, is the task's ([`Task::goal`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MassSpringDamper {
    /// Spring constant, N/m.
    pub k: f64,
    /// Damping constant, N s/m.
    pub d: f64,
    /// Mass, kg.
    pub m: f64,
}

impl MassSpringDamper {
    #[allow(clippy::inline_always)] // inlined into each RK4 stage
    #[inline(always)]
    fn eval<T: Real>(&self, x: &[T], u: &[T], dx: &mut [T]) {
        let p = T::splat;
        dx[0] = x[1];
        dx[1] = (u[0] - p(self.k) * x[0] - p(self.d) * x[1]) / p(self.m);
    }
}

impl System for MassSpringDamper {
    #[inline]
    fn state_dim(&self) -> usize {
        2
    }
    #[inline]
    fn action_dim(&self) -> usize {
        1
    }
    derivative_from_eval!();
    fn state_names(&self) -> Vec<String> {
        names(&["p", "p_dot"])
    }
    fn action_names(&self) -> Vec<String> {
        names(&["F"])
    }
}

/// Parameter ranges (paper Table 1) and the choices the paper leaves open.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MassSpringRanges {
    /// `k ∈ [1, 10]`.
    pub k: [f64; 2],
    /// `d ∈ [0.01, 0.2]`.
    pub d: [f64; 2],
    /// `m ∈ [0.5, 5]`.
    pub m: [f64; 2],
    /// Goal positions `i ∈ {0, …, max_goal}` (paper: 5).
    pub max_goal: u32,
    /// Time step (choice: 0.05 s, so 150 steps span 7.5 s, a few periods of the slowest task).
    pub dt: f64,
}

impl Default for MassSpringRanges {
    fn default() -> Self {
        Self { k: [1.0, 10.0], d: [0.01, 0.2], m: [0.5, 5.0], max_goal: 5, dt: 0.05 }
    }
}

impl MassSpringRanges {
    /// Draws a task from the ranges, deterministically from `seed`.
    ///
    /// Choices where the paper is silent: the mass starts near rest at a task-specific
    /// position, `μ_0 = (p₀, 0)` with `p₀ ~ U[−1, 1]`, `σ_0 = (0.1, 0.1)`; the episode ends if
    /// `|p − i| > 20` m or `|ṗ| > 50` m/s.
    ///
    /// # Errors
    /// [`Error::InvalidRange`](crate::Error) or [`Error::InvalidParameter`](crate::Error) for
    /// ranges that are not finite, reversed, or unphysical (see [`MassSpringRanges::check`]).
    pub fn sample(&self, seed: u64) -> crate::Result<Task<MassSpringDamper>> {
        self.check()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let k = rng.random_range(self.k[0]..=self.k[1]);
        let d = rng.random_range(self.d[0]..=self.d[1]);
        let m = rng.random_range(self.m[0]..=self.m[1]);
        let goal = [f64::from(rng.random_range(0..=self.max_goal)), 0.0];
        let p0 = rng.random_range(-1.0..=1.0);
        Ok(Task {
            system: MassSpringDamper { k, d, m },
            dt: self.dt,
            substeps: 1,
            goal: goal.to_vec(),
            initial_mean: vec![p0, 0.0],
            initial_std: vec![0.1, 0.1],
            bounds: vec![20.0, 50.0],
            reward: crate::task::NegativeDistance,
        })
    }

    /// Checks the ranges: `k > 0`, `d ≥ 0`, `m > 0`, each finite with `low ≤ high`, and
    /// `0 < dt ≤` [`MAX_DT`](crate::MAX_DT).
    ///
    /// # Errors
    /// The first range or parameter that fails, by name.
    pub fn check(&self) -> crate::Result<()> {
        use crate::error::{Sign, range, time_step};
        range("k", self.k, Sign::Positive)?;
        range("d", self.d, Sign::NonNegative)?;
        range("m", self.m, Sign::Positive)?;
        time_step(self.dt, crate::MAX_DT)
    }
}
