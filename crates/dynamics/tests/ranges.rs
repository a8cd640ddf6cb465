//! Every sampler refuses ranges that are not finite, reversed or unphysical, with a typed error
//! naming the field and its value, instead of panicking or sampling nonsense.

use dynamics::cart_pole::CartPoleRanges;
use dynamics::linear::OscillatorRanges;
use dynamics::mass_spring::MassSpringRanges;
use dynamics::quadrotor::QuadrotorRanges;
use dynamics::three_link::ThreeLinkRanges;
use dynamics::{AnyRanges, Domain, Environment, Error};

fn message<T: std::fmt::Debug>(r: Result<T, Error>) -> String {
    r.unwrap_err().to_string()
}

#[test]
fn the_default_ranges_are_valid() {
    MassSpringRanges::default().check().unwrap();
    CartPoleRanges::default().check().unwrap();
    ThreeLinkRanges::default().check().unwrap();
    QuadrotorRanges::default().check().unwrap();
    OscillatorRanges::default().check().unwrap();
    dynamics::lq::LqRanges::default().check().unwrap();
    for domain in Domain::ALL {
        let _ = domain.sample(0);
    }
}

/// Each domain's registry entry agrees with the tasks it draws: dimensions, domain, the
/// linearization it promises, and a name that parses back.
#[test]
fn the_domain_registry_agrees_with_its_tasks() {
    for domain in Domain::ALL {
        let ranges = domain.default_ranges();
        assert_eq!(ranges.domain(), domain);
        for seed in 0..5 {
            let task = ranges.sample(seed).unwrap();
            assert_eq!(task, domain.sample(seed), "{domain}");
            assert_eq!(task.domain(), domain);
            assert_eq!(task.state_dim(), domain.state_dim(), "{domain}");
            assert_eq!(task.action_dim(), domain.action_dim(), "{domain}");
            let linearization = task.linearization();
            assert_eq!(linearization.is_some(), domain.has_linearization(), "{domain}");
            if let Some((a, b)) = linearization {
                assert_eq!((a.nrows(), a.ncols()), (domain.state_dim(), domain.state_dim()));
                assert_eq!((b.nrows(), b.ncols()), (domain.state_dim(), domain.action_dim()));
                // The goal is an equilibrium with zero action: f(g, 0) = 0 to rounding.
                let mut dx = vec![0.0; domain.state_dim()];
                derivative_at_goal(&task, &mut dx);
                assert!(dx.iter().all(|v| v.abs() < 1e-9), "{domain}: f(g, 0) = {dx:?}");
            }
        }
        assert_eq!(domain.name().parse::<Domain>(), Ok(domain));
        assert!(domain.random_action_scale() > 0.0);
    }
    let message = "cartpole".parse::<Domain>().unwrap_err().to_string();
    assert_eq!(message, "unknown domain `cartpole`: expected sm, cp, 3cp, quad, linear or lq");
}

/// A task's parameters are its system's fields, and SM's include the goal drawn with them
/// (which the task, not the system, holds).
#[test]
fn task_parameters_serialize_as_the_systems_fields_and_sms_goal() {
    let sm = Domain::MassSpring.sample(3);
    let json = serde_json::to_value(sm.parameters()).unwrap();
    let dynamics::AnyTask::MassSpring(t) = &sm else { unreachable!() };
    assert_eq!(json, serde_json::json!({"k": t.system.k, "d": t.system.d, "m": t.system.m, "goal": t.goal}));
    let cp = Domain::CartPole.sample(3);
    let dynamics::AnyTask::CartPole(t) = &cp else { unreachable!() };
    assert_eq!(serde_json::to_value(cp.parameters()).unwrap(), serde_json::to_value(t.system).unwrap());
}

fn derivative_at_goal(task: &dynamics::AnyTask, dx: &mut [f64]) {
    use dynamics::{AnyTask, System};
    let u = vec![0.0; task.action_dim()];
    match task {
        AnyTask::Quadrotor(t) => t.system.derivative(&t.goal, &u, dx),
        AnyTask::Linear(t) => t.system.derivative(&t.goal, &u, dx),
        _ => unreachable!("only these have a linearization"),
    }
}

/// The ranges of a domain read from a table (as an experiment file's `[ranges]`) are that
/// domain's type, and an unknown or missing field is an error naming it.
#[test]
fn ranges_deserialize_for_their_domain_and_name_bad_fields() {
    let json = serde_json::json!({ "omega": [0.5, 2.0], "zeta": [0.05, 0.5], "dt": 0.05 });
    let ranges = AnyRanges::deserialize_for(Domain::Linear, json).unwrap();
    assert_eq!(ranges, Domain::Linear.default_ranges());
    let json = serde_json::json!({ "omega": [0.5, 2.0], "zeta": [0.05, 0.5], "dt": 0.05, "k": 1 });
    let message = AnyRanges::deserialize_for(Domain::Linear, json).unwrap_err().to_string();
    assert!(message.contains("unknown field `k`"), "{message}");
    let json = serde_json::json!({ "omega": [0.5, 2.0], "dt": 0.05 });
    let message = AnyRanges::deserialize_for(Domain::Linear, json).unwrap_err().to_string();
    assert!(message.contains("missing field `zeta`"), "{message}");
    let bad = OscillatorRanges { omega: [0.0, 1.0], ..OscillatorRanges::default() };
    assert_eq!(
        message_of(AnyRanges::Linear(bad).sample(0)),
        "range `omega` = [0, 1]: must be finite and > 0"
    );
}

fn message_of<T: std::fmt::Debug>(r: Result<T, Error>) -> String {
    r.unwrap_err().to_string()
}

#[test]
fn reversed_non_finite_and_unphysical_ranges_are_typed_errors() {
    let sm = MassSpringRanges::default();
    let cases: Vec<(MassSpringRanges, &str)> = vec![
        (
            MassSpringRanges { k: [10.0, 1.0], ..sm },
            "range `k` = [10, 1]: the lower end exceeds the upper end",
        ),
        (MassSpringRanges { k: [f64::NAN, 1.0], ..sm }, "range `k` = [NaN, 1]: both ends must be finite"),
        (MassSpringRanges { m: [0.0, 0.0], ..sm }, "range `m` = [0, 0]: must be finite and > 0"),
        (MassSpringRanges { m: [-1.0, -0.5], ..sm }, "range `m` = [-1, -0.5]"),
        (MassSpringRanges { d: [-0.1, 0.2], ..sm }, "range `d` = [-0.1, 0.2]: must be finite and ≥ 0"),
        (MassSpringRanges { dt: 0.0, ..sm }, "`dt` = 0: must be finite and > 0"),
        (MassSpringRanges { dt: -0.05, ..sm }, "`dt` = -0.05"),
        (MassSpringRanges { dt: f64::NAN, ..sm }, "`dt` = NaN"),
        (MassSpringRanges { dt: f64::INFINITY, ..sm }, "`dt` = inf"),
        (MassSpringRanges { dt: 2.0, ..sm }, "`dt` = 2: exceeds the longest time step allowed"),
    ];
    for (ranges, expected) in cases {
        let got = message(ranges.sample(1));
        assert!(got.contains(expected), "{got} lacks {expected}");
        assert!(ranges.check().is_err());
    }
    // An empty (single-point) range is a fixed value, not an error.
    let fixed = MassSpringRanges { k: [2.0, 2.0], ..sm }.sample(1).unwrap();
    assert_eq!(fixed.system.k, 2.0);

    let cp = CartPoleRanges::default();
    assert!(message(CartPoleRanges { l: [0.8, 0.2], ..cp }.sample(1)).contains("range `l` = [0.8, 0.2]"));
    assert!(message(CartPoleRanges { mp: [0.0, 0.2], ..cp }.sample(1)).contains("range `mp`"));

    let tl = ThreeLinkRanges::default();
    let mut l = tl.l;
    l[1] = [0.4, 0.2];
    assert!(message(ThreeLinkRanges { l, ..tl }.sample(1)).contains("range `l[1]` = [0.4, 0.2]"));
    assert!(message(ThreeLinkRanges { dt: 1000.0, ..tl }.sample(1)).contains("`dt` = 1000"));
    assert!(message(ThreeLinkRanges { stiffness: 3.0, ..tl }.sample(1)).contains("`stiffness` = 3"));
    assert!(message(ThreeLinkRanges { m: [0.2, 0.0, 0.1], ..tl }.sample(1)).contains("`m[1]` = 0"));

    let q = QuadrotorRanges::default();
    assert!(message(QuadrotorRanges { b: 0.0, ..q }.sample(1)).contains("`b` = 0: must be finite and > 0"));
    assert!(message(QuadrotorRanges { ixx: [f64::INFINITY, 1.0], ..q }.sample(1)).contains("range `ixx`"));
    assert!(message(QuadrotorRanges { jr: -1.0, ..q }.sample(1)).contains("`jr` = -1"));
}

#[test]
fn a_non_finite_state_steps_to_a_finite_reward_and_a_bad_linearization_step_is_an_error() {
    use dynamics::lqr::linearize;
    use dynamics::{Environment, Termination};
    for domain in Domain::ALL {
        let task = domain.sample(2);
        let p = task.state_dim();
        let mut x = vec![f64::NAN; p];
        let a = vec![0.0; task.action_dim()];
        let outcome = task.step(&mut x, &a, &mut task.scratch());
        assert_eq!(outcome.reward, task.worst_reward(), "{domain}");
        assert_eq!(outcome.terminated, Some(Termination::NonFinite), "{domain}");
    }
    let dynamics::AnyTask::CartPole(cp) = Domain::CartPole.sample(1) else { unreachable!() };
    for h in [0.0, -1e-5, f64::NAN] {
        assert!(
            matches!(linearize(&cp.system, &[0.0; 4], &[0.0], h), Err(Error::InvalidParameter { .. })),
            "{h}"
        );
    }
    let err = linearize(&cp.system, &[0.0, 0.0, f64::NAN, 0.0], &[0.0], 1e-5).unwrap_err();
    assert!(matches!(err, Error::NonFinite { .. }), "{err}");
}
