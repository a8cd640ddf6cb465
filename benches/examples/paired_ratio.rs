//! Each system's rollout rate as a ratio to the scalar reference loop, the two timed in
//! alternation inside one process:
//!
//! ```text
//! cargo run --release -p benches --example paired_ratio [ROUNDS [SYSTEM ...]]
//! ```
//!
//! `bench-report`'s "÷ reference" columns divide two criterion means measured minutes apart.
//! On a machine whose speed moves between levels within seconds (the virtual machines this
//! project is measured on ran the cart-pole's rollouts at 12 to 27 M steps/s within minutes,
//! docs/performance.md), such a ratio is as noisy as the two figures. Here each round times about 50 ms of rollouts of
//! `rollouts/single`'s workload (50 trajectories of 150 steps, one thread, the lanes in
//! lockstep) and about 50 ms of the reference loop, in alternating order, and the ratio of the
//! two rates is taken per round. It prints, for each system (default: all), the medians of
//! both rates and of the ratios over `ROUNDS` rounds (default 30), with the ratios' middle
//! half.

use benches::Reference;
use benches::ids::{ROLLOUT_HORIZON as HORIZON, ROLLOUT_TRAJECTORIES as TRAJECTORIES};
use dynamics::Domain;
use policy_gradient::{Batch, Stream, rollout};
use std::time::Instant;

/// The time each half of a round takes, about.
const HALF_ROUND: f64 = 0.05;

fn main() {
    let mut args = std::env::args().skip(1);
    let rounds: usize = args.next().map_or(30, |s| s.parse().expect("ROUNDS is a count"));
    assert!(rounds > 0, "ROUNDS must be at least 1");
    let names: Vec<String> = args.collect();
    let domains: Vec<Domain> = if names.is_empty() {
        Domain::ALL.to_vec()
    } else {
        names
            .iter()
            .map(|s| {
                Domain::ALL
                    .into_iter()
                    .find(|d| d.name() == s)
                    .unwrap_or_else(|| panic!("unknown system {s:?}: sm, cp, 3cp, quad, linear or lq"))
            })
            .collect()
    };
    let reference = Reference::new();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("one thread");
    let steps = (TRAJECTORIES * HORIZON) as f64;
    pool.install(|| {
        for domain in domains {
            let (task, policy) = benches::rollout_workload(domain);
            let mut batch = Batch::new(TRAJECTORIES, HORIZON, 0.99);
            let mut iteration = 0u64;
            let mut rollouts = |count: usize| {
                let clock = Instant::now();
                for _ in 0..count {
                    iteration += 1;
                    rollout(&task, &policy, Stream { seed: 1, task: 0, iteration }, TRAJECTORIES, &mut batch)
                        .expect("the rollout runs");
                    std::hint::black_box(batch.mean_average_reward());
                }
                count as f64 * steps / clock.elapsed().as_secs_f64()
            };
            let references = |count: usize| {
                let clock = Instant::now();
                for _ in 0..count {
                    std::hint::black_box(reference.batch());
                }
                count as f64 * steps / clock.elapsed().as_secs_f64()
            };
            // Batches per half round, from one of each (after one to warm up).
            rollouts(1);
            references(1);
            let per_half = |rate: f64| ((HALF_ROUND * rate / steps).round() as usize).max(1);
            let (r_count, q_count) = (per_half(rollouts(1)), per_half(references(1)));
            let (mut rates, mut refs, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
            for round in 0..rounds {
                let (r, q) = if round % 2 == 0 {
                    let r = rollouts(r_count);
                    (r, references(q_count))
                } else {
                    let q = references(q_count);
                    (rollouts(r_count), q)
                };
                rates.push(r);
                refs.push(q);
                ratios.push(r / q);
            }
            let (low, mid, high) = quartiles(&mut ratios);
            println!(
                "{}: rollout {:.2} M steps/s, reference {:.2} M (medians of {rounds} rounds); ratio {mid:.3} (middle half {low:.3}-{high:.3})",
                domain.name(),
                quartiles(&mut rates).1 / 1e6,
                quartiles(&mut refs).1 / 1e6,
            );
        }
    });
}

/// The lower quartile, median and upper quartile of `v` (nearest rank).
fn quartiles(v: &mut [f64]) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((q * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
    (at(0.25), at(0.5), at(0.75))
}
