//! The outputs' tests.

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
