//! The PG-ELLA learner (Algorithm 1) as a Python class.

use numpy::{IntoPyArray, PyArray1, PyArray2};
use policy_gradient::{AnyEstimator, Enac, PolicyGradient, Reinforce, StepRule};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

use crate::logged::{any_batch, state_batch};
use crate::{convert, error};

/// The Rust learner of a Python `pgella.Enac` or `pgella.Reinforce` (its `method`, `gamma`,
/// `ridge` and `step_rule`), for `trajectories` of `horizon` steps.
fn base_learner(
    base: &Bound<'_, PyAny>,
    trajectories: usize,
    horizon: usize,
) -> PyResult<PolicyGradient<AnyEstimator>> {
    let attribute = |name: &str| {
        base.getattr(name).map_err(|_| error("`base` must be a pgella.Enac or pgella.Reinforce"))
    };
    let ridge = convert::real("base.ridge", &attribute("ridge")?)?;
    let estimator = match convert::text("base.method", &attribute("method")?)?.as_str() {
        "enac" => AnyEstimator::Enac(Enac { ridge }),
        "reinforce" => AnyEstimator::Reinforce(Reinforce),
        other => return Err(error(format!("`base.method` = {other:?}: expected \"enac\" or \"reinforce\""))),
    };
    let (rule, value): (String, f64) = attribute("step_rule")?
        .extract()
        .map_err(|_| error("`base.step_rule` must be (\"kl\", ε) or (\"fixed\", η)"))?;
    let step = match rule.as_str() {
        "kl" => StepRule::KlBounded { epsilon: value },
        "fixed" => StepRule::Fixed { size: value },
        other => {
            return Err(error(format!("`base.step_rule` = ({other:?}, …): expected \"kl\" or \"fixed\"")));
        }
    };
    step.check().map_err(error)?;
    let gamma = convert::discount("base.gamma", &attribute("gamma")?)?;
    Ok(PolicyGradient::new(estimator, trajectories, horizon).with_step(step).with_gamma(gamma))
}

/// The configuration with the options a caller gave by keyword, read through the crate's own
/// serde form (so an unknown or mistyped option is refused by name).
fn with_options(config: pgella::Config, options: &Bound<'_, PyDict>) -> PyResult<pgella::Config> {
    let mut value = serde_json::to_value(config).map_err(error)?;
    let py = options.py();
    for (key, option) in options.iter() {
        let key = convert::text("option", &key)?;
        if matches!(key.as_str(), "k" | "mu" | "lambda" | "seed" | "hessian_ridge") {
            return Err(error(format!("`{key}` is a positional or named argument, not an option")));
        }
        let text: String = py
            .import("json")?
            .call_method1("dumps", (&option,))
            .map_err(|e| error(format!("option `{key}` cannot be written as JSON: {}", e.value(py))))?
            .extract()?;
        let parsed: serde_json::Value = serde_json::from_str(&text).map_err(error)?;
        value[key] = parsed;
    }
    serde_json::from_value(value).map_err(|e| error(format!("learner options: {e}")))
}

/// The PG-ELLA learner (Algorithm 1).
#[pyclass(module = "pgella._core")]
pub struct Learner {
    inner: pgella::Learner,
}

#[pymethods]
impl Learner {
    /// A learner of `d` policy parameters with `k` latent components, sparsity `mu`, basis ridge
    /// `lam`, the seed of its random choices and the ridge of `Γ(t)`. Every other option of the
    /// Rust crate's `pgella::Config` is a keyword of the same name and serialized form
    /// (`hessian="return_weighted"`, `first_visit={"random": {"scale": 0.1}}` or `"initial"`,
    /// `inner_steps`, `reinit_tolerance`, `lasso_tolerance`, `lasso_max_iterations`): one
    /// source for every setting, checked by the crate's own `Config::check`.
    #[new]
    #[pyo3(signature = (d, k, mu, lam, seed = None, hessian_ridge = None, **options), text_signature = "(d, k, mu, lam, seed=0, hessian_ridge=1e-6, **options)")]
    fn new(
        d: &Bound<'_, PyAny>,
        k: &Bound<'_, PyAny>,
        mu: &Bound<'_, PyAny>,
        lam: &Bound<'_, PyAny>,
        seed: Option<&Bound<'_, PyAny>>,
        hessian_ridge: Option<&Bound<'_, PyAny>>,
        options: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let (d, k) = (convert::count("d", d)?, convert::count("k", k)?);
        let (mu, lam) = (convert::real("mu", mu)?, convert::real("lam", lam)?);
        let seed = convert::or(seed, 0, |v| convert::seed("seed", v))?;
        let hessian_ridge = convert::or(hessian_ridge, 1e-6, |v| convert::real("hessian_ridge", v))?;
        let mut config = pgella::Config::new(k, mu, lam).with_seed(seed).with_hessian_ridge(hessian_ridge);
        if let Some(options) = options.filter(|o| !o.is_empty()) {
            config = with_options(config, options)?;
        }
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

    /// One session from logged trajectories as `Learner.session_from_trajectories` (the
    /// package's Python method) gathers them (`logged::state_batch`), on task `key`: one eNAC
    /// step (KL-bounded, `epsilon`, with `ridge` and the discount `gamma`) gives `α(t)`, the
    /// same batch gives `Γ(t)`. Returns the mean average reward of the batch.
    #[pyo3(signature = (key, logged, options))]
    fn _session_from_trajectories(
        &mut self,
        key: &Bound<'_, PyAny>,
        logged: &Bound<'_, PyDict>,
        options: &Bound<'_, PyDict>,
    ) -> PyResult<f64> {
        let key = convert::text("key", key)?;
        let option = |name: &str| convert::item(options, name);
        let gamma = convert::or(option("gamma")?.as_ref(), 0.99, |v| convert::discount("gamma", v))?;
        let epsilon = convert::or(option("epsilon")?.as_ref(), 0.01, |v| convert::real("epsilon", v))?;
        let ridge = convert::or(option("ridge")?.as_ref(), 1e-6, |v| convert::real("ridge", v))?;
        let (sampling, batch) = state_batch(logged, gamma)?;
        let base = PolicyGradient::new(Enac { ridge }, batch.trajectories.len(), batch.spec.horizon)
            .with_step(StepRule::KlBounded { epsilon })
            .with_gamma(gamma);
        let report = self.inner.session_from_batch(&key, &batch, &sampling, &base).map_err(error)?;
        Ok(report.sampled_reward.unwrap_or(f64::NAN))
    }

    /// One session from a batch (a `pgella.Batch`, or `rollout`'s dict) by the Rust crate's own
    /// `session_from_batch`: one step of `base` (a `pgella.Enac` or `pgella.Reinforce`, with its
    /// discount and step rule; `pgella.Enac()` by default) from the batch's policy gives
    /// `α(t)`, the same batch `Γ(t)`. Returns the mean average reward of the batch.
    #[pyo3(signature = (key, batch, base = None), text_signature = "($self, key, batch, base=None)")]
    fn session(
        &mut self,
        key: &Bound<'_, PyAny>,
        batch: &Bound<'_, PyAny>,
        base: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<f64> {
        let py = batch.py();
        let key = convert::text("key", key)?;
        let logged = any_batch(batch, None, None)?;
        let base = match base.filter(|b| !b.is_none()) {
            Some(base) => base.clone(),
            None => py.import("pgella.learners")?.getattr("Enac")?.call0()?,
        };
        let learner = base_learner(&base, logged.batch_len(), logged.horizon())?;
        let rust_batch = logged.batch(learner.gamma)?;
        let report =
            self.inner.session_from_batch(&key, &rust_batch, &logged.policy, &learner).map_err(error)?;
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
        self.known(&key).map(|t| t.coefficients.clone().into_pyarray(py))
    }

    /// A task's `α(t)` from its last session; `KeyError` for a task never seen.
    fn alpha<'py>(&self, py: Python<'py>, key: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let key = convert::text("key", key)?;
        self.known(&key).map(|t| t.alpha.clone().into_pyarray(py))
    }

    /// A task's `Γ(t)` (`d × d`) from its last session; `KeyError` for a task never seen.
    fn hessian<'py>(&self, py: Python<'py>, key: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let key = convert::text("key", key)?;
        let d = self.inner.dim();
        let h = &self.known(&key)?.hessian;
        PyArray2::from_vec2(
            py,
            &(0..d).map(|i| (0..d).map(|j| h[i + j * d]).collect()).collect::<Vec<Vec<f64>>>(),
        )
        .map_err(error)
    }

    /// The sessions a task has had (0 for a task never seen).
    fn sessions(&self, key: &Bound<'_, PyAny>) -> PyResult<u64> {
        Ok(self.inner.task(&convert::text("key", key)?).map_or(0, |t| t.sessions))
    }

    /// The parameters task `key`'s next session samples with: `α(t)` on a revisit; on a first
    /// visit random ones (`first_visit={"random": …}`, the default) or `initial`.
    #[pyo3(signature = (key, initial = None), text_signature = "($self, key, initial=None)")]
    fn sampling_parameters<'py>(
        &self,
        py: Python<'py>,
        key: &Bound<'py, PyAny>,
        initial: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let key = convert::text("key", key)?;
        let initial = convert::or(initial, None, |v| convert::vector("initial", v).map(Some))?;
        Ok(self.inner.sampling_parameters(&key, initial.as_deref()).map_err(error)?.into_pyarray(py))
    }

    /// The configuration, as the Rust crate serializes it (a dict).
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let text = serde_json::to_string(self.inner.config().get()).map_err(error)?;
        py.import("json")?.call_method1("loads", (text,))
    }

    /// The checkpoint's bytes (what `save` writes; `Learner.from_bytes` reads them).
    fn checkpoint_bytes<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &self.inner.to_checkpoint_bytes())
    }

    /// The learner checkpoint bytes hold.
    #[staticmethod]
    fn from_bytes(data: &Bound<'_, PyAny>) -> PyResult<Self> {
        let bytes: Vec<u8> = data.extract().map_err(|_| error("`data` must be bytes (a checkpoint's)"))?;
        Ok(Self { inner: pgella::Learner::from_checkpoint_bytes(&bytes).map_err(error)? })
    }

    /// Pickling and `copy.deepcopy` go through the checkpoint (its CRC-32 checked on the way
    /// back).
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyBytes>,))> {
        let py = slf.py();
        let from_bytes = slf.get_type().getattr("from_bytes")?;
        let bytes = slf.borrow_mut().checkpoint_bytes(py);
        Ok((from_bytes, (bytes,)))
    }

    fn __repr__(&self) -> String {
        let c = self.inner.config().get();
        format!(
            "Learner(d={}, k={}, mu={:?}, lam={:?}, tasks={}, sessions={})",
            self.inner.dim(),
            c.k,
            c.mu,
            c.lambda,
            self.inner.task_count(),
            self.inner.sessions()
        )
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

impl Learner {
    fn known(&self, key: &str) -> PyResult<&pgella::TaskState> {
        self.inner
            .task(key)
            .ok_or_else(|| pyo3::exceptions::PyKeyError::new_err(format!("task `{key}` was never observed")))
    }
}
