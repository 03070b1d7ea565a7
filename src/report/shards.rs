//! Sharded studies: each shard writes its streaming statistics (`accumulators.json`), and
//! `dsmpc merge` adds them up exactly into the `summary.json` of the whole study.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::Value;
use thiserror::Error;

use super::checksum::checksum_hex;
use crate::sim::ControllerAccumulator;

/// The file a shard writes next to its `summary.json`.
pub const ACCUMULATORS_FILE: &str = "accumulators.json";

/// The mergeable state of a (part of a) study.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct StudyPart {
    /// Scenario name.
    pub scenario: String,
    /// Total realizations of the whole study.
    pub runs: usize,
    /// Steps per realization.
    pub steps: usize,
    /// Base seed.
    pub seed: u64,
    /// ε per state constraint.
    pub epsilon: Vec<f64>,
    /// (index, count) of this shard; (0, 1) for an unsplit study.
    pub shard: (usize, usize),
    /// Statistics per controller.
    pub controllers: BTreeMap<String, ControllerAccumulator>,
    /// Controllers not run, and why.
    pub skipped: BTreeMap<String, String>,
    /// [`scenario_fingerprint`] of the scenario as run (with its overrides); shards merge only
    /// when these agree (empty in files of earlier versions, which then merge only with each
    /// other).
    #[serde(default)]
    pub fingerprint: String,
    /// The step at which a persistent disturbance starts (the table's "viol. after" column),
    /// so that `merge` prints the same table as `run` without the scenario file.
    #[serde(default)]
    pub switch_step: Option<usize>,
    /// What `run` wrote beside this file (the `--keep` setting and the checksums of
    /// `trajectories.csv` and `figures.json`), which `merge` verifies those files against.
    /// `None` in files of earlier versions, which `merge` refuses (it could not tell a
    /// truncated or replaced file from the one the shard wrote).
    #[serde(default)]
    pub files: Option<ShardFiles>,
}

/// What a shard's `run` (or a `merge`) wrote beside `accumulators.json`, recorded there so that
/// `merge` can refuse a `trajectories.csv` or `figures.json` that is not the one written.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct ShardFiles {
    /// `--keep`: the realizations r < keep (of this shard's) are kept whole.
    pub keep: usize,
    /// The checksums of `trajectories.csv`.
    pub trajectories: TrajectoryChecksums,
    /// The checksum ([`checksum_hex`]) of the bytes of `figures.json`.
    pub figures: String,
}

/// The checksums of a `trajectories.csv`: its header line and, per controller, every kept
/// realization's rows. Each checksum is over the exact bytes of the file, newlines included.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct TrajectoryChecksums {
    /// The checksum of the header line; empty for an empty file (nothing kept).
    pub header: String,
    /// Per controller, its kept realizations in realization order.
    pub kept: BTreeMap<String, Vec<KeptChecksum>>,
}

/// One kept realization of one controller in `trajectories.csv`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct KeptChecksum {
    /// The global realization id r (the `run` column).
    pub run: usize,
    /// The number of rows (steps) written for it.
    pub rows: usize,
    /// The checksum of those rows' bytes, in file order.
    pub checksum: String,
}

impl TrajectoryChecksums {
    /// The number of kept realizations over all controllers.
    pub fn realizations(&self) -> usize {
        self.kept.values().map(Vec::len).sum()
    }

    /// How `found` (computed from a file) disagrees with `self` (what was written): the first
    /// difference as a sentence, with the number of further realizations that disagree;
    /// `None` when they agree.
    pub fn difference(&self, found: &TrajectoryChecksums) -> Option<String> {
        if self.header != found.header {
            return Some(if found.header.is_empty() {
                "empty (no header line), but accumulators.json records kept realizations"
                    .to_string()
            } else if self.header.is_empty() {
                "a header line and rows, but accumulators.json records no kept realization"
                    .to_string()
            } else {
                format!(
                    "the header line differs from the one run wrote (checksum {}, accumulators.json records {})",
                    found.header, self.header
                )
            });
        }
        let index = |t: &TrajectoryChecksums| -> BTreeMap<(String, usize), (usize, String)> {
            t.kept
                .iter()
                .flat_map(|(name, runs)| {
                    runs.iter()
                        .map(move |k| ((name.clone(), k.run), (k.rows, k.checksum.clone())))
                })
                .collect()
        };
        let (want, have) = (index(self), index(found));
        let mut keys: Vec<&(String, usize)> = want.keys().chain(have.keys()).collect();
        // Realization order first, so that a cut file names the realization it cut into
        // before the ones it dropped whole.
        keys.sort_by(|a, b| (a.1, &a.0).cmp(&(b.1, &b.0)));
        keys.dedup();
        let problems: Vec<String> = keys
            .into_iter()
            .filter_map(|key| {
                let (name, run) = key;
                match (want.get(key), have.get(key)) {
                    (Some((rows, _)), None) => Some(format!(
                        "realization {run} of {name} is missing (accumulators.json records it with {rows} rows)"
                    )),
                    (None, Some(_)) => Some(format!(
                        "realization {run} of {name} is not one that accumulators.json records as kept"
                    )),
                    (Some((rows, _)), Some((n, _))) if rows != n => Some(format!(
                        "realization {run} of {name} has {n} rows, accumulators.json records {rows}"
                    )),
                    (Some((_, sum)), Some((_, got))) if sum != got => Some(format!(
                        "the rows of realization {run} of {name} differ from those run wrote (checksum {got}, accumulators.json records {sum})"
                    )),
                    _ => None,
                }
            })
            .collect();
        let first = problems.first()?;
        Some(match problems.len() - 1 {
            0 => first.clone(),
            1 => format!("{first} (and 1 more realization disagrees)"),
            more => format!("{first} (and {more} more realizations disagree)"),
        })
    }
}

impl ShardFiles {
    /// The realizations `--keep` keeps in shard `shard` = (I, N) of a study of `runs`:
    /// r < min(keep, runs) with r ≡ I (mod N), in order.
    pub fn expected_kept(&self, runs: usize, shard: (usize, usize)) -> Vec<usize> {
        (shard.0..self.keep.min(runs))
            .step_by(shard.1.max(1))
            .collect()
    }

    /// Why the recorded kept realizations are not those `--keep` gives `part` for each of its
    /// controllers (a tampered record); `None` when they are.
    pub fn kept_difference(&self, part: &StudyPart) -> Option<String> {
        let expected = self.expected_kept(part.runs, part.shard);
        if let Some(name) = self
            .trajectories
            .kept
            .keys()
            .find(|n| !part.controllers.contains_key(*n))
        {
            return Some(format!(
                "records kept realizations of {name}, which is not among its controllers"
            ));
        }
        for name in part.controllers.keys() {
            let ids: Vec<usize> = self
                .trajectories
                .kept
                .get(name)
                .map(|k| k.iter().map(|k| k.run).collect())
                .unwrap_or_default();
            if ids != expected {
                return Some(format!(
                    "records {} kept realizations of {name}, but --keep {} keeps {} of shard {}/{} (r < {}, r = {} mod {})",
                    ids.len(),
                    self.keep,
                    expected.len(),
                    part.shard.0,
                    part.shard.1,
                    self.keep.min(part.runs),
                    part.shard.0,
                    part.shard.1
                ));
            }
        }
        None
    }
}

impl StudyPart {
    /// The realizations this part covers: all of the study's for an unsplit or merged part,
    /// r ≡ I (mod N) for shard I/N.
    pub fn realizations(&self) -> usize {
        crate::sim::shard_share(self.runs, self.shard.0, self.shard.1)
    }
}

/// The first of the fields that identify a study in which two parts differ, as
/// "name (a vs b)"; `None` when they agree.
fn study_difference(a: &StudyPart, b: &StudyPart) -> Option<String> {
    if a.scenario != b.scenario {
        return Some(format!(
            "scenario (\"{}\" vs \"{}\")",
            a.scenario, b.scenario
        ));
    }
    if a.runs != b.runs {
        return Some(format!("total realizations ({} vs {})", a.runs, b.runs));
    }
    if a.steps != b.steps {
        return Some(format!("steps ({} vs {})", a.steps, b.steps));
    }
    if a.seed != b.seed {
        return Some(format!("seed ({} vs {})", a.seed, b.seed));
    }
    if a.shard.1 != b.shard.1 {
        return Some(format!("shard count ({} vs {})", a.shard.1, b.shard.1));
    }
    if a.epsilon != b.epsilon {
        return Some(format!("epsilon ({:?} vs {:?})", a.epsilon, b.epsilon));
    }
    if a.controllers.keys().ne(b.controllers.keys()) {
        let names = |p: &StudyPart| p.controllers.keys().cloned().collect::<Vec<_>>().join(", ");
        return Some(format!("controllers ([{}] vs [{}])", names(a), names(b)));
    }
    if a.fingerprint != b.fingerprint {
        let fp = |p: &StudyPart| {
            if p.fingerprint.is_empty() {
                "none".to_string()
            } else {
                p.fingerprint.clone()
            }
        };
        return Some(format!(
            "scenario contents: model, sets, controller or plant settings (fingerprint {} vs {})",
            fp(a),
            fp(b)
        ));
    }
    None
}

/// A content hash (64-bit FNV-1a, hex) of everything a study's numbers depend on: the problem
/// (model, D, W, constraints, controller settings), the true plant and the simulation settings.
pub fn scenario_fingerprint(scenario: &crate::scenario::Scenario) -> String {
    let text = format!(
        "{:?}|{:?}|{:?}|{}",
        scenario.problem, scenario.plant, scenario.simulation, scenario.name
    );
    checksum_hex(text.as_bytes())
}

/// Why parts could not be merged.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum MergeError {
    /// A file could not be read or parsed.
    #[error("{path}: {reason}")]
    Read {
        /// The path.
        path: String,
        /// Why.
        reason: String,
    },
    /// The parts do not belong to one study.
    #[error("the parts do not form one study: {0}")]
    Inconsistent(String),
    /// A shard's file disagrees with what its `accumulators.json` records about it (a
    /// truncated, replaced or edited `trajectories.csv` or `figures.json`, a different
    /// `--keep`), or is missing or unreadable.
    #[error("shard {dir}, {file}: {reason}")]
    ShardFile {
        /// The shard's directory.
        dir: String,
        /// The file, e.g. `trajectories.csv`.
        file: String,
        /// What is wrong with the file.
        reason: String,
    },
}

/// Reads `DIR/accumulators.json`.
pub fn read_part(dir: &Path) -> Result<StudyPart, MergeError> {
    let p = dir.join(ACCUMULATORS_FILE);
    let text = std::fs::read_to_string(&p).map_err(|e| MergeError::Read {
        path: p.display().to_string(),
        reason: e.to_string(),
    })?;
    serde_json::from_str(&text).map_err(|e| MergeError::Read {
        path: p.display().to_string(),
        reason: e.to_string(),
    })
}

/// Merges the parts of one study: same scenario, runs, steps, seed and shard count, every
/// shard index exactly once, the same controllers. Counts, exact sums and quantile
/// sketches add exactly, so the result equals the unsplit study's.
pub fn merge_parts(parts: &[StudyPart]) -> Result<StudyPart, MergeError> {
    let first = parts
        .first()
        .ok_or_else(|| MergeError::Inconsistent("no parts given".into()))?;
    let count = first.shard.1;
    // Checked before anything is allocated by it (a tampered count once aborted the merge).
    if count == 0 || count > first.runs || first.runs > crate::scenario::MAX_RUNS {
        return Err(MergeError::Inconsistent(format!(
            "shard count {count} with {} realizations (need 1 <= count <= runs <= {})",
            first.runs,
            crate::scenario::MAX_RUNS
        )));
    }
    let mut seen = vec![false; count];
    for p in parts {
        if let Some(diff) = study_difference(first, p) {
            return Err(MergeError::Inconsistent(format!(
                "shards {}/{} and {}/{} differ in {diff}",
                first.shard.0, first.shard.1, p.shard.0, p.shard.1
            )));
        }
        if p.shard.0 >= count || seen[p.shard.0] {
            return Err(MergeError::Inconsistent(format!(
                "shard {}/{} given twice or out of range",
                p.shard.0, count
            )));
        }
        seen[p.shard.0] = true;
        let share = crate::sim::shard_share(p.runs, p.shard.0, count);
        for (name, acc) in &p.controllers {
            acc.check(p.steps, share).map_err(|why| {
                MergeError::Inconsistent(format!(
                    "shard {}/{}, controller {name}: {why}",
                    p.shard.0, count
                ))
            })?;
        }
    }
    if let Some(i) = seen.iter().position(|s| !s) {
        return Err(MergeError::Inconsistent(format!(
            "shard {i}/{count} is missing"
        )));
    }
    let mut out = first.clone();
    out.shard = (0, 1);
    for p in &parts[1..] {
        for (name, acc) in &p.controllers {
            if let Some(a) = out.controllers.get_mut(name) {
                a.merge(acc);
            }
        }
    }
    out.files = merge_files(parts);
    Ok(out)
}

/// The record of the merged files: every shard's kept realizations in realization order, the
/// first shard's keep, header and figures checksum (`merge` writes the rows and the first
/// shard's figures.json byte for byte, after checking every shard's files against its record,
/// so that a merged directory verifies like a shard). `None` unless every part has a record.
fn merge_files(parts: &[StudyPart]) -> Option<ShardFiles> {
    let records: Vec<&ShardFiles> = parts
        .iter()
        .map(|p| p.files.as_ref())
        .collect::<Option<_>>()?;
    let mut out = (*records.first()?).clone();
    out.trajectories.header = records
        .iter()
        .map(|r| r.trajectories.header.clone())
        .find(|h| !h.is_empty())
        .unwrap_or_default();
    for r in &records[1..] {
        for (name, kept) in &r.trajectories.kept {
            out.trajectories
                .kept
                .entry(name.clone())
                .or_default()
                .extend(kept.iter().cloned());
        }
    }
    for kept in out.trajectories.kept.values_mut() {
        kept.sort_by_key(|k| k.run);
    }
    Some(out)
}

/// The part of the study (or shard `shard` = (I, N)) that `study` ran for `scenario`: what
/// `summary.json` and `accumulators.json` are written from, by `dsmpc run` and the Python
/// package alike.
pub fn study_part(
    scenario: &crate::scenario::Scenario,
    study: &crate::study::Study,
    shard: (usize, usize),
) -> StudyPart {
    StudyPart {
        scenario: scenario.name.clone(),
        runs: scenario.simulation.runs,
        steps: scenario.simulation.steps,
        seed: scenario.simulation.seed,
        epsilon: scenario.problem.constraints.eps_x.clone(),
        shard,
        controllers: study.result.accumulators.iter().cloned().collect(),
        skipped: study
            .skipped
            .iter()
            .map(|s| (s.kind.name().to_string(), s.reason.clone()))
            .collect(),
        fingerprint: scenario_fingerprint(scenario),
        switch_step: crate::study::persistent_switch_step(scenario),
        // Filled in by `run` once it has written the files.
        files: None,
    }
}

/// `summary.json` of a (merged) part.
pub fn part_summary(part: &StudyPart, order: &[String]) -> Value {
    let stats: Vec<(String, crate::sim::ControllerStatistics)> = order
        .iter()
        .filter_map(|n| part.controllers.get(n).map(|a| (n.clone(), a.finish())))
        .collect();
    let mut v = super::summary_json(
        &part.scenario,
        part.realizations(),
        part.steps,
        part.seed,
        &stats,
        &part.epsilon,
    );
    if !part.skipped.is_empty() {
        v["skipped"] = serde_json::to_value(&part.skipped).unwrap_or(Value::Null);
    }
    v["controller_order"] = serde_json::to_value(order).unwrap_or(Value::Null);
    // `runs` is what the statistics cover; a shard also names the study it belongs to.
    v["study_runs"] = part.runs.into();
    if part.shard.1 > 1 {
        v["shard"] = format!("{}/{}", part.shard.0, part.shard.1).into();
        v["shard_index"] = part.shard.0.into();
        v["shard_count"] = part.shard.1.into();
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kept(runs: &[(usize, usize, &str)]) -> Vec<KeptChecksum> {
        runs.iter()
            .map(|&(run, rows, sum)| KeptChecksum {
                run,
                rows,
                checksum: sum.into(),
            })
            .collect()
    }

    fn record(runs: &[(usize, usize, &str)]) -> TrajectoryChecksums {
        TrajectoryChecksums {
            header: "h".into(),
            kept: [("dsrmpc".to_string(), kept(runs))].into_iter().collect(),
        }
    }

    /// The first disagreement in realization order, and how many more there are.
    #[test]
    fn differences_name_the_first_realization_that_disagrees() {
        let want = record(&[(0, 31, "a"), (2, 31, "b"), (4, 31, "c")]);
        assert_eq!(want.difference(&want), None);
        let cut = record(&[(0, 31, "a"), (2, 12, "x")]);
        assert_eq!(
            want.difference(&cut).unwrap(),
            "realization 2 of dsrmpc has 12 rows, accumulators.json records 31 (and 1 more realization disagrees)"
        );
        let edited = record(&[(0, 31, "a"), (2, 31, "z"), (4, 31, "c")]);
        assert!(want
            .difference(&edited)
            .unwrap()
            .starts_with("the rows of realization 2 of dsrmpc differ"));
        let extra = record(&[(0, 31, "a"), (2, 31, "b"), (4, 31, "c"), (6, 31, "d")]);
        assert_eq!(
            want.difference(&extra).unwrap(),
            "realization 6 of dsrmpc is not one that accumulators.json records as kept"
        );
        let empty = TrajectoryChecksums::default();
        assert!(want.difference(&empty).unwrap().starts_with("empty"));
    }

    /// The merged record lists every shard's realizations in order, so that a merged directory
    /// verifies like a shard; a part without a record gives none.
    #[test]
    fn merged_records_interleave_the_shards() {
        let part = |shard: usize, runs: &[(usize, usize, &str)]| StudyPart {
            scenario: "s".into(),
            runs: 4,
            steps: 30,
            seed: 0,
            epsilon: vec![],
            shard: (shard, 2),
            controllers: BTreeMap::new(),
            skipped: BTreeMap::new(),
            fingerprint: String::new(),
            switch_step: None,
            files: Some(ShardFiles {
                keep: 1000,
                trajectories: record(runs),
                figures: "f".into(),
            }),
        };
        let (a, b) = (
            part(0, &[(0, 31, "a"), (2, 31, "c")]),
            part(1, &[(1, 31, "b")]),
        );
        let m = merge_files(&[a.clone(), b.clone()]).unwrap();
        let ids: Vec<usize> = m.trajectories.kept["dsrmpc"]
            .iter()
            .map(|k| k.run)
            .collect();
        assert_eq!(ids, [0, 1, 2]);
        assert_eq!(m.expected_kept(4, (1, 2)), [1, 3]);
        assert_eq!(
            ShardFiles {
                keep: 3,
                ..m.clone()
            }
            .expected_kept(4, (1, 2)),
            [1]
        );
        let mut old = b;
        old.files = None;
        assert_eq!(merge_files(&[a, old]), None);
    }
}
