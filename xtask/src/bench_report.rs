//! `cargo xtask bench-report`: runs the criterion benchmarks (or reads existing results) and
//! condenses them into `<target dir>/bench-report.json` (the target directory cargo reports, so `CARGO_TARGET_DIR` is honoured) and a Markdown table: the basis update's
//! log-log exponents in `k` and `d`, its speedups over the dense refactor, and simulation speed.

use std::cell::RefCell;
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use benches::ids;

use crate::io::write_atomic;

/// Arguments of `bench-report`.
#[derive(Debug, clap::Args)]
pub struct BenchReportArgs {
    /// Run only the benchmarks the report needs, with short measurements.
    #[arg(long)]
    quick: bool,
    /// Do not run benchmarks; read the results criterion left in `<target dir>/criterion`.
    #[arg(long)]
    no_run: bool,
}

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The target directory cargo uses for the workspace, as `cargo metadata` reports it (so that
/// `CARGO_TARGET_DIR` and `build.target-dir` are honoured, as criterion honours them).
fn target_dir(root: &Path) -> anyhow::Result<PathBuf> {
    target_dir_of(cargo_metadata(root))
}

fn cargo_metadata(root: &Path) -> std::process::Command {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut command = std::process::Command::new(cargo);
    command.current_dir(root).args(["metadata", "--format-version", "1", "--no-deps"]);
    command
}

fn target_dir_of(mut metadata: std::process::Command) -> anyhow::Result<PathBuf> {
    let out = metadata.output().context("running cargo metadata")?;
    anyhow::ensure!(out.status.success(), "cargo metadata failed: {}", String::from_utf8_lossy(&out.stderr));
    let metadata: serde_json::Value =
        serde_json::from_slice(&out.stdout).context("reading cargo metadata")?;
    let dir = metadata["target_directory"].as_str().context("cargo metadata has no target_directory")?;
    Ok(PathBuf::from(dir))
}

/// One benchmark's result: its mean time in nanoseconds, and when criterion wrote it (its
/// `estimates.json`'s modification time).
#[derive(Debug, Clone, Copy)]
struct Measured {
    mean_ns: f64,
    written: std::time::SystemTime,
}

/// Every benchmark's result, by its full id.
fn read_results(dir: &Path) -> anyhow::Result<BTreeMap<String, Measured>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else { continue };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                if path.file_name().is_some_and(|n| n == "new") {
                    let bench: serde_json::Value =
                        serde_json::from_str(&std::fs::read_to_string(path.join("benchmark.json"))?)?;
                    let estimates = path.join("estimates.json");
                    let est: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&estimates)?)?;
                    let written = std::fs::metadata(&estimates)
                        .and_then(|m| m.modified())
                        .with_context(|| format!("reading when {} was written", estimates.display()))?;
                    if let (Some(id), Some(mean_ns)) =
                        (bench["full_id"].as_str(), est["mean"]["point_estimate"].as_f64())
                    {
                        out.insert(id.to_string(), Measured { mean_ns, written });
                    }
                } else {
                    stack.push(path);
                }
            }
        }
    }
    Ok(out)
}

/// How much earlier than the newest result a result may be written and still count as of the
/// same run: a full run of the benchmarks takes about ten minutes.
const SAME_RUN: std::time::Duration = std::time::Duration::from_secs(3600);

/// The results the report `read` that were written more than [`SAME_RUN`] before the newest of
/// them, by id: left by an earlier run, where this one measured only some benchmarks (a filter,
/// `--quick`) or `--no-run` read what was there. Their figures sit beside this run's in the
/// report, measured on another day or by another build. Results the report does not read (a
/// benchmark since renamed or removed leaves its directory behind) are not named.
fn earlier_results(results: &BTreeMap<String, Measured>, read: &BTreeSet<String>) -> Vec<String> {
    let read_ones = || results.iter().filter(|(id, _)| read.contains(*id));
    let Some(newest) = read_ones().map(|(_, m)| m.written).max() else { return Vec::new() };
    read_ones()
        .filter(|(_, m)| newest.duration_since(m.written).is_ok_and(|gap| gap > SAME_RUN))
        .map(|(id, _)| id.clone())
        .collect()
}

/// The groups of `ids` (their first two components, `rollouts/parallel`), for a short line.
fn groups(ids: &[String]) -> Vec<String> {
    let mut out: Vec<String> =
        ids.iter().map(|id| id.split('/').take(2).collect::<Vec<_>>().join("/")).collect();
    out.dedup();
    out
}

/// The share of lane-steps that simulate a trajectory in its domain, on a batch like a
/// learning iteration's: 50 trajectories of the zero policy (σ = 0.5) on task 1 of the system,
/// with its bounds (so that lanes end at different steps).
fn lane_utilization(system: &str) -> Option<f64> {
    use dynamics::Environment;
    let task = dynamics::Domain::from_name(system)?.sample(1);
    let policy = policy_gradient::LinearGaussianPolicy::zeros(
        policy_gradient::Features::GoalRelativeWithBias,
        task.state_dim(),
        vec![0.5; task.action_dim()],
    )
    .ok()?;
    let mut batch = policy_gradient::Batch::new(50, 150, 0.99);
    let stream = policy_gradient::Stream { seed: 1, task: 1, iteration: 0 };
    policy_gradient::rollout(&task, &policy, stream, 50, &mut batch).ok()?;
    Some(batch.lane_utilization())
}

/// The instruction set this build targets: its name and its vector width in bits. The
/// benchmarks that `bench-report` runs are built with the same flags (`.cargo/config.toml`, or
/// the caller's `RUSTFLAGS`, which `cargo bench` inherits).
fn instruction_set() -> (&'static str, u32) {
    if cfg!(target_feature = "avx512f") {
        ("AVX-512", 512)
    } else if cfg!(target_feature = "avx2") {
        ("AVX2", 256)
    } else if cfg!(target_arch = "x86_64") {
        ("SSE2", 128)
    } else {
        ("other", 128)
    }
}

/// The CPU's model name (`/proc/cpuinfo`), or `"unknown"`.
fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, name)| name.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}

/// Where the figures were measured: the CPU, the instruction set the build targets and what the
/// CPU offers, each system's lane count and the registers a lane vector takes, the threads.
fn machine() -> serde_json::Value {
    use dynamics::Environment;
    let (isa, bits) = instruction_set();
    let compiled: Vec<&str> = [
        ("avx512f", cfg!(target_feature = "avx512f")),
        ("avx2", cfg!(target_feature = "avx2")),
        ("fma", cfg!(target_feature = "fma")),
        ("sse4.2", cfg!(target_feature = "sse4.2")),
    ]
    .into_iter()
    .filter_map(|(name, on)| on.then_some(name))
    .collect();
    #[cfg(target_arch = "x86_64")]
    let detected = serde_json::json!({
        "avx512f": std::arch::is_x86_feature_detected!("avx512f"),
        "avx2": std::arch::is_x86_feature_detected!("avx2"),
        "fma": std::arch::is_x86_feature_detected!("fma"),
    });
    #[cfg(not(target_arch = "x86_64"))]
    let detected = serde_json::Value::Null;
    let mut lanes = serde_json::Map::new();
    let mut registers = serde_json::Map::new();
    for domain in dynamics::Domain::ALL {
        // An environment with process noise steps one trajectory at a time.
        let task = domain.sample(1);
        let n = if task.disturbance_dim() > 0 { 1 } else { task.lanes() };
        lanes.insert(domain.name().into(), serde_json::json!(n));
        registers.insert(domain.name().into(), serde_json::json!((n * 64).div_ceil(bits as usize)));
    }
    let unix_time =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    serde_json::json!({
        "cpu": cpu_model(),
        "instruction_set": isa,
        "vector_bits": bits,
        "target_features": compiled,
        "cpu_features_detected": detected,
        "lanes": lanes,
        "registers_per_lane_vector": registers,
        "threads_single": 1,
        "threads_all_cores": rayon::current_num_threads(),
        "unix_time": unix_time,
    })
}

/// `figures` divided by the reference loop's steps per second, system by system.
fn ratios(
    figures: &serde_json::Map<String, serde_json::Value>,
    reference: Option<f64>,
) -> serde_json::Map<String, serde_json::Value> {
    figures
        .iter()
        .filter_map(|(system, v)| Some((system.clone(), serde_json::json!(v.as_f64()? / reference?))))
        .collect()
}

/// The shares of a rollout's time `all` that its simulation alone (`simulation`) and its draws
/// alone (`draws`) take, and what is left of it (the policy, the records, the sums and the
/// bookkeeping), from the three benchmarks' times per batch.
fn time_shares(all: f64, simulation: f64, draws: f64) -> serde_json::Value {
    serde_json::json!({
        "simulation": simulation / all,
        "draws": draws / all,
        "rest": 1.0 - (simulation + draws) / all,
    })
}

fn percent(v: Option<f64>) -> String {
    v.map_or("n/a".to_string(), |v| format!("{:.0}%", 100.0 * v))
}

/// The "rest" cell of a [`time_shares`] split. Parts that add up to more than their whole
/// measured something else than the rollout (a faster spell of the machine, or code compiled
/// differently), and say so.
fn rest_cell(split: &serde_json::Value) -> String {
    let rest = split["rest"].as_f64();
    if rest.is_some_and(|r| r < 0.0) {
        format!("{} (the parts exceed the whole)", percent(rest))
    } else {
        percent(rest)
    }
}

fn slope(points: &[(f64, f64)]) -> Option<f64> {
    if points.len() < 2 {
        return None;
    }
    let lx: Vec<f64> = points.iter().map(|p| p.0.ln()).collect();
    let ly: Vec<f64> = points.iter().map(|p| p.1.ln()).collect();
    let n = lx.len() as f64;
    let (mx, my) = (lx.iter().sum::<f64>() / n, ly.iter().sum::<f64>() / n);
    Some(
        lx.iter().zip(&ly).map(|(a, b)| (a - mx) * (b - my)).sum::<f64>()
            / lx.iter().map(|a| (a - mx).powi(2)).sum::<f64>(),
    )
}

pub fn run(args: &BenchReportArgs) -> anyhow::Result<()> {
    let root = workspace();
    let target = target_dir(&root)?;
    if !args.no_run {
        let mut cmd = std::process::Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
        cmd.current_dir(&root).args(["bench", "-p", "benches", "--benches"]);
        // Criterion writes under `CARGO_TARGET_DIR` taken relative to the benchmark's own
        // directory (`benches/`), cargo relative to the workspace: an absolute path makes them
        // the same directory, the one read below.
        cmd.env("CARGO_TARGET_DIR", &target);
        if args.quick {
            // The cells the report's figures use, with criterion's shortest settings.
            cmd.args(["--", "--warm-up-time", "0.1", "--measurement-time", "0.3", ids::QUICK_FILTER]);
        }
        let status = cmd.status().context("running cargo bench")?;
        anyhow::ensure!(status.success(), "cargo bench failed");
    }
    let criterion = target.join("criterion");
    let results = read_results(&criterion)?;
    anyhow::ensure!(
        !results.is_empty(),
        "no criterion results in {}: run without --no-run",
        criterion.display()
    );
    // Every id the report reads, for `earlier_results`.
    let read = RefCell::new(BTreeSet::new());
    let get = |id: &str| {
        read.borrow_mut().insert(id.to_owned());
        results.get(id).map(|m| m.mean_ns)
    };

    // The revisit update's exponents (the O(k²d³) path: m = 1, the update path chosen by the
    // cost model from k ≥ 32 on; also reported for the always-update crossover group).
    let k_points: Vec<(f64, f64)> = [8usize, 16, 32, 64]
        .iter()
        .filter_map(|&k| {
            get(&ids::id(&ids::basis_revisit(1), &ids::basis_cell(16, k))).map(|t| (k as f64, t))
        })
        .collect();
    let d_points: Vec<(f64, f64)> = [4usize, 8, 16, 32]
        .iter()
        .filter_map(|&d| {
            get(&ids::id(&ids::basis_revisit(1), &ids::basis_cell(d, 32))).map(|t| (d as f64, t))
        })
        .collect();
    let mut speedups = Vec::new();
    for m in [1, 4] {
        for d in [4, 8, 16, 32, 64] {
            for k in [2, 4, 8, 16, 32, 64] {
                if let (Some(fast), Some(dense)) = (
                    get(&ids::id(&ids::basis_revisit(m), &ids::basis_cell(d, k))),
                    get(&ids::id(&ids::basis_dense(m), &ids::basis_cell(d, k))),
                ) {
                    speedups.push(serde_json::json!({ "d": d, "k": k, "m": m, "revisit_ns": fast, "dense_ns": dense, "speedup": dense / fast }));
                }
            }
        }
    }
    // Rollout throughput: 50 trajectories of 150 steps per benchmark iteration.
    let per_batch = (ids::ROLLOUT_TRAJECTORIES * ids::ROLLOUT_HORIZON) as f64;
    let (mut steps, mut parallel, mut speedup, mut env_steps) =
        (serde_json::Map::new(), serde_json::Map::new(), serde_json::Map::new(), serde_json::Map::new());
    let (mut portable, mut lockstep_gain, mut utilization) =
        (serde_json::Map::new(), serde_json::Map::new(), serde_json::Map::new());
    let (mut simulation, mut draws, mut shares) =
        (serde_json::Map::new(), serde_json::Map::new(), serde_json::Map::new());
    for system in dynamics::Domain::ALL.map(dynamics::Domain::name) {
        let single = get(&ids::id(ids::ROLLOUTS_SINGLE, system));
        let par = get(&ids::id(ids::ROLLOUTS_PARALLEL, system));
        let one_at_a_time = get(&ids::id(ids::ROLLOUTS_PORTABLE, system));
        if let Some(t) = single {
            steps.insert(system.into(), serde_json::json!(per_batch / (t * 1e-9)));
        }
        if let Some(t) = one_at_a_time {
            portable.insert(system.into(), serde_json::json!(per_batch / (t * 1e-9)));
        }
        if let (Some(a), Some(b)) = (one_at_a_time, single) {
            lockstep_gain.insert(system.into(), serde_json::json!(a / b));
        }
        if let Some(u) = lane_utilization(system) {
            utilization.insert(system.into(), serde_json::json!(u));
        }
        if let Some(t) = par {
            parallel.insert(system.into(), serde_json::json!(per_batch / (t * 1e-9)));
        }
        if let (Some(a), Some(b)) = (single, par) {
            speedup.insert(system.into(), serde_json::json!(a / b));
        }
        let part = |name: &str| get(&ids::id(ids::ROLLOUTS_PARTS, &format!("{system}/{name}")));
        let (whole, sim, drawn) =
            (part(ids::PART_ROLLOUT), part(ids::PART_SIMULATION), part(ids::PART_DRAWS));
        if let Some(t) = sim {
            simulation.insert(system.into(), serde_json::json!(per_batch / (t * 1e-9)));
        }
        if let Some(t) = drawn {
            draws.insert(system.into(), serde_json::json!(per_batch / (t * 1e-9)));
        }
        if let (Some(all), Some(sim), Some(drawn)) = (whole, sim, drawn) {
            let mut split = time_shares(all, sim, drawn);
            split["rollout_steps_per_sec"] = serde_json::json!(per_batch / (all * 1e-9));
            shares.insert(system.into(), split);
        }
        if let Some(t) = get(&ids::id(ids::DYNAMICS_STEP, system)) {
            let steps = ids::DYNAMICS_STEPS_PER_ITERATION as f64;
            env_steps.insert(system.into(), serde_json::json!(steps / (t * 1e-9)));
        }
    }
    // One learning session of `reproduce` per system, and its basis/coefficient update alone.
    let mut sessions = serde_json::Map::new();
    for system in dynamics::Domain::ALL.map(dynamics::Domain::name) {
        if let (Some(all), Some(update)) = (
            get(&ids::id(ids::PGELLA_DOMAIN_SESSION, system)),
            get(&ids::id(ids::PGELLA_DOMAIN_UPDATE, system)),
        ) {
            sessions.insert(
                system.into(),
                serde_json::json!({ "session_ns": all, "update_ns": update, "update_share": update / all }),
            );
        }
    }
    let reference =
        get(&ids::id(ids::ROLLOUTS_REFERENCE, ids::REFERENCE_SYSTEM)).map(|t| per_batch / (t * 1e-9));
    // The factor's rank update alone, against faer's.
    let rank_update = match (
        get(&ids::id(ids::RANK_UPDATE, ids::RANK_UPDATE_OWN)),
        get(&ids::id(ids::RANK_UPDATE, ids::RANK_UPDATE_FAER)),
    ) {
        (Some(own), Some(faer)) => {
            serde_json::json!({ "n": 1024, "rank": 32, "own_ns": own, "faer_ns": faer, "speedup": faer / own })
        }
        _ => serde_json::Value::Null,
    };
    let tasks: BTreeMap<String, f64> = results
        .iter()
        .filter(|(k, _)| {
            k.starts_with(&format!("{}/", ids::BASIS_TASKS))
                || k.starts_with(&format!("{}/", ids::PGELLA_SESSION))
        })
        .map(|(k, v)| (k.clone(), v.mean_ns))
        .collect();
    read.borrow_mut().extend(tasks.keys().cloned());
    let earlier = earlier_results(&results, &read.borrow());
    let machine = machine();
    let report = serde_json::json!({
        "machine": machine,
        "update": {
            "exponent_k": slope(&k_points),
            "exponent_k_cells": "basis_update/revisit/m1/d16_k{8,16,32,64}",
            "exponent_d": slope(&d_points),
            "exponent_d_cells": "basis_update/revisit/m1/d{4,8,16,32}_k32",
            "speedup_vs_dense": speedups,
            "rank_update": rank_update,
        },
        "rollout": {
            "steps_per_sec": steps,
            "steps_per_sec_all_cores": parallel,
            "parallel_speedup": speedup,
            "threads": rayon::current_num_threads(),
            "environment_steps_per_sec": env_steps,
            "portable_steps_per_sec": portable,
            "lockstep_speedup": lockstep_gain,
            "lane_utilization": utilization,
            "simulation_steps_per_sec": simulation,
            "draws_steps_per_sec": draws,
            "time_shares": shares,
            "lane_utilization_batch": "50 trajectories of 150 steps of the zero policy (σ = 0.5) on task 1, inside its bounds",
            "reference_cp_steps_per_sec": reference,
            "ratio_to_reference": {
                "single": ratios(&steps, reference),
                "all_cores": ratios(&parallel, reference),
                "portable": ratios(&portable, reference),
                "environment": ratios(&env_steps, reference),
            },
        },
        "cost_vs_tasks_ns": tasks,
        "session": sessions,
        "earlier_results": earlier,
    });
    let out = target.join("bench-report.json");
    write_atomic(&out, serde_json::to_string_pretty(&report)?.as_bytes())?;

    let mut md = String::new();
    writeln!(md, "| d | k | m | revisit | dense refactor | speedup |\n| --- | --- | --- | --- | --- | --- |")
        .unwrap();
    for s in &speedups {
        writeln!(
            md,
            "| {} | {} | {} | {:.1} µs | {:.1} µs | {:.2}× |",
            s["d"],
            s["k"],
            s["m"],
            s["revisit_ns"].as_f64().unwrap_or(0.0) / 1e3,
            s["dense_ns"].as_f64().unwrap_or(0.0) / 1e3,
            s["speedup"].as_f64().unwrap_or(0.0)
        )
        .unwrap();
    }
    let fmt = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.2}"));
    writeln!(
        md,
        "\nrevisit exponent in k (d = 16, k ≥ 8): {}; in d (k = 32): {}",
        fmt(slope(&k_points)),
        fmt(slope(&d_points))
    )
    .unwrap();
    if let (Some(own), Some(faer)) = (rank_update["own_ns"].as_f64(), rank_update["faer_ns"].as_f64()) {
        writeln!(
            md,
            "rank-32 update of an N = 1024 factor: {:.2} ms (faer's kernel: {:.2} ms, {:.2}×)",
            own / 1e6,
            faer / 1e6,
            faer / own
        )
        .unwrap();
    }
    writeln!(
        md,
        "\nmeasured on {}: {} ({}-bit vectors), {} threads for all cores",
        machine["cpu"].as_str().unwrap_or("unknown"),
        machine["instruction_set"].as_str().unwrap_or("?"),
        machine["vector_bits"],
        machine["threads_all_cores"]
    )
    .unwrap();
    writeln!(md, "\n| system | lanes | rollout steps/s, 1 thread | ÷ reference | all cores | ÷ reference | parallel speedup | one trajectory at a time | lockstep speedup | lane utilization | bare environment steps/s |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |").unwrap();
    for system in dynamics::Domain::ALL.map(dynamics::Domain::name) {
        let f = |m: &serde_json::Map<String, serde_json::Value>| {
            m.get(system).and_then(serde_json::Value::as_f64)
        };
        let e = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{:.2}M", v / 1e6));
        let times = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.2}×"));
        let share = f(&utilization).map_or("n/a".to_string(), |v| format!("{:.0}%", 100.0 * v));
        let ratio = |v: Option<f64>| match (v, reference) {
            (Some(v), Some(r)) => format!("{:.2}", v / r),
            _ => "n/a".to_string(),
        };
        writeln!(
            md,
            "| {system} | {} | {} | {} | {} | {} | {} | {} | {} | {share} | {} |",
            machine["lanes"][system],
            e(f(&steps)),
            ratio(f(&steps)),
            e(f(&parallel)),
            ratio(f(&parallel)),
            times(f(&speedup)),
            e(f(&portable)),
            times(f(&lockstep_gain)),
            e(f(&env_steps))
        )
        .unwrap();
    }
    if !shares.is_empty() {
        writeln!(md, "\nwhere a rollout's time goes (one thread; a batch, its simulation alone and its draws alone, back to back; the rest is the policy, the records, the sums and the bookkeeping)\n\n| system | rollout steps/s | simulation alone | share | draws alone | share | the rest |\n| --- | --- | --- | --- | --- | --- | --- |").unwrap();
        for (system, v) in &shares {
            let rate = |x: Option<f64>| x.map_or("n/a".to_string(), |v| format!("{:.2}M", v / 1e6));
            let f = |m: &serde_json::Map<String, serde_json::Value>| {
                rate(m.get(system).and_then(serde_json::Value::as_f64))
            };
            let pct = |key: &str| percent(v[key].as_f64());
            writeln!(
                md,
                "| {system} | {} | {} | {} | {} | {} | {} |",
                rate(v["rollout_steps_per_sec"].as_f64()),
                f(&simulation),
                pct("simulation"),
                f(&draws),
                pct("draws"),
                rest_cell(v)
            )
            .unwrap();
        }
    }
    if let Some(r) = reference {
        let ratio = steps
            .get("cp")
            .and_then(serde_json::Value::as_f64)
            .map_or("n/a".into(), |c| format!("{:.0}%", 100.0 * c / r));
        writeln!(md, "\nhand-written RK4 loop of the cart-pole (no policy): {:.2}M steps/s; the full rollout reaches {ratio} of it", r / 1e6).unwrap();
    }
    if !sessions.is_empty() {
        writeln!(md, "\n| system | one learning session | of which PG-ELLA's update | share |\n| --- | --- | --- | --- |").unwrap();
        for (system, v) in &sessions {
            let f = |key: &str| v[key].as_f64().unwrap_or(f64::NAN);
            writeln!(
                md,
                "| {system} | {:.1} µs | {:.1} µs | {:.1}% |",
                f("session_ns") / 1e3,
                f("update_ns") / 1e3,
                100.0 * f("update_share")
            )
            .unwrap();
        }
    }
    for (id, v) in &tasks {
        writeln!(md, "{id}: {:.1} µs", v / 1e3).unwrap();
    }
    if !earlier.is_empty() {
        writeln!(
            md,
            "\n{} of these results were written over an hour before the newest, by an earlier run (rerun them to compare them with the rest): {}",
            earlier.len(),
            groups(&earlier).join(", ")
        )
        .unwrap();
    }
    println!("{md}");
    eprintln!("wrote {}", out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_report_says_where_it_ran() {
        use dynamics::Environment;
        let m = machine();
        let (isa, bits) = instruction_set();
        assert_eq!(m["instruction_set"], isa);
        assert_eq!(m["vector_bits"], bits);
        assert!(!m["cpu"].as_str().unwrap().is_empty());
        for domain in dynamics::Domain::ALL {
            let lanes = m["lanes"][domain.name()].as_u64().unwrap();
            // An environment with process noise steps one trajectory at a time.
            let disturbed = domain.sample(1).disturbance_dim() > 0;
            assert!(
                if disturbed { lanes == 1 } else { lanes == 8 || lanes == 16 },
                "{}: {lanes} lanes",
                domain.name()
            );
            assert_eq!(
                m["registers_per_lane_vector"][domain.name()].as_u64().unwrap(),
                (lanes * 64).div_ceil(u64::from(bits))
            );
        }
        if cfg!(target_feature = "avx512f") {
            assert_eq!(isa, "AVX-512");
        }
    }

    #[test]
    fn every_rollout_figure_has_its_ratio_to_the_reference() {
        let figures: serde_json::Map<String, serde_json::Value> =
            [("sm".to_string(), serde_json::json!(30e6)), ("cp".to_string(), serde_json::json!(15e6))]
                .into_iter()
                .collect();
        let r = ratios(&figures, Some(10e6));
        assert_eq!(r["sm"], 3.0);
        assert_eq!(r["cp"], 1.5);
        assert!(ratios(&figures, None).is_empty());
    }

    #[test]
    fn a_rollouts_time_is_split_into_its_parts() {
        // 400 µs a batch, of which 160 µs simulating and 40 µs drawing: the rest is half.
        let v = time_shares(400.0, 160.0, 40.0);
        assert_eq!(v["simulation"], 0.4);
        assert_eq!(v["draws"], 0.1);
        assert_eq!(v["rest"], 0.5);
        assert_eq!(rest_cell(&v), "50%");
        // Parts timed in a faster spell than their whole: flagged, not printed as a share.
        let over = time_shares(400.0, 500.0, 40.0);
        assert_eq!(rest_cell(&over), "-35% (the parts exceed the whole)");
    }

    /// A result written two hours before the newest is named as an earlier run's; one five
    /// minutes before it is of the same run; one the report does not read is not named, nor
    /// counts as the newest.
    #[test]
    fn results_of_an_earlier_run_are_named() {
        use std::time::{Duration, SystemTime};
        let dir = std::env::temp_dir().join(format!("pgella-bench-earlier-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let write = |id: &str, mean: f64, age: Duration| {
            let new = dir.join(id).join("new");
            std::fs::create_dir_all(&new).unwrap();
            std::fs::write(new.join("benchmark.json"), serde_json::json!({ "full_id": id }).to_string())
                .unwrap();
            let estimates = new.join("estimates.json");
            let body = serde_json::json!({ "mean": { "point_estimate": mean } });
            std::fs::write(&estimates, body.to_string()).unwrap();
            let file = std::fs::File::options().write(true).open(&estimates).unwrap();
            file.set_modified(SystemTime::now() - age).unwrap();
        };
        write("rollouts/single/sm", 250e3, Duration::ZERO);
        write("rollouts/single/cp", 400e3, Duration::from_secs(300));
        write("rollouts/parallel/sm", 150e3, Duration::from_secs(7200));
        write("rollouts/parallel/cp", 260e3, Duration::from_secs(7300));
        // A benchmark since renamed: its old result stays on disk, and the report reads none.
        write("rollouts/draws/cp", 40e3, Duration::from_secs(7400));
        let results = read_results(&dir).unwrap();
        assert_eq!(results.len(), 5);
        assert_eq!(results["rollouts/single/cp"].mean_ns, 400e3);
        let read: BTreeSet<String> = results.keys().filter(|id| !id.contains("draws")).cloned().collect();
        let earlier = earlier_results(&results, &read);
        assert_eq!(earlier, ["rollouts/parallel/cp", "rollouts/parallel/sm"]);
        assert_eq!(groups(&earlier), ["rollouts/parallel"]);
        assert!(earlier_results(&BTreeMap::new(), &read).is_empty());
        // Read alone, the two of the earlier run are of one run: a newer result the report does
        // not read makes neither of them earlier.
        let parallel: BTreeSet<String> =
            results.keys().filter(|id| id.contains("parallel")).cloned().collect();
        assert!(earlier_results(&results, &parallel).is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_target_directory_is_the_one_cargo_uses() {
        let root = workspace();
        let elsewhere = std::env::temp_dir().join("pgella-bench-target");
        let mut command = cargo_metadata(&root);
        command.env("CARGO_TARGET_DIR", &elsewhere);
        assert_eq!(target_dir_of(command).unwrap(), elsewhere);
        let mut command = cargo_metadata(&root);
        command.env_remove("CARGO_TARGET_DIR");
        assert!(target_dir_of(command).unwrap().ends_with("target"));
    }
}
