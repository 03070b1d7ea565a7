//! The TOML layout of a scenario file (see `docs/scenario.md`); unknown keys are errors.

use serde::Deserialize;

use crate::design::{Feedback, OffsetCorrection};
use crate::estimator::EstimatorSettings;
use crate::plant::ScheduleEntry;
use crate::terminal::TerminalSettings;
use crate::tightening::TighteningSettings;

/// Matrix as an array of rows.
pub type Rows = Vec<Vec<f64>>;

/// The whole file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawScenario {
    /// Scenario name.
    pub name: String,
    /// The controller's model.
    pub model: RawModel,
    /// The true plant (defaults to the model with no persistent disturbance).
    pub plant: Option<RawPlant>,
    /// D and W.
    pub uncertainty: RawUncertainty,
    /// Constraints.
    pub constraints: RawConstraints,
    /// Controller settings.
    pub controller: RawController,
    /// Simulation settings.
    pub simulation: RawSimulation,
}

/// `[model]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct RawModel {
    /// A.
    pub A: Rows,
    /// B.
    pub B: Rows,
    /// C.
    pub C: Rows,
    /// D (defaults to zero).
    pub D: Option<Rows>,
}

/// `[plant]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct RawPlant {
    /// A_p (defaults to the model's A).
    pub A: Option<Rows>,
    /// B_p (defaults to the model's B).
    pub B: Option<Rows>,
    /// Persistent disturbance schedule.
    #[serde(default)]
    pub persistent: Vec<ScheduleEntry>,
}

/// `[uncertainty]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawUncertainty {
    /// D (omitted: D = {0}).
    pub deterministic: Option<RawDeterministic>,
    /// W and its distribution.
    pub stochastic: RawStochastic,
}

/// `[uncertainty.deterministic]`: exactly one of a box, a polytope or `from_mismatch`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct RawDeterministic {
    /// Box lower bound.
    pub lower: Option<Vec<f64>>,
    /// Box upper bound.
    pub upper: Option<Vec<f64>>,
    /// Polytope H.
    pub H: Option<Rows>,
    /// Polytope h.
    pub h: Option<Vec<f64>>,
    /// Derived from a mismatch bound.
    pub from_mismatch: Option<RawMismatch>,
}

/// `from_mismatch = { ... }`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct RawMismatch {
    /// ΔA.
    pub delta_A: Rows,
    /// ΔB.
    pub delta_B: Rows,
    /// Lower bound of the persistent disturbance p.
    pub persistent_lower: Vec<f64>,
    /// Upper bound of p.
    pub persistent_upper: Vec<f64>,
    /// Operating region of the states, lower.
    pub state_lower: Vec<f64>,
    /// Operating region of the states, upper.
    pub state_upper: Vec<f64>,
    /// Operating region of the inputs, lower.
    pub input_lower: Vec<f64>,
    /// Operating region of the inputs, upper.
    pub input_upper: Vec<f64>,
}

/// `[uncertainty.stochastic]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct RawStochastic {
    /// `truncated_gaussian` or `uniform`.
    pub distribution: String,
    /// Gaussian covariance (before truncation).
    pub covariance: Option<Rows>,
    /// Box lower bound of W.
    pub lower: Option<Vec<f64>>,
    /// Box upper bound of W.
    pub upper: Option<Vec<f64>>,
    /// Polytope H of W.
    pub H: Option<Rows>,
    /// Polytope h of W.
    pub h: Option<Vec<f64>>,
}

/// `[constraints]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawConstraints {
    /// Chance constraints on the state.
    #[serde(default)]
    pub state: Vec<RawStateConstraint>,
    /// Hard input constraints.
    pub input: RawInputConstraints,
}

/// `[[constraints.state]]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawStateConstraint {
    /// h_j.
    pub h: Vec<f64>,
    /// f_j.
    pub f: f64,
    /// ε_j.
    pub epsilon: f64,
}

/// `[constraints.input]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct RawInputConstraints {
    /// G.
    pub G: Rows,
    /// g.
    pub g: Vec<f64>,
    /// ε_u of (15).
    pub epsilon: f64,
}

fn default_feedback() -> Feedback {
    Feedback::Named(crate::design::FeedbackName::Lqr)
}

/// `[controller]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct RawController {
    /// N.
    pub horizon: usize,
    /// Q.
    pub Q: Rows,
    /// R.
    pub R: Rows,
    /// T of (16) (defaults to 100 P).
    pub T: Option<Rows>,
    /// `"lqr"` or a matrix K.
    #[serde(default = "default_feedback")]
    pub feedback: Feedback,
    /// The estimator.
    #[serde(default)]
    pub estimator: EstimatorSettings,
    /// The gain in (20).
    #[serde(default)]
    pub offset_correction: OffsetCorrection,
    /// Tightening settings.
    #[serde(default)]
    pub tightening: TighteningSettings,
    /// Terminal set settings.
    #[serde(default)]
    pub terminal: TerminalSettings,
    /// ε of the RPI outer approximation (Raković et al. 2005) for robust tube MPC.
    pub rpi_epsilon: Option<f64>,
    /// The cap on s of the RPI approximation.
    pub rpi_max_s: Option<usize>,
}

/// `[simulation]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSimulation {
    /// x_0.
    pub x0: Vec<f64>,
    /// Steps per realization.
    pub steps: usize,
    /// Realizations.
    pub runs: usize,
    /// Seed.
    #[serde(default)]
    pub seed: u64,
    /// Desired setpoint schedule.
    #[serde(default)]
    pub reference: Vec<ScheduleEntry>,
}
