//! The figures of a study: builds the plot data from the designs and realizations and writes
//! `fig1`, `violation` and `phase`, each as SVG and PNG.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::plots::{
    shown_runs, write_figure_files, ControllerSeries, FigureData, Halfplane, OutputInfo,
    PhaseExtras, PlotError,
};
use crate::controller::{ControllerKind, TrackingDesign};
use crate::scenario::Scenario;
use crate::sim::{ControllerStatistics, MonteCarloResult};
use crate::study::{persistent_switch_step, Study};

/// Directions used to outline a projected polygon.
const OUTLINE_DIRECTIONS: usize = 96;

/// The outline of the projection onto the first two coordinates of `{x : A x ≤ b}`
/// ([`crate::sets::outline_2d`] along 96 evenly spaced directions).
pub fn projected_polygon(a: &DMatrix<f64>, b: &DVector<f64>) -> Vec<[f64; 2]> {
    crate::sets::outline_2d(a, b, OUTLINE_DIRECTIONS)
}

/// The projection of E in generator form onto (x1, x2), by its exact supports
/// ([`crate::sets::support_outline_2d`]).
fn generator_outline(e: &crate::tightening::RpiSet) -> Vec<[f64; 2]> {
    crate::sets::support_outline_2d(e, e.bounding_box.lower().len(), OUTLINE_DIRECTIONS)
}

/// The given state rows of `c` (not the operating region's, which the figures leave out to
/// show the constraints the scenario states) with the right-hand sides `rhs`.
fn state_halfplanes(c: &crate::design::Constraints, rhs: &DVector<f64>) -> Vec<Halfplane> {
    let mut v = halfplanes(&c.h, rhs);
    v.truncate(c.given_rows());
    v
}

/// The rows of `h x ≤ rhs` as half-planes.
fn halfplanes(h: &DMatrix<f64>, rhs: &DVector<f64>) -> Vec<Halfplane> {
    (0..h.nrows())
        .map(|j| Halfplane {
            h: h.row(j).iter().copied().collect(),
            f: rhs[j],
        })
        .collect()
}

/// `{x : A x ≤ b}` intersected with a box on its first two coordinates (to keep large
/// terminal sets from dwarfing the trajectories in the phase plane).
fn clip_to_window(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    window: [[f64; 2]; 2],
) -> (DMatrix<f64>, DVector<f64>) {
    let (r, n) = (a.nrows(), a.ncols());
    let mut a2 = DMatrix::zeros(r + 4, n);
    let mut b2 = DVector::zeros(r + 4);
    a2.rows_mut(0, r).copy_from(a);
    b2.rows_mut(0, r).copy_from(b);
    for (k, (i, sgn)) in [(0usize, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)]
        .iter()
        .enumerate()
    {
        a2[(r + k, *i)] = *sgn;
        b2[r + k] = if *sgn > 0.0 {
            window[*i][1]
        } else {
            -window[*i][0]
        };
    }
    (a2, b2)
}

/// The window of the phase plane that terminal sets are clipped to before they are projected
/// (large terminal sets would otherwise dwarf the trajectories): the state constraints' bounds
/// on x1 and x2 and x(0), widened by their span on each side. It does not depend on the
/// realizations, so [`figure_frame`] can be computed before the study runs.
fn phase_window(scenario: &Scenario) -> [[f64; 2]; 2] {
    let c = &scenario.problem.constraints;
    let x0 = &scenario.simulation.x0;
    let mut window = [[f64::INFINITY, f64::NEG_INFINITY]; 2];
    for (i, w) in window.iter_mut().enumerate() {
        if let Some(&v) = x0.get(i) {
            w[0] = w[0].min(v);
            w[1] = w[1].max(v);
        }
        for j in 0..c.given_rows() {
            let row = c.h.row(j);
            let single = row.iter().enumerate().all(|(l, v)| l == i || *v == 0.0);
            if single && row[i] != 0.0 {
                let b = c.f[j] / row[i];
                if b.is_finite() {
                    w[0] = w[0].min(b);
                    w[1] = w[1].max(b);
                }
            }
        }
        let span = if w[0].is_finite() {
            (w[1] - w[0]).max(1.0)
        } else {
            1.0
        };
        *w = if w[0].is_finite() {
            [w[0] - span, w[1] + span]
        } else {
            [-1.0, 1.0]
        };
    }
    window
}

/// Which state output j equals: `C` row j is a unit vector e_i and `D` row j is zero.
fn output_state(scenario: &Scenario, j: usize) -> Option<usize> {
    let model = &scenario.problem.model;
    let (c, d) = (model.c(), model.d());
    if d.row(j).iter().any(|v| *v != 0.0) {
        return None;
    }
    let row = c.row(j);
    let mut nz = row.iter().enumerate().filter(|(_, v)| **v != 0.0);
    match (nz.next(), nz.next()) {
        (Some((i, 1.0)), None) => Some(i),
        _ => None,
    }
}

/// The part of the figures that does not depend on the realizations: titles, names,
/// constraints, ε, setpoints, the design-derived extras of the phase plane, and the
/// controllers' names and labels in the order of `designs`. [`fill_statistics`] and
/// [`fill_runs`] add the rest.
pub fn figure_frame(scenario: &Scenario, designs: &[Arc<TrackingDesign>]) -> FigureData {
    let c = &scenario.problem.constraints;
    let window = phase_window(scenario);
    let mut controllers = Vec::new();
    let mut phase = Vec::new();
    for design in designs {
        controllers.push(ControllerSeries {
            name: design.name.clone(),
            label: design.label.clone(),
            ..ControllerSeries::default()
        });
        phase.push(phase_extras(design, c, window));
    }
    let outputs = figure_outputs(scenario);
    FigureData {
        title: scenario.name.clone(),
        controllers,
        state_constraints: state_halfplanes(c, &c.f),
        epsilon: c.eps_x.first().copied().unwrap_or(0.0),
        epsilon_band: None,
        disturbance_step: persistent_switch_step(scenario),
        phase,
        state_names: scenario.state_names.clone(),
        outputs,
        total_runs: 0,
    }
}

/// A design's extras of the phase plane: its tightened constraints (asymptotic and per
/// prediction step), its tube cross-section and its terminal set clipped to `window`.
fn phase_extras(
    design: &TrackingDesign,
    c: &crate::design::Constraints,
    window: [[f64; 2]; 2],
) -> PhaseExtras {
    let (label, steps) = match design.kind {
        Some(ControllerKind::Rtmpc) => (
            "X ⊖ E: bound on the nominal z (tightened)".to_string(),
            vec![],
        ),
        Some(ControllerKind::Nominal) => (String::new(), vec![]),
        // The probabilistic tubes grow with the prediction step i towards η̄: the plan's
        // z_i must satisfy h'z_i ≤ f − η_i, and the line at η̄ is only the limit.
        _ => (
            "f − η̄: bound on the plan z_i as i → ∞ (asymptotic)".to_string(),
            design
                .state_backoff
                .iter()
                .map(|eta| state_halfplanes(c, &(&c.f - eta)))
                .collect(),
        ),
    };
    let tightened = if design.kind == Some(ControllerKind::Nominal) {
        vec![]
    } else {
        vec![(label, state_halfplanes(c, &(&c.f - &design.state_bar)))]
    };
    let tube = match &design.rpi {
        Some(e) if e.generators.is_some() => generator_outline(e),
        Some(e) => projected_polygon(&e.h_mat, &e.h_vec),
        None => vec![],
    };
    PhaseExtras {
        tightened,
        tightened_steps: steps,
        tube,
        terminal: {
            let (a, b) = clip_to_window(&design.terminal.a, &design.terminal.b, window);
            projected_polygon(&a, &b)
        },
    }
}

/// The outputs with their names, the states they equal and their setpoints at steps
/// k = 0..=T.
fn figure_outputs(scenario: &Scenario) -> Vec<OutputInfo> {
    let steps = scenario.simulation.steps;
    let model = &scenario.problem.model;
    let mut s = DVector::zeros(model.c().nrows());
    let mut setpoints = vec![Vec::with_capacity(steps + 1); s.len()];
    for k in 0..=steps {
        scenario.simulation.setpoint_into(k, &mut s);
        for (j, sp) in setpoints.iter_mut().enumerate() {
            sp.push(s[j]);
        }
    }
    setpoints
        .into_iter()
        .enumerate()
        .map(|(j, setpoint)| OutputInfo {
            name: scenario
                .output_names
                .get(j)
                .cloned()
                .unwrap_or_else(|| format!("y{}", j + 1)),
            state: output_state(scenario, j),
            setpoint,
        })
        .collect()
}

/// Per state, per step, from per step, per state (`v[k][i]` to `out[i][k]`).
fn transpose(v: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let rows = v.first().map_or(0, Vec::len);
    (0..rows)
        .map(|i| {
            v.iter()
                .map(|x| x.get(i).copied().unwrap_or(f64::NAN))
                .collect()
        })
        .collect()
}

/// Adds what the statistics of all `total_runs` realizations give: the mean states and
/// outputs, the mean-output offsets, the violation rates, and the binomial band of ε for
/// `total_runs`. Controllers are matched by name; those without statistics are left as they
/// are.
pub fn fill_statistics(
    data: &mut FigureData,
    statistics: &[(String, ControllerStatistics)],
    total_runs: usize,
) {
    for c in &mut data.controllers {
        let Some((_, s)) = statistics.iter().find(|(n, _)| *n == c.name) else {
            continue;
        };
        c.mean = transpose(&s.mean_state);
        // z_0 exists for steps k < T; the tube has no centre at k = T (NaN is not drawn).
        c.nominal_mean = transpose(&s.mean_nominal_state);
        let steps = s.mean_state.len();
        for row in &mut c.nominal_mean {
            row.resize(steps, f64::NAN);
        }
        c.mean_output = transpose(&s.mean_output);
        c.mean_output_offset = s.mean_output_offset.clone();
        c.violation_rate_any = s.violation_rate_any.clone();
    }
    data.total_runs = total_runs;
    let eps = data.epsilon;
    data.epsilon_band = (total_runs > 0 && eps.is_finite() && (0.0..=1.0).contains(&eps))
        .then(|| eps + 3.0 * (eps * (1.0 - eps) / total_runs as f64).sqrt());
}

/// A realization kept whole, for the thin lines of Fig. 1.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct KeptRun {
    /// Its global realization id r (shard I of N runs r = I + j·N).
    pub id: usize,
    /// Per state i, the values at steps k = 0..=T: `states[i][k]`.
    pub states: Vec<Vec<f64>>,
}

/// Adds the kept realizations of each controller (matched by name): at most 200 drawn, evenly
/// spread over them in id order, so that a merged study draws the same lines as an unsplit one.
pub fn fill_runs(data: &mut FigureData, kept: &[(String, Vec<KeptRun>)]) {
    for c in &mut data.controllers {
        let Some((_, runs)) = kept.iter().find(|(n, _)| *n == c.name) else {
            continue;
        };
        let mut order: Vec<&KeptRun> = runs.iter().collect();
        order.sort_by_key(|r| r.id);
        let shown = shown_runs(order.len());
        c.kept_runs = order.len();
        c.run_ids = shown.iter().map(|&i| order[i].id).collect();
        c.runs = shown.iter().map(|&i| order[i].states.clone()).collect();
    }
}

/// Writes the figures of a study into `dir` (`fig1`, `violation`, `phase` as SVG and PNG) and
/// returns the paths written: [`figure_frame`], [`fill_statistics`], [`fill_runs`] and
/// [`write_figure_files`].
pub fn write_figures(
    dir: &Path,
    scenario: &Scenario,
    study: &Study,
) -> Result<Vec<PathBuf>, PlotError> {
    let mut data = figure_frame(scenario, &study.designs);
    // The statistics cover the realizations run (a shard's share of the study).
    fill_statistics(&mut data, &study.statistics, study.result.runs_done);
    fill_runs(&mut data, &kept_runs(&study.result));
    write_figure_files(dir, &data)
}

/// The kept realizations of a study per controller, with their global ids, for [`fill_runs`].
pub fn kept_runs(result: &MonteCarloResult) -> Vec<(String, Vec<KeptRun>)> {
    result
        .controllers
        .iter()
        .map(|(name, reals)| {
            let runs = reals
                .iter()
                .enumerate()
                .map(|(j, r)| KeptRun {
                    id: result.kept_runs.get(j).copied().unwrap_or(j),
                    states: (0..r.states.nrows())
                        .map(|i| r.states.row(i).iter().copied().collect())
                        .collect(),
                })
                .collect();
            (name.clone(), runs)
        })
        .collect()
}
