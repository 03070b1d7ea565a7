//! One closed-loop realization.

use std::time::Duration;

use nalgebra::{DMatrix, DVector};

use crate::controller::{Controller, ControllerError, StepStatus};
use crate::plant::{schedule_value, Plant, ScheduleEntry};

/// Settings of a simulation (scenario table `[simulation]`).
#[derive(Debug, Clone)]
pub struct SimulationSettings {
    /// x_0.
    pub x0: DVector<f64>,
    /// Steps T per realization.
    pub steps: usize,
    /// Number of realizations.
    pub runs: usize,
    /// Base seed; realization r draws from a ChaCha8 stream (seed, r).
    pub seed: u64,
    /// The desired setpoint s_k^des (piecewise constant; zero before the first entry).
    pub reference: Vec<ScheduleEntry>,
}

impl SimulationSettings {
    /// s_k^des at step k, written into `out`.
    pub fn setpoint_into(&self, k: usize, out: &mut DVector<f64>) {
        match schedule_value(&self.reference, k) {
            Some(v) => {
                for (o, x) in out.iter_mut().zip(v.iter()) {
                    *o = *x;
                }
            }
            None => out.fill(0.0),
        }
    }
}

/// One realization's trajectories.
#[derive(Debug, Clone)]
pub struct Realization {
    /// x_0..x_T (T+1 columns of an n × (T+1) matrix).
    pub states: DMatrix<f64>,
    /// u_0..u_{T−1} (m × T).
    pub inputs: DMatrix<f64>,
    /// y_k = C x_k + D u_k for k < T, and y_T = C x_T + D u_{T−1} (p × (T+1)).
    pub outputs: DMatrix<f64>,
    /// Desired setpoints s_k^des (p × (T+1)).
    pub setpoints: DMatrix<f64>,
    /// The plans' nominal initial states z_0 (n × T) of a controller that has them
    /// ([`crate::controller::Controller::nominal_state`]); NaN at the steps without one (the
    /// fallback acted). `None` for controllers whose plan starts at x_k.
    pub nominal: Option<DMatrix<f64>>,
    /// The plant's process noise w_0..w_{T−1} (n × T) the realization drew.
    pub disturbances: DMatrix<f64>,
    /// Whether step k used the fallback policy.
    pub fallback: Vec<bool>,
    /// Steps whose fallback input had to be clipped into U (the projection failed).
    pub clipped_inputs: usize,
    /// Step times.
    pub step_times: Vec<Duration>,
}

/// Runs one closed loop of `steps` steps with the disturbance sequence `w` (n × steps) on the
/// true plant, the controller seeing only the state.
pub fn simulate(
    controller: &mut dyn Controller,
    plant: &Plant,
    c: &DMatrix<f64>,
    d: &DMatrix<f64>,
    settings: &SimulationSettings,
    w: &DMatrix<f64>,
) -> Result<Realization, ControllerError> {
    let n = plant.a.nrows();
    let m = plant.b.ncols();
    let p = c.nrows();
    let t = settings.steps;
    let mut states = DMatrix::zeros(n, t + 1);
    let mut inputs = DMatrix::zeros(m, t);
    let mut outputs = DMatrix::zeros(p, t + 1);
    let mut setpoints = DMatrix::zeros(p, t + 1);
    let mut fallback = Vec::with_capacity(t);
    let mut clipped_inputs = 0usize;
    let mut nominal: Option<DMatrix<f64>> = None;
    let mut step_times = Vec::with_capacity(t);
    let mut x = settings.x0.clone();
    let mut xn = DVector::zeros(n);
    let mut u = DVector::zeros(m);
    let mut s = DVector::zeros(p);
    let mut wk = DVector::zeros(n);
    let mut y = DVector::zeros(p);
    controller.reset(&x)?;
    for k in 0..t {
        states.set_column(k, &x);
        settings.setpoint_into(k, &mut s);
        setpoints.set_column(k, &s);
        // A diverged loop (a non-finite state) gets the controller's safe input and goes on,
        // so that the statistics count the divergence; the step counts as a fallback.
        let t_step = std::time::Instant::now();
        match controller.step(&x, &s, &mut u) {
            Ok(rep) => {
                fallback.push(rep.status == StepStatus::Fallback);
                clipped_inputs += usize::from(rep.input_clipped);
                step_times.push(rep.solve_time);
            }
            Err(crate::controller::ControllerError::NonFiniteMeasurement { .. }) => {
                fallback.push(true);
                step_times.push(t_step.elapsed());
            }
            Err(e) => return Err(e),
        }
        inputs.set_column(k, &u);
        if let Some(z) = controller.nominal_state() {
            nominal
                .get_or_insert_with(|| DMatrix::from_element(n, t, f64::NAN))
                .set_column(k, z);
        }
        y.gemv(1.0, c, &x, 0.0);
        y.gemv(1.0, d, &u, 1.0);
        outputs.set_column(k, &y);
        wk.copy_from(&w.column(k));
        plant.step(&x, &u, k, &wk, &mut xn);
        std::mem::swap(&mut x, &mut xn);
    }
    states.set_column(t, &x);
    settings.setpoint_into(t, &mut s);
    setpoints.set_column(t, &s);
    y.gemv(1.0, c, &x, 0.0);
    if t > 0 {
        y.gemv(1.0, d, &u, 1.0);
    }
    outputs.set_column(t, &y);
    Ok(Realization {
        states,
        inputs,
        outputs,
        setpoints,
        nominal,
        disturbances: w.columns(0, t).into_owned(),
        fallback,
        clipped_inputs,
        step_times,
    })
}
