//! The structured least-squares fit of the mismatch (issue 14, item 2): per state row i,
//! `r_{k,i} = Σ_j ΔA_ij x_{k,j} + Σ_j ΔB_ij u_{k,j} + p_i + w_{k,i}` over the declared free
//! entries, with confidence intervals from the residual variance.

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
    /// Its standard error.
    pub std_error: f64,
    /// Half-width of the interval at the fit's confidence: estimate ± half_width.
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
}

/// The fit of all rows.
#[derive(Debug, Clone)]
pub(crate) struct MismatchFit {
    pub delta_a: DMatrix<f64>,
    pub delta_a_radius: DMatrix<f64>,
    pub delta_b: DMatrix<f64>,
    pub delta_b_radius: DMatrix<f64>,
    /// Per offset group (one for `Constant`, one per experiment for `PerRun`, none for
    /// `None`): the estimate and half-width per state.
    pub offsets: Vec<(DVector<f64>, DVector<f64>)>,
    pub parameters: Vec<FittedParameter>,
    /// N × n residuals e_k = r_k − d̂_k.
    pub residuals: DMatrix<f64>,
    /// Per row: residual degrees of freedom.
    pub dof: Vec<usize>,
    /// Per row: the reciprocal condition number of the scaled normal matrix.
    pub conditioning: Vec<f64>,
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

/// A column of a row's regression.
#[derive(Clone, Copy)]
enum Column {
    State(usize),
    Input(usize),
    /// The offset of group g (all rows for `Constant`, the rows of experiment g for `PerRun`).
    Offset(usize),
}

fn column_name(c: Column, offsets: OffsetModel) -> String {
    match c {
        Column::State(j) => format!("x{}", j + 1),
        Column::Input(j) => format!("u{}", j + 1),
        Column::Offset(g) => match offsets {
            OffsetModel::PerRun => format!("1 (run {g})"),
            _ => "1".into(),
        },
    }
}

/// Fits every row.
pub(crate) fn fit(
    data: &Regressors,
    spec: &RegressionSpec<'_>,
) -> Result<MismatchFit, IdentifyError> {
    let rows = data.r.nrows();
    let n = data.r.ncols();
    let m = data.xu.ncols() - n;
    let groups = match spec.offsets {
        OffsetModel::None => 0,
        OffsetModel::Constant => 1,
        OffsetModel::PerRun => data.runs,
    };
    let mut out = MismatchFit {
        delta_a: DMatrix::zeros(n, n),
        delta_a_radius: DMatrix::zeros(n, n),
        delta_b: DMatrix::zeros(n, m),
        delta_b_radius: DMatrix::zeros(n, m),
        offsets: vec![(DVector::zeros(n), DVector::zeros(n)); groups],
        parameters: Vec::new(),
        residuals: data.r.clone(),
        dof: vec![0; n],
        conditioning: vec![1.0; n],
    };
    for i in 0..n {
        let mut cols: Vec<Column> = Vec::new();
        cols.extend((0..n).filter(|&j| spec.free_a[i][j]).map(Column::State));
        cols.extend((0..m).filter(|&j| spec.free_b[i][j]).map(Column::Input));
        if spec.free_offsets[i] {
            cols.extend((0..groups).map(Column::Offset));
        }
        let p = cols.len();
        if p == 0 {
            out.dof[i] = rows;
            continue;
        }
        if rows <= p {
            return Err(IdentifyError::TooFewSamples {
                row: i,
                samples: rows,
                parameters: p,
            });
        }
        let value = |c: Column, k: usize| -> f64 {
            match c {
                Column::State(j) => data.xu[(k, j)],
                Column::Input(j) => data.xu[(k, n + j)],
                Column::Offset(g) => {
                    if groups == 1 || data.run[k] == g {
                        1.0
                    } else {
                        0.0
                    }
                }
            }
        };
        // Columns scaled to unit RMS: the normal matrix is then independent of the units
        // (badly scaled states), and the ridge weight is relative.
        let mut scale = vec![0.0; p];
        for (c, s) in cols.iter().zip(scale.iter_mut()) {
            let ss: f64 = (0..rows).map(|k| value(*c, k).powi(2)).sum();
            *s = (ss / rows as f64).sqrt();
        }
        if let Some(c) = scale.iter().position(|s| !(*s > 0.0)) {
            return Err(IdentifyError::RankDeficient {
                row: i,
                direction: column_name(cols[c], spec.offsets),
                ratio: 0.0,
            });
        }
        let mut g = DMatrix::zeros(p, p);
        let mut b = DVector::zeros(p);
        let mut z = DVector::zeros(p);
        for k in 0..rows {
            for (a, c) in cols.iter().enumerate() {
                z[a] = value(*c, k) / scale[a];
            }
            g.ger(1.0 / rows as f64, &z, &z, 1.0);
            b.axpy(data.r[(k, i)] / rows as f64, &z, 1.0);
        }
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
        if ratio <= spec.rank_tolerance && spec.ridge == 0.0 {
            let v = eig.eigenvectors.column(imin);
            let mut terms: Vec<(f64, String)> = cols
                .iter()
                .enumerate()
                .filter(|(a, _)| v[*a].abs() >= 0.05)
                .map(|(a, c)| (v[a], column_name(*c, spec.offsets)))
                .collect();
            terms.sort_by(|x, y| y.0.abs().total_cmp(&x.0.abs()));
            // An eigenvector's sign is arbitrary: lead with a positive coefficient.
            if terms.first().is_some_and(|t| t.0 < 0.0) {
                for t in &mut terms {
                    t.0 = -t.0;
                }
            }
            let direction = terms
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
            return Err(IdentifyError::RankDeficient {
                row: i,
                direction,
                ratio,
            });
        }
        let mut mtx = g.clone();
        for (a, c) in cols.iter().enumerate() {
            if !matches!(c, Column::Offset(_)) {
                mtx[(a, a)] += spec.ridge;
            }
        }
        let Some(chol) = mtx.clone().cholesky() else {
            return Err(IdentifyError::RankDeficient {
                row: i,
                direction: "(the normal matrix is not positive definite)".into(),
                ratio,
            });
        };
        let theta_s = chol.solve(&b);
        let theta: Vec<f64> = theta_s.iter().zip(&scale).map(|(t, s)| t / s).collect();
        let mut rss = 0.0;
        for k in 0..rows {
            let fitted: f64 = cols.iter().zip(&theta).map(|(c, t)| value(*c, k) * t).sum();
            let e = data.r[(k, i)] - fitted;
            out.residuals[(k, i)] = e;
            rss += e * e;
        }
        let dof = rows - p;
        out.dof[i] = dof;
        let s2 = rss / dof as f64;
        // Cov(θ_s) = s² / N · M⁻¹ G M⁻¹ (the ridge's sandwich; M = G without a ridge).
        let minv = chol.inverse();
        let cov_s = &minv * &g * &minv * (s2 / rows as f64);
        let t = student_t_quantile(0.5 * (1.0 + spec.confidence), dof);
        for (a, c) in cols.iter().enumerate() {
            let se = cov_s[(a, a)].max(0.0).sqrt() / scale[a];
            let half = t * se;
            let (name, est) = (
                match c {
                    Column::State(j) => format!("dA[{},{}]", i + 1, j + 1),
                    Column::Input(j) => format!("dB[{},{}]", i + 1, j + 1),
                    Column::Offset(gr) => match spec.offsets {
                        OffsetModel::PerRun => format!("p[{}] run {gr}", i + 1),
                        _ => format!("p[{}]", i + 1),
                    },
                },
                theta[a],
            );
            match c {
                Column::State(j) => {
                    out.delta_a[(i, *j)] = est;
                    out.delta_a_radius[(i, *j)] = half;
                }
                Column::Input(j) => {
                    out.delta_b[(i, *j)] = est;
                    out.delta_b_radius[(i, *j)] = half;
                }
                Column::Offset(gr) => {
                    out.offsets[*gr].0[i] = est;
                    out.offsets[*gr].1[i] = half;
                }
            }
            out.parameters.push(FittedParameter {
                name,
                estimate: est,
                std_error: se,
                half_width: half,
            });
        }
    }
    Ok(out)
}
