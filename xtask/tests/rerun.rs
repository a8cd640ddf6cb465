//! Running again into a folder that holds a run, as a newcomer does with the README's first
//! command: a complete run of the same configuration has its outputs written again, to the same
//! bytes and computing nothing; anything else (an unfinished run, a run of another
//! configuration, a damaged saved result) is refused with the commands to continue or to start
//! again elsewhere, and the folder is left byte for byte as it was. A study examines every
//! variant's folder before it writes anything.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pgella-rerun-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn xtask(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_xtask")).current_dir(workspace()).args(args).output().unwrap()
}

fn ok(output: &Output) -> String {
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(output.status.success(), "{stderr}");
    stderr
}

fn refused(output: &Output) -> String {
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(!output.status.success(), "expected a refusal: {stderr}");
    stderr
}

/// Every file under `dir` (but the folder lock, which the OS holds and releases) and its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut files = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.file_name().is_some_and(|n| n != ".lock") {
                files.insert(path.strip_prefix(dir).unwrap().to_path_buf(), std::fs::read(&path).unwrap());
            }
        }
    }
    files
}

/// The files that differ between two snapshots (or are in one only).
fn differing(a: &BTreeMap<PathBuf, Vec<u8>>, b: &BTreeMap<PathBuf, Vec<u8>>) -> Vec<PathBuf> {
    let names: std::collections::BTreeSet<&PathBuf> = a.keys().chain(b.keys()).collect();
    names.into_iter().filter(|n| a.get(*n) != b.get(*n)).cloned().collect()
}

const OUTPUTS: [&str; 6] =
    ["curves.csv", "curves_by_task.csv", "learned.json", "summary.json", "figure.svg", "report.md"];

#[test]
fn a_second_run_rewrites_a_complete_run_and_refuses_anything_else() {
    let out = scratch("reproduce");
    let o = out.to_str().unwrap();
    let run = |extra: &[&str]| {
        xtask(&[&["reproduce", "sm", "--quick", "--threads", "1", "--out", o], extra].concat())
    };
    ok(&run(&[]));
    let first = snapshot(&out);
    for file in OUTPUTS {
        assert!(first.contains_key(Path::new(file)), "{file} written");
    }
    // Again: the same bytes everywhere, and nothing computed.
    let log = ok(&run(&[]));
    assert!(log.contains("already holds the complete run of this configuration"), "{log}");
    assert!(!log.contains("evaluating"), "a complete run computes nothing: {log}");
    assert_eq!(differing(&snapshot(&out), &first), Vec::<PathBuf>::new());

    // Unfinished: one saved result gone. Refused, with both commands; nothing changes.
    let unit = out.join("state/seed1-own_alpha.json");
    let saved = std::fs::read(&unit).unwrap();
    std::fs::remove_file(&unit).unwrap();
    let before = snapshot(&out);
    let message = refused(&run(&[]));
    assert!(message.contains("already holds an unfinished run of this same configuration"), "{message}");
    assert!(message.contains(&format!("to continue it to the same numbers:  cargo xtask reproduce sm --quick --threads 1 --out {o} --resume")), "{message}");
    assert!(message.contains(&format!("--out {o}-2")), "{message}");
    assert!(message.contains("Nothing was changed."), "{message}");
    assert_eq!(differing(&snapshot(&out), &before), Vec::<PathBuf>::new());
    // The command it names continues it to the same numbers: only the recomputed unit's
    // recorded wall time, and the summed times that show it, differ.
    ok(&run(&["--resume"]));
    let timed: Vec<PathBuf> =
        ["report.md", "state/seed1-own_alpha.json", "summary.json"].map(PathBuf::from).into();
    let changed = differing(&snapshot(&out), &first);
    assert!(changed.iter().all(|f| timed.contains(f)), "{changed:?}");
    let first = snapshot(&out);

    // Another configuration: refused, and no `--resume` is offered.
    let message = refused(&run(&["--seed", "5"]));
    assert!(message.contains("a run of another configuration or base seed"), "{message}");
    assert!(!message.contains("to continue"), "{message}");
    assert_eq!(differing(&snapshot(&out), &first), Vec::<PathBuf>::new());

    // A damaged saved result: refused, naming it.
    let mut damaged = saved.clone();
    let last = damaged.len() - 2;
    damaged[last] ^= 1;
    std::fs::write(&unit, &damaged).unwrap();
    let before = snapshot(&out);
    let message = refused(&run(&[]));
    assert!(message.contains("cannot be read back") && message.contains("seed1-own_alpha.json"), "{message}");
    assert_eq!(differing(&snapshot(&out), &before), Vec::<PathBuf>::new());
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn a_refused_study_leaves_its_folder_as_it_was() {
    let dir = scratch("study");
    std::fs::create_dir_all(&dir).unwrap();
    let study = |name: &str, passes: usize| {
        let path = dir.join(format!("{name}.toml"));
        let text = format!(
            "name = \"s\"\nwhy = \"a test\"\nconfig = \"experiments/linear.toml\"\n\
             [[variants]]\nname = \"va\"\nwhy = \"w\"\n\
             [[variants]]\nname = \"vb\"\nwhy = \"w\"\n\"learning.passes\" = {passes}\n"
        );
        std::fs::write(&path, text).unwrap();
        path
    };
    let (a, changed) = (study("a", 2), study("a3", 3));
    let out = dir.join("out");
    let o = out.to_str().unwrap();
    let run = |file: &Path, extra: &[&str]| {
        xtask(&[&["study", file.to_str().unwrap(), "--quick", "--threads", "1", "--out", o], extra].concat())
    };
    ok(&run(&a, &[]));
    let first = snapshot(&out);
    assert!(first.contains_key(Path::new("study.toml")) && first.contains_key(Path::new("study.json")));
    // A study whose second variant changed: refused before anything is written, even with
    // --resume, and study.toml still describes what the folder holds.
    let message = refused(&run(&changed, &["--resume"]));
    assert!(message.contains("vb"), "{message}");
    assert_eq!(differing(&snapshot(&out), &first), Vec::<PathBuf>::new());
    let message = refused(&run(&changed, &[]));
    assert!(message.contains("vb") && message.contains("another configuration"), "{message}");
    assert_eq!(differing(&snapshot(&out), &first), Vec::<PathBuf>::new());
    // The same study again: its outputs again, to the same bytes.
    ok(&run(&a, &[]));
    assert_eq!(differing(&snapshot(&out), &first), Vec::<PathBuf>::new());
    let _ = std::fs::remove_dir_all(dir);
}
