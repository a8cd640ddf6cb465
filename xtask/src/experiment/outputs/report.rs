//! `report.md`: the tables of `summary.json` in words, with the paper's claims checked against them.

use std::fmt::Write as _;
use std::path::Path;

use super::super::config::Experiment;
use super::super::diagnostics;
use super::super::protocol::Timing;
use super::super::stats::Interval;
use super::figure::label;
use super::{Summary, named_base, reading_text};
use crate::io::write_atomic;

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

pub(crate) fn verdict(a: &Interval, b: &Interval) -> &'static str {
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

pub(crate) fn fmt(iv: &Interval) -> String {
    if iv.n < 2 {
        return format!("{:.4} (one seed)", iv.mean);
    }
    format!("{:.4} [{:.4}, {:.4}]", iv.mean, iv.low, iv.high)
}

pub(crate) fn wall_time(timing: &Timing) -> String {
    let threads = match timing.threads.as_slice() {
        [] => String::new(),
        [one] => format!(" on {one} thread{}", if *one == 1 { "" } else { "s" }),
        many => format!(" on {} threads", many.iter().map(ToString::to_string).collect::<Vec<_>>().join("/")),
    };
    format!("wall time {:.1} s{threads} (summed over the protocol's units)", timing.seconds)
}

/// A paired difference's verdict: whether its 95% interval lies above zero.
pub(crate) fn paired_verdict(d: &Interval) -> String {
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
pub(crate) fn fmt_signed(d: &Interval) -> String {
    if d.n < 2 {
        return format!("{:+.4} (one seed)", d.mean);
    }
    let p = decimals(d);
    format!("{:+.p$} [{:+.p$}, {:+.p$}]", d.mean, d.low, d.high)
}

/// The report's diagnostics table (SPEC.md §6, "Diagnostics").
pub(crate) fn write_diagnostics(s: &mut String, d: &diagnostics::RunSummary, summary: &Summary) {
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

/// The report, naming the configured base learner.
pub fn report(experiment: &Experiment, summary: &Summary, timing: &Timing, quick: bool) -> String {
    named_base(experiment, &report_for_enac(experiment, summary, timing, quick))
}

pub(crate) fn report_for_enac(
    experiment: &Experiment,
    summary: &Summary,
    timing: &Timing,
    quick: bool,
) -> String {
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
            super::super::verdict::text(j),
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

pub(crate) fn fmt_share(iv: &Interval) -> String {
    if iv.n < 2 {
        return format!("{:.1}% (one seed)", 100.0 * iv.mean);
    }
    format!("{:.1}% [{:.1}, {:.1}]", 100.0 * iv.mean, 100.0 * iv.low, 100.0 * iv.high)
}
