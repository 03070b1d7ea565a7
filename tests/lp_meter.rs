//! The LPs a design reports are its own: the same whether it is designed alone or beside
//! other designs in parallel, and whatever else solves LPs in the process meanwhile (the
//! design text once printed the process's counters, which depended on what ran before).

use dsmpc::controller::{ControllerKind, TrackingDesign};
use dsmpc::scenario::Scenario;
use dsmpc::sets::{metered, solve_lp, LpStatistics};
use nalgebra::{dmatrix, dvector};

#[test]
fn a_designs_lp_count_is_its_own() {
    let problem = Scenario::default_dcdc().expect("dcdc").problem;
    let alone: Vec<LpStatistics> = ControllerKind::ALL
        .iter()
        .map(|&k| TrackingDesign::new(&problem, k).expect("design").timings.lp)
        .collect();
    assert!(alone.iter().all(|lp| lp.solved > 0), "{alone:?}");
    // Other LPs on other threads while the designs run in parallel.
    let noise = std::thread::spawn(|| {
        for _ in 0..2000 {
            let _ = solve_lp(
                &dvector![-1.0, -1.0],
                &dmatrix![1.0, 0.0; 0.0, 1.0; -1.0, 0.0; 0.0, -1.0],
                &dvector![1.0, 1.0, 1.0, 1.0],
            );
        }
    });
    let together: Vec<LpStatistics> = TrackingDesign::new_many(&problem, &ControllerKind::ALL)
        .into_iter()
        .map(|d| d.expect("design").timings.lp)
        .collect();
    noise.join().expect("noise thread");
    assert_eq!(alone, together);
}

#[test]
fn a_nested_meter_keeps_its_lps_from_the_outer_one() {
    let lp = || solve_lp(&dvector![-1.0], &dmatrix![1.0; -1.0], &dvector![1.0, 1.0]).expect("lp");
    let ((_, inner), outer) = metered(|| {
        lp();
        metered(|| {
            lp();
            lp();
        })
    });
    assert_eq!((outer.solved, inner.solved), (1, 2));
    // After the meters close, nothing counts in them.
    let (_, after) = metered(|| ());
    assert_eq!(after.solved, 0);
}
