//! Linearization about an equilibrium and the discrete-time LQR.

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};

use crate::system::System;

/// What can go wrong computing an LQR gain.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LqrError {
    /// The Riccati iteration did not settle (the pair `(A, B)` may not be stabilizable).
    #[error(
        "the Riccati iteration did not converge in {iterations} iterations (last relative change {change:e})"
    )]
    NotConverged {
        /// Iterations performed.
        iterations: usize,
        /// Relative change of `P` in the last iteration.
        change: f64,
    },
    /// `R + BᵀPB` is not positive definite (`R` must be).
    #[error("R + BᵀPB is not positive definite")]
    NotPositiveDefinite,
    /// The converged `P` does not satisfy the Riccati equation.
    #[error("the Riccati residual {residual:e} exceeds the tolerance")]
    Residual {
        /// `‖AᵀPA − P − AᵀPB(R + BᵀPB)⁻¹BᵀPA + Q‖ / ‖P‖`, max norms.
        residual: f64,
    },
    /// The closed loop `A − BK` is not stable.
    #[error("the closed loop has spectral radius {spectral_radius} ≥ 1")]
    Unstable {
        /// Largest eigenvalue modulus of `A − BK`.
        spectral_radius: f64,
    },
    /// The eigenvalue solver failed on the closed loop.
    #[error("the eigenvalues of the closed loop could not be computed")]
    EigenFailed,
}

/// A discrete-time LQR solution for `x⁺ = Ax + Bu`, cost `Σ xᵀQx + uᵀRu`.
#[derive(Debug, Clone)]
pub struct Lqr {
    /// The gain `K` of the control law `u = −Kx` (`m × n`).
    pub gain: Mat<f64>,
    /// The solution `P` of the discrete algebraic Riccati equation.
    pub cost: Mat<f64>,
    /// Largest eigenvalue modulus of the closed loop `A − BK` (below 1).
    pub spectral_radius: f64,
    /// Relative residual of the Riccati equation at `P`.
    pub residual: f64,
}

/// Jacobians `(∂f/∂x, ∂f/∂u)` of a system at `(x₀, u₀)` by central differences with step `h`.
///
/// # Errors
/// [`Error::InvalidParameter`](crate::Error) for an `h` that is not finite and positive;
/// [`Error::NonFinite`](crate::Error) when a Jacobian entry is not finite (a non-finite
/// point, or a derivative that is).
pub fn linearize<S: System + ?Sized>(
    system: &S,
    x0: &[f64],
    u0: &[f64],
    h: f64,
) -> crate::Result<(Mat<f64>, Mat<f64>)> {
    crate::error::parameter("h", h, crate::error::Sign::Positive)?;
    let (n, m) = (system.state_dim(), system.action_dim());
    let mut a = Mat::zeros(n, n);
    let mut b = Mat::zeros(n, m);
    let (mut fp, mut fm) = (vec![0.0; n], vec![0.0; n]);
    let mut x = x0.to_vec();
    let mut u = u0.to_vec();
    for j in 0..n {
        x[j] = x0[j] + h;
        system.derivative(&x, u0, &mut fp);
        x[j] = x0[j] - h;
        system.derivative(&x, u0, &mut fm);
        x[j] = x0[j];
        for i in 0..n {
            a[(i, j)] = (fp[i] - fm[i]) / (2.0 * h);
        }
    }
    for j in 0..m {
        u[j] = u0[j] + h;
        system.derivative(x0, &u, &mut fp);
        u[j] = u0[j] - h;
        system.derivative(x0, &u, &mut fm);
        u[j] = u0[j];
        for i in 0..n {
            b[(i, j)] = (fp[i] - fm[i]) / (2.0 * h);
        }
    }
    crate::error::finite_matrix("∂f/∂x", &a)?;
    crate::error::finite_matrix("∂f/∂u", &b)?;
    Ok((a, b))
}

fn max_abs(m: &Mat<f64>) -> f64 {
    m.norm_max()
}

/// Solves the discrete algebraic Riccati equation by iterating the Riccati difference equation
/// from `P = Q` to a fixed point, checks the residual, and returns the LQR gain with its
/// closed-loop spectral radius.
///
/// # Errors
/// [`LqrError`] if the iteration does not converge, the residual is above `1e-8`, or the closed
/// loop is not stable.
pub fn dlqr(a: &Mat<f64>, b: &Mat<f64>, q: &Mat<f64>, r: &Mat<f64>) -> Result<Lqr, LqrError> {
    const MAX_ITERATIONS: usize = 200_000;
    let riccati_step = |p: &Mat<f64>| -> Result<(Mat<f64>, Mat<f64>), LqrError> {
        let bt_p = b.transpose() * p;
        let s = r + &bt_p * b;
        let gain = s.llt(Side::Lower).map_err(|_| LqrError::NotPositiveDefinite)?.solve(&bt_p * a);
        let next = q + a.transpose() * p * a - a.transpose() * p * b * &gain;
        Ok((Mat::from_fn(next.nrows(), next.ncols(), |i, j| 0.5 * (next[(i, j)] + next[(j, i)])), gain))
    };
    let mut p = q.clone();
    let mut change = f64::INFINITY;
    let mut converged = false;
    let mut iterations = 0;
    while iterations < MAX_ITERATIONS {
        let (next, _) = riccati_step(&p)?;
        change = max_abs(&(&next - &p)) / max_abs(&next).max(f64::MIN_POSITIVE);
        p = next;
        iterations += 1;
        if change <= 1e-13 {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(LqrError::NotConverged { iterations, change });
    }
    let (next, gain) = riccati_step(&p)?;
    let residual = max_abs(&(&next - &p)) / max_abs(&p).max(f64::MIN_POSITIVE);
    if residual > 1e-8 {
        return Err(LqrError::Residual { residual });
    }
    let closed = a - b * &gain;
    let spectral_radius =
        closed.eigenvalues().map_err(|_| LqrError::EigenFailed)?.iter().map(|z| z.norm()).fold(0.0, f64::max);
    if spectral_radius >= 1.0 {
        return Err(LqrError::Unstable { spectral_radius });
    }
    Ok(Lqr { gain, cost: p, spectral_radius, residual })
}
