//! What is left after the mismatch fit: the residuals' mean, covariance
//! and whiteness, and W's support and distribution.

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use super::stats::{chi_square_quantile, normal_cdf, normal_quantile, scenario_violation_level};
use super::{DistributionChoice, IdentifyError, SupportShape};
use crate::sets::{BoxSet, HPolytope};
use crate::uncertainty::{
    truncated_normal_second_moment, DisturbanceSet, StochasticDisturbance, StochasticKind,
};

/// The whiteness test of one residual component: Ljung–Box over lags 1..L with the
/// autocorrelations taken within experiments only, each lag normalised by its own number of
/// pairs (so several short experiments are tested as fairly as one long one).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WhitenessTest {
    /// The autocorrelations ρ_1..ρ_L less their expectation for white residuals demeaned as
    /// the fit demeaned them (empty when the data hold too few consecutive transitions for a
    /// test).
    pub autocorrelation: Vec<f64>,
    /// The pairs (e_k, e_{k+l}) within an experiment behind each ρ_l.
    pub pairs: Vec<usize>,
    /// The two-sided band ±z/√(pairs at lag L) at the test's level: a white sequence has about
    /// 1 % of its ρ_l outside it.
    pub band: f64,
    /// The statistic Q = (N+2)/N Σ_l n_l ρ_l² (for one experiment, exactly Ljung–Box's
    /// N(N+2) Σ ρ̂_l² / (N − l)).
    pub ljung_box: f64,
    /// The χ²(L) quantile at the test's level.
    pub critical: f64,
    /// Q ≤ critical: no evidence against whiteness at the level (true when untested).
    pub white: bool,
}

/// The fewest pairs at the largest lag of the whiteness test.
pub const MIN_LAG_PAIRS: usize = 10;

/// The number of consecutive rows of each experiment (`run` in the data's order).
pub(crate) fn experiment_lengths(run: &[usize]) -> Vec<usize> {
    let mut lengths: Vec<usize> = Vec::new();
    for (k, &r) in run.iter().enumerate() {
        if k == 0 || run[k - 1] != r {
            lengths.push(0);
        }
        if let Some(t) = lengths.last_mut() {
            *t += 1;
        }
    }
    lengths
}

/// The pairs within an experiment at each lag 1..=lags; `lengths` are the experiments' numbers
/// of transitions.
pub(crate) fn lag_pairs(lengths: &[usize], lags: usize) -> Vec<usize> {
    (1..=lags)
        .map(|l| lengths.iter().map(|&t| t.saturating_sub(l)).sum())
        .collect()
}

/// The level of the whiteness and zero-mean tests.
pub const TEST_LEVEL: f64 = 0.99;

/// Statistics of the residuals e_k = r_k − d̂_k.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResidualStatistics {
    /// Sample mean per component (of one experiment per realization, the independent draws).
    pub mean: Vec<f64>,
    /// Its standard error (sample sd / √N, N the independent draws).
    pub mean_std_error: Vec<f64>,
    /// Whether the mean is zero by construction (an offset was fitted on that row).
    pub mean_fitted_away: Vec<bool>,
    /// Whether |mean| exceeds the two-sided 99 % normal quantile times its standard error.
    pub mean_significant: Vec<bool>,
    /// The sample covariance (1/(N − 1), centred).
    pub covariance: Vec<Vec<f64>>,
    /// The whiteness test per component.
    pub whiteness: Vec<WhitenessTest>,
}

/// Computes the statistics; `run` is the experiment of each row (rows in step order within
/// an experiment, without gaps); `per_run[i]`: component i's residuals were demeaned per
/// experiment (per-run offsets fitted on its row); `independent[k]`: row k belongs to the
/// experiments whose residuals are independent draws (one per realization of w). Every
/// statistic is that of these rows only: the other experiments of a realization repeat its w
/// (copies would shrink the mean's standard error and inflate the whiteness statistic Q by
/// the number of copies).
pub(crate) fn residual_statistics(
    e: &DMatrix<f64>,
    run: &[usize],
    lags: usize,
    fitted_away: Vec<bool>,
    per_run: &[bool],
    independent: &[bool],
) -> ResidualStatistics {
    let (rows, n) = (e.nrows(), e.ncols());
    let kept: Vec<usize> = (0..rows).filter(|&k| independent[k]).collect();
    let sub = DMatrix::from_fn(kept.len(), n, |k, i| e[(kept[k], i)]);
    let sub_run: Vec<usize> = kept.iter().map(|&k| run[k]).collect();
    let nf = kept.len().max(1) as f64;
    let mean: Vec<f64> = (0..n).map(|i| sub.column(i).sum() / nf).collect();
    let mut cov = DMatrix::zeros(n, n);
    for k in 0..sub.nrows() {
        for a in 0..n {
            for b in 0..n {
                cov[(a, b)] += (sub[(k, a)] - mean[a]) * (sub[(k, b)] - mean[b]);
            }
        }
    }
    cov /= (sub.nrows().max(2) - 1) as f64;
    let z = normal_quantile(0.5 * (1.0 + TEST_LEVEL));
    let se: Vec<f64> = (0..n).map(|i| (cov[(i, i)] / nf).sqrt()).collect();
    let significant = (0..n)
        .map(|i| !fitted_away[i] && mean[i].abs() > z * se[i])
        .collect();
    ResidualStatistics {
        mean,
        mean_std_error: se,
        mean_fitted_away: fitted_away,
        mean_significant: significant,
        covariance: rows_of(&cov),
        whiteness: whiteness_tests(&sub, &sub_run, lags, per_run),
    }
}

/// The whiteness test of every component of `e` (rows of the experiments `run`, each
/// contiguous and in step order), about the rows' own mean.
///
/// A component demeaned per experiment (`per_run`) is tested on its experiments of at least
/// three transitions only: two residuals less their mean are e and −e, their lag-1
/// correlation is −1 whatever w does, and the correction for the demeaning removes exactly
/// that — such experiments add pairs but no power (300 experiments of two transitions once
/// gave Q ≡ 0, read as "white"). Where fewer than [`MIN_LAG_PAIRS`] pairs remain
/// at lag 1 the component is not tested (empty autocorrelations), and fewer lags are used
/// where the largest has too few.
fn whiteness_tests(
    e: &DMatrix<f64>,
    run: &[usize],
    lags: usize,
    per_run: &[bool],
) -> Vec<WhitenessTest> {
    let lengths = experiment_lengths(run);
    // The length of each row's experiment.
    let mut row_length = Vec::with_capacity(run.len());
    for &t in &lengths {
        row_length.extend(std::iter::repeat_n(t, t));
    }
    (0..e.ncols())
        .map(|i| {
            if per_run[i] && lengths.iter().any(|&t| t < 3) {
                let rows: Vec<usize> = (0..e.nrows()).filter(|&k| row_length[k] >= 3).collect();
                let col: Vec<f64> = rows.iter().map(|&k| e[(k, i)]).collect();
                let sub_run: Vec<usize> = rows.iter().map(|&k| run[k]).collect();
                let sub_lengths = experiment_lengths(&sub_run);
                let mut l = lags;
                while l > 0 && lag_pairs(&sub_lengths, l)[l - 1] < MIN_LAG_PAIRS {
                    l -= 1;
                }
                whiteness_test(&col, &sub_run, l, true)
            } else {
                let col: Vec<f64> = e.column(i).iter().copied().collect();
                whiteness_test(&col, run, lags, per_run[i])
            }
        })
        .collect()
}

/// The whiteness test of one component `e` (rows of the experiments `run`), over lags 1..=lags.
fn whiteness_test(e: &[f64], run: &[usize], lags: usize, per_run: bool) -> WhitenessTest {
    let rows = e.len();
    let nf = rows.max(1) as f64;
    let mean = e.iter().sum::<f64>() / nf;
    let z = normal_quantile(0.5 * (1.0 + TEST_LEVEL));
    let lengths = experiment_lengths(run);
    let pairs = lag_pairs(&lengths, lags);
    let c0: f64 = e.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / nf;
    let mut rho = Vec::with_capacity(lags);
    let mut q = 0.0;
    for l in 1..=lags {
        let mut s = 0.0;
        for k in 0..rows.saturating_sub(l) {
            if run[k] == run[k + l] {
                s += (e[k] - mean) * (e[k + l] - mean);
            }
        }
        let nl = pairs[l - 1] as f64;
        // Residuals demeaned over groups of T rows have E[e_a e_b] = −σ²/T for a ≠ b in a
        // group: white residuals less their experiment's mean have ρ_l ≈ −1/(T−1), which
        // summed over many short experiments would read as correlation. Removed here: ρ_l
        // less its expectation under whiteness.
        let expected = if per_run {
            let within: f64 = lengths
                .iter()
                .map(|&t| t.saturating_sub(l) as f64 / t as f64)
                .sum();
            -(within / nl) / ((nf - lengths.len() as f64) / nf)
        } else {
            -1.0 / (nf - 1.0)
        };
        let r = if c0 > 0.0 && nl > 0.0 {
            s / nl / c0 - expected
        } else {
            0.0
        };
        q += nl * r * r;
        rho.push(r);
    }
    let q = (nf + 2.0) / nf * q;
    let critical = if lags > 0 {
        chi_square_quantile(TEST_LEVEL, lags)
    } else {
        0.0
    };
    let band = pairs.last().map_or(0.0, |&p| z / (p as f64).sqrt());
    WhitenessTest {
        autocorrelation: rho,
        pairs,
        band,
        ljung_box: q,
        critical,
        white: q <= critical,
    }
}

pub(crate) fn rows_of(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| m.row(i).iter().copied().collect())
        .collect()
}

/// The fitted W.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WFitReport {
    /// `box` or `polytope`.
    pub support: SupportShape,
    /// The half-widths of the box (for a polytope, of its bounding box).
    pub half_widths: Vec<f64>,
    /// The components without noise (residuals at rounding level: at most [`NOISE_FLOOR`]
    /// times the magnitude of the terms of r): W has no extent there.
    pub noise_free: Vec<usize>,
    /// The polytope's rows `H w ≤ h` (empty for a box).
    pub polytope_h: Vec<Vec<f64>>,
    /// The polytope's right-hand side.
    pub polytope_rhs: Vec<f64>,
    /// The margin the support was widened by (a fraction).
    pub margin: f64,
    /// The scenario approach: the support is a convex program in `decisions` variables fitted
    /// to `samples` residuals, so with confidence 1 − `beta` a fresh w falls outside it with
    /// probability at most `violation_level`.
    pub decisions: usize,
    /// The number of residuals that are independent draws of w: those of one experiment per
    /// realization (the support is fitted to all residuals, a superset of theirs, so the
    /// bound holds for it too).
    pub samples: usize,
    /// The confidence parameter β.
    pub beta: f64,
    /// The bound on P[w ∉ W] (holding with confidence 1 − β).
    pub violation_level: f64,
    /// The distribution chosen (`uniform`, `truncated_gaussian` or `empirical`).
    pub distribution: String,
    /// Why it was chosen.
    pub reason: String,
    /// The Gaussian's covariance before truncation (truncated Gaussian only).
    pub gaussian_covariance: Option<Vec<Vec<f64>>>,
    /// Per component, the σ whose truncation to the support has the residuals' variance
    /// (none when the residuals are flatter than any truncated Gaussian).
    pub matched_sigma: Vec<Option<f64>>,
    /// Per component, the Kolmogorov–Smirnov distance of the residuals to the uniform
    /// marginal on W (0 for a noise-free component).
    pub ks_uniform: Vec<f64>,
    /// Per component, to the truncated Gaussian marginal with the matched σ.
    pub ks_truncated_gaussian: Vec<Option<f64>>,
    /// The KS critical distance at 99 % (1.628/√N; with fitted parameters the test is
    /// conservative).
    pub ks_critical: f64,
    /// E\[ww'\] of the identified distribution.
    pub second_moment: Vec<Vec<f64>>,
    /// The largest relative difference of its diagonal from the residuals' variances.
    pub second_moment_error: f64,
}

/// The support and distribution settings of the W fit.
pub(crate) struct NoiseSpec {
    pub support: SupportShape,
    pub margin: f64,
    pub beta: f64,
    pub distribution: DistributionChoice,
    /// The independent draws of w among the residuals (one experiment per realization): the
    /// scenario count and the KS critical distance use it.
    pub samples: usize,
}

fn ks_distance(sorted: &[f64], cdf: impl Fn(f64) -> f64) -> f64 {
    let nf = sorted.len() as f64;
    sorted
        .iter()
        .enumerate()
        .map(|(k, &x)| {
            let f = cdf(x);
            (f - k as f64 / nf)
                .abs()
                .max(((k + 1) as f64 / nf - f).abs())
        })
        .fold(0.0, f64::max)
}

/// The σ with `E[x²] = var` for N(0, σ²) truncated to [−c, c], by bisection on ln σ over
/// [c/100, 1000 c] (a support of more than 100 σ is an outlier's, not a Gaussian's); `None`
/// when no σ there has the variance (at or above the uniform's c²/3, or below the narrowest).
pub(crate) fn matched_sigma(var: f64, c: f64) -> Option<f64> {
    if !(var > 0.0 && c > 0.0) {
        return None;
    }
    let (mut lo, mut hi) = ((c / 100.0).ln(), (c * 1e3).ln());
    if truncated_normal_second_moment(hi.exp(), -c, c) <= var
        || truncated_normal_second_moment(lo.exp(), -c, c) >= var
    {
        return None;
    }
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if truncated_normal_second_moment(mid.exp(), -c, c) < var {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some((0.5 * (lo + hi)).exp())
}

/// Residuals at or below this multiple of the unit roundoff times the magnitude of the terms
/// of r (|x_{k+1}| + |A||x_k| + |B||u_k|) are rounding, not noise: 1000 ε ≈ 2.2e-13.
pub const NOISE_FLOOR: f64 = 1e3 * f64::EPSILON;

/// Fits W to the (centred) residuals; `rounding_scale[i]` is the largest magnitude of the terms
/// that make r_i, against which a component's residuals are judged noise or rounding.
pub(crate) fn fit_w(
    e: &DMatrix<f64>,
    stats: &ResidualStatistics,
    spec: &NoiseSpec,
    rounding_scale: &[f64],
) -> Result<(StochasticDisturbance, WFitReport), IdentifyError> {
    let n = e.ncols();
    let widen = 1.0 + spec.margin;
    let extent = NoiseExtent::of(e, stats, rounding_scale, widen)?;
    let key = "uncertainty.stochastic";
    let (set, h_rows, h_rhs, decisions) = support_set(&extent, spec.support, widen, key)?;
    let NoiseExtent {
        noisy,
        centred,
        half_widths: c,
    } = extent;
    let variances: Vec<f64> = (0..n)
        .map(|i| {
            if noisy[i] {
                stats.covariance[i][i]
            } else {
                0.0
            }
        })
        .collect();
    let sigma: Vec<Option<f64>> = (0..n)
        .map(|i| {
            noisy[i]
                .then(|| matched_sigma(variances[i], c[i]))
                .flatten()
        })
        .collect();
    let (ks_u, ks_g) = marginal_fits(&centred, &noisy, &c, &sigma);
    let (choice, reason) = choose_distribution(spec.distribution, &noisy, &sigma, &ks_u, &ks_g);
    let law = Law {
        set: &set,
        key,
        noisy: &noisy,
        sigma: &sigma,
        variances: &variances,
        half_widths: &c,
        covariance: &stats.covariance,
    };
    let (w, gaussian_covariance, name, reason) =
        law.build(choice, spec.distribution, reason, &centred)?;
    let sm = w.second_moment();
    let second_moment_error = (0..n)
        .filter(|&i| noisy[i])
        .map(|i| (sm[(i, i)] - variances[i]).abs() / variances[i])
        .fold(0.0, f64::max);
    let report = WFitReport {
        support: spec.support,
        half_widths: c,
        noise_free: (0..n).filter(|&i| !noisy[i]).collect(),
        polytope_h: h_rows,
        polytope_rhs: h_rhs,
        margin: spec.margin,
        decisions,
        samples: spec.samples,
        beta: spec.beta,
        violation_level: scenario_violation_level(spec.samples, decisions, spec.beta),
        distribution: name.into(),
        reason,
        gaussian_covariance,
        matched_sigma: sigma,
        ks_uniform: ks_u,
        ks_truncated_gaussian: ks_g,
        ks_critical: 1.628 / (spec.samples.max(1) as f64).sqrt(),
        second_moment: rows_of(sm),
        second_moment_error,
    };
    Ok((w, report))
}

/// Which residual components carry noise, the centred residuals (zero in the noise-free
/// components) and W's half-widths per component.
struct NoiseExtent {
    /// Component i's residuals exceed rounding.
    noisy: Vec<bool>,
    /// The residuals less their mean, zero in the noise-free components.
    centred: DMatrix<f64>,
    /// The largest centred magnitude, widened by the margin (0 without noise).
    half_widths: Vec<f64>,
}

impl NoiseExtent {
    /// The extent of the residuals `e` about their mean.
    fn of(
        e: &DMatrix<f64>,
        stats: &ResidualStatistics,
        rounding_scale: &[f64],
        widen: f64,
    ) -> Result<Self, IdentifyError> {
        let (rows, n) = (e.nrows(), e.ncols());
        // Components without noise (the positions of a mechanical system whose w acts on the
        // velocities) get no extent in W, exactly as a scenario would state them.
        let raw: Vec<f64> = (0..n)
            .map(|i| {
                (0..rows)
                    .map(|k| (e[(k, i)] - stats.mean[i]).abs())
                    .fold(0.0, f64::max)
            })
            .collect();
        if let Some(i) = raw.iter().position(|v| !v.is_finite()) {
            return Err(IdentifyError::DegenerateResiduals { component: i });
        }
        let noisy: Vec<bool> = (0..n)
            .map(|i| raw[i] > NOISE_FLOOR * rounding_scale[i].max(f64::MIN_POSITIVE))
            .collect();
        if !noisy.iter().any(|b| *b) {
            return Err(IdentifyError::NoNoise);
        }
        let centred = DMatrix::from_fn(rows, n, |k, i| {
            if noisy[i] {
                e[(k, i)] - stats.mean[i]
            } else {
                0.0
            }
        });
        let half_widths = (0..n)
            .map(|i| if noisy[i] { raw[i] * widen } else { 0.0 })
            .collect();
        Ok(Self {
            noisy,
            centred,
            half_widths,
        })
    }
}

/// W's support, its polytope rows and right-hand sides (empty for a box) and the scenario
/// program's number of decision variables.
type Support = (DisturbanceSet, Vec<Vec<f64>>, Vec<f64>, usize);

/// W's support of the shape `shape` about the residuals.
fn support_set(
    extent: &NoiseExtent,
    shape: SupportShape,
    widen: f64,
    key: &str,
) -> Result<Support, IdentifyError> {
    let (c, noisy, centred) = (&extent.half_widths, &extent.noisy, &extent.centred);
    let n = c.len();
    let lower = DVector::from_iterator(n, c.iter().map(|v| -v));
    let upper = DVector::from_column_slice(c);
    let bbox = BoxSet::new(lower, upper).map_err(IdentifyError::Set)?;
    if shape == SupportShape::Box {
        return Ok((DisturbanceSet::Box(bbox), vec![], vec![], n));
    }
    // Template directions in the units of the box: the axes and the diagonals of each
    // pair of noisy components, both signs (so W is symmetric and w's mean 0 lies
    // inside); a noise-free component is held at 0 by its two axis rows.
    let mut dirs: Vec<DVector<f64>> = Vec::new();
    for i in 0..n {
        let mut d = DVector::zeros(n);
        d[i] = 1.0;
        dirs.push(d);
        if !noisy[i] {
            continue;
        }
        for j in (i + 1..n).filter(|&j| noisy[j]) {
            for sg in [1.0, -1.0] {
                let mut d = DVector::zeros(n);
                d[i] = 1.0 / c[i];
                d[j] = sg / c[j];
                dirs.push(d);
            }
        }
    }
    let pairs = dirs.len();
    let mut hm = DMatrix::zeros(2 * pairs, n);
    let mut hv = DVector::zeros(2 * pairs);
    for (t, d) in dirs.iter().enumerate() {
        let proj = centred * d;
        let reach = proj.amax();
        let diagonal = d.iter().filter(|v| **v != 0.0).count() > 1;
        // In the box's units a diagonal reaches about 1 to 2; far less means the
        // residuals lie on a hyperplane, and W would be flat.
        if diagonal && reach < 1e-6 {
            let (i, j) = {
                let nz: Vec<usize> = (0..n).filter(|&k| d[k] != 0.0).collect();
                (nz[0], nz[1])
            };
            return Err(IdentifyError::FlatResiduals {
                first: i,
                second: j,
            });
        }
        let norm = d.norm();
        hm.set_row(2 * t, &(d.transpose() / norm));
        hm.set_row(2 * t + 1, &(-d.transpose() / norm));
        hv[2 * t] = reach / norm * widen;
        hv[2 * t + 1] = reach / norm * widen;
    }
    let p = HPolytope::new(hm.clone(), hv.clone()).map_err(IdentifyError::Set)?;
    let set = DisturbanceSet::polytope(p, key).map_err(IdentifyError::Uncertainty)?;
    Ok((set, rows_of(&hm), hv.iter().copied().collect(), pairs))
}

/// The Kolmogorov–Smirnov distances of each noisy component's residuals from the uniform on
/// W's bounds and from the truncated Gaussian of standard deviation `sigma` (0 and `None` for
/// the noise-free components).
fn marginal_fits(
    centred: &DMatrix<f64>,
    noisy: &[bool],
    c: &[f64],
    sigma: &[Option<f64>],
) -> (Vec<f64>, Vec<Option<f64>>) {
    let n = noisy.len();
    let mut ks_u = Vec::with_capacity(n);
    let mut ks_g = Vec::with_capacity(n);
    for i in 0..n {
        if !noisy[i] {
            ks_u.push(0.0);
            ks_g.push(None);
            continue;
        }
        let mut v: Vec<f64> = centred.column(i).iter().copied().collect();
        v.sort_by(f64::total_cmp);
        let ci = c[i];
        // The uniform exactly as written: on W's bounds.
        ks_u.push(ks_distance(&v, |x| ((x + ci) / (2.0 * ci)).clamp(0.0, 1.0)));
        ks_g.push(sigma[i].map(|s| {
            let (a, b) = (normal_cdf(-ci / s), normal_cdf(ci / s));
            ks_distance(&v, |x| ((normal_cdf(x / s) - a) / (b - a)).clamp(0.0, 1.0))
        }));
    }
    (ks_u, ks_g)
}

/// The distribution the settings ask for, `auto` resolved by the marginals' fits, and why.
fn choose_distribution(
    asked: DistributionChoice,
    noisy: &[bool],
    sigma: &[Option<f64>],
    ks_u: &[f64],
    ks_g: &[Option<f64>],
) -> (DistributionChoice, String) {
    let noisy_count = noisy.iter().filter(|b| **b).count() as f64;
    let mean_u = ks_u.iter().sum::<f64>() / noisy_count;
    let gauss_ok =
        (0..noisy.len()).all(|i| !noisy[i] || sigma[i].is_some()) && noisy.iter().all(|b| *b);
    let mean_g = ks_g.iter().map(|v| v.unwrap_or(0.0)).sum::<f64>() / noisy_count;
    match asked {
        DistributionChoice::Auto if gauss_ok && mean_g < mean_u => (
            DistributionChoice::TruncatedGaussian,
            format!("auto: the truncated Gaussian's marginals fit better (mean KS distance {mean_g:.4} against {mean_u:.4} for the uniform on W)"),
        ),
        DistributionChoice::Auto if gauss_ok => (
            DistributionChoice::Uniform,
            format!("auto: the uniform marginals fit better (mean KS distance {mean_u:.4} against {mean_g:.4} for the truncated Gaussian)"),
        ),
        DistributionChoice::Auto if noisy.iter().all(|b| *b) => (
            DistributionChoice::Uniform,
            "auto: in some component no truncated Gaussian on W has the residuals' variance (they are at least as flat as a uniform, or W is set by an outlier beyond 100 sd)".into(),
        ),
        DistributionChoice::Auto => (
            DistributionChoice::Uniform,
            "auto: some components have no noise, which a truncated Gaussian cannot represent".into(),
        ),
        other => (other, "chosen by the settings".into()),
    }
}

/// A fitted law: w, the Gaussian's covariance before truncation, the law's name and why.
type FittedLaw = (
    StochasticDisturbance,
    Option<Vec<Vec<f64>>>,
    &'static str,
    String,
);

/// What the laws on W are built from.
struct Law<'a> {
    /// W's support.
    set: &'a DisturbanceSet,
    /// The scenario key the laws' errors name.
    key: &'a str,
    /// Component i carries noise.
    noisy: &'a [bool],
    /// The matched standard deviations of the truncated Gaussian's marginals.
    sigma: &'a [Option<f64>],
    /// The residuals' variances (0 without noise).
    variances: &'a [f64],
    /// W's half-widths.
    half_widths: &'a [f64],
    /// The residuals' covariance.
    covariance: &'a [Vec<f64>],
}

impl Law<'_> {
    /// The law `choice` names (a truncated Gaussian that `auto` chose but cannot be built is
    /// replaced by the uniform, and `reason` says why): w, the Gaussian's covariance before
    /// truncation, the law's name and the reason for it.
    fn build(
        &self,
        choice: DistributionChoice,
        asked: DistributionChoice,
        reason: String,
        centred: &DMatrix<f64>,
    ) -> Result<FittedLaw, IdentifyError> {
        Ok(match choice {
            DistributionChoice::TruncatedGaussian => match self.truncated_gaussian() {
                Ok((w, cov)) => (w, Some(cov), "truncated_gaussian", reason),
                Err(e) if asked != DistributionChoice::Auto => return Err(e),
                Err(e) => (
                    self.uniform()?,
                    None,
                    "uniform",
                    format!("auto: the truncated Gaussian fitted better but was rejected ({e}); uniform instead"),
                ),
            },
            DistributionChoice::Empirical => (
                StochasticDisturbance::new(
                    self.set.clone(),
                    StochasticKind::Empirical {
                        samples: centred.transpose(),
                    },
                    self.key,
                )
                .map_err(IdentifyError::Uncertainty)?,
                None,
                "empirical",
                reason,
            ),
            _ => (self.uniform()?, None, "uniform", reason),
        })
    }

    /// The uniform distribution on W.
    fn uniform(&self) -> Result<StochasticDisturbance, IdentifyError> {
        StochasticDisturbance::new(self.set.clone(), StochasticKind::Uniform, self.key)
            .map_err(IdentifyError::Uncertainty)
    }

    /// The truncated Gaussian on W with the residuals' variances and correlations, and its
    /// covariance before truncation.
    fn truncated_gaussian(&self) -> Result<(StochasticDisturbance, Vec<Vec<f64>>), IdentifyError> {
        let (n, variances) = (self.noisy.len(), self.variances);
        if let Some(i) = self.noisy.iter().position(|b| !*b) {
            return Err(IdentifyError::NoiseFree { component: i });
        }
        let Some(s) = self.sigma.iter().copied().collect::<Option<Vec<f64>>>() else {
            let i = self.sigma.iter().position(Option::is_none).unwrap_or(0);
            return Err(IdentifyError::NoGaussianFit {
                component: i,
                variance: variances[i],
                half_width: self.half_widths[i],
            });
        };
        // Σ = diag(σ) R diag(σ) with R the residuals' correlation: the marginals match
        // exactly on a box; correlations are approximate after truncation, which the
        // reported second moment makes visible.
        let cov = DMatrix::from_fn(n, n, |a, b| {
            let r = self.covariance[a][b] / (variances[a] * variances[b]).sqrt();
            s[a] * s[b] * if a == b { 1.0 } else { r }
        });
        let rows = rows_of(&cov);
        let w = StochasticDisturbance::new(
            self.set.clone(),
            StochasticKind::TruncatedGaussian { covariance: cov },
            self.key,
        )
        .map_err(IdentifyError::Uncertainty)?;
        Ok((w, rows))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Reviewer's finding: with several short experiments the statistic was biased toward
    /// "white". Normalised by each lag's pairs, white residuals of 400 experiments of 25
    /// transitions give Q with the χ²(20) mean, 20.
    #[test]
    fn the_whiteness_statistic_is_calibrated_over_short_experiments() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (runs, len, comps) = (400, 25, 40);
        let e = DMatrix::from_fn(runs * len, comps, |_, _| rng.random::<f64>() - 0.5);
        let run: Vec<usize> = (0..runs * len).map(|k| k / len).collect();
        let all = vec![true; runs * len];
        let st = residual_statistics(&e, &run, 20, vec![true; comps], &vec![false; comps], &all);
        let mean_q = st.whiteness.iter().map(|t| t.ljung_box).sum::<f64>() / comps as f64;
        // sd of the mean of 40 χ²(20) values: √40 / 40 · √40 ≈ 1.
        assert!((mean_q - 20.0).abs() < 3.5, "{mean_q}");
        assert_eq!(st.whiteness[0].pairs[0], runs * (len - 1));
        // Second review: less each experiment's mean (per-run offsets), white residuals read
        // as correlated (Q about 220) until ρ_l is corrected for the demeaning.
        let mut d = e.clone();
        for r in 0..runs {
            for c in 0..comps {
                let m = (0..len).map(|k| d[(r * len + k, c)]).sum::<f64>() / len as f64;
                for k in 0..len {
                    d[(r * len + k, c)] -= m;
                }
            }
        }
        let st = residual_statistics(&d, &run, 20, vec![true; comps], &vec![true; comps], &all);
        let mean_q = st.whiteness.iter().map(|t| t.ljung_box).sum::<f64>() / comps as f64;
        assert!((mean_q - 20.0).abs() < 3.5, "{mean_q}");
    }

    /// Regression: 300 experiments of two transitions with per-run offsets gave Q ≡ 0 and
    /// "white" for any residuals, strongly correlated ones included; the test has no power
    /// there and says so (no autocorrelations), while three transitions keep it.
    #[test]
    fn experiments_of_two_demeaned_transitions_are_not_tested() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let demeaned = |runs: usize, len: usize, rng: &mut rand_chacha::ChaCha8Rng| {
            // A random walk within each experiment: correlated, then less its mean.
            let mut d = DMatrix::zeros(runs * len, 1);
            for r in 0..runs {
                let mut acc = 0.0;
                for k in 0..len {
                    acc += rng.random::<f64>() - 0.5;
                    d[(r * len + k, 0)] = acc;
                }
                let m = (0..len).map(|k| d[(r * len + k, 0)]).sum::<f64>() / len as f64;
                for k in 0..len {
                    d[(r * len + k, 0)] -= m;
                }
            }
            let run: Vec<usize> = (0..runs * len).map(|k| k / len).collect();
            (d, run)
        };
        let (d, run) = demeaned(300, 2, &mut rng);
        let all = vec![true; d.nrows()];
        let st = residual_statistics(&d, &run, 1, vec![true], &[true], &all);
        assert!(
            st.whiteness[0].autocorrelation.is_empty(),
            "{:?}",
            st.whiteness[0]
        );
        let (d, run) = demeaned(300, 3, &mut rng);
        let all = vec![true; d.nrows()];
        let st = residual_statistics(&d, &run, 1, vec![true], &[true], &all);
        assert_eq!(st.whiteness[0].autocorrelation.len(), 1);
        assert!(!st.whiteness[0].white, "{:?}", st.whiteness[0]);
    }

    /// Reviewer's finding: below c/100 the quadrature is wrong; such a σ is an outlier's.
    #[test]
    fn matched_sigma_stays_where_the_moment_is_accurate() {
        assert!(matched_sigma(1e-10, 1.0).is_none());
        assert!(matched_sigma(0.4, 1.0).is_none()); // above the uniform's 1/3
        let s = matched_sigma(0.2, 1.0).unwrap();
        assert!((truncated_normal_second_moment(s, -1.0, 1.0) - 0.2).abs() < 1e-12);
    }
}
