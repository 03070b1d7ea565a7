//! The tables of a parsed scenario checked and built, one function each, for
//! [`Scenario::from_raw`](super::Scenario::from_raw), which calls them in the order of its
//! checks.

use nalgebra::{DMatrix, DVector};

use super::raw::{
    self, RawConstraints, RawController, RawDeterministic, RawMismatch, RawModel, RawPlant, Rows,
};
use super::{
    boxset, invalid, keyed, matrix, polytope, schedule, stochastic, vector, DeterministicSource,
    ScenarioError,
};
use crate::controller::ControllerKind;
use crate::design::{Constraints, ControllerSettings, Feedback, Recursion};
use crate::display::Num;
use crate::model::LinearModel;
use crate::plant::Plant;
use crate::sets::BoxSet;
use crate::tightening::{RpiAccuracy, RpiSettings};
use crate::uncertainty::{DisturbanceSet, MismatchBound};

/// The model (1), with A and B as given (the plant's defaults).
pub(super) fn model(
    rm: &RawModel,
) -> Result<(LinearModel, DMatrix<f64>, DMatrix<f64>), ScenarioError> {
    let a = matrix("model.A", &rm.A, None)?;
    let n = a.nrows();
    if a.ncols() != n {
        return Err(invalid(
            "model.A",
            format!("must be square, found {}x{}", n, a.ncols()),
        ));
    }
    let b = matrix("model.B", &rm.B, None)?;
    if b.nrows() != n {
        return Err(invalid(
            "model.B",
            format!("expected {n} rows (one per state), found {}", b.nrows()),
        ));
    }
    let m = b.ncols();
    let c = matrix("model.C", &rm.C, None)?;
    if c.ncols() != n {
        return Err(invalid(
            "model.C",
            format!("expected {n} columns (one per state), found {}", c.ncols()),
        ));
    }
    let p = c.nrows();
    let d = match &rm.D {
        Some(rows) => matrix("model.D", rows, Some((p, m)))?,
        None => DMatrix::zeros(p, m),
    };
    let model =
        LinearModel::new(a.clone(), b.clone(), c, d).map_err(|e| keyed("model", e.to_string()))?;
    Ok((model, a, b))
}

/// The plant: the model's A and B unless it has its own, its persistent disturbance and noise.
pub(super) fn plant(
    rp: Option<&RawPlant>,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    n: usize,
    m: usize,
) -> Result<Plant, ScenarioError> {
    Ok(match rp {
        Some(pl) => Plant {
            a: match &pl.A {
                Some(r) => matrix("plant.A", r, Some((n, n)))?,
                None => a.clone(),
            },
            b: match &pl.B {
                Some(r) => matrix("plant.B", r, Some((n, m)))?,
                None => b.clone(),
            },
            persistent: {
                schedule("plant.persistent", &pl.persistent, n)?;
                pl.persistent.clone()
            },
            noise: match &pl.noise {
                Some(rs) => Some(stochastic("plant.noise", rs, n)?),
                None => None,
            },
        },
        None => Plant {
            a: a.clone(),
            b: b.clone(),
            persistent: vec![],
            noise: None,
        },
    })
}

/// D and where it came from: none (D = {0}), a box, a polytope or a mismatch bound.
pub(super) fn deterministic(
    rd: Option<&RawDeterministic>,
    n: usize,
    m: usize,
) -> Result<(DisturbanceSet, DeterministicSource), ScenarioError> {
    let dkey = "uncertainty.deterministic";
    Ok(match rd {
        None => (
            DisturbanceSet::Box(
                BoxSet::new(DVector::zeros(n), DVector::zeros(n))
                    .map_err(|e| invalid(dkey, e.to_string()))?,
            ),
            DeterministicSource::Zero,
        ),
        Some(rd) => {
            let given = [
                rd.lower.is_some() || rd.upper.is_some(),
                rd.H.is_some() || rd.h.is_some(),
                rd.from_mismatch.is_some(),
            ];
            if given.iter().filter(|g| **g).count() != 1 {
                return Err(invalid(
                    dkey,
                    "give exactly one of: lower/upper (a box), H/h (a polytope), from_mismatch",
                ));
            }
            if let (Some(lo), Some(hi)) = (&rd.lower, &rd.upper) {
                (
                    DisturbanceSet::Box(boxset(dkey, lo, hi, n)?),
                    DeterministicSource::Box,
                )
            } else if let (Some(h), Some(rhs)) = (&rd.H, &rd.h) {
                (polytope(dkey, h, rhs, n)?, DeterministicSource::Polytope)
            } else if let Some(mm) = &rd.from_mismatch {
                mismatch(&format!("{dkey}.from_mismatch"), mm, n, m)?
            } else {
                return Err(invalid(
                    dkey,
                    "a box needs both lower and upper; a polytope needs both H and h",
                ));
            }
        }
    })
}

/// D from a mismatch bound (`k` is its key): the box of [`MismatchBound::to_box`].
fn mismatch(
    k: &str,
    mm: &RawMismatch,
    n: usize,
    m: usize,
) -> Result<(DisturbanceSet, DeterministicSource), ScenarioError> {
    let radius = |name: &str, rows: &Option<Rows>, shape: (usize, usize)| {
        let key = format!("{k}.{name}");
        match rows {
            None => Ok(DMatrix::zeros(shape.0, shape.1)),
            Some(r) => {
                let v = matrix(&key, r, Some(shape))?;
                if v.iter().any(|x| *x < 0.0) {
                    return Err(invalid(&key, "a radius must be >= 0"));
                }
                Ok(v)
            }
        }
    };
    let bound = MismatchBound {
        delta_a: matrix(&format!("{k}.delta_A"), &mm.delta_A, Some((n, n)))?,
        delta_b: matrix(&format!("{k}.delta_B"), &mm.delta_B, Some((n, m)))?,
        delta_a_radius: radius("delta_A_radius", &mm.delta_A_radius, (n, n))?,
        delta_b_radius: radius("delta_B_radius", &mm.delta_B_radius, (n, m))?,
        persistent: boxset(
            &format!("{k}.persistent"),
            &mm.persistent_lower,
            &mm.persistent_upper,
            n,
        )?,
        state_region: boxset(&format!("{k}.state"), &mm.state_lower, &mm.state_upper, n)?,
        input_region: boxset(&format!("{k}.input"), &mm.input_lower, &mm.input_upper, m)?,
    };
    let bx = bound.to_box().map_err(|e| invalid(k, e.to_string()))?;
    Ok((
        DisturbanceSet::Box(bx),
        DeterministicSource::FromMismatch(Box::new(bound)),
    ))
}

/// The constraints: parsed here, checked by Constraints::new (the same checks as the API's),
/// with the operating region's rows when D comes from a mismatch bound.
pub(super) fn constraints(
    rc: &RawConstraints,
    n: usize,
    m: usize,
    d_source: &DeterministicSource,
) -> Result<Constraints, ScenarioError> {
    let r = rc.state.len();
    let mut h = DMatrix::zeros(r, n);
    let mut f = DVector::zeros(r);
    let mut eps_x = Vec::with_capacity(r);
    for (j, sc) in rc.state.iter().enumerate() {
        let key = format!("constraints.state[{j}]");
        let hv = vector(&format!("{key}.h"), &sc.h, Some(n))?;
        h.set_row(j, &hv.transpose());
        f[j] = sc.f;
        eps_x.push(sc.epsilon);
    }
    let g = matrix("constraints.input.G", &rc.input.G, None)?;
    if g.ncols() != m {
        return Err(invalid(
            "constraints.input.G",
            format!("expected {m} columns (one per input), found {}", g.ncols()),
        ));
    }
    let g_rhs = vector("constraints.input.g", &rc.input.g, Some(g.nrows()))?;
    let mut constraints = Constraints::new(h, f, eps_x, g, g_rhs, rc.input.epsilon)?;
    if let DeterministicSource::FromMismatch(bound) = &d_source {
        inputs_within_region(&constraints, &bound.input_region)?;
        // D holds only over its region: the region's rows enter the OCP as hard rows,
        // tightened for D ⊕ W.
        constraints = constraints.with_region(&bound.state_region)?;
    }
    Ok(constraints)
}

/// U ⊆ the region's inputs: D bounds ΔB u only for the inputs of the region it was derived
/// over, and every input the controller applies lies in U (hard input rows and the saturating
/// fallback), so an input of U outside that box would leave the premise of D unchecked.
fn inputs_within_region(c: &Constraints, region: &BoxSet) -> Result<(), ScenarioError> {
    let key = "uncertainty.deterministic.from_mismatch.input_lower, input_upper";
    let u = crate::sets::HPolytope::new(c.g.clone(), c.g_rhs.clone())
        .and_then(|p| p.bounding_box())
        .map_err(|e| {
            invalid(
                key,
                format!("the input set U = {{u : G u <= g}} has no bounding box to compare with the region's inputs ({e}); bound every input in constraints.input"),
            )
        })?;
    for i in 0..region.dim() {
        let (lo, hi) = (u.lower()[i], u.upper()[i]);
        let (rlo, rhi) = (region.lower()[i], region.upper()[i]);
        let tol = 1e-9 * (1.0 + lo.abs().max(hi.abs()));
        if lo < rlo - tol || hi > rhi + tol {
            return Err(invalid(
                key,
                format!(
                    "U reaches u{} in [{}, {}], beyond the region's [{}, {}]: D bounds the mismatch \
                        only for the region's inputs, and the controller may apply any input of U; \
                        widen the region (and D with it) or tighten constraints.input",
                    i + 1,
                    Num(lo),
                    Num(hi),
                    Num(rlo),
                    Num(rhi)
                ),
            ));
        }
    }
    Ok(())
}

/// The controller settings: parsed here, checked by ControllerSettings::validate and
/// Problem::new.
pub(super) fn controller(
    rctl: &RawController,
    n: usize,
    m: usize,
) -> Result<ControllerSettings, ScenarioError> {
    let parse_feedback = |key: &str, fb: &Feedback| -> Result<Feedback, ScenarioError> {
        if let Feedback::Matrix(rows) = fb {
            // The TOML layout's own checks (empty, ragged, finite); the shape is the API's.
            matrix(key, rows, None)?;
        }
        Ok(fb.clone())
    };
    let feedback = parse_feedback("controller.feedback", &rctl.feedback)?;
    let tube_feedback = match &rctl.rtmpc {
        Some(t) => Some(parse_feedback("controller.rtmpc.feedback", &t.feedback)?),
        None => None,
    };
    let dsrmpc_recursion = recursion(rctl)?;
    let (rpi_epsilon, rpi_accuracy) = rpi_accuracy(rctl)?;
    let q = matrix("controller.Q", &rctl.Q, Some((n, n)))?;
    let rw = matrix("controller.R", &rctl.R, Some((m, m)))?;
    let t = match &rctl.T {
        Some(rows) => Some(matrix("controller.T", rows, Some((n, n)))?),
        None => None,
    };
    let controller = ControllerSettings {
        horizon: rctl.horizon,
        q,
        r: rw,
        offset_weight: t,
        feedback,
        tube_feedback,
        dsrmpc_recursion,
        estimator: rctl.estimator.clone(),
        tightening: rctl.tightening.clone(),
        terminal: rctl.terminal.clone(),
        offset_correction: rctl.offset_correction,
        rpi: RpiSettings {
            epsilon: rpi_epsilon,
            accuracy: rpi_accuracy,
            max_s: rctl.rpi_max_s.unwrap_or(RpiSettings::default().max_s),
            representation: rctl.rpi_representation.unwrap_or_default(),
        },
    };
    Ok(controller)
}

/// DS-RMPC's recursion from `[controller.dsrmpc]`.
fn recursion(rctl: &RawController) -> Result<Recursion, ScenarioError> {
    Ok(match &rctl.dsrmpc {
        None => Recursion::Plain,
        Some(d) => match (d.tightening, d.first_step_constraint.unwrap_or(false)) {
            (None | Some(raw::RawRecursion::Plain), false) => Recursion::Plain,
            (Some(raw::RawRecursion::Recursive), false) => Recursion::Recursive,
            (None | Some(raw::RawRecursion::Plain), true) => Recursion::FirstStep,
            (Some(raw::RawRecursion::Recursive), true) => {
                return Err(invalid(
                    "controller.dsrmpc.first_step_constraint",
                    "cannot be combined with tightening = \"recursive\": a plan with the recursive tubes is its own certificate, so the constraint would only double the QP; choose one",
                ))
            }
        },
    })
}

/// E's accuracy: absolute or relative, not both.
fn rpi_accuracy(rctl: &RawController) -> Result<(f64, RpiAccuracy), ScenarioError> {
    Ok(match (rctl.rpi_epsilon, rctl.rpi_relative_epsilon) {
        (Some(_), Some(_)) => {
            return Err(invalid(
                "controller.rpi_relative_epsilon",
                "cannot be combined with controller.rpi_epsilon: the first is unitless (E ⊆ (1 + ε) F_∞), the second a length in the states' units (E ⊆ F_∞ ⊕ B_∞(ε)); choose one",
            ))
        }
        (Some(e), None) => (e, RpiAccuracy::Absolute),
        (None, Some(e)) => (e, RpiAccuracy::Relative),
        (None, None) => {
            let d = RpiSettings::default();
            (d.epsilon, d.accuracy)
        }
    })
}

/// x0, inside the operating region when D comes from a mismatch bound.
pub(super) fn x0(
    x0: &[f64],
    d_source: &DeterministicSource,
    n: usize,
) -> Result<DVector<f64>, ScenarioError> {
    let x0 = vector("simulation.x0", x0, Some(n))?;
    if let DeterministicSource::FromMismatch(bound) = &d_source {
        let r = &bound.state_region;
        if let Some(i) = (0..n).find(|&i| !(r.lower()[i] <= x0[i] && x0[i] <= r.upper()[i])) {
            return Err(invalid(
                "simulation.x0",
                format!(
                    "x0[{i}] = {} lies outside the operating region [{}, {}] over which D was \
                        derived (uncertainty.deterministic.from_mismatch): D does not bound the \
                        mismatch at the start; move x0 into the region or widen it",
                    Num(x0[i]),
                    Num(r.lower()[i]),
                    Num(r.upper()[i])
                ),
            ));
        }
    }
    Ok(x0)
}

/// The controllers to simulate: the default four, or the names given, each once.
pub(super) fn controllers(
    controllers: Option<&[String]>,
) -> Result<Vec<ControllerKind>, ScenarioError> {
    Ok(match controllers {
        None => ControllerKind::ALL.to_vec(),
        Some(names) => {
            if names.is_empty() {
                return Err(invalid(
                    "simulation.controllers",
                    "is empty; name at least one controller, or remove the key for the default four",
                ));
            }
            let mut kinds = Vec::new();
            for name in names {
                let k = ControllerKind::from_name(name).ok_or_else(|| {
                    invalid(
                        "simulation.controllers",
                        format!(
                            "unknown controller \"{name}\"; available: {}",
                            ControllerKind::names()
                        ),
                    )
                })?;
                if kinds.contains(&k) {
                    return Err(invalid(
                        "simulation.controllers",
                        format!("names \"{name}\" twice"),
                    ));
                }
                kinds.push(k);
            }
            kinds
        }
    })
}

/// The scenario's name, one line of text.
pub(super) fn check_name(name: &str) -> Result<(), ScenarioError> {
    // The name is a label: in messages, the fragment's comments, summary.json and the
    // figures' titles. A control character (a newline, BEL) would break the lines it is
    // written into or reach the terminal raw.
    if let Some(c) = name.chars().find(|c| c.is_control()) {
        return Err(invalid(
            "name",
            format!(
                "{:?} contains the control character U+{:04X}; a scenario name is one line of text",
                name, c as u32
            ),
        ));
    }
    Ok(())
}
