//! Small dense helpers: a stack-allocated SPD solve for the mass matrices, and the matrix
//! exponential for exact discretizations.

use faer::Mat;

use crate::lanes::Real;

/// Solves `M z = rhs` in place for a symmetric positive definite `N × N` matrix `M` given as
/// row-major nested arrays, by Cholesky, for one system or for one per lane. Allocates
/// nothing. Where `M` is not numerically positive definite (a pivot is not positive, or NaN),
/// every entry of `z` is NaN.
pub(crate) fn solve_spd<T: Real, const N: usize>(m: &[[T; N]; N], rhs: &mut [T; N]) {
    let mut l = [[T::splat(0.0); N]; N];
    let mut pivots = [T::splat(1.0); N];
    for j in 0..N {
        let mut diag = m[j][j];
        for k in 0..j {
            diag = diag - l[j][k] * l[j][k];
        }
        pivots[j] = diag;
        let ljj = diag.sqrt();
        l[j][j] = ljj;
        for i in j + 1..N {
            let mut v = m[i][j];
            for k in 0..j {
                v = v - l[i][k] * l[j][k];
            }
            l[i][j] = v / ljj;
        }
    }
    for i in 0..N {
        let mut v = rhs[i];
        for k in 0..i {
            v = v - l[i][k] * rhs[k];
        }
        rhs[i] = v / l[i][i];
    }
    for i in (0..N).rev() {
        let mut v = rhs[i];
        for k in i + 1..N {
            v = v - l[k][i] * rhs[k];
        }
        rhs[i] = v / l[i][i];
    }
    for pivot in pivots {
        for z in rhs.iter_mut() {
            *z = z.nan_unless_positive(pivot);
        }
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
