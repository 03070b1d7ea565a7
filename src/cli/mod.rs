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

/// The lock file in an output directory (`run --out`, `merge --out`).
pub(crate) const LOCK_FILE: &str = ".dsmpc.lock";

/// Creates the output directory and takes an exclusive lock on it for the life of the returned
/// file (the operating system releases it when the process ends, also on a crash), so that two
/// commands writing into one directory do not mix their files. Done before any work, so that an
/// output path that is a file, unwritable or in use fails at once, not after the study.
pub(crate) fn lock_output_dir(
    dir: &std::path::Path,
    option: &str,
) -> anyhow::Result<std::fs::File> {
    use anyhow::Context;
    let refuse = |reason: String| -> anyhow::Error {
        dsmpc::Error::from(dsmpc::scenario::ScenarioError::Invalid {
            key: option.into(),
            reason,
        })
        .into()
    };
    if dir.exists() && !dir.is_dir() {
        return Err(refuse(format!(
            "{} exists and is not a directory",
            dir.display()
        )));
    }
    std::fs::create_dir_all(dir)
        .with_context(|| format!("creating the output directory {}", dir.display()))?;
    let path = dir.join(LOCK_FILE);
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => Err(refuse(format!(
            "{} is in use by another dsmpc command (lock {}); choose another directory or wait",
            dir.display(),
            path.display()
        ))),
        Err(std::fs::TryLockError::Error(e)) => {
            Err(anyhow::Error::new(e).context(format!("locking {}", path.display())))
        }
    }
}

/// Standard output was closed by the reader (`dsmpc design | head`).
#[derive(Debug, thiserror::Error)]
#[error("standard output closed by the reader")]
pub(crate) struct BrokenPipe;

/// The exit status after a closed standard output: 128 + SIGPIPE, as the shell reports for a
/// program the signal ended (the rest of the output is dropped quietly).
pub(crate) const BROKEN_PIPE_EXIT: u8 = 141;

/// Writes `text` to standard output; a reader that closed the pipe ends the command quietly
/// (exit [`BROKEN_PIPE_EXIT`]) instead of a panic in `print!`.
pub(crate) fn out(text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let mut lock = std::io::stdout().lock();
    match lock.write_all(text.as_bytes()).and_then(|_| lock.flush()) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Err(BrokenPipe.into()),
        Err(e) => Err(anyhow::Error::new(e).context("writing to standard output")),
    }
}

/// Exit status 2 for invalid input (usage, scenario, design), 1 for other failures.
fn report(err: anyhow::Error) -> ExitCode {
    if err.downcast_ref::<BrokenPipe>().is_some() {
        return ExitCode::from(BROKEN_PIPE_EXIT);
    }
    eprintln!("error: {err:#}");
    // Shards that do not form one study are the user's input, like a bad scenario.
    let invalid = err
        .downcast_ref::<dsmpc::Error>()
        .map(|e| e.is_invalid_input())
        .unwrap_or(false)
        || err.downcast_ref::<dsmpc::report::MergeError>().is_some();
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
