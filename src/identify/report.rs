//! What [`identify`](super::identify) reports: the estimates, the sets, the coverage
//! statements and the warnings, with the numbers behind each choice.

use serde::Serialize;

use super::noise::rows_of;
use super::regression::MismatchFit;
use super::{
    Bound, ClusterBy, FittedParameter, IdentifySettings, Noise, OffsetModel, Outside, Prepared,
    ResidualStatistics, WFitReport, MIN_LAG_PAIRS, TEST_LEVEL,
};
use crate::display::Num;
use crate::sim::IdentificationData;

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

/// Everything [`identify`](super::identify) found, with the numbers behind each choice.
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

/// The fraction of the `rows` transitions that `count` makes.
fn fraction(count: usize, rows: usize) -> f64 {
    count as f64 / rows as f64
}

/// Assembles the report of a finished identification; the warnings are collected here so
/// that the report and its warnings see the same numbers.
pub(super) fn build(
    data: &IdentificationData,
    settings: &IdentifySettings,
    prep: &Prepared,
    fitres: &MismatchFit,
    bound: &Bound,
    outside: &Outside,
    noise: Noise,
) -> IdentificationReport {
    let rows = prep.regressors.r.nrows();
    let warnings = warnings(settings, prep, fitres, &noise, bound, outside);
    let offsets = fitres
        .offsets
        .iter()
        .map(|(run, est, half)| OffsetEstimate {
            run: *run,
            estimate: est.iter().copied().collect(),
            half_width: half.iter().copied().collect(),
        })
        .collect();
    let coverage = coverage(settings, fitres, &prep.free.p);
    let (region, d) = (&bound.region, &bound.d);
    IdentificationReport {
        transitions: rows,
        experiments: data.states.len(),
        realizations: prep.realizations,
        independent_transitions: prep.independent_rows,
        cluster_by: prep.cluster_by,
        clusters: prep.regressors.clusters,
        intervals_in_d: coverage.intervals_in_d,
        joint_confidence: coverage.joint_confidence,
        new_run: coverage.new_run,
        skipped: settings.skip,
        settings: settings.clone(),
        parameters: fitres.parameters.clone(),
        delta_a: rows_of(&fitres.delta_a),
        delta_a_radius: rows_of(&fitres.delta_a_radius),
        delta_b: rows_of(&fitres.delta_b),
        delta_b_radius: rows_of(&fitres.delta_b_radius),
        offsets,
        persistent_lower: bound.mismatch.persistent.lower().iter().copied().collect(),
        persistent_upper: bound.mismatch.persistent.upper().iter().copied().collect(),
        dof: fitres.dof.clone(),
        interval_dof: fitres.interval_dof.clone(),
        conditioning: fitres.conditioning.clone(),
        state_lower: region.states.lower().iter().copied().collect(),
        state_upper: region.states.upper().iter().copied().collect(),
        input_lower: region.inputs.lower().iter().copied().collect(),
        input_upper: region.inputs.upper().iter().copied().collect(),
        region_source: bound.region_source.into(),
        d_lower: d.lower().iter().copied().collect(),
        d_upper: d.upper().iter().copied().collect(),
        residuals: noise.stats,
        w: noise.wrep,
        outside_region: fraction(outside.region, rows),
        implied_d_outside: fraction(outside.d, rows),
        residual_outside: fraction(outside.r, rows),
        warnings,
    }
}

/// The Bonferroni statements of the report.
struct Coverage {
    /// See [`IdentificationReport::intervals_in_d`].
    intervals_in_d: usize,
    /// See [`IdentificationReport::joint_confidence`].
    joint_confidence: f64,
    /// See [`IdentificationReport::new_run`].
    new_run: Option<NewRunCoverage>,
}

/// The Bonferroni count: every interval enters D (the slopes' radii, the offsets' hull).
fn coverage(settings: &IdentifySettings, fitres: &MismatchFit, free_p: &[bool]) -> Coverage {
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
    Coverage {
        intervals_in_d,
        joint_confidence,
        new_run,
    }
}

/// What a user should look at, in the order the report has always listed it: per state row,
/// then the data against the sets, W's fit, the whiteness test, and the settings' caveats.
fn warnings(
    settings: &IdentifySettings,
    prep: &Prepared,
    fitres: &MismatchFit,
    noise: &Noise,
    bound: &Bound,
    outside: &Outside,
) -> Vec<String> {
    let rows = prep.regressors.r.nrows();
    let mut warnings = row_warnings(&noise.stats, &fitres.conditioning);
    if bound.region_source == "given" && outside.region > 0 {
        warnings.push(format!(
            "{:.2} % of the transitions lie outside the declared operating region; D bounds d over the region only",
            100.0 * fraction(outside.region, rows)
        ));
    }
    if outside.d > 0 {
        warnings.push(format!(
            "the fitted d lies outside D at {:.2} % of the transitions (outside the region)",
            100.0 * fraction(outside.d, rows)
        ));
    }
    w_warnings(&noise.wrep, &mut warnings);
    lag_warnings(noise.lags, &noise.stats, &mut warnings);
    if !noise.wrep.noise_free.is_empty() {
        warnings.push(format!(
            "x{:?} show no noise (residuals at rounding level): W has no extent there",
            noise
                .wrep
                .noise_free
                .iter()
                .map(|i| i + 1)
                .collect::<Vec<_>>()
        ));
    }
    if !fitres.empty_runs.is_empty() {
        warnings.push(format!(
            "experiments {:?} have no transitions after skipping {}: they have no offset estimate, and p's range is the hull of the others'",
            fitres.empty_runs, settings.skip
        ));
    }
    warnings.extend(prep.cluster_warnings.iter().cloned());
    if settings.ridge > 0.0 {
        warnings.push(format!(
            "a ridge ({}) biases the estimates toward 0 and the intervals are centred on the biased \
                estimates: D need not contain the true d; check the fraction of residuals outside D \
                + W, or fix entries instead",
            Num(settings.ridge)
        ));
    }
    warnings
}

/// Per state row: a mean no offset explains, correlated residuals, poor conditioning.
fn row_warnings(stats: &ResidualStatistics, conditioning: &[f64]) -> Vec<String> {
    let mut warnings = Vec::new();
    for (i, &ratio) in conditioning.iter().enumerate() {
        if stats.mean_significant[i] {
            warnings.push(format!(
                "the residuals of x{} have mean {:.3e}, {:.1} standard errors from 0, and no offset \
                    is fitted on that row: the mismatch has a constant part (fit offsets); W is \
                    centred, which moves that part out of both D and W",
                i + 1,
                stats.mean[i],
                stats.mean[i].abs() / stats.mean_std_error[i]
            ));
        }
        let wt = &stats.whiteness[i];
        if !wt.white {
            warnings.push(format!(
                "the residuals of x{} are correlated (Ljung-Box Q = {:.1} > {:.1}, the χ² quantile \
                    at {} for {} lags): the mismatch is not of the fitted form (an entry fixed that \
                    is not 0, a nonlinearity, a slowly varying disturbance), or w is not \
                    independent over time",
                i + 1,
                wt.ljung_box,
                wt.critical,
                TEST_LEVEL,
                wt.autocorrelation.len()
            ));
        }
        if ratio < 1e-6 {
            warnings.push(format!(
                "the regression of x{}⁺ is poorly conditioned (eigenvalue ratio {:.1e}): its intervals are wide; excite more",
                i + 1,
                ratio
            ));
        }
    }
    warnings
}

/// W's distribution against the residuals: the marginals' fit and the second moment.
fn w_warnings(wrep: &WFitReport, warnings: &mut Vec<String>) {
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
            "the {} distribution's E[ww'] differs from the residuals' variance by up to {:.1} % on \
                the diagonal (the support's extent, set by the largest residuals, decides a \
                uniform's variance): compare the other distributions (--distribution)",
            wrep.distribution,
            100.0 * wrep.second_moment_error
        ));
    }
}

/// The components the whiteness test could not check.
fn lag_warnings(lags: usize, stats: &ResidualStatistics, warnings: &mut Vec<String>) {
    if lags == 0 {
        warnings.push(format!(
            "the experiments hold too few consecutive transitions for a whiteness test (fewer than {} pairs at lag 1)",
            MIN_LAG_PAIRS
        ));
    }
    let untested: Vec<usize> = (0..stats.whiteness.len())
        .filter(|&i| lags > 0 && stats.whiteness[i].autocorrelation.is_empty())
        .map(|i| i + 1)
        .collect();
    if !untested.is_empty() {
        warnings.push(format!(
            "the residuals of x{untested:?} are not tested for whiteness: per-run offsets leave \
                experiments of two transitions no information on correlation over time (their two \
                residuals are e and -e), and the longer experiments hold fewer than {} pairs at lag \
                1; record longer experiments",
            MIN_LAG_PAIRS
        ));
    }
}
