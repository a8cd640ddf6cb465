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
//! ([`Batch::lockstep`] `= false` forces that path);
//! `lockstep_is_bit_identical_to_one_trajectory_at_a_time` checks it on every system, at both
//! widths.

use dynamics::lanes::dot as lane_dot;
use dynamics::{Environment, Lanes, Real, Width};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

use crate::policy::{FeatureMap, LinearGaussianPolicy};

/// Where a batch's randomness comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stream {
    /// The base seed of the run.
    pub seed: u64,
    /// The task's index or key.
    pub task: u64,
    /// The iteration (or session) number.
    pub iteration: u64,
}

/// SplitMix64's finalizer, a bijective mix of 64 bits.
fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seed derived from `seed` for the purpose `domain` and item `index` (SplitMix64 chained):
/// how every crate of this workspace splits one run seed into independent streams.
pub fn derive_seed(seed: u64, domain: u64, index: u64) -> u64 {
    splitmix(splitmix(splitmix(seed) ^ domain) ^ index)
}

impl Stream {
    /// The generator of trajectory `index`.
    pub fn trajectory_rng(&self, index: u64) -> ChaCha8Rng {
        let mut h = splitmix(self.seed);
        for v in [self.task, self.iteration, index] {
            h = splitmix(h ^ v);
        }
        ChaCha8Rng::seed_from_u64(h)
    }
}

/// What an estimator needs of one trajectory, accumulated during the rollout.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectorySummary {
    /// `Σ_h ψ_h`, `ψ_h = ∇_θ log π(a_h | x_h)` (length `d`).
    pub score_sum: Vec<f64>,
    /// `Σ_h γ^h ψ_h` (length `d`).
    pub discounted_score_sum: Vec<f64>,
    /// `Σ_h φ_h φ_hᵀ` (`n × n`, column-major).
    pub feature_outer: Vec<f64>,
    /// The discounted return `Σ_h γ^h r_{h+1}` over the full horizon.
    pub discounted_return: f64,
    /// The paper's performance measure, the average reward `R(τ) = (1/H) Σ_h r_{h+1}` (Eq. 1).
    pub average_reward: f64,
    /// Actions taken (`H` unless the trajectory left the domain).
    pub steps: usize,
    /// Whether the trajectory left the domain (at its last step taken).
    pub terminated: bool,
}

/// The most numbers a batch's summaries, or one trajectory's records, may hold: 2²⁸ (2 GiB of
/// `f64`). A rollout or a batch from logs that would need more is [`crate::Error::TooLarge`],
/// checked with overflow-free products before anything is allocated.
pub const MAX_BATCH_ENTRIES: usize = 1 << 28;

/// Whether `factors` multiply to at most [`MAX_BATCH_ENTRIES`] (in `u128`, so no product wraps).
fn bounded(what: &'static str, factors: &[usize]) -> crate::Result<()> {
    let value = factors.iter().fold(1u128, |acc, &f| acc.saturating_mul(f as u128));
    if value <= MAX_BATCH_ENTRIES as u128 {
        Ok(())
    } else {
        Err(crate::Error::TooLarge { what, value, limit: MAX_BATCH_ENTRIES })
    }
}

/// The sizes a batch of `count` trajectories of `horizon` steps allocates for a policy of `d`
/// parameters over `n` features and `m` actions: the summaries (`2d + n²` each) and the
/// per-trajectory records (`n + 2m` per step).
fn check_sizes(count: usize, horizon: usize, d: usize, n: usize, m: usize) -> crate::Result<()> {
    let per_summary = (2 * d as u128 + (n as u128) * (n as u128)).min(usize::MAX as u128) as usize;
    bounded("trajectories × (2d + n²)", &[count, per_summary])?;
    bounded("horizon × (n + 2m)", &[horizon, n.saturating_add(m.saturating_mul(2))])?;
    bounded("trajectories × horizon", &[count, horizon])
}

impl TrajectorySummary {
    fn new(d: usize, n: usize) -> Self {
        Self {
            score_sum: vec![0.0; d],
            discounted_score_sum: vec![0.0; d],
            feature_outer: vec![0.0; n * n],
            discounted_return: 0.0,
            average_reward: 0.0,
            steps: 0,
            terminated: false,
        }
    }
}

/// One trajectory as a user logs it: the state each action was taken in, the actions, the
/// rewards, and whether it left the domain (at its last step). Row `h` of `states` (length
/// `p`) and of `actions` (length `m`) belong to step `h`; all three hold `steps` rows.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trajectory {
    /// `x_h`, row-major, `steps × p`.
    pub states: Vec<f64>,
    /// `a_h`, row-major, `steps × m`.
    pub actions: Vec<f64>,
    /// `r_{h+1} = R(x_h, a_h)`.
    pub rewards: Vec<f64>,
    /// Whether the trajectory left the domain at its last step.
    pub terminated: bool,
}

impl Trajectory {
    /// The number of steps taken.
    pub fn steps(&self) -> usize {
        self.rewards.len()
    }
}

/// What a rollout accumulates of each trajectory besides its rewards, steps and termination.
/// What is not accumulated is left empty (length 0) in every [`TrajectorySummary`], so a
/// reader that needs it gets a dimension error, never stale numbers.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Summaries {
    /// The score sums and `Σ_h φ_h φ_hᵀ`: everything, for PG-ELLA's Hessian
    /// ([`hessian`](crate::hessian)). The default.
    #[default]
    Full,
    /// The score sums, without `Σ_h φ_h φ_hᵀ`: what REINFORCE and eNAC read.
    Scores,
    /// Neither: the rewards alone, for evaluation episodes.
    Rewards,
}

/// `N` trajectory summaries of horizon `H`, reused from iteration to iteration.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// One summary per trajectory.
    pub trajectories: Vec<TrajectorySummary>,
    /// The horizon `H`.
    pub horizon: usize,
    /// The discount `γ` of the returns and discounted scores.
    pub gamma: f64,
    /// Whether to step [`Environment::lanes`] trajectories in lockstep where the environment
    /// supports it (the default); `false` simulates one trajectory at a time, with the same
    /// bits.
    pub lockstep: bool,
    /// What each trajectory's summary holds ([`Summaries::Full`] unless set); the sums left
    /// out are not computed, and the rest have the same bits either way.
    pub summaries: Summaries,
    /// The lane-steps the last lockstep [`rollout`] into this batch simulated (the lanes per
    /// step of each lockstep loop, whether or not every lane held a trajectory, and one per
    /// step of the last few trajectories, which finish one at a time); 0 if it ran one
    /// trajectory at a time or none has run. Set by [`rollout`].
    pub lane_steps: usize,
}

impl Batch {
    /// An empty batch for `count` trajectories of `horizon` steps.
    pub fn new(count: usize, horizon: usize, gamma: f64) -> Self {
        Self {
            // A capacity hint only: a count past the limits is refused by the rollout, not here.
            trajectories: Vec::with_capacity(count.min(1 << 16)),
            horizon,
            gamma,
            lockstep: true,
            summaries: Summaries::Full,
            lane_steps: 0,
        }
    }

    /// Number of trajectories.
    pub fn len(&self) -> usize {
        self.trajectories.len()
    }

    /// Whether the batch is empty.
    pub fn is_empty(&self) -> bool {
        self.trajectories.is_empty()
    }

    /// The mean of the trajectories' average rewards, the paper's performance.
    pub fn mean_average_reward(&self) -> f64 {
        self.trajectories.iter().map(|t| t.average_reward).sum::<f64>() / self.len() as f64
    }

    /// The fraction of trajectories that reached the horizon without leaving the domain.
    pub fn in_bounds_fraction(&self) -> f64 {
        self.trajectories.iter().filter(|t| !t.terminated).count() as f64 / self.len() as f64
    }

    /// The share of the lane-steps of the last lockstep [`rollout`] that simulated a
    /// trajectory still in its domain: actions taken over [`Batch::lane_steps`]. A lane whose
    /// trajectory ends takes the next one not yet started, so lanes idle only at the end of a
    /// rollout, once no trajectory is left to start (and the last two finish one at a time).
    /// NaN if the batch was not filled in lockstep.
    pub fn lane_utilization(&self) -> f64 {
        let taken: usize = self.trajectories.iter().map(|t| t.steps).sum();
        if self.lane_steps == 0 { f64::NAN } else { taken as f64 / self.lane_steps as f64 }
    }

    /// The estimators' input from logged trajectories of `policy` (states, actions, rewards,
    /// termination; nothing of this crate's internal conventions): each summary's features
    /// `φ(x_h)` relative to `goal`, scores `ψ_h = φ (a_h − μ_h)/σ²`, `Σφφᵀ`, and returns over
    /// `horizon` steps at discount `gamma`, where every step after a trajectory left earns
    /// `worst_reward` (as [`rollout`] does; for this crate's systems,
    /// `Environment::worst_reward`). The same numbers as a [`rollout`] that sampled those
    /// trajectories, to rounding: `rollout` forms `ψ` from its noise `ε/σ`, this from the
    /// actions.
    ///
    /// # Errors
    /// [`Error::Dimension`](crate::Error) if a trajectory's rows do not fit the policy and the
    /// goal, is longer than `horizon` or has no step; [`Error::InvalidPolicy`](crate::Error) if
    /// a value is not finite.
    pub fn from_trajectories<F: FeatureMap>(
        policy: &LinearGaussianPolicy<F>,
        goal: &[f64],
        trajectories: &[Trajectory],
        horizon: usize,
        gamma: f64,
        worst_reward: f64,
    ) -> crate::Result<Self> {
        policy.check()?;
        let (n, m, p) = (policy.n, policy.m, goal.len());
        if policy.features.dim(p) != n {
            return Err(crate::Error::Dimension { what: "the goal (state dimension)", got: p, expected: n });
        }
        if !(gamma.is_finite() && worst_reward.is_finite()) {
            return Err(crate::Error::InvalidPolicy { what: "γ and the worst reward must be finite" });
        }
        check_sizes(trajectories.len(), horizon, policy.dim(), n, m)?;
        let mut batch = Self::new(trajectories.len(), horizon, gamma);
        let mut record = Record {
            features: vec![0.0; n * horizon],
            weights: vec![0.0; m * horizon],
            discounted_weights: vec![0.0; m * horizon],
        };
        let (mut phi, mut w) = (vec![0.0; n], vec![0.0; m]);
        for t in trajectories {
            let steps = t.steps();
            if steps == 0 || steps > horizon {
                return Err(crate::Error::Dimension {
                    what: "a trajectory's steps (1 to the horizon)",
                    got: steps,
                    expected: horizon,
                });
            }
            if t.states.len() != steps * p {
                return Err(crate::Error::Dimension {
                    what: "a trajectory's states (steps × p)",
                    got: t.states.len(),
                    expected: steps * p,
                });
            }
            if t.actions.len() != steps * m {
                return Err(crate::Error::Dimension {
                    what: "a trajectory's actions (steps × m)",
                    got: t.actions.len(),
                    expected: steps * m,
                });
            }
            if t.states.iter().chain(&t.actions).chain(&t.rewards).any(|v| !v.is_finite()) {
                return Err(crate::Error::InvalidPolicy {
                    what: "a logged state, action or reward is not finite",
                });
            }
            let mut sums = Sums::ZERO;
            let mut discount = 1.0;
            for h in 0..steps {
                policy.features.write(&t.states[h * p..(h + 1) * p], goal, &mut phi);
                for (i, &f) in phi.iter().enumerate() {
                    record.features[i * horizon + h] = f;
                }
                policy.score_weights(&phi, &t.actions[h * m..(h + 1) * m], &mut w);
                for (j, &w) in w.iter().enumerate() {
                    record.weights[j * horizon + h] = w;
                    record.discounted_weights[j * horizon + h] = discount * w;
                }
                let terminated = (t.terminated && h + 1 == steps).then_some(dynamics::Termination::NonFinite);
                let outcome = dynamics::StepOutcome { reward: t.rewards[h], terminated };
                sums.add_with(worst_reward, h, horizon, gamma, discount, outcome);
                discount *= gamma;
            }
            let mut summary = TrajectorySummary::new(policy.dim(), n);
            summarize(&record, sums, (n, m, horizon, Summaries::Full), &mut summary);
            batch.trajectories.push(summary);
        }
        Ok(batch)
    }
}

/// One trajectory's record (features and score weights per step, one row per component),
/// from which its sums are formed once it ends.
struct Record {
    /// `φ_h[i]` at `i·H + h`.
    features: Vec<f64>,
    /// `ε_hj/σ_j` at `j·H + h`.
    weights: Vec<f64>,
    /// `γ^h ε_hj/σ_j` at `j·H + h`.
    discounted_weights: Vec<f64>,
}

/// Per-thread scratch of a rollout: the environment's scratch, the state, features, action
/// and noise buffers for one trajectory and for `N` lanes, and one record per lane (`N = 1`,
/// without lane buffers, for one trajectory at a time).
struct Scratch<S, const N: usize> {
    env: S,
    x: Vec<f64>,
    phi: Vec<f64>,
    a: Vec<f64>,
    noise: Vec<f64>,
    /// The process noise's standard normal draws of one step (`Environment::disturbance_dim`).
    xi: Vec<f64>,
    lx: Vec<Lanes<N>>,
    lphi: Vec<Lanes<N>>,
    la: Vec<Lanes<N>>,
    records: [Record; N],
}

impl<S, const N: usize> Scratch<S, N> {
    /// Scratch for `n` features and horizon `horizon` on `env` (the lane buffers only if
    /// `lanes`).
    fn new<E: Environment<Scratch = S> + ?Sized>(env: &E, n: usize, horizon: usize, lanes: bool) -> Self {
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
fn row(buffer: &[f64], i: usize, horizon: usize, steps: usize) -> &[f64] {
    &buffer[i * horizon..i * horizon + steps]
}

/// `Σ_h a_h b_h` with four interleaved partial sums (a fixed order, so the same bits on every
/// machine, and one the compiler can keep in vector registers).
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    dots(a, [b])[0]
}

/// [`dot`] of `a` with each of `K` vectors of its length, in one pass: every product is
/// [`dot`]'s, in [`dot`]'s order (so the same bits), and the `K` sums are independent chains of
/// additions, which the processor overlaps where one [`dot`] at a time waits on each addition.
#[inline]
fn dots<const K: usize>(a: &[f64], b: [&[f64]; K]) -> [f64; K] {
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
    check_sizes(count, batch.horizon, d, n, policy.m)?;
    batch.trajectories.resize_with(count, || TrajectorySummary::new(d, n));
    let (horizon, gamma, summaries) = (batch.horizon, batch.gamma, batch.summaries);
    let what = (horizon, gamma, summaries);
    batch.lane_steps = 0;
    // Lanes draw no process noise: an environment with any steps one trajectory at a time.
    if batch.lockstep && env.lockstep() && env.disturbance_dim() == 0 {
        batch.lane_steps = match env.lanes() {
            16 => lockstep::<16, _, _>(env, policy, stream, what, &mut batch.trajectories),
            _ => lockstep::<8, _, _>(env, policy, stream, what, &mut batch.trajectories),
        };
    } else {
        let scratch = || Scratch::<_, 1>::new(env, n, horizon, false);
        batch.trajectories.par_iter_mut().enumerate().for_each_init(scratch, |s, (index, summary)| {
            let mut rng = stream.trajectory_rng(index as u64);
            run_trajectory(env, policy, &mut rng, (horizon, gamma, summaries), s, summary, None);
        });
    }
    Ok(())
}

/// The lockstep part of [`rollout`] on `N` lanes; returns the lane-steps simulated.
fn lockstep<const N: usize, E: Environment + ?Sized, F: FeatureMap>(
    env: &E,
    policy: &LinearGaussianPolicy<F>,
    stream: Stream,
    what: (usize, f64, Summaries),
    trajectories: &mut [TrajectorySummary],
) -> usize
where
    Lanes<N>: Width,
{
    // Each chunk streams its trajectories through one vector of lanes; a chunk is split off
    // for another thread only where both keep at least two trajectories per lane, and chunks
    // are whole multiples of the lanes, so that the lanes stay busy (the bits of a trajectory
    // do not depend on its chunk).
    let count = trajectories.len();
    let chunks = rayon::current_num_threads().min(count / (2 * N)).max(1);
    let size = count.div_ceil(chunks).next_multiple_of(N).max(N);
    let scratch = || Scratch::<_, N>::new(env, policy.n, what.0, true);
    trajectories
        .par_chunks_mut(size)
        .enumerate()
        .map_init(scratch, |s, (chunk, out)| run_lanes(env, policy, stream, chunk * size, what, s, out))
        .sum()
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
    let (horizon, gamma, summaries) = (batch.horizon, batch.gamma, batch.summaries);
    check_sizes(count, horizon, d, n, policy.m)?;
    // The records: every step's state and action, for every trajectory.
    bounded("trajectories × horizon × (p + m + 1)", &[count, horizon, env.state_dim() + policy.m + 1])?;
    batch.trajectories.resize_with(count, || TrajectorySummary::new(d, n));
    let mut recorded = vec![Trajectory::default(); count];
    let scratch = || Scratch::<_, 1>::new(env, n, horizon, false);
    batch.trajectories.par_iter_mut().zip(recorded.par_iter_mut()).enumerate().for_each_init(
        scratch,
        |s, (index, (summary, trajectory))| {
            let mut rng = stream.trajectory_rng(index as u64);
            run_trajectory(env, policy, &mut rng, (horizon, gamma, summaries), s, summary, Some(trajectory));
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

/// The running sums of one trajectory.
#[derive(Clone, Copy)]
struct Sums {
    discounted_return: f64,
    total: f64,
    steps: usize,
    terminated: bool,
}

impl Sums {
    const ZERO: Self = Self { discounted_return: 0.0, total: 0.0, steps: 0, terminated: false };

    /// Adds step `h`'s reward at discount `γ^h`; if the step left the domain, also the
    /// environment's worst reward for each remaining step.
    #[inline]
    fn add<E: Environment + ?Sized>(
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
    fn add_reward(&mut self, discount: f64, reward: f64) {
        self.discounted_return += discount * reward;
        self.total += reward;
        self.steps += 1;
    }

    /// [`Sums::add`] with the worst reward given.
    #[inline]
    fn add_with(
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
const TAIL: usize = 2;

/// Trajectories `first …` (one per entry of `out`) streamed through `N` lanes in
/// lockstep: each lane runs one trajectory at a time, and when its trajectory ends (it leaves
/// the domain or reaches the horizon) its sums are formed and it starts the next one not yet
/// started. Each trajectory has its own random stream, step count and discount, so its numbers
/// do not depend on the lane, the chunk or the step at which it started. Returns the
/// lane-steps simulated.
#[allow(clippy::too_many_arguments)]
fn run_lanes<const N: usize, E: Environment + ?Sized, F: FeatureMap>(
    env: &E,
    policy: &LinearGaussianPolicy<F>,
    stream: Stream,
    first: usize,
    (horizon, gamma, summaries): (usize, f64, Summaries),
    s: &mut Scratch<E::Scratch, N>,
    out: &mut [TrajectorySummary],
) -> usize
where
    Lanes<N>: Width,
{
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
                let from = (step[l], discount[l], sums[l]);
                let what = (horizon, gamma, summaries);
                lane_steps += steps_from(env, policy, &mut rngs[l], what, from, s, l, &mut out[index], None);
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

#[allow(clippy::too_many_arguments)]
fn run_trajectory<const N: usize, E: Environment + ?Sized, F: FeatureMap>(
    env: &E,
    policy: &LinearGaussianPolicy<F>,
    rng: &mut ChaCha8Rng,
    (horizon, gamma, summaries): (usize, f64, Summaries),
    s: &mut Scratch<E::Scratch, N>,
    out: &mut TrajectorySummary,
    recorded: Option<&mut Trajectory>,
) {
    let p = s.x.len();
    for v in &mut s.noise[..p] {
        *v = StandardNormal.sample(rng);
    }
    env.reset(&s.noise[..p], &mut s.x);
    let from = (0, 1.0, Sums::ZERO);
    steps_from(env, policy, rng, (horizon, gamma, summaries), from, s, 0, out, recorded);
}

/// A trajectory from step `first` (its discount and sums so far, its state in `s.x`, its record
/// `s.records[record]` filled up to `first`) to its end, one step at a time, and its summary
/// into `out`; returns the steps taken here. A trajectory that a lane began ends here with the
/// same bits.
#[allow(clippy::too_many_arguments)]
fn steps_from<const N: usize, E: Environment + ?Sized, F: FeatureMap>(
    env: &E,
    policy: &LinearGaussianPolicy<F>,
    rng: &mut ChaCha8Rng,
    (horizon, gamma, summaries): (usize, f64, Summaries),
    (first, mut discount, mut sums): (usize, f64, Sums),
    s: &mut Scratch<E::Scratch, N>,
    record: usize,
    out: &mut TrajectorySummary,
    mut recorded: Option<&mut Trajectory>,
) -> usize {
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

/// The sums over the steps taken that `summaries` asks for: `Σ_h φ_h w_hj`, `Σ_h φ_h γ^h w_hj`
/// and `Σ_h φ_h φ_hᵀ`; the others are left empty.
fn summarize(
    record: &Record,
    sums: Sums,
    (n, m, horizon, summaries): (usize, usize, usize, Summaries),
    out: &mut TrajectorySummary,
) {
    let steps = sums.steps;
    if summaries == Summaries::Rewards {
        out.score_sum.clear();
        out.discounted_score_sum.clear();
    } else {
        out.score_sum.resize(m * n, 0.0);
        out.discounted_score_sum.resize(m * n, 0.0);
        for j in 0..m {
            let w = row(&record.weights, j, horizon, steps);
            let dw = row(&record.discounted_weights, j, horizon, steps);
            for i in 0..n {
                let [s, ds] = dots(row(&record.features, i, horizon, steps), [w, dw]);
                out.score_sum[j * n + i] = s;
                out.discounted_score_sum[j * n + i] = ds;
            }
        }
    }
    if summaries == Summaries::Full {
        out.feature_outer.resize(n * n, 0.0);
        let feature = |i| row(&record.features, i, horizon, steps);
        for c in 0..n {
            // Four rows at a time against row `c`, then the rest one by one.
            let mut r = 0;
            while r + 4 <= c + 1 {
                let v = dots(feature(c), [feature(r), feature(r + 1), feature(r + 2), feature(r + 3)]);
                for (k, v) in v.into_iter().enumerate() {
                    out.feature_outer[r + k + c * n] = v;
                    out.feature_outer[c + (r + k) * n] = v;
                }
                r += 4;
            }
            for r in r..=c {
                let v = dot(feature(r), feature(c));
                out.feature_outer[r + c * n] = v;
                out.feature_outer[c + r * n] = v;
            }
        }
    } else {
        out.feature_outer.clear();
    }
    out.discounted_return = sums.discounted_return;
    out.average_reward = sums.total / horizon as f64;
    out.steps = steps;
    out.terminated = sums.terminated;
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// The order the summaries have always been summed in, written out: four partial sums over
    /// the chunks of four, then `(s₀ + s₂) + (s₁ + s₃)` plus the remainder's sum. The curves
    /// of every saved run depend on these bits.
    fn reference(a: &[f64], b: &[f64]) -> f64 {
        let full = a.len() / 4 * 4;
        let mut s = [0.0; 4];
        for h in 0..full {
            s[h % 4] += a[h] * b[h];
        }
        let mut tail = -0.0;
        for h in full..a.len() {
            tail += a[h] * b[h];
        }
        (s[0] + s[2]) + (s[1] + s[3]) + tail
    }

    #[test]
    fn dots_sum_each_product_in_the_order_of_one_dot() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for n in 0..41 {
            let mut v = || (0..n).map(|_| rng.random_range(-1e3..1e3)).collect::<Vec<f64>>();
            let (a, b): (Vec<f64>, Vec<[Vec<f64>; 4]>) = (v(), vec![[v(), v(), v(), v()]]);
            let b = &b[0];
            let four = dots(&a, [&b[0], &b[1], &b[2], &b[3]]);
            let two = dots(&a, [&b[2], &b[3]]);
            for k in 0..4 {
                let want = reference(&a, &b[k]).to_bits();
                assert_eq!(four[k].to_bits(), want, "n = {n}, k = {k}");
                assert_eq!(dot(&a, &b[k]).to_bits(), want, "n = {n}, k = {k}");
                assert_eq!(dot(&b[k], &a).to_bits(), want, "n = {n}, k = {k}: products commute");
            }
            assert_eq!([two[0].to_bits(), two[1].to_bits()], [four[2].to_bits(), four[3].to_bits()]);
        }
    }

    /// Every sum of a summary lands in its own place, for each kind of summary, with the bits of
    /// one [`dot`] at a time.
    #[test]
    fn summaries_hold_each_sum_in_its_place() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for (n, m, horizon, steps) in
            [(1, 1, 5, 5), (2, 1, 9, 4), (5, 1, 20, 13), (7, 4, 30, 30), (3, 2, 11, 1)]
        {
            let mut v = |len| (0..len).map(|_| rng.random_range(-10.0..10.0)).collect::<Vec<f64>>();
            let record = Record {
                features: v(n * horizon),
                weights: v(m * horizon),
                discounted_weights: v(m * horizon),
            };
            let sums = Sums { steps, ..Sums::ZERO };
            let feature = |i| row(&record.features, i, horizon, steps);
            for summaries in [Summaries::Full, Summaries::Scores, Summaries::Rewards] {
                let mut out = TrajectorySummary::new(m * n, n);
                summarize(&record, sums, (n, m, horizon, summaries), &mut out);
                let scores = summaries != Summaries::Rewards;
                assert_eq!(out.score_sum.len(), if scores { m * n } else { 0 });
                assert_eq!(out.discounted_score_sum.len(), if scores { m * n } else { 0 });
                assert_eq!(out.feature_outer.len(), if summaries == Summaries::Full { n * n } else { 0 });
                assert_eq!(out.steps, steps);
                for (j, i) in (0..m).flat_map(|j| (0..n).map(move |i| (j, i))).filter(|_| scores) {
                    let w = row(&record.weights, j, horizon, steps);
                    let dw = row(&record.discounted_weights, j, horizon, steps);
                    let at = format!("n = {n}, m = {m}, action {j}, feature {i}");
                    assert_eq!(
                        out.score_sum[j * n + i].to_bits(),
                        reference(feature(i), w).to_bits(),
                        "{at}"
                    );
                    let want = reference(feature(i), dw).to_bits();
                    assert_eq!(out.discounted_score_sum[j * n + i].to_bits(), want, "{at}");
                }
                let outer = (0..n).flat_map(|r| (0..n).map(move |c| (r, c)));
                for (r, c) in outer.filter(|_| summaries == Summaries::Full) {
                    let want = reference(feature(r), feature(c)).to_bits();
                    assert_eq!(out.feature_outer[r + c * n].to_bits(), want, "n = {n}: ({r}, {c})");
                }
            }
        }
    }
}
