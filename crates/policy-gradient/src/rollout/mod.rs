//! Deterministic parallel rollouts into a reusable batch.
//!
//! Trajectory `i` of iteration `k` on task `t` under base seed `s` draws all its randomness
//! (initial state and exploration noise) from its own ChaCha8 stream, seeded by a SplitMix64
//! mix of `(s, t, k, i)`. Trajectories are simulated in parallel with rayon but each writes only
//! its own summary, and every sum over trajectories runs in index order afterwards, so a batch
//! is bit-identical on one thread or many.
//!
//! On an environment that steps its states with vector instructions
//! ([`Environment::lockstep`]), [`Environment::lanes`] trajectories (8, or 16 on the three-link
//! cart-pole built for AVX-512) run in lockstep, one per lane, and a lane whose trajectory
//! ends takes the batch's next one: policy, noise, integration, reward, bounds and records
//! are the one-trajectory operations applied lanewise, a lane without a trajectory is masked
//! (it draws no noise and its state is held), and each lane keeps its own random stream.
//! Lane `l`'s summary is therefore bit-identical to the same trajectory simulated alone
//! ([`RolloutSpec::lockstep`] `= false` forces that path);
//! `lockstep_is_bit_identical_to_one_trajectory_at_a_time` checks it on every system, at both
//! widths.
//!
//! By concern: `stream` (the seeds and streams), `batch` (the settings, [`RolloutSpec`], and
//! the batch of summaries they produce), `logged` (trajectories sampled elsewhere read into a
//! batch), `lockstep` and `scalar` (the two simulation engines, over what `engine` gives
//! both), `summarize` (a trajectory's running sums and its summary).

mod batch;
mod engine;
mod lockstep;
mod logged;
mod scalar;
mod stream;
mod summarize;
#[cfg(test)]
mod tests;

pub use batch::{Batch, MAX_BATCH_ENTRIES, RolloutSpec, Summaries, Trajectory, TrajectorySummary};
use batch::{bounded, check_sizes};
pub use stream::Stream;

use engine::Scratch;
use lockstep::lockstep;
use scalar::run_trajectory;

use dynamics::Environment;
use rayon::prelude::*;

use crate::policy::{FeatureMap, LinearGaussianPolicy};
/// Simulates `count` trajectories of `policy` on `env` into `batch` (reusing its buffers), in
/// parallel on the current rayon pool. A trajectory that leaves the domain stops acting, and
/// each of its remaining steps earns the environment's [`Environment::worst_reward`], which is
/// no more than any state inside the bounds earns: leaving is never better than staying.
///
/// # Errors
/// [`Error::Dimension`](crate::Error) if the policy's features or actions do not fit the
/// environment; the batch is then unchanged.
pub fn rollout<E: Environment + ?Sized, F: FeatureMap>(
    env: &E,
    policy: &LinearGaussianPolicy<F>,
    stream: Stream,
    count: usize,
    batch: &mut Batch,
) -> crate::Result<()> {
    check_fit(env, policy)?;
    let (n, d) = (policy.n, policy.dim());
    check_sizes(count, batch.spec.horizon, d, n, policy.m)?;
    batch.trajectories.resize_with(count, || TrajectorySummary::new(d, n));
    let run = batch.run(env, policy);
    batch.lane_steps = 0;
    // Lanes draw no process noise: an environment with any steps one trajectory at a time.
    if batch.spec.lockstep && env.lockstep() && env.disturbance_dim() == 0 {
        batch.lane_steps = match env.lanes() {
            16 => lockstep::<16, _, _>(run, stream, &mut batch.trajectories),
            _ => lockstep::<8, _, _>(run, stream, &mut batch.trajectories),
        };
    } else {
        let scratch = || Scratch::<_, 1>::new(env, n, &run.spec, false);
        batch.trajectories.par_iter_mut().enumerate().for_each_init(scratch, |s, (index, summary)| {
            let mut rng = stream.trajectory_rng(index as u64);
            run_trajectory(run, &mut rng, s, summary, None);
        });
    }
    Ok(())
}

/// [`rollout`], recording every trajectory (its states, actions, rewards and termination) as
/// well as its summary: the same random streams, so the same trajectories and the same batch,
/// bit for bit. One trajectory at a time, with the allocation of the records.
///
/// # Errors
/// As [`rollout`].
pub fn rollout_recorded<E: Environment + ?Sized, F: FeatureMap>(
    env: &E,
    policy: &LinearGaussianPolicy<F>,
    stream: Stream,
    count: usize,
    batch: &mut Batch,
) -> crate::Result<Vec<Trajectory>> {
    check_fit(env, policy)?;
    let (n, d) = (policy.n, policy.dim());
    let run = batch.run(env, policy);
    let horizon = run.spec.horizon;
    check_sizes(count, horizon, d, n, policy.m)?;
    // The records: every step's state and action, for every trajectory.
    bounded("trajectories × horizon × (p + m + 1)", &[count, horizon, env.state_dim() + policy.m + 1])?;
    batch.trajectories.resize_with(count, || TrajectorySummary::new(d, n));
    let mut recorded = vec![Trajectory::default(); count];
    let scratch = || Scratch::<_, 1>::new(env, n, &run.spec, false);
    batch.trajectories.par_iter_mut().zip(recorded.par_iter_mut()).enumerate().for_each_init(
        scratch,
        |s, (index, (summary, trajectory))| {
            let mut rng = stream.trajectory_rng(index as u64);
            run_trajectory(run, &mut rng, s, summary, Some(trajectory));
        },
    );
    Ok(recorded)
}

/// Whether the policy's features and actions fit the environment.
fn check_fit<E: Environment + ?Sized, F: FeatureMap>(
    env: &E,
    policy: &LinearGaussianPolicy<F>,
) -> crate::Result<()> {
    let (p, m, n) = (env.state_dim(), env.action_dim(), policy.n);
    if policy.features.dim(p) != n {
        return Err(crate::Error::Dimension {
            what: "the policy's features",
            got: n,
            expected: policy.features.dim(p),
        });
    }
    if policy.m != m {
        return Err(crate::Error::Dimension { what: "the policy's actions", got: policy.m, expected: m });
    }
    Ok(())
}
