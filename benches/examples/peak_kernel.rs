//! The machine's unfused floating-point peak for one operation mix, measured: the roofline's
//! ceiling for a simulation that does that mix (`scripts/flop_count.py` counts a system's).
//!
//! ```text
//! cargo run --release -p benches --example peak_kernel -- ADD MUL DIV SQRT [SECONDS | rounds=R]
//! ```
//!
//! `ADD`, `MUL`, `DIV`, `SQRT` are the mix, in operations on doubles (per trajectory step, say;
//! only the ratios matter). Each round issues about 512 vector operations in that mix, each on
//! one register of the build's width (four doubles with AVX2, eight with AVX-512), to
//! independent chains: six per class with AVX2's 16 registers, eight with AVX-512's 32, two for
//! division and square root, whose throughput is lower, so that latency does not bound the
//! rate. Additions and multiplications are separate instructions (no FMA), as the simulation's
//! are. Prints the flops per second the rounds reached, over `SECONDS` (default 1), and the
//! operations each round issued. With `rounds=R` it runs exactly `64·R` rounds instead, for
//! `scripts/flop_count.py kernel` to count: a check of that script's mapping on a program
//! whose operations are known.

use dynamics::Lanes;

#[cfg(target_feature = "avx512f")]
const W: usize = 8;
#[cfg(not(target_feature = "avx512f"))]
const W: usize = 4;
#[cfg(target_feature = "avx512f")]
const CHAINS: usize = 8;
#[cfg(not(target_feature = "avx512f"))]
const CHAINS: usize = 6;
const SLOW_CHAINS: usize = 2;

type V = Lanes<W>;

fn splat(v: f64) -> V {
    Lanes([v; W])
}

fn add(a: V, b: V) -> V {
    Lanes(std::array::from_fn(|l| a.0[l] + b.0[l]))
}
fn mul(a: V, b: V) -> V {
    Lanes(std::array::from_fn(|l| a.0[l] * b.0[l]))
}
fn div(a: V, b: V) -> V {
    Lanes(std::array::from_fn(|l| a.0[l] / b.0[l]))
}
fn sqrt(a: V) -> V {
    Lanes(std::array::from_fn(|l| a.0[l].sqrt()))
}

/// Vector operations per round of each class: the mix scaled to about 512 in all, each a
/// multiple of its chain count.
fn per_round(mix: [f64; 4]) -> [usize; 4] {
    let total: f64 = mix.iter().sum();
    let chains = [CHAINS, CHAINS, SLOW_CHAINS, SLOW_CHAINS];
    std::array::from_fn(|c| {
        let n = (512.0 * mix[c] / total).round() as usize;
        if mix[c] > 0.0 { n.div_ceil(chains[c]).max(1) * chains[c] } else { 0 }
    })
}

fn main() {
    let text: Vec<String> = std::env::args().skip(1).collect();
    assert!(text.len() >= 4, "usage: peak_kernel ADD MUL DIV SQRT [SECONDS | rounds=R]");
    let args: Vec<f64> = text[..4].iter().map(|s| s.parse().expect("a number")).collect();
    let (seconds, fixed) = match text.get(4).map(String::as_str) {
        Some(r) if r.starts_with("rounds=") => (f64::INFINITY, Some(r[7..].parse::<u64>().expect("a count"))),
        Some(t) => (t.parse().expect("seconds"), None),
        None => (1.0, None),
    };
    let counts = per_round([args[0], args[1], args[2], args[3]]);
    // Rounds of every chain of a class at once.
    let (adds, muls) = (counts[0] / CHAINS, counts[1] / CHAINS);
    let (divs, sqrts) = (counts[2] / SLOW_CHAINS, counts[3] / SLOW_CHAINS);
    let (ca, cm, cd) = (
        std::hint::black_box(splat(1e-9)),
        std::hint::black_box(splat(0.999_999_9)),
        std::hint::black_box(splat(1.000_000_1)),
    );
    let mut a: [V; CHAINS] = std::array::from_fn(|i| splat(i as f64));
    let mut m: [V; CHAINS] = std::array::from_fn(|i| splat(1.0 + i as f64));
    let mut d: [V; SLOW_CHAINS] = std::array::from_fn(|i| splat(1.0 + i as f64));
    let mut s: [V; SLOW_CHAINS] = std::array::from_fn(|i| splat(2.0 + i as f64));
    let clock = std::time::Instant::now();
    let mut rounds = 0u64;
    while fixed.map_or_else(|| clock.elapsed().as_secs_f64() < seconds, |r| rounds < 64 * r) {
        for _ in 0..64 {
            for _ in 0..adds {
                for x in &mut a {
                    *x = add(*x, ca);
                }
            }
            for _ in 0..muls {
                for x in &mut m {
                    *x = mul(*x, cm);
                }
            }
            for _ in 0..divs {
                for x in &mut d {
                    *x = div(*x, cd);
                }
            }
            for _ in 0..sqrts {
                for x in &mut s {
                    *x = sqrt(*x);
                }
            }
        }
        rounds += 64;
    }
    let elapsed = clock.elapsed().as_secs_f64();
    std::hint::black_box((a, m, d, s));
    let ops: usize = counts.iter().sum();
    let flops = (rounds as f64) * (ops * W) as f64 / elapsed;
    println!(
        "{:.3} GFlop/s ({W} doubles per register; per round {} add, {} mul, {} div, {} sqrt vector operations)",
        flops / 1e9,
        counts[0],
        counts[1],
        counts[2],
        counts[3]
    );
}
