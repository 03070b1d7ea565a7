//! The settings of [`identify`](super::identify): the model of the fit (which entries are
//! free, how the offset enters), the statistics' choices, and their range checks.

use serde::{Deserialize, Serialize};

use super::IdentifyError;
use crate::display::Num;
use crate::uncertainty::TighteningSource;

/// How the persistent disturbance p enters the fit.
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OffsetModel {
    /// No offset: d = ΔA x + ΔB u.
    #[cfg_attr(feature = "cli", value(help = "No offset"))]
    None,
    /// One constant p for all the data.
    #[cfg_attr(feature = "cli", value(help = "One constant p"))]
    Constant,
    /// One p per experiment; p's range is the hull of their intervals.
    #[cfg_attr(
        feature = "cli",
        value(help = "One p per experiment (p's range is their hull)")
    )]
    PerRun,
}

/// Which rows of the regression may share their error, for the standard errors: the
/// rows of one cluster are allowed any correlation, rows of different clusters
/// none.
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClusterBy {
    /// One cluster per realization of w ([`IdentificationData::realization`](crate::sim::IdentificationData::realization): the controllers
    /// of one realization of `dsmpc run` saw the same w; each experiment of `dsmpc simulate` is
    /// its own). Cluster-robust (CR1) standard errors and t quantiles with G − 1 degrees of
    /// freedom, G the number of realizations; no assumption on w within a realization. With a
    /// single realization [`ClusterBy::Draw`] is taken instead (and a warning says so).
    #[cfg_attr(
        feature = "cli",
        value(
            help = "One cluster per realization of w (the `run` column): cluster-robust, t with G - 1 degrees of freedom"
        )
    )]
    Realization,
    /// One cluster per draw of w, that is per (realization, step): valid when w is independent
    /// over time (the premise the whiteness test checks), with many more clusters than
    /// realizations. With one experiment per realization each row is its own cluster
    /// (heteroskedasticity-robust, HC1).
    #[cfg_attr(
        feature = "cli",
        value(
            help = "One cluster per draw of w (realization, step): valid when w is independent over time"
        )
    )]
    Draw,
    /// Every row independent with one variance: the classical s²(ZᵀZ)⁻¹ and t with N − p
    /// degrees of freedom. Too narrow when experiments share a realization.
    #[cfg_attr(
        feature = "cli",
        value(help = "Rows independent (classical standard errors)")
    )]
    Independent,
}

/// The shape of W's support.
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SupportShape {
    /// The symmetric box of the residuals' largest magnitudes (n decision variables).
    #[cfg_attr(feature = "cli", value(help = "A symmetric box"))]
    Box,
    /// The symmetric polytope with the axes and the pairwise diagonals (in the box's units) as
    /// facet normals, each pushed out to the residuals (n² decision variables).
    #[cfg_attr(
        feature = "cli",
        value(help = "A symmetric polytope (axes and pairwise diagonals)")
    )]
    Polytope,
}

/// The distribution of w.
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistributionChoice {
    /// The better of uniform and truncated Gaussian by the marginals' Kolmogorov–Smirnov
    /// distances.
    #[cfg_attr(
        feature = "cli",
        value(help = "The better fit of uniform and truncated Gaussian (Kolmogorov–Smirnov)")
    )]
    Auto,
    /// Uniform on W.
    #[cfg_attr(feature = "cli", value(help = "Uniform on W"))]
    Uniform,
    /// A Gaussian truncated to W, σ matched to each component's variance.
    #[cfg_attr(feature = "cli", value(help = "Truncated Gaussian"))]
    TruncatedGaussian,
    /// Resampling of the centred residuals.
    #[cfg_attr(feature = "cli", value(help = "Resampling of the residuals"))]
    Empirical,
}

/// Settings of [`identify`](super::identify). Every field has a default ([`Default`]);
/// [`identify`](super::identify) checks them and names the field in its error.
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
    /// ([`IdentificationReport::joint_confidence`](super::IdentificationReport::joint_confidence)).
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

/// A settings error: every range check names the field it refused.
pub(super) fn setting(key: &str, reason: impl Into<String>) -> IdentifyError {
    IdentifyError::Settings {
        key: key.into(),
        reason: reason.into(),
    }
}

/// The free entries of a matrix of flags, `None` meaning all (the shape checked, so that the
/// regression may index the flags without a bound check of its own).
pub(super) fn flags(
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
    /// Refuses a setting out of range before any data are read, naming the field.
    pub(super) fn check(&self) -> Result<(), IdentifyError> {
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
