//! Compensated (two-sum) accumulation of `hi + lo` pairs.

/// `hi + lo ← hi + lo + Σ_t w_t x_t` entrywise, with compensated (two-sum) additions, two terms
/// per pass (a revisit's removal and addition in one); then each pair is normalized, so that
/// `hi` is the sum rounded to nearest and `|lo| ≤ ulp(hi)/2`.
#[allow(clippy::inline_always)]
#[inline(always)]
pub(super) fn add_columns(hi: &mut [f64], lo: &mut [f64], terms: &[(f64, &[f64])]) {
    for pair in terms.chunks(2) {
        if let [(w0, x0), (w1, x1)] = pair {
            for (((h, l), &a), &b) in hi.iter_mut().zip(lo.iter_mut()).zip(*x0).zip(*x1) {
                two_sum_add(h, l, w0 * a);
                two_sum_add(h, l, w1 * b);
            }
        } else {
            let (w0, x0) = pair[0];
            for ((h, l), &a) in hi.iter_mut().zip(lo.iter_mut()).zip(x0) {
                two_sum_add(h, l, w0 * a);
            }
        }
    }
    for (h, l) in hi.iter_mut().zip(lo.iter_mut()) {
        (*h, *l) = two_sum(*h, *l);
    }
}

/// `(s, e)` with `s = fl(a + b)` and `s + e = a + b` exactly (Knuth's two-sum).
#[allow(clippy::inline_always)]
#[inline(always)]
pub(super) fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let sum = a + b;
    let virtual_b = sum - a;
    (sum, (a - (sum - virtual_b)) + (b - virtual_b))
}

/// `hi + lo ← hi + lo + x` without losing the rounding error of the addition (Knuth's two-sum).
// Always inlined, so that it is compiled with the instruction set of the dispatching caller.
#[allow(clippy::inline_always)]
#[inline(always)]
pub(super) fn two_sum_add(hi: &mut f64, lo: &mut f64, x: f64) {
    let sum = *hi + x;
    let virtual_x = sum - *hi;
    let error = (*hi - (sum - virtual_x)) + (x - virtual_x);
    *hi = sum;
    *lo += error;
}
