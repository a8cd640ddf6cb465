//! `cargo xtask simulate`: one trajectory of one task, as CSV plus a JSON description, so that
//! anyone can check it against their own integration of the same equations.

use std::path::PathBuf;

use anyhow::Context;
use dynamics::{AnyTask, Domain, Environment};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::io::write_atomic;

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
    /// The system: sm, cp, 3cp, quad or linear.
    #[arg(value_parser = parse_domain)]
    system: Domain,
    /// Seed of the task draw (parameters, goal, initial distribution) and of the initial state
    /// and random actions.
    #[arg(long, default_value_t = 0)]
    task_seed: u64,
    /// Number of steps `H`.
    #[arg(long, default_value_t = 150)]
    steps: usize,
    /// Actions to apply.
    #[arg(long, value_enum, default_value_t = Actions::Random)]
    actions: Actions,
    /// Output CSV; a JSON file with the same stem is written beside it.
    #[arg(long)]
    out: PathBuf,
}

fn parse_domain(name: &str) -> Result<Domain, String> {
    Domain::from_name(name)
        .ok_or_else(|| format!("unknown system '{name}': expected sm, cp, 3cp, quad or linear"))
}

/// Standard deviation of random actions per domain (in the action's units).
fn action_scale(domain: Domain) -> f64 {
    match domain {
        Domain::MassSpring | Domain::CartPole => 2.0,
        Domain::ThreeLink | Domain::Linear => 1.0,
        Domain::Quadrotor => 5.0,
    }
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
    let task = args.system.sample(args.task_seed);
    let (p, m) = (task.state_dim(), task.action_dim());
    // Initial state and actions come from their own stream, derived from the task seed.
    let mut rng = ChaCha8Rng::seed_from_u64(args.task_seed ^ 0x5349_4d55_4c41_5445);
    let noise: Vec<f64> = (0..p).map(|_| StandardNormal.sample(&mut rng)).collect();
    let mut x = vec![0.0; p];
    task.reset(&noise, &mut x);
    let initial_state = x.clone();

    let state_names = task.state_names();
    let action_names = task.action_names();
    let mut termination = None;
    // The CSV streams to disk row by row: a long simulation is never held in memory.
    pgella::write_atomic_with(&args.out, |csv| {
        write!(csv, "h,t")?;
        for name in state_names.iter().chain(&action_names) {
            write!(csv, ",{name}")?;
        }
        writeln!(csv, ",reward")?;
        let mut scratch = task.scratch();
        let mut a = vec![0.0; m];
        let scale = action_scale(args.system);
        for h in 0..args.steps {
            if args.actions == Actions::Random {
                for v in &mut a {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    *v = scale * z;
                }
            }
            let row_state = x.clone();
            let outcome = task.step(&mut x, &a, &mut scratch);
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
        "params": params(&task)?,
        "goal": task.goal(),
        "task_seed": args.task_seed,
        "steps": args.steps,
        "actions": format!("{:?}", args.actions).to_lowercase(),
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

fn params(task: &AnyTask) -> anyhow::Result<serde_json::Value> {
    let value = match task {
        AnyTask::MassSpring(t) => serde_json::to_value(t.system),
        AnyTask::CartPole(t) => serde_json::to_value(t.system),
        AnyTask::ThreeLink(t) => serde_json::to_value(t.system),
        AnyTask::Quadrotor(t) => serde_json::to_value(t.system),
        AnyTask::Linear(t) => serde_json::to_value(&t.system),
    };
    value.context("serializing the system's parameters")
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
                task_seed: 4,
                steps: 20,
                actions: Actions::Zero,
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
            assert_eq!(*first.last().unwrap(), task.reward(&x0));
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
