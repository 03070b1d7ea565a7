//! SVG figures of a Monte Carlo study of MPC controllers.
//!
//! Three figures are drawn with `plotters`' SVG backend, which writes `<text>` elements, so no font
//! is needed when the figures are made; the viewer renders the text with its own `sans-serif`.
//!
//! * [`write_fig1`]: the state trajectories of every realization and their mean, one row per
//!   controller and one column per state (x1, x2), with the state constraints;
//! * [`write_violation`]: the per-step rate of realizations violating a state constraint, against
//!   the allowed probability ε;
//! * [`write_phase`]: the mean trajectories in the (x1, x2) plane with the state constraints, the
//!   tightened constraints, the tubes and the terminal sets.
//!
//! Every controller keeps its colour (and marker) in all figures: the names `dsrmpc`, `rtmpc`,
//! `smpc` and `nominal` have fixed colours, other names take the next free colour. Red is kept for
//! the state constraints and ε.
//!
//! The functions check their data and return [`PlotError::Invalid`] for empty or inconsistent
//! data; they never panic. Values that are not finite (NaN, ±∞) in trajectories are left out (a
//! line is broken there).

use std::path::{Path, PathBuf};

use plotters::prelude::*;
use serde::{Deserialize, Serialize};

/// The font family written into the SVG (resolved by the viewer).
const FONT: &str = "sans-serif";
/// At most this many realizations are drawn per panel of [`write_fig1`].
const MAX_RUNS_SHOWN: usize = 200;
/// Largest magnitude of a plotted value; larger values are reported as invalid data.
const MAX_ABS: f64 = 1e12;
/// The colour of state constraints and of ε.
const CONSTRAINT_RED: RGBColor = RGBColor(200, 30, 30);
/// The colour of the persistent-disturbance marker.
const MARKER_GREY: RGBColor = RGBColor(110, 110, 110);
/// The colour of the grid lines.
const GRID_GREY: RGBColor = RGBColor(228, 228, 228);
/// The text of the invisible sentinels that [`group_opacity`] turns into `<g opacity>` groups.
const GROUP_SENTINEL: &str = "plots-opacity-group";

/// An error while drawing or writing a figure.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// Drawing or writing the figure failed (the message of `plotters` or of the file system).
    #[error("plotting failed: {0}")]
    Plot(String),
    /// The data cannot be plotted: empty, inconsistent lengths, or invalid values.
    #[error("invalid plot data: {0}")]
    Invalid(String),
}

/// One controller's trajectories and statistics.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ControllerSeries {
    /// Short name, e.g. "dsrmpc", "rtmpc", "smpc", "nominal"; it chooses the colour.
    pub name: String,
    /// Legend text, e.g. "DS-RMPC (proposed)".
    pub label: String,
    /// The realizations drawn as thin lines, per realization, per state i, the values at steps
    /// k = 0..=T: `runs[r][i][k]` (at most 200, evenly spread over the kept ones; may be empty:
    /// the figures are drawn from the statistics alone then).
    pub runs: Vec<Vec<Vec<f64>>>,
    /// The global realization id of each entry of `runs` (empty when unknown).
    pub run_ids: Vec<usize>,
    /// How many realizations were kept whole before thinning to `runs` (at least `runs.len()`).
    pub kept_runs: usize,
    /// Mean state per state i per step: `mean[i][k]`.
    pub mean: Vec<Vec<f64>>,
    /// Mean nominal (planned) state z_k per state i per step: `nominal_mean[i][k]`; empty when
    /// unavailable, NaN at a step without an optimal plan (and at k = T, which has no plan).
    /// Robust tube MPC's tube z_k ⊕ E is drawn around it, never around `mean`.
    pub nominal_mean: Vec<Vec<f64>>,
    /// Mean output per output j per step: `mean_output[j][k]` (empty when unavailable).
    pub mean_output: Vec<Vec<f64>>,
    /// Per output j: the mean of y − setpoint over the last steps (empty when unavailable).
    pub mean_output_offset: Vec<f64>,
    /// Fraction of realizations violating any state constraint, per step k = 0..=T.
    pub violation_rate_any: Vec<f64>,
}

/// A half-plane constraint h'x <= f of the state (h has one entry per state).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Halfplane {
    /// The normal h, one entry per state.
    pub h: Vec<f64>,
    /// The bound f.
    pub f: f64,
}

/// An output y_j and its setpoint, for the panels of Fig. 1.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct OutputInfo {
    /// Its name, e.g. "y1" or "output voltage".
    pub name: String,
    /// The state it equals (`C` row j is the unit vector e_i and `D` row j is zero), if any: the
    /// panels of that state show the setpoint and the mean-output offset.
    pub state: Option<usize>,
    /// The desired setpoint per step k = 0..=T.
    pub setpoint: Vec<f64>,
}

/// Everything the three figures show.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FigureData {
    /// Scenario name, used in figure titles.
    pub title: String,
    /// The controllers, in legend order.
    pub controllers: Vec<ControllerSeries>,
    /// The state constraints, e.g. x1 <= 2, x2 <= 3.
    pub state_constraints: Vec<Halfplane>,
    /// Allowed violation probability (line in violation plot).
    pub epsilon: f64,
    /// Optional binomial 3-sigma band above epsilon for the number of runs: epsilon + 3 sqrt(eps(1-eps)/runs)
    pub epsilon_band: Option<f64>,
    /// Step at which a persistent disturbance starts (vertical dashed marker), if any.
    pub disturbance_step: Option<usize>,
    /// For the phase plane (states 1 and 2 only): per controller (same order as `controllers`)
    /// optional extras. Empty means no extras for any controller.
    pub phase: Vec<PhaseExtras>,
    /// The names of the states (axis labels); empty: x1, x2, ...
    pub state_names: Vec<String>,
    /// The outputs with their setpoints; empty: no setpoint is drawn.
    pub outputs: Vec<OutputInfo>,
    /// The number N of realizations of the study (the means are over all of them); 0 when
    /// unknown.
    pub total_runs: usize,
}

/// Per-controller extras of the phase-plane figure.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PhaseExtras {
    /// Tightened constraints drawn dashed in the controller's colour: (label, halfplanes), e.g.
    /// ("X ⊖ E", ...). For the probabilistic tubes these are the asymptotic bounds f − η̄.
    pub tightened: Vec<(String, Vec<Halfplane>)>,
    /// The i-dependent tightening of the plan along the horizon: per prediction step i the
    /// half-planes h'z_i ≤ f − η_i (thin lines); empty when the tightening does not depend on i.
    pub tightened_steps: Vec<Vec<Halfplane>>,
    /// A tube cross-section polygon (vertices in order, 2-D), e.g. the RPI set E, drawn
    /// translated to every point of the controller's `nominal_mean` (nowhere when that is
    /// empty). Empty = none.
    pub tube: Vec<[f64; 2]>,
    /// Projection of the terminal set onto the (x1, x2) plane as a polygon (vertices in order). Empty = none.
    pub terminal: Vec<[f64; 2]>,
}

// ---------------------------------------------------------------------------------------------
// Validation

/// The sizes of one controller's data.
#[derive(Debug, Clone, Copy)]
pub(super) struct Dims {
    pub(super) n_states: usize,
}

/// Names a controller in error messages.
pub(super) fn who(idx: usize, c: &ControllerSeries) -> String {
    format!("controller {idx} ('{}')", c.name)
}

/// Checks what all figures need: at least one controller, consistent lengths, finite
/// constraints with one entry per state.
pub(super) fn validate(data: &FigureData) -> Result<Vec<Dims>, PlotError> {
    if data.controllers.is_empty() {
        return Err(PlotError::Invalid("no controllers to plot".to_string()));
    }
    let mut dims = Vec::with_capacity(data.controllers.len());
    for (ci, c) in data.controllers.iter().enumerate() {
        dims.push(validate_controller(data, ci, c)?);
    }
    let n0 = dims.first().map_or(0, |d| d.n_states);
    if dims.iter().any(|d| d.n_states != n0) {
        return Err(PlotError::Invalid(
            "the controllers have different numbers of states".to_string(),
        ));
    }
    if !data.state_names.is_empty() && data.state_names.len() != n0 {
        return Err(PlotError::Invalid(format!(
            "`state_names` has {} names for {n0} states",
            data.state_names.len()
        )));
    }
    for (hi, hp) in data.state_constraints.iter().enumerate() {
        for (ci, (c, d)) in data.controllers.iter().zip(&dims).enumerate() {
            if hp.h.len() != d.n_states {
                return Err(PlotError::Invalid(format!(
                    "state constraint {hi} has {} entries but {} has {} states",
                    hp.h.len(),
                    who(ci, c),
                    d.n_states
                )));
            }
        }
        check_halfplane(hp, hp.h.len(), &format!("state constraint {hi}"))?;
    }
    Ok(dims)
}

/// Checks one controller's series (controller `ci`) and the outputs against its sizes, and
/// returns those sizes.
fn validate_controller(
    data: &FigureData,
    ci: usize,
    c: &ControllerSeries,
) -> Result<Dims, PlotError> {
    let w = who(ci, c);
    let n = c.mean.len();
    let len = check_mean_and_runs(&w, c)?;
    check_violation_rate(&w, c, len)?;
    check_series(&w, "nominal_mean", &c.nominal_mean, n, len)?;
    let p = if data.outputs.is_empty() {
        c.mean_output.len()
    } else {
        data.outputs.len()
    };
    check_series(&w, "mean_output", &c.mean_output, p, len)?;
    if !c.mean_output_offset.is_empty() && c.mean_output_offset.len() != p {
        return Err(PlotError::Invalid(format!(
            "{w}: `mean_output_offset` has {} entries for {p} outputs",
            c.mean_output_offset.len()
        )));
    }
    if !c.run_ids.is_empty() && c.run_ids.len() != c.runs.len() {
        return Err(PlotError::Invalid(format!(
            "{w}: `run_ids` has {} entries for {} runs",
            c.run_ids.len(),
            c.runs.len()
        )));
    }
    check_outputs(data, &w, n, len)?;
    Ok(Dims { n_states: n })
}

/// Checks that controller `w`'s `mean` has states and steps, every state as many steps, and
/// that every realization has the same shape; returns the number of steps.
fn check_mean_and_runs(w: &str, c: &ControllerSeries) -> Result<usize, PlotError> {
    let n = c.mean.len();
    let Some(first) = c.mean.first() else {
        return Err(PlotError::Invalid(format!("{w}: `mean` has no states")));
    };
    let len = first.len();
    if len == 0 {
        return Err(PlotError::Invalid(format!("{w}: `mean` has no steps")));
    }
    for (i, m) in c.mean.iter().enumerate() {
        if m.len() != len {
            return Err(PlotError::Invalid(format!(
                "{w}: mean[{i}] has {} steps but mean[0] has {len}",
                m.len()
            )));
        }
    }
    for (r, run) in c.runs.iter().enumerate() {
        if run.len() != n {
            return Err(PlotError::Invalid(format!(
                "{w}: runs[{r}] has {} states but `mean` has {n}",
                run.len()
            )));
        }
        for (i, s) in run.iter().enumerate() {
            if s.len() != len {
                return Err(PlotError::Invalid(format!(
                    "{w}: runs[{r}][{i}] has {} steps but `mean` has {len}",
                    s.len()
                )));
            }
        }
    }
    Ok(len)
}

/// Checks that controller `w`'s `violation_rate_any` is empty or has `len` fractions.
fn check_violation_rate(w: &str, c: &ControllerSeries, len: usize) -> Result<(), PlotError> {
    if !c.violation_rate_any.is_empty() {
        if c.violation_rate_any.len() != len {
            return Err(PlotError::Invalid(format!(
                "{w}: `violation_rate_any` has {} steps but `mean` has {len}",
                c.violation_rate_any.len()
            )));
        }
        if let Some((k, v)) = c
            .violation_rate_any
            .iter()
            .enumerate()
            .find(|(_, v)| !(v.is_finite() && (-1e-9..=1.0 + 1e-9).contains(*v)))
        {
            return Err(PlotError::Invalid(format!(
                "{w}: violation_rate_any[{k}] = {v} is not a fraction in [0, 1]"
            )));
        }
    }
    Ok(())
}

/// Checks that the optional series `what` of controller `w` is empty or has `rows` rows of
/// `len` steps.
fn check_series(
    w: &str,
    what: &str,
    s: &[Vec<f64>],
    rows: usize,
    len: usize,
) -> Result<(), PlotError> {
    if s.is_empty() {
        return Ok(());
    }
    if s.len() != rows {
        return Err(PlotError::Invalid(format!(
            "{w}: `{what}` has {} rows, expected {rows}",
            s.len()
        )));
    }
    match s.iter().position(|v| v.len() != len) {
        Some(i) => Err(PlotError::Invalid(format!(
            "{w}: {what}[{i}] has {} steps but `mean` has {len}",
            s[i].len()
        ))),
        None => Ok(()),
    }
}

/// Checks the outputs against controller `w`, which has `n` states and `len` steps: each
/// output's state exists and its setpoint is empty or has `len` steps.
fn check_outputs(data: &FigureData, w: &str, n: usize, len: usize) -> Result<(), PlotError> {
    for (j, o) in data.outputs.iter().enumerate() {
        if o.state.is_some_and(|i| i >= n) {
            return Err(PlotError::Invalid(format!(
                "output {j} ('{}') names a state beyond the {n} of {w}",
                o.name
            )));
        }
        if !o.setpoint.is_empty() && o.setpoint.len() != len {
            return Err(PlotError::Invalid(format!(
                "output {j} ('{}'): `setpoint` has {} steps but `mean` of {w} has {len}",
                o.name,
                o.setpoint.len()
            )));
        }
    }
    Ok(())
}

/// Checks that a half-plane has `n` finite entries and a finite bound.
pub(super) fn check_halfplane(hp: &Halfplane, n: usize, what: &str) -> Result<(), PlotError> {
    if hp.h.len() != n {
        return Err(PlotError::Invalid(format!(
            "{what} has {} entries but the state has {n}",
            hp.h.len()
        )));
    }
    if !hp.f.is_finite() || hp.h.iter().any(|v| !v.is_finite()) {
        return Err(PlotError::Invalid(format!("{what} is not finite")));
    }
    Ok(())
}

/// Checks that a polygon is empty or has at least 3 finite vertices of moderate size.
pub(super) fn check_polygon(poly: &[[f64; 2]], what: &str) -> Result<(), PlotError> {
    if !poly.is_empty() && poly.len() < 3 {
        return Err(PlotError::Invalid(format!(
            "{what} has {} vertices (a polygon needs at least 3, or none)",
            poly.len()
        )));
    }
    if poly
        .iter()
        .flatten()
        .any(|v| !v.is_finite() || v.abs() > MAX_ABS)
    {
        return Err(PlotError::Invalid(format!(
            "{what} has a vertex that is not finite"
        )));
    }
    Ok(())
}

mod fig1;
mod geometry;
mod legend;
mod phase;
mod residuals;
mod style;
mod svg;
#[cfg(test)]
mod tests;
mod violation;

mod png;

pub use fig1::fig1_svg;
pub(crate) use fig1::shown_runs;
pub use phase::phase_svg;
pub use png::svg_to_png;
pub use residuals::{residuals_svg, write_residual_figure, ResidualFigure, ResidualPanel};
pub use violation::violation_svg;

/// Writes [`fig1_svg`] to `path`.
pub fn write_fig1(path: &Path, data: &FigureData) -> Result<(), PlotError> {
    write_file(path, fig1_svg(data)?.as_bytes())
}

/// Writes [`violation_svg`] to `path`.
pub fn write_violation(path: &Path, data: &FigureData) -> Result<(), PlotError> {
    write_file(path, violation_svg(data)?.as_bytes())
}

/// Writes [`phase_svg`] to `path`.
pub fn write_phase(path: &Path, data: &FigureData) -> Result<(), PlotError> {
    write_file(path, phase_svg(data)?.as_bytes())
}

/// Writes `fig1`, `violation` and (with at least two states) `phase`, each as `.svg` and
/// `.png`, into `dir`, and returns the paths written. The data is checked before anything is
/// written, so invalid data leaves no figure behind.
pub fn write_figure_files(dir: &Path, data: &FigureData) -> Result<Vec<PathBuf>, PlotError> {
    let dims = validate(data)?;
    let mut figures = vec![
        ("fig1", fig1_svg(data)?),
        ("violation", violation_svg(data)?),
    ];
    if dims.first().is_some_and(|d| d.n_states >= 2) {
        figures.push(("phase", phase_svg(data)?));
    }
    // Rasterising is most of a small study's wall time (fig1 of 200 kept realizations takes
    // about half a second), and the figures are independent.
    let pngs: Vec<Vec<u8>> = {
        use rayon::prelude::*;
        figures
            .par_iter()
            .map(|(_, svg)| svg_to_png(svg))
            .collect::<Result<_, _>>()?
    };
    let mut written = Vec::new();
    for ((stem, svg), png) in figures.iter().zip(pngs) {
        let p = dir.join(format!("{stem}.svg"));
        write_file(&p, svg.as_bytes())?;
        written.push(p);
        let p = dir.join(format!("{stem}.png"));
        write_file(&p, &png)?;
        written.push(p);
    }
    Ok(written)
}

use geometry::*;
use legend::*;
use style::*;
use svg::*;

/// The name of state i: the scenario's, or "x{i+1}". Control characters, which XML cannot
/// hold, become U+FFFD.
pub(super) fn state_name(data: &FigureData, i: usize) -> String {
    match data.state_names.get(i) {
        Some(s) if !s.trim().is_empty() => xml_safe(&shortened(s, MAX_LABEL_CHARS)),
        _ => format!("x{}", i + 1),
    }
}

/// The most characters of a state name or scenario name drawn in a figure: a panel's axis
/// label and the legend have room for about this many at their font (a 5000-character state
/// name ran over the neighbouring panel). Longer ones end in "…"; the full
/// names stay in the scenario and summary.json.
pub(super) const MAX_LABEL_CHARS: usize = 40;

/// `text` cut to at most `max` characters, the last being "…" when it was cut.
pub(super) fn shortened(text: &str, max: usize) -> std::borrow::Cow<'_, str> {
    if text.chars().count() <= max {
        return std::borrow::Cow::Borrowed(text);
    }
    let mut s: String = text.chars().take(max.saturating_sub(1)).collect();
    s.push('…');
    std::borrow::Cow::Owned(s)
}

/// The axis label of state i: "x1" or, with a scenario name, "x1: name".
pub(super) fn state_axis_label(data: &FigureData, i: usize) -> String {
    let name = state_name(data, i);
    let sym = format!("x{}", i + 1);
    if name == sym {
        format!("state {sym}")
    } else {
        format!("{sym}: {name}")
    }
}

/// Text that XML 1.0 can hold: control characters (other than tab, newline, carriage return)
/// become U+FFFD.
pub(super) fn xml_safe(text: &str) -> String {
    text.chars()
        .map(|c| {
            if c.is_control() && !matches!(c, '\t' | '\n' | '\r') {
                '\u{FFFD}'
            } else {
                c
            }
        })
        .collect()
}

/// The number of values of the trajectories and statistics that are not finite (NaN, ±∞):
/// they are left out of the figures (lines break there), and the figures say how many.
/// `nominal_mean` is not counted: NaN there means "no optimal plan at that step" (every
/// realization fell back, or k = T), which `summary.json`'s `nominal_count` reports.
pub(super) fn non_finite_count(data: &FigureData) -> usize {
    let count = |v: &[f64]| v.iter().filter(|x| !x.is_finite()).count();
    data.controllers
        .iter()
        .map(|c| {
            c.runs
                .iter()
                .flat_map(|r| r.iter())
                .chain(&c.mean)
                .chain(&c.mean_output)
                .map(|v| count(v))
                .sum::<usize>()
                + count(&c.mean_output_offset)
        })
        .sum::<usize>()
        + data
            .outputs
            .iter()
            .map(|o| count(&o.setpoint))
            .sum::<usize>()
}
