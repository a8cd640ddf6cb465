//! `cargo xtask simulate`: one trajectory of one task, as CSV plus a JSON description, so that
//! anyone can check it against their own integration of the same equations.

use std::path::{Path, PathBuf};

use anyhow::Context;
use dynamics::{AnyTask, Domain, Environment};
use policy_gradient::{Features, LinearGaussianPolicy};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::experiment::{ValidExperiment, experiment_path};
use crate::io::write_atomic;

/// The stream of a simulation's initial state and random actions: the task seed XOR this tag
/// (ASCII "SIMULATE"), so that it never coincides with the task draw's own stream.
const SIMULATE_STREAM: u64 = 0x5349_4d55_4c41_5445;

/// Which actions to apply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Actions {
    /// `a_h = 0` (for the quadrotor: every rotor at hover speed).
    Zero,
    /// `a_h ~ N(0, s²)` per component, seeded by the task seed, with a per-domain scale `s`.
    Random,
}

/// Arguments of `simulate`.
#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    /// The system.
    #[arg(value_parser = crate::cli::domain())]
    system: Domain,
    /// Seed of the task draw (parameters, goal, initial distribution) and of the initial state
    /// and random actions (default 0; with a `learned.json` policy the file gives it).
    #[arg(long)]
    task_seed: Option<u64>,
    /// Number of steps `H`.
    #[arg(long, default_value_t = 150)]
    steps: usize,
    /// Actions to apply.
    #[arg(long, value_enum, default_value_t = Actions::Random)]
    actions: Actions,
    /// Act with a learned policy's mean action `Θᵀφ(x)` instead of `--actions`: a
    /// `learned.json` of `cargo xtask reproduce` (with `--task`, `--seed-index`, `--fraction`;
    /// the task is rebuilt from the run's ranges), or a policy's JSON
    /// (`{"features", "n", "m", "theta", "sigma"}`) for the task of `--task-seed`.
    #[arg(long)]
    policy: Option<PathBuf>,
    /// With a `learned.json` policy: the task's index in the run.
    #[arg(long, default_value_t = 0)]
    task: usize,
    /// With a `learned.json` policy: the seed's index in the run.
    #[arg(long, default_value_t = 0)]
    seed_index: usize,
    /// With a `learned.json` policy: the fraction of tasks observed whose basis gives `θ(t)`
    /// (default: the largest).
    #[arg(long)]
    fraction: Option<f64>,
    /// With a `learned.json` policy: the run's experiment file (default:
    /// `experiments/<domain>.toml`), whose ranges the tasks were drawn from.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output CSV; a JSON file with the same stem is written beside it.
    #[arg(long)]
    out: PathBuf,
}

/// The policy `--policy` names, the task it acts on, and how it was chosen (for the JSON).
struct Chosen {
    policy: LinearGaussianPolicy,
    task: AnyTask,
    task_seed: u64,
    source: serde_json::Value,
}

/// Reads `--policy`: a `learned.json` (its task rebuilt from the run's ranges and checked
/// against the parameters the file records) or a policy's JSON (for the task of `--task-seed`).
fn chosen_policy(args: &SimulateArgs, path: &Path) -> anyhow::Result<Chosen> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let json: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let is_learned =
        json.get("format").and_then(|f| f.as_str()).is_some_and(|f| f.starts_with("pg-ella-rs learned.json"));
    if !is_learned {
        let policy: LinearGaussianPolicy = serde_json::from_value(json).with_context(|| {
            format!("{}: neither a learned.json nor a policy ({{\"features\", \"n\", \"m\", \"theta\", \"sigma\"}})", path.display())
        })?;
        policy.check().with_context(|| format!("{}: the policy", path.display()))?;
        let task_seed = args.task_seed.unwrap_or(0);
        let source = serde_json::json!({ "file": path.display().to_string() });
        return Ok(Chosen { policy, task: args.system.sample(task_seed), task_seed, source });
    }
    anyhow::ensure!(
        args.task_seed.is_none(),
        "--task-seed with a learned.json policy: the file gives each task's seed; choose the task with --task"
    );
    let domain = json["domain"].as_str().unwrap_or_default();
    anyhow::ensure!(
        domain == args.system.name(),
        "{}: holds policies of `{domain}`, not of `{}`",
        path.display(),
        args.system.name()
    );
    let seed = json["seeds"].get(args.seed_index).with_context(|| {
        format!(
            "{}: --seed-index {} (it holds {} seeds)",
            path.display(),
            args.seed_index,
            json["seeds"].as_array().map_or(0, Vec::len)
        )
    })?;
    let fractions = seed["fractions"].as_array().context("learned.json without fractions")?;
    let fraction = match args.fraction {
        None => fractions.last(),
        Some(f) => fractions.iter().find(|e| e["fraction"].as_f64() == Some(f)),
    }
    .with_context(|| {
        let have: Vec<f64> = fractions.iter().filter_map(|e| e["fraction"].as_f64()).collect();
        let asked = args.fraction.map_or_else(|| "(the largest)".to_string(), |f| f.to_string());
        format!("{}: --fraction {asked} (it holds {have:?})", path.display())
    })?;
    let entry = fraction["tasks"].get(args.task).with_context(|| {
        format!(
            "{}: --task {} (it holds {} tasks)",
            path.display(),
            args.task,
            fraction["tasks"].as_array().map_or(0, Vec::len)
        )
    })?;
    let theta: Vec<f64> =
        serde_json::from_value(entry["theta"].clone()).context("learned.json: a task's theta")?;
    let recorded = &seed["tasks"][args.task];
    let task_seed = recorded["task_seed"].as_u64().context("learned.json: a task without its task_seed")?;
    let config = args.config.clone().unwrap_or_else(|| experiment_path(args.system));
    let experiment = ValidExperiment::load(&config)?;
    // The run seed, where the tasks share a structure drawn per run (`lq`'s planted span).
    let run_seed = seed["seed"].as_u64().context("learned.json: a seed without its run seed")?;
    let task = experiment.ranges().sample_in_run(run_seed, task_seed)?;
    anyhow::ensure!(
        crate::experiment::outputs::params(&task)? == recorded["params"],
        "{}'s ranges do not give task {} of {}: pass the run's experiment file with --config",
        config.display(),
        args.task,
        path.display()
    );
    let mut policy = LinearGaussianPolicy::zeros(
        Features::GoalRelativeWithBias,
        task.state_dim(),
        experiment.policy.sigma.clone(),
    )?;
    anyhow::ensure!(
        theta.len() == policy.theta.len(),
        "{}: θ of length {} for a policy of {} parameters",
        path.display(),
        theta.len(),
        policy.theta.len()
    );
    policy.theta = theta;
    let source = serde_json::json!({
        "file": path.display().to_string(),
        "seed_index": args.seed_index,
        "fraction": fraction["fraction"],
        "task": args.task,
        "config": config.display().to_string(),
    });
    Ok(Chosen { policy, task, task_seed, source })
}

/// The JSON description's path: the CSV's with the extension `json`. Refused when the two
/// would coincide (an `--out` that already ends in `.json`).
fn json_path(out: &std::path::Path) -> anyhow::Result<PathBuf> {
    let json = out.with_extension("json");
    anyhow::ensure!(
        json != out,
        "--out {}: the CSV and its JSON description would share this name; give a path ending in .csv",
        out.display()
    );
    Ok(json)
}

pub fn run(args: &SimulateArgs) -> anyhow::Result<()> {
    let json_path = json_path(&args.out)?;
    let chosen = args.policy.as_deref().map(|path| chosen_policy(args, path)).transpose()?;
    let task_seed = chosen.as_ref().map_or(args.task_seed.unwrap_or(0), |c| c.task_seed);
    let task = chosen.as_ref().map_or_else(|| args.system.sample(task_seed), |c| c.task.clone());
    let (p, m) = (task.state_dim(), task.action_dim());
    if let Some(c) = &chosen {
        anyhow::ensure!(
            c.policy.m == m && c.policy.features.dim(p) == c.policy.n,
            "--policy: a policy of {} features and {} actions for a system of {p} states and {m} actions",
            c.policy.n,
            c.policy.m
        );
    }
    // Initial state and actions come from their own stream, derived from the task seed.
    let mut rng = ChaCha8Rng::seed_from_u64(task_seed ^ SIMULATE_STREAM);
    let noise: Vec<f64> = (0..p).map(|_| StandardNormal.sample(&mut rng)).collect();
    let mut x = vec![0.0; p];
    task.reset(&noise, &mut x);
    let initial_state = x.clone();

    let state_names = task.state_names();
    let action_names = task.action_names();
    let mut termination = None;
    // The CSV streams to disk row by row: a long simulation is never held in memory.
    records::write_atomic_with(&args.out, |csv| {
        write!(csv, "h,t")?;
        for name in state_names.iter().chain(&action_names) {
            write!(csv, ",{name}")?;
        }
        writeln!(csv, ",reward")?;
        let mut scratch = task.scratch();
        let mut a = vec![0.0; m];
        let mut xi = vec![0.0; task.disturbance_dim()];
        let scale = args.system.random_action_scale();
        let mut phi = vec![0.0; chosen.as_ref().map_or(0, |c| c.policy.n)];
        for h in 0..args.steps {
            if let Some(c) = &chosen {
                c.policy.features.write(&x, task.goal(), &mut phi);
                c.policy.mean(&phi, &mut a);
            } else if args.actions == Actions::Random {
                for v in &mut a {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    *v = scale * z;
                }
            }
            let row_state = x.clone();
            // Process noise (`lq`), from the same stream after the step's actions; none elsewhere.
            for v in &mut xi {
                *v = StandardNormal.sample(&mut rng);
            }
            let outcome = task.step_disturbed(&mut x, &a, &xi, &mut scratch);
            write!(csv, "{h},{}", h as f64 * task.dt())?;
            for v in row_state.iter().chain(&a) {
                write!(csv, ",{v}")?;
            }
            writeln!(csv, ",{}", outcome.reward)?;
            if let Some(t) = outcome.terminated {
                termination = Some((h, t));
                break;
            }
        }
        Ok(())
    })
    .with_context(|| format!("writing {}", args.out.display()))?;

    let meta = serde_json::json!({
        "system": args.system.name(),
        "dt": task.dt(),
        "initial_state": initial_state,
        "state_names": state_names,
        "action_names": action_names,
        "params": crate::experiment::outputs::params(&task)?,
        "goal": task.goal(),
        "task_seed": task_seed,
        "steps": args.steps,
        "actions": if chosen.is_some() { "policy_mean".to_string() } else { format!("{:?}", args.actions).to_lowercase() },
        "policy": chosen.as_ref().map(|c| serde_json::json!({ "source": c.source, "theta": c.policy.theta, "features": "[x - goal, 1]" })),
        "reward": "r_h = -||x_h - goal||, for the action a_h applied in state x_h",
        "integrator": "classical RK4, action held constant over [t, t + dt)",
        "substeps": task.substeps(),
        "terminated": termination.map(|(h, t)| serde_json::json!({ "step": h, "reason": format!("{t:?}") })),
    });
    write_atomic(&json_path, serde_json::to_string_pretty(&meta)?.as_bytes())?;
    if let Some((h, t)) = termination {
        eprintln!("the trajectory left the domain at step {h} ({t:?}); rows up to it were written");
    } else {
        eprintln!("wrote {} steps to {} and {}", args.steps, args.out.display(), json_path.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_out_path_that_would_overwrite_the_csv_with_the_json_is_refused() {
        let message = format!("{:#}", json_path(std::path::Path::new("x.json")).unwrap_err());
        assert!(message.contains("--out x.json") && message.contains("share this name"), "{message}");
        assert_eq!(json_path(std::path::Path::new("runs/x.csv")).unwrap(), PathBuf::from("runs/x.json"));
        assert_eq!(json_path(std::path::Path::new("x")).unwrap(), PathBuf::from("x.json"));
    }

    #[test]
    fn writes_the_documented_columns_and_keys() {
        let dir = std::env::temp_dir().join(format!("xtask-simulate-{}", std::process::id()));
        for domain in Domain::ALL {
            let out = dir.join(format!("{}.csv", domain.name()));
            let args = SimulateArgs {
                system: domain,
                task_seed: Some(4),
                steps: 20,
                actions: Actions::Zero,
                policy: None,
                task: 0,
                seed_index: 0,
                fraction: None,
                config: None,
                out: out.clone(),
            };
            run(&args).unwrap();
            let csv = std::fs::read_to_string(&out).unwrap();
            let task = domain.sample(4);
            let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
            let mut want = vec!["h".to_string(), "t".to_string()];
            want.extend(task.state_names());
            want.extend(task.action_names());
            want.push("reward".to_string());
            assert_eq!(header, want);
            let meta: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap()).unwrap();
            for key in ["system", "dt", "initial_state", "state_names", "action_names", "params"] {
                assert!(meta.get(key).is_some(), "{key} missing for {domain}");
            }
            assert_eq!(meta["system"], domain.name());
            // The first row holds the initial state and, with zero actions, R(x_0) = −‖x_0 − g‖.
            let first: Vec<f64> =
                csv.lines().nth(1).unwrap().split(',').map(|v| v.parse().unwrap()).collect();
            let x0: Vec<f64> =
                meta["initial_state"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            assert_eq!(&first[2..2 + x0.len()], &x0[..]);
            // `lq`'s reward is of the state a step reaches, −‖x₁‖² (the second row's state).
            let rewarded = if domain == Domain::Lq {
                let second: Vec<f64> =
                    csv.lines().nth(2).unwrap().split(',').map(|v| v.parse().unwrap()).collect();
                second[2..2 + x0.len()].to_vec()
            } else {
                x0.clone()
            };
            assert_eq!(*first.last().unwrap(), task.reward(&rewarded));
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
    /// A learned policy of a `reproduce` run acts on the task it was learned for: every row's
    /// action is `Θᵀ[x − g, 1]` of that row's state with the file's `θ(t)`, bit for bit; and
    /// a wrong selection or a task seed alongside the file is an error that names it.
    #[test]
    fn a_learned_policy_runs_on_the_task_it_was_learned_for() {
        let dir = std::env::temp_dir().join(format!("xtask-simulate-policy-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let experiment =
            ValidExperiment::load(&experiment_path(Domain::MassSpring)).unwrap().quick().unwrap();
        let progress = crate::experiment::progress::Progress::new();
        crate::experiment::run_experiment(
            &experiment,
            &dir,
            crate::experiment::RunOptions::test("test"),
            &progress,
        )
        .unwrap();
        let learned = dir.join("learned.json");
        let out = dir.join("trajectory.csv");
        let args = |task: usize, task_seed: Option<u64>, fraction: Option<f64>| SimulateArgs {
            system: Domain::MassSpring,
            task_seed,
            steps: 30,
            actions: Actions::Random,
            policy: Some(learned.clone()),
            task,
            seed_index: 0,
            fraction,
            config: None,
            out: out.clone(),
        };
        run(&args(1, None, None)).unwrap();
        let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&learned).unwrap()).unwrap();
        let seed = &json["seeds"][0];
        let theta: Vec<f64> = serde_json::from_value(
            seed["fractions"].as_array().unwrap().last().unwrap()["tasks"][1]["theta"].clone(),
        )
        .unwrap();
        let goal: Vec<f64> = serde_json::from_value(seed["tasks"][1]["goal"].clone()).unwrap();
        let mut policy = LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, 2, vec![1.0]).unwrap();
        policy.theta = theta;
        let csv = std::fs::read_to_string(&out).unwrap();
        let (mut phi, mut a) = (vec![0.0; 3], vec![0.0; 1]);
        let mut rows = 0;
        for line in csv.lines().skip(1) {
            let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
            policy.features.write(&v[2..4], &goal, &mut phi);
            policy.mean(&phi, &mut a);
            assert_eq!(v[4].to_bits(), a[0].to_bits(), "{line}");
            rows += 1;
        }
        assert!(rows > 0);
        let meta: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.with_extension("json")).unwrap()).unwrap();
        assert_eq!(meta["actions"], "policy_mean");
        assert_eq!(meta["task_seed"], seed["tasks"][1]["task_seed"]);
        let message = |a: SimulateArgs| format!("{:#}", run(&a).unwrap_err());
        assert!(message(args(1, Some(3), None)).contains("--task-seed"));
        assert!(message(args(99, None, None)).contains("--task 99"));
        assert!(message(args(1, None, Some(0.2))).contains("--fraction 0.2 (it holds"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
