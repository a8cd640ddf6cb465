//! Lockstep arithmetic: the same elementwise code for one trajectory (`f64`) and for `N`
//! trajectories side by side ([`Lanes<N>`](Lanes), structure of arrays: [`F64x8`] fills one
//! AVX-512 register, [`F64x16`] two).
//!
//! The systems write their derivatives once, generically over [`Real`]. [`Real`] offers only
//! IEEE-754 basic operations (`+ − × ÷ √`, which are correctly rounded, and Rust never fuses
//! them into FMAs) and [`Real::sincos`], whose lane version gives the same bits as
//! `libm::sincos`. So lane `l` of a lockstep computation is bit-identical to the same
//! computation on `f64` alone, on every instruction set the compiler targets; the tests check
//! it on every system.

// Every operation here is a handful of instructions inside the integrator's innermost loop; a
// call per operation would keep the lanes out of registers.
#![allow(clippy::inline_always)]

use std::ops::{Add, Div, Mul, Neg, Sub};

use wide::{f64x8, i64x8, u64x8};

/// Trajectories stepped together by default: one [`F64x8`] (a system may ask for another
/// width, [`System::lanes`](crate::System::lanes)).
pub const LANES: usize = 8;

/// The numbers a system's derivative is written in: `f64` for one trajectory, [`Lanes<N>`](Lanes)
/// for `N` of them in lockstep.
pub trait Real:
    Copy
    + Send
    + Sync
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + crate::system::Derivative
{
    /// `v` in every lane.
    fn splat(v: f64) -> Self;
    /// The square root, correctly rounded.
    #[must_use]
    fn sqrt(self) -> Self;
    /// `(sin x, cos x)`, bit for bit `libm::sincos` in every lane.
    fn sincos(self) -> (Self, Self);
    /// NaN in each lane where `pivot` is not positive (or is NaN), `self` elsewhere.
    #[must_use]
    fn nan_unless_positive(self, pivot: Self) -> Self;
}

impl Real for f64 {
    #[inline(always)]
    fn splat(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn sincos(self) -> (Self, Self) {
        libm::sincos(self)
    }
    #[inline(always)]
    fn nan_unless_positive(self, pivot: Self) -> Self {
        if pivot > 0.0 { self } else { f64::NAN }
    }
}

/// `N` `f64`s operated on elementwise; the compiler keeps them in vector registers.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(align(64))]
pub struct Lanes<const N: usize>(pub [f64; N]);

/// Eight lanes, one AVX-512 register: the default width.
pub type F64x8 = Lanes<8>;

/// Sixteen lanes, two AVX-512 registers: for a derivative whose long chains of dependent
/// operations (the three-link cart-pole's solve) leave one vector's units idle while it waits,
/// two independent vectors keep them busy.
pub type F64x16 = Lanes<16>;

impl<const N: usize> Default for Lanes<N> {
    fn default() -> Self {
        Self([0.0; N])
    }
}

/// `[e(0), …, e(N − 1)]` (of `f64`s, lane masks or integers) by a plain loop over the lanes
/// (`N` is the width of the function it expands in), which the compiler turns into one vector
/// instruction per operation.
macro_rules! each {
    ($zero:expr, |$l:ident| $e:expr) => {{
        let mut out = [$zero; N];
        for $l in 0..N {
            out[$l] = $e;
        }
        out
    }};
}

/// Lanes `8k … 8k + 7` of `v`.
#[inline(always)]
fn eight<T: Copy, const N: usize>(v: &[T; N], k: usize) -> [T; 8] {
    v.as_chunks::<8>().0[k]
}

/// `chunk(k)` for each eight lanes `8k … 8k + 7` (one `wide` vector), `lane(l)` for any
/// remaining lanes one at a time.
#[inline(always)]
fn by_eights<T: Copy + Default, const N: usize>(
    chunk: impl Fn(usize) -> [T; 8],
    lane: impl Fn(usize) -> T,
) -> [T; N] {
    let mut out = [T::default(); N];
    let (o8, rest) = out.as_chunks_mut::<8>();
    let done = 8 * o8.len();
    for (k, o) in o8.iter_mut().enumerate() {
        *o = chunk(k);
    }
    for (i, o) in rest.iter_mut().enumerate() {
        *o = lane(done + i);
    }
    out
}

/// `Lanes` of `e(l)` for every lane `l`.
macro_rules! lanewise {
    (|$l:ident| $e:expr) => {
        Lanes(each!(0.0, |$l| $e))
    };
}

/// A lane mask: all ones where a condition holds, zero elsewhere, so that selecting is a
/// blend and never a branch. Every mask is made here, from comparisons and their bitwise
/// combinations, so each lane is all ones or all zeros: a blend reads only a lane's sign bit,
/// a bitwise selection (of the lanes beyond the last whole eight, or in `wide` without SSE4.1)
/// every bit, and on such masks the two agree.
///
/// The masks are compared and combined eight lanes at a time as `wide` vectors: built from
/// `bool`s lane by lane, the compiler packed each eight-lane mask into one narrow vector and
/// unpacked it again for every select, which on AVX2 cost the three-link cart-pole 4% of its
/// instructions (docs/performance.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Mask<const N: usize>([u64; N]);

impl<const N: usize> Mask<N> {
    #[inline(always)]
    fn and(self, other: Self) -> Self {
        Self(each!(0, |l| self.0[l] & other.0[l]))
    }
    #[inline(always)]
    fn or(self, other: Self) -> Self {
        Self(each!(0, |l| self.0[l] | other.0[l]))
    }
    #[inline(always)]
    fn not(self) -> Self {
        Self(each!(0, |l| !self.0[l]))
    }
    /// Whether every lane is set.
    #[inline(always)]
    fn all(self) -> bool {
        let (eights, rest) = self.0.as_chunks::<8>();
        eights.iter().all(|m| f64x8::from_bits(u64x8::from(*m)).all()) && rest.iter().all(|&m| m == !0)
    }
}

impl<const N: usize> Lanes<N> {
    /// `f(l)` in each lane `l`.
    #[inline(always)]
    #[must_use]
    pub fn from_fn(f: impl Fn(usize) -> f64) -> Self {
        lanewise!(|l| f(l))
    }

    /// Lane `l` of `if_true` where `mask` is set, of `if_false` elsewhere, eight lanes at a
    /// time as one `wide` select (a blend).
    #[inline(always)]
    #[must_use]
    pub(crate) fn select(mask: Mask<N>, if_true: Self, if_false: Self) -> Self {
        Lanes(by_eights(
            |k| {
                let m = f64x8::from_bits(u64x8::from(eight(&mask.0, k)));
                m.select(f64x8::from(eight(&if_true.0, k)), f64x8::from(eight(&if_false.0, k))).to_array()
            },
            |l| f64::from_bits((mask.0[l] & if_true.0[l].to_bits()) | (!mask.0[l] & if_false.0[l].to_bits())),
        ))
    }

    /// `-self` where `mask` is set (the sign bit flipped, as negation does), `self` elsewhere.
    #[inline(always)]
    #[must_use]
    fn negate_where(self, mask: Mask<N>) -> Self {
        lanewise!(|l| f64::from_bits(self.0[l].to_bits() ^ (mask.0[l] & (1 << 63))))
    }

    /// The lanes where `self` is finite and within `bound` of `center` (`|x − center| ≤ bound`,
    /// false for NaN), as a bitmask: bit `l` for lane `l`. Eight lanes at a time, two vector
    /// comparisons each (as the arithmetic is, in `chunked`). At most 64 lanes.
    #[inline(always)]
    #[must_use]
    pub fn within(self, center: f64, bound: f64) -> u64 {
        const { assert!(N <= 64, "a bitmask holds at most 64 lanes") };
        let (chunks, rest) = self.0.as_chunks::<8>();
        let (c, b) = (f64x8::splat(center), f64x8::splat(bound));
        let mut mask = 0u64;
        for (k, v) in chunks.iter().enumerate() {
            let v = f64x8::from(*v);
            // Finite as `|v| < ∞` (false for NaN): one comparison, where `is_finite` takes four
            // integer operations.
            let inside = (v - c).abs().simd_le(b) & v.abs().simd_lt(f64x8::splat(f64::INFINITY));
            mask |= u64::from(inside.to_bitmask()) << (8 * k);
        }
        for (k, v) in rest.iter().enumerate() {
            let inside = v.is_finite() & ((v - center).abs() <= bound);
            mask |= u64::from(inside) << (8 * chunks.len() + k);
        }
        mask
    }

    /// The lanewise absolute value.
    #[inline(always)]
    #[must_use]
    pub fn abs(self) -> Self {
        lanewise!(|l| self.0[l].abs())
    }

    /// The lanewise magnitude of `self` with the sign of `sign`.
    #[inline(always)]
    #[must_use]
    pub fn copysign(self, sign: Self) -> Self {
        lanewise!(|l| self.0[l].copysign(sign.0[l]))
    }
}

/// `op` of `a` and `b` eight lanes at a time as one `wide::f64x8` (one AVX-512 register, two
/// AVX2 or four SSE2 ones), any remaining lanes one at a time with `scalar`, the same IEEE
/// operation. Written as a loop over the lanes, the arithmetic vectorized well inside a
/// derivative but not in the loops over a state's components around it (RK4's stages, the
/// bounds), where the compiler vectorized across the components instead and gathered each
/// lane's values one by one (docs/performance.md).
#[inline(always)]
fn chunked<const N: usize>(
    a: Lanes<N>,
    b: Lanes<N>,
    op: impl Fn(f64x8, f64x8) -> f64x8,
    scalar: impl Fn(f64, f64) -> f64,
) -> Lanes<N> {
    let mut out = [0.0; N];
    let (a8, a_rest) = a.0.as_chunks::<8>();
    let (b8, b_rest) = b.0.as_chunks::<8>();
    let (o8, o_rest) = out.as_chunks_mut::<8>();
    for ((o, a), b) in o8.iter_mut().zip(a8).zip(b8) {
        *o = op(f64x8::from(*a), f64x8::from(*b)).to_array();
    }
    for ((o, a), b) in o_rest.iter_mut().zip(a_rest).zip(b_rest) {
        *o = scalar(*a, *b);
    }
    Lanes(out)
}

macro_rules! binary {
    ($trait:ident, $method:ident, $op:tt) => {
        impl<const N: usize> $trait for Lanes<N> {
            type Output = Self;
            #[inline(always)]
            fn $method(self, rhs: Self) -> Self {
                chunked(self, rhs, |a, b| a $op b, |a, b| a $op b)
            }
        }
    };
}
binary!(Add, add, +);
binary!(Sub, sub, -);
binary!(Mul, mul, *);
binary!(Div, div, /);

impl<const N: usize> Neg for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        lanewise!(|l| -self.0[l])
    }
}

impl<const N: usize> Real for Lanes<N> {
    #[inline(always)]
    fn splat(v: f64) -> Self {
        Self([v; N])
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        chunked(self, self, |a, _| a.sqrt(), |a, _| a.sqrt())
    }
    #[inline(always)]
    fn sincos(self) -> (Self, Self) {
        sincos_lanes(self)
    }
    #[inline(always)]
    fn nan_unless_positive(self, pivot: Self) -> Self {
        lanewise!(|l| if pivot.0[l] > 0.0 { self.0[l] } else { f64::NAN })
    }
}

/// `Σ_i c_i v_i` in index order from `−0.0`, exactly as `f64`'s `Sum` adds.
#[inline(always)]
pub fn dot<T: Real>(c: &[f64], v: &[T]) -> T {
    c.iter().zip(v).fold(T::splat(-0.0), |acc, (c, v)| acc + T::splat(*c) * *v)
}

// fdlibm's constants (libm's rem_pio2, k_sin and k_cos), by their bits: 2/π, π/2 in three
// 33-bit parts with their tails, and the sine and cosine kernels' minimax coefficients.
const TO_INT: f64 = 1.5 / f64::EPSILON;
const INV_PIO2: f64 = f64::from_bits(0x3fe4_5f30_6dc9_c883);
const PIO2_1: f64 = f64::from_bits(0x3ff9_21fb_5440_0000);
const PIO2_1T: f64 = f64::from_bits(0x3dd0_b461_1a62_6331);
const PIO2_2: f64 = f64::from_bits(0x3dd0_b461_1a60_0000);
const PIO2_2T: f64 = f64::from_bits(0x3ba3_198a_2e03_7073);
const PIO2_3: f64 = f64::from_bits(0x3ba3_198a_2e00_0000);
const PIO2_3T: f64 = f64::from_bits(0x397b_839a_2520_49c1);
const S1: f64 = f64::from_bits(0xbfc5_5555_5555_5549);
const S2: f64 = f64::from_bits(0x3f81_1111_1110_f8a6);
const S3: f64 = f64::from_bits(0xbf2a_01a0_19c1_61d5);
const S4: f64 = f64::from_bits(0x3ec7_1de3_57b1_fe7d);
const S5: f64 = f64::from_bits(0xbe5a_e5e6_8a2b_9ceb);
const S6: f64 = f64::from_bits(0x3de5_d93a_5acf_d57c);
const C1: f64 = f64::from_bits(0x3fa5_5555_5555_554c);
const C2: f64 = f64::from_bits(0xbf56_c16c_16c1_5177);
const C3: f64 = f64::from_bits(0x3efa_01a0_19cb_1590);
const C4: f64 = f64::from_bits(0xbe92_7e4f_809c_52ad);
const C5: f64 = f64::from_bits(0x3e21_ee9e_bdb4_b1c4);
const C6: f64 = f64::from_bits(0xbda8_fae9_be88_38d4);

/// The smallest `|x|` whose high word exceeds `high`: `|x| ≤ w` in fdlibm's high-word tests
/// (`ix <= high`) is `|x| < hi(high + 1)`.
const fn above(high: u64) -> f64 {
    f64::from_bits((high + 1) << 32)
}

/// Lanewise `a < t`.
#[inline(always)]
fn below<const N: usize>(a: Lanes<N>, t: f64) -> Mask<N> {
    Mask(by_eights(
        |k| f64x8::from(eight(&a.0, k)).simd_lt(f64x8::splat(t)).to_bits().to_array(),
        |l| u64::from(a.0[l] < t).wrapping_neg(),
    ))
}

/// fdlibm's high-word tests on `|x|` (never negative, so its bits order as its values; NaN
/// and the infinities have a high word above every threshold): `ix == high`, `ix & 0xfffff ==
/// low` and `ix ≤ high`.
struct HighWord<const N: usize>([u64; N]);

impl<const N: usize> HighWord<N> {
    #[inline(always)]
    fn of(ax: Lanes<N>) -> Self {
        Self(each!(0, |l| ax.0[l].to_bits() >> 32))
    }
    #[inline(always)]
    fn is(&self, high: u64) -> Mask<N> {
        Mask(by_eights(
            |k| u64x8::from(eight(&self.0, k)).simd_eq(u64x8::splat(high)).to_array(),
            |l| u64::from(self.0[l] == high).wrapping_neg(),
        ))
    }
    /// The high word's low 20 bits (the mantissa's top) are `low`.
    #[inline(always)]
    fn low_bits_are(&self, low: u64) -> Mask<N> {
        Mask(by_eights(
            |k| {
                (u64x8::from(eight(&self.0, k)) & u64x8::splat(0xf_ffff))
                    .simd_eq(u64x8::splat(low))
                    .to_array()
            },
            |l| u64::from(self.0[l] & 0xf_ffff == low).wrapping_neg(),
        ))
    }
    /// `ix ≤ high` (as signed integers: a high word is below 2³²).
    #[inline(always)]
    fn at_most(&self, high: u64) -> Mask<N> {
        Mask(by_eights(
            |k| {
                let above =
                    u64x8::from(eight(&self.0, k)).cast_signed().simd_gt(i64x8::splat(high.cast_signed()));
                (!above).cast_unsigned().to_array()
            },
            |l| u64::from(self.0[l] <= high).wrapping_neg(),
        ))
    }
}

/// fdlibm's test `ex − ey > gap` on the biased exponents of `|x|` and of a reduced argument,
/// lanewise (the sign of `gap − (ex − ey)` spread over the lane).
#[inline(always)]
fn exponent_gap_exceeds<const N: usize>(ax: Lanes<N>, y: Lanes<N>, gap: i64) -> Mask<N> {
    Mask(each!(0, |l| {
        let ex = (ax.0[l].to_bits() >> 52).cast_signed();
        let ey = ((y.0[l].to_bits() >> 52) & 0x7ff).cast_signed();
        ((gap - (ex - ey)) >> 63).cast_unsigned()
    }))
}

/// fdlibm's kernels on the reduced argument `y0 + y1`: `k_sin` (with `iy = 0` where the
/// argument was not reduced, the lanes of `small`, 1 elsewhere; `None` where no lane was
/// reduced) and `k_cos`; `x` itself where it is tiny.
#[inline(always)]
fn kernels<const N: usize>(
    x: Lanes<N>,
    y0: Lanes<N>,
    y1: Lanes<N>,
    small: Option<Mask<N>>,
    tiny: Mask<N>,
) -> (Lanes<N>, Lanes<N>) {
    let splat = Lanes::<N>::splat;
    let z = y0 * y0;
    let zz = z * z;
    let rs = splat(S2) + z * (splat(S3) + z * splat(S4)) + z * zz * (splat(S5) + z * splat(S6));
    let vv = z * y0;
    let unreduced = y0 + vv * (splat(S1) + z * rs);
    let s = match small {
        None => unreduced,
        Some(small) => {
            Lanes::select(small, unreduced, y0 - ((z * (splat(0.5) * y1 - vv * rs) - y1) - vv * splat(S1)))
        }
    };
    let rc = z * (splat(C1) + z * (splat(C2) + z * splat(C3)))
        + zz * zz * (splat(C4) + z * (splat(C5) + z * splat(C6)));
    let hz = splat(0.5) * z;
    let wc = splat(1.0) - hz;
    let c = wc + (((splat(1.0) - wc) - hz) + (z * rc - y0 * y1));
    let s = Lanes::select(tiny, x, s);
    let c = Lanes::select(tiny, splat(1.0), c);
    (s, c)
}

/// `(sin x, cos x)` for each lane, with libm's algorithm (fdlibm's argument reduction by
/// `π/2` in up to three rounds, then its degree-13 sine and degree-14 cosine kernels), written
/// without a branch per lane: every lane computes every case and keeps its own by a select.
/// Bit for bit equal to `libm::sincos`, so its error is libm's (under 1 ulp);
/// `sincos_matches_libm` checks the bits on six million arguments. Only arguments beyond
/// `2²⁰ π/2` or not finite (never reached by a trajectory inside the bounds) take libm's own
/// path, one lane at a time.
#[inline(always)]
#[allow(clippy::similar_names)]
pub fn sincos_lanes<const N: usize>(x: Lanes<N>) -> (Lanes<N>, Lanes<N>) {
    let splat = Lanes::<N>::splat;
    let ax = x.abs();
    let small = below(ax, above(0x3fe9_21fb)); // |x| ≲ π/4: no reduction
    let tiny = below(ax, f64::from_bits(0x3e46_a09e << 32));
    if small.all() {
        // Every lane below π/4 (a pendulum near upright): the kernels alone, as in libm.
        return kernels(x, x, splat(0.0), None, tiny);
    }
    // fdlibm's direct reductions by ±1…±4 quadrants for |x| ≲ 9π/4, except next to a
    // multiple of π/2, where its medium case (up to three rounds) is taken.
    let ix = HighWord::of(ax);
    // fdlibm's `(ix & 0xfffff) == 0x921fb` (π/2, π and 2π, and high words below π/4 that
    // the small lanes ignore) and `ix == 0x4012d97c` (3π/2).
    let near_multiple = ix.low_bits_are(0x921fb).or(ix.is(0x4012_d97c));
    let quadrants = Lanes::select(
        ix.at_most(0x4002_d97c),
        splat(1.0),
        Lanes::select(
            ix.at_most(0x400f_6a7a),
            splat(2.0),
            Lanes::select(ix.at_most(0x4015_fdbc), splat(3.0), splat(4.0)),
        ),
    );
    let direct = near_multiple.not().and(ix.at_most(0x401c_463b));
    let direct_f_n = quadrants.copysign(x);
    // The first round (the direct cases are exactly this round with f_n = ±1…±4), then the
    // second and the third, each kept only where fdlibm takes it. Every lane reduced directly
    // (|x| ≲ 9π/4 away from multiples of π/2, the common case) takes one round and is inside
    // the medium range, so neither the rounded quotient nor the range is looked at.
    let first = |f_n: Lanes<N>| {
        let r1 = x - f_n * splat(PIO2_1);
        let w1 = f_n * splat(PIO2_1T);
        (r1, w1, r1 - w1)
    };
    let (f_n, (r, w, y0), medium) = if direct.all() {
        (direct_f_n, first(direct_f_n), None)
    } else {
        let rounded = (x * splat(INV_PIO2) + splat(TO_INT)) - splat(TO_INT);
        let f_n = Lanes::select(direct, direct_f_n, rounded);
        let (r1, w1, y01) = first(f_n);
        let r2 = r1 - f_n * splat(PIO2_2);
        let w2 = f_n * splat(PIO2_2T) - ((r1 - r2) - f_n * splat(PIO2_2));
        let y02 = r2 - w2;
        let r3 = r2 - f_n * splat(PIO2_3);
        let w3 = f_n * splat(PIO2_3T) - ((r2 - r3) - f_n * splat(PIO2_3));
        let y03 = r3 - w3;
        let second = direct.not().and(exponent_gap_exceeds(ax, y01, 16));
        let third = second.and(exponent_gap_exceeds(ax, y02, 49));
        let pick =
            |a: Lanes<N>, b: Lanes<N>, c: Lanes<N>| Lanes::select(third, c, Lanes::select(second, b, a));
        let medium = ix.at_most(0x4139_21fa); // unset for NaN
        (f_n, (pick(r1, r2, r3), pick(w1, w2, w3), pick(y01, y02, y03)), Some(medium))
    };
    let y1 = Lanes::select(small, splat(0.0), (r - y0) - w);
    let y0 = Lanes::select(small, x, y0);
    let quadrant: [u64; N] = each!(0, |l| (f_n.0[l] + TO_INT).to_bits() & 3 & !small.0[l]);
    let (s, c) = kernels(x, y0, y1, Some(small), tiny);
    // Quadrants 0…3: (s, c), (c, −s), (−s, −c), (−c, s).
    let swap = Mask(each!(0, |l| (quadrant[l] & 1).wrapping_neg()));
    let sin =
        Lanes::select(swap, c, s).negate_where(Mask(each!(0, |l| ((quadrant[l] >> 1) & 1).wrapping_neg())));
    let cos = Lanes::select(swap, s, c)
        .negate_where(Mask(each!(0, |l| (((quadrant[l] + 1) >> 1) & 1).wrapping_neg())));
    match medium {
        Some(medium) if !medium.all() => large(x, medium, sin, cos),
        _ => (sin, cos),
    }
}

/// libm's own `sincos` in the lanes outside `medium` (beyond `2²⁰ π/2`, or not finite).
#[cold]
#[inline(never)]
fn large<const N: usize>(
    x: Lanes<N>,
    medium: Mask<N>,
    mut sin: Lanes<N>,
    mut cos: Lanes<N>,
) -> (Lanes<N>, Lanes<N>) {
    for l in (0..N).filter(|&l| medium.0[l] == 0) {
        (sin.0[l], cos.0[l]) = libm::sincos(x.0[l]);
    }
    (sin, cos)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn check<const N: usize>(values: &[f64]) {
        for chunk in values.chunks(N) {
            let mut x = [0.0; N];
            x[..chunk.len()].copy_from_slice(chunk);
            let (s, c) = sincos_lanes(Lanes(x));
            for l in 0..chunk.len() {
                let (es, ec) = libm::sincos(x[l]);
                assert!(
                    s.0[l].to_bits() == es.to_bits() || (s.0[l].is_nan() && es.is_nan()),
                    "sin({:e}) = {:e}, libm {:e}",
                    x[l],
                    s.0[l],
                    es
                );
                assert!(
                    c.0[l].to_bits() == ec.to_bits() || (c.0[l].is_nan() && ec.is_nan()),
                    "cos({:e}) = {:e}, libm {:e}",
                    x[l],
                    c.0[l],
                    ec
                );
            }
        }
    }

    /// `within` is the one-lane test `x.is_finite() && |x − c| ≤ b` in every lane, on every
    /// edge: the bound itself, either side of it, ±0, infinities, NaN, and an infinite bound; in
    /// the eight-lane chunks and in the lanes after them.
    #[test]
    fn within_is_the_one_lane_test_in_every_lane() {
        let (c, b) = (0.5, 2.0);
        let edges = [
            2.5,
            -1.5,
            2.5f64.next_up(),
            (-1.5f64).next_down(),
            0.0,
            -0.0,
            7.0,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            let x: [f64; 16] = std::array::from_fn(|_| edges[rng.random_range(0..edges.len())]);
            for bound in [b, f64::INFINITY, 0.0] {
                let one = |v: f64| v.is_finite() && (v - c).abs() <= bound;
                let want8 = (0..8).fold(0u64, |m, l| m | (u64::from(one(x[l])) << l));
                assert_eq!(
                    Lanes::<8>(x[..8].try_into().unwrap()).within(c, bound),
                    want8,
                    "{x:?}, bound {bound}"
                );
                let want16 = (0..16).fold(0u64, |m, l| m | (u64::from(one(x[l])) << l));
                assert_eq!(Lanes(x).within(c, bound), want16, "{x:?}, bound {bound}");
                let want3 = (0..3).fold(0u64, |m, l| m | (u64::from(one(x[l])) << l));
                assert_eq!(
                    Lanes::<3>(x[..3].try_into().unwrap()).within(c, bound),
                    want3,
                    "{x:?}, bound {bound}"
                );
            }
        }
    }

    /// Bit-identical to libm: uniform arguments at every scale up to 2²⁰ π/2 and beyond, the
    /// neighbourhoods (±64 ulps) of every multiple of π/4 up to 64 π and of every threshold of
    /// fdlibm's case analysis, the doubles next to every multiple of π/2 below 2²⁰ π/2, tiny
    /// and subnormal arguments, zeros, infinities and NaN.
    #[test]
    fn sincos_matches_libm() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut values = Vec::new();
        for scale in [1e-9, 1e-4, 0.5, 1.0, 2.0, 4.0, 8.0, 30.0, 1e3, 1e5, 1.6e6, 1e7, 1e300] {
            for _ in 0..200_000 {
                values.push(rng.random_range(-scale..=scale));
            }
        }
        let mut around = |centre: f64| {
            for k in -64_i64..=64 {
                let v = f64::from_bits(centre.to_bits().wrapping_add_signed(k));
                values.push(v);
                values.push(-v);
            }
        };
        for k in 1..=256 {
            around(f64::from(k) * std::f64::consts::FRAC_PI_4);
        }
        for high in [
            0x3e46_a09e_u64,
            0x3fe9_21fb,
            0x3ff9_21fb,
            0x4002_d97c,
            0x4009_21fb,
            0x400f_6a7a,
            0x4012_d97c,
            0x4015_fdbc,
            0x4019_21fb,
            0x401c_463b,
            0x4139_21fb,
        ] {
            around(f64::from_bits(high << 32));
            around(f64::from_bits((high + 1) << 32));
        }
        // The doubles nearest to every multiple of π/2 below 2²⁰ π/2, where the reduction
        // cancels most and fdlibm's second and third rounds are taken.
        for k in 1..(1 << 20) {
            let v = f64::from(k) * std::f64::consts::FRAC_PI_2;
            for bits in [v.to_bits() - 1, v.to_bits(), v.to_bits() + 1] {
                values.push(f64::from_bits(bits));
            }
        }
        values.extend([
            0.0,
            -0.0,
            1e-310,
            -1e-310,
            f64::MIN_POSITIVE,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ]);
        check::<8>(&values);
        // Sixteen lanes: the same code at another width; rotated by five so that each argument
        // meets other neighbours in its vector.
        values.rotate_left(5);
        check::<16>(&values);
        // Twelve: one vector of eight and four lanes one at a time (the masks' and selects'
        // path for lanes beyond the last whole eight).
        values.rotate_left(3);
        check::<12>(&values);
    }
}
