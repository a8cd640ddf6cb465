//! The pieces of a trajectory sampled outside Rust (`pgella.collect` on any gymnasium
//! environment) that must carry the same bits as a rollout's: the trajectory's seed, its
//! ChaCha8 stream of standard normals, and the action `a = Θᵀφ + σ ε`.

use numpy::{IntoPyArray, PyArray1};
use policy_gradient::Stream;
use pyo3::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::{convert, error};

/// The seed of trajectory `index` of the stream `(seed, task, iteration)`: the seed a rollout
/// gives that trajectory's generator.
#[pyfunction]
pub fn trajectory_seed(
    seed: &Bound<'_, PyAny>,
    task: &Bound<'_, PyAny>,
    iteration: &Bound<'_, PyAny>,
    index: &Bound<'_, PyAny>,
) -> PyResult<u64> {
    let stream = Stream {
        seed: convert::seed("seed", seed)?,
        task: convert::seed("task", task)?,
        iteration: convert::seed("iteration", iteration)?,
    };
    Ok(stream.trajectory_seed(convert::seed("index", index)?))
}

/// Standard normals from a ChaCha8 stream seeded by `seed` (the workspace's generator and
/// ziggurat), after `skip` draws discarded.
#[pyclass(module = "pgella._core")]
pub struct Normals {
    rng: ChaCha8Rng,
    seed: u64,
    drawn: u64,
}

#[pymethods]
impl Normals {
    #[new]
    #[pyo3(signature = (seed, skip = None), text_signature = "(seed, skip=0)")]
    fn new(seed: &Bound<'_, PyAny>, skip: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let seed = convert::seed("seed", seed)?;
        let skip = convert::or(skip, 0, |v| convert::count("skip", v))?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for _ in 0..skip {
            let _: f64 = StandardNormal.sample(&mut rng);
        }
        Ok(Self { rng, seed, drawn: skip as u64 })
    }

    /// The next `count` standard normals.
    fn draw<'py>(
        &mut self,
        py: Python<'py>,
        count: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let count = convert::count("count", count)?;
        self.drawn += count as u64;
        Ok((0..count).map(|_| StandardNormal.sample(&mut self.rng)).collect::<Vec<f64>>().into_pyarray(py))
    }

    fn __repr__(&self) -> String {
        format!("Normals(seed={}, drawn={})", self.seed, self.drawn)
    }
}

/// `Θ` (column-major `theta`, `m` columns) read against `phi`: `(theta, m)` checked.
fn columns(theta: &[f64], m: usize, phi: &[f64]) -> PyResult<usize> {
    let n = phi.len();
    if m == 0 || n == 0 || theta.len() != n * m {
        return Err(error(format!(
            "`theta` has {} entries; with {n} features and {m} actions it must have {}",
            theta.len(),
            n * m
        )));
    }
    Ok(n)
}

/// The mean action `μ_j = θ_jᵀφ` (`theta` column-major with `m` columns), summed as a
/// rollout sums it.
#[pyfunction]
pub fn policy_mean<'py>(
    py: Python<'py>,
    theta: &Bound<'py, PyAny>,
    m: &Bound<'py, PyAny>,
    phi: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let theta = convert::vector("theta", theta)?;
    let m = convert::count("m", m)?;
    let phi = convert::vector("phi", phi)?;
    let n = columns(&theta, m, &phi)?;
    Ok((0..m)
        .map(|j| dynamics::lanes::dot(&theta[j * n..(j + 1) * n], &phi))
        .collect::<Vec<f64>>()
        .into_pyarray(py))
}

/// The sampled action `a_j = θ_jᵀφ + σ_j ε_j`, as a rollout forms it.
#[pyfunction]
pub fn policy_action<'py>(
    py: Python<'py>,
    theta: &Bound<'py, PyAny>,
    sigma: &Bound<'py, PyAny>,
    phi: &Bound<'py, PyAny>,
    eps: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let theta = convert::vector("theta", theta)?;
    let sigma = convert::vector("sigma", sigma)?;
    let phi = convert::vector("phi", phi)?;
    let eps = convert::vector("eps", eps)?;
    let n = columns(&theta, sigma.len(), &phi)?;
    if eps.len() != sigma.len() {
        return Err(error(format!("`eps` has {} entries; `sigma` has {}", eps.len(), sigma.len())));
    }
    Ok((0..sigma.len())
        .map(|j| {
            let mean: f64 = dynamics::lanes::dot(&theta[j * n..(j + 1) * n], &phi);
            mean + sigma[j] * eps[j]
        })
        .collect::<Vec<f64>>()
        .into_pyarray(py))
}
