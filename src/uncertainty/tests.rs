use super::*;

fn dcdc_w() -> StochasticDisturbance {
    let b = BoxSet::new(
        DVector::from_vec(vec![-0.1, -0.1]),
        DVector::from_vec(vec![0.1, 0.1]),
    )
    .unwrap();
    StochasticDisturbance::new(
        DisturbanceSet::Box(b),
        StochasticKind::TruncatedGaussian {
            covariance: DMatrix::identity(2, 2) * 0.2,
        },
        "uncertainty.stochastic",
    )
    .unwrap()
}

fn cube_rows(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut rows = Vec::new();
    for i in 0..n {
        for s in [1.0, -1.0] {
            rows.extend((0..n).map(|j| if j == i { s } else { 0.0 }));
        }
    }
    (rows, vec![1.0; 2 * n])
}

#[test]
fn exact_moments_where_they_can_be_computed() {
    // A hexagon (uniform), by decomposition: the moment is exact and is its own bound.
    let hex = HPolytope::new(
        DMatrix::from_row_slice(
            6,
            2,
            &[
                1.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, -1.0, 1.0, 1.0, -1.0, -1.0,
            ],
        ),
        DVector::from_vec(vec![0.1, 0.1, 0.1, 0.1, 0.15, 0.15]),
    )
    .unwrap();
    let set = DisturbanceSet::polytope(hex.clone(), "w").unwrap();
    let w = StochasticDisturbance::new(set, StochasticKind::Uniform, "w").unwrap();
    assert_eq!(w.second_moment_accuracy(), SecondMomentAccuracy::Exact);
    // ∫ over the square minus two corner triangles (legs 0.05), over the area 0.0375.
    let want = (0.2 * 2e-3 / 3.0 - 2.0 * 0.00125 / 12.0 * 0.085) / 0.0375;
    assert!(
        (w.second_moment()[(0, 0)] - want).abs() < 1e-17,
        "{}",
        w.second_moment()
    );
    assert_eq!(w.second_moment(), w.second_moment_bound());
    // A correlated Gaussian on a 2-D box, by quadrature.
    let cov = DMatrix::from_row_slice(2, 2, &[0.01, 0.008, 0.008, 0.01]);
    let b = BoxSet::symmetric(DVector::from_vec(vec![0.1, 0.1])).unwrap();
    let w = StochasticDisturbance::new(
        DisturbanceSet::Box(b.clone()),
        StochasticKind::TruncatedGaussian {
            covariance: cov.clone(),
        },
        "w",
    )
    .unwrap();
    assert_eq!(w.second_moment_accuracy(), SecondMomentAccuracy::Exact);
    let m = truncated_gaussian_box_second_moment(&cov, b.lower(), b.upper()).unwrap();
    assert_eq!(w.second_moment(), &m);
    assert_eq!(w.second_moment_bound(), &m);
}

#[test]
fn declined_decomposition_falls_back_to_monte_carlo_with_its_margin() {
    // The 6-cube with 48 strictly redundant rows: the set is [−1, 1]⁶ (E[ww'] = I/3), but
    // C(60, 6) = 50 063 860 row subsets exceed MAX_VERTEX_CANDIDATES, so E[ww'] is
    // estimated and carries the Hoeffding margin with R = √6 (the bounding box's corner).
    let n = 6;
    let (mut rows, mut h) = cube_rows(n);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..24 {
        let u: Vec<f64> = (0..n).map(|_| rng.random::<f64>() * 2.0 - 1.0).collect();
        // ‖u‖₁ is u's support on the cube: 1.5 ‖u‖₁ keeps every row off the cube.
        let off = 1.5 * u.iter().map(|v| v.abs()).sum::<f64>();
        rows.extend(u.iter());
        rows.extend(u.iter().map(|v| -v));
        h.extend([off, off]);
    }
    let p = HPolytope::new(DMatrix::from_row_slice(60, n, &rows), DVector::from_vec(h)).unwrap();
    assert!(matches!(
        uniform_polytope_second_moment(&p),
        Err(MomentError::TooLarge {
            count: 50_063_860,
            ..
        })
    ));
    let set = DisturbanceSet::polytope(p, "w").unwrap();
    let w = StochasticDisturbance::new(set, StochasticKind::Uniform, "w").unwrap();
    let SecondMomentAccuracy::Estimated {
        samples,
        delta,
        beta,
        radius,
    } = w.second_moment_accuracy()
    else {
        panic!("expected an estimate, got {:?}", w.second_moment_accuracy());
    };
    assert_eq!((samples, beta), (SECOND_MOMENT_SAMPLES, SECOND_MOMENT_BETA));
    assert!((radius - 6f64.sqrt()).abs() < 1e-9, "{radius}");
    assert_eq!(delta, second_moment_margin(radius, samples, n, beta));
    let bound = w.second_moment() + DMatrix::identity(n, n) * delta;
    assert_eq!(w.second_moment_bound(), &bound);
    // The estimate is near I/3 (Var(x²) = 1/5 − 1/9 for x ~ U[−1, 1], Var(xy) = 1/9: five
    // standard errors), and the bound lies above the exact moment.
    let exact = DMatrix::<f64>::identity(n, n) / 3.0;
    let se = ((1.0 / 9.0) / samples as f64).sqrt();
    assert!(
        (w.second_moment() - &exact).amax() < 5.0 * se,
        "{}",
        w.second_moment()
    );
    assert!((&bound - &exact).symmetric_eigenvalues().min() > 0.0);
}

#[test]
fn moments_without_an_exact_method_are_estimated() {
    // A Gaussian truncated to a polytope, and a correlated one on a 3-D box.
    let (rows, h) = cube_rows(2);
    let square =
        HPolytope::new(DMatrix::from_row_slice(4, 2, &rows), DVector::from_vec(h)).unwrap();
    let cases = [
        (
            DisturbanceSet::polytope(square, "w").unwrap(),
            DMatrix::identity(2, 2),
            2f64.sqrt(),
        ),
        (
            DisturbanceSet::Box(BoxSet::symmetric(DVector::from_element(3, 0.5)).unwrap()),
            DMatrix::from_row_slice(3, 3, &[0.2, 0.1, 0.0, 0.1, 0.2, 0.1, 0.0, 0.1, 0.2]),
            0.75f64.sqrt(),
        ),
    ];
    for (set, covariance, r) in cases {
        let n = set.dim();
        let w =
            StochasticDisturbance::new(set, StochasticKind::TruncatedGaussian { covariance }, "w")
                .unwrap();
        let acc = w.second_moment_accuracy();
        let SecondMomentAccuracy::Estimated { radius, delta, .. } = acc else {
            panic!("expected an estimate, got {acc:?}");
        };
        assert!((radius - r).abs() < 1e-12, "{radius} vs {r}");
        assert!(
            delta > 0.0
                && delta == second_moment_margin(r, SECOND_MOMENT_SAMPLES, n, SECOND_MOMENT_BETA)
        );
        assert_eq!(
            w.second_moment_bound(),
            &(w.second_moment() + DMatrix::identity(n, n) * delta)
        );
    }
}

#[test]
fn mismatch_box_of_dcdc() {
    let mb = MismatchBound {
        delta_a: DMatrix::identity(2, 2) * 0.02,
        delta_b: DMatrix::from_row_slice(2, 1, &[0.02, 0.0]),
        delta_a_radius: DMatrix::zeros(2, 2),
        delta_b_radius: DMatrix::zeros(2, 1),
        persistent: BoxSet::new(DVector::zeros(2), DVector::from_vec(vec![0.1, 0.1])).unwrap(),
        state_region: BoxSet::new(
            DVector::from_vec(vec![-3.0, -3.0]),
            DVector::from_vec(vec![3.0, 3.0]),
        )
        .unwrap(),
        input_region: BoxSet::new(DVector::from_vec(vec![-0.8]), DVector::from_vec(vec![0.8]))
            .unwrap(),
    };
    let d = mb.to_box().unwrap();
    approx::assert_abs_diff_eq!(d.lower()[0], -0.076, epsilon = 1e-12);
    approx::assert_abs_diff_eq!(d.upper()[0], 0.176, epsilon = 1e-12);
    approx::assert_abs_diff_eq!(d.lower()[1], -0.06, epsilon = 1e-12);
    approx::assert_abs_diff_eq!(d.upper()[1], 0.16, epsilon = 1e-12);
}

#[test]
fn samples_stay_in_w_and_moment_matches() {
    let w = dcdc_w();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut x = DVector::zeros(2);
    let mut m = 0.0;
    let n = 100_000;
    for _ in 0..n {
        w.sample(&mut rng, &mut x);
        assert!(x.iter().all(|v| v.abs() <= 0.1));
        m += x[0] * x[0];
    }
    m /= n as f64;
    // sigma^2 = 0.2 on [-0.1, 0.1] is nearly uniform: E[x^2] slightly below 0.01/3.
    let exact = w.second_moment()[(0, 0)];
    assert!(exact < 0.01 / 3.0 && exact > 0.0033, "{exact}");
    assert!(
        (m - exact).abs() < 4.0 * 0.003 / (n as f64).sqrt() * 3.0,
        "{m} vs {exact}"
    );
}

#[test]
fn fast_sampler_has_the_same_distribution() {
    let w = dcdc_w();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut x = DVector::zeros(2);
    let n = 200_000;
    let (mut m2, mut m4) = (0.0, 0.0);
    for _ in 0..n {
        w.sample_fast(&mut rng, &mut x);
        assert!(x.iter().all(|v| v.abs() <= 0.1));
        m2 += x[0] * x[0];
        m4 += x[1].powi(4);
    }
    m2 /= n as f64;
    m4 /= n as f64;
    let exact = w.second_moment()[(0, 0)];
    // Var(x²) ≤ 1e-4 on [−0.1, 0.1]: 5 standard errors.
    assert!(
        (m2 - exact).abs() < 5.0 * 1e-2 / (n as f64).sqrt(),
        "{m2} vs {exact}"
    );
    // The fourth moment of the truncated Gaussian lies below the uniform's 1e-4 / 5.
    assert!(m4 < 1e-4 / 5.0 && m4 > 0.9 * 1e-4 / 5.0, "{m4}");
    // A wide truncation falls back to the plain sampler's rejection of full Gaussians.
    let wide = StochasticDisturbance::new(
        DisturbanceSet::Box(BoxSet::symmetric(DVector::from_vec(vec![3.0])).unwrap()),
        StochasticKind::TruncatedGaussian {
            covariance: DMatrix::from_row_slice(1, 1, &[1.0]),
        },
        "w",
    )
    .unwrap();
    let mut y = DVector::zeros(1);
    let mut a = ChaCha8Rng::seed_from_u64(9);
    let mut b = ChaCha8Rng::seed_from_u64(9);
    wide.sample_fast(&mut a, &mut y);
    let fast = y[0];
    wide.sample(&mut b, &mut y);
    assert_eq!(fast, y[0]);
}

#[test]
fn asymmetric_w_is_rejected() {
    let b = BoxSet::new(DVector::from_vec(vec![-0.1]), DVector::from_vec(vec![0.2])).unwrap();
    let e = StochasticDisturbance::new(DisturbanceSet::Box(b), StochasticKind::Uniform, "w")
        .unwrap_err();
    assert!(e.to_string().contains("symmetric"), "{e}");
}

#[test]
fn tiny_acceptance_is_rejected() {
    let b = BoxSet::new(
        DVector::from_vec(vec![-1e-6, -1e-6]),
        DVector::from_vec(vec![1e-6, 1e-6]),
    )
    .unwrap();
    let cov = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.5, 1.0]);
    let e = StochasticDisturbance::new(
        DisturbanceSet::Box(b),
        StochasticKind::TruncatedGaussian { covariance: cov },
        "w",
    )
    .unwrap_err();
    assert!(e.to_string().contains("accepts only"), "{e}");
}
