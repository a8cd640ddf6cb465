//! One experiment of the paper, as read from `experiments/<domain>.toml` and validated.

use std::path::Path;

use anyhow::{Context, bail};
use dynamics::{AnyRanges, Domain};
use pgella::FirstVisit;
use policy_gradient::{AnyEstimator, Enac, PolicyGradient, Reinforce, StepRule};
use serde::{Deserialize, Serialize};

/// The whole protocol of one domain (SPEC.md §5). Every key is required; unknown keys are
/// errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    /// A domain of `dynamics::Domain`: `sm`, `cp`, `3cp`, `quad` or `linear`.
    pub domain: Domain,
    /// Tasks drawn per seed (paper: 30, 15 for the quadrotor).
    pub tasks: usize,
    /// Independent repetitions (each with its own tasks and randomness).
    pub seeds: usize,
    /// Base seed: task draws and all other randomness derive from it.
    pub seed: u64,
    /// The policy.
    pub policy: PolicySection,
    /// The base learner (eNAC) used in learning sessions and in the evaluation.
    pub base: BaseSection,
    /// PG-ELLA's learning phase: its sessions' batches and schedule.
    pub learning: LearningSection,
    /// PG-ELLA's options, `pgella::Config` itself (the table `[pgella]`): the library's check
    /// validates them, and its errors are named `pgella.<field>`. Every field is required
    /// here but `seed`, which each learner derives from the run's (`seed` must be left out,
    /// and is left out of the experiment's serialized form and fingerprint).
    #[serde(serialize_with = "without_seed")]
    pub pgella: pgella::Config,
    /// The evaluation after the learning phase.
    pub evaluation: EvaluationSection,
    /// The parameter ranges tasks are drawn from, and the domain's fixed choices.
    pub ranges: toml::Table,
    /// The smallest effect of interest of the run's four-way verdicts (SPEC.md §5,
    /// "Verdicts"). Optional; it changes no number of the run, so it is not serialized and not
    /// part of the fingerprint (`summary.json` records it beside the verdicts).
    #[serde(default, skip_serializing)]
    pub verdict: Option<VerdictSection>,
}

/// `pgella::Config` as the library serializes it, without its `seed` (always 0 in an
/// experiment, whose learners take theirs from the run's).
fn without_seed<S: serde::Serializer>(config: &pgella::Config, serializer: S) -> Result<S::Ok, S::Error> {
    let mut value = serde_json::to_value(config).map_err(serde::ser::Error::custom)?;
    if let Some(table) = value.as_object_mut() {
        table.remove("seed");
    }
    value.serialize(serializer)
}

/// An experiment's `[verdict]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VerdictSection {
    /// `δ > 0`, in the units of performance.
    pub margin: f64,
    /// Why it is that size.
    pub why: String,
}

/// The policy's exploration and initialization.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicySection {
    /// Exploration standard deviation `σ`, one per action dimension.
    pub sigma: Vec<f64>,
    /// The default initial policy: `zero`, or `lqr` (the discrete LQR about the goal, for the
    /// domains with a linearization there: the quadrotor and `linear`).
    pub initial: InitialPolicy,
    /// LQR state weights (diagonal of `Q`), when `initial = "lqr"`.
    pub lqr_q: Vec<f64>,
    /// LQR action weight (`R = r I`), when `initial = "lqr"`.
    pub lqr_r: f64,
}

/// The default initial policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitialPolicy {
    /// `θ = 0`.
    Zero,
    /// The discrete LQR on the linearization about the goal (quadrotor: hover; `linear`).
    Lqr,
}

/// eNAC's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaseSection {
    /// The estimator: `enac` (the paper's) or `reinforce` (with the optimal baseline). The one
    /// key with a default (`enac`): an `enac` run serializes without it, so its fingerprint is
    /// that of the file before the key existed and its saved state stays valid.
    #[serde(default, skip_serializing_if = "EstimatorKind::is_enac")]
    pub estimator: EstimatorKind,
    /// Discount `γ` of the returns.
    pub gamma: f64,
    /// Ridge of the eNAC regression (unused by REINFORCE).
    pub ridge: f64,
    /// `kl` (KL-bounded natural step) or `fixed`.
    pub step: StepKind,
    /// The trust region `ε` (`kl`) or step size `α` (`fixed`).
    pub step_size: f64,
}

impl BaseSection {
    /// The estimator, with its settings.
    pub fn estimator(&self) -> AnyEstimator {
        match self.estimator {
            EstimatorKind::Enac => AnyEstimator::Enac(Enac { ridge: self.ridge }),
            EstimatorKind::Reinforce => AnyEstimator::Reinforce(Reinforce),
        }
    }

    /// The base learner with `trajectories` rollouts of `horizon` steps per iteration.
    pub fn learner(&self, trajectories: usize, horizon: usize) -> PolicyGradient<AnyEstimator> {
        PolicyGradient {
            estimator: self.estimator(),
            step: self.step_rule(),
            trajectories,
            horizon,
            gamma: self.gamma,
        }
    }

    /// The step rule.
    pub fn step_rule(&self) -> StepRule {
        match self.step {
            StepKind::Kl => StepRule::KlBounded { epsilon: self.step_size },
            StepKind::Fixed => StepRule::Fixed { size: self.step_size },
        }
    }
}

/// The base learner's estimator.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimatorKind {
    /// Episodic natural actor-critic (the paper's base learner).
    #[default]
    Enac,
    /// Episodic REINFORCE with the optimal per-component baseline.
    Reinforce,
}

impl EstimatorKind {
    // serde's `skip_serializing_if` passes a reference.
    #[allow(clippy::trivially_copy_pass_by_ref)]
    fn is_enac(&self) -> bool {
        *self == Self::Enac
    }

    /// The name reports give it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Enac => "eNAC",
            Self::Reinforce => "REINFORCE",
        }
    }
}

/// Step rule kinds (also the values of `cargo xtask baseline --step`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum StepKind {
    /// KL-bounded natural step.
    Kl,
    /// Fixed step.
    Fixed,
}

/// PG-ELLA's learning phase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearningSection {
    /// Trajectories per session `N` (paper: 50; 20 for 3CP).
    pub trajectories: usize,
    /// Horizon `H` (paper: 150).
    pub horizon: usize,
    /// Rounds of the learning phase over the tasks: each round draws tasks uniformly with
    /// repetition until every task has had a session in it (the paper: one).
    pub passes: usize,
    /// How a session's `α(t)` comes about: `one_step` (the paper's text: `pgella.inner_steps`
    /// steps of the base learner per session) or `trained` (the first author's code: every
    /// task's policy is trained before the learning phase, and each session takes one fixed
    /// step of `visit_rate` times the task's best training rate from it; a task's first session
    /// samples from its trained policy, whatever `pgella.first_visit` says).
    pub alpha: AlphaKind,
    /// `trained`: iterations of the training of each task's policy, per candidate rate.
    pub training_iterations: usize,
    /// `trained`: trajectories per training iteration.
    pub training_trajectories: usize,
    /// `trained`: horizon of the training trajectories.
    pub training_horizon: usize,
    /// `trained`: the candidate fixed step sizes along the natural gradient; each task keeps the
    /// one with the best mean sampled reward over its training iterations.
    pub training_rates: Vec<f64>,
    /// `trained`: a session's step is this times the task's training rate.
    pub visit_rate: f64,
    /// `trained`: the longest training step (Euclidean norm); unset, a training step is not
    /// limited. Optional, and left out of the experiment's fingerprint when unset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub training_max_step: Option<f64>,
}

/// How a session's `α(t)` comes about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlphaKind {
    /// The paper's text: `inner_steps` base-learner steps per session from the task's last `α`.
    OneStep,
    /// The first author's code: trained policies, then one small fixed step per session.
    Trained,
}

/// Where the evaluation's eNAC runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpaceKind {
    /// In the parameters `θ`, from `θ = L s(t)` (the paper's text).
    Parameters,
    /// In the coefficients `s` of the fixed basis `L` (`θ = L s`), unobserved tasks from `s = 0`.
    Coefficients,
}

/// The evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluationSection {
    /// eNAC iterations per task (paper: ~700 SM, 1500 CP, 5000 3CP and quadrotor).
    pub iterations: usize,
    /// Trajectories per eNAC iteration.
    pub trajectories: usize,
    /// Horizon of eNAC's trajectories and of the evaluation episodes.
    pub horizon: usize,
    /// Episodes per performance measurement (paper: 50).
    pub episodes: usize,
    /// Measure performance every this many iterations.
    pub every: usize,
    /// Fractions of the tasks observed when the bases are taken (paper: 0.1, 0.3, 0.5, 1).
    pub fractions: Vec<f64>,
    /// `parameters` (eNAC on `θ` from `L s(t)`) or `coefficients` (eNAC on `s` with `L` fixed).
    pub space: SpaceKind,
    /// Whether to run the controls `own_alpha` and `random_basis` beside the curves.
    pub controls: bool,
    /// On `lq`: every measurement is the closed-form expected average reward (SPEC.md §4)
    /// instead of `episodes` Monte Carlo episodes. Optional (default false), and left out of
    /// the experiment's fingerprint when false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub exact: bool,
    /// Every basis's `s(t)` fitted again, when the basis is taken, to each task's `α(t)`,
    /// `Γ(t)` against that basis (the final `L` for the fraction 1), instead of the `s(t)` of
    /// the task's last session: tells a stale `s(t)` from what projecting onto `L` loses.
    /// Optional (default false), and left out of the experiment's fingerprint when false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub refit_s: bool,
}

/// The experiment's optional keys (dotted): each has a default and is left out of the
/// fingerprint at it, so an experiment file may omit it and a study may still set it. A test
/// holds this list to the keys the serialized experiment drops at their defaults.
pub const OPTIONAL_KEYS: [&str; 4] =
    ["base.estimator", "learning.training_max_step", "evaluation.exact", "evaluation.refit_s"];

/// The most rounds of the learning phase a config may ask for.
pub const MAX_PASSES: usize = 1000;

/// Size limits of a config, far above any protocol of the paper (150 steps, 100 trajectories,
/// 5000 iterations, 30 tasks, k ≤ 3): a value beyond them is a typo, and would otherwise end in
/// an allocation the machine cannot make (an abort, not an error) or a run of years.
pub mod limits {
    /// Steps per trajectory (`learning.horizon`, `learning.training_horizon`,
    /// `evaluation.horizon`).
    pub const HORIZON: usize = 100_000;
    /// Trajectories per batch (`learning.trajectories`, `learning.training_trajectories`,
    /// `evaluation.trajectories`, `evaluation.episodes`).
    pub const TRAJECTORIES: usize = 100_000;
    /// Trajectories × steps held in one batch's summaries at once.
    pub const BATCH_STEPS: usize = 100_000_000;
    /// Iterations (`evaluation.iterations`, `learning.training_iterations`) and inner steps.
    pub const ITERATIONS: usize = 1_000_000;
    /// Tasks per seed, and seeds.
    pub const TASKS: usize = 100_000;
    /// The range of exploration standard deviations `σ`: the scores carry `ε/σ`, so a tiny `σ`
    /// overflows them and a huge one drowns every action in noise.
    pub const SIGMA: [f64; 2] = [1e-6, 1e6];
    /// The largest step size (`ε` of the KL step, or a fixed step) and first-visit scale:
    /// beyond them the policy's parameters overflow within a few steps.
    pub const STEP: f64 = 1e6;
}

/// The curve name of each fraction: `pgella_<percent>`, the percentage to at most six decimals
/// without trailing zeros (`pgella_50`, `pgella_50.4`), so that fractions that differ by more
/// than 1e-8 get different names.
pub fn fraction_names(fractions: &[f64]) -> Vec<String> {
    fractions
        .iter()
        .map(|f| {
            let percent = format!("{:.6}", f * 100.0);
            let percent = percent.trim_end_matches('0').trim_end_matches('.');
            format!("pgella_{percent}")
        })
        .collect()
}

/// An experiment that passed every check, with the task ranges its `ranges` table holds: the
/// only form the protocol, the studies and the tools run (the `ValidConfig` pattern of
/// `pgella::Config`). It derefs to the experiment's fields, and builds the learners the
/// experiment names. To change a field, take the experiment out with
/// [`ValidExperiment::into_inner`], change it and [`Experiment::check`] it again.
#[derive(Debug, Clone)]
pub struct ValidExperiment {
    experiment: Experiment,
    ranges: AnyRanges,
}

impl std::ops::Deref for ValidExperiment {
    type Target = Experiment;

    fn deref(&self) -> &Experiment {
        &self.experiment
    }
}

impl ValidExperiment {
    /// Reads and validates `path`; errors name the file, the key and the value.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("in {}", path.display()))
    }

    /// Parses and validates a TOML text.
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        toml::from_str::<Experiment>(text)?.check()
    }

    /// The experiment, to be changed and checked again.
    pub fn into_inner(self) -> Experiment {
        self.experiment
    }

    /// The ranges tasks are drawn from.
    pub fn ranges(&self) -> &AnyRanges {
        &self.ranges
    }

    /// With `seeds` repetitions instead (validated like the file's key).
    pub fn with_seeds(self, seeds: usize) -> anyhow::Result<Self> {
        Experiment { seeds, ..self.experiment }.check().context("--seeds")
    }

    /// With base seed `seed` instead.
    pub fn with_seed(self, seed: u64) -> Self {
        Self { experiment: Experiment { seed, ..self.experiment }, ..self }
    }

    /// The scaled-down protocol of `--quick`: few tasks, seeds, iterations and episodes.
    pub fn quick(&self) -> anyhow::Result<Self> {
        let mut q = self.experiment.clone();
        q.tasks = q.tasks.min(6);
        q.seeds = q.seeds.min(2);
        q.learning.trajectories = q.learning.trajectories.min(20);
        q.evaluation.iterations = q.evaluation.iterations.min(20);
        q.evaluation.every = q.evaluation.every.min(5);
        q.evaluation.episodes = q.evaluation.episodes.min(10);
        q.evaluation.trajectories = q.evaluation.trajectories.min(20).max(self.dim() + 1);
        q.check().context("the --quick protocol")
    }

    /// PG-ELLA's options of the learning phase, for a learner seeded with `seed`: the
    /// `[pgella]` table, whose first visit under `learning.alpha = "trained"` is the trained
    /// policy.
    ///
    /// # Errors
    /// If `pgella` refuses them (the experiment's checks make this a bug).
    pub fn pgella_config(&self, seed: u64) -> anyhow::Result<pgella::ValidConfig> {
        let first_visit = match self.learning.alpha {
            AlphaKind::Trained => FirstVisit::Initial,
            AlphaKind::OneStep => self.pgella.first_visit,
        };
        Ok(self.learner_config(self.pgella.k, first_visit, seed).check()?)
    }

    /// PG-ELLA's options of the `[pgella]` table, with `k`, the first visit and the learner's
    /// seed given (`tune` varies them).
    pub fn learner_config(&self, k: usize, first_visit: FirstVisit, seed: u64) -> pgella::Config {
        let mut config = self.pgella.with_first_visit(first_visit).with_seed(seed);
        config.k = k;
        config
    }
}

impl Experiment {
    /// Validates the experiment; errors name the key and the value.
    pub fn check(self) -> anyhow::Result<ValidExperiment> {
        let ranges = self.validate()?;
        Ok(ValidExperiment { experiment: self, ranges })
    }

    fn validate(&self) -> anyhow::Result<AnyRanges> {
        let positive = |key: &str, v: f64| -> anyhow::Result<()> {
            if v.is_finite() && v > 0.0 { Ok(()) } else { bail!("key `{key}` = {v}: must be finite and > 0") }
        };
        let non_negative = |key: &str, v: f64| -> anyhow::Result<()> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                bail!("key `{key}` = {v}: must be finite and ≥ 0")
            }
        };
        let at_least = |key: &str, v: usize, min: usize| -> anyhow::Result<()> {
            if v >= min { Ok(()) } else { bail!("key `{key}` = {v}: must be at least {min}") }
        };
        let at_most = |key: &str, v: usize, max: usize| -> anyhow::Result<()> {
            if v <= max { Ok(()) } else { bail!("key `{key}` = {v}: must be at most {max}") }
        };
        at_least("tasks", self.tasks, 1)?;
        at_least("seeds", self.seeds, 1)?;
        at_most("tasks", self.tasks, limits::TASKS)?;
        at_most("seeds", self.seeds, limits::TASKS)?;
        for (key, value, max) in [
            ("learning.horizon", self.learning.horizon, limits::HORIZON),
            ("learning.training_horizon", self.learning.training_horizon, limits::HORIZON),
            ("evaluation.horizon", self.evaluation.horizon, limits::HORIZON),
            ("learning.trajectories", self.learning.trajectories, limits::TRAJECTORIES),
            ("learning.training_trajectories", self.learning.training_trajectories, limits::TRAJECTORIES),
            ("evaluation.trajectories", self.evaluation.trajectories, limits::TRAJECTORIES),
            ("evaluation.episodes", self.evaluation.episodes, limits::TRAJECTORIES),
            ("evaluation.iterations", self.evaluation.iterations, limits::ITERATIONS),
            ("learning.training_iterations", self.learning.training_iterations, limits::ITERATIONS),
            ("pgella.inner_steps", self.pgella.inner_steps, limits::ITERATIONS),
        ] {
            at_most(key, value, max)?;
        }
        for (key, trajectories, horizon) in [
            ("learning", self.learning.trajectories, self.learning.horizon),
            ("learning.training", self.learning.training_trajectories, self.learning.training_horizon),
            (
                "evaluation",
                self.evaluation.trajectories.max(self.evaluation.episodes),
                self.evaluation.horizon,
            ),
        ] {
            if trajectories * horizon > limits::BATCH_STEPS {
                bail!(
                    "keys `{key}` trajectories × horizon = {trajectories} × {horizon}: a batch may hold at most {} steps",
                    limits::BATCH_STEPS
                );
            }
        }
        if self.policy.sigma.is_empty() {
            bail!("key `policy.sigma` = []: needs one standard deviation per action");
        }
        for (i, &s) in self.policy.sigma.iter().enumerate() {
            positive(&format!("policy.sigma[{i}]"), s)?;
            if !(limits::SIGMA[0]..=limits::SIGMA[1]).contains(&s) {
                bail!(
                    "key `policy.sigma[{i}]` = {s:e}: must lie in [{:e}, {:e}] (the scores carry ε/σ)",
                    limits::SIGMA[0],
                    limits::SIGMA[1]
                );
            }
        }
        for (i, &q) in self.policy.lqr_q.iter().enumerate() {
            non_negative(&format!("policy.lqr_q[{i}]"), q)?;
        }
        positive("policy.lqr_r", self.policy.lqr_r)?;
        if !(self.base.gamma > 0.0 && self.base.gamma <= 1.0) {
            bail!("key `base.gamma` = {}: must lie in (0, 1]", self.base.gamma);
        }
        non_negative("base.ridge", self.base.ridge)?;
        positive("base.step_size", self.base.step_size)?;
        if self.base.step_size > limits::STEP {
            bail!(
                "key `base.step_size` = {:e}: must be at most {:e} (the policy's parameters would overflow)",
                self.base.step_size,
                limits::STEP
            );
        }
        at_least("learning.trajectories", self.learning.trajectories, 1)?;
        at_least("learning.horizon", self.learning.horizon, 1)?;
        self.check_pgella()?;
        at_least("learning.passes", self.learning.passes, 1)?;
        at_most("learning.passes", self.learning.passes, MAX_PASSES)?;
        at_least("learning.training_iterations", self.learning.training_iterations, 1)?;
        at_least("learning.training_trajectories", self.learning.training_trajectories, 1)?;
        at_least("learning.training_horizon", self.learning.training_horizon, 1)?;
        if self.learning.training_rates.is_empty() {
            bail!("key `learning.training_rates` = []: needs at least one rate");
        }
        for (i, &r) in self.learning.training_rates.iter().enumerate() {
            positive(&format!("learning.training_rates[{i}]"), r)?;
        }
        positive("learning.visit_rate", self.learning.visit_rate)?;
        if let Some(v) = &self.verdict {
            positive("verdict.margin", v.margin)?;
        }
        if let Some(max) = self.learning.training_max_step {
            positive("learning.training_max_step", max)?;
        }
        if self.evaluation.exact && self.domain != Domain::Lq {
            bail!(
                "key `evaluation.exact` = true: only `lq` has a closed form of its performance (`{}` has none)",
                self.domain
            );
        }
        if self.learning.alpha == AlphaKind::Trained && self.pgella.inner_steps != 1 {
            bail!(
                "key `pgella.inner_steps` = {}: with `learning.alpha` = \"trained\" a session takes one step",
                self.pgella.inner_steps
            );
        }
        if self.learning.alpha == AlphaKind::Trained
            && self.base.estimator == EstimatorKind::Enac
            && self.base.ridge == 0.0
            && self.learning.training_trajectories < self.dim() + 1
        {
            bail!(
                "key `learning.training_trajectories` = {}: eNAC without a ridge needs at least d + 1 = {}",
                self.learning.training_trajectories,
                self.dim() + 1
            );
        }
        at_least("evaluation.iterations", self.evaluation.iterations, 1)?;
        at_least("evaluation.trajectories", self.evaluation.trajectories, 1)?;
        at_least("evaluation.horizon", self.evaluation.horizon, 1)?;
        at_least("evaluation.episodes", self.evaluation.episodes, 1)?;
        at_least("evaluation.every", self.evaluation.every, 1)?;
        if self.evaluation.fractions.is_empty() {
            bail!("key `evaluation.fractions` = []: needs at least one fraction");
        }
        for (i, &f) in self.evaluation.fractions.iter().enumerate() {
            if !(f > 0.0 && f <= 1.0) {
                bail!("key `evaluation.fractions[{i}]` = {f}: must lie in (0, 1]");
            }
        }
        let names = fraction_names(&self.evaluation.fractions);
        for (i, name) in names.iter().enumerate() {
            if let Some(j) = names[..i].iter().position(|n| n == name) {
                bail!(
                    "key `evaluation.fractions`: entries {j} and {i} ({} and {}) both name the curve `{name}`; fractions must differ by at least 1e-8",
                    self.evaluation.fractions[j],
                    self.evaluation.fractions[i]
                );
            }
        }
        if self.base.estimator == EstimatorKind::Enac
            && self.base.ridge == 0.0
            && self.evaluation.trajectories < self.dim() + 1
        {
            bail!(
                "key `evaluation.trajectories` = {}: eNAC without a ridge needs at least d + 1 = {}",
                self.evaluation.trajectories,
                self.dim() + 1
            );
        }
        let table = toml::Value::Table(self.ranges.clone());
        let ranges = AnyRanges::deserialize_for(self.domain, table).context("in table `ranges`")?;
        ranges.sample(0).map_err(|e| anyhow::anyhow!("in table `ranges`: {e}"))?;
        if self.policy.sigma.len() != self.action_dim() {
            bail!(
                "key `policy.sigma` has {} entries: the domain has {} action dimensions",
                self.policy.sigma.len(),
                self.action_dim()
            );
        }
        if self.policy.initial == InitialPolicy::Lqr {
            if !self.domain.has_linearization() {
                let have: Vec<&str> =
                    Domain::ALL.iter().filter(|d| d.has_linearization()).map(|d| d.name()).collect();
                bail!(
                    "key `policy.initial` = \"lqr\": `{}` has no linearization about its goal (only {} do)",
                    self.domain,
                    have.join(" and ")
                );
            }
            if self.policy.lqr_q.len() != self.state_dim() {
                bail!(
                    "key `policy.lqr_q` has {} entries: `{}` has {} states",
                    self.policy.lqr_q.len(),
                    self.domain,
                    self.state_dim()
                );
            }
        }
        Ok(ranges)
    }

    /// The `[pgella]` table through `pgella::Config::check`, its errors named by key; and what
    /// only the experiment knows: that `seed` is left to the run, and that the learner's basis
    /// system of `(d k)²` numbers fits (`pgella::MAX_DK`).
    fn check_pgella(&self) -> anyhow::Result<()> {
        if self.pgella.seed != 0 {
            bail!(
                "key `pgella.seed` = {}: each learner's seed derives from the run's `seed`; leave the key out",
                self.pgella.seed
            );
        }
        match self.pgella.check() {
            Err(pgella::Error::Config { field, value, reason }) => {
                bail!("key `pgella.{field}` = {value}: {reason}")
            }
            Err(other) => return Err(other.into()),
            Ok(_) => {}
        }
        let dk = self.dim() * self.pgella.k;
        if dk > pgella::MAX_DK {
            bail!(
                "key `pgella.k` = {}: d·k = {} · {} = {dk}, above the {} a learner's basis system may hold (pgella::MAX_DK)",
                self.pgella.k,
                self.dim(),
                self.pgella.k,
                pgella::MAX_DK
            );
        }
        Ok(())
    }

    /// `d = n·m` of the domain's policy (features `[x − g, 1]`).
    pub fn dim(&self) -> usize {
        policy_gradient::Features::GoalRelativeWithBias.dim(self.state_dim()) * self.action_dim()
    }

    /// The state dimension of the experiment's tasks: the domain's, or for `lq` the `p` of its
    /// `ranges` table (where it is a key; its default if that is missing or not a count, which the
    /// check of the ranges then names).
    pub fn state_dim(&self) -> usize {
        match self.domain {
            Domain::Lq => self
                .ranges
                .get("p")
                .and_then(toml::Value::as_integer)
                .and_then(|p| usize::try_from(p).ok())
                .filter(|&p| p <= dynamics::lq::LQ_MAX_P)
                .unwrap_or_else(|| self.domain.state_dim()),
            _ => self.domain.state_dim(),
        }
    }

    /// The action dimension of the experiment's tasks (for `lq`, its `p`, as the state's).
    pub fn action_dim(&self) -> usize {
        match self.domain {
            Domain::Lq => self.state_dim(),
            _ => self.domain.action_dim(),
        }
    }
}

#[cfg(test)]
mod tests;
pub(crate) mod v2;
