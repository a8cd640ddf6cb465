//! The crate's error type.

/// What can be wrong with a Lasso problem, or with its solution.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An input has a NaN or infinite entry.
    #[error("{what} has a non-finite entry at index {index}: {value}")]
    NonFinite {
        /// Which input (`"q"`, `"c"`, `"x"`, `"y"`, `"warm_start"`, …).
        what: &'static str,
        /// Linear (column-major) index of the first bad entry.
        index: usize,
        /// The bad value.
        value: f64,
    },
    /// A penalty (or the constant term `‖y‖²`) is negative or not finite.
    #[error("{what} must be finite and ≥ 0, got {value}")]
    InvalidPenalty {
        /// Which parameter.
        what: &'static str,
        /// The bad value.
        value: f64,
    },
    /// The elastic net's mixing parameter is outside `(0, 1]`.
    #[error(
        "l1_ratio = {value}: must lie in (0, 1] (1 is the lasso; 0 would be ridge regression, which this solver does not do)"
    )]
    InvalidL1Ratio {
        /// The bad value.
        value: f64,
    },
    /// The design-matrix form has no samples: its objective `(1/2n)‖y − Xw‖²` is undefined.
    #[error("the problem has no samples (n_samples = 0): its objective is undefined")]
    NoSamples,
    /// Two inputs disagree in size.
    #[error("{what} has length {got}, expected {expected}")]
    DimensionMismatch {
        /// Which input.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The length the other inputs imply.
        expected: usize,
    },
    /// `Q` is not symmetric positive semi-definite: a negative diagonal, an asymmetric pair, a
    /// `2 × 2` principal minor that is negative, or a Cholesky factorization of `Q + δI` that
    /// breaks down (a negative eigenvalue below `−δ`, `δ = 1e-10 · k · max|Q|`).
    #[error("Q is not symmetric positive semi-definite: {reason} (at {row}, {col})")]
    NotPositiveSemiDefinite {
        /// Which test failed.
        reason: &'static str,
        /// Row of the offending entry.
        row: usize,
        /// Column of the offending entry.
        col: usize,
    },
    /// The objective is unbounded below: coordinate `coordinate` has no curvature
    /// (`Q_jj = 0`) but a linear term larger than the penalty.
    #[error(
        "the objective is unbounded below along coordinate {coordinate} (Q_jj = 0, |2c_j| = {slope:e} > μ)"
    )]
    Unbounded {
        /// The coordinate.
        coordinate: usize,
        /// `|2 c_j|`.
        slope: f64,
    },
    /// A quantity that is nonnegative for a valid problem (the duality gap, or the residual
    /// `‖y − Xs‖²` of the Gram form) came out negative: `Q` is not positive semi-definite, or
    /// the constant `‖y‖²` passed to the Gram form is smaller than `cᵀQ⁺c`.
    #[error(
        "a gap or residual came out negative ({gap:e}): Q is not PSD, or the constant ‖y‖² is smaller than cᵀQ⁺c"
    )]
    NegativeGap {
        /// The gap.
        gap: f64,
    },
    /// The solver stopped at its iteration limit before the duality gap met the tolerance.
    #[error("not converged after {iterations} sweeps: duality gap {gap:e} above tolerance {tolerance:e}")]
    NotConverged {
        /// Sweeps performed.
        iterations: usize,
        /// Gap reached (or KKT violation when the penalty is zero).
        gap: f64,
        /// The tolerance it was held to.
        tolerance: f64,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = core::result::Result<T, E>;

pub(crate) fn check_finite(what: &'static str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(Error::NonFinite { what, index, value: values[index] }),
        None => Ok(()),
    }
}

pub(crate) fn check_len(what: &'static str, got: usize, expected: usize) -> Result<()> {
    if got == expected { Ok(()) } else { Err(Error::DimensionMismatch { what, got, expected }) }
}

pub(crate) fn check_penalty(what: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value >= 0.0 { Ok(()) } else { Err(Error::InvalidPenalty { what, value }) }
}
