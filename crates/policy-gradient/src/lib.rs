#![doc = include_str!("../README.md")]

mod error;
mod estimator;
mod learner;
mod policy;
mod rollout;
mod step;

pub use error::{Error, Result};
pub use estimator::{AnyEstimator, Enac, Estimate, Estimator, HessianForm, Reinforce, hessian};
/// The faer version whose matrix types appear in this crate's API.
pub use faer;
pub use learner::{
    CoefficientBatch, Evaluation, Iteration, LineSearch, PolicyGradient, evaluate, evaluate_detailed,
    line_search,
};
pub use policy::{FeatureMap, Features, LinearGaussianPolicy, MIN_SIGMA};
pub use rollout::{
    Batch, MAX_BATCH_ENTRIES, RolloutSpec, Stream, Summaries, Trajectory, TrajectorySummary, rollout,
    rollout_recorded,
};
pub use step::StepRule;
