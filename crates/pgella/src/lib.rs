#![doc = include_str!("../README.md")]

mod checkpoint;
mod config;
mod error;
mod learner;

pub use checkpoint::FORMAT_VERSION;
pub use config::{Config, FirstVisit, MAX_DK, MAX_K, ValidConfig};
pub use error::{CheckpointError, Error, Result};
/// The faer version whose matrix types appear in this crate's API.
pub use faer;
pub use learner::{Learner, SessionReport, TaskState, fit_coefficients};
