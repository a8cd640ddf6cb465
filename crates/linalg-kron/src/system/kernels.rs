//! The vectorized kernels: the symmetric product over a stored lower triangle, dispatched by
//! `pulp` to the widest instruction set, with its sums in a fixed order (the same bits on any).

use faer::MatRef;

/// Lanes of the vectorized loops: two AVX2 registers of four `f64`, so that each lane's
/// running sum waits on its own add.
const LANES: usize = 8;

/// `y += A x` for the symmetric stored `A`, given by the lower triangle of `hi` (column-major, as
/// BLAS `symv`); returns `‖hi‖_F²`. The pairs `(hi, lo)` are kept normalized (`hi` is `hi + lo`
/// rounded to nearest), so `hi` is the stored `A` rounded once, as a dense solver would hold
/// it, and the product reads half the data. The sums run in a fixed order (eight interleaved
/// partial sums per column), so the result has the same bits whichever instruction set the
/// dispatch picks.
pub(super) fn symv_lower_add(y: &mut [f64], hi: MatRef<'_, f64>, x: &[f64]) -> f64 {
    pulp::Arch::new().dispatch(Symv { y, hi, x })
}

/// The arguments of [`symv_lower_add`], as a [`pulp::WithSimd`] operation: its body is inlined
/// into the dispatcher's function compiled for the detected instruction set (AVX2 and FMA on
/// x86-64), where the compiler vectorizes the lane loops.
struct Symv<'a> {
    y: &'a mut [f64],
    hi: MatRef<'a, f64>,
    x: &'a [f64],
}

impl pulp::WithSimd for Symv<'_> {
    type Output = f64;

    // Inlined into the dispatcher, so that it is compiled for the dispatched instruction set.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> f64 {
        let Self { y, hi, x } = self;
        let mut norm_sq = 0.0;
        for j in 0..x.len() {
            norm_sq += symv_column(y, lower_column(hi, j), x, j);
        }
        norm_sq
    }
}

/// Rows `j..` of column `j` of a column-major matrix.
#[allow(clippy::inline_always)]
#[inline(always)]
fn lower_column(a: MatRef<'_, f64>, j: usize) -> &[f64] {
    &a.col(j).try_as_col_major().expect("owned matrices are column-major").as_slice()[j..]
}

/// Column `j` of `y += A x` for a symmetric matrix stored by its lower triangle: `h = A[j.., j]`.
/// Returns column `j`'s share of `‖A‖_F²` (`h₀² + 2 Σ h_i²`), with eight interleaved partial
/// sums in a fixed order.
#[allow(clippy::inline_always)]
#[inline(always)]
pub(super) fn symv_column(y: &mut [f64], h: &[f64], x: &[f64], j: usize) -> f64 {
    let xj = x[j];
    y[j] += h[0] * xj;
    let (ys, xs, hs) = (&mut y[j + 1..], &x[j + 1..], &h[1..]);
    let (mut acc, mut sq) = ([0.0; LANES], [0.0; LANES]);
    let whole = ys.len() / LANES * LANES;
    let chunks = ys[..whole]
        .chunks_exact_mut(LANES)
        .zip(xs[..whole].chunks_exact(LANES))
        .zip(hs[..whole].chunks_exact(LANES));
    for ((yc, xc), hc) in chunks {
        for lane in 0..LANES {
            yc[lane] += hc[lane] * xj;
            acc[lane] += hc[lane] * xc[lane];
            sq[lane] += hc[lane] * hc[lane];
        }
    }
    let (mut acc_tail, mut sq_tail) = (0.0, 0.0);
    for i in whole..ys.len() {
        ys[i] += hs[i] * xj;
        acc_tail += hs[i] * xs[i];
        sq_tail += hs[i] * hs[i];
    }
    y[j] += acc.iter().sum::<f64>() + acc_tail;
    h[0] * h[0] + 2.0 * (sq.iter().sum::<f64>() + sq_tail)
}
