//! Small dense helpers: a stack-allocated SPD solve for the mass matrices, and the matrix
//! exponential for exact discretizations.

use faer::Mat;

use crate::lanes::Real;

/// Solves `M z = rhs` in place for a symmetric positive definite `N × N` matrix `M` given as
/// row-major nested arrays, for one system or for one per lane. Allocates nothing. Where `M` is
/// not numerically positive definite (a pivot is not positive, or NaN), every entry of `z` is
/// NaN.
///
/// By `M = L D Lᵀ` with `L` unit lower triangular: one division per pivot and no square
/// root, where a Cholesky factor takes a square root per pivot and a division per entry and
/// per substitution step. On the three-link cart-pole, which solves its 4 × 4 mass matrix at
/// every RK4 stage, those long-latency operations in series were most of the simulation's
/// time. Only correctly rounded operations (no fused multiply-add), so every lane and every
/// instruction set gives the same bits.
#[allow(clippy::inline_always)] // inlined into each RK4 stage of the derivative
#[inline(always)]
pub(crate) fn solve_spd<T: Real, const N: usize>(m: &[[T; N]; N], rhs: &mut [T; N]) {
    let zero = T::splat(0.0);
    // l[i][j] (i > j): L's entries; ld[i][j] = l[i][j]·d[j] before the division, as computed.
    let mut l = [[zero; N]; N];
    let mut ld = [[zero; N]; N];
    let mut inv = [zero; N];
    let mut positive = T::splat(1.0);
    // Every loop runs over `0..N` with its bound as a condition, so that the compiler unrolls
    // them completely and keeps the factors in registers.
    for j in 0..N {
        let mut d = m[j][j];
        for k in 0..N {
            if k < j {
                d = d - l[j][k] * ld[j][k];
            }
        }
        positive = positive.nan_unless_positive(d);
        inv[j] = T::splat(1.0) / d;
        for i in 0..N {
            if i > j {
                let mut v = m[i][j];
                for k in 0..N {
                    if k < j {
                        v = v - l[i][k] * ld[j][k];
                    }
                }
                ld[i][j] = v;
                l[i][j] = v * inv[j];
            }
        }
    }
    // L y = rhs, then D w = y, then Lᵀ z = w.
    for i in 0..N {
        let mut v = rhs[i];
        for k in 0..N {
            if k < i {
                v = v - l[i][k] * rhs[k];
            }
        }
        rhs[i] = v;
    }
    for (z, inv) in rhs.iter_mut().zip(inv) {
        *z = *z * inv;
    }
    for i in (0..N).rev() {
        let mut v = rhs[i];
        for k in 0..N {
            if k > i {
                v = v - l[k][i] * rhs[k];
            }
        }
        rhs[i] = v;
    }
    for z in rhs.iter_mut() {
        *z = z.nan_unless_positive(positive);
    }
}

/// The matrix exponential `exp(A)` by scaling and squaring with a degree-18 Taylor series
/// (accurate to a few ulps for the small, moderately scaled matrices of this crate).
///
/// # Errors
/// [`Error::NonFinite`](crate::Error) if `A` has a non-finite entry, or if the exponential
/// overflows.
///
/// # Panics
/// If `A` is not square.
pub fn expm(a: &Mat<f64>) -> crate::Result<Mat<f64>> {
    let n = a.nrows();
    assert!(a.ncols() == n, "expm needs a square matrix");
    crate::error::finite_matrix("the matrix of expm", a)?;
    let norm = (0..n).map(|i| (0..n).map(|j| a[(i, j)].abs()).sum::<f64>()).fold(0.0, f64::max);
    let squarings = if norm > 0.5 { (norm / 0.5).log2().ceil() as u32 } else { 0 };
    let scaled = a * faer::Scale(0.5f64.powi(squarings.cast_signed()));
    let mut result = Mat::<f64>::identity(n, n);
    let mut term = Mat::<f64>::identity(n, n);
    for k in 1..=18 {
        term = &term * &scaled * faer::Scale(1.0 / f64::from(k));
        result += &term;
    }
    for _ in 0..squarings {
        result = &result * &result;
    }
    crate::error::finite_matrix("exp(A) (it overflows)", &result)?;
    Ok(result)
}

/// Exact zero-order-hold discretization of `ẋ = Ax + Bu` with step `dt`:
/// `A_d = exp(A dt)`, `B_d = ∫₀^dt exp(A s) ds B`, from the exponential of the augmented
/// matrix `[[A, B], [0, 0]] dt`.
///
/// # Errors
/// [`Error::InvalidParameter`](crate::Error) for a `dt` that is not finite and positive;
/// [`Error::NonFinite`](crate::Error) for a non-finite `A` or `B` or an overflowing
/// exponential.
pub fn discretize(a: &Mat<f64>, b: &Mat<f64>, dt: f64) -> crate::Result<(Mat<f64>, Mat<f64>)> {
    crate::error::parameter("dt", dt, crate::error::Sign::Positive)?;
    let (n, m) = (a.nrows(), b.ncols());
    let aug = Mat::from_fn(n + m, n + m, |i, j| {
        if i < n && j < n {
            a[(i, j)] * dt
        } else if i < n {
            b[(i, j - n)] * dt
        } else {
            0.0
        }
    });
    let e = expm(&aug)?;
    Ok((Mat::from_fn(n, n, |i, j| e[(i, j)]), Mat::from_fn(n, m, |i, j| e[(i, n + j)])))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spd_solve_matches_faer() {
        let m = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]];
        let mut z = [1.0, 2.0, 3.0];
        solve_spd(&m, &mut z);
        let mm = Mat::from_fn(3, 3, |i, j| m[i][j]);
        let back = &mm * Mat::from_fn(3, 1, |i, _| z[i]);
        for (i, want) in [1.0, 2.0, 3.0].iter().enumerate() {
            assert!((back[(i, 0)] - want).abs() < 1e-14);
        }
        let mut z = [1.0, 1.0];
        solve_spd(&[[1.0, 2.0], [2.0, 1.0]], &mut z);
        assert!(z.iter().all(|v| v.is_nan()), "{z:?}");
        let mut z = [1.0, 1.0];
        solve_spd(&[[f64::NAN, 0.0], [0.0, 1.0]], &mut z);
        assert!(z.iter().all(|v| v.is_nan()), "{z:?}");
    }

    /// Against faer's LLT on random SPD 4 × 4 matrices `B Bᵀ + c I` of condition numbers up to
    /// about 1e8 (the three-link mass matrices reach about 1e4): the residual is a backward
    /// error, `‖M z − rhs‖ ≤ 64 ε ‖M‖ ‖z‖` (Higham's bound for LDLᵀ is a small multiple of
    /// `n ε`, n = 4), and the solutions agree to the condition number times that.
    #[test]
    fn spd_solve_is_backward_stable_against_faer() {
        use faer::linalg::solvers::Solve;
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for trial in 0..500 {
            let b = Mat::<f64>::from_fn(4, 4, |_, _| rng.random_range(-1.0..1.0));
            let shift = 10f64.powf(rng.random_range(-8.0..1.0));
            let mm = &b * b.transpose() + Mat::<f64>::identity(4, 4) * faer::Scale(shift);
            let m: [[f64; 4]; 4] = std::array::from_fn(|i| std::array::from_fn(|j| mm[(i, j)]));
            let rhs: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            let mut z = rhs;
            solve_spd(&m, &mut z);
            let zc = Mat::from_fn(4, 1, |i, _| z[i]);
            let residual = (&mm * &zc - Mat::from_fn(4, 1, |i, _| rhs[i])).norm_l2();
            let bound = 64.0 * f64::EPSILON * mm.norm_l2() * zc.norm_l2();
            assert!(residual <= bound, "trial {trial}: residual {residual:e} > {bound:e}");
            let reference = mm.llt(faer::Side::Lower).unwrap().solve(Mat::from_fn(4, 1, |i, _| rhs[i]));
            let s = mm.singular_values().unwrap();
            let cond = s[0] / s[3];
            let error = (&zc - &reference).norm_l2() / reference.norm_l2();
            assert!(error <= 2.0 * cond * 64.0 * f64::EPSILON, "trial {trial}: {error:e} at cond {cond:e}");
        }
    }

    #[test]
    fn expm_of_a_rotation_generator() {
        let t = 2.5f64;
        let a = faer::mat![[0.0, -t], [t, 0.0]];
        let e = expm(&a).unwrap();
        assert!((e[(0, 0)] - t.cos()).abs() < 1e-13 && (e[(1, 0)] - t.sin()).abs() < 1e-13);
    }

    #[test]
    fn non_finite_or_overflowing_inputs_are_errors_not_hangs() {
        // An infinite entry once asked for 2³²−1 squarings.
        let inf = faer::mat![[f64::INFINITY, 0.0], [0.0, 1.0]];
        assert!(matches!(expm(&inf), Err(crate::Error::NonFinite { row: 0, col: 0, .. })));
        assert!(matches!(expm(&faer::mat![[800.0]]), Err(crate::Error::NonFinite { .. })));
        let (a, b) = (faer::mat![[0.0, 1.0], [0.0, 0.0]], faer::mat![[0.0], [1.0]]);
        for dt in [f64::NAN, 0.0, -0.1, f64::INFINITY] {
            assert!(matches!(discretize(&a, &b, dt), Err(crate::Error::InvalidParameter { .. })), "{dt}");
        }
        let (ad, _) = discretize(&a, &b, 0.1).unwrap();
        assert!((ad[(0, 1)] - 0.1).abs() < 1e-15);
    }
}
