//! Probabilistic tubes (Proposition 2, (14), (15)).

use nalgebra::{DMatrix, DVector};
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::scenario_count::{max_discarded, required_samples};
use super::{StochasticMethod, TighteningError, TighteningSettings, Tubes};
use crate::linalg::{solve_discrete_lyapunov, spectral_radius};
use crate::sets::SupportFunction;
use crate::uncertainty::{StochasticDisturbance, TighteningSource};

/// Everything the tubes depend on.
pub struct TubeInput<'a> {
    /// Φ = A + BK.
    pub phi: &'a DMatrix<f64>,
    /// K (u = Kx).
    pub k: &'a DMatrix<f64>,
    /// Rows h_j' of the state chance constraints (r × n).
    pub h: &'a DMatrix<f64>,
    /// ε_j of each state row.
    pub eps_x: &'a [f64],
    /// Rows of G (q × m).
    pub g: &'a DMatrix<f64>,
    /// ε_u of (15).
    pub eps_u: f64,
    /// The set D (support function).
    pub d_set: &'a dyn SupportFunction,
    /// An upper bound of max_{d ∈ D} ‖d‖₂ (for the tail bound).
    pub d_radius: f64,
    /// The stochastic disturbance.
    pub w: &'a StochasticDisturbance,
    /// The tubes are stored for i = 0..=exact_steps; η̄, μ̄ bound every i ≥ exact_steps.
    pub exact_steps: usize,
}

/// The largest number of steps the tails may need (ρ(Φ) = 0.999 needs about 14 000).
const MAX_TAIL_STEPS: usize = 200_000;

/// Computes η_i^d, η_i^w, μ_i^d, μ_i^w for i = 0..=exact_steps and their bounds η̄, μ̄.
///
/// η_{i,j}^d = Σ_{t<i} σ_D(Φ'^t h_j) exactly (Proposition 2); μ uses the directions
/// Φ'^t K' g_j since the input error is K e_i. The bounds for i ≥ L = `exact_steps`:
/// - deterministic part: η_i^d ≤ max over the computed steps of η^d, plus
///   Σ_{t≥T} σ_D(Φ'^t h) ≤ r_D Σ_{t≥T} ‖Φ'^t h‖₂ beyond the last computed step T, the geometric
///   tail bounded through a power M with ‖Φ^M‖_F ≤ 1/2 (no monotonicity assumed);
/// - stochastic part (scenario method): e_i = e'_L + Σ_{L≤t<i} Φ^t w with e'_L distributed as
///   e_L, so h'e_i ≤ h'e'_L + Σ_{t≥L} σ_W(Φ'^t h) surely and the (1 − ε)-quantile of h'e_i is at
///   most η_L^w + Σ_{t≥L} σ_W(Φ'^t h) for every i ≥ L, under the one confidence event of step
///   L; the samples are therefore propagated only to step L (the sum is taken exactly to T,
///   bounded beyond as above);
/// - stochastic part (Chebyshev): the closed form with P_∞ (P_i ≤ P_∞).
pub fn probabilistic_tubes(
    input: &TubeInput<'_>,
    settings: &TighteningSettings,
) -> Result<Tubes, TighteningError> {
    probabilistic_tubes_with(input, settings, None)
}

/// The rows r_j of the tubes (state rows, then the input rows mapped through K) and their ε_j.
fn tube_rows(input: &TubeInput<'_>) -> (DMatrix<f64>, Vec<f64>) {
    let (n, r, q) = (input.phi.nrows(), input.h.nrows(), input.g.nrows());
    let gk = input.g * input.k;
    let mut rows = DMatrix::zeros(r + q, n);
    rows.rows_mut(0, r).copy_from(input.h);
    rows.rows_mut(r, q).copy_from(&gk);
    let eps = input
        .eps_x
        .iter()
        .copied()
        .chain(std::iter::repeat_n(input.eps_u, q))
        .collect();
    (rows, eps)
}

/// The rows of `rows` with ε_j > 0 (the hard rows, ε_j = 0, are not sampled: their
/// stochastic part is the worst case Σ σ_W) and, for each row, its index among them.
fn sampled_rows(rows: &DMatrix<f64>, eps: &[f64]) -> (DMatrix<f64>, Vec<f64>, Vec<Option<usize>>) {
    let mut map = Vec::with_capacity(eps.len());
    let mut keep = Vec::new();
    for (j, &e) in eps.iter().enumerate() {
        if e > 0.0 {
            map.push(Some(keep.len()));
            keep.push(j);
        } else {
            map.push(None);
        }
    }
    let picked = DMatrix::from_fn(keep.len(), rows.ncols(), |a, b| rows[(keep[a], b)]);
    let eps = keep.iter().map(|&j| eps[j]).collect();
    (picked, eps, map)
}

/// The sampled part of the scenario method: η_i^w (the sampled rows: state rows with ε > 0,
/// then input rows) for i = 0..=L, the sample count and the discards. It does not depend on D, so DS-RMPC and
/// stochastic MPC of one problem share it ([`probabilistic_tubes_with`]).
#[derive(Debug, Clone)]
pub struct ScenarioQuantiles {
    /// η_i^w for i = 0..=L (index i; i = 0 is zero).
    pub per_step: Vec<DVector<f64>>,
    /// S.
    pub samples: usize,
    /// Samples discarded per row (of step 1, with blocks of data).
    pub discarded: Vec<usize>,
    /// The steps 1..=`sampled_steps` in `per_step` that are sampled quantiles; the rest of
    /// 0..=L (only with blocks of data, when the later steps have too few blocks) are filled
    /// by the sure bound from the last sampled step ([`probabilistic_tubes_with`]).
    pub sampled_steps: usize,
}

impl ScenarioQuantiles {
    fn matches(&self, rows: usize, steps: usize) -> bool {
        // Fewer sampled steps than L only when the data ran out of blocks, which does not
        // depend on L.
        self.per_step.len() == self.sampled_steps + 1
            && self.sampled_steps <= steps
            && self.discarded.len() == rows
            && self.per_step.iter().all(|v| v.len() == rows)
    }
}

/// Draws the scenario samples and propagates them to step L = `exact_steps` (`None` for the
/// Chebyshev method, which needs no samples).
pub fn scenario_quantiles(
    input: &TubeInput<'_>,
    settings: &TighteningSettings,
) -> Result<Option<ScenarioQuantiles>, TighteningError> {
    let blocks = input.w.block_samples();
    if settings.method != StochasticMethod::Scenario && blocks.is_none() {
        return Ok(None);
    }
    let rho = spectral_radius(input.phi);
    if !(rho < 1.0) {
        return Err(TighteningError::Unstable(rho));
    }
    let n = input.phi.nrows();
    let r = input.h.nrows();
    let (all_rows, all_eps) = tube_rows(input);
    let (rows, eps, map) = sampled_rows(&all_rows, &all_eps);
    // Keys name the rows of the problem, not their index among the sampled ones.
    let index: Vec<usize> = (0..map.len()).filter(|&j| map[j].is_some()).collect();
    let eps_key = |j: usize| eps_key(index[j], r);
    if let Some(data) = blocks {
        let b = super::blocks::block_quantiles(
            input.phi,
            &rows,
            &eps,
            settings.beta,
            data,
            input.exact_steps,
            eps_key,
        )?;
        return Ok(Some(ScenarioQuantiles {
            sampled_steps: b.per_step.len() - 1,
            per_step: b.per_step,
            samples: data.ncols(),
            discarded: b.discarded,
        }));
    }
    let nr = rows.nrows();
    let (samples, discarded) = scenario_setup(&eps, settings, &eps_key)?;
    let mut chunks = SampleChunks::new(settings.seed, samples, n, nr);
    let mut sorted = vec![vec![0.0; samples]; nr];
    let mut per_step = vec![DVector::zeros(nr)];
    let mut ew = DVector::zeros(nr);
    let rows_t = rows.transpose();
    for _ in 0..input.exact_steps {
        chunks.step(input.phi, &rows_t, input.w);
        chunks.quantiles(&discarded, &mut sorted, &mut ew);
        per_step.push(ew.clone());
    }
    Ok(Some(ScenarioQuantiles {
        per_step,
        samples,
        discarded,
        sampled_steps: input.exact_steps,
    }))
}

/// The scenario set-up: the sample count S (the setting, or the largest one any row's ε
/// needs) and the samples each row may discard.
fn scenario_setup(
    eps: &[f64],
    settings: &TighteningSettings,
    eps_key: &impl Fn(usize) -> String,
) -> Result<(usize, Vec<usize>), TighteningError> {
    let s = match settings.samples {
        Some(s) => s,
        None => required_sample_count(eps, settings, eps_key)?,
    };
    let mut ks: Vec<usize> = Vec::with_capacity(eps.len());
    for (j, &e) in eps.iter().enumerate() {
        // Rows usually share ε: each distinct value is searched once.
        if let Some(i) = eps[..j].iter().position(|&f| f == e) {
            ks.push(ks[i]);
            continue;
        }
        ks.push(max_discarded(s, e, settings.beta).ok_or_else(|| {
            TighteningError::TooFewSamples {
                key: eps_key(j),
                eps: e,
                beta: settings.beta,
                samples: s,
                // (1 − ε)^S ≤ β: the probability that no sample exceeds the quantile.
                minimum: (settings.beta.ln() / (-e).ln_1p()).ceil() as usize,
            }
        })?);
    }
    Ok((s, ks))
}

/// The sample count that every distinct ε of the rows needs at confidence β.
fn required_sample_count(
    eps: &[f64],
    settings: &TighteningSettings,
    eps_key: &impl Fn(usize) -> String,
) -> Result<usize, TighteningError> {
    let mut s = 0usize;
    for (j, &e) in eps.iter().enumerate() {
        if eps[..j].contains(&e) {
            continue;
        }
        let need = required_samples(
            e,
            settings.beta,
            settings.sample_slack,
            settings.max_samples,
        )
        .ok_or_else(|| TighteningError::TooManySamples {
            key: eps_key(j),
            eps: e,
            beta: settings.beta,
            cap: settings.max_samples,
        })?;
        s = s.max(need);
    }
    Ok(s)
}

/// [`probabilistic_tubes`] with the scenario samples' quantiles computed beforehand (`shared`,
/// from [`scenario_quantiles`] for the same Φ, K, rows, ε, W, L and settings), or drawn here
/// when `None`.
pub fn probabilistic_tubes_with(
    input: &TubeInput<'_>,
    settings: &TighteningSettings,
    shared: Option<&ScenarioQuantiles>,
) -> Result<Tubes, TighteningError> {
    let n = input.phi.nrows();
    let rho = spectral_radius(input.phi);
    if !(rho < 1.0) {
        return Err(TighteningError::Unstable(rho));
    }
    let r = input.h.nrows();
    let q = input.g.nrows();
    let (rows, eps) = tube_rows(input);
    let nr = r + q;
    // Hard rows (ε = 0) take the worst case over W instead of a quantile.
    let (_, _, map) = sampled_rows(&rows, &eps);
    let n_sampled = map.iter().filter(|m| m.is_some()).count();

    let (m_pow, geo) = contraction_power(input.phi)?;
    let w_radius = w_radius(input.w)?;

    // Measured samples replace the law: their blocks give the sampled quantiles whatever
    // controller.tightening.method says (the Chebyshev bound would need the law's moments).
    let source = input.w.tightening();
    let method = match source {
        TighteningSource::Blocks => StochasticMethod::Scenario,
        TighteningSource::Distribution => settings.method,
    };
    let quantiles = match (method, shared) {
        (StochasticMethod::Chebyshev, _) => None,
        (StochasticMethod::Scenario, Some(q)) if q.matches(n_sampled, input.exact_steps) => {
            Some(q.clone())
        }
        (StochasticMethod::Scenario, _) => scenario_quantiles(input, settings)?,
    };
    let info = SampleInfo::of(quantiles.as_ref(), &map);
    // η^w of the last sampled step: beyond it, the sure bound of what later steps add.
    let base_w = quantiles
        .as_ref()
        .map(|q| spread(&q.per_step[info.sampled_steps], &map, nr))
        .unwrap_or_else(|| DVector::zeros(nr));
    let kappa: Vec<f64> = eps
        .iter()
        .map(|&e| if e > 0.0 { ((1.0 - e) / e).sqrt() } else { 0.0 })
        .collect();
    let walk = TubeWalk {
        input,
        settings,
        rows: &rows,
        map: &map,
        method,
        quantiles: quantiles.as_ref(),
        sampled_steps: info.sampled_steps,
        base_w,
        kappa,
        m_pow,
        geo,
        w_radius,
        n,
        nr,
    };
    let walked = walk.run()?;
    let mut t = assemble_tubes(walked, r, q, input.exact_steps, source, info);
    make_monotone(&mut t);
    Ok(t)
}

/// max_{w ∈ W} ‖w‖₂ bounded through W's bounding box (for the tail bound).
fn w_radius(w: &StochasticDisturbance) -> Result<f64, TighteningError> {
    let bb = w.set().bounding_box()?;
    Ok(bb
        .lower()
        .iter()
        .zip(bb.upper().iter())
        .map(|(l, u)| l.abs().max(u.abs()).powi(2))
        .sum::<f64>()
        .sqrt())
}

/// The sampled quantiles of one step, spread over the rows of the tubes (0 for a hard row).
fn spread(v: &DVector<f64>, map: &[Option<usize>], nr: usize) -> DVector<f64> {
    DVector::from_fn(nr, |j, _| map[j].map_or(0.0, |i| v[i]))
}

/// What the tubes record of the scenario samples, per row of the tubes (0 discards for a hard
/// row, which is not sampled).
struct SampleInfo {
    /// S (0 without samples).
    samples: usize,
    /// Discards per row of the tubes (empty without samples).
    discarded: Vec<usize>,
    /// The sampled steps (0 without samples).
    sampled_steps: usize,
}

impl SampleInfo {
    /// The record of `quantiles`, whose rows are the sampled ones of `map`.
    fn of(quantiles: Option<&ScenarioQuantiles>, map: &[Option<usize>]) -> Self {
        match quantiles {
            Some(q) => Self {
                samples: q.samples,
                discarded: map
                    .iter()
                    .map(|m| m.map_or(0, |i| q.discarded[i]))
                    .collect(),
                sampled_steps: q.sampled_steps,
            },
            None => Self {
                samples: 0,
                discarded: vec![],
                sampled_steps: 0,
            },
        }
    }
}

/// The row directions R Φ^t (as rows) with their norms, extended lazily.
struct Directions {
    /// R Φ^t for t = 0, 1, ….
    dirs: Vec<DMatrix<f64>>,
    /// The row norms of each `dirs[t]`.
    norms: Vec<Vec<f64>>,
}

impl Directions {
    /// Starts with t = 0 (R itself).
    fn new(rows: &DMatrix<f64>) -> Self {
        Self {
            dirs: vec![rows.clone()],
            norms: vec![row_norms(rows)],
        }
    }

    /// Extends the directions up to t (inclusive).
    fn extend_to(&mut self, t: usize, phi: &DMatrix<f64>, rows: &DMatrix<f64>) {
        while self.dirs.len() <= t {
            let next = self
                .dirs
                .last()
                .map(|d| d * phi)
                .unwrap_or_else(|| rows.clone());
            self.norms.push(row_norms(&next));
            self.dirs.push(next);
        }
    }
}

/// What the walk over the steps of [`probabilistic_tubes_with`] needs, fixed for the walk.
struct TubeWalk<'a, 'b> {
    /// The problem.
    input: &'a TubeInput<'b>,
    /// The settings (the tail tolerance).
    settings: &'a TighteningSettings,
    /// The rows of the tubes.
    rows: &'a DMatrix<f64>,
    /// Each row's index among the sampled rows (`None` for a hard row).
    map: &'a [Option<usize>],
    /// How η^w is estimated.
    method: StochasticMethod,
    /// The sampled quantiles (scenario method only).
    quantiles: Option<&'a ScenarioQuantiles>,
    /// The steps 1..=`sampled_steps` whose η^w are sampled quantiles.
    sampled_steps: usize,
    /// η^w of the last sampled step, per row of the tubes.
    base_w: DVector<f64>,
    /// √((1 − ε_j)/ε_j) of the Chebyshev bound (0 for a hard row).
    kappa: Vec<f64>,
    /// The power M of the geometric tail bound.
    m_pow: usize,
    /// Its factor 1/(1 − ‖Φ^M‖_F).
    geo: f64,
    /// The bound of max_{w ∈ W} ‖w‖₂.
    w_radius: f64,
    /// The state dimension.
    n: usize,
    /// The number of rows of the tubes.
    nr: usize,
}

/// The limits (η̄^d, η̄^w) of the deterministic and stochastic tightenings, one entry per row.
type Limits = (DVector<f64>, DVector<f64>);

/// The running sums of the walk over the steps, and the history of the exact steps.
struct StepSums {
    /// η^d (and μ^d) at the current step.
    ed: DVector<f64>,
    /// η^w (and μ^w) at the current step.
    ew: DVector<f64>,
    /// The error covariance bound P_i of the Chebyshev method.
    cov: DMatrix<f64>,
    /// Σ_{t < i} σ_W(Φ'^t r_j) for the hard rows: their η^w at every step.
    w_sure: DVector<f64>,
    /// Σ_{L ≤ t < i} σ_W(Φ'^t r_j): the sure bound on what the steps after L add.
    w_tail: DVector<f64>,
    /// η^d of the steps 0..=L.
    hist_d: Vec<DVector<f64>>,
    /// η^w of the steps 0..=L.
    hist_w: Vec<DVector<f64>>,
    /// The maxima of η^d over the steps from L on.
    max_d: DVector<f64>,
    /// The maxima of η^w over the steps from L on.
    max_w: DVector<f64>,
}

/// The outcome of the walk: the exact steps and the bounds beyond them.
struct Walked {
    /// η^d of the steps 0..=L (state rows, then input rows).
    hist_d: Vec<DVector<f64>>,
    /// η^w of the steps 0..=L.
    hist_w: Vec<DVector<f64>>,
    /// The bound of η^d for every step from L on.
    bar_d: DVector<f64>,
    /// The bound of η^w for every step from L on.
    bar_w: DVector<f64>,
    /// The step at which the tails were bounded.
    tail_steps: usize,
}

impl TubeWalk<'_, '_> {
    /// Walks the steps until the tail bound is within the tolerance.
    fn run(&self) -> Result<Walked, TighteningError> {
        let nr = self.nr;
        let exact_steps = self.input.exact_steps;
        let mut dirs = Directions::new(self.rows);
        let mut st = StepSums {
            ed: DVector::<f64>::zeros(nr),
            ew: DVector::<f64>::zeros(nr),
            cov: DMatrix::<f64>::zeros(self.n, self.n),
            w_sure: DVector::<f64>::zeros(nr),
            w_tail: DVector::<f64>::zeros(nr),
            hist_d: vec![DVector::<f64>::zeros(nr)],
            hist_w: vec![DVector::<f64>::zeros(nr)],
            max_d: DVector::from_element(nr, f64::NEG_INFINITY),
            max_w: DVector::from_element(nr, f64::NEG_INFINITY),
        };
        if exact_steps == 0 {
            st.max_d.fill(0.0);
            st.max_w.fill(0.0);
        }
        let mut i = 0usize;
        loop {
            // Step i → i+1: add the support along Φ'^i r_j and propagate the error samples.
            dirs.extend_to(i + self.m_pow + 1, self.input.phi, self.rows);
            self.advance(&mut st, &dirs.dirs[i], i)?;
            i += 1;
            if i <= exact_steps {
                st.hist_d.push(st.ed.clone());
                st.hist_w.push(st.ew.clone());
            }
            if i >= exact_steps {
                for j in 0..nr {
                    st.max_d[j] = st.max_d[j].max(st.ed[j]);
                    st.max_w[j] = st.max_w[j].max(st.ew[j]);
                }
                if let Some((bar_d, bar_w)) = self.bounds(&st, &dirs.norms, i)? {
                    return Ok(Walked {
                        hist_d: st.hist_d,
                        hist_w: st.hist_w,
                        bar_d,
                        bar_w,
                        tail_steps: i,
                    });
                }
            }
            if i > MAX_TAIL_STEPS {
                return Err(TighteningError::NoConvergence(MAX_TAIL_STEPS));
            }
        }
    }

    /// Step i → i+1 of η^d and η^w, with `dirs_i` = R Φ^i.
    fn advance(
        &self,
        st: &mut StepSums,
        dirs_i: &DMatrix<f64>,
        i: usize,
    ) -> Result<(), TighteningError> {
        let input = self.input;
        for j in 0..self.nr {
            let dir: DVector<f64> = dirs_i.row(j).transpose();
            st.ed[j] += input.d_set.support(&dir)?;
        }
        match self.method {
            // Steps 1..=L are sampled (with blocks of data, those that have enough blocks);
            // beyond, the bound needs only W's exact supports.
            StochasticMethod::Scenario if i < self.sampled_steps => {
                if let Some(q) = self.quantiles {
                    st.ew
                        .copy_from(&spread(&q.per_step[i + 1], self.map, self.nr));
                }
            }
            StochasticMethod::Scenario => {
                for j in 0..self.nr {
                    let dir: DVector<f64> = dirs_i.row(j).transpose();
                    st.w_tail[j] += input.w.set().support(&dir)?;
                    st.ew[j] = self.base_w[j] + st.w_tail[j];
                }
            }
            StochasticMethod::Chebyshev => {
                st.cov =
                    input.phi * &st.cov * input.phi.transpose() + input.w.second_moment_bound();
                for j in 0..self.nr {
                    let rj = self.rows.row(j);
                    let v = (rj * &st.cov * rj.transpose())[(0, 0)].max(0.0);
                    st.ew[j] = self.kappa[j] * v.sqrt();
                }
            }
        }
        for j in (0..self.nr).filter(|&j| self.map[j].is_none()) {
            let dir: DVector<f64> = dirs_i.row(j).transpose();
            st.w_sure[j] += input.w.set().support(&dir)?;
            st.ew[j] = st.w_sure[j];
        }
        Ok(())
    }

    /// The bounds η̄^d, η̄^w from step i on, if the tail bound from step i on is within the
    /// tolerance.
    fn bounds(
        &self,
        st: &StepSums,
        norms: &[Vec<f64>],
        i: usize,
    ) -> Result<Option<Limits>, TighteningError> {
        let (nr, input, w_radius) = (self.nr, self.input, self.w_radius);
        // Tail bound from step i on.
        let mut worst = 0.0f64;
        let mut tails = vec![0.0; nr];
        for (j, tail) in tails.iter_mut().enumerate() {
            let s: f64 = (0..self.m_pow).map(|t| norms[i + t][j]).sum::<f64>() * self.geo;
            *tail = s;
            worst = worst.max(s * (input.d_radius + w_radius));
        }
        if worst <= self.settings.tail_tolerance {
            self.limits(st, &tails).map(Some)
        } else {
            Ok(None)
        }
    }

    /// η̄^d, η̄^w from the current sums and the tail bound `tails` of each row.
    fn limits(&self, st: &StepSums, tails: &[f64]) -> Result<Limits, TighteningError> {
        let (nr, input, w_radius) = (self.nr, self.input, self.w_radius);
        let mut bd = DVector::zeros(nr);
        let mut bw = DVector::zeros(nr);
        for j in 0..nr {
            bd[j] = st.max_d[j].max(st.ed[j] + tails[j] * input.d_radius);
            bw[j] = match self.method {
                StochasticMethod::Scenario => self.base_w[j] + st.w_tail[j] + tails[j] * w_radius,
                StochasticMethod::Chebyshev => st.max_w[j].max(st.ew[j] + tails[j] * w_radius),
            };
        }
        if self.method == StochasticMethod::Chebyshev {
            // P_i ≤ P_∞ exactly, so the Chebyshev bound has a closed-form limit.
            let p_inf =
                solve_discrete_lyapunov(&input.phi.transpose(), input.w.second_moment_bound())?;
            for j in 0..nr {
                let rj = self.rows.row(j);
                let v = (rj * &p_inf * rj.transpose())[(0, 0)].max(0.0);
                bw[j] = self.kappa[j] * v.sqrt();
            }
        }
        for j in (0..nr).filter(|&j| self.map[j].is_none()) {
            bw[j] = st.w_sure[j] + tails[j] * w_radius;
        }
        Ok((bd, bw))
    }
}

/// The tubes from the walk's rows (state rows, then input rows), split into η and μ.
fn assemble_tubes(
    walked: Walked,
    r: usize,
    q: usize,
    exact_steps: usize,
    source: TighteningSource,
    info: SampleInfo,
) -> Tubes {
    let split = |v: &DVector<f64>| (v.rows(0, r).into_owned(), v.rows(r, q).into_owned());
    let mut t = Tubes {
        eta_d: vec![],
        eta_w: vec![],
        eta_w_raw: vec![],
        eta: vec![],
        mu_d: vec![],
        mu_w: vec![],
        mu_w_raw: vec![],
        mu: vec![],
        eta_bar: DVector::zeros(r),
        mu_bar: DVector::zeros(q),
        eta_bar_d: DVector::zeros(r),
        eta_bar_w: DVector::zeros(r),
        mu_bar_d: DVector::zeros(q),
        mu_bar_w: DVector::zeros(q),
        tail_steps: walked.tail_steps,
        exact_steps,
        samples: info.samples,
        source,
        sampled_steps: info.sampled_steps,
        discarded: info.discarded,
    };
    for (d, w) in walked.hist_d.iter().zip(walked.hist_w.iter()) {
        let (dx, du) = split(d);
        let (wx, wu) = split(w);
        t.eta.push(&dx + &wx);
        t.mu.push(&du + &wu);
        t.eta_d.push(dx);
        t.eta_w.push(wx);
        t.mu_d.push(du);
        t.mu_w.push(wu);
    }
    let (bdx, bdu) = split(&walked.bar_d);
    let (bwx, bwu) = split(&walked.bar_w);
    t.eta_bar = &bdx + &bwx;
    t.mu_bar = &bdu + &bwu;
    t.eta_bar_d = bdx;
    t.eta_bar_w = bwx;
    t.mu_bar_d = bdu;
    t.mu_bar_w = bwu;
    t
}

/// Replaces η_i and μ_i by their running maxima (η from i = 1, since z_0 = x_k carries no state
/// row; μ from μ_0 = 0) and raises η̄, μ̄ to at least the last of them, keeping the exact
/// deterministic parts: η_i^w becomes max_{1≤l≤i}(η_l^d + η_l^w) − η_i^d ≥ η_i^w.
///
/// Why: the scenario quantiles are sampled, so η_i^w can dip (dcdc_recursive.toml: 0.1693 at
/// i = 4, 0.1678 at i = 5), and D need not contain 0, so η_i^d can fall. A back-off that falls
/// from step i to i + 1 breaks the invariance of the plain terminal set under
/// (z, θ̃) ↦ (x̃ + Φ(z − x̃), θ̃) and the feasibility of the shifted plan with δ = 0. Raising
/// a back-off only strengthens (11) and (15).
fn make_monotone(t: &mut Tubes) {
    fn running_max(
        total: &mut [DVector<f64>],
        det: &[DVector<f64>],
        sto: &mut [DVector<f64>],
        bar: &mut DVector<f64>,
        bar_d: &DVector<f64>,
        bar_w: &mut DVector<f64>,
        first: usize,
    ) {
        for i in (first + 1)..total.len() {
            let prev = total[i - 1].clone();
            for j in 0..prev.len() {
                if prev[j] > total[i][j] {
                    total[i][j] = prev[j];
                    sto[i][j] = prev[j] - det[i][j];
                }
            }
        }
        if let Some(last) = total.last() {
            for j in 0..bar.len() {
                if last[j] > bar[j] {
                    bar[j] = last[j];
                    bar_w[j] = last[j] - bar_d[j];
                }
            }
        }
    }
    t.eta_w_raw = t.eta_w.clone();
    t.mu_w_raw = t.mu_w.clone();
    // η_0 = 0 is no row's back-off (the state rows start at i = 1); μ_0 = 0 is the hard input
    // row's, so the input maxima start there.
    let first_state = 1.min(t.eta.len().saturating_sub(1));
    running_max(
        &mut t.eta,
        &t.eta_d,
        &mut t.eta_w,
        &mut t.eta_bar,
        &t.eta_bar_d,
        &mut t.eta_bar_w,
        first_state,
    );
    running_max(
        &mut t.mu,
        &t.mu_d,
        &mut t.mu_w,
        &mut t.mu_bar,
        &t.mu_bar_d,
        &mut t.mu_bar_w,
        0,
    );
}

/// The power M with ‖Φ^M‖_F ≤ 1/2 and the factor 1/(1 − ‖Φ^M‖_F) of the geometric tail bound
/// Σ_{t ≥ T} ‖Φ'^t v‖ ≤ factor · Σ_{T ≤ t < T+M} ‖Φ'^t v‖ (used by the tubes and the recursive
/// tubes).
pub(crate) fn contraction_power(phi: &DMatrix<f64>) -> Result<(usize, f64), TighteningError> {
    let mut pm = phi.clone();
    let mut m_pow = 1usize;
    while pm.norm() > 0.5 {
        pm = &pm * phi;
        m_pow += 1;
        if m_pow > MAX_TAIL_STEPS {
            return Err(TighteningError::NoConvergence(MAX_TAIL_STEPS));
        }
    }
    Ok((m_pow, 1.0 / (1.0 - pm.norm())))
}

/// Samples per chunk of [`SampleChunks`] (fixed, so that the samples do not depend on the
/// number of threads).
const SAMPLE_CHUNK: usize = 1024;

/// The error samples e^(s)_i of the scenario method, propagated in chunks of
/// [`SAMPLE_CHUNK`] in parallel; chunk c draws from the ChaCha8 stream (seed, c).
struct SampleChunks {
    chunks: Vec<SampleChunk>,
}

struct SampleChunk {
    rng: ChaCha8Rng,
    paths: DMatrix<f64>,
    next: DMatrix<f64>,
    /// (rows · paths)ᵀ (chunk size × nr): each row's projections contiguous.
    proj_t: DMatrix<f64>,
    wbuf: DVector<f64>,
}

impl SampleChunks {
    fn new(seed: u64, samples: usize, n: usize, nr: usize) -> Self {
        let chunks = (0..samples.div_ceil(SAMPLE_CHUNK))
            .map(|c| {
                let len = SAMPLE_CHUNK.min(samples - c * SAMPLE_CHUNK);
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(c as u64);
                SampleChunk {
                    rng,
                    paths: DMatrix::zeros(n, len),
                    next: DMatrix::zeros(n, len),
                    proj_t: DMatrix::zeros(len, nr),
                    wbuf: DVector::zeros(n),
                }
            })
            .collect();
        Self { chunks }
    }

    /// e ← Φ e + w for every sample, then the projections onto the rows.
    fn step(&mut self, phi: &DMatrix<f64>, rows_t: &DMatrix<f64>, w: &StochasticDisturbance) {
        use rayon::prelude::*;
        self.chunks.par_iter_mut().for_each(|c| {
            c.next.gemm(1.0, phi, &c.paths, 0.0);
            for s in 0..c.next.ncols() {
                w.sample_fast(&mut c.rng, &mut c.wbuf);
                let mut col = c.next.column_mut(s);
                col += &c.wbuf;
            }
            std::mem::swap(&mut c.paths, &mut c.next);
            c.proj_t.gemm_tr(1.0, &c.paths, rows_t, 0.0);
        });
    }

    /// For each row j the (discarded_j + 1)-th largest projection, into `out[j]`.
    fn quantiles(&self, discarded: &[usize], scratch: &mut [Vec<f64>], out: &mut DVector<f64>) {
        use rayon::prelude::*;
        let values: Vec<f64> = scratch
            .par_iter_mut()
            .enumerate()
            .map(|(j, buf)| {
                let mut o = 0;
                for c in &self.chunks {
                    let col = c.proj_t.column(j);
                    let len = col.len();
                    buf[o..o + len].copy_from_slice(col.as_slice());
                    o += len;
                }
                let idx = buf.len() - 1 - discarded[j];
                *buf.select_nth_unstable_by(idx, |a, b| a.total_cmp(b)).1
            })
            .collect();
        for (o, v) in out.iter_mut().zip(values) {
            *o = v;
        }
    }
}

fn eps_key(j: usize, r: usize) -> String {
    if j < r {
        format!("constraints.state[{j}].epsilon")
    } else {
        "constraints.input.epsilon".to_string()
    }
}

fn row_norms(m: &DMatrix<f64>) -> Vec<f64> {
    (0..m.nrows()).map(|j| m.row(j).norm()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sets::BoxSet;
    use crate::uncertainty::{DisturbanceSet, StochasticKind};

    fn scalar_case(method: StochasticMethod) -> Tubes {
        // x⁺ = 0.5 x + d + w, K = 0 (m = 1, B irrelevant), D = [-0.1, 0.2], w ~ U[-1, 1].
        let phi = DMatrix::from_element(1, 1, 0.5);
        let k = DMatrix::zeros(1, 1);
        let h = DMatrix::from_element(1, 1, 1.0);
        let g = DMatrix::from_row_slice(2, 1, &[1.0, -1.0]);
        let d = BoxSet::new(
            DVector::from_element(1, -0.1),
            DVector::from_element(1, 0.2),
        )
        .unwrap();
        let wset = BoxSet::new(
            DVector::from_element(1, -1.0),
            DVector::from_element(1, 1.0),
        )
        .unwrap();
        let w = StochasticDisturbance::new(DisturbanceSet::Box(wset), StochasticKind::Uniform, "w")
            .unwrap();
        let input = TubeInput {
            phi: &phi,
            k: &k,
            h: &h,
            eps_x: &[0.2],
            g: &g,
            eps_u: 0.2,
            d_set: &d,
            d_radius: 0.2,
            w: &w,
            exact_steps: 6,
        };
        let settings = TighteningSettings {
            method,
            ..Default::default()
        };
        probabilistic_tubes(&input, &settings).unwrap()
    }

    #[test]
    fn deterministic_part_is_exact_geometric_sum() {
        let t = scalar_case(StochasticMethod::Scenario);
        for i in 0..=6 {
            let expect = 0.2 * (1.0 - 0.5f64.powi(i as i32)) / 0.5;
            assert!((t.eta_d[i][0] - expect).abs() < 1e-12, "i={i}");
        }
        assert!(t.eta_bar_d[0] >= 0.4 - 1e-12 && t.eta_bar_d[0] <= 0.4 + 1e-6);
        // K = 0: the input rows see no error.
        assert!(t.mu_d.iter().all(|v| v.norm() == 0.0));
        assert_eq!(t.eta[0][0], 0.0);
    }

    #[test]
    fn scenario_quantile_upper_bounds_exact_one_step_quantile() {
        let t = scalar_case(StochasticMethod::Scenario);
        // i = 1: e = w ~ U[-1, 1], 0.8-quantile = 0.6. The scenario value is an upper bound
        // with high confidence: the (k+1)-th largest of S samples, an empirical quantile at
        // level p = 1 − (k + 1)/S ≈ 0.82, whose value 2p − 1 it matches within four standard
        // deviations 2·sqrt(p(1 − p)/S) (≈ 0.008 for S ≈ 9000).
        let v = t.eta_w[1][0];
        let s = t.samples as f64;
        let p = 1.0 - (t.discarded[0] as f64 + 1.0) / s;
        let sd = 2.0 * (p * (1.0 - p) / s).sqrt();
        assert!(v >= 0.6, "{v}");
        assert!(
            (v - (2.0 * p - 1.0)).abs() <= 4.0 * sd,
            "{v} vs {} ± {}",
            2.0 * p - 1.0,
            4.0 * sd
        );
        assert!(t.eta_bar_w[0] >= t.eta_w[6][0]);
    }

    #[test]
    fn chebyshev_matches_formula() {
        let t = scalar_case(StochasticMethod::Chebyshev);
        // Var(w) = 1/3, P_i = (1/3) Σ_{t<i} 0.25^t, κ = 2.
        for i in 1..=6usize {
            let p: f64 = (0..i as i32).map(|t| 0.25f64.powi(t)).sum::<f64>() / 3.0;
            assert!((t.eta_w[i][0] - 2.0 * p.sqrt()).abs() < 1e-12);
        }
        let p_inf = (1.0 / 3.0) / 0.75;
        assert!((t.eta_bar_w[0] - 2.0 * f64::sqrt(p_inf)).abs() < 1e-9);
    }

    #[test]
    fn chebyshev_uses_the_bound_of_an_estimated_moment() {
        // w ~ N(0, 1) truncated to the polytope {|w| ≤ 1}: no exact method, so E[w²] is
        // estimated and the tubes must use M̂ + δ (P_i = (M̂ + δ) Σ_{t<i} 0.25^t), not M̂.
        let phi = DMatrix::from_element(1, 1, 0.5);
        let k = DMatrix::zeros(1, 1);
        let h = DMatrix::from_element(1, 1, 1.0);
        let g = DMatrix::from_row_slice(2, 1, &[1.0, -1.0]);
        let d = BoxSet::new(
            DVector::from_element(1, -0.1),
            DVector::from_element(1, 0.2),
        )
        .unwrap();
        let p = crate::sets::HPolytope::new(
            DMatrix::from_row_slice(2, 1, &[1.0, -1.0]),
            DVector::from_element(2, 1.0),
        )
        .unwrap();
        let w = StochasticDisturbance::new(
            DisturbanceSet::polytope(p, "w").unwrap(),
            StochasticKind::TruncatedGaussian {
                covariance: DMatrix::from_element(1, 1, 1.0),
            },
            "w",
        )
        .unwrap();
        let m_hat = w.second_moment()[(0, 0)];
        let bound = w.second_moment_bound()[(0, 0)];
        assert!(bound > m_hat + 1e-3, "{bound} vs {m_hat}");
        let input = TubeInput {
            phi: &phi,
            k: &k,
            h: &h,
            eps_x: &[0.2],
            g: &g,
            eps_u: 0.2,
            d_set: &d,
            d_radius: 0.2,
            w: &w,
            exact_steps: 4,
        };
        let settings = TighteningSettings {
            method: StochasticMethod::Chebyshev,
            ..Default::default()
        };
        let t = probabilistic_tubes(&input, &settings).unwrap();
        for i in 1..=4usize {
            let p: f64 = (0..i as i32).map(|t| 0.25f64.powi(t)).sum::<f64>() * bound;
            assert!((t.eta_w[i][0] - 2.0 * p.sqrt()).abs() < 1e-12, "i={i}");
        }
        assert!((t.eta_bar_w[0] - 2.0 * (bound / 0.75).sqrt()).abs() < 1e-9);
    }
}
