//! `dsmpc merge DIR_1 ... DIR_N --out DIR`: adds up the shards of a study into the outputs an
//! unsplit `run` writes: the table, summary.json, accumulators.json and trajectories.csv with
//! the kept realizations of every shard in realization order. Each shard's trajectories.csv
//! and figures.json are first checked against what its accumulators.json records about them
//! (the --keep setting, every kept realization's row count and checksum, the frame's
//! checksum), so that a truncated, missing, replaced or edited file is refused, naming the
//! shard and the file, instead of reaching the merged outputs.

use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;

use dsmpc::report::{
    checksum_hex, fill_runs, fill_statistics, merge_parts, part_summary, read_part, summary_table,
    write_atomic, write_atomic_bytes, FigureData, Fnv1a, KeptChecksum, KeptRun, MergeError,
    ShardFiles, StudyPart, TrajectoryChecksums, ACCUMULATORS_FILE,
};

/// Arguments of `dsmpc merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// The shards' output directories (each with accumulators.json, figures.json, and
    /// trajectories.csv for the kept realizations), as `run --shard` wrote them.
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

/// The file of the kept realizations in a shard's directory.
const TRAJECTORIES_FILE: &str = "trajectories.csv";

/// The largest figures.json read: the frame holds constraints and outlines, a few hundred
/// KiB at most; a larger file (or a device) is not the one `run` wrote.
const MAX_FIGURES_BYTES: u64 = 64 << 20;

/// An error about `file` in the shard directory `dir`.
fn shard_file(dir: &Path, file: &str, reason: String) -> MergeError {
    MergeError::ShardFile {
        dir: dir.display().to_string(),
        file: file.to_string(),
        reason,
    }
}

/// Every shard's record of the files it wrote (its accumulators.json's `files`), checked
/// before any of those files is read: present (files of older versions have none, and then
/// nothing could be verified), written with the same --keep (shards kept with different ones
/// would merge into a set of realizations that no unsplit run keeps; values at or above the
/// study's realizations all mean "every one"), and listing exactly the realizations that --keep
/// keeps of the shard.
fn shard_records<'a>(
    dirs: &[PathBuf],
    parts: &'a [StudyPart],
) -> Result<Vec<&'a ShardFiles>, MergeError> {
    let mut records: Vec<&ShardFiles> = Vec::with_capacity(parts.len());
    for (d, part) in dirs.iter().zip(parts) {
        let rec = part.files.as_ref().ok_or_else(|| {
            shard_file(
                d,
                ACCUMULATORS_FILE,
                format!("no record of the {TRAJECTORIES_FILE} and {} beside it (written by an older dsmpc, or edited), so they cannot be verified; rerun the shard", super::run::FIGURES_FILE),
            )
        })?;
        if let (Some(first), Some(d0)) = (records.first(), dirs.first()) {
            if first.keep.min(part.runs) != rec.keep.min(part.runs) {
                return Err(shard_file(
                    d,
                    ACCUMULATORS_FILE,
                    format!(
                        "records --keep {}, but shard {} was run with --keep {}: together they keep realizations no unsplit run keeps; rerun the shards with one --keep",
                        rec.keep,
                        d0.display(),
                        first.keep
                    ),
                ));
            }
        }
        if let Some(why) = rec.kept_difference(part) {
            return Err(shard_file(d, ACCUMULATORS_FILE, why));
        }
        records.push(rec);
    }
    Ok(records)
}

/// Reads the rows of every shard's trajectories.csv, grouped by controller and realization,
/// and checks each file against its shard's record: the header and every kept realization's
/// row count and checksum (of the exact bytes), none missing and none extra; a file may be
/// absent only when its shard kept nothing. Also refused: shards with different headers
/// (state, input or output counts), a realization id that is not a shard's own (r ≡ I mod N;
/// files of an older version numbered them locally), and an id that two files both claim.
fn read_trajectories(
    dirs: &[PathBuf],
    parts: &[StudyPart],
    records: &[&ShardFiles],
) -> Result<Option<Rows>, MergeError> {
    let mut gathered = Gathered::default();
    for (di, ((d, part), rec)) in dirs.iter().zip(parts).zip(records).enumerate() {
        let shard = ShardTrajectories {
            dirs,
            di,
            dir: d,
            part,
            rec,
            path: d.join(TRAJECTORIES_FILE),
        };
        let Some(file) = shard.open()? else {
            continue;
        };
        gathered.read_file(&shard, file)?;
    }
    Ok(gathered.header.map(|(h, _)| (h, gathered.rows)))
}

/// One shard's trajectories.csv and what it is checked against.
struct ShardTrajectories<'a> {
    /// Every shard's directory, to name the other file of a realization that two claim.
    dirs: &'a [PathBuf],
    /// The shard's index in `dirs`.
    di: usize,
    /// The shard's directory.
    dir: &'a Path,
    /// The shard's part of the study (its shard I/N).
    part: &'a StudyPart,
    /// The shard's record of the files it wrote.
    rec: &'a ShardFiles,
    /// The file's path.
    path: PathBuf,
}

impl ShardTrajectories<'_> {
    /// The error of this shard's file.
    fn bad_file(&self, reason: String) -> MergeError {
        shard_file(self.dir, TRAJECTORIES_FILE, reason)
    }

    /// The open file, or `None` when it is absent and the shard kept nothing.
    fn open(&self) -> Result<Option<std::fs::File>, MergeError> {
        match std::fs::File::open(&self.path) {
            Ok(f) => Ok(Some(f)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                let n = self.rec.trajectories.realizations();
                if n > 0 {
                    return Err(self.bad_file(format!(
                        "missing, but {ACCUMULATORS_FILE} records {n} kept realizations (--keep {})",
                        self.rec.keep
                    )));
                }
                Ok(None)
            }
            Err(e) => Err(self.bad_file(format!("cannot be read: {e}"))),
        }
    }
}

/// What [`read_trajectories`] gathers over the shards' files.
#[derive(Default)]
struct Gathered {
    /// The first file's header and path.
    header: Option<(String, PathBuf)>,
    /// The rows per controller and realization id.
    rows: BTreeMap<String, BTreeMap<usize, Vec<String>>>,
    /// The shard (index) whose file holds each controller's realization.
    owner: BTreeMap<(String, usize), usize>,
}

impl Gathered {
    /// Reads one shard's file and checks it against the shard's record.
    fn read_file(
        &mut self,
        shard: &ShardTrajectories<'_>,
        file: std::fs::File,
    ) -> Result<(), MergeError> {
        let rec = shard.rec;
        // What the file holds, checksummed line by line from its bytes as read.
        let mut found = TrajectoryChecksums::default();
        let mut sums: BTreeMap<(String, usize), (usize, Fnv1a)> = BTreeMap::new();
        // The file may not hold more rows than recorded, so a runaway file stops early.
        let recorded_rows: usize = rec
            .trajectories
            .kept
            .values()
            .flatten()
            .map(|k| k.rows)
            .sum();
        let mut reader = std::io::BufReader::new(file);
        let mut buf = Vec::new();
        let mut line_no = 0usize;
        loop {
            buf.clear();
            let n = reader
                .read_until(b'\n', &mut buf)
                .map_err(|e| shard.bad_file(format!("cannot be read: {e}")))?;
            if n == 0 {
                break;
            }
            line_no += 1;
            let text = std::str::from_utf8(&buf)
                .map_err(|_| shard.bad_file(format!("line {line_no} is not UTF-8 text")))?;
            let line = text.strip_suffix('\n').unwrap_or(text);
            let line = line.strip_suffix('\r').unwrap_or(line);
            if line_no == 1 {
                found.header = checksum_hex(&buf);
                self.header_line(shard, line, &found)?;
                continue;
            }
            if line_no - 1 > recorded_rows {
                return Err(shard.bad_file(format!(
                    "more than the {recorded_rows} rows {ACCUMULATORS_FILE} records (line {line_no} and on)"
                )));
            }
            self.data_line(shard, line_no, line, &buf, &mut sums)?;
        }
        for ((name, run), (n, h)) in sums {
            found.kept.entry(name).or_default().push(KeptChecksum {
                run,
                rows: n,
                checksum: h.hex(),
            });
        }
        if let Some(why) = rec.trajectories.difference(&found) {
            return Err(shard.bad_file(why));
        }
        Ok(())
    }

    /// Checks a file's header `line` (checksummed in `found`) against the shard's record and
    /// against the first file's header.
    fn header_line(
        &mut self,
        shard: &ShardTrajectories<'_>,
        line: &str,
        found: &TrajectoryChecksums,
    ) -> Result<(), MergeError> {
        let header_only = TrajectoryChecksums {
            header: found.header.clone(),
            kept: shard.rec.trajectories.kept.clone(),
        };
        if let Some(why) = shard.rec.trajectories.difference(&header_only) {
            return Err(shard.bad_file(why));
        }
        let p = &shard.path;
        match &self.header {
            None => self.header = Some((line.to_string(), p.clone())),
            Some((h0, p0)) if h0 != line => {
                return Err(MergeError::Inconsistent(format!(
                    "{} has the columns \"{line}\" but {} has \"{h0}\"",
                    p.display(),
                    p0.display()
                )))
            }
            Some(_) => {}
        }
        Ok(())
    }

    /// Takes a data `line` (its bytes in `buf`, its number `line_no`): checks that its
    /// realization is the shard's own and in no other file, adds it to its realization's
    /// checksum in `sums` and keeps it.
    fn data_line(
        &mut self,
        shard: &ShardTrajectories<'_>,
        line_no: usize,
        line: &str,
        buf: &[u8],
        sums: &mut BTreeMap<(String, usize), (usize, Fnv1a)>,
    ) -> Result<(), MergeError> {
        let p = &shard.path;
        let (si, sn) = shard.part.shard;
        let mut f = line.splitn(3, ',');
        let (name, run) = (f.next().unwrap_or(""), f.next().unwrap_or(""));
        let bad = |why: String| {
            MergeError::Inconsistent(format!("{} line {line_no}: {why}", p.display()))
        };
        let run: usize = run
            .parse()
            .map_err(|_| bad(format!("realization id \"{run}\" is not a whole number")))?;
        if run % sn.max(1) != si {
            return Err(bad(format!(
                "realization {run} does not belong to shard {si}/{sn} (r = {si} mod {sn}); a file of an older dsmpc numbers them locally"
            )));
        }
        if let Some(&other) = self.owner.get(&(name.to_string(), run)) {
            if other != shard.di {
                return Err(bad(format!(
                    "realization {run} of {name} is also in {}",
                    shard.dirs[other].join(TRAJECTORIES_FILE).display()
                )));
            }
        } else {
            self.owner.insert((name.to_string(), run), shard.di);
        }
        let sum = sums.entry((name.to_string(), run)).or_default();
        sum.0 += 1;
        sum.1.update(buf);
        self.rows
            .entry(name.to_string())
            .or_default()
            .entry(run)
            .or_default()
            .push(line.to_string());
        Ok(())
    }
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

/// Every shard's figures.json, checked against its shard's record (the checksum of the bytes
/// `run` wrote) and parsed, in every shard alike; returns the first shard's text and frame
/// (the shards ran one scenario, so their frames describe the same figures).
fn read_frames(
    dirs: &[PathBuf],
    records: &[&ShardFiles],
) -> Result<(String, FigureData), MergeError> {
    use std::io::Read;
    let name = super::run::FIGURES_FILE;
    let mut first = None;
    for (d, rec) in dirs.iter().zip(records) {
        let bad = |reason: String| shard_file(d, name, reason);
        let fp = d.join(name);
        let mut bytes = Vec::new();
        match std::fs::File::open(&fp) {
            Ok(f) => f
                .take(MAX_FIGURES_BYTES + 1)
                .read_to_end(&mut bytes)
                .map_err(|e| bad(format!("cannot be read: {e}")))?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(bad(format!(
                    "missing ({ACCUMULATORS_FILE} records the checksum of the one run wrote)"
                )))
            }
            Err(e) => return Err(bad(format!("cannot be read: {e}"))),
        };
        if bytes.len() as u64 > MAX_FIGURES_BYTES {
            return Err(bad(format!(
                "larger than the {MAX_FIGURES_BYTES} bytes a figure frame may have"
            )));
        }
        let sum = checksum_hex(&bytes);
        if sum != rec.figures {
            return Err(bad(format!(
                "differs from the one run wrote (checksum {sum}, {ACCUMULATORS_FILE} records {})",
                rec.figures
            )));
        }
        let text = String::from_utf8(bytes).map_err(|_| bad("not UTF-8 text".into()))?;
        let data: FigureData =
            serde_json::from_str(&text).map_err(|e| bad(format!("cannot be read: {e}")))?;
        if first.is_none() {
            first = Some((text, data));
        }
    }
    first.ok_or_else(|| MergeError::Inconsistent("no parts given".into()))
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
    let records = shard_records(&args.dirs, &parts)?;
    let order = controller_order(&args.dirs[0], &merged);
    // Everything is read and checked before --out is created or locked, so a refused merge
    // leaves --out as it was (a missing one is not created).
    let rows = read_trajectories(&args.dirs, &parts, &records)?;
    let (frame_text, mut frame) = read_frames(&args.dirs, &records)?;
    let _lock = super::lock_output_dir(&args.out, "--out", args.force)?;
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
    fill_statistics(&mut frame, &stats, merged.runs);
    if let Some((h, r)) = &rows {
        fill_runs(&mut frame, &kept_from_rows(h, r));
    }
    let out_fp = args.out.join(super::run::FIGURES_FILE);
    write_atomic_bytes(&out_fp, frame_text.as_bytes())
        .with_context(|| format!("writing {}", out_fp.display()))?;
    written.push(super::run::FIGURES_FILE.into());
    let (desc, names) = super::run::figures_written(&args.out, &frame)?;
    written.extend(names);
    let figures = format!(", {} and {desc}", super::run::FIGURES_FILE);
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
