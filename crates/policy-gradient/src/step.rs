//! Step rules: how far to move `θ` along an estimate's direction.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::estimator::Estimate;

/// How far to step along [`Estimate::direction`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum StepRule {
    /// `Δθ = α · direction`.
    Fixed {
        /// The step size `α`.
        size: f64,
    },
    /// `Δθ = sqrt(2ε / (dᵀF̂d)) · d`, so that `½ ΔθᵀF̂Δθ = ε`: a bound `ε` on the (second-order)
    /// KL divergence between the old and new trajectory distributions. For eNAC's natural
    /// gradient `w`, `wᵀF̂w = gᵀw` and this is SPEC.md §2's `sqrt(2ε/(gᵀw)) · w`.
    KlBounded {
        /// The trust region `ε`.
        epsilon: f64,
    },
}

impl StepRule {
    /// Checks the rule's parameter.
    ///
    /// # Errors
    /// [`Error::InvalidStep`] unless it is finite and positive.
    pub fn check(&self) -> Result<()> {
        let (what, value) = match *self {
            Self::Fixed { size } => ("size", size),
            Self::KlBounded { epsilon } => ("epsilon", epsilon),
        };
        if value.is_finite() && value > 0.0 { Ok(()) } else { Err(Error::InvalidStep { what, value }) }
    }

    /// The step `Δθ` for an estimate (zero when the direction carries no information).
    ///
    /// # Errors
    /// [`Error::InvalidStep`] for a bad parameter.
    pub fn step(&self, estimate: &Estimate) -> Result<Vec<f64>> {
        self.check()?;
        let d = &estimate.direction;
        let scale = match *self {
            Self::Fixed { size } => size,
            Self::KlBounded { epsilon } => {
                let f = &estimate.fisher;
                let quad: f64 =
                    (0..d.len()).map(|r| (0..d.len()).map(|c| d[r] * f[(r, c)] * d[c]).sum::<f64>()).sum();
                if quad > 0.0 && quad.is_finite() { (2.0 * epsilon / quad).sqrt() } else { 0.0 }
            }
        };
        Ok(d.iter().map(|v| scale * v).collect())
    }
}
