//! A study's dose–response: with a `[dose]` table, the benefit of PG-ELLA's basis beyond each
//! task's own `α(t)` at the start (the paired `beyond_own_alpha` initial difference) against the
//! dose, one line per series, beside the benefit predicted from `α(t)`'s distance to the
//! optimum (on `lq`, where the optimum is known): `dose.svg`, and a table in `study.md` and
//! `study.json`.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use dynamics::AnyRanges;
use plotters::prelude::*;
use serde::Serialize;

use super::outputs::Row;
use super::{Study, Variant};
use crate::experiment::Summary;
use crate::experiment::stats::Interval;
use crate::io::write_atomic;

/// One variant's point of the dose–response.
#[derive(Debug, Clone, Serialize)]
pub struct DoseRow {
    /// The variant.
    pub variant: String,
    /// The dose (the value of the study's `[dose] x` key).
    pub x: f64,
    /// The series (the value of its `series` key).
    pub series: f64,
    /// Whether the variant is a point of the figure's lines.
    pub on_grid: bool,
    /// PG-ELLA's start minus own α's, per seed (mean and 95% interval).
    pub benefit: Interval,
    /// On `lq`: `J* − J(α)`, the mean over seeds of own α's distance to the optimum at the start.
    pub alpha_gap: Option<f64>,
    /// On `lq` with `k ≥ k*`: the benefit if all of `α`'s gap were isotropic noise that a
    /// `k`-dimensional basis removes but for the share `(k + k(d − k)/T)/d`.
    pub predicted: Option<f64>,
    /// The measured noise of `α(t)` (SPEC.md §6, "Diagnostics"), mean over seeds.
    pub alpha_noise: Option<f64>,
    /// `predicted` with that noise in place of the whole gap.
    pub predicted_from_noise: Option<f64>,
}

/// `J*` of an `lq` experiment, `−(Σσ² + p w²)`, and its planted rank; `None` elsewhere.
fn optimum(variant: &Variant) -> Option<(f64, usize)> {
    let AnyRanges::Lq(r) = variant.experiment.ranges() else { return None };
    let sigma = &variant.experiment.policy.sigma;
    Some((-(sigma.iter().map(|s| s * s).sum::<f64>() + r.p as f64 * r.w * r.w), r.rank))
}

impl DoseRow {
    /// The point of `variant`, if the study has a `[dose]` table.
    pub fn new(variant: &Variant, summary: &Summary) -> Option<Self> {
        let point = variant.dose?;
        let own = summary.curves.iter().find(|c| c.curve == crate::experiment::protocol::OWN_ALPHA)?;
        let e = &variant.experiment;
        let alpha_gap = optimum(variant).map(|(best, _)| best - own.initial.mean);
        let removed = optimum(variant).and_then(|(_, rank)| {
            let (k, d, t) = (e.pgella.k as f64, e.dim() as f64, e.tasks as f64);
            (e.pgella.k >= rank).then(|| 1.0 - (k + k * (d - k) / t) / d)
        });
        let predicted = removed.map(|r| r * alpha_gap.unwrap_or(0.0));
        let alpha_noise = summary.diagnostics.as_ref().map(|d| d.alpha_noise.mean);
        Some(Self {
            variant: variant.name.clone(),
            x: point.x,
            series: point.series,
            on_grid: point.on_grid,
            benefit: summary.transfer.first()?.initial,
            alpha_gap,
            predicted,
            alpha_noise,
            predicted_from_noise: removed.zip(alpha_noise).map(|(r, n)| r * n),
        })
    }
}

/// The dose table of `study.md`.
pub fn markdown(study: &Study, rows: &[Row]) -> String {
    let Some(dose) = &study.dose else { return String::new() };
    let mut s = String::new();
    writeln!(
        s,
        "\n## Dose–response\n\nThe benefit of the basis beyond each task's own α(t) at the start (PG-ELLA's start minus own α's, \
         per seed; mean and 95% interval), against `{}`, one line per `{}` in `dose.svg` (the variants marked •; the \
         others are arms of their own). On `lq` the optimum is known: the gap is J* − J(α), own α's distance to it, and the \
         prediction is the benefit if all of that gap were isotropic noise, of which a basis of k ≥ k* columns keeps \
         the share (k + k(d − k)/T)/d. α's noise is measured (SPEC.md §6, \"Diagnostics\"): what the spread of α(t) \
         over repeated productions costs in J, the part of the gap a basis can remove; the last column is the \
         prediction with it in place of the whole gap.\n",
        dose.x, dose.series
    )
    .unwrap();
    writeln!(s, "| variant | `{}` | `{}` | beyond own α (initial) | own α's gap | predicted | α's noise | predicted from the noise |\n| --- | --- | --- | --- | --- | --- | --- | --- |", dose.x, dose.series)
        .unwrap();
    let shown = |v: Option<f64>| v.map_or_else(|| "—".to_string(), |v| format!("{v:+.4}"));
    for r in rows.iter().filter_map(|r| r.dose.as_ref()) {
        writeln!(
            s,
            "| `{}`{} | {} | {} | {} | {} | {} | {} | {} |",
            r.variant,
            if r.on_grid { " •" } else { "" },
            r.x,
            r.series,
            super::outputs::signed(&r.benefit),
            r.alpha_gap.map_or_else(|| "—".to_string(), |g| format!("{g:.4}")),
            shown(r.predicted),
            r.alpha_noise.map_or_else(|| "—".to_string(), |g| format!("{g:.4}")),
            shown(r.predicted_from_noise)
        )
        .unwrap();
    }
    s
}

/// `dose.svg`: the benefit against the dose (log scale), one line per series with its 95% band,
/// and a dashed zero line.
pub fn write_figure(dir: &Path, study: &Study, rows: &[Row]) -> anyhow::Result<()> {
    let Some(dose) = &study.dose else { return Ok(()) };
    let points: Vec<&DoseRow> = rows.iter().filter_map(|r| r.dose.as_ref()).filter(|r| r.on_grid).collect();
    if points.is_empty() {
        return Ok(());
    }
    let mut series: Vec<f64> = points.iter().map(|r| r.series).collect();
    series.sort_by(f64::total_cmp);
    series.dedup();
    let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) = (f64::INFINITY, f64::NEG_INFINITY, 0.0f64, 0.0f64);
    for r in &points {
        x_lo = x_lo.min(r.x);
        x_hi = x_hi.max(r.x);
        y_lo = y_lo.min(r.benefit.low).min(r.predicted.unwrap_or(0.0));
        y_hi = y_hi.max(r.benefit.high).max(r.predicted.unwrap_or(0.0));
    }
    let pad = 0.08 * (y_hi - y_lo).max(1e-9);
    let (x_lo, x_hi) = (x_lo.max(1e-9) / 1.3, x_hi.max(1e-9) * 1.3);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 560)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("{}: PG-ELLA's start beyond own α(t) (mean, 95% interval over seeds)", study.name),
                ("sans-serif", 18),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d((x_lo..x_hi).log_scale(), (y_lo - pad)..(y_hi + pad))?;
        chart
            .configure_mesh()
            .x_desc(dose.x.as_str())
            .y_desc("beyond own α, initial")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| if y.abs() < 1e-12 { "0".to_string() } else { format!("{y:+.2}") })
            .label_style(("sans-serif", 14))
            .draw()?;
        chart.draw_series(DashedLineSeries::new(
            vec![(x_lo, 0.0), (x_hi, 0.0)],
            5,
            5,
            BLACK.stroke_width(1),
        ))?;
        for (i, value) in series.iter().enumerate() {
            // The curves' palette, less its black (eNAC's).
            let palette = &crate::experiment::outputs::COLORS[1..];
            let color = palette[i % palette.len()];
            let mut line: Vec<&DoseRow> = points.iter().copied().filter(|r| r.series == *value).collect();
            line.sort_by(|a, b| a.x.total_cmp(&b.x));
            let band: Vec<(f64, f64)> = line
                .iter()
                .map(|r| (r.x, r.benefit.high))
                .chain(line.iter().rev().map(|r| (r.x, r.benefit.low)))
                .collect();
            chart.draw_series(std::iter::once(Polygon::new(band, color.mix(0.18).filled())))?;
            chart
                .draw_series(LineSeries::new(
                    line.iter().map(|r| (r.x, r.benefit.mean)),
                    color.stroke_width(2),
                ))?
                .label(format!("{} = {value}", dose.series))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
            chart.draw_series(line.iter().map(|r| Circle::new((r.x, r.benefit.mean), 4, color.filled())))?;
            // The prediction, where there is one, as open circles.
            chart.draw_series(
                line.iter()
                    .filter_map(|r| r.predicted.map(|p| Circle::new((r.x, p), 5, color.stroke_width(1)))),
            )?;
        }
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
            .label("predicted (open circles)")
            .legend(|(x, y)| Circle::new((x + 10, y), 5, BLACK.stroke_width(1)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()?;
        root.present()?;
    }
    write_atomic(&dir.join("dose.svg"), svg.as_bytes()).context("writing dose.svg")
}
