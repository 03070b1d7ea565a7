//! The built-in controllers as a [`ControllerFamily`]: how each [`ControllerKind`] chooses its
//! feedback and specifies its OCP (DS-RMPC in `dsrmpc.rs`, robust tube MPC in `rtmpc.rs`,
//! stochastic MPC in `smpc.rs`, nominal MPC in `nominal.rs`).

use super::family::{ControllerFamily, Specification};
use super::guarantee::{Coverage, Guarantee};
use super::kind::ControllerKind;
use crate::design::{
    feedback_design, tube_feedback_design, DesignError, FeedbackDesign, Problem, Recursion,
};
use crate::tightening::ScenarioQuantiles;

impl ControllerKind {
    /// [`ControllerFamily::specify`] for a built-in, with the scenario samples' quantiles
    /// η_i^w when computed beforehand for this problem and gain (`shared`, DS-RMPC and
    /// stochastic MPC: [`TrackingDesign::new_many`]).
    pub(crate) fn specify_shared(
        self,
        problem: &Problem,
        fb: &FeedbackDesign,
        shared: Option<&ScenarioQuantiles>,
    ) -> Result<Specification, DesignError> {
        Ok(match self {
            Self::Dsrmpc | Self::DsrmpcRecursive | Self::DsrmpcFirstStep => {
                let t = super::dsrmpc::tubes(problem, fb, shared)?;
                let recursion = self
                    .recursion(problem.controller.dsrmpc_recursion)
                    .unwrap_or_default();
                let rec = match recursion {
                    Recursion::Plain => None,
                    _ => Some(super::dsrmpc::recursive(problem, fb, &t, false)?),
                };
                let covers = Coverage::MismatchAndNoise;
                let mut guarantees = Vec::with_capacity(2);
                if rec.is_some() {
                    guarantees.push(Guarantee::RecursiveFeasibility { covers });
                }
                guarantees.push(Guarantee::ChanceConstraints { covers });
                Specification {
                    tracking: super::dsrmpc::spec(&t, recursion, rec),
                    tubes: Some(t),
                    rpi: None,
                    guarantees,
                }
            }
            Self::Smpc => {
                let t = super::smpc::tubes(problem, fb, shared)?;
                let rec = super::dsrmpc::recursive(problem, fb, &t, true)?;
                // Its certificate and tubes are for w alone (Lorenzen et al. 2017).
                let covers = Coverage::NoiseOnly;
                Specification {
                    tracking: super::smpc::spec(&t, rec),
                    tubes: Some(t),
                    rpi: None,
                    guarantees: vec![
                        Guarantee::RecursiveFeasibility { covers },
                        Guarantee::ChanceConstraints { covers },
                    ],
                }
            }
            Self::Rtmpc => {
                let e = super::rtmpc::rpi(problem, fb)?;
                Specification {
                    tracking: super::rtmpc::spec(problem, fb, &e)?,
                    tubes: None,
                    rpi: Some(e),
                    guarantees: vec![Guarantee::RobustStateConstraints],
                }
            }
            Self::Nominal => Specification::new(super::nominal::spec(problem)),
        })
    }
}

/// The built-in controllers: DS-RMPC (the tubes of Proposition 2 for D ⊕ W, estimator (21) or
/// (22) and the shift (20)), its recursive variants of Section 4.5, robust tube MPC (E, z_0
/// free), stochastic MPC (tubes for w alone, first-step constraint) and nominal MPC.
impl ControllerFamily for ControllerKind {
    fn name(&self) -> &str {
        ControllerKind::name(*self)
    }

    fn label(&self) -> &str {
        ControllerKind::label(*self)
    }

    /// Robust tube MPC uses its own gain when the scenario gives one
    /// (`[controller.rtmpc] feedback`); the others the scenario's.
    fn feedback(&self, problem: &Problem) -> Result<FeedbackDesign, DesignError> {
        match self {
            Self::Rtmpc => tube_feedback_design(problem),
            _ => feedback_design(problem),
        }
    }

    fn specify(
        &self,
        problem: &Problem,
        fb: &FeedbackDesign,
    ) -> Result<Specification, DesignError> {
        self.specify_shared(problem, fb, None)
    }

    fn builtin(&self) -> Option<ControllerKind> {
        Some(*self)
    }
}
