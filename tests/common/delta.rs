//! Δ = D ⊕ W of a scenario whose D and W are boxes: its corners, and draws biased towards them
//! (the worst case the robust guarantees are about), for closed loops of the model.

use std::sync::Arc;

use dsmpc::controller::TrackingDesign;
use dsmpc::qp::{ActiveSetQp, QpSolver, QpStatus};
use dsmpc::scenario::Scenario;
use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The lower and upper corners of the box D ⊕ W and its 2^n vertices.
pub fn delta_box(s: &Scenario) -> (DVector<f64>, DVector<f64>, Vec<DVector<f64>>) {
    let d = s.problem.d_set.bounding_box().unwrap();
    let w = s.problem.w.set().bounding_box().unwrap();
    let lo = d.lower() + w.lower();
    let hi = d.upper() + w.upper();
    let n = lo.len();
    let verts = (0..1usize << n)
        .map(|mask| DVector::from_fn(n, |i, _| if mask >> i & 1 == 1 { hi[i] } else { lo[i] }))
        .collect();
    (lo, hi, verts)
}

/// A point of the box [lo, hi], each coordinate mostly near one of its ends.
pub fn near_corners(rng: &mut impl Rng, lo: &DVector<f64>, hi: &DVector<f64>) -> DVector<f64> {
    DVector::from_fn(lo.len(), |i, _| {
        let t: f64 = rng.random::<f64>().powf(0.2);
        if rng.random::<bool>() {
            lo[i] + (hi[i] - lo[i]) * t
        } else {
            hi[i] - (hi[i] - lo[i]) * t
        }
    })
}

/// Runs closed loops of the model with δ ∈ Δ, towards the output `setpoint`, and calls `check(x, y*, θ)` at each feasible step;
/// returns (feasible steps, infeasible steps).
pub fn closed_loops(
    s: &Scenario,
    d: &Arc<TrackingDesign>,
    runs: usize,
    setpoint: f64,
    mut check: impl FnMut(&DVector<f64>, &DVector<f64>, &DVector<f64>),
) -> (usize, usize) {
    let (lo, hi, _) = delta_box(s);
    let model = &s.problem.model;
    let (n, m) = (model.n_states(), model.n_inputs());
    let mut solver = ActiveSetQp::new(&d.qp.hessian, &d.qp.a, Default::default()).unwrap();
    let mut theta = DVector::zeros(d.target().dim());
    let sp = DVector::from_element(1, setpoint);
    d.target().theta_into(&sp, &mut theta);
    let (mut feasible, mut infeasible) = (0, 0);
    for r in 0..runs {
        let mut rng = ChaCha8Rng::seed_from_u64(r as u64);
        let mut x = s.simulation.x0.clone();
        for _ in 0..40 {
            let mut p = DVector::zeros(n + theta.len());
            p.rows_mut(0, n).copy_from(&x);
            p.rows_mut(n, theta.len()).copy_from(&theta);
            let mut q = DVector::zeros(d.qp.n_variables());
            let mut b = DVector::zeros(d.qp.n_constraints());
            d.qp.online_data(&p, &mut q, &mut b);
            let mut y = DVector::zeros(d.qp.n_variables());
            let u = if solver.solve(&q, &b, &mut y) == QpStatus::Solved {
                feasible += 1;
                check(&x, &y, &theta);
                &d.feedback.k * &x + y.rows(d.c_offset, m)
            } else {
                infeasible += 1;
                // Keep the loop going with the saturated LQR input.
                (&d.feedback.k * &x).map(|v| v.clamp(-0.8, 0.8))
            };
            // δ mostly near the corners of Δ (the worst case the guarantees are about).
            let delta = near_corners(&mut rng, &lo, &hi);
            x = model.a() * &x + model.b() * &u + delta;
        }
    }
    (feasible, infeasible)
}
