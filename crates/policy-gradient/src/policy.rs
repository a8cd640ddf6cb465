//! The linear-Gaussian policy `a = Θᵀφ(x) + ε`, `ε ~ N(0, diag(σ²))` (SPEC.md §1).

use dynamics::Real;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// A feature map `φ(x)` of the state `x` and the goal `g`: what a linear-Gaussian policy is
/// linear in. Written once over [`Real`], so that the lockstep rollouts compute it on eight
/// states at once with the same bits as on one (each lane must be the one-state value of that
/// lane; write it with the operations of [`Real`] and it is).
///
/// [`Features`] is the provided one (the paper's `[x − g, 1]` and `x − g`). Your own is a
/// small type:
///
/// ```
/// use dynamics::Real;
/// use policy_gradient::FeatureMap;
///
/// /// `[x − g, (x − g)², 1]`.
/// #[derive(Debug, Clone, Copy)]
/// struct Quadratic;
///
/// impl FeatureMap for Quadratic {
///     fn dim(&self, p: usize) -> usize {
///         2 * p + 1
///     }
///     fn write<T: Real>(&self, x: &[T], goal: &[f64], out: &mut [T]) {
///         let p = x.len();
///         for i in 0..p {
///             let e = x[i] - T::splat(goal[i]);
///             out[i] = e;
///             out[p + i] = e * e;
///         }
///         out[2 * p] = T::splat(1.0);
///     }
/// }
/// let mut phi = [0.0; 5];
/// Quadratic.write(&[1.0, 3.0], &[0.0, 1.0], &mut phi);
/// assert_eq!(phi, [1.0, 2.0, 1.0, 4.0, 1.0]);
/// ```
pub trait FeatureMap: Clone + Send + Sync {
    /// `n`, the number of features for a state of dimension `p`.
    fn dim(&self, p: usize) -> usize;

    /// Writes `φ(x)` into `out` (length [`FeatureMap::dim`] of `x.len()`); `goal` has the
    /// state's length.
    fn write<T: Real>(&self, x: &[T], goal: &[f64], out: &mut [T]);
}

/// The policy features `φ(x)` of the paper and of this crate's defaults.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Features {
    /// `φ(x) = [x − g, 1]`: goal-relative state plus a bias (the default; without the bias a
    /// linear policy cannot hold a mass-spring at a goal `⟨i, 0⟩ ≠ 0`).
    GoalRelativeWithBias,
    /// `φ(x) = x − g`.
    GoalRelative,
}

impl Features {
    /// `n`, the number of features for a state of dimension `p`.
    pub fn dim(self, p: usize) -> usize {
        FeatureMap::dim(&self, p)
    }

    /// Writes `φ(x)` into `out`.
    #[inline]
    pub fn write(self, x: &[f64], goal: &[f64], out: &mut [f64]) {
        FeatureMap::write(&self, x, goal, out);
    }
}

impl FeatureMap for Features {
    fn dim(&self, p: usize) -> usize {
        match self {
            Self::GoalRelativeWithBias => p + 1,
            Self::GoalRelative => p,
        }
    }

    #[inline]
    fn write<T: Real>(&self, x: &[T], goal: &[f64], out: &mut [T]) {
        for ((o, xi), gi) in out.iter_mut().zip(x).zip(goal) {
            *o = *xi - T::splat(*gi);
        }
        if *self == Self::GoalRelativeWithBias {
            out[x.len()] = T::splat(1.0);
        }
    }
}

/// A linear-Gaussian policy over `n` features and `m` action dimensions with parameters
/// `θ = vec(Θ) ∈ R^{n·m}`, column-major: column `j` of `Θ` (the weights of action `j`) is
/// `θ[j·n .. (j+1)·n]`. The features are any [`FeatureMap`]; by default the paper's
/// [`Features`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinearGaussianPolicy<F = Features> {
    /// The features.
    pub features: F,
    /// `n`.
    pub n: usize,
    /// `m`.
    pub m: usize,
    /// `θ = vec(Θ)`, length `n·m`.
    pub theta: Vec<f64>,
    /// Standard deviation of each action dimension, length `m`.
    pub sigma: Vec<f64>,
}

/// The smallest exploration standard deviation a policy may have: the Fisher information
/// carries `1/σ²`, which overflows below about 1e-154.
pub const MIN_SIGMA: f64 = 1e-150;

impl<F: FeatureMap> LinearGaussianPolicy<F> {
    /// The zero policy for states of dimension `p` and `m` actions, with standard deviations
    /// `sigma`.
    ///
    /// # Errors
    /// [`Error::InvalidPolicy`] if a standard deviation is not finite and positive.
    pub fn zeros(features: F, p: usize, sigma: Vec<f64>) -> Result<Self> {
        let n = features.dim(p);
        let m = sigma.len();
        let policy = Self { features, n, m, theta: vec![0.0; n * m], sigma };
        policy.check()?;
        Ok(policy)
    }

    /// `d = n·m`.
    pub fn dim(&self) -> usize {
        self.n * self.m
    }

    /// Checks that `θ` is finite with the right length and every `σ_j` finite and positive.
    ///
    /// # Errors
    /// [`Error::InvalidPolicy`].
    pub fn check(&self) -> Result<()> {
        if self.theta.len() != self.n * self.m || self.sigma.len() != self.m {
            return Err(Error::InvalidPolicy { what: "θ must have n·m entries and σ m" });
        }
        if self.theta.iter().any(|v| !v.is_finite()) {
            return Err(Error::InvalidPolicy { what: "θ has a non-finite entry" });
        }
        if self.sigma.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(Error::InvalidPolicy { what: "σ must be finite and positive" });
        }
        if self.sigma.iter().any(|s| *s < MIN_SIGMA) {
            return Err(Error::InvalidPolicy {
                what: "σ is below 1e-150: the scores ε/σ and the Fisher's 1/σ² would overflow",
            });
        }
        Ok(())
    }

    /// The mean action `μ = Θᵀφ` into `out` (length `m`).
    pub fn mean(&self, phi: &[f64], out: &mut [f64]) {
        for (j, o) in out.iter_mut().enumerate() {
            *o = self.theta[j * self.n..(j + 1) * self.n].iter().zip(phi).map(|(t, f)| t * f).sum();
        }
    }

    /// `log π(a | x)` given `φ(x)`.
    pub fn log_density(&self, phi: &[f64], a: &[f64]) -> f64 {
        let mut mu = vec![0.0; self.m];
        self.mean(phi, &mut mu);
        (0..self.m)
            .map(|j| {
                let z = (a[j] - mu[j]) / self.sigma[j];
                -0.5 * z * z - self.sigma[j].ln() - 0.5 * (2.0 * std::f64::consts::PI).ln()
            })
            .sum()
    }

    /// The score's weight per action, `w_j = (a_j − μ_j)/σ_j²` with `μ = Θᵀφ`, into `out`
    /// (length `m`): the score is `ψ = vec(φ wᵀ)`, so a trajectory's score sum is
    /// `vec(Σ_h φ_h w_hᵀ)`. The one formula of the score from an action: [`Self::score`] and
    /// `Batch::from_trajectories` use it. A rollout, which drew the action as `μ + σ ε`, uses
    /// `ε_j/σ_j`: the same weight in exact arithmetic, without the cancellation in `a − μ`.
    pub fn score_weights(&self, phi: &[f64], a: &[f64], out: &mut [f64]) {
        self.mean(phi, out);
        for ((w, &a), &sigma) in out.iter_mut().zip(a).zip(&self.sigma) {
            *w = (a - *w) / (sigma * sigma);
        }
    }

    /// The score `∇_θ log π(a | x) = vec(φ (a − Θᵀφ)ᵀ diag(σ⁻²))` into `out` (length `d`).
    pub fn score(&self, phi: &[f64], a: &[f64], out: &mut [f64]) {
        let mut w = vec![0.0; self.m];
        self.score_weights(phi, a, &mut w);
        for (j, &w) in w.iter().enumerate() {
            for (o, f) in out[j * self.n..(j + 1) * self.n].iter_mut().zip(phi) {
                *o = f * w;
            }
        }
    }

    /// The Hessian `∇²_θ log π = −blockdiag_j(φφᵀ/σ_j²)`, `d × d` column-major.
    pub fn hessian(&self, phi: &[f64]) -> Vec<f64> {
        let d = self.dim();
        let mut h = vec![0.0; d * d];
        for j in 0..self.m {
            let s2 = self.sigma[j] * self.sigma[j];
            for c in 0..self.n {
                for r in 0..self.n {
                    h[(j * self.n + r) + (j * self.n + c) * d] = -phi[r] * phi[c] / s2;
                }
            }
        }
        h
    }
}
