//! `reproduce --shard I/N` as separate processes: shards running at once into one directory,
//! then a final `--resume`, write the same `curves.csv` as one process, byte for byte, with
//! every unit computed once; a shard killed in the middle of a unit and started again changes
//! nothing; two runs without shards on one directory never mix: the second is refused while
//! the first is at work.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pgella-shards-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn reproduce(out: &Path, extra: &[&str]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_xtask"));
    cmd.current_dir(workspace())
        .args(["reproduce", "sm", "--threads", "1", "--out"])
        .arg(out)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    if !extra.contains(&"--config") {
        cmd.arg("--quick");
    }
    cmd
}

/// The SM experiment cut to 2 seeds × 6 tasks, with evaluation units of about a second, long
/// enough to be killed in the middle of one.
fn slow_config(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(workspace().join("experiments/sm.toml")).unwrap();
    let mut cut = text.clone();
    for (from, to) in [
        ("tasks = 30", "tasks = 6"),
        ("seeds = 5", "seeds = 2"),
        ("trajectories = 50", "trajectories = 20"),
        ("iterations = 700", "iterations = 600"),
    ] {
        assert!(cut.contains(from), "{from}");
        cut = cut.replacen(from, to, 1);
    }
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join("sm-cut.toml");
    std::fs::write(&path, cut).unwrap();
    path
}

fn finish(child: Child) -> Output {
    let output = child.wait_with_output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    output
}

/// The `(seed, curve)` units a process's log says it evaluated.
fn evaluated(output: &Output) -> Vec<String> {
    String::from_utf8_lossy(&output.stderr)
        .lines()
        .filter_map(|l| l.strip_prefix("[reproduce] "))
        .filter(|l| l.contains(": evaluating ") && l.ends_with(" units)"))
        .map(|l| l.split(" (").next().unwrap().to_string())
        .collect()
}

fn curves(dir: &Path) -> Vec<u8> {
    std::fs::read(dir.join("curves.csv")).unwrap()
}

#[test]
fn concurrent_shards_then_resume_write_one_process_curves() {
    let single = scratch("single");
    let whole = finish(reproduce(&single, &[]).spawn().unwrap());
    let units = evaluated(&whole);
    assert!(units.len() >= 6, "{units:?}");

    let shared = scratch("three");
    let shards: Vec<Child> =
        (0..3).map(|i| reproduce(&shared, &["--shard", &format!("{i}/3")]).spawn().unwrap()).collect();
    let mut seen: Vec<String> = shards.into_iter().flat_map(|c| evaluated(&finish(c))).collect();
    assert!(!shared.join("curves.csv").exists(), "a shard writes no outputs");
    seen.sort();
    let mut expected = units.clone();
    expected.sort();
    assert_eq!(seen, expected, "every unit computed once, by one shard");
    let last = finish(reproduce(&shared, &["--resume"]).spawn().unwrap());
    assert!(evaluated(&last).is_empty(), "the final --resume only collects");
    assert_eq!(curves(&shared), curves(&single));
    assert_eq!(std::fs::read_dir(shared.join("state/locks")).unwrap().count(), 0, "no lock is left");

    for dir in [single, shared] {
        let _ = std::fs::remove_dir_all(dir);
    }
}

/// `--merge` writes the outputs only when every unit is saved: after one shard of two it fails,
/// naming each unit the other shard owns, computes nothing and writes no output; after both,
/// it writes one process's curves without computing a unit.
#[test]
fn merge_fails_naming_the_missing_units_and_writes_only_a_complete_run() {
    let single = scratch("merge-single");
    let units = evaluated(&finish(reproduce(&single, &[]).spawn().unwrap()));
    let half = scratch("merge-half");
    finish(reproduce(&half, &["--shard", "0/2"]).spawn().unwrap());
    let failed = reproduce(&half, &["--merge"]).output().unwrap();
    assert!(!failed.status.success());
    let message = String::from_utf8_lossy(&failed.stderr);
    assert!(message.contains("saved results are missing, so nothing was written"), "{message}");
    let missing = message.lines().filter(|l| l.trim_start().starts_with(&*half.to_string_lossy())).count();
    // Units are numbered seed by seed, curve by curve; shard 1 of 2 owns the odd ones.
    assert_eq!(missing, units.len() / 2, "{message}");
    assert!(evaluated(&failed).is_empty() && !half.join("curves.csv").exists(), "{message}");
    finish(reproduce(&half, &["--shard", "1/2"]).spawn().unwrap());
    let merged = finish(reproduce(&half, &["--merge"]).spawn().unwrap());
    assert!(evaluated(&merged).is_empty(), "the merge computes nothing");
    assert_eq!(curves(&half), curves(&single));
    for dir in [single, half] {
        let _ = std::fs::remove_dir_all(dir);
    }
}

#[test]
fn a_shard_killed_in_the_middle_of_a_unit_and_restarted_changes_nothing() {
    let configs = scratch("configs");
    let config = slow_config(&configs);
    let config = config.to_str().unwrap();
    let single = scratch("slow-single");
    finish(reproduce(&single, &["--config", config]).spawn().unwrap());

    let killed = scratch("killed");
    let mut victim = reproduce(&killed, &["--config", config, "--shard", "0/2"]).spawn().unwrap();
    let locks = killed.join("state/locks");
    let evaluating = || {
        std::fs::read_dir(&locks).map_or(Vec::new(), |d| {
            d.filter_map(Result::ok)
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| !n.contains("learning"))
                .collect::<Vec<_>>()
        })
    };
    let clock = Instant::now();
    while evaluating().is_empty() {
        assert!(clock.elapsed() < Duration::from_secs(120), "the shard never claimed an evaluation unit");
        std::thread::sleep(Duration::from_millis(5));
    }
    victim.kill().unwrap();
    victim.wait().unwrap();
    let left = evaluating();
    assert_eq!(left.len(), 1, "killed holding its claim: {left:?}");
    // Started again, the shard takes over its own stale claim (its process is gone).
    finish(reproduce(&killed, &["--config", config, "--shard", "0/2"]).spawn().unwrap());
    finish(reproduce(&killed, &["--config", config, "--shard", "1/2"]).spawn().unwrap());
    finish(reproduce(&killed, &["--config", config, "--resume"]).spawn().unwrap());
    assert_eq!(curves(&killed), curves(&single));
    for dir in [configs, single, killed] {
        let _ = std::fs::remove_dir_all(dir);
    }
}

#[test]
fn two_runs_without_shards_on_one_folder_never_mix() {
    let reference = scratch("reference");
    finish(reproduce(&reference, &[]).spawn().unwrap());
    let dir = scratch("twice");
    let (a, b) = (reproduce(&dir, &[]).spawn().unwrap(), reproduce(&dir, &[]).spawn().unwrap());
    let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
    let refused: Vec<&Output> = [&a, &b].into_iter().filter(|o| !o.status.success()).collect();
    // While the other ran, one was refused (the folder's lock, or its unfinished state); one
    // that came after the other had finished found its complete run and wrote the same outputs.
    for o in &refused {
        let message = String::from_utf8_lossy(&o.stderr);
        assert!(
            message.contains("is in use by another run")
                || message.contains("already holds an unfinished run"),
            "{message}"
        );
    }
    if refused.is_empty() {
        let logs = [&a, &b].map(|o| String::from_utf8_lossy(&o.stderr).into_owned());
        assert!(logs.iter().any(|l| l.contains("already holds the complete run")), "{logs:?}");
    }
    assert!(refused.len() <= 1, "one of them computed the run");
    assert_eq!(curves(&dir), curves(&reference));
    for dir in [reference, dir] {
        let _ = std::fs::remove_dir_all(dir);
    }
}

/// A study whose variants share curves (`passes-2` shares standard eNAC's curve and the bases of
/// its first round with `paper`), run as concurrent shards and then `--resume`d, writes each
/// variant's curves as one process does, and computes each shared curve once.
#[test]
fn concurrent_shards_of_a_study_share_its_curves_and_write_one_process_outputs() {
    let dir = scratch("study");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("study.toml");
    std::fs::write(
        &file,
        "name = \"s\"\nwhy = \"a test\"\nconfig = \"experiments/sm.toml\"\nseed = 5\n\
         [[variants]]\nname = \"paper\"\nwhy = \"w\"\n\
         [[variants]]\nname = \"passes-2\"\nwhy = \"w\"\n\"learning.passes\" = 2\n",
    )
    .unwrap();
    let study = |out: &Path, extra: &[&str]| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_xtask"));
        cmd.current_dir(workspace())
            .arg("study")
            .arg(&file)
            .args(["--quick", "--threads", "1", "--out"])
            .arg(out)
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        cmd
    };
    let single = dir.join("single");
    finish(study(&single, &[]).spawn().unwrap());
    let sharded = dir.join("sharded");
    let shards: Vec<Child> =
        (0..2).map(|i| study(&sharded, &["--shard", &format!("{i}/2")]).spawn().unwrap()).collect();
    for shard in shards {
        finish(shard);
    }
    finish(study(&sharded, &["--resume"]).spawn().unwrap());
    for variant in ["paper", "passes-2"] {
        assert_eq!(curves(&sharded.join(variant)), curves(&single.join(variant)), "{variant}");
    }
    let count = |d: &Path| {
        std::fs::read_dir(d.join("shared"))
            .unwrap()
            .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "json"))
            .count()
    };
    // 2 seeds × (7 curves of `paper` + 3 of `passes-2` of its own).
    assert_eq!(count(&single), 20);
    assert_eq!(count(&sharded), 20);
    assert_eq!(std::fs::read_dir(sharded.join("shared/locks")).unwrap().count(), 0, "no lock is left");
    let _ = std::fs::remove_dir_all(dir);
}
