//! Sharded studies: each shard writes its streaming statistics (`accumulators.json`), and
//! `dsmpc merge` adds them up exactly into the `summary.json` of the whole study.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::Value;
use thiserror::Error;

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
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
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
    Ok(out)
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
