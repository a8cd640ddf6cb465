//! What `reproduce` writes: `curves.csv`, `summary.json`, `figure.svg` and `report.md`.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use plotters::prelude::*;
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

/// Summarizes the curves of every seed (as [`run`](super::protocol::run) returns them: every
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
                    "params": crate::simulate::params(task).unwrap_or(serde_json::Value::Null),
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
        "k": experiment.learning.k,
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
    let seeds: Option<Vec<diagnostics::SeedInputs<'_>>> = learned
        .iter()
        .enumerate()
        .map(|(seed, l)| {
            let pg = curves.iter().find(|c| c.seed == seed && c.name == curve_names(experiment)[0])?;
            let at = fraction_names(&experiment.evaluation.fractions).iter().position(|n| *n == transfer)?;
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

/// The curves' colours, standard eNAC's (black) first; the dose figure uses the rest.
pub const COLORS: [RGBColor; 7] = [
    RGBColor(0, 0, 0),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// One line of a figure panel: a curve's name and, per evaluation point, its iteration and
/// the interval over seeds.
type Series = (String, Vec<(f64, Interval)>);

/// The intervals over seeds of each named curve, or (with `base`) of its per-seed difference
/// from `base` on the same tasks and streams.
fn series_of(names: &[String], curves: &[Curve], base: Option<&str>) -> Vec<Series> {
    names
        .iter()
        .filter(|name| base != Some(name.as_str()))
        .map(|name| {
            let of: Vec<&Curve> = curves.iter().filter(|c| &c.name == name).collect();
            let minus = |c: &Curve, i: usize| {
                base.map_or(0.0, |b| {
                    curves
                        .iter()
                        .find(|o| o.name == b && o.seed == c.seed)
                        .map_or(f64::NAN, |o| o.points[i].1)
                })
            };
            let points = of[0]
                .points
                .iter()
                .enumerate()
                .map(|(i, (it, _))| {
                    let values: Vec<f64> = of.iter().map(|c| c.points[i].1 - minus(c, i)).collect();
                    (*it as f64, Interval::of(&values))
                })
                .collect();
            (name.clone(), points)
        })
        .collect()
}

/// The y range of a panel: every band and mean, padded by 5% (and `include`, e.g. zero).
fn y_range(series: &[Series], include: Option<f64>) -> std::ops::Range<f64> {
    let (mut lo, mut hi) = include.map_or((f64::INFINITY, f64::NEG_INFINITY), |v| (v, v));
    for (_, pts) in series {
        for (_, iv) in pts {
            lo = lo.min(iv.low);
            hi = hi.max(iv.high);
        }
    }
    let pad = 0.05 * (hi - lo).max(1e-9);
    (lo - pad)..(hi + pad)
}

/// Draws one panel: every series' mean as a line, a shaded 95% band for those in `banded`; the
/// top panel (`legend`) carries the legend, the bottom one a dashed zero line.
fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    (title, y_desc): (&str, &str),
    series: &[Series],
    names: &[String],
    banded: &[&str],
    (x_max, y): (f64, std::ops::Range<f64>),
    legend: bool,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    // Tick labels with the decimals a tenth of the range needs, and never "-0".
    let decimals =
        usize::try_from((-((y.end - y.start) / 10.0).log10().floor()).max(0.0) as i64).unwrap_or(0);
    let y_label = move |v: &f64| {
        let text = format!("{v:.decimals$}");
        if text.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') {
            text.trim_start_matches('-').to_string()
        } else {
            text
        }
    };
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 17))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..x_max, y)?;
    chart
        .configure_mesh()
        .x_desc("Iterations")
        .y_desc(y_desc)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&y_label)
        .draw()?;
    if !legend {
        chart.draw_series(DashedLineSeries::new([(0.0, 0.0), (x_max, 0.0)], 6, 4, BLACK.stroke_width(1)))?;
    }
    for (name, pts) in series {
        let color = COLORS[names.iter().position(|n| n == name).unwrap_or(0) % COLORS.len()];
        if banded.contains(&name.as_str()) {
            let band: Vec<(f64, f64)> = pts
                .iter()
                .map(|(x, iv)| (*x, iv.high))
                .chain(pts.iter().rev().map(|(x, iv)| (*x, iv.low)))
                .collect();
            // Black's band in light gray, so that it and the other band stay apart where they overlap.
            let fill = if color == BLACK { RGBColor(150, 150, 150).mix(0.3) } else { color.mix(0.2) };
            chart.draw_series(std::iter::once(Polygon::new(band, fill.filled())))?;
        }
        let line = chart
            .draw_series(LineSeries::new(pts.iter().map(|(x, iv)| (*x, iv.mean)), color.stroke_width(2)))?;
        if legend {
            line.label(label(name))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        }
    }
    if legend {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 12))
            .draw()?;
    }
    Ok(())
}

/// Writes `figure.svg`. Top: the mean performance of each curve, with a shaded 95% band for
/// standard eNAC and for the PG-ELLA curve of the largest fraction (more bands blend into
/// one). Bottom: each curve's paired difference from standard eNAC per iteration, seed by
/// seed on the same tasks and streams, with the band of the largest fraction's. The title
/// names the run (`name`), its seed and size, and "quick" for a quick run; a caption says what
/// the lines and bands are.
pub fn write_figure(
    dir: &Path,
    experiment: &Experiment,
    curves: &[Curve],
    name: &str,
    quick: bool,
) -> anyhow::Result<()> {
    let names = curve_names(experiment);
    let transfer_curve = largest_fraction_curve(experiment);
    let absolute = series_of(&names, curves, None);
    let paired = series_of(&names, curves, Some(&names[0]));
    let x_max = experiment.evaluation.iterations as f64;
    let title = format!(
        "{}: {name}, seed {}, {} seeds × {} tasks{}",
        experiment.domain.name().to_uppercase(),
        experiment.seed,
        experiment.seeds,
        experiment.tasks,
        if quick { " (quick: numbers that mean nothing)" } else { "" }
    );
    let caption = [
        format!(
            "Lines: mean over {} seeds of the performance (the mean over {} tasks of the average reward over {} evaluation episodes).",
            experiment.seeds, experiment.tasks, experiment.evaluation.episodes
        ),
        "Bands: 95% Student-t intervals over seeds, for standard eNAC and the largest fraction's PG-ELLA (top) and its paired difference (bottom).".to_string(),
        "Bottom: per seed, each curve minus standard eNAC on the same tasks and random streams (colors as above); above the dashed zero line is better than eNAC.".to_string(),
    ];
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 860)).into_drawing_area();
        root.fill(&WHITE)?;
        let (head, rest) = root.split_vertically(40);
        head.draw(&Text::new(title, (15, 10), ("sans-serif", 20).into_font()))?;
        let (top, rest) = rest.split_vertically(450);
        let (bottom, foot) = rest.split_vertically(310);
        let banded = [names[0].as_str(), transfer_curve.as_str()];
        draw_panel(
            &top,
            ("Performance", "Average reward"),
            &absolute,
            &names,
            &banded,
            (x_max, y_range(&absolute, None)),
            true,
        )?;
        draw_panel(
            &bottom,
            ("Paired difference from standard eNAC", "Difference in average reward"),
            &paired,
            &names,
            &banded,
            (x_max, y_range(&paired, Some(0.0))),
            false,
        )?;
        for (line, y) in caption.iter().zip((8..).step_by(18)) {
            foot.draw(&Text::new(line.clone(), (15, y), ("sans-serif", 12).into_font()))?;
        }
        root.present()?;
    }
    write_atomic(&dir.join("figure.svg"), named_base(experiment, &svg).as_bytes())
        .context("writing figure.svg")
}

fn label(name: &str) -> String {
    match (name, name.strip_prefix("pgella_")) {
        (_, Some(pct)) => format!("PG-ELLA ({pct}% tasks observed)"),
        (OWN_ALPHA, _) => "control: eNAC from own α(t)".to_string(),
        (RANDOM_BASIS_CURVE, _) => "control: random basis".to_string(),
        _ => "Standard eNAC".to_string(),
    }
}

/// Which reading of the protocol ran, in words and as keys.
fn reading(experiment: &Experiment) -> serde_json::Value {
    let l = &experiment.learning;
    serde_json::json!({
        "alpha": l.alpha,
        "passes": l.passes,
        "inner_steps": l.inner_steps,
        "space": experiment.evaluation.space,
        "controls": experiment.evaluation.controls,
        "description": reading_text(experiment),
    })
}

pub fn reading_text(experiment: &Experiment) -> String {
    let l = &experiment.learning;
    let alpha = match l.alpha {
        AlphaKind::OneStep if l.inner_steps == 1 => {
            "α(t) is one eNAC step per session from the task's last α (the paper's text)".to_string()
        }
        AlphaKind::OneStep => {
            format!(
                "α(t) is {} eNAC steps per session from the task's last α (the paper's text: one)",
                l.inner_steps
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

/// Writes `report.md`: what this run found for each of the paper's claims.
pub fn write_report(
    dir: &Path,
    experiment: &Experiment,
    summary: &Summary,
    timing: &Timing,
    quick: bool,
) -> anyhow::Result<()> {
    let report = report(experiment, summary, timing, quick);
    write_atomic(&dir.join("report.md"), report.as_bytes())
}

fn verdict(a: &Interval, b: &Interval) -> &'static str {
    if a.n < 2 || b.n < 2 {
        // One seed has no interval: nothing can be called significant.
        if a.mean > b.mean { "higher with one seed (no confidence interval)" } else { "no (one seed)" }
    } else if a.above(b) {
        "yes (95% intervals do not overlap)"
    } else if a.mean > b.mean {
        "higher mean, but the 95% intervals overlap"
    } else {
        "no"
    }
}

fn fmt(iv: &Interval) -> String {
    if iv.n < 2 {
        return format!("{:.4} (one seed)", iv.mean);
    }
    format!("{:.4} [{:.4}, {:.4}]", iv.mean, iv.low, iv.high)
}

fn wall_time(timing: &Timing) -> String {
    let threads = match timing.threads.as_slice() {
        [] => String::new(),
        [one] => format!(" on {one} thread{}", if *one == 1 { "" } else { "s" }),
        many => format!(" on {} threads", many.iter().map(ToString::to_string).collect::<Vec<_>>().join("/")),
    };
    format!("wall time {:.1} s{threads} (summed over the protocol's units)", timing.seconds)
}

/// A paired difference's verdict: whether its 95% interval lies above zero.
fn paired_verdict(d: &Interval) -> String {
    if d.n < 2 {
        return format!("{:+.4} (one seed)", d.mean);
    }
    let verdict = if d.low > 0.0 {
        "above zero"
    } else if d.high < 0.0 {
        "below zero"
    } else {
        "contains zero"
    };
    let p = decimals(d);
    format!("{:+.p$} [{:+.p$}, {:+.p$}], {verdict}", d.mean, d.low, d.high)
}

/// Enough decimals for an interval's half-width to show two significant digits (at least four,
/// at most eight): the quadrotor's differences are ten thousand times smaller than SM's.
pub fn decimals(d: &Interval) -> usize {
    let half = 0.5 * (d.high - d.low);
    if half.is_nan() || half <= 0.0 {
        return 4;
    }
    (1.0 - half.log10().floor()).clamp(4.0, 8.0) as usize
}

/// An interval with signs, at the precision its width asks for.
fn fmt_signed(d: &Interval) -> String {
    if d.n < 2 {
        return format!("{:+.4} (one seed)", d.mean);
    }
    let p = decimals(d);
    format!("{:+.p$} [{:+.p$}, {:+.p$}]", d.mean, d.low, d.high)
}

/// The report's diagnostics table (SPEC.md §6, "Diagnostics").
fn write_diagnostics(s: &mut String, d: &diagnostics::RunSummary, summary: &Summary) {
    let reference = match d.gap_reference {
        "optimum" => "its optimum (closed form)",
        _ => "standard eNAC's final value (a lower bound on the gap to the optimum)",
    };
    writeln!(
        s,
        "\n## Diagnostics\n\nWhat explains the verdicts (SPEC.md §6, \"Diagnostics\"): per task, from the final learner's `α(t)`, `Γ(t)` and the gradient `ĝ(t)` of the measured reward at `α(t)`; the mean over tasks per seed, then the mean and 95% interval over seeds. `θ` is the start of `{}` (or of the random basis).\n",
        summary.transfer_curve
    )
    .unwrap();
    writeln!(s, "| diagnostic | value |\n| --- | --- |").unwrap();
    let rows = [
        ("noise of `α(t)`: what removing its spread alone could gain", &d.alpha_noise),
        (&*format!("gap of `α(t)` to {reference}"), &d.gap),
        ("noise share (noise over gap, per seed)", &d.noise_share),
        ("first-order term `ĝᵀ(θ − α)`", &d.first_order),
        ("`‖α − θ‖²_Γ`", &d.projection),
        ("first-order term, random basis", &d.random_first_order),
        ("`‖α − θ‖²_Γ`, random basis", &d.random_projection),
    ];
    for (what, value) in rows {
        writeln!(s, "| {what} | {} |", fmt_signed(value)).unwrap();
    }
    if let Some(own) = summary.transfer.first() {
        writeln!(
            s,
            "| measured: `{}` minus `own_alpha`, initial | {} |",
            summary.transfer_curve,
            fmt_signed(&own.initial)
        )
        .unwrap();
    }
    if d.tasks_without_noise > 0 {
        writeln!(
            s,
            "\n{} tasks have no noise estimate: a repeat of their `α(t)` diverged.",
            d.tasks_without_noise
        )
        .unwrap();
    }
}

/// The report's text.
/// The texts of the outputs are written for the paper's base learner, eNAC; this names the
/// configured one in them (`base.estimator`), so that a REINFORCE run's report, figure and
/// summary say REINFORCE.
fn named_base(experiment: &Experiment, text: &str) -> String {
    text.replace("eNAC", experiment.base.estimator.name())
}

/// The report, naming the configured base learner.
pub fn report(experiment: &Experiment, summary: &Summary, timing: &Timing, quick: bool) -> String {
    named_base(experiment, &report_for_enac(experiment, summary, timing, quick))
}

fn report_for_enac(experiment: &Experiment, summary: &Summary, timing: &Timing, quick: bool) -> String {
    let mut s = String::new();
    let domain = experiment.domain.name();
    writeln!(s, "# Reproduction report: `{domain}`\n").unwrap();
    if quick {
        writeln!(s, "**Quick mode**: a scaled-down protocol (smoke test), not the paper's; these numbers say nothing about the claims.\n").unwrap();
    }
    writeln!(
        s,
        "{} tasks, {} seed{}, {} eNAC iterations per task, {} trajectories per iteration, {} evaluation episodes of {} steps; {}.\n",
        experiment.tasks,
        experiment.seeds,
        if experiment.seeds == 1 { "" } else { "s" },
        experiment.evaluation.iterations,
        experiment.evaluation.trajectories,
        experiment.evaluation.episodes,
        experiment.evaluation.horizon,
        wall_time(timing)
    )
    .unwrap();
    writeln!(s, "| curve | initial | final | area under curve |\n| --- | --- | --- | --- |").unwrap();
    for c in &summary.curves {
        writeln!(s, "| {} | {} | {} | {} |", label(&c.curve), fmt(&c.initial), fmt(&c.r#final), fmt(&c.area))
            .unwrap();
    }
    writeln!(s, "\nMean and 95% confidence interval over seeds of the mean average reward over tasks (higher is better).\n").unwrap();
    writeln!(
        s,
        "**Reading**: {}.\n\n**Learning phase**: {} sessions and {} trajectories per seed (mean over seeds).\n",
        reading_text(experiment),
        summary.learning_sessions.mean,
        summary.learning_trajectories.mean
    )
    .unwrap();
    let pg = &summary.curves[0];
    let position = |name: &str| summary.curves.iter().position(|c| c.curve == name);
    let full_at = position(&summary.transfer_curve).expect("the largest fraction's curve");
    let full = &summary.curves[full_at];
    let paired = &summary.paired[full_at - 1];
    writeln!(
        s,
        "| the paper's claim | this run (95% intervals of the two curves) | paired per seed (PG-ELLA − eNAC, same tasks) |\n| --- | --- | --- |"
    )
    .unwrap();
    for (claim, ella, base, difference) in [
        ("beats standard eNAC in initial performance", &full.initial, &pg.initial, &paired.initial),
        ("beats standard eNAC in final performance", &full.r#final, &pg.r#final, &paired.r#final),
        ("learns faster (area under the curve)", &full.area, &pg.area, &paired.area),
    ] {
        writeln!(
            s,
            "| {} {claim} | {} | {} |",
            label(&full.curve),
            verdict(ella, base),
            paired_verdict(difference)
        )
        .unwrap();
    }
    let fractions = experiment.evaluation.fractions.len();
    let ella = &summary.curves[1..=fractions];
    let increasing = ella.windows(2).all(|w| w[1].initial.mean >= w[0].initial.mean);
    let values: Vec<String> = ella.iter().map(|c| format!("{:.4}", c.initial.mean)).collect();
    let differences: Vec<String> = summary.paired[..fractions]
        .iter()
        .map(|d| format!("{:+.p$}", d.initial.mean, p = decimals(&d.initial)))
        .collect();
    writeln!(
        s,
        "| initial performance grows with the fraction of tasks observed | {} ({}) | differences {} |",
        if increasing { "yes" } else { "no" },
        values.join(" → "),
        differences.join(" → ")
    )
    .unwrap();
    writeln!(
        s,
        "\nThe claims' verdicts ask for non-overlapping 95% intervals of the two curves. The paired column compares \
         each PG-ELLA curve with standard eNAC on the same seed, where both ran on the same tasks, so the spread \
         between seeds' task draws cancels; it is the sharper test, reported beside the verdict, not in its place.\n"
    )
    .unwrap();
    writeln!(
        s,
        "| minus standard eNAC, per seed | initial | final | area under curve |\n| --- | --- | --- | --- |"
    )
    .unwrap();
    for d in &summary.paired {
        writeln!(
            s,
            "| {} | {} | {} | {} |",
            label(&d.curve),
            paired_verdict(&d.initial),
            paired_verdict(&d.r#final),
            paired_verdict(&d.area)
        )
        .unwrap();
    }
    if !summary.transfer.is_empty() {
        writeln!(
            s,
            "\n## Transfer or single-task learning?\n\n{} minus each control, per seed (same tasks, same random streams). \
             `own_alpha` runs eNAC from each task's own α(t) as the final learner holds it: what the task learned alone. \
             `random_basis` runs it from a random basis of the same k (unit-length Gaussian columns), s fitted to the same \
             α(t), Γ(t) by the same lasso. Transfer is claimed only where an interval lies above zero.\n",
            label(&summary.transfer_curve)
        )
        .unwrap();
        writeln!(s, "| difference | initial | final | area under curve |\n| --- | --- | --- | --- |")
            .unwrap();
        for (d, what) in summary
            .transfer
            .iter()
            .zip(["beyond own α (transfer beyond the task's own learning)", "beyond a random basis"])
        {
            writeln!(
                s,
                "| {what} | {} | {} | {} |",
                paired_verdict(&d.initial),
                paired_verdict(&d.r#final),
                paired_verdict(&d.area)
            )
            .unwrap();
        }
    }
    writeln!(s, "\n## Verdicts\n").unwrap();
    match &experiment.verdict {
        Some(v) => writeln!(
            s,
            "Four-way (SPEC.md §5, \"Verdicts\"), Holm-adjusted over these {} tests, against the smallest effect of interest δ = {} declared in the experiment file: {}.\n",
            summary.verdicts.len(),
            v.margin,
            v.why
        )
        .unwrap(),
        None => writeln!(
            s,
            "Four-way (SPEC.md §5, \"Verdicts\"), Holm-adjusted over these {} tests; the experiment file declares no margin, so nothing can be found equivalent.\n",
            summary.verdicts.len()
        )
        .unwrap(),
    }
    writeln!(
        s,
        "| difference | verdict | p (zero), Holm | p (equivalence), Holm |\n| --- | --- | --- | --- |"
    )
    .unwrap();
    for v in &summary.verdicts {
        let j = &v.judged;
        writeln!(
            s,
            "| {} | {} | {:.3} | {} |",
            v.difference,
            super::verdict::text(j),
            j.p_zero_holm,
            j.p_equivalence_holm.map_or_else(|| "—".to_string(), |p| format!("{p:.3}"))
        )
        .unwrap();
    }
    if let Some(d) = &summary.diagnostics {
        write_diagnostics(&mut s, d, summary);
    }
    writeln!(s, "\n## Can the domain tell learners apart?\n").unwrap();
    let gain = pg.r#final.mean - pg.initial.mean;
    writeln!(
        s,
        "Standard eNAC moves from {:.4} to {:.4} (gain {gain:+.4}) over {} iterations.",
        pg.initial.mean, pg.r#final.mean, experiment.evaluation.iterations
    )
    .unwrap();
    writeln!(s, "\n| curve | episodes in bounds, initial | episodes in bounds, final |\n| --- | --- | --- |")
        .unwrap();
    for b in &summary.in_bounds {
        writeln!(s, "| {} | {} | {} |", label(&b.curve), fmt_share(&b.initial), fmt_share(&b.r#final))
            .unwrap();
    }
    writeln!(
        s,
        "\nThe share of evaluation episodes that reach the horizon without leaving the domain, mean over tasks, then \
         mean and 95% interval over seeds (Wilson's, on the effective number of episodes, so that it stays within 0 \
         and 100%; SPEC.md §5). A trajectory that leaves earns the worst reward inside the bounds on every \
         remaining step (SPEC.md §4), so leaving never pays."
    )
    .unwrap();
    s
}

fn fmt_share(iv: &Interval) -> String {
    if iv.n < 2 {
        return format!("{:.1}% (one seed)", 100.0 * iv.mean);
    }
    format!("{:.1}% [{:.1}, {:.1}]", 100.0 * iv.mean, 100.0 * iv.low, 100.0 * iv.high)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::ValidExperiment;
    use crate::experiment::protocol::experiment_path;

    #[test]
    fn the_summary_names_the_compiler_it_was_built_with() {
        // Set by build.rs from `rustc --version`; "unknown" if that failed.
        assert!(env!("RUSTC_VERSION").starts_with("rustc 1."), "{}", env!("RUSTC_VERSION"));
    }
    use dynamics::Domain;

    fn curve(name: &str, seed: usize, start: f64, end: f64) -> Curve {
        Curve {
            name: name.to_string(),
            seed,
            points: vec![(0, start), (10, end)],
            in_bounds: vec![1.0, 1.0],
            by_task: vec![vec![start, end]],
            by_task_in_bounds: vec![vec![1.0, 1.0]],
        }
    }

    #[test]
    fn pairing_by_seed_sees_a_jumpstart_that_the_unpaired_intervals_hide() {
        let experiment = ValidExperiment::load(&experiment_path(Domain::MassSpring)).expect("sm.toml loads");
        let names = curve_names(&experiment);
        // Seeds whose tasks differ a lot (starts −1, −3, −5); every PG-ELLA curve starts
        // 0.1 ± 0.02 above eNAC on its own seed and ends where eNAC ends. Curves in scrambled
        // order, so pairing has to go by seed, not by position.
        let jump = [0.1, 0.12, 0.08];
        let mut curves = Vec::new();
        for seed in [2, 0, 1] {
            let start = -1.0 - 2.0 * seed as f64;
            for name in names.iter().rev() {
                // The random basis starts where eNAC does; every other curve 0.1 ± 0.02 above.
                let lift = if name == "pg" || name == RANDOM_BASIS_CURVE { 0.0 } else { jump[seed] };
                curves.push(curve(name, seed, start + lift, -0.5));
            }
        }
        let summary = summarize(&experiment, &curves, &[]);
        assert_eq!(summary.curves.len(), names.len());
        assert_eq!(summary.paired.len(), names.len() - 1);
        let (pg, full) = (&summary.curves[0], &summary.curves[names.len() - 3]);
        assert_eq!(full.curve, "pgella_100");
        assert_eq!(summary.transfer_curve, "pgella_100");
        // Beyond own α: the same lift on both, so exactly zero; beyond the random basis: 0.1.
        let (own, random) = (&summary.transfer[0], &summary.transfer[1]);
        assert_eq!((own.initial.mean, own.initial.low, own.initial.high), (0.0, 0.0, 0.0));
        assert!((random.initial.mean - 0.1).abs() < 1e-12 && random.initial.low > 0.0, "{random:?}");
        assert!((full.initial.mean - pg.initial.mean - 0.1).abs() < 1e-12);
        assert!(!full.initial.above(&pg.initial), "unpaired: the seeds' spread swamps 0.1");
        for d in summary.paired.iter().filter(|d| d.curve != RANDOM_BASIS_CURVE) {
            assert!((d.initial.mean - 0.1).abs() < 1e-12, "{d:?}");
            // Student's t, 2 degrees of freedom: 4.303 · 0.02 / √3 ≈ 0.0497.
            assert!((d.initial.high - d.initial.mean - 0.0497).abs() < 1e-3, "{d:?}");
            assert!(d.initial.low > 0.0);
            assert_eq!((d.r#final.mean, d.r#final.low, d.r#final.high), (0.0, 0.0, 0.0));
            // Area of a straight line from start to end: the mean of the two, so half the jump.
            assert!((d.area.mean - 0.05).abs() < 1e-12, "{d:?}");
        }
        let text = report(&experiment, &summary, &Timing::default(), false);
        assert!(
            text.contains(
                "higher mean, but the 95% intervals overlap | +0.1000 [+0.0503, +0.1497], above zero |"
            ),
            "{text}"
        );
        assert!(text.contains("| PG-ELLA (100% tasks observed) beats standard eNAC in final performance | no | +0.0000 [+0.0000, +0.0000], contains zero |"), "{text}");
        // Every seed the same difference, 0, within sm.toml's δ = 0.1: equivalent.
        assert!(text.contains("| beyond_own_alpha_initial | equivalent |"), "{text}");
    }
}
