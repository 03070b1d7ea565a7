//! The tube gain chosen for the tube (`feedback = "min_tightening"`): the stabilizing
//! K that minimizes the largest ratio of the robust tightening to the constraint bound,
//!
//! ```text
//! J(K) = max( max_j σ_E(h_j) / f_j ,  max_i σ_{KE}(g_i) / g_i ),
//! ```
//!
//! where E = ⊕_{t≥0} Φ^t (D ⊕ W), Φ = A + BK, is the minimal RPI set of the error
//! `e⁺ = Φ e + d + w` (its support is `Σ_t σ_D(Φ'^t v) + σ_W(Φ'^t v)`, summed until the terms
//! are negligible). J < 1 is necessary, not sufficient, for robust tube MPC: J uses the exact
//! minimal RPI set, not the (larger) outer approximation of E that the QP tightens by, and it
//! ignores the steady-state rows of the terminal set and the initial state x_0. The search is
//! Nelder–Mead over the m·n entries of K, started from the LQR gain: J is continuous but not
//! smooth (a maximum of rows), and m·n is small. It keeps the closed loop at least as fast as
//! ρ(Φ) ≤ max(0.95, ρ of the LQR gain) ([`MAX_SPECTRAL_RADIUS`]). Deterministic.

use nalgebra::{DMatrix, DVector};

use crate::linalg::spectral_radius;
use crate::problem::Problem;
use crate::sets::SupportFunction;

/// The search keeps ρ(A + BK) at most this, or the LQR gain's ρ if that is larger.
pub const MAX_SPECTRAL_RADIUS: f64 = 0.95;
/// Terms of the support series below this fraction of the sum so far end it.
const SERIES_TOL: f64 = 1e-10;
/// Longest support series (a closed loop slower than this is scored as unusable).
const SERIES_CAP: usize = 5_000;
/// Iterations of the simplex search per entry of K.
const ITERATIONS_PER_ENTRY: usize = 200;
/// The search stops when the simplex's values differ by less than this (relative).
const VALUE_TOL: f64 = 1e-7;

/// J(K) (see the module doc); `+∞` for a gain that does not stabilize (A, B), a support
/// series that does not converge, or a bound that is not positive.
pub fn tightening_ratio(problem: &Problem, k: &DMatrix<f64>) -> f64 {
    let model = &problem.model;
    let phi = model.a() + model.b() * k;
    if !(spectral_radius(&phi) < 1.0 - 1e-9) {
        return f64::INFINITY;
    }
    let c = &problem.constraints;
    let phi_t = phi.transpose();
    let support = |v: DVector<f64>| -> f64 {
        let mut dir = v;
        let mut sum = 0.0;
        for _ in 0..SERIES_CAP {
            let term = match (problem.d_set.support(&dir), problem.w.set().support(&dir)) {
                (Ok(a), Ok(b)) => a + b,
                _ => return f64::INFINITY,
            };
            sum += term;
            if term.abs() <= SERIES_TOL * sum.abs().max(f64::MIN_POSITIVE) {
                return sum;
            }
            dir = &phi_t * dir;
        }
        f64::INFINITY
    };
    let mut worst = 0.0_f64;
    for j in 0..c.h.nrows() {
        if !(c.f[j] > 0.0) {
            return f64::INFINITY;
        }
        worst = worst.max(support(c.h.row(j).transpose()) / c.f[j]);
    }
    for i in 0..c.g.nrows() {
        if !(c.g_rhs[i] > 0.0) {
            return f64::INFINITY;
        }
        worst = worst.max(support(k.transpose() * c.g.row(i).transpose()) / c.g_rhs[i]);
    }
    worst
}

/// The gain of smallest [`tightening_ratio`] found by Nelder–Mead from `start` (the LQR gain),
/// with its ratio. Never worse than `start`.
pub fn min_tightening_gain(problem: &Problem, start: &DMatrix<f64>) -> (DMatrix<f64>, f64) {
    let (m, n) = start.shape();
    let dim = m * n;
    let model = &problem.model;
    let rho_of = |k: &DMatrix<f64>| spectral_radius(&(model.a() + model.b() * k));
    // A slower closed loop than this is not searched: its E needs thousands of terms (and an
    // exact E for robust tube MPC thousands of facets), and a tiny bound would otherwise
    // drive K towards 0, i.e. towards the open loop.
    let rho_cap = MAX_SPECTRAL_RADIUS.max(rho_of(start));
    let f = |x: &[f64]| {
        let k = DMatrix::from_column_slice(m, n, x);
        if rho_of(&k) > rho_cap {
            return f64::INFINITY;
        }
        tightening_ratio(problem, &k)
    };
    let mut pts = initial_simplex(start, &f);
    for _ in 0..ITERATIONS_PER_ENTRY * dim {
        pts.sort_by(|a, b| a.1.total_cmp(&b.1));
        let (best, worst) = (pts[0].1, pts[dim].1);
        if worst.is_finite() && (worst - best).abs() <= VALUE_TOL * best.abs().max(1e-12) {
            break;
        }
        let centroid: Vec<f64> = (0..dim)
            .map(|i| pts[..dim].iter().map(|p| p.0[i]).sum::<f64>() / dim as f64)
            .collect();
        let along = |t: f64| -> Vec<f64> {
            (0..dim)
                .map(|i| centroid[i] + t * (pts[dim].0[i] - centroid[i]))
                .collect()
        };
        let xr = along(-1.0);
        let fr = f(&xr);
        if fr < pts[0].1 {
            let xe = along(-2.0);
            let fe = f(&xe);
            pts[dim] = if fe < fr { (xe, fe) } else { (xr, fr) };
        } else if fr < pts[dim - 1].1 {
            pts[dim] = (xr, fr);
        } else {
            let xc = if fr < pts[dim].1 {
                along(-0.5)
            } else {
                along(0.5)
            };
            let fc = f(&xc);
            if fc < pts[dim].1.min(fr) {
                pts[dim] = (xc, fc);
            } else {
                // Shrink towards the best point.
                let b = pts[0].0.clone();
                for p in pts.iter_mut().skip(1) {
                    for (v, &bi) in p.0.iter_mut().zip(&b) {
                        *v = bi + 0.5 * (*v - bi);
                    }
                    p.1 = f(&p.0);
                }
            }
        }
    }
    pts.sort_by(|a, b| a.1.total_cmp(&b.1));
    let (x, v) = pts.swap_remove(0);
    (DMatrix::from_column_slice(m, n, &x), v)
}

/// The search's first simplex, each point with its value: `start` and one step along each
/// entry of K.
fn initial_simplex(start: &DMatrix<f64>, f: &impl Fn(&[f64]) -> f64) -> Vec<(Vec<f64>, f64)> {
    let (m, n) = start.shape();
    let dim = m * n;
    let x0: Vec<f64> = start.as_slice().to_vec();
    // Initial simplex: the start and one step along each entry, a fifth of the entry, at
    // least a twentieth of the entry's natural size |K|_row i · |K|_column j / |K|_max. That
    // size scales like the entry when inputs and states change units (K' = S_u K S_x⁻¹), so
    // the search, whose moves are affine, finds the same gain in any units; one size for all
    // entries (|K|_max) did not ( robust tube MPC's α differed by 9 % between two
    // statements of DC-DC).
    let top = start.amax();
    let natural = |e: usize| -> f64 {
        let (i, j) = (e % m, e / m);
        let size = if top > 0.0 && top.is_finite() {
            start.row(i).amax() * start.column(j).amax() / top
        } else {
            0.0
        };
        // An entry in a zero row or column of K has no natural size: the gain's, so that the
        // search still moves it (1e-3 for K = 0).
        if size > 0.0 {
            size
        } else if top > 0.0 && top.is_finite() {
            top
        } else {
            1e-3
        }
    };
    let mut pts: Vec<(Vec<f64>, f64)> = vec![(x0.clone(), f(&x0))];
    for e in 0..dim {
        let mut x = x0.clone();
        x[e] += (0.2 * x0[e].abs()).max(0.05 * natural(e));
        let v = f(&x);
        pts.push((x, v));
    }
    pts
}
