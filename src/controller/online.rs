//! The online step of a tracking MPC: the setpoint shift (20), the QP data for x_k, the solve,
//! the law (18) and the fallback policy, over buffers made once.

use std::sync::Arc;
use std::time::Instant;

use nalgebra::{DMatrix, DVector};

use super::design::TrackingDesign;
use super::{Controller, ControllerError, InputProjector, StepReport, StepStatus};
use crate::estimator::DisturbanceEstimator;
use crate::linalg::{add_mat_vec, mat_vec};
use crate::qp::{ActiveSetQp, ActiveSetSettings, ClarabelQp, QpBackend, QpSolver, QpStatus};

/// The online controller: the law (18) `u_k = K x_k + c*_{0|k}` (for tube MPC this equals
/// `K(x_k − z_0*) + v_0*`).
///
/// ```
/// use std::sync::Arc;
/// use dsmpc::controller::{Controller, ControllerKind, StepStatus, TrackingDesign, TrackingMpc};
/// use dsmpc::scenario::Scenario;
/// use nalgebra::{dvector, DVector};
///
/// let problem = Scenario::default_dcdc()?.problem;
/// let design = Arc::new(TrackingDesign::new(&problem, ControllerKind::Smpc)?);
/// let mut mpc = TrackingMpc::new(design)?;
/// let (x, setpoint, mut u) = (dvector![2.5, 2.8], dvector![0.0], DVector::zeros(1));
/// mpc.reset(&x)?;
/// let report = mpc.step(&x, &setpoint, &mut u)?;
/// assert_eq!(report.status, StepStatus::Optimal);
/// assert!(u[0].abs() <= 0.8);
/// // A state of the wrong length is an error, not a panic.
/// assert!(mpc.step(&dvector![1.0], &setpoint, &mut u).is_err());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct TrackingMpc {
    design: Arc<TrackingDesign>,
    solver: Box<dyn QpSolver + Send>,
    /// Clarabel as the backup of the active-set solver, built on first use (its setup costs
    /// ~100 µs, more than thousands of fast solves).
    backup: Option<Box<dyn QpSolver + Send>>,
    use_backup: bool,
    /// The estimator of d for the setpoint shift (20): the design's ([`TrackingDesign::estimator`])
    /// unless the user gave one ([`TrackingMpcBuilder::estimator`]).
    estimator: Box<dyn DisturbanceEstimator + Send>,
    /// Whether the estimate is checked for NaN and infinite entries (a user's estimator).
    check_estimate: bool,
    /// The projection onto U of the fallback policy and of the safe input.
    projector: InputProjector,
    ws: StepWorkspace,
}

/// Every buffer the online step writes, sized once for a design: per step only these change,
/// from x_k, the setpoint and the previous plan. The order in which [`TrackingMpc`]'s step
/// fills them is the step's algorithm: `s` (the shifted setpoint (20)), `theta` (its target),
/// `p` = (x_k, θ), the QP data `q`, `b` from `p`, the solution `y`, then `u` from `y` and x_k
/// (or, in the fallback, from the shifted `y_prev` with `xs` and `tail`).
#[derive(Debug, Clone)]
struct StepWorkspace {
    /// The QP's parameter (x_k, θ_k).
    p: DVector<f64>,
    /// The QP's linear cost for `p`.
    q: DVector<f64>,
    /// The QP's right-hand side for `p`.
    b: DVector<f64>,
    /// The QP's solution (\[z_0 or ξ,\] c_0, …, c_{N−1}, θ̃\[, certificate\]).
    y: DVector<f64>,
    /// The last optimal (or shifted) plan, the fallback's candidate.
    y_prev: DVector<f64>,
    /// Whether `y_prev` holds a plan.
    has_prev: bool,
    /// The tracked setpoint s = s_des − G_off d̂ (20).
    s: DVector<f64>,
    /// The target parameter θ of `s`.
    theta: DVector<f64>,
    /// The fallback's appended input offset c_N.
    tail: DVector<f64>,
    /// The fallback's state buffer (the previous steady state, or x_k − x̄).
    xs: DVector<f64>,
    /// z_0 of the last optimal plan (robust tube MPC), see [`Controller::nominal_state`].
    z0: DVector<f64>,
    /// Whether `z0` belongs to the last step's plan.
    z0_valid: bool,
}

impl StepWorkspace {
    fn new(design: &TrackingDesign) -> Self {
        let (ny, nc) = (design.qp.n_variables(), design.qp.n_constraints());
        let model = &design.problem.model;
        let (n, m, p_out) = (model.n_states(), model.n_inputs(), model.n_outputs());
        Self {
            p: DVector::zeros(design.qp.f.ncols()),
            q: DVector::zeros(ny),
            b: DVector::zeros(nc),
            y: DVector::zeros(ny),
            y_prev: DVector::zeros(ny),
            has_prev: false,
            s: DVector::zeros(p_out),
            theta: DVector::zeros(design.target.dim()),
            tail: DVector::zeros(m),
            xs: DVector::zeros(n),
            z0: DVector::zeros(n),
            z0_valid: false,
        }
    }
}

/// How [`TrackingMpc::builder`] sets up a controller: the QP backend (or a solver of the
/// user's) and the estimator of d (the design's, or the user's).
///
/// ```
/// use std::sync::Arc;
/// use dsmpc::controller::{ControllerKind, TrackingDesign, TrackingMpc};
/// use dsmpc::qp::QpBackend;
/// use dsmpc::scenario::Scenario;
///
/// let problem = Scenario::default_dcdc()?.problem;
/// let design = Arc::new(TrackingDesign::new(&problem, ControllerKind::Dsrmpc)?);
/// let mpc = TrackingMpc::builder(design).backend(QpBackend::Clarabel).build()?;
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct TrackingMpcBuilder {
    design: Arc<TrackingDesign>,
    backend: QpBackend,
    solver: Option<Box<dyn QpSolver + Send>>,
    estimator: Option<Box<dyn DisturbanceEstimator + Send>>,
}

impl TrackingMpcBuilder {
    /// The QP backend (default [`QpBackend::ActiveSet`]: the active-set solver; a solve that
    /// fails — iteration cap or numerical trouble, not certified infeasibility — is repeated
    /// with Clarabel before the fallback policy is used). Replaced by [`Self::solver`].
    pub fn backend(mut self, backend: QpBackend) -> Self {
        self.backend = backend;
        self
    }

    /// A QP solver of the user's, set up for the design's QP (`design.qp`: its Hessian and
    /// constraint matrix), in place of the backend; it gets no backup. `Send`, so that the
    /// controller can move to the thread that runs the loop.
    pub fn solver(mut self, solver: Box<dyn QpSolver + Send>) -> Self {
        self.solver = Some(solver);
        self
    }

    /// A user's estimator of d in place of the one of the design's settings (the Kalman
    /// estimator (21), the filter (22) or none). The estimate enters the law through the
    /// setpoint shift s = s_des − G_off d̂ (20), so it has no effect on a design that does not
    /// estimate d (stochastic, robust tube and nominal MPC: G_off = 0), although the estimator
    /// is still called. See [`DisturbanceEstimator`] for what the estimator must do. A step
    /// whose estimate has the wrong length returns [`ControllerError::Dimension`]; one whose
    /// estimate has a NaN or infinite entry although the measured state is finite returns
    /// [`ControllerError::NonFinite`] (once the state itself is not finite, the loop has
    /// diverged and the step goes on, as with the built-ins, for the closed-loop statistics
    /// to count it). Either way the input is left alone and [`DisturbanceEstimator::apply`]
    /// is not called.
    pub fn estimator(mut self, estimator: Box<dyn DisturbanceEstimator + Send>) -> Self {
        self.estimator = Some(estimator);
        self
    }

    /// The controller, its buffers made for the design: [`ControllerError::Design`] when the
    /// design's public fields do not fit together (the shapes the online step relies on),
    /// [`ControllerError::Setup`] when the backend cannot be set up for the design's QP or U
    /// cannot be projected onto.
    pub fn build(self) -> Result<TrackingMpc, ControllerError> {
        let design = self.design;
        check_shapes(&design)?;
        let setup = ControllerError::Setup;
        let (solver, use_backup): (Box<dyn QpSolver + Send>, bool) =
            match (self.solver, self.backend) {
                (Some(s), _) => (s, false),
                (None, QpBackend::Clarabel) => (
                    Box::new(ClarabelQp::new(&design.qp.hessian, &design.qp.a).map_err(setup)?),
                    false,
                ),
                (None, QpBackend::ActiveSet) => (
                    Box::new(
                        ActiveSetQp::new(
                            &design.qp.hessian,
                            &design.qp.a,
                            ActiveSetSettings::default(),
                        )
                        .map_err(setup)?,
                    ),
                    true,
                ),
            };
        let c = &design.problem.constraints;
        let projector = InputProjector::new(&c.g, &c.g_rhs)?;
        let check_estimate = self.estimator.is_some();
        let estimator = match self.estimator {
            Some(e) => e,
            None => Box::new(design.estimator()),
        };
        Ok(TrackingMpc {
            solver,
            backup: None,
            use_backup,
            estimator,
            check_estimate,
            projector,
            ws: StepWorkspace::new(&design),
            design,
        })
    }
}

/// Checks the shapes the online step relies on among a design's public fields (which a user
/// may change on a clone): the condensed QP's blocks against each other and against the state
/// and θ, K, G_off, the plan's layout (c_offset, horizon) and the z_0 map.
fn check_shapes(d: &TrackingDesign) -> Result<(), ControllerError> {
    let bad = |field: &'static str, reason: String| Err(ControllerError::Design { field, reason });
    let model = &d.problem.model;
    let (n, m, p_out, nt) = (
        model.n_states(),
        model.n_inputs(),
        model.n_outputs(),
        d.target.dim(),
    );
    let qp = &d.qp;
    let (ny, nc, np) = (qp.hessian.nrows(), qp.a.nrows(), qp.f.ncols());
    let shape = |a: &DMatrix<f64>| format!("is {}x{}", a.nrows(), a.ncols());
    if qp.hessian.ncols() != ny {
        return bad("qp.hessian", format!("{}, not square", shape(&qp.hessian)));
    }
    if qp.a.ncols() != ny {
        return bad(
            "qp.a",
            format!(
                "{}, the QP has {ny} variables (qp.hessian {})",
                shape(&qp.a),
                shape(&qp.hessian)
            ),
        );
    }
    if qp.b0.len() != nc {
        return bad(
            "qp.b0",
            format!("has {} entries, qp.a {nc} rows", qp.b0.len()),
        );
    }
    if qp.f.nrows() != ny || np < n + nt {
        return bad(
            "qp.f",
            format!(
                "{}, expected {ny} rows (the QP's variables) and at least n + dim θ = {} columns",
                shape(&qp.f),
                n + nt
            ),
        );
    }
    if qp.e.nrows() != nc || qp.e.ncols() != np {
        return bad("qp.e", format!("{}, expected {nc}x{np}", shape(&qp.e)));
    }
    if d.feedback.k.nrows() != m || d.feedback.k.ncols() != n {
        return bad(
            "feedback.k",
            format!("{}, expected {m}x{n}", shape(&d.feedback.k)),
        );
    }
    if d.offset_gain.nrows() != p_out {
        return bad(
            "offset_gain",
            format!(
                "{}, expected {p_out} rows (the outputs)",
                shape(&d.offset_gain)
            ),
        );
    }
    if d.horizon == 0 {
        return bad("horizon", "is 0, at least 1 is needed".into());
    }
    let plan = d
        .horizon
        .checked_mul(m)
        .and_then(|v| v.checked_add(d.c_offset))
        .and_then(|v| v.checked_add(nt));
    if plan.is_none_or(|v| v > ny) {
        return bad(
            "horizon, c_offset",
            format!(
                "({}, {}): c_offset + horizon x m + dim θ exceeds the QP's {ny} variables",
                d.horizon, d.c_offset
            ),
        );
    }
    if let Some(z0) = &d.nominal_start {
        if z0.y.nrows() != n || z0.y.ncols() != ny || z0.p.nrows() != n || z0.p.ncols() != np {
            return bad(
                "nominal_start",
                format!(
                    "has blocks {}x{} and {}x{}, expected {n}x{ny} and {n}x{np}",
                    z0.y.nrows(),
                    z0.y.ncols(),
                    z0.p.nrows(),
                    z0.p.ncols()
                ),
            );
        }
    }
    Ok(())
}

impl TrackingMpc {
    /// A controller for `design` with the default backend and the design's estimator:
    /// `TrackingMpc::builder(design).build()`.
    pub fn new(design: Arc<TrackingDesign>) -> Result<Self, ControllerError> {
        Self::builder(design).build()
    }

    /// Sets up a controller for `design`: the QP backend or a user's solver, a user's
    /// estimator ([`TrackingMpcBuilder`]).
    pub fn builder(design: Arc<TrackingDesign>) -> TrackingMpcBuilder {
        TrackingMpcBuilder {
            design,
            backend: QpBackend::default(),
            solver: None,
            estimator: None,
        }
    }

    /// A controller with the chosen backend.
    #[deprecated(
        since = "0.2.0",
        note = "use `TrackingMpc::builder(design).backend(backend).build()`"
    )]
    pub fn with_backend(
        design: Arc<TrackingDesign>,
        backend: QpBackend,
    ) -> Result<Self, ControllerError> {
        Self::builder(design).backend(backend).build()
    }

    /// A controller with the chosen backend and a user's estimator.
    #[deprecated(
        since = "0.2.0",
        note = "use `TrackingMpc::builder(design).backend(backend).estimator(estimator).build()`"
    )]
    pub fn with_estimator(
        design: Arc<TrackingDesign>,
        backend: QpBackend,
        estimator: Box<dyn DisturbanceEstimator + Send>,
    ) -> Result<Self, ControllerError> {
        Self::builder(design)
            .backend(backend)
            .estimator(estimator)
            .build()
    }

    /// A controller with a user's QP solver.
    #[deprecated(
        since = "0.2.0",
        note = "use `TrackingMpc::builder(design).solver(solver).build()`"
    )]
    pub fn with_solver(
        design: Arc<TrackingDesign>,
        solver: Box<dyn QpSolver + Send>,
    ) -> Result<Self, ControllerError> {
        Self::builder(design).solver(solver).build()
    }

    /// The design.
    pub fn design(&self) -> &TrackingDesign {
        &self.design
    }

    /// The last optimal (or shifted) decision vector (c_0, …, c_{N−1}, θ̃).
    pub fn plan(&self) -> &DVector<f64> {
        &self.ws.y_prev
    }
}

impl Controller for TrackingMpc {
    fn name(&self) -> &str {
        &self.design.name
    }
    fn nominal_state(&self) -> Option<&DVector<f64>> {
        self.ws.z0_valid.then_some(&self.ws.z0)
    }

    fn reset(&mut self, x0: &DVector<f64>) -> Result<(), ControllerError> {
        let n = self.design.problem.model.n_states();
        if x0.len() != n {
            return Err(ControllerError::Dimension {
                what: "x0",
                expected: n,
                found: x0.len(),
            });
        }
        self.estimator.reset(x0);
        self.ws.has_prev = false;
        self.ws.z0_valid = false;
        self.ws.y_prev.fill(0.0);
        // A reset instance behaves exactly like a fresh one (reproducibility).
        self.solver.reset_warm_start();
        Ok(())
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
        if setpoint.len() != self.ws.s.len() {
            return Err(ControllerError::Dimension {
                what: "setpoint",
                expected: self.ws.s.len(),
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
        // The safe input policy (documented on the error): a non-finite measurement or setpoint
        // gets U's Chebyshev centre, and neither the estimator nor the warm start sees it.
        let bad_x = !x.iter().all(|v| v.is_finite());
        if bad_x || !setpoint.iter().all(|v| v.is_finite()) {
            if !self.projector.safe_input(u) {
                // U without a Chebyshev centre (unbounded): the point of U nearest to 0.
                u.fill(0.0);
                self.projector.project(u);
            }
            // The previous plan stays (a later fallback still shifts it); only this step has
            // no plan of its own to report.
            self.ws.z0_valid = false;
            return Err(ControllerError::NonFiniteMeasurement {
                what: if bad_x { "measured state" } else { "setpoint" },
            });
        }
        // (20): shift the setpoint by the estimated disturbance's effect on the mean output.
        let d_hat = self.estimator.observe(x);
        if d_hat.len() != d.offset_gain.ncols() {
            return Err(ControllerError::Dimension {
                what: "estimated disturbance",
                expected: d.offset_gain.ncols(),
                found: d_hat.len(),
            });
        }
        // A user's estimate from a finite measurement must be finite. (The built-ins are linear
        // filters of the measurements: theirs is not finite only once the state has diverged,
        // and the step then goes on as the closed-loop statistics expect, counting it.)
        if self.check_estimate
            && d_hat.iter().any(|v| !v.is_finite())
            && x.iter().all(|v| v.is_finite())
        {
            return Err(ControllerError::NonFinite {
                what: "estimated disturbance",
            });
        }
        self.ws.s.copy_from(setpoint);
        add_mat_vec(
            &d.offset_gain,
            d_hat.as_slice(),
            -1.0,
            self.ws.s.as_mut_slice(),
        );
        d.target.theta_into(&self.ws.s, &mut self.ws.theta);
        self.ws.p.rows_mut(0, n).copy_from(x);
        self.ws
            .p
            .rows_mut(n, self.ws.theta.len())
            .copy_from(&self.ws.theta);
        d.qp.online_data(&self.ws.p, &mut self.ws.q, &mut self.ws.b);
        let mut qp_status = self.solver.solve(&self.ws.q, &self.ws.b, &mut self.ws.y);
        if qp_status == QpStatus::Failed && self.use_backup {
            if self.backup.is_none() {
                if let Ok(c) = ClarabelQp::new(&d.qp.hessian, &d.qp.a) {
                    self.backup = Some(Box::new(c));
                }
            }
            if let Some(b) = self.backup.as_mut() {
                qp_status = b.solve(&self.ws.q, &self.ws.b, &mut self.ws.y);
            }
        }
        let mut clipped = false;
        let status = if qp_status == QpStatus::Solved {
            u.copy_from(&self.ws.y.rows(d.c_offset, m));
            add_mat_vec(&d.feedback.k, x.as_slice(), 1.0, u.as_mut_slice());
            if let Some(z0) = &d.nominal_start {
                let out = self.ws.z0.as_mut_slice();
                mat_vec(&z0.y, self.ws.y.as_slice(), 1.0, out);
                add_mat_vec(&z0.p, self.ws.p.as_slice(), 1.0, out);
                self.ws.z0_valid = true;
            }
            self.ws.y_prev.copy_from(&self.ws.y);
            self.ws.has_prev = true;
            // The QP's rows hold to a tolerance relative to their terms, which for a huge state
            // (1e16) is far beyond U's bounds (u = 1.8e15 against |u| <= 0.8 came out): the
            // input is checked against U itself and clipped into it, counted.
            if !self.projector.admissible(u) {
                self.projector.project(u);
                clipped = true;
            }
            StepStatus::Optimal
        } else {
            self.ws.z0_valid = false;
            // Fallback: the shifted previous plan with the tube feedback, projected onto U.
            let nh = d.horizon;
            let nt = self.ws.theta.len();
            let co = d.c_offset;
            if self.ws.has_prev {
                // The previous artificial steady state: x̃ = M_x θ̃, ũ = M_u θ̃.
                let theta_prev = self.ws.y_prev.rows(co + nh * m, nt);
                self.ws.xs.gemv(1.0, d.target.mx(), &theta_prev, 0.0);
                // mode-2 input offset c_N = ũ − K x̃
                self.ws.tail.gemv(1.0, d.target.mu(), &theta_prev, 0.0);
                self.ws.tail.gemv(-1.0, &d.feedback.k, &self.ws.xs, 1.0);
                // Shift c_1..c_{N−1} to the front and append c_N.
                self.ws
                    .y_prev
                    .as_mut_slice()
                    .copy_within(co + m..co + nh * m, co);
                self.ws
                    .y_prev
                    .rows_mut(co + (nh - 1) * m, m)
                    .copy_from(&self.ws.tail);
                u.gemv(1.0, &d.feedback.k, x, 0.0);
                *u += self.ws.y_prev.rows(co, m);
            } else {
                // u = ū + K(x − x̄) for the current target.
                self.ws.xs.copy_from(x);
                self.ws.xs.gemv(-1.0, d.target.mx(), &self.ws.theta, 1.0);
                u.gemv(1.0, d.target.mu(), &self.ws.theta, 0.0);
                u.gemv(1.0, &d.feedback.k, &self.ws.xs, 1.0);
            }
            let before = self.projector.clipped();
            self.projector.project(u);
            clipped = self.projector.clipped() > before;
            StepStatus::Fallback
        };
        self.estimator.apply(u);
        Ok(StepReport {
            status,
            qp_status,
            solve_time: t0.elapsed(),
            input_clipped: clipped,
            setpoint_admissible: d.admissible_setpoints.contains(self.ws.s.as_slice()),
        })
    }
}
