//! `Task::new` and its `with_*` methods: documented defaults, typed errors for bad input, and
//! a pluggable reward that keeps the rule that leaving never pays.

use dynamics::cart_pole::CartPole;
use dynamics::{Environment, Error, NegativeDistance, NegativeQuadratic, Reward, Task};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn cart_pole() -> CartPole {
    dynamics::cart_pole::CartPoleRanges::default().sample(1).unwrap().system
}

fn key(e: Error) -> String {
    match e {
        Error::InvalidParameter { key, .. } => key,
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_task_from_new_has_the_documented_defaults() {
    let task = Task::new(cart_pole(), 0.02, vec![5.0, 20.0, 1.5, 20.0]).unwrap();
    assert_eq!((task.substeps, task.dt), (1, 0.02));
    assert_eq!(task.goal, vec![0.0; 4]);
    assert_eq!((task.initial_mean.clone(), task.initial_std.clone()), (vec![0.0; 4], vec![0.0; 4]));
    assert_eq!(task.reward, NegativeDistance);
    let mut x = vec![f64::NAN; 4];
    task.reset(&[1.0; 4], &mut x);
    assert_eq!(x, vec![0.0; 4]);
    let task = task
        .with_goal(vec![1.0, 0.0, 0.0, 0.0])
        .unwrap()
        .with_initial(vec![0.5; 4], vec![0.1; 4])
        .unwrap()
        .with_substeps(3)
        .unwrap();
    task.reset(&[1.0; 4], &mut x);
    assert_eq!(x, vec![0.6; 4]);
    assert_eq!(task.reward(&[1.0, 0.0, 3.0, 4.0]), -5.0);
    assert_eq!(task.worst_reward(), -(25.0f64 + 400.0 + 2.25 + 400.0).sqrt());
}

#[test]
fn bad_input_names_the_field() {
    let bounds = vec![5.0, 20.0, 1.5, 20.0];
    assert_eq!(key(Task::new(cart_pole(), 0.0, bounds.clone()).unwrap_err()), "dt");
    assert_eq!(key(Task::new(cart_pole(), 0.01, vec![1.0; 3]).unwrap_err()), "bounds");
    assert_eq!(
        key(Task::new(cart_pole(), 0.01, vec![1.0, f64::INFINITY, 1.0, 1.0]).unwrap_err()),
        "bounds[1]"
    );
    let task = Task::new(cart_pole(), 0.01, bounds).unwrap();
    assert_eq!(key(task.clone().with_goal(vec![0.0; 5]).unwrap_err()), "goal");
    assert_eq!(key(task.clone().with_goal(vec![0.0, f64::NAN, 0.0, 0.0]).unwrap_err()), "goal[1]");
    assert_eq!(
        key(task.clone().with_initial(vec![0.0; 4], vec![0.1, -0.1, 0.0, 0.0]).unwrap_err()),
        "initial_std[1]"
    );
    assert_eq!(key(task.clone().with_substeps(0).unwrap_err()), "substeps");
    let short = NegativeQuadratic { weights: vec![1.0; 3] };
    assert_eq!(key(task.clone().with_reward(short).unwrap_err()), "reward weights");
    let negative = NegativeQuadratic { weights: vec![1.0, -1.0, 1.0, 1.0] };
    assert_eq!(key(task.with_reward(negative).unwrap_err()), "reward weights[1]");
}

/// Every state inside the bounds earns at least the worst reward, which is what each step
/// after leaving earns (for both rewards, on random goals and states, corners included).
#[test]
fn no_state_inside_the_bounds_earns_less_than_leaving() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let bounds = vec![5.0, 20.0, 1.5, 20.0];
    let goal: Vec<f64> = (0..4).map(|_| rng.random_range(-1.0..1.0)).collect();
    let quadratic = NegativeQuadratic { weights: vec![1.0, 0.1, 10.0, 0.0] };
    let task = Task::new(cart_pole(), 0.01, bounds.clone()).unwrap().with_goal(goal.clone()).unwrap();
    let worst = [task.worst_reward(), quadratic.worst(&goal, &bounds)];
    for k in 0..20_000 {
        let x: Vec<f64> = (0..4)
            .map(|i| {
                let u = if k % 4 != 0 {
                    rng.random_range(-1.0..=1.0)
                } else if rng.random_bool(0.5) {
                    1.0
                } else {
                    -1.0
                };
                goal[i] + u * bounds[i]
            })
            .collect();
        assert!(task.reward(&x) >= worst[0], "{x:?}");
        assert!(quadratic.reward(&x, &goal) >= worst[1], "{x:?}");
    }
    let corner: Vec<f64> = (0..4).map(|i| goal[i] + bounds[i]).collect();
    assert_eq!(task.reward(&corner), worst[0]);
}

/// A state of the wrong length is refused by name before anything is integrated, one state or
/// eight in lockstep (the check also lets the compiler unroll the loops over the state).
#[test]
fn a_step_of_a_state_of_the_wrong_length_panics_naming_both_lengths() {
    use dynamics::Lanes;
    let task = Task::new(cart_pole(), 0.02, vec![5.0, 20.0, 1.5, 20.0]).unwrap();
    let mut scratch = task.scratch();
    let one = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        task.step(&mut [0.0; 3], &[0.0], &mut scratch);
    }));
    let lanes = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        task.step_lanes(&mut [Lanes::<8>::default(); 5], &[Lanes::<8>::default()], [true; 8], &mut scratch);
    }));
    for (outcome, len) in [(one, 3), (lanes, 5)] {
        let payload = outcome.expect_err("a state of the wrong length panics");
        let message = payload.downcast_ref::<String>().expect("a formatted message");
        assert_eq!(message, &format!("the state has {len} components, the system 4"));
    }
}
