//! Criterion benchmarks of the workspace (in `benches/`), and the random problem generators
//! they share. Run them with `cargo bench -p benches`.

pub mod ids;

use std::time::Duration;

use criterion::Criterion;
use faer::Mat;
use linalg_kron::Contribution;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Task 1 of `domain` with its bounds lifted, so that every trajectory simulates all its steps
/// (a trajectory that leaves the domain would stop simulating and inflate the step count), and
/// the zero policy with `σ = 0.5`: the rollout benchmarks' workload.
///
/// # Panics
/// Never for the crate's domains (the policy's sizes come from the task).
pub fn rollout_workload(
    domain: dynamics::Domain,
) -> (dynamics::AnyTask, policy_gradient::LinearGaussianPolicy) {
    use dynamics::Environment;
    let mut task = domain.sample(1);
    task.bounds_mut().fill(f64::INFINITY);
    let policy = policy_gradient::LinearGaussianPolicy::zeros(
        policy_gradient::Features::GoalRelativeWithBias,
        task.state_dim(),
        vec![0.5; task.action_dim()],
    )
    .expect("the task's sizes make a valid policy");
    (task, policy)
}

/// The scalar reference loop (`rollouts/reference/cp`): task 1 of the cart-pole, its equations
/// written out on `[f64; 4]` and stepped by RK4 on stack arrays, with a fixed linear feedback
/// and no noise, features, score or bookkeeping. The same on any x86-64, so a rollout's rate
/// divided by this loop's, measured on the same machine at the same time, compares across
/// machines.
#[derive(Debug, Clone)]
pub struct Reference {
    system: dynamics::cart_pole::CartPole,
    dt: f64,
}

impl Reference {
    /// The reference loop on task 1 of the cart-pole.
    ///
    /// # Panics
    /// Never: the cart-pole domain samples cart-pole tasks.
    pub fn new() -> Self {
        let dynamics::AnyTask::CartPole(task) = dynamics::Domain::CartPole.sample(1) else {
            unreachable!("the cart-pole domain samples cart-poles")
        };
        Self { system: task.system, dt: task.dt }
    }

    /// One batch: [`ids::ROLLOUT_TRAJECTORIES`] trajectories of [`ids::ROLLOUT_HORIZON`] steps
    /// from the same initial state (through `black_box`, so that none is computed ahead); the
    /// negated sum of the states' norms, to keep the work.
    pub fn batch(&self) -> f64 {
        let (p, dt) = (&self.system, self.dt);
        let mut total = 0.0;
        for _ in 0..ids::ROLLOUT_TRAJECTORIES {
            let mut x = std::hint::black_box([0.1, 0.0, 0.1, 0.0]);
            for _ in 0..ids::ROLLOUT_HORIZON {
                let u = -(x[0] + 2.0 * x[1] + 20.0 * x[2] + 3.0 * x[3]);
                let k1 = cart_pole(p, x, u);
                let k2 = cart_pole(p, std::array::from_fn(|i| x[i] + 0.5 * dt * k1[i]), u);
                let k3 = cart_pole(p, std::array::from_fn(|i| x[i] + 0.5 * dt * k2[i]), u);
                let k4 = cart_pole(p, std::array::from_fn(|i| x[i] + dt * k3[i]), u);
                for i in 0..4 {
                    x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                }
                total -= x.iter().map(|v| v * v).sum::<f64>().sqrt();
            }
        }
        total
    }
}

impl Default for Reference {
    fn default() -> Self {
        Self::new()
    }
}

/// The cart-pole's equations written out on `[f64; 4]` (as in `dynamics::cart_pole::CartPole`).
#[allow(clippy::inline_always)]
#[inline(always)]
fn cart_pole(p: &dynamics::cart_pole::CartPole, x: [f64; 4], u: f64) -> [f64; 4] {
    let (s, c) = libm::sincos(x[2]);
    let ml = p.mp * p.l;
    let (m11, m12, m22) = (p.mc + p.mp, ml * c, p.i + ml * p.l);
    let r1 = u - p.d * x[1] + ml * s * x[3] * x[3];
    let r2 = ml * dynamics::GRAVITY * s;
    let inv_det = 1.0 / (m11 * m22 - m12 * m12);
    [x[1], (m22 * r1 - m12 * r2) * inv_det, x[3], (m11 * r2 - m12 * r1) * inv_det]
}

/// The settings of `experiments/<domain>.toml` that a benchmark of one learning session uses.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// `learning.trajectories`.
    pub trajectories: usize,
    /// `pgella.k`.
    pub k: usize,
    /// `policy.sigma`.
    pub sigma: Vec<f64>,
    /// `base.step_size`, the KL bound `ε` (the file's `base.step` must be `kl`).
    pub epsilon: f64,
}

/// Reads [`Settings`] from the domain's experiment file, so that the benchmarks follow the
/// protocol instead of restating it.
///
/// # Panics
/// When the file is missing or lacks a key (a benchmark setup error).
pub fn experiment_settings(domain: dynamics::Domain) -> Settings {
    let path = format!("{}/../experiments/{}.toml", env!("CARGO_MANIFEST_DIR"), domain.name());
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("reading {path}: {e}"));
    let table: toml::Table = text.parse().unwrap_or_else(|e| panic!("{path}: {e}"));
    let key = |section: &str, key: &str| -> &toml::Value {
        table
            .get(section)
            .and_then(|s| s.get(key))
            .unwrap_or_else(|| panic!("{path}: no key `{section}.{key}`"))
    };
    let int = |section: &str, name: &str| {
        usize::try_from(key(section, name).as_integer().expect("an integer")).expect("non-negative")
    };
    let float =
        |v: &toml::Value| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)).expect("a number");
    assert_eq!(key("base", "step").as_str(), Some("kl"), "{path}: the session benchmark takes KL steps");
    Settings {
        trajectories: int("learning", "trajectories"),
        k: int("pgella", "k"),
        sigma: key("policy", "sigma").as_array().expect("an array").iter().map(float).collect(),
        epsilon: float(key("base", "step_size")),
    }
}

/// A seeded generator for benchmark inputs.
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A random Fisher-like `Γ ∈ R^{d×d}`: block-diagonal with `m` dense positive definite blocks
/// (one per action dimension), as the policy-gradient estimators produce it.
pub fn block_hessian(rng: &mut ChaCha8Rng, d: usize, m: usize) -> Mat<f64> {
    let n = d / m;
    let mut gamma = Mat::zeros(d, d);
    for a in 0..m {
        let g = Mat::from_fn(n, n + 2, |_, _| rng.random_range(-1.0..1.0));
        let block = &g * g.transpose();
        gamma.as_mut().submatrix_mut(a * n, a * n, n, n).copy_from(&block);
    }
    gamma
}

/// A random task contribution `(s, Γ, α)` with dense `s ∈ R^k` and block-diagonal `Γ`.
pub fn task(rng: &mut ChaCha8Rng, d: usize, k: usize, m: usize) -> Contribution {
    let s: Vec<f64> = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
    let alpha: Vec<f64> = (0..d).map(|_| rng.random_range(-1.0..1.0)).collect();
    let gamma = block_hessian(rng, d, m);
    Contribution::new(&s, gamma.as_ref(), &alpha).expect("generated tasks are valid")
}

/// The measurement settings of every benchmark here: short warm-up and measurement, so the
/// whole suite runs in minutes on a laptop; `samples` per benchmark.
pub fn criterion_config(samples: usize) -> Criterion {
    Criterion::default()
        .sample_size(samples)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1))
}

#[cfg(test)]
mod tests {
    /// Every domain's experiment file has the keys the session benchmark reads (a key that
    /// moves in the files must move here too, or the full `bench-report` stops at `pgella`).
    #[test]
    fn every_experiment_file_gives_the_session_settings() {
        for domain in dynamics::Domain::ALL {
            let settings = super::experiment_settings(domain);
            assert!(settings.trajectories > 0 && settings.k > 0 && settings.epsilon > 0.0, "{settings:?}");
            assert!(!settings.sigma.is_empty(), "{}: no sigma", domain.name());
        }
    }
}
