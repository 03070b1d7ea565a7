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

// `!(x < bound)` is used on purpose throughout: it also rejects NaN, which `x >= bound` would
// let through.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod bench;
pub mod controller;
pub mod design;
pub mod display;
pub mod error;
pub mod estimator;
#[doc(hidden)]
pub mod fuzz;
pub mod linalg;
pub mod model;
pub mod plant;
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

pub use error::Error;
