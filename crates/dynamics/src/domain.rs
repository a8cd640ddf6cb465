//! The paper's domains by name, and a task of any of them.

use serde::Serialize;

use crate::cart_pole::{CartPole, CartPoleRanges};
use crate::lanes::{F64x4, LANES};
use crate::linear::LinearSystem;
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
}

impl Domain {
    /// All domains.
    pub const ALL: [Domain; 5] =
        [Self::MassSpring, Self::CartPole, Self::ThreeLink, Self::Quadrotor, Self::Linear];

    /// The short name (`sm`, `cp`, `3cp`, `quad`, `linear`).
    pub fn name(self) -> &'static str {
        match self {
            Self::MassSpring => "sm",
            Self::CartPole => "cp",
            Self::ThreeLink => "3cp",
            Self::Quadrotor => "quad",
            Self::Linear => "linear",
        }
    }

    /// The domain with short name `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|d| d.name() == name)
    }

    /// A task drawn from the paper's ranges with the default choices, from `seed`. (The default
    /// ranges always pass their check; a test holds them to it.)
    pub fn sample(self, seed: u64) -> AnyTask {
        match self {
            Self::MassSpring => {
                AnyTask::MassSpring(MassSpringRanges::default().sample(seed).expect(DEFAULTS_ARE_VALID))
            }
            Self::CartPole => {
                AnyTask::CartPole(CartPoleRanges::default().sample(seed).expect(DEFAULTS_ARE_VALID))
            }
            Self::ThreeLink => {
                AnyTask::ThreeLink(ThreeLinkRanges::default().sample(seed).expect(DEFAULTS_ARE_VALID))
            }
            Self::Quadrotor => {
                AnyTask::Quadrotor(QuadrotorRanges::default().sample(seed).expect(DEFAULTS_ARE_VALID))
            }
            Self::Linear => AnyTask::Linear(LinearSystem::sample_oscillator(seed)),
        }
    }
}

impl std::fmt::Display for Domain {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The default ranges pass their checks (`the_default_ranges_are_valid`).
const DEFAULTS_ARE_VALID: &str = "the default ranges are valid";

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
}

macro_rules! dispatch {
    ($self:expr, $t:ident => $e:expr) => {
        match $self {
            AnyTask::MassSpring($t) => $e,
            AnyTask::CartPole($t) => $e,
            AnyTask::ThreeLink($t) => $e,
            AnyTask::Quadrotor($t) => $e,
            AnyTask::Linear($t) => $e,
        }
    };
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
    fn step_lanes(
        &self,
        x: &mut [F64x4],
        a: &[F64x4],
        active: [bool; LANES],
        scratch: &mut TaskScratch,
    ) -> [StepOutcome; LANES] {
        dispatch!(self, t => t.step_lanes(x, a, active, scratch))
    }
    #[inline]
    fn worst_reward(&self) -> f64 {
        dispatch!(self, t => t.worst_reward())
    }
}
