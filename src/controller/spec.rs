//! What a controller family specifies of the OCP (17): the per-step constraint back-offs and
//! the options that distinguish the controllers.

use nalgebra::{DMatrix, DVector};

use crate::design::Recursion;
use crate::tightening::RecursiveTubes;

/// The per-step constraint back-offs of a tracking MPC and the options that distinguish the
/// controllers: what a [`super::ControllerFamily`] specifies of the OCP (17). With H x ≤ f the
/// state and G u ≤ g the input constraints, the plan's z_i must satisfy H z_i ≤ f − η_i
/// (i ≥ 1) and its v_i = K z_i + c_i must satisfy G v_i ≤ g − μ_i, the terminal set for
/// tracking of Section 4.3 is built for the back-offs of the steps N..N + N̂ and the bounds
/// (η̄, μ̄) beyond. For DS-RMPC η_i, μ_i are the tubes of Proposition 2 for D ⊕ W.
///
/// A design checks a specification against its problem ([`TrackingDesign::from_spec`](super::TrackingDesign::from_spec)):
/// every vector must have the length of its constraint rows and finite entries, and every
/// tightened set must keep a point.
#[derive(Debug, Clone)]
pub struct TrackingSpec {
    /// State back-offs for prediction steps i = 0..=N + N̂ (index i); i = 0 is unused.
    pub state_backoff: Vec<DVector<f64>>,
    /// Input back-offs for i = 0..=N + N̂.
    pub input_backoff: Vec<DVector<f64>>,
    /// State back-off bound for i ≥ N + N̂.
    pub state_bar: DVector<f64>,
    /// Input back-off bound for i ≥ N + N̂.
    pub input_bar: DVector<f64>,
    /// Tube MPC: the nominal initial state z_0 is free with x_k − z_0 ∈ E.
    pub initial_set: Option<InitialSet>,
    /// The one-candidate check: the shifted plan meets every row of the next OCP for every
    /// w ∈ W (one-step robust feasibility of that candidate, not recursive feasibility). No
    /// shipped controller uses it since stochastic MPC became Lorenzen et al. (2017)'s scheme
    /// ([`TrackingSpec::recursion`] with Δ = W); it stays for a user's own family.
    pub first_step: bool,
    /// Estimate d and shift the setpoint (20).
    pub estimate_disturbance: bool,
    /// DS-RMPC's recursion (Section 4.5) with the recursive tubes for Δ = D ⊕ W:
    /// `Recursive` — they are the back-offs above, and the terminal set's tail grows with them;
    /// `FirstStep` — the back-offs are the plain ones and the recursive tubes define the
    /// certificate plan of the first-step constraint. `None`: plain.
    pub recursion: Option<(Recursion, RecursiveTubes)>,
}

/// How tube MPC's constraint x_k − z_0 ∈ E enters the OCP.
#[derive(Debug, Clone)]
pub enum InitialSet {
    /// z_0 ∈ R^n is a decision variable with `H (x_k − z_0) ≤ rhs`.
    Halfspaces {
        /// H (rows × n).
        h: DMatrix<f64>,
        /// The right-hand side.
        rhs: DVector<f64>,
    },
    /// E = {Σ_i G_i ξ_i : A_Ξ ξ_i ≤ b_Ξ}: the weights ξ (the columns of `matrix`) replace z_0 as
    /// decision variables, z_0 = x_k − Σ_i G_i ξ_i. The weights that give the same z_0 are
    /// told apart by the ridge [`GENERATOR_RIDGE`], which keeps the QP Hessian positive
    /// definite.
    Generators {
        /// [G_0, …, G_{s−1}] (n × s·n).
        matrix: DMatrix<f64>,
        /// A_Ξ (rows × n), imposed on every block ξ_i.
        block_a: DMatrix<f64>,
        /// b_Ξ.
        block_b: DVector<f64>,
    },
}

impl InitialSet {
    /// The decision variables it puts in place of z_0's n (n, or s·n weights).
    pub fn n_variables(&self, n: usize) -> usize {
        match self {
            Self::Halfspaces { .. } => n,
            Self::Generators { matrix, .. } => matrix.ncols(),
        }
    }
}

/// The weight of ½ρ‖ξ‖² added for the generator weights of [`InitialSet::Generators`], relative
/// to the largest diagonal entry of the Hessian's ξ block. The weights of one z_0 form an affine
/// set; the ridge picks the smallest of them and changes the optimal cost by at most
/// ρ·s·n·max‖ξ_i‖², a fraction of about 1e-6 of the cost of moving z_0 by one generator. It
/// never affects feasibility: every z_0 with x_k − z_0 ∈ E stays available.
pub const GENERATOR_RIDGE: f64 = 1e-6;
