//! `figure.svg`: every curve with its 95% band over seeds, and the paired differences from standard eNAC.

use std::path::Path;

use anyhow::Context;
use plotters::prelude::*;

use super::super::config::Experiment;
use super::super::protocol::{Curve, OWN_ALPHA, RANDOM_BASIS_CURVE, curve_names};
use super::super::stats::Interval;
use super::{largest_fraction_curve, named_base};
use crate::io::write_atomic;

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
pub(crate) type Series = (String, Vec<(f64, Interval)>);

/// The intervals over seeds of each named curve, or (with `base`) of its per-seed difference
/// from `base` on the same tasks and streams.
pub(crate) fn series_of(names: &[String], curves: &[Curve], base: Option<&str>) -> Vec<Series> {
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
pub(crate) fn y_range(series: &[Series], include: Option<f64>) -> std::ops::Range<f64> {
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
pub(crate) fn draw_panel<DB: DrawingBackend>(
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

pub(crate) fn label(name: &str) -> String {
    match (name, name.strip_prefix("pgella_")) {
        (_, Some(pct)) => format!("PG-ELLA ({pct}% tasks observed)"),
        (OWN_ALPHA, _) => "control: eNAC from own α(t)".to_string(),
        (RANDOM_BASIS_CURVE, _) => "control: random basis".to_string(),
        _ => "Standard eNAC".to_string(),
    }
}
