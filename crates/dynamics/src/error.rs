//! Errors of the task samplers.

/// Why a set of parameter ranges cannot be sampled.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A range `[low, high]` that is not finite, reversed, or outside what the physics allows.
    #[error("range `{key}` = [{low}, {high}]: {why}")]
    InvalidRange {
        /// The range's field name, e.g. `k` or `l[1]`.
        key: String,
        /// Its lower end.
        low: f64,
        /// Its upper end.
        high: f64,
        /// What is wrong.
        why: &'static str,
    },
    /// A matrix or vector argument (or a result computed from finite arguments) has a NaN or
    /// infinite entry.
    #[error("{what} has a non-finite entry ({value}) at ({row}, {col})")]
    NonFinite {
        /// Which matrix.
        what: &'static str,
        /// Its row.
        row: usize,
        /// Its column.
        col: usize,
        /// The entry.
        value: f64,
    },
    /// A fixed parameter outside what the physics allows.
    #[error("`{key}` = {value}: {why}")]
    InvalidParameter {
        /// The field name, e.g. `dt`.
        key: String,
        /// Its value.
        value: f64,
        /// What is wrong.
        why: &'static str,
    },
    /// [`crate::Episode::step`] when there is no episode to step: before the first `reset`, or
    /// after the episode ended.
    #[error("{0}: call reset first")]
    NoEpisode(&'static str),
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, Error>;

/// What a parameter must be.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Sign {
    /// `> 0` (masses, lengths, inertias, stiffness, the time step).
    Positive,
    /// `≥ 0` (damping, drag).
    NonNegative,
}

impl Sign {
    fn holds(self, v: f64) -> bool {
        match self {
            Self::Positive => v > 0.0,
            Self::NonNegative => v >= 0.0,
        }
    }
    fn why(self) -> &'static str {
        match self {
            Self::Positive => "must be finite and > 0",
            Self::NonNegative => "must be finite and ≥ 0",
        }
    }
}

/// Checks a range: both ends finite, `low ≤ high`, and both ends of the given sign.
pub(crate) fn range(key: &str, r: [f64; 2], sign: Sign) -> Result<()> {
    let invalid = |why| Err(Error::InvalidRange { key: key.to_string(), low: r[0], high: r[1], why });
    if !(r[0].is_finite() && r[1].is_finite()) {
        return invalid("both ends must be finite");
    }
    if r[0] > r[1] {
        return invalid("the lower end exceeds the upper end");
    }
    if !sign.holds(r[0]) {
        return invalid(sign.why());
    }
    Ok(())
}

/// Checks a fixed parameter: finite and of the given sign.
pub(crate) fn parameter(key: &str, value: f64, sign: Sign) -> Result<()> {
    if value.is_finite() && sign.holds(value) {
        Ok(())
    } else {
        Err(Error::InvalidParameter { key: key.to_string(), value, why: sign.why() })
    }
}

/// The first non-finite entry of `m`, as an error about `what`.
pub(crate) fn finite_matrix(what: &'static str, m: &faer::Mat<f64>) -> Result<()> {
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            if !m[(i, j)].is_finite() {
                return Err(Error::NonFinite { what, row: i, col: j, value: m[(i, j)] });
            }
        }
    }
    Ok(())
}

/// The longest control period any system accepts, s: longer periods are no control problem
/// (and would make the stiff systems' RK4 substeps explode).
pub const MAX_DT: f64 = 1.0;

/// Checks a time step: finite, `> 0` and at most `max`.
pub(crate) fn time_step(value: f64, max: f64) -> Result<()> {
    parameter("dt", value, Sign::Positive)?;
    if value > max {
        return Err(Error::InvalidParameter {
            key: "dt".into(),
            value,
            why: "exceeds the longest time step allowed",
        });
    }
    Ok(())
}
