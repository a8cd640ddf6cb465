//! One action block's stored system and its Cholesky factor.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::{Mat, MatMut, MatRef, Par, Spec};

use super::SolveStats;
use super::deferred::apply_deferred;
use super::kernels::symv_lower_add;
use crate::contribution::Contribution;
use crate::error::{Error, Result};
use crate::update;

/// One action block's system of size `N = n·k`.
///
/// `A_a` and `b_a` are accumulated with compensated (two-sum) summation, as `hi + lo`: a
/// revisit subtracts exactly what it added, so the stored system stays equal to the sum over
/// live tasks even when a removed contribution dwarfed the rest. Only the lower triangle of
/// `A_a` is stored (the upper one is zero), which halves the memory traffic of an update.
#[derive(Debug, Clone)]
pub(super) struct Block {
    /// `A_a = a + a_lo`, lower triangles of `N × N` matrices.
    pub(super) a: Mat<f64>,
    pub(super) a_lo: Mat<f64>,
    /// `b_a = b + b_lo`, `N × 1`.
    pub(super) b: Mat<f64>,
    pub(super) b_lo: Mat<f64>,
    /// `b + b_lo` rounded once.
    pub(super) b_eff: Mat<f64>,
    /// Lower Cholesky factor of `A_a,applied + shift·I`, if built.
    pub(super) factor: Option<Factor>,
    /// Terms of `A_a` not yet added into `a`/`a_lo` (their `b` part is): the exact `A_a` is
    /// the stored one plus these. Applied to vectors through their Kronecker structure
    /// (`O(nk + n²)` each) until [`MAX_DEFERRED`](super::deferred::MAX_DEFERRED) accumulate.
    pub(super) deferred: Vec<(Contribution, f64)>,
    /// This block's index among the `m` and its feature count `n` (where its terms sit in `Γ`).
    pub(super) index: usize,
    pub(super) n: usize,
}

#[derive(Debug, Clone)]
pub(super) struct Factor {
    /// The lower triangle, column-major with leading dimension `ld`
    /// ([`update::leading_dimension`], which keeps the rank update's columns from aliasing).
    pub(super) l: Vec<f64>,
    pub(super) size: usize,
    pub(super) ld: usize,
    pub(super) shift: f64,
    /// The factor has drifted from the exact matrix by the rounding of its updates far enough
    /// that a direct solve no longer meets [`SOLVE_TOL`](super::pcg::SOLVE_TOL) on an unchanged shift, so every solve
    /// pays a PCG step; the cost model rebuilds it at the next change.
    pub(super) drifted: bool,
}

impl Factor {
    pub(super) fn zeros(size: usize, shift: f64) -> Self {
        let ld = update::leading_dimension(size);
        Self { l: vec![0.0; ld * size], size, ld, shift, drifted: false }
    }

    pub(super) fn view(&self) -> MatRef<'_, f64> {
        MatRef::from_column_major_slice_with_stride(&self.l, self.size, self.size, self.ld)
    }

    pub(super) fn view_mut(&mut self) -> MatMut<'_, f64> {
        MatMut::from_column_major_slice_with_stride_mut(&mut self.l, self.size, self.size, self.ld)
    }

    /// The entries column by column without the padding (the snapshot's form).
    pub(super) fn to_vec(&self) -> Vec<f64> {
        (0..self.size).flat_map(|j| self.l[j * self.ld..j * self.ld + self.size].iter().copied()).collect()
    }

    pub(super) fn from_vec(v: &[f64], size: usize, shift: f64) -> Option<Self> {
        if v.len() != size * size || !v.iter().all(|x| x.is_finite()) {
            return None;
        }
        let mut factor = Self::zeros(size, shift);
        for j in 0..size {
            factor.l[j * factor.ld..j * factor.ld + size].copy_from_slice(&v[j * size..(j + 1) * size]);
        }
        Some(factor)
    }
}

/// A low-rank change of the factors not yet applied: per block, `W diag(α) Wᵀ` with
/// `W = s ⊗ V_a`, where `Γ_a = V_a diag(λ_a) V_aᵀ` (positive eigenpairs only).
#[derive(Debug, Clone)]
pub(super) struct Pending {
    pub(super) s: Vec<f64>,
    /// Per block of the structure at the time: eigenvectors (`n × r`) and signed eigenvalues.
    pub(super) blocks: Vec<(Mat<f64>, Vec<f64>)>,
}

/// Factors `A_a + shift·I` into the block's factor.
pub(super) fn factor_block(
    block: &mut Block,
    index: usize,
    shift: f64,
    stats: &mut SolveStats,
) -> Result<()> {
    let size = block.a.nrows();
    let mut factor = block.factor.take().unwrap_or_else(|| Factor::zeros(size, shift));
    factor.shift = shift;
    factor.drifted = false;
    let mut l = factor.view_mut();
    for j in 0..size {
        for i in 0..size {
            l[(i, j)] = if i < j { 0.0 } else { block.a[(i, j)] + block.a_lo[(i, j)] };
        }
        l[(j, j)] += shift;
    }
    let mut mem =
        MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(size, Par::Seq, Spec::default()));
    let result = llt::factor::cholesky_in_place(
        l.as_mut(),
        llt::factor::LltRegularization::default(),
        Par::Seq,
        MemStack::new(&mut mem),
        Spec::default(),
    );
    stats.refactors += 1;
    match result {
        Ok(_) => {
            block.factor = Some(factor);
            Ok(())
        }
        Err(llt::factor::LltError::NonPositivePivot { index: pivot }) => {
            Err(Error::NotPositiveDefinite { block: index, pivot })
        }
    }
}

/// `y ← (A + shift·I) x` with `A = hi + lo` given by lower triangles. Returns `‖hi‖_F²`,
/// which costs nothing extra while the entries stream by.
pub(super) fn apply_operator(y: &mut Mat<f64>, block: &Block, x: &Mat<f64>, shift: f64) -> f64 {
    let (x, y) = (x.col_as_slice(0), y.col_as_slice_mut(0));
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi = shift * xi;
    }
    let norm_sq = symv_lower_add(y, block.a.as_ref(), x);
    apply_deferred(y, block, x);
    norm_sq
}
