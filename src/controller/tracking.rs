//! The tracking MPC core shared by every controller: the OCP (17) with per-step constraint
//! back-offs (η_i, μ_i), an artificial steady state θ̃ with the offset cost of (16), a terminal
//! set for tracking (Section 4.3), optionally a free nominal initial state (tube MPC) and a
//! first-step constraint (stochastic MPC), and the setpoint shift (20) with an estimator.
//! The controllers differ only in how the back-offs and options are chosen (see
//! `dsrmpc.rs`, `rtmpc.rs`, `smpc.rs`, `nominal.rs`).

use std::sync::Arc;
use std::time::Instant;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::family::{ControllerFamily, Specification};
use super::{Controller, ControllerError, InputProjector, StepReport, StepStatus};
use crate::design::{
    feedback_design, offset_matrix, DesignError, FeedbackDesign, OffsetCorrection, Problem,
    Recursion,
};
use crate::display::Num;
use crate::estimator::{
    DisturbanceEstimator, Estimator, EstimatorSettings, FilterEstimator, KalmanEstimator,
    NoEstimator,
};
use crate::linalg::{add_mat_vec, mat_vec};
use crate::qp::{
    ActiveSetQp, ActiveSetSettings, Affine, ClarabelQp, CondensedQp, QpBackend, QpSolver, QpStatus,
};
use crate::sets::{solve_lp, LpOutcome, SupportFunction};
use crate::target::TargetCalculator;
use crate::terminal::{terminal_set, TerminalInput, TerminalSet, TerminalTail};
use crate::tightening::{step_supports, tube_rows_of, RecursiveTubes, RpiSet, Tubes};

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

/// Which controller a [`TrackingDesign`] implements.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// The deterministic-stochastic robust MPC of the paper.
    Dsrmpc,
    /// Robust tube MPC for tracking (Alvarado et al. 2007; Limón et al. 2010).
    Rtmpc,
    /// Stochastic MPC (Lorenzen et al. 2015/2017).
    Smpc,
    /// Nominal tracking MPC (no tightening).
    Nominal,
    /// DS-RMPC with the recursive tubes of Section 4.5 ([`Recursion::Recursive`]).
    DsrmpcRecursive,
    /// DS-RMPC with the certified first-step constraint ([`Recursion::FirstStep`]).
    DsrmpcFirstStep,
}

impl ControllerKind {
    /// The four controllers of the paper's Fig. 1, in report order: what a study compares by
    /// default.
    pub const ALL: [ControllerKind; 4] = [Self::Dsrmpc, Self::Rtmpc, Self::Smpc, Self::Nominal];

    /// Every controller, the DS-RMPC variants of Section 4.5 included.
    pub const EVERY: [ControllerKind; 6] = [
        Self::Dsrmpc,
        Self::Rtmpc,
        Self::Smpc,
        Self::Nominal,
        Self::DsrmpcRecursive,
        Self::DsrmpcFirstStep,
    ];

    /// The short name (`dsrmpc`, `rtmpc`, `smpc`, `nominal`, `dsrmpc_recursive`,
    /// `dsrmpc_first_step`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Dsrmpc => "dsrmpc",
            Self::Rtmpc => "rtmpc",
            Self::Smpc => "smpc",
            Self::Nominal => "nominal",
            Self::DsrmpcRecursive => "dsrmpc_recursive",
            Self::DsrmpcFirstStep => "dsrmpc_first_step",
        }
    }

    /// A readable label.
    pub fn label(self) -> &'static str {
        match self {
            Self::Dsrmpc => "DS-RMPC (proposed)",
            Self::Rtmpc => "Robust tube MPC",
            Self::Smpc => "Stochastic MPC",
            Self::Nominal => "Nominal MPC",
            Self::DsrmpcRecursive => "DS-RMPC, recursive tubes",
            Self::DsrmpcFirstStep => "DS-RMPC, first-step constraint",
        }
    }

    /// Parses a short name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::EVERY.into_iter().find(|k| k.name() == name)
    }

    /// The short names, comma-separated (for messages).
    pub fn names() -> String {
        Self::EVERY.map(|k| k.name()).join(", ")
    }

    /// Whether this is DS-RMPC (any recursion): the tubes for D ⊕ W and the estimator.
    pub fn is_dsrmpc(self) -> bool {
        matches!(
            self,
            Self::Dsrmpc | Self::DsrmpcRecursive | Self::DsrmpcFirstStep
        )
    }

    /// The recursion a DS-RMPC kind uses (`configured`: the scenario's, for `dsrmpc`); `None`
    /// for the other controllers.
    pub fn recursion(self, configured: Recursion) -> Option<Recursion> {
        match self {
            Self::Dsrmpc => Some(configured),
            Self::DsrmpcRecursive => Some(Recursion::Recursive),
            Self::DsrmpcFirstStep | Self::Smpc => Some(Recursion::FirstStep),
            _ => None,
        }
    }
}

/// The per-step constraint back-offs of a tracking MPC and the options that distinguish the
/// controllers: what a [`super::ControllerFamily`] specifies of the OCP (17). With H x ≤ f the
/// state and G u ≤ g the input constraints, the plan's z_i must satisfy H z_i ≤ f − η_i
/// (i ≥ 1) and its v_i = K z_i + c_i must satisfy G v_i ≤ g − μ_i, the terminal set for
/// tracking of Section 4.3 is built for the back-offs of the steps N..N + N̂ and the bounds
/// (η̄, μ̄) beyond. For DS-RMPC η_i, μ_i are the tubes of Proposition 2 for D ⊕ W.
///
/// A design checks a specification against its problem ([`TrackingDesign::from_spec`]):
/// every vector must have the length of its constraint rows and finite entries, and every
/// tightened set must keep a point.
#[derive(Debug, Clone)]
pub struct TrackingSpec {
    /// State back-offs for prediction steps i = 0..=N + N̂ (index i); i = 0 is unused.
    pub state_backoff: Vec<DVector<f64>>,
    /// Input back-offs for i = 0..=N + N̂.
    pub input_backoff: Vec<DVector<f64>>,
    /// State back-off bound for i ≥ N + N̂.
    pub state_bar: DVector<f64>,
    /// Input back-off bound for i ≥ N + N̂.
    pub input_bar: DVector<f64>,
    /// Tube MPC: the nominal initial state z_0 is free with x_k − z_0 ∈ E.
    pub initial_set: Option<InitialSet>,
    /// The one-candidate check: the shifted plan meets every row of the next OCP for every
    /// w ∈ W (one-step robust feasibility of that candidate, not recursive feasibility). No
    /// shipped controller uses it since stochastic MPC became Lorenzen et al. (2017)'s scheme
    /// ([`TrackingSpec::recursion`] with Δ = W); it stays for a user's own family.
    pub first_step: bool,
    /// Estimate d and shift the setpoint (20).
    pub estimate_disturbance: bool,
    /// DS-RMPC's recursion (Section 4.5) with the recursive tubes for Δ = D ⊕ W:
    /// `Recursive` — they are the back-offs above, and the terminal set's tail grows with them;
    /// `FirstStep` — the back-offs are the plain ones and the recursive tubes define the
    /// certificate plan of the first-step constraint. `None`: plain.
    pub recursion: Option<(Recursion, RecursiveTubes)>,
}

/// How tube MPC's constraint x_k − z_0 ∈ E enters the OCP.
#[derive(Debug, Clone)]
pub enum InitialSet {
    /// z_0 ∈ R^n is a decision variable with `H (x_k − z_0) ≤ rhs`.
    Halfspaces {
        /// H (rows × n).
        h: DMatrix<f64>,
        /// The right-hand side.
        rhs: DVector<f64>,
    },
    /// E = {Σ_i G_i ξ_i : A_Ξ ξ_i ≤ b_Ξ}: the weights ξ (the columns of `matrix`) replace z_0 as
    /// decision variables, z_0 = x_k − Σ_i G_i ξ_i. The weights that give the same z_0 are
    /// told apart by the ridge [`GENERATOR_RIDGE`], which keeps the QP Hessian positive
    /// definite.
    Generators {
        /// [G_0, …, G_{s−1}] (n × s·n).
        matrix: DMatrix<f64>,
        /// A_Ξ (rows × n), imposed on every block ξ_i.
        block_a: DMatrix<f64>,
        /// b_Ξ.
        block_b: DVector<f64>,
    },
}

impl InitialSet {
    /// The decision variables it puts in place of z_0's n (n, or s·n weights).
    pub fn n_variables(&self, n: usize) -> usize {
        match self {
            Self::Halfspaces { .. } => n,
            Self::Generators { matrix, .. } => matrix.ncols(),
        }
    }
}

/// The weight of ½ρ‖ξ‖² added for the generator weights of [`InitialSet::Generators`], relative
/// to the largest diagonal entry of the Hessian's ξ block. The weights of one z_0 form an affine
/// set; the ridge picks the smallest of them and changes the optimal cost by at most
/// ρ·s·n·max‖ξ_i‖², a fraction of about 1e-6 of the cost of moving z_0 by one generator. It
/// never affects feasibility: every z_0 with x_k − z_0 ∈ E stays available.
pub const GENERATOR_RIDGE: f64 = 1e-6;

/// The setpoints a design can reach after its tightening ([`TrackingDesign::admissible_setpoints`]):
/// per output, the range of the admissible artificial steady states' outputs.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct AdmissibleSetpoints {
    /// Per output, the smallest admissible steady-state output (−∞ when unbounded below).
    pub lower: Vec<f64>,
    /// Per output, the largest (+∞ when unbounded above).
    pub upper: Vec<f64>,
}

impl AdmissibleSetpoints {
    /// Whether `s` lies in the per-output ranges (a box around the admissible set: exact for
    /// one output; for several, a setpoint outside is certainly not admissible, one inside
    /// may still not be).
    pub fn contains(&self, s: &[f64]) -> bool {
        s.len() == self.lower.len()
            && s.iter()
                .zip(self.lower.iter().zip(&self.upper))
                .all(|(v, (lo, hi))| {
                    // Relative to the finite ends only: an infinite end must not make the
                    // tolerance of the other one infinite.
                    let size = [*lo, *hi]
                        .iter()
                        .filter(|e| e.is_finite())
                        .fold(0.0f64, |m, e| m.max(e.abs()));
                    let tol = 1e-9 * (size + v.abs());
                    v.is_finite() && *v >= lo - tol && *v <= hi + tol
                })
    }
}

#[cfg(test)]
mod admissible_tests {
    use super::AdmissibleSetpoints;

    /// One end unbounded: the other still decides (an infinite end once made the tolerance of
    /// both infinite); a NaN setpoint is never admissible.
    #[test]
    fn an_unbounded_end_leaves_the_other_in_force() {
        let a = AdmissibleSetpoints {
            lower: vec![f64::NEG_INFINITY],
            upper: vec![1.5],
        };
        assert!(a.contains(&[-1e300]));
        assert!(a.contains(&[1.5]));
        assert!(!a.contains(&[1.6]));
        assert!(!a.contains(&[f64::NAN]));
        assert!(!a.contains(&[1.0, 2.0]));
    }
}

/// The per-output range of N_θ θ over H M_x θ ≤ λ(f − η̄), G M_u θ ≤ λ(g − μ̄).
fn admissible_setpoints(
    problem: &Problem,
    target: &TargetCalculator,
    state_bar: &DVector<f64>,
    input_bar: &DVector<f64>,
) -> Result<AdmissibleSetpoints, DesignError> {
    let c = &problem.constraints;
    let lambda = problem.controller.terminal.lambda;
    let (a, b) = target.steady_state_rows(
        &c.h,
        &((&c.f - state_bar) * lambda),
        &c.g,
        &((&c.g_rhs - input_bar) * lambda),
    );
    let ranges = target.output_ranges(&a, &b).map_err(|e| DesignError::Set {
        context: "the admissible setpoints after tightening".into(),
        cause: e,
    })?;
    // No steady state inside the tightened constraints: no setpoint is reachable. Said as an
    // error, not as NaN ranges (which JSON and Python would read as unbounded).
    let (lower, upper) = ranges.ok_or_else(|| DesignError::TighteningEmpties {
        set: "the set of admissible steady states (the terminal set for tracking's θ)".into(),
        detail: "no steady state (x̄, ū) of the model lies inside the tightened constraints, so no setpoint can be tracked".into(),
    })?;
    Ok(AdmissibleSetpoints { lower, upper })
}

/// Wall-clock seconds of the parts of an offline design (printed by `dsmpc design`).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DesignTimings {
    /// K, P (DARE and Lyapunov).
    pub feedback: f64,
    /// The tubes η_i, μ_i (DS-RMPC, SMPC) or the RPI set E and its tightening (robust tube
    /// MPC).
    pub tightening: f64,
    /// The nonemptiness checks of the tightened sets.
    pub checks: f64,
    /// N* by the Gilbert–Tan LPs.
    pub terminal_n_star: f64,
    /// The emptiness check and redundancy removal of the terminal set.
    pub terminal_reduction: f64,
    /// Condensing the OCP into the QP, and the offset correction.
    pub qp: f64,
    /// The whole design.
    pub total: f64,
    /// The scenario samples shared with another design of the same problem
    /// ([`TrackingDesign::new_many`]: DS-RMPC and stochastic MPC), drawn once before both and
    /// not included in `tightening` or `total`; 0 when not shared.
    pub shared_samples: f64,
}

/// Everything a tracking MPC computes offline.
///
/// ```
/// use dsmpc::controller::{ControllerKind, TrackingDesign};
/// use dsmpc::scenario::Scenario;
///
/// let problem = Scenario::default_dcdc()?.problem;
/// let d = TrackingDesign::new(&problem, ControllerKind::Dsrmpc)?;
/// assert_eq!(d.name, "dsrmpc");
/// // The plan's back-off of the row x1 ≤ 2 at i = 1 is η_1 (Proposition 2), and the QP's
/// // variables are (c_0, …, c_4, θ̃): five inputs and the one parameter of the steady state.
/// let tubes = d.tubes.as_ref().expect("DS-RMPC has tubes");
/// assert_eq!(d.state_backoff[1][0], tubes.eta[1][0]);
/// assert_eq!((d.horizon, d.c_offset, d.qp.n_variables()), (5, 0, 6));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, Serialize)]
pub struct TrackingDesign {
    /// Which built-in controller, `None` for a user's [`super::ControllerFamily`]
    /// ([`super::ControllerFamily::builtin`]).
    pub kind: Option<ControllerKind>,
    /// The controller's short name ([`super::ControllerFamily::name`]; for a built-in,
    /// [`ControllerKind::name`]): its key in every output.
    pub name: String,
    /// The controller's readable label ([`super::ControllerFamily::label`]).
    pub label: String,
    /// K, Φ, P, ρ(Φ).
    pub feedback: FeedbackDesign,
    /// The probabilistic tubes (DS-RMPC, SMPC).
    pub tubes: Option<Tubes>,
    /// The RPI set E (robust tube MPC).
    pub rpi: Option<RpiSet>,
    /// State back-offs used for i = 0..=N + N̂.
    pub state_backoff: Vec<DVector<f64>>,
    /// Input back-offs used for i = 0..=N + N̂.
    pub input_backoff: Vec<DVector<f64>>,
    /// Bound of the state back-offs beyond.
    pub state_bar: DVector<f64>,
    /// Bound of the input back-offs beyond.
    pub input_bar: DVector<f64>,
    /// Z_f^e over (z_N, θ̃).
    pub terminal: TerminalSet,
    /// The setpoints this design can reach: per output, the smallest and largest output N_θ θ
    /// of an admissible artificial steady state, H M_x θ ≤ λ(f − η̄), G M_u θ ≤ λ(g − μ̄) (the
    /// terminal set's steady-state rows, after tightening). A setpoint outside is tracked to
    /// the closest admissible one, with an offset (Limón et al. 2008).
    pub admissible_setpoints: AdmissibleSetpoints,
    /// The condensed OCP; y = (\[z_0 or ξ,\] c_0, …, c_{N−1}, θ̃), p = (x_k, θ_k).
    pub qp: CondensedQp,
    /// T of (16).
    pub offset_weight: DMatrix<f64>,
    /// The gain F of the unconstrained OCP, u = F x + F_θ θ (for the offset correction).
    pub unconstrained_gain: DMatrix<f64>,
    /// G_off of the setpoint shift s = s_des − G_off d̂ (20) (zero without estimation).
    pub offset_gain: DMatrix<f64>,
    /// N.
    pub horizon: usize,
    /// Offset of c_0 in y: n when z_0 is a decision variable, s·n when the generator weights
    /// of E replace it ([`InitialSet`]), else 0.
    pub c_offset: usize,
    /// The plan's nominal initial state z_0 as an affine map of (y, p), for the controllers
    /// whose z_0 is free within x_k ⊖ E (robust tube MPC); `None` when z_0 = x_k.
    pub nominal_start: Option<Affine>,
    /// Whether the one-candidate check ([`TrackingSpec::first_step`]) is imposed.
    pub first_step: bool,
    /// DS-RMPC's recursion (`None` for the other controllers).
    pub recursion: Option<Recursion>,
    /// The recursive tubes (Section 4.5), when the recursion uses them.
    pub recursive_tubes: Option<RecursiveTubes>,
    /// The terminal set of the certificate plan ([`Recursion::FirstStep`]): that of the
    /// recursive tubes.
    pub certificate_terminal: Option<TerminalSet>,
    /// Offset in y of the certificate plan (c'_0, …, c'_{N−1}, θ̃') ([`Recursion::FirstStep`]).
    pub certificate_offset: Option<usize>,
    /// Where the design's time went.
    pub timings: DesignTimings,
    #[serde(skip)]
    target: TargetCalculator,
    #[serde(skip)]
    problem: Problem,
    #[serde(skip)]
    estimator_proto: Estimator,
}

/// The row names used in emptiness messages (the region's rows by the region).
fn xnames(c: &crate::design::Constraints) -> impl Fn(usize) -> String + '_ {
    move |j| c.state_row_name(j)
}
fn uname(j: usize) -> String {
    format!("constraints.input row {j}")
}

impl TrackingDesign {
    /// The offline design of the controller `kind` for `problem`.
    pub fn new(problem: &Problem, kind: ControllerKind) -> Result<Self, DesignError> {
        Self::from_family(problem, &kind)
    }

    /// The designs of several controllers for one problem, in parallel, in the order of
    /// `kinds`. DS-RMPC and stochastic MPC share their scenario samples (the quantiles η_i^w
    /// do not depend on D), which are drawn once, before both; each result equals that of
    /// [`TrackingDesign::new`].
    pub fn new_many(problem: &Problem, kinds: &[ControllerKind]) -> Vec<Result<Self, DesignError>> {
        Self::new_many_observed(problem, kinds, &|_, _| {})
    }

    /// [`TrackingDesign::new_many`], calling `done(kind, seconds)` as each design finishes (from
    /// the thread that made it), e.g. for progress output.
    pub fn new_many_observed(
        problem: &Problem,
        kinds: &[ControllerKind],
        done: &(dyn Fn(ControllerKind, f64) + Sync),
    ) -> Vec<Result<Self, DesignError>> {
        use rayon::prelude::*;
        // Before the shared samples, which use the problem's shapes.
        if let Err(e) = problem.validate() {
            return kinds.iter().map(|_| Err(e.clone().into())).collect();
        }
        let tubes_of = |k: &ControllerKind| k.is_dsrmpc() || *k == ControllerKind::Smpc;
        let started = Instant::now();
        // Errors here are left to the designs themselves, which report them in context.
        let shared = if kinds.iter().filter(|k| tubes_of(k)).count() >= 2 {
            feedback_design(problem)
                .ok()
                .and_then(|fb| super::dsrmpc::shared_quantiles(problem, &fb).ok().flatten())
        } else {
            None
        };
        let shared_seconds = started.elapsed().as_secs_f64();
        kinds
            .par_iter()
            .map(|&k| {
                let s = if tubes_of(&k) { shared.as_ref() } else { None };
                let res = Self::new_shared(problem, k, s);
                done(k, started.elapsed().as_secs_f64());
                let mut d = res?;
                if s.is_some() {
                    d.timings.shared_samples = shared_seconds;
                }
                Ok(d)
            })
            .collect()
    }

    fn new_shared(
        problem: &Problem,
        kind: ControllerKind,
        shared: Option<&crate::tightening::ScenarioQuantiles>,
    ) -> Result<Self, DesignError> {
        Self::design_with(problem, &kind, &|fb| {
            kind.specify_shared(problem, fb, shared)
        })
    }

    /// The design of `family` whose specification `specify` makes for the feedback: the path
    /// of every design, built-in ([`TrackingDesign::new`]) or not
    /// ([`TrackingDesign::from_family`]).
    pub(crate) fn design_with(
        problem: &Problem,
        family: &dyn ControllerFamily,
        specify: &dyn Fn(&FeedbackDesign) -> Result<Specification, DesignError>,
    ) -> Result<Self, DesignError> {
        // A problem built or changed field by field gets its errors here rather than a panic
        // inside a set computation.
        problem.validate()?;
        let started = Instant::now();
        let fb = family.feedback(problem)?;
        check_feedback(problem, family.name(), &fb)?;
        let feedback = started.elapsed().as_secs_f64();
        let specification = specify(&fb)?;
        let tightening = started.elapsed().as_secs_f64() - feedback;
        let mut design = Self::from_spec(problem, family, fb, specification)?;
        design.timings.feedback = feedback;
        design.timings.tightening = tightening;
        design.timings.total = started.elapsed().as_secs_f64();
        Ok(design)
    }

    /// Builds the design of `family` from a specification made beforehand for the feedback
    /// `fb` (e.g. by [`ControllerFamily::specify`]): the terminal set for tracking, the
    /// condensed OCP (17), the offset gain of the setpoint shift (20) and the estimator of the
    /// settings when `specification.tracking.estimate_disturbance`. The specification and the
    /// feedback are checked against the problem first (lengths, finiteness); every tightened
    /// set must keep a point ([`DesignError::TighteningEmpties`] otherwise).
    pub fn from_spec(
        problem: &Problem,
        family: &dyn ControllerFamily,
        fb: FeedbackDesign,
        specification: Specification,
    ) -> Result<Self, DesignError> {
        let Specification {
            tracking: spec,
            tubes,
            rpi,
        } = specification;
        let name = family.name();
        problem.validate()?;
        check_feedback(problem, name, &fb)?;
        check_spec(problem, name, &spec, tubes.as_ref(), rpi.as_ref())?;
        let kind = family.builtin();
        let s = &problem.controller;
        let model = &problem.model;
        let (n, m) = (model.n_states(), model.n_inputs());
        let n_horizon = s.horizon;
        let n_hat = s.terminal.terminal_horizon;
        let target = TargetCalculator::new(model, &s.r)?;
        let nt = target.dim();
        let c = &problem.constraints;
        let need = n_horizon + n_hat + 1;
        let started = Instant::now();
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
        .map_err(|e| recursion_context(name, &spec, Recursion::Recursive, e))?;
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
            fit().map_err(|e| recursion_context(name, &spec, Recursion::FirstStep, e))?;
        }
        let checks = started.elapsed().as_secs_f64();
        // Δ = D ⊕ W and the supports of one step of it along the rows of the tail steps
        // L + t (the recursive tubes' growth beyond the exact steps).
        let delta = super::dsrmpc::delta_set(
            problem,
            spec.recursion
                .as_ref()
                .is_some_and(|(_, r)| r.ignores_mismatch),
        )?;
        let l_steps = n_horizon + n_hat;
        let rows_l = tube_rows_of(&c.h, &c.g, &fb.k) * fb.phi.pow(l_steps as u32);
        let rec = spec.recursion.as_ref().map(|(_, r)| r);
        let next = |phi_t: &DMatrix<f64>,
                    ex: &DVector<f64>,
                    eu: &DVector<f64>|
         -> Result<(DVector<f64>, DVector<f64>), crate::sets::SetError> {
            let (sx, su) = step_supports(&delta, &(&rows_l * phi_t), c.h.nrows())?;
            // Only called through `tail`, which exists only with recursive tubes.
            Ok(match rec {
                Some(r) => r.tail_next(ex, eu, &sx, &su),
                None => (ex.clone(), eu.clone()),
            })
        };
        let tail = rec.map(|r| TerminalTail {
            start_x: &r.eta[l_steps],
            start_u: &r.mu[l_steps],
            next: &next,
        });
        // Z_f^e for back-offs `state`, `input` (index i = 0..=L), bounds and tail.
        let terminal_for = |state: &[DVector<f64>],
                            input: &[DVector<f64>],
                            bar: (&DVector<f64>, &DVector<f64>),
                            tail: Option<TerminalTail<'_>>|
         -> Result<TerminalSet, crate::terminal::TerminalError> {
            let em: Vec<DVector<f64>> = (0..n_hat).map(|j| state[n_horizon + j].clone()).collect();
            let um: Vec<DVector<f64>> = (0..n_hat).map(|j| input[n_horizon + j].clone()).collect();
            terminal_set(
                &TerminalInput {
                    phi: &fb.phi,
                    k: &fb.k,
                    h: &c.h,
                    f: &c.f,
                    g: &c.g,
                    g_rhs: &c.g_rhs,
                    region_rows: c.region_rows,
                    mx: target.mx(),
                    mu: target.mu(),
                    eta_mode2: &em,
                    mu_mode2: &um,
                    eta_bar: bar.0,
                    mu_bar: bar.1,
                    tail,
                },
                &s.terminal,
            )
        };
        let terminal = terminal_for(
            &spec.state_backoff,
            &spec.input_backoff,
            (&spec.state_bar, &spec.input_bar),
            match &spec.recursion {
                Some((Recursion::Recursive, _)) => tail,
                _ => None,
            },
        )
        .map_err(|e| recursion_context(name, &spec, Recursion::Recursive, e.into()))?;
        let certificate_terminal = match &spec.recursion {
            Some((Recursion::FirstStep, r)) => Some(
                terminal_for(&r.eta, &r.mu, (&r.eta_bar, &r.mu_bar), tail)
                    .map_err(|e| recursion_context(name, &spec, Recursion::FirstStep, e.into()))?,
            ),
            _ => None,
        };
        let after_terminal = started.elapsed().as_secs_f64();
        let t_weight = match &s.offset_weight {
            Some(t) => t.clone(),
            None => &fb.p * 100.0,
        };

        // Condensed OCP (17).
        let nz0 = spec.initial_set.as_ref().map_or(0, |s0| s0.n_variables(n));
        let plan_vars = nz0 + n_horizon * m + nt;
        let certificate_offset = certificate_terminal.as_ref().map(|_| plan_vars);
        let ny = plan_vars + certificate_offset.map_or(0, |_| n_horizon * m + nt);
        let np = n + nt;
        let x = Affine::p_block(0, n, ny, np);
        let theta = Affine::p_block(n, nt, ny, np);
        let theta_t = Affine::y_block(nz0 + n_horizon * m, nt, ny, np);
        let x_t = theta_t.premul(target.mx());
        let u_t = theta_t.premul(target.mu());
        let x_bar = theta.premul(target.mx());
        let mut residuals = Vec::new();
        let mut constraints = Vec::new();
        let mut z = match &spec.initial_set {
            Some(InitialSet::Halfspaces { h, rhs }) => {
                let z0 = Affine::y_block(0, n, ny, np);
                constraints.push((x.sub(&z0).premul(h), rhs.clone()));
                z0
            }
            Some(InitialSet::Generators {
                matrix,
                block_a,
                block_b,
            }) => {
                for i in 0..nz0 / n {
                    constraints.push((
                        Affine::y_block(i * n, n, ny, np).premul(block_a),
                        block_b.clone(),
                    ));
                }
                let mut z0 = x.clone();
                z0.y.columns_mut(0, nz0).copy_from(&(-matrix));
                z0
            }
            None => x.clone(),
        };
        let nominal_start = spec.initial_set.as_ref().map(|_| z.clone());
        let mut zs = vec![z.clone()];
        let mut vs = Vec::new();
        for i in 0..n_horizon {
            let ci = Affine::y_block(nz0 + i * m, m, ny, np);
            let v = z.premul(&fb.k).add(&ci);
            residuals.push((z.sub(&x_t), s.q.clone()));
            residuals.push((v.sub(&u_t), s.r.clone()));
            if i >= 1 {
                constraints.push((z.premul(&c.h), &c.f - &spec.state_backoff[i]));
            }
            constraints.push((v.premul(&c.g), &c.g_rhs - &spec.input_backoff[i]));
            vs.push(v);
            z = z.premul(&fb.phi).add(&ci.premul(model.b()));
            zs.push(z.clone());
        }
        residuals.push((z.sub(&x_t), fb.p.clone()));
        residuals.push((x_bar.sub(&x_t), t_weight.clone()));
        let zt = Affine::vstack(&[z.clone(), theta_t.clone()], ny, np);
        constraints.push((zt.premul(&terminal.a), terminal.b.clone()));
        if spec.first_step {
            first_step_constraints(
                problem,
                &fb,
                &target,
                &spec,
                &terminal,
                (&zs, &vs, &x_t, &u_t, &theta_t),
                &mut constraints,
            )?;
        }
        if let (Some(off), Some(ct), Some((_, r))) =
            (certificate_offset, &certificate_terminal, &spec.recursion)
        {
            certificate_constraints(
                problem,
                &fb,
                &target,
                r,
                ct,
                &delta,
                (&zs[1], off, ny, np),
                &mut constraints,
            )?;
        }
        let mut qp = CondensedQp::build(&residuals, &constraints, ny, np);
        if let Some(off) = certificate_offset {
            let top = (nz0..off).map(|j| qp.hessian[(j, j)]).fold(0.0, f64::max);
            let ridge = CERTIFICATE_RIDGE * top.max(f64::MIN_POSITIVE);
            for j in off..ny {
                qp.hessian[(j, j)] += ridge;
            }
        }
        if let Some(InitialSet::Generators { .. }) = &spec.initial_set {
            let top = (0..nz0).map(|j| qp.hessian[(j, j)]).fold(0.0, f64::max);
            let ridge = GENERATOR_RIDGE * top.max(f64::MIN_POSITIVE);
            for j in 0..nz0 {
                qp.hessian[(j, j)] += ridge;
            }
        }

        // The unconstrained closed-loop gain u = F x + F_θ θ, for the offset correction.
        let umap = qp
            .unconstrained_map()
            .ok_or_else(|| DesignError::Settings {
                key: "controller".into(),
                reason: "the OCP Hessian is singular (check R > 0 and T > 0)".into(),
            })?;
        // u = K(x − z_0) + v_0 = K x + c_0 also when z_0 is free, so F = K + ∂c_0/∂x.
        let mut unconstrained_gain = fb.k.clone();
        unconstrained_gain += umap.view((nz0, 0), (m, n));
        let offset_gain = if spec.estimate_disturbance {
            match s.offset_correction {
                OffsetCorrection::ClosedLoop => offset_matrix(model, &unconstrained_gain)?,
                OffsetCorrection::Lqr => offset_matrix(model, &fb.k)?,
            }
        } else {
            DMatrix::zeros(model.n_outputs(), n)
        };
        let estimator_proto = if spec.estimate_disturbance {
            build_estimator(problem)?
        } else {
            Estimator::None(NoEstimator::new(n))
        };
        // DS-RMPC names its recursion also when plain; a user's family by its specification.
        let recursion = match kind {
            Some(k) => k.recursion(problem.controller.dsrmpc_recursion),
            None => spec.recursion.as_ref().map(|(r, _)| *r),
        };
        let admissible_setpoints =
            admissible_setpoints(problem, &target, &spec.state_bar, &spec.input_bar)?;
        Ok(Self {
            kind,
            name: name.to_string(),
            label: family.label().to_string(),
            feedback: fb,
            tubes,
            rpi,
            state_backoff: spec.state_backoff,
            input_backoff: spec.input_backoff,
            state_bar: spec.state_bar,
            input_bar: spec.input_bar,
            qp,
            offset_weight: t_weight,
            unconstrained_gain,
            offset_gain,
            horizon: n_horizon,
            c_offset: nz0,
            nominal_start,
            first_step: spec.first_step,
            recursion,
            recursive_tubes: spec.recursion.map(|(_, r)| r),
            certificate_terminal,
            certificate_offset,
            timings: DesignTimings {
                checks,
                terminal_n_star: terminal.n_star_seconds,
                terminal_reduction: terminal.reduction_seconds,
                qp: started.elapsed().as_secs_f64() - after_terminal,
                total: started.elapsed().as_secs_f64(),
                ..DesignTimings::default()
            },
            admissible_setpoints,
            terminal,
            target,
            problem: problem.clone(),
            estimator_proto,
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

    /// A fresh estimator for one closed loop.
    pub fn estimator(&self) -> Estimator {
        self.estimator_proto.clone()
    }
}

/// The weight of ½ρ‖(c', θ̃')‖² on the certificate plan of [`Recursion::FirstStep`], relative
/// to the largest diagonal entry of the plan's Hessian block. The certificate does not enter
/// the cost (16); the ridge keeps the Hessian positive definite and picks the smallest
/// certificate. It never affects feasibility, and changes the plan only when a certificate row
/// binds, by a cost fraction of order ρ.
pub const CERTIFICATE_RIDGE: f64 = 1e-6;
/// The error for a part `what` of the design of `controller` that does not fit the problem.
fn unfit(controller: &str, what: &str, reason: String) -> DesignError {
    DesignError::Settings {
        key: format!("{controller}: {what}"),
        reason,
    }
}

/// Checks a vector's length and that its entries are finite.
fn check_vector(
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
fn check_matrix(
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
fn check_feedback(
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
fn check_spec(
    problem: &Problem,
    controller: &str,
    spec: &TrackingSpec,
    tubes: Option<&Tubes>,
    rpi: Option<&RpiSet>,
) -> Result<(), DesignError> {
    let c = &problem.constraints;
    let n = problem.model.n_states();
    let (rx, ru) = (c.h.nrows(), c.g.nrows());
    let s = &problem.controller;
    let need = s.horizon + s.terminal.terminal_horizon + 1;
    let steps = |what: &str, vs: &[DVector<f64>], len: usize, rows: &str| {
        if vs.len() < need {
            return Err(unfit(
                controller,
                what,
                format!(
                    "has {} entries, back-offs for the prediction steps 0..=N + N_hat ({need}) are needed",
                    vs.len()
                ),
            ));
        }
        for (i, v) in vs.iter().enumerate() {
            check_vector(controller, &format!("{what}[{i}]"), v, len, rows)?;
        }
        Ok(())
    };
    steps(
        "state_backoff",
        &spec.state_backoff,
        rx,
        "state constraint rows",
    )?;
    steps(
        "input_backoff",
        &spec.input_backoff,
        ru,
        "input constraint rows",
    )?;
    check_vector(
        controller,
        "state_bar",
        &spec.state_bar,
        rx,
        "state constraint rows",
    )?;
    check_vector(
        controller,
        "input_bar",
        &spec.input_bar,
        ru,
        "input constraint rows",
    )?;
    match &spec.initial_set {
        Some(InitialSet::Halfspaces { h, rhs }) => {
            check_matrix(controller, "initial_set H", h, (None, Some(n)))?;
            check_vector(controller, "initial_set rhs", rhs, h.nrows(), "rows of H")?;
        }
        Some(InitialSet::Generators {
            matrix,
            block_a,
            block_b,
        }) => {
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
            )?;
        }
        None => {}
    }
    if let Some((_, r)) = &spec.recursion {
        steps("recursive tau", &r.eta, rx, "state constraint rows")?;
        steps("recursive mu", &r.mu, ru, "input constraint rows")?;
        steps("recursive step_x", &r.step_x, rx, "state constraint rows")?;
        steps("recursive step_u", &r.step_u, ru, "input constraint rows")?;
        check_vector(
            controller,
            "recursive tau_bar",
            &r.eta_bar,
            rx,
            "state constraint rows",
        )?;
        check_vector(
            controller,
            "recursive mu_bar",
            &r.mu_bar,
            ru,
            "input constraint rows",
        )?;
        check_vector(
            controller,
            "recursive floor_state",
            &r.eta_floor,
            rx,
            "state constraint rows",
        )?;
        check_vector(
            controller,
            "recursive floor_input",
            &r.mu_floor,
            ru,
            "input constraint rows",
        )?;
        if r.exact_steps != need - 1 {
            return Err(unfit(
                controller,
                "recursive exact_steps",
                format!("is {}, N + N_hat = {} is needed", r.exact_steps, need - 1),
            ));
        }
    }
    if let Some(t) = tubes {
        steps("tubes eta", &t.eta, rx, "state constraint rows")?;
        steps("tubes mu", &t.mu, ru, "input constraint rows")?;
        check_vector(
            controller,
            "tubes eta_bar",
            &t.eta_bar,
            rx,
            "state constraint rows",
        )?;
        check_vector(
            controller,
            "tubes mu_bar",
            &t.mu_bar,
            ru,
            "input constraint rows",
        )?;
    }
    if let Some(e) = rpi {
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
    }
    Ok(())
}

/// Checks that the tightened sets of a set of back-offs keep a point (`symbol` names them in
/// the messages: eta or tau).
fn check_backoffs(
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

/// Wraps a design error that comes from the recursive tubes (`which` is the recursion that
/// used them) as [`DesignError::RecursionDoesNotFit`], naming the controller.
fn recursion_context(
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
fn certificate_constraints(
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
fn first_step_constraints(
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

/// Builds the estimator chosen in the settings.
fn build_estimator(problem: &Problem) -> Result<Estimator, DesignError> {
    let model = &problem.model;
    Ok(match &problem.controller.estimator {
        EstimatorSettings::Kalman {
            disturbance_variance,
            measurement_variance,
        } => {
            let n = model.n_states();
            // The defaults are scaled to W's extent per state (see `default_kalman_variances`).
            let half: Vec<f64> = match problem.w.set().bounding_box() {
                Ok(bb) => (0..n)
                    .map(|i| 0.5 * (bb.upper()[i] - bb.lower()[i]))
                    .collect(),
                Err(_) => vec![f64::NAN; n],
            };
            let (dd, md) = crate::estimator::default_kalman_variances(&half);
            let dv = disturbance_variance.map_or(dd, |v| vec![v; n]);
            let mv = measurement_variance.map_or(md, |v| vec![v; n]);
            let largest = |v: &[f64]| v.iter().copied().fold(0.0f64, f64::max);
            Estimator::Kalman(
                KalmanEstimator::new_diagonal(model.a(), model.b(), problem.w.second_moment(), &dv, &mv)
                    .map_err(|e| DesignError::Linalg {
                        context: format!(
                            "controller.estimator: Kalman gains of the estimator (21) for disturbance_variance = {} and measurement_variance = {} (largest per state{}) against E[ww'] (largest entry {})",
                            Num(largest(&dv)),
                            Num(largest(&mv)),
                            if disturbance_variance.is_none() || measurement_variance.is_none() {
                                "; omitted ones scaled to W's half-widths"
                            } else {
                                ""
                            },
                            Num(problem.w.second_moment().amax())
                        ),
                        cause: e,
                    })?,
            )
        }
        EstimatorSettings::Filter { lambda } => {
            Estimator::Filter(FilterEstimator::new(model.a(), model.b(), *lambda))
        }
        EstimatorSettings::None => Estimator::None(NoEstimator::new(model.n_states())),
    })
}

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
    /// unless the user gave one ([`TrackingMpc::with_estimator`]).
    estimator: Box<dyn DisturbanceEstimator + Send>,
    /// Whether the estimate is checked for NaN and infinite entries (a user's estimator).
    check_estimate: bool,
    /// Built on first use by the fallback policy.
    projector: Option<InputProjector>,
    p: DVector<f64>,
    q: DVector<f64>,
    b: DVector<f64>,
    y: DVector<f64>,
    y_prev: DVector<f64>,
    has_prev: bool,
    s: DVector<f64>,
    theta: DVector<f64>,
    tail: DVector<f64>,
    xs: DVector<f64>,
    /// z_0 of the last optimal plan (robust tube MPC), see [`Controller::nominal_state`].
    z0: DVector<f64>,
    z0_valid: bool,
}

impl TrackingMpc {
    /// A controller instance with the default backend (the active-set solver, Clarabel as its
    /// backup).
    pub fn new(design: Arc<TrackingDesign>) -> Result<Self, ControllerError> {
        Self::with_backend(design, QpBackend::default())
    }

    /// A controller instance with the chosen backend. With the active-set backend, a solve that
    /// fails (iteration cap or numerical trouble, not certified infeasibility) is repeated with
    /// Clarabel before the fallback policy is used.
    pub fn with_backend(
        design: Arc<TrackingDesign>,
        backend: QpBackend,
    ) -> Result<Self, ControllerError> {
        let setup = ControllerError::Setup;
        match backend {
            QpBackend::Clarabel => {
                let clarabel = ClarabelQp::new(&design.qp.hessian, &design.qp.a).map_err(setup)?;
                Self::with_solver(design, Box::new(clarabel))
            }
            QpBackend::ActiveSet => {
                let fast = ActiveSetQp::new(
                    &design.qp.hessian,
                    &design.qp.a,
                    ActiveSetSettings::default(),
                )
                .map_err(setup)?;
                let mut me = Self::with_solver(design, Box::new(fast))?;
                me.use_backup = true;
                Ok(me)
            }
        }
    }

    /// A controller instance with the chosen backend and a user's estimator of d in place of
    /// the one of the design's settings (the Kalman estimator (21), the filter (22) or none).
    /// The estimate enters the law through the setpoint shift s = s_des − G_off d̂ (20), so it
    /// has no effect on a design that does not estimate d (stochastic, robust tube and nominal
    /// MPC: G_off = 0), although the estimator is still called. See [`DisturbanceEstimator`]
    /// for what the estimator must do. A step whose estimate has the wrong length returns
    /// [`ControllerError::Dimension`]; one whose estimate has a NaN or infinite entry although
    /// the measured state is finite returns [`ControllerError::NonFinite`] (once the state
    /// itself is not finite, the loop has diverged and the step goes on, as with the
    /// built-ins, for the closed-loop statistics to count it). Either way the input is left
    /// alone and [`DisturbanceEstimator::apply`] is not called.
    pub fn with_estimator(
        design: Arc<TrackingDesign>,
        backend: QpBackend,
        estimator: Box<dyn DisturbanceEstimator + Send>,
    ) -> Result<Self, ControllerError> {
        let mut me = Self::with_backend(design, backend)?;
        me.estimator = estimator;
        me.check_estimate = true;
        Ok(me)
    }

    /// A controller instance with the given QP backend (set up for `design.qp`). The solver is
    /// `Send` so that a controller can move to the thread that runs the loop (and a Python
    /// controller be collected on any thread).
    pub fn with_solver(
        design: Arc<TrackingDesign>,
        solver: Box<dyn QpSolver + Send>,
    ) -> Result<Self, ControllerError> {
        let estimator: Box<dyn DisturbanceEstimator + Send> = Box::new(design.estimator());
        let c = &design.problem.constraints;
        // Checked here so that the lazy construction in the fallback cannot fail later.
        InputProjector::new(&c.g, &c.g_rhs)?;
        let (ny, nc) = (design.qp.n_variables(), design.qp.n_constraints());
        let np = design.qp.f.ncols();
        let (p_out, m) = (
            design.problem.model.n_outputs(),
            design.problem.model.n_inputs(),
        );
        let nt = design.target.dim();
        Ok(Self {
            solver,
            backup: None,
            use_backup: false,
            estimator,
            check_estimate: false,
            projector: {
                let c = &design.problem.constraints;
                InputProjector::new(&c.g, &c.g_rhs).ok()
            },
            p: DVector::zeros(np),
            q: DVector::zeros(ny),
            b: DVector::zeros(nc),
            y: DVector::zeros(ny),
            y_prev: DVector::zeros(ny),
            has_prev: false,
            s: DVector::zeros(p_out),
            theta: DVector::zeros(nt),
            tail: DVector::zeros(m),
            xs: DVector::zeros(design.problem.model.n_states()),
            z0: DVector::zeros(design.problem.model.n_states()),
            z0_valid: false,
            design,
        })
    }

    /// The design.
    pub fn design(&self) -> &TrackingDesign {
        &self.design
    }

    /// The last optimal (or shifted) decision vector (c_0, …, c_{N−1}, θ̃).
    pub fn plan(&self) -> &DVector<f64> {
        &self.y_prev
    }
}

impl Controller for TrackingMpc {
    fn name(&self) -> &str {
        &self.design.name
    }
    fn nominal_state(&self) -> Option<&DVector<f64>> {
        self.z0_valid.then_some(&self.z0)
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
        self.has_prev = false;
        self.z0_valid = false;
        self.y_prev.fill(0.0);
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
        // The safe input policy (documented on the error): a non-finite measurement or setpoint
        // gets U's Chebyshev centre, and neither the estimator nor the warm start sees it.
        let bad_x = !x.iter().all(|v| v.is_finite());
        if bad_x || !setpoint.iter().all(|v| v.is_finite()) {
            let safe = self.projector.as_ref().is_some_and(|p| p.safe_input(u));
            if !safe {
                // U without a Chebyshev centre (unbounded): the point of U nearest to 0.
                u.fill(0.0);
                if let Some(p) = self.projector.as_mut() {
                    p.project(u);
                }
            }
            // The previous plan stays (a later fallback still shifts it); only this step has
            // no plan of its own to report.
            self.z0_valid = false;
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
        self.s.copy_from(setpoint);
        add_mat_vec(
            &d.offset_gain,
            d_hat.as_slice(),
            -1.0,
            self.s.as_mut_slice(),
        );
        d.target.theta_into(&self.s, &mut self.theta);
        self.p.rows_mut(0, n).copy_from(x);
        self.p.rows_mut(n, self.theta.len()).copy_from(&self.theta);
        d.qp.online_data(&self.p, &mut self.q, &mut self.b);
        let mut qp_status = self.solver.solve(&self.q, &self.b, &mut self.y);
        if qp_status == QpStatus::Failed && self.use_backup {
            if self.backup.is_none() {
                if let Ok(c) = ClarabelQp::new(&d.qp.hessian, &d.qp.a) {
                    self.backup = Some(Box::new(c));
                }
            }
            if let Some(b) = self.backup.as_mut() {
                qp_status = b.solve(&self.q, &self.b, &mut self.y);
            }
        }
        let mut clipped = false;
        let status = if qp_status == QpStatus::Solved {
            u.copy_from(&self.y.rows(d.c_offset, m));
            add_mat_vec(&d.feedback.k, x.as_slice(), 1.0, u.as_mut_slice());
            if let Some(z0) = &d.nominal_start {
                let out = self.z0.as_mut_slice();
                mat_vec(&z0.y, self.y.as_slice(), 1.0, out);
                add_mat_vec(&z0.p, self.p.as_slice(), 1.0, out);
                self.z0_valid = true;
            }
            self.y_prev.copy_from(&self.y);
            self.has_prev = true;
            // The QP's rows hold to a tolerance relative to their terms, which for a huge state
            // (1e16) is far beyond U's bounds (u = 1.8e15 against |u| <= 0.8 came out): the
            // input is checked against U itself and clipped into it, counted.
            if let Some(p) = self.projector.as_mut() {
                if !p.admissible(u) {
                    p.project(u);
                    clipped = true;
                }
            }
            StepStatus::Optimal
        } else {
            self.z0_valid = false;
            // Fallback: the shifted previous plan with the tube feedback, projected onto U.
            let nh = d.horizon;
            let nt = self.theta.len();
            let co = d.c_offset;
            if self.has_prev {
                // The previous artificial steady state: x̃ = M_x θ̃, ũ = M_u θ̃.
                let theta_prev = self.y_prev.rows(co + nh * m, nt);
                self.xs.gemv(1.0, d.target.mx(), &theta_prev, 0.0);
                // mode-2 input offset c_N = ũ − K x̃
                self.tail.gemv(1.0, d.target.mu(), &theta_prev, 0.0);
                self.tail.gemv(-1.0, &d.feedback.k, &self.xs, 1.0);
                // Shift c_1..c_{N−1} to the front and append c_N.
                self.y_prev
                    .as_mut_slice()
                    .copy_within(co + m..co + nh * m, co);
                self.y_prev
                    .rows_mut(co + (nh - 1) * m, m)
                    .copy_from(&self.tail);
                u.gemv(1.0, &d.feedback.k, x, 0.0);
                *u += self.y_prev.rows(co, m);
            } else {
                // u = ū + K(x − x̄) for the current target.
                self.xs.copy_from(x);
                self.xs.gemv(-1.0, d.target.mx(), &self.theta, 1.0);
                u.gemv(1.0, d.target.mu(), &self.theta, 0.0);
                u.gemv(1.0, &d.feedback.k, &self.xs, 1.0);
            }
            if let Some(p) = self.projector.as_mut() {
                let before = p.clipped();
                p.project(u);
                clipped = p.clipped() > before;
            }
            StepStatus::Fallback
        };
        self.estimator.apply(u);
        Ok(StepReport {
            status,
            qp_status,
            solve_time: t0.elapsed(),
            input_clipped: clipped,
            setpoint_admissible: d.admissible_setpoints.contains(self.s.as_slice()),
        })
    }
}
