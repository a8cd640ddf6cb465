//! Episodes: a system with a goal, an initial-state distribution, a time step and bounds.

use serde::Serialize;

use crate::system::{Rk4, System};

/// Why a trajectory ended before its horizon.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Termination {
    /// The integration produced a NaN or an infinity.
    NonFinite,
    /// `|x_i − g_i|` exceeded the domain's bound for component `component`.
    OutOfBounds {
        /// The state component.
        component: usize,
    },
}

/// What one step of an episode produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    /// The reward of the step, `r_{h+1} = R(x_h, a_h)`; always finite.
    pub reward: f64,
    /// `Some` if the step left the domain; the state was then left at `x_h`.
    pub terminated: Option<Termination>,
}

/// An environment the policy-gradient crate can roll out on: any type implementing this trait
/// works, not only the systems of this crate. It holds no mutable state; the caller owns the
/// state vector and the integrator scratch, so one environment serves many threads.
pub trait Environment: Send + Sync {
    /// Dimension of the state.
    fn state_dim(&self) -> usize;
    /// Dimension of the action.
    fn action_dim(&self) -> usize;
    /// The goal state `g` (policy features are `x − g`).
    fn goal(&self) -> &[f64];
    /// Draws `x_0 = μ_0 + S_0^{1/2} ξ` given standard normal `ξ` (one per state component).
    fn reset(&self, standard_normal: &[f64], x: &mut [f64]);
    /// Applies `a_h` for one time step: returns `R(x_h, a_h)` and advances `x` to `x_{h+1}`,
    /// unless that leaves the domain, in which case `x` stays `x_h` and the outcome says why.
    fn step(&self, x: &mut [f64], a: &[f64], rk4: &mut Rk4) -> StepOutcome;
    /// The reward of every step after a trajectory has left the domain: at most the lowest
    /// reward any state inside the bounds earns, so that leaving is never better than staying
    /// (SPEC.md §4). Must be finite.
    fn worst_reward(&self) -> f64;
}

/// One task: a system with its goal, initial-state distribution `N(μ_0, diag(σ_0²))`, time
/// step and bounds. The reward is `R(x, a) = −‖x − g‖`; once a trajectory has left the bounds,
/// each remaining step earns [`Task::worst_reward`], `−‖bounds‖`, the reward of the farthest
/// corner of the box the bounds allow.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Task<S> {
    /// The system and its parameters.
    pub system: S,
    /// Time step of the zero-order hold (the control period), seconds.
    pub dt: f64,
    /// RK4 steps per control period (the integration step is `dt / substeps`); more than one
    /// for stiff systems.
    pub substeps: usize,
    /// Goal state `g`.
    pub goal: Vec<f64>,
    /// Mean of the initial state, `μ_0`.
    pub initial_mean: Vec<f64>,
    /// Standard deviations of the initial state (diagonal of `S_0^{1/2}`).
    pub initial_std: Vec<f64>,
    /// The episode ends when `|x_i − g_i| > bounds[i]` (infinite: no bound).
    pub bounds: Vec<f64>,
}

impl<S: System> Task<S> {
    /// The reward `R(x, a) = −‖x − g‖`.
    #[inline]
    pub fn reward(&self, x: &[f64]) -> f64 {
        -x.iter().zip(&self.goal).map(|(xi, gi)| (xi - gi) * (xi - gi)).sum::<f64>().sqrt()
    }

    /// `−‖bounds‖`: the lowest reward a state inside the bounds can earn (the box's corner is
    /// its farthest point from the goal), earned by every step after leaving. Infinite if a
    /// bound is infinite; every system of this crate has finite bounds.
    #[inline]
    pub fn worst_reward(&self) -> f64 {
        -self.bounds.iter().map(|b| b * b).sum::<f64>().sqrt()
    }

    #[inline]
    fn violation(&self, x: &[f64]) -> Option<Termination> {
        if x.iter().any(|v| !v.is_finite()) {
            return Some(Termination::NonFinite);
        }
        (0..x.len())
            .find(|&i| (x[i] - self.goal[i]).abs() > self.bounds[i])
            .map(|component| Termination::OutOfBounds { component })
    }
}

impl<S: System> Environment for Task<S> {
    #[inline]
    fn state_dim(&self) -> usize {
        self.system.state_dim()
    }

    #[inline]
    fn action_dim(&self) -> usize {
        self.system.action_dim()
    }

    #[inline]
    fn goal(&self) -> &[f64] {
        &self.goal
    }

    #[inline]
    fn reset(&self, standard_normal: &[f64], x: &mut [f64]) {
        for i in 0..x.len() {
            x[i] = self.initial_mean[i] + self.initial_std[i] * standard_normal[i];
        }
    }

    #[inline]
    fn step(&self, x: &mut [f64], a: &[f64], rk4: &mut Rk4) -> StepOutcome {
        let reward = self.reward(x);
        if !reward.is_finite() {
            // A state that is not finite (one the caller set): nothing to integrate, and the
            // reward stays finite, the worst the domain gives.
            return StepOutcome { reward: self.worst_reward(), terminated: Some(Termination::NonFinite) };
        }
        rk4.saved.copy_from_slice(x);
        let h = self.dt / self.substeps as f64;
        for _ in 0..self.substeps {
            rk4.step(&self.system, x, a, h);
        }
        let terminated = self.violation(x);
        if terminated.is_some() {
            x.copy_from_slice(&rk4.saved);
        }
        StepOutcome { reward, terminated }
    }

    #[inline]
    fn worst_reward(&self) -> f64 {
        Task::worst_reward(self)
    }
}
