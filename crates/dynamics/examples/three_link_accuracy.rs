//! How accurate the three-link cart-pole's RK4 substeps are, and what a looser stiffness bound
//! would cost in accuracy (docs/performance.md, "The integrator's accuracy"):
//!
//! ```text
//! cargo run --release -p dynamics --example three_link_accuracy
//! ```
//!
//! For each bound `h λ_max ≤ s` it prints the mean substeps per control step over 300 sampled
//! tasks and the largest relative state error `‖x − x_ref‖ / ‖x_ref‖` against an
//! integration 16 times finer, over each task's episode (150 steps of actions drawn from
//! `N(0, 2²)`, until the reference leaves the bounds), and the same at the stiffest corner of
//! the ranges (the largest `λ_max` over the 1,024 corners of the ten ranges) over 150 steps of
//! `N(0, 1)` actions, against an integration 64 times finer.

use dynamics::Environment;
use dynamics::three_link::{ThreeLinkCartPole, ThreeLinkRanges};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

type Task = dynamics::Task<ThreeLinkCartPole>;

/// The states after each step of `actions` with `substeps` RK4 steps per control step, at most
/// `keep` of them, and none after the episode leaves the bounds (if `bounded`).
fn run(task: &Task, substeps: usize, actions: &[f64], keep: usize, bounded: bool) -> Vec<Vec<f64>> {
    let task = Task { substeps, ..task.clone() };
    let mut scratch = task.scratch();
    let mut x = task.initial_mean.clone();
    let mut out = Vec::new();
    for a in actions.iter().take(keep) {
        let outcome = task.step(&mut x, &[*a], &mut scratch);
        if bounded && outcome.terminated.is_some() {
            break;
        }
        out.push(x.clone());
    }
    out
}

/// The largest relative state error of `a` against `reference`, infinite if `a` is shorter.
fn error(a: &[Vec<f64>], reference: &[Vec<f64>]) -> f64 {
    if a.len() < reference.len() {
        return f64::INFINITY;
    }
    let norm = |v: &mut dyn Iterator<Item = f64>| v.map(|x| x * x).sum::<f64>().sqrt();
    a.iter()
        .zip(reference)
        .map(|(u, v)| norm(&mut u.iter().zip(v).map(|(p, q)| p - q)) / norm(&mut v.iter().copied()))
        .fold(0.0, f64::max)
}

fn actions(seed: u64, scale: f64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..150)
        .map(|_| {
            let z: f64 = StandardNormal.sample(&mut rng);
            scale * z
        })
        .collect()
}

fn main() {
    let ranges = ThreeLinkRanges::default();
    let bounds = [1.5, 2.0, 2.25, 2.5, 2.6, 2.7];
    // The stiffest corner: every combination of the ends of the ten ranges.
    let mut corner = ranges.sample(11).expect("the default ranges are valid");
    let mut stiffest = (0.0, corner.system);
    for bits in 0u32..1 << 10 {
        let end = |k: u32, r: [f64; 2]| if bits >> k & 1 == 1 { r[1] } else { r[0] };
        let mut s = corner.system;
        s.mc = end(0, ranges.mc);
        for j in 0..3 {
            s.l[j] = end(1 + j as u32, ranges.l[j]);
            s.a[j] = s.l[j] / 2.0;
            s.d[j] = end(4 + j as u32, ranges.d[j]);
            s.i[j] = end(7 + j as u32, ranges.i);
        }
        if s.damping_rate() > stiffest.0 {
            stiffest = (s.damping_rate(), s);
        }
    }
    corner.system = stiffest.1;
    println!("stiffest corner: λ_max = {:.0} s⁻¹, {:?}", stiffest.0, stiffest.1);
    let forcing = actions(7, 1.0);
    let reference = run(&corner, 64 * corner.system.substeps(corner.dt, 1.5), &forcing, 150, false);
    for s in bounds {
        let substeps = corner.system.substeps(corner.dt, s);
        let e = error(&run(&corner, substeps, &forcing, 150, false), &reference);
        println!("  h λ_max ≤ {s}: {substeps} substeps, largest relative error {e:.1e}");
    }
    println!("300 sampled tasks:");
    let tasks: Vec<Task> = (0..300).map(|seed| ranges.sample(seed).expect("valid ranges")).collect();
    for s in bounds {
        let (mut substeps, mut worst) = (0, (0.0_f64, 0));
        for (seed, task) in tasks.iter().enumerate() {
            let forcing = actions(seed as u64 + 99, 2.0);
            let reference = run(task, 16 * task.substeps, &forcing, 150, true);
            let n = task.system.substeps(task.dt, s);
            substeps += n;
            let e = error(&run(task, n, &forcing, reference.len(), true), &reference);
            if e > worst.0 {
                worst = (e, seed);
            }
        }
        let mean = substeps as f64 / tasks.len() as f64;
        println!(
            "  h λ_max ≤ {s}: {mean:.2} substeps on average, largest relative error {:.1e} (task {})",
            worst.0, worst.1
        );
    }
}
