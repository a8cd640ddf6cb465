//! Deferred work: a session's terms of `A`, applied to vectors through their Kronecker
//! structure until enough accumulate, then added to the stored matrix in one compensated pass.

use super::block::Block;
use super::compensated::{add_columns, two_sum_add};
use super::kernels::symv_column;
use crate::contribution::Contribution;

/// Terms of `A` a block holds back before adding them into its stored matrix (eight revisits).
/// Until then the solve applies them through their Kronecker structure, so a revisit's pass
/// over the stored matrix only reads it; the pass that adds them writes it, once for all.
pub(super) const MAX_DEFERRED: usize = 16;

/// The pending terms of a solve, ready to be added to each block's stored `A` and `b`.
pub(super) struct Flush<'a> {
    pub(super) terms: &'a [(Contribution, f64)],
    /// Per term, the indices `j` with `s_j ≠ 0`.
    pub(super) live: Vec<Vec<usize>>,
    pub(super) k: usize,
    pub(super) n: usize,
    /// One past the last row any term touches.
    pub(super) last: usize,
}

impl<'a> Flush<'a> {
    pub(super) fn new(terms: &'a [(Contribution, f64)], k: usize, n: usize) -> Self {
        let live: Vec<Vec<usize>> =
            terms.iter().map(|(c, _)| (0..k).filter(|&j| c.s[j] != 0.0).collect()).collect();
        let last = live.iter().filter_map(|l| l.last()).max().map_or(0, |&j| (j + 1) * n);
        Self { terms, live, k, n, last }
    }

    /// `b_a += Σ sign · s ⊗ (Γ α)_a`, compensated.
    pub(super) fn b(&self, block: &mut Block, index: usize) {
        let (n, off) = (self.n, index * self.n);
        for (t, (c, sign)) in self.terms.iter().enumerate() {
            for &j in &self.live[t] {
                for i in 0..n {
                    let at = (j * n + i, 0);
                    two_sum_add(
                        &mut block.b[at],
                        &mut block.b_lo[at],
                        sign * c.s[j] * c.gamma_alpha[off + i],
                    );
                    block.b_eff[at] = block.b[at] + block.b_lo[at];
                }
            }
        }
    }

    /// `A_a += Σ sign · (s sᵀ) ⊗ Γ_a`, compensated, one pass over each column for all terms.
    /// With `residual = (x, y)`, the same pass adds `A_a,new x` to `y` and returns `‖hi‖_F²`.
    pub(super) fn a(&self, block: &mut Block, index: usize, residual: Option<(&[f64], &mut [f64])>) -> f64 {
        pulp::Arch::new().dispatch(FlushPass { flush: self, block, index, residual })
    }
}

/// [`Flush::a`] as a [`pulp::WithSimd`] operation: its body is inlined into the dispatcher's
/// function compiled for the detected instruction set (AVX2 and FMA on x86-64), where the
/// compiler vectorizes the loops. The sums run in a fixed order, so the bits do not depend on
/// the instruction set.
struct FlushPass<'a, 'b, 'c> {
    pub(super) flush: &'a Flush<'b>,
    pub(super) block: &'a mut Block,
    pub(super) index: usize,
    pub(super) residual: Option<(&'c [f64], &'c mut [f64])>,
}

impl pulp::WithSimd for FlushPass<'_, '_, '_> {
    type Output = f64;

    // Inlined into the dispatcher, so that it is compiled for the dispatched instruction set.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> f64 {
        let Self { flush, block, index, mut residual } = self;
        let (k, n, last) = (flush.k, flush.n, flush.last);
        let size = n * k;
        let off = index * n;
        let mut columns = vec![0.0; size * flush.terms.len()];
        let mut norm_sq = 0.0;
        for i2 in 0..n {
            // Column (j2, i2) of (s sᵀ) ⊗ Γ_a is s_j2 · (s ⊗ Γ_a[:, i2]).
            for (t, (c, _)) in flush.terms.iter().enumerate() {
                let column = &mut columns[t * size..(t + 1) * size];
                for &j1 in &flush.live[t] {
                    for i1 in 0..n {
                        column[j1 * n + i1] = c.s[j1] * c.gamma[(off + i1, off + i2)];
                    }
                }
            }
            let mut weighted: Vec<(f64, &[f64])> = Vec::with_capacity(flush.terms.len());
            for j2 in 0..k {
                let col = j2 * n + i2;
                let hi = &mut block.a.col_as_slice_mut(col)[col..];
                let lo = &mut block.a_lo.col_as_slice_mut(col)[col..];
                // The lower triangle, rows from `col` to the end of the last live block of any
                // term (rows of zero coefficients hold zeros and add exactly nothing).
                if last > col {
                    weighted.clear();
                    weighted.extend(flush.terms.iter().enumerate().filter_map(|(t, (c, sign))| {
                        let w = sign * c.s[j2];
                        (w != 0.0).then(|| (w, &columns[t * size + col..t * size + last]))
                    }));
                    add_columns(&mut hi[..last - col], &mut lo[..last - col], &weighted);
                }
                if let Some((x, y)) = residual.as_mut() {
                    norm_sq += symv_column(y, hi, x, col);
                }
            }
        }
        norm_sq
    }
}

/// `y += Σ sign · ((s sᵀ) ⊗ Γ_a) x` over the block's deferred terms, through the Kronecker
/// structure: with `X` the `n × k` matrix of `x`, the term is `vec(Γ_a X s sᵀ)`, so
/// `u = X s`, `v = Γ_a u`, and column `j` of `Y` gains `sign · s_j · v`.
pub(super) fn apply_deferred(y: &mut [f64], block: &Block, x: &[f64]) {
    let (n, off) = (block.n, block.index * block.n);
    let (mut u, mut v) = (vec![0.0; n], vec![0.0; n]);
    for (c, sign) in &block.deferred {
        u.fill(0.0);
        for (j, &sj) in c.s.iter().enumerate() {
            if sj != 0.0 {
                for (ui, xi) in u.iter_mut().zip(&x[j * n..(j + 1) * n]) {
                    *ui += sj * xi;
                }
            }
        }
        for (i, vi) in v.iter_mut().enumerate() {
            *vi = (0..n).map(|l| c.gamma[(off + i, off + l)] * u[l]).sum();
        }
        for (j, &sj) in c.s.iter().enumerate() {
            if sj != 0.0 {
                let w = sign * sj;
                for (yi, vi) in y[j * n..(j + 1) * n].iter_mut().zip(&v) {
                    *yi += w * vi;
                }
            }
        }
    }
}

/// An upper bound on `‖D‖_F` for `D = Σ_t sign_t (s_t s_tᵀ) ⊗ Γ_t` over the block's deferred
/// terms, from their Gram matrix, `⟨(s sᵀ) ⊗ Γ, (u uᵀ) ⊗ Δ⟩ = (s·u)² ⟨Γ, Δ⟩`, in
/// `O(terms² (k + n²))`. A revisit's removal and addition largely cancel, so `‖D‖_F` is far below
/// the triangle bound `Σ_t ‖s_t‖² ‖Γ_t‖_F = S`, which would make the tolerance collapse as terms
/// accumulate. Each Gram entry is at most `‖s‖²‖u‖²‖Γ‖_F‖Δ‖_F` in size, so the rounding of the
/// whole sum is at most `γ_m S²` with `m` its number of operations (the classical bound for a
/// sum of products); the bound adds that.
pub(super) fn deferred_norm(block: &Block) -> f64 {
    let (n, off) = (block.n, block.index * block.n);
    let terms = &block.deferred;
    let (mut gram, mut scale) = (0.0, 0.0);
    for (a, (c, sc)) in terms.iter().enumerate() {
        let gc = c.gamma.as_ref().submatrix(off, off, n, n);
        scale += c.s.iter().map(|v| v * v).sum::<f64>() * gc.norm_l2();
        for (b, (e, se)) in terms.iter().enumerate().skip(a) {
            let ge = e.gamma.as_ref().submatrix(off, off, n, n);
            let su: f64 = c.s.iter().zip(&e.s).map(|(x, y)| x * y).sum();
            let mut inner = 0.0;
            for j in 0..n {
                for i in 0..n {
                    inner += gc[(i, j)] * ge[(i, j)];
                }
            }
            let weight = if a == b { 1.0 } else { 2.0 };
            gram += weight * sc * se * su * su * inner;
        }
    }
    let k = terms.first().map_or(0, |(c, _)| c.s.len());
    let operations = (terms.len() * terms.len() * (k + n * n + 8)) as f64;
    let gamma = operations * f64::EPSILON / (1.0 - operations * f64::EPSILON).max(0.5);
    (gram.max(0.0) + gamma * scale * scale).sqrt()
}

/// Adds a block's deferred terms into its stored `A` (their `b` part is already there).
pub(super) fn flush_deferred(block: &mut Block, index: usize, k: usize, n: usize) {
    if block.deferred.is_empty() {
        return;
    }
    let deferred = std::mem::take(&mut block.deferred);
    Flush::new(&deferred, k, n).a(block, index, None);
}
