//! Property tests of the set operations on random boxes and polytopes.

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

use crate::sets::{minkowski_sum, BoxSet, HPolytope, MinkowskiSum, SupportFunction};

/// LP-based support values are accurate to the solver tolerance (1e-10 relative); this is
/// the agreement demanded between two LP-based computations of the same quantity.
const LP_TOL: f64 = 1e-7;

fn lp_tol(value: f64) -> f64 {
    LP_TOL * (1.0 + value.abs())
}

fn random_box(n: usize) -> impl Strategy<Value = BoxSet> {
    random_box_with_widths(n, 4.0)
}

fn random_box_with_widths(n: usize, max_width: f64) -> impl Strategy<Value = BoxSet> {
    (
        prop::collection::vec(-5.0..5.0_f64, n),
        prop::collection::vec(0.0..max_width, n),
    )
        .prop_map(|(lower, width)| {
            let lower = DVector::from_vec(lower);
            let upper = &lower + DVector::from_vec(width);
            BoxSet::new(lower, upper).expect("bounds are ordered by construction")
        })
}

fn random_vector(n: usize, range: f64) -> impl Strategy<Value = DVector<f64>> {
    prop::collection::vec(-range..range, n).prop_map(DVector::from_vec)
}

/// `[-3, 3]^n` intersected with up to six random halfspaces that keep the origin at
/// distance at least 0.5 / ||a|| from their boundary, so the result is bounded with interior.
fn random_polytope(n: usize) -> impl Strategy<Value = HPolytope> {
    prop::collection::vec((random_vector(n, 1.0), 0.5..3.0_f64), 0..=6).prop_map(move |cuts| {
        let bx = BoxSet::symmetric(DVector::from_element(n, 3.0))
            .expect("valid half-widths")
            .to_polytope();
        let mut a = DMatrix::<f64>::zeros(cuts.len(), n);
        let mut b = DVector::<f64>::zeros(cuts.len());
        for (j, (normal, offset)) in cuts.iter().enumerate() {
            a.row_mut(j).copy_from(&normal.transpose());
            b[j] = *offset;
        }
        let cuts = HPolytope::new(a, b).expect("finite data");
        bx.intersect(&cuts).expect("same dimension")
    })
}

fn stack(p: &HPolytope, rows: &[(DVector<f64>, f64)]) -> HPolytope {
    let n = p.dim();
    let mut a = DMatrix::<f64>::zeros(rows.len(), n);
    let mut b = DVector::<f64>::zeros(rows.len());
    for (j, (normal, offset)) in rows.iter().enumerate() {
        a.row_mut(j).copy_from(&normal.transpose());
        b[j] = *offset;
    }
    p.intersect(&HPolytope::new(a, b).expect("finite data"))
        .expect("same dimension")
}

/// Smallest distance from `x` to any constraint hyperplane of `p`.
fn boundary_distance(p: &HPolytope, x: &DVector<f64>) -> f64 {
    p.a()
        .row_iter()
        .zip(p.b().iter())
        .filter(|(row, _)| row.norm() > 0.0)
        .map(|(row, &bj)| ((row * x)[0] - bj).abs() / row.norm())
        .fold(f64::INFINITY, f64::min)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn support_of_box_sum_is_sum_of_supports(
        (x, y, d) in (1usize..=3).prop_flat_map(|n| (random_box(n), random_box(n), random_vector(n, 2.0)))
    ) {
        let expected = x.support(&d).unwrap() + y.support(&d).unwrap();
        let exact = x.minkowski_sum(&y).unwrap().support(&d).unwrap();
        prop_assert!((exact - expected).abs() <= 1e-12 * (1.0 + expected.abs()));
        let lazy = MinkowskiSum::new(vec![&x, &y]).unwrap().support(&d).unwrap();
        prop_assert!((lazy - exact).abs() <= 1e-12 * (1.0 + exact.abs()));
        let by_lp = minkowski_sum(&x.to_polytope(), &y.to_polytope()).unwrap();
        prop_assert_eq!(by_lp.n_constraints(), 2 * x.dim());
        let lp_value = by_lp.support(&d).unwrap();
        prop_assert!((lp_value - exact).abs() <= lp_tol(exact), "{} vs {}", lp_value, exact);
    }

    #[test]
    fn pontryagin_difference_of_boxes_is_exact(
        (x, y) in (1usize..=3).prop_flat_map(|n| (random_box(n), random_box_with_widths(n, 2.5)))
    ) {
        let diff = x.to_polytope().pontryagin_difference(&y).unwrap();
        let fits = (0..x.dim()).all(|i| {
            x.upper()[i] - x.lower()[i] >= y.upper()[i] - y.lower()[i]
        });
        prop_assert_eq!(!diff.is_empty().unwrap(), fits);
        if !fits {
            return Ok(());
        }
        // (X - Y) + Y recovers the box X exactly along each of its normals.
        let xp = x.to_polytope();
        for (row, &bj) in xp.a().row_iter().zip(xp.b().iter()) {
            let normal = row.transpose();
            let recovered = diff.support(&normal).unwrap() + y.support(&normal).unwrap();
            prop_assert!((recovered - bj).abs() <= lp_tol(bj), "{} vs {}", recovered, bj);
        }
    }

    #[test]
    fn pontryagin_difference_plus_subtrahend_stays_inside(
        (x, y_box, y_poly) in (2usize..=3).prop_flat_map(|n| (
            random_polytope(n),
            (random_vector(n, 0.2), prop::collection::vec(0.0..0.3_f64, n)),
            random_polytope(n),
        ))
    ) {
        let (center, half) = y_box;
        let half = DVector::from_vec(half);
        let small_box = BoxSet::new(&center - &half, &center + &half).unwrap();
        // Shrink the random polytope (which lies in [-3, 3]^n) to a small disturbance set.
        let small_poly = HPolytope::new(y_poly.a().clone(), y_poly.b() * 0.1).unwrap();
        let subtrahends: [&dyn SupportFunction; 2] = [&small_box, &small_poly];
        for y in subtrahends {
            let diff = x.pontryagin_difference(y).unwrap();
            if diff.is_empty().unwrap() {
                continue;
            }
            for (row, &bj) in x.a().row_iter().zip(x.b().iter()) {
                let normal = row.transpose();
                let reach = diff.support(&normal).unwrap() + y.support(&normal).unwrap();
                prop_assert!(reach <= bj + lp_tol(bj), "{} > {}", reach, bj);
            }
        }
    }

    #[test]
    fn redundancy_removal_keeps_the_set(
        (p, copy_shift, far, points, directions) in (2usize..=3).prop_flat_map(|n| (
            random_polytope(n),
            0.0..2.0_f64,
            random_vector(n, 1.0),
            prop::collection::vec(random_vector(n, 4.0), 20),
            prop::collection::vec(random_vector(n, 1.0), 8),
        ))
    ) {
        let n = p.dim();
        // Two rows that are redundant for sure: a scaled, loosened copy of the first row, and
        // a halfspace whose offset exceeds its maximum over the box [-3, 3]^n.
        let first = p.a().row(0).transpose();
        let first_b = p.b()[0];
        let far_offset = 3.0 * far.lp_norm(1) + 1.0;
        let with_extra = stack(&p, &[(first * 2.5, 2.5 * (first_b + copy_shift)), (far, far_offset)]);
        let reduced = with_extra.remove_redundant(1e-9).unwrap();
        prop_assert!(reduced.n_constraints() <= p.n_constraints());
        prop_assert!(reduced.n_constraints() > n, "a bounded set needs more than n facets");
        for x in &points {
            // Membership right at the boundary depends on rounding, not on the rows kept.
            if boundary_distance(&with_extra, x) <= 1e-6 {
                continue;
            }
            prop_assert_eq!(
                with_extra.contains(x, 0.0).unwrap(),
                reduced.contains(x, 0.0).unwrap()
            );
        }
        for d in &directions {
            let before = with_extra.support(d).unwrap();
            let after = reduced.support(d).unwrap();
            prop_assert!((before - after).abs() <= lp_tol(before), "{} vs {}", before, after);
        }
    }
}
