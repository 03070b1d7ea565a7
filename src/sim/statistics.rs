//! Statistics of a Monte Carlo study, per controller.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::closed_loop::Realization;
use super::monitor::{NoiseMonitor, TighteningMonitor};
use super::sketch::{ExactSum, QuantileSketch};
use crate::design::Constraints;
use crate::plant::{schedule_value, ScheduleEntry};
use crate::target::TargetCalculator;
use crate::uncertainty::DisturbanceSet;

/// A hard input constraint counts as violated when
/// `G_i u > g_i + HARD_INPUT_TOLERANCE · (|g_i| + ‖G_i‖₁ ‖u‖_∞)` (the QP solvers satisfy
/// constraints to about 1e-10 of that magnitude). Relative, so that a violation is seen in any
/// units: an absolute 1e-8 was 12 times the input bound of DC-DC stated in units of 1e-9
///.
pub const HARD_INPUT_TOLERANCE: f64 = 1e-8;

/// Per-step series: one vector per step.
type Series = Vec<Vec<f64>>;

/// Median and 99th percentile of the step times, in microseconds (streaming, 0.5%).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct SolveTimeStats {
    /// Median.
    pub median: f64,
    /// 99th percentile.
    pub p99: f64,
}

/// What `summary.json` reports for one controller (keys are an interface).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ControllerStatistics {
    /// Per state row j, per step k = 0..T: the fraction of realizations with h_j'x_k > f_j
    /// (the given rows, then those of D's operating region, as in the design's `state_rows`).
    pub violation_rate: Vec<Vec<f64>>,
    /// Per step: the fraction violating any given state constraint (the region's rows are
    /// counted in `violation_rate` and `region_outside_rate`).
    pub violation_rate_any: Vec<f64>,
    /// Per step k: the fraction of realizations that violated some state constraint at least
    /// once in steps 1..=k (the paper's "95% in the first 8 steps" reads as this at k = 8).
    pub violated_by_step: Vec<f64>,
    /// Mean state per step k = 0..T.
    pub mean_state: Vec<Vec<f64>>,
    /// Mean of the plans' nominal initial states z_0 per step (n per step; k = 0..T−1), for
    /// controllers with a nominal trajectory (robust tube MPC: its tube is centred there);
    /// empty for the others, NaN at a step where no realization had an optimal plan.
    #[serde(default)]
    pub mean_nominal_state: Vec<Vec<f64>>,
    /// Per step k < T, the realizations whose plan at k was optimal, i.e. that had a z_0
    /// (`mean_nominal_state` averages over these; where it is 0, the step's entry is null).
    #[serde(default)]
    pub nominal_count: Vec<u64>,
    /// Mean output per step k = 0..T.
    pub mean_output: Vec<Vec<f64>>,
    /// Mean input per step k = 0..T−1.
    pub mean_input: Vec<Vec<f64>>,
    /// 5% quantile of the states per step (streaming, relative accuracy 0.5%).
    pub q05_state: Vec<Vec<f64>>,
    /// 95% quantile of the states per step.
    pub q95_state: Vec<Vec<f64>>,
    /// 5% quantile of the outputs per step.
    pub q05_output: Vec<Vec<f64>>,
    /// 95% quantile of the outputs per step.
    pub q95_output: Vec<Vec<f64>>,
    /// 5% quantile of the inputs per step.
    pub q05_input: Vec<Vec<f64>>,
    /// 95% quantile of the inputs per step.
    pub q95_input: Vec<Vec<f64>>,
    /// Number of (realization, step) pairs with a hard input violation (must be 0).
    pub input_violations: usize,
    /// Number of (realization, step) pairs where the OCP was infeasible or failed and the
    /// fallback policy chose the input.
    pub infeasible_steps: usize,
    /// Of those, the steps whose fallback input could not be projected onto U and was clipped
    /// into it (along the segment from U's Chebyshev centre).
    pub clipped_inputs: usize,
    /// Step time statistics in µs.
    pub solve_time_us: SolveTimeStats,
    /// Mean over realizations of Σ_{k<T} ‖x_k − x_s‖²_Q + ‖u_k − u_s‖²_R, where (x_s, u_s) is
    /// the model's steady state for the desired setpoint s_k^des.
    pub mean_cost: f64,
    /// Mean of the output minus the setpoint, averaged over the last `tail_steps` steps.
    pub mean_output_offset: Vec<f64>,
    /// The number of final steps averaged in `mean_output_offset`.
    pub tail_steps: usize,
    /// State entries that were NaN or infinite (a diverging closed loop). They count as
    /// violations of every state constraint, and a mean over them is NaN, never a sum with
    /// them left out.
    pub non_finite_states: usize,
    /// Realizations whose state became non-finite or reached
    /// [`DIVERGENCE_FACTOR`](crate::sim::sketch::DIVERGENCE_FACTOR) (1e20) times its scale (the
    /// extent its constraint rows give it): the closed loop diverged.
    pub diverged_runs: usize,
    /// Values (costs, offsets, states, outputs, inputs) that are not finite, which the exact
    /// sums cannot take; every mean over one of them is NaN (`null` in JSON), not a sum
    /// without it.
    pub values_not_summed: usize,
    /// Per step k = 0..T−1: the fraction of realizations whose true mismatch
    /// d_k = (A_p − A) x_k + (B_p − B) u_k + p_k lies outside D (by more than
    /// [`MISMATCH_TOLERANCE`]). The robust and DS-RMPC guarantees assume d_k ∈ D; where this is
    /// not 0 they are conditional. Empty when the study has no plant to compare with.
    #[serde(default)]
    pub d_outside_rate: Vec<f64>,
    /// The largest excursion of d_k outside D over all realizations and steps (a distance:
    /// the largest violation of a bound of D; `f64::MAX` stands for a non-finite d_k).
    #[serde(default)]
    pub d_max_excursion: f64,
    /// Per step k = 0..T−1: the fraction of realizations whose drawn w_k lies outside the
    /// model's W (by more than [`MISMATCH_TOLERANCE`]). 0 when the plant's noise is the assumed
    /// one; with `[plant.noise]` anything else means the robust parts of the promises are
    /// conditional. Empty when not monitored.
    #[serde(default)]
    pub w_outside_rate: Vec<f64>,
    /// The largest excursion of a drawn w_k outside W (`f64::MAX` for a non-finite one).
    #[serde(default)]
    pub w_max_excursion: f64,
    /// Per step k = 0..T−1: the fraction of realizations whose (x_k, u_k) lies outside the
    /// operating region D was derived over (`from_mismatch`'s state and input bounds, by more
    /// than [`MISMATCH_TOLERANCE`] of their scale). D bounds d_k only inside it, so where this
    /// is not 0 the premise of D is not established (d_k may still happen to lie in D:
    /// `d_outside_rate` says). Empty when D does not come from a region.
    #[serde(default)]
    pub region_outside_rate: Vec<f64>,
    /// The largest distance of (x_k, u_k) outside the region (the largest violated bound;
    /// `f64::MAX` for a non-finite state or input).
    #[serde(default)]
    pub region_max_excursion: f64,
    /// `[j][i − 1]`: the fraction of the disjoint windows ([`TighteningMonitor`]) in which
    /// the w-part of the i-step error on state row j exceeded the design's η_i^w; under the
    /// premise of (11) at most ε_j up to sampling. Empty for controllers without tubes.
    #[serde(default)]
    pub tightening_exceedance: Vec<Vec<f64>>,
    /// The number of windows behind [`Self::tightening_exceedance`] (independent draws of the
    /// tube error when the w_k are independent).
    #[serde(default)]
    pub tightening_windows: usize,
}

/// d_k counts as outside D when its excursion exceeds this, relative to the largest bound of D
/// (D derived from the mismatch by interval arithmetic is tight, so d_k on its boundary is
/// common). No absolute part: `1 +` the bound let d_k leave a D stated in units of 1e-9 by its
/// whole size unseen. The same holds for W's and the region's monitors.
pub const MISMATCH_TOLERANCE: f64 = 1e-9;

/// What the simulator knows and the controller does not: the true mismatch of each step, to
/// check the assumption d_k ∈ D (paper, (1)–(2)).
#[derive(Debug, Clone)]
pub struct MismatchMonitor {
    /// A_p − A.
    pub delta_a: DMatrix<f64>,
    /// B_p − B.
    pub delta_b: DMatrix<f64>,
    /// The plant's persistent disturbance p_k.
    pub persistent: Vec<ScheduleEntry>,
    /// D.
    pub set: DisturbanceSet,
    /// The absolute tolerance: [`MISMATCH_TOLERANCE`] × the largest bound of D.
    pub tolerance: f64,
}

impl MismatchMonitor {
    /// The monitor for the plant (A_p, B_p, p_k), the model (A, B) and D.
    pub fn new(
        plant: &crate::plant::Plant,
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        set: DisturbanceSet,
    ) -> Self {
        let scale = set
            .bounding_box()
            .map(|bb| bb.lower().amax().max(bb.upper().amax()))
            .unwrap_or(0.0);
        Self {
            delta_a: &plant.a - a,
            delta_b: &plant.b - b,
            persistent: plant.persistent.clone(),
            set,
            tolerance: MISMATCH_TOLERANCE * scale,
        }
    }

    /// The excursion of d_k outside D for the state x_k and input u_k at step k.
    pub fn excursion(
        &self,
        k: usize,
        x: &nalgebra::DVectorView<'_, f64>,
        u: &nalgebra::DVectorView<'_, f64>,
    ) -> f64 {
        let mut d = &self.delta_a * x + &self.delta_b * u;
        if let Some(p) = schedule_value(&self.persistent, k) {
            for (o, v) in d.iter_mut().zip(p.iter()) {
                *o += v;
            }
        }
        self.set.excursion(&d)
    }
}

/// What the statistics of a realization depend on.
#[derive(Debug, Clone)]
pub struct StatsContext {
    /// The constraints.
    pub constraints: Constraints,
    /// Q of the closed-loop cost.
    pub q: DMatrix<f64>,
    /// R of the closed-loop cost.
    pub r: DMatrix<f64>,
    /// The target calculator (steady state of the desired setpoint).
    pub target: TargetCalculator,
    /// Final steps averaged for the output offset.
    pub tail_steps: usize,
    /// The check of d_k ∈ D (none: not reported).
    pub mismatch: Option<MismatchMonitor>,
    /// The check of w_k ∈ W (none: not reported).
    pub noise: Option<NoiseMonitor>,
    /// The check of (x_k, u_k) ∈ the operating region of D (none: D has no region).
    pub region: Option<RegionMonitor>,
    /// Per output, the scale its quantiles are kept relative to: Σ_j |C_ij| s_j + Σ_j |D_ij| v_j
    /// with the states' and inputs' scales s, v ([`super::sketch::state_scales`] of the state
    /// and input rows; [`output_scales`]). Empty: 1.
    pub output_scales: Vec<f64>,
}

/// The scales of the outputs y = C x + D u for [`StatsContext::output_scales`].
pub fn output_scales(
    c_mat: &DMatrix<f64>,
    d_mat: &DMatrix<f64>,
    constraints: &Constraints,
) -> Vec<f64> {
    let sx = super::sketch::state_scales(&constraints.h, &constraints.f);
    let su = super::sketch::state_scales(&constraints.g, &constraints.g_rhs);
    let scales: Vec<f64> = (0..c_mat.nrows())
        .map(|i| {
            let x: f64 = (0..c_mat.ncols().min(sx.len()))
                .map(|j| c_mat[(i, j)].abs() * sx[j])
                .sum();
            let u: f64 = if i < d_mat.nrows() {
                (0..d_mat.ncols().min(su.len()))
                    .map(|j| d_mat[(i, j)].abs() * su[j])
                    .sum()
            } else {
                0.0
            };
            x + u
        })
        .collect();
    let top = scales
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let fill = if top > 0.0 { top } else { 1.0 };
    scales
        .into_iter()
        .map(|v| if v > 0.0 && v.is_finite() { v } else { fill })
        .collect()
}

/// The operating region a mismatch bound D was derived over (`from_mismatch`), checked along
/// the closed loop.
#[derive(Debug, Clone)]
pub struct RegionMonitor {
    /// The states' box.
    pub states: crate::sets::BoxSet,
    /// The inputs' box.
    pub inputs: crate::sets::BoxSet,
    /// The absolute tolerance: [`MISMATCH_TOLERANCE`] × the largest bound.
    pub tolerance: f64,
}

impl RegionMonitor {
    /// The monitor of the region (`states`, `inputs`).
    pub fn new(states: crate::sets::BoxSet, inputs: crate::sets::BoxSet) -> Self {
        let scale = [&states, &inputs]
            .iter()
            .map(|b| b.lower().amax().max(b.upper().amax()))
            .fold(0.0, f64::max);
        Self {
            states,
            inputs,
            tolerance: MISMATCH_TOLERANCE * scale,
        }
    }

    /// The largest violated bound of (x, u) (0 inside; `f64::MAX` for a non-finite entry).
    pub fn excursion(
        &self,
        x: &nalgebra::DVectorView<'_, f64>,
        u: &nalgebra::DVectorView<'_, f64>,
    ) -> f64 {
        let mut e = 0.0f64;
        for (v, b) in [(x, &self.states), (u, &self.inputs)] {
            for i in 0..v.len() {
                let vi = v[i];
                if !vi.is_finite() {
                    return f64::MAX;
                }
                e = e.max(b.lower()[i] - vi).max(vi - b.upper()[i]);
            }
        }
        e
    }
}

/// Per-step streaming statistics of one quantity (a vector per step).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct SeriesAccumulator {
    sums: Vec<Vec<ExactSum>>,
    sketches: Vec<Vec<QuantileSketch>>,
    counts: Vec<u64>,
    /// Per component, the scale its sketches hold values relative to (x / scale), so that the
    /// sketches' floor [`SKETCH_FLOOR`](super::sketch::SKETCH_FLOOR), below which a value
    /// counts as 0, is relative to the quantity's units: with an absolute floor every quantile
    /// of DC-DC stated in units of 1e-12 read 0. Empty: 1 (older files).
    #[serde(default)]
    scales: Vec<f64>,
}

impl SeriesAccumulator {
    fn add(&mut self, m: &DMatrix<f64>, scales: &[f64]) {
        self.add_columns(m, false, scales);
    }
    /// Adds the columns of `m` that are defined (all finite); a column with a NaN (no value
    /// at that step, e.g. no nominal plan after a fallback step) is skipped, and each step
    /// counts the realizations that had a value there.
    fn add_defined(&mut self, m: &DMatrix<f64>, scales: &[f64]) {
        self.add_columns(m, true, scales);
    }
    fn scale(&self, i: usize) -> f64 {
        self.scales
            .get(i)
            .copied()
            .filter(|s| *s > 0.0 && s.is_finite())
            .unwrap_or(1.0)
    }
    /// Adds every column of `m` (a non-finite value is then counted as not summed by the
    /// exact sums), or with `skip_undefined` only the columns whose values are all finite.
    fn add_columns(&mut self, m: &DMatrix<f64>, skip_undefined: bool, scales: &[f64]) {
        let (dim, steps) = m.shape();
        if self.sums.is_empty() {
            self.sums = vec![vec![ExactSum::default(); dim]; steps];
            self.sketches = vec![vec![QuantileSketch::default(); dim]; steps];
            self.counts = vec![0; steps];
            self.scales = scales.to_vec();
        }
        for k in 0..steps.min(self.sums.len()) {
            if skip_undefined && m.column(k).iter().any(|v| !v.is_finite()) {
                continue;
            }
            self.counts[k] += 1;
            for i in 0..dim.min(self.sums[k].len()) {
                let scale = self.scale(i);
                self.sums[k][i].add(m[(i, k)]);
                self.sketches[k][i].add(m[(i, k)] / scale);
            }
        }
    }
    fn merge(&mut self, o: &Self) {
        if self.sums.is_empty() {
            *self = o.clone();
            return;
        }
        for k in 0..self.sums.len().min(o.sums.len()) {
            self.counts[k] += o.counts[k];
            for i in 0..self.sums[k].len().min(o.sums[k].len()) {
                self.sums[k][i].merge(&o.sums[k][i]);
                self.sketches[k][i].merge(&o.sketches[k][i]);
            }
        }
    }
    fn mean(&self) -> Series {
        self.sums
            .iter()
            .zip(self.counts.iter())
            .map(|(row, c)| row.iter().map(|s| s.value() / (*c).max(1) as f64).collect())
            .collect()
    }
    /// [`Self::mean`], with NaN at the steps that no realization had a value for.
    fn mean_where_defined(&self) -> Series {
        let mut m = self.mean();
        for (row, &c) in m.iter_mut().zip(self.counts.iter()) {
            if c == 0 {
                row.iter_mut().for_each(|v| *v = f64::NAN);
            }
        }
        m
    }
    /// The shape of a merged-in file: `len` steps, counts ≤ runs, rows of one width.
    fn check(&self, what: &str, len: usize, runs: u64) -> Result<(), String> {
        if self.counts.len() != len || self.sums.len() != len || self.sketches.len() != len {
            return Err(format!(
                "{what}: {} / {} / {} steps, expected {len}",
                self.counts.len(),
                self.sums.len(),
                self.sketches.len()
            ));
        }
        let width = self.sums.first().map_or(0, |r| r.len());
        if self.sums.iter().any(|r| r.len() != width)
            || self.sketches.iter().any(|r| r.len() != width)
        {
            return Err(format!("{what}: rows of different lengths"));
        }
        if let Some(c) = self.counts.iter().find(|&&c| c > runs) {
            return Err(format!(
                "{what}: a count {c} exceeds the {runs} realizations"
            ));
        }
        Ok(())
    }
    fn dropped(&self) -> u64 {
        self.sums.iter().flatten().map(|s| s.dropped()).sum()
    }
    fn quantile(&self, q: f64) -> Series {
        self.sketches
            .iter()
            .map(|row| {
                row.iter()
                    .enumerate()
                    .map(|(i, s)| s.quantile(q) * self.scale(i))
                    .collect()
            })
            .collect()
    }
}

/// Streaming statistics of one controller: memory independent of the number of realizations,
/// exact under merging (integer counts, exact sums, DDSketch buckets), so that results do
/// not depend on threads or on how a study is split into shards.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct ControllerAccumulator {
    runs: u64,
    violations: Vec<Vec<u64>>,
    violations_any: Vec<u64>,
    states: SeriesAccumulator,
    outputs: SeriesAccumulator,
    inputs: SeriesAccumulator,
    input_violations: u64,
    infeasible_steps: u64,
    /// Fallback inputs clipped into U because the projection failed; absent
    /// in accumulators of older versions (0).
    #[serde(default)]
    clipped_inputs: u64,
    step_times_us: QuantileSketch,
    cost: ExactSum,
    offset: Vec<ExactSum>,
    tail_steps: usize,
    non_finite: u64,
    /// Realizations with a state that is not finite or of magnitude ≥ `DIVERGENCE_FACTOR` times
    /// its scale.
    #[serde(default)]
    diverged: u64,
    /// Realizations whose first state-constraint violation at k ≥ 1 is at step k.
    #[serde(default)]
    first_violation: Vec<u64>,
    /// Per step k < T: realizations with d_k outside D.
    #[serde(default)]
    d_outside: Vec<u64>,
    /// The largest excursion of d_k outside D (`f64::MAX` for a non-finite one); a maximum,
    /// so exact under merging in any order.
    #[serde(default)]
    d_excursion: f64,
    /// The plans' nominal initial states z_0 per step (robust tube MPC), where defined.
    #[serde(default)]
    nominal: SeriesAccumulator,
    /// Per step k < T: realizations with w_k outside the model's W.
    #[serde(default)]
    w_outside: Vec<u64>,
    /// The largest excursion of w_k outside W (a maximum, exact under merging).
    #[serde(default)]
    w_excursion: f64,
    /// Windows counted by the tightening monitor.
    #[serde(default)]
    tube_windows: u64,
    /// `[j][i − 1]`: windows with the w-part of the i-step error above η_i^w on row j.
    #[serde(default)]
    tube_exceed: Vec<Vec<u64>>,
    /// Per step: realizations with (x_k, u_k) outside D's operating region.
    #[serde(default)]
    region_outside: Vec<u64>,
    /// The largest distance outside the region.
    #[serde(default)]
    region_excursion: f64,
}

impl ControllerAccumulator {
    /// Adds one realization.
    pub fn add(&mut self, real: &Realization, ctx: &StatsContext) {
        let c = &ctx.constraints;
        let steps = real.states.ncols();
        if self.runs == 0 {
            self.violations = vec![vec![0; steps]; c.h.nrows()];
            self.violations_any = vec![0; steps];
            self.first_violation = vec![0; steps];
            self.offset = vec![ExactSum::default(); real.outputs.nrows()];
            self.tail_steps = ctx.tail_steps.min(steps);
        }
        self.add_premises(real, ctx);
        self.runs += 1;
        self.add_violations(real, c);
        self.non_finite += real.states.iter().filter(|v| !v.is_finite()).count() as u64;
        let scales = super::sketch::state_scales(&c.h, &c.f);
        let n = real.states.nrows().max(1);
        if real.states.iter().enumerate().any(|(e, v)| {
            // Column-major: entry e is state e % n.
            let scale = scales.get(e % n).copied().unwrap_or(1.0);
            !(v.abs() < super::sketch::DIVERGENCE_FACTOR * scale)
        }) {
            self.diverged += 1;
        }
        let input_scales = super::sketch::state_scales(&c.g, &c.g_rhs);
        self.states.add(&real.states, &scales);
        if let Some(z) = &real.nominal {
            self.nominal.add_defined(z, &scales);
        }
        self.outputs.add(&real.outputs, &ctx.output_scales);
        self.inputs.add(&real.inputs, &input_scales);
        let cost = self.add_inputs_and_cost(real, ctx);
        self.cost.add(cost);
        self.infeasible_steps += real.fallback.iter().filter(|f| **f).count() as u64;
        self.clipped_inputs += real.clipped_inputs as u64;
        for t in &real.step_times {
            self.step_times_us.add(t.as_secs_f64() * 1e6);
        }
        let tail = self.tail_steps;
        for k in steps.saturating_sub(tail)..steps {
            for (i, o) in self.offset.iter_mut().enumerate() {
                o.add(real.outputs[(i, k)] - real.setpoints[(i, k)]);
            }
        }
    }

    /// Counts where the realization left a premise the monitors watch: d_k ∈ D, (x_k, u_k) in
    /// D's operating region, w_k ∈ W (a non-finite excursion counts as the largest).
    fn add_premises(&mut self, real: &Realization, ctx: &StatsContext) {
        if let Some(mon) = &ctx.mismatch {
            let t = real.inputs.ncols();
            if self.d_outside.len() != t {
                self.d_outside = vec![0; t];
            }
            for k in 0..t {
                let e = mon.excursion(k, &real.states.column(k), &real.inputs.column(k));
                let e = if e.is_finite() { e } else { f64::MAX };
                if e > mon.tolerance {
                    self.d_outside[k] += 1;
                }
                self.d_excursion = self.d_excursion.max(e);
            }
        }
        if let Some(mon) = &ctx.region {
            let t = real.inputs.ncols();
            if self.region_outside.len() != t {
                self.region_outside = vec![0; t];
            }
            for k in 0..t {
                let e = mon.excursion(&real.states.column(k), &real.inputs.column(k));
                if e > mon.tolerance {
                    self.region_outside[k] += 1;
                }
                self.region_excursion = self.region_excursion.max(e);
            }
        }
        if let Some(mon) = &ctx.noise {
            let w = &real.disturbances;
            if self.w_outside.len() != w.ncols() {
                self.w_outside = vec![0; w.ncols()];
            }
            for k in 0..w.ncols() {
                let e = mon.set.excursion(&w.column(k).into_owned());
                let e = if e.is_finite() { e } else { f64::MAX };
                if e > mon.tolerance {
                    self.w_outside[k] += 1;
                }
                self.w_excursion = self.w_excursion.max(e);
            }
        }
    }

    /// Counts the state constraint violations per row and step, any given row's per step, and
    /// the first violation at k ≥ 1.
    fn add_violations(&mut self, real: &Realization, c: &Constraints) {
        let mut seen_violation = false;
        // "Any violation" is of the given state constraints; the rows of D's operating region
        // (appended hard rows) have their own per-row counts and region_outside_rate.
        let given = c.given_rows();
        let steps = real.states.ncols();
        for k in 0..steps.min(self.violations_any.len()) {
            let x = real.states.column(k);
            let mut any = false;
            for (j, counts) in self.violations.iter_mut().enumerate() {
                // `!(v <= f)`: a NaN state violates, as the input checks treat it.
                if !((c.h.row(j) * x)[(0, 0)] <= c.f[j]) {
                    counts[k] += 1;
                    any |= j < given;
                }
            }
            if any {
                self.violations_any[k] += 1;
                if k >= 1 && !seen_violation {
                    seen_violation = true;
                    if let Some(f) = self.first_violation.get_mut(k) {
                        *f += 1;
                    }
                }
            }
        }
    }

    /// Counts the input violations beyond the hard tolerance and returns the realization's
    /// tracking cost Σ_k |x_k − x_s|²_Q + |u_k − u_s|²_R about each step's steady state.
    fn add_inputs_and_cost(&mut self, real: &Realization, ctx: &StatsContext) -> f64 {
        let c = &ctx.constraints;
        let mut theta = DVector::zeros(ctx.target.dim());
        let mut cost = 0.0;
        for k in 0..real.inputs.ncols() {
            let u = real.inputs.column(k);
            let gu = &c.g * u;
            let umax = u.amax();
            if gu
                .iter()
                .zip(c.g_rhs.iter())
                .enumerate()
                .any(|(i, (a, b))| {
                    let l1: f64 = c.g.row(i).iter().map(|v| v.abs()).sum();
                    *a > b + HARD_INPUT_TOLERANCE * (b.abs() + l1 * umax) || !a.is_finite()
                })
            {
                self.input_violations += 1;
            }
            let sp: DVector<f64> = real.setpoints.column(k).into_owned();
            ctx.target.theta_into(&sp, &mut theta);
            let (xs, us) = ctx.target.steady_state(&theta);
            let dx = real.states.column(k) - xs;
            let du = u - us;
            cost +=
                (dx.transpose() * &ctx.q * &dx)[(0, 0)] + (du.transpose() * &ctx.r * &du)[(0, 0)];
        }
        cost
    }

    /// Counts the tightening windows of a realization just [added](Self::add) (the
    /// controller's own monitor; see [`TighteningMonitor`]).
    pub fn add_tightening(&mut self, real: &Realization, monitor: &TighteningMonitor) {
        let (r, n_h) = (monitor.rows.nrows(), monitor.horizon());
        if self.tube_exceed.len() != r || self.tube_exceed.first().is_some_and(|v| v.len() != n_h) {
            self.tube_exceed = vec![vec![0; n_h]; r];
        }
        self.tube_windows += monitor.count(&real.disturbances, &mut self.tube_exceed);
    }

    /// Adds everything counted by `other`.
    pub fn merge(&mut self, other: &Self) {
        if self.runs == 0 {
            *self = other.clone();
            return;
        }
        if other.runs == 0 {
            return;
        }
        self.runs += other.runs;
        for (a, b) in self.violations.iter_mut().zip(other.violations.iter()) {
            for (x, y) in a.iter_mut().zip(b.iter()) {
                *x += y;
            }
        }
        for (x, y) in self
            .violations_any
            .iter_mut()
            .zip(other.violations_any.iter())
        {
            *x += y;
        }
        for (x, y) in self
            .first_violation
            .iter_mut()
            .zip(other.first_violation.iter())
        {
            *x += y;
        }
        self.states.merge(&other.states);
        self.nominal.merge(&other.nominal);
        self.outputs.merge(&other.outputs);
        self.inputs.merge(&other.inputs);
        self.input_violations += other.input_violations;
        self.infeasible_steps += other.infeasible_steps;
        self.clipped_inputs += other.clipped_inputs;
        self.step_times_us.merge(&other.step_times_us);
        self.cost.merge(&other.cost);
        for (a, b) in self.offset.iter_mut().zip(other.offset.iter()) {
            a.merge(b);
        }
        self.non_finite += other.non_finite;
        self.diverged += other.diverged;
        if self.d_outside.len() < other.d_outside.len() {
            self.d_outside.resize(other.d_outside.len(), 0);
        }
        for (x, y) in self.d_outside.iter_mut().zip(other.d_outside.iter()) {
            *x += y;
        }
        self.d_excursion = self.d_excursion.max(other.d_excursion);
        if self.w_outside.len() < other.w_outside.len() {
            self.w_outside.resize(other.w_outside.len(), 0);
        }
        for (x, y) in self.w_outside.iter_mut().zip(other.w_outside.iter()) {
            *x += y;
        }
        self.w_excursion = self.w_excursion.max(other.w_excursion);
        if self.region_outside.len() < other.region_outside.len() {
            self.region_outside.resize(other.region_outside.len(), 0);
        }
        for (x, y) in self
            .region_outside
            .iter_mut()
            .zip(other.region_outside.iter())
        {
            *x += y;
        }
        self.region_excursion = self.region_excursion.max(other.region_excursion);
        if self.tube_exceed.is_empty() {
            self.tube_exceed = other.tube_exceed.clone();
        } else {
            for (a, b) in self.tube_exceed.iter_mut().zip(other.tube_exceed.iter()) {
                for (x, y) in a.iter_mut().zip(b.iter()) {
                    *x += y;
                }
            }
        }
        self.tube_windows += other.tube_windows;
    }

    /// Checks a merged-in accumulator (read from a file) against the study it claims to be
    /// part of: `steps` per realization and `runs` realizations in its shard. Every array has
    /// the study's length and every count fits, so a truncated or tampered file is refused
    /// instead of merged into numbers such as a violation fraction of 2.5.
    pub fn check(&self, steps: usize, runs: usize) -> Result<(), String> {
        let runs = runs as u64;
        if self.runs != runs {
            return Err(format!(
                "{} realizations, expected {runs} for this shard",
                self.runs
            ));
        }
        let len = steps + 1;
        let counts_ok = |name: &str, v: &[u64], allow_empty: bool| -> Result<(), String> {
            if !(v.len() == len || (allow_empty && v.is_empty())) {
                return Err(format!("{name}: {} steps, expected {len}", v.len()));
            }
            if let Some(c) = v.iter().find(|&&c| c > runs) {
                return Err(format!(
                    "{name}: a count {c} exceeds the {runs} realizations"
                ));
            }
            Ok(())
        };
        for (j, v) in self.violations.iter().enumerate() {
            counts_ok(&format!("violations[{j}]"), v, false)?;
        }
        counts_ok("violations_any", &self.violations_any, false)?;
        // Files of earlier versions have no first_violation.
        counts_ok("first_violation", &self.first_violation, true)?;
        if self.first_violation.iter().sum::<u64>() > runs {
            return Err("first_violation: more first violations than realizations".into());
        }
        let cells = runs.saturating_mul(steps as u64);
        if self.input_violations > cells || self.infeasible_steps > cells {
            return Err(format!(
                "input_violations {} / infeasible_steps {} exceed runs x steps = {cells}",
                self.input_violations, self.infeasible_steps
            ));
        }
        if self.diverged > runs || self.tail_steps > len {
            return Err(format!(
                "diverged {} / tail_steps {} out of range",
                self.diverged, self.tail_steps
            ));
        }
        // Files of earlier versions (or studies without a plant check) have no d_outside.
        if !(self.d_outside.is_empty() || self.d_outside.len() == steps) {
            return Err(format!(
                "d_outside: {} steps, expected {steps}",
                self.d_outside.len()
            ));
        }
        if self.d_outside.iter().any(|&c| c > runs) || !(self.d_excursion >= 0.0) {
            return Err("d_outside / d_excursion out of range".into());
        }
        if !(self.w_outside.is_empty() || self.w_outside.len() == steps) {
            return Err(format!(
                "w_outside: {} steps, expected {steps}",
                self.w_outside.len()
            ));
        }
        if self.w_outside.iter().any(|&c| c > runs) || !(self.w_excursion >= 0.0) {
            return Err("w_outside / w_excursion out of range".into());
        }
        if !(self.region_outside.is_empty() || self.region_outside.len() == steps) {
            return Err(format!(
                "region_outside: {} steps, expected {steps}",
                self.region_outside.len()
            ));
        }
        if self.region_outside.iter().any(|&c| c > runs) || !(self.region_excursion >= 0.0) {
            return Err("region_outside / region_excursion out of range".into());
        }
        // At most one window per horizon-length stretch of every realization.
        if self.tube_windows > cells
            || self
                .tube_exceed
                .iter()
                .any(|v| v.len() != self.tube_exceed[0].len())
            || self
                .tube_exceed
                .iter()
                .flatten()
                .any(|&c| c > self.tube_windows)
        {
            return Err("tube_windows / tube_exceed out of range".into());
        }
        self.states.check("states", len, runs)?;
        self.outputs.check("outputs", len, runs)?;
        self.inputs.check("inputs", steps, runs)?;
        // Absent for controllers without a nominal plan; a part of it is malformed input.
        let nom = &self.nominal;
        if !(nom.counts.is_empty() && nom.sums.is_empty() && nom.sketches.is_empty()) {
            nom.check("nominal", steps, runs)?;
            let width = self.states.sums.first().map_or(0, |r| r.len());
            if nom.sums.first().map_or(0, |r| r.len()) != width {
                return Err("nominal: not one entry per state".into());
            }
        }
        Ok(())
    }

    /// Number of realizations added.
    pub fn runs(&self) -> u64 {
        self.runs
    }

    /// The statistics.
    pub fn finish(&self) -> ControllerStatistics {
        let runs = self.runs.max(1) as f64;
        let rate = |v: &Vec<u64>| v.iter().map(|c| *c as f64 / runs).collect::<Vec<f64>>();
        let tail = self.tail_steps.max(1) as f64;
        ControllerStatistics {
            violation_rate: self.violations.iter().map(rate).collect(),
            violation_rate_any: rate(&self.violations_any),
            violated_by_step: {
                let mut acc = 0u64;
                self.first_violation
                    .iter()
                    .map(|c| {
                        acc += c;
                        acc as f64 / runs
                    })
                    .collect()
            },
            mean_state: self.states.mean(),
            mean_nominal_state: self.nominal.mean_where_defined(),
            nominal_count: self.nominal.counts.clone(),
            mean_output: self.outputs.mean(),
            mean_input: self.inputs.mean(),
            q05_state: self.states.quantile(0.05),
            q95_state: self.states.quantile(0.95),
            q05_output: self.outputs.quantile(0.05),
            q95_output: self.outputs.quantile(0.95),
            q05_input: self.inputs.quantile(0.05),
            q95_input: self.inputs.quantile(0.95),
            input_violations: self.input_violations as usize,
            infeasible_steps: self.infeasible_steps as usize,
            clipped_inputs: self.clipped_inputs as usize,
            solve_time_us: SolveTimeStats {
                median: self.step_times_us.quantile(0.5),
                p99: self.step_times_us.quantile(0.99),
            },
            mean_cost: self.cost.value() / runs,
            mean_output_offset: self
                .offset
                .iter()
                .map(|o| o.value() / (runs * tail))
                .collect(),
            tail_steps: self.tail_steps,
            non_finite_states: self.non_finite as usize,
            diverged_runs: self.diverged as usize,
            values_not_summed: (self.cost.dropped()
                + self.offset.iter().map(|o| o.dropped()).sum::<u64>()
                + self.states.dropped()
                + self.outputs.dropped()
                + self.inputs.dropped()) as usize,
            d_outside_rate: rate(&self.d_outside),
            d_max_excursion: self.d_excursion,
            w_outside_rate: rate(&self.w_outside),
            w_max_excursion: self.w_excursion,
            region_outside_rate: rate(&self.region_outside),
            region_max_excursion: self.region_excursion,
            tightening_exceedance: {
                let windows = self.tube_windows.max(1) as f64;
                self.tube_exceed
                    .iter()
                    .map(|v| v.iter().map(|c| *c as f64 / windows).collect())
                    .collect()
            },
            tightening_windows: self.tube_windows as usize,
        }
    }
}

#[cfg(test)]
#[path = "statistics_tests.rs"]
mod tests;
