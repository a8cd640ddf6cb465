//! Solver options and the solution with its optimality certificate.

use crate::error::{Error, Result};

/// Options shared by both forms.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct Options {
    /// Stop when the duality gap is at most `tolerance · ‖y‖²` (the objective's value at
    /// zero), as scikit-learn does. The Gram form adds the bound on the gap's own rounding
    /// error (Higham's `γ_n` times the magnitudes summed, which matters only when a nearly
    /// singular `Q` makes the coefficients large): a gap below it cannot be computed. With a zero penalty there is no useful gap, and the
    /// KKT violation is held to `tolerance · max(‖y‖, 1)` instead.
    pub tolerance: f64,
    /// Maximum number of full coordinate sweeps.
    pub max_iterations: usize,
}

impl Default for Options {
    /// A relative gap of `1e-12` within 10 000 sweeps.
    fn default() -> Self {
        Self { tolerance: 1e-12, max_iterations: 10_000 }
    }
}

impl Options {
    /// Options with the given tolerance and sweep limit (checked when a solver uses them).
    pub fn new(tolerance: f64, max_iterations: usize) -> Self {
        Self { tolerance, max_iterations }
    }
}

/// Whether the solver met its tolerance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// The certificate met the tolerance.
    Converged,
    /// The iteration limit was reached first; the coefficients are the last iterate.
    MaxIterations,
}

/// A Lasso solution with its certificate.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// The coefficients.
    pub coefficients: Vec<f64>,
    /// The objective at `coefficients` (including the constant term, so it is `≥ 0`).
    pub objective: f64,
    /// Duality gap at `coefficients`, on the scale of the objective: an upper bound on
    /// `objective − optimum`. `None` when the penalty is zero (no gap certificate exists).
    pub duality_gap: Option<f64>,
    /// Largest violation of the optimality (KKT) conditions over the coordinates, on the
    /// scale of the objective's gradient.
    pub kkt_violation: f64,
    /// Coordinate sweeps performed.
    pub iterations: usize,
    /// Whether the tolerance was met.
    pub status: Status,
}

impl Solution {
    /// Whether the tolerance was met.
    pub fn converged(&self) -> bool {
        self.status == Status::Converged
    }

    /// The solution if it converged, [`Error::NotConverged`] otherwise.
    ///
    /// # Errors
    /// [`Error::NotConverged`] with the gap reached.
    pub fn into_converged(self, options: &Options) -> Result<Self> {
        match self.status {
            Status::Converged => Ok(self),
            Status::MaxIterations => Err(Error::NotConverged {
                iterations: self.iterations,
                gap: self.duality_gap.unwrap_or(self.kkt_violation),
                tolerance: options.tolerance,
            }),
        }
    }
}

/// `sign(x) · max(|x| − t, 0)`.
pub(crate) fn soft_threshold(x: f64, t: f64) -> f64 {
    if x > t {
        x - t
    } else if x < -t {
        x + t
    } else {
        0.0
    }
}

/// How far coordinate `j` is from optimality for `f(w) + a·|w_j|`, given `∂f/∂w_j = grad`:
/// `|grad + a·sign(w_j)|` on the support, `max(|grad| − a, 0)` off it.
pub(crate) fn kkt_violation(grad: f64, coefficient: f64, a: f64) -> f64 {
    if coefficient == 0.0 { (grad.abs() - a).max(0.0) } else { (grad + a * coefficient.signum()).abs() }
}

/// The duality gap of `½‖y − Xw‖² + a‖w‖₁ + (b/2)‖w‖²` at `w` (scikit-learn's
/// `enet_coordinate_descent` certificate), from `Xᵀr − b·w`, `‖r‖²` and `rᵀy` where
/// `r = y − Xw`. The dual point is the residual scaled into the dual feasible set.
pub(crate) fn elastic_net_gap(
    xt_r_minus_bw: &[f64],
    r_norm2: f64,
    r_dot_y: f64,
    w: &[f64],
    a: f64,
    b: f64,
) -> f64 {
    let dual_norm = xt_r_minus_bw.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let w_norm2: f64 = w.iter().map(|v| v * v).sum();
    let l1: f64 = w.iter().map(|v| v.abs()).sum();
    let (scale, mut gap) = if dual_norm > a {
        let scale = a / dual_norm;
        (scale, 0.5 * (r_norm2 + r_norm2 * scale * scale))
    } else {
        (1.0, r_norm2)
    };
    gap += a * l1 - scale * r_dot_y + 0.5 * b * (1.0 + scale * scale) * w_norm2;
    gap
}
