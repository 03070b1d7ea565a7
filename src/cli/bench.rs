//! `dsmpc bench [SCENARIO] [--json] [--qpseq DIR]`.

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
    /// Closed loops recorded per controller (1 to 10000).
    #[arg(long, default_value_t = 20, allow_negative_numbers = true, value_parser = super::bench_count)]
    pub runs: usize,
    /// Times the recorded sequence is solved by the fast backend (Clarabel: a tenth; 1 to
    /// 10000).
    #[arg(long, default_value_t = 50, allow_negative_numbers = true, value_parser = super::bench_count)]
    pub repeats: usize,
    /// Also write each controller's recorded QPs to DIR/<controller>.qpseq (the format of
    /// docs/performance.md, "The qpseq format"), for timing other solvers on the same instances.
    #[arg(long, value_name = "DIR")]
    pub qpseq: Option<PathBuf>,
    /// Replace existing DIR/<controller>.qpseq files.
    #[arg(long)]
    pub force: bool,
}

/// Runs the subcommand.
pub fn bench(args: BenchArgs) -> anyhow::Result<()> {
    let scenario = super::load_scenario(&args.scenario)?;
    // The files are claimed (checked, locked) before any work, as every command's outputs.
    let mut _locks = Vec::new();
    if let Some(dir) = &args.qpseq {
        super::output::prepare_dir(dir, "--qpseq")?;
        for k in &scenario.controllers {
            let p = dir.join(format!("{}.qpseq", k.name()));
            if let Some(sc) = &args.scenario {
                super::output::refuse_overlaps(&[("SCENARIO", sc)], &[("--qpseq", &p)])?;
            }
            _locks.push(super::output::claim_file(&p, "--qpseq", args.force)?);
        }
    }
    let r = run_bench(&scenario, args.runs, args.repeats, args.qpseq.as_deref()).map_err(
        // The library names its parameter; the command line, its flag.
        |e| match e {
            dsmpc::Error::Scenario(dsmpc::scenario::ScenarioError::Invalid { key, reason })
                if key == "qpseq" =>
            {
                dsmpc::Error::from(dsmpc::scenario::ScenarioError::Invalid {
                    key: "--qpseq".into(),
                    reason,
                })
            }
            other => other,
        },
    )?;
    if args.json {
        super::out(&format!("{}\n", serde_json::to_string_pretty(&r)?))?;
    } else {
        super::out(&bench_table(&r))?;
    }
    Ok(())
}
