//! `dsmpc verify [SCENARIO] [--runs N] [--controller NAME]`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;

use dsmpc::verify::verify_cancellable;

/// Arguments of `dsmpc verify`.
#[derive(Debug, Args)]
pub struct VerifyArgs {
    /// Scenario file (TOML); the embedded DC-DC scenario when omitted.
    pub scenario: Option<PathBuf>,
    /// Number of realizations (overrides simulation.runs).
    #[arg(long, allow_negative_numbers = true, value_parser = super::count)]
    pub runs: Option<usize>,
    #[arg(long = "controller", value_name = "NAME", help = super::CONTROLLER_HELP)]
    pub controllers: Vec<String>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs the subcommand: exit status 0 unless a promise that is made, and whose assumption d ∈ D held, is broken (1).
pub fn run(args: VerifyArgs) -> anyhow::Result<ExitCode> {
    // Installed first, so that Ctrl-C during the design already stops cleanly.
    let cancel = super::interrupt_flag();
    let mut scenario = super::load_scenario(&args.scenario)?;
    if args.runs.is_some() {
        let overrides = dsmpc::scenario::StudyOverrides {
            runs: args.runs,
            ..Default::default()
        };
        scenario = scenario
            .with_overrides(&overrides, 0, &super::flag)
            .map_err(dsmpc::Error::from)?;
    }
    super::warn_unreachable_setpoints(&scenario);
    let kinds = super::parse_controllers(&args.controllers)?;
    let report = verify_cancellable(&scenario, &kinds, Some(cancel))?;
    if args.json {
        super::out(&format!("{}\n", serde_json::to_string_pretty(&report)?))?;
    } else {
        super::out(&report.text())?;
    }
    Ok(if report.all_hold() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
