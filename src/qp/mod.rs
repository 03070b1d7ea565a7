//! Quadratic programs: the condensed form of the OCPs, the [`QpSolver`] trait and backends.

mod active_set;
mod clarabel_backend;
mod condensed;

pub use active_set::{ActiveSetQp, ActiveSetSettings};
pub use clarabel_backend::ClarabelQp;
pub use condensed::{Affine, CondensedQp};

use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Why a QP backend could not be set up.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum QpError {
    /// The backend rejected the problem data.
    #[error("QP setup: {0}")]
    Setup(String),
}

/// Outcome of one solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QpStatus {
    /// Solved to the backend's tolerances.
    Solved,
    /// Certified primal infeasible.
    Infeasible,
    /// Iteration limit or numerical failure: no usable solution.
    Failed,
}

/// The online QP `min ½ yᵀ H y + qᵀ y  s.t.  A y ≤ b` with fixed H and A, where `q` and `b`
/// change at every step (they depend on x_k and the setpoint).
///
/// A solver given to [`crate::controller::TrackingMpcBuilder::solver`] must also be `Send`, so
/// that the controller can move to the thread of the control loop: a recorder that logs the
/// solves shares its log through `Arc<Mutex<_>>`, not `Rc<RefCell<_>>`.
pub trait QpSolver {
    /// Solves for the current `q` and `b`, writing the minimizer into `y` when solved.
    fn solve(&mut self, q: &DVector<f64>, b: &DVector<f64>, y: &mut DVector<f64>) -> QpStatus;
    /// Number of decision variables.
    fn n_variables(&self) -> usize;
    /// Number of inequality constraints.
    fn n_constraints(&self) -> usize;
    /// Forgets any warm start, so that the next solve is as from a fresh instance.
    fn reset_warm_start(&mut self) {}
}

/// The QP backends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum QpBackend {
    /// The project's dense dual active-set solver (Goldfarb–Idnani), warm-started; the default.
    #[default]
    ActiveSet,
    /// Clarabel's interior-point method (pure Rust): the reference, and the backup of the
    /// active-set solver.
    Clarabel,
}

impl QpBackend {
    /// Parses `active-set` or `clarabel`.
    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "active-set" | "fast" => Some(Self::ActiveSet),
            "clarabel" => Some(Self::Clarabel),
            _ => None,
        }
    }
    /// The name.
    pub fn name(self) -> &'static str {
        match self {
            Self::ActiveSet => "active-set",
            Self::Clarabel => "clarabel",
        }
    }
}
