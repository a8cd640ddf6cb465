//! The oracle positive control: where PG-ELLA's transfer must appear.
//!
//! Under the paper's second-order approximation centred on `α(t)`, `L s(t)` can beat `α(t)`
//! only where `α(t)` is noisy but centred on the task's optimum `θ*(t)` and the optima share a
//! subspace of dimension `k* < d`: the Γ-weighted fit of every `α(t)` to a shared basis then
//! removes the noise outside the subspace, as reduced-rank regression does. This test feeds the
//! learner exactly that, `α(t) = θ*(t) + ε(t)` with `ε ~ N(0, σ² I)` and the exact Hessian
//! `Γ = I`, and checks the squared error of `L s(t)` against the prediction
//!
//! ```text
//! E‖L s − θ*‖² / E‖α − θ*‖² ≈ (k* + k*(d − k*)/T) / d
//! ```
//!
//! (the `k*` noise directions inside the subspace are kept, and estimating the subspace from
//! `T` tasks costs `k*(d − k*)/T` more). With `d = 20`, `k* = k = 2` and `T = 30` it is 0.16.
//! The tolerance is ±25% of the prediction: the prediction is first order in `1/T` and in the
//! noise-to-signal ratio, and the alternating solve over three passes is not the exact rank-k
//! fit. The standard error of the ratio over the 20 families averaged here is 0.004 (3%
//! of 0.16), so the band is not noise-limited. A full-rank family must show no gain (ratio at
//! least 1), and the test checks that its own mutations fall outside the band: `α(t)` in place
//! of `L s(t)` (ratio 1) and a single pass with no revisits (the early tasks' `s(t)` fitted to a
//! basis that had not yet seen the rest).
//!
//! Measured (`cargo test -p pgella --test oracle -- --nocapture`): at `T = 30` the basis keeps
//! 0.174 of the noise (predicted 0.160), one pass 0.261; at `T = 10` 0.338 (0.280) and at
//! `T = 100` 0.122 (0.118); the full-rank family 8.6.

use faer::Mat;
use pgella::{Config, FirstVisit, Learner};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

const D: usize = 20;
const TASKS: usize = 30;
/// Noise per component, against a signal of unit scale per planted coordinate.
const NOISE: f64 = 0.3;
const FAMILIES: u64 = 20;

/// How the learner's answer is read.
#[derive(Clone, Copy, PartialEq)]
enum Answer {
    /// `L s(t)`, as PG-ELLA gives it.
    Basis,
    /// Mutation: the task's own `α(t)`.
    OwnAlpha,
}

/// `Σ_t ‖answer(t) − θ*(t)‖² / Σ_t ‖α(t) − θ*(t)‖²` for one planted family of rank `rank`,
/// with a learner of `k` columns over `passes` rounds of every task in turn.
fn error_ratio(family: u64, rank: usize, k: usize, tasks: usize, passes: usize, answer: Answer) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(1000 + family);
    let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
    // An orthonormal planted basis U (d × rank): the Q factor of a Gaussian matrix.
    let g = Mat::from_fn(D, rank, |_, _| normal());
    let u = g.qr().compute_thin_Q();
    let optima: Vec<Vec<f64>> = (0..tasks)
        .map(|_| {
            let c: Vec<f64> = (0..rank).map(|_| normal()).collect();
            (0..D).map(|i| (0..rank).map(|j| u[(i, j)] * c[j]).sum()).collect()
        })
        .collect();
    let alphas: Vec<Vec<f64>> =
        optima.iter().map(|theta| theta.iter().map(|&x| x + NOISE * normal()).collect()).collect();
    let config = Config::new(k, 1e-4, 1e-6)
        .with_hessian_ridge(0.0)
        .with_first_visit(FirstVisit::Random { scale: 0.1 })
        .with_seed(family);
    let mut learner = Learner::new(config.check().unwrap(), D).unwrap();
    let identity = Mat::<f64>::identity(D, D);
    for _ in 0..passes {
        for (t, alpha) in alphas.iter().enumerate() {
            learner.update(&format!("task{t}"), alpha, identity.as_ref()).unwrap();
        }
    }
    let squared = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>();
    let (mut kept, mut noise) = (0.0, 0.0);
    for (t, (theta, alpha)) in optima.iter().zip(&alphas).enumerate() {
        let answer = match answer {
            Answer::Basis => learner.policy(&format!("task{t}")).unwrap(),
            Answer::OwnAlpha => alpha.clone(),
        };
        kept += squared(&answer, theta);
        noise += squared(alpha, theta);
    }
    kept / noise
}

/// The mean ratio over the families.
fn mean_ratio(rank: usize, k: usize, tasks: usize, passes: usize, answer: Answer) -> f64 {
    (0..FAMILIES).map(|f| error_ratio(f, rank, k, tasks, passes, answer)).sum::<f64>() / FAMILIES as f64
}

fn predicted(rank: usize, tasks: usize) -> f64 {
    (rank as f64 + (rank * (D - rank)) as f64 / tasks as f64) / D as f64
}

fn within_band(ratio: f64, prediction: f64) -> bool {
    (ratio / prediction - 1.0).abs() <= 0.25
}

#[test]
fn the_basis_removes_the_noise_outside_a_planted_subspace_as_predicted() {
    let prediction = predicted(2, TASKS);
    assert!((prediction - 0.16).abs() < 1e-12);
    let ratio = mean_ratio(2, 2, TASKS, 3, Answer::Basis);
    assert!(within_band(ratio, prediction), "L s keeps {ratio:.3} of the noise, predicted {prediction:.3}");
    // The test's own mutations fall outside its band.
    let own = mean_ratio(2, 2, TASKS, 3, Answer::OwnAlpha);
    assert!((own - 1.0).abs() < 1e-12 && !within_band(own, prediction), "own α: {own}");
    let one_pass = mean_ratio(2, 2, TASKS, 1, Answer::Basis);
    eprintln!(
        "T = 30: L s keeps {ratio:.4} (predicted {prediction:.4}); own α {own:.4}; one pass {one_pass:.4}"
    );
    assert!(
        !within_band(one_pass, prediction),
        "one pass keeps {one_pass:.3}, inside the band of {prediction:.3}"
    );
}

#[test]
fn more_tasks_estimate_the_subspace_better() {
    let (few, many) = (mean_ratio(2, 2, 10, 3, Answer::Basis), mean_ratio(2, 2, 100, 3, Answer::Basis));
    assert!(within_band(few, predicted(2, 10)), "T = 10: {few:.3} against {:.3}", predicted(2, 10));
    assert!(within_band(many, predicted(2, 100)), "T = 100: {many:.3} against {:.3}", predicted(2, 100));
    eprintln!(
        "T = 10: {few:.4} (predicted {:.4}); T = 100: {many:.4} (predicted {:.4})",
        predicted(2, 10),
        predicted(2, 100)
    );
    assert!(many < few);
}

#[test]
fn a_full_rank_family_shows_no_gain() {
    // Every optimum in general position: a basis of two columns can only lose what lies outside it.
    let ratio = mean_ratio(D, 2, TASKS, 3, Answer::Basis);
    eprintln!("full rank: {ratio:.4}");
    assert!(ratio >= 1.0, "a full-rank family keeps {ratio:.3} of the noise");
}
