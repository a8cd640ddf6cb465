//! The scalar engine: one trajectory at a time (and the end of a trajectory a lane began).

use dynamics::Environment;
use dynamics::lanes::dot as lane_dot;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::batch::{RolloutSpec, Trajectory, TrajectorySummary};
use super::engine::{Partial, Run, Scratch};
use super::summarize::{Sums, summarize};
use crate::policy::FeatureMap;

/// One trajectory from its start: its initial state drawn from `rng`, then [`steps_from`].
pub(crate) fn run_trajectory<const N: usize, E: Environment + ?Sized, F: FeatureMap>(
    run: Run<'_, E, F>,
    rng: &mut ChaCha8Rng,
    s: &mut Scratch<E::Scratch, N>,
    out: &mut TrajectorySummary,
    recorded: Option<&mut Trajectory>,
) {
    let env = run.env;
    let p = s.x.len();
    for v in &mut s.noise[..p] {
        *v = StandardNormal.sample(rng);
    }
    env.reset(&s.noise[..p], &mut s.x);
    let from = Partial { step: 0, discount: 1.0, sums: Sums::ZERO };
    steps_from(run, rng, from, s, 0, out, recorded);
}

/// A trajectory from step `first` (its discount and sums so far, its state in `s.x`, its record
/// `record` of `s.records` filled up to `first`) to its end, one step at a time, and its summary
/// into `out`; returns the steps taken here. A trajectory that a lane began ends here with the
/// same bits.
pub(crate) fn steps_from<const N: usize, E: Environment + ?Sized, F: FeatureMap>(
    run: Run<'_, E, F>,
    rng: &mut ChaCha8Rng,
    from: Partial,
    s: &mut Scratch<E::Scratch, N>,
    record: usize,
    out: &mut TrajectorySummary,
    mut recorded: Option<&mut Trajectory>,
) -> usize {
    let Run { env, policy, spec } = run;
    let RolloutSpec { horizon, gamma, .. } = spec;
    let Partial { step: first, mut discount, mut sums } = from;
    let (n, m) = (policy.n, policy.m);
    let record = s.records.lane_mut(record, n, m, horizon);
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
    summarize(&record, sums, n, m, &spec, &mut s.discounting, out);
    taken
}
