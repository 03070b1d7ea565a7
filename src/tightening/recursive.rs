//! Recursively feasible probabilistic tubes (Section 4.5; Kouvaritakis et al. 2010, Thm. 3).
//!
//! The plain back-offs η_i of Proposition 2 bound the error i steps ahead *as seen from time
//! k*. At time k + 1 the first disturbance δ_k = d_k + w_k has been realized and the shifted
//! plan's step i is the old step i + 1 moved by Φ^i δ_k, so the plan that met η_{i+1} need not
//! meet η_i any more. The recursive back-offs τ_i close that gap: they are the smallest ones
//! with τ_i ≥ η_i (the chance constraint) and τ_{i+1} ≥ τ_i + σ_Δ(Φ'^i h_j) (the shifted plan
//! stays feasible for every δ_k ∈ Δ = D ⊕ W), that is
//!
//! ```text
//! τ_1 = η_1,   τ_{i+1} = max(η_{i+1}, τ_i + σ_Δ(Φ'^i h_j)),
//! i.e. τ_i = max_{0 ≤ l < i} ( Σ_{t=i−l}^{i−1} σ_Δ(Φ'^t h_j) + η_{i−l} ),
//! ```
//!
//! the maximum over how many of the first disturbances are taken at their worst and the rest
//! in probability, which is the form of Kouvaritakis et al. (2010), Thm. 3, with the
//! deterministic part η^d (already a worst case, and exactly additive) carried along. The input
//! back-offs follow from the rows g_j'K with μ_0 = 0 (the applied input is exact).
//!
//! Beyond the exact steps L = N + N̂ the plain tubes are known only through their bounds η̄, μ̄,
//! so the tail continues as τ_{L+t+1} = max(η̄, τ_{L+t} + max(σ_Δ(Φ'^{L+t} h_j), 0)):
//! nondecreasing, recursive, ≥ η_{L+t+1}, and bounded by τ̄ = max(η̄, τ_L) + Σ_{t ≥ L}
//! |σ_Δ(Φ'^t h_j)| — the bound the terminal set for tracking uses for its steady states and in
//! its finite-determination test ([`crate::terminal`]).

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use super::probabilistic::contraction_power;
use super::{TighteningError, Tubes};
use crate::sets::SupportFunction;

/// The largest number of steps the tail bound may need.
const MAX_TAIL_STEPS: usize = 200_000;

/// What the recursive back-offs depend on besides the plain tubes.
pub struct RecursiveInput<'a> {
    /// Φ = A + BK.
    pub phi: &'a DMatrix<f64>,
    /// K.
    pub k: &'a DMatrix<f64>,
    /// State constraint rows H.
    pub h: &'a DMatrix<f64>,
    /// Input constraint rows G.
    pub g: &'a DMatrix<f64>,
    /// Δ, the one-step disturbance set D ⊕ W (W alone for a controller that ignores D).
    pub delta: &'a dyn SupportFunction,
    /// An upper bound of max_{δ ∈ Δ} ‖δ‖₂ (for the tail bound).
    pub delta_radius: f64,
    /// The tail beyond the last summed step is made smaller than this (absolute).
    pub tail_tolerance: f64,
    /// Whether Δ is W alone (a controller that does not model the mismatch, such as stochastic
    /// MPC): recorded in the result, so that the design's certificate uses the same Δ.
    pub ignores_mismatch: bool,
}

/// The recursive back-offs τ_i (state) and their input counterparts, i = 0..=L.
#[derive(Debug, Clone, Serialize)]
pub struct RecursiveTubes {
    /// τ_i for i = 0..=L (τ_0 = 0 is unused: states are constrained from i = 1).
    pub eta: Vec<DVector<f64>>,
    /// The input back-offs for i = 0..=L (0 at i = 0).
    pub mu: Vec<DVector<f64>>,
    /// σ_Δ(Φ'^i h_j) for i = 0..=L: what one realized step adds to the state back-offs.
    pub step_x: Vec<DVector<f64>>,
    /// σ_Δ(Φ'^i K' g_j) for i = 0..=L.
    pub step_u: Vec<DVector<f64>>,
    /// η̄ of the plain tubes: the floor of the tail beyond L.
    pub eta_floor: DVector<f64>,
    /// μ̄ of the plain tubes.
    pub mu_floor: DVector<f64>,
    /// τ̄ ≥ τ_i for every i (the tail's limit bound).
    pub eta_bar: DVector<f64>,
    /// The input counterpart of τ̄.
    pub mu_bar: DVector<f64>,
    /// L = N + N̂.
    pub exact_steps: usize,
    /// Whether Δ was W alone rather than D ⊕ W ([`RecursiveInput::ignores_mismatch`]).
    pub ignores_mismatch: bool,
}

/// σ_Δ along the state rows and the input rows (through K) of Φ^t, given `rows_phi` = the
/// rows of [H; G K] times Φ^t.
pub fn step_supports(
    delta: &dyn SupportFunction,
    rows_phi: &DMatrix<f64>,
    r: usize,
) -> Result<(DVector<f64>, DVector<f64>), crate::sets::SetError> {
    let nr = rows_phi.nrows();
    let mut out = DVector::zeros(nr);
    for j in 0..nr {
        out[j] = delta.support(&rows_phi.row(j).transpose())?;
    }
    Ok((
        out.rows(0, r).into_owned(),
        out.rows(r, nr - r).into_owned(),
    ))
}

/// The rows [H; G K].
pub fn tube_rows_of(h: &DMatrix<f64>, g: &DMatrix<f64>, k: &DMatrix<f64>) -> DMatrix<f64> {
    let (r, q, n) = (h.nrows(), g.nrows(), h.ncols());
    let mut rows = DMatrix::zeros(r + q, n);
    rows.rows_mut(0, r).copy_from(h);
    rows.rows_mut(r, q).copy_from(&(g * k));
    rows
}

/// The recursive back-offs for the plain tubes `plain` (see the module documentation).
pub fn recursive_tubes(
    plain: &Tubes,
    input: &RecursiveInput<'_>,
) -> Result<RecursiveTubes, TighteningError> {
    let l = plain.exact_steps;
    let (r, q) = (input.h.nrows(), input.g.nrows());
    if plain.eta.len() != l + 1 || plain.mu.len() != l + 1 {
        return Err(TighteningError::Dimension {
            what: "steps of the plain tubes (eta and mu)",
            expected: l + 1,
            found: plain.eta.len().min(plain.mu.len()),
        });
    }
    // rows · Φ^i for i = 0..=L; `cur` ends at rows · Φ^L, where the tail starts.
    let mut cur = tube_rows_of(input.h, input.g, input.k);
    let mut step_x = Vec::with_capacity(l + 1);
    let mut step_u = Vec::with_capacity(l + 1);
    for i in 0..=l {
        let (sx, su) = step_supports(input.delta, &cur, r)?;
        step_x.push(sx);
        step_u.push(su);
        if i < l {
            cur = &cur * input.phi;
        }
    }
    let mut eta = vec![DVector::zeros(r); l + 1];
    let mut mu = vec![DVector::zeros(q); l + 1];
    if l >= 1 {
        eta[1] = plain.eta[1].clone();
    }
    for i in 1..l {
        eta[i + 1] = (&eta[i] + &step_x[i]).sup(&plain.eta[i + 1]);
    }
    for i in 0..l {
        mu[i + 1] = (&mu[i] + &step_u[i]).sup(&plain.mu[i + 1]);
    }
    let bound = tail_bound(input, cur, r, q)?;
    let eta_bar = eta[l].sup(&plain.eta_bar) + bound.rows(0, r);
    let mu_bar = mu[l].sup(&plain.mu_bar) + bound.rows(r, q);
    Ok(RecursiveTubes {
        eta,
        mu,
        step_x,
        step_u,
        eta_floor: plain.eta_bar.clone(),
        mu_floor: plain.mu_bar.clone(),
        eta_bar,
        mu_bar,
        exact_steps: l,
        ignores_mismatch: input.ignores_mismatch,
    })
}

/// The bound of Σ_{t ≥ L} |σ_Δ(Φ'^t r_j)| per row (state rows, then input rows), from
/// `cur` = rows · Φ^L on.
fn tail_bound(
    input: &RecursiveInput<'_>,
    mut cur: DMatrix<f64>,
    r: usize,
    q: usize,
) -> Result<DVector<f64>, TighteningError> {
    // Tail: Σ_{t ≥ L} |σ_Δ(Φ'^t r_j)| ≤ Σ_{L≤t<T} |σ_Δ| + r_Δ Σ_{t ≥ T} ‖Φ'^t r_j‖, the last sum
    // bounded geometrically through a power M with ‖Φ^M‖_F ≤ 1/2.
    let (m_pow, geo) = contraction_power(input.phi)?;
    let mut window: std::collections::VecDeque<DMatrix<f64>> = std::collections::VecDeque::new();
    let mut next = cur.clone();
    for _ in 0..m_pow {
        window.push_back(next.clone());
        next = &next * input.phi;
    }
    let nr = r + q;
    let mut sum = DVector::<f64>::zeros(nr);
    let mut steps = 0usize;
    let tails = loop {
        // Geometric bound of Σ_{t ≥ current} ‖Φ'^t r_j‖ from the window of M powers.
        let mut worst = 0.0f64;
        let mut tails = DVector::zeros(nr);
        for j in 0..nr {
            let s: f64 = window.iter().map(|m| m.row(j).norm()).sum::<f64>() * geo;
            tails[j] = s * input.delta_radius;
            worst = worst.max(tails[j]);
        }
        if worst <= input.tail_tolerance {
            break tails;
        }
        let (sx, su) = step_supports(input.delta, &cur, r)?;
        for j in 0..r {
            sum[j] += sx[j].abs();
        }
        for j in 0..q {
            sum[r + j] += su[j].abs();
        }
        window.pop_front();
        window.push_back(next.clone());
        next = &next * input.phi;
        cur = &cur * input.phi;
        steps += 1;
        if steps > MAX_TAIL_STEPS {
            return Err(TighteningError::NoConvergence(MAX_TAIL_STEPS));
        }
    };
    Ok(&sum + &tails)
}

impl RecursiveTubes {
    /// The back-offs of the tail steps L + t + 1 from those of step L + t and the supports
    /// σ_Δ along Φ^{L+t} (state rows, input rows): `max(floor, τ + max(σ, 0))`.
    pub fn tail_next(
        &self,
        eta: &DVector<f64>,
        mu: &DVector<f64>,
        sx: &DVector<f64>,
        su: &DVector<f64>,
    ) -> (DVector<f64>, DVector<f64>) {
        let ex = (eta + sx.map(|v| v.max(0.0))).sup(&self.eta_floor);
        let eu = (mu + su.map(|v| v.max(0.0))).sup(&self.mu_floor);
        (ex, eu)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sets::BoxSet;
    use crate::tightening::{probabilistic_tubes, StochasticMethod, TighteningSettings, TubeInput};
    use crate::uncertainty::{DisturbanceSet, StochasticDisturbance, StochasticKind};

    fn scalar() -> (Tubes, RecursiveTubes) {
        let phi = DMatrix::from_element(1, 1, 0.5);
        let k = DMatrix::from_element(1, 1, -0.5);
        let h = DMatrix::from_element(1, 1, 1.0);
        let g = DMatrix::from_row_slice(2, 1, &[1.0, -1.0]);
        let d = BoxSet::new(
            DVector::from_element(1, -0.1),
            DVector::from_element(1, 0.1),
        )
        .unwrap();
        let wset = BoxSet::new(
            DVector::from_element(1, -1.0),
            DVector::from_element(1, 1.0),
        )
        .unwrap();
        let w = StochasticDisturbance::new(DisturbanceSet::Box(wset), StochasticKind::Uniform, "w")
            .unwrap();
        let plain = probabilistic_tubes(
            &TubeInput {
                phi: &phi,
                k: &k,
                h: &h,
                eps_x: &[0.2],
                g: &g,
                eps_u: 0.2,
                d_set: &d,
                d_radius: 0.1,
                w: &w,
                exact_steps: 6,
            },
            &TighteningSettings {
                method: StochasticMethod::Chebyshev,
                ..TighteningSettings::default()
            },
        )
        .unwrap();
        let delta = BoxSet::new(
            DVector::from_element(1, -1.1),
            DVector::from_element(1, 1.1),
        )
        .unwrap();
        let rec = recursive_tubes(
            &plain,
            &RecursiveInput {
                phi: &phi,
                k: &k,
                h: &h,
                g: &g,
                delta: &delta,
                delta_radius: 1.1,
                tail_tolerance: 1e-9,
                ignores_mismatch: false,
            },
        )
        .unwrap();
        (plain, rec)
    }

    #[test]
    fn recursion_matches_the_maximum_over_realized_steps() {
        let (plain, rec) = scalar();
        // Thm. 3 form: τ_i = max_{0 ≤ l < i} Σ_{t=i−l}^{i−1} σ_Δ(Φ^t) + η_{i−l}, σ_Δ(Φ^t) = 1.1·0.5^t.
        for i in 1..=plain.exact_steps {
            let mut best = f64::NEG_INFINITY;
            for l in 0..i {
                let s: f64 = (i - l..i).map(|t| 1.1 * 0.5f64.powi(t as i32)).sum();
                best = best.max(s + plain.eta[i - l][0]);
            }
            assert!((rec.eta[i][0] - best).abs() < 1e-12, "i = {i}");
            assert!(rec.eta[i][0] >= plain.eta[i][0]);
        }
    }

    #[test]
    fn shifted_plan_stays_feasible_and_tail_is_bounded() {
        let (plain, rec) = scalar();
        for i in 1..plain.exact_steps {
            // τ_{i+1} ≥ τ_i + σ_Δ(Φ'^i h).
            assert!(rec.eta[i + 1][0] >= rec.eta[i][0] + rec.step_x[i][0] - 1e-15);
            for j in 0..2 {
                assert!(rec.mu[i + 1][j] >= rec.mu[i][j] + rec.step_u[i][j] - 1e-15);
            }
        }
        assert_eq!(rec.mu[0], DVector::zeros(2));
        // Tail from L on reaches at most τ̄.
        let (mut ex, mut eu) = (rec.eta[6].clone(), rec.mu[6].clone());
        for t in 6..200 {
            let sx = DVector::from_element(1, 1.1 * 0.5f64.powi(t));
            let su = DVector::from_element(2, 0.55 * 0.5f64.powi(t));
            (ex, eu) = rec.tail_next(&ex, &eu, &sx, &su);
            assert!(ex[0] <= rec.eta_bar[0] + 1e-12);
            assert!(eu[0] <= rec.mu_bar[0] + 1e-12 && eu[1] <= rec.mu_bar[1] + 1e-12);
        }
        // The limit bound is tight up to the floor: Σ_{t ≥ 6} 1.1·0.5^t = 2.2·0.5^6.
        let limit = rec.eta[6][0].max(plain.eta_bar[0]) + 2.2 * 0.5f64.powi(6);
        assert!((rec.eta_bar[0] - limit).abs() < 1e-8);
    }
}
