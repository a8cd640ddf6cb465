//! The rank-`r` update/downdate of a Cholesky factor, `L̃ L̃ᵀ = L Lᵀ + W diag(α) Wᵀ`, by the
//! column recurrence of faer's `rank_r_update_clobber` (for each column `j`, one elementary
//! transformation per column of `W`), reordered so that `W` is read and written once per panel
//! of [`PANEL`] columns instead of once per column, and scaled so that a transformation costs
//! two multiply-adds per entry instead of three operations.
//!
//! Transformation `(j, t)` acts on the pair `(L[i, j], W[i, t])` of every row `i > j`; it must
//! follow `(j, t − 1)` (same `L[i, j]`) and `(j − 1, t)` (same `W[i, t]`). Any order that keeps
//! both is the same computation. The order used here: the parameters of a panel's columns come
//! from its diagonal block first; then, below the panel, for each group of four (`BLOCK`) columns of
//! `W` and each tile of eight (`LANES`) rows, the tile of `W` stays in registers while the panel's
//! columns of `L` stream past it. faer's order streams all of `W` through the cache once per
//! column of `L`; this one does a fraction `1/PANEL` of that traffic. Below the panel each
//! column of `L` is carried scaled by the product of its transformations' `γ` (two
//! multiply-adds per entry and transformation, one product per entry at the end), and a
//! column's pivots are computed from their squares (one square root and one division per
//! transformation, off the chain of additions), so the rounding differs from faer's in the
//! last bits: the tests check agreement with faer to `1e-14` of the pivot and with the updated
//! matrix itself. Each entry's operations do not depend on the instruction set (no reductions),
//! so the bits are the same whichever one `pulp` dispatches to.

use faer::MatMut;

/// Columns of `L` per panel: how many columns a tile of `W` stays in registers for.
pub const PANEL: usize = 32;
/// Columns of `W` applied per pass over a tile (the tile of `W` held in registers). The kernel
/// handles remainders of 1 to 3 columns.
const BLOCK: usize = 4;
const _: () = assert!(BLOCK == 4);
/// Rows per tile.
const LANES: usize = 8;

/// Replaces the lower triangle of `l` (`N × N`, column-major with leading dimension `ld`) by
/// the factor of `L Lᵀ + W diag(α) Wᵀ`, with `w` the `N × r` matrix `W` (column-major, leading
/// dimension `ld`) and `alpha` its `r` weights, of either sign. `w` and `alpha` are clobbered.
///
/// A leading dimension that is not a multiple of 512 (see [`leading_dimension`]) keeps the
/// columns the kernel touches together from aliasing modulo 4 KiB, which otherwise stalls
/// every load behind the stores to the previous column (measured: 40% slower at `N = 1024`).
///
/// # Errors
/// `Err(j)` if the `j`-th pivot is not positive (a downdate that loses definiteness); `l` is then
/// partly updated and must be rebuilt.
///
/// # Panics
/// If `ld < n` or the slices are shorter than their shapes.
pub fn rank_update(
    l: &mut [f64],
    w: &mut [f64],
    alpha: &mut [f64],
    n: usize,
    ld: usize,
) -> Result<(), usize> {
    let r = alpha.len();
    assert!(ld >= n && l.len() >= ld * n && w.len() >= ld * r, "rank_update: shapes");
    pulp::Arch::new().dispatch(RankUpdate { l, w, alpha, n, ld })
}

/// A leading dimension for `n` rows: a multiple of eight (whole cache lines) that is not a
/// multiple of 512 (4 KiB).
pub fn leading_dimension(n: usize) -> usize {
    let ld = n.next_multiple_of(8);
    if ld.is_multiple_of(512) { ld + 8 } else { ld }
}

/// The same update through faer's `rank_r_update_clobber`, for comparison (leading dimension
/// `n`).
///
/// # Errors
/// As [`rank_update`].
pub fn rank_update_faer(l: &mut [f64], w: &mut [f64], alpha: &mut [f64]) -> Result<(), usize> {
    let (n, r) = (l.len().isqrt(), alpha.len());
    let l = MatMut::from_column_major_slice_mut(l, n, n);
    let w = MatMut::from_column_major_slice_mut(w, n, r);
    let alpha = faer::ColMut::from_slice_mut(alpha);
    faer::linalg::cholesky::llt::update::rank_r_update_clobber(l, w, alpha.as_diagonal_mut())
        .map_err(|faer::linalg::cholesky::llt::factor::LltError::NonPositivePivot { index }| index)
}

struct RankUpdate<'a> {
    l: &'a mut [f64],
    w: &'a mut [f64],
    alpha: &'a mut [f64],
    n: usize,
    ld: usize,
}

/// The parameters of transformation `(j, t)`: `W[i, t] ← p·L[i, j] + W[i, t]`, then
/// `L[i, j] ← β·W[i, t] + γ·L[i, j]`; and the same in the scaled form used below the panel:
/// with `σ_t = γ_0 ⋯ γ_{t−1}` and `L̂ = L/σ_t`, it is `W ← (p σ_t)·L̂ + W`, then
/// `L̂ ← (β/σ_{t+1})·W + L̂` — two multiply-adds instead of two and a product.
#[derive(Clone, Copy, Default)]
struct Step {
    p: f64,
    beta: f64,
    gamma: f64,
    p_scaled: f64,
    beta_scaled: f64,
}

impl pulp::WithSimd for RankUpdate<'_> {
    type Output = Result<(), usize>;

    // Inlined into the dispatcher, so that it is compiled for the dispatched instruction set.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> Result<(), usize> {
        let Self { l, w, alpha, n, ld } = self;
        let r = alpha.len();
        let mut steps = vec![Step::default(); PANEL * r];
        // Per column of the panel, `σ_r`: the scale that turns `L̂` back into `L`.
        let mut scale = [1.0; PANEL];
        // A column's pivot `d_t` after each of its `r` transformations (squared, then not), their
        // inverses, and the column's row of `W`.
        let (mut pivots, mut inverses, mut row) = (vec![0.0; r + 1], vec![0.0; r + 1], vec![0.0; r]);
        for j0 in (0..n).step_by(PANEL) {
            let j1 = (j0 + PANEL).min(n);
            // The diagonal block, column by column: each column's parameters, then the rows of
            // the panel below the diagonal.
            for j in j0..j1 {
                // The pivots first: their squares are a chain of additions only; the square
                // roots and divisions then run over all `t` at once, vectorized.
                let d0 = l[j * ld + j];
                for (t, wt) in row.iter_mut().enumerate() {
                    *wt = w[t * ld + j];
                }
                let mut square = d0 * d0;
                for ((sq, &a), &p) in pivots[1..].iter_mut().zip(alpha.iter()).zip(&row) {
                    square += a * p * p;
                    *sq = square;
                }
                // Not positive, or NaN.
                if pivots[1..].iter().any(|sq| sq.is_nan() || *sq <= 0.0) {
                    return Err(j);
                }
                pivots[0] = d0;
                for d in &mut pivots[1..] {
                    *d = d.sqrt();
                }
                for (inv, d) in inverses.iter_mut().zip(pivots.iter()) {
                    *inv = d.recip();
                }
                // `σ_t = γ_0 ⋯ γ_{t−1} = d_t/d_0` telescopes, and `1/d_{t+1}` serves twice, so a
                // transformation costs one square root and one division.
                let d0_inv = inverses[0];
                let at = &mut steps[(j - j0) * r..(j - j0 + 1) * r];
                for t in 0..r {
                    let (d, new_d, d_inv, new_d_inv) =
                        (pivots[t], pivots[t + 1], inverses[t], inverses[t + 1]);
                    let alpha_p = alpha[t] * row[t];
                    let (p, beta, gamma) = (-row[t] * d_inv, alpha_p * new_d_inv, new_d * d_inv);
                    alpha[t] -= beta * beta;
                    at[t] = Step {
                        p,
                        beta,
                        gamma,
                        p_scaled: p * (d * d0_inv),
                        beta_scaled: beta * (d0 * new_d_inv),
                    };
                }
                let sigma = pivots[r] * d0_inv;
                scale[j - j0] = sigma;
                l[j * ld + j] = pivots[r];
                // The rows are independent: transformation by transformation, across the rows.
                let column = &mut l[j * ld + j + 1..j * ld + j1];
                for (t, step) in steps[(j - j0) * r..(j - j0 + 1) * r].iter().enumerate() {
                    for (li, wi) in column.iter_mut().zip(&mut w[t * ld + j + 1..t * ld + j1]) {
                        *wi = step.p.mul_add(*li, *wi);
                        *li = step.beta.mul_add(*wi, *li * step.gamma);
                    }
                }
            }
            // Below the panel.
            let panel = Panel { steps: &steps[..(j1 - j0) * r], scale: &scale[..j1 - j0], n, ld, r, j0, j1 };
            let mut t0 = 0;
            // `BLOCK` columns of `W` at a time; the last group has the remaining 1 to 3.
            while t0 < r {
                match r - t0 {
                    1 => below::<1>(l, w, &panel, t0),
                    2 => below::<2>(l, w, &panel, t0),
                    3 => below::<3>(l, w, &panel, t0),
                    _ => below::<BLOCK>(l, w, &panel, t0),
                }
                t0 += BLOCK;
            }
        }
        Ok(())
    }
}

/// A panel's columns `j0..j1` of `L`, ready to be applied below it.
struct Panel<'a> {
    steps: &'a [Step],
    scale: &'a [f64],
    n: usize,
    ld: usize,
    r: usize,
    j0: usize,
    j1: usize,
}

/// Rows `j1..n` for the panel's columns of `L` and columns `t0..t0 + B` of `W`.
#[allow(clippy::inline_always)]
#[inline(always)]
fn below<const B: usize>(l: &mut [f64], w: &mut [f64], panel: &Panel<'_>, t0: usize) {
    let (n, j1) = (panel.n, panel.j1);
    let whole = j1 + (n - j1) / LANES * LANES;
    for i in (j1..whole).step_by(LANES) {
        tile::<B, LANES>(l, w, panel, t0, i);
    }
    for i in whole..n {
        tile::<B, 1>(l, w, panel, t0, i);
    }
}

/// Rows `i..i + R`: the tile of `W` is loaded once, all the panel's columns pass over it. `L` is
/// kept scaled by `1/σ` between the passes of its groups of `B` columns of `W`, and scaled back
/// by the last.
#[allow(clippy::inline_always)]
#[inline(always)]
fn tile<const B: usize, const R: usize>(
    l: &mut [f64],
    w: &mut [f64],
    panel: &Panel<'_>,
    t0: usize,
    i: usize,
) {
    let &Panel { steps, scale, n: _, ld, r, j0, j1 } = panel;
    let last = t0 + B == r;
    let mut wt = [[0.0; R]; B];
    for (b, wb) in wt.iter_mut().enumerate() {
        wb.copy_from_slice(&w[(t0 + b) * ld + i..(t0 + b) * ld + i + R]);
    }
    for j in j0..j1 {
        let column: &mut [f64; R] = (&mut l[j * ld + i..j * ld + i + R]).try_into().expect("R entries");
        let mut lt = *column;
        let at = &steps[(j - j0) * r + t0..(j - j0) * r + t0 + B];
        for (wb, step) in wt.iter_mut().zip(at) {
            for lane in 0..R {
                let wi = step.p_scaled.mul_add(lt[lane], wb[lane]);
                wb[lane] = wi;
                lt[lane] = step.beta_scaled.mul_add(wi, lt[lane]);
            }
        }
        if last {
            for v in &mut lt {
                *v *= scale[j - j0];
            }
        }
        *column = lt;
    }
    for (b, wb) in wt.iter().enumerate() {
        w[(t0 + b) * ld + i..(t0 + b) * ld + i + R].copy_from_slice(wb);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;
    use rand::{RngExt, SeedableRng};

    /// A random factor of a well-conditioned SPD matrix, and `W`, `α` with signs (updates first,
    /// then downdates small enough to keep the matrix definite), leading dimension `n`.
    fn case(n: usize, r: usize, seed: u64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut l = vec![0.0; n * n];
        for j in 0..n {
            l[j * n + j] = 2.0 + rng.random::<f64>();
            for i in j + 1..n {
                l[j * n + i] = (rng.random::<f64>() - 0.5) / (n as f64).sqrt();
            }
        }
        let w: Vec<f64> = (0..n * r).map(|_| rng.random::<f64>() - 0.5).collect();
        let alpha: Vec<f64> = (0..r).map(|t| if t < r / 2 { 1.0 } else { -0.5 / n as f64 }).collect();
        (l, w, alpha)
    }

    /// `cols` columns of `rows` entries, from leading dimension `from` to `to`.
    fn restride(v: &[f64], rows: usize, cols: usize, from: usize, to: usize) -> Vec<f64> {
        let mut out = vec![f64::NAN; to * cols];
        for c in 0..cols {
            out[c * to..c * to + rows].copy_from_slice(&v[c * from..c * from + rows]);
        }
        out
    }

    #[test]
    fn agrees_with_faers_recurrence_for_any_shape_and_leading_dimension() {
        // Sizes around the panel width, the tile height and the block of W's columns, and
        // leading dimensions with and without padding.
        for (n, r) in [(1, 1), (7, 3), (16, 4), (17, 5), (37, 6), (100, 32), (129, 9), (300, 17)] {
            let (l, w, alpha) = case(n, r, (n * 31 + r) as u64);
            let (mut expected, mut w_faer, mut a_faer) = (l.clone(), w.clone(), alpha.clone());
            rank_update_faer(&mut expected, &mut w_faer, &mut a_faer).unwrap();
            for ld in [n, leading_dimension(n), n + 3] {
                let (mut l1, mut w1, mut a1) =
                    (restride(&l, n, n, n, ld), restride(&w, n, r, n, ld), alpha.clone());
                rank_update(&mut l1, &mut w1, &mut a1, n, ld).unwrap();
                for j in 0..n {
                    for i in j..n {
                        let (got, want) = (l1[j * ld + i], expected[j * n + i]);
                        // Same recurrence, with the pivots squared once and the scaled form below
                        // the panels: agreement
                        // to rounding, relative to the column's diagonal.
                        let tol = 1e-14 * expected[j * n + j].abs();
                        assert!(
                            (got - want).abs() <= tol,
                            "n {n} r {r} ld {ld} at ({i}, {j}): {got} vs {want}"
                        );
                    }
                }
            }
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { cases: 64, ..Default::default() })]

        /// Random sizes, ranks, signs and padding: the kernel's factor reproduces
        /// `L Lᵀ + W diag(α) Wᵀ`, and agrees with faer's recurrence.
        #[test]
        fn any_update_and_downdate_is_factored(
            n in 1usize..90,
            r in 1usize..12,
            pad in 0usize..11,
            seed in proptest::prelude::any::<u64>(),
        ) {
            let (l, w, alpha) = case(n, r, seed);
            let ld = n + pad;
            let (mut expected, mut w_faer, mut a_faer) = (l.clone(), w.clone(), alpha.clone());
            rank_update_faer(&mut expected, &mut w_faer, &mut a_faer).unwrap();
            let (mut l1, mut w1, mut a1) = (restride(&l, n, n, n, ld), restride(&w, n, r, n, ld), alpha.clone());
            rank_update(&mut l1, &mut w1, &mut a1, n, ld).unwrap();
            let lower = |v: &[f64], ld: usize| Mat::from_fn(n, n, |i, j| if i >= j { v[j * ld + i] } else { 0.0 });
            let wm = Mat::from_fn(n, r, |i, t| w[t * n + i]);
            let a = Mat::from_fn(r, r, |s, t| if s == t { alpha[t] } else { 0.0 });
            let before = lower(&l, n);
            let target = &before * before.transpose() + &wm * &a * wm.transpose();
            let after = lower(&l1, ld);
            let error = (&after * after.transpose() - &target).norm_max() / target.norm_max();
            proptest::prop_assert!(error < 1e-13, "relative error {}", error);
            let faer = lower(&expected, n);
            let diff = (&after - &faer).norm_max() / faer.norm_max();
            proptest::prop_assert!(diff < 1e-13, "difference from faer {}", diff);
        }
    }

    #[test]
    fn factors_the_updated_matrix() {
        let (n, r) = (150, 12);
        let (l, w, alpha) = case(n, r, 7);
        let lower =
            |v: &[f64], ld: usize| Mat::from_fn(n, n, |i, j| if i >= j { v[j * ld + i] } else { 0.0 });
        let wm = Mat::from_fn(n, r, |i, t| w[t * n + i]);
        let a = Mat::from_fn(r, r, |s, t| if s == t { alpha[t] } else { 0.0 });
        let before = lower(&l, n);
        let expected = &before * before.transpose() + &wm * &a * wm.transpose();
        let ld = leading_dimension(n);
        let (mut l, mut w, mut alpha) = (restride(&l, n, n, n, ld), restride(&w, n, r, n, ld), alpha);
        rank_update(&mut l, &mut w, &mut alpha, n, ld).unwrap();
        let after = lower(&l, ld);
        let error = (&after * after.transpose() - &expected).norm_max() / expected.norm_max();
        assert!(error < 1e-13, "relative error {error}");
    }

    #[test]
    fn reports_a_downdate_that_loses_definiteness() {
        let n = 20;
        let (mut l, _, _) = case(n, 1, 3);
        // Remove more than the matrix holds along the first coordinate.
        let mut w = vec![0.0; n];
        w[0] = 10.0;
        assert_eq!(rank_update(&mut l, &mut w, &mut [-1.0], n, n), Err(0));
    }

    #[test]
    fn leading_dimensions_avoid_multiples_of_4_kib() {
        for n in 1..3000 {
            let ld = leading_dimension(n);
            assert!(ld >= n && ld.is_multiple_of(8) && !ld.is_multiple_of(512), "{n} → {ld}");
        }
    }
}
