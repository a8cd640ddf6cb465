//! Every Python argument's conversion, in one place: each function takes the argument's name
//! and its value as Python passed it, and returns the Rust value or a `PgellaError` that names
//! the argument, says what it must be and shows what it got. Arrays are read as NumPy reads
//! them (`numpy.asarray(value, dtype=float64)`), so lists, integer and float32 arrays are
//! accepted; counts and seeds are integers (Python's or NumPy's, not bools or floats).

use numpy::{PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyString};

use crate::error;

/// `repr(value)`, cut to 80 characters, for messages.
fn shown(value: &Bound<'_, PyAny>) -> String {
    let text = value.repr().map_or_else(|_| "?".to_string(), |r| r.to_string());
    if text.chars().count() > 80 { format!("{}…", text.chars().take(79).collect::<String>()) } else { text }
}

/// A Python integer (or NumPy integer), as an arbitrary-size Python int; bools and floats are
/// refused.
fn integer<'py>(name: &str, value: &Bound<'py, PyAny>, what: &str) -> PyResult<Bound<'py, PyAny>> {
    if value.is_instance_of::<PyBool>() || value.is_instance_of::<PyFloat>() || !value.hasattr("__index__")? {
        return Err(error(format!("`{name}` must be {what}, got {}", shown(value))));
    }
    let index = value.call_method0("__index__")?;
    if index.lt(0)? {
        return Err(error(format!("`{name}` must be {what}, got {}", shown(value))));
    }
    Ok(index)
}

/// Item `name` of the arguments a Python wrapper gathered into `arguments` (a dict): its value,
/// or `None` where it is missing or `None`.
pub fn item<'py>(arguments: &Bound<'py, PyDict>, name: &str) -> PyResult<Option<Bound<'py, PyAny>>> {
    Ok(arguments.get_item(name)?.filter(|v| !v.is_none()))
}

/// A required item of `arguments`: its value, or an error naming it.
pub fn required<'py>(arguments: &Bound<'py, PyDict>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    item(arguments, name)?.ok_or_else(|| error(format!("`{name}` is required")))
}

/// An optional argument: `default` where it was not given (or given as `None`), else `convert`ed.
pub fn or<T>(
    value: Option<&Bound<'_, PyAny>>,
    default: T,
    convert: impl FnOnce(&Bound<'_, PyAny>) -> PyResult<T>,
) -> PyResult<T> {
    match value {
        Some(v) if !v.is_none() => convert(v),
        _ => Ok(default),
    }
}

/// A count or size: an integer in `[0, 2⁶⁴)` that fits `usize`.
pub fn count(name: &str, value: &Bound<'_, PyAny>) -> PyResult<usize> {
    let index = integer(name, value, "a non-negative integer")?;
    index
        .extract::<u64>()
        .ok()
        .and_then(|v| usize::try_from(v).ok())
        .ok_or_else(|| error(format!("`{name}` = {} is too large (at most {})", shown(value), usize::MAX)))
}

/// A seed or stream index: an integer in `[0, 2⁶⁴)`.
pub fn seed(name: &str, value: &Bound<'_, PyAny>) -> PyResult<u64> {
    let index = integer(name, value, "a non-negative integer below 2⁶⁴")?;
    index.extract::<u64>().map_err(|_| error(format!("`{name}` = {} is not below 2⁶⁴", shown(value))))
}

/// A finite real number (a Python or NumPy float or integer; not a bool).
pub fn real(name: &str, value: &Bound<'_, PyAny>) -> PyResult<f64> {
    let v = if value.is_instance_of::<PyBool>() { None } else { value.extract::<f64>().ok() };
    match v {
        Some(v) if v.is_finite() => Ok(v),
        _ => Err(error(format!("`{name}` must be a finite number, got {}", shown(value)))),
    }
}

/// A discount: a finite number in `(0, 1]`.
pub fn discount(name: &str, value: &Bound<'_, PyAny>) -> PyResult<f64> {
    let v = real(name, value)?;
    if v > 0.0 && v <= 1.0 {
        Ok(v)
    } else {
        Err(error(format!("`{name}` = {v}: a discount must lie in (0, 1]")))
    }
}

/// A string.
pub fn text(name: &str, value: &Bound<'_, PyAny>) -> PyResult<String> {
    if !value.is_instance_of::<PyString>() {
        return Err(error(format!("`{name}` must be a string, got {}", shown(value))));
    }
    value.extract::<String>()
}

/// `value` as NumPy reads it into float64, with `ndim` dimensions and finite entries.
fn float_array<'py>(name: &str, value: &Bound<'py, PyAny>, ndim: usize) -> PyResult<Bound<'py, PyAny>> {
    let py = value.py();
    let numpy = py.import("numpy")?;
    let kwargs = pyo3::types::PyDict::new(py);
    kwargs.set_item("dtype", numpy.getattr("float64")?)?;
    let array = numpy.call_method("asarray", (value,), Some(&kwargs)).map_err(|e| {
        error(format!("`{name}` cannot be read as an array of numbers ({}): {}", shown(value), e.value(py)))
    })?;
    let dims: usize = array.getattr("ndim")?.extract()?;
    if dims != ndim {
        let shape = array.getattr("shape")?;
        return Err(error(format!(
            "`{name}` must be {ndim}-D, got an array of shape {} ({})",
            shape.repr()?,
            shown(value)
        )));
    }
    let finite: bool = numpy.call_method1("isfinite", (&array,))?.call_method0("all")?.extract()?;
    if !finite {
        return Err(error(format!("`{name}` has a non-finite entry")));
    }
    Ok(array)
}

/// A 1-D array of finite numbers.
pub fn vector(name: &str, value: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    let array = float_array(name, value, 1)?;
    let array: PyReadonlyArray1<'_, f64> = array.extract()?;
    Ok(array.as_array().to_vec())
}

/// A 2-D array of finite numbers: its entries row by row, and its shape.
pub fn row_major(name: &str, value: &Bound<'_, PyAny>) -> PyResult<(Vec<f64>, usize, usize)> {
    let array = float_array(name, value, 2)?;
    let array: PyReadonlyArray2<'_, f64> = array.extract()?;
    let (rows, cols) = (array.shape()[0], array.shape()[1]);
    Ok((array.as_array().iter().copied().collect(), rows, cols))
}

/// A 2-D array of finite numbers, column-major (the workspace's layout), and its shape.
pub fn column_major(name: &str, value: &Bound<'_, PyAny>) -> PyResult<(Vec<f64>, usize, usize)> {
    let (entries, rows, cols) = row_major(name, value)?;
    let mut out = Vec::with_capacity(rows * cols);
    for j in 0..cols {
        for i in 0..rows {
            out.push(entries[i * cols + j]);
        }
    }
    Ok((out, rows, cols))
}

/// The items of a sequence (a list, a tuple, or a NumPy array's first axis).
fn items<'py>(name: &str, value: &Bound<'py, PyAny>) -> PyResult<Vec<Bound<'py, PyAny>>> {
    if value.is_instance_of::<PyString>() || !value.hasattr("__len__")? || !value.hasattr("__getitem__")? {
        return Err(error(format!(
            "`{name}` must be a sequence (one entry per trajectory), got {}",
            shown(value)
        )));
    }
    value.try_iter()?.collect()
}

/// A sequence of 1-D arrays (`name[i]` named in errors).
pub fn vectors(name: &str, value: &Bound<'_, PyAny>) -> PyResult<Vec<Vec<f64>>> {
    items(name, value)?.iter().enumerate().map(|(i, v)| vector(&format!("{name}[{i}]"), v)).collect()
}

/// A sequence of 2-D arrays, each row by row with its shape.
pub fn matrices(name: &str, value: &Bound<'_, PyAny>) -> PyResult<Vec<(Vec<f64>, usize, usize)>> {
    items(name, value)?.iter().enumerate().map(|(i, v)| row_major(&format!("{name}[{i}]"), v)).collect()
}

/// A sequence of flags: bools, NumPy bools, or the integers 0 and 1.
pub fn flags(name: &str, value: &Bound<'_, PyAny>) -> PyResult<Vec<bool>> {
    items(name, value)?
        .iter()
        .enumerate()
        .map(|(i, v)| {
            if let Ok(b) = v.extract::<bool>() {
                return Ok(b);
            }
            match (v.is_instance_of::<PyFloat>(), v.hasattr("__index__")?) {
                (false, true) => match v.call_method0("__index__")?.extract::<i64>() {
                    Ok(0) => Ok(false),
                    Ok(1) => Ok(true),
                    _ => Err(error(format!("`{name}[{i}]` must be a bool (or 0 or 1), got {}", shown(v)))),
                },
                _ => Err(error(format!("`{name}[{i}]` must be a bool (or 0 or 1), got {}", shown(v)))),
            }
        })
        .collect()
}

/// A filesystem path (a string or an `os.PathLike`).
pub fn path(name: &str, value: &Bound<'_, PyAny>) -> PyResult<std::path::PathBuf> {
    let os = value.py().import("os")?;
    let text = os.call_method1("fspath", (value,)).map_err(|_| {
        error(format!("`{name}` must be a path (a string or os.PathLike), got {}", shown(value)))
    })?;
    Ok(std::path::PathBuf::from(
        text.extract::<String>()
            .map_err(|_| error(format!("`{name}` must be a path of text, got {}", shown(value))))?,
    ))
}
