//! Monte Carlo studies: many realizations in parallel, each with its own seeded generator, so
//! that results do not depend on the number of threads.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::closed_loop::{simulate, Realization, SimulationSettings};
use crate::controller::{Controller, ControllerError};
use crate::plant::Plant;
use crate::uncertainty::StochasticDisturbance;

/// Makes fresh controller instances (one per realization).
#[derive(Clone)]
pub struct ControllerFactory {
    /// The controller's name in reports.
    pub name: String,
    /// The constructor.
    pub make: Arc<dyn Fn() -> Result<Box<dyn Controller>, ControllerError> + Send + Sync>,
}

impl std::fmt::Debug for ControllerFactory {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControllerFactory")
            .field("name", &self.name)
            .finish()
    }
}

/// All realizations of every controller, in realization order.
#[derive(Debug, Clone)]
pub struct MonteCarloResult {
    /// (controller name, realizations).
    pub controllers: Vec<(String, Vec<Realization>)>,
}

/// The generator of realization `run`: ChaCha8 seeded with `seed`, on stream `run`.
pub fn realization_rng(seed: u64, run: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(run);
    rng
}

/// Runs `settings.runs` realizations of every controller on the same disturbance sequences
/// (realization r draws its w_0..w_{T−1} from [`realization_rng`]`(seed, r)`), in parallel.
/// `progress` is called once per finished realization.
pub fn monte_carlo(
    factories: &[ControllerFactory],
    plant: &Plant,
    c: &DMatrix<f64>,
    d: &DMatrix<f64>,
    w: &StochasticDisturbance,
    settings: &SimulationSettings,
    progress: &(dyn Fn() + Sync),
) -> Result<MonteCarloResult, ControllerError> {
    let n = plant.a.nrows();
    let per_run: Result<Vec<Vec<Realization>>, ControllerError> = (0..settings.runs)
        .into_par_iter()
        .map(|r| {
            let mut rng = realization_rng(settings.seed, r as u64);
            let mut ws = DMatrix::zeros(n, settings.steps);
            let mut wk = DVector::zeros(n);
            for k in 0..settings.steps {
                w.sample(&mut rng, &mut wk);
                ws.set_column(k, &wk);
            }
            let mut out = Vec::with_capacity(factories.len());
            for f in factories {
                let mut ctrl = (f.make)()?;
                out.push(simulate(ctrl.as_mut(), plant, c, d, settings, &ws)?);
            }
            progress();
            Ok(out)
        })
        .collect();
    let per_run = per_run?;
    let mut controllers: Vec<(String, Vec<Realization>)> = factories
        .iter()
        .map(|f| (f.name.clone(), Vec::with_capacity(settings.runs)))
        .collect();
    for run in per_run {
        for (i, real) in run.into_iter().enumerate() {
            controllers[i].1.push(real);
        }
    }
    Ok(MonteCarloResult { controllers })
}
