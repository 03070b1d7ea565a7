//! The terminal set for tracking `Z_f^e` (Section 4.3): an inner approximation of the maximal
//! admissible set of `(z_N, θ̃)` under mode-2 predictions, with η_{N+j}, μ_{N+j} replaced by the
//! bounds η̄, μ̄ from j = N̂ on, finitely determined by the LPs of Gilbert and Tan (1991).

use std::time::Instant;

use nalgebra::{DMatrix, DVector};
use serde::Serialize;
use thiserror::Error;

use crate::display::Num;
use crate::sets::{
    row_misses_box, HPolytope, LpOutcome, PreparedLp, RowGenerationLp, RowGenerationOutcome,
};

/// Relative tolerance of the finite-determination test: block t + 1 is implied when no LP
/// value exceeds its bound by more than this times (|b| + the row's magnitude over the outer
/// box).
const TEST_TOLERANCE: f64 = 1e-9;

/// Tolerance of the redundancy removal, as a fraction of the set's extent per coordinate.
const REDUNDANCY_TOLERANCE: f64 = 1e-9;

pub use crate::problem::TerminalSettings;

/// Why the terminal set could not be computed.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum TerminalError {
    /// A setting is out of range.
    #[error("{key}: {reason}")]
    Settings {
        /// Scenario key.
        key: String,
        /// Why.
        reason: String,
    },
    /// No steady state lies strictly inside the tightened constraints: the row named leaves
    /// the origin no margin, and no other steady state has a margin in every row.
    #[error("{key}: the tightening leaves no margin for steady states: {} - {:.4} = {:.4} <= 0, \
        and no steady state lies strictly inside the tightened constraints (the λ-scaled \
        steady-state set needs one)", Num(*.bound), Num(*.tightening), Num(*.margin))]
    NoSteadyStateMargin {
        /// The constraint's key.
        key: String,
        /// f_j or g_j.
        bound: f64,
        /// η̄_j or μ̄_j.
        tightening: f64,
        /// The difference.
        margin: f64,
    },
    /// No N* up to the cap made the next constraints redundant.
    #[error("controller.terminal.max_n_star: the terminal set for tracking is not finitely determined within N* <= {0}; raise max_n_star or lower lambda")]
    NotFinitelyDetermined(usize),
    /// The terminal set is empty.
    #[error("the terminal set for tracking is empty")]
    Empty,
    /// An LP failed.
    #[error("terminal set LP: {0}")]
    Lp(#[from] crate::sets::SetError),
}

/// `Z_f^e = {(z, θ̃) : A_f (z, θ̃) ≤ b_f}`.
#[derive(Debug, Clone, Serialize)]
pub struct TerminalSet {
    /// Constraint matrix over (z_N, θ̃).
    pub a: DMatrix<f64>,
    /// Right-hand side.
    pub b: DVector<f64>,
    /// N*: the constraints j = 0..=N̂ + N* define the set.
    pub n_star: usize,
    /// N̂.
    pub n_hat: usize,
    /// λ.
    pub lambda: f64,
    /// Rows before redundancy removal.
    pub rows_before_reduction: usize,
    /// Seconds spent finding N* (the Gilbert–Tan LPs).
    pub n_star_seconds: f64,
    /// Seconds spent on the emptiness check and the redundancy removal.
    pub reduction_seconds: f64,
}

/// What the terminal set depends on.
pub struct TerminalInput<'a> {
    /// Φ = A + BK.
    pub phi: &'a DMatrix<f64>,
    /// K.
    pub k: &'a DMatrix<f64>,
    /// State constraint rows H and bounds f.
    pub h: &'a DMatrix<f64>,
    /// f.
    pub f: &'a DVector<f64>,
    /// Input constraint rows G.
    pub g: &'a DMatrix<f64>,
    /// g.
    pub g_rhs: &'a DVector<f64>,
    /// M_x, M_u of the target calculator.
    pub mx: &'a DMatrix<f64>,
    /// M_u.
    pub mu: &'a DMatrix<f64>,
    /// State tightening for prediction step N + j, j = 0..N̂ (length ≥ N̂).
    pub eta_mode2: &'a [DVector<f64>],
    /// Input tightening for prediction step N + j, j = 0..N̂.
    pub mu_mode2: &'a [DVector<f64>],
    /// η̄: the back-off of every step from N + N̂ on, or with `tail` an upper bound of them all.
    pub eta_bar: &'a DVector<f64>,
    /// μ̄.
    pub mu_bar: &'a DVector<f64>,
    /// `None`: the constant bounds η̄, μ̄ from step N + N̂ on (Section 4.3). Otherwise the
    /// growing back-offs of the recursive tubes (Section 4.5), all below η̄, μ̄.
    pub tail: Option<TerminalTail<'a>>,
    /// How many of the last state rows are the operating region of D (for the names in
    /// errors, [`crate::design::Constraints::region_rows`]).
    pub region_rows: usize,
}

/// The back-offs of the mode-2 steps L + t, t = 0, 1, …, L = N + N̂, when they are not
/// constant: they must be nondecreasing in t and bounded by η̄, μ̄ of [`TerminalInput`]. The
/// terminal set then uses them exactly (so that it shifts into itself under every one-step
/// disturbance when they grow by its supports), and η̄, μ̄ only for its steady states and in the
/// finite-determination test.
#[derive(Clone, Copy)]
pub struct TerminalTail<'a> {
    /// The state back-off of step L.
    pub start_x: &'a DVector<f64>,
    /// The input back-off of step L.
    pub start_u: &'a DVector<f64>,
    /// Given Φ^t and the back-offs of step L + t, those of step L + t + 1.
    #[allow(clippy::type_complexity)]
    pub next: &'a (dyn Fn(
        &DMatrix<f64>,
        &DVector<f64>,
        &DVector<f64>,
    ) -> Result<(DVector<f64>, DVector<f64>), crate::sets::SetError>
             + 'a),
}

/// Rows of the mode-2 constraints at prediction step N + j over (z_N, θ̃), right-hand sides
/// `rhs_x`, `rhs_u`.
fn mode2_rows(
    inp: &TerminalInput<'_>,
    phi_j: &DMatrix<f64>,
    rhs_x: &DVector<f64>,
    rhs_u: &DVector<f64>,
) -> (DMatrix<f64>, DVector<f64>) {
    let n = inp.phi.nrows();
    let nt = inp.mx.ncols();
    let (r, q) = (inp.h.nrows(), inp.g.nrows());
    let mut a = DMatrix::zeros(r + q, n + nt);
    let eye = DMatrix::<f64>::identity(n, n);
    // z_{N+j} = Φ^j z + (I − Φ^j) M_x θ̃
    a.view_mut((0, 0), (r, n)).copy_from(&(inp.h * phi_j));
    a.view_mut((0, n), (r, nt))
        .copy_from(&(inp.h * (&eye - phi_j) * inp.mx));
    // v_{N+j} = K Φ^j z + (M_u − K Φ^j M_x) θ̃
    let kphi = inp.k * phi_j;
    a.view_mut((r, 0), (q, n)).copy_from(&(inp.g * &kphi));
    a.view_mut((r, n), (q, nt))
        .copy_from(&(inp.g * (inp.mu - &kphi * inp.mx)));
    let mut b = DVector::zeros(r + q);
    b.rows_mut(0, r).copy_from(rhs_x);
    b.rows_mut(r, q).copy_from(rhs_u);
    (a, b)
}

fn stack(blocks: &[(DMatrix<f64>, DVector<f64>)], cols: usize) -> (DMatrix<f64>, DVector<f64>) {
    let rows: usize = blocks.iter().map(|(a, _)| a.nrows()).sum();
    let mut a = DMatrix::zeros(rows, cols);
    let mut b = DVector::zeros(rows);
    let mut o = 0;
    for (ab, bb) in blocks {
        a.rows_mut(o, ab.nrows()).copy_from(ab);
        b.rows_mut(o, ab.nrows()).copy_from(bb);
        o += ab.nrows();
    }
    (a, b)
}

/// The Gilbert–Tan test on the time-invariant rows (shifted time t = j − N̂), with two
/// economies that leave N* unchanged:
///
/// * Rows whose hyperplane misses an outer box of the set of t = 0 (steady-state rows and
///   block 0) can never bind, since every later set is a subset of it; they are dropped
///   before any LP (for large t the rows converge to the λ-scaled steady-state rows and
///   nearly all of them go).
/// * The test "block t + 1 is implied by blocks 0..=t" is monotone in t (once true, true for
///   every later t, Gilbert and Tan 1991, Thm. 4.1), so N* is found by doubling t and then
///   bisecting: O(log N*) tests instead of N* + 1. The t returned has passed its test.
struct GilbertTan<'a> {
    inp: &'a TerminalInput<'a>,
    cols: usize,
    /// Steady-state rows and block 0.
    base: (DMatrix<f64>, DVector<f64>),
    lower: Vec<f64>,
    upper: Vec<f64>,
    /// Φ^t for t = 0..
    powers: Vec<DMatrix<f64>>,
    /// The back-offs (state, input) of block t = 0.. (constant η̄, μ̄ without a tail).
    bounds: Vec<(DVector<f64>, DVector<f64>)>,
    /// Rows of block t that may bind, with their own back-offs, t = 1.. (index t − 1).
    blocks: Vec<(DMatrix<f64>, DVector<f64>)>,
    /// Rows of block t that may bind with the limit back-offs η̄, μ̄ (what the test of
    /// block t needs), t = 1.. (index t − 1); the same as `blocks` without a tail.
    limit_blocks: Vec<(DMatrix<f64>, DVector<f64>)>,
    /// Rows (indices into base, block 1, block 2, … stacked) that some LP needed.
    working: std::collections::BTreeSet<usize>,
}

impl<'a> GilbertTan<'a> {
    fn new(
        inp: &'a TerminalInput<'a>,
        ss_a: &DMatrix<f64>,
        ss_b: &DVector<f64>,
    ) -> Result<Self, TerminalError> {
        let n = inp.phi.nrows();
        let cols = n + inp.mx.ncols();
        let eye = DMatrix::<f64>::identity(n, n);
        let start = match &inp.tail {
            Some(t) => (t.start_x.clone(), t.start_u.clone()),
            None => (inp.eta_bar.clone(), inp.mu_bar.clone()),
        };
        let block0 = mode2_rows(inp, &eye, &(inp.f - &start.0), &(inp.g_rhs - &start.1));
        let base = stack(&[(ss_a.clone(), ss_b.clone()), block0], cols);
        let lp_err = TerminalError::Lp;
        let Some(mut lp) = PreparedLp::new(&base.0, &base.1).map_err(lp_err)? else {
            return Err(TerminalError::Empty);
        };
        let mut lower = vec![f64::NEG_INFINITY; cols];
        let mut upper = vec![f64::INFINITY; cols];
        for i in 0..cols {
            for sign in [1.0, -1.0] {
                let mut c = DVector::<f64>::zeros(cols);
                c[i] = -sign;
                match lp.minimize(&c).map_err(lp_err)? {
                    LpOutcome::Optimal { value, .. } => {
                        if sign > 0.0 {
                            upper[i] = -value;
                        } else {
                            lower[i] = value;
                        }
                    }
                    LpOutcome::Unbounded => {}
                    LpOutcome::Infeasible => return Err(TerminalError::Empty),
                }
            }
        }
        Ok(Self {
            inp,
            cols,
            base,
            lower,
            upper,
            powers: vec![eye],
            bounds: vec![start],
            blocks: Vec::new(),
            limit_blocks: Vec::new(),
            working: std::collections::BTreeSet::new(),
        })
    }

    /// Σ_i |a_i| r_i, r_i = max(|lower_i|, |upper_i|) of the outer box (finite entries): the
    /// largest |a'x| over the box, the magnitude the row's LP values are accurate relative to.
    /// It scales with the units of each coordinate as the row does, so a test against it is
    /// the same in any units; `f64::MIN_POSITIVE` when the box gives nothing finite.
    fn row_magnitude(&self, row: impl Iterator<Item = f64>) -> f64 {
        let m: f64 = row
            .zip(self.lower.iter().zip(&self.upper))
            .map(|(a, (l, u))| {
                let r = l.abs().max(u.abs());
                if r.is_finite() {
                    a.abs() * r
                } else {
                    0.0
                }
            })
            .sum();
        m.max(f64::MIN_POSITIVE)
    }

    /// Per coordinate, max(|lower_i|, |upper_i|) of the outer box, or 1 where that is not a
    /// positive finite number: the coordinates' own units.
    fn coordinate_scales(&self) -> Vec<f64> {
        self.lower
            .iter()
            .zip(&self.upper)
            .map(|(l, u)| {
                let r = l.abs().max(u.abs());
                if r.is_finite() && r > 0.0 {
                    r
                } else {
                    1.0
                }
            })
            .collect()
    }

    /// The rows of `(a, b)` that can bind in the outer box.
    fn binding(&self, a: &DMatrix<f64>, b: &DVector<f64>) -> (DMatrix<f64>, DVector<f64>) {
        let keep: Vec<usize> = (0..a.nrows())
            .filter(|&j| !row_misses_box(a.row(j).iter().copied(), b[j], &self.lower, &self.upper))
            .collect();
        let mut ka = DMatrix::zeros(keep.len(), self.cols);
        let mut kb = DVector::zeros(keep.len());
        for (r, &j) in keep.iter().enumerate() {
            ka.row_mut(r).copy_from(&a.row(j));
            kb[r] = b[j];
        }
        (ka, kb)
    }

    /// Builds blocks up to t (t ≥ 1).
    fn extend(&mut self, t: usize) -> Result<(), TerminalError> {
        while self.blocks.len() < t {
            let next = self.powers.len();
            let bound = match &self.inp.tail {
                Some(tail) => {
                    let (ex, eu) = &self.bounds[next - 1];
                    (tail.next)(&self.powers[next - 1], ex, eu).map_err(TerminalError::Lp)?
                }
                None => (self.inp.eta_bar.clone(), self.inp.mu_bar.clone()),
            };
            let phi_t = &self.powers[next - 1] * self.inp.phi;
            let (f, g) = (self.inp.f, self.inp.g_rhs);
            let (a, b) = mode2_rows(self.inp, &phi_t, &(f - &bound.0), &(g - &bound.1));
            let exact = self.binding(&a, &b);
            let limit = if self.inp.tail.is_some() {
                let (_, bl) = mode2_rows(
                    self.inp,
                    &phi_t,
                    &(f - self.inp.eta_bar),
                    &(g - self.inp.mu_bar),
                );
                self.binding(&a, &bl)
            } else {
                exact.clone()
            };
            self.powers.push(phi_t);
            self.bounds.push(bound);
            self.blocks.push(exact);
            self.limit_blocks.push(limit);
        }
        Ok(())
    }

    /// The rows of block t that can bind (t ≥ 1).
    fn block(&mut self, t: usize) -> Result<&(DMatrix<f64>, DVector<f64>), TerminalError> {
        self.extend(t)?;
        Ok(&self.blocks[t - 1])
    }

    /// The back-offs of block t (built).
    fn bound(&self, t: usize) -> &(DVector<f64>, DVector<f64>) {
        &self.bounds[t]
    }

    /// Whether the rows of block t + 1 are implied by those of blocks 0..=t. With a growing
    /// tail, block t + 1 is tested with the limit back-offs η̄, μ̄: blocks 0..=t then imply every
    /// later block with the limit, hence with its own (smaller) back-offs, since a point of
    /// blocks 0..=t moved by the dynamics meets blocks 0..=t − 1 with the back-offs of one
    /// step later, which are at least as large.
    fn passes(&mut self, t: usize) -> Result<bool, TerminalError> {
        self.extend(t + 1)?;
        let next = self.limit_blocks[t].clone();
        if next.0.nrows() == 0 {
            return Ok(true);
        }
        let mut parts = vec![self.base.clone()];
        for s in 1..=t {
            parts.push(self.block(s)?.clone());
        }
        let (a_t, b_t) = stack(&parts, self.cols);
        let total = a_t.nrows();
        let nb = self.base.0.nrows();
        // Row generation (`RowGenerationLp`): the LPs run over the base rows and the rows
        // found binding so far (global indices are stable, since block s always follows the
        // blocks before it); most of the (t + 1)·rows rows never bind.
        let lp_err = TerminalError::Lp;
        let seed = (0..nb).chain(
            self.working
                .iter()
                .copied()
                .filter(|&w| w >= nb && w < total),
        );
        let mut lp = RowGenerationLp::new(&a_t, &b_t, seed);
        let (a_n, b_n) = next;
        let mut passed = true;
        for row in 0..a_n.nrows() {
            let d: DVector<f64> = a_n.row(row).transpose();
            match lp.maximize(&d).map_err(lp_err)? {
                RowGenerationOutcome::Optimal(value) => {
                    // Relative to the row's magnitude over the outer box (the LP's accuracy
                    // is relative to |a'x|, not to 1): an absolute 1e-9 passed every test of a
                    // problem stated in units of 1e-9 at t = 1.
                    let scale = self.row_magnitude(a_n.row(row).iter().copied());
                    if value > b_n[row] + TEST_TOLERANCE * (scale + b_n[row].abs()) {
                        passed = false;
                        break;
                    }
                }
                RowGenerationOutcome::Unbounded => {
                    passed = false;
                    break;
                }
                RowGenerationOutcome::Infeasible => return Err(TerminalError::Empty),
            }
        }
        self.working.extend(lp.working().iter().copied());
        Ok(passed)
    }

    /// The smallest t ≤ `cap` that passes, by doubling and bisection.
    fn smallest_n_star(&mut self, cap: usize) -> Result<usize, TerminalError> {
        if self.passes(0)? {
            return Ok(0);
        }
        let (mut failing, mut passing) = (0usize, None);
        let mut t = 1usize;
        while passing.is_none() {
            let probe = t.min(cap);
            if self.passes(probe)? {
                passing = Some(probe);
            } else if probe == cap {
                return Err(TerminalError::NotFinitelyDetermined(cap));
            } else {
                failing = probe;
                t = t.saturating_mul(2);
            }
        }
        let mut passing = passing.unwrap_or(cap);
        while passing - failing > 1 {
            let mid = failing + (passing - failing) / 2;
            if self.passes(mid)? {
                passing = mid;
            } else {
                failing = mid;
            }
        }
        Ok(passing)
    }
}

/// Computes `Z_f^e`.
///
/// The constraints for j ≥ N̂ are those of the autonomous system ξ⁺ = diag(Φ, I) ξ in
/// (z − M_x θ̃, θ̃) with time-invariant bounds, so the maximal output admissible set of that
/// system (with the λ-scaled steady-state rows, which make it finitely determined) is found by
/// Gilbert and Tan's test: N* is the smallest t such that the rows at t + 1 are implied by
/// those at 0..=t (one LP per row). The set is then the j < N̂ rows with the exact tubes plus the
/// rows j = N̂..=N̂ + N* with the bounds, plus the steady-state rows.
pub fn terminal_set(
    inp: &TerminalInput<'_>,
    settings: &TerminalSettings,
) -> Result<TerminalSet, TerminalError> {
    if !(settings.lambda > 0.0 && settings.lambda < 1.0) {
        return Err(TerminalError::Settings {
            key: "controller.terminal.lambda".into(),
            reason: format!(
                "must lie in (0, 1), got {}",
                crate::display::Num(settings.lambda)
            ),
        });
    }
    let (ss_a, ss_b) = steady_state_rows(inp, settings)?;

    // Gilbert–Tan on the time-invariant part, in shifted time j' = j − N̂.
    let started = Instant::now();
    let mut gt = GilbertTan::new(inp, &ss_a, &ss_b)?;
    let n_star = gt.smallest_n_star(settings.max_n_star)?;
    gt.extend(n_star)?;

    // The full set in the original time j = 0..=N̂ + N*.
    let n_hat = settings.terminal_horizon;
    let (a, b) = full_rows(inp, &gt, (ss_a, ss_b), n_hat, n_star);
    let n_star_seconds = started.elapsed().as_secs_f64();
    let started = Instant::now();
    let rows_before = a.nrows();
    // The redundancy removal runs in coordinates divided by the outer box's extent per
    // coordinate (each of order 1 there), so its tolerance (a distance) is relative to the
    // set's size in every coordinate: an absolute 1e-9 dropped rows of a set stated in units
    // of 1e-9. Rows and offsets are mapped back and normalized after.
    let scales = gt.coordinate_scales();
    let poly = HPolytope::new(a, b)?;
    match poly.is_empty() {
        Ok(true) => return Err(TerminalError::Empty),
        Ok(false) => {}
        Err(e) => return Err(TerminalError::Lp(e)),
    }
    let poly = if settings.remove_redundant {
        reduce_scaled(&poly, &scales)?
    } else {
        poly
    };
    Ok(TerminalSet {
        a: poly.a().clone(),
        b: poly.b().clone(),
        n_star,
        n_hat,
        lambda: settings.lambda,
        rows_before_reduction: rows_before,
        n_star_seconds,
        reduction_seconds: started.elapsed().as_secs_f64(),
    })
}

/// The steady-state rows H M_x θ̃ ≤ λ(f − η̄), G M_u θ̃ ≤ λ(g − μ̄) over (x, θ̃), or
/// [`TerminalError::NoSteadyStateMargin`] for a row that the tightening leaves no margin.
fn steady_state_rows(
    inp: &TerminalInput<'_>,
    settings: &TerminalSettings,
) -> Result<(DMatrix<f64>, DVector<f64>), TerminalError> {
    let n = inp.phi.nrows();
    let nt = inp.mx.ncols();
    let cols = n + nt;
    let (r, q) = (inp.h.nrows(), inp.g.nrows());
    let xbar = inp.f - inp.eta_bar;
    let ubar = inp.g_rhs - inp.mu_bar;
    // Steady-state rows: H M_x θ̃ ≤ λ(f − η̄), G M_u θ̃ ≤ λ(g − μ̄), scaled about an interior
    // steady state when the origin is not one (crate::target::scaled_steady_state_rhs).
    let mut ss_a = DMatrix::zeros(r + q, cols);
    ss_a.view_mut((0, n), (r, nt)).copy_from(&(inp.h * inp.mx));
    ss_a.view_mut((r, n), (q, nt)).copy_from(&(inp.g * inp.mu));
    let mut bar = DVector::zeros(r + q);
    bar.rows_mut(0, r).copy_from(&xbar);
    bar.rows_mut(r, q).copy_from(&ubar);
    let theta_rows = ss_a.columns(n, nt).into_owned();
    let Some(ss_b) = crate::target::scaled_steady_state_rhs(&theta_rows, &bar, settings.lambda)?
    else {
        return Err(no_margin(inp, &xbar, &ubar));
    };
    Ok((ss_a, ss_b))
}

/// The error for steady states without an interior point: the first row whose tightened
/// bound leaves the origin no margin.
fn no_margin(inp: &TerminalInput<'_>, xbar: &DVector<f64>, ubar: &DVector<f64>) -> TerminalError {
    let r = inp.h.nrows();
    if let Some(j) = (0..r).find(|&j| !(xbar[j] > 0.0)) {
        return TerminalError::NoSteadyStateMargin {
            key: crate::problem::state_row_label(j, r, inp.region_rows, inp.f[j]),
            bound: inp.f[j],
            tightening: inp.eta_bar[j],
            margin: xbar[j],
        };
    }
    let j = (0..ubar.len()).find(|&j| !(ubar[j] > 0.0)).unwrap_or(0);
    TerminalError::NoSteadyStateMargin {
        key: format!("constraints.input row {j}"),
        bound: inp.g_rhs[j],
        tightening: inp.mu_bar[j],
        margin: ubar[j],
    }
}

/// The full set's rows in the original time j = 0..=N̂ + N*: the steady-state rows `ss`, then
/// the mode-2 rows of each step (the plain tubes before N̂, the Gilbert–Tan bounds after).
fn full_rows(
    inp: &TerminalInput<'_>,
    gt: &GilbertTan<'_>,
    ss: (DMatrix<f64>, DVector<f64>),
    n_hat: usize,
    n_star: usize,
) -> (DMatrix<f64>, DVector<f64>) {
    let n = inp.phi.nrows();
    let cols = n + inp.mx.ncols();
    let mut full = vec![ss];
    let mut phi_j = DMatrix::<f64>::identity(n, n);
    for j in 0..=(n_hat + n_star) {
        let (ex, eu) = if j < n_hat {
            (&inp.eta_mode2[j], &inp.mu_mode2[j])
        } else {
            let (ex, eu) = gt.bound(j - n_hat);
            (ex, eu)
        };
        let rx = inp.f - ex;
        let ru = inp.g_rhs - eu;
        full.push(mode2_rows(inp, &phi_j, &rx, &ru));
        phi_j = &phi_j * inp.phi;
    }
    stack(&full, cols)
}

/// Redundancy removal in coordinates divided by `scales` (the outer box's extent per
/// coordinate), with rows and offsets mapped back and normalized after.
fn reduce_scaled(poly: &HPolytope, scales: &[f64]) -> Result<HPolytope, TerminalError> {
    let scaled = HPolytope::new(
        poly.a() * DMatrix::from_diagonal(&DVector::from_vec(scales.to_vec())),
        poly.b().clone(),
    )?;
    let reduced = scaled.remove_redundant(REDUNDANCY_TOLERANCE)?;
    let back = DMatrix::from_diagonal(&DVector::from_iterator(
        scales.len(),
        scales.iter().map(|s| 1.0 / s),
    ));
    Ok(HPolytope::new(reduced.a() * back, reduced.b().clone())?.with_unit_rows())
}
