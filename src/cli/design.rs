//! `dsmpc design [SCENARIO] [--json] [--controller NAME]`.

use std::path::PathBuf;

use clap::Args;

use dsmpc::report::{design_json, design_text};
use dsmpc::study::Study;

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
    let kinds = match super::parse_controllers(&args.controllers)? {
        named if named.is_empty() => scenario.controllers.clone(),
        named => named,
    };
    let progress = super::progress::DesignProgress::start(&kinds, false);
    let designed = |k, s| progress.done(k, s);
    let mut builder = Study::builder(&scenario).observer(&designed);
    if !args.controllers.is_empty() {
        builder = builder.controllers(&kinds);
    }
    let result = builder.design();
    progress.finish();
    let (designs, skipped) =
        result.inspect_err(|e| super::explain_tube_failure(&scenario, &kinds, e))?;
    let refs: Vec<_> = designs.iter().map(|d| d.as_ref()).collect();
    let notes: Vec<String> = skipped
        .iter()
        .map(|s| format!("{} not designed: {}", s.kind.name(), s.explained()))
        .collect();
    if args.json {
        super::out(&format!(
            "{}\n",
            serde_json::to_string_pretty(&design_json(&scenario, &refs, &skipped))?
        ))?;
    } else {
        super::out(&design_text(&scenario, &refs, &notes))?;
    }
    Ok(())
}
