//! What a controller promises about the closed loop: declared by its family in the
//! [`Specification`](super::Specification), tested by `dsmpc verify` ([`crate::verify`]) and
//! listed by the reports, for a built-in controller and a user's family alike.

use serde::{Deserialize, Serialize};

/// The uncertainty a [`Guarantee`] is derived for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Coverage {
    /// Every d ∈ D and w ∈ W: the back-offs bound the error for D ⊕ W (DS-RMPC's tubes of
    /// Proposition 2, robust tube MPC's E).
    MismatchAndNoise,
    /// w ∈ W alone (stochastic MPC): the promise is made for the closed loop only when
    /// D = {0}; with a mismatch the evidence is reported, but it cannot break the promise.
    NoiseOnly,
}

impl Coverage {
    /// Whether the promise is made for a problem whose mismatch set is {0} (`d_is_zero`) or
    /// not.
    pub fn applies(self, d_is_zero: bool) -> bool {
        self == Self::MismatchAndNoise || d_is_zero
    }
}

/// A promise about the closed loop of the plant x_{k+1} = A x_k + B u_k + d_k + w_k under the
/// controller, made on the premises d_k ∈ D, w_k ∼ the assumed distribution on W and (x_k, u_k)
/// in the region D was derived over. Every controller also keeps its inputs in U (saturation
/// of the online step); that needs no declaration.
///
/// A family declares what its back-offs were derived to ensure; the crate does not derive
/// it from the back-offs, so a user's family that declares a guarantee its specification does
/// not support is found out by [`crate::verify`], not refused by the design.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "guarantee")]
pub enum Guarantee {
    /// H x_k ≤ f at every k ≥ 1 for every d ∈ D and w ∈ W (robust tube MPC: x_k − z_0 ∈ E and
    /// the constraints tightened by E).
    RobustStateConstraints,
    /// The chance constraints (11): P[h_j' x_k ≤ f_j] ≥ 1 − ε_j at every k ≥ 1 for the rows
    /// with ε_j > 0, at the steps where the OCP was feasible (all steps, with
    /// [`Guarantee::RecursiveFeasibility`]).
    ChanceConstraints {
        /// What the tubes cover.
        covers: Coverage,
    },
    /// Recursive feasibility (Section 4.5): the OCP, feasible at x_0, stays feasible.
    RecursiveFeasibility {
        /// What the certificate covers.
        covers: Coverage,
    },
}

impl Guarantee {
    /// A short name (`robust_state_constraints`, `chance_constraints`,
    /// `recursive_feasibility`), the key the design report uses.
    pub fn name(self) -> &'static str {
        match self {
            Self::RobustStateConstraints => "robust_state_constraints",
            Self::ChanceConstraints { .. } => "chance_constraints",
            Self::RecursiveFeasibility { .. } => "recursive_feasibility",
        }
    }
}
