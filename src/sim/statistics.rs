//! Statistics of a Monte Carlo study, per controller.

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use super::closed_loop::Realization;
use crate::design::Constraints;
use crate::target::TargetCalculator;

/// A hard input constraint counts as violated when `G u > g + HARD_INPUT_TOLERANCE` (the QP
/// solvers satisfy constraints to about 1e-10).
pub const HARD_INPUT_TOLERANCE: f64 = 1e-8;

/// Median and 99th percentile of the step times, in microseconds.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct SolveTimeStats {
    /// Median.
    pub median: f64,
    /// 99th percentile.
    pub p99: f64,
}

/// What `summary.json` reports for one controller (keys are an interface).
#[derive(Debug, Clone, Serialize)]
pub struct ControllerStatistics {
    /// Per state constraint j, per step k = 0..T: the fraction of realizations with h_j'x_k > f_j.
    pub violation_rate: Vec<Vec<f64>>,
    /// Per step: the fraction violating any state constraint.
    pub violation_rate_any: Vec<f64>,
    /// Mean state per step k = 0..T.
    pub mean_state: Vec<Vec<f64>>,
    /// Mean output per step k = 0..T.
    pub mean_output: Vec<Vec<f64>>,
    /// Mean input per step k = 0..T−1.
    pub mean_input: Vec<Vec<f64>>,
    /// 5% quantile of the states per step.
    pub q05_state: Vec<Vec<f64>>,
    /// 95% quantile of the states per step.
    pub q95_state: Vec<Vec<f64>>,
    /// 5% quantile of the outputs per step.
    pub q05_output: Vec<Vec<f64>>,
    /// 95% quantile of the outputs per step.
    pub q95_output: Vec<Vec<f64>>,
    /// 5% quantile of the inputs per step.
    pub q05_input: Vec<Vec<f64>>,
    /// 95% quantile of the inputs per step.
    pub q95_input: Vec<Vec<f64>>,
    /// Number of (realization, step) pairs with a hard input violation (must be 0).
    pub input_violations: usize,
    /// Number of (realization, step) pairs where the OCP was infeasible or failed and the
    /// fallback policy chose the input.
    pub infeasible_steps: usize,
    /// Step time statistics in µs.
    pub solve_time_us: SolveTimeStats,
    /// Mean over realizations of Σ_{k<T} ‖x_k − x_s‖²_Q + ‖u_k − u_s‖²_R, where (x_s, u_s) is
    /// the model's steady state for the desired setpoint s_k^des.
    pub mean_cost: f64,
    /// Mean of the output minus the setpoint, averaged over the last `tail_steps` steps.
    pub mean_output_offset: Vec<f64>,
    /// The number of final steps averaged in `mean_output_offset`.
    pub tail_steps: usize,
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    // Linear interpolation between order statistics (type 7).
    let h = (sorted.len() - 1) as f64 * q;
    let lo = h.floor() as usize;
    let hi = h.ceil() as usize;
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// Per-step mean and 5/95% quantiles of a family of trajectories (`get(r)` is realization r's
/// matrix, one column per step).
/// Per-step series: one vector per step.
type Series = Vec<Vec<f64>>;

fn per_step(
    reals: &[Realization],
    get: &dyn Fn(&Realization) -> &DMatrix<f64>,
) -> (Series, Series, Series) {
    let Some(first) = reals.first() else {
        return (vec![], vec![], vec![]);
    };
    let (dim, steps) = get(first).shape();
    let mut mean = vec![vec![0.0; dim]; steps];
    let mut q05 = vec![vec![0.0; dim]; steps];
    let mut q95 = vec![vec![0.0; dim]; steps];
    let mut buf = Vec::with_capacity(reals.len());
    for k in 0..steps {
        for i in 0..dim {
            buf.clear();
            buf.extend(reals.iter().map(|r| get(r)[(i, k)]));
            mean[k][i] = buf.iter().sum::<f64>() / buf.len() as f64;
            buf.sort_by(|a, b| a.total_cmp(b));
            q05[k][i] = quantile(&buf, 0.05);
            q95[k][i] = quantile(&buf, 0.95);
        }
    }
    (mean, q05, q95)
}

impl ControllerStatistics {
    /// Computes the statistics of `reals` for the constraints, the stage weights (Q, R) and the
    /// target calculator (for the cost's steady state).
    pub fn compute(
        reals: &[Realization],
        constraints: &Constraints,
        q: &DMatrix<f64>,
        r: &DMatrix<f64>,
        target: &TargetCalculator,
        tail_steps: usize,
    ) -> Self {
        let runs = reals.len().max(1) as f64;
        let nrows = constraints.h.nrows();
        let steps = reals.first().map(|r| r.states.ncols()).unwrap_or(0);
        let mut violation_rate = vec![vec![0.0; steps]; nrows];
        let mut violation_rate_any = vec![0.0; steps];
        let mut input_violations = 0usize;
        let mut infeasible_steps = 0usize;
        let mut times: Vec<f64> = Vec::new();
        let mut cost_total = 0.0;
        let mut theta = DVector::zeros(target.dim());
        for real in reals {
            for k in 0..steps {
                let x = real.states.column(k);
                let mut any = false;
                for (j, rate) in violation_rate.iter_mut().enumerate() {
                    if (constraints.h.row(j) * x)[(0, 0)] > constraints.f[j] {
                        rate[k] += 1.0;
                        any = true;
                    }
                }
                if any {
                    violation_rate_any[k] += 1.0;
                }
            }
            for k in 0..real.inputs.ncols() {
                let u = real.inputs.column(k);
                let gu = &constraints.g * u;
                if gu
                    .iter()
                    .zip(constraints.g_rhs.iter())
                    .any(|(a, b)| *a > b + HARD_INPUT_TOLERANCE)
                {
                    input_violations += 1;
                }
                let s: DVector<f64> = real.setpoints.column(k).into_owned();
                target.theta_into(&s, &mut theta);
                let (xs, us) = target.steady_state(&theta);
                let dx = real.states.column(k) - xs;
                let du = u - us;
                cost_total +=
                    (dx.transpose() * q * &dx)[(0, 0)] + (du.transpose() * r * &du)[(0, 0)];
            }
            infeasible_steps += real.fallback.iter().filter(|f| **f).count();
            times.extend(real.step_times.iter().map(|t| t.as_secs_f64() * 1e6));
        }
        for rate in violation_rate.iter_mut() {
            for v in rate.iter_mut() {
                *v /= runs;
            }
        }
        for v in violation_rate_any.iter_mut() {
            *v /= runs;
        }
        times.sort_by(|a, b| a.total_cmp(b));
        let (mean_state, q05_state, q95_state) = per_step(reals, &|r| &r.states);
        let (mean_output, q05_output, q95_output) = per_step(reals, &|r| &r.outputs);
        let (mean_input, q05_input, q95_input) = per_step(reals, &|r| &r.inputs);
        let p = reals.first().map(|r| r.outputs.nrows()).unwrap_or(0);
        let tail = tail_steps.min(steps);
        let mut mean_output_offset = vec![0.0; p];
        if tail > 0 {
            for real in reals {
                for k in (steps - tail)..steps {
                    for (i, o) in mean_output_offset.iter_mut().enumerate() {
                        *o += real.outputs[(i, k)] - real.setpoints[(i, k)];
                    }
                }
            }
            for o in mean_output_offset.iter_mut() {
                *o /= runs * tail as f64;
            }
        }
        Self {
            violation_rate,
            violation_rate_any,
            mean_state,
            mean_output,
            mean_input,
            q05_state,
            q95_state,
            q05_output,
            q95_output,
            q05_input,
            q95_input,
            input_violations,
            infeasible_steps,
            solve_time_us: SolveTimeStats {
                median: quantile(&times, 0.5),
                p99: quantile(&times, 0.99),
            },
            mean_cost: cost_total / runs,
            mean_output_offset,
            tail_steps: tail,
        }
    }
}
