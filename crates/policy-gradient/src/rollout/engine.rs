//! What the two simulation engines (`lockstep`: `N` trajectories, one per lane; `scalar`: one
//! at a time) share: a trajectory's record, the per-thread scratch, the run's settings, where
//! a continued trajectory stands, and the dot products of the sums.

use dynamics::{Environment, Lanes};
use wide::f64x4;

use super::batch::RolloutSpec;
use super::summarize::{Discounting, Sums};
use crate::policy::LinearGaussianPolicy;

/// One trajectory's record (features and score weights per step, one row per component),
/// from which its sums are formed once it ends; `Record<Vec<f64>>` may hold several, one per
/// lane ([`Record::zeros`]). The discounted weights `γ^h ε_hj/σ_j` are not recorded: the sums
/// form them from the weights ([`Discounting`](super::summarize::Discounting)).
pub(crate) struct Record<S = Vec<f64>> {
    /// `φ_h[i]` at `i·H + h`.
    pub(crate) features: S,
    /// `ε_hj/σ_j` at `j·H + h`.
    pub(crate) weights: S,
}

impl Record {
    /// `lanes` records of `n` features and `m` actions over `horizon` steps, one after another
    /// in each buffer, so that a lockstep step writes every lane's values through one slice.
    pub(crate) fn zeros(lanes: usize, n: usize, m: usize, horizon: usize) -> Self {
        Self { features: vec![0.0; lanes * n * horizon], weights: vec![0.0; lanes * m * horizon] }
    }

    /// Record `l` of those of [`Record::zeros`] with `n` features and `m` actions.
    pub(crate) fn lane(&self, l: usize, n: usize, m: usize, horizon: usize) -> Record<&[f64]> {
        let (f, w) = blocks(l, n, m, horizon);
        Record { features: &self.features[f], weights: &self.weights[w] }
    }

    /// [`Record::lane`], to be written.
    pub(crate) fn lane_mut(&mut self, l: usize, n: usize, m: usize, horizon: usize) -> Record<&mut [f64]> {
        let (f, w) = blocks(l, n, m, horizon);
        Record { features: &mut self.features[f], weights: &mut self.weights[w] }
    }
}

/// Where record `l` lies in the feature buffer and in the weight buffer of [`Record::zeros`].
fn blocks(l: usize, n: usize, m: usize, horizon: usize) -> (std::ops::Range<usize>, std::ops::Range<usize>) {
    let (f, w) = (n * horizon, m * horizon);
    (l * f..(l + 1) * f, l * w..(l + 1) * w)
}

/// Per-thread scratch of a rollout: the environment's scratch, the state, features, action
/// and noise buffers for one trajectory and for `N` lanes, and one record per lane (`N = 1`,
/// without lane buffers, for one trajectory at a time).
pub(crate) struct Scratch<S, const N: usize> {
    pub(crate) env: S,
    pub(crate) x: Vec<f64>,
    pub(crate) phi: Vec<f64>,
    pub(crate) a: Vec<f64>,
    pub(crate) noise: Vec<f64>,
    /// The process noise's standard normal draws of one step (`Environment::disturbance_dim`).
    pub(crate) xi: Vec<f64>,
    pub(crate) lx: Vec<Lanes<N>>,
    pub(crate) lphi: Vec<Lanes<N>>,
    pub(crate) la: Vec<Lanes<N>>,
    /// One record per lane ([`Record::zeros`]).
    pub(crate) records: Record,
    /// The discounts of the sums (the rollout's `γ`).
    pub(crate) discounting: Discounting,
}

impl<S, const N: usize> Scratch<S, N> {
    /// Scratch for `n` features and the horizon and discount of `spec` on `env` (the lane
    /// buffers only if `lanes`).
    pub(crate) fn new<E: Environment<Scratch = S> + ?Sized>(
        env: &E,
        n: usize,
        spec: &RolloutSpec,
        lanes: bool,
    ) -> Self {
        let horizon = spec.horizon;
        let (p, m) = (env.state_dim(), env.action_dim());
        let width = usize::from(lanes);
        Self {
            env: env.scratch(),
            x: vec![0.0; p],
            phi: vec![0.0; n],
            a: vec![0.0; m],
            noise: vec![0.0; p.max(m)],
            xi: vec![0.0; env.disturbance_dim()],
            lx: vec![Lanes::default(); width * p],
            lphi: vec![Lanes::default(); width * n],
            la: vec![Lanes::default(); width * m],
            records: Record::zeros(N, n, m, horizon),
            discounting: Discounting::new(spec.gamma, horizon),
        }
    }
}

/// Component `i`'s first `steps` entries of a record with rows of length `horizon`.
#[inline]
pub(crate) fn row(buffer: &[f64], i: usize, horizon: usize, steps: usize) -> &[f64] {
    &buffer[i * horizon..i * horizon + steps]
}

/// `Σ_h a_h b_h` with four interleaved partial sums (a fixed order, so the same bits on every
/// machine, and one the compiler can keep in vector registers).
#[inline]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    dots(a, [b])[0]
}

/// [`dot`] of `a` with each of `K` vectors of its length, in one pass: every product is
/// [`dot`]'s, in [`dot`]'s order (so the same bits), and the `K` sums are independent chains of
/// additions, which the processor overlaps where one [`dot`] at a time waits on each addition.
///
/// The four partial sums of each are one `f64x4`, so that each chunk is one vector multiply
/// and add per vector: written on `[f64; 4]`s, the compiler vectorized across the `K` sums
/// instead, in two-lane halves with a shuffle per product, and the sums took 2.5–3 times as
/// long (docs/performance.md).
#[inline]
pub(crate) fn dots<const K: usize>(a: &[f64], b: [&[f64]; K]) -> [f64; K] {
    let (xs, a_tail) = a.as_chunks::<4>();
    let b = b.map(|b| b[..a.len()].as_chunks::<4>());
    let mut acc = [f64x4::ZERO; K];
    for (c, x) in xs.iter().enumerate() {
        let x = f64x4::from(*x);
        for k in 0..K {
            acc[k] += x * f64x4::from(b[k].0[c]);
        }
    }
    std::array::from_fn(|k| {
        let tail: f64 = a_tail.iter().zip(b[k].1).map(|(x, y)| x * y).sum();
        let acc = acc[k].to_array();
        (acc[0] + acc[2]) + (acc[1] + acc[3]) + tail
    })
}

/// A rollout's every trajectory shares: the environment, the policy, and the batch's settings
/// ([`RolloutSpec`]), apart from the output buffers.
pub(crate) struct Run<'a, E: ?Sized, F> {
    pub(crate) env: &'a E,
    pub(crate) policy: &'a LinearGaussianPolicy<F>,
    pub(crate) spec: RolloutSpec,
}

impl<E: ?Sized, F> Clone for Run<'_, E, F> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<E: ?Sized, F> Copy for Run<'_, E, F> {}

/// Where a trajectory stands when it is continued: the step it is at, its discount and its
/// sums so far.
#[derive(Clone, Copy)]
pub(crate) struct Partial {
    pub(crate) step: usize,
    pub(crate) discount: f64,
    pub(crate) sums: Sums,
}
