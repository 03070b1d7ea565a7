//! `dsmpc merge DIR_1 ... DIR_N --out DIR`: adds up the shards of a study.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use dsmpc::report::{merge_parts, part_summary, read_part, ACCUMULATORS_FILE};

/// Arguments of `dsmpc merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// The shards' output directories (each with accumulators.json).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Where to write the merged summary.json and accumulators.json.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
}

/// Runs the subcommand.
pub fn merge(args: MergeArgs) -> anyhow::Result<()> {
    // The output must not overwrite a shard (`merge a b --out a` once replaced a's
    // accumulators.json with the merged one).
    let out_abs = std::fs::canonicalize(&args.out).ok();
    for d in &args.dirs {
        if out_abs.is_some() && std::fs::canonicalize(d).ok() == out_abs {
            return Err(dsmpc::report::MergeError::Inconsistent(format!(
                "--out {} is one of the shards being merged; choose another directory",
                args.out.display()
            ))
            .into());
        }
    }
    let parts = args
        .dirs
        .iter()
        .map(|d| read_part(d))
        .collect::<Result<Vec<_>, _>>()?;
    let merged = merge_parts(&parts)?;
    // Keep the controllers in the order of the study (the first shard's summary order).
    let order: Vec<String> = {
        let first = args.dirs[0].join("summary.json");
        let text = std::fs::read_to_string(&first).unwrap_or_default();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
        let mut names: Vec<String> = v["controller_order"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|x| x.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default();
        if names.is_empty() {
            names = merged.controllers.keys().cloned().collect();
        }
        names
    };
    let _lock = super::lock_output_dir(&args.out, "--out")?;
    let summary = part_summary(&merged, &order);
    let sp = args.out.join("summary.json");
    std::fs::write(&sp, serde_json::to_string_pretty(&summary)?)
        .with_context(|| format!("writing {}", sp.display()))?;
    let ap = args.out.join(ACCUMULATORS_FILE);
    std::fs::write(&ap, serde_json::to_string(&merged)?)
        .with_context(|| format!("writing {}", ap.display()))?;
    super::out(&format!(
        "merged {} shards of {} ({} realizations) into {}\n",
        parts.len(),
        merged.scenario,
        merged.runs,
        sp.display()
    ))?;
    Ok(())
}
