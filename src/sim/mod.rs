//! Closed-loop simulation, Monte Carlo studies (rayon) and their statistics.

mod closed_loop;
mod monte_carlo;
mod statistics;

pub use closed_loop::{simulate, Realization, SimulationSettings};
pub use monte_carlo::{monte_carlo, realization_rng, ControllerFactory, MonteCarloResult};
pub use statistics::{ControllerStatistics, SolveTimeStats, HARD_INPUT_TOLERANCE};
