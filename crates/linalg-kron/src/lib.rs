#![doc = include_str!("../README.md")]

mod contribution;
mod error;
pub mod kron;
mod system;
pub mod update;

pub use contribution::{Contribution, PSD_TOL, SYMMETRY_TOL};
pub use error::{Error, Result};
pub use kron::{kron, kron_apply, kron_apply_into, kron_into, kron_matvec, unvec, unvec_into, vec, vec_into};
pub use system::{
    BasisSystem, MAX_DEFERRED, MAX_MAGNITUDE, MAX_SHIFT_RATIO, PCG_ITERATION_COST, SOLVE_TOL, Snapshot,
    SolveStats, Structure, UPDATE_TO_FACTOR_COST, UpdateStrategy,
};
