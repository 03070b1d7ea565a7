//! Outlines of sets projected onto their first two coordinates, for phase-plane figures.

use nalgebra::{DMatrix, DVector};

use super::lp::{solve_lp, LpOutcome};
use super::support::SupportFunction;

/// The outline of the projection of `{x : A x ≤ b}` onto its first two coordinates: the LP
/// maximizers along `directions` evenly spaced directions of the plane, in order (vertices of
/// the projection; consecutive repeats dropped). Empty when the set has fewer than two
/// coordinates, or is unbounded or empty along some direction (no closed outline to draw).
pub fn outline_2d(a: &DMatrix<f64>, b: &DVector<f64>, directions: usize) -> Vec<[f64; 2]> {
    let cols = a.ncols();
    if cols < 2 {
        return vec![];
    }
    let mut pts: Vec<[f64; 2]> = Vec::new();
    for k in 0..directions {
        let t = k as f64 / directions as f64 * std::f64::consts::TAU;
        let mut c = DVector::zeros(cols);
        c[0] = -t.cos();
        c[1] = -t.sin();
        if let Ok(LpOutcome::Optimal { x, .. }) = solve_lp(&c, a, b) {
            let p = [x[0], x[1]];
            if pts
                .last()
                .map(|q| (q[0] - p[0]).hypot(q[1] - p[1]) > 1e-9)
                .unwrap_or(true)
            {
                pts.push(p);
            }
        } else {
            return vec![];
        }
    }
    if pts.len() > 1 {
        let (f, l) = (pts[0], pts[pts.len() - 1]);
        if (f[0] - l[0]).hypot(f[1] - l[1]) <= 1e-9 {
            pts.pop();
        }
    }
    pts
}

/// The outline of the projection of a set of dimension `n` given by its support function onto
/// its first two coordinates: the polygon cut out by its exact supports along `directions`
/// directions of the plane (an outer approximation that touches the projection in every
/// direction). Empty when `n < 2` or a support cannot be computed.
pub fn support_outline_2d(set: &dyn SupportFunction, n: usize, directions: usize) -> Vec<[f64; 2]> {
    if n < 2 {
        return vec![];
    }
    let mut a = DMatrix::zeros(directions, 2);
    let mut b = DVector::zeros(directions);
    for k in 0..directions {
        let t = k as f64 / directions as f64 * std::f64::consts::TAU;
        let mut d = DVector::zeros(n);
        d[0] = t.cos();
        d[1] = t.sin();
        match set.support(&d) {
            Ok(v) => b[k] = v,
            Err(_) => return vec![],
        }
        a[(k, 0)] = d[0];
        a[(k, 1)] = d[1];
    }
    outline_2d(&a, &b, directions)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sets::BoxSet;
    use nalgebra::{dmatrix, dvector};

    #[test]
    fn the_outline_of_a_box_is_its_four_corners() {
        // |x1| <= 1, |x2| <= 2, |x3| <= 5: the projection is [-1, 1] x [-2, 2].
        let a = dmatrix![1.0, 0.0, 0.0; -1.0, 0.0, 0.0; 0.0, 1.0, 0.0; 0.0, -1.0, 0.0;
                         0.0, 0.0, 1.0; 0.0, 0.0, -1.0];
        let b = dvector![1.0, 1.0, 2.0, 2.0, 5.0, 5.0];
        let mut pts = outline_2d(&a, &b, 16);
        pts.sort_by(|p, q| p.partial_cmp(q).unwrap());
        pts.dedup();
        assert_eq!(
            pts,
            vec![[-1.0, -2.0], [-1.0, 2.0], [1.0, -2.0], [1.0, 2.0]]
        );
        let bx = BoxSet::new(dvector![-1.0, -2.0, -5.0], dvector![1.0, 2.0, 5.0]).unwrap();
        let mut by_support = support_outline_2d(&bx, 3, 16);
        by_support.sort_by(|p, q| p.partial_cmp(q).unwrap());
        by_support.dedup();
        for (p, q) in by_support.iter().zip(&pts) {
            assert!((p[0] - q[0]).abs() < 1e-9 && (p[1] - q[1]).abs() < 1e-9);
        }
    }

    #[test]
    fn an_unbounded_set_has_no_outline() {
        let a = dmatrix![1.0, 0.0; 0.0, 1.0];
        let b = dvector![1.0, 1.0];
        assert!(outline_2d(&a, &b, 8).is_empty());
        assert!(outline_2d(&dmatrix![1.0; -1.0], &dvector![1.0, 1.0], 8).is_empty());
    }
}
