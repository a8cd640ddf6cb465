//! Lasso and elastic net on a design matrix, with scikit-learn's objective:
//!
//! ```text
//! (1/(2n)) ‖y − Xw‖² + α·ρ‖w‖₁ + ½·α·(1 − ρ)‖w‖²
//! ```
//!
//! for `n` samples, penalty `α ≥ 0` and mixing `ρ = l1_ratio ∈ (0, 1]` (`ρ = 1` is the Lasso).
//! There is no intercept (scikit-learn's `fit_intercept=False`): center `X` and `y` first if
//! you want one. Results compare one to one with `sklearn.linear_model.Lasso`/`ElasticNet`.
//!
//! Cyclic coordinate descent with the residual `r = y − Xw` kept up to date (`O(n)` per
//! changed coordinate), stopping on scikit-learn's duality gap.

use crate::error::{Error, Result, check_finite, check_len, check_penalty};
use crate::solution::{Options, Solution, Status, elastic_net_gap, kkt_violation, soft_threshold};

/// A validated design-matrix problem. `X` is `n × p`, column-major.
///
/// ```
/// use lasso::{ElasticNet, Options};
///
/// // Two samples, two orthogonal features.
/// let x = [1.0, 1.0, 1.0, -1.0]; // columns (1, 1) and (1, −1)
/// let y = [3.0, 1.0];
/// let lasso = ElasticNet::lasso(&x, 2, 2, &y, 0.5).unwrap();
/// let solution = lasso.solve(&Options::default()).unwrap();
/// // Each coefficient is soft(Xⱼᵀy/n, α) / (‖Xⱼ‖²/n): soft(2, 0.5) = 1.5 and soft(1, 0.5) = 0.5.
/// assert!((solution.coefficients[0] - 1.5).abs() < 1e-12);
/// assert!((solution.coefficients[1] - 0.5).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy)]
pub struct ElasticNet<'a> {
    x: &'a [f64],
    y: &'a [f64],
    n: usize,
    p: usize,
    alpha: f64,
    l1_ratio: f64,
}

impl<'a> ElasticNet<'a> {
    /// The elastic net with penalty `alpha` and mixing `l1_ratio ∈ (0, 1]`.
    ///
    /// # Errors
    /// [`Error::NoSamples`], [`Error::DimensionMismatch`], [`Error::NonFinite`],
    /// [`Error::InvalidPenalty`], [`Error::InvalidL1Ratio`].
    pub fn new(
        x: &'a [f64],
        n_samples: usize,
        n_features: usize,
        y: &'a [f64],
        alpha: f64,
        l1_ratio: f64,
    ) -> Result<Self> {
        if n_samples == 0 {
            return Err(Error::NoSamples);
        }
        check_len("x", x.len(), n_samples * n_features)?;
        check_len("y", y.len(), n_samples)?;
        check_finite("x", x)?;
        check_finite("y", y)?;
        check_penalty("alpha", alpha)?;
        if !(l1_ratio > 0.0 && l1_ratio <= 1.0) {
            return Err(Error::InvalidL1Ratio { value: l1_ratio });
        }
        Ok(Self { x, y, n: n_samples, p: n_features, alpha, l1_ratio })
    }

    /// The Lasso (`l1_ratio = 1`) with penalty `alpha`.
    ///
    /// # Errors
    /// As [`ElasticNet::new`].
    pub fn lasso(
        x: &'a [f64],
        n_samples: usize,
        n_features: usize,
        y: &'a [f64],
        alpha: f64,
    ) -> Result<Self> {
        Self::new(x, n_samples, n_features, y, alpha, 1.0)
    }

    /// The same problem with another `alpha`.
    ///
    /// # Errors
    /// As [`ElasticNet::new`].
    pub fn with_alpha(&self, alpha: f64) -> Result<Self> {
        Self::new(self.x, self.n, self.p, self.y, alpha, self.l1_ratio)
    }

    /// `α_max = ‖Xᵀy‖∞ / (n·ρ)`: for every `α ≥ α_max` the solution is exactly zero.
    pub fn critical_penalty(&self) -> f64 {
        let xty = (0..self.p).map(|j| dot(self.column(j), self.y).abs()).fold(0.0f64, f64::max);
        xty / (self.n as f64 * self.l1_ratio)
    }

    /// Solves from `w = 0`.
    ///
    /// # Errors
    /// Hitting the iteration limit is not an error: see [`Solution::status`].
    pub fn solve(&self, options: &Options) -> Result<Solution> {
        self.run(vec![0.0; self.p], options)
    }

    /// Solves from the warm start `w₀`.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] / [`Error::NonFinite`] for a bad warm start.
    pub fn solve_warm(&self, warm_start: &[f64], options: &Options) -> Result<Solution> {
        check_len("warm_start", warm_start.len(), self.p)?;
        check_finite("warm_start", warm_start)?;
        self.run(warm_start.to_vec(), options)
    }

    /// Solutions along `alphas` in the order given (decreasing is the efficient order), each
    /// warm-started from the previous one, as scikit-learn's `lasso_path`.
    ///
    /// # Errors
    /// As [`ElasticNet::solve`], and [`Error::InvalidPenalty`] for a bad `alpha`.
    pub fn path(&self, alphas: &[f64], options: &Options) -> Result<Vec<Solution>> {
        let mut warm = vec![0.0; self.p];
        let mut solutions = Vec::with_capacity(alphas.len());
        for &alpha in alphas {
            let solution = self.with_alpha(alpha)?.solve_warm(&warm, options)?;
            warm.clone_from(&solution.coefficients);
            solutions.push(solution);
        }
        Ok(solutions)
    }

    fn column(&self, j: usize) -> &[f64] {
        &self.x[j * self.n..(j + 1) * self.n]
    }

    fn run(&self, mut w: Vec<f64>, options: &Options) -> Result<Solution> {
        let (n, p) = (self.n, self.p);
        let nf = n as f64;
        // The n-scaled objective ½‖r‖² + a‖w‖₁ + (b/2)‖w‖², as in scikit-learn.
        let a = self.alpha * self.l1_ratio * nf;
        let b = self.alpha * (1.0 - self.l1_ratio) * nf;
        let norms: Vec<f64> = (0..p).map(|j| dot(self.column(j), self.column(j))).collect();
        let mut r = self.y.to_vec();
        for (j, &wj) in w.iter().enumerate() {
            if wj != 0.0 {
                for (ri, xij) in r.iter_mut().zip(self.column(j)) {
                    *ri -= wj * xij;
                }
            }
        }
        let y_norm2 = dot(self.y, self.y);
        let mut iterations = 0;
        loop {
            let xt_r: Vec<f64> = (0..p).map(|j| dot(self.column(j), &r) - b * w[j]).collect();
            let r_norm2 = dot(&r, &r);
            let l1: f64 = w.iter().map(|v| v.abs()).sum();
            let w_norm2 = dot(&w, &w);
            let objective = (0.5 * r_norm2 + a * l1 + 0.5 * b * w_norm2) / nf;
            let kkt = w
                .iter()
                .zip(&xt_r)
                .map(|(&wj, &g)| {
                    // Gradient of the smooth part is −(Xᵀr − b·w); scaled by 1/n.
                    let grad = -g;
                    kkt_violation(grad, wj, a) / nf
                })
                .fold(0.0f64, f64::max);
            let gap = if a > 0.0 || b > 0.0 {
                let gap = elastic_net_gap(&xt_r, r_norm2, dot(&r, self.y), &w, a, b);
                if gap < -1e-9 * y_norm2.max(1.0) {
                    return Err(Error::NegativeGap { gap: gap / nf });
                }
                Some(gap.max(0.0))
            } else {
                None
            };
            let met = match gap {
                Some(gap) => gap <= options.tolerance * y_norm2.max(f64::MIN_POSITIVE),
                None => kkt <= options.tolerance * y_norm2.sqrt().max(1.0),
            };
            if met || iterations >= options.max_iterations {
                let status = if met { Status::Converged } else { Status::MaxIterations };
                return Ok(Solution {
                    coefficients: w,
                    objective,
                    duality_gap: gap.map(|g| g / nf),
                    kkt_violation: kkt,
                    iterations,
                    status,
                });
            }
            iterations += 1;
            for j in 0..p {
                if norms[j] == 0.0 {
                    // A zero column: its coefficient is zero (the ridge term alone pulls it there).
                    w[j] = 0.0;
                    continue;
                }
                let old = w[j];
                let column = self.column(j);
                let rho = dot(column, &r) + norms[j] * old;
                let new = soft_threshold(rho, a) / (norms[j] + b);
                if new != old {
                    let delta = new - old;
                    for (ri, xij) in r.iter_mut().zip(column) {
                        *ri -= delta * xij;
                    }
                    w[j] = new;
                }
            }
        }
    }
}

/// `count` penalties from `max` down to `max · ratio`, evenly spaced on a log scale (the grid of
/// scikit-learn's `lasso_path` with `eps = ratio`).
///
/// # Panics
/// If `count < 2` or `ratio` is not in `(0, 1)`.
#[track_caller]
pub fn geometric_penalties(max: f64, ratio: f64, count: usize) -> Vec<f64> {
    assert!(count >= 2 && ratio > 0.0 && ratio < 1.0, "need count ≥ 2 and ratio in (0, 1)");
    (0..count).map(|i| max * ratio.powf(i as f64 / (count - 1) as f64)).collect()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
