//! The crate's error type.

use std::path::PathBuf;

/// What can go wrong in a PG-ELLA session, its configuration, or a checkpoint.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A configuration field is out of range.
    #[error("invalid configuration: field `{field}` = {value}: {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// Its value, printed.
        value: String,
        /// What it must be.
        reason: &'static str,
    },
    /// The session's data do not fit the learner.
    #[error("task `{task}`: {what}")]
    Input {
        /// The task key.
        task: String,
        /// What is wrong.
        what: String,
    },
    /// The basis system rejected the session.
    #[error("task `{task}`: basis update failed: {source}")]
    Basis {
        /// The task key.
        task: String,
        /// The cause.
        source: linalg_kron::Error,
    },
    /// The coefficient lasso failed.
    #[error("task `{task}`: coefficient lasso failed: {source}")]
    Lasso {
        /// The task key.
        task: String,
        /// The cause.
        source: lasso::Error,
    },
    /// The base learner failed.
    #[error("task `{task}`: base learner failed: {source}")]
    BaseLearner {
        /// The task key.
        task: String,
        /// The cause.
        source: policy_gradient::Error,
    },
    /// Reading or writing a checkpoint failed.
    #[error("checkpoint {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A checkpoint file is not one this version can read.
    #[error("checkpoint {}: {reason}", path.display())]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = core::result::Result<T, E>;
