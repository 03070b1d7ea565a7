//! What is left after the mismatch fit (issue 14, item 2): the residuals' mean, covariance
//! and whiteness, and W's support and distribution.

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use super::stats::{chi_square_quantile, normal_cdf, normal_quantile, scenario_violation_level};
use super::{DistributionChoice, IdentifyError, SupportShape};
use crate::sets::{BoxSet, HPolytope};
use crate::uncertainty::{
    truncated_normal_second_moment, DisturbanceSet, StochasticDisturbance, StochasticKind,
};

/// The whiteness test of one residual component (Ljung–Box over lags 1..L, autocorrelations
/// taken within experiments only).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WhitenessTest {
    /// The autocorrelations ρ_1..ρ_L.
    pub autocorrelation: Vec<f64>,
    /// The two-sided band ±z/√N at the test's level: a white sequence has about 1 % of its
    /// ρ_l outside it.
    pub band: f64,
    /// The Ljung–Box statistic Q = N(N+2) Σ ρ_l² / (N − l).
    pub ljung_box: f64,
    /// The χ²(L) quantile at the test's level.
    pub critical: f64,
    /// Q ≤ critical: no evidence against whiteness at the level.
    pub white: bool,
}

/// The level of the whiteness and zero-mean tests.
pub const TEST_LEVEL: f64 = 0.99;

/// Statistics of the residuals e_k = r_k − d̂_k.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResidualStatistics {
    /// Sample mean per component.
    pub mean: Vec<f64>,
    /// Its standard error (sample sd / √N).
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
/// an experiment, without gaps).
pub(crate) fn residual_statistics(
    e: &DMatrix<f64>,
    run: &[usize],
    lags: usize,
    fitted_away: Vec<bool>,
) -> ResidualStatistics {
    let (rows, n) = (e.nrows(), e.ncols());
    let nf = rows as f64;
    let mean: Vec<f64> = (0..n).map(|i| e.column(i).sum() / nf).collect();
    let mut cov = DMatrix::zeros(n, n);
    for k in 0..rows {
        for a in 0..n {
            for b in 0..n {
                cov[(a, b)] += (e[(k, a)] - mean[a]) * (e[(k, b)] - mean[b]);
            }
        }
    }
    cov /= (rows.max(2) - 1) as f64;
    let z = normal_quantile(0.5 * (1.0 + TEST_LEVEL));
    let se: Vec<f64> = (0..n).map(|i| (cov[(i, i)] / nf).sqrt()).collect();
    let significant = (0..n)
        .map(|i| !fitted_away[i] && mean[i].abs() > z * se[i])
        .collect();
    let whiteness = (0..n)
        .map(|i| {
            let c0: f64 = (0..rows).map(|k| (e[(k, i)] - mean[i]).powi(2)).sum();
            let mut rho = Vec::with_capacity(lags);
            let mut q = 0.0;
            for l in 1..=lags {
                let mut s = 0.0;
                for k in 0..rows.saturating_sub(l) {
                    if run[k] == run[k + l] {
                        s += (e[(k, i)] - mean[i]) * (e[(k + l, i)] - mean[i]);
                    }
                }
                let r = if c0 > 0.0 { s / c0 } else { 0.0 };
                q += r * r / (nf - l as f64);
                rho.push(r);
            }
            let q = nf * (nf + 2.0) * q;
            let critical = chi_square_quantile(TEST_LEVEL, lags.max(1));
            WhitenessTest {
                autocorrelation: rho,
                band: z / nf.sqrt(),
                ljung_box: q,
                critical,
                white: q <= critical,
            }
        })
        .collect();
    ResidualStatistics {
        mean,
        mean_std_error: se,
        mean_fitted_away: fitted_away,
        mean_significant: significant,
        covariance: rows_of(&cov),
        whiteness,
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
    /// The number of residuals.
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
    /// marginal with their variance (on ±√(3 var), at most the support).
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

/// The σ with `E[x²] = var` for N(0, σ²) truncated to [−c, c], by bisection on ln σ; `None`
/// when `var` is at or above the uniform's c²/3 (reached only as σ → ∞).
pub(crate) fn matched_sigma(var: f64, c: f64) -> Option<f64> {
    if !(var > 0.0 && c > 0.0) {
        return None;
    }
    let (mut lo, mut hi) = ((c * 1e-6).ln(), (c * 1e3).ln());
    if truncated_normal_second_moment(hi.exp(), -c, c) <= var {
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

/// Fits W to the (centred) residuals.
pub(crate) fn fit_w(
    e: &DMatrix<f64>,
    stats: &ResidualStatistics,
    spec: &NoiseSpec,
) -> Result<(StochasticDisturbance, WFitReport), IdentifyError> {
    let (rows, n) = (e.nrows(), e.ncols());
    let centred = DMatrix::from_fn(rows, n, |k, i| e[(k, i)] - stats.mean[i]);
    let widen = 1.0 + spec.margin;
    let c: Vec<f64> = (0..n).map(|i| centred.column(i).amax() * widen).collect();
    if let Some(i) = c.iter().position(|v| !(*v > 0.0) || !v.is_finite()) {
        return Err(IdentifyError::DegenerateResiduals { component: i });
    }
    let key = "uncertainty.stochastic";
    let lower = DVector::from_iterator(n, c.iter().map(|v| -v));
    let upper = DVector::from_column_slice(&c);
    let bbox = BoxSet::new(lower, upper).map_err(IdentifyError::Set)?;
    let (set, h_rows, h_rhs, decisions) = match spec.support {
        SupportShape::Box => (DisturbanceSet::Box(bbox), vec![], vec![], n),
        SupportShape::Polytope => {
            // Template directions in the units of the box: the axes and the diagonals of each
            // pair of components, both signs (so W is symmetric and w's mean 0 lies inside).
            let mut dirs: Vec<DVector<f64>> = Vec::new();
            for i in 0..n {
                let mut d = DVector::zeros(n);
                d[i] = 1.0 / c[i];
                dirs.push(d);
                for j in i + 1..n {
                    for s in [1.0, -1.0] {
                        let mut d = DVector::zeros(n);
                        d[i] = 1.0 / c[i];
                        d[j] = s / c[j];
                        dirs.push(d);
                    }
                }
            }
            let pairs = dirs.len();
            let mut hm = DMatrix::zeros(2 * pairs, n);
            let mut hv = DVector::zeros(2 * pairs);
            for (t, d) in dirs.iter().enumerate() {
                let d = d.normalize();
                let reach = (0..rows)
                    .map(|k| (centred.row(k) * &d)[(0, 0)].abs())
                    .fold(0.0, f64::max)
                    * widen;
                hm.set_row(2 * t, &d.transpose());
                hm.set_row(2 * t + 1, &(-d.transpose()));
                hv[2 * t] = reach;
                hv[2 * t + 1] = reach;
            }
            let p = HPolytope::new(hm.clone(), hv.clone()).map_err(IdentifyError::Set)?;
            let set = DisturbanceSet::polytope(p, key).map_err(IdentifyError::Uncertainty)?;
            (set, rows_of(&hm), hv.iter().copied().collect(), pairs)
        }
    };
    let variances: Vec<f64> = (0..n).map(|i| stats.covariance[i][i]).collect();
    let sigma: Vec<Option<f64>> = (0..n).map(|i| matched_sigma(variances[i], c[i])).collect();
    let mut ks_u = Vec::with_capacity(n);
    let mut ks_g = Vec::with_capacity(n);
    for i in 0..n {
        let mut v: Vec<f64> = centred.column(i).iter().copied().collect();
        v.sort_by(f64::total_cmp);
        let ci = c[i];
        // The uniform with the residuals' variance: the largest residual overshoots the true
        // bound by the fit's error, and a uniform on that wider box would lose the comparison
        // of shapes for a reason that is not its shape.
        let cu = (3.0 * variances[i]).sqrt().min(ci);
        ks_u.push(ks_distance(&v, |x| ((x + cu) / (2.0 * cu)).clamp(0.0, 1.0)));
        ks_g.push(sigma[i].map(|s| {
            let (a, b) = (normal_cdf(-ci / s), normal_cdf(ci / s));
            ks_distance(&v, |x| ((normal_cdf(x / s) - a) / (b - a)).clamp(0.0, 1.0))
        }));
    }
    let mean_u = ks_u.iter().sum::<f64>() / n as f64;
    let gauss_ok = sigma.iter().all(Option::is_some);
    let mean_g = ks_g.iter().map(|v| v.unwrap_or(1.0)).sum::<f64>() / n as f64;
    let (choice, reason) = match spec.distribution {
        DistributionChoice::Auto if gauss_ok && mean_g < mean_u => (
            DistributionChoice::TruncatedGaussian,
            format!("auto: the truncated Gaussian's marginals fit better (mean KS distance {mean_g:.4} against {mean_u:.4} for the uniform)"),
        ),
        DistributionChoice::Auto if gauss_ok => (
            DistributionChoice::Uniform,
            format!("auto: the uniform marginals fit better (mean KS distance {mean_u:.4} against {mean_g:.4} for the truncated Gaussian)"),
        ),
        DistributionChoice::Auto => (
            DistributionChoice::Uniform,
            "auto: the residuals are at least as flat as a uniform on the support in some component, so no truncated Gaussian has their variance".into(),
        ),
        other => (other, "chosen by the settings".into()),
    };
    let (kind, gaussian_covariance, name) = match choice {
        DistributionChoice::TruncatedGaussian => {
            let Some(s) = sigma.iter().copied().collect::<Option<Vec<f64>>>() else {
                let i = sigma.iter().position(Option::is_none).unwrap_or(0);
                return Err(IdentifyError::NoGaussianFit {
                    component: i,
                    variance: variances[i],
                    half_width: c[i],
                });
            };
            // Σ = diag(σ) R diag(σ) with R the residuals' correlation: the marginals match
            // exactly on a box; correlations are approximate after truncation, which the
            // reported second moment makes visible.
            let cov = DMatrix::from_fn(n, n, |a, b| {
                let r = stats.covariance[a][b] / (variances[a] * variances[b]).sqrt();
                s[a] * s[b] * if a == b { 1.0 } else { r }
            });
            let rows = rows_of(&cov);
            (
                StochasticKind::TruncatedGaussian { covariance: cov },
                Some(rows),
                "truncated_gaussian",
            )
        }
        DistributionChoice::Empirical => (
            StochasticKind::Empirical {
                samples: centred.transpose(),
            },
            None,
            "empirical",
        ),
        _ => (StochasticKind::Uniform, None, "uniform"),
    };
    let w = StochasticDisturbance::new(set, kind, key).map_err(IdentifyError::Uncertainty)?;
    let sm = w.second_moment();
    let second_moment_error = (0..n)
        .map(|i| (sm[(i, i)] - variances[i]).abs() / variances[i])
        .fold(0.0, f64::max);
    let report = WFitReport {
        support: spec.support,
        half_widths: c,
        polytope_h: h_rows,
        polytope_rhs: h_rhs,
        margin: spec.margin,
        decisions,
        samples: rows,
        beta: spec.beta,
        violation_level: scenario_violation_level(rows, decisions, spec.beta),
        distribution: name.into(),
        reason,
        gaussian_covariance,
        matched_sigma: sigma,
        ks_uniform: ks_u,
        ks_truncated_gaussian: ks_g,
        ks_critical: 1.628 / (rows as f64).sqrt(),
        second_moment: rows_of(sm),
        second_moment_error,
    };
    Ok((w, report))
}
