//! The shape an experiment serialized to under state format v2, before the `[pgella]` table:
//! PG-ELLA's options were keys of `[learning]`, the first visit two keys (`first_visit` and
//! `first_visit_scale`), and `reinit_tolerance` and the lasso's options were the library's
//! defaults, not keys. A v2 state file recorded the FNV-1a of this shape's JSON; it is rebuilt
//! here, field for field in that order, so that the state of runs made then is still resumed
//! from (docs/history.md).

use dynamics::Domain;
use pgella::FirstVisit;
use policy_gradient::HessianForm;
use serde::Serialize;

use super::{AlphaKind, BaseSection, EvaluationSection, Experiment, PolicySection};

#[derive(Serialize)]
struct V2<'a> {
    domain: Domain,
    tasks: usize,
    seeds: usize,
    seed: u64,
    policy: &'a PolicySection,
    base: &'a BaseSection,
    learning: V2Learning<'a>,
    evaluation: &'a EvaluationSection,
    ranges: &'a toml::Table,
}

#[derive(Serialize)]
#[serde(rename_all = "snake_case")]
enum V2FirstVisit {
    Random,
    Initial,
}

#[derive(Serialize)]
struct V2Learning<'a> {
    trajectories: usize,
    horizon: usize,
    k: usize,
    mu: f64,
    lambda: f64,
    hessian: HessianForm,
    hessian_ridge: f64,
    inner_steps: usize,
    first_visit: V2FirstVisit,
    first_visit_scale: f64,
    passes: usize,
    alpha: AlphaKind,
    training_iterations: usize,
    training_trajectories: usize,
    training_horizon: usize,
    training_rates: &'a [f64],
    visit_rate: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    training_max_step: Option<f64>,
}

/// The scale every experiment file of state v2's time gave an `initial` first visit, which
/// did not use it. The v2 shape of an `initial` experiment is rebuilt with it: a v2 state of a
/// file that gave another is not resumed from (it is refused as another configuration's).
const V2_UNUSED_SCALE: f64 = 0.1;

/// The JSON an experiment serialized to under state format v2, if it can be written in that
/// shape: its `[pgella]` table's `reinit_tolerance` and lasso options are the library's
/// defaults, as they then always were.
pub(crate) fn json(experiment: &Experiment) -> Option<String> {
    let p = &experiment.pgella;
    let defaults = pgella::Config::default();
    let fixed_then = p.reinit_tolerance.to_bits() == defaults.reinit_tolerance.to_bits()
        && p.lasso_tolerance.to_bits() == defaults.lasso_tolerance.to_bits()
        && p.lasso_max_iterations == defaults.lasso_max_iterations;
    if !fixed_then {
        return None;
    }
    let (first_visit, first_visit_scale) = match p.first_visit {
        FirstVisit::Random { scale } => (V2FirstVisit::Random, scale),
        FirstVisit::Initial => (V2FirstVisit::Initial, V2_UNUSED_SCALE),
    };
    let l = &experiment.learning;
    let v2 = V2 {
        domain: experiment.domain,
        tasks: experiment.tasks,
        seeds: experiment.seeds,
        seed: experiment.seed,
        policy: &experiment.policy,
        base: &experiment.base,
        learning: V2Learning {
            trajectories: l.trajectories,
            horizon: l.horizon,
            k: p.k,
            mu: p.mu,
            lambda: p.lambda,
            hessian: p.hessian,
            hessian_ridge: p.hessian_ridge,
            inner_steps: p.inner_steps,
            first_visit,
            first_visit_scale,
            passes: l.passes,
            alpha: l.alpha,
            training_iterations: l.training_iterations,
            training_trajectories: l.training_trajectories,
            training_horizon: l.training_horizon,
            training_rates: &l.training_rates,
            visit_rate: l.visit_rate,
            training_max_step: l.training_max_step,
        },
        evaluation: &experiment.evaluation,
        ranges: &experiment.ranges,
    };
    Some(serde_json::to_string(&v2).expect("the experiment serializes"))
}
