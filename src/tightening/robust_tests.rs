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
        let lhs =
            set.support_exact(&(phi.transpose() * &d)).unwrap() + set.delta().support(&d).unwrap();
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
        accuracy: RpiAccuracy::Absolute,
        max_s: 100,
        ..RpiSettings::default()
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
    let st = RpiSettings {
        representation: RpiRepresentation::Halfspaces,
        ..RpiSettings::default()
    };
    let e = mrpi_outer(&phi, &delta, &DMatrix::zeros(0, 3), &st).unwrap();
    let poly = e.polytope().unwrap();
    // Invariance of the H-representation along its own normals (LPs) and containment of E.
    for i in 0..poly.n_constraints() {
        let nv: DVector<f64> = poly.a().row(i).transpose();
        let lhs = poly.support(&(phi.transpose() * &nv)).unwrap() + delta.support(&nv).unwrap();
        assert!(lhs <= poly.b()[i] + 1e-7);
        assert!(e.support_exact(&nv).unwrap() <= poly.b()[i] + 1e-9);
    }
}

/// Upper-triangular, eigenvalues 0.98 down to 0.62, with coupling: ρ(Φ) = 0.98, and
/// Δ = [−0.1, 0.1]^n.
fn slow_chain(n: usize) -> (DMatrix<f64>, DisturbanceSet) {
    let mut phi = DMatrix::zeros(n, n);
    for i in 0..n {
        phi[(i, i)] = 0.98 - 0.04 * i as f64;
        if i + 1 < n {
            phi[(i, i + 1)] = 0.05;
        }
    }
    let delta = DisturbanceSet::Box(
        BoxSet::new(
            DVector::from_element(n, -0.1),
            DVector::from_element(n, 0.1),
        )
        .unwrap(),
    );
    (phi, delta)
}

#[test]
fn ten_states_slow_closed_loop() {
    let n = 10;
    let (phi, delta) = slow_chain(n);
    let rho = crate::linalg::spectral_radius(&phi);
    assert!((rho - 0.98).abs() < 1e-3, "{rho}");
    let st = RpiSettings {
        epsilon: 1e-3,
        accuracy: RpiAccuracy::Absolute,
        max_s: 10_000,
        representation: RpiRepresentation::Halfspaces,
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
            ..RpiSettings::default()
        },
    );
    assert!(matches!(capped, Err(RpiError::SCap { cap: 50, .. })));
}

/// The generator form's support, Σ_i σ_Ξ(G_iᵀ d) by LPs over the blocks, against the
/// exact support of E, and E's invariance Φ E ⊕ Δ̂ ⊆ E along random directions.
fn check_generators(phi: &DMatrix<f64>, e: &RpiSet, seed: u64) {
    use rand::{Rng, SeedableRng};
    let g = e.generators.as_ref().expect("generator form");
    let n = phi.nrows();
    assert_eq!(g.n_weights(), e.s * n);
    assert_eq!(e.h_mat.nrows(), 0);
    let xi = HPolytope::new(g.block_a.clone(), g.block_b.clone()).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..20 {
        let d = DVector::from_fn(n, |_, _| rng.random_range(-1.0..1.0));
        let mut by_blocks = 0.0;
        for i in 0..e.s {
            let gi = g.matrix.columns(i * n, n);
            by_blocks += xi.support(&(gi.transpose() * &d)).unwrap();
        }
        let exact = e.support_exact(&d).unwrap();
        assert!(
            (by_blocks - exact).abs() <= 1e-9 * (1.0 + exact.abs()),
            "{by_blocks} vs {exact}"
        );
        assert_eq!(e.support(&d).unwrap(), exact);
        let lhs =
            e.support_exact(&(phi.transpose() * &d)).unwrap() + e.delta().support(&d).unwrap();
        assert!(lhs <= exact + 1e-9 * (1.0 + exact.abs()), "{lhs} > {exact}");
    }
}

#[test]
fn generator_form_is_exact_and_invariant_for_any_n() {
    // Badly scaled, asymmetric Δ̂ (the generator form exists for every stable Φ; the
    // corpus holds the systems whose half-space template fails).
    let phi = DMatrix::from_row_slice(3, 3, &[0.6, 0.2, 0.0, -0.1, 0.7, 0.1, 0.0, 0.2, 0.5]);
    let gen = RpiSettings {
        representation: RpiRepresentation::Generators,
        ..RpiSettings::default()
    };
    let delta = DisturbanceSet::Box(
        BoxSet::new(
            DVector::from_vec(vec![-0.1, -2.0, -0.001]),
            DVector::from_vec(vec![0.3, 1.0, 0.002]),
        )
        .unwrap(),
    );
    let e = mrpi_outer(&phi, &delta, &DMatrix::zeros(0, 3), &gen).unwrap();
    assert_eq!(e.representation, RpiRepresentation::Generators);
    check_generators(&phi, &e, 1);
    // Ξ is scaled to order one: the box [-0.1, 0.3] × … becomes [-1/3, 1] × [-1, 1/2] × ….
    let g = e.generators.as_ref().unwrap();
    assert_eq!(g.scale.as_slice(), &[0.3, 2.0, 0.002]);
    // The bounding box comes from exact supports.
    for j in 0..3 {
        let mut u = DVector::zeros(3);
        u[j] = 1.0;
        assert_eq!(e.bounding_box.upper()[j], e.support_exact(&u).unwrap());
    }
    // Polytopic Δ̂: a triangle-like set in 3-D (a simplex around the origin).
    let a = DMatrix::from_row_slice(
        4,
        3,
        &[
            1.0, 1.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0,
        ],
    );
    let b = DVector::from_vec(vec![0.3, 0.1, 0.1, 0.1]);
    let poly = DisturbanceSet::Polytope(HPolytope::new(a, b).unwrap());
    let e2 = mrpi_outer(&phi, &poly, &DMatrix::zeros(0, 3), &gen).unwrap();
    check_generators(&phi, &e2, 2);
    // n = 10 with a slow loop: s > 100, every support exact without an LP.
    let n = 10;
    let (phi10, box10) = slow_chain(n);
    let st = RpiSettings {
        epsilon: 1e-3,
        ..gen.clone()
    };
    let e3 = mrpi_outer(&phi10, &box10, &DMatrix::zeros(0, n), &st).unwrap();
    assert!(e3.s > 100);
    check_generators(&phi10, &e3, 3);
}
