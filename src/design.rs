//! The offline design shared by the controllers: the problem data, the feedback gain K and
//! the terminal weight P (Section 4.1), the offset correction of (20).

use nalgebra::DMatrix;
use serde::Serialize;
use thiserror::Error;

use crate::checks::InputError;
use crate::display::{Num, Nums};
use crate::linalg::{solve_dare, solve_discrete_lyapunov, spectral_radius, LinalgError};
use crate::model::LinearModel;
use crate::sets::SetError;
use crate::target::TargetError;
use crate::terminal::TerminalError;
use crate::tightening::{RpiError, TighteningError};

pub use crate::problem::{
    Constraints, ControllerSettings, Feedback, FeedbackName, OffsetCorrection, Problem, Recursion,
};

/// Why a design failed.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum DesignError {
    /// A linear-algebra routine failed.
    #[error("{context}: {cause}")]
    Linalg {
        /// What was being computed.
        context: String,
        /// The failure.
        #[source]
        cause: LinalgError,
    },
    /// The tightening failed.
    #[error(transparent)]
    Tightening(#[from] TighteningError),
    /// The terminal set failed.
    #[error(transparent)]
    Terminal(#[from] TerminalError),
    /// The target calculator failed.
    #[error(transparent)]
    Target(#[from] TargetError),
    /// The RPI set failed.
    #[error(transparent)]
    Rpi(#[from] RpiError),
    /// A set operation failed.
    #[error("{context}: {cause}")]
    Set {
        /// What was being computed.
        context: String,
        /// The failure.
        #[source]
        cause: SetError,
    },
    /// A tightened constraint set is empty.
    #[error("{set} is empty after tightening: {detail}")]
    TighteningEmpties {
        /// Which set, e.g. `Z_3 = {z : H z <= f - eta_3}`.
        set: String,
        /// Which rows and by how much.
        detail: String,
    },
    /// `feedback = "min_tightening"` found no gain whose tube leaves room in every constraint.
    #[error("{key} = \"min_tightening\": no stabilizing gain with ρ(A + BK) <= {} keeps the tube \
        inside the constraints: the best one found, K = {gain}, has a tightening ratio of {} >= 1 \
        (support of E or KE over the bound); robust tube MPC is not applicable with this D ⊕ \
        W", Num(*.rho_cap), Num(*.ratio))]
    TubeDoesNotFit {
        /// The setting.
        key: String,
        /// The best ratio found.
        ratio: f64,
        /// The best gain, as text.
        gain: String,
        /// The spectral-radius cap of the search.
        rho_cap: f64,
    },
    /// The recursive tubes of Section 4.5 leave no room (their back-offs grow towards the
    /// robust tube's, so they need about as much room as robust tube MPC).
    #[error("{controller}: the recursive tubes of Section 4.5 (tightening = \"recursive\" or first_step_constraint = true) leave no room: {cause}")]
    RecursionDoesNotFit {
        /// The controller's name.
        controller: String,
        /// What was found empty (in the message, as every cause in this crate).
        #[source]
        cause: Box<DesignError>,
    },
    /// An explicit feedback gain does not stabilize the model.
    #[error(
        "{key}: Φ = A + BK has spectral radius {:.6} >= 1; K must stabilize (A, B)",
        Num(*.rho)
    )]
    FeedbackNotStabilizing {
        /// The scenario key of the gain (`controller.feedback`, `controller.rtmpc.feedback`).
        key: String,
        /// ρ(A + BK).
        rho: f64,
    },
    /// An invalid setting.
    #[error("{key}: {reason}")]
    Settings {
        /// Scenario key.
        key: String,
        /// Why.
        reason: String,
    },
    /// The QP could not be set up.
    #[error("QP: {0}")]
    Qp(#[from] crate::qp::QpError),
    /// The problem's data or settings were rejected ([`Problem::validate`]).
    #[error(transparent)]
    Input(#[from] InputError),
}

impl DesignError {
    /// Whether the error says that the controller cannot be built for this (well-posed)
    /// system — a set computation that is genuinely impossible, reported with its numbers —
    /// rather than that the input is wrong or a computation failed:
    /// a tightened set that is empty ([`DesignError::TighteningEmpties`]), no steady-state
    /// margin, an empty or not finitely determined terminal set ([`TerminalError`]), Δ without
    /// the origin inside, or an RPI approximation needing s beyond its cap ([`RpiError`]).
    pub fn is_not_applicable(&self) -> bool {
        matches!(
            self,
            Self::TighteningEmpties { .. }
                | Self::Terminal(
                    TerminalError::NoSteadyStateMargin { .. }
                        | TerminalError::NotFinitelyDetermined(_)
                        | TerminalError::Empty
                )
                | Self::Rpi(
                    RpiError::OriginNotInterior { .. }
                        | RpiError::SCap { .. }
                        | RpiError::NoRoom(_)
                )
                | Self::TubeDoesNotFit { .. }
        ) || matches!(self, Self::RecursionDoesNotFit { cause, .. } if cause.is_not_applicable())
    }
}

/// K, Φ, P and ρ(Φ).
#[derive(Debug, Clone, Serialize)]
pub struct FeedbackDesign {
    /// K (u = Kx).
    pub k: DMatrix<f64>,
    /// Φ = A + BK.
    pub phi: DMatrix<f64>,
    /// P with P − ΦᵀPΦ = Q + KᵀRK (Section 4.1).
    pub p: DMatrix<f64>,
    /// ρ(Φ).
    pub spectral_radius: f64,
}

/// Designs K (LQR or given) and the infinite-horizon weight P of Section 4.1.
///
/// ```
/// use dsmpc::design::feedback_design;
/// use dsmpc::scenario::Scenario;
///
/// let problem = Scenario::default_dcdc()?.problem;
/// let fb = feedback_design(&problem)?;
/// // u = K x (python-control's dlqr returns the K of u = −K x).
/// assert_eq!(fb.k.shape(), (1, 2));
/// assert!(fb.spectral_radius < 1.0);
/// // P solves P − ΦᵀPΦ = Q + KᵀRK.
/// let s = &problem.controller;
/// let residual = &fb.p - fb.phi.transpose() * &fb.p * &fb.phi - &s.q - fb.k.transpose() * &s.r * &fb.k;
/// assert!(residual.amax() < 1e-8);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn feedback_design(problem: &Problem) -> Result<FeedbackDesign, DesignError> {
    feedback_design_with(problem, &problem.controller.feedback, "controller.feedback")
}

/// [`feedback_design`] for robust tube MPC: its own gain when the scenario gives one
/// (`[controller.rtmpc] feedback`).
pub fn tube_feedback_design(problem: &Problem) -> Result<FeedbackDesign, DesignError> {
    match &problem.controller.tube_feedback {
        Some(f) => feedback_design_with(problem, f, "controller.rtmpc.feedback"),
        None => feedback_design(problem),
    }
}

/// [`feedback_design`] for the gain `feedback`; `key` names it in errors.
pub fn feedback_design_with(
    problem: &Problem,
    feedback: &Feedback,
    key: &str,
) -> Result<FeedbackDesign, DesignError> {
    let model = &problem.model;
    let s = &problem.controller;
    let k = match feedback {
        Feedback::Named(FeedbackName::Lqr) => lqr_gain(problem)?,
        Feedback::Named(FeedbackName::MinTightening) => min_tightening_feedback(problem, key)?,
        Feedback::Matrix(rows) => explicit_gain(model, rows, key)?,
    };
    let phi = model.a() + model.b() * &k;
    let rho = spectral_radius(&phi);
    if !(rho < 1.0) {
        return Err(DesignError::FeedbackNotStabilizing {
            key: key.into(),
            rho,
        });
    }
    let qk = &s.q + k.transpose() * &s.r * &k;
    // A gain so large that Q + K'RK overflows is the setting's fault, not the Lyapunov
    // solver's ("Q contains NaN" named neither the key nor the reason).
    if qk.iter().any(|v| !v.is_finite()) || phi.iter().any(|v| !v.is_finite()) {
        return Err(DesignError::Settings {
            key: key.into(),
            reason: format!(
                "K is too large for floating point: A + BK or Q + K'RK overflows (largest |K| entry {})",
                Num(k.amax())
            ),
        });
    }
    let p = solve_discrete_lyapunov(&phi, &qk).map_err(|e| DesignError::Linalg {
        context: "terminal weight P (Lyapunov equation of Section 4.1)".into(),
        cause: e,
    })?;
    Ok(FeedbackDesign {
        k,
        phi,
        p,
        spectral_radius: rho,
    })
}

/// The unconstrained LQR gain for (Q, R).
fn lqr_gain(problem: &Problem) -> Result<DMatrix<f64>, DesignError> {
    let model = &problem.model;
    let s = &problem.controller;
    Ok(solve_dare(model.a(), model.b(), &s.q, &s.r)
        .map_err(|e| DesignError::Linalg {
            context: "LQR gain (DARE for controller.Q, controller.R)".into(),
            cause: e,
        })?
        .k)
}

/// The gain of [`crate::tube_gain::min_tightening_gain`] from the LQR gain, refused when its
/// tube does not fit.
fn min_tightening_feedback(problem: &Problem, key: &str) -> Result<DMatrix<f64>, DesignError> {
    let model = &problem.model;
    let start = lqr_gain(problem)?;
    let (k, ratio) = crate::tube_gain::min_tightening_gain(problem, &start);
    // A tube that does not fit ends here: the design would fail on the tightening
    // anyway, after computing an E for a possibly slow loop.
    if !(ratio < 1.0) {
        return Err(DesignError::TubeDoesNotFit {
            key: key.into(),
            ratio,
            gain: format!(
                "[{}]",
                k.row_iter()
                    .map(|r| format!("{:.6}", Nums(&r.iter().copied().collect::<Vec<_>>())))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            rho_cap: crate::tube_gain::MAX_SPECTRAL_RADIUS
                .max(spectral_radius(&(model.a() + model.b() * &start))),
        });
    }
    Ok(k)
}

/// An explicit gain given as rows, checked m×n and finite.
fn explicit_gain(
    model: &LinearModel,
    rows: &[Vec<f64>],
    key: &str,
) -> Result<DMatrix<f64>, DesignError> {
    let (n, m) = (model.n_states(), model.n_inputs());
    if rows.len() != m || rows.iter().any(|r| r.len() != n) {
        return Err(DesignError::Settings {
            key: key.into(),
            reason: format!("K must be a {m}x{n} matrix (m inputs by n states)"),
        });
    }
    if rows.iter().flatten().any(|v| !v.is_finite()) {
        return Err(DesignError::Settings {
            key: key.into(),
            reason: "contains a NaN or infinite entry".into(),
        });
    }
    Ok(DMatrix::from_fn(m, n, |i, j| rows[i][j]))
}

/// The matrix `G_off` of the setpoint shift `s = s_des − G_off d̂` (20), for the closed-loop
/// gain `f` (u = f x + … in the unconstrained regime).
pub fn offset_matrix(model: &LinearModel, f: &DMatrix<f64>) -> Result<DMatrix<f64>, DesignError> {
    let n = model.n_states();
    let m = DMatrix::identity(n, n) - model.a() - model.b() * f;
    let inv = m.try_inverse().ok_or_else(|| DesignError::Settings {
        key: "controller.offset_correction".into(),
        reason: "I − A − BF is singular (the unconstrained closed loop has an eigenvalue at 1)"
            .into(),
    })?;
    Ok((model.c() + model.d() * f) * inv)
}
