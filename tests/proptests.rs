//! Property tests: RPI invariance for random systems, monotone and bounded tubes, small DARE
//! residuals for random stabilizable pairs.

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

use dsmpc::linalg::{is_stabilizable, solve_dare, spectral_radius};
use dsmpc::sets::{BoxSet, SupportFunction};
use dsmpc::tightening::{
    mrpi_outer, probabilistic_tubes, RpiSettings, TighteningSettings, TubeInput,
};
use dsmpc::uncertainty::{DisturbanceSet, StochasticDisturbance, StochasticKind};

/// A random 2×2 matrix scaled to spectral radius `rho`.
fn scaled(entries: &[f64], rho: f64) -> Option<DMatrix<f64>> {
    let m = DMatrix::from_row_slice(2, 2, entries);
    let r = spectral_radius(&m);
    if r.is_nan() || r <= 1e-3 {
        return None;
    }
    Some(m * (rho / r))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    #[test]
    fn rpi_set_is_invariant(e in proptest::collection::vec(-1.0f64..1.0, 4), rho in 0.1f64..0.95,
                            w1 in 0.01f64..1.0, w2 in 0.01f64..1.0, off in -0.5f64..0.5) {
        let Some(phi) = scaled(&e, rho) else { return Ok(()); };
        let delta = DisturbanceSet::Box(BoxSet::new(
            DVector::from_vec(vec![-w1 * (1.0 - off), -w2]),
            DVector::from_vec(vec![w1 * (1.0 + off), w2]),
        ).unwrap());
        let set = mrpi_outer(&phi, &delta, &DMatrix::zeros(0, 2), &RpiSettings { epsilon: 1e-3, max_s: 5000, ..RpiSettings::default() }).unwrap();
        let poly = set.polytope().unwrap();
        for k in 0..24 {
            let t = k as f64 / 24.0 * std::f64::consts::TAU;
            let d = DVector::from_vec(vec![t.cos(), t.sin()]);
            // Φ E ⊕ Δ ⊆ E for the exact support function and for the H-representation.
            let lhs = set.support_exact(&(phi.transpose() * &d)).unwrap() + delta.support(&d).unwrap();
            prop_assert!(lhs <= set.support_exact(&d).unwrap() + 1e-9);
            let lhs_h = poly.support(&(phi.transpose() * &d)).unwrap() + delta.support(&d).unwrap();
            prop_assert!(lhs_h <= poly.support(&d).unwrap() + 1e-6);
        }
    }

    #[test]
    fn tubes_are_monotone_and_bounded(e in proptest::collection::vec(-1.0f64..1.0, 4), rho in 0.1f64..0.9,
                                      d1 in 0.0f64..0.3, w in 0.01f64..0.3) {
        let Some(phi) = scaled(&e, rho) else { return Ok(()); };
        let k = DMatrix::zeros(1, 2);
        let h = DMatrix::identity(2, 2);
        let g = DMatrix::from_row_slice(2, 1, &[1.0, -1.0]);
        let d = BoxSet::new(DVector::from_element(2, -d1), DVector::from_element(2, d1)).unwrap();
        let wd = StochasticDisturbance::new(
            DisturbanceSet::Box(BoxSet::new(DVector::from_element(2, -w), DVector::from_element(2, w)).unwrap()),
            StochasticKind::Uniform, "w").unwrap();
        let t = probabilistic_tubes(&TubeInput {
            phi: &phi, k: &k, h: &h, eps_x: &[0.2, 0.2], g: &g, eps_u: 0.2,
            d_set: &d, d_radius: d1 * 2f64.sqrt(), w: &wd, exact_steps: 8,
        }, &TighteningSettings { samples: Some(2000), ..Default::default() }).unwrap();
        for i in 1..t.eta_d.len() {
            for j in 0..2 {
                // 0 ∈ D: the deterministic tube grows with i and stays below its bound.
                prop_assert!(t.eta_d[i][j] >= t.eta_d[i - 1][j] - 1e-12);
                prop_assert!(t.eta_d[i][j] <= t.eta_bar_d[j] + 1e-12);
            }
        }
        for j in 0..2 {
            // The bound covers the last exact step (and, by construction, all later ones).
            prop_assert!(t.eta[t.exact_steps][j] <= t.eta_bar[j] + 1e-12);
        }
    }

    #[test]
    fn dare_residual_is_small(a in proptest::collection::vec(-1.5f64..1.5, 9), b in proptest::collection::vec(-1.0f64..1.0, 6)) {
        let a = DMatrix::from_row_slice(3, 3, &a);
        let b = DMatrix::from_row_slice(3, 2, &b);
        prop_assume!(is_stabilizable(&a, &b));
        let q = DMatrix::identity(3, 3);
        let r = DMatrix::identity(2, 2);
        let sol = solve_dare(&a, &b, &q, &r).unwrap();
        let p = &sol.p;
        let btpb = &r + b.transpose() * p * &b;
        let res = &q + a.transpose() * p * &a
            - a.transpose() * p * &b * btpb.try_inverse().unwrap() * b.transpose() * p * &a
            - p;
        prop_assert!(res.norm() <= 1e-8 * (1.0 + p.norm()), "residual {}", res.norm());
        prop_assert!(spectral_radius(&(&a + &b * &sol.k)) < 1.0);
    }
}
