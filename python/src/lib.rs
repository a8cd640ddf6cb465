//! `pgella._core`: the Rust core of the `pgella` Python package.
//!
//! Every function converts its arguments in `convert`, in the order of its signature, so that
//! a bad one is named, and returns a Rust error as a Python exception (`pgella.PgellaError`, a
//! `ValueError`) with the Rust message; nothing here unwraps on user input. Arrays are read as
//! NumPy reads them into float64; outputs are float64 NumPy arrays. The Python side (`pgella/__init__.py`,
//! `pgella/envs.py`) adds the gymnasium wrapper and documentation.

mod convert;
mod env;
mod lasso;
mod learner;
mod logged;
mod noise;
mod rollout;

use dynamics::Domain;
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use policy_gradient::{Features, LinearGaussianPolicy};

create_exception!(_core, PgellaError, PyValueError, "An error reported by the Rust core, with its message.");

fn error(e: impl std::fmt::Display) -> PyErr {
    PgellaError::new_err(e.to_string())
}

fn parse_domain(value: &Bound<'_, PyAny>) -> PyResult<Domain> {
    convert::text("domain", value)?.parse::<Domain>().map_err(error)
}

/// The paper's policy over `[x − g, 1]` for `p` states, with `θ` (column-major `vec(Θ)`) and `σ`.
fn policy(p: usize, theta: Vec<f64>, sigma: Vec<f64>) -> PyResult<LinearGaussianPolicy> {
    let mut policy = LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, p, sigma).map_err(error)?;
    if theta.len() != policy.theta.len() {
        return Err(error(format!(
            "`theta` has {} entries; a policy over [x − g, 1] with {} states and {} actions has {}",
            theta.len(),
            p,
            policy.m,
            policy.theta.len()
        )));
    }
    policy.theta = theta;
    policy.check().map_err(error)?;
    Ok(policy)
}

/// The policy over `[x − g, 1]` of `goal`'s `p` states with `theta` and `sigma`, for logged
/// rows of `widths`: `goal` must have one entry per state component and `sigma` one per action
/// component (at least one); then `theta` must have `(p + 1)·m` entries.
fn policy_for(
    goal: &[f64],
    theta: Vec<f64>,
    sigma: Vec<f64>,
    widths: logged::Widths,
) -> PyResult<LinearGaussianPolicy> {
    if goal.is_empty() {
        return Err(error("`goal` is empty: a policy needs at least one state"));
    }
    if let Some(width) = widths.state.filter(|&w| w != goal.len()) {
        return Err(error(format!(
            "`goal` has {} entries; the logged states (`states[0]`) have {width} components, one goal entry each",
            goal.len()
        )));
    }
    if sigma.is_empty() {
        return Err(error("`sigma` is empty: one standard deviation per action, at least one"));
    }
    if let Some(width) = widths.action.filter(|&w| w != sigma.len()) {
        return Err(error(format!(
            "`sigma` has {} entries; the logged actions (`actions[0]`) have {width} components, one deviation each",
            sigma.len()
        )));
    }
    policy(goal.len(), theta, sigma)
}

/// A task's system parameters (JSON text) for `domain` and `seed`, drawn from the paper's ranges.
#[pyfunction]
fn sample_task(domain: &Bound<'_, PyAny>, seed: &Bound<'_, PyAny>) -> PyResult<String> {
    let task = parse_domain(domain)?.sample(convert::seed("seed", seed)?);
    serde_json::to_string(&task.parameters()).map_err(error)
}

/// The domains' short names.
#[pyfunction]
fn domains() -> Vec<&'static str> {
    Domain::ALL.iter().map(|d| d.name()).collect()
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("PgellaError", m.py().get_type::<PgellaError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<env::Env>()?;
    m.add_class::<learner::Learner>()?;
    m.add_class::<noise::Normals>()?;
    m.add_function(wrap_pyfunction!(rollout::rollout, m)?)?;
    m.add_function(wrap_pyfunction!(logged::estimate, m)?)?;
    m.add_function(wrap_pyfunction!(logged::logged_estimate, m)?)?;
    m.add_function(wrap_pyfunction!(logged::logged_hessian, m)?)?;
    m.add_function(wrap_pyfunction!(logged::logged_returns, m)?)?;
    m.add_function(wrap_pyfunction!(logged::step_delta, m)?)?;
    m.add_function(wrap_pyfunction!(noise::trajectory_seed, m)?)?;
    m.add_function(wrap_pyfunction!(noise::policy_mean, m)?)?;
    m.add_function(wrap_pyfunction!(noise::policy_action, m)?)?;
    m.add_function(wrap_pyfunction!(sample_task, m)?)?;
    m.add_function(wrap_pyfunction!(domains, m)?)?;
    m.add_function(wrap_pyfunction!(lasso::lasso_design, m)?)?;
    m.add_function(wrap_pyfunction!(lasso::lasso_gram, m)?)?;
    Ok(())
}
