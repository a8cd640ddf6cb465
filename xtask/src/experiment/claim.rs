//! Claims on units of work, so that several processes writing into one output directory (the
//! shards of a run, on one machine or on many sharing a filesystem) never compute or write the
//! same unit.
//!
//! A unit is claimed by creating its lock file exclusively (`O_CREAT | O_EXCL`, atomic on local
//! filesystems and on NFS v3 and later). The lock records the host, the process and a random
//! token, and its modification time is refreshed every [`stale_after`]` / 4` by a heartbeat
//! thread while the claim is held. A lock is stale, and is taken over, when its process is gone
//! (same host, no such pid) or its heartbeat is older than [`stale_after`] (another host, or a
//! process that hangs). A takeover goes through a second exclusive file, so that two processes
//! finding the same stale lock cannot both take it; it re-reads the lock before removing it,
//! so a lock renewed in the meantime is left alone.

use std::fs::OpenOptions;
use std::io::{ErrorKind, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, SystemTime};

use anyhow::Context;
use serde::{Deserialize, Serialize};

/// The tag of a claim's token (ASCII "lock"): a value unlikely to repeat, not a random stream.
const LOCK_TOKEN: u64 = 0x6c6f_636b;

/// Shard `index` of `count` (written `I/N`, `0 ≤ I < N`): unit `u` of a run belongs to shard
/// `u mod N`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// `I`.
    pub index: usize,
    /// `N`.
    pub count: usize,
}

impl Shard {
    /// Whether unit `unit` (numbered over the whole run) is this shard's.
    pub fn owns(self, unit: usize) -> bool {
        unit % self.count == self.index
    }
}

impl std::str::FromStr for Shard {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        let bad = || format!("--shard `{text}`: expected I/N with 0 ≤ I < N, e.g. 0/3");
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let (index, count) =
            (i.trim().parse::<usize>().map_err(|_| bad())?, n.trim().parse::<usize>().map_err(|_| bad())?);
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// What a lock file records of its holder.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
struct Holder {
    host: String,
    pid: u32,
    token: u64,
}

impl Holder {
    fn me() -> &'static Self {
        static ME: OnceLock<Holder> = OnceLock::new();
        ME.get_or_init(|| {
            let host = gethostname::gethostname().to_string_lossy().into_owned();
            let pid = std::process::id();
            let nanos = SystemTime::now().duration_since(SystemTime::UNIX_EPOCH).map_or(0, |d| d.as_nanos());
            let token = records::derive_seed(nanos as u64, u64::from(pid), LOCK_TOKEN);
            Self { host, pid, token }
        })
    }

    /// Whether the holder is a process of this host that no longer exists (Linux: no
    /// `/proc/<pid>`; elsewhere only the heartbeat tells).
    fn is_gone(&self) -> bool {
        cfg!(target_os = "linux")
            && self.host == Holder::me().host
            && self.pid != Holder::me().pid
            && !Path::new(&format!("/proc/{}", self.pid)).exists()
    }
}

/// How long a lock's heartbeat may be silent before the lock counts as stale: 120 s, or
/// `PGELLA_LOCK_STALE_SECS`. Hosts sharing a directory must agree on the time to within it.
pub fn stale_after() -> Duration {
    *STALE.get_or_init(|| {
        stale_limit(std::env::var("PGELLA_LOCK_STALE_SECS").ok().as_deref()).map_or(DEFAULT_STALE, |(d, _)| d)
    })
}

static STALE: OnceLock<Duration> = OnceLock::new();

/// The stale limit without `PGELLA_LOCK_STALE_SECS`.
const DEFAULT_STALE: Duration = Duration::from_secs(120);
/// The limits a value of `PGELLA_LOCK_STALE_SECS` is clamped to: a heartbeat every quarter of a
/// second at the least, and a week at the most.
const STALE_RANGE: (f64, f64) = (1.0, 7.0 * 24.0 * 3600.0);

/// The stale limit a value of `PGELLA_LOCK_STALE_SECS` gives, with a warning when it was
/// clamped into [`STALE_RANGE`].
///
/// # Errors
/// A message naming the variable and its value, when the value is not a positive, finite
/// number of seconds.
pub fn stale_limit(value: Option<&str>) -> Result<(Duration, Option<String>), String> {
    let Some(value) = value else { return Ok((DEFAULT_STALE, None)) };
    let secs = value.trim().parse::<f64>().ok().filter(|s| s.is_finite() && *s > 0.0).ok_or_else(|| {
        format!(
            "PGELLA_LOCK_STALE_SECS = {value:?}: not a positive number of seconds (e.g. 120, the default)"
        )
    })?;
    let (low, high) = STALE_RANGE;
    let clamped = secs.clamp(low, high);
    let warning = (clamped != secs).then(|| {
        format!("PGELLA_LOCK_STALE_SECS = {value:?} is outside [{low}, {high}] seconds; using {clamped}")
    });
    Ok((Duration::from_secs_f64(clamped), warning))
}

/// Reads `PGELLA_LOCK_STALE_SECS` once, at the start of the process, so that a bad value is an
/// error before anything runs (and a clamped one a warning), never a silent default.
///
/// # Errors
/// As [`stale_limit`].
pub fn read_stale_limit() -> anyhow::Result<()> {
    let (limit, warning) =
        stale_limit(std::env::var("PGELLA_LOCK_STALE_SECS").ok().as_deref()).map_err(anyhow::Error::msg)?;
    if let Some(warning) = warning {
        eprintln!("warning: {warning}");
    }
    let _ = STALE.set(limit);
    Ok(())
}

/// The locks this process holds, refreshed by the heartbeat thread.
fn held() -> &'static Arc<Mutex<Vec<PathBuf>>> {
    static HELD: OnceLock<Arc<Mutex<Vec<PathBuf>>>> = OnceLock::new();
    HELD.get_or_init(|| {
        let held = Arc::new(Mutex::new(Vec::<PathBuf>::new()));
        let beat = Arc::clone(&held);
        std::thread::spawn(move || {
            loop {
                std::thread::sleep(stale_after() / 4);
                let paths = beat.lock().map(|p| p.clone()).unwrap_or_default();
                for path in paths {
                    if let Ok(file) = OpenOptions::new().write(true).open(&path) {
                        let _ = file.set_modified(SystemTime::now());
                    }
                }
            }
        });
        held
    })
}

/// A held claim: the lock file is removed when it is dropped.
#[derive(Debug)]
pub struct Claim {
    path: PathBuf,
}

impl Drop for Claim {
    fn drop(&mut self) {
        if let Ok(mut paths) = held().lock() {
            paths.retain(|p| p != &self.path);
        }
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Whether the lock at `path`, read as `holder` (`None`: not yet written or unreadable), is
/// stale.
fn is_stale(path: &Path, holder: Option<&Holder>) -> bool {
    if holder.is_some_and(Holder::is_gone) {
        return true;
    }
    let age = std::fs::metadata(path)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| SystemTime::now().duration_since(t).ok());
    age.is_some_and(|a| a > stale_after())
}

fn read_holder(path: &Path) -> Option<Holder> {
    std::fs::read_to_string(path).ok().and_then(|t| serde_json::from_str(&t).ok())
}

/// Claims the unit whose lock file is `path`: `Some` if this process now holds it, `None` if
/// another live process does. A stale lock is taken over.
///
/// # Errors
/// If the lock file can be neither created nor read (a missing or read-only directory).
pub fn try_claim(path: &Path) -> anyhow::Result<Option<Claim>> {
    loop {
        match OpenOptions::new().write(true).create_new(true).open(path) {
            Ok(mut file) => {
                held()
                    .lock()
                    .map_err(|_| anyhow::anyhow!("the lock registry is poisoned"))?
                    .push(path.to_path_buf());
                let claim = Claim { path: path.to_path_buf() };
                let text = serde_json::to_string(Holder::me())?;
                file.write_all(text.as_bytes())
                    .and_then(|()| file.sync_all())
                    .with_context(|| format!("writing {}", path.display()))?;
                return Ok(Some(claim));
            }
            Err(e) if e.kind() == ErrorKind::AlreadyExists => {
                let holder = read_holder(path);
                if holder.as_ref() == Some(Holder::me()) {
                    anyhow::bail!("{} is already claimed by this process", path.display());
                }
                if !is_stale(path, holder.as_ref()) {
                    return Ok(None);
                }
                take_over(path, holder.as_ref())?;
            }
            Err(e) => return Err(e).with_context(|| format!("creating {}", path.display())),
        }
    }
}

/// Removes the stale lock at `path` (read as `stale`), unless another process is taking it
/// over or the lock has been renewed since.
fn take_over(path: &Path, stale: Option<&Holder>) -> anyhow::Result<()> {
    let mut guard = path.as_os_str().to_owned();
    guard.push(".takeover");
    let guard = PathBuf::from(guard);
    match OpenOptions::new().write(true).create_new(true).open(&guard) {
        Ok(file) => {
            drop(file);
            // Still the lock found stale (not one created since by a quicker taker)?
            let now = read_holder(path);
            if now.as_ref() == stale && is_stale(path, now.as_ref()) {
                match std::fs::remove_file(path) {
                    Ok(()) => {}
                    Err(e) if e.kind() == ErrorKind::NotFound => {}
                    Err(e) => {
                        return Err(e).with_context(|| format!("removing the stale lock {}", path.display()));
                    }
                }
            }
            let _ = std::fs::remove_file(&guard);
        }
        Err(e) if e.kind() == ErrorKind::AlreadyExists => {
            // Another process is taking it over; a takeover left by a killed process is
            // cleared once it is stale itself.
            if is_stale(&guard, None) {
                let _ = std::fs::remove_file(&guard);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        Err(e) => return Err(e).with_context(|| format!("creating {}", guard.display())),
    }
    Ok(())
}

/// How often a process that needs a unit another process holds looks again.
const POLL: Duration = Duration::from_millis(200);

/// What [`exclusive`] does when another live process holds the unit's claim.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WhenHeld {
    /// Wait for it to finish (or for its lock to go stale), then take the value.
    Wait,
    /// Return `None` at once, to come back to the unit later.
    Skip,
}

/// The value of the unit locked by `lock`: `ready()` if it is already done; otherwise, under
/// the unit's claim, `compute()`. If another live process holds the claim, `when_held` says
/// whether to wait for it or to return `None` at once.
///
/// # Errors
/// What `ready` or `compute` return, or a lock file that cannot be created.
pub fn exclusive<T>(
    lock: &Path,
    when_held: WhenHeld,
    mut ready: impl FnMut() -> anyhow::Result<Option<T>>,
    compute: impl FnOnce() -> anyhow::Result<T>,
) -> anyhow::Result<Option<T>> {
    loop {
        if let Some(value) = ready()? {
            return Ok(Some(value));
        }
        if let Some(claim) = try_claim(lock)? {
            // Done by another process between the first look and the claim?
            let value = match ready()? {
                Some(value) => value,
                None => compute()?,
            };
            drop(claim);
            return Ok(Some(value));
        }
        if when_held == WhenHeld::Skip {
            return Ok(None);
        }
        std::thread::sleep(POLL);
    }
}

/// The folder of a run's lock files, `dir/locks` (created if needed).
///
/// # Errors
/// If the directory cannot be created.
pub fn lock_dir(dir: &Path) -> anyhow::Result<PathBuf> {
    let locks = dir.join("locks");
    std::fs::create_dir_all(&locks).with_context(|| format!("creating {}", locks.display()))?;
    Ok(locks)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_stale_limit_is_parsed_strictly_and_clamped() {
        use super::stale_limit;
        assert_eq!(stale_limit(None).unwrap(), (super::DEFAULT_STALE, None));
        assert_eq!(stale_limit(Some("5")).unwrap(), (std::time::Duration::from_secs(5), None));
        for bad in ["abc", "30s", "", "-5", "0", "nan", "inf"] {
            let message = stale_limit(Some(bad)).unwrap_err();
            assert!(
                message.starts_with("PGELLA_LOCK_STALE_SECS = ") && message.contains("not a positive number"),
                "{bad}: {message}"
            );
        }
        for (huge, secs) in [("1e20", 604_800.0), ("1e300", 604_800.0), ("0.001", 1.0)] {
            let (limit, warning) = stale_limit(Some(huge)).unwrap();
            assert_eq!(limit.as_secs_f64(), secs, "{huge}");
            assert!(warning.unwrap().contains("outside"), "{huge}");
        }
    }

    use std::fs::File;

    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = super::super::scratch("claim", name);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn shards_parse_and_partition() {
        let s: Shard = "1/3".parse().unwrap();
        assert_eq!(s, Shard { index: 1, count: 3 });
        assert_eq!((0..9).filter(|&u| s.owns(u)).collect::<Vec<_>>(), vec![1, 4, 7]);
        for bad in ["3/3", "1", "a/2", "0/0", "-1/2"] {
            assert!(bad.parse::<Shard>().unwrap_err().contains("expected I/N"), "{bad}");
        }
    }

    #[test]
    fn a_claim_is_exclusive_until_dropped() {
        let dir = scratch("exclusive");
        let path = dir.join("unit.lock");
        let claim = try_claim(&path).unwrap().expect("free");
        // The same process asking again is a bug, not a wait.
        assert!(try_claim(&path).is_err());
        // Another holder, alive (this test's own pid on this host, another token).
        drop(claim);
        assert!(!path.exists());
        let other = Holder { token: 1, ..Holder::me().clone() };
        std::fs::write(&path, serde_json::to_string(&other).unwrap()).unwrap();
        assert!(try_claim(&path).unwrap().is_none(), "a live holder keeps its claim");
    }

    #[test]
    fn a_lock_whose_process_is_gone_or_silent_is_taken_over() {
        let dir = scratch("stale");
        // A process of this host that no longer exists.
        let path = dir.join("gone.lock");
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        child.wait().unwrap();
        let gone = Holder { pid, token: 7, ..Holder::me().clone() };
        std::fs::write(&path, serde_json::to_string(&gone).unwrap()).unwrap();
        if cfg!(target_os = "linux") {
            assert!(try_claim(&path).unwrap().is_some(), "the holder's pid is gone");
        }
        // A holder on another host whose heartbeat is older than the stale limit.
        let path = dir.join("silent.lock");
        let far = Holder { host: "elsewhere".into(), pid: 1, token: 9 };
        std::fs::write(&path, serde_json::to_string(&far).unwrap()).unwrap();
        assert!(try_claim(&path).unwrap().is_none(), "a fresh heartbeat keeps the claim");
        let old = SystemTime::now() - stale_after() - Duration::from_secs(5);
        File::options().write(true).open(&path).unwrap().set_modified(old).unwrap();
        let claim = try_claim(&path).unwrap().expect("a silent holder's lock is stale");
        assert_eq!(read_holder(&path).as_ref(), Some(Holder::me()));
        drop(claim);
    }

    #[test]
    fn exclusive_computes_once_and_skips_or_waits_for_a_unit_held_elsewhere() {
        let dir = scratch("wait");
        let path = dir.join("unit.lock");
        let done = dir.join("unit.done");
        let ready = || Ok(std::fs::read_to_string(&done).ok());
        // Held by a live holder: skipped without waiting.
        let other = Holder { token: 3, ..Holder::me().clone() };
        std::fs::write(&path, serde_json::to_string(&other).unwrap()).unwrap();
        let skipped = exclusive(&path, WhenHeld::Skip, ready, || unreachable!("held elsewhere")).unwrap();
        assert_eq!(skipped, None);
        // Waiting: the other holder finishes a moment later.
        let (p, d) = (path.clone(), done.clone());
        let finisher = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(300));
            std::fs::write(&d, "theirs").unwrap();
            std::fs::remove_file(&p).unwrap();
        });
        let waited = exclusive(&path, WhenHeld::Wait, ready, || Ok("mine".to_string())).unwrap();
        finisher.join().unwrap();
        assert_eq!(waited.as_deref(), Some("theirs"));
        // Free and not done: computed here.
        std::fs::remove_file(&done).unwrap();
        let computed =
            exclusive(&path, WhenHeld::Skip, || Ok(None::<String>), || Ok("mine".to_string())).unwrap();
        assert_eq!(computed.as_deref(), Some("mine"));
        assert!(!path.exists(), "the claim is released");
    }
}
