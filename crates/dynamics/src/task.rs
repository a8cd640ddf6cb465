//! Episodes: a system with a goal, an initial-state distribution, a time step and bounds.

use serde::Serialize;

use crate::lanes::{F64x4, LANES, Real};
use crate::system::{Rk4, System, gather};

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
/// state vector and the environment's [`Environment::Scratch`] (made once per thread by
/// [`Environment::scratch`]), so one environment serves many threads and the hot loop
/// allocates nothing.
pub trait Environment: Send + Sync {
    /// Whatever [`Environment::step`] needs between calls (for the systems of this crate, the
    /// integrator's stages); `()` for an environment that needs none.
    type Scratch: Send;
    /// A fresh scratch for this environment.
    fn scratch(&self) -> Self::Scratch;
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
    fn step(&self, x: &mut [f64], a: &[f64], scratch: &mut Self::Scratch) -> StepOutcome;
    /// The reward of every step after a trajectory has left the domain: at most the lowest
    /// reward any state inside the bounds earns, so that leaving is never better than staying
    /// (SPEC.md §4). Must be finite.
    fn worst_reward(&self) -> f64;
    /// Whether [`Environment::step_lanes`] steps its lanes with vector instructions, so that
    /// rollouts pay to run [`LANES`] trajectories in lockstep; `false` unless overridden.
    fn lockstep(&self) -> bool {
        false
    }
    /// [`Environment::step`] for [`LANES`] states at once (lane `l` of every component is one
    /// state), for the lanes where `active` is set; the other lanes' states are left as they
    /// were and their outcomes are meaningless. Lane `l` must equal [`Environment::step`] of
    /// lane `l` bit for bit. The default calls [`Environment::step`] once per active lane (and
    /// allocates; rollouts call it only where [`Environment::lockstep`] is true).
    fn step_lanes(
        &self,
        x: &mut [F64x4],
        a: &[F64x4],
        active: [bool; LANES],
        scratch: &mut Self::Scratch,
    ) -> [StepOutcome; LANES] {
        let mut out = [StepOutcome { reward: 0.0, terminated: None }; LANES];
        let (mut xs, mut us) = (vec![0.0; x.len()], vec![0.0; a.len()]);
        for l in (0..LANES).filter(|&l| active[l]) {
            gather(x, l, &mut xs);
            gather(a, l, &mut us);
            out[l] = self.step(&mut xs, &us, scratch);
            for (v, s) in x.iter_mut().zip(&xs) {
                v.0[l] = *s;
            }
        }
        out
    }
}

/// What a [`Task`] keeps between steps: the integrator's stages for one state and for
/// [`LANES`], and the states before the last step (to undo one that left the domain).
#[derive(Debug, Clone)]
pub struct TaskScratch {
    rk4: Rk4<f64>,
    lanes: Rk4<F64x4>,
    saved: Vec<f64>,
    saved_lanes: Vec<F64x4>,
}

impl TaskScratch {
    /// Scratch for states of dimension `state_dim`.
    pub fn new(state_dim: usize) -> Self {
        Self {
            rk4: Rk4::new(state_dim),
            lanes: Rk4::new(state_dim),
            saved: vec![0.0; state_dim],
            saved_lanes: vec![F64x4::default(); state_dim],
        }
    }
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
        self.reward_of(x)
    }

    /// The reward of one state or of one per lane, summed in index order from `−0.0`.
    #[inline]
    fn reward_of<T: Real>(&self, x: &[T]) -> T {
        let squares = x.iter().zip(&self.goal).fold(T::splat(-0.0), |acc, (xi, gi)| {
            let e = *xi - T::splat(*gi);
            acc + e * e
        });
        -squares.sqrt()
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
        self.violation_at(x.len(), |i| x[i])
    }

    /// Why the state whose component `i` is `x(i)` is outside the domain, if it is.
    #[inline]
    fn violation_at(&self, p: usize, x: impl Fn(usize) -> f64) -> Option<Termination> {
        if (0..p).any(|i| !x(i).is_finite()) {
            return Some(Termination::NonFinite);
        }
        (0..p)
            .find(|&i| (x(i) - self.goal[i]).abs() > self.bounds[i])
            .map(|component| Termination::OutOfBounds { component })
    }
}

impl<S: System> Environment for Task<S> {
    type Scratch = TaskScratch;

    fn scratch(&self) -> TaskScratch {
        TaskScratch::new(self.system.state_dim())
    }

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
    fn step(&self, x: &mut [f64], a: &[f64], scratch: &mut TaskScratch) -> StepOutcome {
        let reward = self.reward(x);
        if !reward.is_finite() {
            // A state that is not finite (one the caller set): nothing to integrate, and the
            // reward stays finite, the worst the domain gives.
            return StepOutcome { reward: self.worst_reward(), terminated: Some(Termination::NonFinite) };
        }
        scratch.saved.copy_from_slice(x);
        let h = self.dt / self.substeps as f64;
        for _ in 0..self.substeps {
            scratch.rk4.step(&self.system, x, a, h);
        }
        let terminated = self.violation(x);
        if terminated.is_some() {
            x.copy_from_slice(&scratch.saved);
        }
        StepOutcome { reward, terminated }
    }

    #[inline]
    fn worst_reward(&self) -> f64 {
        Task::worst_reward(self)
    }

    fn lockstep(&self) -> bool {
        self.system.vectorized()
    }

    /// All lanes are integrated together; a lane that is inactive, starts from a state that
    /// is not finite, or leaves the domain gets its state back, exactly as
    /// [`Environment::step`] does for one.
    #[inline]
    fn step_lanes(
        &self,
        x: &mut [F64x4],
        a: &[F64x4],
        active: [bool; LANES],
        scratch: &mut TaskScratch,
    ) -> [StepOutcome; LANES] {
        let reward = self.reward_of(x);
        scratch.saved_lanes.copy_from_slice(x);
        let h = self.dt / self.substeps as f64;
        for _ in 0..self.substeps {
            scratch.lanes.step(&self.system, x, a, h);
        }
        // One vector test of every bound and of finiteness finds the lanes to look at; only
        // those take the one-state test, which names why.
        let mut inside = [true; LANES];
        for (i, v) in x.iter().enumerate() {
            let (g, b) = (self.goal[i], self.bounds[i]);
            for l in 0..LANES {
                inside[l] &= v.0[l].is_finite() & ((v.0[l] - g).abs() <= b);
            }
        }
        let mut out = [StepOutcome { reward: 0.0, terminated: None }; LANES];
        for l in 0..LANES {
            let outcome = if !active[l] {
                None
            } else if !reward.0[l].is_finite() {
                Some(StepOutcome { reward: self.worst_reward(), terminated: Some(Termination::NonFinite) })
            } else if inside[l] {
                Some(StepOutcome { reward: reward.0[l], terminated: None })
            } else {
                let terminated = self.violation_at(x.len(), |i| x[i].0[l]);
                Some(StepOutcome { reward: reward.0[l], terminated })
            };
            if outcome.is_none_or(|o| o.terminated.is_some()) {
                for (v, saved) in x.iter_mut().zip(&scratch.saved_lanes) {
                    v.0[l] = saved.0[l];
                }
            }
            if let Some(o) = outcome {
                out[l] = o;
            }
        }
        out
    }
}
