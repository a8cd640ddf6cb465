//! Logged trajectories into the estimators: `estimate` from states (the `[x − g, 1]`
//! features), and the feature-space functions under `pgella.Enac`, `pgella.Reinforce` and
//! `pgella.PGELLA`, which read a batch whose features were computed on the Python side.

use numpy::{IntoPyArray, PyArray1, PyArray2};
use policy_gradient::{
    Batch, Enac, Estimate, Estimator, Features, HessianForm, LinearGaussianPolicy, Reinforce, StepRule,
    Trajectory,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{convert, error, policy_for};

/// The widths of a batch's logged rows: the first trajectory's state (or feature) and action
/// components.
#[derive(Clone, Copy)]
pub struct Widths {
    pub state: Option<usize>,
    pub action: Option<usize>,
}

/// The logged trajectories of `states` (each `(T_i, p)`; named `rows` in errors: `states` or
/// `features`), `actions` (`(T_i, m)`), `rewards` (`(T_i,)`) and `terminated` (whether each
/// ended at its last step), converted in that order.
pub fn trajectories(
    rows: &str,
    states: &Bound<'_, PyAny>,
    actions: &Bound<'_, PyAny>,
    rewards: &Bound<'_, PyAny>,
    terminated: &Bound<'_, PyAny>,
) -> PyResult<(Vec<Trajectory>, Widths)> {
    let states = convert::matrices(rows, states)?;
    let actions = convert::matrices("actions", actions)?;
    let widths = Widths {
        state: states.first().map(|(_, _, cols)| *cols),
        action: actions.first().map(|(_, _, cols)| *cols),
    };
    let rewards = convert::vectors("rewards", rewards)?;
    let terminated = convert::flags("terminated", terminated)?;
    let count = states.len();
    if actions.len() != count || rewards.len() != count || terminated.len() != count {
        return Err(error(format!(
            "{} {rows} arrays, {} action arrays, {} reward arrays and {} terminated flags: one of each per trajectory",
            count,
            actions.len(),
            rewards.len(),
            terminated.len()
        )));
    }
    let logged = states
        .into_iter()
        .zip(actions)
        .zip(rewards)
        .zip(terminated)
        .map(|((((states, ..), (actions, ..)), rewards), terminated)| Trajectory {
            states,
            actions,
            rewards,
            terminated,
        })
        .collect();
    Ok((logged, widths))
}

/// An estimate's direction and Fisher matrix, as arrays.
type DirectionAndFisher<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>);

/// A `d × d` column-major matrix as a 2-D array.
fn square<'py>(
    py: Python<'py>,
    d: usize,
    at: impl Fn(usize, usize) -> f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    PyArray2::from_vec2(py, &(0..d).map(|i| (0..d).map(|j| at(i, j)).collect()).collect::<Vec<Vec<f64>>>())
        .map_err(error)
}

fn estimate_with(method: &str, ridge: f64, batch: &Batch) -> PyResult<Estimate> {
    match method {
        "enac" => Enac { ridge }.estimate(batch),
        "reinforce" => Reinforce.estimate(batch),
        other => return Err(error(format!("unknown method `{other}`: expected `enac` or `reinforce`"))),
    }
    .map_err(error)
}

fn output<'py>(py: Python<'py>, estimate: Estimate) -> PyResult<DirectionAndFisher<'py>> {
    let d = estimate.direction.len();
    let fisher = square(py, d, |i, j| estimate.fisher[(i, j)])?;
    Ok((estimate.direction.into_pyarray(py), fisher))
}

/// Logged trajectories in state space as `pgella.estimate` and
/// `Learner.session_from_trajectories` gather them (a dict of `theta`, `sigma`, `goal`, per
/// trajectory `states`, `actions`, `rewards` and `terminated`, the `horizon` and the
/// `worst_reward`), with the discount `gamma`: the sampling policy over `[x − g, 1]` and the
/// batch.
pub fn state_batch(logged: &Bound<'_, PyDict>, gamma: f64) -> PyResult<(LinearGaussianPolicy, Batch)> {
    let get = |name: &str| convert::required(logged, name);
    let (theta, sigma) =
        (convert::vector("theta", &get("theta")?)?, convert::vector("sigma", &get("sigma")?)?);
    let goal = convert::vector("goal", &get("goal")?)?;
    let (trajectories, widths) =
        trajectories("states", &get("states")?, &get("actions")?, &get("rewards")?, &get("terminated")?)?;
    let horizon = convert::count("horizon", &get("horizon")?)?;
    let worst_reward = convert::real("worst_reward", &get("worst_reward")?)?;
    let policy = policy_for(&goal, theta, sigma, widths)?;
    let batch = Batch::from_trajectories(&policy, &goal, &trajectories, horizon, gamma, worst_reward)
        .map_err(error)?;
    Ok((policy, batch))
}

/// A policy-gradient estimate from logged trajectories (eNAC or REINFORCE), as
/// `pgella.estimate` gathers them (`state_batch`): the direction, and the Fisher `F̂`
/// (`d × d`).
#[pyfunction]
#[pyo3(signature = (method, logged, gamma = None, ridge = None))]
pub fn estimate<'py>(
    py: Python<'py>,
    method: &Bound<'py, PyAny>,
    logged: &Bound<'py, PyDict>,
    gamma: Option<&Bound<'py, PyAny>>,
    ridge: Option<&Bound<'py, PyAny>>,
) -> PyResult<DirectionAndFisher<'py>> {
    let method = convert::text("method", method)?;
    let gamma = convert::or(gamma, 0.99, |v| convert::discount("gamma", v))?;
    let ridge = convert::or(ridge, 1e-6, |v| convert::real("ridge", v))?;
    let (_, batch) = state_batch(logged, gamma)?;
    output(py, estimate_with(&method, ridge, &batch)?)
}

/// A batch in feature space as the Python side holds it (`pgella.batch._Logged`): the sampling
/// policy's `theta` and `sigma`, per trajectory its `features` `φ(x_h)` (`(T_i, n)`), sampled
/// `actions`, `rewards` and `terminated` flag, the `horizon`, and the `fill_reward` every step
/// after a termination earns.
pub struct Logged {
    pub policy: LinearGaussianPolicy,
    trajectories: Vec<Trajectory>,
    horizon: usize,
    fill_reward: f64,
}

impl Logged {
    pub fn read(value: &Bound<'_, PyAny>) -> PyResult<Self> {
        let get = |name: &str| value.getattr(name);
        let theta = convert::vector("theta", &get("theta")?)?;
        let sigma = convert::vector("sigma", &get("sigma")?)?;
        let (trajectories, widths) = trajectories(
            "features",
            &get("features")?,
            &get("actions")?,
            &get("rewards")?,
            &get("terminated")?,
        )?;
        let horizon = convert::count("horizon", &get("horizon")?)?;
        let fill_reward = convert::real("fill_reward", &get("fill_reward")?)?;
        let n = widths.state.ok_or_else(|| error("the batch has no trajectory"))?;
        if widths.action.is_some_and(|m| m != sigma.len()) {
            return Err(error(format!(
                "`sigma` has {} entries; the logged actions have {} components, one deviation each",
                sigma.len(),
                widths.action.unwrap_or(0)
            )));
        }
        if theta.len() != n * sigma.len() {
            return Err(error(format!(
                "`theta` has {} entries; a policy over {n} features with {} actions has {}",
                theta.len(),
                sigma.len(),
                n * sigma.len()
            )));
        }
        // φ is given: the map `x − 0` is the identity, bit for bit.
        let policy =
            LinearGaussianPolicy { features: Features::GoalRelative, n, m: sigma.len(), theta, sigma };
        policy.check().map_err(error)?;
        Ok(Self { policy, trajectories, horizon, fill_reward })
    }

    pub fn horizon(&self) -> usize {
        self.horizon
    }

    pub fn batch_len(&self) -> usize {
        self.trajectories.len()
    }

    pub fn batch(&self, gamma: f64) -> PyResult<Batch> {
        let zero = vec![0.0; self.policy.n];
        Batch::from_trajectories(
            &self.policy,
            &zero,
            &self.trajectories,
            self.horizon,
            gamma,
            self.fill_reward,
        )
        .map_err(error)
    }
}

/// Any of the batch forms the Python side accepts (a `pgella.Batch`, `rollout`'s dict, padded
/// arrays with `steps` and a `policy`), read through `pgella.batch.as_batch`.
pub fn any_batch(
    batch: &Bound<'_, PyAny>,
    policy: Option<&Bound<'_, PyAny>>,
    worst_reward: Option<&Bound<'_, PyAny>>,
) -> PyResult<Logged> {
    let module = batch.py().import("pgella.batch")?;
    let batch = module.getattr("as_batch")?.call1((batch, policy, worst_reward))?;
    Logged::read(&module.getattr("_logged")?.call1((batch,))?)
}

/// eNAC's or REINFORCE's `(direction, fisher)` from a feature-space batch.
#[pyfunction]
pub fn logged_estimate<'py>(
    py: Python<'py>,
    batch: &Bound<'py, PyAny>,
    method: &Bound<'py, PyAny>,
    gamma: &Bound<'py, PyAny>,
    ridge: &Bound<'py, PyAny>,
) -> PyResult<DirectionAndFisher<'py>> {
    let logged = Logged::read(batch)?;
    let method = convert::text("method", method)?;
    let gamma = convert::discount("gamma", gamma)?;
    let ridge = convert::real("ridge", ridge)?;
    output(py, estimate_with(&method, ridge, &logged.batch(gamma)?)?)
}

/// PG-ELLA's Hessian `Γ` (`"fisher"` or `"return_weighted"`, plus `ridge · I`) from a
/// feature-space batch.
#[pyfunction]
pub fn logged_hessian<'py>(
    py: Python<'py>,
    batch: &Bound<'py, PyAny>,
    form: &Bound<'py, PyAny>,
    ridge: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let logged = Logged::read(batch)?;
    let form = match convert::text("form", form)?.as_str() {
        "fisher" => HessianForm::Fisher,
        "return_weighted" => HessianForm::ReturnWeighted,
        other => {
            return Err(error(format!("`form` = {other:?}: expected \"fisher\" or \"return_weighted\"")));
        }
    };
    let ridge = convert::real("ridge", ridge)?;
    // Γ reads the features and the average rewards, not the discount.
    let gamma = policy_gradient::hessian(&logged.batch(1.0)?, &logged.policy, form, ridge).map_err(error)?;
    square(py, logged.policy.dim(), |i, j| gamma[(i, j)])
}

/// Per trajectory, its average reward and its discounted return.
type Returns<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);

/// Each trajectory's average reward (the paper's measure) and return at discount `gamma`.
#[pyfunction]
pub fn logged_returns<'py>(
    py: Python<'py>,
    batch: &Bound<'py, PyAny>,
    gamma: &Bound<'py, PyAny>,
) -> PyResult<Returns<'py>> {
    let logged = Logged::read(batch)?;
    let batch = logged.batch(convert::discount("gamma", gamma)?)?;
    let average = batch.trajectories.iter().map(|t| t.average_reward).collect::<Vec<_>>();
    let discounted = batch.trajectories.iter().map(|t| t.discounted_return).collect::<Vec<_>>();
    Ok((average.into_pyarray(py), discounted.into_pyarray(py)))
}

/// The step `Δθ` of a rule (`"kl"` with its `ε`, `"fixed"` with its size) along an estimate.
#[pyfunction]
pub fn step_delta<'py>(
    py: Python<'py>,
    rule: &Bound<'py, PyAny>,
    value: &Bound<'py, PyAny>,
    direction: &Bound<'py, PyAny>,
    fisher: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let rule = match convert::text("rule", rule)?.as_str() {
        "kl" => StepRule::KlBounded { epsilon: convert::real("step", value)? },
        "fixed" => StepRule::Fixed { size: convert::real("step", value)? },
        other => {
            return Err(error(format!("`step` = ({other:?}, …): expected (\"kl\", ε) or (\"fixed\", η)")));
        }
    };
    rule.check().map_err(error)?;
    let direction = convert::vector("direction", direction)?;
    let (fisher, rows, cols) = convert::column_major("fisher", fisher)?;
    let d = direction.len();
    if rows != d || cols != d {
        return Err(error(format!(
            "`fisher` is {rows}×{cols}; with `direction` of length {d} it must be {d}×{d}"
        )));
    }
    let estimate = Estimate {
        direction,
        fisher: faer::Mat::from_fn(d, d, |i, j| fisher[i + j * d]),
        baseline: Vec::new(),
    };
    Ok(rule.step(&estimate).map_err(error)?.into_pyarray(py))
}
