//! What `study` writes: `study.json`, `study.md` and `study.svg`, one row per variant.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use plotters::prelude::*;
use serde::Serialize;

use super::{Study, Variant};
use crate::experiment::stats::{Interval, Spread};
use crate::experiment::verdict::{self, Judged, Verdict};
use crate::experiment::{CurveSummary, Summary, Timing, decimals, reading_text};
use crate::io::write_atomic;

/// One variant's findings, each a mean and 95% interval over seeds. The differences are paired:
/// per seed, on the same tasks and random streams.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// The variant's name.
    pub variant: String,
    /// Why it is in the study, if the study file says.
    pub why: Option<String>,
    /// The experiment file the overrides apply to.
    pub config: String,
    /// The overrides, as written in the study file.
    pub overrides: Vec<String>,
    /// Which reading of the protocol ran, in words.
    pub reading: String,
    /// The PG-ELLA curve compared (the largest fraction of tasks observed).
    pub transfer_curve: String,
    /// `transfer_curve − pg`, initial performance: the paper's jumpstart.
    pub jumpstart: Interval,
    /// `transfer_curve − pg`, final performance.
    pub final_vs_enac: Interval,
    /// `transfer_curve − pg`, area under the curve.
    pub area_vs_enac: Interval,
    /// `transfer_curve − own_alpha`: initial, final, area.
    pub beyond_own_alpha: CurveSummary,
    /// `transfer_curve − random_basis`: initial, final, area.
    pub beyond_random_basis: CurveSummary,
    /// The transfer curve's final performance.
    pub final_performance: Interval,
    /// Standard eNAC's final performance.
    pub enac_final_performance: Interval,
    /// The transfer curve's area under the curve.
    pub area: Interval,
    /// Share of standard eNAC's final evaluation episodes that stayed in bounds.
    pub enac_in_bounds_final: Interval,
    /// Trajectories each seed's learning phase sampled (mean and range over seeds).
    pub learning_trajectories: Spread,
    /// Each seed's wall time (its learning phase and all its curves), seconds (mean and range).
    pub wall_time_seconds: Spread,
    /// The threads the units ran on.
    pub threads: Vec<usize>,
    /// The one-line verdict (after [`judge`]).
    pub verdict: String,
    /// The four-way verdicts of the row's six differences (after [`judge`]).
    pub verdicts: Option<RowVerdicts>,
    /// The variant's point of the study's dose–response, if it has a `[dose]` table.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dose: Option<super::dose::DoseRow>,
}

impl Row {
    /// The row of a variant that ran.
    pub fn new(variant: &Variant, summary: &Summary, timing: &Timing) -> Self {
        let position = |name: &str| summary.curves.iter().position(|c| c.curve == name);
        let at = position(&summary.transfer_curve).expect("the transfer curve is a curve");
        let paired = &summary.paired[at - 1];
        let (own, random) = (&summary.transfer[0], &summary.transfer[1]);
        let enac_bounds = &summary.in_bounds[0];
        Self {
            variant: variant.name.clone(),
            why: variant.why.clone(),
            config: super::shown(&variant.config),
            overrides: variant.overrides.iter().map(|(k, v)| format!("{k} = {v}")).collect(),
            reading: reading_text(&variant.experiment),
            transfer_curve: summary.transfer_curve.clone(),
            jumpstart: paired.initial,
            final_vs_enac: paired.r#final,
            area_vs_enac: paired.area,
            beyond_own_alpha: own.clone(),
            beyond_random_basis: random.clone(),
            final_performance: summary.curves[at].r#final,
            enac_final_performance: summary.curves[0].r#final,
            area: summary.curves[at].area,
            enac_in_bounds_final: enac_bounds.r#final,
            learning_trajectories: summary.learning_trajectories,
            wall_time_seconds: Spread::of(&timing.per_seed),
            threads: timing.threads.clone(),
            verdict: String::new(),
            verdicts: None,
            dose: super::dose::DoseRow::new(variant, summary),
        }
    }
}

/// The six verdicts of a row, each against the study's margin and Holm-adjusted over the
/// study's family (every row's six).
#[derive(Debug, Clone, Serialize)]
pub struct RowVerdicts {
    /// PG-ELLA − eNAC, initial (the jumpstart).
    pub jumpstart: Judged,
    /// PG-ELLA − eNAC, final.
    pub final_vs_enac: Judged,
    /// PG-ELLA − own α, initial and final.
    pub beyond_own_alpha: [Judged; 2],
    /// PG-ELLA − random basis, initial and final.
    pub beyond_random_basis: [Judged; 2],
}

/// A claim against eNAC in words: above, below, equivalent or inconclusive.
fn claim(j: &Judged) -> String {
    match j.verdict {
        Verdict::Transfer => "above".to_string(),
        Verdict::Negative => "below".to_string(),
        _ => verdict::text(j),
    }
}

/// Judges every row's six differences as one family against `margin` (SPEC.md §5,
/// "Verdicts"), and writes each row's verdicts and its one-line verdict.
pub fn judge(rows: &mut [Row], margin: Option<f64>) {
    let family: Vec<Interval> = rows
        .iter()
        .flat_map(|r| {
            [
                r.jumpstart,
                r.final_vs_enac,
                r.beyond_own_alpha.initial,
                r.beyond_own_alpha.r#final,
                r.beyond_random_basis.initial,
                r.beyond_random_basis.r#final,
            ]
        })
        .collect();
    let judged = verdict::judge(&family, margin);
    for (row, j) in rows.iter_mut().zip(judged.chunks(6)) {
        let v = RowVerdicts {
            jumpstart: j[0],
            final_vs_enac: j[1],
            beyond_own_alpha: [j[2], j[3]],
            beyond_random_basis: [j[4], j[5]],
        };
        row.verdict = if row.jumpstart.n < 2 {
            "one seed: no verdict".to_string()
        } else {
            format!(
                "jumpstart over eNAC: {}; final over eNAC: {}; beyond own α: start {}, end {}; beyond random basis: start {}, end {}",
                claim(&v.jumpstart),
                claim(&v.final_vs_enac),
                verdict::text(&v.beyond_own_alpha[0]),
                verdict::text(&v.beyond_own_alpha[1]),
                verdict::text(&v.beyond_random_basis[0]),
                verdict::text(&v.beyond_random_basis[1]),
            )
        };
        row.verdicts = Some(v);
    }
}

/// A signed difference with its interval, to the decimals its width asks for.
pub(super) fn signed(d: &Interval) -> String {
    if d.n < 2 {
        return format!("{:+.4} (one seed)", d.mean);
    }
    let p = decimals(d);
    format!("{:+.p$} [{:+.p$}, {:+.p$}]", d.mean, d.low, d.high)
}

/// A count or a time: its mean and range over seeds.
fn fmt_spread(d: &Spread, p: usize) -> String {
    if d.n < 2 {
        return format!("{:.p$} (one seed)", d.mean);
    }
    format!("{:.p$} ({:.p$}–{:.p$})", d.mean, d.min, d.max)
}

fn fmt_plain(d: &Interval, p: usize) -> String {
    if d.n < 2 {
        return format!("{:.p$} (one seed)", d.mean);
    }
    format!("{:.p$} [{:.p$}, {:.p$}]", d.mean, d.low, d.high)
}

/// `study.md`'s text.
pub fn markdown(study: &Study, rows: &[Row], quick: bool) -> String {
    let mut s = String::new();
    writeln!(s, "# Study `{}`\n", study.name).unwrap();
    if let Some(why) = &study.why {
        writeln!(s, "{why}\n").unwrap();
    }
    if quick {
        writeln!(s, "**Quick mode**: every variant scaled down (smoke test); these numbers say nothing about the claims.\n").unwrap();
    }
    if let Some(first) = study.variants.first() {
        let e = &first.experiment;
        writeln!(
            s,
            "Domain `{}`, {} tasks, {} seed{} from base seed {}; base experiment `{}`.\n",
            e.domain.name(),
            e.tasks,
            e.seeds,
            if e.seeds == 1 { "" } else { "s" },
            e.seed,
            study.config.file_name().map_or_else(String::new, |f| f.to_string_lossy().into_owned())
        )
        .unwrap();
    }
    writeln!(
        s,
        "Every difference is paired: per seed, the PG-ELLA curve of the largest fraction minus standard eNAC \
         (`pg`), minus `own_alpha` (eNAC from each task's own α(t): what the task learned alone) or minus \
         `random_basis` (eNAC from a random basis of the same k), on the same tasks and random streams; then mean \
         and 95% interval over seeds. Higher is better. Transfer is claimed only where the differences from both \
         controls lie above zero. A curve whose inputs are those of another variant's is computed once and shared \
         (SPEC.md §6); each row's wall time counts every curve the variant uses, so it is what the variant costs \
         alone.\n"
    )
    .unwrap();
    writeln!(
        s,
        "| variant | learning trajectories per seed (mean, range) | jumpstart (− eNAC, initial) | beyond own α (initial) | beyond random basis (initial) | final − eNAC | beyond own α (final) | beyond random basis (final) | area − eNAC | final performance | eNAC final in bounds (%) | wall time per seed (s; mean, range) |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    )
    .unwrap();
    for r in rows {
        writeln!(
            s,
            "| `{}` | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r.variant,
            fmt_spread(&r.learning_trajectories, 0),
            signed(&r.jumpstart),
            signed(&r.beyond_own_alpha.initial),
            signed(&r.beyond_random_basis.initial),
            signed(&r.final_vs_enac),
            signed(&r.beyond_own_alpha.r#final),
            signed(&r.beyond_random_basis.r#final),
            signed(&r.area_vs_enac),
            fmt_plain(&r.final_performance, 4),
            fmt_plain(
                &Interval {
                    mean: 100.0 * r.enac_in_bounds_final.mean,
                    low: 100.0 * r.enac_in_bounds_final.low,
                    high: 100.0 * r.enac_in_bounds_final.high,
                    n: r.enac_in_bounds_final.n
                },
                1
            ),
            fmt_spread(&r.wall_time_seconds, 1),
        )
        .unwrap();
    }
    s.push_str(&super::dose::markdown(study, rows));
    writeln!(s, "\n## Verdicts\n").unwrap();
    match &study.margin {
        Some(m) => writeln!(s, "Four-way verdicts (SPEC.md §5), Holm-adjusted over the study's {} tests, against the smallest effect of interest δ = {} declared in the study file: {}\n", 6 * rows.len(), m.margin, m.why).unwrap(),
        None => writeln!(s, "Four-way verdicts (SPEC.md §5), Holm-adjusted over the study's {} tests; the study file declares no margin, so nothing can be found equivalent.\n", 6 * rows.len()).unwrap(),
    }
    for r in rows {
        writeln!(s, "- `{}`: {}.", r.variant, r.verdict).unwrap();
    }
    writeln!(s, "\n## The variants\n").unwrap();
    for r in rows {
        let overrides = if r.overrides.is_empty() {
            "no overrides".to_string()
        } else {
            format!("`{}`", r.overrides.join("`, `"))
        };
        let why = r.why.as_ref().map_or(String::new(), |w| format!(": {w}"));
        writeln!(s, "- `{}` ({overrides}){why}\n  Reading: {}.", r.variant, r.reading).unwrap();
    }
    s
}

/// Writes `study.json`, `study.md` and `study.svg` into `dir`.
pub fn write(dir: &Path, study: &Study, rows: &[Row], quick: bool) -> anyhow::Result<()> {
    let json = serde_json::json!({
        "study": study.name,
        "why": study.why,
        "quick": quick,
        "config": super::shown(&study.config),
        "rows": rows,
        "statistics": "per seed, the PG-ELLA curve of the largest fraction (transfer_curve) minus pg (jumpstart, final_vs_enac, area_vs_enac), minus own_alpha (beyond_own_alpha) and minus random_basis (beyond_random_basis), on the same tasks; then the mean and 95% confidence interval (Student's t) over seeds. enac_in_bounds_final is a share, with Wilson's score interval on the effective number of episodes (as summary.json's in_bounds), within [0, 1]; learning_trajectories and wall_time_seconds are the mean, min and max over seeds. Performance is the mean over tasks of the average reward over evaluation episodes; area is the trapezoidal mean over the evaluation iterations.",
        "margin": study.margin,
        "verdict_rule": "each of a row's six differences (jumpstart, final_vs_enac, beyond_own_alpha and beyond_random_basis, initial and final) gets one of four verdicts, its tests Holm-adjusted over the study's family of every row's six: transfer (the two-sided t-test of a zero mean rejects at 5%, the mean above zero), negative (it rejects, the mean below zero), equivalent (two one-sided t-tests reject |mean| ≥ margin at 5%), inconclusive (none of these; minimum_detectable is the effect the data could have detected at 80% power, two-sided 5%, and seeds_needed the seeds with which the margin would be); the standard error is the interval's, (high − mean)/t(0.975, n − 1); in the one-line verdict, above and below stand for transfer and negative against eNAC",
    });
    write_atomic(&dir.join("study.json"), serde_json::to_string_pretty(&json)?.as_bytes())?;
    write_atomic(&dir.join("study.md"), markdown(study, rows, quick).as_bytes())?;
    super::dose::write_figure(dir, study, rows)?;
    write_forest(dir, study, rows)
}

const SERIES: [(&str, RGBColor); 3] = [
    ("PG-ELLA − eNAC", RGBColor(0, 0, 0)),
    ("PG-ELLA − own α(t)", RGBColor(31, 119, 180)),
    ("PG-ELLA − random basis", RGBColor(255, 127, 14)),
];

/// `study.svg`: a forest plot, one row per variant, one panel per measure, the three paired
/// differences with their 95% intervals, and a zero line.
fn write_forest(dir: &Path, study: &Study, rows: &[Row]) -> anyhow::Result<()> {
    type Pick = fn(&Row) -> [Interval; 3];
    let panels: [(&str, Pick); 3] = [
        ("initial performance", |r| [r.jumpstart, r.beyond_own_alpha.initial, r.beyond_random_basis.initial]),
        ("final performance", |r| {
            [r.final_vs_enac, r.beyond_own_alpha.r#final, r.beyond_random_basis.r#final]
        }),
        ("area under the curve", |r| [r.area_vs_enac, r.beyond_own_alpha.area, r.beyond_random_basis.area]),
    ];
    let height = 140 + 60 * rows.len() as u32;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1200, height)).into_drawing_area();
        root.fill(&WHITE)?;
        let root = root.titled(
            &format!("{}: paired differences per variant (mean, 95% interval over seeds)", study.name),
            ("sans-serif", 20),
        )?;
        let (body, legend) = root.split_vertically(height - 60);
        let columns = body.split_evenly((1, 3));
        let count = rows.len();
        for (column, (panel, (title, pick))) in columns.iter().zip(panels).enumerate() {
            let first = column == 0;
            let (mut lo, mut hi) = (0.0f64, 0.0f64);
            for r in rows {
                for iv in pick(r) {
                    lo = lo.min(iv.low);
                    hi = hi.max(iv.high);
                }
            }
            let pad = 0.08 * (hi - lo).max(1e-9);
            let mut chart = ChartBuilder::on(panel)
                .caption(title, ("sans-serif", 16))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(if first { 150 } else { 10 })
                .build_cartesian_2d((lo - pad)..(hi + pad), -0.5..(count as f64 - 0.5))?;
            let names: Vec<String> = rows.iter().map(|r| r.variant.clone()).collect();
            chart
                .configure_mesh()
                .disable_y_mesh()
                .y_labels(count)
                .label_style(("sans-serif", 14))
                .y_label_formatter(&|y| {
                    let i = y.round();
                    if !first || (y - i).abs() > 1e-6 || i < 0.0 {
                        return String::new();
                    }
                    // Row 0 at the top.
                    names.get(count - 1 - i as usize).cloned().unwrap_or_default()
                })
                .x_labels(5)
                .draw()?;
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(0.0, -0.5), (0.0, count as f64 - 0.5)],
                BLACK.stroke_width(1),
            )))?;
            for (i, r) in rows.iter().enumerate() {
                let y = (count - 1 - i) as f64;
                for (s, iv) in pick(r).iter().enumerate() {
                    let (_, color) = SERIES[s];
                    let yy = y + 0.22 - 0.22 * s as f64;
                    chart.draw_series(std::iter::once(PathElement::new(
                        vec![(iv.low, yy), (iv.high, yy)],
                        color.stroke_width(2),
                    )))?;
                    chart.draw_series(std::iter::once(Circle::new((iv.mean, yy), 4, color.filled())))?;
                }
            }
        }
        let items = legend.split_evenly((1, 3));
        for (area, (name, color)) in items.iter().zip(SERIES) {
            area.draw(&PathElement::new(vec![(40, 25), (80, 25)], color.stroke_width(3)))?;
            area.draw(&Circle::new((60, 25), 4, color.filled()))?;
            area.draw(&Text::new(name, (90, 17), ("sans-serif", 15)))?;
        }
        root.present()?;
    }
    write_atomic(&dir.join("study.svg"), svg.as_bytes()).context("writing study.svg")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn iv(mean: f64, low: f64, high: f64) -> Interval {
        Interval { mean, low, high, n: 5 }
    }

    fn summary(initial: Interval, r#final: Interval) -> CurveSummary {
        CurveSummary { curve: String::new(), initial, r#final, area: initial }
    }

    fn row(jumpstart: Interval, own: CurveSummary, random: CurveSummary) -> Row {
        let spread = Spread { mean: 1.0, min: 1.0, max: 1.0, n: 5 };
        Row {
            variant: "v".into(),
            why: None,
            config: String::new(),
            overrides: Vec::new(),
            reading: String::new(),
            transfer_curve: "pgella_100".into(),
            jumpstart,
            final_vs_enac: jumpstart,
            area_vs_enac: jumpstart,
            beyond_own_alpha: own,
            beyond_random_basis: random,
            final_performance: jumpstart,
            enac_final_performance: jumpstart,
            area: jumpstart,
            enac_in_bounds_final: jumpstart,
            learning_trajectories: spread,
            wall_time_seconds: spread,
            threads: vec![1],
            verdict: String::new(),
            verdicts: None,
            dose: None,
        }
    }

    #[test]
    fn a_row_gets_the_four_way_verdicts_of_its_family() {
        // Standard errors of 0.01 (t(4) = 2.776): far above, far below, near zero.
        let t = crate::experiment::stats::t975(4);
        let at = |mean: f64| iv(mean, mean - 0.01 * t, mean + 0.01 * t);
        let mut rows = vec![row(at(0.3), summary(at(0.0), at(-0.3)), summary(at(0.3), at(0.001)))];
        judge(&mut rows, Some(0.1));
        assert_eq!(
            rows[0].verdict,
            "jumpstart over eNAC: above; final over eNAC: above; beyond own α: start equivalent, end negative; beyond random basis: start transfer, end equivalent"
        );
        let v = rows[0].verdicts.as_ref().unwrap();
        assert_eq!(v.beyond_own_alpha[0].verdict, Verdict::Equivalent);
        // Without a margin, nothing is equivalent: the near-zero differences are inconclusive,
        // with what the data could have detected.
        judge(&mut rows, None);
        assert!(
            rows[0].verdict.contains("beyond own α: start inconclusive (detectable: "),
            "{}",
            rows[0].verdict
        );
        let one = Interval { mean: 1.0, low: 1.0, high: 1.0, n: 1 };
        let mut single = vec![row(one, summary(one, one), summary(one, one))];
        judge(&mut single, Some(0.1));
        assert_eq!(single[0].verdict, "one seed: no verdict");
    }
}
