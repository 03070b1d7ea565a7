//! The names a program that designs and runs a controller needs, in one `use`:
//!
//! ```
//! use dsmpc::prelude::*;
//!
//! fn main() -> Result<(), Report> {
//!     let scenario = Scenario::default_dcdc()?;
//!     let design = Arc::new(TrackingDesign::new(&scenario.problem, ControllerKind::Dsrmpc)?);
//!     let mut mpc = TrackingMpc::new(design)?;
//!     let (x, setpoint, mut u) = (dvector![2.5, 2.8], dvector![0.0], DVector::zeros(1));
//!     mpc.reset(&x)?;
//!     let report = mpc.step(&x, &setpoint, &mut u)?;
//!     assert_eq!(report.status, StepStatus::Optimal);
//!     Ok(())
//! }
//! # main().unwrap();
//! ```
//!
//! With `fn main() -> Result<(), Report>` an error prints as its message and its causes, one
//! per line ([`Report`]), not as the `Debug` form of the error enum that `?` in a `main`
//! returning `Result<(), dsmpc::Error>` would print. The linear algebra and random number
//! crates are the ones dsmpc is built with ([`crate::nalgebra`], [`crate::rand`]): a program
//! that adds its own `nalgebra` or `rand` must use the same versions (0.33 and 0.9), or the
//! types do not match.

pub use std::sync::Arc;

pub use crate::controller::{
    Controller, ControllerError, ControllerKind, StepReport, StepStatus, TrackingDesign,
    TrackingMpc,
};
pub use crate::design::{Constraints, ControllerSettings, DesignError, Problem};
pub use crate::error::{Error, Report};
pub use crate::model::LinearModel;
pub use crate::plant::Plant;
pub use crate::qp::QpBackend;
pub use crate::scenario::Scenario;
pub use crate::sets::{BoxSet, HPolytope, SupportFunction};
pub use crate::study::{Study, StudyBuilder};
pub use crate::uncertainty::{DisturbanceSet, StochasticDisturbance, StochasticKind};
pub use nalgebra::{dmatrix, dvector, DMatrix, DVector};
