"""Reference solutions for the lasso crate's tests, from scikit-learn.

Writes crates/lasso/tests/data/sklearn_reference.json: random problems (seeded) with the
coefficients of sklearn.linear_model.Lasso / ElasticNet (fit_intercept=False, tol=1e-14,
max_iter=10**6). Regenerate with `python3 tools/lasso_reference.py` (needs scikit-learn).
"""

import json
import pathlib

import numpy as np
import sklearn
from sklearn.linear_model import ElasticNet

rng = np.random.default_rng(20140621)
cases = []
for case in range(40):
    n = int(rng.integers(5, 60))
    p = int(rng.integers(1, 25))
    x = rng.normal(size=(n, p))
    if case % 7 == 3:
        x[:, 0] = 0.0  # a zero column
    if case % 5 == 1 and p > 1:
        x[:, 1] = x[:, 0] + 1e-3 * rng.normal(size=n)  # correlated features
    w_true = rng.normal(size=p) * (rng.random(p) < 0.4)
    y = x @ w_true + 0.3 * rng.normal(size=n)
    alpha_max = np.max(np.abs(x.T @ y)) / n
    l1_ratio = 1.0 if case % 3 else float(rng.uniform(0.2, 0.9))
    alpha = float(alpha_max / l1_ratio * 10 ** rng.uniform(-3, -0.05))
    model = ElasticNet(alpha=alpha, l1_ratio=l1_ratio, fit_intercept=False, tol=1e-14, max_iter=10**6)
    model.fit(x, y)
    cases.append(
        {
            "n_samples": n,
            "n_features": p,
            "x_column_major": x.flatten(order="F").tolist(),
            "y": y.tolist(),
            "alpha": alpha,
            "l1_ratio": l1_ratio,
            "coef": model.coef_.tolist(),
        }
    )

out = pathlib.Path(__file__).resolve().parent.parent / "crates/lasso/tests/data/sklearn_reference.json"
out.write_text(json.dumps({"sklearn_version": sklearn.__version__, "cases": cases}))
print(f"wrote {len(cases)} cases to {out}")
