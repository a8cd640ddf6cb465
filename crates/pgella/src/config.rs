//! Options of the learner, validated into a [`ValidConfig`] before use.

use policy_gradient::HessianForm;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The policy that samples a task's first session (the paper's `getRandomTrajectories`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum FirstVisit {
    /// `θ ~ N(0, scale²)` per component, seeded by the run seed and the task.
    Random {
        /// Standard deviation of the random parameters.
        scale: f64,
    },
    /// The caller's initial policy for the task (for instance the LQR gain of the quadrotor),
    /// passed to [`crate::Learner::session`].
    Initial,
}

/// PG-ELLA's options (paper Algorithm 1 and Sec. 7; SPEC.md §3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[non_exhaustive]
pub struct Config {
    /// `k`, the number of latent policy components (columns of `L`).
    pub k: usize,
    /// `μ`, the sparsity penalty on the task coefficients `s(t)`.
    pub mu: f64,
    /// `λ`, the ridge on the basis `L`.
    pub lambda: f64,
    /// Which Hessian estimate `Γ(t)` to use.
    pub hessian: HessianForm,
    /// Ridge `ε_Γ` added to `Γ(t)` so it is positive definite.
    pub hessian_ridge: f64,
    /// Base-learner steps per session (the paper: one).
    pub inner_steps: usize,
    /// How a task's first session is sampled.
    pub first_visit: FirstVisit,
    /// A column of `L` whose squared norm is below this is reinitialized at random.
    pub reinit_tolerance: f64,
    /// The coefficient step's lasso stops when its duality gap is at most this fraction of the
    /// objective at `s = 0` (see `lasso::Options::tolerance`).
    pub lasso_tolerance: f64,
    /// The coefficient step's limit of coordinate-descent sweeps; reaching it is
    /// [`Error::Lasso`](crate::Error::Lasso), never a silently unconverged `s(t)`.
    pub lasso_max_iterations: usize,
    /// Seed of every random choice the learner makes; read as 0 where a serialized form leaves
    /// it out (so a table of options whose user sets the seed elsewhere, such as an experiment
    /// file's `[pgella]`, need not name it).
    #[serde(default)]
    pub seed: u64,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            k: 2,
            mu: 1e-3,
            lambda: 1e-5,
            hessian: HessianForm::Fisher,
            hessian_ridge: 1e-6,
            inner_steps: 1,
            first_visit: FirstVisit::Random { scale: 0.1 },
            reinit_tolerance: 1e-12,
            lasso_tolerance: 1e-10,
            lasso_max_iterations: 100_000,
            seed: 0,
        }
    }
}

impl Config {
    /// The paper's three hyperparameters `k`, `μ` and `λ`, with the other options at their
    /// defaults (the [`Default`] values: the Fisher Hessian with ridge `1e-6`, one inner step,
    /// a random first visit of scale 0.1, columns of `L` reinitialized below squared norm
    /// `1e-12`, the lasso certified to a relative gap of `1e-10` within 100 000 sweeps, seed
    /// 0); the `with_*` methods change them.
    /// Checked by [`Config::check`], not here.
    pub fn new(k: usize, mu: f64, lambda: f64) -> Self {
        Self { k, mu, lambda, ..Self::default() }
    }

    /// With Hessian estimate `hessian`.
    #[must_use]
    pub fn with_hessian(self, hessian: HessianForm) -> Self {
        Self { hessian, ..self }
    }

    /// With ridge `hessian_ridge` on `Γ(t)`.
    #[must_use]
    pub fn with_hessian_ridge(self, hessian_ridge: f64) -> Self {
        Self { hessian_ridge, ..self }
    }

    /// With `inner_steps` base-learner steps per session.
    #[must_use]
    pub fn with_inner_steps(self, inner_steps: usize) -> Self {
        Self { inner_steps, ..self }
    }

    /// With first visits sampled as `first_visit` says.
    #[must_use]
    pub fn with_first_visit(self, first_visit: FirstVisit) -> Self {
        Self { first_visit, ..self }
    }

    /// With columns of `L` below squared norm `reinit_tolerance` reinitialized.
    #[must_use]
    pub fn with_reinit_tolerance(self, reinit_tolerance: f64) -> Self {
        Self { reinit_tolerance, ..self }
    }

    /// With the coefficient step's lasso stopped at relative duality gap `tolerance`, within
    /// `max_iterations` sweeps.
    #[must_use]
    pub fn with_lasso(self, tolerance: f64, max_iterations: usize) -> Self {
        Self { lasso_tolerance: tolerance, lasso_max_iterations: max_iterations, ..self }
    }

    /// The coefficient step's lasso options.
    pub fn lasso_options(&self) -> lasso::Options {
        lasso::Options::new(self.lasso_tolerance, self.lasso_max_iterations)
    }

    /// With seed `seed` for the learner's random choices.
    #[must_use]
    pub fn with_seed(self, seed: u64) -> Self {
        Self { seed, ..self }
    }
}

/// A [`Config`] that passed [`Config::check`]; only this reaches the learner. Deserializing
/// one runs the check too (a checkpoint cannot smuggle in, say, `k = 0`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Config")]
pub struct ValidConfig(Config);

impl TryFrom<Config> for ValidConfig {
    type Error = Error;
    fn try_from(config: Config) -> Result<Self> {
        config.check()
    }
}

impl ValidConfig {
    /// The options.
    pub fn get(&self) -> &Config {
        &self.0
    }
}

fn bad(field: &'static str, value: impl std::fmt::Display, reason: &'static str) -> Error {
    Error::Config { field, value: value.to_string(), reason }
}

/// A float as an error shows it: in scientific notation where plain decimals would run long
/// (`1e300`, not three hundred digits).
fn float(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-5..1e16).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        v.to_string()
    }
}

/// The largest first-visit scale [`Config::check`] accepts: parameters of that size square to
/// 1e200, far inside `f64`'s range; at 1e300 their squares overflowed and the error named an
/// internal sum (`y_sq`) instead of this field.
const MAX_FIRST_VISIT_SCALE: f64 = 1e100;

/// The largest `k` a configuration accepts.
pub const MAX_K: usize = 4096;
/// The largest `d · k` a learner accepts: its basis system holds `(d k)²` numbers (512 MiB
/// here), allocated when the learner is made.
pub const MAX_DK: usize = 8192;

impl Config {
    /// Validates every field.
    ///
    /// # Errors
    /// [`Error::Config`] naming the first bad field, its value and what it must be.
    pub fn check(self) -> Result<ValidConfig> {
        if self.k == 0 {
            return Err(bad("k", self.k, "must be at least 1"));
        }
        if self.k > MAX_K {
            return Err(bad("k", self.k, "must be at most 4096 (pgella::MAX_K)"));
        }
        if !(self.mu.is_finite() && self.mu >= 0.0) {
            return Err(bad("mu", float(self.mu), "must be finite and ≥ 0"));
        }
        if !(self.lambda.is_finite() && self.lambda > 0.0) {
            return Err(bad("lambda", float(self.lambda), "must be finite and > 0"));
        }
        if !(self.hessian_ridge.is_finite() && self.hessian_ridge >= 0.0) {
            return Err(bad("hessian_ridge", float(self.hessian_ridge), "must be finite and ≥ 0"));
        }
        if self.inner_steps == 0 {
            return Err(bad("inner_steps", self.inner_steps, "must be at least 1"));
        }
        if let FirstVisit::Random { scale } = self.first_visit
            && !(scale.is_finite() && (0.0..=MAX_FIRST_VISIT_SCALE).contains(&scale))
        {
            return Err(bad(
                "first_visit.scale",
                float(scale),
                "must be finite, ≥ 0 and at most 1e100: the first visit's parameters are drawn at this scale, and their squares overflow far beyond it",
            ));
        }
        if !(self.reinit_tolerance.is_finite() && self.reinit_tolerance >= 0.0) {
            return Err(bad("reinit_tolerance", float(self.reinit_tolerance), "must be finite and ≥ 0"));
        }
        if !(self.lasso_tolerance.is_finite() && self.lasso_tolerance > 0.0 && self.lasso_tolerance < 1.0) {
            return Err(bad("lasso_tolerance", float(self.lasso_tolerance), "must lie in (0, 1)"));
        }
        if self.lasso_max_iterations == 0 {
            return Err(bad("lasso_max_iterations", self.lasso_max_iterations, "must be at least 1"));
        }
        Ok(ValidConfig(self))
    }
}
