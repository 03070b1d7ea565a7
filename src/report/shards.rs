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
/// shard index exactly once, the same controllers. Counts, fixed-point sums and quantile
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
        if p.fingerprint != first.fingerprint || p.epsilon != first.epsilon {
            return Err(MergeError::Inconsistent(format!(
                "shard {}/{} ran a different scenario or settings than shard {}/{} (fingerprint {} vs {}, epsilon {:?} vs {:?})",
                p.shard.0, p.shard.1, first.shard.0, first.shard.1,
                if p.fingerprint.is_empty() { "none" } else { &p.fingerprint },
                if first.fingerprint.is_empty() { "none" } else { &first.fingerprint },
                p.epsilon, first.epsilon
            )));
        }
        if p.scenario != first.scenario
            || p.runs != first.runs
            || p.steps != first.steps
            || p.seed != first.seed
            || p.shard.1 != count
        {
            return Err(MergeError::Inconsistent(format!(
                "shard {}/{} of scenario {} (runs {}, steps {}, seed {}) does not match shard {}/{} of {} (runs {}, steps {}, seed {})",
                p.shard.0, p.shard.1, p.scenario, p.runs, p.steps, p.seed,
                first.shard.0, first.shard.1, first.scenario, first.runs, first.steps, first.seed
            )));
        }
        if p.shard.0 >= count || seen[p.shard.0] {
            return Err(MergeError::Inconsistent(format!(
                "shard {}/{} given twice or out of range",
                p.shard.0, count
            )));
        }
        seen[p.shard.0] = true;
        let share = shard_runs(p.runs, p.shard.0, count);
        for (name, acc) in &p.controllers {
            acc.check(p.steps, share).map_err(|why| {
                MergeError::Inconsistent(format!(
                    "shard {}/{}, controller {name}: {why}",
                    p.shard.0, count
                ))
            })?;
        }
        if p.controllers.keys().ne(first.controllers.keys()) {
            return Err(MergeError::Inconsistent(
                "the shards ran different controllers".into(),
            ));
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

/// Realizations of shard i of n: r ≡ i (mod n).
fn shard_runs(runs: usize, i: usize, n: usize) -> usize {
    runs / n + usize::from(i < runs % n)
}

/// `summary.json` of a (merged) part.
pub fn part_summary(part: &StudyPart, order: &[String]) -> Value {
    let stats: Vec<(String, crate::sim::ControllerStatistics)> = order
        .iter()
        .filter_map(|n| part.controllers.get(n).map(|a| (n.clone(), a.finish())))
        .collect();
    let mut v = super::summary_json(
        &part.scenario,
        part.runs,
        part.steps,
        part.seed,
        &stats,
        &part.epsilon,
    );
    if !part.skipped.is_empty() {
        v["skipped"] = serde_json::to_value(&part.skipped).unwrap_or(Value::Null);
    }
    v["controller_order"] = serde_json::to_value(order).unwrap_or(Value::Null);
    if part.shard.1 > 1 {
        v["shard"] = serde_json::json!({"index": part.shard.0, "count": part.shard.1});
    }
    v
}
