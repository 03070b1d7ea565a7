//! `dsmpc merge DIR_1 ... DIR_N --out DIR`: adds up the shards of a study into the outputs an
//! unsplit `run` writes: the table, summary.json, accumulators.json and trajectories.csv with
//! the kept realizations of every shard in realization order.

use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;

use dsmpc::report::{
    fill_runs, fill_statistics, merge_parts, part_summary, read_part, summary_table, write_atomic,
    write_atomic_bytes, FigureData, KeptRun, MergeError, StudyPart, ACCUMULATORS_FILE,
};

/// Arguments of `dsmpc merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// The shards' output directories (each with accumulators.json, and trajectories.csv for
    /// the kept realizations).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Where to write the merged summary.json, accumulators.json and trajectories.csv. Must
    /// be empty or new, unless --force.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Replace the outputs of an earlier run or merge in --out.
    #[arg(long)]
    pub force: bool,
    /// No table.
    #[arg(long)]
    pub quiet: bool,
}

/// The controllers in the order of the study (the first shard's summary order).
fn controller_order(first_dir: &Path, merged: &StudyPart) -> Vec<String> {
    let text = std::fs::read_to_string(first_dir.join("summary.json")).unwrap_or_default();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
    let names: Vec<String> = v["controller_order"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|x| x.as_str().map(String::from))
                .filter(|n| merged.controllers.contains_key(n))
                .collect()
        })
        .unwrap_or_default();
    let distinct: std::collections::BTreeSet<&String> = names.iter().collect();
    if names.len() == merged.controllers.len() && distinct.len() == names.len() {
        names
    } else {
        merged.controllers.keys().cloned().collect()
    }
}

/// The kept realizations read back from the merged rows: per controller, per realization id,
/// the states (the header's x1..xn columns) at every step.
fn kept_from_rows(
    header: &str,
    rows: &BTreeMap<String, BTreeMap<usize, Vec<String>>>,
) -> Vec<(String, Vec<KeptRun>)> {
    let cols: Vec<usize> = header
        .split(',')
        .enumerate()
        .filter(|(_, h)| {
            h.len() > 1 && h.starts_with('x') && h[1..].chars().all(|c| c.is_ascii_digit())
        })
        .map(|(i, _)| i)
        .collect();
    rows.iter()
        .map(|(name, runs)| {
            let kept = runs
                .iter()
                .map(|(&id, lines)| {
                    let mut states = vec![Vec::with_capacity(lines.len()); cols.len()];
                    for l in lines {
                        let f: Vec<&str> = l.split(',').collect();
                        for (s, &c) in states.iter_mut().zip(&cols) {
                            // An unreadable value is drawn as a gap, like a non-finite one.
                            s.push(f.get(c).and_then(|v| v.parse().ok()).unwrap_or(f64::NAN));
                        }
                    }
                    KeptRun { id, states }
                })
                .collect();
            (name.clone(), kept)
        })
        .collect()
}

/// Every shard's trajectories.csv: the header and the rows per controller and realization id.
type Rows = (String, BTreeMap<String, BTreeMap<usize, Vec<String>>>);

/// Reads the rows of every shard's trajectories.csv, grouped by controller and realization.
/// Refused: shards with different headers (state, input or output counts), a realization id
/// that is not a shard's own (r ≡ I mod N; files of an older version numbered them locally),
/// and an id that two files both claim.
fn read_trajectories(dirs: &[PathBuf], parts: &[StudyPart]) -> anyhow::Result<Option<Rows>> {
    let mut header: Option<(String, PathBuf)> = None;
    let mut rows: BTreeMap<String, BTreeMap<usize, Vec<String>>> = BTreeMap::new();
    let mut owner: BTreeMap<(String, usize), usize> = BTreeMap::new();
    for (di, (d, part)) in dirs.iter().zip(parts).enumerate() {
        let p = d.join("trajectories.csv");
        if !p.is_file() {
            continue;
        }
        let file = std::fs::File::open(&p).with_context(|| format!("opening {}", p.display()))?;
        let mut lines = std::io::BufReader::new(file).lines();
        let Some(h) = lines.next().transpose()? else {
            continue;
        };
        match &header {
            None => header = Some((h.clone(), p.clone())),
            Some((h0, p0)) if *h0 != h => {
                return Err(MergeError::Inconsistent(format!(
                    "{} has the columns \"{h}\" but {} has \"{h0}\"",
                    p.display(),
                    p0.display()
                ))
                .into())
            }
            Some(_) => {}
        }
        let (si, sn) = part.shard;
        for (i, line) in lines.enumerate() {
            let line = line?;
            let mut f = line.splitn(3, ',');
            let (name, run) = (f.next().unwrap_or(""), f.next().unwrap_or(""));
            let bad = |why: String| {
                MergeError::Inconsistent(format!("{} line {}: {why}", p.display(), i + 2))
            };
            let run: usize = run
                .parse()
                .map_err(|_| bad(format!("realization id \"{run}\" is not a whole number")))?;
            if run % sn.max(1) != si {
                return Err(bad(format!(
                    "realization {run} does not belong to shard {si}/{sn} (r = {si} mod {sn}); a file of an older dsmpc numbers them locally"
                ))
                .into());
            }
            if let Some(&other) = owner.get(&(name.to_string(), run)) {
                if other != di {
                    return Err(bad(format!(
                        "realization {run} of {name} is also in {}",
                        dirs[other].join("trajectories.csv").display()
                    ))
                    .into());
                }
            } else {
                owner.insert((name.to_string(), run), di);
            }
            rows.entry(name.to_string())
                .or_default()
                .entry(run)
                .or_default()
                .push(line);
        }
    }
    Ok(header.map(|(h, _)| (h, rows)))
}

/// Writes the merged trajectories.csv: the controllers in `order`, each one's realizations by
/// id, as an unsplit run writes them. Returns the largest number kept per controller.
fn write_trajectories(out: &Path, (h, rows): &Rows, order: &[String]) -> anyhow::Result<usize> {
    let path = out.join("trajectories.csv");
    let mut kept = 0;
    write_atomic(&path, |w| {
        writeln!(w, "{h}")?;
        for name in order {
            if let Some(runs) = rows.get(name) {
                kept = kept.max(runs.len());
                for lines in runs.values() {
                    for l in lines {
                        writeln!(w, "{l}")?;
                    }
                }
            }
        }
        Ok(())
    })
    .with_context(|| format!("writing {}", path.display()))?;
    Ok(kept)
}

/// The first shard's figures.json (the frame of the figures; the shards ran one scenario):
/// `None` when it does not exist (a shard of an older version), an error when it cannot be read.
fn read_frame(dir: &Path) -> anyhow::Result<Option<(String, FigureData)>> {
    let fp = dir.join(super::run::FIGURES_FILE);
    let text = match std::fs::read_to_string(&fp) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => {
            return Err(MergeError::Read {
                path: fp.display().to_string(),
                reason: e.to_string(),
            }
            .into())
        }
    };
    let data: FigureData = serde_json::from_str(&text).map_err(|e| MergeError::Read {
        path: fp.display().to_string(),
        reason: e.to_string(),
    })?;
    Ok(Some((text, data)))
}

/// Runs the subcommand.
pub fn merge(args: MergeArgs) -> anyhow::Result<()> {
    // The output must not overwrite a shard (`merge a b --out a` once replaced a's
    // accumulators.json with the merged one).
    let out_abs = std::fs::canonicalize(&args.out).ok();
    for d in &args.dirs {
        if out_abs.is_some() && std::fs::canonicalize(d).ok() == out_abs {
            return Err(MergeError::Inconsistent(format!(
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
    let _lock = super::lock_output_dir(&args.out, "--out", args.force)?;
    let order = controller_order(&args.dirs[0], &merged);
    // Everything is read and checked before the first file is written, so a refused merge
    // leaves --out as it was.
    let rows = read_trajectories(&args.dirs, &parts)?;
    let frame = read_frame(&args.dirs[0])?;
    let stats: Vec<(String, dsmpc::sim::ControllerStatistics)> = order
        .iter()
        .filter_map(|n| merged.controllers.get(n).map(|a| (n.clone(), a.finish())))
        .collect();
    let summary = part_summary(&merged, &order);
    let sp = args.out.join("summary.json");
    write_atomic_bytes(&sp, serde_json::to_string_pretty(&summary)?.as_bytes())
        .with_context(|| format!("writing {}", sp.display()))?;
    let ap = args.out.join(ACCUMULATORS_FILE);
    write_atomic_bytes(&ap, serde_json::to_string(&merged)?.as_bytes())
        .with_context(|| format!("writing {}", ap.display()))?;
    let mut written = vec!["summary.json".to_string(), ACCUMULATORS_FILE.to_string()];
    let kept = match &rows {
        Some(r) => {
            written.push("trajectories.csv".into());
            Some(write_trajectories(&args.out, r, &order)?)
        }
        None => None,
    };
    // The figures: the frame, the merged statistics and every shard's kept realizations.
    let figures = match frame {
        Some((text, mut data)) => {
            fill_statistics(&mut data, &stats, merged.runs);
            if let Some((h, r)) = &rows {
                fill_runs(&mut data, &kept_from_rows(h, r));
            }
            let out_fp = args.out.join(super::run::FIGURES_FILE);
            write_atomic_bytes(&out_fp, text.as_bytes())
                .with_context(|| format!("writing {}", out_fp.display()))?;
            written.push(super::run::FIGURES_FILE.into());
            let (desc, names) = super::run::figures_written(&args.out, &data)?;
            written.extend(names);
            format!(", {} and {desc}", super::run::FIGURES_FILE)
        }
        None => {
            eprintln!(
                "warning: {} has no {} (a shard of an older dsmpc): no figures",
                args.dirs[0].display(),
                super::run::FIGURES_FILE
            );
            String::new()
        }
    };
    let written: Vec<&str> = written.iter().map(String::as_str).collect();
    super::remove_stale_outputs(&args.out, &written)?;
    let mut text = String::new();
    if !args.quiet {
        text.push_str(&super::run::study_header(&merged));
        text.push_str(&summary_table(&stats, merged.runs, merged.switch_step));
        for (name, why) in &merged.skipped {
            text.push_str(&format!("{name} was not run: {why}\n"));
        }
    }
    let csv = match kept {
        Some(k) => format!(", trajectories.csv ({k} kept realizations per controller)"),
        None => String::new(),
    };
    text.push_str(&format!(
        "merged {} shards of {} ({} realizations): wrote summary.json, {ACCUMULATORS_FILE}{csv}{figures} in {}\n",
        parts.len(),
        merged.scenario,
        merged.runs,
        args.out.display()
    ));
    super::out(&text)
}
