//! The run's state files under `DIR/state/`: each one envelope of the workspace's checksummed
//! format ([`records::envelope`]), a header line and its body as JSON:
//!
//! ```text
//! pgella-state v3 unit=seed0-pg config=<16 hex digits> crc32=<8 hex digits> bytes=<n>
//! {...}
//! ```
//!
//! `unit` is the file's own name without `.json` (so a file copied or swapped onto another
//! unit's name is refused), `config` the fingerprint of the run's experiment (its every key,
//! the base seed included), `crc32` the CRC-32 of the body and `bytes` its length. A file that
//! fails any of these is an error naming the file and what differs; `--resume` never uses it.
//!
//! Version 3 changed only what `config` fingerprints: the experiment with its `[pgella]`
//! table. A version 2 file is still read when its `config` is the fingerprint of the same
//! experiment in version 2's shape ([`Fingerprint::v2`]).

use std::path::Path;

use anyhow::{Context, bail};
use records::envelope::{EnvelopeError, Header};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::io::write_atomic;

const MAGIC: &str = "pgella-state";
/// The state format this build writes. Version 2: every unit records its wall time and every
/// curve its per-task values (files of version 1, which might lack them, are refused).
/// Version 3: the fingerprint is of the experiment with its `[pgella]` table.
const VERSION: u32 = 3;

/// The fingerprints of one experiment that a state file may record: the run's configuration,
/// its every key and its base seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fingerprint {
    /// The FNV-1a of the experiment's JSON: what this build's files record.
    pub current: u64,
    /// What a version 2 file recorded for the same experiment, if it has version 2's shape
    /// (`config::v2`).
    pub v2: Option<u64>,
}

impl Fingerprint {
    /// Whether a file of format `version` whose header records `config` is of this experiment.
    pub fn accepts(&self, version: u32, config: u64) -> bool {
        match version {
            VERSION => config == self.current,
            2 => self.v2 == Some(config),
            _ => false,
        }
    }
}

/// The unit a state file holds: its file name without `.json`.
fn unit_of(path: &Path) -> anyhow::Result<String> {
    let name = path.file_name().with_context(|| format!("{} has no file name", path.display()))?;
    let name = name.to_string_lossy();
    Ok(name.strip_suffix(".json").unwrap_or(&name).to_string())
}

/// Writes `value` to `path` atomically, in an envelope that records the experiment's
/// fingerprint.
pub fn save<T: Serialize>(path: &Path, fingerprint: Fingerprint, value: &T) -> anyhow::Result<()> {
    let body = serde_json::to_string(value)?;
    let config = format!("{:016x}", fingerprint.current);
    let unit = unit_of(path)?;
    write_atomic(
        path,
        &records::envelope::seal(MAGIC, VERSION, &[("unit", &unit), ("config", &config)], body.as_bytes()),
    )
}

/// Reads the state at `path` when resuming and it exists; `None` otherwise.
///
/// # Errors
/// When the file cannot be read, is not a state file of a version this build reads, holds
/// another unit, was written by a run of another configuration, or fails its length or
/// checksum.
pub fn load<T: DeserializeOwned>(
    path: &Path,
    resume: bool,
    fingerprint: Fingerprint,
) -> anyhow::Result<Option<T>> {
    if !resume || !path.exists() {
        return Ok(None);
    }
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let value = parse(&bytes, &unit_of(path)?, fingerprint).with_context(|| {
        format!("{} cannot be resumed from; remove it (or rerun without --resume)", path.display())
    })?;
    Ok(Some(value))
}

fn parse<T: DeserializeOwned>(bytes: &[u8], unit: &str, fingerprint: Fingerprint) -> anyhow::Result<T> {
    let (header, body) = Header::parse(bytes, MAGIC).map_err(|e| match e {
        EnvelopeError::NotThisFormat { .. } if !bytes.contains(&b'\n') => anyhow::anyhow!("no header line"),
        EnvelopeError::NotThisFormat { .. } => {
            anyhow::anyhow!("not a state file of this version (written before state files had a checksum?)")
        }
        other => anyhow::anyhow!(other),
    })?;
    if !(2..=VERSION).contains(&header.version) {
        bail!("state format \"v{}\", this build reads v2 and v{VERSION}", header.version);
    }
    let field = |name: &str| header.field(name).with_context(|| format!("the header lacks `{name}`"));
    let written_unit = field("unit")?;
    if written_unit != unit {
        bail!("it holds unit `{written_unit}`, not `{unit}` (copied from another file?)");
    }
    let config = u64::from_str_radix(field("config")?, 16).context("bad `config` field")?;
    if !fingerprint.accepts(header.version, config) {
        bail!(
            "it was written by a run of another configuration or base seed (fingerprint {config:016x}, this run {:016x})",
            fingerprint.current
        );
    }
    header.verify(body)?;
    serde_json::from_slice(body).context("its body is not the expected state")
}

/// The format version and configuration fingerprint a state file's header names, if it has a
/// readable header.
pub fn written_by(path: &Path) -> Option<(u32, u64)> {
    use std::io::BufRead as _;
    let mut line = String::new();
    std::io::BufReader::new(std::fs::File::open(path).ok()?).read_line(&mut line).ok()?;
    let (header, _) = Header::parse(line.as_bytes(), MAGIC).ok()?;
    Some((header.version, u64::from_str_radix(header.field("config")?, 16).ok()?))
}

/// The CRC-32 of a file's bytes (to tie the learner's checkpoint to the progress file).
pub fn file_crc(path: &Path) -> anyhow::Result<u32> {
    Ok(crc32fast::hash(&std::fs::read(path).with_context(|| format!("reading {}", path.display()))?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_byte_of_a_state_file_is_checked() {
        let dir = std::env::temp_dir().join(format!("pgella-state-{}", std::process::id()));
        let path = dir.join("seed0-pg.json");
        let fp = |current| Fingerprint { current, v2: Some(7) };
        save(&path, fp(42), &vec![1.5, -2.25, 3.0]).unwrap();
        assert_eq!(load::<Vec<f64>>(&path, true, fp(42)).unwrap(), Some(vec![1.5, -2.25, 3.0]));
        assert_eq!(load::<Vec<f64>>(&path, false, fp(42)).unwrap(), None);
        let error =
            |p: &Path, current: u64| format!("{:#}", load::<Vec<f64>>(p, true, fp(current)).unwrap_err());
        assert!(error(&path, 43).contains("another configuration"));
        let good = std::fs::read(&path).unwrap();
        // Every single-byte change anywhere in the file is refused.
        for i in 0..good.len() {
            let mut bad = good.clone();
            bad[i] = if bad[i] == b'7' { b'8' } else { b'7' };
            std::fs::write(&path, &bad).unwrap();
            assert!(load::<Vec<f64>>(&path, true, fp(42)).is_err(), "byte {i} changed and accepted");
        }
        // A file copied onto another unit's name.
        std::fs::write(&path, &good).unwrap();
        let other = dir.join("seed1-pg.json");
        std::fs::copy(&path, &other).unwrap();
        assert!(error(&other, 42).contains("holds unit `seed0-pg`, not `seed1-pg`"));
        // A file of the old format, without a header.
        std::fs::write(&path, "[1.5,-2.25,3.0]").unwrap();
        assert!(error(&path, 42).contains("no header line"));
        std::fs::write(&path, "{\"config\":42}\n[1.5]").unwrap();
        assert!(error(&path, 42).contains("not a state file of this version"));
        // A file of version 2 is read when it records the experiment's v2 fingerprint (7 here)
        // and refused when it records this version's; version 1 is refused.
        let text = String::from_utf8(good).unwrap();
        let older = |version: u32, config: &str| {
            let header = format!("{MAGIC} v{version} unit=seed0-pg config={config} ");
            text.replacen(&format!("{MAGIC} v{VERSION} unit=seed0-pg config={:016x} ", 42), &header, 1)
        };
        std::fs::write(&path, older(2, "0000000000000007")).unwrap();
        assert_eq!(load::<Vec<f64>>(&path, true, fp(42)).unwrap(), Some(vec![1.5, -2.25, 3.0]));
        assert_eq!(written_by(&path), Some((2, 7)));
        let none = Fingerprint { current: 42, v2: None };
        assert!(
            format!("{:#}", load::<Vec<f64>>(&path, true, none).unwrap_err())
                .contains("another configuration")
        );
        std::fs::write(&path, older(2, &format!("{:016x}", 42))).unwrap();
        assert!(error(&path, 42).contains("another configuration"), "{}", error(&path, 42));
        std::fs::write(&path, older(1, "0000000000000007")).unwrap();
        assert!(
            error(&path, 42).contains("state format \"v1\", this build reads v2 and v3"),
            "{}",
            error(&path, 42)
        );
        let _ = std::fs::remove_dir_all(dir);
    }
}

/// The committed runs under `results/` were saved in state format v2: each domain's folder
/// (and each committed study's variant folder, in `study::tests`) still examines as the
/// complete run of its experiment file
/// (every state file read, checksum and fingerprint included), so `--resume` on them writes
/// their outputs without computing anything.
#[cfg(test)]
mod committed {
    use std::path::Path;

    use crate::experiment::earlier::{Found, examine};
    use crate::experiment::{ValidExperiment, experiment_path};

    fn results() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../results")
    }

    #[test]
    fn the_committed_domains_state_is_still_read() {
        for domain in ["sm", "cp", "3cp", "quad", "linear"] {
            let domain: dynamics::Domain = domain.parse().unwrap();
            let experiment = ValidExperiment::load(&experiment_path(domain)).unwrap();
            let folder = results().join(domain.name());
            let found = examine(&experiment, &folder);
            assert!(matches!(found, Ok(Found::Complete { .. })), "{}: {found:?}", folder.display());
        }
    }
}
