//! Subcommands of `dsmpc`.

mod bench;
mod design;
mod merge;
mod progress;
mod run;
mod verify;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use dsmpc::scenario::Scenario;

/// Robust and stochastic MPC for linear systems with mixed uncertainty.
#[derive(Debug, Parser)]
#[command(name = "dsmpc", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Monte Carlo closed-loop study: summary table, out/summary.json, out/trajectories.csv.
    Run(run::RunArgs),
    /// The offline design (K, P, tubes, terminal set), readable or as JSON.
    Design(design::DesignArgs),
    /// Per-step solve times of every controller with both QP backends, and design times.
    Bench(bench::BenchArgs),
    /// Merges the output directories of `run --shard I/N` into one summary.
    Merge(merge::MergeArgs),
    /// Runs the Monte Carlo study and checks each controller's promise (exit 1 if broken).
    Verify(verify::VerifyArgs),
}

/// Loads the scenario file, or the embedded DC-DC scenario when none is given.
pub(crate) fn load_scenario(path: &Option<PathBuf>) -> Result<Scenario, dsmpc::Error> {
    Ok(match path {
        Some(p) => Scenario::from_file(p)?,
        None => Scenario::default_dcdc()?,
    })
}

/// Exit status 2 for invalid input (usage, scenario, design), 1 for other failures.
fn report(err: anyhow::Error) -> ExitCode {
    eprintln!("error: {err:#}");
    let invalid = err
        .downcast_ref::<dsmpc::Error>()
        .map(|e| e.is_invalid_input())
        .unwrap_or(false);
    if invalid {
        ExitCode::from(2)
    } else {
        ExitCode::from(1)
    }
}

/// Entry point.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let res = match cli.command {
        Command::Run(a) => run::run(a).map(|_| ExitCode::SUCCESS),
        Command::Design(a) => design::design(a).map(|_| ExitCode::SUCCESS),
        Command::Bench(a) => bench::bench(a).map(|_| ExitCode::SUCCESS),
        Command::Merge(a) => merge::merge(a).map(|_| ExitCode::SUCCESS),
        Command::Verify(a) => verify::run(a),
    };
    match res {
        Ok(code) => code,
        Err(e) => report(e),
    }
}
