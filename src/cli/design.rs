//! `dsmpc design [SCENARIO] [--json] [--controller NAME]`.

use std::path::PathBuf;

use clap::Args;

use dsmpc::report::{design_json, design_text};
use dsmpc::study::{controllers_for, design_all_observed};

/// Arguments of `dsmpc design`.
#[derive(Debug, Args)]
pub struct DesignArgs {
    /// Scenario file (TOML); the embedded DC-DC scenario when omitted.
    pub scenario: Option<PathBuf>,
    /// Print the design as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    #[arg(long = "controller", value_name = "NAME", help = super::CONTROLLER_HELP)]
    pub controllers: Vec<String>,
}

/// Runs the subcommand.
pub fn design(args: DesignArgs) -> anyhow::Result<()> {
    let scenario = super::load_scenario(&args.scenario)?;
    super::warn_unreachable_setpoints(&scenario);
    let kinds = controllers_for(&scenario, &args.controllers)?;
    let progress = super::progress::DesignProgress::start(&kinds, false);
    let result = design_all_observed(&scenario, &kinds, !args.controllers.is_empty(), &|k, s| {
        progress.done(k, s)
    });
    progress.finish();
    let (designs, skipped) =
        result.inspect_err(|e| super::explain_tube_failure(&scenario, &kinds, e))?;
    let refs: Vec<_> = designs.iter().map(|d| d.as_ref()).collect();
    let notes: Vec<String> = skipped
        .iter()
        .map(|s| format!("{} not designed: {}", s.kind.name(), s.explained()))
        .collect();
    if args.json {
        let note = skipped
            .iter()
            .find(|s| s.kind == dsmpc::controller::ControllerKind::Rtmpc)
            .map(|s| s.explained());
        super::out(&format!(
            "{}\n",
            serde_json::to_string_pretty(&design_json(&scenario, &refs, note.as_deref()))?
        ))?;
    } else {
        super::out(&design_text(&scenario, &refs, &notes))?;
    }
    Ok(())
}
