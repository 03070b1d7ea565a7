//! The structured least-squares fit of the mismatch: per state row i,
//! `r_{k,i} = Σ_j ΔA_ij x_{k,j} + Σ_j ΔB_ij u_{k,j} + p_i + w_{k,i}` over the declared free
//! entries, with confidence intervals from cluster-robust standard errors (
//! the rows of one cluster, e.g. the controllers of one realization, share their w) or, with
//! independent rows, from the residual variance.
//!
//! The offsets (one constant, or one per experiment) enter as indicator columns that are
//! eliminated exactly (Frisch–Waugh–Lovell): the slopes are fitted to the data less their
//! experiment's (or the overall) mean, and each offset is the mean residual of its group. So the
//! cost is O(N (n + m)²) however many experiments there are, and an unpenalised offset is
//! exact under a ridge on the slopes.

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use super::stats::student_t_quantile;
use super::{IdentifyError, OffsetModel};

/// One fitted parameter with its interval.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FittedParameter {
    /// `dA[i,j]`, `dB[i,j]`, `p[i]` or `p[i] run r` (1-based, as the columns x1.., u1..).
    pub name: String,
    /// The estimate.
    pub estimate: f64,
    /// Its standard error: cluster-robust (CR1, clustered as [`super::ClusterBy`] says), or
    /// the classical one when the rows are taken as independent.
    pub std_error: f64,
    /// The classical standard error s²(ZᵀZ)⁻¹ (rows independent, one variance), for
    /// comparison: smaller than `std_error` when rows of a cluster share their w.
    pub classical_std_error: f64,
    /// Half-width of the interval at the fit's confidence: estimate ± half_width, with the t
    /// quantile of [`super::IdentificationReport::interval_dof`] degrees of freedom.
    pub half_width: f64,
}

/// The regression data: one row per used transition.
#[derive(Debug, Clone)]
pub(crate) struct Regressors {
    /// N × (n + m): x_k and u_k.
    pub xu: DMatrix<f64>,
    /// N × n: r_k = x_{k+1} − A x_k − B u_k.
    pub r: DMatrix<f64>,
    /// The experiment of each row.
    pub run: Vec<usize>,
    /// Number of experiments.
    pub runs: usize,
    /// The cluster of each row (dense indices 0..clusters, each nonempty), or `None`: rows
    /// independent, classical standard errors.
    pub cluster: Option<Vec<usize>>,
    /// Number of clusters (at least 2 when `cluster` is given).
    pub clusters: usize,
}

/// An offset group's estimate: the experiment (for per-run offsets), p̂ and half-widths.
pub(crate) type OffsetGroup = (Option<usize>, DVector<f64>, DVector<f64>);

/// The fit of all rows.
#[derive(Debug, Clone)]
pub(crate) struct MismatchFit {
    pub delta_a: DMatrix<f64>,
    pub delta_a_radius: DMatrix<f64>,
    pub delta_b: DMatrix<f64>,
    pub delta_b_radius: DMatrix<f64>,
    /// One per nonempty offset group (none for [`OffsetModel::None`]).
    pub offsets: Vec<OffsetGroup>,
    /// Per data row, the index in `offsets` of its group.
    pub group_of_row: Vec<usize>,
    /// Experiments without transitions (per-run offsets: no estimate for them).
    pub empty_runs: Vec<usize>,
    pub parameters: Vec<FittedParameter>,
    /// N × n residuals e_k = r_k − d̂_k.
    pub residuals: DMatrix<f64>,
    /// Per row: residual degrees of freedom.
    pub dof: Vec<usize>,
    /// Per row: the degrees of freedom of the intervals' t quantile (G − 1 clustered,
    /// N − p classical).
    pub interval_dof: Vec<usize>,
    /// Per row: the reciprocal condition number of the scaled normal matrix.
    pub conditioning: Vec<f64>,
    /// Offset intervals (over rows and groups) whose group's rows all lie in one cluster
    /// (per-run offsets clustered by realization): their mean residual has no cluster-robust
    /// variance, and the classical s²/T_g is taken for it (added to the slopes' part by the
    /// triangle inequality).
    pub nested_offsets: usize,
}

/// What the regression needs from the settings.
pub(crate) struct RegressionSpec<'a> {
    pub free_a: &'a [Vec<bool>],
    pub free_b: &'a [Vec<bool>],
    pub free_offsets: &'a [bool],
    pub offsets: OffsetModel,
    pub ridge: f64,
    pub confidence: f64,
    pub rank_tolerance: f64,
}

/// A regressor whose RMS about its (group) mean is at most this fraction of its largest
/// magnitude does not vary: it is a constant up to rounding (1000 ε ≈ 2.2e-13; the means are
/// computed in two passes, so a constant centres to a few ulps).
pub const VARIATION_FLOOR: f64 = 1e3 * f64::EPSILON;

/// A slope column of a row's regression.
#[derive(Clone, Copy)]
enum Column {
    State(usize),
    Input(usize),
}

impl Column {
    fn name(self) -> String {
        match self {
            Column::State(j) => format!("x{}", j + 1),
            Column::Input(j) => format!("u{}", j + 1),
        }
    }
    fn parameter(self, row: usize) -> String {
        match self {
            Column::State(j) => format!("dA[{},{}]", row + 1, j + 1),
            Column::Input(j) => format!("dB[{},{}]", row + 1, j + 1),
        }
    }
}

/// The RMS of `v`, safe from overflow and underflow (scaled by the largest magnitude first).
fn rms(v: impl Iterator<Item = f64> + Clone) -> f64 {
    let big = v.clone().fold(0.0_f64, |a, x| a.max(x.abs()));
    if big == 0.0 || !big.is_finite() {
        return big;
    }
    let (mut ss, mut count) = (0.0, 0usize);
    for x in v {
        ss += (x / big).powi(2);
        count += 1;
    }
    big * (ss / count as f64).sqrt()
}

/// Fits every row.
pub(crate) fn fit(
    data: &Regressors,
    spec: &RegressionSpec<'_>,
) -> Result<MismatchFit, IdentifyError> {
    let rows = data.r.nrows();
    let n = data.r.ncols();
    let m = data.xu.ncols() - n;
    let groups = OffsetGroups::of(data, spec.offsets);
    let mut out = MismatchFit {
        delta_a: DMatrix::zeros(n, n),
        delta_a_radius: DMatrix::zeros(n, n),
        delta_b: DMatrix::zeros(n, m),
        delta_b_radius: DMatrix::zeros(n, m),
        offsets: groups
            .runs
            .iter()
            .map(|r| (*r, DVector::zeros(n), DVector::zeros(n)))
            .collect(),
        group_of_row: groups.of_row.clone(),
        empty_runs: groups.empty_runs.clone(),
        parameters: Vec::new(),
        residuals: data.r.clone(),
        dof: vec![rows; n],
        interval_dof: vec![rows; n],
        conditioning: vec![1.0; n],
        nested_offsets: 0,
    };
    for i in 0..n {
        fit_row(data, spec, &groups, i, &mut out)?;
    }
    // With every p fixed there is no offset to report.
    if !spec.free_offsets.iter().any(|f| *f) {
        out.offsets.clear();
    }
    Ok(out)
}

/// The offset groups of the rows: one for all rows (a constant p), one per experiment with
/// rows (per-run p), none without an offset.
struct OffsetGroups {
    /// Each group's experiment (`None` for the one constant group).
    runs: Vec<Option<usize>>,
    /// Each row's group.
    of_row: Vec<usize>,
    /// The experiments without rows, which have no group.
    empty_runs: Vec<usize>,
    /// The number of rows in each group.
    size: Vec<usize>,
}

impl OffsetGroups {
    /// The groups of `data`'s rows under the offset model `offsets`.
    fn of(data: &Regressors, offsets: OffsetModel) -> Self {
        let rows = data.r.nrows();
        // Per-run groups without rows are left out.
        let (runs, of_row, empty_runs): (Vec<Option<usize>>, Vec<usize>, Vec<usize>) = match offsets
        {
            OffsetModel::None => (vec![], vec![0; rows], vec![]),
            OffsetModel::Constant => (vec![None], vec![0; rows], vec![]),
            OffsetModel::PerRun => {
                let mut count = vec![0usize; data.runs];
                for &r in &data.run {
                    count[r] += 1;
                }
                let mut index = vec![usize::MAX; data.runs];
                let mut runs = Vec::new();
                for (r, &c) in count.iter().enumerate() {
                    if c > 0 {
                        index[r] = runs.len();
                        runs.push(Some(r));
                    }
                }
                let empty = (0..data.runs).filter(|&r| count[r] == 0).collect();
                (runs, data.run.iter().map(|&r| index[r]).collect(), empty)
            }
        };
        let mut size = vec![0usize; runs.len()];
        if !runs.is_empty() {
            for &g in &of_row {
                size[g] += 1;
            }
        }
        Self {
            runs,
            of_row,
            empty_runs,
            size,
        }
    }

    /// The number of groups.
    fn len(&self) -> usize {
        self.runs.len()
    }
}

/// One state row's regression: its slope columns, whether it fits offsets, and the group means
/// its columns are centred by.
struct RowRegression<'a> {
    /// The data.
    data: &'a Regressors,
    /// The offset groups.
    groups: &'a OffsetGroups,
    /// The state row i.
    i: usize,
    /// The free slopes of row i.
    cols: Vec<Column>,
    /// Row i fits an offset per group.
    has_offset: bool,
    /// The number of slopes (column q of `means` is r_i's).
    q: usize,
    /// The number of parameters: the slopes and the offsets.
    p: usize,
    /// Group means of the slopes' columns and of r_i (zero without an offset).
    means: DMatrix<f64>,
}

/// The slopes of a row in the data's units, their classical covariance, M⁻¹ (scaled units) for
/// the cluster-robust sandwich, and the residual sum of squares.
struct SlopeFit {
    theta: Vec<f64>,
    cov_theta: DMatrix<f64>,
    minv: DMatrix<f64>,
    rss: f64,
}

/// The cluster-robust sandwich of a row's slopes: ψ per cluster, the small-sample factor and
/// the slopes' covariance.
type Sandwich = (DMatrix<f64>, f64, DMatrix<f64>);

/// Per offset group: the sum over clusters of the squared cluster sums, the cross terms with
/// the slopes' ψ, the number of clusters spanned, the factor and the slopes' covariance.
type OffsetSandwich = (Vec<f64>, DMatrix<f64>, Vec<usize>, f64, DMatrix<f64>);

/// Fits row i's slopes and offsets into `out`.
fn fit_row(
    data: &Regressors,
    spec: &RegressionSpec<'_>,
    groups: &OffsetGroups,
    i: usize,
    out: &mut MismatchFit,
) -> Result<(), IdentifyError> {
    let (rows, n) = (data.r.nrows(), data.r.ncols());
    let m = data.xu.ncols() - n;
    let mut cols: Vec<Column> = Vec::new();
    cols.extend((0..n).filter(|&j| spec.free_a[i][j]).map(Column::State));
    cols.extend((0..m).filter(|&j| spec.free_b[i][j]).map(Column::Input));
    let has_offset = spec.free_offsets[i] && groups.len() > 0;
    let q = cols.len();
    let p = q + if has_offset { groups.len() } else { 0 };
    if p == 0 {
        return Ok(());
    }
    if rows <= p {
        return Err(IdentifyError::TooFewSamples {
            row: i,
            samples: rows,
            parameters: p,
        });
    }
    let mut row = RowRegression {
        data,
        groups,
        i,
        cols,
        has_offset,
        q,
        p,
        means: DMatrix::zeros(groups.len().max(1), q + 1),
    };
    if has_offset {
        row.means = row.group_means();
    }
    let scale = row.scales(spec)?;
    let slopes = row.slopes(spec, &scale, out)?;
    let dof = rows - p;
    out.dof[i] = dof;
    let s2 = slopes.rss / dof as f64;
    let robust = row.sandwich(&slopes.minv, &scale, out);
    let t_dof = match &robust {
        Some(_) => data.clusters - 1,
        None => dof,
    };
    out.interval_dof[i] = t_dof;
    let t = student_t_quantile(0.5 * (1.0 + spec.confidence), t_dof);
    row.store_slopes(&slopes, robust.as_ref(), t, out);
    if has_offset {
        let robust_offsets = robust.as_ref().and_then(|r| row.offset_sandwich(r, out));
        row.offsets(&slopes, s2, robust_offsets.as_ref(), t, out);
    }
    Ok(())
}

impl RowRegression<'_> {
    /// Regressor column `c` at row k.
    fn value(&self, c: Column, k: usize) -> f64 {
        match c {
            Column::State(j) => self.data.xu[(k, j)],
            Column::Input(j) => self.data.xu[(k, self.data.r.ncols() + j)],
        }
    }

    /// Column a (q: r_i) at row k, less its group mean when offsets are fitted.
    fn centred(&self, a: usize, k: usize) -> f64 {
        let v = if a == self.q {
            self.data.r[(k, self.i)]
        } else {
            self.value(self.cols[a], k)
        };
        if self.has_offset {
            v - self.means[(self.groups.of_row[k], a)]
        } else {
            v
        }
    }

    /// Group means of the slopes' columns (index q: of r_i), removed when p is fitted.
    fn group_means(&self) -> DMatrix<f64> {
        let (q, i, groups) = (self.q, self.i, self.groups.len());
        let (size, of_row) = (&self.groups.size, &self.groups.of_row);
        let mut means = DMatrix::zeros(groups.max(1), q + 1);
        for (k, &g) in of_row.iter().enumerate() {
            for (a, c) in self.cols.iter().enumerate() {
                means[(g, a)] += self.value(*c, k);
            }
            means[(g, q)] += self.data.r[(k, i)];
        }
        for g in 0..groups {
            for a in 0..=q {
                means[(g, a)] /= size[g] as f64;
            }
        }
        // The corrected two-pass mean: the mean deviation from the first pass's mean
        // removes its summation error, so a constant column centres to within a few ulps
        // whatever N (which the floor below relies on).
        let mut fix = DMatrix::<f64>::zeros(groups, q + 1);
        for (k, &g) in of_row.iter().enumerate() {
            for (a, c) in self.cols.iter().enumerate() {
                fix[(g, a)] += self.value(*c, k) - means[(g, a)];
            }
            fix[(g, q)] += self.data.r[(k, i)] - means[(g, q)];
        }
        for g in 0..groups {
            for a in 0..=q {
                means[(g, a)] += fix[(g, a)] / size[g] as f64;
            }
        }
        means
    }

    /// The slope columns' RMS about their means, by which they are scaled to unit RMS: the
    /// normal matrix is then independent of the units (badly scaled states), and the ridge
    /// weight is relative. A column that does not vary is refused.
    fn scales(&self, spec: &RegressionSpec<'_>) -> Result<Vec<f64>, IdentifyError> {
        let rows = self.data.r.nrows();
        let mut scale = vec![0.0; self.q];
        for (a, s) in scale.iter_mut().enumerate() {
            *s = rms((0..rows).map(|k| self.centred(a, k)));
            // Variation at the level of rounding of the column's values (a constant less its
            // mean) is no variation.
            let level = (0..rows).fold(0.0_f64, |v, k| v.max(self.value(self.cols[a], k).abs()));
            if !(*s > VARIATION_FLOOR * level) {
                return Err(IdentifyError::Unexcited {
                    row: self.i,
                    parameter: self.cols[a].parameter(self.i),
                    regressor: self.cols[a].name(),
                    within: match (self.has_offset, spec.offsets) {
                        (false, _) => "",
                        (true, OffsetModel::PerRun) => " within an experiment",
                        (true, _) => "",
                    }
                    .to_string(),
                    absorbed: self.has_offset,
                });
            }
        }
        Ok(scale)
    }

    /// The normal equations G θ_s = b of the scaled, centred slopes (G symmetrised, both
    /// over N).
    fn normal_equations(&self, scale: &[f64]) -> (DMatrix<f64>, DVector<f64>) {
        let (rows, q) = (self.data.r.nrows(), self.q);
        let mut g = DMatrix::zeros(q, q);
        let mut b = DVector::zeros(q);
        let mut z = DVector::zeros(q);
        for k in 0..rows {
            for (a, s) in scale.iter().enumerate() {
                z[a] = self.centred(a, k) / s;
            }
            g.ger(1.0 / rows as f64, &z, &z, 1.0);
            b.axpy(self.centred(q, k) / rows as f64, &z, 1.0);
        }
        ((&g + g.transpose()) * 0.5, b)
    }

    /// The (ridge) least-squares slopes; the residuals go into `out`.
    fn slopes(
        &self,
        spec: &RegressionSpec<'_>,
        scale: &[f64],
        out: &mut MismatchFit,
    ) -> Result<SlopeFit, IdentifyError> {
        let (rows, q, i) = (self.data.r.nrows(), self.q, self.i);
        let mut theta = vec![0.0; q];
        if q == 0 {
            let mut rss = 0.0;
            for k in 0..rows {
                let e = self.centred(q, k);
                out.residuals[(k, i)] = e;
                rss += e * e;
            }
            return Ok(SlopeFit {
                theta,
                cov_theta: DMatrix::zeros(q, q),
                minv: DMatrix::zeros(q, q),
                rss,
            });
        }
        let (g, b) = self.normal_equations(scale);
        let eig = g.clone().symmetric_eigen();
        let (mut imin, mut emax) = (0, 0.0_f64);
        for (a, &e) in eig.eigenvalues.iter().enumerate() {
            if e < eig.eigenvalues[imin] {
                imin = a;
            }
            emax = emax.max(e);
        }
        let ratio = (eig.eigenvalues[imin] / emax).max(0.0);
        out.conditioning[i] = ratio;
        let deficient = || IdentifyError::RankDeficient {
            row: i,
            direction: direction(
                &eig.eigenvectors.column(imin).into_owned(),
                &self.cols,
                self.has_offset,
                spec.offsets,
            ),
            ratio,
        };
        if ratio <= spec.rank_tolerance && spec.ridge == 0.0 {
            return Err(deficient());
        }
        let mut mtx = g.clone();
        for a in 0..q {
            mtx[(a, a)] += spec.ridge;
        }
        let Some(chol) = mtx.clone().cholesky() else {
            return Err(deficient());
        };
        let theta_s = chol.solve(&b);
        for a in 0..q {
            theta[a] = theta_s[a] / scale[a];
        }
        let mut rss = 0.0;
        for k in 0..rows {
            let fitted: f64 = (0..q).map(|a| self.centred(a, k) * theta[a]).sum();
            let e = self.centred(q, k) - fitted;
            out.residuals[(k, i)] = e;
            rss += e * e;
        }
        let dof = rows - self.p;
        let s2 = rss / dof as f64;
        // Cov(θ_s) = s²/N · M⁻¹ G M⁻¹ (the ridge's sandwich; M = G without a ridge).
        let minv = chol.inverse();
        let cov_s = &minv * &g * &minv * (s2 / rows as f64);
        let cov_theta = DMatrix::from_fn(q, q, |a, c| cov_s[(a, c)] / (scale[a] * scale[c]));
        Ok(SlopeFit {
            theta,
            cov_theta,
            minv,
            rss,
        })
    }

    /// The cluster-robust sandwich (CR1), with at least two clusters: the estimator is linear
    /// in the errors, θ̂ − θ = Σ_k ψ_k e_k, so Cov = c Σ_G (Σ_{k∈G} ψ_k ê_k)(…)ᵀ with the
    /// small-sample factor c = G/(G − 1) · (N − 1)/(N − p). For the slopes
    /// ψ_k = D⁻¹ M⁻¹ z_k / N (z scaled and centred, D the scales); for offset group g,
    /// ψ_k = 1{k ∈ g}/T_g − z̄_gᵀ(slopes' ψ_k).
    fn sandwich(&self, minv: &DMatrix<f64>, scale: &[f64], out: &MismatchFit) -> Option<Sandwich> {
        let (rows, q, i, p) = (self.data.r.nrows(), self.q, self.i, self.p);
        let data = self.data;
        data.cluster
            .as_ref()
            .filter(|_| data.clusters >= 2)
            .map(|cl| {
                let gc = data.clusters;
                let mut u = DMatrix::zeros(q, gc);
                for k in 0..rows {
                    let e = out.residuals[(k, i)];
                    for a in 0..q {
                        u[(a, cl[k])] += self.centred(a, k) / scale[a] * e;
                    }
                }
                let mut phi = minv * u / rows as f64;
                for a in 0..q {
                    for c in 0..gc {
                        phi[(a, c)] /= scale[a];
                    }
                }
                let factor = gc as f64 / (gc - 1) as f64 * (rows - 1) as f64 / (rows - p) as f64;
                let cov = &phi * phi.transpose() * factor;
                (phi, factor, cov)
            })
    }

    /// The slopes, their radii t·se and their parameters into `out`.
    fn store_slopes(
        &self,
        slopes: &SlopeFit,
        robust: Option<&Sandwich>,
        t: f64,
        out: &mut MismatchFit,
    ) {
        let (i, theta) = (self.i, &slopes.theta);
        for (a, c) in self.cols.iter().enumerate() {
            let classical = slopes.cov_theta[(a, a)].max(0.0).sqrt();
            let se = match robust {
                Some((_, _, cov)) => cov[(a, a)].max(0.0).sqrt(),
                None => classical,
            };
            let half = t * se;
            match c {
                Column::State(j) => {
                    out.delta_a[(i, *j)] = theta[a];
                    out.delta_a_radius[(i, *j)] = half;
                }
                Column::Input(j) => {
                    out.delta_b[(i, *j)] = theta[a];
                    out.delta_b_radius[(i, *j)] = half;
                }
            }
            out.parameters.push(FittedParameter {
                name: c.parameter(i),
                estimate: theta[a],
                std_error: se,
                classical_std_error: classical,
                half_width: half,
            });
        }
    }

    /// Per (group, cluster): the sum of the group's residuals in the cluster over T_g, and the
    /// number of clusters each group spans.
    fn offset_sandwich(&self, robust: &Sandwich, out: &MismatchFit) -> Option<OffsetSandwich> {
        let (phi, factor, cov) = robust;
        let cl = self.data.cluster.as_ref()?;
        let (q, i, groups) = (self.q, self.i, self.groups.len());
        // Ordered: the sums below must not depend on a hash seed (a HashMap here
        // made the offsets' errors differ in the last digit from run to run).
        let mut cells: std::collections::BTreeMap<(usize, usize), f64> =
            std::collections::BTreeMap::new();
        for (k, &g) in self.groups.of_row.iter().enumerate() {
            *cells.entry((g, cl[k])).or_insert(0.0) +=
                out.residuals[(k, i)] / self.groups.size[g] as f64;
        }
        let mut saa = vec![0.0; groups];
        let mut sap = DMatrix::zeros(q, groups);
        let mut spans = vec![0usize; groups];
        for (&(g, c), &v) in &cells {
            saa[g] += v * v;
            for a in 0..q {
                sap[(a, g)] += v * phi[(a, c)];
            }
            spans[g] += 1;
        }
        Some((saa, sap, spans, *factor, cov.clone()))
    }

    /// The offsets p_g = ȳ_g − z̄_gᵀθ with their radii and parameters into `out`; ȳ_g is
    /// uncorrelated with θ, which sees only the centred data.
    fn offsets(
        &self,
        slopes: &SlopeFit,
        s2: f64,
        robust: Option<&OffsetSandwich>,
        t: f64,
        out: &mut MismatchFit,
    ) {
        let (q, i, size) = (self.q, self.i, &self.groups.size);
        let (theta, cov_theta, means) = (&slopes.theta, &slopes.cov_theta, &self.means);
        for g in 0..self.groups.len() {
            let zbar = DVector::from_fn(q, |a, _| means[(g, a)]);
            let est = means[(g, q)] - (0..q).map(|a| zbar[a] * theta[a]).sum::<f64>();
            let var = s2 / size[g] as f64 + (zbar.transpose() * cov_theta * &zbar)[(0, 0)];
            let classical = var.max(0.0).sqrt();
            let se = match robust {
                None => classical,
                Some((saa, sap, spans, factor, cov)) => {
                    let slopes = (zbar.transpose() * cov * &zbar)[(0, 0)].max(0.0);
                    if spans[g] <= 1 {
                        // The group lies in one cluster: its residuals sum to 0 there, so
                        // the sandwich has no information on ē_g. Its variance under
                        // w independent over time, s²/T_g, plus the slopes' part, by the
                        // triangle inequality whatever their correlation.
                        out.nested_offsets += 1;
                        (s2 / size[g] as f64).sqrt() + slopes.sqrt()
                    } else {
                        let cross = (zbar.transpose() * sap.column(g))[(0, 0)];
                        (factor * (saa[g] - 2.0 * cross) + slopes).max(0.0).sqrt()
                    }
                }
            };
            out.offsets[g].1[i] = est;
            out.offsets[g].2[i] = t * se;
            out.parameters.push(FittedParameter {
                name: match self.groups.runs[g] {
                    Some(r) => format!("p[{}] run {r}", i + 1),
                    None => format!("p[{}]", i + 1),
                },
                estimate: est,
                std_error: se,
                classical_std_error: classical,
                half_width: t * se,
            });
        }
    }
}

/// The combination of the regressors that is nearly zero in the data, largest coefficient
/// first and positive (an eigenvector's sign is arbitrary).
fn direction(v: &DVector<f64>, cols: &[Column], centred: bool, offsets: OffsetModel) -> String {
    let mut terms: Vec<(f64, String)> = cols
        .iter()
        .enumerate()
        .filter(|(a, _)| v[*a].abs() >= 0.05)
        .map(|(a, c)| (v[a], c.name()))
        .collect();
    terms.sort_by(|x, y| y.0.abs().total_cmp(&x.0.abs()));
    if terms.first().is_some_and(|t| t.0 < 0.0) {
        for t in &mut terms {
            t.0 = -t.0;
        }
    }
    let combo = terms
        .iter()
        .enumerate()
        .map(|(t, (c, name))| {
            let sign = if *c < 0.0 {
                "- "
            } else if t > 0 {
                "+ "
            } else {
                ""
            };
            format!("{sign}{:.2}·{name}", c.abs())
        })
        .collect::<Vec<_>>()
        .join(" ");
    match (centred, offsets) {
        (true, OffsetModel::PerRun) => format!("{combo} ≈ constant within each experiment"),
        (true, _) => format!("{combo} ≈ constant"),
        (false, _) => format!("{combo} ≈ 0"),
    }
}
