//! The tasks of a seed, their default initial policies, and the order of the learning sessions.

use anyhow::Context;
use dynamics::lqr::dlqr;
use dynamics::{AnyTask, Environment, discretize};
use faer::Mat;
use policy_gradient::{Features, LinearGaussianPolicy};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use records::derive_seed;

use super::super::config::{Experiment, InitialPolicy, ValidExperiment};
use super::{RANDOM_BASIS, SEEDS, SESSION_ORDER, TASK_DRAWS};

/// The policy template of a task: features `[x − g, 1]`, the exploration `sigma`, `θ = 0`.
pub(crate) fn template(sigma: &[f64], task: &AnyTask) -> anyhow::Result<LinearGaussianPolicy> {
    Ok(LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, task.state_dim(), sigma.to_vec())?)
}

/// The default initial policy of a task: zero, or the LQR `a = −K(x − g)` on the exact
/// zero-order-hold discretization of the task's linearization about its goal (the quadrotor's
/// hover; a linear system's own matrices).
pub fn initial_policy(experiment: &Experiment, task: &AnyTask) -> anyhow::Result<Vec<f64>> {
    let (p, m) = (task.state_dim(), task.action_dim());
    let n = p + 1;
    let mut theta = vec![0.0; n * m];
    if experiment.policy.initial == InitialPolicy::Lqr {
        let domain = task.domain();
        let (a, b) = task
            .linearization()
            .with_context(|| format!("`{domain}` has no linearization for an LQR initial policy"))?;
        let (ad, bd) = discretize(&a, &b, task.dt())
            .with_context(|| format!("discretizing `{domain}`'s linearization"))?;
        let q = Mat::from_fn(p, p, |i, j| if i == j { experiment.policy.lqr_q[i] } else { 0.0 });
        let r = Mat::from_fn(m, m, |i, j| if i == j { experiment.policy.lqr_r } else { 0.0 });
        let lqr = dlqr(&ad, &bd, &q, &r).with_context(|| format!("computing `{domain}`'s LQR"))?;
        for j in 0..m {
            for i in 0..p {
                theta[j * n + i] = -lqr.gain[(j, i)];
            }
        }
    }
    Ok(theta)
}

/// The session order: `passes` rounds, each drawing tasks uniformly with repetition until every
/// task has had a session in it (round 0 is the paper's whole learning phase).
pub(crate) fn session_order(tasks: usize, seed: u64, passes: usize) -> Vec<usize> {
    use rand::RngExt;
    let mut order = Vec::new();
    for pass in 0..passes {
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, SESSION_ORDER, pass as u64));
        let mut seen = vec![false; tasks];
        let mut count = 0;
        while count < tasks {
            let t = rng.random_range(0..tasks);
            if !seen[t] {
                seen[t] = true;
                count += 1;
            }
            order.push(t);
        }
    }
    order
}

/// A random basis of `k` columns for `d` parameters: each column an independent standard
/// normal vector scaled to unit length (uniform on the sphere, like the learner's own
/// reinitialized columns), seeded by the run seed.
pub fn random_basis(d: usize, k: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, RANDOM_BASIS, 0));
    let mut basis = Vec::with_capacity(d * k);
    for _ in 0..k {
        let column: Vec<f64> = (0..d).map(|_| StandardNormal.sample(&mut rng)).collect();
        let norm = column.iter().map(|v| v * v).sum::<f64>().sqrt().max(f64::MIN_POSITIVE);
        basis.extend(column.iter().map(|v| v / norm));
    }
    basis
}

/// The tasks of seed `seed_index` and their default initial policies, as `run` draws them.
/// The seed task `index` of a seed with run seed `seed` is drawn with (from the ranges).
pub fn task_seed(seed: u64, index: usize) -> u64 {
    derive_seed(seed, TASK_DRAWS, index as u64)
}

pub fn seed_tasks(
    experiment: &ValidExperiment,
    seed_index: usize,
) -> anyhow::Result<(u64, Vec<AnyTask>, Vec<Vec<f64>>)> {
    let seed = derive_seed(experiment.seed, SEEDS, seed_index as u64);
    let tasks: Vec<AnyTask> = (0..experiment.tasks)
        .map(|i| experiment.ranges().sample_in_run(seed, task_seed(seed, i)))
        .collect::<Result<_, _>>()?;
    let initial = tasks.iter().map(|t| initial_policy(experiment, t)).collect::<anyhow::Result<_>>()?;
    Ok((seed, tasks, initial))
}
