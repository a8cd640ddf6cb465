//! `pgella._core`: the Rust core of the `pgella` Python package.
//!
//! Every function validates its arguments and returns a Rust error as a Python exception
//! (`pgella.PgellaError`, a `ValueError`) with the Rust message; nothing here unwraps on user
//! input. Arrays are float64 NumPy arrays. The Python side (`pgella/__init__.py`,
//! `pgella/envs.py`) adds the gymnasium wrapper and documentation.

use dynamics::{AnyTask, Domain, Environment, Episode};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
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

fn parse_domain(name: &str) -> PyResult<Domain> {
    name.parse::<Domain>().map_err(error)
}

/// A 1-D array as a contiguous vector, or an error naming the argument.
fn vector(name: &str, array: &PyReadonlyArray1<'_, f64>) -> PyResult<Vec<f64>> {
    let v = array.as_array().to_vec();
    if v.iter().any(|x| !x.is_finite()) {
        return Err(error(format!("`{name}` has a non-finite entry")));
    }
    Ok(v)
}

/// A 2-D array, column-major (the workspace's layout), with its shape.
fn column_major(name: &str, array: &PyReadonlyArray2<'_, f64>) -> PyResult<(Vec<f64>, usize, usize)> {
    let a = array.as_array();
    let (rows, cols) = a.dim();
    let mut out = Vec::with_capacity(rows * cols);
    for j in 0..cols {
        for i in 0..rows {
            out.push(a[(i, j)]);
        }
    }
    if out.iter().any(|x| !x.is_finite()) {
        return Err(error(format!("`{name}` has a non-finite entry")));
    }
    Ok((out, rows, cols))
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
    #[pyo3(signature = (domain, task_seed = 0, horizon = 150))]
    fn new(domain: &str, task_seed: u64, horizon: usize) -> PyResult<Self> {
        if horizon == 0 {
            return Err(error("`horizon` must be at least 1"));
        }
        let task = parse_domain(domain)?.sample(task_seed);
        Ok(Self { episode: Episode::new(task, horizon), task_seed })
    }

    /// Starts an episode: `x₀` from the task's initial distribution with the stream of `seed`.
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> Bound<'py, PyArray1<f64>> {
        self.episode.reset(seed).to_vec().into_pyarray(py)
    }

    /// One step: `(observation, reward, terminated, truncated)`.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, f64, bool, bool)> {
        let action = action.as_array().to_vec();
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
#[pyo3(signature = (domain, task_seed, theta, sigma, trajectories, horizon = 150, seed = 0, iteration = 0, gamma = 0.99))]
#[allow(clippy::too_many_arguments)]
fn rollout<'py>(
    py: Python<'py>,
    domain: &str,
    task_seed: u64,
    theta: PyReadonlyArray1<'py, f64>,
    sigma: PyReadonlyArray1<'py, f64>,
    trajectories: usize,
    horizon: usize,
    seed: u64,
    iteration: u64,
    gamma: f64,
) -> PyResult<Bound<'py, PyDict>> {
    if trajectories == 0 || horizon == 0 {
        return Err(error("`trajectories` and `horizon` must be at least 1"));
    }
    if !(gamma.is_finite() && gamma > 0.0 && gamma <= 1.0) {
        return Err(error(format!("`gamma` = {gamma}: the discount must lie in (0, 1]")));
    }
    let task = parse_domain(domain)?.sample(task_seed);
    let (p, m) = (task.state_dim(), task.action_dim());
    let (theta, sigma) = (vector("theta", &theta)?, vector("sigma", &sigma)?);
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

/// The trajectories of lists of per-trajectory arrays: states `(T_i, p)`, actions `(T_i, m)`,
/// rewards `(T_i,)`, and whether each left the domain at its last step.
fn trajectories(
    states: &[PyReadonlyArray2<'_, f64>],
    actions: &[PyReadonlyArray2<'_, f64>],
    rewards: &[PyReadonlyArray1<'_, f64>],
    terminated: &[bool],
) -> PyResult<Vec<Trajectory>> {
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
    let row_major = |a: &PyReadonlyArray2<'_, f64>| -> Vec<f64> { a.as_array().iter().copied().collect() };
    Ok((0..count)
        .map(|i| Trajectory {
            states: row_major(&states[i]),
            actions: row_major(&actions[i]),
            rewards: rewards[i].as_array().to_vec(),
            terminated: terminated[i],
        })
        .collect())
}

/// An estimate's direction and Fisher matrix, as arrays.
type DirectionAndFisher<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>);

/// A policy-gradient estimate from logged trajectories (eNAC or REINFORCE): the direction, and
/// the Fisher `F̂` (`d × d`).
#[pyfunction]
#[pyo3(signature = (method, theta, sigma, goal, states, actions, rewards, terminated, horizon, worst_reward, gamma = 0.99, ridge = 1e-6))]
#[allow(clippy::too_many_arguments)]
fn estimate<'py>(
    py: Python<'py>,
    method: &str,
    theta: PyReadonlyArray1<'py, f64>,
    sigma: PyReadonlyArray1<'py, f64>,
    goal: PyReadonlyArray1<'py, f64>,
    states: Vec<PyReadonlyArray2<'py, f64>>,
    actions: Vec<PyReadonlyArray2<'py, f64>>,
    rewards: Vec<PyReadonlyArray1<'py, f64>>,
    terminated: Vec<bool>,
    horizon: usize,
    worst_reward: f64,
    gamma: f64,
    ridge: f64,
) -> PyResult<DirectionAndFisher<'py>> {
    let goal = vector("goal", &goal)?;
    let policy = policy(goal.len(), vector("theta", &theta)?, vector("sigma", &sigma)?)?;
    let logged = trajectories(&states, &actions, &rewards, &terminated)?;
    let batch =
        Batch::from_trajectories(&policy, &goal, &logged, horizon, gamma, worst_reward).map_err(error)?;
    let estimate = match method {
        "enac" => Enac { ridge }.estimate(&batch, &policy),
        "reinforce" => Reinforce.estimate(&batch, &policy),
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
    #[pyo3(signature = (d, k, mu, lam, seed = 0, hessian_ridge = 1e-6))]
    fn new(d: usize, k: usize, mu: f64, lam: f64, seed: u64, hessian_ridge: f64) -> PyResult<Self> {
        let config = pgella::Config::new(k, mu, lam).with_seed(seed).with_hessian_ridge(hessian_ridge);
        let inner = pgella::Learner::new(config.check().map_err(error)?, d).map_err(error)?;
        Ok(Self { inner })
    }

    /// One task's update from its `α(t)` and Hessian `Γ(t)` (`d × d`). Returns whether the
    /// task was new and the basis change `‖ΔL‖_F`.
    fn update(
        &mut self,
        key: &str,
        alpha: PyReadonlyArray1<'_, f64>,
        gamma: PyReadonlyArray2<'_, f64>,
    ) -> PyResult<(bool, f64)> {
        let alpha = vector("alpha", &alpha)?;
        let (gamma, rows, cols) = column_major("gamma", &gamma)?;
        let gamma = faer::MatRef::from_column_major_slice(&gamma, rows, cols);
        let report = self.inner.update(key, &alpha, gamma).map_err(error)?;
        Ok((report.new_task, report.basis_change))
    }

    /// One session from logged trajectories sampled with `theta` (`[x − g, 1]` features,
    /// exploration `sigma`) on task `key`: one eNAC step (KL-bounded, `epsilon`) gives `α(t)`,
    /// the same batch gives `Γ(t)`. Returns the mean average reward of the batch.
    #[pyo3(signature = (key, states, actions, rewards, terminated, theta, sigma, goal, horizon, worst_reward, gamma = 0.99, epsilon = 0.01, ridge = 1e-6))]
    #[allow(clippy::too_many_arguments)]
    fn session_from_trajectories(
        &mut self,
        key: &str,
        states: Vec<PyReadonlyArray2<'_, f64>>,
        actions: Vec<PyReadonlyArray2<'_, f64>>,
        rewards: Vec<PyReadonlyArray1<'_, f64>>,
        terminated: Vec<bool>,
        theta: PyReadonlyArray1<'_, f64>,
        sigma: PyReadonlyArray1<'_, f64>,
        goal: PyReadonlyArray1<'_, f64>,
        horizon: usize,
        worst_reward: f64,
        gamma: f64,
        epsilon: f64,
        ridge: f64,
    ) -> PyResult<f64> {
        let goal = vector("goal", &goal)?;
        let sampling = policy(goal.len(), vector("theta", &theta)?, vector("sigma", &sigma)?)?;
        let logged = trajectories(&states, &actions, &rewards, &terminated)?;
        let batch = Batch::from_trajectories(&sampling, &goal, &logged, horizon, gamma, worst_reward)
            .map_err(error)?;
        let base = PolicyGradient::new(Enac { ridge }, logged.len(), horizon)
            .with_step(StepRule::KlBounded { epsilon })
            .with_gamma(gamma);
        let report = self.inner.session_from_batch(key, &batch, &sampling, &base).map_err(error)?;
        Ok(report.sampled_reward.unwrap_or(f64::NAN))
    }

    /// `θ(t) = L s(t)` of an observed task; `KeyError` for a task never seen.
    fn policy<'py>(&self, py: Python<'py>, key: &str) -> PyResult<Bound<'py, PyArray1<f64>>> {
        self.inner
            .policy(key)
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
    fn coefficients<'py>(&self, py: Python<'py>, key: &str) -> PyResult<Bound<'py, PyArray1<f64>>> {
        self.inner
            .task(key)
            .map(|t| t.coefficients.clone().into_pyarray(py))
            .ok_or_else(|| pyo3::exceptions::PyKeyError::new_err(format!("task `{key}` was never observed")))
    }

    /// `d`.
    #[getter]
    fn dim(&self) -> usize {
        self.inner.dim()
    }

    /// Writes a checkpoint (JSON with its CRC-32 inside) to `path`, atomically.
    fn save(&mut self, path: std::path::PathBuf) -> PyResult<()> {
        self.inner.checkpoint(&path).map_err(error)
    }

    /// The learner a checkpoint holds.
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<Self> {
        Ok(Self { inner: pgella::Learner::restore(&path).map_err(error)? })
    }
}

/// A task's system parameters (JSON text) for `domain` and `seed`, drawn from the paper's ranges.
#[pyfunction]
fn sample_task(domain: &str, seed: u64) -> PyResult<String> {
    let task = parse_domain(domain)?.sample(seed);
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
#[pyo3(signature = (x, y, mu, tolerance = 1e-12, max_iterations = 10_000))]
fn lasso_design<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    y: PyReadonlyArray1<'py, f64>,
    mu: f64,
    tolerance: f64,
    max_iterations: usize,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (x, n, p) = column_major("x", &x)?;
    let y = vector("y", &y)?;
    let problem = lasso::ElasticNet::new(&x, n, p, &y, mu, 1.0).map_err(error)?;
    let solution = problem.solve(&lasso::Options::new(tolerance, max_iterations)).map_err(error)?;
    Ok(solution.coefficients.into_pyarray(py))
}

/// The lasso in Gram form, `min wᵀQw − 2cᵀw + ‖y‖² + μ‖w‖₁` (`Q` `k × k` symmetric PSD; PG-ELLA's
/// coefficient problem with `Q = LᵀΓL`, `c = LᵀΓα`, `‖y‖² = αᵀΓα`): the coefficients. With
/// `Q = XᵀX/n`, `c = Xᵀy/n` and penalty `2μ` it is `lasso_design(X, y, μ)`. `y_sq` is required:
/// the solver's stopping rule is relative to the objective at `w = 0`, which it sets.
#[pyfunction]
#[pyo3(signature = (q, c, mu, y_sq, tolerance = 1e-12, max_iterations = 10_000))]
fn lasso_gram<'py>(
    py: Python<'py>,
    q: PyReadonlyArray2<'py, f64>,
    c: PyReadonlyArray1<'py, f64>,
    mu: f64,
    y_sq: f64,
    tolerance: f64,
    max_iterations: usize,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (q, rows, cols) = column_major("q", &q)?;
    let c = vector("c", &c)?;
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
