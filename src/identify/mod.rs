//! D and W from data (the paper's Sect. 2 premise and Sect. 6 future work): the
//! residuals `r_k = x_{k+1} − A x_k − B u_k = d_k + w_k` of measured trajectories against the
//! model are separated into a structured mismatch `d = ΔA x + ΔB u + p`, fitted by least
//! squares with confidence intervals, and what is left, the stochastic w, whose support and
//! distribution are fitted to the residuals. D follows from the fitted mismatch over an
//! operating region by [`MismatchBound::to_box`], widened by the intervals.
//!
//! docs/identify.md walks through the DC-DC example end to end.

mod fragment;
mod noise;
mod regression;
pub mod stats;

pub use fragment::{fragment_toml, merge_fragment, FragmentSource};
pub use noise::{
    ResidualStatistics, WFitReport, WhitenessTest, MIN_LAG_PAIRS, NOISE_FLOOR, TEST_LEVEL,
};
pub use regression::{FittedParameter, VARIATION_FLOOR};

use crate::display::Num;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::sets::{BoxSet, SetError};
use crate::sim::IdentificationData;
use crate::uncertainty::{
    MismatchBound, StochasticDisturbance, StochasticKind, TighteningSource, UncertaintyError,
};
use noise::{fit_w, residual_statistics, rows_of, NoiseSpec};
use regression::{fit, RegressionSpec, Regressors};

/// How the persistent disturbance p enters the fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OffsetModel {
    /// No offset: d = ΔA x + ΔB u.
    None,
    /// One constant p for all the data.
    Constant,
    /// One p per experiment; p's range is the hull of their intervals.
    PerRun,
}

/// Which rows of the regression may share their error, for the standard errors: the
/// rows of one cluster are allowed any correlation, rows of different clusters
/// none.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClusterBy {
    /// One cluster per realization of w ([`IdentificationData::realization`]: the controllers
    /// of one realization of `dsmpc run` saw the same w; each experiment of `dsmpc simulate` is
    /// its own). Cluster-robust (CR1) standard errors and t quantiles with G − 1 degrees of
    /// freedom, G the number of realizations; no assumption on w within a realization. With a
    /// single realization [`ClusterBy::Draw`] is taken instead (and a warning says so).
    Realization,
    /// One cluster per draw of w, that is per (realization, step): valid when w is independent
    /// over time (the premise the whiteness test checks), with many more clusters than
    /// realizations. With one experiment per realization each row is its own cluster
    /// (heteroskedasticity-robust, HC1).
    Draw,
    /// Every row independent with one variance: the classical s²(ZᵀZ)⁻¹ and t with N − p
    /// degrees of freedom. Too narrow when experiments share a realization.
    Independent,
}

/// The shape of W's support.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SupportShape {
    /// The symmetric box of the residuals' largest magnitudes (n decision variables).
    Box,
    /// The symmetric polytope with the axes and the pairwise diagonals (in the box's units) as
    /// facet normals, each pushed out to the residuals (n² decision variables).
    Polytope,
}

/// The distribution of w.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistributionChoice {
    /// The better of uniform and truncated Gaussian by the marginals' Kolmogorov–Smirnov
    /// distances.
    Auto,
    /// Uniform on W.
    Uniform,
    /// A Gaussian truncated to W, σ matched to each component's variance.
    TruncatedGaussian,
    /// Resampling of the centred residuals.
    Empirical,
}

/// Settings of [`identify`]. Every field has a default ([`Default`]); [`identify`] checks
/// them and names the field in its error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IdentifySettings {
    /// Which entries of ΔA are fitted (n rows of n flags); the others are fixed at 0.
    /// `None`: all.
    pub free_delta_a: Option<Vec<Vec<bool>>>,
    /// Which entries of ΔB are fitted (n rows of m flags). `None`: all.
    pub free_delta_b: Option<Vec<Vec<bool>>>,
    /// How p enters. Default [`OffsetModel::Constant`].
    pub offsets: OffsetModel,
    /// Which components of p are fitted (n flags). `None`: all.
    pub free_offsets: Option<Vec<bool>>,
    /// Whether p's range includes 0 besides the fitted intervals: for an offset that is
    /// sometimes absent (the DC-DC converter's p switches on at step 5). Default false.
    pub offset_includes_zero: bool,
    /// The ridge weight λ ≥ 0 on ΔA, ΔB (not on p), relative to the regressors scaled to unit
    /// RMS. Default 0 (plain least squares; with λ > 0 the estimate is biased toward 0 and the
    /// intervals are those of the ridge estimator around its own mean).
    pub ridge: f64,
    /// The confidence level of each parameter's interval, in (0, 1). Default 0.999. D is widened
    /// by these intervals; by Bonferroni, all P of them that enter D (every free ΔA, ΔB entry
    /// and every offset interval, R·n of them for per-run offsets) hold together with
    /// probability at least 1 − P (1 − confidence)
    /// ([`IdentificationReport::joint_confidence`]).
    pub confidence: f64,
    /// How the rows are clustered for the standard errors. Default [`ClusterBy::Realization`].
    pub clusters: ClusterBy,
    /// Transitions dropped at the start of each experiment (a transient or a regime change).
    /// Default 0.
    pub skip: usize,
    /// A regression whose scaled normal matrix has a smallest/largest eigenvalue ratio at or
    /// below this is rank-deficient (when `ridge` = 0). Default 1e-10.
    pub rank_tolerance: f64,
    /// W's support shape. Default [`SupportShape::Box`].
    pub support: SupportShape,
    /// A fraction ≥ 0 by which W's support is widened beyond the residuals. Default 0.
    pub support_margin: f64,
    /// The scenario approach's confidence parameter β in (0, 1): the support holds all but
    /// `violation_level` of w's mass with confidence 1 − β. Default 1e-6.
    pub support_beta: f64,
    /// W's distribution. Default [`DistributionChoice::Auto`]. With
    /// [`TighteningSource::Blocks`] (the default `tightening`) it is reported, labelled an
    /// assumption, and the scenario declares the residuals instead.
    pub distribution: DistributionChoice,
    /// Lags of the whiteness test; 0 picks min(20, N/10). Default 0.
    pub whiteness_lags: usize,
    /// Where the designed controller's tubes come from. Default [`TighteningSource::Blocks`]:
    /// from the residuals themselves, in time order (`tightening = "blocks"`), so that the
    /// chance constraints hold for the true law of w with a stated confidence;
    /// [`TighteningSource::Distribution`]: from the fitted distribution, a promise that holds
    /// only if w has exactly that law.
    pub tightening: TighteningSource,
}

impl Default for IdentifySettings {
    fn default() -> Self {
        Self {
            free_delta_a: None,
            free_delta_b: None,
            offsets: OffsetModel::Constant,
            free_offsets: None,
            offset_includes_zero: false,
            ridge: 0.0,
            confidence: 0.999,
            clusters: ClusterBy::Realization,
            skip: 0,
            rank_tolerance: 1e-10,
            support: SupportShape::Box,
            support_margin: 0.0,
            support_beta: 1e-6,
            distribution: DistributionChoice::Auto,
            whiteness_lags: 0,
            tightening: TighteningSource::Blocks,
        }
    }
}

/// The largest magnitude of a state or input accepted (and its reciprocal the smallest
/// nonzero one).
pub const MAX_DATA_MAGNITUDE: f64 = 1e150;

/// The operating region over which D bounds the mismatch.
#[derive(Debug, Clone)]
pub struct OperatingRegion {
    /// The states' box.
    pub states: BoxSet,
    /// The inputs' box.
    pub inputs: BoxSet,
}

/// Why identification failed.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum IdentifyError {
    /// A setting is out of range.
    #[error("{key}: {reason}")]
    Settings {
        /// The field of [`IdentifySettings`] (or the argument).
        key: String,
        /// Why.
        reason: String,
    },
    /// The data do not fit the model.
    #[error("data: {reason}")]
    Data {
        /// Why.
        reason: String,
    },
    /// Fewer transitions than parameters in a row's regression.
    #[error("the regression of x{}⁺ has {parameters} free parameters but only {samples} transitions; give more data or fewer free entries", row + 1)]
    TooFewSamples {
        /// The state row (0-based).
        row: usize,
        /// Transitions used.
        samples: usize,
        /// Its free parameters.
        parameters: usize,
    },
    /// The data do not determine a row's parameters.
    #[error("the regression of x{}⁺ is rank-deficient (smallest/largest eigenvalue of the scaled normal matrix {ratio:.1e}): in the data {direction} (regressors scaled to unit RMS), so the excitation does not separate them; excite more (another signal, a larger amplitude or a longer hold) or fix entries (free_delta_a, free_delta_b; --fix). A ridge makes the fit possible but biases it, and the intervals then need not cover the truth", row + 1)]
    RankDeficient {
        /// The state row (0-based).
        row: usize,
        /// The combination of the (unit-RMS scaled) regressors that is nearly constant.
        direction: String,
        /// The eigenvalue ratio.
        ratio: f64,
    },
    /// A regressor does not vary in the data, so its parameter cannot be fitted.
    #[error("the regression of x{}⁺ cannot fit {parameter}: {regressor} does not vary{within} in the data{}; excite {regressor} or fix {parameter} at 0 (free_delta_a, free_delta_b; --fix)", row + 1, if *absorbed { ", so the offset absorbs it" } else { "" })]
    Unexcited {
        /// The state row (0-based).
        row: usize,
        /// The parameter, e.g. `dB[1,1]`.
        parameter: String,
        /// The regressor, e.g. `u1`.
        regressor: String,
        /// " within an experiment" for per-run offsets, else empty.
        within: String,
        /// Whether an offset is fitted on the row (and so takes the constant part).
        absorbed: bool,
    },
    /// The residuals of a component are not finite.
    #[error("the residuals of x{} are not finite: no W can be fitted", component + 1)]
    DegenerateResiduals {
        /// The component (0-based).
        component: usize,
    },
    /// No component of the residuals shows noise (all at rounding level).
    #[error("no component of the residuals shows noise (all are at rounding level): the data are those of a noise-free system, and no W can be fitted")]
    NoNoise,
    /// The residuals of a component are flatter than any truncated Gaussian on the support.
    #[error("no Gaussian truncated to ±{half_width:e} has the variance {variance:e} of the residuals of x{} (they are at least as flat as a uniform); choose the uniform or the empirical distribution", component + 1)]
    NoGaussianFit {
        /// The component (0-based).
        component: usize,
        /// The residuals' variance.
        variance: f64,
        /// The support's half-width.
        half_width: f64,
    },
    /// A component has no noise, which the chosen distribution cannot represent.
    #[error("the residuals of x{} are at rounding level (no noise in that component): W has no extent there, which only the uniform and the empirical distributions represent", component + 1)]
    NoiseFree {
        /// The component (0-based).
        component: usize,
    },
    /// The residuals of two components are (nearly) proportional: a polytope support would be
    /// flat.
    #[error("the residuals of x{} and x{} lie (nearly) on a line: a polytope support fitted to them would be flat; use the box support", first + 1, second + 1)]
    FlatResiduals {
        /// The first component (0-based).
        first: usize,
        /// The second.
        second: usize,
    },
    /// The scenario the fragment was to be merged into is not a TOML document.
    #[error("the scenario to merge the fragment into")]
    Merge(#[source] toml_edit::TomlError),
    /// A set built from the fit was rejected.
    #[error("a set of the fit")]
    Set(#[source] SetError),
    /// W or its distribution was rejected.
    #[error("W from the residuals")]
    Uncertainty(#[source] UncertaintyError),
}

/// An offset group's estimate with its half-widths.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OffsetEstimate {
    /// The experiment (for [`OffsetModel::PerRun`]; `None` for a constant offset).
    pub run: Option<usize>,
    /// p̂ per state.
    pub estimate: Vec<f64>,
    /// The half-widths of its intervals.
    pub half_width: Vec<f64>,
}

/// What D says about a run that is not in the data, with per-run offsets.
/// If the experiments' offsets and the new run's are exchangeable (no run is special), the new
/// run's p_i lies outside the range of the R experiments' true p_i with probability
/// 2/(R + 1) (its rank among R + 1 exchangeable values is uniform); over the n fitted
/// components at most 2n/(R + 1). The hull of the R intervals contains that range when all
/// the R·n offset intervals hold.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NewRunCoverage {
    /// R: the experiments with an offset estimate.
    pub experiments: usize,
    /// n: the offset components fitted per experiment.
    pub components: usize,
    /// min(1, 2n/(R + 1)): the bound on P[a new run's p leaves the range of the R true
    /// offsets].
    pub outside_range: f64,
    /// max(0, 1 − P (1 − confidence) − outside_range): D, with p's range the hull of the
    /// intervals, holds a new run's d over the region with at least this probability (the
    /// Bonferroni count P of [`IdentificationReport::intervals_in_d`]).
    pub d_confidence: f64,
}

/// Everything [`identify`] found, with the numbers behind each choice.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IdentificationReport {
    /// Transitions used.
    pub transitions: usize,
    /// Experiments in the data.
    pub experiments: usize,
    /// The distinct realizations of w among the experiments with transitions.
    pub realizations: usize,
    /// The transitions of one experiment per realization (the first in the data): the
    /// distinct draws of w, which the W support's scenario count, the whiteness test and the
    /// blocks' samples use.
    pub independent_transitions: usize,
    /// The clustering of the standard errors used (the setting, or [`ClusterBy::Draw`] when a
    /// single realization leaves nothing to cluster by).
    pub cluster_by: ClusterBy,
    /// G: the clusters (the transitions when the rows are independent).
    pub clusters: usize,
    /// P: the intervals that enter D (every parameter of [`Self::parameters`]).
    pub intervals_in_d: usize,
    /// max(0, 1 − P (1 − confidence)): by Bonferroni, all P intervals hold together, and D
    /// holds the true d of every experiment over the region, with at least this probability
    /// (asymptotically, given the model's form).
    pub joint_confidence: f64,
    /// With per-run offsets: what D says about a new run.
    pub new_run: Option<NewRunCoverage>,
    /// Transitions dropped at the start of each.
    pub skipped: usize,
    /// The settings.
    pub settings: IdentifySettings,
    /// Every fitted parameter, with its interval.
    pub parameters: Vec<FittedParameter>,
    /// ΔÂ.
    pub delta_a: Vec<Vec<f64>>,
    /// Its half-widths (0 for fixed entries).
    pub delta_a_radius: Vec<Vec<f64>>,
    /// ΔB̂.
    pub delta_b: Vec<Vec<f64>>,
    /// Its half-widths.
    pub delta_b_radius: Vec<Vec<f64>>,
    /// The offsets.
    pub offsets: Vec<OffsetEstimate>,
    /// p's range: lower.
    pub persistent_lower: Vec<f64>,
    /// p's range: upper.
    pub persistent_upper: Vec<f64>,
    /// Per row: residual degrees of freedom.
    pub dof: Vec<usize>,
    /// Per row: the degrees of freedom of the intervals' t quantile (G − 1 clustered, N − p
    /// with independent rows).
    pub interval_dof: Vec<usize>,
    /// Per row: smallest/largest eigenvalue of the scaled normal matrix.
    pub conditioning: Vec<f64>,
    /// The operating region: states, lower.
    pub state_lower: Vec<f64>,
    /// States, upper.
    pub state_upper: Vec<f64>,
    /// Inputs, lower.
    pub input_lower: Vec<f64>,
    /// Inputs, upper.
    pub input_upper: Vec<f64>,
    /// `given` or `data` (the bounding box of the used transitions).
    pub region_source: String,
    /// D: lower.
    pub d_lower: Vec<f64>,
    /// D: upper.
    pub d_upper: Vec<f64>,
    /// The residuals' statistics.
    pub residuals: ResidualStatistics,
    /// The W fit.
    pub w: WFitReport,
    /// Fraction of the transitions whose (x_k, u_k) lies outside the region.
    pub outside_region: f64,
    /// Fraction whose fitted d̂_k = ΔÂ x_k + ΔB̂ u_k + p̂ lies outside D.
    pub implied_d_outside: f64,
    /// Fraction whose residual r_k lies outside D ⊕ box(W) (a check needing no fit).
    pub residual_outside: f64,
    /// What a user should look at.
    pub warnings: Vec<String>,
}

/// The result: the mismatch bound, D, W and the report.
#[derive(Debug, Clone)]
pub struct Identification {
    /// The fitted mismatch with its intervals and the region.
    pub mismatch: MismatchBound,
    /// D = the mismatch's box.
    pub d: BoxSet,
    /// The identified w as the fragment declares it: with [`TighteningSource::Blocks`] the
    /// empirical distribution of the centred residuals in time order (of one experiment per
    /// realization), its tubes from blocks of them; otherwise [`Self::fitted_w`]. Both carry
    /// the scenario bound on P[w ∉ W] ([`StochasticDisturbance::outside_probability`]).
    pub w: StochasticDisturbance,
    /// The fitted distribution (`settings.distribution`): an assumption about w's law, which
    /// no confidence statement covers.
    pub fitted_w: StochasticDisturbance,
    /// The numbers.
    pub report: IdentificationReport,
    /// The residuals e_k (N × n), for figures.
    pub residuals: DMatrix<f64>,
}

/// The number of distinct experiments among the rows (in order, each contiguous).
fn run_count(run: &[usize]) -> usize {
    noise::experiment_lengths(run).len()
}

fn setting(key: &str, reason: impl Into<String>) -> IdentifyError {
    IdentifyError::Settings {
        key: key.into(),
        reason: reason.into(),
    }
}

fn flags(
    key: &str,
    given: &Option<Vec<Vec<bool>>>,
    rows: usize,
    cols: usize,
) -> Result<Vec<Vec<bool>>, IdentifyError> {
    match given {
        None => Ok(vec![vec![true; cols]; rows]),
        Some(f) => {
            if f.len() != rows || f.iter().any(|r| r.len() != cols) {
                return Err(setting(
                    key,
                    format!("expected {rows} rows of {cols} flags (the shape of the matrix)"),
                ));
            }
            Ok(f.clone())
        }
    }
}

/// The largest `confidence` (and `support_beta`) accepted: 1 − 1e-10.
pub const MAX_CONFIDENCE: f64 = 1.0 - 1e-10;

impl IdentifySettings {
    fn check(&self) -> Result<(), IdentifyError> {
        // Beyond 1 − 1e-10 the t and normal quantiles of the intervals lose their accuracy in
        // double precision (0.9999999999999999 once gave a NaN bound).
        if !(self.confidence > 0.0 && self.confidence <= MAX_CONFIDENCE) {
            return Err(setting(
                "confidence",
                format!(
                    "must lie in (0, 1 - 1e-10] (closer to 1 the intervals' quantiles are not accurate in double precision), got {}",
                    Num(self.confidence)
                ),
            ));
        }
        if !(self.ridge >= 0.0 && self.ridge.is_finite()) {
            return Err(setting(
                "ridge",
                format!("must be finite and >= 0, got {}", Num(self.ridge)),
            ));
        }
        if !(self.rank_tolerance >= 0.0 && self.rank_tolerance < 1.0) {
            return Err(setting(
                "rank_tolerance",
                format!("must lie in [0, 1), got {}", Num(self.rank_tolerance)),
            ));
        }
        if !(self.support_margin >= 0.0 && self.support_margin <= 10.0) {
            return Err(setting(
                "support_margin",
                format!("must lie in [0, 10], got {}", Num(self.support_margin)),
            ));
        }
        if !(self.support_beta > 0.0 && self.support_beta <= MAX_CONFIDENCE) {
            return Err(setting(
                "support_beta",
                format!("must lie in (0, 1 - 1e-10], got {}", Num(self.support_beta)),
            ));
        }
        Ok(())
    }
}

/// Identifies D and W from `data` against the model `(a, b)`. `region`: the operating region
/// over which D bounds the mismatch; `None` takes the bounding box of the data.
///
/// Bad data and poor excitation are typed errors naming the row, the component or the
/// regressors' direction; a fit that is possible but doubtful (correlated residuals, a mean
/// not explained by an offset, data outside the region) is reported in
/// [`IdentificationReport::warnings`].
pub fn identify(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    data: &IdentificationData,
    settings: &IdentifySettings,
    region: Option<&OperatingRegion>,
) -> Result<Identification, IdentifyError> {
    settings.check()?;
    let (n, m) = (a.nrows(), b.ncols());
    if a.ncols() != n || b.nrows() != n {
        return Err(IdentifyError::Data {
            reason: format!(
                "the model has A {}x{} and B {}x{}",
                n,
                a.ncols(),
                b.nrows(),
                m
            ),
        });
    }
    let free_a = flags("free_delta_a", &settings.free_delta_a, n, n)?;
    let free_b = flags("free_delta_b", &settings.free_delta_b, n, m)?;
    let free_p = match &settings.free_offsets {
        None => vec![true; n],
        Some(f) if f.len() == n => f.clone(),
        Some(f) => {
            return Err(setting(
                "free_offsets",
                format!("expected {n} flags (one per state), found {}", f.len()),
            ))
        }
    };
    if let Some(r) = region {
        if r.states.dim() != n || r.inputs.dim() != m {
            return Err(setting(
                "region",
                format!(
                    "the states' box has {} and the inputs' box {} dimensions, for {n} states and {m} inputs",
                    r.states.dim(),
                    r.inputs.dim()
                ),
            ));
        }
    }
    if data.states.len() != data.inputs.len() {
        return Err(IdentifyError::Data {
            reason: format!(
                "{} state trajectories but {} input trajectories",
                data.states.len(),
                data.inputs.len()
            ),
        });
    }
    // The regression rows.
    let mut rows = 0usize;
    for (r, (xs, us)) in data.states.iter().zip(&data.inputs).enumerate() {
        if xs.nrows() != n || us.nrows() != m || xs.ncols() != us.ncols() + 1 {
            return Err(IdentifyError::Data {
                reason: format!(
                    "experiment {r} has {}x{} states and {}x{} inputs; expected {n} x (T+1) and {m} x T",
                    xs.nrows(),
                    xs.ncols(),
                    us.nrows(),
                    us.ncols()
                ),
            });
        }
        rows += us.ncols().saturating_sub(settings.skip);
    }
    if !data.realization.is_empty() && data.realization.len() != data.states.len() {
        return Err(IdentifyError::Data {
            reason: format!(
                "{} realization indices for {} experiments (one per experiment, or none)",
                data.realization.len(),
                data.states.len()
            ),
        });
    }
    let realization_of = |e: usize| {
        if data.realization.is_empty() {
            e
        } else {
            data.realization[e]
        }
    };
    let mut xu = DMatrix::zeros(rows, n + m);
    let mut r = DMatrix::zeros(rows, n);
    let mut run = Vec::with_capacity(rows);
    let mut step_of_row = Vec::with_capacity(rows);
    let mut row = 0;
    let mut pred = DVector::zeros(n);
    let mut rounding_scale = vec![0.0_f64; n];
    for (e, (xs, us)) in data.states.iter().zip(&data.inputs).enumerate() {
        for k in settings.skip..us.ncols() {
            let (x, u, x1) = (xs.column(k), us.column(k), xs.column(k + 1));
            if let Some(bad) = x
                .iter()
                .chain(u.iter())
                .chain(x1.iter())
                .position(|v| !v.is_finite())
            {
                let _ = bad;
                return Err(IdentifyError::Data {
                    reason: format!("experiment {e}, step {k}: a state or input is not finite"),
                });
            }
            pred.gemv(1.0, a, &x, 0.0);
            pred.gemv(1.0, b, &u, 1.0);
            // The magnitude of the terms that make r_{k,i}: its rounding error is a few ulps of it.
            for i in 0..n {
                let terms = x1[i].abs()
                    + (0..n).map(|j| (a[(i, j)] * x[j]).abs()).sum::<f64>()
                    + (0..m).map(|j| (b[(i, j)] * u[j]).abs()).sum::<f64>();
                rounding_scale[i] = rounding_scale[i].max(terms);
            }
            for i in 0..n {
                xu[(row, i)] = x[i];
                r[(row, i)] = x1[i] - pred[i];
            }
            for j in 0..m {
                xu[(row, n + j)] = u[j];
            }
            if let Some(i) = (0..n).find(|&i| !r[(row, i)].is_finite()) {
                return Err(IdentifyError::Data {
                    reason: format!(
                        "experiment {e}, step {k}: the residual of x{} overflows",
                        i + 1
                    ),
                });
            }
            run.push(e);
            step_of_row.push(k);
            row += 1;
        }
    }
    // Squares of the values must stay representable (variances, sums of squares): units that
    // put a variable beyond 1e±150 are refused rather than fitted with lost digits.
    for c in 0..n + m {
        let big = xu.column(c).amax();
        let name = if c < n {
            format!("x{}", c + 1)
        } else {
            format!("u{}", c - n + 1)
        };
        if big > MAX_DATA_MAGNITUDE || (big > 0.0 && big < 1.0 / MAX_DATA_MAGNITUDE) {
            return Err(IdentifyError::Data {
                reason: format!(
                    "{name} reaches {big:e}: values must lie within 1e-150..1e150 in magnitude (or be 0) for the fit's sums of squares; rescale its units"
                ),
            });
        }
    }
    if rows == 0 {
        return Err(IdentifyError::Data {
            reason: format!(
                "no transitions left after skipping {} per experiment",
                settings.skip
            ),
        });
    }
    // The realizations among the experiments with transitions, and one experiment per
    // realization (the first): its rows are the distinct draws of w.
    let mut first_of: std::collections::BTreeMap<usize, usize> = Default::default();
    for &e in &run {
        first_of.entry(realization_of(e)).or_insert(e);
    }
    let realizations = first_of.len();
    let independent_row: Vec<bool> = run
        .iter()
        .map(|&e| first_of.get(&realization_of(e)) == Some(&e))
        .collect();
    let independent_rows = independent_row.iter().filter(|b| **b).count();
    let dense = |keys: &[(usize, usize)]| -> (Vec<usize>, usize) {
        let mut index: std::collections::HashMap<(usize, usize), usize> = Default::default();
        let ids = keys
            .iter()
            .map(|key| {
                let next = index.len();
                *index.entry(*key).or_insert(next)
            })
            .collect();
        (ids, index.len())
    };
    let mut cluster_warnings = Vec::new();
    let draw_keys: Vec<(usize, usize)> = run
        .iter()
        .zip(&step_of_row)
        .map(|(&e, &k)| (realization_of(e), k))
        .collect();
    let (mut cluster_by, mut cluster, mut clusters) = match settings.clusters {
        ClusterBy::Independent => (ClusterBy::Independent, None, rows),
        ClusterBy::Realization if realizations >= 2 => {
            let keys: Vec<(usize, usize)> = run.iter().map(|&e| (realization_of(e), 0)).collect();
            let (ids, g) = dense(&keys);
            (ClusterBy::Realization, Some(ids), g)
        }
        by => {
            if by == ClusterBy::Realization {
                cluster_warnings.push(
                    "the data hold a single realization of w, too few clusters for cluster-robust standard errors: the rows that share one draw of w (realization, step) are clustered instead, which assumes w independent over time (the whiteness test checks it)".to_string(),
                );
            }
            let (ids, g) = dense(&draw_keys);
            (ClusterBy::Draw, Some(ids), g)
        }
    };
    if cluster.is_some() && clusters < 2 {
        cluster_warnings.push(
            "all transitions share one draw of w: nothing to cluster by, so the classical standard errors (rows independent) are used".to_string(),
        );
        (cluster_by, cluster, clusters) = (ClusterBy::Independent, None, rows);
    }
    if cluster_by == ClusterBy::Realization && clusters < 10 {
        cluster_warnings.push(format!(
            "only {clusters} realizations: the cluster-robust intervals use t with {} degrees of freedom and are wide; if w is independent over time (the whiteness test), --clusters draw (clusters = draws of w) narrows them validly",
            clusters - 1
        ));
    }
    if cluster_by == ClusterBy::Independent && realizations < run_count(&run) {
        cluster_warnings.push(format!(
            "the rows are taken as independent (clusters = independent), but {} experiments share {realizations} realizations of w: their errors are the same, and the intervals are too narrow; cluster by realization",
            run_count(&run)
        ));
    }
    let regressors = Regressors {
        xu,
        r,
        run,
        runs: data.states.len(),
        cluster,
        clusters,
    };
    let spec = RegressionSpec {
        free_a: &free_a,
        free_b: &free_b,
        free_offsets: &free_p,
        offsets: settings.offsets,
        ridge: settings.ridge,
        confidence: settings.confidence,
        rank_tolerance: settings.rank_tolerance,
    };
    let fitres = fit(&regressors, &spec)?;
    let fitted_away: Vec<bool> = (0..n)
        .map(|i| free_p[i] && settings.offsets != OffsetModel::None)
        .collect();
    // The whiteness test's lags: at least MIN_LAG_PAIRS pairs within an experiment at the
    // largest lag (of the experiments the test uses, one per realization).
    let independent_run: Vec<usize> = regressors
        .run
        .iter()
        .zip(&independent_row)
        .filter(|(_, b)| **b)
        .map(|(r, _)| *r)
        .collect();
    let lengths = noise::experiment_lengths(&independent_run);
    let enough = |l: usize| {
        lengths.iter().map(|&t| t.saturating_sub(l)).sum::<usize>() >= noise::MIN_LAG_PAIRS
    };
    let lags = if settings.whiteness_lags > 0 {
        if !enough(settings.whiteness_lags) {
            return Err(setting(
                "whiteness_lags",
                format!(
                    "{} lags leave fewer than {} pairs of transitions within an experiment at the largest lag (the longest experiment has {} transitions); use fewer lags",
                    settings.whiteness_lags,
                    noise::MIN_LAG_PAIRS,
                    lengths.iter().max().copied().unwrap_or(0)
                ),
            ));
        }
        settings.whiteness_lags
    } else {
        let mut l = (rows / 10).clamp(1, 20);
        while l > 0 && !enough(l) {
            l -= 1;
        }
        l
    };
    let per_run: Vec<bool> = (0..n)
        .map(|i| free_p[i] && settings.offsets == OffsetModel::PerRun)
        .collect();
    let stats = residual_statistics(
        &fitres.residuals,
        &regressors.run,
        lags,
        fitted_away,
        &per_run,
        &independent_row,
    );

    let (w, wrep) = fit_w(
        &fitres.residuals,
        &stats,
        &NoiseSpec {
            support: settings.support,
            margin: settings.support_margin,
            beta: settings.support_beta,
            distribution: settings.distribution,
            samples: independent_rows,
        },
        &rounding_scale,
    )?;
    // W is a scenario bound, not a sure support: P[w ∉ W] ≤ ε_W (with confidence 1 − β).
    let fitted_w = w.with_outside_probability(Some(wrep.violation_level));
    let w = match settings.tightening {
        TighteningSource::Distribution => fitted_w.clone(),
        TighteningSource::Blocks => {
            // The residuals as fit_w centred them (noise-free components at 0), in order, of
            // one experiment per realization: the blocks take every sample as an independent
            // draw, and the experiments of one realization saw the same w.
            let e = &fitres.residuals;
            let kept: Vec<usize> = (0..e.nrows()).filter(|&k| independent_row[k]).collect();
            let samples = DMatrix::from_fn(n, kept.len(), |i, c| {
                if wrep.noise_free.contains(&i) {
                    0.0
                } else {
                    e[(kept[c], i)] - stats.mean[i]
                }
            });
            let key = "uncertainty.stochastic";
            StochasticDisturbance::new(
                fitted_w.set().clone(),
                StochasticKind::Empirical { samples },
                key,
            )
            .and_then(|w| w.with_tightening(TighteningSource::Blocks, key))
            .map_err(IdentifyError::Uncertainty)?
            .with_outside_probability(Some(wrep.violation_level))
        }
    };

    // p's range: the hull of the groups' intervals.
    let (mut plo, mut phi) = (DVector::zeros(n), DVector::zeros(n));
    for (g, (_, est, half)) in fitres.offsets.iter().enumerate() {
        for i in 0..n {
            let (lo, hi) = (est[i] - half[i], est[i] + half[i]);
            if g == 0 {
                plo[i] = lo;
                phi[i] = hi;
            } else {
                plo[i] = plo[i].min(lo);
                phi[i] = phi[i].max(hi);
            }
        }
    }
    if settings.offset_includes_zero {
        for i in 0..n {
            plo[i] = plo[i].min(0.0);
            phi[i] = phi[i].max(0.0);
        }
    }
    let persistent = BoxSet::new(plo, phi).map_err(IdentifyError::Set)?;

    let (region, region_source) = match region {
        Some(r) => (r.clone(), "given"),
        None => {
            let col_box = |c0: usize, c1: usize| {
                let lo = DVector::from_iterator(
                    c1 - c0,
                    (c0..c1).map(|c| regressors.xu.column(c).min()),
                );
                let hi = DVector::from_iterator(
                    c1 - c0,
                    (c0..c1).map(|c| regressors.xu.column(c).max()),
                );
                BoxSet::new(lo, hi)
            };
            (
                OperatingRegion {
                    states: col_box(0, n).map_err(IdentifyError::Set)?,
                    inputs: col_box(n, n + m).map_err(IdentifyError::Set)?,
                },
                "data",
            )
        }
    };
    let mismatch = MismatchBound {
        delta_a: fitres.delta_a.clone(),
        delta_b: fitres.delta_b.clone(),
        delta_a_radius: fitres.delta_a_radius.clone(),
        delta_b_radius: fitres.delta_b_radius.clone(),
        persistent,
        state_region: region.states.clone(),
        input_region: region.inputs.clone(),
    };
    let d = mismatch.to_box().map_err(IdentifyError::Set)?;

    // Where the data sit relative to the region and the sets.
    let wbox = w.set().bounding_box().map_err(IdentifyError::Set)?;
    let (mut out_region, mut out_d, mut out_r) = (0usize, 0usize, 0usize);
    let mut dk = DVector::zeros(n);
    let tol = |lo: f64, hi: f64| 1e-9 * (1.0 + lo.abs().max(hi.abs()));
    for k in 0..rows {
        let x = regressors.xu.row(k).columns(0, n).transpose();
        let u = regressors.xu.row(k).columns(n, m).transpose();
        let inside = |bx: &BoxSet, v: &DVector<f64>| {
            v.iter().enumerate().all(|(i, &t)| {
                let (lo, hi) = (bx.lower()[i], bx.upper()[i]);
                t >= lo - tol(lo, hi) && t <= hi + tol(lo, hi)
            })
        };
        if !inside(&region.states, &x) || !inside(&region.inputs, &u) {
            out_region += 1;
        }
        dk.gemv(1.0, &fitres.delta_a, &x, 0.0);
        dk.gemv(1.0, &fitres.delta_b, &u, 1.0);
        if !fitres.offsets.is_empty() {
            dk += &fitres.offsets[fitres.group_of_row[k]].1;
        }
        if !inside(&d, &dk) {
            out_d += 1;
        }
        let rk = regressors.r.row(k).transpose();
        let rin = (0..n).all(|i| {
            let (lo, hi) = (
                d.lower()[i] + wbox.lower()[i],
                d.upper()[i] + wbox.upper()[i],
            );
            rk[i] >= lo - tol(lo, hi) && rk[i] <= hi + tol(lo, hi)
        });
        if !rin {
            out_r += 1;
        }
    }
    let frac = |c: usize| c as f64 / rows as f64;

    let mut warnings = Vec::new();
    for i in 0..n {
        if stats.mean_significant[i] {
            warnings.push(format!(
                "the residuals of x{} have mean {:.3e}, {:.1} standard errors from 0, and no offset is fitted on that row: the mismatch has a constant part (fit offsets); W is centred, which moves that part out of both D and W",
                i + 1,
                stats.mean[i],
                stats.mean[i].abs() / stats.mean_std_error[i]
            ));
        }
        let wt = &stats.whiteness[i];
        if !wt.white {
            warnings.push(format!(
                "the residuals of x{} are correlated (Ljung-Box Q = {:.1} > {:.1}, the χ² quantile at {} for {} lags): the mismatch is not of the fitted form (an entry fixed that is not 0, a nonlinearity, a slowly varying disturbance), or w is not independent over time",
                i + 1,
                wt.ljung_box,
                wt.critical,
                TEST_LEVEL,
                wt.autocorrelation.len()
            ));
        }
        if fitres.conditioning[i] < 1e-6 {
            warnings.push(format!(
                "the regression of x{}⁺ is poorly conditioned (eigenvalue ratio {:.1e}): its intervals are wide; excite more",
                i + 1,
                fitres.conditioning[i]
            ));
        }
    }
    if region_source == "given" && out_region > 0 {
        warnings.push(format!(
            "{:.2} % of the transitions lie outside the declared operating region; D bounds d over the region only",
            100.0 * frac(out_region)
        ));
    }
    if out_d > 0 {
        warnings.push(format!(
            "the fitted d lies outside D at {:.2} % of the transitions (outside the region)",
            100.0 * frac(out_d)
        ));
    }
    if wrep
        .ks_uniform
        .iter()
        .zip(&wrep.ks_truncated_gaussian)
        .any(|(u, g)| {
            let best = g.map_or(*u, |g| g.min(*u));
            best > wrep.ks_critical
        })
        && wrep.distribution != "empirical"
    {
        warnings.push(format!(
            "no parametric marginal passes the Kolmogorov-Smirnov test at 99 % (critical distance {:.4}); the empirical distribution reproduces the residuals",
            wrep.ks_critical
        ));
    }

    if wrep.second_moment_error > 0.1 {
        warnings.push(format!(
            "the {} distribution's E[ww'] differs from the residuals' variance by up to {:.1} % on the diagonal (the support's extent, set by the largest residuals, decides a uniform's variance): compare the other distributions (--distribution)",
            wrep.distribution,
            100.0 * wrep.second_moment_error
        ));
    }
    if lags == 0 {
        warnings.push(format!(
            "the experiments hold too few consecutive transitions for a whiteness test (fewer than {} pairs at lag 1)",
            noise::MIN_LAG_PAIRS
        ));
    }
    let untested: Vec<usize> = (0..n)
        .filter(|&i| lags > 0 && stats.whiteness[i].autocorrelation.is_empty())
        .map(|i| i + 1)
        .collect();
    if !untested.is_empty() {
        warnings.push(format!(
            "the residuals of x{untested:?} are not tested for whiteness: per-run offsets leave experiments of two transitions no information on correlation over time (their two residuals are e and -e), and the longer experiments hold fewer than {} pairs at lag 1; record longer experiments",
            noise::MIN_LAG_PAIRS
        ));
    }
    if !wrep.noise_free.is_empty() {
        warnings.push(format!(
            "x{:?} show no noise (residuals at rounding level): W has no extent there",
            wrep.noise_free.iter().map(|i| i + 1).collect::<Vec<_>>()
        ));
    }
    if !fitres.empty_runs.is_empty() {
        warnings.push(format!(
            "experiments {:?} have no transitions after skipping {}: they have no offset estimate, and p's range is the hull of the others'",
            fitres.empty_runs, settings.skip
        ));
    }
    warnings.extend(cluster_warnings);
    if settings.ridge > 0.0 {
        warnings.push(format!(
            "a ridge ({}) biases the estimates toward 0 and the intervals are centred on the biased estimates: D need not contain the true d; check the fraction of residuals outside D + W, or fix entries instead",
            Num(settings.ridge)
        ));
    }
    let offsets = fitres
        .offsets
        .iter()
        .map(|(run, est, half)| OffsetEstimate {
            run: *run,
            estimate: est.iter().copied().collect(),
            half_width: half.iter().copied().collect(),
        })
        .collect();
    // The Bonferroni count: every interval enters D (the slopes' radii, the offsets' hull).
    let intervals_in_d = fitres.parameters.len();
    let miss = 1.0 - settings.confidence;
    let joint_confidence = (1.0 - intervals_in_d as f64 * miss).max(0.0);
    let offset_components = free_p.iter().filter(|f| **f).count();
    let new_run = (settings.offsets == OffsetModel::PerRun
        && !fitres.offsets.is_empty()
        && offset_components > 0)
        .then(|| {
            let r = fitres.offsets.len();
            let outside = (2.0 * offset_components as f64 / (r as f64 + 1.0)).min(1.0);
            NewRunCoverage {
                experiments: r,
                components: offset_components,
                outside_range: outside,
                d_confidence: (1.0 - intervals_in_d as f64 * miss - outside).max(0.0),
            }
        });
    let report = IdentificationReport {
        transitions: rows,
        experiments: data.states.len(),
        realizations,
        independent_transitions: independent_rows,
        cluster_by,
        clusters,
        intervals_in_d,
        joint_confidence,
        new_run,
        skipped: settings.skip,
        settings: settings.clone(),
        parameters: fitres.parameters.clone(),
        delta_a: rows_of(&fitres.delta_a),
        delta_a_radius: rows_of(&fitres.delta_a_radius),
        delta_b: rows_of(&fitres.delta_b),
        delta_b_radius: rows_of(&fitres.delta_b_radius),
        offsets,
        persistent_lower: mismatch.persistent.lower().iter().copied().collect(),
        persistent_upper: mismatch.persistent.upper().iter().copied().collect(),
        dof: fitres.dof.clone(),
        interval_dof: fitres.interval_dof.clone(),
        conditioning: fitres.conditioning.clone(),
        state_lower: region.states.lower().iter().copied().collect(),
        state_upper: region.states.upper().iter().copied().collect(),
        input_lower: region.inputs.lower().iter().copied().collect(),
        input_upper: region.inputs.upper().iter().copied().collect(),
        region_source: region_source.into(),
        d_lower: d.lower().iter().copied().collect(),
        d_upper: d.upper().iter().copied().collect(),
        residuals: stats,
        w: wrep,
        outside_region: frac(out_region),
        implied_d_outside: frac(out_d),
        residual_outside: frac(out_r),
        warnings,
    };
    Ok(Identification {
        mismatch,
        d,
        w,
        fitted_w,
        report,
        residuals: fitres.residuals,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{Plant, ScheduleEntry};
    use crate::sim::{simulate_open_loop, ExcitationKind, ExcitationSettings};
    use crate::uncertainty::{DisturbanceSet, StochasticKind};
    use nalgebra::{dmatrix, dvector};

    /// A stable 2-state, 1-input model, its true plant (ΔA, ΔB, p known) and open-loop data.
    fn setup(steps: usize, runs: usize) -> (DMatrix<f64>, DMatrix<f64>, IdentificationData) {
        let a = dmatrix![0.9, 0.1; -0.05, 0.8];
        let b = dmatrix![0.5; 1.0];
        let plant = Plant {
            a: &a + dmatrix![0.03, 0.0; 0.0, -0.02],
            b: &b + dmatrix![0.0; 0.1],
            persistent: vec![ScheduleEntry {
                from_step: 0,
                value: vec![0.05, -0.02],
            }],
            noise: None,
        };
        let w = StochasticDisturbance::new(
            DisturbanceSet::Box(BoxSet::new(dvector![-0.01, -0.02], dvector![0.01, 0.02]).unwrap()),
            StochasticKind::Uniform,
            "w",
        )
        .unwrap();
        let ubox = BoxSet::new(dvector![-1.0], dvector![1.0]).unwrap();
        let ex = ExcitationSettings {
            kind: ExcitationKind::Gaussian,
            amplitude: 1.0,
            hold: 1,
        };
        let data = simulate_open_loop(
            &plant,
            &w,
            &ubox,
            &dvector![0.0, 0.0],
            &ex,
            (steps, runs, 3),
        )
        .unwrap();
        (a, b, data)
    }

    fn param<'a>(r: &'a IdentificationReport, name: &str) -> &'a FittedParameter {
        r.parameters.iter().find(|p| p.name == name).unwrap()
    }

    #[test]
    fn recovers_a_known_mismatch_within_its_intervals() {
        let (a, b, data) = setup(500, 4);
        let id = identify(&a, &b, &data, &IdentifySettings::default(), None).unwrap();
        let r = &id.report;
        for (name, truth) in [
            ("dA[1,1]", 0.03),
            ("dA[1,2]", 0.0),
            ("dA[2,1]", 0.0),
            ("dA[2,2]", -0.02),
            ("dB[1,1]", 0.0),
            ("dB[2,1]", 0.1),
            ("p[1]", 0.05),
            ("p[2]", -0.02),
        ] {
            let p = param(r, name);
            assert!((p.estimate - truth).abs() <= p.half_width, "{name}: {p:?}");
            assert!(p.half_width > 0.0 && p.half_width < 0.02, "{name}: {p:?}");
        }
        // W: uniform on ±(0.01, 0.02); the residuals' box is a little inside or outside.
        assert!(
            (r.w.half_widths[0] - 0.01).abs() < 1e-3 && (r.w.half_widths[1] - 0.02).abs() < 2e-3
        );
        // Its second moment (whichever distribution auto chose) within 10 % of the truth's.
        let truth = [0.01_f64.powi(2) / 3.0, 0.02_f64.powi(2) / 3.0];
        for (i, t) in truth.iter().enumerate() {
            let m = id.w.second_moment()[(i, i)];
            assert!((m / t - 1.0).abs() < 0.1, "{i}: {m} ({})", r.w.reason);
        }
        assert_eq!(r.region_source, "data");
        assert_eq!(r.outside_region, 0.0);
        assert_eq!(r.implied_d_outside, 0.0);
        assert!(r.residuals.whiteness.iter().all(|t| t.white));
        // D contains the true d at every data point (true d = ΔA x + ΔB u + p).
        for (xs, us) in data.states.iter().zip(&data.inputs) {
            for k in 0..us.ncols() {
                let (x, u) = (xs.column(k), us.column(k));
                let d = dvector![0.03 * x[0] + 0.05, -0.02 * x[1] + 0.1 * u[0] - 0.02];
                assert!(id.d.contains(&d, 1e-12).unwrap(), "{d}");
            }
        }
    }

    #[test]
    fn units_do_not_change_the_fit() {
        // x2 in units 1e4 times smaller: the same system, badly scaled.
        let (a, b, data) = setup(300, 2);
        let s = dmatrix![1.0, 0.0; 0.0, 1e4];
        let si = dmatrix![1.0, 0.0; 0.0, 1e-4];
        let scaled = IdentificationData {
            states: data.states.iter().map(|x| &s * x).collect(),
            inputs: data.inputs.clone(),
            realization: data.realization.clone(),
        };
        let plain = identify(&a, &b, &data, &IdentifySettings::default(), None).unwrap();
        let big = identify(
            &(&s * &a * &si),
            &(&s * &b),
            &scaled,
            &IdentifySettings::default(),
            None,
        )
        .unwrap();
        let (pa, ba) = (&plain.mismatch.delta_a, &big.mismatch.delta_a);
        let back = &si * ba * &s;
        assert!(
            (pa - &back).amax() < 1e-9 * (1.0 + pa.amax()),
            "{pa} vs {back}"
        );
        assert!((plain.report.conditioning[0] - big.report.conditioning[0]).abs() < 1e-9);
        assert!((big.d.upper()[1] / plain.d.upper()[1] - 1e4).abs() < 1e-4);
    }

    #[test]
    fn poor_excitation_names_the_direction() {
        let (a, b, data) = setup(100, 1);
        // A constant input: with an offset fitted, u1 is absorbed by it.
        let mut flat = data.clone();
        flat.inputs[0].fill(0.3);
        let err = identify(&a, &b, &flat, &IdentifySettings::default(), None).unwrap_err();
        let text = err.to_string();
        assert!(
            matches!(err, IdentifyError::Unexcited { row: 0, .. }),
            "{text}"
        );
        assert!(
            text.contains(
                "cannot fit dB[1,1]: u1 does not vary in the data, so the offset absorbs it"
            ),
            "{text}"
        );
        // A ridge does not make an unexcited parameter known.
        let ridge = IdentifySettings {
            ridge: 1e-3,
            ..Default::default()
        };
        assert!(matches!(
            identify(&a, &b, &flat, &ridge, None),
            Err(IdentifyError::Unexcited { .. })
        ));
        // Fixing the input's entries, or fitting no offset (u1 is then the offset), works.
        let fixed = IdentifySettings {
            free_delta_b: Some(vec![vec![false], vec![false]]),
            ..Default::default()
        };
        let id = identify(&a, &b, &flat, &fixed, None).unwrap();
        assert!(id
            .report
            .parameters
            .iter()
            .all(|p| !p.name.starts_with("dB")));
        assert_eq!(id.mismatch.delta_b_radius, DMatrix::zeros(2, 1));
        let no_offset = IdentifySettings {
            offsets: OffsetModel::None,
            ..Default::default()
        };
        assert!(identify(&a, &b, &flat, &no_offset, None).is_ok());
        // u = 0.5 x1 (feedback without dither): x1 and u1 are collinear.
        let mut fb = data.clone();
        for k in 0..fb.inputs[0].ncols() {
            fb.inputs[0][(0, k)] = 0.5 * fb.states[0][(0, k)];
        }
        let err = identify(&a, &b, &fb, &IdentifySettings::default(), None).unwrap_err();
        let text = err.to_string();
        assert!(
            matches!(err, IdentifyError::RankDeficient { row: 0, .. }),
            "{text}"
        );
        assert!(
            text.contains("in the data 0.71·x1 - 0.71·u1 ≈ constant")
                || text.contains("in the data 0.71·u1 - 0.71·x1 ≈ constant"),
            "{text}"
        );
        // With a ridge it is fitted, and the report says what a ridge does.
        let id = identify(&a, &b, &fb, &ridge, None).unwrap();
        assert!(
            id.report.warnings.iter().any(|w| w.contains("a ridge")),
            "{:?}",
            id.report.warnings
        );
    }

    #[test]
    fn bad_input_is_refused_with_its_name() {
        let (a, b, data) = setup(50, 1);
        let few = IdentificationData {
            states: vec![data.states[0].columns(0, 4).into_owned()],
            inputs: vec![data.inputs[0].columns(0, 3).into_owned()],
            realization: vec![],
        };
        let e = identify(&a, &b, &few, &IdentifySettings::default(), None).unwrap_err();
        assert!(
            matches!(
                e,
                IdentifyError::TooFewSamples {
                    samples: 3,
                    parameters: 4,
                    ..
                }
            ),
            "{e}"
        );
        for (s, key) in [
            (
                IdentifySettings {
                    confidence: 1.0,
                    ..Default::default()
                },
                "confidence",
            ),
            (
                IdentifySettings {
                    ridge: f64::NAN,
                    ..Default::default()
                },
                "ridge",
            ),
            (
                IdentifySettings {
                    support_beta: 0.0,
                    ..Default::default()
                },
                "support_beta",
            ),
            (
                IdentifySettings {
                    support_margin: -0.1,
                    ..Default::default()
                },
                "support_margin",
            ),
            (
                IdentifySettings {
                    free_delta_a: Some(vec![vec![true]]),
                    ..Default::default()
                },
                "free_delta_a",
            ),
            (
                IdentifySettings {
                    free_offsets: Some(vec![true]),
                    ..Default::default()
                },
                "free_offsets",
            ),
        ] {
            let e = identify(&a, &b, &data, &s, None).unwrap_err();
            assert!(e.to_string().starts_with(&format!("{key}: ")), "{e}");
        }
        let mut wrong = data.clone();
        wrong.realization = vec![0, 1];
        let e = identify(&a, &b, &wrong, &IdentifySettings::default(), None).unwrap_err();
        assert!(
            e.to_string()
                .contains("2 realization indices for 1 experiments"),
            "{e}"
        );
        let mut nan = data.clone();
        nan.states[0][(1, 7)] = f64::NAN;
        let e = identify(&a, &b, &nan, &IdentifySettings::default(), None).unwrap_err();
        assert!(
            e.to_string().contains("step 6") || e.to_string().contains("step 7"),
            "{e}"
        );
        let skip_all = IdentifySettings {
            skip: 50,
            ..Default::default()
        };
        assert!(matches!(
            identify(&a, &b, &data, &skip_all, None),
            Err(IdentifyError::Data { .. })
        ));
        let wrong = OperatingRegion {
            states: BoxSet::new(dvector![-1.0], dvector![1.0]).unwrap(),
            inputs: BoxSet::new(dvector![-1.0], dvector![1.0]).unwrap(),
        };
        let e = identify(&a, &b, &data, &IdentifySettings::default(), Some(&wrong)).unwrap_err();
        assert!(e.to_string().starts_with("region: "), "{e}");
    }

    #[test]
    fn per_run_offsets_span_the_experiments() {
        let (a, b, mut data) = setup(400, 2);
        // Experiment 1's states shifted by c = (0.04, 0) from step 1 on: the same plant around
        // another operating point, that is with another offset, about (I − A_p) c = (0.0028,
        // 0.002).
        let shifted = {
            let x = &data.states[1];
            let mut y = x.clone();
            for k in 1..x.ncols() {
                y[(0, k)] += 0.04;
            }
            y
        };
        data.states[1] = shifted;
        let s = IdentifySettings {
            offsets: OffsetModel::PerRun,
            ..Default::default()
        };
        let id = identify(&a, &b, &data, &s, None).unwrap();
        assert_eq!(id.report.offsets.len(), 2);
        let (p0, p1) = (&id.report.offsets[0], &id.report.offsets[1]);
        assert_eq!(p1.run, Some(1));
        assert!(p1.estimate[0] - p0.estimate[0] > 0.0005, "{p0:?} {p1:?}");
        for i in 0..2 {
            let lo = (p0.estimate[i] - p0.half_width[i]).min(p1.estimate[i] - p1.half_width[i]);
            let hi = (p0.estimate[i] + p0.half_width[i]).max(p1.estimate[i] + p1.half_width[i]);
            assert!((id.report.persistent_lower[i] - lo).abs() < 1e-15);
            assert!((id.report.persistent_upper[i] - hi).abs() < 1e-15);
        }
    }

    #[test]
    fn polytope_support_contains_every_residual() {
        let (a, b, data) = setup(300, 2);
        let s = IdentifySettings {
            support: SupportShape::Polytope,
            ..Default::default()
        };
        let id = identify(&a, &b, &data, &s, None).unwrap();
        assert_eq!(id.report.w.decisions, 4);
        assert_eq!(id.report.w.polytope_h.len(), 8);
        for k in 0..id.residuals.nrows() {
            let e = DVector::from_fn(2, |i, _| id.residuals[(k, i)] - id.report.residuals.mean[i]);
            assert!(id.w.set().contains(&e, 1e-12), "{e}");
        }
        assert!(
            id.report.w.violation_level
                > crate::identify::stats::scenario_violation_level(id.report.transitions, 2, 1e-6)
        );
    }

    /// The offsets are eliminated exactly: the same estimates and standard errors as least
    /// squares with one indicator column per experiment.
    #[test]
    fn per_run_offsets_equal_the_indicator_regression() {
        let (a, b, data) = setup(60, 3);
        let s = IdentifySettings {
            offsets: OffsetModel::PerRun,
            ..Default::default()
        };
        let id = identify(&a, &b, &data, &s, None).unwrap();
        let independent = identify(
            &a,
            &b,
            &data,
            &IdentifySettings {
                clusters: ClusterBy::Independent,
                ..s.clone()
            },
            None,
        )
        .unwrap();
        let n_rows = 3 * 60;
        for i in 0..2 {
            let mut x = DMatrix::zeros(n_rows, 6);
            let mut y = DVector::zeros(n_rows);
            let mut row = 0;
            for (e, (xs, us)) in data.states.iter().zip(&data.inputs).enumerate() {
                for k in 0..60 {
                    let pred = &a * xs.column(k) + &b * us.column(k);
                    y[row] = xs[(i, k + 1)] - pred[i];
                    x[(row, 0)] = xs[(0, k)];
                    x[(row, 1)] = xs[(1, k)];
                    x[(row, 2)] = us[(0, k)];
                    x[(row, 3 + e)] = 1.0;
                    row += 1;
                }
            }
            let xtx_inv = (x.transpose() * &x).try_inverse().unwrap();
            let theta = &xtx_inv * x.transpose() * &y;
            let res = &y - &x * &theta;
            let s2 = res.norm_squared() / (n_rows - 6) as f64;
            let names = [
                format!("dA[{},1]", i + 1),
                format!("dA[{},2]", i + 1),
                format!("dB[{},1]", i + 1),
                format!("p[{}] run 0", i + 1),
                format!("p[{}] run 1", i + 1),
                format!("p[{}] run 2", i + 1),
            ];
            for (c, name) in names.iter().enumerate() {
                let p = param(&id.report, name);
                let se = (s2 * xtx_inv[(c, c)]).sqrt();
                assert!(
                    (p.estimate - theta[c]).abs() < 1e-10,
                    "{name}: {} vs {}",
                    p.estimate,
                    theta[c]
                );
                assert!(
                    (p.classical_std_error / se - 1.0).abs() < 1e-8,
                    "{name}: {} vs {se}",
                    p.classical_std_error
                );
                let q = param(&independent.report, name);
                assert_eq!(q.std_error, q.classical_std_error, "{name}");
                assert_eq!(q.classical_std_error, p.classical_std_error, "{name}");
            }
        }
    }

    /// The dense indicator regression y = X β + e of one state row (columns x1, x2, u1, then
    /// one offset column per group) and its CR1 sandwich clustered by `cluster` (per row):
    /// (β̂, the sandwich's standard errors, s² = RSS/(N − p)).
    fn dense_cr1(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        data: &IdentificationData,
        i: usize,
        per_run: bool,
        cluster: &dyn Fn(usize, usize) -> usize,
    ) -> (DVector<f64>, DVector<f64>, f64) {
        let runs = data.states.len();
        let rows: usize = data.inputs.iter().map(|u| u.ncols()).sum();
        let p = 3 + if per_run { runs } else { 1 };
        let mut x = DMatrix::zeros(rows, p);
        let mut y = DVector::zeros(rows);
        let mut ids = Vec::new();
        let mut row = 0;
        for (e, (xs, us)) in data.states.iter().zip(&data.inputs).enumerate() {
            for k in 0..us.ncols() {
                let pred = a * xs.column(k) + b * us.column(k);
                y[row] = xs[(i, k + 1)] - pred[i];
                x[(row, 0)] = xs[(0, k)];
                x[(row, 1)] = xs[(1, k)];
                x[(row, 2)] = us[(0, k)];
                x[(row, 3 + if per_run { e } else { 0 })] = 1.0;
                ids.push(cluster(e, k));
                row += 1;
            }
        }
        let g = ids.iter().max().unwrap() + 1;
        let xtx_inv = (x.transpose() * &x).try_inverse().unwrap();
        let beta = &xtx_inv * x.transpose() * &y;
        let res = &y - &x * &beta;
        let mut scores = DMatrix::zeros(p, g);
        for r in 0..rows {
            for c in 0..p {
                scores[(c, ids[r])] += x[(r, c)] * res[r];
            }
        }
        let factor = g as f64 / (g - 1) as f64 * (rows - 1) as f64 / (rows - p) as f64;
        let v = &xtx_inv * &scores * scores.transpose() * &xtx_inv * factor;
        let se = DVector::from_fn(p, |c, _| v[(c, c)].sqrt());
        (beta, se, res.norm_squared() / (rows - p) as f64)
    }

    /// Issue 23, item 7: the cluster-robust standard errors of the eliminated (FWL) fit equal
    /// the CR1 sandwich of the dense indicator regression, clustered by realization (two
    /// experiments sharing one) and by draw (realization, step), for a constant offset and
    /// for per-run offsets; the intervals use t with G − 1 degrees of freedom. Per-run offsets
    /// clustered by realization (each group inside one cluster, where the sandwich has nothing
    /// on the group's mean) take s²/T_g for the mean, added to the slopes' part.
    #[test]
    fn cluster_robust_errors_equal_the_dense_sandwich() {
        let (a, b, mut data) = setup(60, 4);
        data.realization = vec![0, 0, 1, 2];
        let names = |i: usize, per_run: bool| {
            let mut v = vec![
                format!("dA[{},1]", i + 1),
                format!("dA[{},2]", i + 1),
                format!("dB[{},1]", i + 1),
            ];
            if per_run {
                v.extend((0..4).map(|r| format!("p[{}] run {r}", i + 1)));
            } else {
                v.push(format!("p[{}]", i + 1));
            }
            v
        };
        let realization = |e: usize, _k: usize| [0, 0, 1, 2][e];
        let draw = |e: usize, k: usize| [0, 0, 1, 2][e] * 60 + k;
        for (offsets, clusters, g) in [
            (OffsetModel::Constant, ClusterBy::Realization, 3),
            (OffsetModel::Constant, ClusterBy::Draw, 180),
            (OffsetModel::PerRun, ClusterBy::Draw, 180),
            (OffsetModel::PerRun, ClusterBy::Realization, 3),
        ] {
            let s = IdentifySettings {
                offsets,
                clusters,
                ..Default::default()
            };
            let id = identify(&a, &b, &data, &s, None).unwrap();
            assert_eq!((id.report.cluster_by, id.report.clusters), (clusters, g));
            assert_eq!(id.report.interval_dof, vec![g - 1; 2]);
            let t = stats::student_t_quantile(0.9995, g - 1);
            let per_run = offsets == OffsetModel::PerRun;
            for i in 0..2 {
                let (beta, se, s2) = match clusters {
                    ClusterBy::Draw => dense_cr1(&a, &b, &data, i, per_run, &draw),
                    _ => dense_cr1(&a, &b, &data, i, per_run, &realization),
                };
                for (c, name) in names(i, per_run).iter().enumerate() {
                    let p = param(&id.report, name);
                    assert!((p.estimate - beta[c]).abs() < 1e-10, "{name}");
                    let want = if per_run && clusters == ClusterBy::Realization && c >= 3 {
                        (s2 / 60.0).sqrt() + se[c]
                    } else {
                        se[c]
                    };
                    assert!(
                        (p.std_error / want - 1.0).abs() < 1e-8,
                        "{offsets:?} {clusters:?} {name}: {} vs {want}",
                        p.std_error
                    );
                    assert!((p.half_width / (t * p.std_error) - 1.0).abs() < 1e-12);
                }
            }
        }
        // One realization only: clustered by draw instead, and said so.
        data.realization = vec![0; 4];
        let id = identify(&a, &b, &data, &IdentifySettings::default(), None).unwrap();
        assert_eq!(
            (id.report.cluster_by, id.report.clusters),
            (ClusterBy::Draw, 60)
        );
        assert!(id
            .report
            .warnings
            .iter()
            .any(|w| w.contains("a single realization of w")));
        assert_eq!(id.report.realizations, 1);
        assert_eq!(id.report.independent_transitions, 60);
        assert_eq!(id.report.w.samples, 60);
    }

    /// Issue 23, item 7: with per-run offsets the hull of R = 20 experiments' intervals does not
    /// cover a new run's p: by exchangeability it leaves the range of R values with
    /// probability 2/(R + 1) per component, 2·2/21 = 0.1905 for n = 2, which the report, the
    /// fragment's comment and identify.json state; and the Bonferroni count includes the R·n
    /// offset intervals: 6 slopes + 40 offsets = 46, jointly 1 − 46 · 0.001 = 0.954.
    #[test]
    fn per_run_offsets_state_a_new_runs_coverage_and_count_every_interval() {
        let (a, b, data) = setup(30, 20);
        let s = IdentifySettings {
            offsets: OffsetModel::PerRun,
            ..Default::default()
        };
        let id = identify(&a, &b, &data, &s, None).unwrap();
        let r = &id.report;
        assert_eq!(r.intervals_in_d, 46);
        assert_eq!(r.parameters.len(), 46);
        let miss = 1.0 - 0.999;
        assert!((r.joint_confidence - (1.0 - 46.0 * miss)).abs() < 1e-15);
        assert!((r.joint_confidence - 0.954).abs() < 1e-12);
        let nr = r.new_run.as_ref().unwrap();
        assert_eq!((nr.experiments, nr.components), (20, 2));
        assert_eq!(nr.outside_range, 4.0 / 21.0);
        assert!((nr.outside_range - 0.190_476_190_476).abs() < 1e-12);
        assert!((nr.d_confidence - (0.954 - 4.0 / 21.0)).abs() < 1e-12);
        let json = serde_json::to_value(r).unwrap();
        assert_eq!(json["new_run"]["outside_range"], 4.0 / 21.0);
        assert_eq!(json["intervals_in_d"], 46);
        let source = FragmentSource {
            data: "data.csv".into(),
            scenario: "test".into(),
            region: "the data".into(),
        };
        let text = fragment_toml(&id, &source);
        assert!(
            text.contains("its p leaves the range of the\n# 20 experiments' true offsets with probability <= 2 x 2 / (20 + 1) = 0.1905"),
            "{text}"
        );
        assert!(
            text.contains("All 46 intervals that enter D") && text.contains("= 0.9540"),
            "{text}"
        );
        // A constant offset: 8 intervals (6 slopes, 2 offsets), no statement about new runs
        // beyond D's (p constant).
        let id = identify(&a, &b, &data, &IdentifySettings::default(), None).unwrap();
        assert_eq!(id.report.intervals_in_d, 8);
        assert!((id.report.joint_confidence - 0.992).abs() < 1e-12);
        assert!(id.report.new_run.is_none());
        assert!(!fragment_toml(&id, &source).contains("A new run"));
    }

    /// Reviewer's finding: an experiment left without transitions by `skip` had no offset to
    /// fit and was reported as a rank-deficient regression.
    #[test]
    fn an_experiment_without_transitions_is_left_out_of_the_offsets() {
        let (a, b, mut data) = setup(200, 2);
        data.states.push(data.states[0].columns(0, 5).into_owned());
        data.inputs.push(data.inputs[0].columns(0, 4).into_owned());
        data.realization.push(2);
        let s = IdentifySettings {
            offsets: OffsetModel::PerRun,
            skip: 10,
            ..Default::default()
        };
        let id = identify(&a, &b, &data, &s, None).unwrap();
        assert_eq!(id.report.offsets.len(), 2);
        assert!(id
            .report
            .warnings
            .iter()
            .any(|w| w.contains("experiments [2] have no transitions")));
    }

    /// Reviewer's findings: lags beyond the data, and units beyond 1e±150.
    #[test]
    fn lags_and_magnitudes_out_of_range_are_refused() {
        let (a, b, data) = setup(100, 1);
        for lags in [95, 100_000_000_000] {
            let s = IdentifySettings {
                whiteness_lags: lags,
                ..Default::default()
            };
            let e = identify(&a, &b, &data, &s, None).unwrap_err();
            assert!(e.to_string().starts_with("whiteness_lags: "), "{e}");
        }
        let s = IdentifySettings {
            whiteness_lags: 90,
            ..Default::default()
        };
        let id = identify(&a, &b, &data, &s, None).unwrap();
        assert!(id
            .report
            .residuals
            .whiteness
            .iter()
            .all(|t| t.ljung_box.is_finite()));
        for factor in [1e160, 1e-170] {
            let scaled = IdentificationData {
                states: data.states.iter().map(|x| x * factor).collect(),
                inputs: data.inputs.clone(),
                realization: data.realization.clone(),
            };
            let e = identify(&a, &b, &scaled, &IdentifySettings::default(), None).unwrap_err();
            assert!(e.to_string().contains("rescale its units"), "{e}");
        }
    }

    /// Reviewer's finding (scenarios/masses.toml): components without noise get no extent in
    /// W, and auto does not fail on them.
    #[test]
    fn components_without_noise_have_no_extent() {
        let a = dmatrix![0.9, 0.1; -0.05, 0.8];
        let b = dmatrix![0.5; 1.0];
        let plant = Plant {
            a: &a + dmatrix![0.03, 0.0; 0.0, 0.0],
            b: b.clone(),
            persistent: vec![],
            noise: None,
        };
        let w = StochasticDisturbance::new(
            DisturbanceSet::Box(BoxSet::new(dvector![0.0, -0.02], dvector![0.0, 0.02]).unwrap()),
            StochasticKind::Uniform,
            "w",
        )
        .unwrap();
        let ubox = BoxSet::new(dvector![-1.0], dvector![1.0]).unwrap();
        let ex = ExcitationSettings::default();
        let data =
            simulate_open_loop(&plant, &w, &ubox, &dvector![0.5, 0.0], &ex, (300, 2, 5)).unwrap();
        let id = identify(&a, &b, &data, &IdentifySettings::default(), None).unwrap();
        assert_eq!(id.report.w.noise_free, vec![0]);
        assert_eq!(id.report.w.half_widths[0], 0.0);
        assert_eq!(id.report.w.distribution, "uniform");
        let gauss = IdentifySettings {
            distribution: DistributionChoice::TruncatedGaussian,
            ..Default::default()
        };
        let e = identify(&a, &b, &data, &gauss, None).unwrap_err();
        assert!(
            matches!(e, IdentifyError::NoiseFree { component: 0 }),
            "{e}"
        );
        for support in [SupportShape::Box, SupportShape::Polytope] {
            let emp = IdentifySettings {
                distribution: DistributionChoice::Empirical,
                support,
                ..Default::default()
            };
            let id = identify(&a, &b, &data, &emp, None).unwrap();
            assert_eq!(id.w.second_moment()[(0, 0)], 0.0);
        }
    }

    /// Reviewer's finding: a polytope fitted to residuals on a line is flat.
    #[test]
    fn flat_residuals_are_refused_by_the_polytope_support() {
        let v: Vec<f64> = (0..200)
            .map(|k| ((k as f64 * 0.618).fract() - 0.5) * 0.02)
            .collect();
        let e = DMatrix::from_fn(200, 2, |k, _| v[k]);
        let run = vec![0; 200];
        let stats = noise::residual_statistics(
            &e,
            &run,
            5,
            vec![true, true],
            &[false, false],
            &[true; 200],
        );
        let spec = |support| NoiseSpec {
            support,
            margin: 0.0,
            beta: 1e-6,
            distribution: DistributionChoice::Uniform,
            samples: 200,
        };
        let err = fit_w(&e, &stats, &spec(SupportShape::Polytope), &[1.0, 1.0]).unwrap_err();
        assert!(
            matches!(
                err,
                IdentifyError::FlatResiduals {
                    first: 0,
                    second: 1
                }
            ),
            "{err}"
        );
        assert!(fit_w(&e, &stats, &spec(SupportShape::Box), &[1.0, 1.0]).is_ok());
    }

    /// Second review: x1 shifted by 1e8 or 1e9 (a large operating point) was declared
    /// unexcited and its noise rounding. The shift only moves the offset; the slopes and W stay.
    #[test]
    fn a_large_operating_point_keeps_the_excitation_and_the_noise() {
        let (a, b, data) = setup(300, 2);
        let plain = identify(&a, &b, &data, &IdentifySettings::default(), None).unwrap();
        for shift in [1e8, 1e9] {
            let moved = IdentificationData {
                states: data
                    .states
                    .iter()
                    .map(|x| {
                        let mut y = x.clone();
                        y.row_mut(0).add_scalar_mut(shift);
                        y
                    })
                    .collect(),
                inputs: data.inputs.clone(),
                realization: data.realization.clone(),
            };
            let id = identify(&a, &b, &moved, &IdentifySettings::default(), None).unwrap();
            assert!(id.report.w.noise_free.is_empty(), "{shift}");
            let (p, q) = (&plain.mismatch.delta_a, &id.mismatch.delta_a);
            assert!((p - q).amax() < 1e-4, "{shift}: {p} vs {q}");
            let (wp, wq) = (plain.report.w.half_widths[0], id.report.w.half_widths[0]);
            assert!((wq / wp - 1.0).abs() < 0.01, "{shift}: {wp} vs {wq}");
        }
    }
}
