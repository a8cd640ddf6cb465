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
    /// `Δθ = α · direction`, shortened to Euclidean norm `max_norm` where it is longer: a fixed
    /// step that a noisy direction (a batch of few trajectories) cannot throw far.
    FixedClipped {
        /// The step size `α`.
        size: f64,
        /// The longest step.
        max_norm: f64,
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
            Self::FixedClipped { size, max_norm } => {
                if !(max_norm.is_finite() && max_norm > 0.0) {
                    return Err(Error::InvalidStep { what: "max_norm", value: max_norm });
                }
                ("size", size)
            }
            Self::KlBounded { epsilon } => ("epsilon", epsilon),
        };
        if value.is_finite() && value > 0.0 { Ok(()) } else { Err(Error::InvalidStep { what, value }) }
    }

    /// The step `Δθ` for an estimate (zero when the direction carries no information: a zero
    /// direction, or one of zero Fisher norm).
    ///
    /// # Errors
    /// [`Error::InvalidStep`] for a bad parameter; [`Error::Overflow`] when the step cannot be
    /// represented (never a silent zero step).
    pub fn step(&self, estimate: &Estimate) -> Result<Vec<f64>> {
        self.check()?;
        let d = &estimate.direction;
        let quad_form = |u: &[f64]| -> f64 {
            let f = &estimate.fisher;
            (0..u.len()).map(|r| (0..u.len()).map(|c| u[r] * f[(r, c)] * u[c]).sum::<f64>()).sum()
        };
        let step: Vec<f64> = match *self {
            Self::Fixed { size } => d.iter().map(|v| size * v).collect(),
            Self::FixedClipped { size, max_norm } => {
                let step: Vec<f64> = d.iter().map(|v| size * v).collect();
                let norm = step.iter().map(|v| v * v).sum::<f64>().sqrt();
                if norm > max_norm { step.iter().map(|v| v * (max_norm / norm)).collect() } else { step }
            }
            Self::KlBounded { epsilon } => {
                let quad = quad_form(d);
                if quad.is_finite() {
                    let scale = if quad > 0.0 { (2.0 * epsilon / quad).sqrt() } else { 0.0 };
                    d.iter().map(|v| scale * v).collect()
                } else {
                    // dᵀF̂d overflowed (huge returns make a huge direction): the same step from
                    // the direction scaled to unit max-norm, u = d/‖d‖∞, since
                    // √(2ε/dᵀF̂d)·d = √(2ε/uᵀF̂u)·u.
                    let norm = d.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                    let u: Vec<f64> = d.iter().map(|v| v / norm).collect();
                    let quad = quad_form(&u);
                    if !(quad.is_finite() && quad > 0.0) {
                        return Err(Error::Overflow { what: "the direction's Fisher norm dᵀF̂d" });
                    }
                    let scale = (2.0 * epsilon / quad).sqrt();
                    u.iter().map(|v| scale * v).collect()
                }
            }
        };
        if step.iter().any(|v| !v.is_finite()) {
            return Err(Error::Overflow { what: "the step" });
        }
        Ok(step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    #[test]
    fn a_clipped_step_is_the_fixed_step_shortened_to_its_largest_norm() {
        let estimate = |direction: Vec<f64>| Estimate {
            fisher: Mat::identity(direction.len(), direction.len()),
            baseline: vec![0.0; direction.len()],
            direction,
        };
        let short = estimate(vec![0.3, 0.4]);
        let rule = StepRule::FixedClipped { size: 0.1, max_norm: 0.2 };
        // 0.1 · (0.3, 0.4) has norm 0.05 ≤ 0.2: the fixed step itself.
        assert_eq!(rule.step(&short).unwrap(), StepRule::Fixed { size: 0.1 }.step(&short).unwrap());
        let long = estimate(vec![30.0, 40.0]);
        let step = rule.step(&long).unwrap();
        assert!((step[0] - 0.12).abs() < 1e-15 && (step[1] - 0.16).abs() < 1e-15, "{step:?}");
        assert!(StepRule::FixedClipped { size: 0.1, max_norm: 0.0 }.check().is_err());
        assert!(StepRule::FixedClipped { size: 0.1, max_norm: f64::NAN }.check().is_err());
    }
}
