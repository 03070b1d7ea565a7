//! LPs over many rows of which few bind, by row generation: solve over a working set, add the
//! rows the maximizer violates, repeat. A maximizer of a relaxation that satisfies every row is
//! a maximizer of the whole LP. The dense simplex method prices every row of its LP at every
//! pivot, so for the set computations (Gilbert–Tan tests over (t + 1)·rows rows, invariance
//! rounds over a template polytope) this turns O(rows) per pivot into O(rows) per round.

use std::collections::BTreeSet;

use nalgebra::{DMatrix, DVector};

use super::{LpOutcome, PreparedLp, SetError};

/// A row outside the working set enters when the maximizer violates it by more than this,
/// relative to `|a_i| |x| + |b_i|` (no absolute part: a `1 +` let rows of a set stated in
/// units of 1e-9 be violated by 10 % of their size).
const ROW_TOL: f64 = 1e-10;

/// `max d'x s.t. A x ≤ b` for several d over fixed rows, with a working set kept across the
/// objectives (and, through [`RowGenerationLp::working`], across related LPs).
pub(crate) struct RowGenerationLp<'a> {
    a: &'a DMatrix<f64>,
    b: &'a DVector<f64>,
    working: Vec<usize>,
    lp: Option<PreparedLp>,
    /// Rows added per round, at most (the most violated first).
    per_round: usize,
}

/// The result of [`RowGenerationLp::maximize`].
pub(crate) enum RowGenerationOutcome {
    /// The maximum.
    Optimal(f64),
    /// No point satisfies the rows.
    Infeasible,
    /// The maximum is +∞.
    Unbounded,
}

impl<'a> RowGenerationLp<'a> {
    /// The LP over `a`, `b`, starting from the rows `initial` (which should bound the set; if
    /// they do not, an unbounded relaxation brings in every row).
    pub(crate) fn new(
        a: &'a DMatrix<f64>,
        b: &'a DVector<f64>,
        initial: impl IntoIterator<Item = usize>,
    ) -> Self {
        let m = a.nrows();
        let set: BTreeSet<usize> = initial.into_iter().filter(|&i| i < m).collect();
        Self {
            a,
            b,
            working: set.into_iter().collect(),
            lp: None,
            per_round: 2 * a.ncols().max(1),
        }
    }

    /// The rows in the working set (for seeding a related LP).
    pub(crate) fn working(&self) -> &[usize] {
        &self.working
    }

    fn rebuild(&mut self) -> Result<bool, SetError> {
        let (r, n) = (self.working.len(), self.a.ncols());
        let mut a = DMatrix::zeros(r, n);
        let mut b = DVector::zeros(r);
        for (k, &i) in self.working.iter().enumerate() {
            a.row_mut(k).copy_from(&self.a.row(i));
            b[k] = self.b[i];
        }
        self.lp = PreparedLp::new(&a, &b)?;
        Ok(self.lp.is_some())
    }

    /// `max d'x` over all rows.
    pub(crate) fn maximize(&mut self, d: &DVector<f64>) -> Result<RowGenerationOutcome, SetError> {
        let m = self.a.nrows();
        let c = -d;
        loop {
            if self.lp.is_none() && !self.rebuild()? {
                // A zero row with a negative right-hand side.
                return Ok(RowGenerationOutcome::Infeasible);
            }
            let Some(lp) = self.lp.as_mut() else {
                return Ok(RowGenerationOutcome::Infeasible);
            };
            let all = self.working.len() == m;
            let (value, x) = match lp.minimize(&c)? {
                LpOutcome::Optimal { value, x } => (-value, x),
                // A subset of the rows is already infeasible.
                LpOutcome::Infeasible => return Ok(RowGenerationOutcome::Infeasible),
                LpOutcome::Unbounded if all => return Ok(RowGenerationOutcome::Unbounded),
                LpOutcome::Unbounded => {
                    self.working = (0..m).collect();
                    self.lp = None;
                    continue;
                }
            };
            if all {
                return Ok(RowGenerationOutcome::Optimal(value));
            }
            let slack = self.b - self.a * &x;
            let xmax = x.amax();
            // Only rows outside the working set can enter: a working row that the LP's own
            // tolerance leaves slightly violated would otherwise re-enter forever. Each round
            // thus adds a row, and the loop ends within m rounds. The violation is measured
            // relative to the row's scale (|a_i| |x| + |b_i|), so rows of any magnitude agree
            // with the LP's tolerance.
            let mut violated: Vec<(f64, usize)> = (0..m)
                .filter(|&i| self.working.binary_search(&i).is_err())
                .filter_map(|i| {
                    let scale = self.a.row(i).amax() * xmax + self.b[i].abs();
                    let rel = slack[i] / scale.max(f64::MIN_POSITIVE);
                    (slack[i] < -ROW_TOL * scale).then_some((rel, i))
                })
                .collect();
            if violated.is_empty() {
                return Ok(RowGenerationOutcome::Optimal(value));
            }
            violated.sort_by(|p, q| p.0.total_cmp(&q.0));
            let entering: Vec<usize> = violated
                .iter()
                .take(self.per_round)
                .map(|&(_, i)| i)
                .collect();
            // The new rows go into the prepared LP, whose basis stays dual feasible for this
            // objective: the next solve is a warm start of a few dual simplex steps, not a cold
            // solve over the whole working set.
            let a_new = self.a.select_rows(&entering);
            let b_new = self.b.select_rows(&entering);
            self.working.extend(entering);
            self.working.sort_unstable();
            if let Some(lp) = self.lp.as_mut() {
                if !lp.add_rows(&a_new, &b_new)? {
                    return Ok(RowGenerationOutcome::Infeasible);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sets::solve_lp_clarabel;

    #[test]
    fn agrees_with_the_full_lp_on_many_redundant_rows() {
        // The unit disc cut by 400 tangents, plus 2000 rows well outside it; starting from the
        // box ±e_i only.
        let k = 400;
        let mut rows = Vec::new();
        for i in 0..k {
            let t = i as f64 / k as f64 * std::f64::consts::TAU;
            rows.push((t.cos(), t.sin(), 1.0));
        }
        for i in 0..2000 {
            let t = i as f64 * 0.7;
            rows.push((t.cos(), t.sin(), 3.0 + (i % 7) as f64));
        }
        rows.push((1.0, 0.0, 2.0));
        rows.push((-1.0, 0.0, 2.0));
        rows.push((0.0, 1.0, 2.0));
        rows.push((0.0, -1.0, 2.0));
        let m = rows.len();
        let a = DMatrix::from_fn(m, 2, |i, j| if j == 0 { rows[i].0 } else { rows[i].1 });
        let b = DVector::from_fn(m, |i, _| rows[i].2);
        let mut lp = RowGenerationLp::new(&a, &b, m - 4..m);
        for i in 0..37 {
            let t = 0.123 + i as f64 * 0.17;
            let d = DVector::from_vec(vec![t.cos(), t.sin()]);
            let RowGenerationOutcome::Optimal(v) = lp.maximize(&d).unwrap() else {
                panic!("not optimal");
            };
            let reference = match solve_lp_clarabel(&-&d, &a, &b).unwrap() {
                LpOutcome::Optimal { value, .. } => -value,
                _ => panic!("reference not optimal"),
            };
            assert!(
                (v - reference).abs() <= 1e-7 * (1.0 + reference.abs()),
                "{v} vs {reference}"
            );
        }
        // Only tangents and the box enter: none of the 2000 rows outside the disc's box.
        assert!(
            lp.working().iter().all(|&i| i < k || i >= m - 4),
            "{:?}",
            lp.working()
        );
    }

    #[test]
    fn unbounded_and_infeasible_are_told() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, -1.0, 0.0]);
        let b = DVector::from_vec(vec![1.0, 1.0]);
        let mut lp = RowGenerationLp::new(&a, &b, [0]);
        let up = lp.maximize(&DVector::from_vec(vec![0.0, 1.0])).unwrap();
        assert!(matches!(up, RowGenerationOutcome::Unbounded));
        let b2 = DVector::from_vec(vec![-1.0, -1.0]);
        let mut lp2 = RowGenerationLp::new(&a, &b2, [0, 1]);
        let inf = lp2.maximize(&DVector::from_vec(vec![1.0, 0.0])).unwrap();
        assert!(matches!(inf, RowGenerationOutcome::Infeasible));
    }
}
