#![doc = include_str!("../README.md")]

mod design;
mod error;
mod gram;
mod solution;

pub use design::{ElasticNet, geometric_penalties};
pub use error::{Error, Result};
pub use gram::GramLasso;
pub use solution::{Options, Solution, Status};
