//! The control problem as it is stated, below both the designs that use it ([`crate::design`])
//! and the tube gain's search ([`crate::tube_gain`]), so that neither depends on the other
//! for it: the model, the uncertainty, the constraints and the controller settings, with
//! their checks. Its items are re-exported from [`crate::design`], their public path.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::checks::{self, invalid, InputError};
use crate::display::Num;
use crate::estimator::EstimatorSettings;
use crate::model::LinearModel;
use crate::sets::{HPolytope, SupportFunction};
use crate::tightening::{RpiSettings, TighteningError, TighteningSettings};
use crate::uncertainty::{DisturbanceSet, StochasticDisturbance};

/// How K is chosen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Feedback {
    /// `"lqr"`: the unconstrained LQR gain for (Q, R) (DARE).
    Named(FeedbackName),
    /// An explicit m×n matrix K (u = Kx), as rows.
    Matrix(Vec<Vec<f64>>),
}

/// Named feedback choices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeedbackName {
    /// The LQR gain.
    Lqr,
    /// The stabilizing gain that minimizes the largest ratio of the robust tightening
    /// (σ_E(h_j), σ_{KE}(g_i) with E the minimal RPI set of D ⊕ W) to the constraint bound,
    /// found by Nelder–Mead from the LQR gain ([`crate::tube_gain`]).
    MinTightening,
}

/// Which gain the setpoint shift (20) uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum OffsetCorrection {
    /// `s = s_des − (C + D F)(I − A − B F)⁻¹ d̂` with F the gain of the *unconstrained* OCP
    /// (which, with the artificial steady state of (16), is not K): exact in the unconstrained
    /// regime, so the mean output converges to s_des (Proposition 3 applied to the actual
    /// closed loop).
    #[default]
    ClosedLoop,
    /// The literal (20): `s = s_des − (C + D K)(I − Φ)⁻¹ d̂`, exact when the OCP reduces to
    /// u = ū + K(x − x̄); with the offset cost of (16) a small offset remains.
    Lqr,
}

/// How DS-RMPC keeps its OCP feasible from one step to the next (Section 4.5; scenario keys
/// `[controller.dsrmpc] tightening` and `first_step_constraint`; `docs/method.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Recursion {
    /// The tubes of Proposition 2 as they are. Recursive feasibility is not guaranteed: an
    /// infeasible OCP is handled by the fallback policy and counted.
    #[default]
    Plain,
    /// The recursive back-offs of Kouvaritakis et al. (2010), Thm. 3, and a terminal set whose
    /// tail grows with them ([`crate::tightening::RecursiveTubes`]): the shifted plan stays
    /// feasible for every d ∈ D, w ∈ W, so a feasible OCP stays feasible.
    Recursive,
    /// The plain tubes for the plan, plus a first-step constraint (after Lorenzen et al. 2015/
    /// 2017): z_{1|k} ⊕ D ⊕ W lies in the feasible set of the recursive OCP, certified by a
    /// second plan in the QP. The OCP stays feasible for every d ∈ D, w ∈ W, with less
    /// conservatism than `Recursive` beyond the first step.
    FirstStep,
}

impl Recursion {
    /// The short name used in reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Plain => "plain",
            Self::Recursive => "recursive",
            Self::FirstStep => "first_step",
        }
    }
}

/// Controller settings (scenario table `[controller]`).
#[derive(Debug, Clone)]
pub struct ControllerSettings {
    /// Prediction horizon N ≥ 1.
    pub horizon: usize,
    /// State weight Q ⪰ 0 (n×n).
    pub q: DMatrix<f64>,
    /// Input weight R ≻ 0 (m×m).
    pub r: DMatrix<f64>,
    /// Offset weight T ≻ 0 of (16); `None`: T = 100 P.
    pub offset_weight: Option<DMatrix<f64>>,
    /// The feedback gain.
    pub feedback: Feedback,
    /// The gain of robust tube MPC (`[controller.rtmpc] feedback`), when it has its own; `None`:
    /// `feedback`.
    pub tube_feedback: Option<Feedback>,
    /// DS-RMPC's recursion (`[controller.dsrmpc]`); the controllers `dsrmpc_recursive` and
    /// `dsrmpc_first_step` use their own whatever this says.
    pub dsrmpc_recursion: Recursion,
    /// The disturbance estimator.
    pub estimator: EstimatorSettings,
    /// The tightening.
    pub tightening: TighteningSettings,
    /// The terminal set.
    pub terminal: TerminalSettings,
    /// The gain in the setpoint shift (20).
    pub offset_correction: OffsetCorrection,
    /// The RPI approximation of robust tube MPC.
    pub rpi: RpiSettings,
}

/// The chance constraints (2a) and hard input constraints (2b).
///
/// A state row with ε_j = 0 is a hard state constraint: its back-off is the worst case over
/// D ⊕ W (`Σ_{t<i} σ_{D⊕W}(Φ'^t h_j)`, no sampling), so a plan that meets it keeps
/// `h_j'x_{k+1} ≤ f_j` for every d ∈ D, w ∈ W. The operating region of a D derived from a
/// mismatch bound enters this way ([`Constraints::with_region`]).
#[derive(Debug, Clone)]
pub struct Constraints {
    /// H (r×n): rows h_j'.
    pub h: DMatrix<f64>,
    /// f (r).
    pub f: DVector<f64>,
    /// ε_j per state row, in [0, 1); 0 marks a hard (robust) row.
    pub eps_x: Vec<f64>,
    /// How many of the last state rows are the operating region of D, appended by
    /// [`Constraints::with_region`] (hard rows, ε = 0); 0 without a region. Reports name them
    /// by the region rather than as `constraints.state[j]`, and the figures leave them out.
    pub region_rows: usize,
    /// G (q×m).
    pub g: DMatrix<f64>,
    /// g (q).
    pub g_rhs: DVector<f64>,
    /// ε_u of (15).
    pub eps_u: f64,
}

/// A validated control problem: model, uncertainty, constraints, controller settings.
#[derive(Debug, Clone)]
pub struct Problem {
    /// The controller's model (1).
    pub model: LinearModel,
    /// The set D.
    pub d_set: DisturbanceSet,
    /// The stochastic disturbance.
    pub w: StochasticDisturbance,
    /// The constraints.
    pub constraints: Constraints,
    /// The settings.
    pub controller: ControllerSettings,
}

impl ControllerSettings {
    /// Settings with horizon N, state weight Q (n×n, ⪰ 0) and input weight R (m×m, ≻ 0), and
    /// the documented default for everything else: the LQR gain, T = 100 P, the Kalman
    /// estimator (21), the scenario-approach tightening, N̂ = 10, λ = 0.99, the closed-loop
    /// offset correction and E's defaults. Checks what it can without the model: N, and that
    /// Q and R are square, symmetric, finite and (semi)definite;
    /// [`ControllerSettings::validate`] checks the rest against n and m.
    ///
    /// ```
    /// use dsmpc::design::ControllerSettings;
    /// use nalgebra::{dmatrix, DMatrix};
    ///
    /// let s = ControllerSettings::new(10, DMatrix::identity(2, 2), dmatrix![1.0])?;
    /// assert_eq!(s.horizon, 10);
    /// assert!(s.validate(2, 1).is_ok());
    /// let not_definite = ControllerSettings::new(10, DMatrix::identity(2, 2), dmatrix![0.0]);
    /// assert_eq!(not_definite.unwrap_err().key, "controller.R");
    /// # Ok::<(), dsmpc::checks::InputError>(())
    /// ```
    pub fn new(horizon: usize, q: DMatrix<f64>, r: DMatrix<f64>) -> Result<Self, InputError> {
        let me = Self {
            horizon,
            q,
            r,
            offset_weight: None,
            feedback: Feedback::Named(FeedbackName::Lqr),
            tube_feedback: None,
            dsrmpc_recursion: Recursion::Plain,
            estimator: EstimatorSettings::default(),
            tightening: TighteningSettings::default(),
            terminal: TerminalSettings::default(),
            offset_correction: OffsetCorrection::default(),
            rpi: RpiSettings::default(),
        };
        me.check_horizon()?;
        checks::weight("controller.Q", &me.q, me.q.nrows(), false)?;
        checks::weight("controller.R", &me.r, me.r.nrows(), true)?;
        Ok(me)
    }

    fn check_horizon(&self) -> Result<(), InputError> {
        if self.horizon == 0 {
            return Err(invalid("controller.horizon", "must be at least 1"));
        }
        if self.horizon > checks::MAX_HORIZON {
            return Err(invalid(
                "controller.horizon",
                format!(
                    "N = {} is too large: at most {} (the condensed QP is dense)",
                    self.horizon,
                    checks::MAX_HORIZON
                ),
            ));
        }
        Ok(())
    }

    /// Checks every setting for a model with n states and m inputs: N ∈ [1, 1000]; Q n×n
    /// symmetric ⪰ 0, R m×m and T n×n symmetric ≻ 0; an explicit K m×n and finite; the
    /// estimator's variances (positive, finite, ratio within [1e-100, 1e100]) or λ_f ∈ [0, 1);
    /// the tightening's settings; λ ∈ (0, 1), N̂ ≤ 10 000, N* ≤ 100 000; E's ε > 0 and
    /// s ∈ [1, 10⁶]. The keys in the errors are the scenario's (`docs/errors.md`).
    pub fn validate(&self, n: usize, m: usize) -> Result<(), InputError> {
        self.check_horizon()?;
        self.check_terminal_sizes()?;
        check_feedback("controller.feedback", &self.feedback, n, m)?;
        if let Some(t) = &self.tube_feedback {
            check_feedback("controller.rtmpc.feedback", t, n, m)?;
        }
        checks::weight("controller.Q", &self.q, n, false)?;
        checks::weight("controller.R", &self.r, m, true)?;
        if let Some(t) = &self.offset_weight {
            checks::weight("controller.T", t, n, true)?;
        }
        check_estimator(&self.estimator)?;
        self.check_tightening()?;
        self.check_lambda_and_rpi()
    }

    /// N̂ and N* within their caps.
    fn check_terminal_sizes(&self) -> Result<(), InputError> {
        let nhat = self.terminal.terminal_horizon;
        if nhat > checks::MAX_TERMINAL_HORIZON {
            return Err(invalid(
                "controller.terminal.terminal_horizon",
                format!(
                    "must be at most {}, got {nhat}",
                    checks::MAX_TERMINAL_HORIZON
                ),
            ));
        }
        if self.terminal.max_n_star > checks::MAX_N_STAR {
            return Err(invalid(
                "controller.terminal.max_n_star",
                format!(
                    "must be at most {}, got {}",
                    checks::MAX_N_STAR,
                    self.terminal.max_n_star
                ),
            ));
        }
        Ok(())
    }

    /// The tightening's own checks, then its sample counts against their caps.
    fn check_tightening(&self) -> Result<(), InputError> {
        self.tightening
            .validate("controller.tightening")
            .map_err(|e| match e {
                TighteningError::Settings { key, reason } => invalid(&key, reason),
                other => invalid("controller.tightening", other.to_string()),
            })?;
        let ts = &self.tightening;
        if ts.max_samples == 0 || ts.max_samples > checks::MAX_SAMPLES {
            return Err(invalid(
                "controller.tightening.max_samples",
                format!(
                    "must lie in [1, {}], got {}",
                    checks::MAX_SAMPLES,
                    ts.max_samples
                ),
            ));
        }
        if let Some(sc) = ts.samples {
            if sc > ts.max_samples {
                return Err(invalid(
                    "controller.tightening.samples",
                    format!(
                        "{sc} samples exceed controller.tightening.max_samples = {}; lower samples or raise max_samples (at most {})",
                        ts.max_samples,
                        checks::MAX_SAMPLES
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The terminal set's λ, then E's ε and s.
    fn check_lambda_and_rpi(&self) -> Result<(), InputError> {
        let lam = self.terminal.lambda;
        if !(lam > 0.0 && lam < 1.0) {
            return Err(invalid(
                "controller.terminal.lambda",
                format!("must lie in (0, 1), got {}", Num(lam)),
            ));
        }
        let eps = self.rpi.epsilon;
        if !(eps > 0.0 && eps.is_finite()) {
            return Err(invalid(
                self.rpi.accuracy.key(),
                format!("must be positive and finite, got {}", Num(eps)),
            ));
        }
        if self.rpi.max_s == 0 || self.rpi.max_s > checks::MAX_RPI_S {
            return Err(invalid(
                "controller.rpi_max_s",
                format!(
                    "must lie in [1, {}], got {}",
                    checks::MAX_RPI_S,
                    self.rpi.max_s
                ),
            ));
        }
        Ok(())
    }
}

/// An explicit gain must be an m×n matrix of finite numbers (rows of equal length).
fn check_feedback(key: &str, fb: &Feedback, n: usize, m: usize) -> Result<(), InputError> {
    let Feedback::Matrix(rows) = fb else {
        return Ok(());
    };
    let cols = rows.first().map_or(0, Vec::len);
    if let Some(i) = rows.iter().position(|r| r.len() != cols) {
        return Err(invalid(
            key,
            format!(
                "ragged rows: row {} has {} entries but row 1 has {cols}",
                i + 1,
                rows[i].len()
            ),
        ));
    }
    if (rows.len(), cols) != (m, n) {
        return Err(invalid(
            key,
            format!(
                "K must be a {m}x{n} matrix (one row per input, one column per state), found {}x{cols}",
                rows.len()
            ),
        ));
    }
    for (i, row) in rows.iter().enumerate() {
        if let Some(j) = row.iter().position(|v| !v.is_finite()) {
            return Err(invalid(
                key,
                format!("entry ({}, {}) is not a finite number", i + 1, j + 1),
            ));
        }
    }
    Ok(())
}

/// The estimator's tuning: (21)'s variances or (22)'s λ_f.
fn check_estimator(e: &EstimatorSettings) -> Result<(), InputError> {
    match e {
        EstimatorSettings::Kalman {
            disturbance_variance,
            measurement_variance,
        } => {
            if let Some(v) = disturbance_variance {
                if !(*v > 0.0 && v.is_finite()) {
                    return Err(invalid(
                        "controller.estimator.disturbance_variance",
                        "must be positive and finite",
                    ));
                }
            }
            if let Some(v) = measurement_variance {
                if !(*v > 0.0 && v.is_finite()) {
                    return Err(invalid(
                        "controller.estimator.measurement_variance",
                        "must be positive and finite",
                    ));
                }
            }
            // The gain depends on the ratio only and reaches its limit to double precision
            // long before 1e±100; beyond that the Riccati iterates lose all digits. (The
            // defaults, scaled to W, have the ratio 1e3.)
            if let (Some(dv), Some(mv)) = (disturbance_variance, measurement_variance) {
                let ratio = dv / mv;
                let lo = checks::MIN_VARIANCE_RATIO;
                if !(lo..=1.0 / lo).contains(&ratio) {
                    return Err(invalid(
                        "controller.estimator",
                        format!(
                            "disturbance_variance / measurement_variance = {} / {} = {} must lie in \
                                [1e-100, 1e100]; the Kalman gain reaches its limit to double \
                                precision well inside that range, and beyond it the Riccati \
                                iterates lose all digits",
                            Num(*dv),
                            Num(*mv),
                            Num(ratio)
                        ),
                    ));
                }
            }
        }
        EstimatorSettings::Filter { lambda } => {
            if !(*lambda >= 0.0 && *lambda < 1.0) {
                return Err(invalid(
                    "controller.estimator.lambda",
                    format!("must lie in [0, 1), got {}", Num(*lambda)),
                ));
            }
        }
        EstimatorSettings::None => {}
    }
    Ok(())
}

impl Constraints {
    /// The chance constraints (2a) `P[h_j' x_k ≤ f_j] ≥ 1 − ε_j` (rows of `h`, entries of `f`
    /// and `eps_x`) and the hard input constraints (2b) `G u_k ≤ g` (whose violation
    /// probability bound in (15) is `eps_u`), checked: equal row counts, finite entries,
    /// nonzero rows of normalizable length, bounds within 1e150 of the origin, probabilities
    /// in (0, 1), a nonempty bounded input set and a nonempty state set. The column counts
    /// are checked against the model by [`Problem::new`].
    ///
    /// ```
    /// use dsmpc::design::Constraints;
    /// use nalgebra::{dmatrix, dvector};
    ///
    /// // x1 ≤ 2 and x2 ≤ 3 with ε = 0.2 each; |u| ≤ 0.2.
    /// let c = Constraints::new(
    ///     dmatrix![1.0, 0.0; 0.0, 1.0],
    ///     dvector![2.0, 3.0],
    ///     vec![0.2, 0.2],
    ///     dmatrix![1.0; -1.0],
    ///     dvector![0.2, 0.2],
    ///     0.2,
    /// )?;
    /// assert_eq!(c.h.nrows(), 2);
    /// // An input set that does not bound u is refused, naming the input.
    /// let open = Constraints::new(
    ///     dmatrix![1.0, 0.0],
    ///     dvector![2.0],
    ///     vec![0.2],
    ///     dmatrix![1.0],
    ///     dvector![0.2],
    ///     0.2,
    /// );
    /// assert_eq!(open.unwrap_err().key, "constraints.input");
    /// # Ok::<(), dsmpc::checks::InputError>(())
    /// ```
    pub fn new(
        h: DMatrix<f64>,
        f: DVector<f64>,
        eps_x: Vec<f64>,
        g: DMatrix<f64>,
        g_rhs: DVector<f64>,
        eps_u: f64,
    ) -> Result<Self, InputError> {
        let me = Self {
            h,
            f,
            eps_x,
            region_rows: 0,
            g,
            g_rhs,
            eps_u,
        };
        me.validate()?;
        Ok(me)
    }

    /// These constraints with the operating region of D appended as hard state rows
    /// (ε = 0): `x_i ≤ upper_i` and `−x_i ≤ −lower_i` for each state, in that order. D derived
    /// over a region ([`crate::uncertainty::MismatchBound`]) bounds the mismatch only there;
    /// with these rows every controller that tightens for D ⊕ W keeps x_{k+1} in the region
    /// for every d ∈ D, w ∈ W whenever its OCP is feasible (`docs/method.md`, "What each
    /// promise assumes"). Replaces a region appended before.
    ///
    /// ```
    /// use dsmpc::design::Constraints;
    /// use dsmpc::sets::BoxSet;
    /// use nalgebra::{dmatrix, dvector};
    ///
    /// let c = Constraints::new(
    ///     dmatrix![1.0, 0.0], dvector![2.0], vec![0.2], dmatrix![1.0; -1.0], dvector![0.8, 0.8], 0.2,
    /// )?;
    /// let region = BoxSet::new(dvector![-3.0, -1.0], dvector![3.0, 1.0])?;
    /// let c = c.with_region(&region)?;
    /// assert_eq!((c.h.nrows(), c.region_rows), (5, 4));
    /// assert_eq!((c.f[4], c.eps_x[4]), (1.0, 0.0)); // -x2 <= 1, hard
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn with_region(mut self, region: &crate::sets::BoxSet) -> Result<Self, InputError> {
        let n = self.h.ncols();
        if region.dim() != n {
            return Err(invalid(
                "uncertainty.deterministic.from_mismatch.state_lower",
                format!(
                    "the operating region has {} states but the constraints {n} columns",
                    region.dim()
                ),
            ));
        }
        let keep = self.h.nrows() - self.region_rows.min(self.h.nrows());
        let r = keep + 2 * n;
        let mut h = DMatrix::zeros(r, n);
        let mut f = DVector::zeros(r);
        h.rows_mut(0, keep).copy_from(&self.h.rows(0, keep));
        f.rows_mut(0, keep).copy_from(&self.f.rows(0, keep));
        self.eps_x.truncate(keep);
        for i in 0..n {
            h[(keep + 2 * i, i)] = 1.0;
            f[keep + 2 * i] = region.upper()[i];
            h[(keep + 2 * i + 1, i)] = -1.0;
            f[keep + 2 * i + 1] = -region.lower()[i];
            self.eps_x.extend([0.0, 0.0]);
        }
        self.h = h;
        self.f = f;
        self.region_rows = 2 * n;
        self.validate()?;
        Ok(self)
    }

    /// The name of state row j in reports and messages: `constraints.state[j]`, or for a row
    /// of the operating region e.g. `the region's x1 >= -3`.
    pub fn state_row_name(&self, j: usize) -> String {
        state_row_label(
            j,
            self.h.nrows(),
            self.region_rows,
            self.f.get(j).copied().unwrap_or(0.0),
        )
    }

    /// The state rows given as constraints (all but the region's), for figures and reports.
    pub fn given_rows(&self) -> usize {
        self.h.nrows() - self.region_rows.min(self.h.nrows())
    }

    /// The checks of [`Constraints::new`], for a value built or changed field by field.
    pub fn validate(&self) -> Result<(), InputError> {
        self.check_state_rows()?;
        self.check_input_rows()?;
        self.check_input_set()?;
        self.check_state_set()
    }

    /// f and ε one per row of H, the region's rows last and hard, and each row's entries,
    /// bound and probability.
    fn check_state_rows(&self) -> Result<(), InputError> {
        let r = self.h.nrows();
        if self.f.len() != r || self.eps_x.len() != r {
            return Err(invalid(
                "constraints.state",
                format!(
                    "H has {r} rows but f has {} entries and epsilon {}; give one bound and one probability per row",
                    self.f.len(),
                    self.eps_x.len()
                ),
            ));
        }
        if self.region_rows > r
            || self.eps_x[r - self.region_rows.min(r)..]
                .iter()
                .any(|&e| e != 0.0)
        {
            return Err(invalid(
                "constraints.region_rows",
                format!(
                    "{} region rows among {r} state rows: the region's rows are the last ones, hard (epsilon 0)",
                    self.region_rows
                ),
            ));
        }
        for j in 0..r {
            let key = format!("constraints.state[{j}]");
            let row: Vec<f64> = self.h.row(j).iter().copied().collect();
            checks::finite_vector(&format!("{key}.h"), &row, None)?;
            checks::row_scale(&format!("{key}.h"), &row, "h and f")?;
            if !self.f[j].is_finite() {
                return Err(invalid(&format!("{key}.f"), "is not a finite number"));
            }
            let norm = row.iter().map(|v| v * v).sum::<f64>().sqrt();
            checks::offset(&format!("{key}.f"), self.f[j], norm, "states")?;
            checks::state_probability(&format!("{key}.epsilon"), self.eps_x[j])?;
        }
        Ok(())
    }

    /// G bounds every input: at least one row and column, each row and its entry of g.
    fn check_input_rows(&self) -> Result<(), InputError> {
        let q = self.g.nrows();
        if q == 0 || self.g.ncols() == 0 {
            return Err(invalid(
                "constraints.input.G",
                format!(
                    "must have at least one row and one column, found {q}x{}: hard input constraints must bound every input",
                    self.g.ncols()
                ),
            ));
        }
        checks::finite_matrix("constraints.input.G", &self.g)?;
        for (i, row) in self.g.row_iter().enumerate() {
            let row: Vec<f64> = row.iter().copied().collect();
            checks::row_scale(
                &format!("constraints.input.G row {}", i + 1),
                &row,
                "the row and its entry of g",
            )?;
        }
        checks::finite_vector("constraints.input.g", self.g_rhs.as_slice(), Some(q))?;
        for (i, row) in self.g.row_iter().enumerate() {
            checks::offset(
                &format!("constraints.input.g[{}]", i + 1),
                self.g_rhs[i],
                row.norm(),
                "inputs",
            )?;
        }
        checks::probability("constraints.input.epsilon", self.eps_u)?;
        Ok(())
    }

    /// {u : G u <= g} nonempty and bounded.
    fn check_input_set(&self) -> Result<(), InputError> {
        let u_poly = HPolytope::new(self.g.clone(), self.g_rhs.clone())
            .map_err(|e| invalid("constraints.input", e.to_string()))?;
        match u_poly.is_empty() {
            Ok(false) => {}
            Ok(true) => {
                return Err(invalid(
                    "constraints.input",
                    "the input set {u : G u <= g} is empty",
                ))
            }
            Err(e) => return Err(invalid("constraints.input", e.to_string())),
        }
        match u_poly.is_bounded() {
            Ok(true) => {}
            Ok(false) => {
                return Err(invalid(
                    "constraints.input",
                    "the input set {u : G u <= g} is unbounded: hard input constraints must bound every input",
                ))
            }
            Err(e) => return Err(invalid("constraints.input", e.to_string())),
        }
        Ok(())
    }

    /// {x : H x <= f} nonempty, and if only with the region's rows empty, saying so.
    fn check_state_set(&self) -> Result<(), InputError> {
        let r = self.h.nrows();
        if r > 0 {
            let x_poly = HPolytope::new(self.h.clone(), self.f.clone())
                .map_err(|e| invalid("constraints.state", e.to_string()))?;
            if let Ok(true) = x_poly.is_empty() {
                // With the operating region's rows appended, say whether the given rows alone
                // are empty or only their intersection with the region D was derived over.
                let given = self.given_rows();
                let alone_empty = given == 0
                    || given == r
                    || HPolytope::new(
                        self.h.rows(0, given).into_owned(),
                        self.f.rows(0, given).into_owned(),
                    )
                    .ok()
                    .and_then(|p| p.is_empty().ok())
                    .unwrap_or(true);
                return Err(if alone_empty {
                    invalid(
                        "constraints.state",
                        "the state constraint set {x : H x <= f} is empty",
                    )
                } else {
                    invalid(
                        "uncertainty.deterministic.from_mismatch.state_lower",
                        "the operating region D is derived over (state_lower .. state_upper), which \
                            the controllers keep the state in, has no point in common with the \
                            state constraints: D holds nowhere the constraints allow; widen the \
                            region or move it over the constraints",
                    )
                });
            }
        }
        Ok(())
    }
}

/// The name of state row j of r, the last `region_rows` of them the operating region's
/// (`x_i <= upper_i`, `-x_i <= -lower_i` per state), f_j its bound.
pub(crate) fn state_row_label(j: usize, r: usize, region_rows: usize, f_j: f64) -> String {
    if j < r && j + region_rows >= r {
        let k = j + region_rows - r;
        if k.is_multiple_of(2) {
            format!("the region's x{} <= {}", k / 2 + 1, Num(f_j))
        } else {
            format!("the region's x{} >= {}", k / 2 + 1, Num(-f_j))
        }
    } else {
        format!("constraints.state[{j}]")
    }
}

impl Problem {
    /// A control problem, checked as a whole: the constraints ([`Constraints::validate`]) and
    /// settings ([`ControllerSettings::validate`]) against the model's n states and m inputs
    /// (H n columns, G m columns), D and W of dimension n, W centred at 0 (the model (1) takes
    /// E\[w\] = 0), and a condensed QP of at most 5·10⁷ dense entries. Every design
    /// ([`crate::controller::TrackingDesign::new`]) checks its problem the same way, so a
    /// value changed field by field after `new` gets an error, not a panic.
    ///
    /// ```
    /// use dsmpc::design::{Constraints, ControllerSettings, Problem};
    /// use dsmpc::model::LinearModel;
    /// use dsmpc::sets::BoxSet;
    /// use dsmpc::uncertainty::{DisturbanceSet, StochasticDisturbance, StochasticKind};
    /// use nalgebra::{dmatrix, dvector, DMatrix, DVector};
    ///
    /// let model = LinearModel::new(
    ///     dmatrix![1.0, 0.1; 0.0, 1.0], dmatrix![0.0; 0.1], dmatrix![1.0, 0.0], dmatrix![0.0],
    /// )?;
    /// let d = DisturbanceSet::Box(BoxSet::new(DVector::zeros(2), DVector::zeros(2))?);
    /// let w_box = BoxSet::new(dvector![-0.01, -0.01], dvector![0.01, 0.01])?;
    /// let w = StochasticDisturbance::new(
    ///     DisturbanceSet::Box(w_box), StochasticKind::Uniform, "uncertainty.stochastic",
    /// )?;
    /// // A 3-column H for a 2-state model: an error naming the input, not a panic.
    /// let wrong = Constraints::new(
    ///     dmatrix![1.0, 0.0, 0.0], dvector![1.0], vec![0.1], dmatrix![1.0; -1.0], dvector![1.0, 1.0], 0.1,
    /// )?;
    /// let settings = ControllerSettings::new(10, DMatrix::identity(2, 2), dmatrix![1.0])?;
    /// let err = Problem::new(model, d, w, wrong, settings).unwrap_err();
    /// assert_eq!(err.to_string(), "constraints.state[0].h: expected 2 entries (one per state), found 3");
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn new(
        model: LinearModel,
        d_set: DisturbanceSet,
        w: StochasticDisturbance,
        constraints: Constraints,
        controller: ControllerSettings,
    ) -> Result<Self, InputError> {
        let me = Self {
            model,
            d_set,
            w,
            constraints,
            controller,
        };
        me.validate()?;
        Ok(me)
    }

    /// The checks of [`Problem::new`], for a value built or changed field by field.
    pub fn validate(&self) -> Result<(), InputError> {
        let (n, m) = (self.model.n_states(), self.model.n_inputs());
        if self.d_set.dim() != n {
            return Err(invalid(
                "uncertainty.deterministic",
                format!(
                    "D has dimension {} but the model has {n} states",
                    self.d_set.dim()
                ),
            ));
        }
        if self.w.dim() != n {
            return Err(invalid(
                "uncertainty.stochastic",
                format!(
                    "W has dimension {} but the model has {n} states",
                    self.w.dim()
                ),
            ));
        }
        checks::w_centred("uncertainty.stochastic", self.w.set())?;
        let c = &self.constraints;
        if c.h.nrows() == 0 && c.h.ncols() != n {
            return Err(invalid(
                "constraints.state",
                format!(
                    "H has no rows and {} columns; without state constraints give it n = {n} columns (DMatrix::zeros(0, {n}))",
                    c.h.ncols()
                ),
            ));
        }
        if c.h.ncols() != n {
            return Err(invalid(
                "constraints.state[0].h",
                format!(
                    "expected {n} entries (one per state), found {}",
                    c.h.ncols()
                ),
            ));
        }
        if c.g.ncols() != m {
            return Err(invalid(
                "constraints.input.G",
                format!(
                    "expected {m} columns (one per input), found {}",
                    c.g.ncols()
                ),
            ));
        }
        c.validate()?;
        let s = &self.controller;
        s.check_horizon()?;
        let rows = (s.horizon as u128 + 1) * (c.h.nrows() as u128 + c.g.nrows() as u128);
        let cols = s.horizon as u128 * m as u128 + (n + m) as u128;
        if rows * cols > checks::MAX_QP_ENTRIES {
            return Err(invalid(
                "controller.horizon",
                format!(
                    "N = {} gives a condensed QP of about {cols} variables and {rows} constraint rows ({} dense entries, at most {}); lower the horizon",
                    s.horizon,
                    rows * cols,
                    checks::MAX_QP_ENTRIES
                ),
            ));
        }
        s.validate(n, m)
    }
}

/// Settings of the terminal set (the paper leaves N̂, the bound for N* and the margin open).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TerminalSettings {
    /// N̂: the exact tubes η_{N+j}, μ_{N+j} are used for j < N̂, the bounds η̄, μ̄ after.
    /// Default 10.
    pub terminal_horizon: usize,
    /// λ ∈ (0, 1): admissible artificial steady states satisfy `H x̃ ≤ λ (f − η̄)`,
    /// `G ũ ≤ λ (g − μ̄)` (Limón et al. 2008), which makes the set finitely determined.
    /// Default 0.99.
    pub lambda: f64,
    /// The largest N* searched before giving up. Default 1000.
    pub max_n_star: usize,
    /// Remove redundant rows (by LPs) before handing the set to the QP. Default true.
    pub remove_redundant: bool,
}

impl Default for TerminalSettings {
    fn default() -> Self {
        Self {
            terminal_horizon: 10,
            lambda: 0.99,
            max_n_star: 1000,
            remove_redundant: true,
        }
    }
}
