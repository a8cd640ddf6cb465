//! The run's state files under `DIR/state/`. Each is one header line, then its body as JSON:
//!
//! ```text
//! pgella-state v1 unit=seed0-pg config=<16 hex digits> crc32=<8 hex digits> bytes=<n>
//! {...}
//! ```
//!
//! `unit` is the file's own name without `.json` (so a file copied or swapped onto another
//! unit's name is refused), `config` the fingerprint of the run's experiment (its every key,
//! the base seed included), `crc32` the CRC-32 of the body and `bytes` its length. A file that
//! fails any of these is an error naming the file and what differs; `--resume` never uses it.

use std::path::Path;

use anyhow::{Context, bail};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::io::write_atomic;

const MAGIC: &str = "pgella-state";
/// The state format. Version 2: every unit records its wall time and every curve its per-task
/// values; files of version 1, which might lack them, are refused.
const VERSION: u32 = 2;

/// The unit a state file holds: its file name without `.json`.
fn unit_of(path: &Path) -> anyhow::Result<String> {
    let name = path.file_name().with_context(|| format!("{} has no file name", path.display()))?;
    let name = name.to_string_lossy();
    Ok(name.strip_suffix(".json").unwrap_or(&name).to_string())
}

/// Writes `value` to `path` atomically, with its header.
pub fn save<T: Serialize>(path: &Path, fingerprint: u64, value: &T) -> anyhow::Result<()> {
    let body = serde_json::to_string(value)?;
    let header = format!(
        "{MAGIC} v{VERSION} unit={} config={fingerprint:016x} crc32={:08x} bytes={}\n",
        unit_of(path)?,
        crc32fast::hash(body.as_bytes()),
        body.len()
    );
    write_atomic(path, (header + &body).as_bytes())
}

/// Reads the state at `path` when resuming and it exists; `None` otherwise.
///
/// # Errors
/// When the file cannot be read, is not a state file of this version, holds another unit,
/// was written by a run of another configuration, or fails its length or checksum.
pub fn load<T: DeserializeOwned>(path: &Path, resume: bool, fingerprint: u64) -> anyhow::Result<Option<T>> {
    if !resume || !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let value = parse(&text, &unit_of(path)?, fingerprint).with_context(|| {
        format!("{} cannot be resumed from; remove it (or rerun without --resume)", path.display())
    })?;
    Ok(Some(value))
}

fn parse<T: DeserializeOwned>(text: &str, unit: &str, fingerprint: u64) -> anyhow::Result<T> {
    let (header, body) = text.split_once('\n').context("no header line")?;
    let mut fields = header.split(' ');
    if fields.next() != Some(MAGIC) {
        bail!("not a state file of this version (written before state files had a checksum?)");
    }
    let version = fields.next().unwrap_or("");
    if version != format!("v{VERSION}") {
        bail!("state format {version:?}, expected v{VERSION}");
    }
    let mut field = |name: &str| -> anyhow::Result<&str> {
        fields
            .next()
            .and_then(|f| f.strip_prefix(name)?.strip_prefix('='))
            .with_context(|| format!("the header lacks `{name}`"))
    };
    let written_unit = field("unit")?;
    if written_unit != unit {
        bail!("it holds unit `{written_unit}`, not `{unit}` (copied from another file?)");
    }
    let config = u64::from_str_radix(field("config")?, 16).context("bad `config` field")?;
    if config != fingerprint {
        bail!(
            "it was written by a run of another configuration or base seed (fingerprint {config:016x}, this run {fingerprint:016x})"
        );
    }
    let crc = u32::from_str_radix(field("crc32")?, 16).context("bad `crc32` field")?;
    let bytes: usize = field("bytes")?.parse().context("bad `bytes` field")?;
    if body.len() != bytes {
        bail!("its body has {} bytes, the header says {bytes} (truncated or edited)", body.len());
    }
    if crc32fast::hash(body.as_bytes()) != crc {
        bail!("its checksum does not match (corrupted or edited)");
    }
    serde_json::from_str(body).context("its body is not the expected state")
}

/// The configuration fingerprint a state file's header names, if it has a readable header.
pub fn written_by(path: &Path) -> Option<u64> {
    use std::io::BufRead as _;
    let mut line = String::new();
    std::io::BufReader::new(std::fs::File::open(path).ok()?).read_line(&mut line).ok()?;
    let field = line.split(' ').find_map(|f| f.strip_prefix("config="))?;
    u64::from_str_radix(field.trim(), 16).ok()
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
        save(&path, 42, &vec![1.5, -2.25, 3.0]).unwrap();
        assert_eq!(load::<Vec<f64>>(&path, true, 42).unwrap(), Some(vec![1.5, -2.25, 3.0]));
        assert_eq!(load::<Vec<f64>>(&path, false, 42).unwrap(), None);
        let error = |p: &Path, fp: u64| format!("{:#}", load::<Vec<f64>>(p, true, fp).unwrap_err());
        assert!(error(&path, 43).contains("another configuration"));
        let good = std::fs::read(&path).unwrap();
        // Every single-byte change anywhere in the file is refused.
        for i in 0..good.len() {
            let mut bad = good.clone();
            bad[i] = if bad[i] == b'7' { b'8' } else { b'7' };
            std::fs::write(&path, &bad).unwrap();
            assert!(load::<Vec<f64>>(&path, true, 42).is_err(), "byte {i} changed and accepted");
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
        // A file of an earlier version, intact otherwise.
        let text = String::from_utf8(good).unwrap();
        std::fs::write(&path, text.replacen(&format!("{MAGIC} v{VERSION} "), &format!("{MAGIC} v1 "), 1))
            .unwrap();
        assert!(error(&path, 42).contains("state format \"v1\", expected v2"), "{}", error(&path, 42));
        let _ = std::fs::remove_dir_all(dir);
    }
}
