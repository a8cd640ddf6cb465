//! `lq`: a planted family of discrete-time linear-quadratic tasks, where PG-ELLA's transfer must
//! appear (SPEC.md §4, "The planted LQ family").
//!
//! Task `t` is `x⁺ = A_t x + u + w`, `w ~ N(0, w² I)`, with reward `−‖x⁺‖²` and `x₀ ~ N(0, s0² I)`
//! (no bounds). Each `A_t = Σ_{j < k*} c_j(t) U_j` lies in a span of `k*` matrices `U_j` fixed per
//! run seed (orthonormal in the Frobenius inner product), scaled so that `‖A_t‖_F ≤ 0.9`, hence a
//! spectral radius of at most 0.9. With `B = I` and a state-only cost, the deadbeat gain
//! `K = −A_t` is optimal at every horizon (it makes `E‖x⁺‖²` its least, `‖ε‖² + ‖w‖²`, at every
//! step), so every task's optimum `θ*(t)` is known, and the optima share a subspace of dimension
//! `k*` of the `d = p(p + 1)` policy parameters. The expected average reward of any linear-Gaussian
//! policy has a closed form ([`LqTask::expected_average_reward`]).

use faer::Mat;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::error::Error;
use crate::task::{Environment, StepOutcome, TaskScratch, Termination};

/// The reward every step after a trajectory has left earns: `lq` has no bounds, so only a
/// non-finite state ends a trajectory early (a policy far outside the stable set); it then earns
/// this, the floor of the quadratic cost's scale here.
pub const LQ_WORST_REWARD: f64 = -1e12;

/// The largest `p` the family accepts (`d = p(p + 1)` parameters).
pub const LQ_MAX_P: usize = 16;

/// The `lq` domain's ranges: the family's size and noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LqRanges {
    /// The state (and action) dimension `p`.
    pub p: usize,
    /// The planted rank `k*`, from 1 to `p²` (`p²`: every `A_t` in general position, the
    /// full-rank negative control).
    pub rank: usize,
    /// The range of `‖A_t‖_F`, within `(0, 0.9]`.
    pub radius: [f64; 2],
    /// The standard deviation `w` of the process noise (`W = w² I`).
    pub w: f64,
    /// The standard deviation `s0` of the initial state (`S₀ = s0² I`).
    pub s0: f64,
}

impl Default for LqRanges {
    fn default() -> Self {
        Self { p: 4, rank: 2, radius: [0.5, 0.9], w: 0.3, s0: 1.0 }
    }
}

/// The planted span of one run seed: `k*` matrices `U_j` (`p × p`), orthonormal in the
/// Frobenius inner product.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LqFamily {
    /// `U_j` by rows: `u[j][row][col]`.
    pub u: Vec<Vec<Vec<f64>>>,
}

impl LqRanges {
    /// Checks the ranges: `1 ≤ p ≤` [`LQ_MAX_P`], `1 ≤ rank ≤ p²`, `0 < radius ≤ 0.9` and
    /// ordered, `w ≥ 0` and `s0 ≥ 0` finite.
    ///
    /// # Errors
    /// The first field that fails, by name.
    pub fn check(&self) -> crate::Result<()> {
        use crate::error::{Sign, parameter};
        let bad = |key: &str, value: f64, why| Err(Error::InvalidParameter { key: key.into(), value, why });
        if self.p == 0 || self.p > LQ_MAX_P {
            return bad("p", self.p as f64, "must be from 1 to 16");
        }
        if self.rank == 0 || self.rank > self.p * self.p {
            return bad("rank", self.rank as f64, "must be from 1 to p² (the planted rank k*)");
        }
        let [low, high] = self.radius;
        if !(low.is_finite() && high.is_finite() && 0.0 < low && low <= high && high <= 0.9) {
            return Err(Error::InvalidRange {
                key: "radius".into(),
                low,
                high,
                why: "must satisfy 0 < low ≤ high ≤ 0.9 (‖A‖_F, which bounds the spectral radius)",
            });
        }
        parameter("w", self.w, Sign::NonNegative)?;
        parameter("s0", self.s0, Sign::NonNegative)
    }

    /// The planted span of run seed `run_seed`: Gram–Schmidt of `rank` standard normal `p × p`
    /// matrices (as `p²`-vectors), from a ChaCha8 stream of `run_seed`.
    ///
    /// # Errors
    /// As [`LqRanges::check`].
    pub fn family(&self, run_seed: u64) -> crate::Result<LqFamily> {
        self.check()?;
        let p2 = self.p * self.p;
        let mut rng = ChaCha8Rng::seed_from_u64(run_seed ^ 0x4c51_4641_4d49_4c59); // "LQFAMILY"
        let mut basis: Vec<Vec<f64>> = Vec::with_capacity(self.rank);
        while basis.len() < self.rank {
            let mut v: Vec<f64> = (0..p2).map(|_| StandardNormal.sample(&mut rng)).collect();
            for b in &basis {
                let along: f64 = v.iter().zip(b).map(|(x, y)| x * y).sum();
                v.iter_mut().zip(b).for_each(|(x, y)| *x -= along * y);
            }
            let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            if norm > 1e-8 {
                basis.push(v.into_iter().map(|x| x / norm).collect());
            }
        }
        let u = basis
            .iter()
            .map(|v| (0..self.p).map(|i| v[i * self.p..(i + 1) * self.p].to_vec()).collect())
            .collect();
        Ok(LqFamily { u })
    }

    /// Task `seed` of the span `family`: `A = r · Σ_j c_j U_j / ‖Σ_j c_j U_j‖_F` with
    /// `c ~ N(0, I)` and `r` uniform in `radius`.
    ///
    /// # Errors
    /// As [`LqRanges::check`], and for a family of another `p` or rank.
    pub fn sample_in(&self, family: &LqFamily, seed: u64) -> crate::Result<LqTask> {
        self.check()?;
        let p = self.p;
        if family.u.len() != self.rank || family.u.iter().any(|u| u.len() != p) {
            return Err(Error::InvalidParameter {
                key: "family".into(),
                value: family.u.len() as f64,
                why: "does not have the ranges' rank and p",
            });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let c: Vec<f64> = (0..self.rank).map(|_| StandardNormal.sample(&mut rng)).collect();
        let r = rng.random_range(self.radius[0]..=self.radius[1]);
        let mut a = vec![vec![0.0; p]; p];
        for (cj, u) in c.iter().zip(&family.u) {
            for i in 0..p {
                for k in 0..p {
                    a[i][k] += cj * u[i][k];
                }
            }
        }
        let norm = a.iter().flatten().map(|x| x * x).sum::<f64>().sqrt();
        let scale = if norm > 0.0 { r / norm } else { 0.0 };
        a.iter_mut().flatten().for_each(|x| *x *= scale);
        Ok(LqTask::new(LqSystem { a, w: self.w, s0: self.s0 }))
    }
}

/// One task's parameters: `A` (by rows) and the noise scales.
#[derive(Debug, Clone, PartialEq)]
pub struct LqSystem {
    /// `A_t`, `p × p`, by rows.
    pub a: Vec<Vec<f64>>,
    /// Process-noise standard deviation (`W = w² I`).
    pub w: f64,
    /// Initial-state standard deviation (`S₀ = s0² I`).
    pub s0: f64,
}

impl Serialize for LqSystem {
    /// `A`, `W` and `S0` as `p × p` matrices by rows, and `theta_star`, the optimal parameters
    /// `−A` in the policy layout of features `[x, 1]` (`θ[j·(p+1) + i] = −A[j][i]`, bias 0):
    /// enough to recompute [`LqTask::expected_average_reward`] of any reported `θ`.
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        #[allow(non_snake_case)]
        struct Shown<'a> {
            A: &'a [Vec<f64>],
            W: Vec<Vec<f64>>,
            S0: Vec<Vec<f64>>,
            theta_star: Vec<f64>,
        }
        let p = self.a.len();
        let diagonal =
            |v: f64| (0..p).map(|i| (0..p).map(|j| if i == j { v } else { 0.0 }).collect()).collect();
        Shown {
            A: &self.a,
            W: diagonal(self.w * self.w),
            S0: diagonal(self.s0 * self.s0),
            theta_star: self.theta_star(),
        }
        .serialize(serializer)
    }
}

impl LqSystem {
    /// `x0, x1, …`.
    pub fn state_names(&self) -> Vec<String> {
        (0..self.a.len()).map(|i| format!("x{i}")).collect()
    }
    /// `u0, u1, …`.
    pub fn action_names(&self) -> Vec<String> {
        (0..self.a.len()).map(|i| format!("u{i}")).collect()
    }

    /// The optimal parameters `−A` in the layout of features `[x − g, 1]` (goal 0), column-major
    /// `vec(Θ)`: action `j`'s weights `θ[j(p+1) .. (j+1)(p+1)]` are row `j` of `−A`, then a zero
    /// bias.
    pub fn theta_star(&self) -> Vec<f64> {
        self.a.iter().flat_map(|row| row.iter().map(|x| -x).chain(std::iter::once(0.0))).collect()
    }
}

/// A task of the `lq` domain, with the fields and methods of [`crate::Task`] that a task of any
/// domain has (`dt` 1, one substep, goal and initial mean 0, infinite bounds).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LqTask {
    /// The parameters.
    pub system: LqSystem,
    /// The time step: 1 (a discrete-time system).
    pub dt: f64,
    /// 1.
    pub substeps: usize,
    /// The origin.
    pub goal: Vec<f64>,
    /// The origin.
    pub initial_mean: Vec<f64>,
    /// Infinite: a trajectory never leaves.
    pub bounds: Vec<f64>,
}

impl LqTask {
    /// The task of `system`.
    pub fn new(system: LqSystem) -> Self {
        let p = system.a.len();
        Self {
            system,
            dt: 1.0,
            substeps: 1,
            goal: vec![0.0; p],
            initial_mean: vec![0.0; p],
            bounds: vec![f64::INFINITY; p],
        }
    }

    /// `R(x) = −‖x‖²` of the state a step reaches.
    pub fn reward(&self, x: &[f64]) -> f64 {
        -x.iter().map(|v| v * v).sum::<f64>()
    }

    /// The closed-form expected average reward per step of the policy `u = K x + b + ε`,
    /// `ε ~ N(0, diag(σ²))` (`K` `p × p` by rows, `gain[j][i]`), over `horizon` steps: with
    /// `μ₀ = 0`, `Σ₀ = S₀`, `μ_{h+1} = (A + K) μ_h + b` and
    /// `Σ_{h+1} = (A + K) Σ_h (A + K)ᵀ + diag(σ²) + W`, it is
    /// `J = −(1/H) Σ_{h=1..H} (tr Σ_h + ‖μ_h‖²)` (SPEC.md §4).
    pub fn expected_average_reward(
        &self,
        gain: &[Vec<f64>],
        bias: &[f64],
        sigma: &[f64],
        horizon: usize,
    ) -> f64 {
        let p = self.system.a.len();
        let closed = Mat::from_fn(p, p, |i, k| self.system.a[i][k] + gain[i][k]);
        let mut mean = Mat::<f64>::zeros(p, 1);
        let mut cov = Mat::from_fn(p, p, |i, j| if i == j { self.system.s0 * self.system.s0 } else { 0.0 });
        let noise = Mat::from_fn(p, p, |i, j| {
            if i == j { sigma[i] * sigma[i] + self.system.w * self.system.w } else { 0.0 }
        });
        let b = Mat::from_fn(p, 1, |i, _| bias[i]);
        let mut total = 0.0;
        for _ in 0..horizon {
            mean = &closed * &mean + &b;
            cov = &closed * &cov * closed.transpose() + &noise;
            let trace: f64 = (0..p).map(|i| cov[(i, i)]).sum();
            let square: f64 = (0..p).map(|i| mean[(i, 0)] * mean[(i, 0)]).sum();
            total += trace + square;
        }
        -total / horizon as f64
    }

    /// [`LqTask::expected_average_reward`] of parameters `theta` in the layout of features
    /// `[x − g, 1]` (column-major `vec(Θ)`: action `j`'s weights `θ[j(p+1)..(j+1)(p+1)]`, the
    /// last the bias).
    ///
    /// # Panics
    /// If `theta` does not have `p(p + 1)` entries or `sigma` `p`.
    pub fn expected_average_reward_of(&self, theta: &[f64], sigma: &[f64], horizon: usize) -> f64 {
        let p = self.system.a.len();
        assert!(theta.len() == p * (p + 1) && sigma.len() == p, "θ needs p(p + 1) entries and σ p");
        let gain: Vec<Vec<f64>> = (0..p).map(|j| theta[j * (p + 1)..j * (p + 1) + p].to_vec()).collect();
        let bias: Vec<f64> = (0..p).map(|j| theta[j * (p + 1) + p]).collect();
        self.expected_average_reward(&gain, &bias, sigma, horizon)
    }

    /// One step with process noise `w · xi` (`xi` standard normal, `p` of them).
    fn advance(&self, x: &mut [f64], a: &[f64], xi: &[f64]) -> StepOutcome {
        let p = x.len();
        let mut next = [0.0; LQ_MAX_P];
        for (i, row) in self.system.a.iter().enumerate() {
            let ax: f64 = row.iter().zip(x.iter()).map(|(r, v)| r * v).sum();
            next[i] = ax + a[i] + self.system.w * xi[i];
        }
        let next = &next[..p];
        if next.iter().any(|v| !v.is_finite()) {
            return StepOutcome { reward: LQ_WORST_REWARD, terminated: Some(Termination::NonFinite) };
        }
        let reward = self.reward(next);
        if !reward.is_finite() {
            return StepOutcome { reward: LQ_WORST_REWARD, terminated: Some(Termination::NonFinite) };
        }
        x.copy_from_slice(next);
        StepOutcome { reward: reward.max(LQ_WORST_REWARD), terminated: None }
    }
}

impl Environment for LqTask {
    type Scratch = TaskScratch;

    fn scratch(&self) -> TaskScratch {
        TaskScratch::new(self.state_dim())
    }
    fn state_dim(&self) -> usize {
        self.system.a.len()
    }
    fn action_dim(&self) -> usize {
        self.system.a.len()
    }
    fn goal(&self) -> &[f64] {
        &self.goal
    }
    fn reset(&self, standard_normal: &[f64], x: &mut [f64]) {
        for (v, z) in x.iter_mut().zip(standard_normal) {
            *v = self.system.s0 * z;
        }
    }
    /// A step without process noise (as if `w = 0` for this step); rollouts call
    /// [`Environment::step_disturbed`].
    fn step(&self, x: &mut [f64], a: &[f64], _scratch: &mut TaskScratch) -> StepOutcome {
        self.advance(x, a, &[0.0; LQ_MAX_P][..x.len()])
    }
    fn disturbance_dim(&self) -> usize {
        self.system.a.len()
    }
    fn step_disturbed(
        &self,
        x: &mut [f64],
        a: &[f64],
        xi: &[f64],
        _scratch: &mut TaskScratch,
    ) -> StepOutcome {
        self.advance(x, a, xi)
    }
    fn worst_reward(&self) -> f64 {
        LQ_WORST_REWARD
    }
}
