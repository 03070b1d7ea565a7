//! The extra rows of the OCP for DS-RMPC's first-step constraint (Section 4.5): the
//! certificate plan, and the one-candidate check of a user's family.

use nalgebra::{DMatrix, DVector};

use super::spec::TrackingSpec;
use crate::design::{DesignError, FeedbackDesign, Problem, Recursion};
use crate::qp::Affine;
use crate::sets::SupportFunction;
use crate::target::TargetCalculator;
use crate::terminal::TerminalSet;
use crate::tightening::RecursiveTubes;

/// Wraps a design error that comes from the recursive tubes (`which` is the recursion that
/// used them) as [`DesignError::RecursionDoesNotFit`], naming the controller.
pub(super) fn recursion_context(
    controller: &str,
    spec: &TrackingSpec,
    which: Recursion,
    e: DesignError,
) -> DesignError {
    match &spec.recursion {
        Some((r, _)) if *r == which && e.is_not_applicable() => DesignError::RecursionDoesNotFit {
            controller: controller.to_string(),
            cause: Box::new(e),
        },
        _ => e,
    }
}

/// The certificate of the first-step constraint ([`Recursion::FirstStep`]): a second plan
/// (c'_0, …, c'_{N−1}, θ̃') started at the plan's z_{1|k} that meets the recursive OCP's
/// constraints from every x_{k+1} ∈ z_{1|k} ⊕ Δ. From x_{k+1} = z_1 + δ its predictions are
/// z'_i + Φ^i δ and v'_i + KΦ^i δ, so its rows are tightened by τ_i (μ_i) plus the support of
/// Φ^i Δ, and its terminal rows (those of the recursive terminal set) by the support of Φ^N Δ.
/// Whenever the OCP is feasible at k, x_{k+1} lies in the recursive OCP's feasible set; a plan
/// of that OCP is itself feasible here (its shift certifies its first step), so the OCP stays
/// feasible for every d ∈ D, w ∈ W.
#[allow(clippy::too_many_arguments)]
pub(super) fn certificate_constraints(
    problem: &Problem,
    fb: &FeedbackDesign,
    target: &TargetCalculator,
    rec: &RecursiveTubes,
    terminal: &TerminalSet,
    delta: &dyn SupportFunction,
    at: (&Affine, usize, usize, usize),
    out: &mut Vec<(Affine, DVector<f64>)>,
) -> Result<(), DesignError> {
    let (z1, off, ny, np) = at;
    let c = &problem.constraints;
    let (n, m) = (fb.phi.nrows(), fb.k.nrows());
    let nh = problem.controller.horizon;
    let nt = target.dim();
    let theta = Affine::y_block(off + nh * m, nt, ny, np);
    let mut z = z1.clone();
    for i in 0..nh {
        let ci = Affine::y_block(off + i * m, m, ny, np);
        let v = z.premul(&fb.k).add(&ci);
        if i >= 1 {
            out.push((z.premul(&c.h), &c.f - &rec.eta[i] - &rec.step_x[i]));
        }
        out.push((v.premul(&c.g), &c.g_rhs - &rec.mu[i] - &rec.step_u[i]));
        z = z.premul(&fb.phi).add(&ci.premul(problem.model.b()));
    }
    let az = terminal.a.columns(0, n).into_owned();
    let ath = terminal.a.columns(n, nt).into_owned();
    let expr = z.premul(&az).add(&theta.premul(&ath));
    let phi_n = fb.phi.pow(nh as u32);
    let mut rhs = terminal.b.clone();
    for j in 0..az.nrows() {
        rhs[j] -= delta
            .support(&(phi_n.transpose() * az.row(j).transpose()))
            .map_err(|e| DesignError::Set {
                context: "first-step certificate (support of Φ^N Δ)".into(),
                cause: e,
            })?;
    }
    out.push((expr, rhs));
    Ok(())
}

/// The first-step constraint of the stochastic MPC: the shifted candidate
/// (c_1, …, c_{N−1}, ũ − Kx̃; θ̃) must satisfy every constraint of the next OCP for every
/// realization w_k ∈ W of the first step. With x_{k+1} = z_1 + w the candidate's predictions are
/// z_{i+1} + Φ^i w and v_{i+1} + KΦ^i w, so each row is tightened by the support of Φ^i W.
pub(super) fn first_step_constraints(
    problem: &Problem,
    fb: &FeedbackDesign,
    target: &TargetCalculator,
    spec: &TrackingSpec,
    terminal: &TerminalSet,
    pred: (&[Affine], &[Affine], &Affine, &Affine, &Affine),
    out: &mut Vec<(Affine, DVector<f64>)>,
) -> Result<(), DesignError> {
    let (zs, vs, x_t, u_t, theta_t) = pred;
    let c = &problem.constraints;
    let w = problem.w.set();
    let n = fb.phi.nrows();
    let nh = vs.len();
    let sup = |d: DVector<f64>| -> Result<f64, DesignError> {
        w.support(&d).map_err(|e| DesignError::Set {
            context: "first-step constraint (support of W)".into(),
            cause: e,
        })
    };
    let mut phi_i = DMatrix::<f64>::identity(n, n);
    let kt = fb.k.transpose();
    // Candidate step i at k+1 is nominal step i+1 at k, shifted by Φ^i w.
    for i in 0..nh {
        let zi_next = &zs[i + 1];
        let v_next = if i + 1 < nh {
            vs[i + 1].clone()
        } else {
            // mode-2 input at N: ũ + K(z_N − x̃)
            u_t.add(&zs[nh].sub(x_t).premul(&fb.k))
        };
        if i >= 1 {
            let mut rhs = &c.f - &spec.state_backoff[i];
            for j in 0..c.h.nrows() {
                rhs[j] -= sup(phi_i.transpose() * c.h.row(j).transpose())?;
            }
            out.push((zi_next.premul(&c.h), rhs));
        }
        let mut rhs = &c.g_rhs - &spec.input_backoff[i];
        for j in 0..c.g.nrows() {
            rhs[j] -= sup(phi_i.transpose() * &kt * c.g.row(j).transpose())?;
        }
        out.push((v_next.premul(&c.g), rhs));
        phi_i = &phi_i * &fb.phi;
    }
    // Terminal: (x̃ + Φ(z_N − x̃) + Φ^N w, θ̃) ∈ Z_f^e.
    let z_next_n = x_t.add(&zs[nh].sub(x_t).premul(&fb.phi));
    let nt = target.dim();
    let az = terminal.a.columns(0, n).into_owned();
    let ath = terminal.a.columns(n, nt).into_owned();
    let expr = z_next_n.premul(&az).add(&theta_t.premul(&ath));
    let mut rhs = terminal.b.clone();
    for j in 0..az.nrows() {
        rhs[j] -= sup(phi_i.transpose() * az.row(j).transpose())?;
    }
    out.push((expr, rhs));
    Ok(())
}
