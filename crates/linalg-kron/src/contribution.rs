//! One task's validated contribution `(s, Γ, α)` to PG-ELLA's basis system.

use faer::{Mat, MatRef, Side};

use crate::error::{Error, Result};

/// Relative tolerance for the symmetry of `Γ`: `|Γ_ij − Γ_ji| ≤ SYMMETRY_TOL · max|Γ|`.
///
/// Hessian estimates assembled from sums of outer products are symmetric to a few ulps; a
/// larger asymmetry means the caller passed something that is not a Hessian.
pub const SYMMETRY_TOL: f64 = 1e-10;

/// Relative tolerance for semi-definiteness: every eigenvalue of `Γ` must be at least
/// `−PSD_TOL · max(|λ_max|, |λ_min|)`. Eigenvalues within that band are treated as zero.
pub const PSD_TOL: f64 = 1e-10;

/// A task's contribution to `A = Σ_t (s_t s_tᵀ) ⊗ Γ_t` and `b = Σ_t s_t ⊗ (Γ_t α_t)`, checked
/// once on construction: all entries finite, `Γ` symmetric positive semi-definite.
///
/// Keep the value returned for a task: removing exactly what was added is what keeps the
/// incrementally maintained system equal to the sum over live tasks.
#[derive(Debug, Clone, PartialEq)]
pub struct Contribution {
    pub(crate) s: Vec<f64>,
    /// `(Γ + Γᵀ)/2`.
    pub(crate) gamma: Mat<f64>,
    /// `Γ α`.
    pub(crate) gamma_alpha: Vec<f64>,
}

impl Contribution {
    /// Validates `(s, Γ, α)` with `s ∈ R^k`, `Γ ∈ R^{d×d}`, `α ∈ R^d`.
    ///
    /// # Errors
    /// [`Error::NonFinite`] (for an input, or for a product that overflows: `Γα`, `s sᵀ ⊗ Γ`,
    /// `s ⊗ Γα`), [`Error::NotSymmetric`], [`Error::NotPositiveSemiDefinite`] or
    /// [`Error::EigenFailed`].
    ///
    /// # Panics
    /// If `Γ` is not square or `α` does not have `Γ`'s dimension.
    #[track_caller]
    pub fn new(s: &[f64], gamma: MatRef<'_, f64>, alpha: &[f64]) -> Result<Self> {
        let d = gamma.nrows();
        assert!(gamma.ncols() == d, "Γ must be square, got {}×{}", d, gamma.ncols());
        assert!(alpha.len() == d, "α has length {}, Γ is {d}×{d}", alpha.len());
        check_finite("s", s.iter().copied())?;
        check_finite("alpha", alpha.iter().copied())?;
        // Column by column, so that an error's index is the entry's in vec(Γ).
        let entries = || gamma.col_iter().flat_map(|c| c.iter().copied());
        check_finite("gamma", entries())?;

        let scale = entries().map(f64::abs).fold(0.0, f64::max);
        let tol = SYMMETRY_TOL * scale;
        let mut worst = (0, 0, 0.0f64);
        for j in 0..d {
            for i in j + 1..d {
                let diff = (gamma[(i, j)] - gamma[(j, i)]).abs();
                if diff > worst.2 {
                    worst = (i, j, diff);
                }
            }
        }
        if worst.2 > tol {
            return Err(Error::NotSymmetric { row: worst.0, col: worst.1, diff: worst.2, tol });
        }
        let gamma = Mat::from_fn(d, d, |i, j| 0.5 * (gamma[(i, j)] + gamma[(j, i)]));
        if d > 0 {
            let eig = gamma.self_adjoint_eigenvalues(Side::Lower).map_err(|_| Error::EigenFailed)?;
            let (lo, hi) = (eig[0], eig[d - 1]);
            let tol = PSD_TOL * lo.abs().max(hi.abs());
            if lo < -tol {
                return Err(Error::NotPositiveSemiDefinite { eigenvalue: lo, tol });
            }
        }
        let gamma_alpha: Vec<f64> = (0..d).map(|i| (0..d).map(|j| gamma[(i, j)] * alpha[j]).sum()).collect();
        // The inputs can be finite while their products overflow: check what enters A and b.
        check_finite("gamma * alpha", gamma_alpha.iter().copied())?;
        let s_max = s.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let ga_max = gamma_alpha.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        check_finite("s sᵀ ⊗ Γ (largest entry)", std::iter::once(s_max * s_max * scale))?;
        check_finite("s ⊗ Γα (largest entry)", std::iter::once(s_max * ga_max))?;
        Ok(Self { s: s.to_vec(), gamma, gamma_alpha })
    }

    /// The task's coefficients `s ∈ R^k`.
    pub fn coefficients(&self) -> &[f64] {
        &self.s
    }

    /// The symmetrized Hessian `Γ`.
    pub fn hessian(&self) -> MatRef<'_, f64> {
        self.gamma.as_ref()
    }

    /// `Γ α`.
    pub fn hessian_times_alpha(&self) -> &[f64] {
        &self.gamma_alpha
    }

    /// `d`, the policy's parameter count.
    pub fn dim(&self) -> usize {
        self.gamma.nrows()
    }

    /// Whether `Γ` is block-diagonal with `m` equal blocks (`m` must divide `d`): every entry
    /// outside the diagonal blocks is exactly zero. Returns the first off-block nonzero.
    pub(crate) fn off_block_entry(&self, m: usize) -> Option<(usize, usize, f64)> {
        let d = self.dim();
        let n = d / m;
        for j in 0..d {
            for i in 0..d {
                if i / n != j / n && self.gamma[(i, j)] != 0.0 {
                    return Some((i, j, self.gamma[(i, j)]));
                }
            }
        }
        None
    }
}

fn check_finite(what: &'static str, values: impl Iterator<Item = f64>) -> Result<()> {
    for (index, value) in values.enumerate() {
        if !value.is_finite() {
            return Err(Error::NonFinite { what, index, value });
        }
    }
    Ok(())
}
