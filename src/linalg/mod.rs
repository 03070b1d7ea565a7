//! Dense linear-algebra building blocks: Riccati and Lyapunov solvers, matrix predicates
//! and conversion to Clarabel's sparse format.

mod csc;
mod dare;
mod error;
mod helpers;
mod lyapunov;
mod small;

pub use csc::{dense_to_csc, dense_to_csc_upper};
pub use dare::{solve_dare, DareSolution};
pub use error::LinalgError;
pub use helpers::{
    all_finite, eigenvalues, equilibrated, is_stabilizable, is_symmetric, matrix_rank,
    min_symmetric_eigenvalue, null_space, pbh_test, spectral_radius, PbhFailure,
};
pub use lyapunov::solve_discrete_lyapunov;
pub use small::{add_mat_vec, mat_vec};
