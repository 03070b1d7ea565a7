//! Helpers shared by the benchmarks.

use std::sync::{Arc, Mutex};

use nalgebra::DVector;

use dsmpc::controller::{Controller, TrackingDesign, TrackingMpc};
use dsmpc::qp::{ActiveSetQp, ActiveSetSettings, QpSolver, QpStatus};

/// The active-set solver alone (no Clarabel backup), logging each solve's status and
/// iteration count.
struct CountingActiveSet {
    inner: ActiveSetQp,
    log: Arc<Mutex<Vec<(QpStatus, usize)>>>,
}

impl QpSolver for CountingActiveSet {
    fn solve(&mut self, q: &DVector<f64>, b: &DVector<f64>, y: &mut DVector<f64>) -> QpStatus {
        let st = self.inner.solve(q, b, y);
        self.log.lock().unwrap().push((st, self.inner.iterations()));
        st
    }
    fn n_variables(&self) -> usize {
        self.inner.n_variables()
    }
    fn n_constraints(&self) -> usize {
        self.inner.n_constraints()
    }
}

/// Three passes of the active-set solver alone over the sequence: how many solves it does not
/// finish (those go to the Clarabel backup in `TrackingMpc::builder`), and the mean and
/// largest iteration counts.
pub fn active_set_report(
    design: &Arc<TrackingDesign>,
    states: &[DVector<f64>],
    setpoints: &[DVector<f64>],
) -> String {
    let log = Arc::new(Mutex::new(Vec::new()));
    let inner = ActiveSetQp::new(
        &design.qp.hessian,
        &design.qp.a,
        ActiveSetSettings::default(),
    )
    .expect("active-set setup");
    let solver = CountingActiveSet {
        inner,
        log: log.clone(),
    };
    let mut ctrl = TrackingMpc::builder(design.clone())
        .solver(Box::new(solver))
        .build()
        .expect("setup");
    let mut u = DVector::zeros(design.problem().model.n_inputs());
    ctrl.reset(&states[0]).expect("reset");
    // Three passes, like the benchmark's cycling (the estimator state carries over).
    for _ in 0..3 {
        for (x, s) in states.iter().zip(setpoints) {
            ctrl.step(x, s, &mut u).expect("step");
        }
    }
    let log = log.lock().unwrap();
    let count = |st: QpStatus| log.iter().filter(|(s, _)| *s == st).count();
    let iters: Vec<usize> = log.iter().map(|(_, i)| *i).collect();
    format!(
        "active-set alone: {} solves, {} infeasible, {} failed (-> Clarabel backup), iterations mean {:.1} max {}",
        log.len(),
        count(QpStatus::Infeasible),
        count(QpStatus::Failed),
        iters.iter().sum::<usize>() as f64 / iters.len().max(1) as f64,
        iters.iter().max().copied().unwrap_or(0)
    )
}
