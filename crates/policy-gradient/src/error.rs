//! The crate's error type.

/// What can be wrong with a batch or a request to an estimator.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A trajectory summary holds a NaN or an infinity.
    #[error("trajectory {trajectory} of the batch has a non-finite {what}")]
    NonFinite {
        /// Index of the trajectory.
        trajectory: usize,
        /// Which quantity (`"return"`, `"score"`, `"features"`).
        what: &'static str,
    },
    /// The eNAC regression has `d + 1` unknowns and needs at least as many trajectories, unless
    /// a ridge is set.
    #[error("eNAC needs at least {needed} trajectories for {needed} unknowns without a ridge, got {got}")]
    TooFewTrajectories {
        /// Trajectories in the batch.
        got: usize,
        /// `d + 1`.
        needed: usize,
    },
    /// The return-weighted Hessian needs non-positive returns (paper Sec. 4.2.1).
    #[error("the return-weighted Hessian needs R(τ) ≤ 0, but trajectory {trajectory} has R = {value}")]
    PositiveReturn {
        /// Index of the trajectory.
        trajectory: usize,
        /// Its average reward `R(τ)`.
        value: f64,
    },
    /// A size disagrees with what the policy or environment implies: a trajectory's score or
    /// feature sums of another policy, a batch of horizon 0, or a policy that does not fit the
    /// environment.
    #[error("{what} has size {got}, expected {expected}")]
    Dimension {
        /// What was measured (e.g. `"trajectory 3's score sum"`, `"the policy's features"`).
        what: &'static str,
        /// Its size.
        got: usize,
        /// The size the policy or environment implies.
        expected: usize,
    },
    /// A quantity overflowed although its inputs were finite (e.g. the KL step's `dᵀF̂d` for
    /// returns of order 1e200, when even the rescaled form cannot be computed).
    #[error("{what} is not representable (overflow); rescale the rewards")]
    Overflow {
        /// What overflowed.
        what: &'static str,
    },
    /// The batch is empty.
    #[error("the batch holds no trajectories")]
    EmptyBatch,
    /// A request would hold more numbers than [`crate::MAX_BATCH_ENTRIES`]: refused before
    /// anything is allocated.
    #[error("{what} = {value} is too large: a batch holds at most {limit} numbers")]
    TooLarge {
        /// Which size (`"trajectories × (2d + n²)"`, `"horizon × (n + 2m)"`, …).
        what: &'static str,
        /// Its value (saturated at `u128::MAX`).
        value: u128,
        /// The limit.
        limit: usize,
    },
    /// An estimator's own setting is out of range (eNAC's ridge, the Hessian's ridge).
    #[error("invalid estimator setting: {what} = {value}: must be finite and ≥ 0")]
    InvalidEstimator {
        /// Which setting.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// eNAC's least-squares regression gave a non-finite solution from finite inputs (a
    /// rank-deficient design beyond what the column scaling and the ridge absorb).
    #[error("the eNAC regression's solution is not finite; add a ridge or more trajectories")]
    RegressionFailed,
    /// A policy parameter is not finite, or a standard deviation not positive.
    #[error("invalid policy: {what}")]
    InvalidPolicy {
        /// What is wrong.
        what: &'static str,
    },
    /// A step size or trust region is not finite and positive.
    #[error("invalid step {what} = {value}")]
    InvalidStep {
        /// Which parameter.
        what: &'static str,
        /// Its value.
        value: f64,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = core::result::Result<T, E>;
