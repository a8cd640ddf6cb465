//! The simulation engines: `N` trajectories in lockstep, one per lane, and one at a time.

use dynamics::lanes::dot as lane_dot;
use dynamics::{Environment, Lanes, Real, Width};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

use super::batch::{Summaries, Trajectory, TrajectorySummary};
use super::stream::Stream;
use super::summarize::summarize;
use crate::policy::{FeatureMap, LinearGaussianPolicy};

/// One trajectory's record (features and score weights per step, one row per component),
/// from which its sums are formed once it ends.
pub(crate) struct Record {
    /// `φ_h[i]` at `i·H + h`.
    pub(crate) features: Vec<f64>,
    /// `ε_hj/σ_j` at `j·H + h`.
    pub(crate) weights: Vec<f64>,
    /// `γ^h ε_hj/σ_j` at `j·H + h`.
    pub(crate) discounted_weights: Vec<f64>,
}

/// Per-thread scratch of a rollout: the environment's scratch, the state, features, action
/// and noise buffers for one trajectory and for `N` lanes, and one record per lane (`N = 1`,
/// without lane buffers, for one trajectory at a time).
pub(crate) struct Scratch<S, const N: usize> {
    pub(crate) env: S,
    pub(crate) x: Vec<f64>,
    pub(crate) phi: Vec<f64>,
    pub(crate) a: Vec<f64>,
    pub(crate) noise: Vec<f64>,
    /// The process noise's standard normal draws of one step (`Environment::disturbance_dim`).
    pub(crate) xi: Vec<f64>,
    pub(crate) lx: Vec<Lanes<N>>,
    pub(crate) lphi: Vec<Lanes<N>>,
    pub(crate) la: Vec<Lanes<N>>,
    pub(crate) records: [Record; N],
}

impl<S, const N: usize> Scratch<S, N> {
    /// Scratch for `n` features and horizon `horizon` on `env` (the lane buffers only if
    /// `lanes`).
    pub(crate) fn new<E: Environment<Scratch = S> + ?Sized>(
        env: &E,
        n: usize,
        horizon: usize,
        lanes: bool,
    ) -> Self {
        let (p, m) = (env.state_dim(), env.action_dim());
        let width = usize::from(lanes);
        Self {
            env: env.scratch(),
            x: vec![0.0; p],
            phi: vec![0.0; n],
            a: vec![0.0; m],
            noise: vec![0.0; p.max(m)],
            xi: vec![0.0; env.disturbance_dim()],
            lx: vec![Lanes::default(); width * p],
            lphi: vec![Lanes::default(); width * n],
            la: vec![Lanes::default(); width * m],
            records: std::array::from_fn(|_| Record {
                features: vec![0.0; n * horizon],
                weights: vec![0.0; m * horizon],
                discounted_weights: vec![0.0; m * horizon],
            }),
        }
    }
}

/// Component `i`'s first `steps` entries of a record with rows of length `horizon`.
#[inline]
pub(crate) fn row(buffer: &[f64], i: usize, horizon: usize, steps: usize) -> &[f64] {
    &buffer[i * horizon..i * horizon + steps]
}

/// `Σ_h a_h b_h` with four interleaved partial sums (a fixed order, so the same bits on every
/// machine, and one the compiler can keep in vector registers).
#[inline]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    dots(a, [b])[0]
}

/// [`dot`] of `a` with each of `K` vectors of its length, in one pass: every product is
/// [`dot`]'s, in [`dot`]'s order (so the same bits), and the `K` sums are independent chains of
/// additions, which the processor overlaps where one [`dot`] at a time waits on each addition.
#[inline]
pub(crate) fn dots<const K: usize>(a: &[f64], b: [&[f64]; K]) -> [f64; K] {
    let (xs, a_tail) = a.as_chunks::<4>();
    let b = b.map(|b| b[..a.len()].as_chunks::<4>());
    let mut acc = [[0.0; 4]; K];
    for (c, x) in xs.iter().enumerate() {
        for k in 0..K {
            let y = &b[k].0[c];
            for l in 0..4 {
                acc[k][l] += x[l] * y[l];
            }
        }
    }
    std::array::from_fn(|k| {
        let tail: f64 = a_tail.iter().zip(b[k].1).map(|(x, y)| x * y).sum();
        let acc = acc[k];
        (acc[0] + acc[2]) + (acc[1] + acc[3]) + tail
    })
}

/// What every trajectory of a rollout shares: the environment, the policy, and the batch's
/// settings (horizon, discount, which sums to keep), apart from the output buffers.
pub(crate) struct RolloutSpec<'a, E: ?Sized, F> {
    pub(crate) env: &'a E,
    pub(crate) policy: &'a LinearGaussianPolicy<F>,
    pub(crate) horizon: usize,
    pub(crate) gamma: f64,
    pub(crate) summaries: Summaries,
}

impl<E: ?Sized, F> Clone for RolloutSpec<'_, E, F> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<E: ?Sized, F> Copy for RolloutSpec<'_, E, F> {}

/// Where a trajectory stands when it is continued: the step it is at, its discount and its
/// sums so far.
#[derive(Clone, Copy)]
pub(crate) struct Partial {
    pub(crate) step: usize,
    pub(crate) discount: f64,
    pub(crate) sums: Sums,
}

/// The lockstep part of [`rollout`] on `N` lanes; returns the lane-steps simulated.
pub(crate) fn lockstep<const N: usize, E: Environment + ?Sized, F: FeatureMap>(
    spec: RolloutSpec<'_, E, F>,
    stream: Stream,
    trajectories: &mut [TrajectorySummary],
) -> usize
where
    Lanes<N>: Width,
{
    let (env, policy) = (spec.env, spec.policy);
    // Each chunk streams its trajectories through one vector of lanes; a chunk is split off
    // for another thread only where both keep at least two trajectories per lane, and chunks
    // are whole multiples of the lanes, so that the lanes stay busy (the bits of a trajectory
    // do not depend on its chunk).
    let count = trajectories.len();
    let chunks = rayon::current_num_threads().min(count / (2 * N)).max(1);
    let size = count.div_ceil(chunks).next_multiple_of(N).max(N);
    let scratch = || Scratch::<_, N>::new(env, policy.n, spec.horizon, true);
    trajectories
        .par_chunks_mut(size)
        .enumerate()
        .map_init(scratch, |s, (chunk, out)| run_lanes(spec, stream, chunk * size, s, out))
        .sum()
}

/// The running sums of one trajectory.
#[derive(Clone, Copy)]
pub(crate) struct Sums {
    pub(crate) discounted_return: f64,
    pub(crate) total: f64,
    pub(crate) steps: usize,
    pub(crate) terminated: bool,
}

impl Sums {
    pub(crate) const ZERO: Self = Self { discounted_return: 0.0, total: 0.0, steps: 0, terminated: false };

    /// Adds step `h`'s reward at discount `γ^h`; if the step left the domain, also the
    /// environment's worst reward for each remaining step.
    #[inline]
    pub(crate) fn add<E: Environment + ?Sized>(
        &mut self,
        env: &E,
        h: usize,
        horizon: usize,
        gamma: f64,
        discount: f64,
        outcome: dynamics::StepOutcome,
    ) {
        let worst = if outcome.terminated.is_some() { env.worst_reward() } else { 0.0 };
        self.add_with(worst, h, horizon, gamma, discount, outcome);
    }

    /// Adds the reward of a step that stayed in the domain, at its discount.
    #[inline]
    pub(crate) fn add_reward(&mut self, discount: f64, reward: f64) {
        self.discounted_return += discount * reward;
        self.total += reward;
        self.steps += 1;
    }

    /// [`Sums::add`] with the worst reward given.
    #[inline]
    pub(crate) fn add_with(
        &mut self,
        worst: f64,
        h: usize,
        horizon: usize,
        gamma: f64,
        discount: f64,
        outcome: dynamics::StepOutcome,
    ) {
        self.add_reward(discount, outcome.reward);
        if outcome.terminated.is_some() {
            // The remaining steps earn the worst reward inside the bounds.
            let mut discount = discount * gamma;
            for _ in h + 1..horizon {
                self.discounted_return += discount * worst;
                self.total += worst;
                discount *= gamma;
            }
            self.terminated = true;
        }
    }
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
    spec: RolloutSpec<'_, E, F>,
    stream: Stream,
    first: usize,
    s: &mut Scratch<E::Scratch, N>,
    out: &mut [TrajectorySummary],
) -> usize
where
    Lanes<N>: Width,
{
    let RolloutSpec { env, policy, horizon, gamma, summaries } = spec;
    let (n, m, p) = (policy.n, policy.m, s.x.len());
    if horizon == 0 {
        // No step to take: every summary is empty, as on the portable path.
        for summary in out.iter_mut() {
            summarize(&s.records[0], Sums::ZERO, (n, m, horizon, summaries), summary);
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
                lane_steps += steps_from(spec, &mut rngs[l], from, s, l, &mut out[index], None);
            }
            break;
        }
        policy.features.write(&s.lx, goal, &mut s.lphi);
        // Every lane is recorded: an idle lane's step is 0, and its record is never read again.
        for (i, f) in s.lphi.iter().enumerate() {
            for (l, record) in s.records.iter_mut().enumerate() {
                record.features[i * horizon + step[l]] = f.0[l];
            }
        }
        let lane_discount = Lanes(discount);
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
            let dw = lane_discount * w;
            for (l, record) in s.records.iter_mut().enumerate() {
                record.weights[j * horizon + step[l]] = w.0[l];
                record.discounted_weights[j * horizon + step[l]] = dw.0[l];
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
                summarize(&s.records[l], sums[l], (n, m, horizon, summaries), &mut out[index]);
                (step[l], discount[l], sums[l]) = (0, 1.0, Sums::ZERO);
                running[l] = start(l, s, &mut rngs);
            }
        }
    }
    lane_steps
}

pub(crate) fn run_trajectory<const N: usize, E: Environment + ?Sized, F: FeatureMap>(
    spec: RolloutSpec<'_, E, F>,
    rng: &mut ChaCha8Rng,
    s: &mut Scratch<E::Scratch, N>,
    out: &mut TrajectorySummary,
    recorded: Option<&mut Trajectory>,
) {
    let env = spec.env;
    let p = s.x.len();
    for v in &mut s.noise[..p] {
        *v = StandardNormal.sample(rng);
    }
    env.reset(&s.noise[..p], &mut s.x);
    let from = Partial { step: 0, discount: 1.0, sums: Sums::ZERO };
    steps_from(spec, rng, from, s, 0, out, recorded);
}

/// A trajectory from step `first` (its discount and sums so far, its state in `s.x`, its record
/// `s.records[record]` filled up to `first`) to its end, one step at a time, and its summary
/// into `out`; returns the steps taken here. A trajectory that a lane began ends here with the
/// same bits.
pub(crate) fn steps_from<const N: usize, E: Environment + ?Sized, F: FeatureMap>(
    spec: RolloutSpec<'_, E, F>,
    rng: &mut ChaCha8Rng,
    from: Partial,
    s: &mut Scratch<E::Scratch, N>,
    record: usize,
    out: &mut TrajectorySummary,
    mut recorded: Option<&mut Trajectory>,
) -> usize {
    let RolloutSpec { env, policy, horizon, gamma, summaries } = spec;
    let Partial { step: first, mut discount, mut sums } = from;
    let (n, m) = (policy.n, policy.m);
    let record = &mut s.records[record];
    for h in first..horizon {
        policy.features.write(&s.x, env.goal(), &mut s.phi);
        for (i, &f) in s.phi.iter().enumerate() {
            record.features[i * horizon + h] = f;
        }
        for j in 0..m {
            let eps: f64 = StandardNormal.sample(rng);
            let mean: f64 = lane_dot(&policy.theta[j * n..(j + 1) * n], &s.phi);
            s.a[j] = mean + policy.sigma[j] * eps;
            // The score's weight (`LinearGaussianPolicy::score_weights`) from the noise the
            // action was drawn with: (a_j − μ_j)/σ_j² = ε_j/σ_j, without the cancellation.
            let w = eps / policy.sigma[j];
            record.weights[j * horizon + h] = w;
            record.discounted_weights[j * horizon + h] = discount * w;
        }
        if let Some(t) = recorded.as_deref_mut() {
            t.states.extend_from_slice(&s.x);
            t.actions.extend_from_slice(&s.a);
        }
        // Process noise, where the environment has any: drawn after the action's, from the
        // same stream (no draw, and no number changed, where it has none).
        let outcome = if s.xi.is_empty() {
            env.step(&mut s.x, &s.a, &mut s.env)
        } else {
            for v in &mut s.xi {
                *v = StandardNormal.sample(rng);
            }
            env.step_disturbed(&mut s.x, &s.a, &s.xi, &mut s.env)
        };
        if let Some(t) = recorded.as_deref_mut() {
            t.rewards.push(outcome.reward);
            t.terminated = outcome.terminated.is_some();
        }
        sums.add(env, h, horizon, gamma, discount, outcome);
        discount *= gamma;
        if sums.terminated {
            break;
        }
    }
    let taken = sums.steps - first;
    summarize(record, sums, (n, m, horizon, summaries), out);
    taken
}
