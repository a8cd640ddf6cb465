"""The Python side's argument checks: each names its argument in a ``PgellaError``."""

import numbers

import numpy as np

from ._core import PgellaError


def fail(message: str) -> PgellaError:
    return PgellaError(message)


def array(name: str, value, ndim: int) -> np.ndarray:
    """``value`` read as ``numpy.asarray(value, float64)`` with ``ndim`` dimensions, finite."""
    try:
        out = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise fail(f"`{name}` cannot be read as an array of numbers ({value!r}): {e}") from None
    if out.ndim != ndim:
        raise fail(f"`{name}` must be {ndim}-D, got an array of shape {out.shape}")
    if not np.all(np.isfinite(out)):
        raise fail(f"`{name}` has a non-finite entry")
    return out


def count(name: str, value, least: int = 0) -> int:
    """A non-negative integer (Python's or NumPy's; not a bool or a float), at least ``least``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise fail(f"`{name}` must be an integer, got {value!r}")
    if value < least:
        raise fail(f"`{name}` must be at least {least}, got {value!r}")
    return int(value)


def real(name: str, value) -> float:
    """A finite number (not a bool)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real) or not np.isfinite(value):
        raise fail(f"`{name}` must be a finite number, got {value!r}")
    return float(value)


def positive(name: str, value) -> float:
    v = real(name, value)
    if v <= 0:
        raise fail(f"`{name}` must be positive, got {value!r}")
    return v


def discount(name: str, value) -> float:
    v = real(name, value)
    if not 0 < v <= 1:
        raise fail(f"`{name}` = {value!r}: a discount must lie in (0, 1]")
    return v
