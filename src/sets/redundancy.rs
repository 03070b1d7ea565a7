//! Redundancy removal for H-polytopes ([`HPolytope::remove_redundant`]): Clarkson's
//! output-sensitive method with ray shooting from an interior point, and the plain one LP
//! per row as its fallback. Kept apart from `polytope.rs` because it is the one long
//! algorithm on polytopes; it uses the polytope only through its public accessors.

use std::collections::HashMap;

use nalgebra::{DMatrix, DVector};

use crate::sets::error::SetError;
use crate::sets::lp::{solve_lp, LpOutcome, PreparedLp};
use crate::sets::polytope::{row_misses_box, support_of, unit_row, HPolytope};
use crate::sets::support::finite_support;
use crate::sets::validate::check_tolerance;

/// Two unit normals closer than this (max-norm) are treated as the same normal when
/// duplicate rows are merged; it only absorbs the rounding of the normalization itself.
const DUPLICATE_NORMAL_TOL: f64 = 1e-12;

impl HPolytope {
    /// An equivalent representation without redundant rows.
    ///
    /// Rows are first scaled to unit Euclidean norm (so `tol` is a distance), zero rows are
    /// dropped and rows with the same normal are merged keeping the smallest offset. A row j
    /// is redundant if `max a_j'x` over the other rows is `<= b_j + tol`; rows are removed one
    /// at a time, so the result describes the same set up to `tol` per removed row. An empty
    /// set is returned as `{x : 0'x <= -1}`, a set with no constraints left as a polytope with
    /// zero rows (`R^n`).
    ///
    /// The method is output-sensitive (Clarkson 1994; Fukuda's FAQ on polyhedral
    /// computation): after the Chebyshev ball gives an interior point z and the bounding box
    /// an outer box, rows that hold on the whole box are dropped without an LP. Each other
    /// row j is tested against the rows R already known to be irredundant only; if the
    /// maximizer x* violates row j, the first row hit by the ray from z through x* is
    /// irredundant and joins R, and row j is tested again. The LP over R is kept and
    /// warm-started from one candidate to the next, rebuilt only when a ray or an unbounded
    /// maximum shows that it lacks a row of R, and the candidates are visited in a greedy
    /// nearest-neighbour order of their normals, so that consecutive maximizers are close
    /// (on the n = 16, m = 4 terminal set of the size sweep, 2320 rows of which 352 remain:
    /// 2000 LPs at 18 pivots each, and the loop takes 0.36 s instead of 2.6 s with a cold
    /// LP per test). A final LP removes the rows whose ray hit
    /// was a near tie (possibly only weakly irredundant). Sets without interior fall back to
    /// one LP per row against all others.
    ///
    /// # Errors
    /// [`SetError::InvalidTolerance`] for a negative or non-finite `tol`,
    /// [`SetError::Solver`] if the Chebyshev-ball LP fails. A redundancy LP that fails keeps
    /// its row (the result may then hold redundant rows, never fewer than the set needs).
    pub fn remove_redundant(&self, tol: f64) -> Result<HPolytope, SetError> {
        check_tolerance("HPolytope::remove_redundant", tol)?;
        let n = self.dim();
        let Some((normals, offsets)) = self.normalized_rows() else {
            return Ok(Self::empty(n));
        };
        let m = offsets.len();
        if m == 0 {
            return Ok(Self::from_parts_unchecked(
                DMatrix::zeros(0, n),
                DVector::zeros(0),
            ));
        }
        let unit = Self::from_parts_unchecked(normals, DVector::from_vec(offsets));
        let Some((center, radius)) = unit.chebyshev_center()? else {
            return Ok(Self::empty(n));
        };
        // With unit rows the radius is a distance; a ball this small gives no interior point
        // to shoot rays from.
        let scale = unit.b().amax().max(f64::MIN_POSITIVE);
        let keep = if radius > 1e-9 * scale.max(1e-300) && radius > 0.0 {
            match unit.clarkson(&center, tol) {
                Ok(keep) => keep,
                // An LP that lost its way on badly scaled rows (a row of 9.2e18 next to unit
                // rows, tests/cli_hostile.rs) costs no soundness: one LP per row keeps every
                // row it cannot prove redundant.
                Err(SetError::Solver { .. }) => unit.one_lp_per_row(tol, &vec![true; m])?,
                Err(e) => return Err(e),
            }
        } else {
            unit.one_lp_per_row(tol, &vec![true; m])?
        };
        Ok(unit.select_rows(&keep))
    }

    /// Unit-norm rows, zero rows dropped, duplicate normals merged (smallest offset kept);
    /// `None` if a zero row makes the set empty.
    fn normalized_rows(&self) -> Option<(DMatrix<f64>, Vec<f64>)> {
        let n = self.dim();
        let mut index: HashMap<Vec<i64>, usize> = HashMap::new();
        let mut rows: Vec<f64> = Vec::new();
        let mut offsets: Vec<f64> = Vec::new();
        for (row, &bj) in self.a().row_iter().zip(self.b().iter()) {
            let (unit, offset) = unit_row(row.iter().copied(), bj);
            if unit.iter().all(|&v| v == 0.0) {
                if offset < 0.0 {
                    return None;
                }
                continue;
            }
            if offset == f64::INFINITY {
                continue;
            }
            if offset == f64::NEG_INFINITY {
                return None;
            }
            // Normals equal to within the rounding of the normalization share a key.
            let key: Vec<i64> = unit
                .iter()
                .map(|v| (v / DUPLICATE_NORMAL_TOL).round() as i64)
                .collect();
            match index.get(&key) {
                Some(&k) => offsets[k] = offsets[k].min(offset),
                None => {
                    index.insert(key, offsets.len());
                    rows.extend(unit);
                    offsets.push(offset);
                }
            }
        }
        let a = DMatrix::from_row_slice(offsets.len(), n, &rows);
        Some((a, offsets))
    }

    fn select_rows(&self, keep: &[bool]) -> HPolytope {
        let rows: Vec<usize> = (0..keep.len()).filter(|&k| keep[k]).collect();
        let mut a = DMatrix::<f64>::zeros(rows.len(), self.dim());
        let mut b = DVector::<f64>::zeros(rows.len());
        for (r, &k) in rows.iter().enumerate() {
            a.row_mut(r).copy_from(&self.a().row(k));
            b[r] = self.b()[k];
        }
        Self::from_parts_unchecked(a, b)
    }

    /// `max a_j'x` over the rows `others` plus the cap `a_j'x <= b_j + δ` (which keeps the LP
    /// bounded without hiding redundancy): the value and the maximizer. δ is the set's size
    /// (its largest |offset|, 1 if all are 0), and more than the tolerance `tol` of the caller's
    /// test `value <= b_j + tol`, so a capped maximum never passes for redundant: an absolute
    /// δ = 1 dropped every row of a set of size 1e12, whose tolerance is larger.
    fn max_over(
        &self,
        j: usize,
        others: &[usize],
        tol: f64,
    ) -> Result<(f64, DVector<f64>), SetError> {
        let n = self.dim();
        let rows = others.len() + 1;
        let mut a = DMatrix::<f64>::zeros(rows, n);
        let mut b = DVector::<f64>::zeros(rows);
        for (r, &k) in others.iter().enumerate() {
            a.row_mut(r).copy_from(&self.a().row(k));
            b[r] = self.b()[k];
        }
        a.row_mut(rows - 1).copy_from(&self.a().row(j));
        let size = self.b().amax();
        let size = if size > 0.0 && size.is_finite() {
            size
        } else {
            1.0
        };
        b[rows - 1] = self.b()[j] + size.max(2.0 * tol);
        let c: DVector<f64> = -self.a().row(j).transpose();
        match solve_lp(&c, &a, &b)? {
            LpOutcome::Optimal { x, value } => Ok((-value, x)),
            other => Err(SetError::Solver {
                reason: format!(
                    "redundancy LP for row {j} (feasible and bounded by construction) returned {other:?}"
                ),
            }),
        }
    }

    /// The plain method on unit rows: each candidate row against all rows still kept.
    fn one_lp_per_row(&self, tol: f64, candidate: &[bool]) -> Result<Vec<bool>, SetError> {
        let m = self.n_constraints();
        let mut kept = candidate.to_vec();
        for j in 0..m {
            if !kept[j] {
                continue;
            }
            let others: Vec<usize> = (0..m).filter(|&k| k != j && kept[k]).collect();
            // A row whose LP fails is kept: keeping a row never changes the set.
            let value = match self.max_over(j, &others, tol) {
                Ok((value, _)) => value,
                Err(SetError::Solver { .. }) => continue,
                Err(e) => return Err(e),
            };
            if value <= self.b()[j] + tol {
                kept[j] = false;
            }
        }
        Ok(kept)
    }

    /// Clarkson's method on unit rows with the interior point `z`; returns the rows kept.
    fn clarkson(&self, z: &DVector<f64>, tol: f64) -> Result<Vec<bool>, SetError> {
        let m = self.n_constraints();
        let alive = self.rows_touching_outer_box()?;
        let slack_z: Vec<f64> = (0..m)
            .map(|k| self.b()[k] - self.a().row(k).transpose().dot(z))
            .collect();
        let mut state = Clarkson {
            poly: self,
            z,
            tol,
            slack_z,
            alive,
            in_r: vec![false; m],
            r_rows: Vec::new(),
            ambiguous: vec![false; m],
            lp_r: None,
            lp_built: vec![false; m],
        };
        for &j in &similarity_order(self.a(), &state.alive) {
            // Each round either proves j redundant or adds a row to R (at most m rounds).
            while state.alive[j] && !state.in_r[j] {
                state.round(j)?;
            }
        }
        state.drop_weak_ties()
    }

    /// The pre-filter of Clarkson's method: rows whose hyperplane misses an outer box of the
    /// set need no LP; `false` marks them.
    fn rows_touching_outer_box(&self) -> Result<Vec<bool>, SetError> {
        let m = self.n_constraints();
        let n = self.dim();
        let mut lp = self.prepared()?;
        let mut lower = vec![f64::NEG_INFINITY; n];
        let mut upper = vec![f64::INFINITY; n];
        for i in 0..n {
            let mut e = DVector::<f64>::zeros(n);
            e[i] = 1.0;
            if let Some(v) = finite_support(support_of(&mut lp, &e))? {
                upper[i] = v;
            }
            if let Some(v) = finite_support(support_of(&mut lp, &(-e)))? {
                lower[i] = -v;
            }
        }
        let mut alive = vec![true; m];
        for (j, alive_j) in alive.iter_mut().enumerate() {
            if row_misses_box(self.a().row(j).iter().copied(), self.b()[j], &lower, &upper) {
                *alive_j = false;
            }
        }
        Ok(alive)
    }
}

/// The state of Clarkson's method on the unit rows of `poly`: the rows R known to be
/// irredundant and the LP over them.
///
/// The LP over R (without a cap: the simplex method's artificial box bounds it; an unbounded
/// maximum means R does not yet bound the direction) is kept between candidates,
/// warm-started, and rebuilt only when it must be. An LP over an older, smaller R is still a
/// relaxation of the set without row j: its maximum proves redundancy as well, and its
/// maximizer still satisfies the rows it was built from, so a ray towards it first crosses
/// either a new facet or a row added since the build (then the LP is rebuilt and the
/// candidate tried again).
struct Clarkson<'a> {
    /// The set, with unit rows.
    poly: &'a HPolytope,
    /// The interior point the rays start from.
    z: &'a DVector<f64>,
    /// The redundancy tolerance of the caller.
    tol: f64,
    /// `b_k - a_k'z` for every row k.
    slack_z: Vec<f64>,
    /// Rows not yet proved redundant.
    alive: Vec<bool>,
    /// Membership in R.
    in_r: Vec<bool>,
    /// R in the order its rows were found.
    r_rows: Vec<usize>,
    /// Rows whose ray hit was a near tie: they may be only weakly irredundant and are tested
    /// again at the end. A unique first hit of a ray from the interior point z is a facet.
    ambiguous: Vec<bool>,
    /// The warm-started LP over R (as R was at its last build); `None` when it must be built.
    lp_r: Option<PreparedLp>,
    /// The rows of R the current LP was built from.
    lp_built: Vec<bool>,
}

impl Clarkson<'_> {
    /// One round for the candidate row j: proves it redundant (marking it dead), adds the
    /// row its ray hits first to R, or drops a stale LP so that the next round rebuilds it.
    fn round(&mut self, j: usize) -> Result<(), SetError> {
        if self.lp_r.is_none() {
            self.rebuild_lp()?;
        }
        let aj: DVector<f64> = self.poly.a().row(j).transpose();
        let warm = match self.lp_r.as_mut() {
            Some(lp) => lp.minimize(&(-&aj))?,
            None => LpOutcome::Unbounded,
        };
        let stale = self.r_rows.iter().any(|&k| !self.lp_built[k]);
        let (value, x) = match warm {
            LpOutcome::Optimal { value, x } => (-value, x),
            // The LP's R may lack the rows that bound a_j: rebuild and try again.
            LpOutcome::Unbounded if stale => {
                self.lp_r = None;
                return Ok(());
            }
            // R does not bound a_j yet (or has no rows): the capped LP gives a point.
            LpOutcome::Unbounded => self.poly.max_over(j, &self.r_rows, self.tol)?,
            LpOutcome::Infeasible => {
                return Err(SetError::Solver {
                    reason: format!(
                        "redundancy LP for row {j} over {} rows of a set with an interior point returned Infeasible",
                        self.r_rows.len()
                    ),
                })
            }
        };
        if value <= self.poly.b()[j] + self.tol {
            self.alive[j] = false;
            return Ok(());
        }
        // x* satisfies the LP's rows and violates row j, so the ray from z towards it
        // crosses another row before x*, and none of the LP's rows.
        let d = &x - self.z;
        let Some((k, tie)) = self.shoot(&d) else {
            return Err(SetError::Solver {
                reason: format!("ray shooting for row {j} found no boundary"),
            });
        };
        if self.in_r[k] {
            // A row added since the LP was built: rebuild with it.
            self.lp_r = None;
        } else {
            self.in_r[k] = true;
            self.ambiguous[k] = tie;
            self.r_rows.push(k);
        }
        Ok(())
    }

    /// Builds the LP over the current R.
    fn rebuild_lp(&mut self) -> Result<(), SetError> {
        let n = self.poly.dim();
        for &k in &self.r_rows {
            self.lp_built[k] = true;
        }
        let mut a = DMatrix::<f64>::zeros(self.r_rows.len(), n);
        let mut b = DVector::<f64>::zeros(self.r_rows.len());
        for (r, &k) in self.r_rows.iter().enumerate() {
            a.row_mut(r).copy_from(&self.poly.a().row(k));
            b[r] = self.poly.b()[k];
        }
        self.lp_r = PreparedLp::new(&a, &b)?;
        Ok(())
    }

    /// The first row (with a near-tie flag) that the ray z + t d, t > 0, crosses, among the
    /// live rows; the rows of the LP are skipped, since the ray is known to stay inside them.
    fn shoot(&self, d: &DVector<f64>) -> Option<(usize, bool)> {
        let mut best: Option<(usize, f64)> = None;
        let mut second = f64::INFINITY;
        for k in 0..self.poly.n_constraints() {
            if !self.alive[k] || self.lp_built[k] {
                continue;
            }
            let ad = self.poly.a().row(k).transpose().dot(d);
            if ad > 0.0 {
                let t = self.slack_z[k] / ad;
                match best {
                    Some((_, tb)) if t >= tb => second = second.min(t),
                    Some((_, tb)) => {
                        second = tb;
                        best = Some((k, t));
                    }
                    None => best = Some((k, t)),
                }
            }
        }
        best.map(|(k, t)| (k, second - t <= RAY_TIE * (1.0 + t.abs())))
    }

    /// The rows of R, less those whose ray hit was a tie and that prove weakly redundant
    /// against the rest of R.
    fn drop_weak_ties(&self) -> Result<Vec<bool>, SetError> {
        let m = self.poly.n_constraints();
        let mut keep = vec![false; m];
        for &k in &self.r_rows {
            keep[k] = true;
        }
        let mut kept = keep.clone();
        for &k in &self.r_rows {
            if !self.ambiguous[k] {
                continue;
            }
            let others: Vec<usize> = self
                .r_rows
                .iter()
                .copied()
                .filter(|&i| i != k && kept[i])
                .collect();
            let (value, _) = self.poly.max_over(k, &others, self.tol)?;
            if value <= self.poly.b()[k] + self.tol {
                kept[k] = false;
            }
        }
        Ok(kept)
    }
}

/// The live rows in a greedy nearest-neighbour order of their (unit) normals: each next row
/// is the remaining one most parallel to the current. Consecutive redundancy LPs then have
/// nearby maximizers, so the warm-started simplex method needs few pivots for each.
fn similarity_order(a: &DMatrix<f64>, alive: &[bool]) -> Vec<usize> {
    let mut left: Vec<usize> = (0..a.nrows()).filter(|&k| alive[k]).collect();
    let mut order = Vec::with_capacity(left.len());
    let Some(first) = left.pop() else {
        return order;
    };
    order.push(first);
    let mut current: DVector<f64> = a.row(first).transpose();
    while !left.is_empty() {
        let (pos, _) = left
            .iter()
            .enumerate()
            .map(|(p, &k)| (p, a.row(k).transpose().dot(&current)))
            .fold(
                (0, f64::NEG_INFINITY),
                |best, c| if c.1 > best.1 { c } else { best },
            );
        let k = left.swap_remove(pos);
        order.push(k);
        current = a.row(k).transpose();
    }
    order
}

/// Two ray hits closer than this (relative) count as a tie: the hit row may be only weakly
/// irredundant and gets an LP of its own at the end of Clarkson's method.
const RAY_TIE: f64 = 1e-9;
