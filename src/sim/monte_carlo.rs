//! Monte Carlo studies: many realizations in parallel, each with its own seeded generator, so
//! that results do not depend on the number of threads.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::closed_loop::{simulate, Realization, SimulationSettings};
use super::monitor::TighteningMonitor;
use super::statistics::{ControllerAccumulator, StatsContext};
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
    /// The check of the controller's stochastic back-offs against the plant's drawn noise
    /// (controllers with tubes; `None`: not monitored).
    pub tightening: Option<Arc<TighteningMonitor>>,
}

impl ControllerFactory {
    /// A factory named `name` making controllers with `make`, without a tightening monitor.
    pub fn new(
        name: impl Into<String>,
        make: Arc<dyn Fn() -> Result<Box<dyn Controller>, ControllerError> + Send + Sync>,
    ) -> Self {
        Self {
            name: name.into(),
            make,
            tightening: None,
        }
    }
}

impl std::fmt::Debug for ControllerFactory {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControllerFactory")
            .field("name", &self.name)
            .finish()
    }
}

/// A flag that stops a running study (set from a Ctrl-C handler or another thread). Clones
/// share the flag; two flags are equal when they are the same flag.
#[derive(Debug, Clone, Default)]
pub struct CancelFlag(Arc<AtomicBool>);

impl CancelFlag {
    /// A new, unset flag.
    pub fn new() -> Self {
        Self::default()
    }
    /// Asks the study to stop: realizations not yet started are not run.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
    /// Whether [`Self::cancel`] was called.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

impl PartialEq for CancelFlag {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}

impl Eq for CancelFlag {}

/// What a Monte Carlo study keeps.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MonteCarloOptions {
    /// Realizations with index below this are kept whole (for trajectories.csv and figures);
    /// all others only enter the streaming statistics.
    pub keep: usize,
    /// Run only realizations r with r mod count = index: `(index, count)`, with
    /// 0 ≤ index < count ≤ runs ([`check_shard`]; [`crate::study::StudyBuilder::run`] refuses
    /// any other shard, [`monte_carlo`] runs no realization of it).
    pub shard: Option<(usize, usize)>,
    /// Stops the study when set: the result then says [`MonteCarloResult::interrupted`].
    pub cancel: Option<CancelFlag>,
    /// Whether a study of controllers asked for by name may leave out those that cannot be
    /// run (their reasons go to [`crate::study::Study::skipped`]). Default false: the study is
    /// refused with [`crate::Error::NotRun`]. Controllers chosen by default (no names) are
    /// always skipped with their reasons.
    pub allow_skip: bool,
}

impl Default for MonteCarloOptions {
    fn default() -> Self {
        Self {
            keep: 1000,
            shard: None,
            cancel: None,
            allow_skip: false,
        }
    }
}

/// The result of a Monte Carlo study.
#[derive(Debug, Clone)]
pub struct MonteCarloResult {
    /// (controller name, kept realizations in realization order).
    pub controllers: Vec<(String, Vec<Realization>)>,
    /// (controller name, streaming statistics of every realization run).
    pub accumulators: Vec<(String, ControllerAccumulator)>,
    /// Global indices r of the kept realizations, in order (for a shard I/N, r ≡ I mod N).
    pub kept_runs: Vec<usize>,
    /// The study was stopped by [`MonteCarloOptions::cancel`] before every realization ran;
    /// the statistics then cover only those that did.
    pub interrupted: bool,
    /// Realizations run (all of the shard's unless interrupted).
    pub runs_done: usize,
    /// Realizations the study or shard had to run: [`shard_share`].
    pub runs_expected: usize,
}

/// A shard (I, N) that does not split a study: [`check_shard`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ShardError {
    /// Not 0 ≤ I < N. The front ends word the expected form in their own syntax (`I/N` on
    /// the command line, `(I, N)` in Python).
    #[error("expected 0 <= I < N, got ({index}, {count})")]
    Index {
        /// I.
        index: usize,
        /// N.
        count: usize,
    },
    /// More shards than realizations: some shard would run none, and its part of the study
    /// would be empty.
    #[error(
        "N = {count} shards exceed the {runs} realizations: shard {runs} would be empty (N <= runs)"
    )]
    TooMany {
        /// N.
        count: usize,
        /// The study's realizations.
        runs: usize,
    },
}

/// Checks shard `index` of `count` for a study of `runs` realizations: 0 ≤ index < count ≤
/// runs, so that every shard runs at least one realization.
pub fn check_shard(index: usize, count: usize, runs: usize) -> Result<(), ShardError> {
    if count == 0 || index >= count {
        return Err(ShardError::Index { index, count });
    }
    if count > runs {
        return Err(ShardError::TooMany { count, runs });
    }
    Ok(())
}

/// The number of realizations of shard `index` of `count` among `runs`: those r < runs with
/// r ≡ index (mod count). A count of 0 is read as 1 (no sharding).
pub fn shard_share(runs: usize, index: usize, count: usize) -> usize {
    let count = count.max(1);
    if index >= count {
        return 0;
    }
    runs / count + usize::from(index < runs % count)
}

/// The generator of realization `run`: ChaCha8 seeded with `seed`, on stream `run`.
pub fn realization_rng(seed: u64, run: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(run);
    rng
}

/// The disturbance sequence w_0..w_{T−1} (n × steps) of realization `run`: drawn from
/// [`realization_rng`]`(seed, run)`, the same for every controller.
pub fn disturbance_sequence(
    w: &StochasticDisturbance,
    seed: u64,
    run: u64,
    steps: usize,
) -> DMatrix<f64> {
    let n = w.dim();
    let mut rng = realization_rng(seed, run);
    let mut ws = DMatrix::zeros(n, steps);
    let mut wk = DVector::zeros(n);
    for k in 0..steps {
        w.sample(&mut rng, &mut wk);
        ws.set_column(k, &wk);
    }
    ws
}

type Partial = (Vec<ControllerAccumulator>, Vec<(usize, Vec<Realization>)>);

/// Runs the realizations of every controller on the same disturbance sequences
/// (realization r draws its w_0..w_{T−1} from [`realization_rng`]`(seed, r)`), in parallel,
/// folding each into streaming statistics (exact under regrouping, so the result does not
/// depend on the number of threads) and keeping the first `options.keep` whole.
/// `progress` is called once per finished realization.
#[allow(clippy::too_many_arguments)]
pub fn monte_carlo(
    factories: &[ControllerFactory],
    plant: &Plant,
    c: &DMatrix<f64>,
    d: &DMatrix<f64>,
    w: &StochasticDisturbance,
    settings: &SimulationSettings,
    ctx: &StatsContext,
    options: &MonteCarloOptions,
    progress: &(dyn Fn() + Sync),
) -> Result<MonteCarloResult, ControllerError> {
    let nf = factories.len();
    let (si, sn) = options.shard.unwrap_or((0, 1));
    let done = AtomicUsize::new(0);
    let expected = shard_share(settings.runs, si, sn);
    let empty = || -> Partial { (vec![ControllerAccumulator::default(); nf], Vec::new()) };
    // Controllers are made once per rayon job and reset per realization (a reset instance
    // behaves exactly like a fresh one), so their setup cost is not paid per realization.
    type Slots = Vec<Option<Box<dyn Controller>>>;
    let partial: Result<Partial, ControllerError> = (0..settings.runs)
        .into_par_iter()
        .filter(|r| r % sn.max(1) == si)
        // Checked as each realization is about to start: after a cancel, the ones running
        // finish and no new one starts.
        .filter(|_| {
            !options
                .cancel
                .as_ref()
                .is_some_and(CancelFlag::is_cancelled)
        })
        .map_init(
            || -> Slots { (0..nf).map(|_| None).collect() },
            |slots: &mut Slots, r| -> Result<(usize, Vec<Realization>), ControllerError> {
                let ws = disturbance_sequence(w, settings.seed, r as u64, settings.steps);
                let mut out = Vec::with_capacity(nf);
                for (f, slot) in factories.iter().zip(slots.iter_mut()) {
                    if slot.is_none() {
                        *slot = Some((f.make)()?);
                    }
                    if let Some(ctrl) = slot.as_mut() {
                        out.push(simulate(ctrl.as_mut(), plant, c, d, settings, &ws)?);
                    }
                }
                progress();
                done.fetch_add(1, Ordering::Relaxed);
                Ok((r, out))
            },
        )
        .try_fold(empty, |mut acc, item| {
            let (r, reals) = item?;
            for ((a, real), f) in acc.0.iter_mut().zip(reals.iter()).zip(factories) {
                a.add(real, ctx);
                if let Some(mon) = &f.tightening {
                    a.add_tightening(real, mon);
                }
            }
            if r < options.keep {
                acc.1.push((r, reals));
            }
            Ok(acc)
        })
        .try_reduce(empty, |mut a, b| {
            for (x, y) in a.0.iter_mut().zip(b.0.iter()) {
                x.merge(y);
            }
            a.1.extend(b.1);
            Ok(a)
        });
    let (accs, mut kept) = partial?;
    kept.sort_by_key(|(r, _)| *r);
    let mut controllers: Vec<(String, Vec<Realization>)> = factories
        .iter()
        .map(|f| (f.name.clone(), Vec::with_capacity(kept.len())))
        .collect();
    let kept_runs = kept.iter().map(|(r, _)| *r).collect();
    for (_, run) in kept {
        for (i, real) in run.into_iter().enumerate() {
            controllers[i].1.push(real);
        }
    }
    Ok(MonteCarloResult {
        controllers,
        accumulators: factories.iter().map(|f| f.name.clone()).zip(accs).collect(),
        kept_runs,
        runs_done: done.load(Ordering::Relaxed),
        runs_expected: expected,
        interrupted: done.load(Ordering::Relaxed) < expected,
    })
}
