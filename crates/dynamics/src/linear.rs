//! A linear system `ẋ = Ax + Bu`: the ground truth for estimator tests, whose flow is known
//! exactly (`exp(At)`).

use faer::Mat;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::lanes::{Real, dot};
use crate::system::{System, derivative_from_eval};
use crate::task::Task;

/// `ẋ = Ax + Bu`, with `a` and `b` stored by rows (SPEC.md §4 names).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinearSystem {
    /// `A`, `p × p`, by rows.
    pub a: Vec<Vec<f64>>,
    /// `B`, `p × m`, by rows.
    pub b: Vec<Vec<f64>>,
}

impl LinearSystem {
    /// `A` and `B` from faer matrices.
    pub fn from_matrices(a: &Mat<f64>, b: &Mat<f64>) -> Self {
        assert!(a.nrows() == a.ncols() && b.nrows() == a.nrows(), "A must be p × p and B p × m");
        let rows =
            |m: &Mat<f64>| (0..m.nrows()).map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect()).collect();
        Self { a: rows(a), b: rows(b) }
    }

    /// `A` as a matrix.
    pub fn a_matrix(&self) -> Mat<f64> {
        Mat::from_fn(self.a.len(), self.a.len(), |i, j| self.a[i][j])
    }

    /// `B` as a matrix.
    pub fn b_matrix(&self) -> Mat<f64> {
        Mat::from_fn(self.b.len(), self.b.first().map_or(0, Vec::len), |i, j| self.b[i][j])
    }

    /// A damped oscillator `p̈ = −ω² p − 2ζω ṗ + u`, task `seed`, from the default
    /// [`OscillatorRanges`] (the `linear` domain's tasks).
    pub fn sample_oscillator(seed: u64) -> Task<Self> {
        OscillatorRanges::default().sample(seed).expect("the default ranges are valid")
    }
}

/// The `linear` domain: damped oscillators `p̈ = −ω² p − 2ζω ṗ + u` with `ω` and `ζ` drawn
/// from ranges. A small, fast domain whose linearization is exact, so that its LQR is the
/// optimal linear controller; a good first experiment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OscillatorRanges {
    /// Natural frequency `ω ∈ [0.5, 2]` rad/s.
    pub omega: [f64; 2],
    /// Damping ratio `ζ ∈ [0.05, 0.5]`.
    pub zeta: [f64; 2],
    /// Time step (0.05 s: 150 steps span 7.5 s, one to five periods).
    pub dt: f64,
}

impl Default for OscillatorRanges {
    fn default() -> Self {
        Self { omega: [0.5, 2.0], zeta: [0.05, 0.5], dt: 0.05 }
    }
}

impl OscillatorRanges {
    /// Draws a task, deterministically from `seed`: the state `(p, ṗ)` starts near `(1, 0)`
    /// (`σ_0 = (0.1, 0.1)`), the goal is the origin, and the episode ends if `|p|` or `|ṗ|`
    /// exceeds 100.
    ///
    /// # Errors
    /// [`Error::InvalidRange`](crate::Error) or [`Error::InvalidParameter`](crate::Error) for
    /// ranges that are not finite, reversed, or negative (see [`OscillatorRanges::check`]).
    pub fn sample(&self, seed: u64) -> crate::Result<Task<LinearSystem>> {
        self.check()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let w = rng.random_range(self.omega[0]..=self.omega[1]);
        let zeta = rng.random_range(self.zeta[0]..=self.zeta[1]);
        Ok(Task {
            system: LinearSystem {
                a: vec![vec![0.0, 1.0], vec![-w * w, -2.0 * zeta * w]],
                b: vec![vec![0.0], vec![1.0]],
            },
            dt: self.dt,
            substeps: 1,
            goal: vec![0.0, 0.0],
            initial_mean: vec![1.0, 0.0],
            initial_std: vec![0.1, 0.1],
            bounds: vec![100.0, 100.0],
            reward: crate::task::NegativeDistance,
        })
    }

    /// Checks the ranges: `ω > 0`, `ζ ≥ 0`, each finite with `low ≤ high`, and
    /// `0 < dt ≤` [`MAX_DT`](crate::MAX_DT).
    ///
    /// # Errors
    /// The first range or parameter that fails, by name.
    pub fn check(&self) -> crate::Result<()> {
        use crate::error::{Sign, range, time_step};
        range("omega", self.omega, Sign::Positive)?;
        range("zeta", self.zeta, Sign::NonNegative)?;
        time_step(self.dt, crate::MAX_DT)
    }
}

impl LinearSystem {
    #[allow(clippy::inline_always)] // inlined into each RK4 stage
    #[inline(always)]
    fn eval<T: Real>(&self, x: &[T], u: &[T], dx: &mut [T]) {
        for (i, out) in dx.iter_mut().enumerate() {
            let ax = dot(&self.a[i], x);
            let bu = dot(&self.b[i], u);
            *out = ax + bu;
        }
    }
}

impl System for LinearSystem {
    #[inline]
    fn state_dim(&self) -> usize {
        self.a.len()
    }
    #[inline]
    fn action_dim(&self) -> usize {
        self.b.first().map_or(0, Vec::len)
    }
    derivative_from_eval!();
}
