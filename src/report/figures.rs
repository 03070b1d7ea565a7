//! The figures of a study: builds the plot data from the designs and realizations and writes
//! `fig1.svg`, `violation.svg` and `phase.svg`.

use std::path::Path;

use nalgebra::{DMatrix, DVector};

use super::plots::{
    write_fig1, write_phase, write_violation, ControllerSeries, FigureData, Halfplane, PhaseExtras,
    PlotError,
};
use crate::controller::ControllerKind;
use crate::scenario::Scenario;
use crate::sets::{solve_lp, LpOutcome};
use crate::study::{persistent_switch_step, Study};

/// Directions used to outline a projected polygon.
const OUTLINE_DIRECTIONS: usize = 96;

/// The outline of the projection onto the first two coordinates of `{x : A x ≤ b}` (by LP
/// maximizers along evenly spaced directions; exact vertices of the projection, in order).
pub fn projected_polygon(a: &DMatrix<f64>, b: &DVector<f64>) -> Vec<[f64; 2]> {
    let cols = a.ncols();
    if cols < 2 {
        return vec![];
    }
    let mut pts: Vec<[f64; 2]> = Vec::new();
    for k in 0..OUTLINE_DIRECTIONS {
        let t = k as f64 / OUTLINE_DIRECTIONS as f64 * std::f64::consts::TAU;
        let mut c = DVector::zeros(cols);
        c[0] = -t.cos();
        c[1] = -t.sin();
        if let Ok(LpOutcome::Optimal { x, .. }) = solve_lp(&c, a, b) {
            let p = [x[0], x[1]];
            if pts
                .last()
                .map(|q| (q[0] - p[0]).hypot(q[1] - p[1]) > 1e-9)
                .unwrap_or(true)
            {
                pts.push(p);
            }
        } else {
            // Unbounded or failed in this direction: no closed outline to draw.
            return vec![];
        }
    }
    if pts.len() > 1 {
        let (f, l) = (pts[0], pts[pts.len() - 1]);
        if (f[0] - l[0]).hypot(f[1] - l[1]) <= 1e-9 {
            pts.pop();
        }
    }
    pts
}

/// The projection of E in generator form onto (x1, x2), as the polygon cut out by its exact
/// supports along `OUTLINE_DIRECTIONS` directions of the plane.
fn generator_outline(e: &crate::tightening::RpiSet) -> Vec<[f64; 2]> {
    use crate::sets::SupportFunction;
    let n = e.bounding_box.lower().len();
    if n < 2 {
        return vec![];
    }
    let mut a = DMatrix::zeros(OUTLINE_DIRECTIONS, 2);
    let mut b = DVector::zeros(OUTLINE_DIRECTIONS);
    for k in 0..OUTLINE_DIRECTIONS {
        let t = k as f64 / OUTLINE_DIRECTIONS as f64 * std::f64::consts::TAU;
        let mut d = DVector::zeros(n);
        d[0] = t.cos();
        d[1] = t.sin();
        match e.support(&d) {
            Ok(v) => b[k] = v,
            Err(_) => return vec![],
        }
        a[(k, 0)] = d[0];
        a[(k, 1)] = d[1];
    }
    projected_polygon(&a, &b)
}

/// Text that XML 1.0 can hold: control characters (other than tab, newline, carriage return),
/// which a scenario name may contain, become U+FFFD.
fn svg_safe(text: &str) -> String {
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

/// Builds the figure data of a study.
pub fn figure_data(scenario: &Scenario, study: &Study) -> FigureData {
    let c = &scenario.problem.constraints;
    // The phase-plane window: the mean trajectories with a generous margin.
    let mut window = [[f64::INFINITY, f64::NEG_INFINITY]; 2];
    for (_, st) in &study.statistics {
        for x in &st.mean_state {
            for i in 0..2.min(x.len()) {
                window[i][0] = window[i][0].min(x[i]);
                window[i][1] = window[i][1].max(x[i]);
            }
        }
    }
    for w in window.iter_mut() {
        let span = (w[1] - w[0]).max(1e-3);
        if w[0].is_finite() {
            *w = [w[0] - 0.6 * span, w[1] + 0.6 * span];
        } else {
            *w = [-1.0, 1.0];
        }
    }
    let mut controllers = Vec::new();
    let mut phase = Vec::new();
    for (design, (name, reals)) in study.designs.iter().zip(study.result.controllers.iter()) {
        let stats = study
            .statistics
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, s)| s);
        let runs: Vec<Vec<Vec<f64>>> = reals
            .iter()
            .map(|r| {
                (0..r.states.nrows())
                    .map(|i| r.states.row(i).iter().copied().collect())
                    .collect()
            })
            .collect();
        let n = reals.first().map(|r| r.states.nrows()).unwrap_or(0);
        let mean: Vec<Vec<f64>> = match stats {
            Some(s) => (0..n)
                .map(|i| s.mean_state.iter().map(|v| v[i]).collect())
                .collect(),
            None => vec![],
        };
        controllers.push(ControllerSeries {
            name: name.clone(),
            label: design.kind.label().to_string(),
            runs,
            mean,
            violation_rate_any: stats
                .map(|s| s.violation_rate_any.clone())
                .unwrap_or_default(),
        });
        let label = match design.kind {
            ControllerKind::Rtmpc => "X ⊖ E".to_string(),
            ControllerKind::Nominal => "X".to_string(),
            _ => format!("{}: f − η̄", design.kind.name()),
        };
        let tightened = if design.kind == ControllerKind::Nominal {
            vec![]
        } else {
            vec![(label, halfplanes(&c.h, &(&c.f - &design.state_bar)))]
        };
        let tube = match &design.rpi {
            Some(e) if e.generators.is_some() => generator_outline(e),
            Some(e) => projected_polygon(&e.h_mat, &e.h_vec),
            None => vec![],
        };
        phase.push(PhaseExtras {
            tightened,
            tube,
            terminal: {
                let (a, b) = clip_to_window(&design.terminal.a, &design.terminal.b, window);
                projected_polygon(&a, &b)
            },
        });
    }
    let eps = c.eps_x.first().copied().unwrap_or(0.0);
    let runs = scenario.simulation.runs as f64;
    FigureData {
        title: svg_safe(&scenario.name),
        controllers,
        state_constraints: halfplanes(&c.h, &c.f),
        epsilon: eps,
        epsilon_band: Some(eps + 3.0 * (eps * (1.0 - eps) / runs).sqrt()),
        disturbance_step: persistent_switch_step(scenario),
        phase,
    }
}

/// Writes `fig1.svg`, `violation.svg` and `phase.svg` into `dir`.
pub fn write_figures(dir: &Path, scenario: &Scenario, study: &Study) -> Result<(), PlotError> {
    let data = figure_data(scenario, study);
    write_fig1(&dir.join("fig1.svg"), &data)?;
    write_violation(&dir.join("violation.svg"), &data)?;
    if scenario.problem.model.n_states() >= 2 {
        write_phase(&dir.join("phase.svg"), &data)?;
    }
    Ok(())
}
