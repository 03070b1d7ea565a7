//! `dsmpc bench [SCENARIO] [--json]`.

use std::path::PathBuf;

use clap::Args;

use dsmpc::bench::{bench_table, run_bench};

/// Arguments of `dsmpc bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Scenario file (TOML); the embedded DC-DC scenario when omitted.
    pub scenario: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Closed loops recorded per controller.
    #[arg(long, default_value_t = 20)]
    pub runs: usize,
    /// Times the recorded sequence is solved by the fast backend (Clarabel: a tenth).
    #[arg(long, default_value_t = 50)]
    pub repeats: usize,
}

/// Runs the subcommand.
pub fn bench(args: BenchArgs) -> anyhow::Result<()> {
    let scenario = super::load_scenario(&args.scenario)?;
    let r = run_bench(&scenario, args.runs.max(1), args.repeats.max(1))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        print!("{}", bench_table(&r));
    }
    Ok(())
}
