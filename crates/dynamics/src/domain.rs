//! The paper's domains by name, and a task of any of them.

use faer::Mat;
use serde::Serialize;

use crate::cart_pole::{CartPole, CartPoleRanges};
use crate::lanes::Lanes;
use crate::linear::{LinearSystem, OscillatorRanges};
use crate::lq::{LqFamily, LqRanges, LqTask};
use crate::mass_spring::{MassSpringDamper, MassSpringRanges};
use crate::quadrotor::{Quadrotor, QuadrotorRanges};
use crate::system::System;
use crate::task::{Environment, StepOutcome, Task, TaskScratch};
use crate::three_link::{ThreeLinkCartPole, ThreeLinkRanges};

/// A domain of the evaluation, by its short name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, serde::Deserialize)]
pub enum Domain {
    /// `sm`: mass-spring-damper.
    #[serde(rename = "sm")]
    MassSpring,
    /// `cp`: cart-pole.
    #[serde(rename = "cp")]
    CartPole,
    /// `3cp`: three-link inverted pendulum on a cart.
    #[serde(rename = "3cp")]
    ThreeLink,
    /// `quad`: quadrotor.
    #[serde(rename = "quad")]
    Quadrotor,
    /// `linear`: a linear damped oscillator (ground truth for tests).
    #[serde(rename = "linear")]
    Linear,
    /// `lq`: a planted family of discrete-time linear-quadratic tasks (the positive control).
    #[serde(rename = "lq")]
    Lq,
}

impl Domain {
    /// All domains, in the order reports and `all` run them.
    pub const ALL: [Domain; 6] =
        [Self::MassSpring, Self::CartPole, Self::ThreeLink, Self::Quadrotor, Self::Linear, Self::Lq];

    /// The short name (`sm`, `cp`, `3cp`, `quad`, `linear`), as in `experiments/<name>.toml`.
    pub fn name(self) -> &'static str {
        match self {
            Self::MassSpring => "sm",
            Self::CartPole => "cp",
            Self::ThreeLink => "3cp",
            Self::Quadrotor => "quad",
            Self::Linear => "linear",
            Self::Lq => "lq",
        }
    }

    /// What the domain is, in a few words.
    pub fn description(self) -> &'static str {
        match self {
            Self::MassSpring => "mass-spring-damper",
            Self::CartPole => "cart-pole",
            Self::ThreeLink => "three-link inverted pendulum on a cart",
            Self::Quadrotor => "quadrotor",
            Self::Linear => "linear damped oscillator",
            Self::Lq => "planted linear-quadratic family (where transfer must appear)",
        }
    }

    /// The domain with short name `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|d| d.name() == name)
    }

    /// Whether the domain is one of the paper's four (Sec. 7.1); `linear` is this project's.
    pub fn in_paper(self) -> bool {
        match self {
            Self::MassSpring | Self::CartPole | Self::ThreeLink | Self::Quadrotor => true,
            Self::Linear | Self::Lq => false,
        }
    }

    /// The state dimension `p` of every task of the domain (for `lq`, of its default ranges:
    /// its `p` is a key of the ranges): the systems' own, read from a task.
    pub fn state_dim(self) -> usize {
        self.sample(0).state_dim()
    }

    /// The action dimension `m` of every task of the domain (for `lq`, of its default ranges):
    /// the systems' own, read from a task.
    pub fn action_dim(self) -> usize {
        self.sample(0).action_dim()
    }

    /// Whether the domain's tasks have a linearization about their goal
    /// ([`AnyTask::linearization`]), from which an LQR initial policy can be computed.
    pub fn has_linearization(self) -> bool {
        match self {
            Self::Quadrotor | Self::Linear => true,
            Self::MassSpring | Self::CartPole | Self::ThreeLink | Self::Lq => false,
        }
    }

    /// A scale for random exploratory actions, in the action's units: the standard deviation
    /// of `cargo xtask simulate --actions random`, large enough to move the system visibly and
    /// small enough to keep it in bounds for a while.
    pub fn random_action_scale(self) -> f64 {
        match self {
            Self::MassSpring | Self::CartPole => 2.0,
            Self::ThreeLink | Self::Linear | Self::Lq => 1.0,
            Self::Quadrotor => 5.0,
        }
    }

    /// The domain's default ranges: the paper's Table 1 with this crate's documented choices.
    pub fn default_ranges(self) -> AnyRanges {
        match self {
            Self::MassSpring => AnyRanges::MassSpring(MassSpringRanges::default()),
            Self::CartPole => AnyRanges::CartPole(CartPoleRanges::default()),
            Self::ThreeLink => AnyRanges::ThreeLink(ThreeLinkRanges::default()),
            Self::Quadrotor => AnyRanges::Quadrotor(QuadrotorRanges::default()),
            Self::Linear => AnyRanges::Linear(OscillatorRanges::default()),
            Self::Lq => AnyRanges::Lq(LqRanges::default()),
        }
    }

    /// A task drawn from the default ranges, from `seed`. (The default ranges always pass their
    /// check; a test holds them to it.)
    pub fn sample(self, seed: u64) -> AnyTask {
        self.default_ranges().sample(seed).expect("the default ranges are valid")
    }
}

impl std::fmt::Display for Domain {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is not a domain's.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown domain `{0}`: expected {list}", list = domain_list())]
pub struct UnknownDomain(pub String);

/// `sm, cp, 3cp, quad, linear or lq`.
fn domain_list() -> String {
    let names: Vec<&str> = Domain::ALL.iter().map(|d| d.name()).collect();
    let (last, rest) = names.split_last().expect("there are domains");
    format!("{} or {last}", rest.join(", "))
}

impl std::str::FromStr for Domain {
    type Err = UnknownDomain;

    fn from_str(name: &str) -> Result<Self, UnknownDomain> {
        Self::from_name(name).ok_or_else(|| UnknownDomain(name.to_string()))
    }
}

/// The parameter ranges of any domain: what its tasks are drawn from.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum AnyRanges {
    /// SM.
    MassSpring(MassSpringRanges),
    /// CP.
    CartPole(CartPoleRanges),
    /// 3CP.
    ThreeLink(ThreeLinkRanges),
    /// Quadrotor.
    Quadrotor(QuadrotorRanges),
    /// Linear oscillators.
    Linear(OscillatorRanges),
    /// The planted LQ family.
    Lq(LqRanges),
}

impl AnyRanges {
    /// Reads the ranges of `domain` (e.g. an experiment file's `[ranges]` table): the fields of
    /// that domain's ranges type, every one required, no others.
    ///
    /// # Errors
    /// The deserializer's, naming the missing, unknown or mistyped field.
    pub fn deserialize_for<'de, D: serde::Deserializer<'de>>(
        domain: Domain,
        deserializer: D,
    ) -> Result<Self, D::Error> {
        use serde::Deserialize;
        Ok(match domain {
            Domain::MassSpring => Self::MassSpring(MassSpringRanges::deserialize(deserializer)?),
            Domain::CartPole => Self::CartPole(CartPoleRanges::deserialize(deserializer)?),
            Domain::ThreeLink => Self::ThreeLink(ThreeLinkRanges::deserialize(deserializer)?),
            Domain::Quadrotor => Self::Quadrotor(QuadrotorRanges::deserialize(deserializer)?),
            Domain::Linear => Self::Linear(OscillatorRanges::deserialize(deserializer)?),
            Domain::Lq => Self::Lq(LqRanges::deserialize(deserializer)?),
        })
    }

    /// The domain these ranges belong to.
    pub fn domain(&self) -> Domain {
        match self {
            Self::MassSpring(_) => Domain::MassSpring,
            Self::CartPole(_) => Domain::CartPole,
            Self::ThreeLink(_) => Domain::ThreeLink,
            Self::Quadrotor(_) => Domain::Quadrotor,
            Self::Linear(_) => Domain::Linear,
            Self::Lq(_) => Domain::Lq,
        }
    }

    /// A task drawn from the ranges, deterministically from `seed` (for `lq`, in the planted
    /// span of run seed 0; [`AnyRanges::sample_in_run`] names the run).
    ///
    /// # Errors
    /// When the ranges fail their check (the error names the field and its value).
    pub fn sample(&self, seed: u64) -> crate::Result<AnyTask> {
        self.sample_in_run(0, seed)
    }

    /// The planted span of run seed `run_seed`, for the domains that have one (`lq`).
    ///
    /// # Errors
    /// When the ranges fail their check.
    pub fn family(&self, run_seed: u64) -> crate::Result<Option<LqFamily>> {
        match self {
            Self::Lq(r) => r.family(run_seed).map(Some),
            _ => Ok(None),
        }
    }

    /// Task `seed` of the run with seed `run_seed`: the run seed matters only where the tasks
    /// share a structure drawn per run (`lq`'s planted span); elsewhere this is
    /// [`AnyRanges::sample`]'s draw.
    ///
    /// # Errors
    /// When the ranges fail their check (the error names the field and its value).
    pub fn sample_in_run(&self, run_seed: u64, seed: u64) -> crate::Result<AnyTask> {
        Ok(match self {
            Self::Lq(r) => AnyTask::Lq(r.sample_in(&r.family(run_seed)?, seed)?),
            Self::MassSpring(r) => AnyTask::MassSpring(r.sample(seed)?),
            Self::CartPole(r) => AnyTask::CartPole(r.sample(seed)?),
            Self::ThreeLink(r) => AnyTask::ThreeLink(r.sample(seed)?),
            Self::Quadrotor(r) => AnyTask::Quadrotor(r.sample(seed)?),
            Self::Linear(r) => AnyTask::Linear(r.sample(seed)?),
        })
    }
}

/// A task of any domain.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum AnyTask {
    /// A mass-spring-damper task.
    MassSpring(Task<MassSpringDamper>),
    /// A cart-pole task.
    CartPole(Task<CartPole>),
    /// A three-link cart-pole task.
    ThreeLink(Task<ThreeLinkCartPole>),
    /// A quadrotor task.
    Quadrotor(Task<Quadrotor>),
    /// A linear-system task.
    Linear(Task<LinearSystem>),
    /// A task of the planted LQ family.
    Lq(LqTask),
}

macro_rules! dispatch {
    ($self:expr, $t:ident => $e:expr) => {
        match $self {
            AnyTask::MassSpring($t) => $e,
            AnyTask::CartPole($t) => $e,
            AnyTask::ThreeLink($t) => $e,
            AnyTask::Quadrotor($t) => $e,
            AnyTask::Linear($t) => $e,
            AnyTask::Lq($t) => $e,
        }
    };
}

/// One system's lockstep step, compiled as a function of its own for each system and width.
/// Inlined together into [`AnyTask`]'s dispatch, the six systems' steps shared one function's
/// registers and stack frame, so that a change to one system's code moved the others' spills:
/// speeding up the cart-pole's `sincos` slowed the linear system by a quarter on AVX-512
/// (docs/performance.md). The call costs one per step of all the lanes.
#[inline(never)]
fn step_lanes_apart<E: Environment, const N: usize>(
    task: &E,
    x: &mut [Lanes<N>],
    a: &[Lanes<N>],
    active: [bool; N],
    scratch: &mut E::Scratch,
) -> [StepOutcome; N]
where
    Lanes<N>: crate::task::Width,
{
    task.step_lanes(x, a, active, scratch)
}

impl AnyTask {
    /// The time step.
    pub fn dt(&self) -> f64 {
        dispatch!(self, t => t.dt)
    }
    /// RK4 steps per control period.
    pub fn substeps(&self) -> usize {
        dispatch!(self, t => t.substeps)
    }
    /// State component names (SPEC.md §4).
    pub fn state_names(&self) -> Vec<String> {
        dispatch!(self, t => t.system.state_names())
    }
    /// Action component names (SPEC.md §4).
    pub fn action_names(&self) -> Vec<String> {
        dispatch!(self, t => t.system.action_names())
    }
    /// The reward `−‖x − g‖`.
    pub fn reward(&self, x: &[f64]) -> f64 {
        dispatch!(self, t => t.reward(x))
    }
    /// The initial-state mean.
    pub fn initial_mean(&self) -> &[f64] {
        dispatch!(self, t => &t.initial_mean)
    }
    /// The per-component bounds `|x_i − g_i| ≤ bounds[i]`; beyond them a trajectory leaves.
    pub fn bounds(&self) -> &[f64] {
        dispatch!(self, t => &t.bounds)
    }
    /// The per-component bounds `|x_i − g_i|` of the domain, to change them (e.g. to
    /// `f64::INFINITY` for trajectories that never leave).
    pub fn bounds_mut(&mut self) -> &mut [f64] {
        dispatch!(self, t => &mut t.bounds)
    }
    /// The task's domain.
    pub fn domain(&self) -> Domain {
        match self {
            Self::MassSpring(_) => Domain::MassSpring,
            Self::CartPole(_) => Domain::CartPole,
            Self::ThreeLink(_) => Domain::ThreeLink,
            Self::Quadrotor(_) => Domain::Quadrotor,
            Self::Linear(_) => Domain::Linear,
            Self::Lq(_) => Domain::Lq,
        }
    }
    /// The continuous-time linearization `(A, B)` of `ẋ = f(x, u)` about the goal with zero
    /// action, for the domains where the goal is such an equilibrium
    /// ([`Domain::has_linearization`]): the quadrotor's hover, and a linear system's own
    /// matrices. `None` for the others.
    pub fn linearization(&self) -> Option<(Mat<f64>, Mat<f64>)> {
        match self {
            Self::Quadrotor(t) => Some(t.system.hover_linearization()),
            Self::Linear(t) => Some((t.system.a_matrix(), t.system.b_matrix())),
            Self::MassSpring(_) | Self::CartPole(_) | Self::ThreeLink(_) | Self::Lq(_) => None,
        }
    }
    /// The system's parameters, serialized as the system's own fields (`k`, `d`, `m` and the
    /// goal drawn with them for SM; `a`, `b` for a linear system).
    pub fn parameters(&self) -> Parameters<'_> {
        Parameters(self)
    }
}

/// A task's system parameters, for serialization ([`AnyTask::parameters`]).
#[derive(Debug, Clone, Copy)]
pub struct Parameters<'a>(&'a AnyTask);

impl Serialize for Parameters<'_> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        /// SM's goal `⟨i, 0⟩` is drawn with its physical parameters, so it is one of them here;
        /// it lives in the task (the system never reads it).
        #[derive(Serialize)]
        struct WithGoal<'a, S> {
            #[serde(flatten)]
            system: &'a S,
            goal: &'a [f64],
        }
        match self.0 {
            AnyTask::MassSpring(t) => WithGoal { system: &t.system, goal: &t.goal }.serialize(serializer),
            other => dispatch!(other, t => t.system.serialize(serializer)),
        }
    }
}

impl Environment for AnyTask {
    type Scratch = TaskScratch;

    fn scratch(&self) -> TaskScratch {
        TaskScratch::new(self.state_dim())
    }

    #[inline]
    fn state_dim(&self) -> usize {
        dispatch!(self, t => t.state_dim())
    }
    #[inline]
    fn action_dim(&self) -> usize {
        dispatch!(self, t => t.action_dim())
    }
    #[inline]
    fn goal(&self) -> &[f64] {
        dispatch!(self, t => t.goal())
    }
    #[inline]
    fn reset(&self, standard_normal: &[f64], x: &mut [f64]) {
        dispatch!(self, t => t.reset(standard_normal, x));
    }
    #[inline]
    fn step(&self, x: &mut [f64], a: &[f64], scratch: &mut TaskScratch) -> StepOutcome {
        dispatch!(self, t => t.step(x, a, scratch))
    }
    #[inline]
    fn lockstep(&self) -> bool {
        dispatch!(self, t => t.lockstep())
    }
    #[inline]
    fn lanes(&self) -> usize {
        dispatch!(self, t => t.lanes())
    }
    #[inline]
    fn step_lanes<const N: usize>(
        &self,
        x: &mut [Lanes<N>],
        a: &[Lanes<N>],
        active: [bool; N],
        scratch: &mut TaskScratch,
    ) -> [StepOutcome; N]
    where
        Lanes<N>: crate::task::Width,
    {
        dispatch!(self, t => step_lanes_apart(t, x, a, active, scratch))
    }
    #[inline]
    fn worst_reward(&self) -> f64 {
        dispatch!(self, t => t.worst_reward())
    }
    #[inline]
    fn disturbance_dim(&self) -> usize {
        dispatch!(self, t => t.disturbance_dim())
    }
    #[inline]
    fn step_disturbed(&self, x: &mut [f64], a: &[f64], xi: &[f64], scratch: &mut TaskScratch) -> StepOutcome {
        dispatch!(self, t => t.step_disturbed(x, a, xi, scratch))
    }
}
