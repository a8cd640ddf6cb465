//! `cargo xtask phase DIR…`: places finished runs on the diagram of where transfer can appear
//! (SPEC.md §6, "Diagnostics"): each run's gap of `α(t)` (to its optimum, or to standard
//! eNAC's end) against the noise of `α(t)`, the most a basis can remove. A `DIR` is a run's
//! folder (its `summary.json`) or a study's (each variant's folder). Prints the table and
//! writes the figure.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use plotters::prelude::*;

use crate::io::write_atomic;

/// Arguments of `phase`.
#[derive(Debug, clap::Args)]
pub struct PhaseArgs {
    /// Finished runs' or studies' folders.
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Where the figure goes.
    #[arg(long, default_value = "runs/phase.svg")]
    out: PathBuf,
}

/// One run's place on the diagram.
struct Point {
    /// The folder's name (a study's variants: `study/variant`).
    label: String,
    /// Which input it came from.
    group: usize,
    gap: [f64; 3],
    noise: [f64; 3],
    share: f64,
    first_order: f64,
    /// The transfer curve's start minus own α's, mean.
    measured: Option<f64>,
}

fn triple(v: &serde_json::Value) -> Option<[f64; 3]> {
    Some([v["mean"].as_f64()?, v["low"].as_f64()?, v["high"].as_f64()?])
}

fn point(dir: &Path, label: String, group: usize) -> anyhow::Result<Point> {
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let summary: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}", path.display()))?;
    let d = &summary["diagnostics"];
    anyhow::ensure!(
        d.is_object(),
        "{} has no diagnostics (written before they existed?); rerun it with --resume",
        path.display()
    );
    let field = |key: &str| triple(&d[key]).with_context(|| format!("{}: diagnostics.{key}", path.display()));
    Ok(Point {
        label,
        group,
        gap: field("gap")?,
        noise: field("alpha_noise")?,
        share: field("noise_share")?[0],
        first_order: field("first_order")?[0],
        measured: summary["transfer"]
            .as_array()
            .and_then(|t| t.first())
            .and_then(|r| r["initial"]["mean"].as_f64()),
    })
}

/// The points of one input folder: itself, or each variant of a study.
fn points(dir: &Path, group: usize) -> anyhow::Result<Vec<Point>> {
    let name =
        dir.file_name().map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into_owned());
    if dir.join("summary.json").exists() {
        return Ok(vec![point(dir, name, group)?]);
    }
    let mut variants: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.join("summary.json").exists())
        .collect();
    variants.sort();
    anyhow::ensure!(
        !variants.is_empty(),
        "{}: neither a run's folder nor a study's (no summary.json)",
        dir.display()
    );
    variants
        .iter()
        .map(|v| point(v, format!("{name}/{}", v.file_name().unwrap_or_default().to_string_lossy()), group))
        .collect()
}

/// Runs `phase`.
pub fn run(args: &PhaseArgs) -> anyhow::Result<()> {
    let mut all = Vec::new();
    for (group, dir) in args.dirs.iter().enumerate() {
        all.extend(points(dir, group)?);
    }
    print!("{}", table(&all));
    let svg = figure(&all, &args.dirs)?;
    if let Some(parent) = args.out.parent() {
        std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
    }
    write_atomic(&args.out, svg.as_bytes())?;
    println!("wrote {}", args.out.display());
    Ok(())
}

/// A value at three significant digits, in scientific notation when small.
fn num(v: f64) -> String {
    if v != 0.0 && v.abs() < 1e-3 { format!("{v:.2e}") } else { format!("{v:.4}") }
}

fn table(points: &[Point]) -> String {
    let mut s = String::new();
    writeln!(s, "| run | gap of α(t) | noise of α(t) | noise share | first-order term | measured beyond own α (initial) |").unwrap();
    writeln!(s, "| --- | --- | --- | --- | --- | --- |").unwrap();
    for p in points {
        writeln!(
            s,
            "| `{}` | {} [{}, {}] | {} [{}, {}] | {} | {} | {} |",
            p.label,
            num(p.gap[0]),
            num(p.gap[1]),
            num(p.gap[2]),
            num(p.noise[0]),
            num(p.noise[1]),
            num(p.noise[2]),
            num(p.share),
            num(p.first_order),
            p.measured.map_or_else(|| "—".to_string(), num)
        )
        .unwrap();
    }
    s
}

/// The smallest value the log axes show; a noise at or below it is drawn on it.
const FLOOR: f64 = 1e-6;

fn figure(points: &[Point], dirs: &[PathBuf]) -> anyhow::Result<String> {
    let shown: Vec<&Point> = points.iter().filter(|p| p.gap[0] > FLOOR).collect();
    let hi = shown.iter().map(|p| p.gap[2].max(p.noise[2])).fold(FLOOR * 10.0, f64::max) * 2.0;
    let lo = FLOOR;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 640)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption("Where transfer can appear: the noise of α(t) against its gap", ("sans-serif", 18))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d((lo..hi).log_scale(), (lo..hi).log_scale())?;
        chart
            .configure_mesh()
            .x_desc("gap of α(t): J_ref − J(α), mean over tasks and seeds")
            .y_desc("noise of α(t) (at most what a basis can remove)")
            .x_label_formatter(&|x| format!("{x:.0e}"))
            .y_label_formatter(&|y| format!("{y:.0e}"))
            .label_style(("sans-serif", 14))
            .draw()?;
        chart
            .draw_series(DashedLineSeries::new(vec![(lo, lo), (hi, hi)], 5, 5, BLACK.stroke_width(1)))?
            .label("all of the gap is noise")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        let clip = |v: f64| v.max(lo);
        for (group, dir) in dirs.iter().enumerate() {
            let palette = &crate::experiment::outputs::COLORS;
            let color = palette[group % palette.len()];
            let mine: Vec<&&Point> = shown.iter().filter(|p| p.group == group).collect();
            chart.draw_series(mine.iter().map(|p| {
                PathElement::new(
                    vec![(p.gap[0], clip(p.noise[1])), (p.gap[0], clip(p.noise[2]))],
                    color.stroke_width(1),
                )
            }))?;
            chart.draw_series(mine.iter().map(|p| {
                PathElement::new(
                    vec![(clip(p.gap[1]), clip(p.noise[0])), (clip(p.gap[2]), clip(p.noise[0]))],
                    color.stroke_width(1),
                )
            }))?;
            chart
                .draw_series(
                    mine.iter().map(|p| Circle::new((p.gap[0], clip(p.noise[0])), 4, color.filled())),
                )?
                .label(dir.file_name().unwrap_or_default().to_string_lossy().into_owned())
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, color.filled()));
            if mine.len() == 1 {
                let p = mine[0];
                chart.draw_series(std::iter::once(Text::new(
                    p.label.clone(),
                    (p.gap[0] * 1.15, clip(p.noise[0]) * 1.2),
                    ("sans-serif", 14).into_font().color(&color),
                )))?;
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.9))
            .label_font(("sans-serif", 14))
            .draw()?;
        root.present()?;
    }
    Ok(svg)
}
