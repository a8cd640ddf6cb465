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
    #[error("task `{task}`: basis update failed: {source}{cause}")]
    Basis {
        /// The task key.
        task: String,
        /// The cause.
        source: linalg_kron::Error,
        /// The input whose scale made it fail, where that is the reason (empty otherwise): `"; Γ's
        /// largest entry is 1e300 …"`.
        cause: String,
    },
    /// The basis system could not be set up (before any task).
    #[error("basis system: {0}")]
    System(linalg_kron::Error),
    /// The coefficient lasso failed.
    #[error("task `{task}`: coefficient lasso failed: {source}{cause}")]
    Lasso {
        /// The task key.
        task: String,
        /// The cause.
        source: lasso::Error,
        /// The input whose scale made it fail, where that is the reason (empty otherwise): `"; Γ's
        /// largest entry is 1e300 …"`.
        cause: String,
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
    #[error("checkpoint {}: {source}", path.display())]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        source: CheckpointError,
    },
}

/// Why checkpoint bytes do not restore a learner.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum CheckpointError {
    /// Not a PG-ELLA checkpoint at all.
    #[error("not a PG-ELLA checkpoint ({0})")]
    NotACheckpoint(String),
    /// Written by a newer version of the format.
    #[error("written by a newer version (format v{version}); this build reads v{}", crate::FORMAT_VERSION)]
    Newer {
        /// The file's format version.
        version: u64,
    },
    /// Of an older version of the format, which this build no longer reads.
    #[error("format v{version}, which this build no longer reads (it reads v{})", crate::FORMAT_VERSION)]
    Older {
        /// The file's format version.
        version: u64,
    },
    /// The file ends early.
    #[error("truncated: {0}")]
    Truncated(String),
    /// The bytes are damaged: unparsable, or the checksum does not match.
    #[error("corrupted: {0}")]
    Corrupted(String),
    /// Intact, but describes no valid learner (sizes that disagree, non-finite entries).
    #[error("inconsistent: {0}")]
    Inconsistent(String),
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = core::result::Result<T, E>;
