//! Extending dsmpc without editing it: a new controller and a new disturbance estimator,
//! defined here through the crate's public traits, designed and run on the DC-DC converter of
//! Section 5 next to DS-RMPC.
//!
//! - The controller `scaled_tube` ([`ScaledTube`]) is a [`ControllerFamily`]: the OCP (17)
//!   with constant back-offs α·σ_E(h_j) and α·σ_{KE}(g_j), a fraction α of robust tube MPC's
//!   tightening X ⊖ E, U ⊖ KE (E the RPI set for D ⊕ W), with z_0 = x_k, and the setpoint
//!   shift (20) with the scenario's estimator. Unlike robust tube MPC (whose nominal z_0 is
//!   free in x_k ⊖ E) and DS-RMPC (whose tubes grow with the step i), constant back-offs on a
//!   plan started at x_k come with no recursive feasibility argument: the larger α, the more
//!   often the OCP is infeasible and the fallback policy acts (the `infeas. QPs` column), here
//!   for α = 0.25, 0.5 and 1.
//! - The estimator [`MovingAverage`] is a [`DisturbanceEstimator`]: d̂_k is the mean of the last
//!   M one-step residuals x_j − A x_{j−1} − B u_{j−1} (M = 1 is the filter (22) with λ_f = 0).
//!   DS-RMPC runs with it as `dsrmpc_moving_average`.
//!
//! The table printed at the end: the largest and the mean per-step rate of realizations
//! violating a state constraint (k ≥ 1), the mean output offset over the last 10 steps, and the
//! steps whose OCP was infeasible, for 200 realizations of 40 steps.
//!
//! `cargo run --release --example custom_controller`

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};

use dsmpc::controller::{
    robust_tube, Controller, ControllerFamily, ControllerKind, Specification, TrackingDesign,
    TrackingMpc, TrackingSpec,
};
use dsmpc::design::{tube_feedback_design, DesignError, FeedbackDesign, Problem};
use dsmpc::display::Nums;
use dsmpc::estimator::DisturbanceEstimator;
use dsmpc::linalg::add_mat_vec;
use dsmpc::qp::QpBackend;
use dsmpc::scenario::Scenario;
use dsmpc::sim::{monte_carlo, ControllerFactory, MonteCarloOptions};
use dsmpc::study::{factory, stats_context};

/// Robust tube MPC's constant tightening scaled by `alpha`, on the plan z_0 = x_k, with the
/// disturbance estimated for the setpoint shift (20).
struct ScaledTube {
    alpha: f64,
}

impl ControllerFamily for ScaledTube {
    fn name(&self) -> &str {
        "scaled_tube"
    }

    fn label(&self) -> &str {
        "Scaled robust tube (example)"
    }

    /// The gain E is invariant for: robust tube MPC's.
    fn feedback(&self, problem: &Problem) -> Result<FeedbackDesign, DesignError> {
        tube_feedback_design(problem)
    }

    fn specify(
        &self,
        problem: &Problem,
        _fb: &FeedbackDesign,
    ) -> Result<Specification, DesignError> {
        // E for Δ = D ⊕ W and its supports σ_E(h_j), σ_{KE}(g_j) (for the same gain).
        let (e, sx, su) = robust_tube(problem)?;
        let s = &problem.controller;
        let steps = s.horizon + s.terminal.terminal_horizon + 1;
        let eta = sx * self.alpha;
        let mu = su * self.alpha;
        // The plan starts at x_k, so its first input is the applied one: no back-off at i = 0.
        let mut input_backoff = vec![mu.clone(); steps];
        input_backoff[0] = DVector::zeros(mu.len());
        Ok(Specification {
            tracking: TrackingSpec {
                state_backoff: vec![eta.clone(); steps],
                input_backoff,
                state_bar: eta,
                input_bar: mu,
                initial_set: None,
                first_step: false,
                estimate_disturbance: true,
                recursion: None,
            },
            tubes: None,
            rpi: Some(e),
            // No promise declared: none of the crate's guarantees is derived for this family.
            guarantees: Vec::new(),
        })
    }
}

/// d̂_k = (1/M') Σ of the last M' ≤ M residuals r_j = x_j − A x_{j−1} − B u_{j−1} (d̂ = 0 before
/// the first one). Its buffers are allocated once, in [`MovingAverage::new`].
struct MovingAverage {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    /// The last M residuals, column (count mod M) the oldest when full.
    residuals: DMatrix<f64>,
    count: usize,
    x_prev: DVector<f64>,
    u_prev: DVector<f64>,
    has_prev: bool,
    residual: DVector<f64>,
    d_hat: DVector<f64>,
}

impl MovingAverage {
    /// For the model (A, B) and a window of `window` ≥ 1 steps.
    fn new(a: &DMatrix<f64>, b: &DMatrix<f64>, window: usize) -> Self {
        let (n, m) = (a.nrows(), b.ncols());
        Self {
            a: a.clone(),
            b: b.clone(),
            residuals: DMatrix::zeros(n, window.max(1)),
            count: 0,
            x_prev: DVector::zeros(n),
            u_prev: DVector::zeros(m),
            has_prev: false,
            residual: DVector::zeros(n),
            d_hat: DVector::zeros(n),
        }
    }
}

impl DisturbanceEstimator for MovingAverage {
    fn reset(&mut self, _x0: &DVector<f64>) {
        self.count = 0;
        self.has_prev = false;
        self.d_hat.fill(0.0);
    }

    fn observe(&mut self, x: &DVector<f64>) -> &DVector<f64> {
        if self.has_prev {
            self.residual.copy_from(x);
            let r = self.residual.as_mut_slice();
            add_mat_vec(&self.a, self.x_prev.as_slice(), -1.0, r);
            add_mat_vec(&self.b, self.u_prev.as_slice(), -1.0, r);
            let window = self.residuals.ncols();
            self.residuals
                .set_column(self.count % window, &self.residual);
            self.count += 1;
            let filled = self.count.min(window);
            self.d_hat.fill(0.0);
            for j in 0..filled {
                self.d_hat += self.residuals.column(j);
            }
            self.d_hat /= filled as f64;
        }
        self.x_prev.copy_from(x);
        &self.d_hat
    }

    fn apply(&mut self, u: &DVector<f64>) {
        self.u_prev.copy_from(u);
        self.has_prev = true;
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut scenario = Scenario::default_dcdc()?;
    scenario.simulation.runs = 200;
    let problem = &scenario.problem;

    // Built-ins and the user's family take the same path (`TrackingDesign::from_family`).
    let dsrmpc = Arc::new(TrackingDesign::new(problem, ControllerKind::Dsrmpc)?);
    println!(
        "dsrmpc: eta_bar = {:.4}, mu_bar = {:.4} (Proposition 2, (15))",
        Nums(dsrmpc.state_bar.as_slice()),
        Nums(dsrmpc.input_bar.as_slice())
    );
    let mut scaled = Vec::new();
    for alpha in [0.25, 0.5, 1.0] {
        let family = ScaledTube { alpha };
        let design = Arc::new(TrackingDesign::from_family(problem, &family)?);
        println!(
            "{}: eta = {:.4}, mu = {:.4} (alpha = {alpha} of the robust tightening)",
            family.name(),
            Nums(design.state_bar.as_slice()),
            Nums(design.input_bar.as_slice())
        );
        scaled.push((alpha, design));
    }

    // DS-RMPC with the moving-average estimator in place of the scenario's Kalman estimator.
    let (a, b) = (problem.model.a().clone(), problem.model.b().clone());
    let with_average = {
        let design = dsrmpc.clone();
        ControllerFactory::new(
            "dsrmpc_moving_average",
            Arc::new(move || {
                let estimator = Box::new(MovingAverage::new(&a, &b, 5));
                Ok(Box::new(
                    TrackingMpc::builder(design.clone())
                        .backend(QpBackend::default())
                        .estimator(estimator)
                        .build()?,
                ) as Box<dyn Controller>)
            }),
        )
    };

    let mut factories = vec![factory(&dsrmpc, QpBackend::default()), with_average];
    for (alpha, design) in &scaled {
        // The family's name is the design's; several α in one study need one name each.
        let mut f = factory(design, QpBackend::default());
        f.name = format!("{}_{alpha}", design.name);
        factories.push(f);
    }
    let ctx = stats_context(&scenario)?;
    let result = monte_carlo(
        &factories,
        &scenario.plant,
        problem.model.c(),
        problem.model.d(),
        scenario.plant.noise_or(&problem.w),
        &scenario.simulation,
        &ctx,
        &MonteCarloOptions::default(),
        &|| {},
    )?;
    println!(
        "\n{} realizations x {} steps of the DC-DC converter (epsilon = {})",
        scenario.simulation.runs,
        scenario.simulation.steps,
        Nums(&problem.constraints.eps_x)
    );
    println!(
        "{:<22} {:>10} {:>11} {:>14} {:>12}",
        "controller", "max viol.", "viol. k>=1", "offset (last)", "infeas. QPs"
    );
    for (name, acc) in &result.accumulators {
        let st = acc.finish();
        let rates = &st.violation_rate_any[1..];
        let max = rates.iter().copied().fold(0.0, f64::max);
        let mean = rates.iter().sum::<f64>() / rates.len() as f64;
        println!(
            "{:<22} {:>9.1}% {:>10.1}% {:>+14.4} {:>12}",
            name,
            100.0 * max,
            100.0 * mean,
            st.mean_output_offset[0],
            st.infeasible_steps
        );
    }
    Ok(())
}
