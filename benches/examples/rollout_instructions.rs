//! A fixed rollout workload for instruction counting, which does not depend on what else the
//! machine runs (unlike the criterion timings):
//!
//! ```text
//! cargo build --release -p benches --example rollout_instructions
//! valgrind --tool=cachegrind --cache-sim=no target/release/examples/rollout_instructions 2 3cp
//! ```
//!
//! `REPS` batches (default 2) of 48 trajectories of 150 steps of the zero policy with `σ = 0.5`
//! on task 1 of `SYSTEM` (default `3cp`), bounds lifted, on one thread; it prints the summed
//! mean average reward (the same digits before and after a change that keeps the bits) and the
//! throughput. `SUMMARIES=scores` or `SUMMARIES=rewards` keeps fewer of the per-trajectory
//! sums (`Summaries`; the default is `full`), which measures what the sums cost.

use dynamics::Domain;
use policy_gradient::{Batch, Stream, rollout};

fn main() {
    let mut args = std::env::args().skip(1);
    let reps: u64 = args.next().map_or(2, |s| s.parse().expect("REPS is a count"));
    let domain = args.next().map_or(Domain::ThreeLink, |s| {
        Domain::ALL.into_iter().find(|d| d.name() == s).expect("SYSTEM is sm, cp, 3cp, quad, linear or lq")
    });
    let (task, policy) = benches::rollout_workload(domain);
    let summaries = match std::env::var("SUMMARIES").as_deref() {
        Ok("rewards") => policy_gradient::Summaries::Rewards,
        Ok("scores") => policy_gradient::Summaries::Scores,
        _ => policy_gradient::Summaries::Full,
    };
    let mut batch = Batch::new(48, 150, 0.99).with_summaries(summaries);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("one thread");
    let mut sum = 0.0;
    let clock = std::time::Instant::now();
    // Inside the pool, as a learner calls its rollouts (no hand-off to the pool per batch).
    pool.install(|| {
        for iteration in 0..reps {
            rollout(&task, &policy, Stream { seed: 1, task: 0, iteration }, 48, &mut batch)
                .expect("the rollout runs");
            sum += batch.mean_average_reward();
        }
    });
    let rate = (reps * 48 * 150) as f64 / clock.elapsed().as_secs_f64() / 1e6;
    println!("{sum:.17e} {rate:.3} M steps/s");
}
