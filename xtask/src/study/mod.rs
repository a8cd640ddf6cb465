//! `cargo xtask study`: one base experiment and a list of named variants, each a set of
//! overrides, run as `reproduce` runs them and compared side by side (SPEC.md §6).
//!
//! A study file (`name` defaults to the file's stem; the `why`s are optional and go into the
//! report):
//!
//! ```toml
//! name = "readings-cp"
//! why = "What the study asks."
//! config = "experiments/cp.toml"   # the base experiment
//! seed = 4242                      # optional: every variant's base seed
//! seeds = 5                        # optional: every variant's number of seeds
//!
//! [[variants]]
//! name = "paper"
//! why = "The paper's text, unchanged."
//!
//! [[variants]]
//! name = "trained-alpha"
//! why = "The first author's code."
//! "learning.alpha" = "trained"     # dotted keys (quoted or not) override the experiment's keys
//!
//! [[variants]]
//! name = "balances"
//! why = "A domain in which eNAC balances the pole."
//! config = "experiments/variants/cp-balances.toml"   # another base for this variant
//! ```
//!
//! Relative paths are resolved against the workspace root (the directory that holds
//! `experiments/`), or, where no such file is there, against the study file's folder.
//! Overrides are validated as configs are: an unknown key, a wrong type or an out-of-range
//! value is an error that names the study file, the variant, the key and the value. The domain, seed, seeds and tasks belong to the study, so that every variant runs on
//! the same tasks (unless it changes the `ranges` they are drawn from); a variant may not
//! override them, and a variant's own `config` must agree with the base on them.
//!
//! Each variant writes its folder as `reproduce` would. A curve whose inputs equal one that
//! another variant computed (standard eNAC's, in every variant that changes only the learning
//! phase) is taken from `DIR/shared/` instead of computed again (SPEC.md §6).

mod dose;
mod outputs;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};

use crate::experiment::progress::Progress;

use crate::experiment::{RunOptions, ValidExperiment, configure_threads, earlier, run_experiment};

/// Arguments of `study`.
#[derive(Debug, clap::Args)]
pub struct StudyArgs {
    /// The study file.
    file: PathBuf,
    #[command(flatten)]
    run: crate::cli::RunArgs,
    /// Output directory (default: `runs/studies/<study name>/`, `-quick` appended with
    /// `--quick`). Its variants' folders are examined as `reproduce` examines its own, before
    /// anything is written.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// A validated study: its variants' experiments, ready to run.
#[derive(Debug, Clone)]
pub struct Study {
    /// The study's name (its default output folder): the file's `name`, or its stem.
    pub name: String,
    /// What the study asks, if the file says.
    pub why: Option<String>,
    /// The base experiment file.
    pub config: PathBuf,
    /// The variants, in the file's order.
    pub variants: Vec<Variant>,
    /// The dose–response axes, if the file has a `[dose]` table.
    pub dose: Option<Dose>,
    /// The smallest effect of interest, from the file's `[verdict]` table.
    pub margin: Option<Margin>,
}

/// A study's `[verdict]` table: the smallest effect of interest `δ` (`margin`, in the units of
/// performance) against which a difference can be found equivalent, and why it is that size.
/// Declared before the run.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Margin {
    /// `δ > 0`.
    pub margin: f64,
    /// The reason for its size.
    pub why: String,
}

/// A study's `[dose]` table: two dotted experiment keys, the dose along which a benefit is
/// read (`x`, e.g. `learning.trajectories`) and the key whose values draw one line each
/// (`series`, e.g. `ranges.rank`), and the variants that are not points of the lines
/// (`off_grid`, e.g. the arms that change something else). `dose.svg` draws the others; the
/// dose table of `study.md` lists every variant.
#[derive(Debug, Clone)]
pub struct Dose {
    /// The dose's key.
    pub x: String,
    /// The series' key.
    pub series: String,
    /// The variants that are not points of the figure's lines.
    pub off_grid: Vec<String>,
}

/// One variant: its overrides and the experiment they give.
#[derive(Debug, Clone)]
pub struct Variant {
    /// The variant's name (its output folder).
    pub name: String,
    /// Why the variant is in the study, if the file says.
    pub why: Option<String>,
    /// The experiment file the overrides apply to.
    pub config: PathBuf,
    /// The overrides, as `(dotted key, value)`, in the file's order.
    pub overrides: Vec<(String, toml::Value)>,
    /// The validated experiment, with its task ranges.
    pub experiment: ValidExperiment,
    /// With a `[dose]` table: the variant's values of its two keys, and whether its overrides
    /// change nothing else (a point of the dose figure).
    pub dose: Option<DosePoint>,
}

/// A variant's place on a study's dose axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DosePoint {
    /// The value of [`Dose::x`].
    pub x: f64,
    /// The value of [`Dose::series`].
    pub series: f64,
    /// Whether the variant is a point of the figure's lines (not in `off_grid`).
    pub on_grid: bool,
}

/// The number at dotted `key` of `table`, if there is one.
fn number_at(table: &toml::Table, key: &str) -> Option<f64> {
    let mut parts = key.split('.').peekable();
    let mut at = table;
    while let Some(part) = parts.next() {
        let value = at.get(part)?;
        if parts.peek().is_none() {
            return match value {
                toml::Value::Integer(i) => Some(*i as f64),
                toml::Value::Float(f) => Some(*f),
                _ => None,
            };
        }
        at = value.as_table()?;
    }
    None
}

/// Keys of the study that every variant shares.
const STUDY_KEYS: [&str; 4] = ["domain", "seed", "seeds", "tasks"];

/// The folder of a study's output that holds the curves its variants share: a curve whose
/// inputs (`CurveInputs`) are those of a curve one variant computed is not computed again for
/// another.
const SHARED: &str = "shared";

/// The workspace root, against which a study's relative paths resolve.
fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("xtask lives in the workspace").to_path_buf()
}

/// `path` as a study's outputs record it: relative to the workspace root where it lies inside
/// (so that `study.json` does not depend on where the workspace is checked out), else as is.
fn shown(path: &Path) -> String {
    path.strip_prefix(workspace_root()).unwrap_or(path).display().to_string()
}

/// `path` as written if absolute; else against the workspace root, or, where nothing is there,
/// against the folder of the study file `file` (for a study kept beside its own configs).
fn resolve(path: &str, file: &str) -> PathBuf {
    let p = PathBuf::from(path);
    if p.is_absolute() {
        return p;
    }
    let in_workspace = workspace_root().join(&p);
    match Path::new(file).parent() {
        Some(dir) if !in_workspace.exists() && dir.join(&p).exists() => dir.join(p),
        _ => in_workspace,
    }
}

/// A study file as written: every key is one of these (the variants' other keys are their
/// overrides), and serde refuses the rest by name and line. [`Study::check`] then validates it
/// once.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct StudyFile {
    name: Option<String>,
    why: Option<String>,
    config: String,
    seed: Option<u64>,
    seeds: Option<usize>,
    dose: Option<DoseFile>,
    verdict: Option<Margin>,
    #[serde(default)]
    variants: Vec<VariantFile>,
}

/// A study's `[dose]` table as written.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct DoseFile {
    x: String,
    series: String,
    #[serde(default)]
    off_grid: Vec<String>,
}

/// One `[[variants]]` table as written: its name, reason and base, and every other key an
/// override of the experiment's (a dotted key).
#[derive(Debug, serde::Deserialize)]
struct VariantFile {
    name: String,
    why: Option<String>,
    config: Option<String>,
    #[serde(flatten)]
    overrides: toml::Table,
}

/// `value` if it is not blank.
fn non_empty(value: Option<String>, what: &str) -> anyhow::Result<Option<String>> {
    match value {
        Some(s) if s.trim().is_empty() => bail!("{what} = {s:?}: must be a non-empty string"),
        other => Ok(other),
    }
}

impl Study {
    /// Reads and validates a study file.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses and validates a study's text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> anyhow::Result<Self> {
        let parsed: StudyFile = toml::from_str(text).with_context(|| format!("study {file}"))?;
        Self::check(parsed, file).with_context(|| format!("study {file}"))
    }

    /// Validates a parsed study file: its names, its base and every variant's overridden
    /// experiment (each checked once, as an experiment file is).
    fn check(study: StudyFile, file: &str) -> anyhow::Result<Self> {
        let name = match non_empty(study.name, "key `name`")? {
            Some(name) => {
                check_name(&name).context("key `name`")?;
                name
            }
            None => {
                let stem =
                    Path::new(file).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
                check_name(&stem).context("without a key `name`, the file's stem names the study")?;
                stem
            }
        };
        let why = non_empty(study.why, "key `why`")?;
        if study.seeds == Some(0) {
            bail!("key `seeds` = 0: must be an integer ≥ 1");
        }
        if study.variants.is_empty() {
            bail!("needs at least one [[variants]] table");
        }
        let base_path = resolve(&study.config, file);
        let base = read_table(&base_path).context("key `config`")?;
        let dose = match study.dose {
            None => None,
            Some(DoseFile { x, series, off_grid }) => {
                for key in [&x, &series] {
                    if number_at(&base, key).is_none() {
                        bail!(
                            "[dose]: `{key}` is not a number of the base experiment {}",
                            base_path.display()
                        );
                    }
                }
                Some(Dose { x, series, off_grid })
            }
        };
        if let Some(m) = &study.verdict {
            if !(m.margin.is_finite() && m.margin > 0.0) {
                bail!("[verdict]: key `margin` = {}: must be a finite number > 0", m.margin);
            }
            non_empty(Some(m.why.clone()), "[verdict]: key `why`")?;
        }
        let mut variants: Vec<Variant> = Vec::with_capacity(study.variants.len());
        for (index, entry) in study.variants.into_iter().enumerate() {
            let name = entry.name;
            check_name(&name).with_context(|| format!("variants[{index}]: key `name`"))?;
            if variants.iter().any(|v| v.name == name) {
                bail!("two variants are named `{name}`");
            }
            if name == SHARED {
                bail!(
                    "variants[{index}]: `{SHARED}` is the folder of the curves the variants share; choose another name"
                );
            }
            let what = format!("variant `{name}`");
            let why = non_empty(entry.why, &format!("{what}: key `why`"))?;
            let variant = |e: anyhow::Error| e.context(what.clone());
            let (config_path, mut experiment_table) = match &entry.config {
                None => (base_path.clone(), base.clone()),
                Some(p) => {
                    let path = resolve(p, file);
                    let table = read_table(&path)
                        .with_context(|| format!("key `config` = {p:?}"))
                        .map_err(variant)?;
                    (path, table)
                }
            };
            let mut overrides = Vec::new();
            let written: Vec<(String, toml::Value)> = entry
                .overrides
                .into_iter()
                .flat_map(|(key, value)| dotted(&experiment_table, key, value))
                .collect();
            for (key, value) in written {
                if STUDY_KEYS.contains(&key.as_str()) {
                    bail!(
                        "{what}: key `{key}` = {value}: the domain, seed, seeds and tasks belong to the study (every variant runs on the same tasks)"
                    );
                }
                apply(&mut experiment_table, &key, &value)
                    .with_context(|| format!("{what}: key `{key}` = {value}"))?;
                overrides.push((key, value));
            }
            for key in STUDY_KEYS {
                // A variant's own config may not move it to other tasks either.
                if key != "seed" && key != "seeds" && experiment_table.get(key) != base.get(key) {
                    bail!(
                        "{what}: its config {} has `{key}` = {}, the study's base {} has {}; every variant must run the same tasks",
                        config_path.display(),
                        experiment_table.get(key).map_or("nothing".into(), ToString::to_string),
                        base_path.display(),
                        base.get(key).map_or("nothing".into(), ToString::to_string)
                    );
                }
            }
            let mut experiment = validate(&experiment_table, &overrides)
                .with_context(|| format!("{what} (config {})", config_path.display()))?;
            if !experiment.evaluation.controls {
                bail!(
                    "{what}: key `evaluation.controls` = false: a study compares against the controls, which must be on"
                );
            }
            if let Some(seed) = study.seed {
                experiment = experiment.with_seed(seed);
            }
            if let Some(seeds) = study.seeds {
                experiment =
                    experiment.with_seeds(seeds).with_context(|| format!("{what}: the study's `seeds`"))?;
            }
            let point = dose.as_ref().map(|d| DosePoint {
                x: number_at(&experiment_table, &d.x).unwrap_or(f64::NAN),
                series: number_at(&experiment_table, &d.series).unwrap_or(f64::NAN),
                on_grid: !d.off_grid.contains(&name),
            });
            variants.push(Variant { name, why, config: config_path, overrides, experiment, dose: point });
        }
        if let Some(d) = &dose
            && let Some(unknown) = d.off_grid.iter().find(|n| !variants.iter().any(|v| &v.name == *n))
        {
            bail!("[dose]: key `off_grid` names `{unknown}`, which is no variant");
        }
        Ok(Self { name, why, config: base_path, variants, dose, margin: study.verdict })
    }
}

/// Names become folder names: lower-case letters, digits, `-` and `_`.
fn check_name(name: &str) -> anyhow::Result<()> {
    if name.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-' || c == '_')
        && (1..=64).contains(&name.len())
    {
        Ok(())
    } else {
        bail!("{name:?}: a name is 1 to 64 of a-z, 0-9, `-` and `_`")
    }
}

fn read_table(path: &Path) -> anyhow::Result<toml::Table> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    toml::from_str(&text).with_context(|| format!("in {}", path.display()))
}

/// An override as dotted keys: `learning.alpha = "trained"` written without quotes is, to TOML,
/// the table `learning = { alpha = "trained" }`, which is taken apart along the experiment's own
/// tables into `("learning.alpha", "trained")` (so that it changes that key, not the whole
/// table). A value whose place in the experiment is not a table (or not there) is kept whole.
fn dotted(experiment: &toml::Table, key: String, value: toml::Value) -> Vec<(String, toml::Value)> {
    let mut at = Some(experiment);
    for part in key.split('.') {
        at = at.and_then(|t| t.get(part)).and_then(toml::Value::as_table);
    }
    match (value, at) {
        (toml::Value::Table(inner), Some(_)) => {
            inner.into_iter().flat_map(|(k, v)| dotted(experiment, format!("{key}.{k}"), v)).collect()
        }
        (value, _) => vec![(key, value)],
    }
}

/// Replaces the value at the dotted `key` of `table`. The key must exist, or be one of the
/// experiment's optional keys (`OPTIONAL_KEYS`) or a field of `[pgella]` (added when absent;
/// the experiment's deserializer then decides its name and type); and the value must have the
/// type of the one it replaces: numbers may stand for each other (the experiment's own types
/// decide), arrays for arrays.
fn apply(table: &mut toml::Table, key: &str, value: &toml::Value) -> anyhow::Result<()> {
    let parts: Vec<&str> = key.split('.').collect();
    let (last, path) = parts.split_last().expect("split yields at least one part");
    let mut at = table;
    for (depth, part) in path.iter().enumerate() {
        at = match at.get_mut(*part) {
            Some(toml::Value::Table(t)) => t,
            _ => bail!("unknown key: the experiment has no table `{}`", parts[..=depth].join(".")),
        };
    }
    // A key the table lacks is added if it is one of the experiment's optional keys, or a
    // field of the `[pgella]` table (`pgella::Config`, whose deserializer refuses a name it does
    // not have and decides the type).
    let learner_field = path == ["pgella"];
    if !at.contains_key(*last) && (learner_field || crate::experiment::config::OPTIONAL_KEYS.contains(&key)) {
        at.insert((*last).to_string(), value.clone());
        return Ok(());
    }
    let Some(current) = at.get_mut(*last) else {
        bail!("unknown key: the experiment has no key `{key}`");
    };
    let number = |v: &toml::Value| matches!(v, toml::Value::Integer(_) | toml::Value::Float(_));
    let same_kind = std::mem::discriminant(current) == std::mem::discriminant(value)
        || (number(current) && number(value));
    if !same_kind {
        bail!("wrong type: the experiment's value is {} `{current}`", current.type_str());
    }
    *current = value.clone();
    Ok(())
}

/// Validates the overridden experiment, once. A value that fails to deserialize is named by
/// its key path (`learning.alpha`), and with the override that set it where one did; the
/// experiment's own checks name their keys.
fn validate(table: &toml::Table, overrides: &[(String, toml::Value)]) -> anyhow::Result<ValidExperiment> {
    let experiment: crate::experiment::Experiment =
        serde_path_to_error::deserialize(toml::Value::Table(table.clone())).map_err(|e| {
            let path = e.path().to_string();
            match overrides.iter().find(|(key, _)| *key == path) {
                Some((key, value)) => anyhow::anyhow!("key `{key}` = {value}: {}", e.inner()),
                None => anyhow::anyhow!("key `{path}`: {}", e.inner()),
            }
        })?;
    experiment.check()
}

pub fn run(args: &StudyArgs) -> anyhow::Result<()> {
    configure_threads(args.run.threads)?;
    let mut study = Study::load(&args.file)?;
    for variant in &mut study.variants {
        variant.experiment = args.run.apply(variant.experiment.clone())?;
    }
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!(
            "{}/studies/{}{}",
            crate::reproduce::RUNS,
            study.name,
            if args.run.quick { "-quick" } else { "" }
        ))
    });
    let file = std::fs::read(&args.file).with_context(|| format!("reading {}", args.file.display()))?;
    // Every variant's folder is examined before anything is written, so that a refused study
    // leaves its folder as it was.
    if args.run.merge {
        let folders: Vec<PathBuf> = study.variants.iter().map(|v| out.join(&v.name)).collect();
        earlier::require_complete(
            study.variants.iter().map(|v| &*v.experiment).zip(folders.iter().map(PathBuf::as_path)),
        )?;
    }
    let checking = Progress::new();
    let resume = study
        .variants
        .iter()
        .map(|v| earlier::resumes(&v.experiment, &out, &out.join(&v.name), args.run.asked(), &checking))
        .collect::<Result<Vec<bool>, _>>()?;
    checking.finish();
    let clock = Instant::now();
    let mut rows = Vec::with_capacity(study.variants.len());
    for ((index, variant), &resume) in study.variants.iter().enumerate().zip(&resume) {
        let progress = Progress::new();
        let dir = out.join(&variant.name);
        progress.log(&format!(
            "study {}: variant {} of {} `{}`: {} tasks × {} seeds → {}",
            study.name,
            index + 1,
            study.variants.len(),
            variant.name,
            variant.experiment.tasks,
            variant.experiment.seeds,
            dir.display()
        ));
        let name = format!("study {}, variant {}", study.name, variant.name);
        let shared = out.join(SHARED);
        let options = RunOptions {
            name: &name,
            quick: args.run.quick,
            resume,
            shard: args.run.shard,
            shared: Some(&shared),
        };
        if let Some((summary, timing)) = run_experiment(&variant.experiment, &dir, options, &progress)? {
            rows.push(outputs::Row::new(variant, &summary, &timing));
        }
    }
    if let Some(shard) = args.run.shard {
        eprintln!(
            "shard {shard} of study {}: its units are in {}/*/state; `--resume` without `--shard` writes the outputs once every shard is done",
            study.name,
            out.display()
        );
        return Ok(());
    }
    outputs::judge(&mut rows, study.margin.as_ref().map(|m| m.margin));
    // The study file last: the folder's description follows what it holds.
    crate::io::write_atomic(&out.join("study.toml"), &file)?;
    outputs::write(&out, &study, &rows, args.run.quick)?;
    println!("{}", outputs::markdown(&study, &rows, args.run.quick));
    eprintln!(
        "wrote {}/{{study.md, study.json, study.svg}} and one folder per variant ({:.1} s)",
        out.display(),
        clock.elapsed().as_secs_f64()
    );
    Ok(())
}

#[cfg(test)]
mod tests;
