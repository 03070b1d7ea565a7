//! Robust tube MPC for tracking (Alvarado et al. 2007; Limón et al. 2010): the nominal initial
//! state z_0 is a decision variable with x_k − z_0 ∈ E, the constraints are X ⊖ E and U ⊖ KE
//! (10), the terminal set is the invariant set for tracking with λ-scaled steady states, and
//! the cost has the offset term. Every state constraint then holds for every disturbance.

use nalgebra::{DMatrix, DVector};

use super::{InitialSet, TrackingSpec};
use crate::design::{DesignError, FeedbackDesign, Problem};
use crate::display::Num;
use crate::tightening::{disturbance_sum, mrpi_outer_checked, RpiError, RpiSet};

/// E for Δ = D ⊕ W (Raković et al. 2005).
pub(crate) fn rpi(problem: &Problem, fb: &FeedbackDesign) -> Result<RpiSet, DesignError> {
    rpi_with(problem, fb, true)
}

/// [`rpi`]; `check_room`: refuse an E whose exact support leaves no room before its
/// representation is built (the controller's design), or build it anyway (the reports that
/// show E against the constraints when the controller cannot be used).
fn rpi_with(
    problem: &Problem,
    fb: &FeedbackDesign,
    check_room: bool,
) -> Result<RpiSet, DesignError> {
    let delta = disturbance_sum(&problem.d_set, problem.w.set()).map_err(|e| DesignError::Set {
        context: "Δ = D ⊕ W".into(),
        cause: e,
    })?;
    let c = &problem.constraints;
    let gk = &c.g * &fb.k;
    let mut extra = DMatrix::zeros(c.h.nrows() + gk.nrows(), fb.phi.nrows());
    extra.rows_mut(0, c.h.nrows()).copy_from(&c.h);
    extra.rows_mut(c.h.nrows(), gk.nrows()).copy_from(&gk);
    // Room is checked on E's exact support as soon as s and α are known: a slow Φ makes the
    // representation costly, and an E that does not fit needs none.
    let room = |e: &RpiSet| -> Result<(), RpiError> {
        let mut short = Vec::new();
        let support = |d: DVector<f64>| e.support_exact(&d).map_err(RpiError::from);
        for j in 0..c.h.nrows() {
            let sx = support(c.h.row(j).transpose())?;
            if c.f[j] - sx <= 0.0 {
                short.push(format!(
                    "{}: f = {:.4}, support of E along h = {:.4}",
                    c.state_row_name(j),
                    Num(c.f[j]),
                    Num(sx)
                ));
            }
        }
        for j in 0..c.g.nrows() {
            let su = support(fb.k.transpose() * c.g.row(j).transpose())?;
            if c.g_rhs[j] - su <= 0.0 {
                short.push(format!(
                    "constraints.input row {j}: g = {:.4}, support of KE = {:.4}",
                    Num(c.g_rhs[j]),
                    Num(su)
                ));
            }
        }
        if short.is_empty() || !check_room {
            return Ok(());
        }
        Err(RpiError::NoRoom(format!(
            "the tube E (s = {}, ρ(A + BK) = {:.3}) leaves no room for the nominal state or input: {}",
            e.s,
            crate::linalg::spectral_radius(&fb.phi),
            short.join("; ")
        )))
    };
    mrpi_outer_checked(&fb.phi, &delta, &extra, &problem.controller.rpi, &room)
        .map_err(DesignError::from)
}

/// The support of E along each state row and of KE along each input row (the robust
/// tightening of (10)), computed from the representation used in the QP (the H-representation
/// by LPs, the generator form exactly).
pub fn robust_tightening(
    problem: &Problem,
    fb: &FeedbackDesign,
    e: &RpiSet,
) -> Result<(DVector<f64>, DVector<f64>), DesignError> {
    let c = &problem.constraints;
    use crate::sets::SupportFunction;
    let mut sx = DVector::zeros(c.h.nrows());
    for j in 0..c.h.nrows() {
        sx[j] = e
            .support(&c.h.row(j).transpose())
            .map_err(|err| DesignError::Set {
                context: "support of E".into(),
                cause: err,
            })?;
    }
    let mut su = DVector::zeros(c.g.nrows());
    for j in 0..c.g.nrows() {
        su[j] = e
            .support(&(fb.k.transpose() * c.g.row(j).transpose()))
            .map_err(|err| DesignError::Set {
                context: "support of KE".into(),
                cause: err,
            })?;
    }
    Ok((sx, su))
}

/// E and the robust tightening (support of E along each state row, of KE along each input
/// row) for the problem's feedback, also when robust tube MPC itself is not applicable.
pub fn robust_tube(problem: &Problem) -> Result<(RpiSet, DVector<f64>, DVector<f64>), DesignError> {
    let fb = crate::design::tube_feedback_design(problem)?;
    let e = rpi_with(problem, &fb, false)?;
    let (sx, su) = robust_tightening(problem, &fb, &e)?;
    Ok((e, sx, su))
}

/// The robust tube MPC specification: constant back-offs σ_E(h_j), σ_{KE}(g_j), z_0 free.
pub(crate) fn spec(
    problem: &Problem,
    fb: &FeedbackDesign,
    e: &RpiSet,
) -> Result<TrackingSpec, DesignError> {
    let (sx, su) = robust_tightening(problem, fb, e)?;
    let s = &problem.controller;
    let steps = s.horizon + s.terminal.terminal_horizon + 1;
    Ok(TrackingSpec {
        state_backoff: vec![sx.clone(); steps],
        input_backoff: vec![su.clone(); steps],
        state_bar: sx,
        input_bar: su,
        initial_set: Some(match &e.generators {
            Some(g) => InitialSet::Generators {
                matrix: g.matrix.clone(),
                block_a: g.block_a.clone(),
                block_b: g.block_b.clone(),
            },
            None => InitialSet::Halfspaces {
                h: e.h_mat.clone(),
                rhs: e.h_vec.clone(),
            },
        }),
        first_step: false,
        estimate_disturbance: false,
        recursion: None,
    })
}
