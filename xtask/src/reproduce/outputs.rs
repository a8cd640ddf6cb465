//! What `reproduce` writes: `curves.csv`, `summary.json`, `figure.svg` and `report.md`.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use plotters::prelude::*;
use serde::Serialize;

use super::config::Experiment;
use super::protocol::{Curve, Timing, curve_names};
use super::stats::Interval;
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

/// Per-curve summaries, in curve order.
pub fn summarize(experiment: &Experiment, curves: &[Curve]) -> Vec<CurveSummary> {
    curve_names(experiment)
        .into_iter()
        .map(|name| {
            let of: Vec<&Curve> = curves.iter().filter(|c| c.name == name).collect();
            let initial: Vec<f64> = of.iter().map(|c| c.points[0].1).collect();
            let last: Vec<f64> = of.iter().map(|c| c.points[c.points.len() - 1].1).collect();
            let areas: Vec<f64> = of.iter().map(|c| area(&c.points)).collect();
            CurveSummary {
                curve: name,
                initial: Interval::of(&initial),
                r#final: Interval::of(&last),
                area: Interval::of(&areas),
            }
        })
        .collect()
}

/// Writes `curves.csv` (`curve,seed,iteration,avg_reward`).
pub fn write_curves(dir: &Path, curves: &[Curve]) -> anyhow::Result<()> {
    let mut csv = String::from("curve,seed,iteration,avg_reward\n");
    for c in curves {
        for (it, v) in &c.points {
            writeln!(csv, "{},{},{it},{v}", c.name, c.seed).unwrap();
        }
    }
    write_atomic(&dir.join("curves.csv"), csv.as_bytes())
}

/// Writes `summary.json`.
pub fn write_summary(
    dir: &Path,
    experiment: &Experiment,
    summaries: &[CurveSummary],
    timing: &Timing,
    quick: bool,
) -> anyhow::Result<()> {
    let json = serde_json::json!({
        "domain": experiment.domain.name(),
        "quick": quick,
        "curves": summaries,
        "configuration": experiment,
        "wall_time_seconds": timing.seconds,
        "wall_time": "summed over the protocol's units (each seed's learning phase and each curve of each seed), over every invocation that computed them",
        "threads": timing.threads,
        "untimed_units": timing.untimed,
        "versions": {
            "pg-ella-rs": env!("CARGO_PKG_VERSION"),
            "rustc": option_env!("RUSTC_VERSION").unwrap_or("see `rustc --version`"),
            "git": git_revision(),
        },
        "statistics": "mean and 95% confidence interval (Student's t) over seeds; performance is the mean over tasks of the average reward over episodes",
    });
    write_atomic(&dir.join("summary.json"), serde_json::to_string_pretty(&json)?.as_bytes())
}

fn git_revision() -> Option<String> {
    let out = std::process::Command::new("git").args(["rev-parse", "--short", "HEAD"]).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

const COLORS: [RGBColor; 5] = [
    RGBColor(0, 0, 0),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(214, 39, 40),
];

/// Writes `figure.svg`: the mean performance of each curve with a shaded 95% band.
pub fn write_figure(dir: &Path, experiment: &Experiment, curves: &[Curve]) -> anyhow::Result<()> {
    let names = curve_names(experiment);
    let mut series = Vec::new();
    for name in &names {
        let of: Vec<&Curve> = curves.iter().filter(|c| &c.name == name).collect();
        let points: Vec<(f64, Interval)> = of[0]
            .points
            .iter()
            .enumerate()
            .map(|(i, (it, _))| {
                (*it as f64, Interval::of(&of.iter().map(|c| c.points[i].1).collect::<Vec<_>>()))
            })
            .collect();
        series.push((name.clone(), points));
    }
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (_, pts) in &series {
        for (_, iv) in pts {
            lo = lo.min(iv.low);
            hi = hi.max(iv.high);
        }
    }
    let pad = 0.05 * (hi - lo).max(1e-9);
    let x_max = experiment.evaluation.iterations as f64;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (800, 500)).into_drawing_area();
        root.fill(&WHITE)?;
        let title = format!("{}: PG-ELLA vs. standard eNAC", experiment.domain.name().to_uppercase());
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..x_max, (lo - pad)..(hi + pad))?;
        chart.configure_mesh().x_desc("Iterations").y_desc("Average reward").draw()?;
        for (i, (name, pts)) in series.iter().enumerate() {
            let color = COLORS[i % COLORS.len()];
            let band: Vec<(f64, f64)> = pts
                .iter()
                .map(|(x, iv)| (*x, iv.high))
                .chain(pts.iter().rev().map(|(x, iv)| (*x, iv.low)))
                .collect();
            chart.draw_series(std::iter::once(Polygon::new(band, color.mix(0.2).filled())))?;
            let label = label(name);
            chart
                .draw_series(LineSeries::new(pts.iter().map(|(x, iv)| (*x, iv.mean)), color.stroke_width(2)))?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
    }
    write_atomic(&dir.join("figure.svg"), svg.as_bytes()).context("writing figure.svg")
}

fn label(name: &str) -> String {
    match name.strip_prefix("pgella_") {
        Some(pct) => format!("PG-ELLA ({pct}% tasks observed)"),
        None => "Standard eNAC".to_string(),
    }
}

/// Writes `report.md`: what this run found for each of the paper's claims.
pub fn write_report(
    dir: &Path,
    experiment: &Experiment,
    summaries: &[CurveSummary],
    timing: &Timing,
    quick: bool,
) -> anyhow::Result<()> {
    let report = report(experiment, summaries, timing, quick);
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
    let untimed = match timing.untimed {
        0 => String::new(),
        n => format!("; {n} units resumed from state without a recorded time are not included"),
    };
    format!("wall time {:.1} s{threads} (summed over the protocol's units{untimed})", timing.seconds)
}

/// The report's text.
pub fn report(experiment: &Experiment, summaries: &[CurveSummary], timing: &Timing, quick: bool) -> String {
    let mut s = String::new();
    let domain = experiment.domain.name();
    writeln!(s, "# Reproduction report: `{domain}`\n").unwrap();
    if quick {
        writeln!(s, "**Quick mode**: a scaled-down protocol (smoke test), not the paper's; these numbers say nothing about the claims.\n").unwrap();
    }
    writeln!(
        s,
        "{} tasks, {} seeds, {} eNAC iterations per task, {} trajectories per iteration, {} evaluation episodes of {} steps; {}.\n",
        experiment.tasks, experiment.seeds, experiment.evaluation.iterations, experiment.evaluation.trajectories, experiment.evaluation.episodes,
        experiment.evaluation.horizon, wall_time(timing)
    )
    .unwrap();
    writeln!(s, "| curve | initial | final | area under curve |\n| --- | --- | --- | --- |").unwrap();
    for c in summaries {
        writeln!(s, "| {} | {} | {} | {} |", label(&c.curve), fmt(&c.initial), fmt(&c.r#final), fmt(&c.area))
            .unwrap();
    }
    writeln!(s, "\nMean and 95% confidence interval over seeds of the mean average reward over tasks (higher is better).\n").unwrap();
    let pg = &summaries[0];
    let full = summaries.last().expect("at least one PG-ELLA curve");
    writeln!(s, "| the paper's claim | this run |\n| --- | --- |").unwrap();
    writeln!(
        s,
        "| PG-ELLA (all tasks observed) beats standard eNAC in initial performance | {} |",
        verdict(&full.initial, &pg.initial)
    )
    .unwrap();
    writeln!(
        s,
        "| PG-ELLA (all tasks observed) beats standard eNAC in final performance | {} |",
        verdict(&full.r#final, &pg.r#final)
    )
    .unwrap();
    writeln!(
        s,
        "| PG-ELLA (all tasks observed) learns faster (area under the curve) | {} |",
        verdict(&full.area, &pg.area)
    )
    .unwrap();
    let ella = &summaries[1..];
    let increasing = ella.windows(2).all(|w| w[1].initial.mean >= w[0].initial.mean);
    let values: Vec<String> = ella.iter().map(|c| format!("{:.4}", c.initial.mean)).collect();
    writeln!(
        s,
        "| initial performance grows with the fraction of tasks observed | {} ({}) |",
        if increasing { "yes" } else { "no" },
        values.join(" → ")
    )
    .unwrap();
    s
}
