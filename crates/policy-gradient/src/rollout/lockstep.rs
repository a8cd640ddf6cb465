//! The lockstep engine: `N` trajectories stepped together, one per lane, each lane taking the
//! batch's next trajectory when its own ends.

use dynamics::lanes::dot as lane_dot;
use dynamics::{Environment, Lanes, Real, Width};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

use super::batch::{RolloutSpec, TrajectorySummary};
use super::engine::{Partial, Run, Scratch};
use super::scalar::steps_from;
use super::stream::Stream;
use super::summarize::{Sums, summarize};
use crate::policy::FeatureMap;

/// The lockstep part of [`rollout`](super::rollout) on `N` lanes; returns the lane-steps simulated.
pub(crate) fn lockstep<const N: usize, E: Environment + ?Sized, F: FeatureMap>(
    run: Run<'_, E, F>,
    stream: Stream,
    trajectories: &mut [TrajectorySummary],
) -> usize
where
    Lanes<N>: Width,
{
    let (env, policy) = (run.env, run.policy);
    // Each chunk streams its trajectories through one vector of lanes; a chunk is split off
    // for another thread only where both keep at least two trajectories per lane, and chunks
    // are whole multiples of the lanes, so that the lanes stay busy (the bits of a trajectory
    // do not depend on its chunk).
    let count = trajectories.len();
    let chunks = rayon::current_num_threads().min(count / (2 * N)).max(1);
    let size = count.div_ceil(chunks).next_multiple_of(N).max(N);
    let scratch = || Scratch::<_, N>::new(env, policy.n, &run.spec, true);
    trajectories
        .par_chunks_mut(size)
        .enumerate()
        .map_init(scratch, |s, (chunk, out)| run_lanes(run, stream, chunk * size, s, out))
        .sum()
}

/// At most this many trajectories still running, and none left to start: a rollout finishes
/// them one at a time. A step of eight lanes costs about as much as two or three single
/// trajectory steps (SM: 31 M lane-steps/s against 11 M steps/s one at a time), so below three
/// running lanes the vector no longer pays. Sixteen lanes of 3CP cost about four or five
/// (2.1 M lane-steps/s against 0.61 M, on AVX-512), so there the threshold is conservative.
pub(crate) const TAIL: usize = 2;

/// Trajectories `first …` (one per entry of `out`) streamed through `N` lanes in
/// lockstep: each lane runs one trajectory at a time, and when its trajectory ends (it leaves
/// the domain or reaches the horizon) its sums are formed and it starts the next one not yet
/// started. Each trajectory has its own random stream, step count and discount, so its numbers
/// do not depend on the lane, the chunk or the step at which it started. Returns the
/// lane-steps simulated.
pub(crate) fn run_lanes<const N: usize, E: Environment + ?Sized, F: FeatureMap>(
    run: Run<'_, E, F>,
    stream: Stream,
    first: usize,
    s: &mut Scratch<E::Scratch, N>,
    out: &mut [TrajectorySummary],
) -> usize
where
    Lanes<N>: Width,
{
    let Run { env, policy, spec } = run;
    let RolloutSpec { horizon, gamma, .. } = spec;
    let (n, m, p) = (policy.n, policy.m, s.x.len());
    if horizon == 0 {
        // No step to take: every summary is empty, as on the portable path.
        for summary in out.iter_mut() {
            summarize(
                &s.records.lane(0, n, m, horizon),
                Sums::ZERO,
                n,
                m,
                &spec,
                &mut s.discounting,
                summary,
            );
        }
        return 0;
    }
    let count = out.len();
    let goal = env.goal();
    // Per lane: the trajectory it runs (an index into `out`), its stream, step and discount.
    let mut running: [Option<usize>; N] = [None; N];
    let mut rngs: [ChaCha8Rng; N] = std::array::from_fn(|_| ChaCha8Rng::seed_from_u64(0));
    let mut step = [0usize; N];
    let mut discount = [1.0f64; N];
    let mut sums = [Sums::ZERO; N];
    let mut next = 0;
    // Whether every trajectory of the chunk has been started.
    let next_done = std::cell::Cell::new(count == 0);
    let mut start = |l: usize, s: &mut Scratch<E::Scratch, N>, rngs: &mut [ChaCha8Rng; N]| -> Option<usize> {
        if next == count {
            return None;
        }
        let index = next;
        next += 1;
        next_done.set(next == count);
        rngs[l] = stream.trajectory_rng((first + index) as u64);
        for v in &mut s.noise[..p] {
            *v = StandardNormal.sample(&mut rngs[l]);
        }
        env.reset(&s.noise[..p], &mut s.x);
        for i in 0..p {
            s.lx[i].0[l] = s.x[i];
        }
        Some(index)
    };
    for l in 0..N {
        running[l] = start(l, s, &mut rngs);
        if running[l].is_none() {
            // A lane without a trajectory idles at the last trajectory's initial state.
            for i in 0..p {
                s.lx[i].0[l] = s.x[i];
            }
        }
    }
    let mut lane_steps = 0;
    while running.iter().any(Option::is_some) {
        let active: [bool; N] = std::array::from_fn(|l| running[l].is_some());
        if next_done.get() && active.iter().filter(|&&a| a).count() <= TAIL {
            // The batch's last few trajectories: one at a time is cheaper than a vector of
            // mostly idle lanes, and gives the same bits.
            for l in 0..N {
                let Some(index) = running[l] else { continue };
                for i in 0..p {
                    s.x[i] = s.lx[i].0[l];
                }
                let from = Partial { step: step[l], discount: discount[l], sums: sums[l] };
                lane_steps += steps_from(run, &mut rngs[l], from, s, l, &mut out[index], None);
            }
            break;
        }
        policy.features.write(&s.lx, goal, &mut s.lphi);
        // Every lane is recorded: an idle lane's step is 0, and its record is never read again.
        // The lanes' records lie one after another in each buffer (`Record::zeros`), so that
        // every value is stored through one slice: where each lane had buffers of its own, their
        // start and length were loaded again for every value (AVX2: CP 1.4%, the quadrotor 3.1%
        // fewer instructions).
        let (features, weights) = (&mut s.records.features[..], &mut s.records.weights[..]);
        // Where each lane's first feature and first weight of this step go.
        let feature_at: [usize; N] = std::array::from_fn(|l| l * n * horizon + step[l]);
        let weight_at: [usize; N] = std::array::from_fn(|l| l * m * horizon + step[l]);
        for (i, f) in s.lphi.iter().enumerate() {
            for l in 0..N {
                features[feature_at[l] + i * horizon] = f.0[l];
            }
        }
        for j in 0..m {
            let mut eps = [0.0; N];
            for l in (0..N).filter(|&l| active[l]) {
                eps[l] = StandardNormal.sample(&mut rngs[l]);
            }
            let eps = Lanes(eps);
            let sigma = Lanes::splat(policy.sigma[j]);
            let mean: Lanes<N> = lane_dot(&policy.theta[j * n..(j + 1) * n], &s.lphi);
            s.la[j] = mean + sigma * eps;
            // ε/σ, as in the scalar rollout: the score weight of `score_weights`, from the noise.
            let w = eps / sigma;
            for l in 0..N {
                weights[weight_at[l] + j * horizon] = w.0[l];
            }
        }
        let outcomes = env.step_lanes(&mut s.lx, &s.la, active, &mut s.env);
        lane_steps += N;
        if running.iter().all(Option::is_some)
            && outcomes.iter().all(|o| o.terminated.is_none())
            && step.iter().all(|&h| h + 1 < horizon)
        {
            // No trajectory ends at this step (almost every step): only the sums move on.
            for l in 0..N {
                sums[l].add_reward(discount[l], outcomes[l].reward);
                step[l] += 1;
                discount[l] *= gamma;
            }
            continue;
        }
        for l in 0..N {
            let Some(index) = running[l] else { continue };
            sums[l].add(env, step[l], horizon, gamma, discount[l], outcomes[l]);
            step[l] += 1;
            discount[l] *= gamma;
            if sums[l].terminated || step[l] == horizon {
                let record = s.records.lane(l, n, m, horizon);
                summarize(&record, sums[l], n, m, &spec, &mut s.discounting, &mut out[index]);
                (step[l], discount[l], sums[l]) = (0, 1.0, Sums::ZERO);
                running[l] = start(l, s, &mut rngs);
            }
        }
    }
    lane_steps
}
