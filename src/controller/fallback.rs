//! Projection of a candidate input onto the hard input set U = {u : G u ≤ g}, used by the
//! fallback policy so that an infeasible OCP never leads to a hard-constraint violation.

use nalgebra::{DMatrix, DVector};

use crate::qp::{ClarabelQp, QpError, QpSolver, QpStatus};

/// Euclidean projection onto `{u : G u ≤ g}`, and when the projection fails (a candidate of
/// 1e14 once came back unprojected) the point of U on the segment from an
/// interior point towards the candidate: the input applied is inside U in every case.
pub struct InputProjector {
    g: DMatrix<f64>,
    g_rhs: DVector<f64>,
    solver: ClarabelQp,
    q: DVector<f64>,
    out: DVector<f64>,
    gu: DVector<f64>,
    cand: DVector<f64>,
    /// A point of U (its Chebyshev centre): the anchor of the clip and the safe input.
    inner: Option<DVector<f64>>,
    /// max_i |g_i| (1 if all are 0): the scale of the admissibility tolerance.
    g_scale: f64,
    /// Candidates that had to be clipped because the projection failed.
    clipped: usize,
}

impl std::fmt::Debug for InputProjector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InputProjector").finish()
    }
}

impl InputProjector {
    /// For the hard input constraints G u ≤ g.
    pub fn new(g: &DMatrix<f64>, g_rhs: &DVector<f64>) -> Result<Self, QpError> {
        let m = g.ncols();
        let mut p = Self {
            g: g.clone(),
            g_rhs: g_rhs.clone(),
            solver: ClarabelQp::new(&DMatrix::identity(m, m), g)?,
            q: DVector::zeros(m),
            out: DVector::zeros(m),
            gu: DVector::zeros(g.nrows()),
            cand: DVector::zeros(m),
            inner: None,
            clipped: 0,
            g_scale: {
                let s = g_rhs.amax();
                if s > 0.0 && s.is_finite() {
                    s
                } else {
                    1.0
                }
            },
        };
        p.inner = chebyshev_centre(g, g_rhs);
        Ok(p)
    }

    /// How many candidates were clipped to U because the projection failed.
    pub fn clipped(&self) -> usize {
        self.clipped
    }

    /// Whether `u` is finite and satisfies G u ≤ g to 1e-9 of the row's bound
    /// (`(G u − g)_i ≤ 1e-9 (|g_i| + max_j |g_j|)`: relative, so the same in any input units).
    pub fn admissible(&mut self, u: &DVector<f64>) -> bool {
        if !u.iter().all(|v| v.is_finite()) {
            return false;
        }
        self.gu.copy_from(&self.g_rhs);
        self.gu.gemv(1.0, &self.g, u, -1.0);
        let scale = self.g_scale;
        self.gu
            .iter()
            .zip(self.g_rhs.iter())
            .all(|(v, g)| *v <= 1e-9 * (g.abs() + scale))
    }

    /// Writes the safe input, U's Chebyshev centre (the point of U farthest from every bound),
    /// into `u`; false (u unchanged) when U has no such point.
    pub fn safe_input(&self, u: &mut DVector<f64>) -> bool {
        match &self.inner {
            Some(c) if c.len() == u.len() => {
                u.copy_from(c);
                true
            }
            _ => false,
        }
    }

    /// max_i (G u − g)_i.
    fn max_violation(&mut self, u: &DVector<f64>) -> f64 {
        self.gu.copy_from(&self.g_rhs);
        self.gu.gemv(1.0, &self.g, u, -1.0);
        self.gu.max()
    }

    /// Replaces `u` by its projection onto U when it is outside. When the projection fails
    /// (or leaves u outside U by more than the solver's tolerance), u becomes the point of U
    /// on the segment from the anchor (a point of U) towards u, the last one inside every row
    /// (a non-finite u becomes the anchor), and [`Self::clipped`] counts it. Returns false
    /// only if U is empty (no anchor; u is then left unchanged).
    pub fn project(&mut self, u: &mut DVector<f64>) -> bool {
        if self.admissible(u) {
            return true;
        }
        if u.iter().all(|v| v.is_finite()) {
            self.cand.copy_from(u);
            self.q.copy_from(u);
            self.q.neg_mut();
            if self.solver.solve(&self.q, &self.g_rhs, &mut self.out) == QpStatus::Solved {
                u.copy_from(&self.out);
                // Interior-point solutions sit within the solver tolerance of the boundary;
                // the last of that is removed by the same shrink towards the anchor.
                let v = self.max_violation(u);
                if v <= 1e-7 * self.g_scale {
                    if v > 0.0 {
                        self.shrink_into(u);
                    }
                    return true;
                }
            }
            u.copy_from(&self.cand);
        }
        if self.inner.is_none() {
            return false;
        }
        self.clipped += 1;
        self.shrink_into(u);
        true
    }

    /// u ← c + t (u − c) with the largest t in [0, 1] that keeps every row (c the anchor); a
    /// non-finite u becomes c. Rounding in c + t (u − c) can leave u outside by an ulp: t is
    /// then lowered until G u ≤ g holds exactly (c itself, the last resort, is interior).
    fn shrink_into(&mut self, u: &mut DVector<f64>) {
        let Some(inner) = self.inner.take() else {
            return;
        };
        if !u.iter().all(|v| v.is_finite()) {
            u.copy_from(&inner);
            self.inner = Some(inner);
            return;
        }
        // t = min over rows with G_i (u − c) > 0 of (g_i − G_i c) / (G_i (u − c)), in [0, 1].
        let mut t = 1.0f64;
        for i in 0..self.g.nrows() {
            let row = self.g.row(i);
            let (mut gd, mut gc) = (0.0, 0.0);
            for j in 0..u.len() {
                gd += row[j] * (u[j] - inner[j]);
                gc += row[j] * inner[j];
            }
            if gd > 0.0 {
                t = t.min(((self.g_rhs[i] - gc) / gd).max(0.0));
            }
        }
        self.out.copy_from(u);
        for attempt in 0..64 {
            for j in 0..u.len() {
                u[j] = inner[j] + t * (self.out[j] - inner[j]);
            }
            if self.max_violation(u) <= 0.0 {
                self.inner = Some(inner);
                return;
            }
            t *= if attempt < 12 {
                1.0 - f64::EPSILON * 4f64.powi(attempt)
            } else {
                0.5
            };
        }
        u.copy_from(&inner);
        self.inner = Some(inner);
    }
}

/// A point of U = {u : G u ≤ g} to clip towards: its Chebyshev centre
/// ([`HPolytope::chebyshev_center`](crate::sets::HPolytope::chebyshev_center)). `None` when U
/// is empty or the LP fails.
fn chebyshev_centre(g: &DMatrix<f64>, g_rhs: &DVector<f64>) -> Option<DVector<f64>> {
    crate::sets::HPolytope::new(g.clone(), g_rhs.clone())
        .and_then(|p| p.chebyshev_center())
        .ok()
        .flatten()
        .map(|(centre, _)| centre)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Regression: a candidate far outside U (u1 = 3.5e14 against |u| <= 0.8) once came
    /// back unprojected; whatever the projection does, the result is inside U.
    #[test]
    fn every_candidate_ends_inside_u() {
        let g = DMatrix::from_row_slice(2, 1, &[1.0, -1.0]);
        let rhs = DVector::from_vec(vec![0.8, 0.8]);
        let mut p = InputProjector::new(&g, &rhs).unwrap();
        for v in [3.5e14, -1e300, f64::NAN, f64::INFINITY, 0.5, 0.81] {
            let mut u = DVector::from_vec(vec![v]);
            assert!(p.project(&mut u));
            assert!(u[0].abs() <= 0.8, "{v} -> {}", u[0]);
        }
        assert!(p.clipped() >= 2, "{}", p.clipped());
        // A polytope in 2-D, far outside along a diagonal.
        let g = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, -1.0, -1.0]);
        let rhs = DVector::from_vec(vec![1.0, 1.0, 1.0]);
        let mut p = InputProjector::new(&g, &rhs).unwrap();
        let mut u = DVector::from_vec(vec![1e15, -3e15]);
        assert!(p.project(&mut u));
        assert!((&g * &u - &rhs).max() <= 1e-15, "{u}");
    }
}
