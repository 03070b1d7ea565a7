//! # dsmpc — deterministic-stochastic robust MPC
//!
//! Robust and stochastic model predictive control of linear systems with mixed uncertainty
//! (a bounded deterministic plant–model mismatch `d ∈ D` and a bounded stochastic disturbance
//! `w ∈ W` of known distribution), following "Offset-Free Robust MPC of Systems with Mixed
//! Stochastic and Deterministic Uncertainty" (equation numbers in the docs refer to it).
//!
//! The offline design ([`design`]) computes the LQR gain, the probabilistic tubes
//! ([`tightening`]), the terminal set for tracking ([`terminal`]) and the condensed QP of the
//! optimal control problem (17) ([`qp`]); the online controller ([`controller`]) solves that QP
//! at each step; [`sim`] runs closed loops and Monte Carlo studies.
//!
//! ## A start in twenty lines
//!
//! The DC-DC converter of Section 5 built in code, DS-RMPC designed for it, and ten steps of
//! the closed loop on the plant with the mismatch of the paper (A + 0.02 I, B + [0.02; 0]):
//!
//! ```
//! use std::sync::Arc;
//! use dsmpc::controller::{Controller, ControllerKind, TrackingDesign, TrackingMpc};
//! use dsmpc::design::{Constraints, ControllerSettings, Problem};
//! use dsmpc::model::LinearModel;
//! use dsmpc::sets::BoxSet;
//! use dsmpc::uncertainty::{DisturbanceSet, StochasticDisturbance, StochasticKind};
//! use nalgebra::{dmatrix, dvector, DVector};
//!
//! let model = LinearModel::new(dmatrix![0.98, 0.0075; -0.143, 0.976], dmatrix![4.778; 0.115],
//!     dmatrix![0.0, 1.0], dmatrix![0.0])?;
//! // D ⊇ {ΔA x + ΔB u + p} over |x| ≤ 3, |u| ≤ 0.8, p ∈ [0, 0.1]² (Section 2).
//! let d = DisturbanceSet::Box(BoxSet::new(dvector![-0.076, -0.06], dvector![0.176, 0.16])?);
//! let w_set = DisturbanceSet::Box(BoxSet::new(dvector![-0.1, -0.1], dvector![0.1, 0.1])?);
//! let gauss = StochasticKind::TruncatedGaussian { covariance: dmatrix![0.2, 0.0; 0.0, 0.2] };
//! let w = StochasticDisturbance::new(w_set, gauss, "w")?;
//! // P[x1 ≤ 2] ≥ 0.8, P[x2 ≤ 3] ≥ 0.8, |u| ≤ 0.8.
//! let constraints = Constraints::new(dmatrix![1.0, 0.0; 0.0, 1.0], dvector![2.0, 3.0],
//!     vec![0.2, 0.2], dmatrix![1.0; -1.0], dvector![0.8, 0.8], 0.2)?;
//! let settings = ControllerSettings::new(5, dmatrix![1.0, 0.0; 0.0, 10.0], dmatrix![1.0])?;
//! let problem = Problem::new(model, d, w, constraints, settings)?;
//! let design = Arc::new(TrackingDesign::new(&problem, ControllerKind::Dsrmpc)?);
//! let mut mpc = TrackingMpc::new(design)?;
//! let (mut x, setpoint, mut u) = (dvector![2.5, 2.8], dvector![0.0], DVector::zeros(1));
//! mpc.reset(&x)?;
//! for _ in 0..10 {
//!     mpc.step(&x, &setpoint, &mut u)?;
//!     x = dmatrix![1.0, 0.0075; -0.143, 0.996] * &x + dmatrix![4.798; 0.115] * &u;
//! }
//! assert!(u[0].abs() <= 0.8 && x[0] <= 2.0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! The same problem is the embedded scenario [`scenario::DEFAULT_SCENARIO`]
//! ([`scenario::Scenario::default_dcdc`]); [`study::Study::builder`] runs the paper's Monte Carlo
//! comparison on a scenario, and `dsmpc run` is that study on the command line.
//!
//! ## Features
//!
//! `cli` (default) builds the `dsmpc` binary and `figures` (default through `cli`) the SVG and
//! PNG figures of [`report`]. `dsmpc = { version = "0.1", default-features = false }` is the
//! control library alone: no clap, indicatif, ctrlc, anyhow, plotters or resvg.

// `!(x < bound)` is used on purpose throughout: it also rejects NaN, which `x >= bound` would
// let through.
#![warn(missing_docs)]
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod bench;
pub mod checks;
pub mod controller;
pub mod design;
pub mod display;
pub mod error;
pub mod estimator;
#[doc(hidden)]
pub mod fuzz;
pub mod identify;
pub mod linalg;
pub mod model;
pub mod plant;
pub mod prelude;
mod problem;
pub mod qp;
pub mod report;
pub mod scenario;
pub mod sets;
pub mod sim;
pub mod study;
pub mod target;
pub mod terminal;
pub mod tightening;
pub mod tube_gain;
pub mod uncertainty;
pub mod verify;

pub use error::{Error, Report};

/// The `nalgebra` dsmpc is built with (0.33): every matrix and vector of its API is one of
/// its types. Use `dsmpc::nalgebra` (or add `nalgebra = "0.33"`): another version's
/// `DMatrix` is a different type ("expected `Matrix<…>`, found a different `Matrix<…>`").
pub use nalgebra;

/// The `rand` dsmpc is built with (0.9), for the generators its samplers take
/// ([`uncertainty::StochasticDisturbance::sample`]): use `dsmpc::rand` (or `rand = "0.9"`).
pub use rand;
