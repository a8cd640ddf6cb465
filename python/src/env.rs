//! One task of a benchmark system, stepped by hand (`pgella.envs` wraps it as a gymnasium
//! environment).

use dynamics::{AnyTask, Environment, Episode};
use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;

use crate::{convert, error, parse_domain};

/// One task of a domain, stepped by hand: `reset(seed)` and `step(action)` as gymnasium's
/// (without `info`; `pgella.envs.make` adds it and the spaces).
#[pyclass(module = "pgella._core")]
pub struct Env {
    episode: Episode<AnyTask>,
    task_seed: u64,
    horizon: usize,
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
        Ok(Self { episode: Episode::new(task, horizon), task_seed, horizon })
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

    fn __repr__(&self) -> String {
        format!(
            "Env(domain={:?}, task_seed={}, horizon={})",
            self.episode.env().domain().name(),
            self.task_seed,
            self.horizon
        )
    }
}
