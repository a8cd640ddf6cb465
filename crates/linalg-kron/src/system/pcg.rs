//! Preconditioned conjugate gradients on a block, with its stale factor as preconditioner.

use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_upper_triangular_in_place};
use faer::reborrow::ReborrowMut;
use faer::{Mat, MatMut, MatRef, Par};

use super::block::{Block, apply_operator};
use super::deferred::deferred_norm;

/// Backward-error tolerance of the solve: it stops when
/// `‖b − (A + λT·I)x‖ ≤ SOLVE_TOL · (‖A + λT·I‖_F ‖x‖ + ‖b‖)`.
pub const SOLVE_TOL: f64 = 1e-15;

const MAX_PCG_ITERATIONS: usize = 60;

pub(super) fn precondition(l: MatRef<'_, f64>, mut r: MatMut<'_, f64>) {
    solve_lower_triangular_in_place(l, r.rb_mut(), Par::Seq);
    solve_upper_triangular_in_place(l.transpose(), r.rb_mut(), Par::Seq);
}

fn dot(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    (0..a.nrows()).map(|i| a[(i, 0)] * b[(i, 0)]).sum()
}

/// PCG's starting point computed elsewhere: `x₀ = F⁻¹ b`, `(A + shift·I) x₀` and `‖A‖_F²`.
pub(super) struct Start {
    pub(super) x: Mat<f64>,
    pub(super) ax: Vec<f64>,
    pub(super) a_norm_sq: f64,
}

/// PCG on `(A + shift·I) x = b` preconditioned by the block's factor, started from the
/// preconditioned right-hand side (the direct solve when the factor is current). Returns
/// `(x, iterations, converged)`.
pub(super) fn pcg(block: &Block, shift: f64, start: Option<Start>) -> (Mat<f64>, usize, bool) {
    let l = block.factor.as_ref().expect("a factor exists before PCG").view();
    let b = block.b_eff.as_ref();
    let size = b.nrows();
    let b_norm = b.norm_l2();

    let (mut x, mut r, a_norm_sq) = match start {
        Some(Start { x, ax, a_norm_sq }) => (x, Mat::from_fn(size, 1, |i, _| ax[i]), a_norm_sq),
        None => {
            let mut x = b.to_owned();
            precondition(l, x.as_mut());
            let mut r = Mat::zeros(size, 1);
            let a_norm_sq = apply_operator(&mut r, block, &x, shift);
            (x, r, a_norm_sq)
        }
    };
    for i in 0..size {
        r[(i, 0)] = b[(i, 0)] - r[(i, 0)];
    }
    // ‖A + shift·I‖_F, with `hi` standing for the stored `A` (`lo` is below its last bit),
    // less a bound on the deferred terms: a lower bound on the exact norm, so the tolerance is
    // never looser than with the exact `A`.
    let trace: f64 = (0..size).map(|i| block.a[(i, i)]).sum();
    let stored = (a_norm_sq + 2.0 * shift * trace + shift * shift * size as f64).max(0.0).sqrt();
    let op_norm = (stored - deferred_norm(block)).max(0.0);
    let tolerance = |x: &Mat<f64>| SOLVE_TOL * (op_norm * x.norm_l2() + b_norm);

    // Steps taken since `r` was last computed as `b − (A + shift·I)x`.
    let mut steps_since_true = 0;
    let mut z = Mat::zeros(size, 1);
    let mut p = Mat::zeros(size, 1);
    let mut q = Mat::zeros(size, 1);
    let mut rz = 0.0;
    let mut restart = true;
    for iteration in 0..=MAX_PCG_ITERATIONS {
        if r.norm_l2() <= tolerance(&x) {
            // One step after a true residual, the recursive residual `r₀ − step·q` differs from
            // the true one by the rounding of `x₀ + step·p`, of `q = (A + shift·I)p` (scaled by
            // the step, which is small next to `x`) and of `r₀` itself: the same order as the
            // error of evaluating the true residual afresh. Over more steps it drifts.
            if steps_since_true <= 1 {
                return (x, iteration, true);
            }
            // Confirm on the true residual.
            apply_operator(&mut q, block, &x, shift);
            for i in 0..size {
                r[(i, 0)] = b[(i, 0)] - q[(i, 0)];
            }
            if r.norm_l2() <= tolerance(&x) {
                return (x, iteration, true);
            }
            steps_since_true = 0;
            restart = true;
        }
        if iteration == MAX_PCG_ITERATIONS {
            break;
        }
        z.copy_from(&r);
        precondition(l, z.as_mut());
        let rz_next = dot(r.as_ref(), z.as_ref());
        if restart {
            p.copy_from(&z);
            restart = false;
        } else {
            let beta = rz_next / rz;
            for i in 0..size {
                p[(i, 0)] = z[(i, 0)] + beta * p[(i, 0)];
            }
        }
        rz = rz_next;
        apply_operator(&mut q, block, &p, shift);
        let pq = dot(p.as_ref(), q.as_ref());
        if pq <= 0.0 || !pq.is_finite() {
            return (x, iteration, false);
        }
        let step = rz / pq;
        for i in 0..size {
            x[(i, 0)] += step * p[(i, 0)];
            r[(i, 0)] -= step * q[(i, 0)];
        }
        steps_since_true += 1;
    }
    (x, MAX_PCG_ITERATIONS, false)
}
