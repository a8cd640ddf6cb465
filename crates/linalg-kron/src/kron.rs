//! Kronecker products and the column-major `vec` operator.
//!
//! Conventions (SPEC.md §1): `vec(X)` stacks the columns of `X`, so entry `(i, j)` of an
//! `r × c` matrix sits at index `i + j·r`. With that convention
//!
//! ```text
//! vec(A X B) = (Bᵀ ⊗ A) vec(X),
//! ```
//!
//! which is how every Kronecker-structured product in PG-ELLA is applied without forming the
//! product: `(s sᵀ ⊗ Γ) vec(L) = vec(Γ L s sᵀ)`.
//!
//! The `*_into` functions take views, write into a caller-provided output and allocate
//! nothing; the plain functions allocate their result.

use faer::linalg::matmul::matmul;
use faer::{Accum, ColMut, ColRef, Mat, MatMut, MatRef, Par};

/// Writes `vec(x)` (columns of `x` stacked) into `dst`.
///
/// # Panics
/// If `dst.nrows() != x.nrows() * x.ncols()`.
#[track_caller]
pub fn vec_into(mut dst: ColMut<'_, f64>, x: MatRef<'_, f64>) {
    let (r, c) = (x.nrows(), x.ncols());
    assert!(dst.nrows() == r * c, "vec_into: dst has {} rows, expected {}", dst.nrows(), r * c);
    for j in 0..c {
        for i in 0..r {
            dst[i + j * r] = x[(i, j)];
        }
    }
}

/// Writes `unvec(v)`, the inverse of [`vec_into`], into `dst` (its shape gives the shape).
///
/// # Panics
/// If `v.nrows() != dst.nrows() * dst.ncols()`.
#[track_caller]
pub fn unvec_into(mut dst: MatMut<'_, f64>, v: ColRef<'_, f64>) {
    let (r, c) = (dst.nrows(), dst.ncols());
    assert!(v.nrows() == r * c, "unvec_into: v has {} rows, expected {}", v.nrows(), r * c);
    for j in 0..c {
        for i in 0..r {
            dst[(i, j)] = v[i + j * r];
        }
    }
}

/// `vec(x)`, allocating.
pub fn vec(x: MatRef<'_, f64>) -> faer::Col<f64> {
    let mut v = faer::Col::zeros(x.nrows() * x.ncols());
    vec_into(v.as_mut(), x);
    v
}

/// `vec(x)` as a plain `Vec`: the entries column by column, entry `(i, j)` at `i + j·r`. The
/// workspace's one column-major flattening (checkpoints, snapshots and the lasso's Gram form
/// store matrices this way); [`MatRef::from_column_major_slice`] reads one back.
pub fn column_major(x: MatRef<'_, f64>) -> Vec<f64> {
    x.col_iter().flat_map(|c| c.iter().copied()).collect()
}

/// The `nrows × ncols` matrix whose `vec` is `v`, allocating.
///
/// # Panics
/// If `v.nrows() != nrows * ncols`.
#[track_caller]
pub fn unvec(v: ColRef<'_, f64>, nrows: usize, ncols: usize) -> Mat<f64> {
    let mut x = Mat::zeros(nrows, ncols);
    unvec_into(x.as_mut(), v);
    x
}

/// Writes the Kronecker product `a ⊗ b` into `dst`
/// (`dst` is `a.nrows()·b.nrows() × a.ncols()·b.ncols()`; block `(i, j)` is `a_ij · b`).
///
/// # Panics
/// If `dst` has the wrong shape.
#[track_caller]
pub fn kron_into(dst: MatMut<'_, f64>, a: MatRef<'_, f64>, b: MatRef<'_, f64>) {
    assert!(
        dst.nrows() == a.nrows() * b.nrows() && dst.ncols() == a.ncols() * b.ncols(),
        "kron_into: dst is {}×{}, expected {}×{}",
        dst.nrows(),
        dst.ncols(),
        a.nrows() * b.nrows(),
        a.ncols() * b.ncols()
    );
    faer::linalg::kron::kron(dst, a, b);
}

/// The Kronecker product `a ⊗ b`, allocating.
pub fn kron(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let mut dst = Mat::zeros(a.nrows() * b.nrows(), a.ncols() * b.ncols());
    kron_into(dst.as_mut(), a, b);
    dst
}

/// Writes `a · x · b` into `dst`, which is `unvec((bᵀ ⊗ a) vec(x))`, without forming the
/// Kronecker product. `work` is `a.nrows() × x.ncols()` scratch.
///
/// Cost: `O(r_a·r_x·c_x + r_a·c_x·c_b)` instead of the `O(r_a c_b · r_x c_x)` of the explicit
/// product.
///
/// # Panics
/// If the shapes do not chain.
#[track_caller]
pub fn kron_apply_into(
    dst: MatMut<'_, f64>,
    a: MatRef<'_, f64>,
    x: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    mut work: MatMut<'_, f64>,
) {
    assert!(
        a.ncols() == x.nrows(),
        "kron_apply_into: a is {}×{} but x has {} rows",
        a.nrows(),
        a.ncols(),
        x.nrows()
    );
    assert!(
        x.ncols() == b.nrows(),
        "kron_apply_into: x has {} columns but b has {} rows",
        x.ncols(),
        b.nrows()
    );
    assert!(
        work.nrows() == a.nrows() && work.ncols() == x.ncols(),
        "kron_apply_into: work must be {}×{}",
        a.nrows(),
        x.ncols()
    );
    assert!(
        dst.nrows() == a.nrows() && dst.ncols() == b.ncols(),
        "kron_apply_into: dst must be {}×{}",
        a.nrows(),
        b.ncols()
    );
    matmul(work.rb_mut(), Accum::Replace, a, x, 1.0, Par::Seq);
    matmul(dst, Accum::Replace, work.rb(), b, 1.0, Par::Seq);
}

/// `a · x · b`, i.e. `unvec((bᵀ ⊗ a) vec(x))`, allocating.
#[track_caller]
pub fn kron_apply(a: MatRef<'_, f64>, x: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let mut work = Mat::zeros(a.nrows(), x.ncols());
    let mut dst = Mat::zeros(a.nrows(), b.ncols());
    kron_apply_into(dst.as_mut(), a, x, b, work.as_mut());
    dst
}

/// `(p ⊗ q) v` for a vector `v` of length `p.ncols()·q.ncols()`, computed as
/// `vec(q · unvec(v) · pᵀ)` without forming the product, allocating.
#[track_caller]
pub fn kron_matvec(p: MatRef<'_, f64>, q: MatRef<'_, f64>, v: ColRef<'_, f64>) -> faer::Col<f64> {
    assert!(
        v.nrows() == p.ncols() * q.ncols(),
        "kron_matvec: v has {} rows, expected {}",
        v.nrows(),
        p.ncols() * q.ncols()
    );
    let x = unvec(v, q.ncols(), p.ncols());
    vec(kron_apply(q, x.as_ref(), p.transpose()).as_ref())
}

use faer::reborrow::{Reborrow, ReborrowMut};

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn mat_strategy(max: usize) -> impl Strategy<Value = Mat<f64>> {
        (1..=max, 1..=max).prop_flat_map(|(r, c)| {
            proptest::collection::vec(-3.0..3.0f64, r * c)
                .prop_map(move |v| Mat::from_fn(r, c, |i, j| v[i + j * r]))
        })
    }

    fn max_abs_diff(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
        assert_eq!((a.nrows(), a.ncols()), (b.nrows(), b.ncols()));
        let mut m = 0.0f64;
        for j in 0..a.ncols() {
            for i in 0..a.nrows() {
                m = m.max((a[(i, j)] - b[(i, j)]).abs());
            }
        }
        m
    }

    #[test]
    fn vec_is_column_major() {
        let x = faer::mat![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]];
        let v = vec(x.as_ref());
        let got: Vec<f64> = (0..6).map(|i| v[i]).collect();
        assert_eq!(got, vec![1.0, 4.0, 2.0, 5.0, 3.0, 6.0]);
        assert_eq!(unvec(v.as_ref(), 2, 3), x);
        assert_eq!(column_major(x.as_ref()), got);
        assert_eq!(MatRef::from_column_major_slice(&got, 2, 3), x.as_ref());
        // A view with a row stride flattens by its logical layout.
        assert_eq!(column_major(x.transpose()), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    }

    #[test]
    fn kron_block_layout() {
        let a = faer::mat![[1.0, 2.0], [3.0, 4.0]];
        let b = faer::mat![[0.0, 5.0], [6.0, 7.0]];
        let c = kron(a.as_ref(), b.as_ref());
        // Block (1, 0) is a_10 · b = 3 b.
        assert_eq!(c[(2, 1)], 15.0);
        assert_eq!(c[(3, 0)], 18.0);
        assert_eq!(c[(1, 3)], 14.0);
    }

    proptest! {
        #[test]
        fn vec_axb_identity((a, x, b) in (1usize..5, 1usize..5, 1usize..5, 1usize..5).prop_flat_map(|(r, s, t, u)| {
            let m = |r: usize, c: usize| proptest::collection::vec(-2.0..2.0f64, r * c)
                .prop_map(move |v| Mat::from_fn(r, c, |i, j| v[i + j * r]));
            (m(r, s), m(s, t), m(t, u))
        })) {
            // vec(A X B) = (Bᵀ ⊗ A) vec(X), against the explicit product.
            let lhs = vec(kron_apply(a.as_ref(), x.as_ref(), b.as_ref()).as_ref());
            let big = kron(b.transpose(), a.as_ref());
            let rhs = &big * vec(x.as_ref());
            for i in 0..lhs.nrows() {
                prop_assert!((lhs[i] - rhs[i]).abs() <= 1e-12 * (1.0 + rhs[i].abs()));
            }
        }

        #[test]
        fn mixed_product_and_transpose(a in mat_strategy(3), b in mat_strategy(3), c in mat_strategy(3), d in mat_strategy(3)) {
            // (A ⊗ B)ᵀ = Aᵀ ⊗ Bᵀ.
            let t = kron(a.as_ref(), b.as_ref()).transpose().to_owned();
            prop_assert!(max_abs_diff(t.as_ref(), kron(a.transpose(), b.transpose()).as_ref()) <= 1e-14);
            // (A ⊗ B)(C ⊗ D) = (AC) ⊗ (BD) whenever the products are defined.
            if a.ncols() == c.nrows() && b.ncols() == d.nrows() {
                let lhs = kron(a.as_ref(), b.as_ref()) * kron(c.as_ref(), d.as_ref());
                let rhs = kron((&a * &c).as_ref(), (&b * &d).as_ref());
                prop_assert!(max_abs_diff(lhs.as_ref(), rhs.as_ref()) <= 1e-11);
            }
        }

        #[test]
        fn kron_matvec_matches_explicit(p in mat_strategy(4), q in mat_strategy(4), seed in any::<u64>()) {
            let n = p.ncols() * q.ncols();
            let v = faer::Col::from_fn(n, |i| ((seed.wrapping_add(i as u64) % 17) as f64) - 8.0);
            let fast = kron_matvec(p.as_ref(), q.as_ref(), v.as_ref());
            let slow = kron(p.as_ref(), q.as_ref()) * &v;
            for i in 0..fast.nrows() {
                prop_assert!((fast[i] - slow[i]).abs() <= 1e-11 * (1.0 + slow[i].abs()));
            }
        }

        #[test]
        fn unvec_inverts_vec(x in mat_strategy(6)) {
            let v = vec(x.as_ref());
            prop_assert_eq!(unvec(v.as_ref(), x.nrows(), x.ncols()), x);
        }
    }
}
