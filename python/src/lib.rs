//! `pgella._core`: the Rust core of the `pgella` Python package.
//!
//! Every function converts its arguments in `convert`, in the order of its signature, so that
//! a bad one is named, and returns a Rust error as a Python exception (`pgella.PgellaError`, a
//! `ValueError`) with the Rust message; nothing here unwraps on user input. Arrays are read as
//! NumPy reads them into float64; outputs are float64 NumPy arrays. The Python side (`pgella/__init__.py`,
//! `pgella/envs.py`) adds the gymnasium wrapper and documentation.

mod convert;

use dynamics::{AnyTask, Domain, Environment, Episode};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use policy_gradient::{
    Batch, Enac, Estimator, Features, LinearGaussianPolicy, PolicyGradient, Reinforce, StepRule, Stream,
    Trajectory, rollout_recorded,
};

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
/// states of `width` components: `goal` must have one entry per state component and `sigma` at
/// least one (an action needs one deviation); then `theta` must have `(p + 1)·m` entries.
fn policy_for(
    goal: &[f64],
    theta: Vec<f64>,
    sigma: Vec<f64>,
    width: Option<usize>,
) -> PyResult<LinearGaussianPolicy> {
    if goal.is_empty() {
        return Err(error("`goal` is empty: a policy needs at least one state"));
    }
    if let Some(width) = width.filter(|&w| w != goal.len()) {
        return Err(error(format!(
            "`goal` has {} entries; the logged states (`states[0]`) have {width} components, one goal entry each",
            goal.len()
        )));
    }
    if sigma.is_empty() {
        return Err(error("`sigma` is empty: one standard deviation per action, at least one"));
    }
    policy(goal.len(), theta, sigma)
}

/// One task of a domain, stepped by hand: `reset(seed)` and `step(action)` as gymnasium's
/// (without `info`; `pgella.envs.make` adds it and the spaces).
#[pyclass(module = "pgella._core")]
struct Env {
    episode: Episode<AnyTask>,
    task_seed: u64,
}

#[pymethods]
impl Env {
    /// Task `task_seed` of `domain` (`sm`, `cp`, `3cp`, `quad`, `linear`, `lq`), drawn from the
    /// paper's ranges, with episodes of `horizon` steps.
    #[new]
    #[pyo3(signature = (domain, task_seed = None, horizon = None), text_signature = "(domain, task_seed=0, horizon=150)")]
    fn new(
        domain: &Bound<'_, PyAny>,
        task_seed: Option<&Bound<'_, PyAny>>,
        horizon: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let domain = parse_domain(domain)?;
        let task_seed = convert::or(task_seed, 0, |v| convert::seed("task_seed", v))?;
        let horizon = convert::or(horizon, 150, |v| convert::count("horizon", v))?;
        if horizon == 0 {
            return Err(error("`horizon` must be at least 1"));
        }
        let task = domain.sample(task_seed);
        Ok(Self { episode: Episode::new(task, horizon), task_seed })
    }

    /// Starts an episode: `x₀` from the task's initial distribution with the stream of `seed`.
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(self.episode.reset(convert::seed("seed", seed)?).to_vec().into_pyarray(py))
    }

    /// One step: `(observation, reward, terminated, truncated)`.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, f64, bool, bool)> {
        let action = convert::vector("action", action)?;
        let t = self.episode.step(&action).map_err(error)?;
        Ok((t.observation.to_vec().into_pyarray(py), t.reward, t.terminated.is_some(), t.truncated))
    }

    /// The state dimension `p`.
    #[getter]
    fn state_dim(&self) -> usize {
        self.episode.env().state_dim()
    }
    /// The action dimension `m`.
    #[getter]
    fn action_dim(&self) -> usize {
        self.episode.env().action_dim()
    }
    /// The goal `g`.
    #[getter]
    fn goal<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.episode.env().goal().to_vec().into_pyarray(py)
    }
    /// The bounds `|x_i − g_i| ≤ bounds[i]`; beyond them the episode terminates.
    #[getter]
    fn bounds<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.episode.env().bounds().to_vec().into_pyarray(py)
    }
    /// The control period, s.
    #[getter]
    fn dt(&self) -> f64 {
        self.episode.env().dt()
    }
    /// The reward every step after leaving earns (the lowest inside the bounds).
    #[getter]
    fn worst_reward(&self) -> f64 {
        self.episode.env().worst_reward()
    }
    /// The domain's short name.
    #[getter]
    fn domain(&self) -> &'static str {
        self.episode.env().domain().name()
    }
    /// The task seed.
    #[getter]
    fn task_seed(&self) -> u64 {
        self.task_seed
    }
    /// The system's parameters as JSON text.
    #[getter]
    fn parameters_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.episode.env().parameters()).map_err(error)
    }
    /// The state components' names.
    #[getter]
    fn state_names(&self) -> Vec<String> {
        self.episode.env().state_names()
    }
    /// The action components' names.
    #[getter]
    fn action_names(&self) -> Vec<String> {
        self.episode.env().action_names()
    }
}

/// `N` trajectories of the linear-Gaussian policy `a = Θᵀ[x − g, 1] + ε` on task `task_seed` of
/// `domain`, at Rust speed (in lockstep, on all cores, the same bits on any).
#[pyfunction]
#[pyo3(signature = (domain, task_seed, theta, sigma, trajectories, horizon = None, seed = None, iteration = None, gamma = None), text_signature = "(domain, task_seed, theta, sigma, trajectories, horizon=150, seed=0, iteration=0, gamma=0.99)")]
#[allow(clippy::too_many_arguments)]
fn rollout<'py>(
    py: Python<'py>,
    domain: &Bound<'py, PyAny>,
    task_seed: &Bound<'py, PyAny>,
    theta: &Bound<'py, PyAny>,
    sigma: &Bound<'py, PyAny>,
    trajectories: &Bound<'py, PyAny>,
    horizon: Option<&Bound<'py, PyAny>>,
    seed: Option<&Bound<'py, PyAny>>,
    iteration: Option<&Bound<'py, PyAny>>,
    gamma: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let domain_name = convert::text("domain", domain)?;
    let domain = parse_domain(domain)?;
    let task_seed = convert::seed("task_seed", task_seed)?;
    let (theta, sigma) = (convert::vector("theta", theta)?, convert::vector("sigma", sigma)?);
    let trajectories = convert::count("trajectories", trajectories)?;
    let horizon = convert::or(horizon, 150, |v| convert::count("horizon", v))?;
    let seed = convert::or(seed, 0, |v| convert::seed("seed", v))?;
    let iteration = convert::or(iteration, 0, |v| convert::seed("iteration", v))?;
    let gamma = convert::or(gamma, 0.99, |v| convert::real("gamma", v))?;
    if trajectories == 0 || horizon == 0 {
        return Err(error("`trajectories` and `horizon` must be at least 1"));
    }
    if !(gamma > 0.0 && gamma <= 1.0) {
        return Err(error(format!("`gamma` = {gamma}: the discount must lie in (0, 1]")));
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

/// The logged trajectories of `states` (each `(T_i, p)`), `actions` (`(T_i, m)`), `rewards`
/// (`(T_i,)`) and `terminated` (whether each left the domain at its last step), converted in
/// that order.
fn trajectories(
    states: &Bound<'_, PyAny>,
    actions: &Bound<'_, PyAny>,
    rewards: &Bound<'_, PyAny>,
    terminated: &Bound<'_, PyAny>,
) -> PyResult<(Vec<Trajectory>, Option<usize>)> {
    let states = convert::matrices("states", states)?;
    let width = states.first().map(|(_, _, cols)| *cols);
    let actions = convert::matrices("actions", actions)?;
    let rewards = convert::vectors("rewards", rewards)?;
    let terminated = convert::flags("terminated", terminated)?;
    let count = states.len();
    if actions.len() != count || rewards.len() != count || terminated.len() != count {
        return Err(error(format!(
            "{} state arrays, {} action arrays, {} reward arrays and {} terminated flags: one of each per trajectory",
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
    Ok((logged, width))
}

/// An estimate's direction and Fisher matrix, as arrays.
type DirectionAndFisher<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>);

/// A policy-gradient estimate from logged trajectories (eNAC or REINFORCE): the direction, and
/// the Fisher `F̂` (`d × d`).
#[pyfunction]
#[pyo3(signature = (method, theta, sigma, goal, states, actions, rewards, terminated, horizon, worst_reward, gamma = None, ridge = None), text_signature = "(method, theta, sigma, goal, states, actions, rewards, terminated, horizon, worst_reward, gamma=0.99, ridge=1e-6)")]
#[allow(clippy::too_many_arguments)]
fn estimate<'py>(
    py: Python<'py>,
    method: &Bound<'py, PyAny>,
    theta: &Bound<'py, PyAny>,
    sigma: &Bound<'py, PyAny>,
    goal: &Bound<'py, PyAny>,
    states: &Bound<'py, PyAny>,
    actions: &Bound<'py, PyAny>,
    rewards: &Bound<'py, PyAny>,
    terminated: &Bound<'py, PyAny>,
    horizon: &Bound<'py, PyAny>,
    worst_reward: &Bound<'py, PyAny>,
    gamma: Option<&Bound<'py, PyAny>>,
    ridge: Option<&Bound<'py, PyAny>>,
) -> PyResult<DirectionAndFisher<'py>> {
    let method = convert::text("method", method)?;
    let (theta, sigma) = (convert::vector("theta", theta)?, convert::vector("sigma", sigma)?);
    let goal = convert::vector("goal", goal)?;
    let (logged, width) = trajectories(states, actions, rewards, terminated)?;
    let horizon = convert::count("horizon", horizon)?;
    let worst_reward = convert::real("worst_reward", worst_reward)?;
    let gamma = convert::or(gamma, 0.99, |v| convert::real("gamma", v))?;
    let ridge = convert::or(ridge, 1e-6, |v| convert::real("ridge", v))?;
    let policy = policy_for(&goal, theta, sigma, width)?;
    let batch =
        Batch::from_trajectories(&policy, &goal, &logged, horizon, gamma, worst_reward).map_err(error)?;
    let estimate = match method.as_str() {
        "enac" => Enac { ridge }.estimate(&batch),
        "reinforce" => Reinforce.estimate(&batch),
        other => return Err(error(format!("unknown method `{other}`: expected `enac` or `reinforce`"))),
    }
    .map_err(error)?;
    let d = policy.dim();
    let fisher = numpy::PyArray2::from_vec2(
        py,
        &(0..d).map(|i| (0..d).map(|j| estimate.fisher[(i, j)]).collect()).collect::<Vec<Vec<f64>>>(),
    )
    .map_err(error)?;
    Ok((estimate.direction.into_pyarray(py), fisher))
}

/// The PG-ELLA learner (Algorithm 1).
#[pyclass(module = "pgella._core")]
struct Learner {
    inner: pgella::Learner,
}

#[pymethods]
impl Learner {
    /// A learner of `d` policy parameters with `k` latent components, sparsity `mu`, basis ridge
    /// `lam`, and the seed of its random re-initializations.
    #[new]
    #[pyo3(signature = (d, k, mu, lam, seed = None, hessian_ridge = None), text_signature = "(d, k, mu, lam, seed=0, hessian_ridge=1e-6)")]
    fn new(
        d: &Bound<'_, PyAny>,
        k: &Bound<'_, PyAny>,
        mu: &Bound<'_, PyAny>,
        lam: &Bound<'_, PyAny>,
        seed: Option<&Bound<'_, PyAny>>,
        hessian_ridge: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let (d, k) = (convert::count("d", d)?, convert::count("k", k)?);
        let (mu, lam) = (convert::real("mu", mu)?, convert::real("lam", lam)?);
        let seed = convert::or(seed, 0, |v| convert::seed("seed", v))?;
        let hessian_ridge = convert::or(hessian_ridge, 1e-6, |v| convert::real("hessian_ridge", v))?;
        let config = pgella::Config::new(k, mu, lam).with_seed(seed).with_hessian_ridge(hessian_ridge);
        let inner = pgella::Learner::new(config.check().map_err(error)?, d).map_err(error)?;
        Ok(Self { inner })
    }

    /// One task's update from its `α(t)` and Hessian `Γ(t)` (`d × d`). Returns whether the
    /// task was new and the basis change `‖ΔL‖_F`.
    fn update(
        &mut self,
        key: &Bound<'_, PyAny>,
        alpha: &Bound<'_, PyAny>,
        gamma: &Bound<'_, PyAny>,
    ) -> PyResult<(bool, f64)> {
        let key = convert::text("key", key)?;
        let alpha = convert::vector("alpha", alpha)?;
        let (gamma, rows, cols) = convert::column_major("gamma", gamma)?;
        let gamma = faer::MatRef::from_column_major_slice(&gamma, rows, cols);
        let report = self.inner.update(&key, &alpha, gamma).map_err(error)?;
        Ok((report.new_task, report.basis_change))
    }

    /// One session from logged trajectories sampled with `theta` (`[x − g, 1]` features,
    /// exploration `sigma`) on task `key`: one eNAC step (KL-bounded, `epsilon`) gives `α(t)`,
    /// the same batch gives `Γ(t)`. Returns the mean average reward of the batch.
    #[pyo3(signature = (key, states, actions, rewards, terminated, theta, sigma, goal, horizon, worst_reward, gamma = None, epsilon = None, ridge = None), text_signature = "($self, key, states, actions, rewards, terminated, theta, sigma, goal, horizon, worst_reward, gamma=0.99, epsilon=0.01, ridge=1e-6)")]
    #[allow(clippy::too_many_arguments)]
    fn session_from_trajectories(
        &mut self,
        key: &Bound<'_, PyAny>,
        states: &Bound<'_, PyAny>,
        actions: &Bound<'_, PyAny>,
        rewards: &Bound<'_, PyAny>,
        terminated: &Bound<'_, PyAny>,
        theta: &Bound<'_, PyAny>,
        sigma: &Bound<'_, PyAny>,
        goal: &Bound<'_, PyAny>,
        horizon: &Bound<'_, PyAny>,
        worst_reward: &Bound<'_, PyAny>,
        gamma: Option<&Bound<'_, PyAny>>,
        epsilon: Option<&Bound<'_, PyAny>>,
        ridge: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<f64> {
        let key = convert::text("key", key)?;
        let (logged, width) = trajectories(states, actions, rewards, terminated)?;
        let (theta, sigma) = (convert::vector("theta", theta)?, convert::vector("sigma", sigma)?);
        let goal = convert::vector("goal", goal)?;
        let horizon = convert::count("horizon", horizon)?;
        let worst_reward = convert::real("worst_reward", worst_reward)?;
        let gamma = convert::or(gamma, 0.99, |v| convert::real("gamma", v))?;
        let epsilon = convert::or(epsilon, 0.01, |v| convert::real("epsilon", v))?;
        let ridge = convert::or(ridge, 1e-6, |v| convert::real("ridge", v))?;
        let sampling = policy_for(&goal, theta, sigma, width)?;
        let batch = Batch::from_trajectories(&sampling, &goal, &logged, horizon, gamma, worst_reward)
            .map_err(error)?;
        let base = PolicyGradient::new(Enac { ridge }, logged.len(), horizon)
            .with_step(StepRule::KlBounded { epsilon })
            .with_gamma(gamma);
        let report = self.inner.session_from_batch(&key, &batch, &sampling, &base).map_err(error)?;
        Ok(report.sampled_reward.unwrap_or(f64::NAN))
    }

    /// `θ(t) = L s(t)` of an observed task; `KeyError` for a task never seen.
    fn policy<'py>(&self, py: Python<'py>, key: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let key = convert::text("key", key)?;
        self.inner
            .policy(&key)
            .map(|theta| theta.into_pyarray(py))
            .ok_or_else(|| pyo3::exceptions::PyKeyError::new_err(format!("task `{key}` was never observed")))
    }

    /// The basis `L` (`d × k`).
    #[getter]
    fn basis<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let l = self.inner.basis();
        let rows: Vec<Vec<f64>> =
            (0..l.nrows()).map(|i| (0..l.ncols()).map(|j| l[(i, j)]).collect()).collect();
        PyArray2::from_vec2(py, &rows).map_err(error)
    }

    /// The observed tasks' keys, in order.
    #[getter]
    fn tasks(&self) -> Vec<String> {
        self.inner.tasks().map(|(key, _)| key.to_string()).collect()
    }

    /// A task's coefficients `s(t)`; `KeyError` for a task never seen.
    fn coefficients<'py>(
        &self,
        py: Python<'py>,
        key: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let key = convert::text("key", key)?;
        self.inner
            .task(&key)
            .map(|t| t.coefficients.clone().into_pyarray(py))
            .ok_or_else(|| pyo3::exceptions::PyKeyError::new_err(format!("task `{key}` was never observed")))
    }

    /// `d`.
    #[getter]
    fn dim(&self) -> usize {
        self.inner.dim()
    }

    /// Writes a checkpoint (JSON with its CRC-32 inside) to `path`, atomically.
    fn save(&mut self, path: &Bound<'_, PyAny>) -> PyResult<()> {
        self.inner.checkpoint(&convert::path("path", path)?).map_err(error)
    }

    /// The learner a checkpoint holds.
    #[staticmethod]
    fn load(path: &Bound<'_, PyAny>) -> PyResult<Self> {
        Ok(Self { inner: pgella::Learner::restore(&convert::path("path", path)?).map_err(error)? })
    }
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

/// The lasso `min ½‖y − Xw‖² / n + μ‖w‖₁` (scikit-learn's `Lasso(alpha=μ)`) by coordinate
/// descent: the coefficients.
#[pyfunction]
#[pyo3(signature = (x, y, mu, tolerance = None, max_iterations = None), text_signature = "(x, y, mu, tolerance=1e-12, max_iterations=10000)")]
fn lasso_design<'py>(
    py: Python<'py>,
    x: &Bound<'py, PyAny>,
    y: &Bound<'py, PyAny>,
    mu: &Bound<'py, PyAny>,
    tolerance: Option<&Bound<'py, PyAny>>,
    max_iterations: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (x, n, p) = convert::column_major("x", x)?;
    let y = convert::vector("y", y)?;
    let mu = convert::real("mu", mu)?;
    let tolerance = convert::or(tolerance, 1e-12, |v| convert::real("tolerance", v))?;
    let max_iterations = convert::or(max_iterations, 10_000, |v| convert::count("max_iterations", v))?;
    let problem = lasso::ElasticNet::new(&x, n, p, &y, mu, 1.0).map_err(error)?;
    let solution = problem.solve(&lasso::Options::new(tolerance, max_iterations)).map_err(error)?;
    Ok(solution.coefficients.into_pyarray(py))
}

/// The lasso in Gram form, `min wᵀQw − 2cᵀw + ‖y‖² + μ‖w‖₁` (`Q` `k × k` symmetric PSD; PG-ELLA's
/// coefficient problem with `Q = LᵀΓL`, `c = LᵀΓα`, `‖y‖² = αᵀΓα`): the coefficients. With
/// `Q = XᵀX/n`, `c = Xᵀy/n` and penalty `2μ` it is `lasso_design(X, y, μ)`. `y_sq` is required:
/// the solver's stopping rule is relative to the objective at `w = 0`, which it sets.
#[pyfunction]
#[pyo3(signature = (q, c, mu, y_sq, tolerance = None, max_iterations = None), text_signature = "(q, c, mu, y_sq, tolerance=1e-12, max_iterations=10000)")]
fn lasso_gram<'py>(
    py: Python<'py>,
    q: &Bound<'py, PyAny>,
    c: &Bound<'py, PyAny>,
    mu: &Bound<'py, PyAny>,
    y_sq: &Bound<'py, PyAny>,
    tolerance: Option<&Bound<'py, PyAny>>,
    max_iterations: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (q, rows, cols) = convert::column_major("q", q)?;
    let c = convert::vector("c", c)?;
    let (mu, y_sq) = (convert::real("mu", mu)?, convert::real("y_sq", y_sq)?);
    let tolerance = convert::or(tolerance, 1e-12, |v| convert::real("tolerance", v))?;
    let max_iterations = convert::or(max_iterations, 10_000, |v| convert::count("max_iterations", v))?;
    if rows != c.len() || cols != c.len() {
        return Err(error(format!(
            "`q` is {rows}×{cols}; with `c` of length {} it must be {0}×{0}",
            c.len()
        )));
    }
    let problem = lasso::GramLasso::new(&q, &c, y_sq, mu).map_err(error)?;
    let solution = problem.solve(&lasso::Options::new(tolerance, max_iterations)).map_err(error)?;
    Ok(solution.coefficients.into_pyarray(py))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("PgellaError", m.py().get_type::<PgellaError>())?;
    m.add_class::<Env>()?;
    m.add_class::<Learner>()?;
    m.add_function(wrap_pyfunction!(rollout, m)?)?;
    m.add_function(wrap_pyfunction!(estimate, m)?)?;
    m.add_function(wrap_pyfunction!(sample_task, m)?)?;
    m.add_function(wrap_pyfunction!(domains, m)?)?;
    m.add_function(wrap_pyfunction!(lasso_design, m)?)?;
    m.add_function(wrap_pyfunction!(lasso_gram, m)?)?;
    Ok(())
}
