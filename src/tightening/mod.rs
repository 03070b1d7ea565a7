//! Constraint tightening: the probabilistic tubes of Proposition 2 (η_i = η_i^d + η_i^w) and
//! (15) (μ_i = μ_i^d + μ_i^w), and their bounds η̄, μ̄ used beyond the terminal horizon.

mod blocks;
mod probabilistic;
mod recursive;
mod robust;
pub mod scenario_count;

pub use probabilistic::{
    probabilistic_tubes, probabilistic_tubes_with, scenario_quantiles, ScenarioQuantiles, TubeInput,
};
pub use recursive::{recursive_tubes, step_supports, tube_rows_of, RecursiveInput, RecursiveTubes};
pub use robust::{
    disturbance_sum, mrpi_outer, mrpi_outer_checked, RpiAccuracy, RpiError, RpiGenerators,
    RpiRepresentation, RpiSet, RpiSettings, MAX_HALFSPACE_NORMALS, RPI_WORK_BUDGET,
};

use crate::display::Num;
use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// How η^w and μ^w are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum StochasticMethod {
    /// Empirical quantiles of sampled error trajectories, with the sample count and the number
    /// of discarded samples from the scenario approach (Lorenzen et al. 2015; Campi & Garatti
    /// 2011): each η_{i,j}^w is an upper bound of the exact quantile with confidence `1 − β`.
    #[default]
    Scenario,
    /// The Chebyshev bound (14): `κ (h'P_i h)^{1/2}`, `κ² = (1 − ε)/ε` — conservative, sample-free.
    Chebyshev,
}

/// Settings of the tightening (the paper leaves these open; defaults documented here and in
/// `docs/method.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TighteningSettings {
    /// Scenario approach or Chebyshev bound (14) for the stochastic part.
    pub method: StochasticMethod,
    /// The probability β that a scenario quantile is *not* an upper bound of the true one
    /// (per constraint row and step). Default 1e-6.
    pub beta: f64,
    /// The relative slack γ of the sample count: S is the smallest count for which discarding
    /// `floor((1 − γ) ε S)` samples keeps `P[V > ε] ≤ β`. Smaller γ: more samples, less
    /// conservatism. Default 0.1.
    pub sample_slack: f64,
    /// Fixes the sample count instead of deriving it (the number discarded is still derived).
    pub samples: Option<usize>,
    /// The largest sample count accepted (protects from ε or β far too small). Default 2e6.
    pub max_samples: usize,
    /// The tails `Σ_{t ≥ L} σ(Φ'^t h)` added to η̄ and μ̄ are made smaller than this (absolute).
    /// Default 1e-6.
    pub tail_tolerance: f64,
    /// Seed of the scenario samples (the design is reproducible).
    pub seed: u64,
}

impl Default for TighteningSettings {
    fn default() -> Self {
        Self {
            method: StochasticMethod::Scenario,
            beta: 1e-6,
            sample_slack: 0.1,
            samples: None,
            max_samples: 2_000_000,
            tail_tolerance: 1e-6,
            seed: 20_170_101,
        }
    }
}

impl TighteningSettings {
    /// Checks ranges; `key` is the scenario table these came from.
    pub fn validate(&self, key: &str) -> Result<(), TighteningError> {
        let bad = |k: &str, r: &str| {
            Err(TighteningError::Settings {
                key: format!("{key}.{k}"),
                reason: r.to_string(),
            })
        };
        if !(self.beta > 0.0 && self.beta < 1.0) {
            return bad("beta", "must lie in (0, 1)");
        }
        if !(self.sample_slack > 0.0 && self.sample_slack < 1.0) {
            return bad("sample_slack", "must lie in (0, 1)");
        }
        if self.samples == Some(0) {
            return bad("samples", "must be positive");
        }
        if !(self.tail_tolerance > 0.0 && self.tail_tolerance.is_finite()) {
            return bad("tail_tolerance", "must be positive and finite");
        }
        Ok(())
    }
}

/// Why the tightening failed.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum TighteningError {
    /// A setting is out of range.
    #[error("{key}: {reason}")]
    Settings {
        /// Scenario key.
        key: String,
        /// Why.
        reason: String,
    },
    /// The scenario approach needs more samples than allowed.
    #[error("{key}: the scenario approach needs more than {cap} samples for epsilon = {} and beta = {}; raise max_samples, beta or epsilon", Num(*.eps), Num(*.beta))]
    TooManySamples {
        /// Scenario key of the offending ε.
        key: String,
        /// ε.
        eps: f64,
        /// β.
        beta: f64,
        /// The cap.
        cap: usize,
    },
    /// A fixed sample count (`controller.tightening.samples`) is too small for any scenario
    /// guarantee at this ε and β.
    #[error("controller.tightening.samples = {samples} is too few for {key} = {} with beta = {}: \
        even with no sample discarded the guarantee needs at least {minimum} samples; raise samples \
        (or remove it to have S derived)", Num(*.eps), Num(*.beta))]
    TooFewSamples {
        /// Scenario key of the offending ε.
        key: String,
        /// ε.
        eps: f64,
        /// β.
        beta: f64,
        /// The fixed count.
        samples: usize,
        /// The smallest count that works, `⌈ln β / ln(1 − ε)⌉`.
        minimum: usize,
    },
    /// `tightening = "blocks"`: too few measured samples for a quantile bound of step 1.
    #[error("{key} = {} with beta = {} (controller.tightening.beta) needs at least {minimum} \
        measured samples of w for the tightening from data (uncertainty.stochastic.tightening = \
        \"blocks\"), found {samples}; measure longer, or raise beta or epsilon", Num(*.eps), Num(*.beta))]
    TooFewBlocks {
        /// Scenario key of the offending ε.
        key: String,
        /// ε.
        eps: f64,
        /// β.
        beta: f64,
        /// The samples given.
        samples: usize,
        /// The fewest that work, `⌈ln β / ln(1 − ε)⌉`.
        minimum: usize,
    },
    /// Φ is not strictly stable, so the tubes do not converge.
    #[error("controller.feedback: the closed loop Φ = A + BK has spectral radius {} >= 1: tubes do not converge", Num(*.0))]
    Unstable(f64),
    /// The tails did not fall below the tolerance within the step cap.
    #[error("controller.tightening.tail_tolerance: the tubes did not converge to within tail_tolerance in {0} steps")]
    NoConvergence(usize),
    /// A support function could not be evaluated.
    #[error("support function: {0}")]
    Set(#[from] crate::sets::SetError),
    /// A linear-algebra routine failed (the Lyapunov equation of the Chebyshev bound's limit).
    #[error("tubes: {0}")]
    Linalg(#[from] crate::linalg::LinalgError),
    /// The inputs of a tube computation do not fit together.
    #[error("{what}: expected {expected}, found {found}")]
    Dimension {
        /// What was counted.
        what: &'static str,
        /// The count needed.
        expected: usize,
        /// The count given.
        found: usize,
    },
}

/// The tubes for every constraint row, step by step (`i = 0..=last`, with η_0 = μ_0 = 0).
#[derive(Debug, Clone, Serialize)]
pub struct Tubes {
    /// η_i^d: worst case of `h_j'(Φ^{i−1}d + … + d)` over D (exact sums of support functions).
    pub eta_d: Vec<DVector<f64>>,
    /// η_i^w: an upper bound of the (1 − ε_j)-quantile of `h_j'(Φ^{i−1}w + … + w)`, raised
    /// where needed so that η_i is nondecreasing in i (see [`Tubes::eta_w_raw`]).
    pub eta_w: Vec<DVector<f64>>,
    /// η_i^w as estimated step by step (the scenario quantile or the Chebyshev bound), before
    /// the running maximum: sampled quantiles can dip from one step to the next.
    pub eta_w_raw: Vec<DVector<f64>>,
    /// η_i = η_i^d + η_i^w (11): the running maximum over steps 1..=i of η_l^d + (raw) η_l^w,
    /// so that η_{i+1} ≥ η_i. The shifted plan and the plain terminal set need this (with
    /// δ = 0 the shifted plan's step i is the old step i + 1, and the terminal set maps into
    /// itself only if its back-offs do not decrease); a larger back-off keeps (11) valid.
    pub eta: Vec<DVector<f64>>,
    /// μ_i^d for the rows of G (with the directions K'Φ'^t g_j).
    pub mu_d: Vec<DVector<f64>>,
    /// μ_i^w, raised like η_i^w so that μ_i is nondecreasing (from μ_0 = 0).
    pub mu_w: Vec<DVector<f64>>,
    /// μ_i^w before the running maximum.
    pub mu_w_raw: Vec<DVector<f64>>,
    /// μ_i = μ_i^d + μ_i^w (15), nondecreasing in i like η_i.
    pub mu: Vec<DVector<f64>>,
    /// η̄ ≥ η_i for all i ≥ `exact_steps` (η̄^d + η̄^w), and η̄ ≥ η_{exact_steps}, so that the
    /// sequence η_1, …, η_L, η̄, η̄, … the terminal set uses is nondecreasing.
    pub eta_bar: DVector<f64>,
    /// μ̄ ≥ μ_i for all i ≥ `exact_steps`.
    pub mu_bar: DVector<f64>,
    /// η̄^d.
    pub eta_bar_d: DVector<f64>,
    /// η̄^w.
    pub eta_bar_w: DVector<f64>,
    /// μ̄^d.
    pub mu_bar_d: DVector<f64>,
    /// μ̄^w.
    pub mu_bar_w: DVector<f64>,
    /// The step L at which the tails were bounded.
    pub tail_steps: usize,
    /// The bounds η̄, μ̄ hold from this step on (N + N̂).
    pub exact_steps: usize,
    /// Scenario sample count S (0 for Chebyshev); with the tightening from data, the number
    /// M of measured samples (step i uses ⌊M/i⌋ disjoint blocks).
    pub samples: usize,
    /// Where η^w, μ^w came from (the stated law, or the measured samples).
    pub source: crate::uncertainty::TighteningSource,
    /// The steps 1..=`sampled_steps` whose η^w, μ^w are sampled quantiles (scenario draws or
    /// blocks of data); the later ones add the sure bound Σ σ_W(Φ'^t r_j) to the last of them.
    /// 0 for Chebyshev.
    pub sampled_steps: usize,
    /// Samples discarded per state row then input row (scenario only; 0 for a hard row, whose
    /// η^w is the worst case over W and is not sampled).
    pub discarded: Vec<usize>,
}
