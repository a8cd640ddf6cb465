//! `rollout`: a batch of trajectories of one of the systems at Rust speed, as arrays.

use dynamics::Environment;
use numpy::{IntoPyArray, PyArray3, PyArrayMethods};
use policy_gradient::{Batch, Stream, rollout_recorded};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{convert, error, parse_domain, policy};

/// `N` trajectories of the linear-Gaussian policy `a = Θᵀ[x − g, 1] + ε` on task `task_seed` of
/// `domain`, at Rust speed (in lockstep, on all cores, the same bits on any). `spec` holds the
/// batch's settings as `pgella.rollout` gathers them: `trajectories`, and optionally `horizon`
/// (150), `seed` (0), `iteration` (0) and `gamma` (0.99).
#[pyfunction]
pub fn rollout<'py>(
    py: Python<'py>,
    domain: &Bound<'py, PyAny>,
    task_seed: &Bound<'py, PyAny>,
    theta: &Bound<'py, PyAny>,
    sigma: &Bound<'py, PyAny>,
    spec: &Bound<'py, PyDict>,
) -> PyResult<Bound<'py, PyDict>> {
    let domain_name = convert::text("domain", domain)?;
    let domain = parse_domain(domain)?;
    let task_seed = convert::seed("task_seed", task_seed)?;
    let (theta, sigma) = (convert::vector("theta", theta)?, convert::vector("sigma", sigma)?);
    let trajectories = convert::count("trajectories", &convert::required(spec, "trajectories")?)?;
    let horizon =
        convert::or(convert::item(spec, "horizon")?.as_ref(), 150, |v| convert::count("horizon", v))?;
    let seed = convert::or(convert::item(spec, "seed")?.as_ref(), 0, |v| convert::seed("seed", v))?;
    let iteration =
        convert::or(convert::item(spec, "iteration")?.as_ref(), 0, |v| convert::seed("iteration", v))?;
    let gamma = convert::or(convert::item(spec, "gamma")?.as_ref(), 0.99, |v| convert::discount("gamma", v))?;
    if trajectories == 0 || horizon == 0 {
        return Err(error("`trajectories` and `horizon` must be at least 1"));
    }
    let task = domain.sample(task_seed);
    let domain = domain_name;
    let (p, m) = (task.state_dim(), task.action_dim());
    if sigma.len() != m {
        return Err(error(format!(
            "`sigma` has {} entries; `{domain}` has {m} action{}, one standard deviation each",
            sigma.len(),
            if m == 1 { "" } else { "s" }
        )));
    }
    let policy = policy(p, theta, sigma)?;
    let stream = Stream { seed, task: task_seed, iteration };
    let mut batch = Batch::new(trajectories, horizon, gamma);
    let recorded =
        py.detach(|| rollout_recorded(&task, &policy, stream, trajectories, &mut batch)).map_err(error)?;
    let mut states = vec![f64::NAN; trajectories * horizon * p];
    let mut actions = vec![f64::NAN; trajectories * horizon * m];
    let mut rewards = vec![f64::NAN; trajectories * horizon];
    for (i, t) in recorded.iter().enumerate() {
        let steps = t.steps();
        states[i * horizon * p..i * horizon * p + steps * p].copy_from_slice(&t.states);
        actions[i * horizon * m..i * horizon * m + steps * m].copy_from_slice(&t.actions);
        rewards[i * horizon..i * horizon + steps].copy_from_slice(&t.rewards);
    }
    let out = PyDict::new(py);
    // What sampled the batch, so that the dict alone is an estimator's input (`pgella.as_batch`).
    out.set_item("theta", policy.theta.clone().into_pyarray(py))?;
    out.set_item("sigma", policy.sigma.clone().into_pyarray(py))?;
    out.set_item("goal", task.goal().to_vec().into_pyarray(py))?;
    out.set_item("worst_reward", task.worst_reward())?;
    out.set_item("horizon", horizon)?;
    let shape3 = |v: Vec<f64>, k: usize| -> PyResult<Bound<'py, PyArray3<f64>>> {
        v.into_pyarray(py).reshape([trajectories, horizon, k]).map_err(error)
    };
    out.set_item("states", shape3(states, p)?)?;
    out.set_item("actions", shape3(actions, m)?)?;
    out.set_item("rewards", rewards.into_pyarray(py).reshape([trajectories, horizon]).map_err(error)?)?;
    out.set_item("steps", recorded.iter().map(|t| t.steps() as i64).collect::<Vec<_>>().into_pyarray(py))?;
    out.set_item("terminated", recorded.iter().map(|t| t.terminated).collect::<Vec<_>>().into_pyarray(py))?;
    let summaries = &batch.trajectories;
    out.set_item(
        "average_reward",
        summaries.iter().map(|s| s.average_reward).collect::<Vec<_>>().into_pyarray(py),
    )?;
    out.set_item(
        "discounted_return",
        summaries.iter().map(|s| s.discounted_return).collect::<Vec<_>>().into_pyarray(py),
    )?;
    Ok(out)
}
