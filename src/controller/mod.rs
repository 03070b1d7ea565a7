//! Online controllers behind one [`Controller`] trait.

mod admissible;
mod builtin;
mod certificate;
mod design;
mod dsrmpc;
mod fallback;
mod family;
mod guarantee;
mod kind;
mod nominal;
mod online;
mod region;
mod rtmpc;
mod smpc;
mod spec;
mod spec_check;

pub use admissible::AdmissibleSetpoints;
pub use design::{Certificate, DesignTimings, TrackingDesign, CERTIFICATE_RIDGE};
pub use fallback::InputProjector;
pub use family::{ControllerFamily, Specification};
pub use guarantee::{Coverage, Guarantee};
pub use kind::{ControllerKind, UnknownController};
pub use online::{TrackingMpc, TrackingMpcBuilder};
pub use region::RegionEnforcement;
pub use rtmpc::{robust_tightening, robust_tube};
pub use spec::{InitialSet, TrackingSpec, GENERATOR_RIDGE};

use std::time::Duration;

use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::qp::QpStatus;

/// Why a controller step could not run.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ControllerError {
    /// A vector had the wrong length.
    #[error("{what}: expected length {expected}, found {found}")]
    Dimension {
        /// Which vector.
        what: &'static str,
        /// Expected.
        expected: usize,
        /// Found.
        found: usize,
    },
    /// The controller's QP (or the fallback's input projection) could not be set up.
    #[error("controller setup: {0}")]
    Setup(#[from] crate::qp::QpError),
    /// A vector had a NaN or infinite entry: the estimate d̂ of a user's
    /// [`crate::estimator::DisturbanceEstimator`] for a finite measurement
    /// ([`TrackingMpcBuilder::estimator`]); the step did not run.
    #[error("{what}: contains a NaN or infinite entry")]
    NonFinite {
        /// Which vector.
        what: &'static str,
    },
    /// The measured state or the setpoint given to the step has a NaN or infinite entry (a
    /// failed sensor, a diverged loop). The step applied the safe input policy: it wrote the
    /// safe input — U's Chebyshev centre, the input farthest from every bound of U (for an
    /// unbounded U, the point of U nearest to 0) — into `u`, and left the estimator, the warm
    /// start and the previous plan untouched, so that the next finite measurement is
    /// controlled as if this one had not happened. A NaN reading never becomes a NaN actuator
    /// command.
    #[error("{what}: contains a NaN or infinite entry; the safe input (the Chebyshev centre of U) was applied")]
    NonFiniteMeasurement {
        /// `"measured state"` or `"setpoint"`.
        what: &'static str,
    },
    /// A design whose public fields do not fit together (changed on a clone after
    /// [`TrackingDesign::new`]): refused by [`TrackingMpcBuilder::build`] before the online
    /// step could index past a buffer.
    #[error("the design's {field} {reason}")]
    Design {
        /// The field (`horizon`, `qp.f`, …).
        field: &'static str,
        /// What does not fit.
        reason: String,
    },
}

/// What happened in one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepStatus {
    /// The OCP was solved and its first input applied.
    Optimal,
    /// The OCP was infeasible or the solver failed; the fallback policy (see
    /// `docs/method.md`) chose the input.
    Fallback,
}

/// Report of one controller step.
#[derive(Debug, Clone, Copy)]
pub struct StepReport {
    /// Optimal or fallback.
    pub status: StepStatus,
    /// The QP's status.
    pub qp_status: QpStatus,
    /// Wall time of the whole step (estimator, data, solve).
    pub solve_time: Duration,
    /// The input was outside U and was brought into it: the fallback's candidate could not be
    /// projected onto U and was clipped
    /// ([`InputProjector::project`](crate::controller::InputProjector::project)), or the QP's
    /// solution for a huge state left U by more than 1e-9 of its bounds and was projected.
    pub input_clipped: bool,
    /// The setpoint the step tracked (s = s_des − G_off d̂) lies in the range the design can
    /// reach after its tightening ([`TrackingDesign::admissible_setpoints`]); false: the loop
    /// settles at the closest admissible steady state instead, with an offset, and the step
    /// says so (an unreachable setpoint was silent).
    pub setpoint_admissible: bool,
}

/// A receding-horizon controller: at each step it maps the measured state and the desired
/// setpoint to an input.
pub trait Controller {
    /// Short name (`dsrmpc`, …, or a user family's [`ControllerFamily::name`]).
    fn name(&self) -> &str;
    /// Restarts from the initial state (clears estimator and warm starts);
    /// [`ControllerError::Dimension`] when `x0` does not have n entries (the controller is
    /// then unchanged).
    fn reset(&mut self, x0: &DVector<f64>) -> Result<(), ControllerError>;
    /// Computes u_k for the measured x_k and desired setpoint s_k^des, writing it into `u`.
    fn step(
        &mut self,
        x: &DVector<f64>,
        setpoint: &DVector<f64>,
        u: &mut DVector<f64>,
    ) -> Result<StepReport, ControllerError>;
    /// The nominal state z_0 of the plan of the last step, for controllers whose tube is
    /// centred on a nominal trajectory that differs from x_k (robust tube MPC); `None` for the
    /// others and after a step that used the fallback policy.
    fn nominal_state(&self) -> Option<&DVector<f64>> {
        None
    }
}
