//! Episodes: a system with a goal, an initial-state distribution, a time step and bounds.

use serde::Serialize;

use crate::lanes::{LANES, Lanes, Real};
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
    /// How many standard normal draws a step's process noise takes (0 unless overridden: the
    /// systems of this crate but `lq` are deterministic given the action). A rollout draws them
    /// from the trajectory's stream after the action's noise, and passes them to
    /// [`Environment::step_disturbed`]; with 0, no draw is made and no number changes.
    fn disturbance_dim(&self) -> usize {
        0
    }
    /// [`Environment::step`] with the process noise of the standard normal draws `xi`
    /// ([`Environment::disturbance_dim`] of them); the default ignores them.
    fn step_disturbed(
        &self,
        x: &mut [f64],
        a: &[f64],
        xi: &[f64],
        scratch: &mut Self::Scratch,
    ) -> StepOutcome {
        let _ = xi;
        self.step(x, a, scratch)
    }
    /// The reward of every step after a trajectory has left the domain: at most the lowest
    /// reward any state inside the bounds earns, so that leaving is never better than staying
    /// (SPEC.md §4). Must be finite.
    fn worst_reward(&self) -> f64;
    /// Whether [`Environment::step_lanes`] steps its lanes with vector instructions, so that
    /// rollouts pay to run [`Environment::lanes`] trajectories in lockstep; `false` unless
    /// overridden.
    fn lockstep(&self) -> bool {
        false
    }
    /// How many trajectories a lockstep rollout steps together, 8 or 16 ([`LANES`] unless
    /// overridden; a rollout steps eight for any other value; see [`System::lanes`]). The
    /// numbers do not depend on it.
    fn lanes(&self) -> usize {
        LANES
    }
    /// [`Environment::step`] for `N` states at once (lane `l` of every component is one
    /// state), for the lanes where `active` is set; the other lanes' states are left as they
    /// were and their outcomes are meaningless. Lane `l` must equal [`Environment::step`] of
    /// lane `l` bit for bit. The default calls [`Environment::step`] once per active lane (and
    /// allocates; rollouts call it only where [`Environment::lockstep`] is true).
    fn step_lanes<const N: usize>(
        &self,
        x: &mut [Lanes<N>],
        a: &[Lanes<N>],
        active: [bool; N],
        scratch: &mut Self::Scratch,
    ) -> [StepOutcome; N]
    where
        Lanes<N>: Width,
    {
        let mut out = [StepOutcome { reward: 0.0, terminated: None }; N];
        let (mut xs, mut us) = (vec![0.0; x.len()], vec![0.0; a.len()]);
        for l in (0..N).filter(|&l| active[l]) {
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

/// What a [`Task`] keeps between steps: the integrator's stages for one state and for the
/// lanes of a lockstep step (each width's made at its first step), and the states before the
/// last step (to undo one that left the domain).
#[derive(Debug, Clone)]
pub struct TaskScratch {
    rk4: Rk4<f64>,
    saved: Vec<f64>,
    lanes8: Option<LaneScratch<Lanes<8>>>,
    lanes16: Option<LaneScratch<Lanes<16>>>,
}

/// The integrator's stages and the saved states of one vector of lanes.
#[derive(Debug, Clone)]
pub struct LaneScratch<V> {
    rk4: Rk4<V>,
    saved: Vec<V>,
}

impl TaskScratch {
    /// Scratch for states of dimension `state_dim`.
    pub fn new(state_dim: usize) -> Self {
        Self { rk4: Rk4::new(state_dim), saved: vec![0.0; state_dim], lanes8: None, lanes16: None }
    }
}

/// A width a lockstep rollout steps: [`Lanes<8>`](Lanes) and [`Lanes<16>`](Lanes), each with its
/// own part of a [`TaskScratch`].
pub trait Width: Real {
    /// This width's part of `scratch`, made where it is not there yet.
    fn scratch(scratch: &mut TaskScratch) -> &mut LaneScratch<Self>;
}

impl Width for Lanes<8> {
    #[inline]
    fn scratch(s: &mut TaskScratch) -> &mut LaneScratch<Self> {
        let dim = s.saved.len();
        s.lanes8.get_or_insert_with(|| LaneScratch { rk4: Rk4::new(dim), saved: vec![Lanes::default(); dim] })
    }
}

impl Width for Lanes<16> {
    #[inline]
    fn scratch(s: &mut TaskScratch) -> &mut LaneScratch<Self> {
        let dim = s.saved.len();
        s.lanes16
            .get_or_insert_with(|| LaneScratch { rk4: Rk4::new(dim), saved: vec![Lanes::default(); dim] })
    }
}

/// A task's reward `R(x)` of the state a step is taken in, written once for one state and for
/// several in lockstep (generically over [`Real`]), with the lowest value it takes inside the
/// bounds: that value is what every step after leaving the domain earns, so leaving is never
/// better than staying (SPEC.md §4). [`NegativeDistance`], the paper's, is the default.
pub trait Reward: Send + Sync {
    /// `R(x)` for goal `g`; lane `l` must be the one-state value of lane `l`, bit for bit
    /// (write it with the operations of [`Real`] and it is).
    fn reward<T: Real>(&self, x: &[T], goal: &[f64]) -> T
    where
        Self: Sized;
    /// The lowest reward of any state with `|x_i − g_i| ≤ bounds[i]`; must be finite for finite
    /// bounds.
    fn worst(&self, goal: &[f64], bounds: &[f64]) -> f64;
    /// Checks that the reward fits states of dimension `state_dim` ([`Task::with_reward`] calls
    /// it); nothing to check unless overridden.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error) naming what does not fit.
    fn check(&self, state_dim: usize) -> crate::Result<()> {
        let _ = state_dim;
        Ok(())
    }
}

/// `R(x) = −‖x − g‖`, the paper's reward (Sec. 7), summed in index order from `−0.0`. Its
/// worst inside the bounds is `−‖bounds‖`, at the box's corner.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct NegativeDistance;

impl Reward for NegativeDistance {
    #[inline]
    fn reward<T: Real>(&self, x: &[T], goal: &[f64]) -> T {
        let squares = x.iter().zip(goal).fold(T::splat(-0.0), |acc, (xi, gi)| {
            let e = *xi - T::splat(*gi);
            acc + e * e
        });
        -squares.sqrt()
    }

    fn worst(&self, _goal: &[f64], bounds: &[f64]) -> f64 {
        -bounds.iter().map(|b| b * b).sum::<f64>().sqrt()
    }
}

/// `R(x) = −Σ_i w_i (x_i − g_i)²`, a quadratic state cost with nonnegative weights `w` (one
/// per state component); its worst inside the bounds is `−Σ_i w_i b_i²`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NegativeQuadratic {
    /// The weights `w_i ≥ 0`.
    pub weights: Vec<f64>,
}

impl Reward for NegativeQuadratic {
    #[inline]
    fn reward<T: Real>(&self, x: &[T], goal: &[f64]) -> T {
        let cost = x.iter().zip(goal).zip(&self.weights).fold(T::splat(-0.0), |acc, ((xi, gi), w)| {
            let e = *xi - T::splat(*gi);
            acc + T::splat(*w) * (e * e)
        });
        -cost
    }

    fn worst(&self, _goal: &[f64], bounds: &[f64]) -> f64 {
        -bounds.iter().zip(&self.weights).map(|(b, w)| w * b * b).sum::<f64>()
    }

    fn check(&self, state_dim: usize) -> crate::Result<()> {
        lengths("reward weights", self.weights.len(), state_dim)?;
        finite_entries("reward weights", &self.weights, true)
    }
}

/// One task: a system with its goal, initial-state distribution `N(μ_0, diag(σ_0²))`, time
/// step, bounds and reward (by default the paper's `R(x) = −‖x − g‖`). Once a trajectory has
/// left the bounds, each remaining step earns [`Task::worst_reward`], the lowest reward inside
/// them (for the default, `−‖bounds‖`, the box's farthest corner).
///
/// [`Task::new`] builds one with documented defaults; the fields stay public for the task
/// samplers of this crate and for reading.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Task<S, R = NegativeDistance> {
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
    /// The episode ends when `|x_i − g_i| > bounds[i]`.
    pub bounds: Vec<f64>,
    /// The reward of a state.
    pub reward: R,
}

impl<S: System> Task<S> {
    /// A task of `system` with control period `dt` and bounds `bounds` (one per state
    /// component, finite and positive: leaving must earn a finite worst reward). Defaults: one
    /// RK4 step per period, the goal at the origin, every episode starting at the origin
    /// (`μ_0 = 0`, `σ_0 = 0`), the paper's reward `−‖x − g‖`; change them with the `with_*`
    /// methods.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error) for a `dt` that is not finite and positive, a
    /// bound that is not, or bounds of the wrong length.
    pub fn new(system: S, dt: f64, bounds: Vec<f64>) -> crate::Result<Self> {
        let p = system.state_dim();
        crate::error::parameter("dt", dt, crate::error::Sign::Positive)?;
        lengths("bounds", bounds.len(), p)?;
        for (i, b) in bounds.iter().enumerate() {
            crate::error::parameter(&format!("bounds[{i}]"), *b, crate::error::Sign::Positive)?;
        }
        Ok(Self {
            system,
            dt,
            substeps: 1,
            goal: vec![0.0; p],
            initial_mean: vec![0.0; p],
            initial_std: vec![0.0; p],
            bounds,
            reward: NegativeDistance,
        })
    }
}

/// An error unless `got == expected`.
fn lengths(key: &str, got: usize, expected: usize) -> crate::Result<()> {
    if got == expected {
        Ok(())
    } else {
        Err(crate::Error::InvalidParameter {
            key: key.into(),
            value: got as f64,
            why: "its length must be the state dimension",
        })
    }
}

/// An error naming the first entry that is not finite (or, with `nonnegative`, is negative).
fn finite_entries(key: &str, values: &[f64], nonnegative: bool) -> crate::Result<()> {
    for (i, v) in values.iter().enumerate() {
        if !v.is_finite() || (nonnegative && *v < 0.0) {
            return Err(crate::Error::InvalidParameter {
                key: format!("{key}[{i}]"),
                value: *v,
                why: if nonnegative { "must be finite and nonnegative" } else { "must be finite" },
            });
        }
    }
    Ok(())
}

impl<S: System, R: Reward> Task<S, R> {
    /// With goal `goal` (one finite entry per state component).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error) for the wrong length or a non-finite entry.
    pub fn with_goal(self, goal: Vec<f64>) -> crate::Result<Self> {
        lengths("goal", goal.len(), self.system.state_dim())?;
        finite_entries("goal", &goal, false)?;
        Ok(Self { goal, ..self })
    }

    /// With initial states drawn from `N(mean, diag(std²))`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error) for the wrong lengths, a non-finite entry or
    /// a negative standard deviation.
    pub fn with_initial(self, mean: Vec<f64>, std: Vec<f64>) -> crate::Result<Self> {
        let p = self.system.state_dim();
        lengths("initial_mean", mean.len(), p)?;
        lengths("initial_std", std.len(), p)?;
        finite_entries("initial_mean", &mean, false)?;
        finite_entries("initial_std", &std, true)?;
        Ok(Self { initial_mean: mean, initial_std: std, ..self })
    }

    /// With `substeps` RK4 steps per control period (for a stiff system).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error) for zero substeps.
    pub fn with_substeps(self, substeps: usize) -> crate::Result<Self> {
        if substeps == 0 {
            return Err(crate::Error::InvalidParameter {
                key: "substeps".into(),
                value: 0.0,
                why: "must be at least 1",
            });
        }
        Ok(Self { substeps, ..self })
    }

    /// With reward `reward` (its worst inside the bounds must be finite).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error) if the reward does not fit the state
    /// ([`Reward::check`]) or its worst inside the bounds is not finite.
    pub fn with_reward<R2: Reward>(self, reward: R2) -> crate::Result<Task<S, R2>> {
        reward.check(self.system.state_dim())?;
        let worst = reward.worst(&self.goal, &self.bounds);
        if !worst.is_finite() {
            return Err(crate::Error::InvalidParameter {
                key: "reward".into(),
                value: worst,
                why: "its worst value inside the bounds must be finite",
            });
        }
        let Self { system, dt, substeps, goal, initial_mean, initial_std, bounds, .. } = self;
        Ok(Task { system, dt, substeps, goal, initial_mean, initial_std, bounds, reward })
    }

    /// The reward `R(x)` of the state a step is taken in (by default `−‖x − g‖`).
    #[inline]
    pub fn reward(&self, x: &[f64]) -> f64 {
        self.reward.reward(x, &self.goal)
    }

    /// Panics unless a state of `len` components is the system's. Stated at the top of each
    /// step, it also tells the compiler the state's length, a constant for most systems, so
    /// that the loops over the state (the reward, the saved copy, the bounds) unroll: AVX2, 3CP
    /// 3.6%, CP 3.3% and SM 1.8% fewer instructions (docs/performance.md).
    #[inline]
    #[track_caller]
    fn check_dimension(&self, len: usize) {
        let p = self.system.state_dim();
        assert!(len == p, "the state has {len} components, the system {p}");
    }

    /// The lowest reward a state inside the bounds can earn, earned by every step after
    /// leaving (for the default reward `−‖bounds‖`, the box's farthest corner from the goal).
    /// Infinite if a bound is infinite; every system of this crate has finite bounds.
    #[inline]
    pub fn worst_reward(&self) -> f64 {
        self.reward.worst(&self.goal, &self.bounds)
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

impl<S: System, R: Reward> Environment for Task<S, R> {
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
        self.check_dimension(x.len());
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

    fn lanes(&self) -> usize {
        self.system.lanes()
    }

    /// All lanes are integrated together; a lane that is inactive, starts from a state that
    /// is not finite, or leaves the domain gets its state back, exactly as
    /// [`Environment::step`] does for one.
    #[inline]
    fn step_lanes<const N: usize>(
        &self,
        x: &mut [Lanes<N>],
        a: &[Lanes<N>],
        active: [bool; N],
        scratch: &mut TaskScratch,
    ) -> [StepOutcome; N]
    where
        Lanes<N>: Width,
    {
        self.check_dimension(x.len());
        let reward = self.reward.reward(x, &self.goal);
        let scratch = Lanes::<N>::scratch(scratch);
        scratch.saved.copy_from_slice(x);
        let h = self.dt / self.substeps as f64;
        for _ in 0..self.substeps {
            scratch.rk4.step(&self.system, x, a, h);
        }
        // One vector test of every bound and of finiteness finds the lanes to look at; only
        // those take the one-state test, which names why.
        let inside = (x.iter().zip(&self.goal).zip(&self.bounds))
            .fold(!0u64, |inside, ((v, &g), &b)| inside & v.within(g, b));
        let inside: [bool; N] = std::array::from_fn(|l| (inside >> l) & 1 == 1);
        if active.iter().chain(&inside).all(|&b| b) && reward.0.iter().all(|r| r.is_finite()) {
            // Every lane stepped and stayed inside (the common case): nothing to undo or name.
            return std::array::from_fn(|l| StepOutcome { reward: reward.0[l], terminated: None });
        }
        let mut out = [StepOutcome { reward: 0.0, terminated: None }; N];
        for l in 0..N {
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
                for (v, saved) in x.iter_mut().zip(&scratch.saved) {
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
