//! The crate's error type.

/// What can go wrong when building or solving PG-ELLA's basis system.
///
/// Every variant is returned before the system is modified, except
/// [`Error::NotPositiveDefinite`], which `solve` reports about a system that is already built.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The ridge `λ` must be finite and strictly positive.
    #[error("regularization λ must be finite and > 0, got {0}")]
    InvalidLambda(f64),
    /// An input has a NaN or infinite entry.
    #[error("{what} has a non-finite entry at index {index}: {value:e}")]
    NonFinite {
        /// Which input (`"s"`, `"gamma"`, `"alpha"`), product (`"gamma * alpha"`, …) or
        /// output (`"basis"`).
        what: &'static str,
        /// Linear (column-major) index of the first bad entry.
        index: usize,
        /// The bad value.
        value: f64,
    },
    /// `Γ` differs from `Γᵀ` by more than the tolerance.
    #[error("Γ is not symmetric: |Γ[{row},{col}] − Γ[{col},{row}]| = {diff:e} exceeds {tol:e}")]
    NotSymmetric {
        /// Row of the worst entry.
        row: usize,
        /// Column of the worst entry.
        col: usize,
        /// The asymmetry.
        diff: f64,
        /// The tolerance it was held to.
        tol: f64,
    },
    /// `Γ` has an eigenvalue below `−tol`.
    #[error("Γ is not positive semi-definite: eigenvalue {eigenvalue:e} is below −{tol:e}")]
    NotPositiveSemiDefinite {
        /// The most negative eigenvalue.
        eigenvalue: f64,
        /// The tolerance it was held to.
        tol: f64,
    },
    /// The system was declared block-diagonal with `blocks` blocks, and `Γ` is not.
    #[error(
        "Γ is not block-diagonal with {blocks} blocks of size {block_size}: entry ({row}, {col}) = {value:e}"
    )]
    NotBlockDiagonal {
        /// Declared number of blocks (action dimensions).
        blocks: usize,
        /// Declared block size (features per action).
        block_size: usize,
        /// Row of an off-block nonzero.
        row: usize,
        /// Column of an off-block nonzero.
        col: usize,
        /// Its value.
        value: f64,
    },
    /// `solve` was called with `T = 0`: `A/T` is undefined.
    #[error("the system has T = 0 tasks; set the task count before solving")]
    NoTasks,
    /// The symmetric eigensolver did not converge on `Γ`.
    #[error("the eigendecomposition of Γ did not converge")]
    EigenFailed,
    /// `A + λT·I` is not numerically positive definite. In exact arithmetic it always is for
    /// a system built from [`crate::Contribution`]s that were added (and removed at most once
    /// each); in floating point this means the system is singular to working precision
    /// (`‖A‖/(λT)` near `1/ε`), or a contribution was removed that was never added.
    #[error(
        "A + λT·I is not numerically positive definite (Cholesky pivot {pivot} of block {block} failed): it is singular to working precision, or a contribution was removed that was never added"
    )]
    NotPositiveDefinite {
        /// Block of the system (action dimension) whose factorization failed.
        block: usize,
        /// Index of the failed pivot within that block.
        pivot: usize,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = core::result::Result<T, E>;
