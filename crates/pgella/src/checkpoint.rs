//! Checkpoint and resume: the learner's whole state in a versioned file with an integrity
//! check, written atomically.
//!
//! Format (version 3): one JSON object,
//! `{"crc32": "<8 hex digits>", "format": "pgella-checkpoint", "payload": "<JSON text>", "version": 3}`.
//! `payload` is the state as JSON text inside a string, and `crc32` is the CRC-32 (IEEE, as
//! zlib's `crc32`) of that text's UTF-8 bytes, so any language verifies it with a JSON parser
//! and a CRC-32, and then parses the payload: `config` (the options), `d`, `basis` (`L`,
//! `d × k`, column-major), `tasks` (by key: `alpha`, `hessian` (`Γ`, `d × d` column-major),
//! `coefficients` (`s`), `sessions`), `system` (the incremental solver's state) and
//! `sessions`. Floats are written so that they read back bit for bit, so a resumed run
//! continues exactly as one that never stopped. Older files are refused with
//! [`CheckpointError::Older`]: version 1 (a header line `pgella-checkpoint v1 …`), and version
//! 2 (this document, before `config` held the lasso options `lasso_tolerance` and
//! `lasso_max_iterations`).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use faer::Mat;
use linalg_kron::{BasisSystem, Snapshot};
use serde::{Deserialize, Serialize};

use crate::config::ValidConfig;
use crate::error::{CheckpointError, Error, Result};
use crate::learner::{Learner, TaskState};

const MAGIC: &str = "pgella-checkpoint";
/// The checkpoint format version this build writes and the newest it reads.
pub const FORMAT_VERSION: u32 = 3;

#[derive(Serialize, Deserialize)]
struct Payload {
    config: ValidConfig,
    d: usize,
    basis: Vec<f64>,
    tasks: BTreeMap<String, TaskState>,
    system: Snapshot,
    sessions: u64,
}

/// 64-bit FNV-1a of `bytes`: the workspace's one copy. It keys each task's random streams by
/// its name, fingerprints a reproduction's configuration, and was the checksum of version 1
/// checkpoint files. Not a cryptographic hash.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

impl Learner {
    /// The checkpoint file's bytes (format version 3, see the module documentation).
    pub fn to_checkpoint_bytes(&mut self) -> Vec<u8> {
        let payload = Payload {
            config: self.config,
            d: self.d,
            basis: linalg_kron::column_major(self.basis.as_ref()),
            tasks: self.tasks.clone(),
            system: self.system.snapshot(),
            sessions: self.sessions,
        };
        let json = serde_json::to_string(&payload).expect("the learner's state serializes");
        let document = serde_json::json!({
            "format": MAGIC,
            "version": FORMAT_VERSION,
            "crc32": format!("{:08x}", crc32fast::hash(json.as_bytes())),
            "payload": json,
        });
        let mut out = serde_json::to_vec_pretty(&document).expect("a JSON document serializes");
        out.push(b'\n');
        out
    }

    /// Writes a checkpoint to `path` atomically ([`write_atomic`]), so `path` always holds a
    /// whole checkpoint.
    ///
    /// # Errors
    /// [`Error::Io`].
    pub fn checkpoint(&mut self, path: &Path) -> Result<()> {
        let bytes = self.to_checkpoint_bytes();
        let io = |source| Error::Io { path: path.to_path_buf(), source };
        write_atomic(path, &bytes).map_err(io)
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

    /// Parses checkpoint bytes (format version [`FORMAT_VERSION`]).
    ///
    /// # Errors
    /// The [`CheckpointError`] that says what is wrong.
    pub fn from_checkpoint_bytes(bytes: &[u8]) -> Result<Self, CheckpointError> {
        use CheckpointError::{Corrupted, NotACheckpoint, Truncated};
        if bytes.starts_with(MAGIC.as_bytes()) {
            return Err(CheckpointError::Older { version: 1 });
        }
        let document: serde_json::Value = serde_json::from_slice(bytes).map_err(|e| {
            if e.is_eof() {
                Truncated(e.to_string())
            } else if bytes.first().is_some_and(|b| *b == b'{') {
                Corrupted(e.to_string())
            } else {
                NotACheckpoint("neither JSON nor a version 1 header".into())
            }
        })?;
        if document.get("format").and_then(|f| f.as_str()) != Some(MAGIC) {
            return Err(NotACheckpoint("no \"format\": \"pgella-checkpoint\"".into()));
        }
        let version = document
            .get("version")
            .and_then(serde_json::Value::as_u64)
            .ok_or_else(|| Corrupted("bad version field".into()))?;
        match version.cmp(&u64::from(FORMAT_VERSION)) {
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

/// Writes `bytes` to `path` atomically: a uniquely named temporary file beside it, flushed to
/// disk, renamed over `path`, then the directory synced. A reader sees the old file or the new
/// one, never a part; two writers never share a temporary file; and a failed write or rename
/// leaves no temporary file behind. The workspace's one atomic write (the reproduction's outputs
/// and state use it too).
///
/// # Errors
/// The I/O error of creating the directory, writing, syncing or renaming.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// [`write_atomic`] for content produced piece by piece: `write` streams into a buffered writer
/// on the temporary file, which replaces `path` only if `write` succeeds (so a long output
/// never needs to be held in memory).
///
/// # Errors
/// The I/O error of `write`, or of creating, syncing or renaming the file.
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir)?;
    let name = path.file_name().map_or_else(|| "file".into(), |n| n.to_string_lossy().into_owned());
    let file = tempfile::Builder::new().prefix(&format!(".{name}.")).suffix(".tmp").tempfile_in(dir)?;
    let mut buffered = std::io::BufWriter::new(file);
    write(&mut buffered)?;
    // On any failure below the temporary file is removed when the error drops it.
    let file = buffered.into_inner().map_err(std::io::IntoInnerError::into_error)?;
    file.as_file().sync_all()?;
    file.persist(path).map_err(|e| e.error)?;
    if let Ok(d) = std::fs::File::open(dir) {
        // Persist the rename; not every platform can sync a directory.
        let _ = d.sync_all();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn fnv1a_matches_the_published_test_vectors() {
        // Fowler–Noll–Vo reference values for FNV-1a, 64 bits.
        assert_eq!(super::fnv1a(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(super::fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(super::fnv1a(b"foobar"), 0x8594_4171_f739_67e8);
    }
}
