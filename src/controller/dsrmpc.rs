//! The deterministic-stochastic robust MPC (DS-RMPC) of the paper: the OCP (17) with the
//! probabilistic tubes of Proposition 2 and (15), the terminal set for tracking of Section 4.3,
//! and the offset-free setpoint shift (20) driven by a disturbance estimator (21)/(22).

use std::sync::Arc;
use std::time::Instant;

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use super::{Controller, ControllerError, InputProjector, StepReport, StepStatus};
use crate::design::{
    feedback_design, offset_matrix, DesignError, FeedbackDesign, OffsetCorrection, Problem,
};
use crate::estimator::{
    DisturbanceEstimator, Estimator, EstimatorSettings, FilterEstimator, KalmanEstimator,
    NoEstimator,
};
use crate::qp::{Affine, ClarabelQp, CondensedQp, QpSolver, QpStatus};
use crate::sets::{solve_lp, LpOutcome, SupportFunction};
use crate::target::TargetCalculator;
use crate::terminal::{terminal_set, TerminalInput, TerminalSet};
use crate::tightening::{probabilistic_tubes, TubeInput, Tubes};

/// Everything DS-RMPC computes offline.
#[derive(Debug, Clone, Serialize)]
pub struct DsrmpcDesign {
    /// K, Φ, P, ρ(Φ).
    pub feedback: FeedbackDesign,
    /// The tubes η_i, μ_i and their bounds.
    pub tubes: Tubes,
    /// Z_f^e over (z_N, θ̃).
    pub terminal: TerminalSet,
    /// The condensed OCP (17) in y = (c_0, …, c_{N−1}, θ̃) with parameter p = (x_k, θ_k).
    pub qp: CondensedQp,
    /// T of (16).
    pub offset_weight: DMatrix<f64>,
    /// The gain F of the unconstrained OCP, u = F x + F_θ θ (for the offset correction).
    pub unconstrained_gain: DMatrix<f64>,
    /// G_off of the setpoint shift s = s_des − G_off d̂ (20).
    pub offset_gain: DMatrix<f64>,
    /// N.
    pub horizon: usize,
    #[serde(skip)]
    target: TargetCalculator,
    #[serde(skip)]
    problem: Problem,
}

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
    let mut a = DMatrix::zeros(r + 1, n + 1);
    let mut b = DVector::zeros(r + 1);
    for j in 0..r {
        a.view_mut((j, 0), (1, n)).copy_from(&h.row(j));
        a[(j, n)] = h.row(j).norm();
        b[j] = rhs[j];
    }
    a[(r, n)] = 1.0;
    b[r] = 1.0;
    let mut c = DVector::zeros(n + 1);
    c[n] = -1.0;
    let out = solve_lp(&c, &a, &b).map_err(|e| DesignError::Set {
        context: format!("emptiness check of {name}"),
        source: e,
    })?;
    let t = match out {
        LpOutcome::Optimal { value, .. } => -value,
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
                        -(rhs[j] + rhs[k]) / h.row(j).norm()
                    ));
                }
            }
        }
        detail.push_str(&format!(
            "the constraints would have to be relaxed by {:.6} (Euclidean distance) to admit a point",
            -t
        ));
        return Err(DesignError::TighteningEmpties {
            set: name.to_string(),
            detail,
        });
    }
    Ok(())
}

impl DsrmpcDesign {
    /// The offline design of DS-RMPC for `problem`.
    pub fn new(problem: &Problem) -> Result<Self, DesignError> {
        let s = &problem.controller;
        let model = &problem.model;
        let (n, m) = (model.n_states(), model.n_inputs());
        let n_horizon = s.horizon;
        if n_horizon == 0 {
            return Err(DesignError::Settings {
                key: "controller.horizon".into(),
                reason: "must be at least 1".into(),
            });
        }
        let fb = feedback_design(problem)?;
        let target = TargetCalculator::new(model, &s.r)?;
        let nt = target.dim();
        let c = &problem.constraints;
        let n_hat = s.terminal.terminal_horizon;
        let d_box = problem.d_set.bounding_box().map_err(|e| DesignError::Set {
            context: "bounding box of D".into(),
            source: e,
        })?;
        let d_radius = d_box
            .lower()
            .iter()
            .zip(d_box.upper().iter())
            .map(|(l, u)| l.abs().max(u.abs()).powi(2))
            .sum::<f64>()
            .sqrt();
        s.tightening.validate("controller.tightening")?;
        let tubes = probabilistic_tubes(
            &TubeInput {
                phi: &fb.phi,
                k: &fb.k,
                h: &c.h,
                eps_x: &c.eps_x,
                g: &c.g,
                eps_u: c.eps_u,
                d_set: &problem.d_set as &dyn SupportFunction,
                d_radius,
                w: &problem.w,
                exact_steps: n_horizon + n_hat,
            },
            &s.tightening,
        )?;
        // Every tightened set must keep a point.
        let xname = |j: usize| format!("constraints.state[{j}]");
        let uname = |j: usize| format!("constraints.input row {j}");
        for i in 1..=(n_horizon + n_hat) {
            check_nonempty(
                &format!("Z_{i} = {{z : H z <= f - eta_{i}}}"),
                &c.h,
                &(&c.f - &tubes.eta[i]),
                &xname,
            )?;
            check_nonempty(
                &format!("V_{i} = {{v : G v <= g - mu_{i}}}"),
                &c.g,
                &(&c.g_rhs - &tubes.mu[i]),
                &uname,
            )?;
        }
        check_nonempty(
            "Z_bar = {z : H z <= f - eta_bar}",
            &c.h,
            &(&c.f - &tubes.eta_bar),
            &xname,
        )?;
        check_nonempty(
            "V_bar = {v : G v <= g - mu_bar}",
            &c.g,
            &(&c.g_rhs - &tubes.mu_bar),
            &uname,
        )?;
        let eta_mode2: Vec<DVector<f64>> = (0..n_hat)
            .map(|j| tubes.eta[n_horizon + j].clone())
            .collect();
        let mu_mode2: Vec<DVector<f64>> = (0..n_hat)
            .map(|j| tubes.mu[n_horizon + j].clone())
            .collect();
        let terminal = terminal_set(
            &TerminalInput {
                phi: &fb.phi,
                k: &fb.k,
                h: &c.h,
                f: &c.f,
                g: &c.g,
                g_rhs: &c.g_rhs,
                mx: target.mx(),
                mu: target.mu(),
                eta_mode2: &eta_mode2,
                mu_mode2: &mu_mode2,
                eta_bar: &tubes.eta_bar,
                mu_bar: &tubes.mu_bar,
            },
            &s.terminal,
        )?;
        let t_weight = match &s.offset_weight {
            Some(t) => t.clone(),
            None => &fb.p * 100.0,
        };

        // Condensed OCP (17).
        let ny = n_horizon * m + nt;
        let np = n + nt;
        let x = Affine::p_block(0, n, ny, np);
        let theta = Affine::p_block(n, nt, ny, np);
        let theta_t = Affine::y_block(n_horizon * m, nt, ny, np);
        let x_t = theta_t.premul(target.mx());
        let u_t = theta_t.premul(target.mu());
        let x_bar = theta.premul(target.mx());
        let mut residuals = Vec::new();
        let mut constraints = Vec::new();
        let mut z = x.clone();
        for i in 0..n_horizon {
            let ci = Affine::y_block(i * m, m, ny, np);
            let v = z.premul(&fb.k).add(&ci);
            residuals.push((z.sub(&x_t), s.q.clone()));
            residuals.push((v.sub(&u_t), s.r.clone()));
            if i >= 1 {
                constraints.push((z.premul(&c.h), &c.f - &tubes.eta[i]));
            }
            constraints.push((v.premul(&c.g), &c.g_rhs - &tubes.mu[i]));
            z = z.premul(&fb.phi).add(&ci.premul(model.b()));
        }
        residuals.push((z.sub(&x_t), fb.p.clone()));
        residuals.push((x_bar.sub(&x_t), t_weight.clone()));
        let zt = Affine::vstack(&[z.clone(), theta_t.clone()], ny, np);
        constraints.push((zt.premul(&terminal.a), terminal.b.clone()));
        let qp = CondensedQp::build(&residuals, &constraints, ny, np);

        // The unconstrained closed-loop gain u = F x + F_θ θ, for the offset correction.
        let umap = qp
            .unconstrained_map()
            .ok_or_else(|| DesignError::Settings {
                key: "controller".into(),
                reason: "the OCP Hessian is singular (check R > 0 and T > 0)".into(),
            })?;
        let unconstrained_gain = &fb.k + umap.view((0, 0), (m, n));
        let offset_gain = match s.offset_correction {
            OffsetCorrection::ClosedLoop => offset_matrix(model, &unconstrained_gain)?,
            OffsetCorrection::Lqr => offset_matrix(model, &fb.k)?,
        };
        Ok(Self {
            feedback: fb,
            tubes,
            terminal,
            qp,
            offset_weight: t_weight,
            unconstrained_gain,
            offset_gain,
            horizon: n_horizon,
            target,
            problem: problem.clone(),
        })
    }

    /// The target calculator (8).
    pub fn target(&self) -> &TargetCalculator {
        &self.target
    }

    /// The problem this design was made for.
    pub fn problem(&self) -> &Problem {
        &self.problem
    }

    /// Builds the estimator chosen in the settings.
    pub fn estimator(&self) -> Result<Estimator, DesignError> {
        let model = &self.problem.model;
        Ok(match &self.problem.controller.estimator {
            EstimatorSettings::Kalman {
                disturbance_variance,
                measurement_variance,
            } => Estimator::Kalman(
                KalmanEstimator::new(
                    model.a(),
                    model.b(),
                    self.problem.w.second_moment(),
                    *disturbance_variance,
                    *measurement_variance,
                )
                .map_err(|e| DesignError::Linalg {
                    context: "Kalman gains of the estimator (21)".into(),
                    source: e,
                })?,
            ),
            EstimatorSettings::Filter { lambda } => {
                Estimator::Filter(FilterEstimator::new(model.a(), model.b(), *lambda))
            }
            EstimatorSettings::None => Estimator::None(NoEstimator::new(model.n_states())),
        })
    }
}

/// The online DS-RMPC controller: the law (18) `u_k = K x_k + c*_{0|k}`.
pub struct Dsrmpc {
    design: Arc<DsrmpcDesign>,
    solver: Box<dyn QpSolver>,
    estimator: Estimator,
    projector: InputProjector,
    p: DVector<f64>,
    q: DVector<f64>,
    b: DVector<f64>,
    y: DVector<f64>,
    y_prev: DVector<f64>,
    has_prev: bool,
    s: DVector<f64>,
    theta: DVector<f64>,
    tail: DVector<f64>,
}

impl Dsrmpc {
    /// A controller instance with the Clarabel backend.
    pub fn new(design: Arc<DsrmpcDesign>) -> Result<Self, ControllerError> {
        let solver = ClarabelQp::new(&design.qp.hessian, &design.qp.a)
            .map_err(|e| ControllerError::Setup(e.to_string()))?;
        Self::with_solver(design, Box::new(solver))
    }

    /// A controller instance with the given QP backend (set up for `design.qp`).
    pub fn with_solver(
        design: Arc<DsrmpcDesign>,
        solver: Box<dyn QpSolver>,
    ) -> Result<Self, ControllerError> {
        let estimator = design
            .estimator()
            .map_err(|e| ControllerError::Setup(e.to_string()))?;
        let c = &design.problem.constraints;
        let projector = InputProjector::new(&c.g, &c.g_rhs)
            .map_err(|e| ControllerError::Setup(e.to_string()))?;
        let (ny, nc) = (design.qp.n_variables(), design.qp.n_constraints());
        let np = design.qp.f.ncols();
        let (p_out, m) = (
            design.problem.model.n_outputs(),
            design.problem.model.n_inputs(),
        );
        let nt = design.target.dim();
        Ok(Self {
            solver,
            estimator,
            projector,
            p: DVector::zeros(np),
            q: DVector::zeros(ny),
            b: DVector::zeros(nc),
            y: DVector::zeros(ny),
            y_prev: DVector::zeros(ny),
            has_prev: false,
            s: DVector::zeros(p_out),
            theta: DVector::zeros(nt),
            tail: DVector::zeros(m),
            design,
        })
    }

    /// The design.
    pub fn design(&self) -> &DsrmpcDesign {
        &self.design
    }

    /// The last optimal (or shifted) decision vector (c_0, …, c_{N−1}, θ̃).
    pub fn plan(&self) -> &DVector<f64> {
        &self.y_prev
    }
}

impl Controller for Dsrmpc {
    fn name(&self) -> &'static str {
        "dsrmpc"
    }

    fn reset(&mut self, x0: &DVector<f64>) {
        self.estimator.reset(x0);
        self.has_prev = false;
        self.y_prev.fill(0.0);
    }

    fn step(
        &mut self,
        x: &DVector<f64>,
        setpoint: &DVector<f64>,
        u: &mut DVector<f64>,
    ) -> Result<StepReport, ControllerError> {
        let t0 = Instant::now();
        let d = &self.design;
        let model = &d.problem.model;
        let (n, m) = (model.n_states(), model.n_inputs());
        if x.len() != n {
            return Err(ControllerError::Dimension {
                what: "state",
                expected: n,
                found: x.len(),
            });
        }
        if setpoint.len() != self.s.len() {
            return Err(ControllerError::Dimension {
                what: "setpoint",
                expected: self.s.len(),
                found: setpoint.len(),
            });
        }
        if u.len() != m {
            return Err(ControllerError::Dimension {
                what: "input",
                expected: m,
                found: u.len(),
            });
        }
        // (20): shift the setpoint by the estimated disturbance's effect on the mean output.
        let d_hat = self.estimator.observe(x);
        self.s.copy_from(setpoint);
        self.s.gemv(-1.0, &d.offset_gain, d_hat, 1.0);
        d.target.theta_into(&self.s, &mut self.theta);
        self.p.rows_mut(0, n).copy_from(x);
        self.p.rows_mut(n, self.theta.len()).copy_from(&self.theta);
        d.qp.online_data(&self.p, &mut self.q, &mut self.b);
        let qp_status = self.solver.solve(&self.q, &self.b, &mut self.y);
        let status = if qp_status == QpStatus::Solved {
            u.gemv(1.0, &d.feedback.k, x, 0.0);
            *u += self.y.rows(0, m);
            self.y_prev.copy_from(&self.y);
            self.has_prev = true;
            StepStatus::Optimal
        } else {
            // Fallback: the shifted previous plan with the tube feedback, projected onto U.
            let nh = d.horizon;
            let nt = self.theta.len();
            if self.has_prev {
                let theta_prev = self.y_prev.rows(nh * m, nt).into_owned();
                let (xt, ut) = d.target.steady_state(&theta_prev);
                // mode-2 input offset c_N = ũ − K x̃
                self.tail.copy_from(&ut);
                self.tail.gemv(-1.0, &d.feedback.k, &xt, 1.0);
                for i in 0..nh.saturating_sub(1) {
                    let next = self.y_prev.rows((i + 1) * m, m).into_owned();
                    self.y_prev.rows_mut(i * m, m).copy_from(&next);
                }
                self.y_prev.rows_mut((nh - 1) * m, m).copy_from(&self.tail);
                u.gemv(1.0, &d.feedback.k, x, 0.0);
                *u += self.y_prev.rows(0, m);
            } else {
                let (xb, ub) = d.target.steady_state(&self.theta);
                u.copy_from(&ub);
                u.gemv(1.0, &d.feedback.k, &(x - xb), 1.0);
            }
            self.projector.project(u);
            StepStatus::Fallback
        };
        self.estimator.apply(u);
        Ok(StepReport {
            status,
            qp_status,
            solve_time: t0.elapsed(),
        })
    }
}
