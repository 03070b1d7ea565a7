//! Robust tubes: an outer ε-approximation of the minimal robust positively invariant set of
//! `e⁺ = Φ e + δ`, δ ∈ Δ = D ⊕ W (Raković et al. 2005), with support functions, its
//! H-representation, and the tightenings X ⊖ E, U ⊖ KE of (10).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::sets::{minkowski_sum, BoxSet, HPolytope, SetError, SupportFunction};
use crate::uncertainty::DisturbanceSet;

/// Settings of the RPI approximation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RpiSettings {
    /// ε of Raković et al.: E ⊆ F_∞ ⊕ B_∞(ε). Scenario key `controller.rpi_epsilon`. Default 1e-4.
    pub epsilon: f64,
    /// The largest s searched. Default 10 000.
    pub max_s: usize,
}

impl Default for RpiSettings {
    fn default() -> Self {
        Self {
            epsilon: 1e-4,
            max_s: 10_000,
        }
    }
}

/// Why the RPI set could not be computed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum RpiError {
    /// Δ does not contain the origin in its interior.
    #[error("the RPI construction needs Δ = D ⊕ W to contain the origin in its interior (row {row}: offset {offset:.3e} <= 0)")]
    OriginNotInterior {
        /// Row of Δ's H-representation.
        row: usize,
        /// Its right-hand side.
        offset: f64,
    },
    /// s passed the cap.
    #[error("controller.rpi_epsilon: no s <= {cap} satisfies α(s) <= ε/(ε + M(s)) (α({cap}) = {alpha:.3e}, M = {m:.3e}); the closed loop is too slow for this ε — raise rpi_epsilon")]
    SCap {
        /// The cap.
        cap: usize,
        /// α at the cap.
        alpha: f64,
        /// M at the cap.
        m: f64,
    },
    /// ρ(Φ) ≥ 1.
    #[error("Φ is not strictly stable (spectral radius {0}); no bounded RPI set exists")]
    Unstable(f64),
    /// The H-representation could not be made invariant.
    #[error("the H-representation of E with {normals} normals did not become invariant in {iterations} iterations")]
    NotInvariant {
        /// Normals in the template.
        normals: usize,
        /// Iterations done.
        iterations: usize,
    },
    /// A set operation failed.
    #[error("RPI set: {0}")]
    Set(String),
    /// Invalid settings.
    #[error("controller.rpi_epsilon: must be positive and finite, got {0}")]
    Epsilon(f64),
}

impl From<SetError> for RpiError {
    fn from(e: SetError) -> Self {
        Self::Set(e.to_string())
    }
}

/// E = (1 − α)⁻¹ ⊕_{i<s} Φ^i Δ̂, with Δ̂ ⊇ D ⊕ W an H-polytope.
#[derive(Debug, Clone, Serialize)]
pub struct RpiSet {
    /// s.
    pub s: usize,
    /// α(s) with Φ^s Δ̂ ⊆ α Δ̂.
    pub alpha: f64,
    /// M(s).
    pub m: f64,
    /// H-representation {e : H e ≤ h} of E (or of an invariant outer approximation of it
    /// when n > 2; see `exact_h`).
    pub h_mat: DMatrix<f64>,
    /// Right-hand side.
    pub h_vec: DVector<f64>,
    /// True when the H-representation equals E (n ≤ 2), false when it is the smallest
    /// invariant polytope with the template normals containing E.
    pub exact_h: bool,
    /// The bounding box of E.
    #[serde(skip)]
    pub bounding_box: BoxSet,
    #[serde(skip)]
    phi: DMatrix<f64>,
    #[serde(skip)]
    delta: DisturbanceSet,
}

impl RpiSet {
    /// σ_E(d) = (1 − α)⁻¹ Σ_{i<s} σ_Δ̂(Φ'^i d), exactly.
    pub fn support_exact(&self, d: &DVector<f64>) -> Result<f64, SetError> {
        let mut dir = d.clone();
        let mut sum = 0.0;
        let pt = self.phi.transpose();
        for _ in 0..self.s {
            sum += self.delta.support(&dir)?;
            dir = &pt * dir;
        }
        Ok(sum / (1.0 - self.alpha))
    }

    /// The set Δ̂ used.
    pub fn delta(&self) -> &DisturbanceSet {
        &self.delta
    }

    /// The H-representation as a polytope.
    pub fn polytope(&self) -> Result<HPolytope, SetError> {
        HPolytope::new(self.h_mat.clone(), self.h_vec.clone())
    }
}

fn as_polytope(s: &DisturbanceSet) -> HPolytope {
    match s {
        DisturbanceSet::Box(b) => b.to_polytope(),
        DisturbanceSet::Polytope(p) => p.clone(),
    }
}

/// Δ̂ = D ⊕ W: exact for two boxes (a box) and in 2-D, an outer approximation with exact
/// support along the facet normals of both otherwise.
pub fn disturbance_sum(d: &DisturbanceSet, w: &DisturbanceSet) -> Result<DisturbanceSet, SetError> {
    match (d, w) {
        (DisturbanceSet::Box(a), DisturbanceSet::Box(b)) => {
            Ok(DisturbanceSet::Box(a.minkowski_sum(b)?))
        }
        _ => Ok(DisturbanceSet::Polytope(minkowski_sum(
            &as_polytope(d),
            &as_polytope(w),
        )?)),
    }
}

fn rot90(v: &DVector<f64>) -> DVector<f64> {
    DVector::from_vec(vec![-v[1], v[0]])
}

/// Computes the outer ε-approximation of the mRPI set (Raković et al. 2005, Theorem 1 and
/// Algorithm 1): the smallest s ≥ 1 with α(s) ≤ ε/(ε + M(s)), where
/// α(s) = max_i σ_Δ̂(Φ'^s f_i)/g_i over the rows f_i'δ ≤ g_i of Δ̂ and
/// M(s) = max_j Σ_{i<s} max(σ_Δ̂(Φ'^i e_j), σ_Δ̂(−Φ'^i e_j)); then
/// E = (1 − α)⁻¹ ⊕_{i<s} Φ^i Δ̂ satisfies Φ E ⊕ Δ̂ ⊆ E and F_∞ ⊆ E ⊆ F_∞ ⊕ B_∞(ε).
///
/// The H-representation uses support functions only: in 2-D the facet normals of the
/// Minkowski sum are those of the summands Φ^i Δ̂ (perpendicular to Φ^i times the edges of Δ̂),
/// so it is exact; for n > 2 a template (±e_i, the rows of `extra_normals`, the facet normals of
/// Δ̂ and their images under Φ'^k, k ≤ n) is used and its offsets are raised until the polytope
/// is invariant (checked by LPs).
pub fn mrpi_outer(
    phi: &DMatrix<f64>,
    delta_set: &DisturbanceSet,
    extra_normals: &DMatrix<f64>,
    settings: &RpiSettings,
) -> Result<RpiSet, RpiError> {
    if !(settings.epsilon > 0.0 && settings.epsilon.is_finite()) {
        return Err(RpiError::Epsilon(settings.epsilon));
    }
    let rho = crate::linalg::spectral_radius(phi);
    if !(rho < 1.0) {
        return Err(RpiError::Unstable(rho));
    }
    let n = phi.nrows();
    let delta_h = as_polytope(delta_set).remove_redundant(1e-12)?;
    let delta = delta_set;
    for (i, g) in delta_h.b().iter().enumerate() {
        if *g <= 0.0 {
            return Err(RpiError::OriginNotInterior { row: i, offset: *g });
        }
    }
    let pt = phi.transpose();
    // Directions Φ'^i f_j and Φ'^i (±e_j), advanced together.
    let rows = delta_h.a().clone();
    let mut f_dirs: Vec<DVector<f64>> =
        (0..rows.nrows()).map(|i| rows.row(i).transpose()).collect();
    let mut e_dirs: Vec<DVector<f64>> = (0..n)
        .map(|j| {
            let mut e = DVector::zeros(n);
            e[j] = 1.0;
            e
        })
        .collect();
    let mut m_sums = vec![0.0; n];
    let mut s = 0usize;
    let (alpha, m) = loop {
        // Add the i = s term of M, then advance to Φ'^{s+1}.
        for (j, e) in e_dirs.iter_mut().enumerate() {
            let up = delta.support(e)?;
            let dn = delta.support(&(-&*e))?;
            m_sums[j] += up.max(dn);
            *e = &pt * &*e;
        }
        for f in f_dirs.iter_mut() {
            *f = &pt * &*f;
        }
        s += 1;
        let mut alpha = 0.0f64;
        for (i, f) in f_dirs.iter().enumerate() {
            alpha = alpha.max(delta.support(f)? / delta_h.b()[i]);
        }
        let m = m_sums.iter().copied().fold(0.0, f64::max);
        if alpha <= settings.epsilon / (settings.epsilon + m) {
            break (alpha, m);
        }
        if s >= settings.max_s {
            return Err(RpiError::SCap {
                cap: settings.max_s,
                alpha,
                m,
            });
        }
    };
    let mut set = RpiSet {
        s,
        alpha,
        m,
        h_mat: DMatrix::zeros(0, n),
        h_vec: DVector::zeros(0),
        exact_h: n <= 2,
        bounding_box: BoxSet::new(DVector::zeros(n), DVector::zeros(n))?,
        phi: phi.clone(),
        delta: delta.clone(),
    };

    // Normals.
    let mut normals: Vec<DVector<f64>> = Vec::new();
    // Unit normals, both signs, without (near-)duplicates: for large i the edges Φ^i t align
    // with the dominant eigenvector and would repeat the same normal many times.
    let push = |v: DVector<f64>, normals: &mut Vec<DVector<f64>>| {
        let nv = v.norm();
        if nv <= 1e-300 {
            return;
        }
        let u = &v / nv;
        for sgn in [1.0, -1.0] {
            let c = &u * sgn;
            if !normals.iter().any(|m| m.dot(&c) > 1.0 - 1e-12) {
                normals.push(c);
            }
        }
    };
    for j in 0..n {
        let mut e = DVector::zeros(n);
        e[j] = 1.0;
        push(e, &mut normals);
    }
    for r in 0..extra_normals.nrows() {
        push(extra_normals.row(r).transpose(), &mut normals);
    }
    if n == 1 {
        // ±e_1 already describes an interval exactly.
    } else if n == 2 {
        for r in 0..rows.nrows() {
            let mut edge = rot90(&rows.row(r).transpose());
            for _ in 0..s {
                push(rot90(&edge), &mut normals);
                edge = phi * edge;
            }
        }
    } else {
        for r in 0..rows.nrows() {
            let mut d = rows.row(r).transpose();
            for _ in 0..=n {
                push(d.clone(), &mut normals);
                d = &pt * d;
            }
        }
    }
    let k = normals.len();
    let mut a = DMatrix::zeros(k, n);
    let mut b = DVector::zeros(k);
    for (i, nv) in normals.iter().enumerate() {
        a.set_row(i, &nv.transpose());
        b[i] = set.support_exact(nv)?;
    }
    // Make the template polytope invariant: raise offsets to σ_Ê(Φ'n) + σ_Δ̂(n) for a few
    // rounds (in 2-D the offsets are E's exact supports, so this only absorbs LP round-off);
    // if that has not converged, scale: with λ = max σ_Ê(Φ'n_i)/c_i < 1 (Ê is λ-contractive)
    // and μ = max σ_Δ̂(n_i)/c_i, the set γÊ with γ = max(1, μ/(1 − λ)) is invariant, since
    // Φ γÊ ⊕ Δ̂ ⊆ (γλ + μ) Ê ⊆ γÊ.
    let rounds = if n <= 2 { 3 } else { 30 };
    // For n > 2 the raises shrink roughly like ρ(Φ)^round; extrapolating them by the geometric
    // series ρ/(1 − ρ) reaches an invariant (slightly larger) set in a few rounds instead of
    // hundreds for slow loops.
    let extrapolate = if n <= 2 { 0.0 } else { rho / (1.0 - rho) };
    let mut invariant = false;
    // In 2-D, raises of ~1e-8 along some normals come from LP accuracy; they count as exact.
    let mut max_raise = 0.0f64;
    let scale = b.amax().max(1e-300);
    for _ in 0..rounds {
        let poly = HPolytope::new(a.clone(), b.clone())?;
        let mut changed = false;
        for i in 0..k {
            let nv = &normals[i];
            let need = poly.support(&(&pt * nv))? + delta.support(nv)?;
            if need > b[i] + 1e-9 * (1.0 + b[i].abs()) {
                max_raise = max_raise.max(need - b[i]);
                b[i] = need + (need - b[i]) * extrapolate;
                changed = true;
            }
        }
        if !changed {
            invariant = true;
            break;
        }
    }
    if !invariant {
        let poly = HPolytope::new(a.clone(), b.clone())?;
        let (mut lam, mut mu) = (0.0f64, 0.0f64);
        for i in 0..k {
            let nv = &normals[i];
            lam = lam.max(poly.support(&(&pt * nv))? / b[i]);
            mu = mu.max(delta.support(nv)? / b[i]);
        }
        if lam < 1.0 {
            let gamma = (mu / (1.0 - lam)).max(1.0);
            b *= gamma * (1.0 + 1e-9);
            max_raise = f64::INFINITY;
            invariant = true;
        }
    }
    if max_raise > 1e-6 * scale {
        set.exact_h = false;
    }
    if !invariant {
        return Err(RpiError::NotInvariant {
            normals: k,
            iterations: rounds,
        });
    }
    let poly = HPolytope::new(a, b)?.remove_redundant(1e-10)?;
    set.bounding_box = poly.bounding_box()?;
    set.h_mat = poly.a().clone();
    set.h_vec = poly.b().clone();
    Ok(set)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_invariance(phi: &DMatrix<f64>, set: &RpiSet, dirs: usize) {
        // Φ E ⊕ Δ ⊆ E along many directions, for the exact support and the H-representation.
        let poly = set.polytope().unwrap();
        let n = phi.nrows();
        for k in 0..dirs {
            let t = k as f64 / dirs as f64 * std::f64::consts::TAU;
            let mut d = DVector::zeros(n);
            d[0] = t.cos();
            d[1 % n] += t.sin();
            if d.norm() < 1e-9 {
                continue;
            }
            let lhs = set.support_exact(&(phi.transpose() * &d)).unwrap()
                + set.delta().support(&d).unwrap();
            let rhs = set.support_exact(&d).unwrap();
            assert!(
                lhs <= rhs + 1e-9,
                "exact E not invariant along {d}: {lhs} > {rhs}"
            );
            let lhs_h =
                poly.support(&(phi.transpose() * &d)).unwrap() + set.delta().support(&d).unwrap();
            let rhs_h = poly.support(&d).unwrap();
            assert!(
                lhs_h <= rhs_h + 1e-7,
                "H-rep not invariant along {d}: {lhs_h} > {rhs_h}"
            );
        }
    }

    #[test]
    fn scalar_case_matches_closed_form() {
        // e⁺ = 0.5 e + δ, Δ = [-1, 1]: F_∞ = [-2, 2]; α(s) = 0.5^s, M(s) = 2(1 − 0.5^s).
        let phi = DMatrix::from_element(1, 1, 0.5);
        let delta = DisturbanceSet::Box(
            BoxSet::new(
                DVector::from_element(1, -1.0),
                DVector::from_element(1, 1.0),
            )
            .unwrap(),
        );
        let st = RpiSettings {
            epsilon: 1e-3,
            max_s: 100,
        };
        let e = mrpi_outer(&phi, &delta, &DMatrix::zeros(0, 1), &st).unwrap();
        // Stopping rule: smallest s with 0.5^s <= ε/(ε + 2(1 − 0.5^s)).
        let ok = |s: i32| 0.5f64.powi(s) <= 1e-3 / (1e-3 + 2.0 * (1.0 - 0.5f64.powi(s)));
        assert!(ok(e.s as i32) && !ok(e.s as i32 - 1), "s = {}", e.s);
        assert!((e.alpha - 0.5f64.powi(e.s as i32)).abs() < 1e-15);
        let hi = e.bounding_box.upper()[0];
        assert!((2.0 - 1e-9..=2.0 + 1e-3).contains(&hi), "{hi}");
    }

    #[test]
    fn dcdc_like_2d_set_is_invariant_and_exact() {
        let phi = DMatrix::from_row_slice(2, 2, &[-0.35, 2.198, -0.175, 1.029]);
        let rho = crate::linalg::spectral_radius(&phi);
        assert!(rho < 1.0, "{rho}");
        let delta = DisturbanceSet::Box(
            BoxSet::new(
                DVector::from_vec(vec![-0.176, -0.16]),
                DVector::from_vec(vec![0.276, 0.26]),
            )
            .unwrap(),
        );
        let e = mrpi_outer(&phi, &delta, &DMatrix::zeros(0, 2), &RpiSettings::default()).unwrap();
        assert!(e.exact_h);
        check_invariance(&phi, &e, 72);
        // The H-representation is E itself: supports agree along its normals and others.
        let poly = e.polytope().unwrap();
        for k in 0..16 {
            let t = k as f64 / 16.0 * std::f64::consts::TAU;
            let d = DVector::from_vec(vec![t.cos(), t.sin()]);
            let a = poly.support(&d).unwrap();
            let b = e.support_exact(&d).unwrap();
            assert!((a - b).abs() < 1e-7 * (1.0 + b.abs()), "{a} vs {b}");
        }
    }

    #[test]
    fn three_states_template_is_invariant() {
        let phi = DMatrix::from_row_slice(3, 3, &[0.6, 0.2, 0.0, -0.1, 0.7, 0.1, 0.0, 0.2, 0.5]);
        let delta = DisturbanceSet::Box(
            BoxSet::new(
                DVector::from_element(3, -0.1),
                DVector::from_element(3, 0.1),
            )
            .unwrap(),
        );
        let e = mrpi_outer(&phi, &delta, &DMatrix::zeros(0, 3), &RpiSettings::default()).unwrap();
        let poly = e.polytope().unwrap();
        // Invariance of the H-representation along its own normals (LPs) and containment of E.
        for i in 0..poly.n_constraints() {
            let nv: DVector<f64> = poly.a().row(i).transpose();
            let lhs = poly.support(&(phi.transpose() * &nv)).unwrap() + delta.support(&nv).unwrap();
            assert!(lhs <= poly.b()[i] + 1e-7);
            assert!(e.support_exact(&nv).unwrap() <= poly.b()[i] + 1e-9);
        }
    }

    #[test]
    fn ten_states_slow_closed_loop() {
        // Upper-triangular, eigenvalues 0.98 down to 0.62, with coupling: ρ(Φ) = 0.98, n = 10.
        let n = 10;
        let mut phi = DMatrix::zeros(n, n);
        for i in 0..n {
            phi[(i, i)] = 0.98 - 0.04 * i as f64;
            if i + 1 < n {
                phi[(i, i + 1)] = 0.05;
            }
        }
        let rho = crate::linalg::spectral_radius(&phi);
        assert!((rho - 0.98).abs() < 1e-3, "{rho}");
        let delta = DisturbanceSet::Box(
            BoxSet::new(
                DVector::from_element(n, -0.1),
                DVector::from_element(n, 0.1),
            )
            .unwrap(),
        );
        let st = RpiSettings {
            epsilon: 1e-3,
            max_s: 10_000,
        };
        let e = mrpi_outer(&phi, &delta, &DMatrix::zeros(0, n), &st).unwrap();
        assert!(e.s > 100, "{}", e.s);
        let poly = e.polytope().unwrap();
        for i in 0..poly.n_constraints() {
            let nv: DVector<f64> = poly.a().row(i).transpose();
            let lhs = poly.support(&(phi.transpose() * &nv)).unwrap() + delta.support(&nv).unwrap();
            assert!(lhs <= poly.b()[i] * (1.0 + 1e-7) + 1e-9, "row {i}");
            assert!(e.support_exact(&nv).unwrap() <= poly.b()[i] + 1e-9);
        }
    }

    #[test]
    fn slow_closed_loop_converges_or_says_cap() {
        let phi = DMatrix::from_row_slice(2, 2, &[0.98, 0.0, 0.0, 0.97]);
        let delta = DisturbanceSet::Box(
            BoxSet::new(
                DVector::from_element(2, -0.1),
                DVector::from_element(2, 0.1),
            )
            .unwrap(),
        );
        let e = mrpi_outer(&phi, &delta, &DMatrix::zeros(0, 2), &RpiSettings::default()).unwrap();
        assert!(e.s > 100);
        check_invariance(&phi, &e, 36);
        let capped = mrpi_outer(
            &phi,
            &delta,
            &DMatrix::zeros(0, 2),
            &RpiSettings {
                epsilon: 1e-4,
                max_s: 50,
            },
        );
        assert!(matches!(capped, Err(RpiError::SCap { cap: 50, .. })));
    }
}
