#![doc = include_str!("../README.md")]

mod contribution;
mod error;
pub mod kron;
mod system;
pub mod update;

pub use contribution::{Contribution, PSD_TOL, SYMMETRY_TOL};
pub use error::{Error, Result};
pub use kron::{
    column_major, kron, kron_apply, kron_apply_into, kron_into, kron_matvec, unvec, unvec_into, vec, vec_into,
};
pub use system::{BasisSystem, MAX_MAGNITUDE, SOLVE_TOL, Snapshot, SolveStats, Structure, UpdateStrategy};

/// The faer version whose matrix types appear in this crate's API.
pub use faer;
