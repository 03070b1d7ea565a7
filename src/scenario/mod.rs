//! Scenario files (TOML): parsing and validation into a [`Problem`], a [`Plant`] and
//! [`SimulationSettings`]. Every error names the key and the reason. The format is documented
//! in `docs/scenario.md`.

mod build;
mod raw;
mod stochastic;

pub use raw::RawScenario;

use std::path::Path;

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use crate::controller::ControllerKind;
use crate::design::Problem;
use crate::display::Num;
use crate::plant::{Plant, ScheduleEntry};
use crate::sets::{BoxSet, HPolytope};
use crate::sim::SimulationSettings;
use crate::uncertainty::{DisturbanceSet, MismatchBound};
use raw::Rows;
use stochastic::stochastic;

/// The DC-DC converter scenario of Section 5 (identical to `scenarios/dcdc.toml`).
pub const DEFAULT_SCENARIO: &str = include_str!("../../scenarios/dcdc.toml");

/// The shipped scenarios (`scenarios/*.toml`), each as (name, TOML text), embedded so that a
/// program (or the Python package's `dsmpc.scenarios.load`) has them without the repository.
pub const SHIPPED_SCENARIOS: [(&str, &str); 7] = [
    ("dcdc", DEFAULT_SCENARIO),
    (
        "dcdc_paper",
        include_str!("../../scenarios/dcdc_paper.toml"),
    ),
    (
        "dcdc_recursive",
        include_str!("../../scenarios/dcdc_recursive.toml"),
    ),
    (
        "dcdc_small_d",
        include_str!("../../scenarios/dcdc_small_d.toml"),
    ),
    (
        "dcdc_tight_d",
        include_str!("../../scenarios/dcdc_tight_d.toml"),
    ),
    ("masses", include_str!("../../scenarios/masses.toml")),
    ("tube_n3", include_str!("../../scenarios/tube_n3.toml")),
];

/// Why a scenario was rejected.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{path}: cannot read the scenario file: {reason}")]
    Io {
        /// The path.
        path: String,
        /// Why.
        reason: String,
    },
    /// Not valid TOML, or not the scenario layout (an unknown or missing key, a value of the
    /// wrong type, an unknown name).
    #[error("{source_name}: line {line}, column {column}: {}{message}", key_prefix(.key))]
    Parse {
        /// File name (or `<embedded>`).
        source_name: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The key the error is about (e.g. `controller.estimator.kind`), when it is known.
        key: Option<String>,
        /// The parser's message.
        message: String,
    },
    /// A value is invalid.
    #[error("{key}: {reason}")]
    Invalid {
        /// The TOML key, e.g. `model.A`.
        key: String,
        /// Why.
        reason: String,
    },
}

/// The TOML parser quotes floats in full decimal (`1797…0.0`, 310 characters): quoted numbers
/// longer than 24 characters are rewritten in [`Num`]'s short form.
fn shorten_numbers(message: &str) -> String {
    let mut out = String::with_capacity(message.len());
    let mut parts = message.split('`');
    if let Some(first) = parts.next() {
        out.push_str(first);
    }
    for (k, part) in parts.enumerate() {
        out.push('`');
        // Odd pieces (k even here) are inside backticks.
        match part.parse::<f64>() {
            Ok(v) if k % 2 == 0 && part.len() > 24 => out.push_str(&Num(v).to_string()),
            _ => out.push_str(part),
        }
    }
    out
}

/// The parser's names of Rust types (`expected usize`, `expected struct RawSimulation`, `expected
/// a sequence`) in the words of a scenario file: what the user should write.
fn plain_types(message: &str) -> String {
    const WORDS: [(&str, &str); 14] = [
        ("usize", "a whole number (0, 1, 2, ...)"),
        ("u64", "a whole number (0, 1, 2, ...)"),
        ("u32", "a whole number (0, 1, 2, ...)"),
        ("u16", "a whole number (0, 1, 2, ...)"),
        ("u8", "a whole number (0, 1, 2, ...)"),
        ("i64", "an integer"),
        ("i32", "an integer"),
        ("f64", "a number"),
        ("f32", "a number"),
        ("a sequence", "an array"),
        ("a map", "a table"),
        ("a string", "a string (in quotes)"),
        ("a boolean", "true or false"),
        ("a borrowed string", "a string (in quotes)"),
    ];
    let mut out = String::with_capacity(message.len());
    let mut rest = message;
    while let Some(at) = rest.find("expected ") {
        let (head, tail) = rest.split_at(at + "expected ".len());
        out.push_str(head);
        rest = tail;
        let ends_word = |w: &str| {
            rest.starts_with(w)
                && !rest[w.len()..]
                    .chars()
                    .next()
                    .is_some_and(|c| c.is_alphanumeric() || c == '_')
        };
        if let Some((w, plain)) = WORDS.iter().find(|(w, _)| ends_word(w)) {
            out.push_str(plain);
            rest = &rest[w.len()..];
        } else if let Some(after) = rest.strip_prefix("struct ") {
            // `struct RawSimulation`: a table of the scenario.
            let len = after
                .find(|c: char| !(c.is_alphanumeric() || c == '_'))
                .unwrap_or(after.len());
            out.push_str("a table");
            rest = &after[len..];
        }
    }
    out.push_str(rest);
    out
}

fn key_prefix(key: &Option<String>) -> String {
    key.as_ref().map(|k| format!("{k}: ")).unwrap_or_default()
}

#[cfg(test)]
mod plain_types_tests {
    use super::plain_types;

    #[test]
    fn rust_type_names_become_the_words_of_a_scenario_file() {
        assert_eq!(
            plain_types("invalid value: integer `-1`, expected usize"),
            "invalid value: integer `-1`, expected a whole number (0, 1, 2, ...)"
        );
        assert_eq!(
            plain_types("invalid type: integer `5`, expected struct RawSimulation"),
            "invalid type: integer `5`, expected a table"
        );
        assert_eq!(
            plain_types("invalid type: string \"x\", expected a sequence; expected f64"),
            "invalid type: string \"x\", expected an array; expected a number"
        );
        // Not a type name: left alone (`usizes` is not `usize`, the field list stays).
        assert_eq!(plain_types("expected usizes"), "expected usizes");
        assert_eq!(
            plain_types("unknown field `hrizon`, expected one of `horizon`, `Q`"),
            "unknown field `hrizon`, expected one of `horizon`, `Q`"
        );
        assert_eq!(plain_types("expected "), "expected ");
    }
}

pub use crate::checks::{
    MAX_HORIZON, MAX_N_STAR, MAX_QP_ENTRIES, MAX_RPI_S, MAX_SAMPLES, MAX_TERMINAL_HORIZON,
};
/// A study setting a front end overrides ([`Scenario::with_overrides`]); errors about it are
/// named by the front end (`--runs` on the command line, `runs` in Python).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StudyField {
    /// The number of realizations (`simulation.runs`).
    Runs,
    /// The steps per realization (`simulation.steps`).
    Steps,
    /// The base seed (`simulation.seed`).
    Seed,
    /// The realizations kept whole (not a scenario key).
    Keep,
}

/// The study settings a front end gives in place of the scenario's (None: the scenario's).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StudyOverrides {
    /// Realizations (`simulation.runs`).
    pub runs: Option<usize>,
    /// Steps per realization (`simulation.steps`).
    pub steps: Option<usize>,
    /// Base seed (`simulation.seed`).
    pub seed: Option<u64>,
}

/// The most realizations a study may have (`simulation.runs`, `--runs`, and so the shard count
/// N of `--shard I/N`): 1e8 realizations of the DC-DC study take about a day on two cores.
pub const MAX_RUNS: usize = 100_000_000;
/// The largest scenario file read (16 MiB; the DC-DC scenario has 2 KiB).
pub const MAX_SCENARIO_BYTES: u64 = 16 << 20;
/// The most steps per realization (`simulation.steps`, `--steps`).
pub const MAX_STEPS: usize = 10_000_000;
/// The largest memory the stored trajectories of a study may take (estimate, all controllers).
pub const MAX_TRAJECTORY_BYTES: u128 = 4 << 30;

impl From<crate::checks::InputError> for ScenarioError {
    fn from(e: crate::checks::InputError) -> Self {
        Self::Invalid {
            key: e.key,
            reason: e.reason,
        }
    }
}

fn invalid(key: &str, reason: impl Into<String>) -> ScenarioError {
    ScenarioError::Invalid {
        key: key.to_string(),
        reason: reason.into(),
    }
}

/// How D was given.
#[derive(Debug, Clone)]
pub enum DeterministicSource {
    /// D = {0} (no table).
    Zero,
    /// A box.
    Box,
    /// A polytope.
    Polytope,
    /// Derived from a mismatch bound by interval arithmetic.
    FromMismatch(Box<MismatchBound>),
}

/// A validated scenario: the control problem, the true plant and the simulation settings,
/// from a TOML file (`docs/scenario.md`) through the same checks as the constructors of
/// [`Problem`], so that an error names the TOML key and the reason.
///
/// ```
/// use dsmpc::scenario::{Scenario, DEFAULT_SCENARIO};
///
/// let dcdc = Scenario::from_toml_str(DEFAULT_SCENARIO, "dcdc.toml")?;
/// assert_eq!(dcdc.problem.model.n_states(), 2);
/// assert_eq!(dcdc.simulation.steps, 40);
/// let bad = DEFAULT_SCENARIO.replace("horizon = 5", "horizon = 0");
/// let err = Scenario::from_toml_str(&bad, "bad.toml").unwrap_err();
/// assert_eq!(err.to_string(), "controller.horizon: must be at least 1");
/// # Ok::<(), dsmpc::scenario::ScenarioError>(())
/// ```
#[derive(Debug, Clone)]
pub struct Scenario {
    /// Its name.
    pub name: String,
    /// The control problem.
    pub problem: Problem,
    /// The true plant.
    pub plant: Plant,
    /// Simulation settings.
    pub simulation: SimulationSettings,
    /// How D was obtained.
    pub d_source: DeterministicSource,
    /// The controllers a study compares when none is named (`[simulation] controllers`;
    /// default: dsrmpc, rtmpc, smpc, nominal).
    pub controllers: Vec<ControllerKind>,
    /// The names of the states, for the figures (`[model] state_names`; default x1, x2, …).
    pub state_names: Vec<String>,
    /// The names of the outputs, for the figures (`[model] output_names`; default y1, y2, …).
    pub output_names: Vec<String>,
}

/// Names for `count` entries from `key` (`[model] state_names` or `output_names`), checked:
/// one per entry, none empty, none twice, no control characters (they end up in figure text
/// and XML). Without the key: `prefix`1, `prefix`2, ….
fn names(
    key: &str,
    given: Option<&[String]>,
    count: usize,
    what: &str,
    prefix: &str,
) -> Result<Vec<String>, ScenarioError> {
    let Some(given) = given else {
        return Ok((1..=count).map(|i| format!("{prefix}{i}")).collect());
    };
    if given.len() != count {
        return Err(invalid(
            key,
            format!(
                "expected {count} name{} (one per {what}), found {}",
                if count == 1 { "" } else { "s" },
                given.len()
            ),
        ));
    }
    for (i, name) in given.iter().enumerate() {
        if name.trim().is_empty() {
            return Err(invalid(key, format!("name {} is empty", i + 1)));
        }
        if name.chars().any(char::is_control) {
            return Err(invalid(
                key,
                format!("name {} ({name:?}) contains a control character", i + 1),
            ));
        }
        if let Some(j) = given[..i].iter().position(|o| o.trim() == name.trim()) {
            return Err(invalid(
                key,
                format!("names {} and {} are both \"{}\"", j + 1, i + 1, name.trim()),
            ));
        }
    }
    Ok(given.iter().map(|s| s.trim().to_string()).collect())
}

/// A matrix from rows, checking raggedness, finiteness and (when given) the shape.
fn matrix(
    key: &str,
    rows: &Rows,
    shape: Option<(usize, usize)>,
) -> Result<DMatrix<f64>, ScenarioError> {
    let r = rows.len();
    if r == 0 {
        return Err(invalid(key, "must have at least one row"));
    }
    let c = rows[0].len();
    if c == 0 {
        return Err(invalid(
            key,
            "must have at least one column (row 1 is empty)",
        ));
    }
    for (i, row) in rows.iter().enumerate() {
        if row.len() != c {
            return Err(invalid(
                key,
                format!(
                    "ragged rows: row {} has {} entries but row 1 has {c}",
                    i + 1,
                    row.len()
                ),
            ));
        }
        if let Some(j) = row.iter().position(|v| !v.is_finite()) {
            return Err(invalid(
                key,
                format!("entry ({}, {}) is not a finite number", i + 1, j + 1),
            ));
        }
    }
    if let Some((er, ec)) = shape {
        if (r, c) != (er, ec) {
            return Err(invalid(
                key,
                format!("expected a {er}x{ec} matrix, found {r}x{c}"),
            ));
        }
    }
    Ok(DMatrix::from_fn(r, c, |i, j| rows[i][j]))
}

fn vector(key: &str, v: &[f64], len: Option<usize>) -> Result<DVector<f64>, ScenarioError> {
    crate::checks::finite_vector(key, v, len)?;
    Ok(DVector::from_column_slice(v))
}

fn boxset(key: &str, lo: &[f64], hi: &[f64], n: usize) -> Result<BoxSet, ScenarioError> {
    let l = vector(&format!("{key}.lower"), lo, Some(n))?;
    let u = vector(&format!("{key}.upper"), hi, Some(n))?;
    if let Some(i) = (0..n).find(|&i| l[i] > u[i]) {
        return Err(invalid(
            key,
            format!(
                "empty box: lower[{}] = {} > upper[{}] = {}",
                i + 1,
                Num(l[i]),
                i + 1,
                Num(u[i])
            ),
        ));
    }
    BoxSet::new(l, u).map_err(|e| invalid(key, e.to_string()))
}

fn polytope(key: &str, h: &Rows, rhs: &[f64], n: usize) -> Result<DisturbanceSet, ScenarioError> {
    let hm = matrix(&format!("{key}.H"), h, None)?;
    if hm.ncols() != n {
        return Err(invalid(
            &format!("{key}.H"),
            format!("expected {n} columns, found {}", hm.ncols()),
        ));
    }
    let hv = vector(&format!("{key}.h"), rhs, Some(hm.nrows()))?;
    let p = HPolytope::new(hm, hv).map_err(|e| invalid(key, e.to_string()))?;
    DisturbanceSet::polytope(p, key).map_err(|e| keyed(key, e.to_string()))
}

/// An error message of the form `key: reason` from another module, as a scenario error (the
/// key is `fallback` when the message has none).
fn keyed(fallback: &str, message: String) -> ScenarioError {
    match message.split_once(": ") {
        Some((k, r)) if looks_like_key(k) => invalid(k, r),
        _ => invalid(fallback, message),
    }
}

/// Whether `s` is a scenario key or a list of keys (`model.A`, `model.C, model.D`).
fn looks_like_key(s: &str) -> bool {
    !s.is_empty()
        && s.split(", ").all(|k| {
            !k.is_empty()
                && k.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "._[]-".contains(c))
        })
}

fn weight(key: &str, rows: &Rows, n: usize, definite: bool) -> Result<DMatrix<f64>, ScenarioError> {
    let m = matrix(key, rows, Some((n, n)))?;
    crate::checks::weight(key, &m, n, definite)?;
    Ok(m)
}

fn schedule(key: &str, s: &[ScheduleEntry], len: usize) -> Result<(), ScenarioError> {
    for (i, e) in s.iter().enumerate() {
        let k = format!("{key}[{i}].value");
        vector(&k, &e.value, Some(len))?;
        // A setpoint of 1e300 overflowed in the design's offset terms and was blamed on x0
        //: bounded like a constraint's offset.
        if let Some(v) = e
            .value
            .iter()
            .find(|v| v.abs() > crate::checks::MAX_CONSTRAINT_OFFSET)
        {
            return Err(invalid(
                &k,
                format!(
                    "{} is beyond {} in magnitude: no constraint the design can represent admits such a steady state",
                    Num(*v),
                    Num(crate::checks::MAX_CONSTRAINT_OFFSET)
                ),
            ));
        }
    }
    Ok(())
}

/// The memory the trajectories of a study take, in bytes (an estimate over all controllers):
/// per realization and controller, x, y and s_des (n + 2p values) for T + 1 steps, u (m values)
/// and the per-step flags and times for T steps, and the sampled w (n values per step).
pub fn study_bytes(n: usize, m: usize, p: usize, runs: usize, steps: usize) -> u128 {
    let (n, m, p) = (n as u128, m as u128, p as u128);
    let (runs, steps) = (runs as u128, steps as u128);
    let controllers = ControllerKind::EVERY.len() as u128;
    // Saturating: runs and steps may each be near u64::MAX.
    let per_controller = (8 * (n + 2 * p))
        .saturating_mul(steps + 1)
        .saturating_add((8 * m + 17).saturating_mul(steps));
    let per_run = controllers
        .saturating_mul(per_controller)
        .saturating_add((8 * n).saturating_mul(steps));
    runs.saturating_mul(per_run)
}

/// Realizations a Monte Carlo study keeps whole by default (`dsmpc run --keep`); the others
/// only enter the streaming statistics.
pub const DEFAULT_KEPT_REALIZATIONS: usize = 1000;

/// Realizations held in memory at once: those kept whole plus at most one in flight per
/// worker thread (64 bounds the thread count generously).
pub fn stored_realizations(runs: usize, keep: usize) -> usize {
    runs.min(keep.saturating_add(64))
}

/// runs in [1, MAX_RUNS], steps in [1, MAX_STEPS].
fn check_counts(keys: (&str, &str), runs: usize, steps: usize) -> Result<(), ScenarioError> {
    for (key, v, max) in [(keys.0, runs, MAX_RUNS), (keys.1, steps, MAX_STEPS)] {
        if v == 0 {
            return Err(invalid(key, "must be at least 1"));
        }
        if v > max {
            return Err(invalid(key, format!("must be at most {max}, got {v}")));
        }
    }
    Ok(())
}

/// Rejects a study whose stored trajectories would take more than [`MAX_TRAJECTORY_BYTES`]
/// (an allocation that large aborts the process). `keys` names the runs and steps settings
/// (`simulation.runs`, `simulation.steps`, or the command-line overrides), `dims` is (n, m, p).
pub fn check_study_size(
    keys: (&str, &str),
    dims: (usize, usize, usize),
    runs: usize,
    steps: usize,
) -> Result<(), ScenarioError> {
    let (n, m, p) = dims;
    let bytes = study_bytes(n, m, p, runs, steps);
    if bytes <= MAX_TRAJECTORY_BYTES {
        return Ok(());
    }
    // Name steps when one realization alone is too large, runs otherwise.
    let key = if study_bytes(n, m, p, 1, steps) > MAX_TRAJECTORY_BYTES {
        keys.1
    } else {
        keys.0
    };
    Err(invalid(
        key,
        format!(
            "{runs} realizations of {steps} steps would need about {:.1} GiB for the trajectories (at most {} GiB); lower {} or {}",
            bytes as f64 / (1u128 << 30) as f64,
            MAX_TRAJECTORY_BYTES >> 30,
            keys.0,
            keys.1
        ),
    ))
}

/// Line and column (1-based) of a byte offset.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let mut end = offset.min(text.len());
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let before = &text[..end];
    let line = before.matches('\n').count() + 1;
    let col = before
        .rsplit('\n')
        .next()
        .map(|s| s.chars().count())
        .unwrap_or(0)
        + 1;
    (line, col)
}

impl Scenario {
    /// The embedded default scenario (the DC-DC converter of Section 5).
    pub fn default_dcdc() -> Result<Self, ScenarioError> {
        Self::from_toml_str(DEFAULT_SCENARIO, "<embedded dcdc>")
    }

    /// Reads and validates a scenario file.
    ///
    /// Only a regular file of at most [`MAX_SCENARIO_BYTES`] is read (a device such as
    /// `/dev/zero` or a FIFO without writer would otherwise fill the memory or block).
    pub fn from_file(path: &Path) -> Result<Self, ScenarioError> {
        let text = Self::read_text(path)?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// A model scenario for `dsmpc identify`: as [`Scenario::from_toml_str`],
    /// but the `[uncertainty]` tables may be missing — identification produces them. Only
    /// the model, the constraints and the scenario's name are then meaningful: a placeholder
    /// D = W = [−1, 1]^n (a uniform W) is appended for loading, after the text so that every
    /// line number in a message is the file's own.
    pub fn from_model_toml_str(text: &str, source_name: &str) -> Result<Self, ScenarioError> {
        let n = match text.parse::<toml_edit::DocumentMut>() {
            Ok(doc) if doc.get("uncertainty").is_none() => doc
                .get("model")
                .and_then(|m| m.get("A"))
                .and_then(|a| a.as_array())
                .map(|a| a.len()),
            _ => None,
        };
        match n {
            // The placeholder is a few bytes per state; a text of absurd size is refused by the loader.
            Some(n) if n > 0 && n <= 10_000 => {
                let ones = vec!["1.0"; n].join(", ");
                let minus = vec!["-1.0"; n].join(", ");
                let mut t = text.to_string();
                if !t.ends_with('\n') {
                    t.push('\n');
                }
                t.push_str(&format!(
                    "\n[uncertainty.deterministic]\nlower = [{minus}]\nupper = [{ones}]\n\n[uncertainty.stochastic]\ndistribution = \"uniform\"\nlower = [{minus}]\nupper = [{ones}]\n"
                ));
                Self::from_toml_str(&t, source_name)
            }
            _ => Self::from_toml_str(text, source_name),
        }
    }

    /// The text of a scenario file, read as [`Scenario::from_file`] reads it: a regular file
    /// of at most [`MAX_SCENARIO_BYTES`] bytes of UTF-8.
    pub fn read_text(path: &Path) -> Result<String, ScenarioError> {
        use crate::checks::ReadFailure;
        crate::checks::read_bounded_text(path, MAX_SCENARIO_BYTES).map_err(|f| ScenarioError::Io {
            path: path.display().to_string(),
            reason: match f {
                ReadFailure::Io(e) => e,
                ReadFailure::NotRegular { .. } => {
                    "not a regular file (a scenario is a TOML file)".into()
                }
                ReadFailure::TooLarge(Some(len)) => {
                    format!("{len} bytes; a scenario file may have at most {MAX_SCENARIO_BYTES}")
                }
                ReadFailure::TooLarge(None) => format!(
                    "more than {MAX_SCENARIO_BYTES} bytes; a scenario file may have at most that"
                ),
                ReadFailure::NotUtf8 { byte, .. } => format!("not UTF-8 text (byte {byte})"),
            },
        })
    }

    /// Parses and validates scenario text; `source_name` appears in parse errors.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self, ScenarioError> {
        let raw: RawScenario = toml::from_str(text).map_err(|e| {
            let (line, column) = e.span().map(|s| line_col(text, s.start)).unwrap_or((0, 0));
            let message = plain_types(&shorten_numbers(
                &e.message().trim_end().replace('\n', "; "),
            ));
            // A missing key is reported at the table that lacks it (the top-level table when
            // no key or value has that span), an unknown key of an inline table at the table:
            // name the key itself.
            let field = ["missing field `", "unknown field `"]
                .iter()
                .find_map(|pre| {
                    message
                        .strip_prefix(pre)
                        .and_then(|r| r.split_once('`'))
                        .map(|(f, _)| f.to_string())
                });
            let missing = message.starts_with("missing field `");
            let mut key = e.span().and_then(|s| {
                raw::key_at(text, s.clone(), missing).or_else(|| {
                    // Text that is not TOML at all (no tree to search): read the line.
                    (!missing && toml::from_str::<toml::Value>(text).is_err())
                        .then(|| raw::key_by_line(text, s.start))
                        .flatten()
                })
            });
            if let Some(field) = field {
                key = Some(match key {
                    Some(k) if k == field || k.ends_with(&format!(".{field}")) => k,
                    Some(table) => format!("{table}.{field}"),
                    None => field,
                });
            }
            ScenarioError::Parse {
                source_name: source_name.to_string(),
                line,
                column,
                key,
                message,
            }
        })?;
        Self::from_raw(raw)
    }

    /// The scenario with a front end's overrides of its study settings applied
    /// (`dsmpc run --runs/--steps/--seed`, Python `run_study(runs=, steps=, seed=)`) and
    /// checked: runs and steps at least 1 and at most their bounds, and a study whose
    /// trajectories, with `keep` realizations kept whole, fit in memory. An error names a
    /// setting by `name(field)` when the front end gave it (and always for
    /// [`StudyField::Keep`]), else by its scenario key (`simulation.runs`): each front end
    /// says it in its own words (`--runs`, `runs`), and none repeats the rule.
    pub fn with_overrides(
        &self,
        overrides: &StudyOverrides,
        keep: usize,
        name: &dyn Fn(StudyField) -> &'static str,
    ) -> Result<Scenario, ScenarioError> {
        let mut sc = self.clone();
        if let Some(r) = overrides.runs {
            sc.simulation.runs = r;
        }
        if let Some(t) = overrides.steps {
            sc.simulation.steps = t;
        }
        if let Some(s) = overrides.seed {
            sc.simulation.seed = s;
        }
        let key = |field, given: bool, scenario_key| {
            if given {
                name(field)
            } else {
                scenario_key
            }
        };
        sc.check_simulation(
            (
                key(
                    StudyField::Runs,
                    overrides.runs.is_some(),
                    "simulation.runs",
                ),
                key(
                    StudyField::Steps,
                    overrides.steps.is_some(),
                    "simulation.steps",
                ),
                name(StudyField::Keep),
            ),
            keep,
        )?;
        Ok(sc)
    }

    /// Checks `simulation.runs` and `simulation.steps` after they were overridden (e.g. by
    /// `--runs`, `--steps`): both at least 1 and a study whose trajectories fit in memory.
    /// `keys` names the three settings (runs, steps, kept realizations) in errors, as the
    /// caller's user knows them (`--runs` on the command line, `runs` in Python).
    fn check_simulation(&self, keys: (&str, &str, &str), keep: usize) -> Result<(), ScenarioError> {
        let sim = &self.simulation;
        check_counts((keys.0, keys.1), sim.runs, sim.steps)?;
        let model = &self.problem.model;
        let dims = (model.n_states(), model.n_inputs(), model.n_outputs());
        let stored = stored_realizations(sim.runs, keep);
        let too_big = |r| study_bytes(dims.0, dims.1, dims.2, r, sim.steps) > MAX_TRAJECTORY_BYTES;
        if too_big(stored) && !too_big(1) {
            // Only the realizations kept whole take this memory (the statistics of every
            // realization do not), so the number kept is what to lower.
            return Err(invalid(
                keys.2,
                format!(
                    "keeping {} of the {} realizations whole ({} steps each) would need about {:.1} GiB (at most {} GiB); lower {} (the statistics cover all realizations regardless) or {}",
                    keep.min(sim.runs),
                    sim.runs,
                    sim.steps,
                    study_bytes(dims.0, dims.1, dims.2, stored, sim.steps) as f64
                        / (1u128 << 30) as f64,
                    MAX_TRAJECTORY_BYTES >> 30,
                    keys.2,
                    keys.1
                ),
            ));
        }
        check_study_size((keys.0, keys.1), dims, stored, sim.steps)
    }

    /// Validates a parsed scenario.
    pub fn from_raw(raw: RawScenario) -> Result<Self, ScenarioError> {
        let (model, a, b) = build::model(&raw.model)?;
        let (n, m, p) = (model.n_states(), model.n_inputs(), model.n_outputs());
        let state_names = names(
            "model.state_names",
            raw.model.state_names.as_deref(),
            n,
            "state",
            "x",
        )?;
        let output_names = names(
            "model.output_names",
            raw.model.output_names.as_deref(),
            p,
            "output (row of C)",
            "y",
        )?;

        let plant = build::plant(raw.plant.as_ref(), &a, &b, n, m)?;
        let (d_set, d_source) = build::deterministic(raw.uncertainty.deterministic.as_ref(), n, m)?;
        let w = stochastic("uncertainty.stochastic", &raw.uncertainty.stochastic, n)?;
        let constraints = build::constraints(&raw.constraints, n, m, &d_source)?;
        let controller = build::controller(&raw.controller, n, m)?;
        let problem = Problem::new(model, d_set, w, constraints, controller)?;

        // Simulation.
        let rsim = &raw.simulation;
        let x0 = build::x0(&rsim.x0, &d_source, n)?;
        check_counts(
            ("simulation.runs", "simulation.steps"),
            rsim.runs,
            rsim.steps,
        )?;
        check_study_size(
            ("simulation.runs", "simulation.steps"),
            (n, m, p),
            stored_realizations(rsim.runs, DEFAULT_KEPT_REALIZATIONS),
            rsim.steps,
        )?;
        schedule("simulation.reference", &rsim.reference, p)?;
        let controllers = build::controllers(rsim.controllers.as_deref())?;
        build::check_name(&raw.name)?;
        Ok(Self {
            name: raw.name,
            state_names,
            output_names,
            problem,
            plant,
            simulation: SimulationSettings {
                x0,
                steps: rsim.steps,
                runs: rsim.runs,
                seed: rsim.seed,
                reference: rsim.reference.clone(),
            },
            d_source,
            controllers,
        })
    }
}
