//! What `reproduce` writes: `curves.csv`, `curves_by_task.csv`, `learned.json` and
//! `summary.json` here, `figure.svg` in `figure`, `report.md` in `report`.

mod figure;
mod report;
#[cfg(test)]
mod tests;

pub use figure::{COLORS, write_figure};
pub use report::{decimals, report, write_report};

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use super::config::{AlphaKind, Experiment, SpaceKind, fraction_names};
use super::diagnostics::{self, Diagnostics};
use super::protocol::{
    BasisSnapshot, Curve, Learned, LearningSummary, OWN_ALPHA, RANDOM_BASIS_CURVE, Timing, curve_names,
};
use super::stats::{Interval, Spread};
use crate::io::write_atomic;

/// Initial, final and area-under-curve performance of one curve over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct CurveSummary {
    /// The curve's name.
    pub curve: String,
    /// Performance before any eNAC iteration.
    pub initial: Interval,
    /// Performance after the last iteration.
    pub r#final: Interval,
    /// Area under the curve per iteration (the trapezoidal mean performance).
    pub area: Interval,
}

fn area(points: &[(usize, f64)]) -> f64 {
    if points.len() < 2 {
        return points.first().map_or(0.0, |p| p.1);
    }
    let span = (points[points.len() - 1].0 - points[0].0) as f64;
    points.windows(2).map(|w| 0.5 * (w[0].1 + w[1].1) * (w[1].0 - w[0].0) as f64).sum::<f64>() / span
}

/// The fraction of evaluation episodes in bounds at a curve's start and end, over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct InBounds {
    /// The curve's name.
    pub curve: String,
    /// Before any eNAC iteration.
    pub initial: Interval,
    /// After the last iteration.
    pub r#final: Interval,
}

/// What a run found: each curve over seeds, and each PG-ELLA curve paired with standard eNAC.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Per-curve summaries, in curve order.
    pub curves: Vec<CurveSummary>,
    /// For each curve but standard eNAC, in curve order: its initial, final and area
    /// performance minus standard eNAC's on the same seed (the same tasks), as mean and 95%
    /// interval over seeds. Pairing removes the spread between seeds' task draws, which the
    /// unpaired intervals of `curves` carry in full.
    pub paired: Vec<CurveSummary>,
    /// With the controls: the PG-ELLA curve of the largest fraction minus `own_alpha`
    /// (`beyond_own_alpha`: transfer beyond the task's own learning) and minus `random_basis`
    /// (`beyond_random_basis`), per seed.
    pub transfer: Vec<CurveSummary>,
    /// The PG-ELLA curve the transfer rows compare.
    pub transfer_curve: String,
    /// Per curve, the fraction of evaluation episodes that stayed in bounds.
    pub in_bounds: Vec<InBounds>,
    /// Trajectories each seed's learning phase sampled (mean and range over seeds).
    pub learning_trajectories: Spread,
    /// Sessions of each seed's learning phase (mean and range over seeds).
    pub learning_sessions: Spread,
    /// The four-way verdicts (SPEC.md §5, "Verdicts") of the transfer curve's differences:
    /// from eNAC (initial, final) and, with the controls, beyond own α and beyond a random basis
    /// (initial, final), Holm-adjusted over these, against the experiment's `[verdict]` margin.
    pub verdicts: Vec<NamedVerdict>,
    /// What explains them (SPEC.md §6, "Diagnostics"), when every seed's state has them.
    pub diagnostics: Option<diagnostics::RunSummary>,
}

/// One difference's four-way verdict.
#[derive(Debug, Clone, Serialize)]
pub struct NamedVerdict {
    /// Which difference: `jumpstart`, `final_vs_enac`, `beyond_own_alpha_initial`, ….
    pub difference: String,
    /// Its tests and verdict.
    #[serde(flatten)]
    pub judged: super::verdict::Judged,
}

/// A seed's initial, final and area-under-curve performance on one curve.
fn measures(curve: &Curve) -> [f64; 3] {
    [curve.points[0].1, curve.points[curve.points.len() - 1].1, area(&curve.points)]
}

fn over_seeds(curve: String, values: &[[f64; 3]]) -> CurveSummary {
    let column = |i: usize| Interval::of(&values.iter().map(|v| v[i]).collect::<Vec<_>>());
    CurveSummary { curve, initial: column(0), r#final: column(1), area: column(2) }
}

/// The curves called `name`.
fn named<'a>(curves: &'a [Curve], name: &'a str) -> impl Iterator<Item = &'a Curve> {
    curves.iter().filter(move |c| c.name == name)
}

/// Curve `name` minus curve `base`, per seed, summarized over seeds.
fn paired_difference(curves: &[Curve], name: &str, base: &str, label: &str) -> CurveSummary {
    let differences: Vec<[f64; 3]> = named(curves, name)
        .map(|c| {
            let b = named(curves, base).find(|b| b.seed == c.seed).expect("every seed has every curve");
            let (a, b) = (measures(c), measures(b));
            [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
        })
        .collect();
    over_seeds(label.to_string(), &differences)
}

/// The PG-ELLA curve of the largest fraction.
fn largest_fraction_curve(experiment: &Experiment) -> String {
    let fractions = &experiment.evaluation.fractions;
    let names = fraction_names(fractions);
    let largest =
        (0..fractions.len()).max_by(|&a, &b| fractions[a].total_cmp(&fractions[b])).expect("a fraction");
    names[largest].clone()
}

/// Summarizes the curves of every seed (as [`run_shard`](super::protocol::run_shard) returns them: every
/// curve for every seed) and the seeds' learning phases.
pub fn summarize(experiment: &Experiment, curves: &[Curve], learning: &[LearningSummary]) -> Summary {
    let names = curve_names(experiment);
    let summaries = names
        .iter()
        .map(|name| over_seeds(name.clone(), &named(curves, name).map(measures).collect::<Vec<_>>()));
    let (pg, others) = names.split_first().expect("the protocol has a standard eNAC curve");
    let paired: Vec<CurveSummary> =
        others.iter().map(|name| paired_difference(curves, name, pg, name)).collect();
    let transfer_curve = largest_fraction_curve(experiment);
    let transfer = if experiment.evaluation.controls {
        vec![
            paired_difference(curves, &transfer_curve, OWN_ALPHA, "beyond_own_alpha"),
            paired_difference(curves, &transfer_curve, RANDOM_BASIS_CURVE, "beyond_random_basis"),
        ]
    } else {
        Vec::new()
    };
    let in_bounds = names
        .iter()
        .map(|name| {
            // Each seed's value is a share of its tasks' evaluation episodes.
            let episodes = experiment.tasks * experiment.evaluation.episodes;
            let of = |i: &dyn Fn(&Curve) -> f64| {
                Interval::of_share(&named(curves, name).map(i).collect::<Vec<_>>(), episodes)
            };
            InBounds {
                curve: name.clone(),
                initial: of(&|c| c.in_bounds[0]),
                r#final: of(&|c| c.in_bounds[c.in_bounds.len() - 1]),
            }
        })
        .collect();
    let at = names.iter().position(|n| *n == transfer_curve).expect("the transfer curve is a curve");
    let from_enac: &CurveSummary = &paired[at - 1];
    let mut family = vec![("jumpstart", from_enac.initial), ("final_vs_enac", from_enac.r#final)];
    if let [own, random] = &transfer[..] {
        family.extend([
            ("beyond_own_alpha_initial", own.initial),
            ("beyond_own_alpha_final", own.r#final),
            ("beyond_random_basis_initial", random.initial),
            ("beyond_random_basis_final", random.r#final),
        ]);
    }
    let margin = experiment.verdict.as_ref().map(|v| v.margin);
    let judged = super::verdict::judge(&family.iter().map(|f| f.1).collect::<Vec<_>>(), margin);
    let verdicts = family
        .iter()
        .zip(judged)
        .map(|((name, _), judged)| NamedVerdict { difference: (*name).to_string(), judged })
        .collect();
    Summary {
        diagnostics: None,
        curves: summaries.collect(),
        paired,
        transfer,
        verdicts,
        transfer_curve,
        in_bounds,
        learning_trajectories: Spread::of(
            &learning.iter().map(|l| l.trajectories as f64).collect::<Vec<_>>(),
        ),
        learning_sessions: Spread::of(&learning.iter().map(|l| l.sessions as f64).collect::<Vec<_>>()),
    }
}

/// Writes `curves.csv` (`curve,seed,iteration,avg_reward,in_bounds`).
pub fn write_curves(dir: &Path, curves: &[Curve]) -> anyhow::Result<()> {
    let mut csv = String::from("curve,seed,iteration,avg_reward,in_bounds\n");
    for c in curves {
        for ((it, v), b) in c.points.iter().zip(&c.in_bounds) {
            writeln!(csv, "{},{},{it},{v},{b}", c.name, c.seed).unwrap();
        }
    }
    write_atomic(&dir.join("curves.csv"), csv.as_bytes())
}

/// Writes `curves_by_task.csv` (`curve,seed,task,iteration,avg_reward,in_bounds`): each task's
/// values behind `curves.csv`. A curve computed before per-task values were kept has no rows.
pub fn write_curves_by_task(dir: &Path, curves: &[Curve]) -> anyhow::Result<()> {
    let mut csv = String::from("curve,seed,task,iteration,avg_reward,in_bounds\n");
    for c in curves {
        for (t, (values, in_bounds)) in c.by_task.iter().zip(&c.by_task_in_bounds).enumerate() {
            for (((it, _), v), b) in c.points.iter().zip(values).zip(in_bounds) {
                writeln!(csv, "{},{},{t},{it},{v},{b}", c.name, c.seed).unwrap();
            }
        }
    }
    write_atomic(&dir.join("curves_by_task.csv"), csv.as_bytes())
}

/// `L` (`d × k`, column-major) as `d` rows of `k`.
fn rows(basis: &[f64], d: usize) -> Vec<Vec<f64>> {
    let k = basis.len().checked_div(d).unwrap_or(0);
    (0..d).map(|i| (0..k).map(|j| basis[i + j * d]).collect()).collect()
}

/// One snapshot's basis and, per task, `s(t)` (null if not observed) and the `θ(t)` eNAC
/// starts from; with the seed's diagnostics, also `‖α(t) − θ(t)‖²_Γ(t)` (`projection`) and
/// `ĝ(t)ᵀ(θ(t) − α(t))` (`first_order`) against the final `α(t)`, `Γ(t)` and `ĝ(t)`.
fn snapshot_json(snapshot: &BasisSnapshot, l: &Learned) -> serde_json::Value {
    let d = l.initial.first().map_or(0, Vec::len);
    let tasks: Vec<serde_json::Value> = snapshot
        .coefficients
        .iter()
        .zip(&l.initial)
        .enumerate()
        .map(|(t, (s, init))| {
            let theta: Vec<f64> = s.as_ref().map_or_else(
                || init.clone(),
                |s| (0..d).map(|i| (0..s.len()).map(|j| snapshot.basis[i + j * d] * s[j]).sum()).collect(),
            );
            let mut task = serde_json::json!({ "task": t, "observed": s.is_some(), "s": s, "theta": theta });
            if let Some(diagnostics) = &l.snapshots.diagnostics {
                let alpha = &l.snapshots.own_alpha[t];
                task["projection"] = diagnostics::projection(alpha, &diagnostics.hessians[t], &theta).into();
                task["first_order"] =
                    diagnostics::first_order(&diagnostics.gradients[t], alpha, &theta).into();
            }
            task
        })
        .collect();
    serde_json::json!({ "fraction": snapshot.fraction, "basis": rows(&snapshot.basis, d), "tasks": tasks })
}

/// A seed's diagnostics per task: `Γ(t)` (`d` rows of `d`), `ĝ(t)`, `J(α(t))` and the noise
/// of `α(t)` (null where a repeat diverged).
fn diagnostics_json(diagnostics: &Diagnostics, d: usize) -> serde_json::Value {
    let tasks: Vec<serde_json::Value> = (0..diagnostics.gradients.len())
        .map(|t| {
            serde_json::json!({
                "task": t,
                "hessian": rows(&diagnostics.hessians[t], d),
                "gradient": diagnostics.gradients[t],
                "value": diagnostics.values[t],
                "alpha_noise": diagnostics.noise[t],
            })
        })
        .collect();
    serde_json::json!({ "repeats": diagnostics::REPEATS, "tasks": tasks })
}

/// Writes `learned.json`: per seed, the basis `L` and every task's `s(t)` and `θ(t) = L s(t)`
/// at each fraction, each task's `α(t)` as the final learner holds it, and the random basis of
/// the control with its fitted coefficients.
pub fn write_learned(
    dir: &Path,
    experiment: &super::ValidExperiment,
    learned: &[Learned],
) -> anyhow::Result<()> {
    let seeds: Vec<serde_json::Value> = learned
        .iter()
        .enumerate()
        .map(|(index, l)| -> anyhow::Result<serde_json::Value> {
            let mut seed = serde_json::json!({
                "seed_index": index,
                "seed": l.seed,
                "fractions": l.snapshots.bases.iter().map(|b| snapshot_json(b, l)).collect::<Vec<_>>(),
                "own_alpha": l.snapshots.own_alpha,
                "random_basis": snapshot_json(&l.snapshots.random, l),
                "initial_theta": l.initial,
                "tasks": l.tasks.iter().enumerate().map(|(t, task)| serde_json::json!({
                    "task": t,
                    "task_seed": super::protocol::task_seed(l.seed, t),
                    "params": params(task).unwrap_or(serde_json::Value::Null),
                    "goal": dynamics::Environment::goal(task),
                })).collect::<Vec<_>>(),
            });
            if let Some(diagnostics) = &l.snapshots.diagnostics {
                seed["diagnostics"] = diagnostics_json(diagnostics, experiment.dim());
            }
            // The planted span of the run, where its tasks share one (`lq`: `U_j` by rows).
            if let Some(family) = experiment.ranges().family(l.seed)? {
                seed["family"] = serde_json::to_value(family)?;
            }
            Ok(seed)
        })
        .collect::<anyhow::Result<_>>()?;
    let json = serde_json::json!({
        "format": "pg-ella-rs learned.json 2",
        "domain": experiment.domain.name(),
        "d": experiment.dim(),
        "k": experiment.pgella.k,
        "layout": "θ = vec(Θ) of d = n·m entries, column-major: action j's n feature weights are θ[j·n .. (j+1)·n], features [x − g, 1]; basis: d rows of k columns (L[i][j]); s: k coefficients, null for a task not observed at that fraction; theta: the policy eNAC starts from on that task, L s(t), or initial_theta for a task not observed; own_alpha: α(t) per task as the final learner holds it; random_basis: the control's random L with s fitted by the same lasso; tasks: each task's seed for the config's ranges (cargo xtask simulate <domain> --policy learned.json --task T rebuilds it and runs θ(t)), its system parameters and goal; diagnostics (SPEC.md §6): per task Γ(t) (d rows of d), ĝ(t) (the gradient of the measured average reward at α(t)), value J(α(t)) and alpha_noise (what the spread of α(t) over repeated productions costs in J); per task of each fraction and of random_basis, projection ‖α(t) − θ‖²_Γ(t) and first_order ĝ(t)ᵀ(θ − α(t)) for its θ",
        "seeds": seeds,
    });
    write_atomic(
        &dir.join("learned.json"),
        named_base(experiment, &serde_json::to_string_pretty(&json)?).as_bytes(),
    )
}

/// The run's diagnostics over seeds (`None` if a seed's state predates them).
pub fn summarize_diagnostics(
    experiment: &Experiment,
    curves: &[Curve],
    learned: &[Learned],
) -> Option<diagnostics::RunSummary> {
    let transfer = largest_fraction_curve(experiment);
    let at = fraction_names(&experiment.evaluation.fractions).iter().position(|n| *n == transfer)?;
    let enac = &curve_names(experiment)[0];
    let seeds: Option<Vec<diagnostics::SeedInputs<'_>>> = learned
        .iter()
        .enumerate()
        .map(|(seed, l)| {
            let pg = curves.iter().find(|c| c.seed == seed && c.name == *enac)?;
            let reference = l
                .tasks
                .iter()
                .zip(&pg.by_task)
                .map(|(task, values)| match (experiment.evaluation.exact, task) {
                    (true, dynamics::AnyTask::Lq(lq)) => lq.expected_average_reward_of(
                        &lq.system.theta_star(),
                        &experiment.policy.sigma,
                        experiment.evaluation.horizon,
                    ),
                    _ => values[values.len() - 1],
                })
                .collect();
            Some(diagnostics::SeedInputs {
                diagnostics: l.snapshots.diagnostics.as_ref()?,
                alpha: &l.snapshots.own_alpha,
                reference,
                transfer_start: l.snapshots.bases[at].parameters(&l.initial),
                random_start: l.snapshots.random.parameters(&l.initial),
            })
        })
        .collect();
    let reference = if experiment.evaluation.exact && experiment.domain == dynamics::Domain::Lq {
        "optimum"
    } else {
        "enac_end"
    };
    seeds.filter(|s| !s.is_empty()).map(|s| diagnostics::summarize(&s, reference))
}

/// Writes `summary.json`.
pub fn write_summary(
    dir: &Path,
    experiment: &Experiment,
    summary: &Summary,
    timing: &Timing,
    quick: bool,
) -> anyhow::Result<()> {
    let json = serde_json::json!({
        "domain": experiment.domain.name(),
        "quick": quick,
        "reading": reading(experiment),
        "curves": summary.curves,
        "paired_differences": summary.paired,
        "transfer_curve": summary.transfer_curve,
        "transfer": summary.transfer,
        "in_bounds": summary.in_bounds,
        "verdicts": summary.verdicts,
        "verdict_margin": experiment.verdict,
        "diagnostics": summary.diagnostics,
        "learning_phase": {
            "trajectories": summary.learning_trajectories,
            "sessions": summary.learning_sessions,
        },
        "configuration": experiment,
        "wall_time_seconds": timing.seconds,
        "wall_time": "summed over the protocol's units (each seed's learning phase and each curve of each seed), over every invocation that computed them",
        "threads": timing.threads,
        "versions": {
            "pg-ella-rs": env!("CARGO_PKG_VERSION"),
            "rustc": env!("RUSTC_VERSION"),
            "git": git_revision(),
        },
        "statistics": "mean and 95% confidence interval (Student's t) over seeds; performance is the mean over tasks of the average reward over episodes; paired_differences are, per seed, a curve's value minus standard eNAC's on the same tasks; transfer rows are, per seed, transfer_curve's value minus own_alpha's (beyond_own_alpha) and minus random_basis's (beyond_random_basis); in_bounds is the mean over tasks of the fraction of evaluation episodes that reached the horizon without leaving the domain, with Wilson's score interval on the effective number of episodes (n_eff = p(1 − p) / v, v the variance of the mean over seeds, at most the episodes counted; Student's t quantile on seeds − 1 degrees of freedom), so that it stays within [0, 1]; learning_phase gives the mean, min and max over seeds",
    });
    write_atomic(
        &dir.join("summary.json"),
        named_base(experiment, &serde_json::to_string_pretty(&json)?).as_bytes(),
    )
}

fn git_revision() -> Option<String> {
    let out = std::process::Command::new("git").args(["rev-parse", "--short", "HEAD"]).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// A task's system parameters as JSON (`learned.json` records them, and `simulate` beside its
/// trajectories).
pub(crate) fn params(task: &dynamics::AnyTask) -> anyhow::Result<serde_json::Value> {
    anyhow::Context::context(serde_json::to_value(task.parameters()), "serializing the system's parameters")
}

/// Which reading of the protocol ran, in words and as keys.
fn reading(experiment: &Experiment) -> serde_json::Value {
    let l = &experiment.learning;
    serde_json::json!({
        "alpha": l.alpha,
        "passes": l.passes,
        "inner_steps": experiment.pgella.inner_steps,
        "space": experiment.evaluation.space,
        "controls": experiment.evaluation.controls,
        "description": reading_text(experiment),
    })
}

pub fn reading_text(experiment: &Experiment) -> String {
    let l = &experiment.learning;
    let alpha = match l.alpha {
        AlphaKind::OneStep if experiment.pgella.inner_steps == 1 => {
            "α(t) is one eNAC step per session from the task's last α (the paper's text)".to_string()
        }
        AlphaKind::OneStep => {
            format!(
                "α(t) is {} eNAC steps per session from the task's last α (the paper's text: one)",
                experiment.pgella.inner_steps
            )
        }
        AlphaKind::Trained => format!(
            "α(t) from trained policies (the first author's code): each task trained first for {} iterations of {} trajectories × {} steps at the best of the fixed rates {:?}, then one fixed step of {} × that rate per session",
            l.training_iterations,
            l.training_trajectories,
            l.training_horizon,
            l.training_rates,
            l.visit_rate
        ),
    };
    let passes = if l.passes == 1 {
        "one pass over the tasks (the paper's text)".to_string()
    } else {
        format!("{} passes over the tasks", l.passes)
    };
    let space = match experiment.evaluation.space {
        SpaceKind::Parameters => "eNAC evaluated in the parameters θ from L s(t) (the paper's text)",
        SpaceKind::Coefficients => {
            "eNAC evaluated in the coefficients s with L fixed, unobserved tasks from s = 0"
        }
    };
    format!("{alpha}; {passes}; {space}")
}

/// The report's text.
/// The texts of the outputs are written for the paper's base learner, eNAC; this names the
/// configured one in them (`base.estimator`), so that a REINFORCE run's report, figure and
/// summary say REINFORCE.
fn named_base(experiment: &Experiment, text: &str) -> String {
    text.replace("eNAC", experiment.base.estimator.name())
}
