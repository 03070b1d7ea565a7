use super::*;
use crate::uncertainty::truncated_normal_second_moment;
use nalgebra::{dmatrix, dvector};
use rand::Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

fn regular_polygon(k: usize, radius: f64, phase: f64) -> HPolytope {
    // Facet normals at angles phase + 2πj/k, offsets the inradius.
    let rows: Vec<f64> = (0..k)
        .flat_map(|j| {
            let t = phase + std::f64::consts::TAU * j as f64 / k as f64;
            [t.cos(), t.sin()]
        })
        .collect();
    HPolytope::new(
        DMatrix::from_row_slice(k, 2, &rows),
        DVector::from_element(k, radius),
    )
    .unwrap()
}

fn box_polytope(half: &[f64]) -> HPolytope {
    let n = half.len();
    let mut a = DMatrix::zeros(2 * n, n);
    let mut b = DVector::zeros(2 * n);
    for i in 0..n {
        a[(2 * i, i)] = 1.0;
        a[(2 * i + 1, i)] = -1.0;
        b[2 * i] = half[i];
        b[2 * i + 1] = half[i];
    }
    HPolytope::new(a, b).unwrap()
}

#[test]
fn kronrod_rules_are_exact_for_their_degrees() {
    // Weights sum to the length; K15 is exact to degree 23 (3·7 + 2 by symmetry), G7 to
    // degree 13.
    let (v, _) = gauss_kronrod(
        &|x: f64| [1.0, x.powi(22), x.powi(12), x.powi(24)],
        -1.0,
        1.0,
    );
    assert!((v[0] - 2.0).abs() < 1e-15, "{}", v[0]);
    assert!((v[1] - 2.0 / 23.0).abs() < 1e-15, "{}", v[1]);
    assert!((v[2] - 2.0 / 13.0).abs() < 1e-15, "{}", v[2]);
    assert!(
        (v[3] - 2.0 / 25.0).abs() > 1e-12,
        "K15 is not exact for degree 24"
    );
    let (_, e) = gauss_kronrod(&|x: f64| [x.powi(12), x.powi(14)], -1.0, 1.0);
    assert!(e[0] < 1e-15, "{}", e[0]);
    assert!(e[1] > 1e-4, "G7 is not exact for degree 14: {}", e[1]);
    let g_sum: f64 = 2.0 * (WG[0] + WG[1] + WG[2]) + WG[3];
    assert!((g_sum - 2.0).abs() < 1e-15, "{g_sum}");
}

#[test]
fn binomial_and_subsets() {
    assert_eq!(binomial(5, 2), 10);
    assert_eq!(binomial(40, 5), 658_008);
    assert_eq!(binomial(3, 5), 0);
    assert_eq!(binomial(1000, 500), u64::MAX);
    let mut s = vec![0, 1];
    let mut count = 1;
    while next_subset(&mut s, 4) {
        count += 1;
    }
    assert_eq!(count, 6);
    assert_eq!(s, vec![2, 3]);
}

#[test]
fn box_moment_is_the_closed_form() {
    for half in [
        vec![0.1, 0.3],
        vec![1.0, 2.0, 0.5],
        vec![0.2, 0.1, 0.4, 0.3],
    ] {
        let m = uniform_polytope_second_moment(&box_polytope(&half)).unwrap();
        for i in 0..half.len() {
            for j in 0..half.len() {
                let want = if i == j { half[i] * half[i] / 3.0 } else { 0.0 };
                let scale = half[i] * half[j];
                assert!(
                    (m[(i, j)] - want).abs() < 1e-13 * scale,
                    "{half:?} ({i},{j}): {} vs {want}",
                    m[(i, j)]
                );
            }
        }
    }
}

#[test]
fn shifted_boxes_have_their_means_in_the_moment() {
    // The unit square [0, 1]²: E[x²] = 1/3 = 1/12 + (1/2)², E[xy] = 1/4 = (1/2)(1/2). The
    // moment is about the origin, not the centre of mass, so a bug that centred the
    // simplices would give diag(1/12).
    let sq = HPolytope::new(
        dmatrix![1.0, 0.0; -1.0, 0.0; 0.0, 1.0; 0.0, -1.0],
        dvector![1.0, 0.0, 1.0, 0.0],
    )
    .unwrap();
    let m = uniform_polytope_second_moment(&sq).unwrap();
    let want = dmatrix![1.0 / 3.0, 0.25; 0.25, 1.0 / 3.0];
    assert!((&m - &want).amax() < 1e-15, "{m}");
    // The box [1, 3] × [−2, 0] × [0.5, 1]: E[x_i x_j] = c_i c_j + δ_ij w_i²/12.
    let (lo, hi) = ([1.0, -2.0, 0.5], [3.0, 0.0, 1.0]);
    let mut a = DMatrix::zeros(6, 3);
    let mut b = DVector::zeros(6);
    for i in 0..3 {
        a[(2 * i, i)] = 1.0;
        a[(2 * i + 1, i)] = -1.0;
        b[2 * i] = hi[i];
        b[2 * i + 1] = -lo[i];
    }
    let m = uniform_polytope_second_moment(&HPolytope::new(a, b).unwrap()).unwrap();
    for i in 0..3 {
        for j in 0..3 {
            let (ci, cj) = (0.5 * (lo[i] + hi[i]), 0.5 * (lo[j] + hi[j]));
            let mut want = ci * cj;
            if i == j {
                want += (hi[i] - lo[i]).powi(2) / 12.0;
            }
            assert!(
                (m[(i, j)] - want).abs() < 1e-14,
                "({i},{j}): {} vs {want}",
                m[(i, j)]
            );
        }
    }
}

#[test]
fn cubes_cut_by_planes() {
    // The cube [−1, 1]³ cut by x + y + z ≤ 0: w ↦ −w maps the half onto the other half, so
    // its moment is the cube's, I/3. Ten vertices, one hexagonal facet through the centre.
    let mut a = box_polytope(&[1.0; 3]).a().clone().insert_row(6, 1.0);
    let mut b = DVector::from_element(7, 1.0);
    b[6] = 0.0;
    let half = HPolytope::new(a.clone(), b.clone()).unwrap();
    assert_eq!(polytope_vertices(&half).unwrap().len(), 10);
    let m = uniform_polytope_second_moment(&half).unwrap();
    assert!((&m - DMatrix::identity(3, 3) / 3.0).amax() < 1e-15, "{m}");
    // The cube cut by |x + y + z| ≤ 2: two corner tetrahedra of volume 1/6 removed, each with
    // ∫x² = 1/10 and ∫xy = 11/120 (the simplex formula by hand), from the cube's ∫x² = 8/3,
    // ∫xy = 0, over the volume 23/3: E[x²] = 37/115, E[xy] = −11/460.
    a = a.insert_row(7, -1.0);
    b = DVector::from_element(8, 1.0);
    b[6] = 2.0;
    b[7] = 2.0;
    let cut = HPolytope::new(a, b).unwrap();
    let m = uniform_polytope_second_moment(&cut).unwrap();
    for i in 0..3 {
        for j in 0..3 {
            let want = if i == j { 37.0 / 115.0 } else { -11.0 / 460.0 };
            assert!(
                (m[(i, j)] - want).abs() < 1e-15,
                "({i},{j}): {} vs {want}",
                m[(i, j)]
            );
        }
    }
    // The unit cube [0, 1]³ cut by x + y + z ≤ 1 is the standard simplex; its vertices
    // other than 0 lie on four rows each (degenerate). Dirichlet moments: E[x²] = 2/20,
    // E[xy] = 1/20.
    let mut a = DMatrix::zeros(7, 3);
    let mut b = DVector::zeros(7);
    for i in 0..3 {
        a[(2 * i, i)] = 1.0;
        a[(2 * i + 1, i)] = -1.0;
        b[2 * i] = 1.0;
    }
    a.row_mut(6).fill(1.0);
    b[6] = 1.0;
    let simplex = HPolytope::new(a, b).unwrap();
    assert_eq!(polytope_vertices(&simplex).unwrap().len(), 4);
    let m = uniform_polytope_second_moment(&simplex).unwrap();
    for i in 0..3 {
        for j in 0..3 {
            let want = if i == j { 0.1 } else { 0.05 };
            assert!(
                (m[(i, j)] - want).abs() < 1e-15,
                "({i},{j}): {} vs {want}",
                m[(i, j)]
            );
        }
    }
}

#[test]
fn rotated_square_and_asymmetric_triangle() {
    // The square [−1, 1]² rotated by θ: R diag(1/3) R' = I/3 whatever θ, computed from a
    // polytope with no axis-aligned row.
    let sq = regular_polygon(4, 1.0, 0.3);
    let m = uniform_polytope_second_moment(&sq).unwrap();
    assert!((&m - DMatrix::identity(2, 2) / 3.0).amax() < 1e-14, "{m}");
    // A stretched, rotated square: M = R diag(a²/3, b²/3) R'.
    let (a, b, t) = (2.0f64, 0.5f64, 0.7f64);
    let rot = dmatrix![t.cos(), -t.sin(); t.sin(), t.cos()];
    let p = HPolytope::new(
        dmatrix![1.0, 0.0; -1.0, 0.0; 0.0, 1.0; 0.0, -1.0] * rot.transpose(),
        dvector![a, a, b, b],
    )
    .unwrap();
    let want = &rot * DMatrix::from_diagonal(&dvector![a * a / 3.0, b * b / 3.0]) * rot.transpose();
    let m = uniform_polytope_second_moment(&p).unwrap();
    assert!((&m - &want).amax() < 1e-14, "{m} vs {want}");
    // The triangle (0,0), (1,0), (0,1): E[x²] = 1/6, E[xy] = 1/12 (the moments of the
    // standard simplex, x² and xy integrated over it, divided by its area 1/2).
    let tri = HPolytope::new(
        dmatrix![-1.0, 0.0; 0.0, -1.0; 1.0, 1.0],
        dvector![0.0, 0.0, 1.0],
    )
    .unwrap();
    let m = uniform_polytope_second_moment(&tri).unwrap();
    let want = dmatrix![1.0 / 6.0, 1.0 / 12.0; 1.0 / 12.0, 1.0 / 6.0];
    assert!((&m - &want).amax() < 1e-15, "{m}");
}

/// Asserts that every entry of `exact` is within four standard errors of the Monte Carlo
/// mean of the outer products of `samples` points drawn by `draw`; returns the largest
/// |exact − MC| in standard errors.
fn assert_matches_monte_carlo(
    exact: &DMatrix<f64>,
    samples: usize,
    mut draw: impl FnMut() -> DVector<f64>,
) -> f64 {
    let n = exact.nrows();
    let (mut sum, mut sq) = (DMatrix::<f64>::zeros(n, n), DMatrix::<f64>::zeros(n, n));
    for _ in 0..samples {
        let x = draw();
        let o = &x * x.transpose();
        sq += o.component_mul(&o);
        sum += o;
    }
    let mean = &sum / samples as f64;
    let mut worst: f64 = 0.0;
    for i in 0..n {
        for j in 0..n {
            let var = sq[(i, j)] / samples as f64 - mean[(i, j)].powi(2);
            let se = (var / samples as f64).sqrt();
            let z = (exact[(i, j)] - mean[(i, j)]).abs() / se;
            assert!(
                z < 4.0,
                "({i},{j}): exact {} vs MC {} ± {se}",
                exact[(i, j)],
                mean[(i, j)]
            );
            worst = worst.max(z);
        }
    }
    worst
}

/// The polytope {x : a_j'x ≤ b_j} of a convex polygon given by its vertices
/// (counter-clockwise): one row per edge, outward normal.
fn polygon(vertices: &[[f64; 2]]) -> HPolytope {
    let k = vertices.len();
    let mut rows = Vec::new();
    let mut b = Vec::new();
    for j in 0..k {
        let (p, q) = (vertices[j], vertices[(j + 1) % k]);
        let normal = [q[1] - p[1], p[0] - q[0]];
        rows.extend(normal);
        b.push(normal[0] * p[0] + normal[1] * p[1]);
    }
    HPolytope::new(DMatrix::from_row_slice(k, 2, &rows), DVector::from_vec(b)).unwrap()
}

#[test]
fn off_centre_triangle_matches_direct_monte_carlo() {
    // An obtuse triangle away from the origin (its mean is (0.73, 0.27)), sampled directly
    // (uniform barycentric coordinates by folding the unit square), not by rejection: an
    // independent check of the simplex formula and of the moment being about the origin.
    let v = [[0.3, -0.2], [1.4, 0.1], [0.5, 0.9]];
    let p = polygon(&v);
    let exact = uniform_polytope_second_moment(&p).unwrap();
    // The simplex formula by hand, (Σ v_i v_i' + (Σ v_i)(Σ v_i)')/12.
    let vs: Vec<DVector<f64>> = v.iter().map(|c| dvector![c[0], c[1]]).collect();
    let sum: DVector<f64> = vs.iter().sum();
    let mut by_hand = &sum * sum.transpose();
    for x in &vs {
        by_hand += x * x.transpose();
    }
    by_hand /= 12.0;
    assert!((&exact - &by_hand).amax() < 1e-15, "{exact} vs {by_hand}");
    let mut rng = ChaCha8Rng::seed_from_u64(29);
    let (e1, e2) = (&vs[1] - &vs[0], &vs[2] - &vs[0]);
    let worst = assert_matches_monte_carlo(&exact, 4_000_000, || {
        let (mut u, mut w): (f64, f64) = (rng.random(), rng.random());
        if u + w > 1.0 {
            (u, w) = (1.0 - u, 1.0 - w);
        }
        &vs[0] + &e1 * u + &e2 * w
    });
    assert!(worst > 0.0);
}

#[test]
fn rotated_irregular_polygon_matches_monte_carlo() {
    // A heptagon with facet normals at uneven angles and offsets, rotated and shifted off
    // the origin: no symmetry for a wrong sign or weight to hide behind. Four million
    // uniform samples by rejection from its bounding box.
    let angles = [0.1, 0.9, 1.7, 2.9, 3.6, 4.6, 5.5];
    let offsets = [0.8, 1.0, 0.8, 1.1, 0.9, 1.0, 1.05];
    let shift = [0.4, -0.25];
    let rows: Vec<f64> = angles
        .iter()
        .flat_map(|&t: &f64| [(t + 0.35).cos(), (t + 0.35).sin()])
        .collect();
    let a = DMatrix::from_row_slice(7, 2, &rows);
    let b = DVector::from_fn(7, |j, _| {
        offsets[j] + a[(j, 0)] * shift[0] + a[(j, 1)] * shift[1]
    });
    let p = HPolytope::new(a, b).unwrap();
    assert_eq!(polytope_vertices(&p).unwrap().len(), 7);
    let exact = uniform_polytope_second_moment(&p).unwrap();
    let bbox = p.bounding_box().unwrap();
    let (lo, hi) = (bbox.lower().clone(), bbox.upper().clone());
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let worst = assert_matches_monte_carlo(&exact, 4_000_000, || loop {
        let x = dvector![
            lo[0] + (hi[0] - lo[0]) * rng.random::<f64>(),
            lo[1] + (hi[1] - lo[1]) * rng.random::<f64>()
        ];
        if p.contains(&x, 0.0).unwrap() {
            return x;
        }
    });
    assert!(worst > 0.0);
}

#[test]
fn intervals_and_points() {
    // Uniform on [a, b]: E[x²] = (a² + ab + b²)/3, from the one-dimensional cone.
    for (a, b) in [(0.5, 2.0), (-1.0, 3.0), (-0.2, 0.2)] {
        let p = HPolytope::new(dmatrix![1.0; -1.0], dvector![b, -a]).unwrap();
        let m = uniform_polytope_second_moment(&p).unwrap();
        let want = (a * a + a * b + b * b) / 3.0;
        assert!(
            (m[(0, 0)] - want).abs() < 1e-15 * want.max(1.0),
            "[{a}, {b}]"
        );
    }
    // The point {0} in 2-D, and a point away from the origin: no interior.
    for c in [0.0, 0.5] {
        let point = HPolytope::new(
            dmatrix![1.0, 0.0; -1.0, 0.0; 0.0, 1.0; 0.0, -1.0],
            dvector![c, -c, c, -c],
        )
        .unwrap();
        assert_eq!(
            uniform_polytope_second_moment(&point),
            Err(MomentError::NoInterior),
            "{c}"
        );
    }
}

#[test]
fn regular_hexagon_and_redundant_rows() {
    // A regular hexagon with inradius r: E[x²] = E[y²] = 5 r² / 18 (its polar moment of
    // inertia 5√3 s⁴/8 over the area 3√3 s²/2, halved, with s = 2r/√3).
    let r = 0.25;
    let hex = regular_polygon(6, r, 0.1);
    let m = uniform_polytope_second_moment(&hex).unwrap();
    let want = 5.0 * r * r / 18.0;
    assert!((m[(0, 0)] - want).abs() < 1e-15, "{} vs {want}", m[(0, 0)]);
    assert!(
        (m[(1, 1)] - want).abs() < 1e-15 && m[(0, 1)].abs() < 1e-16,
        "{m}"
    );
    // Repeated, scaled and redundant rows (one touching at a vertex only) change nothing.
    let a = hex.a();
    let mut rows = DMatrix::zeros(9, 2);
    let mut b = DVector::zeros(9);
    rows.rows_mut(0, 6).copy_from(a);
    b.rows_mut(0, 6).copy_from(hex.b());
    rows.row_mut(6).copy_from(&(a.row(0) * 3.0));
    b[6] = 3.0 * r;
    rows.row_mut(7).copy_from(&(a.row(2) * 1.0));
    b[7] = 2.0 * r;
    // The direction of a vertex of the hexagon, at the vertex's distance 2r/√3.
    let t: f64 = 0.1 + std::f64::consts::PI / 6.0;
    rows[(8, 0)] = t.cos();
    rows[(8, 1)] = t.sin();
    b[8] = 2.0 * r / 3f64.sqrt();
    let p = HPolytope::new(rows, b).unwrap();
    assert_eq!(polytope_vertices(&p).unwrap().len(), 6);
    let m2 = uniform_polytope_second_moment(&p).unwrap();
    assert!((&m2 - &m).amax() < 1e-15, "{m2} vs {m}");
}

#[test]
fn polytope_in_3d_matches_monte_carlo() {
    // An octahedron |x| + |y| + |z| ≤ 1 cut by |x + 0.5 y| ≤ 0.6 and |z − 0.3 x| ≤ 0.5:
    // asymmetric facets, degenerate vertices are absent; compared with 4 million
    // uniform samples by rejection from the bounding box.
    let mut rows: Vec<f64> = Vec::new();
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            for sz in [-1.0, 1.0] {
                rows.extend([sx, sy, sz]);
            }
        }
    }
    rows.extend([
        1.0, 0.5, 0.0, -1.0, -0.5, 0.0, -0.3, 0.0, 1.0, 0.3, 0.0, -1.0,
    ]);
    let mut b = vec![1.0; 8];
    b.extend([0.6, 0.6, 0.5, 0.5]);
    let p = HPolytope::new(DMatrix::from_row_slice(12, 3, &rows), DVector::from_vec(b)).unwrap();
    let exact = uniform_polytope_second_moment(&p).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut max_norm: f64 = 0.0;
    assert_matches_monte_carlo(&exact, 4_000_000, || loop {
        let x = DVector::from_fn(3, |_, _| rng.random::<f64>() * 2.0 - 1.0);
        if p.contains(&x, 0.0).unwrap() {
            max_norm = max_norm.max(x.norm());
            return x;
        }
    });
    // The radius is attained at a vertex: no sample lies farther out, and the polytope
    // lies in the octahedron, inside the unit Euclidean ball.
    let radius = polytope_radius(&p).unwrap();
    assert!(
        max_norm <= radius && radius <= 1.0,
        "{max_norm} vs {radius}"
    );
}

#[test]
fn caps_and_degenerate_input_are_typed_errors() {
    // 60 random-direction rows in 6-D: C(60, 6) = 50 063 860 subsets.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut a = DMatrix::from_fn(60, 6, |_, _| StandardNormal.sample(&mut rng));
    for i in 0..6 {
        // Make it bounded: a box among the rows.
        a.row_mut(2 * i).fill(0.0);
        a[(2 * i, i)] = 1.0;
        a.row_mut(2 * i + 1).fill(0.0);
        a[(2 * i + 1, i)] = -1.0;
    }
    let p = HPolytope::new(a, DVector::from_element(60, 1.0)).unwrap();
    assert!(matches!(
        uniform_polytope_second_moment(&p),
        Err(MomentError::TooLarge {
            count: 50_063_860,
            ..
        })
    ));
    // The 8-cube: 2⁸ 8! simplices.
    let cube = box_polytope(&[1.0; 8]);
    assert!(matches!(
        uniform_polytope_second_moment(&cube),
        Err(MomentError::TooLarge { what, .. }) if what.starts_with("simplices")
    ));
    // A flat polytope (a segment in 2-D) and an empty one.
    let flat = HPolytope::new(
        dmatrix![1.0, 0.0; -1.0, 0.0; 0.0, 1.0; 0.0, -1.0],
        dvector![1.0, 1.0, 0.0, 0.0],
    )
    .unwrap();
    assert_eq!(
        uniform_polytope_second_moment(&flat),
        Err(MomentError::NoInterior)
    );
    let empty = HPolytope::new(dmatrix![1.0; -1.0], dvector![-1.0, 0.0]).unwrap();
    assert!(matches!(
        uniform_polytope_second_moment(&empty),
        Err(MomentError::Set(_))
    ));
    let unbounded = HPolytope::new(dmatrix![1.0, 0.0; 0.0, 1.0], dvector![1.0, 1.0]).unwrap();
    assert!(matches!(
        uniform_polytope_second_moment(&unbounded),
        Err(MomentError::Set(_))
    ));
}

#[test]
fn margin_follows_hoeffding() {
    // δ = R² (8 ln(n/β)/S)^{1/2}: DC-DC's W = [−0.1, 0.1]², R² = 0.02.
    let d = second_moment_margin(0.02f64.sqrt(), 200_000, 2, 1e-6);
    let want = 0.02 * (8.0 * (2e6f64).ln() / 2e5).sqrt();
    assert!(
        (d - want).abs() < 1e-15 && (d - 4.82e-4).abs() < 1e-6,
        "{d}"
    );
    assert_eq!(second_moment_margin(1.0, 0, 2, 1e-6), f64::INFINITY);
    assert_eq!(second_moment_margin(1.0, 10, 2, 0.0), f64::INFINITY);
    // Quadrupling S halves δ.
    let d4 = second_moment_margin(1.0, 800, 3, 1e-3);
    assert!((second_moment_margin(1.0, 200, 3, 1e-3) - 2.0 * d4).abs() < 1e-15);
}

#[test]
fn margin_covers_the_estimation_error() {
    // The uniform distribution on a regular hexagon: 400 estimates from 2000 samples
    // each; none falls below the exact moment by δ in any direction. δ holds with
    // probability 1 − 1e-6 and Hoeffding is loose (R⁴ where the variance is far smaller),
    // so even the largest of the 400 deviations stays below δ/2; the test fails if δ is
    // too small by a factor of a few.
    let hex = regular_polygon(6, 1.0, 0.0);
    let exact = uniform_polytope_second_moment(&hex).unwrap();
    let radius = polytope_radius(&hex).unwrap();
    let s = 2000;
    let delta = second_moment_margin(radius, s, 2, SECOND_MOMENT_BETA);
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let mut worst: f64 = 0.0;
    for _ in 0..400 {
        let mut m = DMatrix::<f64>::zeros(2, 2);
        let mut k = 0;
        while k < s {
            let x = dvector![
                rng.random::<f64>() * 2.4 - 1.2,
                rng.random::<f64>() * 2.4 - 1.2
            ];
            if hex.contains(&x, 0.0).unwrap() {
                m.ger(1.0, &x, &x, 1.0);
                k += 1;
            }
        }
        m /= s as f64;
        let gap = (&exact - &m).symmetric_eigenvalues().max();
        worst = worst.max(gap);
    }
    assert!(worst > 0.0 && worst < 0.5 * delta, "{worst} vs δ = {delta}");
}

/// erf(x) = (2/√π) e^{−x²} Σ_{k≥0} 2^k x^{2k+1}/(2k+1)!!: every term positive, so no
/// cancellation (a few ulps for |x| ≤ 6; erfc(6) = 2e-17).
fn erf(x: f64) -> f64 {
    let ax = x.abs();
    if ax > 6.0 {
        return x.signum();
    }
    let (mut term, mut sum) = (ax, ax);
    let mut k = 0;
    while term > 1e-18 * sum {
        k += 1;
        term *= 2.0 * ax * ax / (2 * k + 1) as f64;
        sum += term;
    }
    x.signum() * (sum * 2.0 / std::f64::consts::PI.sqrt() * (-ax * ax).exp()).min(1.0)
}

/// The closed form of N(0, σ²) truncated to [lo, hi]: with α = lo/σ, β = hi/σ,
/// Z = Φ(β) − Φ(α), E[x] = σ (φ(α) − φ(β))/Z and E[x²] = σ² (1 + (α φ(α) − β φ(β))/Z).
fn truncated_normal_closed_form(sigma: f64, lo: f64, hi: f64) -> (f64, f64) {
    let (al, be) = (lo / sigma, hi / sigma);
    let phi = |t: f64| (-0.5 * t * t).exp() / (2.0 * std::f64::consts::PI).sqrt();
    let z = 0.5 * (erf(be / std::f64::consts::SQRT_2) - erf(al / std::f64::consts::SQRT_2));
    (
        sigma * (phi(al) - phi(be)) / z,
        sigma * sigma * (1.0 + (al * phi(al) - be * phi(be)) / z),
    )
}

#[test]
fn truncated_normal_matches_its_closed_form() {
    // The reference erf: erf(0.5), erf(1) and erf(3) to a few ulps.
    assert!((erf(0.5) - 0.520_499_877_813_046_5).abs() < 1e-15);
    assert!((erf(1.0) - 0.842_700_792_949_714_9).abs() < 1e-15);
    assert!((erf(3.0) - 0.999_977_909_503_001_4).abs() < 1e-15);
    // From a box far narrower than σ (nearly uniform) to one 10⁴ σ wide (nearly the
    // untruncated σ²), symmetric and not: the last two were 3.7e-12 and 2.6e-7 (−100 %,
    // +5 %) with the fixed Simpson rule used before.
    for (sigma, lo, hi) in [
        (0.2f64.sqrt(), -0.1, 0.1),
        (0.05f64.sqrt(), -0.3, 0.2),
        (2f64.sqrt(), -1.0, 3.0),
        (1.0, -3.0, 3.0),
        (10.0, -1.0, 1.0),
        (0.3, 0.1, 0.7),
        (1e-3, -1.0, 1.0),
        (1e-4, -1.0, 1.0),
        (5e-4, -1.0, 1.0),
    ] {
        let (_, want) = truncated_normal_closed_form(sigma, lo, hi);
        let got = truncated_normal_second_moment(sigma, lo, hi);
        assert!(
            (got - want).abs() < 1e-12 * want,
            "σ = {sigma}, [{lo}, {hi}]: {got} vs {want} ({:e})",
            (got - want) / want
        );
    }
    // A point (a noise-free component) and invalid input.
    assert_eq!(truncated_normal_second_moment(0.3, 0.0, 0.0), 0.0);
    assert_eq!(truncated_normal_second_moment(0.3, 0.2, 0.2), 0.2 * 0.2);
    assert!(truncated_normal_second_moment(0.0, -1.0, 1.0).is_nan());
    assert!(truncated_normal_second_moment(1.0, 1.0, -1.0).is_nan());
}

#[test]
fn gaussian_with_diagonal_covariance_factorizes() {
    // A diagonal covariance on an off-centre box: E[x_i²] per coordinate in closed form and
    // E[x₁ x₂] = E[x₁] E[x₂] ≠ 0, through the two-dimensional quadrature.
    let (lo, hi) = (dvector![-0.1, -0.3], dvector![0.3, 0.2]);
    let cov = dmatrix![0.2, 0.0; 0.0, 0.05];
    let m = truncated_gaussian_box_second_moment(&cov, &lo, &hi).unwrap();
    let mut mean = [0.0; 2];
    for i in 0..2 {
        let (mu, want) = truncated_normal_closed_form(cov[(i, i)].sqrt(), lo[i], hi[i]);
        mean[i] = mu;
        assert!(
            (m[(i, i)] - want).abs() < 1e-12 * want,
            "{i}: {} vs {want}",
            m[(i, i)]
        );
    }
    let want = mean[0] * mean[1];
    assert!(want.abs() > 1e-4);
    assert!(
        (m[(0, 1)] - want).abs() < 1e-12 * m.amax(),
        "{} vs {want}",
        m[(0, 1)]
    );
    let one = truncated_gaussian_box_second_moment(&dmatrix![2.0], &dvector![-1.0], &dvector![3.0])
        .unwrap();
    let (_, want) = truncated_normal_closed_form(2f64.sqrt(), -1.0, 3.0);
    assert!((one[(0, 0)] - want).abs() < 1e-12 * want);
}

#[test]
fn gaussian_matches_brute_force_quadrature() {
    // A correlated Gaussian on an off-centre box, against composite Simpson on a
    // 3000 × 3000 grid (error O(h⁴) ≈ 1e-13 relative here; measured difference 8e-14).
    let cov = dmatrix![0.5, 0.3; 0.3, 0.4];
    let (lo, hi) = (dvector![-1.0, -0.5], dvector![0.7, 1.2]);
    let m = truncated_gaussian_box_second_moment(&cov, &lo, &hi).unwrap();
    let inv = cov.clone().try_inverse().unwrap();
    let k = 3000;
    let (hx, hy) = ((hi[0] - lo[0]) / k as f64, (hi[1] - lo[1]) / k as f64);
    let wgt = |i: usize| {
        if i == 0 || i == k {
            1.0
        } else if i % 2 == 1 {
            4.0
        } else {
            2.0
        }
    };
    let mut acc = [0.0f64; 4];
    for i in 0..=k {
        let x = lo[0] + hx * i as f64;
        for j in 0..=k {
            let y = lo[1] + hy * j as f64;
            let q = inv[(0, 0)] * x * x + 2.0 * inv[(0, 1)] * x * y + inv[(1, 1)] * y * y;
            let p = wgt(i) * wgt(j) * (-0.5 * q).exp();
            acc[0] += p;
            acc[1] += p * x * x;
            acc[2] += p * x * y;
            acc[3] += p * y * y;
        }
    }
    let want = dmatrix![acc[1], acc[2]; acc[2], acc[3]] / acc[0];
    assert!(
        (&m - &want).amax() < 1e-12 * want.amax(),
        "{m} vs {want}: {:e}",
        (&m - &want).amax()
    );
}

#[test]
fn strongly_correlated_gaussian_matches_monte_carlo_and_its_mirror() {
    // ρ = 0.995: the inner mass jumps over 0.1 σ₁ where the conditional mean crosses a
    // bound. Swapping the coordinates integrates in the other order.
    let cov = dmatrix![1.0, 0.995 * 0.5; 0.995 * 0.5, 0.25];
    let (lo, hi) = (dvector![-1.5, -0.3], dvector![1.5, 0.3]);
    let m = truncated_gaussian_box_second_moment(&cov, &lo, &hi).unwrap();
    let swap = dmatrix![0.0, 1.0; 1.0, 0.0];
    let mirrored = truncated_gaussian_box_second_moment(
        &(&swap * &cov * &swap),
        &dvector![lo[1], lo[0]],
        &dvector![hi[1], hi[0]],
    )
    .unwrap();
    let back = &swap * &mirrored * &swap;
    assert!((&m - &back).amax() < 1e-11 * m.amax(), "{m} vs {back}");
    let l = cov.clone().cholesky().unwrap().l();
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    assert_matches_monte_carlo(&m, 2_000_000, || loop {
        let z = dvector![
            StandardNormal.sample(&mut rng),
            StandardNormal.sample(&mut rng)
        ];
        let x = &l * z;
        if (0..2).all(|i| x[i] >= lo[i] && x[i] <= hi[i]) {
            return x;
        }
    });
}

#[test]
fn gaussian_input_errors() {
    let (lo, hi) = (dvector![-1.0, -1.0], dvector![1.0, 1.0]);
    let three = DMatrix::identity(3, 3);
    assert!(matches!(
        truncated_gaussian_box_second_moment(
            &three,
            &dvector![-1.0, -1.0, -1.0],
            &dvector![1.0, 1.0, 1.0]
        ),
        Err(MomentError::TooLarge { .. })
    ));
    assert_eq!(
        truncated_gaussian_box_second_moment(&dmatrix![1.0, 2.0; 2.0, 1.0], &lo, &hi),
        Err(MomentError::NotPositiveDefinite)
    );
    assert!(matches!(
        truncated_gaussian_box_second_moment(&DMatrix::identity(2, 2), &hi, &lo),
        Err(MomentError::Set(SetError::InvalidBox { .. }))
    ));
    assert_eq!(
        truncated_gaussian_box_second_moment(
            &(DMatrix::identity(2, 2) * 1e-6),
            &dvector![1.0, 1.0],
            &dvector![2.0, 2.0]
        ),
        Err(MomentError::NoMass)
    );
    assert!(matches!(
        truncated_gaussian_box_second_moment(&DMatrix::identity(2, 2), &dvector![-1.0], &hi),
        Err(MomentError::Set(SetError::DimensionMismatch { .. }))
    ));
}
