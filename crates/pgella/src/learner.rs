//! The online learner: Algorithm 1 of the paper, one session at a time.

use std::collections::BTreeMap;

use dynamics::Environment;
use faer::{Mat, MatRef};
use lasso::{GramLasso, Options};
use linalg_kron::{BasisSystem, Contribution, column_major};
use policy_gradient::{
    Estimator, FeatureMap, LinearGaussianPolicy, PolicyGradient, Stream, Summaries, hessian,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::config::{FirstVisit, ValidConfig};
use crate::error::{Error, Result};

/// The random stream of a column re-initialization, per session (the tag is ASCII "reinit").
const REINIT_STREAM: u64 = 0x7265_696e_6974;
/// The random stream of a first visit's random sampling parameters, per task ("first").
const FIRST_VISIT_STREAM: u64 = 0x0066_6972_7374;

/// What the learner keeps of a task: its single-task parameters `α(t)`, Hessian `Γ(t)` and
/// coefficients `s(t)` from its last session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskState {
    /// `α(t)`, length `d`.
    pub alpha: Vec<f64>,
    /// `Γ(t)`, `d × d` column-major (symmetrized).
    pub hessian: Vec<f64>,
    /// `s(t)`, length `k`.
    pub coefficients: Vec<f64>,
    /// Sessions this task has had.
    pub sessions: u64,
}

/// What one session did.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionReport {
    /// Whether this was the task's first session.
    pub new_task: bool,
    /// `‖L_new − L_old‖_F`.
    pub basis_change: f64,
    /// Columns of `L` reinitialized before the coefficient step.
    pub reinitialized: usize,
    /// Mean average reward of the session's trajectories (`None` when `α`, `Γ` were given).
    pub sampled_reward: Option<f64>,
}

/// PG-ELLA's learner: the shared basis `L ∈ R^{d×k}`, every observed task's `α(t)`, `Γ(t)` and
/// `s(t)`, and the incrementally maintained system `(A/T + λI) vec(L) = b/T`.
///
/// Tasks are identified by the caller's own string keys, so the learner works with any source
/// of data: the simulators of the `dynamics` crate ([`Learner::session`]), trajectories logged
/// elsewhere ([`Learner::session_from_batch`]), or single-task parameters and Hessians computed
/// by other means ([`Learner::update`]).
#[derive(Debug, Clone)]
pub struct Learner {
    pub(crate) config: ValidConfig,
    pub(crate) d: usize,
    pub(crate) basis: Mat<f64>,
    pub(crate) tasks: BTreeMap<String, TaskState>,
    pub(crate) system: BasisSystem,
    pub(crate) sessions: u64,
}

/// FNV-1a of a task key: the task's index in every random stream.
pub(crate) fn task_hash(key: &str) -> u64 {
    records::fnv1a(key.as_bytes())
}

/// The coefficient step of Algorithm 1 for any basis: `s = argmin_s μ‖s‖₁ + (α − Ls)ᵀΓ(α − Ls)`,
/// solved as a Gram-form lasso with `Q = LᵀΓL`, `c = LᵀΓα` (no matrix square root), from
/// `warm` (or zero), to the certificate of `options` (the learner's are
/// [`Config::lasso_options`](crate::Config::lasso_options)). Also fits the coefficients of a
/// basis the learner did not learn, such as a random one.
///
/// # Errors
/// [`lasso::Error`] if the problem is invalid (sizes, non-finite entries) or does not converge.
pub fn fit_coefficients(
    basis: MatRef<'_, f64>,
    alpha: &[f64],
    gamma: MatRef<'_, f64>,
    mu: f64,
    warm: Option<&[f64]>,
    options: &Options,
) -> std::result::Result<Vec<f64>, lasso::Error> {
    let (d, k) = (basis.nrows(), basis.ncols());
    let lg = basis.transpose() * gamma;
    let q = &lg * basis;
    let alpha_col = MatRef::from_column_major_slice(alpha, d, 1);
    let cvec = &lg * alpha_col;
    let y_sq = (alpha_col.transpose() * gamma * alpha_col)[(0, 0)];
    let (q, c) = (column_major(q.as_ref()), column_major(cvec.as_ref()));
    let problem = GramLasso::new(&q, &c, y_sq.max(0.0), mu)?;
    let zeros = vec![0.0; k];
    Ok(problem
        .solve_warm(warm.unwrap_or(&zeros), options)
        .and_then(|sol| sol.into_converged(options))?
        .coefficients)
}

/// Where an input's scale is what a failure comes from, the words that say so: `Γ` or `α` with
/// an entry beyond `1e100` (whose products `αᵀΓα` and `(s sᵀ) ⊗ Γ` leave f64: the lasso cannot
/// certify its gap, the basis system's sums overflow), or a `Γ` whose largest entry is below
/// `1e-100`. `consequence` says what fails at that scale.
fn scale_cause(gamma: MatRef<'_, f64>, alpha: &[f64], consequence: &str) -> String {
    let largest = |values: &mut dyn Iterator<Item = f64>| values.fold(0.0f64, |m, v| m.max(v.abs()));
    let g = largest(&mut (0..gamma.ncols()).flat_map(|j| (0..gamma.nrows()).map(move |i| gamma[(i, j)])));
    let a = largest(&mut alpha.iter().copied());
    if g > 1e100 || (g > 0.0 && g < 1e-100) {
        format!(
            "; Γ's largest entry is {g:e} (α's {a:e}): at that scale {consequence} in f64; rescale Γ (the rewards, or the Hessian's form)"
        )
    } else if a > 1e100 {
        format!("; α's largest entry is {a:e}: at that scale {consequence} in f64; rescale α")
    } else {
        String::new()
    }
}

impl Learner {
    /// An empty learner for policies with `d` parameters.
    ///
    /// # Errors
    /// [`Error::Config`] if `d` is zero or `d · k` exceeds [`crate::MAX_DK`], before anything
    /// is allocated.
    pub fn new(config: ValidConfig, d: usize) -> Result<Self> {
        if d == 0 {
            return Err(Error::Config { field: "d", value: "0".into(), reason: "must be at least 1" });
        }
        let c = config.get();
        if d.checked_mul(c.k).is_none_or(|dk| dk > crate::MAX_DK) {
            return Err(Error::Config {
                field: "d",
                value: format!("{d} (with k = {})", c.k),
                reason: "d · k must be at most 8192 (pgella::MAX_DK): the basis system holds (d k)² numbers",
            });
        }
        let system = BasisSystem::new(d, c.k, c.lambda).map_err(Error::System)?;
        Ok(Self { config, d, basis: Mat::zeros(d, c.k), tasks: BTreeMap::new(), system, sessions: 0 })
    }

    /// The options.
    pub fn config(&self) -> &ValidConfig {
        &self.config
    }

    /// `d`.
    pub fn dim(&self) -> usize {
        self.d
    }

    /// The shared basis `L` (`d × k`).
    pub fn basis(&self) -> MatRef<'_, f64> {
        self.basis.as_ref()
    }

    /// `T`, the number of tasks observed.
    pub fn task_count(&self) -> usize {
        self.tasks.len()
    }

    /// Sessions so far.
    pub fn sessions(&self) -> u64 {
        self.sessions
    }

    /// What the learner keeps of task `key`, if observed.
    pub fn task(&self, key: &str) -> Option<&TaskState> {
        self.tasks.get(key)
    }

    /// The observed tasks in key order.
    pub fn tasks(&self) -> impl Iterator<Item = (&str, &TaskState)> {
        self.tasks.iter().map(|(k, v)| (k.as_str(), v))
    }

    /// The policy of an observed task `key`, `θ(t) = L s(t)`; `None` for a key never observed
    /// (a typo, or a task still to come: [`Learner::policy_or_zero`] gives the paper's start
    /// for those).
    pub fn policy(&self, key: &str) -> Option<Vec<f64>> {
        let state = self.tasks.get(key)?;
        Some(
            (0..self.d)
                .map(|i| (0..self.basis.ncols()).map(|j| self.basis[(i, j)] * state.coefficients[j]).sum())
                .collect(),
        )
    }

    /// [`Learner::policy`], with `θ = L · 0 = 0` for a task never observed: the paper's
    /// initialization of an unobserved task from "the recent `L` with a zero initialization of
    /// `s(t)`".
    pub fn policy_or_zero(&self, key: &str) -> Vec<f64> {
        self.policy(key).unwrap_or_else(|| vec![0.0; self.d])
    }

    /// One session from given single-task parameters `α(t)` and Hessian `Γ(t)` (Algorithm 1
    /// without the sampling): the learner is changed only if every step succeeds.
    ///
    /// # Errors
    /// [`Error::Input`] for wrong sizes, [`Error::Basis`] for a non-finite or indefinite `Γ` or
    /// `α`, [`Error::Lasso`] if the coefficient step fails. The learner is then unchanged.
    pub fn update(&mut self, key: &str, alpha: &[f64], gamma: MatRef<'_, f64>) -> Result<SessionReport> {
        if alpha.len() != self.d || gamma.nrows() != self.d || gamma.ncols() != self.d {
            return Err(Error::Input {
                task: key.into(),
                what: format!(
                    "α must have {} entries and Γ be {0}×{0}, got {} and {}×{}",
                    self.d,
                    alpha.len(),
                    gamma.nrows(),
                    gamma.ncols()
                ),
            });
        }
        let backup = self.system.clone();
        match self.algorithm_1(key, alpha, gamma) {
            Ok(report) => Ok(report),
            Err(e) => {
                self.system = backup;
                Err(e)
            }
        }
    }

    /// Algorithm 1 for one session of task `key` with the session's `α(t)` and `Γ(t)`. Only
    /// `self.system` is touched before the last, infallible lines; [`Learner::update`] restores
    /// it on error.
    fn algorithm_1(&mut self, key: &str, alpha: &[f64], gamma: MatRef<'_, f64>) -> Result<SessionReport> {
        const BASIS: &str = "the basis system's sums overflow";
        let c = *self.config.get();
        let fail_basis =
            |source| Error::Basis { task: key.into(), source, cause: scale_cause(gamma, alpha, BASIS) };
        // Validates α and Γ (finite, Γ symmetric PSD) before anything changes.
        let probe = Contribution::new(&vec![0.0; c.k], gamma, alpha).map_err(fail_basis)?;
        let gamma = probe.hessian();

        // Revisit: remove the task's old contribution (s sᵀ) ⊗ Γ, s ⊗ Γα.
        let previous = self.tasks.get(key);
        let new_task = previous.is_none();
        if let Some(old) = previous {
            let old_gamma = MatRef::from_column_major_slice(&old.hessian, self.d, self.d);
            let old = Contribution::new(&old.coefficients, old_gamma, &old.alpha).map_err(fail_basis)?;
            self.system.remove(&old).map_err(fail_basis)?;
        }

        // L ← reinitializeAllZeroColumns(L).
        let mut basis = self.basis.clone();
        let reinitialized = self.reinitialize_zero_columns(&mut basis);

        // s(t) ← argmin_s μ‖s‖₁ + (α − Ls)ᵀΓ(α − Ls), a Gram-form lasso.
        let warm = previous.map(|p| p.coefficients.as_slice());
        let s = fit_coefficients(basis.as_ref(), alpha, gamma, c.mu, warm, &c.lasso_options()).map_err(
            |source| Error::Lasso {
                task: key.into(),
                source,
                cause: scale_cause(gamma, alpha, "the duality gap cannot be certified"),
            },
        )?;

        // A ← A + (s sᵀ) ⊗ Γ, b ← b + s ⊗ Γα, vec(L) ← (A/T + λI)⁻¹ b/T.
        let contribution = Contribution::new(&s, gamma, alpha).map_err(fail_basis)?;
        self.system.add(&contribution).map_err(fail_basis)?;
        self.system.set_task_count(self.tasks.len() + usize::from(new_task));
        let next = self.system.solve().map_err(fail_basis)?;

        // Commit.
        let basis_change = (&next - &self.basis).norm_l2();
        self.basis = next;
        let sessions = previous.map_or(0, |p| p.sessions) + 1;
        let hessian = column_major(gamma);
        self.tasks
            .insert(key.to_string(), TaskState { alpha: alpha.to_vec(), hessian, coefficients: s, sessions });
        self.sessions += 1;
        Ok(SessionReport { new_task, basis_change, reinitialized, sampled_reward: None })
    }

    /// Replaces every column of `basis` with squared norm below the tolerance by a random
    /// unit vector, seeded by the run seed and the session number.
    fn reinitialize_zero_columns(&self, basis: &mut Mat<f64>) -> usize {
        let c = self.config.get();
        let mut rng = ChaCha8Rng::seed_from_u64(records::derive_seed(c.seed, REINIT_STREAM, self.sessions));
        let mut count = 0;
        for j in 0..basis.ncols() {
            let norm_sq: f64 = (0..self.d).map(|i| basis[(i, j)] * basis[(i, j)]).sum();
            if norm_sq < c.reinit_tolerance {
                let v: Vec<f64> = (0..self.d).map(|_| StandardNormal.sample(&mut rng)).collect();
                let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt().max(f64::MIN_POSITIVE);
                for i in 0..self.d {
                    basis[(i, j)] = v[i] / norm;
                }
                count += 1;
            }
        }
        count
    }

    /// The parameters a session of task `key` samples with: `α(t)` on a revisit; on a first
    /// visit, random parameters or the caller's `initial` policy, per the configuration.
    ///
    /// # Errors
    /// [`Error::Input`] if the first-visit rule is `Initial` and none was given, or sizes differ.
    pub fn sampling_parameters(&self, key: &str, initial: Option<&[f64]>) -> Result<Vec<f64>> {
        if let Some(state) = self.tasks.get(key) {
            return Ok(state.alpha.clone());
        }
        let c = self.config.get();
        match (c.first_visit, initial) {
            (_, Some(theta)) if theta.len() != self.d => Err(Error::Input {
                task: key.into(),
                what: format!("initial policy has {} parameters, expected {}", theta.len(), self.d),
            }),
            (FirstVisit::Initial, Some(theta)) => Ok(theta.to_vec()),
            (FirstVisit::Initial, None) => Err(Error::Input {
                task: key.into(),
                what: "first_visit = initial needs an initial policy".into(),
            }),
            (FirstVisit::Random { scale }, _) => {
                let mut rng = ChaCha8Rng::seed_from_u64(records::derive_seed(
                    c.seed,
                    FIRST_VISIT_STREAM,
                    task_hash(key),
                ));
                Ok((0..self.d)
                    .map(|_| scale * Distribution::<f64>::sample(&StandardNormal, &mut rng))
                    .collect())
            }
        }
    }

    /// One full session on a simulator (paper Algorithm 1): sample `N` trajectories of task
    /// `key` with its sampling parameters, take `inner_steps` base-learner steps to get `α(t)`,
    /// estimate `Γ(t)` from the last batch, and update. `template` supplies the policy's
    /// features and standard deviations.
    ///
    /// # Errors
    /// As [`Learner::update`], and [`Error::BaseLearner`]; the learner is then unchanged.
    pub fn session<E: Estimator, Env: Environment + ?Sized, F: FeatureMap>(
        &mut self,
        key: &str,
        env: &Env,
        base: &PolicyGradient<E>,
        template: &LinearGaussianPolicy<F>,
        initial: Option<&[f64]>,
    ) -> Result<SessionReport> {
        if template.dim() != self.d {
            return Err(Error::Input {
                task: key.into(),
                what: format!("the policy has {} parameters, the learner {}", template.dim(), self.d),
            });
        }
        let c = *self.config.get();
        let mut policy = template.clone();
        policy.theta = self.sampling_parameters(key, initial)?;
        let visit = self.tasks.get(key).map_or(0, |t| t.sessions);
        // Γ needs Σφφᵀ, which the base learner's own batch leaves out.
        let mut batch = base.batch().with_summaries(Summaries::Full);
        let fail = |source| Error::BaseLearner { task: key.into(), source };
        let mut sampled_reward = 0.0;
        let mut gamma = None;
        for step in 0..c.inner_steps {
            let stream = Stream {
                seed: c.seed,
                task: task_hash(key),
                iteration: visit * c.inner_steps as u64 + step as u64,
            };
            let sampled = policy.clone();
            let iteration = base.iterate(env, &mut policy, stream, &mut batch).map_err(fail)?;
            if step == 0 {
                sampled_reward = iteration.average_reward;
            }
            gamma = Some(hessian(&batch, &sampled, c.hessian, c.hessian_ridge).map_err(fail)?);
        }
        let gamma = gamma.expect("inner_steps ≥ 1");
        let mut report = self.update(key, &policy.theta, gamma.as_ref())?;
        report.sampled_reward = Some(sampled_reward);
        Ok(report)
    }

    /// One session from trajectories collected elsewhere (a robot's logs): `batch` was sampled
    /// with `sampling` on task `key`; one step of `base`'s estimator and step rule gives
    /// `α(t)`, and `Γ(t)` comes from the same batch.
    ///
    /// # Errors
    /// As [`Learner::session`].
    pub fn session_from_batch<E: Estimator, F: FeatureMap>(
        &mut self,
        key: &str,
        batch: &policy_gradient::Batch,
        sampling: &LinearGaussianPolicy<F>,
        base: &PolicyGradient<E>,
    ) -> Result<SessionReport> {
        let c = *self.config.get();
        let fail = |source| Error::BaseLearner { task: key.into(), source };
        let estimate = base.estimator.estimate(batch).map_err(fail)?;
        let delta = base.step.step(&estimate).map_err(fail)?;
        let alpha: Vec<f64> = sampling.theta.iter().zip(&delta).map(|(t, d)| t + d).collect();
        let gamma = hessian(batch, sampling, c.hessian, c.hessian_ridge).map_err(fail)?;
        let mut report = self.update(key, &alpha, gamma.as_ref())?;
        report.sampled_reward = Some(batch.mean_average_reward());
        Ok(report)
    }
}
