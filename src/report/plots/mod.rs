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

use plotters::prelude::*;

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
pub enum PlotError {
    /// Drawing or writing the figure failed (the message of `plotters` or of the file system).
    #[error("plotting failed: {0}")]
    Plot(String),
    /// The data cannot be plotted: empty, inconsistent lengths, or invalid values.
    #[error("invalid plot data: {0}")]
    Invalid(String),
}

/// One controller's trajectories and statistics.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ControllerSeries {
    /// Short name, e.g. "dsrmpc", "rtmpc", "smpc", "nominal"; it chooses the colour.
    pub name: String,
    /// Legend text, e.g. "DS-RMPC (proposed)".
    pub label: String,
    /// Per realization, per state i, the values at steps k = 0..=T: `runs[r][i][k]`.
    pub runs: Vec<Vec<Vec<f64>>>,
    /// Mean state per state i per step: `mean[i][k]`.
    pub mean: Vec<Vec<f64>>,
    /// Fraction of realizations violating any state constraint, per step k = 0..=T.
    pub violation_rate_any: Vec<f64>,
}

/// A half-plane constraint h'x <= f of the state (h has one entry per state).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Halfplane {
    /// The normal h, one entry per state.
    pub h: Vec<f64>,
    /// The bound f.
    pub f: f64,
}

/// Everything the three figures show.
#[derive(Debug, Clone, Default, PartialEq)]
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
}

/// Per-controller extras of the phase-plane figure.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PhaseExtras {
    /// Tightened constraints drawn dashed in the controller's colour: (label, halfplanes), e.g. ("X ⊖ E", ...)
    pub tightened: Vec<(String, Vec<Halfplane>)>,
    /// A tube cross-section polygon (vertices in order, 2-D) to be drawn translated to every point of the
    /// controller's mean trajectory (light, semi-transparent fill), e.g. the RPI set E. Empty = none.
    pub tube: Vec<[f64; 2]>,
    /// Projection of the terminal set onto the (x1, x2) plane as a polygon (vertices in order). Empty = none.
    pub terminal: Vec<[f64; 2]>,
}

// ---------------------------------------------------------------------------------------------
// Validation

/// The sizes of one controller's data.
#[derive(Debug, Clone, Copy)]
pub(super) struct Dims {
    n_states: usize,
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
        let w = who(ci, c);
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
        dims.push(Dims { n_states: n });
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
mod style;
mod svg;
#[cfg(test)]
mod tests;
mod violation;

pub use fig1::write_fig1;
pub use phase::write_phase;
pub use violation::write_violation;

use geometry::*;
use legend::*;
use style::*;
use svg::*;
