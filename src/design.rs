//! The offline design shared by the controllers: the problem data, the feedback gain K and
//! the terminal weight P (Section 4.1), the offset correction of (20).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::display::Num;
use crate::estimator::EstimatorSettings;
use crate::linalg::{solve_dare, solve_discrete_lyapunov, spectral_radius, LinalgError};
use crate::model::LinearModel;
use crate::sets::SetError;
use crate::target::TargetError;
use crate::terminal::{TerminalError, TerminalSettings};
use crate::tightening::{RpiError, RpiSettings, TighteningError, TighteningSettings};
use crate::uncertainty::{DisturbanceSet, StochasticDisturbance};

/// Why a design failed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DesignError {
    /// A linear-algebra routine failed.
    #[error("{context}: {cause}")]
    Linalg {
        /// What was being computed.
        context: String,
        /// The failure.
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
    /// An explicit feedback gain does not stabilize the model.
    #[error(
        "controller.feedback: Φ = A + BK has spectral radius {:.6} >= 1; K must stabilize (A, B)",
        Num(*.0)
    )]
    FeedbackNotStabilizing(f64),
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
    Qp(String),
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
                | Self::Rpi(RpiError::OriginNotInterior { .. } | RpiError::SCap { .. })
        )
    }
}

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
#[derive(Debug, Clone)]
pub struct Constraints {
    /// H (r×n): rows h_j'.
    pub h: DMatrix<f64>,
    /// f (r).
    pub f: DVector<f64>,
    /// ε_j per state row.
    pub eps_x: Vec<f64>,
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
pub fn feedback_design(problem: &Problem) -> Result<FeedbackDesign, DesignError> {
    let model = &problem.model;
    let s = &problem.controller;
    let k = match &s.feedback {
        Feedback::Named(FeedbackName::Lqr) => {
            solve_dare(model.a(), model.b(), &s.q, &s.r)
                .map_err(|e| DesignError::Linalg {
                    context: "LQR gain (DARE for controller.Q, controller.R)".into(),
                    cause: e,
                })?
                .k
        }
        Feedback::Matrix(rows) => {
            let (n, m) = (model.n_states(), model.n_inputs());
            if rows.len() != m || rows.iter().any(|r| r.len() != n) {
                return Err(DesignError::Settings {
                    key: "controller.feedback".into(),
                    reason: format!("K must be a {m}x{n} matrix (m inputs by n states)"),
                });
            }
            if rows.iter().flatten().any(|v| !v.is_finite()) {
                return Err(DesignError::Settings {
                    key: "controller.feedback".into(),
                    reason: "contains a NaN or infinite entry".into(),
                });
            }
            DMatrix::from_fn(m, n, |i, j| rows[i][j])
        }
    };
    let phi = model.a() + model.b() * &k;
    let rho = spectral_radius(&phi);
    if !(rho < 1.0) {
        return Err(DesignError::FeedbackNotStabilizing(rho));
    }
    let qk = &s.q + k.transpose() * &s.r * &k;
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
