//! The TOML layout of a scenario file (see `docs/scenario.md`); unknown keys are errors.

use std::ops::Range;

use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::Deserialize;

use crate::design::{Feedback, FeedbackName, OffsetCorrection};
use crate::estimator::EstimatorSettings;
use crate::plant::ScheduleEntry;
use crate::terminal::TerminalSettings;
use crate::tightening::TighteningSettings;

/// Matrix as an array of rows.
pub type Rows = Vec<Vec<f64>>;

/// The whole file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawScenario {
    /// Scenario name.
    pub name: String,
    /// The controller's model.
    pub model: RawModel,
    /// The true plant (defaults to the model with no persistent disturbance).
    pub plant: Option<RawPlant>,
    /// D and W.
    pub uncertainty: RawUncertainty,
    /// Constraints.
    pub constraints: RawConstraints,
    /// Controller settings.
    pub controller: RawController,
    /// Simulation settings.
    pub simulation: RawSimulation,
}

/// `[model]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct RawModel {
    /// A.
    pub A: Rows,
    /// B.
    pub B: Rows,
    /// C.
    pub C: Rows,
    /// D (defaults to zero).
    pub D: Option<Rows>,
    /// Names of the states for the figures (default x1, x2, …).
    pub state_names: Option<Vec<String>>,
    /// Names of the outputs for the figures (default y1, y2, …).
    pub output_names: Option<Vec<String>>,
}

/// `[plant]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct RawPlant {
    /// A_p (defaults to the model's A).
    pub A: Option<Rows>,
    /// B_p (defaults to the model's B).
    pub B: Option<Rows>,
    /// Persistent disturbance schedule.
    #[serde(default)]
    pub persistent: Vec<ScheduleEntry>,
    /// The plant's own process noise, with the keys of `[uncertainty.stochastic]` (default:
    /// the model's W and distribution). What the simulator draws; the controllers never see it.
    pub noise: Option<RawStochastic>,
}

/// `[uncertainty]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawUncertainty {
    /// D (omitted: D = {0}).
    pub deterministic: Option<RawDeterministic>,
    /// W and its distribution.
    pub stochastic: RawStochastic,
}

/// `[uncertainty.deterministic]`: exactly one of a box, a polytope or `from_mismatch`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct RawDeterministic {
    /// Box lower bound.
    pub lower: Option<Vec<f64>>,
    /// Box upper bound.
    pub upper: Option<Vec<f64>>,
    /// Polytope H.
    pub H: Option<Rows>,
    /// Polytope h.
    pub h: Option<Vec<f64>>,
    /// Derived from a mismatch bound.
    pub from_mismatch: Option<RawMismatch>,
}

/// `from_mismatch = { ... }`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct RawMismatch {
    /// ΔA.
    pub delta_A: Rows,
    /// ΔB.
    pub delta_B: Rows,
    /// Entrywise half-widths of intervals around ΔA (default 0).
    pub delta_A_radius: Option<Rows>,
    /// Entrywise half-widths of intervals around ΔB (default 0).
    pub delta_B_radius: Option<Rows>,
    /// Lower bound of the persistent disturbance p.
    pub persistent_lower: Vec<f64>,
    /// Upper bound of p.
    pub persistent_upper: Vec<f64>,
    /// Operating region of the states, lower.
    pub state_lower: Vec<f64>,
    /// Operating region of the states, upper.
    pub state_upper: Vec<f64>,
    /// Operating region of the inputs, lower.
    pub input_lower: Vec<f64>,
    /// Operating region of the inputs, upper.
    pub input_upper: Vec<f64>,
}

/// `[uncertainty.stochastic]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct RawStochastic {
    /// `truncated_gaussian`, `uniform`, `empirical`, `beta` or `mixture`.
    pub distribution: String,
    /// Beta: first shape parameter per state.
    pub a: Option<Vec<f64>>,
    /// Beta: second shape parameter per state.
    pub b: Option<Vec<f64>>,
    /// Mixture: the components.
    pub components: Option<Vec<RawComponent>>,
    /// The samples of the empirical distribution, one per row.
    pub samples: Option<Rows>,
    /// `distribution` (default) or `blocks`: where the tubes come from.
    pub tightening: Option<String>,
    /// A bound ε_W on P[w ∉ W] (W from data, e.g. the scenario bound `dsmpc identify`
    /// writes), in [0, 1): the robust promises then hold with probability ≥ 1 − T·ε_W per run.
    pub outside_probability: Option<f64>,
    /// Gaussian covariance (before truncation).
    pub covariance: Option<Rows>,
    /// Box lower bound of W.
    pub lower: Option<Vec<f64>>,
    /// Box upper bound of W.
    pub upper: Option<Vec<f64>>,
    /// Polytope H of W.
    pub H: Option<Rows>,
    /// Polytope h of W.
    pub h: Option<Vec<f64>>,
}

/// One component of `distribution = "mixture"`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawComponent {
    /// Its probability.
    pub weight: f64,
    /// `uniform`, `beta` or `truncated_gaussian` (independent coordinates).
    pub distribution: String,
    /// Its box, lower (default: W's bounding box).
    pub lower: Option<Vec<f64>>,
    /// Its box, upper.
    pub upper: Option<Vec<f64>>,
    /// Beta: first shape parameter per state.
    pub a: Option<Vec<f64>>,
    /// Beta: second shape parameter per state.
    pub b: Option<Vec<f64>>,
    /// Truncated Gaussian: the mean before truncation (default 0).
    pub mean: Option<Vec<f64>>,
    /// Truncated Gaussian: the variance of each coordinate before truncation.
    pub variance: Option<Vec<f64>>,
}

/// `[constraints]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawConstraints {
    /// Chance constraints on the state.
    #[serde(default)]
    pub state: Vec<RawStateConstraint>,
    /// Hard input constraints.
    pub input: RawInputConstraints,
}

/// `[[constraints.state]]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawStateConstraint {
    /// h_j.
    pub h: Vec<f64>,
    /// f_j.
    pub f: f64,
    /// ε_j.
    pub epsilon: f64,
}

/// `[constraints.input]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct RawInputConstraints {
    /// G.
    pub G: Rows,
    /// g.
    pub g: Vec<f64>,
    /// ε_u of (15).
    pub epsilon: f64,
}

fn default_feedback() -> Feedback {
    Feedback::Named(FeedbackName::Lqr)
}

/// What `controller.feedback` accepts, in error messages.
const FEEDBACK_EXPECTED: &str =
    "\"lqr\", \"min_tightening\" or a gain matrix K (m x n, as an array of rows)";

/// `controller.feedback`: `"lqr"` or an array of rows, with a message that says so (the derived
/// untagged enum only says "data did not match any variant").
fn deserialize_feedback<'de, D: Deserializer<'de>>(d: D) -> Result<Feedback, D::Error> {
    struct FeedbackVisitor;
    impl<'de> Visitor<'de> for FeedbackVisitor {
        type Value = Feedback;
        fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str(FEEDBACK_EXPECTED)
        }
        fn visit_str<E: de::Error>(self, s: &str) -> Result<Feedback, E> {
            match s {
                "lqr" => Ok(Feedback::Named(FeedbackName::Lqr)),
                "min_tightening" => Ok(Feedback::Named(FeedbackName::MinTightening)),
                other => Err(E::custom(format!(
                    "unknown feedback \"{other}\"; expected {FEEDBACK_EXPECTED}"
                ))),
            }
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Feedback, A::Error> {
            let mut rows = Vec::new();
            while let Some(row) = seq.next_element::<Vec<f64>>()? {
                rows.push(row);
            }
            Ok(Feedback::Matrix(rows))
        }
    }
    d.deserialize_any(FeedbackVisitor)
}

/// `[controller]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct RawController {
    /// N.
    pub horizon: usize,
    /// Q.
    pub Q: Rows,
    /// R.
    pub R: Rows,
    /// T of (16) (defaults to 100 P).
    pub T: Option<Rows>,
    /// `"lqr"` or a matrix K.
    #[serde(
        default = "default_feedback",
        deserialize_with = "deserialize_feedback"
    )]
    pub feedback: Feedback,
    /// The estimator.
    #[serde(default)]
    pub estimator: EstimatorSettings,
    /// The gain in (20).
    #[serde(default)]
    pub offset_correction: OffsetCorrection,
    /// Tightening settings.
    #[serde(default)]
    pub tightening: TighteningSettings,
    /// Terminal set settings.
    #[serde(default)]
    pub terminal: TerminalSettings,
    /// ε of the RPI outer approximation (Raković et al. 2005) for robust tube MPC, a length in
    /// the states' units (E ⊆ F_∞ ⊕ B_∞(ε)).
    pub rpi_epsilon: Option<f64>,
    /// The same ε, unitless (E ⊆ (1 + ε) F_∞); the default reading (1e-4).
    pub rpi_relative_epsilon: Option<f64>,
    /// The cap on s of the RPI approximation.
    pub rpi_max_s: Option<usize>,
    /// How E enters robust tube MPC's OCP (`auto`, `halfspaces`, `generators`).
    pub rpi_representation: Option<crate::tightening::RpiRepresentation>,
    /// `[controller.rtmpc]`: settings of robust tube MPC alone.
    pub rtmpc: Option<RawTubeController>,
    /// `[controller.dsrmpc]`: settings of DS-RMPC alone.
    pub dsrmpc: Option<RawDsrmpc>,
}

/// `[controller.dsrmpc]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawDsrmpc {
    /// `"plain"` (Proposition 2) or `"recursive"` (Section 4.5).
    #[serde(default)]
    pub tightening: Option<RawRecursion>,
    /// The first-step constraint certified by a second plan.
    #[serde(default)]
    pub first_step_constraint: Option<bool>,
}

/// The values of `[controller.dsrmpc] tightening`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RawRecursion {
    /// The tubes of Proposition 2.
    Plain,
    /// The recursive tubes of Section 4.5.
    Recursive,
}

/// `[controller.rtmpc]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTubeController {
    /// Its own gain: `"lqr"`, `"min_tightening"` or a matrix K.
    #[serde(deserialize_with = "deserialize_feedback")]
    pub feedback: Feedback,
}

/// `[simulation]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSimulation {
    /// x_0.
    pub x0: Vec<f64>,
    /// Steps per realization.
    pub steps: usize,
    /// Realizations.
    pub runs: usize,
    /// Seed.
    #[serde(default)]
    pub seed: u64,
    /// Desired setpoint schedule.
    #[serde(default)]
    pub reference: Vec<ScheduleEntry>,
    /// The controllers `dsmpc run` compares when none is named on the command line.
    #[serde(default)]
    pub controllers: Option<Vec<String>>,
}

// ---------------------------------------------------------------------------------------------
// Key paths of parse errors.
//
// The TOML parser reports where an error is (a byte span) but not which key it belongs to. To
// name the key, the text is parsed a second time by toml_edit (the parser `toml` itself uses),
// whose document keeps the span of every key and value it read (none for what it implied, such
// as the table `uncertainty` of `[uncertainty.stochastic]`), and the innermost key or value
// around the error is looked up.

/// One key or array element of the document: its path, depth and spans.
struct Entry {
    path: String,
    depth: usize,
    key: Option<Range<usize>>,
    value: Option<Range<usize>>,
}

/// Appends the entries below `item` (at `path`, `depth`) in document order, each before its
/// own entries.
fn flatten(item: &toml_edit::Item, path: &str, depth: usize, out: &mut Vec<Entry>) {
    use toml_edit::Item;
    match item {
        Item::Table(t) => {
            for (k, child) in t.iter() {
                let key = t.key(k).and_then(toml_edit::Key::span);
                push(out, child_path(path, k), depth, key, child.span());
                flatten(child, &child_path(path, k), depth + 1, out);
            }
        }
        Item::ArrayOfTables(a) => {
            for (i, t) in a.iter().enumerate() {
                let p = format!("{path}[{i}]");
                push(out, p.clone(), depth, None, t.span());
                for (k, child) in t.iter() {
                    let key = t.key(k).and_then(toml_edit::Key::span);
                    push(out, child_path(&p, k), depth + 1, key, child.span());
                    flatten(child, &child_path(&p, k), depth + 2, out);
                }
            }
        }
        Item::Value(v) => flatten_value(v, path, depth, out),
        Item::None => {}
    }
}

/// [`flatten`] below a value: the elements of an array, the entries of an inline table.
fn flatten_value(v: &toml_edit::Value, path: &str, depth: usize, out: &mut Vec<Entry>) {
    use toml_edit::Value;
    match v {
        Value::Array(a) => {
            for (i, e) in a.iter().enumerate() {
                let p = format!("{path}[{i}]");
                push(out, p.clone(), depth, None, e.span());
                flatten_value(e, &p, depth + 1, out);
            }
        }
        Value::InlineTable(t) => {
            for (k, e) in t.iter() {
                let key = t.key(k).and_then(toml_edit::Key::span);
                push(out, child_path(path, k), depth, key, e.span());
                flatten_value(e, &child_path(path, k), depth + 1, out);
            }
        }
        _ => {}
    }
}

/// The path of key `k` in the table at `path`.
fn child_path(path: &str, k: &str) -> String {
    if path.is_empty() {
        k.to_string()
    } else {
        format!("{path}.{k}")
    }
}

/// Appends an entry one level below `depth`.
fn push(
    out: &mut Vec<Entry>,
    path: String,
    depth: usize,
    key: Option<Range<usize>>,
    value: Option<Range<usize>>,
) {
    out.push(Entry {
        path,
        depth: depth + 1,
        key,
        value,
    });
}

/// The key an error at byte span `span` of `text` is about, as a dotted path with 0-based
/// array indices (`controller.estimator.kind`, `constraints.state[1].epsilon`, `model.A[0][1]`):
/// the value whose span is exactly `span`, else (unless `exact`) the innermost key whose name
/// contains the start of `span`, else the innermost value that does. `None` when the text is
/// not TOML or nothing matches (an error about the top-level table).
pub(super) fn key_at(text: &str, span: Range<usize>, exact: bool) -> Option<String> {
    let doc = toml_edit::ImDocument::parse(text).ok()?;
    let mut entries = Vec::new();
    flatten(doc.as_item(), "", 0, &mut entries);
    let contains = |r: &Option<Range<usize>>| {
        r.as_ref()
            .map(|r| r.start <= span.start && span.start < r.end)
            .unwrap_or(false)
    };
    // Deepest first, then narrowest.
    let deepest = |it: &mut dyn Iterator<Item = &Entry>, len: &dyn Fn(&Entry) -> usize| {
        it.max_by(|a, b| a.depth.cmp(&b.depth).then(len(b).cmp(&len(a))))
            .map(|e| e.path.clone())
    };
    let vlen = |e: &Entry| e.value.as_ref().map_or(usize::MAX, |r| r.len());
    let klen = |e: &Entry| e.key.as_ref().map_or(usize::MAX, |r| r.len());
    if let Some(p) = deepest(
        &mut entries.iter().filter(|e| e.value.as_ref() == Some(&span)),
        &vlen,
    ) {
        return Some(p);
    }
    if exact {
        // A table defined only through a dotted header (`[[constraints.state]]` defines
        // `constraints`) has the header's key as its span.
        return deepest(
            &mut entries.iter().filter(|e| e.key.as_ref() == Some(&span)),
            &klen,
        );
    }
    deepest(&mut entries.iter().filter(|e| contains(&e.key)), &klen)
        .or_else(|| deepest(&mut entries.iter().filter(|e| contains(&e.value)), &vlen))
}

/// Characters no key read by [`key_by_line`] contains: a path with one of them ran into an
/// inline table, an array or a comment.
const NOT_IN_KEY: [char; 3] = ['{', '[', '#'];

/// The key of `key = value` on the line of byte `offset`, under the nearest table header above
/// it (`[a.b]` → `a.b.key`, the i-th `[[a.b]]` → `a.b[i].key`), read from the text alone: for
/// errors where the text does not parse as TOML at all (an integer beyond i64), so that
/// [`key_at`] has no tree to search.
pub(super) fn key_by_line(text: &str, offset: usize) -> Option<String> {
    let offset = offset.min(text.len());
    let line_start = text[..offset].rfind('\n').map_or(0, |i| i + 1);
    let line_end = text[offset..].find('\n').map_or(text.len(), |i| offset + i);
    let line = &text[line_start..line_end];
    let stack = key_path(line, offset - line_start)?;
    let key = stack.join(".");
    if stack.iter().any(|k| k.is_empty()) || key.contains(NOT_IN_KEY) {
        return None;
    }
    let table = table_above(&text[..line_start]);
    Some(if table.is_empty() {
        key.to_string()
    } else {
        format!("{table}.{key}")
    })
}

/// The key path of `line` up to byte `upto` of it; `None` when the line has no `=`.
fn key_path(line: &str, upto: usize) -> Option<Vec<String>> {
    // The key path up to the offset, through inline tables: in `tightening = { seed = 1e99 }`
    // an error at the number is about `tightening.seed`, not `tightening`.
    let mut stack: Vec<String> = Vec::new();
    let mut current = String::new();
    let mut last_key: Option<String> = None;
    for c in line[..upto].chars() {
        match c {
            '=' => {
                last_key = Some(current.trim().trim_matches('"').to_string());
                current.clear();
            }
            '{' => {
                if let Some(k) = last_key.take() {
                    stack.push(k);
                }
                current.clear();
            }
            '}' => {
                stack.pop();
                last_key = None;
                current.clear();
            }
            ',' if !stack.is_empty() => {
                last_key = None;
                current.clear();
            }
            _ => current.push(c),
        }
    }
    if let Some(k) = last_key {
        stack.push(k);
    }
    if stack.is_empty() {
        // The offset is before the first `=`: the line's own key.
        let (k, _) = line.split_once('=')?;
        stack.push(k.trim().trim_matches('"').to_string());
    }
    Some(stack)
}

/// The table the nearest header of `above` opens, `a.b[i]` for the i-th `[[a.b]]`; empty
/// before the first header.
fn table_above(above: &str) -> String {
    let mut table = String::new();
    let mut seen: std::collections::HashMap<String, usize> = std::collections::HashMap::new();
    for l in above.lines() {
        let t = l.trim();
        if let Some(name) = t
            .strip_prefix("[[")
            .and_then(|r| r.split_once("]]"))
            .map(|(n, _)| n.trim())
        {
            let c = seen.entry(name.to_string()).or_insert(0);
            table = format!("{name}[{c}]");
            *c += 1;
        } else if let Some(name) = t
            .strip_prefix('[')
            .and_then(|r| r.split_once(']'))
            .map(|(n, _)| n.trim())
        {
            table = name.to_string();
        }
    }
    table
}

#[cfg(test)]
mod tests {
    use super::key_at;

    #[test]
    fn key_by_line_reads_tables_and_arrays_of_tables() {
        let text = "name = \"x\"\n[simulation]\nruns = 99999999999999999999\n[[constraints.state]]\nf = 1\n[[constraints.state]]\nf = 1e999x\n";
        let at = |needle: &str| super::key_by_line(text, text.find(needle).unwrap());
        assert_eq!(at("9999").as_deref(), Some("simulation.runs"));
        assert_eq!(at("1e999x").as_deref(), Some("constraints.state[1].f"));
        assert_eq!(at("\"x\"").as_deref(), Some("name"));
        // Regression: through inline tables, to the key of the value.
        let text = "[controller]\ntightening = { beta = 0.1, seed = 18446744073709551615 }\nx = { a = { b = 1 }, c = 99999999999999999999 }\n";
        let at = |needle: &str| super::key_by_line(text, text.find(needle).unwrap());
        assert_eq!(at("1844").as_deref(), Some("controller.tightening.seed"));
        assert_eq!(at("9999").as_deref(), Some("controller.x.c"));
        assert_eq!(at("tightening").as_deref(), Some("controller.tightening"));
    }

    fn at(text: &str, needle: &str, exact: bool) -> Option<String> {
        let start = text.find(needle).expect("needle");
        key_at(text, start..start + needle.len(), exact)
    }

    #[test]
    fn names_nested_keys() {
        let text = "name = \"x\"\n[model]\nA = [[1.0, 2.0], [3.0, \
            \"q\"]]\n\n[uncertainty.stochastic]\ndistribution = \"u\"\n\n[[constraints.state]]\nh = \
            [1.0]\n\n[[constraints.state]]\nepsilon = 7\n\n[controller]\nestimator = { kind = \"k\" }\n";
        assert_eq!(at(text, "\"q\"", false).as_deref(), Some("model.A[1][1]"));
        assert_eq!(
            at(text, "\"u\"", false).as_deref(),
            Some("uncertainty.stochastic.distribution")
        );
        assert_eq!(
            at(text, "7", false).as_deref(),
            Some("constraints.state[1].epsilon")
        );
        assert_eq!(
            at(text, "\"k\"", false).as_deref(),
            Some("controller.estimator.kind")
        );
        assert_eq!(
            at(text, "distribution", false).as_deref(),
            Some("uncertainty.stochastic.distribution")
        );
        assert_eq!(
            at(text, "{ kind = \"k\" }", true).as_deref(),
            Some("controller.estimator")
        );
        assert_eq!(key_at(text, 0..0, true), None);
        assert_eq!(key_at("a = = 1", 4..5, false), None);
    }
}
