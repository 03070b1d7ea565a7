//! The online step allocates nothing: a counting global allocator watches 200 steps of every
//! controller with the active-set backend (after one warm-up step), and of DS-RMPC with a user's
//! estimator.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use nalgebra::DVector;

use dsmpc::controller::{Controller, ControllerKind, TrackingDesign, TrackingMpc};
use dsmpc::qp::QpBackend;
use dsmpc::scenario::Scenario;

#[path = "common/estimators.rs"]
mod estimators;
use estimators::MovingAverage;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn online_step_allocates_nothing() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc_small_d.toml");
    let s = Scenario::from_file(std::path::Path::new(path)).unwrap();
    let (a, b) = (s.problem.model.a(), s.problem.model.b());
    // Every built-in with the estimator of its design, and DS-RMPC with a user's estimator
    // (the same trait object path).
    let cases = ControllerKind::EVERY
        .into_iter()
        .map(|k| (k, false))
        .chain([(ControllerKind::Dsrmpc, true)]);
    for (kind, user_estimator) in cases {
        let d = Arc::new(TrackingDesign::new(&s.problem, kind).unwrap());
        let mut c = if user_estimator {
            let e = Box::new(MovingAverage::new(a, b, 4));
            TrackingMpc::builder(d)
                .backend(QpBackend::default())
                .estimator(e)
                .build()
                .unwrap()
        } else {
            TrackingMpc::new(d).unwrap()
        };
        let sp = DVector::from_vec(vec![0.0]);
        let mut u = DVector::zeros(1);
        let states: Vec<DVector<f64>> = (0..200)
            .map(|i| {
                let t = i as f64 * 0.1;
                DVector::from_vec(vec![1.5 * t.cos() + 0.3, 1.2 * t.sin()])
            })
            .collect();
        c.reset(&states[0]).expect("reset");
        c.step(&states[0], &sp, &mut u).unwrap();
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        // The counter is live: building the design and the states allocated.
        assert!(before > 0);
        let mut optimal = 0;
        for x in &states {
            let r = c.step(x, &sp, &mut u).unwrap();
            optimal += (r.status == dsmpc::controller::StepStatus::Optimal) as usize;
        }
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert_eq!(
            optimal,
            states.len(),
            "{kind:?} (user estimator: {user_estimator}): every step should be solved"
        );
        assert_eq!(
            after - before,
            0,
            "{kind:?} (user estimator: {user_estimator}): {} allocations in 200 steps",
            after - before
        );
    }
}
