//! Closed-loop simulation, Monte Carlo studies (rayon) and their statistics.

mod closed_loop;
mod data;
mod excitation;
mod monitor;
mod monte_carlo;
pub mod sketch;
mod statistics;

pub use closed_loop::{simulate, Realization, SimulationSettings};
pub use data::{read_data_file, read_identification_csv, DataError, MAX_DATA_BYTES};
pub use excitation::{
    experiment_scales, simulate_closed_loop, simulate_open_loop, write_identification_csv,
    ExcitationError, ExcitationField, ExcitationKind, ExcitationSettings, IdentificationData,
    MAX_EXPERIMENT_STATE,
};
pub use monitor::{NoiseMonitor, TighteningMonitor};
pub use monte_carlo::{
    check_shard, disturbance_sequence, monte_carlo, realization_rng, shard_share, CancelFlag,
    ControllerFactory, MonteCarloOptions, MonteCarloResult, ShardError,
};
pub use statistics::{
    output_scales, ControllerAccumulator, ControllerStatistics, MismatchMonitor, RegionMonitor,
    SolveTimeStats, StatsContext, HARD_INPUT_TOLERANCE, MISMATCH_TOLERANCE,
};
