//! The checks of a family's specification against its problem: shapes, finite entries, and
//! tightened sets that keep a point.

use nalgebra::{DMatrix, DVector};

use super::certificate::recursion_context;
use super::spec::{InitialSet, TrackingSpec};
use crate::design::{DesignError, FeedbackDesign, Problem, Recursion};
use crate::display::Num;
use crate::sets::{solve_lp, LpOutcome};
use crate::tightening::{RecursiveTubes, RpiSet, Tubes};

/// Checks that `{z : H z ≤ rhs}` is nonempty, by the Chebyshev-ball LP
/// `max t s.t. H z + t ‖h_j‖ ≤ rhs, t ≤ 1`; a negative optimum is the distance by which the
/// constraints would have to be relaxed.
pub(crate) fn check_nonempty(
    name: &str,
    h: &DMatrix<f64>,
    rhs: &DVector<f64>,
    row_names: &dyn Fn(usize) -> String,
) -> Result<(), DesignError> {
    let (r, n) = (h.nrows(), h.ncols());
    if r == 0 {
        return Ok(());
    }
    // Unit rows and the right-hand side divided by its largest magnitude: the LP then has
    // data of order 1 whatever the units (its solution is scaled back below), so that a
    // distance of 1e19 is not mistaken for infeasibility of this always-feasible LP.
    let scale = rhs.amax().max(f64::MIN_POSITIVE);
    let mut a = DMatrix::zeros(r + 1, n + 1);
    let mut b = DVector::zeros(r + 1);
    for j in 0..r {
        let norm = h.row(j).norm();
        if norm > 0.0 {
            a.view_mut((j, 0), (1, n)).copy_from(&(h.row(j) / norm));
            a[(j, n)] = 1.0;
            b[j] = rhs[j] / norm / scale;
        } else {
            b[j] = rhs[j] / scale;
        }
    }
    a[(r, n)] = 1.0;
    b[r] = 1.0;
    let mut c = DVector::zeros(n + 1);
    c[n] = -1.0;
    let out = solve_lp(&c, &a, &b).map_err(|e| DesignError::Set {
        context: format!("emptiness check of {name}"),
        cause: e,
    })?;
    let t = match out {
        LpOutcome::Optimal { value, .. } => -value * scale,
        LpOutcome::Infeasible => f64::NEG_INFINITY,
        LpOutcome::Unbounded => 1.0,
    };
    if t < 0.0 {
        // Name the rows whose right-hand side is most negative relative to the others: for
        // the usual pairs of opposite rows the culprit is a pair whose bounds cross.
        let mut detail = String::new();
        for j in 0..r {
            for k in (j + 1)..r {
                let s = h.row(j) + h.row(k);
                if s.norm() < 1e-12 * (1.0 + h.row(j).norm()) && rhs[j] + rhs[k] < 0.0 {
                    detail.push_str(&format!(
                        "{} and {} cross by {:.6}; ",
                        row_names(j),
                        row_names(k),
                        Num(-(rhs[j] + rhs[k]) / h.row(j).norm())
                    ));
                }
            }
        }
        detail.push_str(&format!(
            "the constraints would have to be relaxed by {:.6} (Euclidean distance) to admit a point",
            Num(-t)
        ));
        return Err(DesignError::TighteningEmpties {
            set: name.to_string(),
            detail,
        });
    }
    Ok(())
}

/// The error for a part `what` of the design of `controller` that does not fit the problem.
pub(super) fn unfit(controller: &str, what: &str, reason: String) -> DesignError {
    DesignError::Settings {
        key: format!("{controller}: {what}"),
        reason,
    }
}

/// Checks a vector's length and that its entries are finite.
pub(super) fn check_vector(
    controller: &str,
    what: &str,
    v: &DVector<f64>,
    len: usize,
    rows: &str,
) -> Result<(), DesignError> {
    if v.len() != len {
        return Err(unfit(
            controller,
            what,
            format!("has length {}, the problem has {len} {rows}", v.len()),
        ));
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err(unfit(
            controller,
            what,
            "contains a NaN or infinite entry".into(),
        ));
    }
    Ok(())
}

/// Checks a matrix's shape and that its entries are finite.
pub(super) fn check_matrix(
    controller: &str,
    what: &str,
    m: &DMatrix<f64>,
    shape: (Option<usize>, Option<usize>),
) -> Result<(), DesignError> {
    let bad_rows = shape.0.is_some_and(|r| r != m.nrows());
    let bad_cols = shape.1.is_some_and(|c| c != m.ncols());
    if bad_rows || bad_cols {
        let dim = |d: Option<usize>| d.map_or("any".to_string(), |d| d.to_string());
        return Err(unfit(
            controller,
            what,
            format!(
                "is {}x{}, expected {}x{}",
                m.nrows(),
                m.ncols(),
                dim(shape.0),
                dim(shape.1)
            ),
        ));
    }
    if m.iter().any(|x| !x.is_finite()) {
        return Err(unfit(
            controller,
            what,
            "contains a NaN or infinite entry".into(),
        ));
    }
    Ok(())
}

/// Checks a family's feedback against the problem: K is m × n, Φ and P are n × n, all finite,
/// Φ = A + BK, and Φ is stable (the terminal set of Section 4.3 and the tubes need ρ(Φ) < 1).
pub(super) fn check_feedback(
    problem: &Problem,
    controller: &str,
    fb: &FeedbackDesign,
) -> Result<(), DesignError> {
    let (n, m) = (problem.model.n_states(), problem.model.n_inputs());
    check_matrix(controller, "feedback K", &fb.k, (Some(m), Some(n)))?;
    check_matrix(controller, "feedback Phi", &fb.phi, (Some(n), Some(n)))?;
    check_matrix(controller, "feedback P", &fb.p, (Some(n), Some(n)))?;
    // The OCP predicts with Φ, the plant moves with A + BK: they must be one matrix.
    let closed = problem.model.a() + problem.model.b() * &fb.k;
    let gap = (&fb.phi - &closed).amax();
    if !(gap <= 1e-9 * (1.0 + closed.amax())) {
        return Err(unfit(
            controller,
            "feedback Phi",
            format!("differs from A + BK by {} (largest entry)", Num(gap)),
        ));
    }
    let rho = crate::linalg::spectral_radius(&fb.phi);
    if !(rho < 1.0) {
        return Err(DesignError::FeedbackNotStabilizing {
            key: "feedback Phi".into(),
            rho,
        });
    }
    Ok(())
}

/// Checks a specification (and the tubes and RPI set given with it) against the problem: back-offs for
/// the steps 0..=N + N̂ with one entry per constraint row, finite; an initial set over R^n; the
/// recursive tubes' vectors likewise. What it lets through is safe to build the OCP from; the
/// sets' emptiness is checked by the design itself.
pub(super) fn check_spec(
    problem: &Problem,
    controller: &str,
    spec: &TrackingSpec,
    tubes: Option<&Tubes>,
    rpi: Option<&RpiSet>,
) -> Result<(), DesignError> {
    let c = &problem.constraints;
    let s = &problem.controller;
    let shape = SpecShape {
        controller,
        n: problem.model.n_states(),
        rx: c.h.nrows(),
        ru: c.g.nrows(),
        need: s.horizon + s.terminal.terminal_horizon + 1,
    };
    shape.steps("state_backoff", &spec.state_backoff, Rows::State)?;
    shape.steps("input_backoff", &spec.input_backoff, Rows::Input)?;
    shape.vector("state_bar", &spec.state_bar, Rows::State)?;
    shape.vector("input_bar", &spec.input_bar, Rows::Input)?;
    if let Some(set) = &spec.initial_set {
        shape.initial_set(set)?;
    }
    if let Some((_, r)) = &spec.recursion {
        shape.recursion(r)?;
    }
    if let Some(t) = tubes {
        shape.steps("tubes eta", &t.eta, Rows::State)?;
        shape.steps("tubes mu", &t.mu, Rows::Input)?;
        shape.vector("tubes eta_bar", &t.eta_bar, Rows::State)?;
        shape.vector("tubes mu_bar", &t.mu_bar, Rows::Input)?;
    }
    if let Some(e) = rpi {
        shape.rpi(e)?;
    }
    Ok(())
}

/// Which constraint rows a vector of a specification has one entry per.
#[derive(Clone, Copy)]
enum Rows {
    /// The rows of the state constraints H x ≤ h.
    State,
    /// The rows of the input constraints G u ≤ g.
    Input,
}

/// The dimensions a specification's parts must have, and the controller the messages name.
struct SpecShape<'a> {
    /// The controller's name, for the messages.
    controller: &'a str,
    /// The state dimension.
    n: usize,
    /// The number of state constraint rows.
    rx: usize,
    /// The number of input constraint rows.
    ru: usize,
    /// The prediction steps 0..=N + N_hat that need a back-off each.
    need: usize,
}

impl SpecShape<'_> {
    /// The length and the words of a row family.
    fn rows(&self, rows: Rows) -> (usize, &'static str) {
        match rows {
            Rows::State => (self.rx, "state constraint rows"),
            Rows::Input => (self.ru, "input constraint rows"),
        }
    }

    /// One vector with an entry per row of `rows`.
    fn vector(&self, what: &str, v: &DVector<f64>, rows: Rows) -> Result<(), DesignError> {
        let (len, words) = self.rows(rows);
        check_vector(self.controller, what, v, len, words)
    }

    /// One back-off per prediction step, each with an entry per row of `rows`.
    fn steps(&self, what: &str, vs: &[DVector<f64>], rows: Rows) -> Result<(), DesignError> {
        let need = self.need;
        if vs.len() < need {
            return Err(unfit(
                self.controller,
                what,
                format!(
                    "has {} entries, back-offs for the prediction steps 0..=N + N_hat ({need}) are needed",
                    vs.len()
                ),
            ));
        }
        let (len, words) = self.rows(rows);
        for (i, v) in vs.iter().enumerate() {
            check_vector(self.controller, &format!("{what}[{i}]"), v, len, words)?;
        }
        Ok(())
    }

    /// The initial set's halfspaces or generators.
    fn initial_set(&self, set: &InitialSet) -> Result<(), DesignError> {
        let (controller, n) = (self.controller, self.n);
        match set {
            InitialSet::Halfspaces { h, rhs } => {
                check_matrix(controller, "initial_set H", h, (None, Some(n)))?;
                check_vector(controller, "initial_set rhs", rhs, h.nrows(), "rows of H")
            }
            InitialSet::Generators {
                matrix,
                block_a,
                block_b,
            } => {
                check_matrix(
                    controller,
                    "initial_set generators",
                    matrix,
                    (Some(n), None),
                )?;
                if matrix.ncols() == 0 || matrix.ncols() % n != 0 {
                    return Err(unfit(
                        controller,
                        "initial_set generators",
                        format!(
                            "has {} columns, a positive multiple of n = {n} is needed",
                            matrix.ncols()
                        ),
                    ));
                }
                check_matrix(controller, "initial_set block_a", block_a, (None, Some(n)))?;
                check_vector(
                    controller,
                    "initial_set block_b",
                    block_b,
                    block_a.nrows(),
                    "rows of block_a",
                )
            }
        }
    }

    /// The recursive tubes' sequences, limits, floors and exact steps.
    fn recursion(&self, r: &RecursiveTubes) -> Result<(), DesignError> {
        self.steps("recursive tau", &r.eta, Rows::State)?;
        self.steps("recursive mu", &r.mu, Rows::Input)?;
        self.steps("recursive step_x", &r.step_x, Rows::State)?;
        self.steps("recursive step_u", &r.step_u, Rows::Input)?;
        self.vector("recursive tau_bar", &r.eta_bar, Rows::State)?;
        self.vector("recursive mu_bar", &r.mu_bar, Rows::Input)?;
        self.vector("recursive floor_state", &r.eta_floor, Rows::State)?;
        self.vector("recursive floor_input", &r.mu_floor, Rows::Input)?;
        if r.exact_steps != self.need - 1 {
            return Err(unfit(
                self.controller,
                "recursive exact_steps",
                format!(
                    "is {}, N + N_hat = {} is needed",
                    r.exact_steps,
                    self.need - 1
                ),
            ));
        }
        Ok(())
    }

    /// The RPI set's halfspaces, generators and bounding box.
    fn rpi(&self, e: &RpiSet) -> Result<(), DesignError> {
        let (controller, n) = (self.controller, self.n);
        check_matrix(controller, "rpi H", &e.h_mat, (None, Some(n)))?;
        check_vector(controller, "rpi h", &e.h_vec, e.h_mat.nrows(), "rows of H")?;
        if let Some(g) = &e.generators {
            check_matrix(controller, "rpi generators", &g.matrix, (Some(n), None))?;
            check_matrix(controller, "rpi block_A", &g.block_a, (None, Some(n)))?;
            check_vector(
                controller,
                "rpi block_b",
                &g.block_b,
                g.block_a.nrows(),
                "rows of block_A",
            )?;
        }
        if e.bounding_box.lower().len() != n {
            return Err(unfit(
                controller,
                "rpi bounding_box",
                format!(
                    "has dimension {}, n = {n} is needed",
                    e.bounding_box.lower().len()
                ),
            ));
        }
        Ok(())
    }
}

/// Checks that the tightened sets of a set of back-offs keep a point (`symbol` names them in
/// the messages: eta or tau).
pub(super) fn check_backoffs(
    c: &crate::design::Constraints,
    symbol: &str,
    state: &[DVector<f64>],
    input: &[DVector<f64>],
    state_bar: &DVector<f64>,
    input_bar: &DVector<f64>,
    need: usize,
) -> Result<(), DesignError> {
    for i in 1..need {
        check_nonempty(
            &format!("Z_{i} = {{z : H z <= f - {symbol}_{i}}}"),
            &c.h,
            &(&c.f - &state[i]),
            &xnames(c),
        )?;
        check_nonempty(
            &format!("V_{i} = {{v : G v <= g - mu_{i}}}"),
            &c.g,
            &(&c.g_rhs - &input[i]),
            &uname,
        )?;
    }
    check_nonempty(
        "V_0 = {v : G v <= g - mu_0}",
        &c.g,
        &(&c.g_rhs - &input[0]),
        &uname,
    )?;
    check_nonempty(
        &format!("Z_bar = {{z : H z <= f - {symbol}_bar}}"),
        &c.h,
        &(&c.f - state_bar),
        &xnames(c),
    )?;
    check_nonempty(
        "V_bar = {v : G v <= g - mu_bar}",
        &c.g,
        &(&c.g_rhs - input_bar),
        &uname,
    )
}

/// The row names used in emptiness messages (the region's rows by the region).
pub(super) fn xnames(c: &crate::design::Constraints) -> impl Fn(usize) -> String + '_ {
    move |j| c.state_row_name(j)
}
pub(super) fn uname(j: usize) -> String {
    format!("constraints.input row {j}")
}

/// Checks that every set tightened by a specification keeps a point: the back-offs' sets of
/// every step (with the recursive tubes, the plain tubes' first, so that a set they already
/// empty is reported as such) and, for the first-step constraint, the certificate plan's.
pub(super) fn check_tightened(
    problem: &Problem,
    name: &str,
    spec: &TrackingSpec,
    tubes: Option<&Tubes>,
) -> Result<(), DesignError> {
    let c = &problem.constraints;
    let n_horizon = problem.controller.horizon;
    let need = n_horizon + problem.controller.terminal.terminal_horizon + 1;
    // Every tightened set must keep a point.
    let symbol = match &spec.recursion {
        Some((Recursion::Recursive, _)) => "tau",
        _ => "eta",
    };
    // With the recursive tubes, a set the plain tubes already empty is reported as such.
    if let (Some((Recursion::Recursive, _)), Some(t)) = (&spec.recursion, &tubes) {
        check_backoffs(c, "eta", &t.eta, &t.mu, &t.eta_bar, &t.mu_bar, need)?;
    }
    check_backoffs(
        c,
        symbol,
        &spec.state_backoff,
        &spec.input_backoff,
        &spec.state_bar,
        &spec.input_bar,
        need,
    )
    .map_err(|e| recursion_context(name, spec, Recursion::Recursive, e))?;
    if let Some((Recursion::FirstStep, rec)) = &spec.recursion {
        let fit = || -> Result<(), DesignError> {
            check_backoffs(c, "tau", &rec.eta, &rec.mu, &rec.eta_bar, &rec.mu_bar, need)?;
            // The certificate plan's own rows, moved by one step of Δ.
            for i in 0..n_horizon {
                if i >= 1 {
                    check_nonempty(
                        &format!("the certificate's Z_{i} = {{z : H z <= f - tau_{i} - sigma_Delta(Phi'^{i} h)}}"),
                        &c.h,
                        &(&c.f - &rec.eta[i] - &rec.step_x[i]),
                        &xnames(c),
                    )?;
                }
                check_nonempty(
                    &format!("the certificate's V_{i} = {{v : G v <= g - mu_{i} - sigma_Delta(Phi'^{i} K' g)}}"),
                    &c.g,
                    &(&c.g_rhs - &rec.mu[i] - &rec.step_u[i]),
                    &uname,
                )?;
            }
            Ok(())
        };
        fit().map_err(|e| recursion_context(name, spec, Recursion::FirstStep, e))?;
    }
    Ok(())
}
