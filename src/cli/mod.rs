//! Subcommands of `dsmpc`.

mod bench;
mod design;
mod identify;
mod merge;
mod output;
mod progress;
mod run;
mod simulate;
mod verify;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use dsmpc::display::OneLine;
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
    /// Monte Carlo closed-loop study: the summary table, and in --out summary.json,
    /// accumulators.json, trajectories.csv and the figures (fig1, violation, phase).
    Run(run::RunArgs),
    /// The offline design (K, P, tubes, terminal set), readable or as JSON.
    Design(design::DesignArgs),
    /// Per-step solve times of every controller with both QP backends, and design times.
    Bench(bench::BenchArgs),
    /// Merges the output directories of `run --shard I/N`: the study's table, summary.json,
    /// accumulators.json and trajectories.csv, as an unsplit run writes them.
    Merge(merge::MergeArgs),
    /// Runs the Monte Carlo study and checks each controller's promise (exit 1 if broken).
    Verify(verify::VerifyArgs),
    /// Identification data from the scenario's true plant: open-loop experiments with a
    /// bounded excitation, or dithered closed-loop ones (--closed-loop), written as CSV
    /// (run,step,x1..xn,u1..um).
    Simulate(simulate::SimulateArgs),
    /// D and W from data (run,step,x..,u.. CSV) against a scenario's model: the fitted
    /// mismatch with intervals, W's support and distribution, written as a scenario fragment.
    Identify(identify::IdentifyArgs),
}

/// Loads the scenario file, or the embedded DC-DC scenario when none is given.
pub(crate) fn load_scenario(path: &Option<PathBuf>) -> Result<Scenario, dsmpc::Error> {
    Ok(match path {
        Some(p) => Scenario::from_file(p)?,
        None => Scenario::default_dcdc()?,
    })
}

/// Warns on stderr of every setpoint that no steady state inside the constraints reaches
///: the study still runs (the offset it shows is the constraints', not the
/// controller's), but the user reads why first.
pub(crate) fn warn_unreachable_setpoints(scenario: &Scenario) {
    match dsmpc::study::unreachable_setpoints(scenario) {
        Ok(list) => {
            for w in list {
                eprintln!("warning: {}", OneLine(&w.to_string()));
            }
        }
        Err(e) => eprintln!(
            "warning: the setpoints could not be checked against the steady states: {}",
            OneLine(&e.to_string())
        ),
    }
}

/// The help of `--controller`: every controller name (a unit test keeps it complete).
pub(crate) const CONTROLLER_HELP: &str = "Controller to run (repeatable; all of the scenario's when omitted): dsrmpc, dsrmpc_recursive, dsrmpc_first_step, rtmpc, smpc or nominal";

/// Parses a whole number for a count or seed option. A negative value reaches this parser
/// (the options set `allow_negative_numbers`) and gets a message naming what is expected,
/// instead of clap's "unexpected argument '-5'" tip.
pub(crate) fn whole_number(s: &str) -> Result<u64, String> {
    let t = s.trim();
    t.parse::<u64>().map_err(|_| {
        if t.len() > 1 && t.starts_with('-') && t[1..].chars().all(|c| c.is_ascii_digit()) {
            format!("must not be negative, got {t}")
        } else {
            format!("expected a whole number (0, 1, 2, ...), got \"{s}\"")
        }
    })
}

/// [`whole_number`] as a usize (counts).
pub(crate) fn count(s: &str) -> Result<usize, String> {
    let v = whole_number(s)?;
    usize::try_from(v).map_err(|_| format!("{v} is too large"))
}

/// [`count`] within 1..=10 000 (`bench --runs`, `--repeats`).
pub(crate) fn bench_count(s: &str) -> Result<usize, String> {
    let v = count(s)?;
    if (1..=10_000).contains(&v) {
        Ok(v)
    } else {
        Err(format!("must be from 1 to 10000, got {v}"))
    }
}

/// When robust tube MPC was asked for on its own and its design failed, the error (one line)
/// is preceded on stderr by E's extent against every constraint: the table `design` shows
/// when the controller is skipped among others.
pub(crate) fn explain_tube_failure(
    scenario: &Scenario,
    kinds: &[dsmpc::controller::ControllerKind],
    err: &dsmpc::Error,
) {
    if kinds == [dsmpc::controller::ControllerKind::Rtmpc] && matches!(err, dsmpc::Error::Design(_))
    {
        if let Some(report) = dsmpc::study::tube_evidence(scenario)
            .map(|t| dsmpc::study::tube_extent_report(scenario, &t))
        {
            eprint!("robust tube MPC, E against the constraints:\n{report}");
        }
    }
}

/// The lock file in an output directory (`run --out`, `merge --out`).
pub(crate) const LOCK_FILE: &str = ".dsmpc.lock";

/// The files `run` and `merge` write into an output directory; `--force` removes them first,
/// so that a file of an earlier run cannot pass for one of this run.
pub(crate) const OUTPUT_FILES: &[&str] = &[
    "summary.json",
    "accumulators.json",
    "trajectories.csv",
    "figures.json",
    "fig1.svg",
    "fig1.png",
    "violation.svg",
    "violation.png",
    "phase.svg",
    "phase.png",
];

/// A temporary file of one of the [`OUTPUT_FILES`]: what an interrupted atomic write leaves.
fn is_leftover_temporary(name: &str) -> bool {
    OUTPUT_FILES
        .iter()
        .any(|f| dsmpc::report::is_temporary_of(name, f))
}

/// Removes the [`OUTPUT_FILES`] of an earlier run that this run did not write (e.g. figures
/// when this run had none to draw), once everything of this run is written.
pub(crate) fn remove_stale_outputs(dir: &std::path::Path, written: &[&str]) -> anyhow::Result<()> {
    use anyhow::Context;
    for name in OUTPUT_FILES.iter().filter(|n| !written.contains(n)) {
        let p = dir.join(name);
        if p.is_file() {
            std::fs::remove_file(&p).with_context(|| format!("removing {}", p.display()))?;
        }
    }
    Ok(())
}

/// Creates the output directory and takes an exclusive lock on it for the life of the returned
/// file (the operating system releases it when the process ends, also on a crash), so that two
/// commands writing into one directory do not mix their files. Done before any work, so that an
/// output path that is a file, unwritable, in use or already holding results fails at once,
/// not after the study. A directory with entries other than the lock file is refused unless
/// `force`; with `force`, the [`OUTPUT_FILES`] of an earlier run are removed (other files are
/// left alone).
pub(crate) fn lock_output_dir(
    dir: &std::path::Path,
    option: &str,
    force: bool,
) -> anyhow::Result<output::OutputLock> {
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
    // Removed when the command ends (the guard's drop, or a second Ctrl-C's exit), so a
    // finished or interrupted run leaves no `.dsmpc.lock` in its directory.
    let busy = || {
        refuse(format!(
            "{} is in use by another dsmpc command (lock {}); choose another directory or wait",
            dir.display(),
            path.display()
        ))
    };
    let file = output::take_lock(&path, option, &busy)?;
    let mut present: Vec<String> = std::fs::read_dir(dir)
        .with_context(|| format!("listing {}", dir.display()))?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != LOCK_FILE)
        .collect();
    // Temporary files of a write that was killed (`.NAME.PID.N.tmp`, see report::write_atomic)
    // are ours and incomplete: removed, never a reason to refuse.
    for n in present.iter().filter(|n| is_leftover_temporary(n)) {
        let _ = std::fs::remove_file(dir.join(n));
    }
    present.retain(|n| !is_leftover_temporary(n));
    // An output name held by anything but a regular file (a symlink, a device, a
    // directory) is never replaced, --force or not.
    for name in OUTPUT_FILES {
        if let Err(e) = dsmpc::report::check_replaceable(&dir.join(name)) {
            return Err(refuse(e.to_string()));
        }
    }
    if present.is_empty() {
        return Ok(file);
    }
    if !force {
        present.sort();
        let shown = present
            .iter()
            .take(4)
            .cloned()
            .collect::<Vec<_>>()
            .join(", ");
        let more = if present.len() > 4 {
            format!(" and {} more", present.len() - 4)
        } else {
            String::new()
        };
        return Err(refuse(format!(
            "{} is not empty ({shown}{more}); pass --force to replace an earlier run's outputs, or choose another directory",
            dir.display()
        )));
    }
    // Nothing is removed yet: a run that fails or is interrupted must leave the earlier
    // outputs as they were. The new files replace them atomically, and
    // `remove_stale_outputs` removes those this run did not write, at the end.
    Ok(file)
}

/// The exit status when controllers named by `--controller` cannot be run on the scenario
/// and `--allow-skip` was not given ([`dsmpc::Error::NotRun`]).
pub(crate) const NOT_RUN_EXIT: u8 = 3;

/// The exit status of a study stopped by Ctrl-C: 128 + SIGINT, as the shell reports.
pub(crate) const INTERRUPTED_EXIT: u8 = 130;

/// The flag the Ctrl-C handler sets, installed on first use. The first Ctrl-C lets the running
/// realizations finish and then stops the study without writing any output (so no
/// half-written file can pass for a result); a second one ends the process at once.
pub(crate) fn interrupt_flag() -> dsmpc::sim::CancelFlag {
    static FLAG: std::sync::OnceLock<dsmpc::sim::CancelFlag> = std::sync::OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = dsmpc::sim::CancelFlag::new();
        let handler = flag.clone();
        // Without a handler (e.g. one is installed already) Ctrl-C keeps its default action,
        // which ends the process; the outputs are still written atomically.
        let _ = ctrlc::set_handler(move || {
            if handler.is_cancelled() {
                output::remove_held_locks();
                std::process::exit(i32::from(INTERRUPTED_EXIT));
            }
            handler.cancel();
            eprintln!(
                "\ninterrupt: finishing the realizations in progress, then stopping (Ctrl-C again to quit at once)"
            );
        });
        flag
    })
    .clone()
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

/// The error and its causes on one line, `context: error: cause`. The library's errors carry
/// their causes both in their message (so that each reads on its own, in Rust or Python) and as
/// `source()` (so that a program can inspect them); a cause whose text the line already ends
/// with is not repeated.
fn chain_text(err: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in err.chain() {
        let text = cause.to_string();
        if line.is_empty() {
            line = text;
        } else if !line.ends_with(&text) {
            line.push_str(": ");
            line.push_str(&text);
        }
    }
    line
}

/// Exit status 2 for invalid input (usage, scenario, design), 1 for other failures.
fn report(err: anyhow::Error) -> ExitCode {
    if err.downcast_ref::<BrokenPipe>().is_some() {
        return ExitCode::from(BROKEN_PIPE_EXIT);
    }
    if let Some(dsmpc::Error::Interrupted { .. }) = err.downcast_ref::<dsmpc::Error>() {
        eprintln!("stopped: {}", OneLine(&chain_text(&err)));
        return ExitCode::from(INTERRUPTED_EXIT);
    }
    // One line, whatever a file name or a value in the message holds.
    eprintln!("error: {}", OneLine(&chain_text(&err)));
    if let Some(dsmpc::Error::NotRun { .. }) = err.downcast_ref::<dsmpc::Error>() {
        eprintln!("(--allow-skip runs the other controllers)");
        return ExitCode::from(NOT_RUN_EXIT);
    }
    // Shards that do not form one study are the user's input, like a bad scenario.
    let invalid = err
        .downcast_ref::<dsmpc::Error>()
        .map(|e| e.is_invalid_input())
        .unwrap_or(false)
        || err.downcast_ref::<dsmpc::report::MergeError>().is_some()
        || err.downcast_ref::<dsmpc::sim::ExcitationError>().is_some()
        || err.downcast_ref::<dsmpc::sim::DataError>().is_some()
        || err
            .downcast_ref::<dsmpc::identify::IdentifyError>()
            .is_some();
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
        Command::Simulate(a) => simulate::simulate(a).map(|_| ExitCode::SUCCESS),
        Command::Identify(a) => identify::identify(a).map(|_| ExitCode::SUCCESS),
    };
    match res {
        Ok(code) => code,
        Err(e) => report(e),
    }
}

/// The controllers named by `--controller` (each once); none: the scenario's own list.
pub(crate) fn parse_controllers(
    names: &[String],
) -> anyhow::Result<Vec<dsmpc::controller::ControllerKind>> {
    let invalid = |reason: String| -> anyhow::Error {
        dsmpc::Error::from(dsmpc::scenario::ScenarioError::Invalid {
            key: "--controller".into(),
            reason,
        })
        .into()
    };
    let mut kinds = Vec::with_capacity(names.len());
    for n in names {
        let k: dsmpc::controller::ControllerKind =
            n.parse().map_err(|e| invalid(format!("{e}")))?;
        // A controller twice would print its row twice and key summary.json once, as
        // `simulation.controllers` refuses too.
        if kinds.contains(&k) {
            return Err(invalid(format!(
                "\"{k}\" is given more than once; name each controller once"
            )));
        }
        kinds.push(k);
    }
    Ok(kinds)
}

/// The command line's name of a study setting in messages: its flag.
pub(crate) fn flag(field: dsmpc::scenario::StudyField) -> &'static str {
    use dsmpc::scenario::StudyField;
    match field {
        StudyField::Runs => "--runs",
        StudyField::Steps => "--steps",
        StudyField::Seed => "--seed",
        StudyField::Keep => "--keep",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn causes_already_in_the_message_are_not_repeated() {
        let set = dsmpc::sets::SetError::ZeroDimension { what: "box" };
        let inner = dsmpc::tightening::TighteningError::from(set.clone());
        let design = dsmpc::design::DesignError::from(inner);
        let err = anyhow::Error::new(design).context("designing dsrmpc");
        let text = chain_text(&err);
        assert_eq!(text.matches(&set.to_string()).count(), 1, "{text}");
        assert!(
            text.starts_with("designing dsrmpc: support function: "),
            "{text}"
        );
        // A cause that is not in the message is kept.
        let io = std::io::Error::other("disk full");
        let err = anyhow::Error::new(io).context("writing summary.json");
        assert_eq!(chain_text(&err), "writing summary.json: disk full");
    }

    #[test]
    fn controller_help_names_every_controller() {
        for kind in dsmpc::controller::ControllerKind::EVERY {
            assert!(CONTROLLER_HELP.contains(kind.name()), "{}", kind.name());
        }
    }

    #[test]
    fn whole_numbers_are_parsed_with_clear_messages() {
        assert_eq!(whole_number(" 12 "), Ok(12));
        assert_eq!(
            whole_number("-5"),
            Err("must not be negative, got -5".into())
        );
        assert!(whole_number("1e3")
            .unwrap_err()
            .contains("expected a whole number"));
        assert!(whole_number("-")
            .unwrap_err()
            .contains("expected a whole number"));
        assert_eq!(
            bench_count("0"),
            Err("must be from 1 to 10000, got 0".into())
        );
        assert_eq!(bench_count("10000"), Ok(10_000));
    }
}
