//! How a design keeps the state in the operating region over which D was derived: the region's rows are hard state rows of the OCP ([`crate::design::Constraints::
//! with_region`]); what that guarantees depends on the controller's tightening and recursion.

use serde::Serialize;

use super::{ControllerKind, TrackingDesign};
use crate::design::Recursion;

/// What a design guarantees about x_k staying in the operating region of D (the premise of
/// every promise that assumes d_k ∈ D).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RegionEnforcement {
    /// The problem has no region rows (D was not derived over a region).
    NoRegion,
    /// The region's rows are tightened for D ⊕ W and the OCP is recursively feasible for
    /// every d ∈ D, w ∈ W (DS-RMPC with the recursive tubes or the first-step certificate,
    /// robust tube MPC): from a feasible start in the region, x_k stays in it at every step.
    Enforced,
    /// The region's rows are tightened for D ⊕ W but the OCP is not recursively feasible
    /// (plain DS-RMPC): x_{k+1} is in the region for every d, w after every feasible step; a
    /// fallback step may leave it, which run/verify count (`region_outside_rate`).
    EnforcedAtFeasibleSteps,
    /// The controller does not model D (stochastic MPC tightens the rows for W alone, nominal
    /// MPC not at all, a user's family as it chooses): x_k in the region is only monitored.
    Monitored,
}

impl RegionEnforcement {
    /// The short name used in reports and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::NoRegion => "no_region",
            Self::Enforced => "enforced",
            Self::EnforcedAtFeasibleSteps => "enforced_at_feasible_steps",
            Self::Monitored => "monitored",
        }
    }

    /// One sentence on what this means, for `design` and `verify`.
    pub fn statement(self) -> &'static str {
        match self {
            Self::NoRegion => "D was not derived over a region",
            Self::Enforced => {
                "the region's rows are hard rows of the OCP tightened for D + W, and the OCP is \
                    recursively feasible: x_k stays in the region at every step for every d in D, w \
                    in W (from a feasible start)"
            }
            Self::EnforcedAtFeasibleSteps => {
                "the region's rows are hard rows of the OCP tightened for D + W: x_(k+1) is in the \
                    region for every d in D, w in W after every feasible step; fallback steps may \
                    leave it (monitored: region_outside_rate)"
            }
            Self::Monitored => {
                "this controller does not tighten for D (stochastic MPC: W alone; nominal MPC: not \
                    at all; a user's family: its own back-offs): x_k in the region is monitored \
                    (region_outside_rate), not enforced"
            }
        }
    }
}

impl TrackingDesign {
    /// What this design guarantees about x_k staying in the operating region of D
    /// ([`RegionEnforcement`]).
    pub fn region_enforcement(&self) -> RegionEnforcement {
        if self.problem().constraints.region_rows == 0 {
            return RegionEnforcement::NoRegion;
        }
        let recursive = matches!(
            self.recursion,
            Some(Recursion::Recursive | Recursion::FirstStep)
        ) && self
            .recursive_tubes
            .as_ref()
            .is_some_and(|t| !t.ignores_mismatch);
        match self.kind {
            Some(ControllerKind::Rtmpc) => RegionEnforcement::Enforced,
            Some(k) if k.is_dsrmpc() && recursive => RegionEnforcement::Enforced,
            Some(k) if k.is_dsrmpc() => RegionEnforcement::EnforcedAtFeasibleSteps,
            _ => RegionEnforcement::Monitored,
        }
    }
}
