//! Checkpoint and resume: the learner's whole state in a versioned file with an integrity
//! check, written atomically.
//!
//! Format (version 4): the workspace's checksummed envelope ([`records::envelope`]), a header
//! line and the state as JSON,
//!
//! ```text
//! pgella-checkpoint v4 crc32=<8 hex digits> bytes=<n>
//! {"config": …, "d": …, "basis": …, "tasks": …, "system": …, "sessions": …}
//! ```
//!
//! `crc32` is the CRC-32 (IEEE, as zlib's `crc32`) of the JSON's bytes and `bytes` their
//! number, so any language verifies a checkpoint with a line split and a CRC-32, and then
//! parses the JSON: `config` (the options), `d`, `basis` (`L`, `d × k`, column-major), `tasks`
//! (by key: `alpha`, `hessian` (`Γ`, `d × d` column-major), `coefficients` (`s`), `sessions`),
//! `system` (the incremental solver's state) and `sessions`. Floats are written so that they
//! read back bit for bit, so a resumed run continues exactly as one that never stopped.
//!
//! Version 3 (one JSON document `{"crc32", "format": "pgella-checkpoint", "payload",
//! "version": 3}` whose `payload` is the same JSON as text) is still read, to the same learner.
//! Older files are refused with [`CheckpointError::Older`]: version 1 (a header line
//! `pgella-checkpoint v1 fnv1a64=…`), and version 2 (version 3's document, before `config`
//! held the lasso options `lasso_tolerance` and `lasso_max_iterations`).

use std::collections::BTreeMap;
use std::path::Path;

use faer::Mat;
use linalg_kron::{BasisSystem, Snapshot};
use records::envelope::{EnvelopeError, Header};
use serde::{Deserialize, Serialize};

use crate::config::ValidConfig;
use crate::error::{CheckpointError, Error, Result};
use crate::learner::{Learner, TaskState};

const MAGIC: &str = "pgella-checkpoint";
/// The checkpoint format version this build writes and the newest it reads.
pub const FORMAT_VERSION: u32 = 4;
/// The version of the JSON document format, which this build still reads.
const DOCUMENT_VERSION: u64 = 3;

#[derive(Serialize, Deserialize)]
struct Payload {
    config: ValidConfig,
    d: usize,
    basis: Vec<f64>,
    tasks: BTreeMap<String, TaskState>,
    system: Snapshot,
    sessions: u64,
}

impl Learner {
    /// The checkpoint file's bytes (format version 4, see the module documentation).
    pub fn to_checkpoint_bytes(&mut self) -> Vec<u8> {
        let payload = Payload {
            config: self.config,
            d: self.d,
            basis: linalg_kron::column_major(self.basis.as_ref()),
            tasks: self.tasks.clone(),
            system: self.system.snapshot(),
            sessions: self.sessions,
        };
        let mut json = serde_json::to_string(&payload).expect("the learner's state serializes");
        // The body ends with a newline, so that the file does.
        json.push('\n');
        records::envelope::seal(MAGIC, FORMAT_VERSION, &[], json.as_bytes())
    }

    /// Writes a checkpoint to `path` atomically ([`records::write_atomic`]), so `path` always holds a
    /// whole checkpoint.
    ///
    /// # Errors
    /// [`Error::Io`].
    pub fn checkpoint(&mut self, path: &Path) -> Result<()> {
        let bytes = self.to_checkpoint_bytes();
        let io = |source| Error::Io { path: path.to_path_buf(), source };
        records::write_atomic(path, &bytes).map_err(io)
    }

    /// Reads a checkpoint written by [`Learner::checkpoint`].
    ///
    /// # Errors
    /// [`Error::Io`] if it cannot be read; [`Error::Checkpoint`] if it is not a checkpoint, was
    /// written by a newer version, is truncated, fails its integrity check, or is inconsistent.
    pub fn restore(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
        Self::from_checkpoint_bytes(&bytes)
            .map_err(|source| Error::Checkpoint { path: path.to_path_buf(), source })
    }

    /// Parses checkpoint bytes (format version [`FORMAT_VERSION`], or the JSON document of
    /// version 3).
    ///
    /// # Errors
    /// The [`CheckpointError`] that says what is wrong.
    pub fn from_checkpoint_bytes(bytes: &[u8]) -> Result<Self, CheckpointError> {
        use CheckpointError::{Corrupted, NotACheckpoint, Truncated};
        if bytes.first() == Some(&b'{') {
            return Self::from_document(bytes);
        }
        let (header, body) = Header::parse(bytes, MAGIC).map_err(|e| match e {
            EnvelopeError::NotThisFormat { .. } => {
                NotACheckpoint("neither a `pgella-checkpoint` header nor JSON".into())
            }
            other => Corrupted(other.to_string()),
        })?;
        match header.version.cmp(&FORMAT_VERSION) {
            std::cmp::Ordering::Greater => {
                return Err(CheckpointError::Newer { version: header.version.into() });
            }
            std::cmp::Ordering::Less => {
                return Err(CheckpointError::Older { version: header.version.into() });
            }
            std::cmp::Ordering::Equal => {}
        }
        header.verify(body).map_err(|e| match e {
            EnvelopeError::Length { expected, actual } if actual < expected => Truncated(e.to_string()),
            other => Corrupted(other.to_string()),
        })?;
        Self::from_payload(serde_json::from_slice(body).map_err(|e| Corrupted(e.to_string()))?)
    }

    /// Parses a checkpoint of the JSON document format (version 3; versions 2 and newer
    /// documents are refused by their number).
    fn from_document(bytes: &[u8]) -> Result<Self, CheckpointError> {
        use CheckpointError::{Corrupted, NotACheckpoint, Truncated};
        let document: serde_json::Value = serde_json::from_slice(bytes)
            .map_err(|e| if e.is_eof() { Truncated(e.to_string()) } else { Corrupted(e.to_string()) })?;
        if document.get("format").and_then(|f| f.as_str()) != Some(MAGIC) {
            return Err(NotACheckpoint("no \"format\": \"pgella-checkpoint\"".into()));
        }
        let version = document
            .get("version")
            .and_then(serde_json::Value::as_u64)
            .ok_or_else(|| Corrupted("bad version field".into()))?;
        match version.cmp(&DOCUMENT_VERSION) {
            std::cmp::Ordering::Greater => return Err(CheckpointError::Newer { version }),
            std::cmp::Ordering::Less => return Err(CheckpointError::Older { version }),
            std::cmp::Ordering::Equal => {}
        }
        let crc = document
            .get("crc32")
            .and_then(|c| c.as_str())
            .and_then(|c| u32::from_str_radix(c, 16).ok())
            .ok_or_else(|| Corrupted("bad crc32 field".into()))?;
        let payload = document
            .get("payload")
            .and_then(|p| p.as_str())
            .ok_or_else(|| Corrupted("no payload text".into()))?;
        if crc32fast::hash(payload.as_bytes()) != crc {
            return Err(Corrupted("the checksum does not match".into()));
        }
        Self::from_payload(serde_json::from_str(payload).map_err(|e| Corrupted(e.to_string()))?)
    }

    /// The learner a checksummed payload describes, after checking that it is consistent.
    fn from_payload(payload: Payload) -> Result<Self, CheckpointError> {
        use CheckpointError::Inconsistent;
        let k = payload.config.get().k;
        if payload.basis.len() != payload.d * k || payload.basis.iter().any(|v| !v.is_finite()) {
            return Err(Inconsistent("the basis does not have d × k finite entries".into()));
        }
        let system = BasisSystem::restore(&payload.system)
            .ok_or_else(|| Inconsistent("the basis system does not restore".into()))?;
        if system.dim() != payload.d || system.latent_dim() != k || system.task_count() != payload.tasks.len()
        {
            return Err(Inconsistent("the basis system does not match the learner".into()));
        }
        let d = payload.d;
        for (key, task) in &payload.tasks {
            let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
            if task.alpha.len() != d || task.hessian.len() != d * d || task.coefficients.len() != k {
                return Err(Inconsistent(format!(
                    "task `{key}` has α of {}, Γ of {} and s of {} entries, not {d}, {} and {k}",
                    task.alpha.len(),
                    task.hessian.len(),
                    task.coefficients.len(),
                    d * d
                )));
            }
            if !(finite(&task.alpha) && finite(&task.hessian) && finite(&task.coefficients)) {
                return Err(Inconsistent(format!("task `{key}` has a non-finite entry")));
            }
        }
        Ok(Learner {
            config: payload.config,
            d,
            basis: Mat::from_fn(d, k, |i, j| payload.basis[i + j * d]),
            tasks: payload.tasks,
            system,
            sessions: payload.sessions,
        })
    }
}
