//! Project chores, run as `cargo xtask <command>`; see `cargo xtask --help`.

use clap::{Parser, Subcommand};

/// Chores of the PG-ELLA workspace: run `cargo xtask <command> --help` for each.
#[derive(Debug, Parser)]
#[command(name = "cargo xtask", arg_required_else_help = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the workspace's crates and what each is for.
    Crates,
}

fn main() {
    let cli = Cli::parse();
    match cli.command {
        Command::Crates => {
            for (name, what) in CRATES {
                println!("{name:<16} {what}");
            }
        }
    }
}

const CRATES: &[(&str, &str)] = &[
    ("linalg-kron", "Kronecker/vec utilities and the exact incremental solve of the basis system"),
    ("lasso", "coordinate-descent Lasso (Gram and design-matrix forms) with duality-gap certificates"),
    ("policy-gradient", "linear-Gaussian policies, parallel rollouts, REINFORCE and eNAC"),
    ("dynamics", "the paper's four systems, RK4, task samplers and LQR"),
    ("pgella", "Algorithm 1: the online multi-task learner"),
];
