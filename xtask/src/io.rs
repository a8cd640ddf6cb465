//! Output files, written atomically with [`records::write_atomic`] (the workspace's one atomic
//! write: a uniquely named temporary file beside the target, flushed, renamed over it, the
//! directory synced, and no temporary file left behind on failure).

use std::path::Path;

use anyhow::Context;

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    records::write_atomic(path, bytes).with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_write_leaves_no_temporary_file_and_the_old_content() {
        let dir = std::env::temp_dir().join(format!("pgella-io-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let file = dir.join("out.csv");
        write_atomic(&file, b"first").unwrap();
        write_atomic(&file, b"second").unwrap();
        assert_eq!(std::fs::read(&file).unwrap(), b"second");
        // A target that is a non-empty directory cannot be replaced by a file.
        let blocked = dir.join("blocked");
        std::fs::create_dir_all(blocked.join("inside")).unwrap();
        let message = format!("{:#}", write_atomic(&blocked, b"x").unwrap_err());
        assert!(message.contains("blocked"), "{message}");
        let names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names.len(), 2, "only out.csv and blocked/ remain: {names:?}");
        let _ = std::fs::remove_dir_all(dir);
    }
}
