//! Convex sets for robust MPC: boxes, H-polytopes, support functions and the set
//! operations (Minkowski sum, Pontryagin difference, redundancy removal) built on an LP
//! facade over Clarabel.

mod box_set;
mod error;
mod lp;
mod polytope;
mod support;
mod validate;

#[cfg(test)]
mod proptests;

pub use box_set::BoxSet;
pub use error::SetError;
pub use lp::{solve_lp, solve_lp_eq, LpOutcome};
pub use polytope::HPolytope;
pub use support::{minkowski_sum, minkowski_sum_outer, LinearImage, MinkowskiSum, SupportFunction};
