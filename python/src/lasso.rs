//! The lasso, in design and in Gram form.

use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;

use crate::{convert, error};

/// The lasso `min ½‖y − Xw‖² / n + μ‖w‖₁` (scikit-learn's `Lasso(alpha=μ)`) by coordinate
/// descent: the coefficients.
#[pyfunction]
#[pyo3(signature = (x, y, mu, tolerance = None, max_iterations = None), text_signature = "(x, y, mu, tolerance=1e-12, max_iterations=10000)")]
pub fn lasso_design<'py>(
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
pub fn lasso_gram<'py>(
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
