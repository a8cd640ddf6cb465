//! Every size a caller gives (trajectories, horizon, and their products with the policy's
//! dimensions) is bounded before anything is allocated: a request past the limits is a typed
//! `Error::TooLarge` naming the size and the limit, never an aborted allocation.

use dynamics::Domain;
use policy_gradient::{Batch, Features, LinearGaussianPolicy, Stream, rollout};

#[test]
fn sizes_past_the_limits_are_refused_before_anything_is_allocated() {
    use policy_gradient::{Error, MAX_BATCH_ENTRIES, Trajectory};
    let task = Domain::MassSpring.sample(0);
    let policy = LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, 2, vec![1.0]).unwrap();
    let stream = Stream { seed: 0, task: 0, iteration: 0 };
    // 10¹² trajectories, a horizon of 10¹⁰, and 2³³ × 2³³ (whose product wraps in 64 bits).
    for (count, horizon) in [(1_000_000_000_000, 5), (5, 10_000_000_000), (1 << 33, 1 << 33)] {
        let mut batch = Batch::new(count, horizon, 0.99);
        let error = rollout(&task, &policy, stream, count, &mut batch).unwrap_err();
        assert!(matches!(error, Error::TooLarge { limit, .. } if limit == MAX_BATCH_ENTRIES), "{error}");
        assert!(error.to_string().contains("is too large"), "{error}");
        let error = policy_gradient::rollout_recorded(&task, &policy, stream, count, &mut batch).unwrap_err();
        assert!(matches!(error, Error::TooLarge { .. }), "{error}");
    }
    let logged =
        vec![Trajectory { states: vec![0.0; 2], actions: vec![0.0], rewards: vec![-1.0], terminated: false }];
    let error = Batch::from_trajectories(&policy, &[0.0, 0.0], &logged, 1 << 40, 0.99, -1.0).unwrap_err();
    assert!(matches!(error, Error::TooLarge { .. }), "{error}");
    // Within the limits, the same calls work.
    let mut batch = Batch::new(10, 20, 0.99);
    rollout(&task, &policy, stream, 10, &mut batch).unwrap();
}
