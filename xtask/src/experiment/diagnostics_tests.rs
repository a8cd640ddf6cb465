//! The diagnostics through the protocol: what they measure against the curves and the closed
//! form, `evaluation.refit_s`, and state written before they existed.

use std::path::{Path, PathBuf};

use dynamics::{AnyTask, Domain};
use pgella::fit_coefficients;

use super::diagnostics::{self, GRADIENT_BATCHES, Inputs};
use super::progress::Progress;
use super::protocol::{OWN_ALPHA, experiment_path, fingerprint, run};
use super::{Experiment, ValidExperiment, state};

fn quick(domain: Domain) -> ValidExperiment {
    ValidExperiment::load(&experiment_path(domain)).unwrap().quick().unwrap()
}

fn scratch(name: &str) -> PathBuf {
    super::scratch("diagnostics", name)
}

/// `J(α(t))` is measured on the curves' first stream, so it is `own_alpha`'s first value on
/// each task bit for bit, by Monte Carlo (SM) and by the closed form (`lq`); `Γ(t)` is the
/// learner's, `d × d`, symmetric; every noise is finite.
#[test]
fn the_value_at_alpha_is_own_alphas_first_measurement_and_gamma_is_the_learners() {
    for domain in [Domain::MassSpring, Domain::Lq] {
        let experiment = quick(domain);
        let dir = scratch(domain.name());
        let outcome = run(&experiment, &dir, false, &Progress::new()).unwrap();
        let d = experiment.dim();
        for (seed, learned) in outcome.learned.iter().enumerate() {
            let diagnostics = learned.snapshots.diagnostics.as_ref().expect("a new run has diagnostics");
            let own = outcome.curves.iter().find(|c| c.seed == seed && c.name == OWN_ALPHA).unwrap();
            for t in 0..experiment.tasks {
                assert_eq!(
                    diagnostics.values[t].to_bits(),
                    own.by_task[t][0].to_bits(),
                    "{domain:?} task {t}"
                );
                let gamma = &diagnostics.hessians[t];
                assert_eq!(gamma.len(), d * d);
                assert!((0..d).all(|r| (0..d).all(|c| gamma[r + c * d] == gamma[c + r * d])));
                assert!(diagnostics.noise[t].is_some_and(f64::is_finite), "{domain:?} task {t}");
                assert_eq!(diagnostics.gradients[t].len(), d);
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// `ĝ(t)` is the gradient of the measured `J`: on `lq`, along each coordinate, its mean over
/// the batches (of 1000 episodes here) agrees with a central difference of the closed form `J` (step 1e-5, whose own
/// error is far below the estimate's) within 4 standard errors of that mean, and it is not
/// zero (so the comparison can fail).
#[test]
fn the_gradient_at_alpha_agrees_with_a_central_difference_of_the_closed_form() {
    let experiment = quick(Domain::Lq);
    let outcome = run(&experiment, &scratch("gradient"), false, &Progress::new()).unwrap();
    let learned = &outcome.learned[0];
    let template = super::protocol::template(&experiment.policy.sigma, &learned.tasks[0]).unwrap();
    // Batches of 1000 episodes, so that the estimate's error is a tenth of the gradient.
    let mut large: Experiment = experiment.clone().into_inner();
    large.evaluation.episodes = 1000;
    let large = large.check().unwrap();
    let inputs = Inputs {
        experiment: &large,
        tasks: &learned.tasks,
        seed: learned.seed,
        template: &template,
        alpha: &learned.snapshots.own_alpha,
        hessians: Vec::new(),
        measurement: 0,
        progress: &Progress::new(),
    };
    let horizon = experiment.evaluation.horizon;
    let mut beyond_noise = 0;
    for (t, task) in learned.tasks.iter().enumerate().take(3) {
        let AnyTask::Lq(lq) = task else { panic!("an lq task") };
        let alpha = &learned.snapshots.own_alpha[t];
        let mut policy = template.clone();
        policy.theta.clone_from(alpha);
        let batches = diagnostics::gradient_batches(&inputs, task, t, &policy).unwrap();
        let j = |theta: &[f64]| lq.expected_average_reward_of(theta, &template.sigma, horizon);
        for i in 0..alpha.len() {
            let (mut up, mut down) = (alpha.clone(), alpha.clone());
            up[i] += 1e-5;
            down[i] -= 1e-5;
            let exact = (j(&up) - j(&down)) / 2e-5;
            let values: Vec<f64> = batches.iter().map(|g| g[i]).collect();
            let n = GRADIENT_BATCHES as f64;
            let mean = values.iter().sum::<f64>() / n;
            let se = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt();
            assert!((mean - exact).abs() < 4.0 * se, "task {t}, θ[{i}]: {mean} ± {se} against {exact}");
            beyond_noise += usize::from(mean.abs() > 4.0 * se);
        }
    }
    assert!(beyond_noise > 0, "every coordinate's gradient is within its noise of zero");
}

/// With `evaluation.refit_s`, each basis's `s(t)` is the lasso fit of the task's `α(t)`,
/// `Γ(t)` against it: at the fraction 1, against the final `L` with the final `α(t)`, `Γ(t)`.
/// Without it, some task's `s(t)` is stale (from its last session, before `L` moved on), and
/// the option stays out of the fingerprint when false.
#[test]
fn refit_s_fits_every_task_against_the_final_basis_and_leaves_the_default_fingerprint() {
    let experiment = quick(Domain::MassSpring);
    let json = serde_json::to_string(&*experiment).unwrap();
    assert!(!json.contains("refit_s"), "{json}");
    let mut refit: Experiment = experiment.clone().into_inner();
    refit.evaluation.refit_s = true;
    let refit = refit.check().unwrap();
    assert_ne!(fingerprint(&refit), fingerprint(&experiment));
    let stale = run(&experiment, &scratch("stale"), false, &Progress::new()).unwrap();
    let fitted = run(&refit, &scratch("refit"), false, &Progress::new()).unwrap();
    let (d, k) = (experiment.dim(), experiment.pgella.k);
    let mut differ = 0;
    for (a, b) in stale.learned.iter().zip(&fitted.learned) {
        let last = b.snapshots.bases.last().unwrap();
        let diagnostics = b.snapshots.diagnostics.as_ref().unwrap();
        for t in 0..experiment.tasks {
            let s = fit_coefficients(
                faer::MatRef::from_column_major_slice(&last.basis, d, k),
                &b.snapshots.own_alpha[t],
                faer::MatRef::from_column_major_slice(&diagnostics.hessians[t], d, d),
                experiment.pgella.mu,
                None,
                &experiment.pgella.lasso_options(),
            )
            .unwrap();
            let got = last.coefficients[t].as_ref().unwrap();
            assert!(s.iter().zip(got).all(|(x, y)| (x - y).abs() < 1e-6), "task {t}: {got:?} against {s:?}");
            let was = a.snapshots.bases.last().unwrap().coefficients[t].as_ref().unwrap();
            differ += usize::from(was.iter().zip(got).any(|(x, y)| (x - y).abs() > 1e-6));
        }
        // The learning itself is the same: the same α(t) and basis.
        assert_eq!(a.snapshots.own_alpha, b.snapshots.own_alpha);
        assert_eq!(a.snapshots.bases.last().unwrap().basis, last.basis);
    }
    assert!(differ > 0, "no task's s(t) was stale");
}

/// Rewrites `dir`'s learning phase of seed 0 as state written before diagnostics existed,
/// with `edit` applied to it.
fn strip(experiment: &ValidExperiment, dir: &Path, edit: impl Fn(&mut serde_json::Value)) {
    let path = dir.join("state/seed0-learning.json");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut value: serde_json::Value = serde_json::from_str(text.split_once('\n').unwrap().1).unwrap();
    value.as_object_mut().unwrap().remove("diagnostics").expect("it has diagnostics");
    edit(&mut value);
    state::save(&path, fingerprint(experiment), &value).unwrap();
}

/// A learning phase saved before diagnostics existed is computed again on `--resume`, found
/// to be the same learning, and the outputs come out as a new run's; one that the code no
/// longer reproduces is refused by name.
#[test]
fn state_saved_before_diagnostics_gets_them_and_must_reproduce() {
    let experiment = quick(Domain::MassSpring);
    let dir = scratch("old-state");
    let first = run(&experiment, &dir, false, &Progress::new()).unwrap();
    strip(&experiment, &dir, |_| {});
    let again = run(&experiment, &dir, true, &Progress::new()).unwrap();
    for (a, b) in first.learned.iter().zip(&again.learned) {
        assert_eq!(a.snapshots, b.snapshots);
    }
    strip(&experiment, &dir, |v| v["own_alpha"][0][0] = serde_json::json!(123.0));
    let message = format!("{:#}", run(&experiment, &dir, true, &Progress::new()).unwrap_err());
    assert!(
        message.contains("seed0-learning.json") && message.contains("differs from the saved one"),
        "{message}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
