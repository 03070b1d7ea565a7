//! Which built-in controller a design implements: the closed family of the paper's
//! controllers and its variants.

use serde::{Deserialize, Serialize};

use crate::design::Recursion;

/// Which controller a [`TrackingDesign`](super::TrackingDesign) implements.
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

impl std::fmt::Display for ControllerKind {
    /// The short name ([`ControllerKind::name`]).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A controller name that is none of [`ControllerKind::EVERY`]'s.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown controller \"{name}\"; available: {}",
    ControllerKind::names()
)]
pub struct UnknownController {
    /// The name given.
    pub name: String,
}

impl std::str::FromStr for ControllerKind {
    type Err = UnknownController;

    /// Parses a short name (`dsrmpc`, `rtmpc`, …, [`ControllerKind::name`]).
    fn from_str(name: &str) -> Result<Self, Self::Err> {
        Self::from_name(name).ok_or_else(|| UnknownController {
            name: name.to_string(),
        })
    }
}
