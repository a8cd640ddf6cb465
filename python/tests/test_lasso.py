"""The lasso from Python, against a closed form and (if installed) scikit-learn."""

import numpy as np
import pytest

import pgella


def test_an_orthogonal_design_is_a_soft_threshold():
    n = 8
    x = np.sqrt(n) * np.eye(n)[:, :3]
    y = np.array([3.0, -0.5, 1.0, 0, 0, 0, 0, 0])
    mu = 0.2
    w = pgella.lasso_design(x, y, mu)
    z = x.T @ y / n
    expected = np.sign(z) * np.maximum(np.abs(z) - mu, 0.0)
    np.testing.assert_allclose(w, expected, atol=1e-12)


def test_the_gram_form_agrees_with_the_design_form():
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(30, 5)), rng.normal(size=30)
    mu = 0.05
    w = pgella.lasso_design(x, y, mu)
    n = len(y)
    # The Gram form has no ½: wᵀQw − 2cᵀw + ‖y‖² + μ‖w‖₁, so the design form's μ is 2μ here.
    v = pgella.lasso_gram(x.T @ x / n, x.T @ y / n, 2 * mu, y_sq=y @ y / n)
    np.testing.assert_allclose(v, w, atol=1e-9)


def test_against_scikit_learn():
    linear_model = pytest.importorskip("sklearn.linear_model")
    rng = np.random.default_rng(2)
    x, y = rng.normal(size=(40, 6)), rng.normal(size=40)
    ours = pgella.lasso_design(x, y, 0.1)
    theirs = linear_model.Lasso(alpha=0.1, fit_intercept=False, tol=1e-12, max_iter=100_000).fit(x, y).coef_
    np.testing.assert_allclose(ours, theirs, atol=1e-8)


def test_bad_input_is_refused():
    with pytest.raises(pgella.PgellaError):
        pgella.lasso_design(np.ones((3, 2)), np.ones(4), 0.1)
    with pytest.raises(pgella.PgellaError):
        pgella.lasso_gram(np.eye(2), np.ones(2), -1.0, y_sq=1.0)
    # Q's shape must match c's length, not only its element count.
    with pytest.raises(pgella.PgellaError, match="`q` is 2×8"):
        pgella.lasso_gram(np.ones((2, 8)), np.ones(4), 0.1, y_sq=1.0)
    with pytest.raises(pgella.PgellaError, match="`q` is 4×1"):
        pgella.lasso_gram(np.ones((4, 1)), np.ones(2), 0.1, y_sq=1.0)
    # y_sq has no silently wrong default.
    with pytest.raises(TypeError):
        pgella.lasso_gram(np.eye(2), np.ones(2), 0.1)
