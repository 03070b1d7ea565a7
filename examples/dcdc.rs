//! The DC-DC converter of Section 5 built from code, without a scenario file: design DS-RMPC,
//! run one closed loop step by step on the true plant, print the trajectory.
//!
//! `cargo run --release --example dcdc`

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use dsmpc::controller::{Controller, ControllerKind, TrackingDesign, TrackingMpc};
use dsmpc::design::{Constraints, ControllerSettings, Problem};
use dsmpc::model::LinearModel;
use dsmpc::plant::{Plant, ScheduleEntry};
use dsmpc::sets::BoxSet;
use dsmpc::uncertainty::{DisturbanceSet, MismatchBound, StochasticDisturbance, StochasticKind};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let v = |x: &[f64]| DVector::from_column_slice(x);
    let model = LinearModel::new(
        DMatrix::from_row_slice(2, 2, &[0.98, 0.0075, -0.143, 0.976]),
        DMatrix::from_row_slice(2, 1, &[4.778, 0.115]),
        DMatrix::from_row_slice(1, 2, &[0.0, 1.0]),
        DMatrix::zeros(1, 1),
    )?;
    // D from the stated mismatch over the operating region |x_i| <= 3, |u| <= 0.8.
    let d_box = MismatchBound {
        delta_a: DMatrix::identity(2, 2) * 0.02,
        delta_b: DMatrix::from_row_slice(2, 1, &[0.02, 0.0]),
        delta_a_radius: DMatrix::zeros(2, 2),
        delta_b_radius: DMatrix::zeros(2, 1),
        persistent: BoxSet::new(v(&[0.0, 0.0]), v(&[0.1, 0.1]))?,
        state_region: BoxSet::new(v(&[-3.0, -3.0]), v(&[3.0, 3.0]))?,
        input_region: BoxSet::new(v(&[-0.8]), v(&[0.8]))?,
    }
    .to_box()?;
    let w = StochasticDisturbance::new(
        DisturbanceSet::Box(BoxSet::new(v(&[-0.1, -0.1]), v(&[0.1, 0.1]))?),
        StochasticKind::TruncatedGaussian {
            covariance: DMatrix::identity(2, 2) * 0.2,
        },
        "w",
    )?;
    // Each constructor checks its values and names the input in its error (docs/errors.md).
    let constraints = Constraints::new(
        DMatrix::identity(2, 2),
        v(&[2.0, 3.0]),
        vec![0.2, 0.2],
        DMatrix::from_row_slice(2, 1, &[1.0, -1.0]),
        v(&[0.8, 0.8]),
        0.2,
    )?;
    let settings = ControllerSettings::new(
        5,
        DMatrix::from_diagonal(&v(&[1.0, 10.0])),
        DMatrix::identity(1, 1),
    )?;
    let problem = Problem::new(
        model,
        DisturbanceSet::Box(d_box),
        w.clone(),
        constraints,
        settings,
    )?;
    let design = Arc::new(TrackingDesign::new(&problem, ControllerKind::Dsrmpc)?);
    println!("K = {}", design.feedback.k);
    let mut ctrl = TrackingMpc::new(design)?;
    let plant = Plant {
        a: DMatrix::from_row_slice(2, 2, &[1.0, 0.0075, -0.143, 0.996]),
        b: DMatrix::from_row_slice(2, 1, &[4.798, 0.115]),
        persistent: vec![ScheduleEntry {
            from_step: 5,
            value: vec![0.1, 0.1],
        }],
        // The model's noise (what the controller assumes).
        noise: None,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut x = v(&[2.5, 2.8]);
    let setpoint = v(&[0.0]);
    let (mut u, mut wk, mut xn) = (DVector::zeros(1), DVector::zeros(2), DVector::zeros(2));
    ctrl.reset(&x)?;
    println!("{:>3} {:>9} {:>9} {:>9}", "k", "x1", "x2", "u");
    for k in 0..40 {
        ctrl.step(&x, &setpoint, &mut u)?;
        println!("{k:>3} {:>9.4} {:>9.4} {:>9.4}", x[0], x[1], u[0]);
        w.sample(&mut rng, &mut wk);
        plant.step(&x, &u, k, &wk, &mut xn);
        std::mem::swap(&mut x, &mut xn);
    }
    Ok(())
}
