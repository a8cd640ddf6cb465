//! What a run finds in its output folder before it starts: nothing, the complete run of the
//! same configuration (whose outputs are then written again from its saved results, to the same
//! bytes), or something it must not touch (an unfinished run, or a run of another
//! configuration), which refuses the run with an [`EarlierRun`] naming the two commands that
//! continue it or start again elsewhere.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::de::IgnoredAny;

use super::config::Experiment;
use super::protocol::{curve_names, fingerprint};
use super::state;

/// What an output folder holds of an earlier run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Found {
    /// No saved result at all.
    Nothing,
    /// Every saved result of this configuration, each whole and of its fingerprint: the run is
    /// done, and a rerun only writes its outputs again.
    Complete {
        /// How many saved results (files) it holds.
        saved: usize,
    },
}

/// Why an output folder's earlier run refuses a new one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Why {
    /// Saved results of this very configuration, but not all of them (an interrupted run).
    Unfinished {
        /// Saved results present.
        saved: usize,
        /// Saved results of a complete run.
        expected: usize,
    },
    /// A saved result written by a run of another configuration or base seed.
    OtherConfiguration {
        /// The first such file.
        file: PathBuf,
    },
    /// A saved result that cannot be read back (truncated, edited or of another format).
    Unreadable {
        /// The file.
        file: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
}

/// A run refused because its output folder holds an earlier run it would mix with or destroy.
/// Nothing in the folder has been changed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EarlierRun {
    /// The folder whose `state/` holds the earlier run.
    pub folder: PathBuf,
    /// What it holds.
    pub why: Why,
    /// The command that continues it (`--resume` added), when continuing makes sense.
    pub resume: Option<String>,
    /// The command that starts again in a fresh folder.
    pub elsewhere: String,
}

impl fmt::Display for EarlierRun {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let state = self.folder.join("state");
        write!(f, "{} already holds ", self.folder.display())?;
        match &self.why {
            Why::Unfinished { saved, expected } => write!(
                f,
                "an unfinished run of this same configuration: {saved} of its {expected} saved results (one file per curve and seed, and one per seed's learning phase, in {})",
                state.display()
            )?,
            Why::OtherConfiguration { file } => write!(
                f,
                "the saved results of a run of another configuration or base seed ({} was written by it); its outputs would no longer match them",
                file.display()
            )?,
            Why::Unreadable { file, problem } => {
                write!(f, "a saved result that cannot be read back: {}: {problem}", file.display())?;
            }
        }
        writeln!(f, ". Nothing was changed.")?;
        if let Some(resume) = &self.resume {
            writeln!(f, "  to continue it to the same numbers:  {resume}")?;
        }
        writeln!(f, "  to start again in a new folder:      {}", self.elsewhere)?;
        write!(f, "  (to replace it instead, remove {} first)", self.folder.display())
    }
}

impl std::error::Error for EarlierRun {}

/// The saved results a complete run of `experiment` has in `folder/state`.
fn expected(experiment: &Experiment, folder: &Path) -> Vec<PathBuf> {
    let state = folder.join("state");
    let names = curve_names(experiment);
    (0..experiment.seeds)
        .flat_map(|seed| {
            std::iter::once(format!("seed{seed}-learning.json"))
                .chain(names.iter().map(move |name| format!("seed{seed}-{name}.json")))
        })
        .map(|name| state.join(name))
        .collect()
}

/// The saved results (`*.json`) in `folder/state`, sorted.
fn saved(folder: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(folder.join("state")).map_or_else(
        |_| Vec::new(),
        |dir| {
            dir.filter_map(Result::ok)
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "json"))
                .collect()
        },
    );
    files.sort();
    files
}

/// What `folder` holds of an earlier run of `experiment`, for a run that does not `--resume`.
///
/// # Errors
/// The [`Why`] of a folder that must not be touched.
pub fn examine(experiment: &Experiment, folder: &Path) -> Result<Found, Why> {
    let saved = saved(folder);
    if saved.is_empty() {
        return Ok(Found::Nothing);
    }
    let fingerprint = fingerprint(experiment);
    if let Some(file) =
        saved.iter().find(|f| state::written_by(f).is_some_and(|(v, c)| !fingerprint.accepts(v, c)))
    {
        return Err(Why::OtherConfiguration { file: file.clone() });
    }
    let expected = expected(experiment, folder);
    let present: Vec<&PathBuf> = expected.iter().filter(|f| f.exists()).collect();
    // Other files of this fingerprint (a trained-α run's pretraining) are the run's too.
    if present.len() < expected.len() {
        return Err(Why::Unfinished { saved: present.len(), expected: expected.len() });
    }
    for file in present {
        if let Err(e) = state::load::<IgnoredAny>(file, true, fingerprint) {
            let problem = format!("{:#}", e.root_cause());
            return Err(Why::Unreadable { file: file.clone(), problem });
        }
    }
    Ok(Found::Complete { saved: expected.len() })
}

/// For `--merge`: nothing if every folder holds every saved result of its experiment's complete
/// run; otherwise an error naming each missing one (so the merge of a job array fails, and says
/// which units its shards left, instead of computing them on one node).
///
/// # Errors
/// The missing units, by file.
pub fn require_complete<'a>(
    runs: impl IntoIterator<Item = (&'a Experiment, &'a Path)>,
) -> anyhow::Result<()> {
    let (mut missing, mut total) = (Vec::new(), 0);
    for (experiment, folder) in runs {
        let expected = expected(experiment, folder);
        total += expected.len();
        missing.extend(expected.into_iter().filter(|f| !f.exists()));
    }
    if missing.is_empty() {
        return Ok(());
    }
    let list: Vec<String> = missing.iter().map(|f| format!("  {}", f.display())).collect();
    anyhow::bail!(
        "--merge: {} of the run's {total} saved results are missing, so nothing was written:\n{}\nRerun the shards that left them (a shard skips the units already saved), or run once with --resume instead of --merge to compute them here",
        missing.len(),
        list.join("\n")
    )
}

/// The command that invoked this process, as `cargo xtask …`, with `change` applied to its
/// arguments.
pub fn command(change: impl FnOnce(&mut Vec<String>)) -> String {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    change(&mut args);
    let quoted = args.iter().map(|a| {
        if !a.is_empty() && a.chars().all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c)) {
            a.clone()
        } else {
            format!("'{}'", a.replace('\'', r"'\''"))
        }
    });
    std::iter::once("cargo xtask".to_string()).chain(quoted).collect::<Vec<_>>().join(" ")
}

/// `out` with `-2`, `-3`, … appended: the first such folder that does not exist (of the first
/// thousand; past them, the thousandth).
pub fn fresh(out: &Path) -> PathBuf {
    let numbered = |i: u32| PathBuf::from(format!("{}-{i}", out.display()));
    (2..1000).map(numbered).find(|p| !p.exists()).unwrap_or_else(|| numbered(1000))
}

/// Sets `--out` to `out` in `args` (replacing a present one).
fn set_out(args: &mut Vec<String>, out: &Path) {
    if let Some(i) = args.iter().position(|a| a == "--out") {
        args.drain(i..(i + 2).min(args.len()));
    }
    args.retain(|a| !a.starts_with("--out="));
    args.push("--out".to_string());
    args.push(out.display().to_string());
}

/// The refusal of a run into `out` (the `--out` of the command line) because `folder` (`out`,
/// or a study's variant folder in it) holds an earlier run, with the commands to continue it or
/// to start again elsewhere.
pub fn refusal(out: &Path, folder: &Path, why: Why) -> EarlierRun {
    let resume = match why {
        Why::Unfinished { .. } => Some(command(|args| args.push("--resume".to_string()))),
        Why::OtherConfiguration { .. } | Why::Unreadable { .. } => None,
    };
    let elsewhere = command(|args| set_out(args, &fresh(out)));
    EarlierRun { folder: folder.to_path_buf(), why, resume, elsewhere }
}

/// What a run was asked to do with its folder's earlier state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Asked {
    /// Neither `--resume` nor `--shard`: an earlier run is examined, and only nothing or a
    /// complete run of the same configuration lets it go on.
    Fresh,
    /// `--resume` (or `--merge`): an unfinished run of the same configuration is continued.
    Resume,
    /// `--shard`: the shard continues whatever its run's state holds.
    Shard,
}

/// Whether a run of `experiment` into `folder` (`out`, or a study's variant folder in it)
/// continues saved results: when `asked` to resume, or where the folder already holds the complete run
/// of this configuration (said on `progress`), so that its outputs are written again from it.
/// A shard always continues (its fellow shards write into the folder at the same time).
///
/// # Errors
/// An [`EarlierRun`], before anything is written, when the folder holds a run of another
/// configuration or a saved result that cannot be read back, or (not asked to resume) an
/// unfinished run; the folder's lock error instead when that unfinished run is at work now.
pub fn resumes(
    experiment: &Experiment,
    out: &Path,
    folder: &Path,
    asked: Asked,
    progress: &super::progress::Progress,
) -> anyhow::Result<bool> {
    if asked == Asked::Shard {
        return Ok(true);
    }
    match examine(experiment, folder) {
        // Continuing is asked for, and what is there can be continued.
        Ok(_) | Err(Why::Unfinished { .. }) if asked == Asked::Resume => Ok(true),
        Ok(Found::Nothing) => Ok(false),
        Ok(Found::Complete { saved }) => {
            progress.log(&format!(
                "{} already holds the complete run of this configuration ({saved} saved results in {}): writing its outputs again from them, computing nothing",
                folder.display(),
                folder.join("state").display()
            ));
            Ok(true)
        }
        Err(why) => {
            // A run at work in the folder is the reason to name, not the state it is writing.
            if matches!(why, Why::Unfinished { .. }) {
                drop(super::lock(folder, super::LockedBy::Run)?);
            }
            Err(refusal(out, folder, why).into())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_out_replaces_either_spelling() {
        let mut args = vec!["reproduce".into(), "sm".into(), "--out".into(), "x".into(), "--quick".into()];
        set_out(&mut args, Path::new("y"));
        assert_eq!(args, ["reproduce", "sm", "--quick", "--out", "y"]);
        let mut args = vec!["study".into(), "--out=x".into()];
        set_out(&mut args, Path::new("y"));
        assert_eq!(args, ["study", "--out", "y"]);
    }

    #[test]
    fn the_refusal_names_the_folder_why_and_both_commands() {
        let why = Why::Unfinished { saved: 3, expected: 40 };
        let text = refusal(Path::new("runs/sm"), Path::new("runs/sm"), why).to_string();
        assert!(text.starts_with("runs/sm already holds an unfinished run of this same configuration: 3 of its 40 saved results"), "{text}");
        assert!(text.contains("Nothing was changed."), "{text}");
        assert!(text.contains("to continue it to the same numbers:  cargo xtask"), "{text}");
        assert!(text.contains(" --resume\n"), "{text}");
        assert!(text.contains("to start again in a new folder:      cargo xtask"), "{text}");
        assert!(text.contains("--out runs/sm-2"), "{text}");
        let other = Why::OtherConfiguration { file: PathBuf::from("runs/sm/state/seed0-pg.json") };
        let text = refusal(Path::new("runs/sm"), Path::new("runs/sm"), other).to_string();
        assert!(text.contains("a run of another configuration"), "{text}");
        assert!(!text.contains("--resume"), "continuing a run of another configuration is no option: {text}");
    }
}
