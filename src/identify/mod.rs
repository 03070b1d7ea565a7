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
mod report;
mod settings;
pub mod stats;

pub use fragment::{fragment_toml, merge_fragment, FragmentSource};
pub use noise::{
    ResidualStatistics, WFitReport, WhitenessTest, MIN_LAG_PAIRS, NOISE_FLOOR, TEST_LEVEL,
};
pub use regression::{FittedParameter, VARIATION_FLOOR};
pub use report::{IdentificationReport, NewRunCoverage, OffsetEstimate};
pub use settings::{
    ClusterBy, DistributionChoice, IdentifySettings, OffsetModel, SupportShape, MAX_CONFIDENCE,
};

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use crate::sets::{BoxSet, SetError};
use crate::sim::IdentificationData;
use crate::uncertainty::{
    MismatchBound, StochasticDisturbance, StochasticKind, TighteningSource, UncertaintyError,
};
use noise::{fit_w, residual_statistics, NoiseSpec};
use regression::{fit, MismatchFit, OffsetGroup, RegressionSpec, Regressors};
use settings::{flags, setting};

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
    #[error("the regression of x{}⁺ is rank-deficient (smallest/largest eigenvalue of the scaled \
        normal matrix {ratio:.1e}): in the data {direction} (regressors scaled to unit RMS), so the \
        excitation does not separate them; excite more (another signal, a larger amplitude or a \
        longer hold) or fix entries (free_delta_a, free_delta_b; --fix). A ridge makes the fit \
        possible but biases it, and the intervals then need not cover the truth", row + 1)]
    RankDeficient {
        /// The state row (0-based).
        row: usize,
        /// The combination of the (unit-RMS scaled) regressors that is nearly constant.
        direction: String,
        /// The eigenvalue ratio.
        ratio: f64,
    },
    /// A regressor does not vary in the data, so its parameter cannot be fitted.
    #[error("the regression of x{}⁺ cannot fit {parameter}: {regressor} does not vary{within} in the \
        data{}; excite {regressor} or fix {parameter} at 0 (free_delta_a, free_delta_b; \
        --fix)", row + 1, if *absorbed { ", so the offset absorbs it" } else { "" })]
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
    #[error("no Gaussian truncated to ±{half_width:e} has the variance {variance:e} of the residuals \
        of x{} (they are at least as flat as a uniform); choose the uniform or the empirical \
        distribution", component + 1)]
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

/// The free entries of ΔA, ΔB and p, checked against the model's shape.
struct FreeFlags {
    /// n rows of n flags.
    a: Vec<Vec<bool>>,
    /// n rows of m flags.
    b: Vec<Vec<bool>>,
    /// n flags.
    p: Vec<bool>,
}

/// The transitions of the data stacked as the regression's rows.
struct Transitions {
    /// N × (n + m): x_k and u_k.
    xu: DMatrix<f64>,
    /// N × n: r_k = x_{k+1} − A x_k − B u_k.
    r: DMatrix<f64>,
    /// The experiment of each row.
    run: Vec<usize>,
    /// The step of each row within its experiment.
    step_of_row: Vec<usize>,
    /// Per state, the largest magnitude of the terms that make a residual: the noise floor's
    /// reference, since a residual's rounding error is a few ulps of it.
    rounding_scale: Vec<f64>,
}

/// The clustering of the standard errors that the data allow, which may differ from the
/// setting (a single realization, a single draw).
struct Clustering {
    /// The clustering used.
    by: ClusterBy,
    /// The cluster of each row, or `None` for independent rows.
    cluster: Option<Vec<usize>>,
    /// The number of clusters (the rows when independent).
    clusters: usize,
    /// Why the clustering differs from the setting, or why its intervals are doubtful.
    warnings: Vec<String>,
}

/// The regression's rows and what the later steps need to know about them.
struct Prepared {
    /// The free entries.
    free: FreeFlags,
    /// The rows, clustered.
    regressors: Regressors,
    /// See [`Transitions::rounding_scale`].
    rounding_scale: Vec<f64>,
    /// The distinct realizations of w among the experiments with transitions.
    realizations: usize,
    /// Whether a row belongs to the first experiment of its realization (a distinct draw of w).
    independent_row: Vec<bool>,
    /// The number of such rows.
    independent_rows: usize,
    /// The clustering used for the standard errors.
    cluster_by: ClusterBy,
    /// See [`Clustering::warnings`].
    cluster_warnings: Vec<String>,
}

/// What the report says about the residuals left after the mismatch fit.
struct Noise {
    /// The whiteness test's lags (0: untested).
    lags: usize,
    /// The residuals' statistics.
    stats: ResidualStatistics,
    /// The W fit.
    wrep: WFitReport,
}

/// The identified w, in the two forms [`Identification`] returns.
struct FittedW {
    /// The w the fragment declares ([`Identification::w`]).
    w: StochasticDisturbance,
    /// The fitted distribution ([`Identification::fitted_w`]).
    fitted_w: StochasticDisturbance,
}

/// The mismatch bound over the operating region and its box D.
struct Bound {
    /// The fitted mismatch with its intervals and the region.
    mismatch: MismatchBound,
    /// D.
    d: BoxSet,
    /// The region used.
    region: OperatingRegion,
    /// `given` or `data`.
    region_source: &'static str,
}

/// Counts of the transitions that the sets do not cover: the report's checks of the fit.
struct Outside {
    /// (x_k, u_k) outside the region.
    region: usize,
    /// d̂_k outside D.
    d: usize,
    /// r_k outside D ⊕ box(W).
    r: usize,
}

/// Checks the settings and the shapes of the model, the flags and the region before any data
/// are read, so that the first error names the first thing wrong.
fn check_inputs(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    data: &IdentificationData,
    settings: &IdentifySettings,
    region: Option<&OperatingRegion>,
) -> Result<FreeFlags, IdentifyError> {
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
    Ok(FreeFlags {
        a: free_a,
        b: free_b,
        p: free_p,
    })
}

/// The number of regression rows, after checking every experiment's shape and the realization
/// indices (so that no value is read from a malformed experiment).
fn count_rows(
    data: &IdentificationData,
    n: usize,
    m: usize,
    skip: usize,
) -> Result<usize, IdentifyError> {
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
        rows += us.ncols().saturating_sub(skip);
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
    Ok(rows)
}

/// The realization of experiment `e`: without indices each experiment is its own.
fn realization_of(data: &IdentificationData, e: usize) -> usize {
    if data.realization.is_empty() {
        e
    } else {
        data.realization[e]
    }
}

/// Stacks the `rows` transitions after `skip` of each experiment, refusing values that are
/// not finite and residuals that overflow (with the experiment and step, to find them).
fn stack_transitions(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    data: &IdentificationData,
    skip: usize,
    rows: usize,
) -> Result<Transitions, IdentifyError> {
    let (n, m) = (a.nrows(), b.ncols());
    let mut xu = DMatrix::zeros(rows, n + m);
    let mut r = DMatrix::zeros(rows, n);
    let mut run = Vec::with_capacity(rows);
    let mut step_of_row = Vec::with_capacity(rows);
    let mut row = 0;
    let mut pred = DVector::zeros(n);
    let mut rounding_scale = vec![0.0_f64; n];
    for (e, (xs, us)) in data.states.iter().zip(&data.inputs).enumerate() {
        for k in skip..us.ncols() {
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
    Ok(Transitions {
        xu,
        r,
        run,
        step_of_row,
        rounding_scale,
    })
}

/// Squares of the values must stay representable (variances, sums of squares): units that
/// put a variable beyond 1e±150 are refused rather than fitted with lost digits.
fn check_magnitudes(xu: &DMatrix<f64>, n: usize) -> Result<(), IdentifyError> {
    for c in 0..xu.ncols() {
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
    Ok(())
}

/// The realizations among the experiments with transitions, and which rows belong to one
/// experiment per realization (the first): its rows are the distinct draws of w.
fn independent_rows(data: &IdentificationData, run: &[usize]) -> (usize, Vec<bool>) {
    let mut first_of: std::collections::BTreeMap<usize, usize> = Default::default();
    for &e in run {
        first_of.entry(realization_of(data, e)).or_insert(e);
    }
    let realizations = first_of.len();
    let independent_row: Vec<bool> = run
        .iter()
        .map(|&e| first_of.get(&realization_of(data, e)) == Some(&e))
        .collect();
    (realizations, independent_row)
}

/// Dense indices 0.. of the keys in order of first appearance, and their number: the
/// regression wants each cluster index in range and every cluster nonempty.
fn dense_ids(keys: &[(usize, usize)]) -> (Vec<usize>, usize) {
    let mut index: std::collections::HashMap<(usize, usize), usize> = Default::default();
    let ids = keys
        .iter()
        .map(|key| {
            let next = index.len();
            *index.entry(*key).or_insert(next)
        })
        .collect();
    (ids, index.len())
}

/// The clustering for the standard errors: the setting where the data allow it, else the
/// next valid one, with a warning for each fallback and for intervals the clustering makes
/// doubtful.
fn clustering(
    data: &IdentificationData,
    setting: ClusterBy,
    run: &[usize],
    step_of_row: &[usize],
    realizations: usize,
) -> Clustering {
    let rows = run.len();
    let mut cluster_warnings = Vec::new();
    let draw_keys: Vec<(usize, usize)> = run
        .iter()
        .zip(step_of_row)
        .map(|(&e, &k)| (realization_of(data, e), k))
        .collect();
    let (mut cluster_by, mut cluster, mut clusters) = match setting {
        ClusterBy::Independent => (ClusterBy::Independent, None, rows),
        ClusterBy::Realization if realizations >= 2 => {
            let keys: Vec<(usize, usize)> =
                run.iter().map(|&e| (realization_of(data, e), 0)).collect();
            let (ids, g) = dense_ids(&keys);
            (ClusterBy::Realization, Some(ids), g)
        }
        by => {
            if by == ClusterBy::Realization {
                cluster_warnings.push(
                    "the data hold a single realization of w, too few clusters for cluster-robust \
                        standard errors: the rows that share one draw of w (realization, step) are \
                        clustered instead, which assumes w independent over time (the whiteness \
                        test checks it)"
                        .to_string(),
                );
            }
            let (ids, g) = dense_ids(&draw_keys);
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
            "only {clusters} realizations: the cluster-robust intervals use t with {} degrees of \
                freedom and are wide; if w is independent over time (the whiteness test), \
                --clusters draw (clusters = draws of w) narrows them validly",
            clusters - 1
        ));
    }
    if cluster_by == ClusterBy::Independent && realizations < run_count(run) {
        cluster_warnings.push(format!(
            "the rows are taken as independent (clusters = independent), but {} experiments share \
                {realizations} realizations of w: their errors are the same, and the intervals are \
                too narrow; cluster by realization",
            run_count(run)
        ));
    }
    Clustering {
        by: cluster_by,
        cluster,
        clusters,
        warnings: cluster_warnings,
    }
}

/// Checks the inputs and builds the clustered regression rows.
fn prepare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    data: &IdentificationData,
    settings: &IdentifySettings,
    region: Option<&OperatingRegion>,
) -> Result<Prepared, IdentifyError> {
    let free = check_inputs(a, b, data, settings, region)?;
    let (n, m) = (a.nrows(), b.ncols());
    let rows = count_rows(data, n, m, settings.skip)?;
    let t = stack_transitions(a, b, data, settings.skip, rows)?;
    check_magnitudes(&t.xu, n)?;
    if rows == 0 {
        return Err(IdentifyError::Data {
            reason: format!(
                "no transitions left after skipping {} per experiment",
                settings.skip
            ),
        });
    }
    let (realizations, independent_row) = independent_rows(data, &t.run);
    let independent_rows = independent_row.iter().filter(|b| **b).count();
    let c = clustering(
        data,
        settings.clusters,
        &t.run,
        &t.step_of_row,
        realizations,
    );
    let regressors = Regressors {
        xu: t.xu,
        r: t.r,
        run: t.run,
        runs: data.states.len(),
        cluster: c.cluster,
        clusters: c.clusters,
    };
    Ok(Prepared {
        free,
        regressors,
        rounding_scale: t.rounding_scale,
        realizations,
        independent_row,
        independent_rows,
        cluster_by: c.by,
        cluster_warnings: c.warnings,
    })
}

/// The whiteness test's lags: at least MIN_LAG_PAIRS pairs within an experiment at the
/// largest lag (of the experiments the test uses, one per realization). A setting that
/// leaves fewer is refused; without one, the most up to min(20, N/10) that leave enough.
fn whiteness_lags(settings: &IdentifySettings, prep: &Prepared) -> Result<usize, IdentifyError> {
    let rows = prep.regressors.r.nrows();
    let independent_run: Vec<usize> = prep
        .regressors
        .run
        .iter()
        .zip(&prep.independent_row)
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
    Ok(lags)
}

/// The residuals' statistics and W, fitted and as the fragment declares it.
fn fit_noise(
    settings: &IdentifySettings,
    prep: &Prepared,
    fitres: &MismatchFit,
) -> Result<(Noise, FittedW), IdentifyError> {
    let n = prep.free.p.len();
    let free_p = &prep.free.p;
    let fitted_away: Vec<bool> = (0..n)
        .map(|i| free_p[i] && settings.offsets != OffsetModel::None)
        .collect();
    let lags = whiteness_lags(settings, prep)?;
    let per_run: Vec<bool> = (0..n)
        .map(|i| free_p[i] && settings.offsets == OffsetModel::PerRun)
        .collect();
    let stats = residual_statistics(
        &fitres.residuals,
        &prep.regressors.run,
        lags,
        fitted_away,
        &per_run,
        &prep.independent_row,
    );

    let (w, wrep) = fit_w(
        &fitres.residuals,
        &stats,
        &NoiseSpec {
            support: settings.support,
            margin: settings.support_margin,
            beta: settings.support_beta,
            distribution: settings.distribution,
            samples: prep.independent_rows,
        },
        &prep.rounding_scale,
    )?;
    // W is a scenario bound, not a sure support: P[w ∉ W] ≤ ε_W (with confidence 1 − β).
    let fitted_w = w.with_outside_probability(Some(wrep.violation_level));
    let w = declared_w(settings.tightening, &fitted_w, fitres, prep, &stats, &wrep)?;
    Ok((Noise { lags, stats, wrep }, FittedW { w, fitted_w }))
}

/// The w the fragment declares: the fitted distribution, or with blocks the residuals as
/// fit_w centred them (noise-free components at 0), in order, of one experiment per
/// realization: the blocks take every sample as an independent draw, and the experiments of
/// one realization saw the same w.
fn declared_w(
    tightening: TighteningSource,
    fitted_w: &StochasticDisturbance,
    fitres: &MismatchFit,
    prep: &Prepared,
    stats: &ResidualStatistics,
    wrep: &WFitReport,
) -> Result<StochasticDisturbance, IdentifyError> {
    let n = prep.free.p.len();
    let independent_row = &prep.independent_row;
    let w = match tightening {
        TighteningSource::Distribution => fitted_w.clone(),
        TighteningSource::Blocks => {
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
    Ok(w)
}

/// p's range: the hull of the groups' intervals, with 0 when the offset may be absent.
fn persistent_range(
    offsets: &[OffsetGroup],
    n: usize,
    includes_zero: bool,
) -> Result<BoxSet, IdentifyError> {
    let (mut plo, mut phi) = (DVector::zeros(n), DVector::zeros(n));
    for (g, (_, est, half)) in offsets.iter().enumerate() {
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
    if includes_zero {
        for i in 0..n {
            plo[i] = plo[i].min(0.0);
            phi[i] = phi[i].max(0.0);
        }
    }
    BoxSet::new(plo, phi).map_err(IdentifyError::Set)
}

/// The operating region: the given one, or the bounding box of the used transitions.
fn operating_region(
    region: Option<&OperatingRegion>,
    xu: &DMatrix<f64>,
    n: usize,
    m: usize,
) -> Result<(OperatingRegion, &'static str), IdentifyError> {
    Ok(match region {
        Some(r) => (r.clone(), "given"),
        None => {
            let col_box = |c0: usize, c1: usize| {
                let lo = DVector::from_iterator(c1 - c0, (c0..c1).map(|c| xu.column(c).min()));
                let hi = DVector::from_iterator(c1 - c0, (c0..c1).map(|c| xu.column(c).max()));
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
    })
}

/// The fitted mismatch over the operating region, and D, its box.
fn bound_mismatch(
    settings: &IdentifySettings,
    fitres: &MismatchFit,
    region: Option<&OperatingRegion>,
    xu: &DMatrix<f64>,
    n: usize,
    m: usize,
) -> Result<Bound, IdentifyError> {
    let persistent = persistent_range(&fitres.offsets, n, settings.offset_includes_zero)?;
    let (region, region_source) = operating_region(region, xu, n, m)?;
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
    Ok(Bound {
        mismatch,
        d,
        region,
        region_source,
    })
}

/// The slack of the membership checks below: a value on a bound up to rounding is inside.
fn tol(lo: f64, hi: f64) -> f64 {
    1e-9 * (1.0 + lo.abs().max(hi.abs()))
}

/// Whether `v` lies in `bx` up to [`tol`].
fn inside(bx: &BoxSet, v: &DVector<f64>) -> bool {
    v.iter().enumerate().all(|(i, &t)| {
        let (lo, hi) = (bx.lower()[i], bx.upper()[i]);
        t >= lo - tol(lo, hi) && t <= hi + tol(lo, hi)
    })
}

/// Where the data sit relative to the region and the sets.
fn count_outside(
    regressors: &Regressors,
    fitres: &MismatchFit,
    bound: &Bound,
    wbox: &BoxSet,
) -> Outside {
    let (rows, n) = (regressors.r.nrows(), regressors.r.ncols());
    let m = regressors.xu.ncols() - n;
    let (region, d) = (&bound.region, &bound.d);
    let (mut out_region, mut out_d, mut out_r) = (0usize, 0usize, 0usize);
    let mut dk = DVector::zeros(n);
    for k in 0..rows {
        let x = regressors.xu.row(k).columns(0, n).transpose();
        let u = regressors.xu.row(k).columns(n, m).transpose();
        if !inside(&region.states, &x) || !inside(&region.inputs, &u) {
            out_region += 1;
        }
        dk.gemv(1.0, &fitres.delta_a, &x, 0.0);
        dk.gemv(1.0, &fitres.delta_b, &u, 1.0);
        if !fitres.offsets.is_empty() {
            dk += &fitres.offsets[fitres.group_of_row[k]].1;
        }
        if !inside(d, &dk) {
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
    Outside {
        region: out_region,
        d: out_d,
        r: out_r,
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
    let prep = prepare(a, b, data, settings, region)?;
    let (n, m) = (a.nrows(), b.ncols());
    let spec = RegressionSpec {
        free_a: &prep.free.a,
        free_b: &prep.free.b,
        free_offsets: &prep.free.p,
        offsets: settings.offsets,
        ridge: settings.ridge,
        confidence: settings.confidence,
        rank_tolerance: settings.rank_tolerance,
    };
    let fitres = fit(&prep.regressors, &spec)?;
    let (residuals, fitted) = fit_noise(settings, &prep, &fitres)?;
    let bound = bound_mismatch(settings, &fitres, region, &prep.regressors.xu, n, m)?;
    let wbox = fitted.w.set().bounding_box().map_err(IdentifyError::Set)?;
    let outside = count_outside(&prep.regressors, &fitres, &bound, &wbox);
    let report = report::build(data, settings, &prep, &fitres, &bound, &outside, residuals);
    Ok(Identification {
        mismatch: bound.mismatch,
        d: bound.d,
        w: fitted.w,
        fitted_w: fitted.fitted_w,
        report,
        residuals: fitres.residuals,
    })
}

#[cfg(test)]
#[path = "mod_tests.rs"]
mod tests;
