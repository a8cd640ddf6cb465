//! Project chores, run as `cargo xtask <command>`; see `cargo xtask --help`.

mod baseline;
mod bench_report;
mod cli;
mod experiment;
mod fewshot;
mod io;
mod phase;
mod reproduce;
mod simulate;
mod study;
mod tune;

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
    /// Standard eNAC alone on a domain's tasks: how far it gets from its initial policy.
    Baseline(baseline::BaselineArgs),
    /// Run the criterion benchmarks and condense them into target/bench-report.json.
    BenchReport(bench_report::BenchReportArgs),
    /// After a run: does its learned basis help held-out tasks, each given one session?
    Fewshot(fewshot::FewShotArgs),
    /// After runs: place them on the diagram of where transfer can appear (the noise of α(t) against its gap).
    Phase(phase::PhaseArgs),
    /// Run an experiment (a domain, or all) and write curves, a figure and a report.
    Reproduce(reproduce::ReproduceArgs),
    /// Choose the step size (line search) and k (cross-validation) for a domain.
    Tune(tune::TuneArgs),
    /// Run a study: a base experiment and named variants of it, compared side by side.
    Study(study::StudyArgs),
    /// Simulate one task of a system and write the trajectory (CSV) and its description (JSON).
    Simulate(simulate::SimulateArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    experiment::claim::read_stale_limit()?;
    match cli.command {
        Command::Baseline(args) => baseline::run(&args),
        Command::BenchReport(args) => bench_report::run(&args),
        Command::Fewshot(args) => fewshot::run(&args),
        Command::Phase(args) => phase::run(&args),
        Command::Reproduce(args) => reproduce::run(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::Study(args) => study::run(&args),
        Command::Tune(args) => tune::run(&args),
    }
}
