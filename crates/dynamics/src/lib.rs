#![doc = include_str!("../README.md")]

pub mod cart_pole;
mod domain;
mod episode;
mod error;
pub mod lanes;
mod linalg;
pub mod linear;
pub mod lq;
pub mod lqr;
pub mod mass_spring;
pub mod quadrotor;
mod system;
mod task;
pub mod three_link;

pub use domain::{AnyRanges, AnyTask, Domain, Parameters, UnknownDomain};
pub use episode::{Episode, Transition};
pub use error::{Error, MAX_DT, Result};
/// The faer version whose matrix types appear in this crate's API.
pub use faer;
pub use lanes::{F64x8, F64x16, LANES, Lanes, Real};
pub use linalg::{discretize, expm};
pub use system::{Rk4, System};
pub use task::{
    Environment, LaneScratch, NegativeDistance, NegativeQuadratic, Reward, StepOutcome, Task, TaskScratch,
    Termination, Width,
};

/// Standard gravity, m/s² (SPEC.md §4).
pub const GRAVITY: f64 = 9.81;
