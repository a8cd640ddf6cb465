//! Gradient estimators over a batch, behind one trait, and PG-ELLA's Hessian estimate `Γ`.

use faer::Mat;
use faer::linalg::solvers::SolveLstsq;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::policy::{FeatureMap, LinearGaussianPolicy};
use crate::rollout::Batch;

/// What an estimator makes of a batch.
#[derive(Debug, Clone)]
pub struct Estimate {
    /// The direction to step along: the vanilla gradient (REINFORCE) or the natural gradient
    /// `w` (eNAC), length `d`.
    pub direction: Vec<f64>,
    /// The estimated Fisher information `F̂ = (1/N) Σ_i Ψ_i Ψ_iᵀ` of the trajectory scores
    /// (`d × d`), used by the KL-bounded step.
    pub fisher: Mat<f64>,
    /// The baseline the estimator subtracted (per component for REINFORCE; eNAC's is scalar
    /// and repeated).
    pub baseline: Vec<f64>,
}

/// A policy-gradient estimator PG-ELLA can be generic over.
pub trait Estimator: Send + Sync {
    /// Estimates a step direction from `batch`, of the `d` parameters its trajectories' score
    /// sums have (the sampling policy's, or in coefficient space the basis's `k`).
    ///
    /// # Errors
    /// [`Error`] for an empty batch, summaries of unequal sizes, non-finite summaries, or too
    /// few trajectories.
    fn estimate(&self, batch: &Batch) -> Result<Estimate>;
}

/// Checks `batch` and returns its parameter count `d`: the length of its first trajectory's
/// score sums, which every trajectory's must have.
fn check_batch(batch: &Batch) -> Result<usize> {
    if batch.is_empty() {
        return Err(Error::EmptyBatch);
    }
    if batch.spec.horizon == 0 {
        return Err(Error::Dimension { what: "the batch's horizon", got: 0, expected: 1 });
    }
    let d = batch.trajectories[0].score_sum.len();
    if d == 0 {
        return Err(Error::Dimension { what: "a trajectory's score sum", got: 0, expected: 1 });
    }
    for t in &batch.trajectories {
        // Summaries of unequal sizes (hand-built, or mixed from two policies) are refused here,
        // before any index into them. (The feature sums are checked where they are used, in
        // `hessian`.)
        for (what, got, expected) in [
            ("a trajectory's score sum", t.score_sum.len(), d),
            ("a trajectory's discounted score sum", t.discounted_score_sum.len(), d),
        ] {
            if got != expected {
                return Err(Error::Dimension { what, got, expected });
            }
        }
    }
    for (trajectory, t) in batch.trajectories.iter().enumerate() {
        if !(t.discounted_return.is_finite() && t.average_reward.is_finite()) {
            return Err(Error::NonFinite { trajectory, what: "return" });
        }
        if t.score_sum.iter().chain(&t.discounted_score_sum).any(|v| !v.is_finite()) {
            return Err(Error::NonFinite { trajectory, what: "score" });
        }
        if t.feature_outer.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFinite { trajectory, what: "features" });
        }
    }
    Ok(d)
}

/// `F = (1/N) Σ_i ψ_i ψ_iᵀ`, accumulated in trajectory order. Entry `(r, c)` adds
/// `ψ_r ψ_c / N` and entry `(c, r)` adds `ψ_c ψ_r / N`, the same bits, so only the lower
/// triangle is summed and then mirrored.
fn fisher_of(scores: &[&[f64]], d: usize) -> Mat<f64> {
    let count = scores.len() as f64;
    let mut lower = vec![0.0; d * d];
    for psi in scores {
        let psi = &psi[..d];
        for (c, &pc) in psi.iter().enumerate() {
            for (f, &pr) in lower[c * d + c..(c + 1) * d].iter_mut().zip(&psi[c..]) {
                *f += pr * pc / count;
            }
        }
    }
    Mat::from_fn(d, d, |r, c| if r >= c { lower[c * d + r] } else { lower[r * d + c] })
}

/// Episodic REINFORCE (Williams 1992) with the optimal per-component baseline of Peters and
/// Schaal (2008): with `Ψ_i = Σ_h ψ_h` and return `R_i`,
/// `b_j = Σ_i Ψ_ij² R_i / Σ_i Ψ_ij²` and `ĝ_j = (1/N) Σ_i Ψ_ij (R_i − b_j)`.
///
/// ## Reference
/// R. J. Williams, "Simple statistical gradient-following algorithms for connectionist
/// reinforcement learning", Machine Learning 8, 1992; J. Peters and S. Schaal, "Reinforcement
/// learning of motor skills with policy gradients", Neural Networks 21(4), 2008.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Reinforce;

impl Estimator for Reinforce {
    fn estimate(&self, batch: &Batch) -> Result<Estimate> {
        let d = check_batch(batch)?;
        let count = batch.len() as f64;
        let mut baseline = vec![0.0; d];
        let mut direction = vec![0.0; d];
        for j in 0..d {
            let (mut num, mut den) = (0.0, 0.0);
            for t in &batch.trajectories {
                let psi = t.score_sum[j];
                num += psi * psi * t.discounted_return;
                den += psi * psi;
            }
            baseline[j] = if den > 0.0 { num / den } else { 0.0 };
            direction[j] = batch
                .trajectories
                .iter()
                .map(|t| t.score_sum[j] * (t.discounted_return - baseline[j]))
                .sum::<f64>()
                / count;
        }
        let scores: Vec<&[f64]> = batch.trajectories.iter().map(|t| t.score_sum.as_slice()).collect();
        Ok(Estimate { direction, fisher: fisher_of(&scores, d), baseline })
    }
}

/// Either of this crate's estimators, chosen at run time (an experiment file's
/// `base.estimator`): each call is the chosen one's, with its bits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AnyEstimator {
    /// eNAC.
    Enac(Enac),
    /// REINFORCE with the optimal baseline.
    Reinforce(Reinforce),
}

impl Estimator for AnyEstimator {
    fn estimate(&self, batch: &Batch) -> Result<Estimate> {
        match self {
            Self::Enac(e) => e.estimate(batch),
            Self::Reinforce(r) => r.estimate(batch),
        }
    }
}

/// Episodic Natural Actor-Critic (Peters and Schaal 2008): regress the returns on
/// `[Σ_h γ^h ψ_h ; 1]` by least squares over the `N` episodes; the first `d` coefficients are
/// the natural gradient `w`, the last the baseline. Solved by a column-scaled QR
/// decomposition (never an explicit inverse), with an optional ridge `ρ‖w‖²`. Without a ridge
/// it needs `N ≥ d + 1` trajectories.
///
/// ## Reference
/// J. Peters and S. Schaal, "Natural actor-critic", Neurocomputing 71(7–9), 2008, Table 4.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Enac {
    /// Ridge on the natural-gradient coefficients (0 for plain least squares).
    pub ridge: f64,
}

impl Estimator for Enac {
    fn estimate(&self, batch: &Batch) -> Result<Estimate> {
        let d = check_batch(batch)?;
        let count = batch.len();
        if !(self.ridge.is_finite() && self.ridge >= 0.0) {
            return Err(Error::InvalidEstimator { what: "eNAC ridge", value: self.ridge });
        }
        if self.ridge == 0.0 && count < d + 1 {
            return Err(Error::TooFewTrajectories { got: count, needed: d + 1 });
        }
        // Rows: one per episode, plus d ridge rows sqrt(ρ)·e_j when ρ > 0.
        let extra = if self.ridge > 0.0 { d } else { 0 };
        let rows = count + extra;
        let mut design = Mat::zeros(rows, d + 1);
        let mut target = Mat::zeros(rows, 1);
        for (i, t) in batch.trajectories.iter().enumerate() {
            for j in 0..d {
                design[(i, j)] = t.discounted_score_sum[j];
            }
            design[(i, d)] = 1.0;
            target[(i, 0)] = t.discounted_return;
        }
        // Column scaling: each column to unit norm, undone on the solution.
        let mut scale = vec![1.0; d + 1];
        for (j, s) in scale.iter_mut().enumerate() {
            let norm = (0..count).map(|i| design[(i, j)] * design[(i, j)]).sum::<f64>().sqrt();
            if norm > 0.0 {
                *s = norm;
            }
        }
        for j in 0..extra {
            design[(count + j, j)] = self.ridge.sqrt();
        }
        for j in 0..=d {
            for i in 0..rows {
                design[(i, j)] /= scale[j];
            }
        }
        let solution = design.qr().solve_lstsq(&target);
        let coefficients: Vec<f64> = (0..=d).map(|j| solution[(j, 0)] / scale[j]).collect();
        if coefficients.iter().any(|v| !v.is_finite()) {
            return Err(Error::RegressionFailed);
        }
        let scores: Vec<&[f64]> =
            batch.trajectories.iter().map(|t| t.discounted_score_sum.as_slice()).collect();
        Ok(Estimate {
            direction: coefficients[..d].to_vec(),
            fisher: fisher_of(&scores, d),
            baseline: vec![coefficients[d]; d],
        })
    }
}

/// Which Hessian estimate PG-ELLA uses (SPEC.md §2); serialized as `"fisher"` and
/// `"return_weighted"` (an experiment file's `learning.hessian`, a checkpoint's options).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HessianForm {
    /// `Γ = (1/(N·H)) Σ_i Σ_h blockdiag_j(φφᵀ/σ_j²)` (paper Sec. 5.1), the default.
    #[default]
    Fisher,
    /// `Γ = (1/(N·H)) Σ_i (−R(τ_i)) Σ_h blockdiag_j(φφᵀ/σ_j²)` (paper Sec. 4.2.1), valid while every
    /// average reward `R(τ_i)` is non-positive.
    ReturnWeighted,
}

/// PG-ELLA's Hessian estimate `Γ` (`d × d`, block-diagonal across the `m` actions, symmetric
/// positive semi-definite) plus `ridge · I`.
///
/// # Errors
/// [`Error::EmptyBatch`], [`Error::NonFinite`], or [`Error::PositiveReturn`] for the
/// return-weighted form with a positive `R(τ_i)`.
pub fn hessian<F: FeatureMap>(
    batch: &Batch,
    policy: &LinearGaussianPolicy<F>,
    form: HessianForm,
    ridge: f64,
) -> Result<Mat<f64>> {
    let d = check_batch(batch)?;
    if d != policy.dim() {
        return Err(Error::Dimension { what: "a trajectory's score sum", got: d, expected: policy.dim() });
    }
    let n = policy.n;
    if let Some(t) = batch.trajectories.iter().find(|t| t.feature_outer.len() != n * n) {
        return Err(Error::Dimension {
            what: "a trajectory's feature outer-product sum",
            got: t.feature_outer.len(),
            expected: n * n,
        });
    }
    if !(ridge.is_finite() && ridge >= 0.0) {
        return Err(Error::InvalidEstimator { what: "Hessian ridge", value: ridge });
    }
    let (n, m, d) = (policy.n, policy.m, policy.dim());
    let mut outer = vec![0.0; n * n];
    for (trajectory, t) in batch.trajectories.iter().enumerate() {
        let weight = match form {
            HessianForm::Fisher => 1.0,
            HessianForm::ReturnWeighted => {
                if t.average_reward > 0.0 {
                    return Err(Error::PositiveReturn { trajectory, value: t.average_reward });
                }
                -t.average_reward
            }
        };
        for (o, v) in outer.iter_mut().zip(&t.feature_outer) {
            *o += weight * v;
        }
    }
    let norm = (batch.len() * batch.spec.horizon) as f64;
    let mut gamma = Mat::zeros(d, d);
    for j in 0..m {
        let s2 = policy.sigma[j] * policy.sigma[j];
        for c in 0..n {
            for r in 0..n {
                // Symmetrize exactly: the sum of outer products is symmetric up to rounding.
                let v = 0.5 * (outer[r + c * n] + outer[c + r * n]) / (norm * s2);
                gamma[(j * n + r, j * n + c)] = v;
            }
        }
    }
    for i in 0..d {
        gamma[(i, i)] += ridge;
    }
    Ok(gamma)
}
