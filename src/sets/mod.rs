//! Convex sets for robust MPC: boxes, H-polytopes, support functions and the set
//! operations (Minkowski sum, Pontryagin difference, redundancy removal) built on a dense
//! simplex method for small LPs (Clarabel as fallback and cross-check).

mod box_set;
mod error;
mod lp;
mod minkowski;
mod polytope;
mod projection;
mod redundancy;
mod rowgen;
mod simplex;
mod support;
mod validate;

#[cfg(test)]
mod fixtures;
#[cfg(test)]
mod proptests;
#[cfg(test)]
mod simplex_tests;

pub use box_set::BoxSet;
pub use error::SetError;
pub(crate) use lp::PreparedLp;
pub use lp::{
    lp_statistics, metered, solve_lp, solve_lp_clarabel, solve_lp_eq, solve_lp_eq_clarabel,
    LpOutcome, LpStatistics,
};
pub use minkowski::{minkowski_sum, minkowski_sum_outer};
pub use polytope::HPolytope;
pub(crate) use polytope::{row_misses_box, support_of};
pub use projection::{outline_2d, support_outline_2d};
pub(crate) use rowgen::{RowGenerationLp, RowGenerationOutcome};
pub use support::{LinearImage, MinkowskiSum, SupportFunction};
