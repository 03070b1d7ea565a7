//! `dsmpc design [SCENARIO] [--json]`.

use std::path::PathBuf;

use clap::Args;

use dsmpc::report::{design_json, design_text};
use dsmpc::study::DesignedController;

/// Arguments of `dsmpc design`.
#[derive(Debug, Args)]
pub struct DesignArgs {
    /// Scenario file (TOML); the embedded DC-DC scenario when omitted.
    pub scenario: Option<PathBuf>,
    /// Print the design as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Runs the subcommand.
pub fn design(args: DesignArgs) -> anyhow::Result<()> {
    let scenario = super::load_scenario(&args.scenario)?;
    let DesignedController::Dsrmpc(d) = DesignedController::design("dsrmpc", &scenario)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&design_json(&scenario, &d))?
        );
    } else {
        print!("{}", design_text(&scenario, &d));
    }
    Ok(())
}
