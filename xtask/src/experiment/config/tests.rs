//! The experiment file's checks: every refusal names its key and value.

use super::*;
use dynamics::AnyTask;

fn sm_with(from: &str, to: &str) -> anyhow::Result<ValidExperiment> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/sm.toml");
    let text = std::fs::read_to_string(path).unwrap();
    assert!(text.contains(from), "{from}");
    ValidExperiment::parse(&text.replacen(from, to, 1))
}

#[test]
fn the_readings_keys_are_validated_with_the_key_and_value() {
    let error = |from: &str, to: &str| format!("{:#}", sm_with(from, to).unwrap_err());
    assert!(error("passes = 1", "passes = 0").contains("key `learning.passes` = 0"));
    assert!(error("passes = 1", "passes = 1001").contains("must be at most 1000"));
    assert!(error("alpha = \"one_step\"", "alpha = \"learned\"").contains("learned"));
    assert!(error("space = \"parameters\"", "space = \"coefficient\"").contains("coefficient"));
    assert!(error("visit_rate = 0.1", "visit_rate = -1").contains("key `learning.visit_rate` = -1"));
    assert!(
        error("training_rates = [0.01, 0.03, 0.1, 0.3, 1.0, 3.0]", "training_rates = [0.01, nan]")
            .contains("key `learning.training_rates[1]` = NaN")
    );
    assert!(error("controls = true", "controls = 1").contains("controls"));
    let trained_with_inner = sm_with("alpha = \"one_step\"", "alpha = \"trained\"\ninner_steps_unused = 0");
    assert!(format!("{:#}", trained_with_inner.unwrap_err()).contains("inner_steps_unused"));
    for (from, to) in [("alpha = \"one_step\"", "alpha = \"trained\""), ("passes = 1", "passes = 10")] {
        sm_with(from, to).unwrap();
    }
}

/// The `[pgella]` table is `pgella::Config` itself: the library's check decides, its errors are
/// named by the table's key path, and the learner's seed is left to the run.
#[test]
fn the_pgella_table_is_the_library_config_checked_by_the_library() {
    let error = |from: &str, to: &str| format!("{:#}", sm_with(from, to).unwrap_err());
    for (from, to, expected) in [
        ("mu = 1e-3", "mu = -1", "key `pgella.mu` = -1: must be finite and ≥ 0"),
        ("lambda = 1e-5", "lambda = 0", "key `pgella.lambda` = 0: must be finite and > 0"),
        ("inner_steps = 1", "inner_steps = 0", "key `pgella.inner_steps` = 0: must be at least 1"),
        (
            "lasso_tolerance = 1e-10",
            "lasso_tolerance = 1",
            "key `pgella.lasso_tolerance` = 1: must lie in (0, 1)",
        ),
        (
            "lasso_max_iterations = 100000",
            "lasso_max_iterations = 0",
            "key `pgella.lasso_max_iterations` = 0",
        ),
        ("reinit_tolerance = 1e-12", "reinit_tolerance = nan", "key `pgella.reinit_tolerance` = NaN"),
        (
            "lasso_tolerance = 1e-10",
            "lasso_tolerance = 1e-10\nseed = 5",
            "key `pgella.seed` = 5: each learner's seed",
        ),
        ("lasso_tolerance = 1e-10", "lasso_tolerance = 1e-10\nrho = 5", "unknown field `rho`"),
        ("lasso_tolerance = 1e-10\n", "", "missing field `lasso_tolerance`"),
    ] {
        let message = error(from, to);
        assert!(message.contains(expected), "{to}: {message}");
    }
    // Every field reaches the learner as written, with the run's seed.
    let sm = sm_with("lasso_max_iterations = 100000", "lasso_max_iterations = 777").unwrap();
    let config = *sm.pgella_config(99).unwrap().get();
    assert_eq!((config.lasso_max_iterations, config.seed, config.k), (777, 99, 3));
    assert_eq!(config.first_visit, FirstVisit::Random { scale: 0.1 });
    let initial = sm_with("first_visit = { random = { scale = 0.1 } }", "first_visit = \"initial\"").unwrap();
    assert_eq!(initial.pgella_config(0).unwrap().get().first_visit, FirstVisit::Initial);
    // Under trained α the first visit is the trained policy.
    let trained = sm_with("alpha = \"one_step\"", "alpha = \"trained\"").unwrap();
    assert_eq!(trained.pgella_config(0).unwrap().get().first_visit, FirstVisit::Initial);
}

/// A setting changed after the file was read (`--seeds`, a study's `seeds`, `--quick`) is
/// validated as the file's key is: a valid experiment cannot be made invalid in place.
#[test]
fn settings_changed_after_loading_are_validated_like_the_files_keys() {
    let sm = sm_with("", "").unwrap();
    let message = format!("{:#}", sm.clone().with_seeds(0).unwrap_err());
    assert!(message.contains("--seeds") && message.contains("key `seeds` = 0"), "{message}");
    let message = format!("{:#}", sm.clone().with_seeds(limits::TASKS + 1).unwrap_err());
    assert!(message.contains("must be at most"), "{message}");
    assert_eq!(sm.clone().with_seeds(3).unwrap().seeds, 3);
    assert_eq!(sm.clone().with_seed(7).seed, 7);
    let quick = sm.quick().unwrap();
    assert!(quick.tasks <= 6 && quick.seeds <= 2);
    assert!(quick.evaluation.trajectories > quick.dim(), "eNAC without a ridge needs d + 1");
    let mut edited = quick.into_inner();
    edited.pgella.k = 0;
    assert!(format!("{:#}", edited.check().unwrap_err()).contains("key `pgella.k` = 0"));
}

#[test]
fn sizes_beyond_the_limits_are_refused_before_anything_is_allocated() {
    let error = |from: &str, to: &str| format!("{:#}", sm_with(from, to).unwrap_err());
    let pair = "trajectories = 50\nhorizon = 150";
    assert!(
        error(pair, "trajectories = 50\nhorizon = 1000000000")
            .contains("key `learning.horizon` = 1000000000")
    );
    assert!(error("k = 3", "k = 100000").contains("key `pgella.k` = 100000: must be at most 4096"));
    let message = error("k = 3", "k = 4000");
    assert!(message.contains("key `pgella.k` = 4000: d·k = 3 · 4000 = 12000, above the 8192"), "{message}");
    assert!(error("iterations = 700", "iterations = 100000000").contains("evaluation.iterations"));
    assert!(error("sigma = [1.0]", "sigma = [1e-200]").contains("key `policy.sigma[0]` = 1e-200"));
    assert!(error("step_size = 3", "step_size = 1e300").contains("key `base.step_size` = 1e300"));
    let message = error("scale = 0.1", "scale = 1e300");
    assert!(message.contains("key `pgella.first_visit.scale` = 1e300"), "{message}");
    let big = sm_with(pair, "trajectories = 100000\nhorizon = 100000");
    assert!(format!("{:#}", big.unwrap_err()).contains("a batch may hold at most"));
}

#[test]
fn the_ranges_are_validated_with_the_key_and_value() {
    let error = |from: &str, to: &str| format!("{:#}", sm_with(from, to).unwrap_err());
    for (to, expected) in [
        ("dt = 0", "`dt` = 0"),
        ("dt = -0.05", "`dt` = -0.05"),
        ("dt = nan", "`dt` = NaN"),
        ("dt = inf", "`dt` = inf"),
    ] {
        let message = error("dt = 0.05", to);
        assert!(message.contains("in table `ranges`") && message.contains(expected), "{message}");
    }
    for (to, expected) in
        [("m = [0.0, 0.0]", "range `m` = [0, 0]"), ("m = [-1.0, -0.5]", "range `m` = [-1, -0.5]")]
    {
        let message = error("m = [0.5, 5.0]", to);
        assert!(message.contains(expected), "{message}");
    }
    assert!(error("k = [1.0, 10.0]", "k = [10.0, 1.0]").contains("the lower end exceeds the upper end"));
}

#[test]
fn fractions_that_would_share_a_curve_name_are_refused_and_distinct_ones_are_named_apart() {
    assert_eq!(fraction_names(&[0.1, 0.3, 0.5, 1.0]), ["pgella_10", "pgella_30", "pgella_50", "pgella_100"]);
    assert_eq!(fraction_names(&[0.5, 0.504]), ["pgella_50", "pgella_50.4"]);
    let from = "fractions = [0.1, 0.3, 0.5, 1.0]";
    let message = format!("{:#}", sm_with(from, "fractions = [1.0, 1.0]").unwrap_err());
    assert!(message.contains("entries 0 and 1 (1 and 1) both name the curve `pgella_100`"), "{message}");
    sm_with(from, "fractions = [0.5, 0.504]").unwrap();
}

/// Every domain of the registry has an experiment file that validates, for its own domain,
/// with the dimensions the registry gives.
#[test]
fn every_domain_has_a_valid_experiment_file() {
    for domain in Domain::ALL {
        let experiment = ValidExperiment::load(&super::super::experiment_path(domain)).unwrap();
        assert_eq!((experiment.domain, experiment.ranges().domain()), (domain, domain));
        assert_eq!(experiment.policy.sigma.len(), domain.action_dim(), "{domain}");
        assert_eq!(experiment.dim(), (domain.state_dim() + 1) * domain.action_dim(), "{domain}");
    }
}

/// The LQR initial policy is offered where the registry has a linearization, with `Q` of the
/// domain's size, and refused elsewhere by name.
#[test]
fn the_lqr_initial_policy_follows_the_registry() {
    let error = |from: &str, to: &str| format!("{:#}", sm_with(from, to).unwrap_err());
    let message = error("initial = \"zero\"", "initial = \"lqr\"");
    assert!(
        message.contains("`sm` has no linearization about its goal (only quad and linear do)"),
        "{message}"
    );
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/linear.toml");
    let text = std::fs::read_to_string(path).unwrap().replacen("initial = \"zero\"", "initial = \"lqr\"", 1);
    let experiment = ValidExperiment::parse(&text).unwrap();
    let message = format!(
        "{:#}",
        ValidExperiment::parse(&text.replacen("lqr_q = [1.0, 1.0]", "lqr_q = [1.0]", 1)).unwrap_err()
    );
    assert!(message.contains("key `policy.lqr_q` has 1 entries: `linear` has 2 states"), "{message}");
    // On an oscillator the LQR gain stabilizes: the closed loop's trajectories shrink.
    let task = experiment.ranges().sample(3).unwrap();
    let theta = crate::experiment::initial_policy(&experiment, &task).unwrap();
    assert!(theta[..2].iter().all(|v| *v < 0.0) && theta[2] == 0.0, "{theta:?}");
    let AnyTask::Linear(t) = &task else { unreachable!() };
    let (mut x, mut scratch) = (vec![1.0, 0.0], dynamics::Environment::scratch(&task));
    for _ in 0..150 {
        let u = [theta[0] * x[0] + theta[1] * x[1]];
        dynamics::Environment::step(t, &mut x, &u, &mut scratch);
    }
    assert!(x[0].abs() < 1e-3 && x[1].abs() < 1e-3, "{x:?}");
}

/// The fingerprints of two committed experiments, as state files of this format record them.
/// A change to the serialized experiment changes every fingerprint, and then saved state no
/// longer resumes: a new option must be left out of the serialized form at its default
/// (docs/extending.md, "A new learner option"), or the state format's version bumped, with a
/// reading of the old state, and these values updated.
#[test]
fn the_experiment_fingerprints_are_pinned() {
    for (domain, pinned) in [(Domain::MassSpring, 0x2e7d_06b1_b5b4_4286), (Domain::Lq, 0x7d23_d2c2_c56b_2303)]
    {
        let experiment = ValidExperiment::load(&super::super::experiment_path(domain)).unwrap();
        let current = crate::experiment::protocol::fingerprint(&experiment).current;
        assert_eq!(
            current, pinned,
            "{domain}: the serialized experiment changed ({current:#x}); see docs/extending.md, \"A new learner option\""
        );
    }
}

/// docs/extending.md's worked example of a new learner option names files, functions and tests
/// that exist.
#[test]
fn the_worked_example_of_a_new_option_names_what_the_code_has() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let doc = std::fs::read_to_string(root.join("docs/extending.md")).unwrap();
    let section = doc.split("## A new learner option").nth(1).expect("the section exists");
    let section = section.split("\n## ").next().unwrap();
    let quoted: Vec<&str> = section.split('`').skip(1).step_by(2).collect();
    let sources = |path: &str| std::fs::read_to_string(root.join(path)).unwrap();
    let mut paths = 0;
    for token in &quoted {
        let extension = Path::new(token).extension().and_then(|e| e.to_str());
        if token.contains('/') && matches!(extension, Some("rs" | "md")) {
            assert!(root.join(token).exists(), "docs/extending.md names `{token}`, which does not exist");
            paths += 1;
        }
    }
    assert!(paths >= 5, "the example names its files");
    for test in quoted.iter().filter(|t| t.starts_with("the_")) {
        let found = ["xtask/src/experiment/config/tests.rs", "xtask/src/experiment/lq_tests.rs"]
            .iter()
            .any(|f| sources(f).contains(&format!("fn {test}()")));
        assert!(found, "docs/extending.md names the test `{test}`, which does not exist");
    }
    let config = sources("crates/pgella/src/config.rs");
    for item in ["impl Default for Config", "pub fn check(self)", "fn bad(field"] {
        assert!(config.contains(item), "crates/pgella/src/config.rs has no `{item}`");
    }
    assert!(sources("xtask/src/experiment/config/mod.rs").contains("pub const OPTIONAL_KEYS"));
    assert!(
        section.contains("#[serde(default, skip_serializing_if"),
        "the example shows the serde attributes"
    );
}

/// State v2's shape is rebuilt only where it can be (docs/history.md): with the library's
/// defaults for the options v2 did not have, and with the scale 0.1 that v2's files gave an
/// `initial` first visit, which did not use it.
#[test]
fn the_v2_shape_is_rebuilt_only_where_v2_could_have_written_it() {
    let lq = ValidExperiment::load(&super::super::experiment_path(Domain::Lq)).unwrap();
    assert_eq!(lq.pgella.first_visit, FirstVisit::Initial);
    let json = super::v2::json(&lq).unwrap();
    assert!(json.contains(r#""first_visit":"initial","first_visit_scale":0.1,"#), "{json}");
    assert!(!json.contains("pgella") && !json.contains("lasso"), "{json}");
    let sm = ValidExperiment::load(&super::super::experiment_path(Domain::MassSpring)).unwrap();
    assert!(super::v2::json(&sm).unwrap().contains(r#""first_visit":"random","first_visit_scale":0.1,"#));
    for edit in [
        |c: &mut pgella::Config| c.lasso_tolerance = 1e-9,
        |c: &mut pgella::Config| c.lasso_max_iterations = 7,
        |c: &mut pgella::Config| c.reinit_tolerance = 0.0,
    ] {
        let mut e = sm.clone().into_inner();
        edit(&mut e.pgella);
        let e = e.check().unwrap();
        assert_eq!(super::v2::json(&e), None);
        let fingerprint = crate::experiment::protocol::fingerprint(&e);
        assert!(fingerprint.v2.is_none() && !fingerprint.accepts(2, 0));
    }
}
