//! Robust tubes: an outer ε-approximation of the minimal robust positively invariant set of
//! `e⁺ = Φ e + δ`, δ ∈ Δ = D ⊕ W (Raković et al. 2005), with support functions, its
//! H-representation, and the tightenings X ⊖ E, U ⊖ KE of (10).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::display::Num;
use crate::sets::{minkowski_sum, support_of, BoxSet, HPolytope, SetError, SupportFunction};
use crate::uncertainty::DisturbanceSet;

/// Settings of the RPI approximation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RpiSettings {
    /// ε of the approximation, read as [`Self::accuracy`] says: relative (unitless,
    /// E ⊆ (1 + ε) F_∞; scenario key `controller.rpi_relative_epsilon`) or absolute (a length
    /// in the states' units, E ⊆ F_∞ ⊕ B_∞(ε) of Raković et al.; scenario key
    /// `controller.rpi_epsilon`). Default 1e-4.
    pub epsilon: f64,
    /// How ε is measured. Default [`RpiAccuracy::Relative`], the same in any units.
    #[serde(default)]
    pub accuracy: RpiAccuracy,
    /// The largest s searched. Default 10 000.
    pub max_s: usize,
    /// How E enters the OCP of robust tube MPC. Scenario key `controller.rpi_representation`.
    /// Default [`RpiRepresentation::Auto`].
    pub representation: RpiRepresentation,
}

impl Default for RpiSettings {
    fn default() -> Self {
        Self {
            epsilon: 1e-4,
            accuracy: RpiAccuracy::Relative,
            max_s: 10_000,
            representation: RpiRepresentation::Auto,
        }
    }
}

/// How the accuracy ε of the mRPI outer approximation E = (1 − α)⁻¹ F_s is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RpiAccuracy {
    /// α(s) ≤ ε/(1 + ε): then α/(1 − α) ≤ ε and E ⊆ F_∞ ⊕ ε F_s ⊆ (1 + ε) F_∞, whatever the
    /// units of each state (a per-state rescaling leaves s, α and E's shape unchanged).
    #[default]
    Relative,
    /// α(s) ≤ ε/(ε + M(s)) (Raković et al. 2005, Theorem 1): E ⊆ F_∞ ⊕ B_∞(ε), ε a length
    /// in the states' units (one ε for all states, so its meaning changes with their units).
    Absolute,
}

impl RpiAccuracy {
    /// The scenario key that sets ε in this reading.
    pub fn key(self) -> &'static str {
        match self {
            Self::Relative => "controller.rpi_relative_epsilon",
            Self::Absolute => "controller.rpi_epsilon",
        }
    }

    /// The stopping rule on α(s), for messages.
    pub fn rule(self) -> &'static str {
        match self {
            Self::Relative => "α(s) <= ε/(1 + ε)",
            Self::Absolute => "α(s) <= ε/(ε + M(s))",
        }
    }
}

/// The representation of E used by the OCP's constraint x_k − z_0 ∈ E and by the tightening.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RpiRepresentation {
    /// Half-spaces (exact for n ≤ 2; for n ≥ 3 the invariant template, which keeps the QP
    /// small), and the generator form when the template does not become invariant — so a
    /// representation always exists.
    #[default]
    Auto,
    /// An H-representation: exact for n ≤ 2; for n ≥ 3 the smallest invariant polytope with
    /// template normals (±e_i, the constraint rows, Δ̂'s normals and their images), which may
    /// not exist ([`RpiError::NotInvariant`]). The QP gets n variables for z_0 and one row per
    /// half-space.
    Halfspaces,
    /// E = {Σ_{i<s} G_i ξ_i : ξ_i ∈ Ξ} with G_i = (1 − α)⁻¹ Φ^i diag(r) and Ξ = diag(r)⁻¹ Δ̂
    /// (r: the half-widths of Δ̂'s bounding box): exact for every n. The QP gets the s·n
    /// weights ξ instead of z_0 and s·rows(Δ̂) rows.
    Generators,
}

impl RpiRepresentation {
    /// The short name used in scenarios and reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::Halfspaces => "halfspaces",
            Self::Generators => "generators",
        }
    }
}

/// E in generator form: E = {Σ_{i<s} G_i ξ_i : A_Ξ ξ_i ≤ b_Ξ for every i}.
#[derive(Debug, Clone, Serialize)]
pub struct RpiGenerators {
    /// [G_0, …, G_{s−1}] (n × s·n), G_i = (1 − α)⁻¹ Φ^i diag(r).
    pub matrix: DMatrix<f64>,
    /// The rows of Ξ, the same for every block ξ_i.
    pub block_a: DMatrix<f64>,
    /// Their right-hand side.
    pub block_b: DVector<f64>,
    /// r: the scaling of ξ (half-widths of Δ̂'s bounding box, made symmetric about 0).
    pub scale: DVector<f64>,
}

impl RpiGenerators {
    /// Number of weights ξ (s·n).
    pub fn n_weights(&self) -> usize {
        self.matrix.ncols()
    }

    /// Number of rows A_Ξ ξ_i ≤ b_Ξ over all blocks.
    pub fn n_rows(&self) -> usize {
        self.block_a.nrows() * (self.matrix.ncols() / self.block_a.ncols().max(1))
    }
}

/// Why the RPI set could not be computed.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum RpiError {
    /// Δ does not contain the origin in its interior.
    #[error("the RPI construction needs Δ = D ⊕ W to contain the origin in its interior (row {row}: offset {offset:.3e} <= 0)")]
    OriginNotInterior {
        /// Row of Δ's H-representation.
        row: usize,
        /// Its right-hand side.
        offset: f64,
    },
    /// s passed the cap, or would pass it (or the work budget) by the estimate from ρ(Φ).
    #[error("{}: no s <= {cap} (controller.rpi_max_s, and at most {} support evaluations) satisfies \
        {} (at s = {at}: α = {}, M = {}{}); the closed loop is too slow for this ε — raise {} or \
        use a faster \
        feedback", .accuracy.key(), Num(RPI_WORK_BUDGET as f64), .accuracy.rule(), Num(*.alpha), Num(*.m), .estimate.map(|e| format!("; \
        α decays like ρ(Φ)^s, so s ≈ {e} would be needed")).unwrap_or_default(), .accuracy.key())]
    SCap {
        /// How ε was measured (names the key and the rule in the message).
        accuracy: RpiAccuracy,
        /// The cap.
        cap: usize,
        /// The s reached when the search stopped.
        at: usize,
        /// α at that s.
        alpha: f64,
        /// M at that s.
        m: f64,
        /// The s the decay rate ρ(Φ) predicts, when the search stopped early on it.
        estimate: Option<u64>,
    },
    /// ρ(Φ) ≥ 1.
    #[error("Φ is not strictly stable (spectral radius {}); no bounded RPI set exists", Num(*.0))]
    Unstable(f64),
    /// The H-representation could not be made invariant.
    #[error(
        "controller.rpi_representation = \"halfspaces\": the template H-representation of E with \
        {normals} normals did not become invariant in {iterations} iterations; use \"generators\" \
        (or \"auto\"), which is exact for every n"
    )]
    NotInvariant {
        /// Normals in the template.
        normals: usize,
        /// Iterations done.
        iterations: usize,
    },
    /// The half-space form would need more normals than its LPs can afford.
    #[error("controller.rpi_representation = \"halfspaces\": E's H-representation needs {normals} \
        normals (s = {s} summands, a slow error dynamics Φ), more than the {cap} whose invariance \
        LPs stay within seconds; use \"generators\" (or \"auto\"), which is exact for every s, or a \
        faster feedback")]
    TooManyNormals {
        /// Normals the template would have.
        normals: usize,
        /// s.
        s: usize,
        /// The cap ([`MAX_HALFSPACE_NORMALS`]).
        cap: usize,
    },
    /// E, already from its exact support, leaves no room in some constraint: found before its
    /// representation is built (which can take long for a slow Φ).
    #[error("{0}")]
    NoRoom(String),
    /// A set operation failed.
    #[error("RPI set: {0}")]
    Set(#[from] SetError),
    /// Invalid settings.
    #[error("{}: must be positive and finite, got {}", .1.key(), Num(*.0))]
    Epsilon(f64, RpiAccuracy),
}

/// The most support evaluations (each weighted by its cost: 1 for a box, one per row for a
/// polytope's LP) the search for s may spend, so that `rpi_max_s` bounds the wall time too.
pub const RPI_WORK_BUDGET: u64 = 200_000_000;

/// The most normals of E's half-space form: each invariance round solves one LP over all of
/// them per normal (k² work), which at this size takes about a second; beyond it `auto` uses
/// the generator form, and `halfspaces` is refused ([`RpiError::TooManyNormals`]). In 2-D the
/// normals grow with s (a slow Φ = A, ρ = 0.978, once gave thousands and a design that did
/// not end in 400 s).
pub const MAX_HALFSPACE_NORMALS: usize = 1000;

/// E = (1 − α)⁻¹ ⊕_{i<s} Φ^i Δ̂, with Δ̂ ⊇ D ⊕ W an H-polytope.
#[derive(Debug, Clone, Serialize)]
pub struct RpiSet {
    /// s.
    pub s: usize,
    /// α(s) with Φ^s Δ̂ ⊆ α Δ̂.
    pub alpha: f64,
    /// M(s).
    pub m: f64,
    /// The representation used ([`RpiRepresentation::Halfspaces`] or
    /// [`RpiRepresentation::Generators`], never `Auto`).
    pub representation: RpiRepresentation,
    /// H-representation {e : H e ≤ h} of E (or of an invariant outer approximation of it
    /// when n > 2; see `exact_h`). Empty (0 rows) in the generator form.
    pub h_mat: DMatrix<f64>,
    /// Right-hand side.
    pub h_vec: DVector<f64>,
    /// True when the H-representation equals E (n ≤ 2), false when it is the smallest
    /// invariant polytope with the template normals containing E, or when E is in generator
    /// form (then `generators` is exact).
    pub exact_h: bool,
    /// E in generator form (for [`RpiRepresentation::Generators`]).
    pub generators: Option<RpiGenerators>,
    /// Why the generator form is used (the setting, or the template's failure under `auto`).
    pub generator_reason: Option<String>,
    /// The bounding box of E.
    #[serde(skip)]
    pub bounding_box: BoxSet,
    #[serde(skip)]
    phi: DMatrix<f64>,
    #[serde(skip)]
    delta: DisturbanceSet,
}

impl RpiSet {
    /// σ_E(d) = (1 − α)⁻¹ Σ_{i<s} σ_Δ̂(Φ'^i d), exactly.
    pub fn support_exact(&self, d: &DVector<f64>) -> Result<f64, SetError> {
        let mut dir = d.clone();
        let mut sum = 0.0;
        let pt = self.phi.transpose();
        for _ in 0..self.s {
            sum += self.delta.support(&dir)?;
            dir = &pt * dir;
        }
        Ok(sum / (1.0 - self.alpha))
    }

    /// The set Δ̂ used.
    pub fn delta(&self) -> &DisturbanceSet {
        &self.delta
    }

    /// The H-representation as a polytope (empty in the generator form: use
    /// [`SupportFunction::support`] of the set itself).
    pub fn polytope(&self) -> Result<HPolytope, SetError> {
        HPolytope::new(self.h_mat.clone(), self.h_vec.clone())
    }
}

/// The support of the representation the OCP uses: of the H-representation (an LP), or of the
/// generator form (exactly, [`RpiSet::support_exact`]).
impl SupportFunction for RpiSet {
    fn dim(&self) -> usize {
        self.phi.nrows()
    }

    fn support(&self, direction: &DVector<f64>) -> Result<f64, SetError> {
        match self.representation {
            RpiRepresentation::Generators => self.support_exact(direction),
            _ => self.polytope()?.support(direction),
        }
    }
}

fn as_polytope(s: &DisturbanceSet) -> HPolytope {
    match s {
        DisturbanceSet::Box(b) => b.to_polytope(),
        DisturbanceSet::Polytope(p) => p.clone(),
    }
}

/// Δ̂ = D ⊕ W: exact for two boxes (a box) and in 2-D, an outer approximation with exact
/// support along the facet normals of both otherwise.
pub fn disturbance_sum(d: &DisturbanceSet, w: &DisturbanceSet) -> Result<DisturbanceSet, SetError> {
    match (d, w) {
        (DisturbanceSet::Box(a), DisturbanceSet::Box(b)) => {
            Ok(DisturbanceSet::Box(a.minkowski_sum(b)?))
        }
        _ => Ok(DisturbanceSet::Polytope(minkowski_sum(
            &as_polytope(d),
            &as_polytope(w),
        )?)),
    }
}

/// The generator form of E = (1 − α)⁻¹ ⊕_{i<s} Φ^i Δ̂ with Δ̂ = {δ : H δ ≤ h}: δ_i = diag(r) ξ_i,
/// r_j = max(−lo_j, hi_j) over Δ̂'s bounding box, so that ξ is of order one in every
/// coordinate whatever the units, and Ξ's rows are normalized.
fn generators(
    phi: &DMatrix<f64>,
    delta_h: &HPolytope,
    s: usize,
    alpha: f64,
) -> Result<RpiGenerators, RpiError> {
    let n = phi.nrows();
    let bb = delta_h.bounding_box()?;
    let scale = DVector::from_fn(n, |j, _| (-bb.lower()[j]).max(bb.upper()[j]));
    let mut block_a = delta_h.a() * DMatrix::from_diagonal(&scale);
    let mut block_b = delta_h.b().clone();
    for i in 0..block_a.nrows() {
        let nr = block_a.row(i).norm();
        if nr > 0.0 {
            block_a.row_mut(i).scale_mut(1.0 / nr);
            block_b[i] /= nr;
        }
    }
    let mut matrix = DMatrix::zeros(n, s * n);
    let mut gi = DMatrix::from_diagonal(&scale) / (1.0 - alpha);
    for i in 0..s {
        matrix.columns_mut(i * n, n).copy_from(&gi);
        gi = phi * gi;
    }
    Ok(RpiGenerators {
        matrix,
        block_a,
        block_b,
        scale,
    })
}

/// `v` rotated by +90°: in 2-D, the normal of an edge along `v` (and back).
fn rot90(v: &DVector<f64>) -> DVector<f64> {
    DVector::from_vec(vec![-v[1], v[0]])
}

/// Computes the outer ε-approximation of the mRPI set (Raković et al. 2005, Theorem 1 and
/// Algorithm 1): the smallest s ≥ 1 with α(s) ≤ ε/(ε + M(s)) ([`RpiAccuracy::Absolute`]) or
/// α(s) ≤ ε/(1 + ε) ([`RpiAccuracy::Relative`]), where
/// α(s) = max_i σ_Δ̂(Φ'^s f_i)/g_i over the rows f_i'δ ≤ g_i of Δ̂ and
/// M(s) = max_j Σ_{i<s} max(σ_Δ̂(Φ'^i e_j), σ_Δ̂(−Φ'^i e_j)); then
/// E = (1 − α)⁻¹ ⊕_{i<s} Φ^i Δ̂ satisfies Φ E ⊕ Δ̂ ⊆ E and F_∞ ⊆ E ⊆ F_∞ ⊕ B_∞(ε), or
/// E ⊆ F_∞ ⊕ ε F_s ⊆ (1 + ε) F_∞ (since E = F_s ⊕ α/(1 − α) F_s).
///
/// The H-representation uses support functions only: in 2-D the facet normals of the
/// Minkowski sum are those of the summands Φ^i Δ̂ (perpendicular to Φ^i times the edges of Δ̂),
/// so it is exact; for n > 2 a template (±e_i, the rows of `extra_normals`, the facet normals of
/// Δ̂ and their images under Φ'^k, k ≤ n) is used and its offsets are raised until the polytope
/// is invariant (checked by LPs).
pub fn mrpi_outer(
    phi: &DMatrix<f64>,
    delta_set: &DisturbanceSet,
    extra_normals: &DMatrix<f64>,
    settings: &RpiSettings,
) -> Result<RpiSet, RpiError> {
    mrpi_outer_checked(phi, delta_set, extra_normals, settings, &|_| Ok(()))
}

/// [`mrpi_outer`], calling `check` with E once s and α are known and only its exact support
/// ([`RpiSet::support_exact`]) is available, before the representation is built: a design
/// whose E cannot fit is refused in milliseconds, not after the half-space LPs.
pub fn mrpi_outer_checked(
    phi: &DMatrix<f64>,
    delta_set: &DisturbanceSet,
    extra_normals: &DMatrix<f64>,
    settings: &RpiSettings,
    check: &dyn Fn(&RpiSet) -> Result<(), RpiError>,
) -> Result<RpiSet, RpiError> {
    if !(settings.epsilon > 0.0 && settings.epsilon.is_finite()) {
        return Err(RpiError::Epsilon(settings.epsilon, settings.accuracy));
    }
    let rho = crate::linalg::spectral_radius(phi);
    if !(rho < 1.0) {
        return Err(RpiError::Unstable(rho));
    }
    let n = phi.nrows();
    // Tolerances of set operations are distances: relative to the set's own size, so that the
    // same set stated in other units gives the same rows.
    let delta_p = as_polytope(delta_set);
    let delta_size = delta_p.with_unit_rows().b().amax().max(f64::MIN_POSITIVE);
    let delta_h = delta_p.remove_redundant(1e-12 * delta_size)?;
    let delta = delta_set;
    for (i, g) in delta_h.b().iter().enumerate() {
        if *g <= 0.0 {
            return Err(RpiError::OriginNotInterior { row: i, offset: *g });
        }
    }
    let rows = delta_h.a().clone();
    let (s, alpha, m) = search_s(phi, delta_set, &delta_h, settings, rho)?;
    let set = RpiSet {
        s,
        alpha,
        m,
        representation: RpiRepresentation::Halfspaces,
        h_mat: DMatrix::zeros(0, n),
        h_vec: DVector::zeros(0),
        exact_h: n <= 2,
        generators: None,
        generator_reason: None,
        bounding_box: BoxSet::new(DVector::zeros(n), DVector::zeros(n))?,
        phi: phi.clone(),
        delta: delta.clone(),
    };
    check(&set)?;
    represent(set, phi, &delta_h, &rows, extra_normals, settings, rho)
}

/// The search for the smallest s with α(s) below the accuracy's target (see [`mrpi_outer`]):
/// s, α(s) and M(s), or [`RpiError::SCap`] when the cap or the work budget stops it.
fn search_s(
    phi: &DMatrix<f64>,
    delta: &DisturbanceSet,
    delta_h: &HPolytope,
    settings: &RpiSettings,
    rho: f64,
) -> Result<(usize, f64, f64), RpiError> {
    let n = phi.nrows();
    let pt = phi.transpose();
    // Directions Φ'^i f_j and Φ'^i (±e_j), advanced together.
    let mut f_dirs: Vec<DVector<f64>> = (0..delta_h.a().nrows())
        .map(|i| delta_h.a().row(i).transpose())
        .collect();
    let mut e_dirs: Vec<DVector<f64>> = (0..n)
        .map(|j| {
            let mut e = DVector::zeros(n);
            e[j] = 1.0;
            e
        })
        .collect();
    let mut m_sums = vec![0.0; n];
    let mut s = 0usize;
    // The cost of one step of the search: 2n + rows supports of Δ̂, each O(1) per row for a
    // box and an LP over Δ̂'s rows for a polytope.
    let support_cost = match delta {
        DisturbanceSet::Box(_) => n as u64,
        DisturbanceSet::Polytope(p) => (p.a().nrows() * n) as u64,
    };
    let work_per_s = ((2 * n + delta_h.a().nrows()) as u64 * support_cost).max(1);
    loop {
        // Add the i = s term of M, then advance to Φ'^{s+1}.
        for (j, e) in e_dirs.iter_mut().enumerate() {
            let up = delta.support(e)?;
            let dn = delta.support(&(-&*e))?;
            m_sums[j] += up.max(dn);
            *e = &pt * &*e;
        }
        for f in f_dirs.iter_mut() {
            *f = &pt * &*f;
        }
        s += 1;
        let mut alpha = 0.0f64;
        for (i, f) in f_dirs.iter().enumerate() {
            alpha = alpha.max(delta.support(f)? / delta_h.b()[i]);
        }
        let m = m_sums.iter().copied().fold(0.0, f64::max);
        let eps = settings.epsilon;
        let target = match settings.accuracy {
            RpiAccuracy::Relative => eps / (1.0 + eps),
            RpiAccuracy::Absolute => eps / (eps + m),
        };
        if alpha <= target {
            return Ok((s, alpha, m));
        }
        let stop = |estimate| RpiError::SCap {
            accuracy: settings.accuracy,
            cap: settings.max_s,
            at: s,
            alpha,
            m,
            estimate,
        };
        if s >= settings.max_s || (s as u64).saturating_mul(work_per_s) > RPI_WORK_BUDGET {
            return Err(stop(None));
        }
        // Asymptotically α(s) shrinks by ρ(Φ) per step: once that rate predicts an s more than
        // twice beyond the cap (or the budget), the search is refused now, with the estimate,
        // instead of running to the cap (a slow loop at rpi_max_s = 1e6 took minutes).
        if s >= 32 && alpha > 0.0 && rho > 0.0 {
            let more = ((target / alpha).ln() / rho.ln()).ceil();
            let estimate = s as f64 + more;
            let limit = (settings.max_s as f64).min((RPI_WORK_BUDGET / work_per_s) as f64);
            if estimate.is_finite() && estimate > 2.0 * limit {
                return Err(stop(Some(estimate.min(u64::MAX as f64) as u64)));
            }
        }
    }
}

/// Gives E its representation as `settings` asks: the half-space form, or the generators
/// (when asked for, or under [`RpiRepresentation::Auto`] when the half-space form fails).
fn represent(
    mut set: RpiSet,
    phi: &DMatrix<f64>,
    delta_h: &HPolytope,
    rows: &DMatrix<f64>,
    extra_normals: &DMatrix<f64>,
    settings: &RpiSettings,
    rho: f64,
) -> Result<RpiSet, RpiError> {
    let s = set.s;
    match settings.representation {
        RpiRepresentation::Generators => {
            set.generator_reason = Some("controller.rpi_representation = \"generators\"".into());
        }
        RpiRepresentation::Halfspaces => {
            halfspace_form(&mut set, rows, extra_normals, rho)?;
            return Ok(set);
        }
        RpiRepresentation::Auto => match halfspace_form(&mut set, rows, extra_normals, rho) {
            Ok(()) => return Ok(set),
            Err(RpiError::NotInvariant { normals, .. }) => {
                set.generator_reason = Some(format!(
                    "the half-space template with {normals} normals did not become invariant"
                ));
            }
            Err(RpiError::TooManyNormals { normals, cap, .. }) => {
                set.generator_reason = Some(format!(
                    "the half-space form would need {normals} normals (s = {s}), more than {cap}"
                ));
            }
            Err(e) => return Err(e),
        },
    }
    generator_form(set, phi, delta_h)
}

/// Switches E to its generators, with the bounding box from its exact support.
fn generator_form(
    mut set: RpiSet,
    phi: &DMatrix<f64>,
    delta_h: &HPolytope,
) -> Result<RpiSet, RpiError> {
    let (n, s, alpha) = (phi.nrows(), set.s, set.alpha);
    set.representation = RpiRepresentation::Generators;
    set.exact_h = false;
    set.h_mat = DMatrix::zeros(0, n);
    set.h_vec = DVector::zeros(0);
    set.generators = Some(generators(phi, delta_h, s, alpha)?);
    let mut lo = DVector::zeros(n);
    let mut hi = DVector::zeros(n);
    for j in 0..n {
        let mut e = DVector::zeros(n);
        e[j] = 1.0;
        hi[j] = set.support_exact(&e)?;
        e[j] = -1.0;
        lo[j] = -set.support_exact(&e)?;
    }
    set.bounding_box = BoxSet::new(lo, hi)?;
    Ok(set)
}

/// Writes the H-representation of E into `set`: exact in 2-D, the invariant template for
/// n ≥ 3 (or [`RpiError::NotInvariant`]).
fn halfspace_form(
    set: &mut RpiSet,
    rows: &DMatrix<f64>,
    extra_normals: &DMatrix<f64>,
    rho: f64,
) -> Result<(), RpiError> {
    let phi = set.phi.clone();
    let phi = &phi;
    let delta = set.delta.clone();
    let delta = &delta;
    let pt = phi.transpose();
    let (n, s) = (phi.nrows(), set.s);
    let t = state_extents(set)?;
    let normals = template_normals(phi, &t, rows, extra_normals, s);
    let k = normals.len();
    if k > MAX_HALFSPACE_NORMALS {
        return Err(RpiError::TooManyNormals {
            normals: k,
            s,
            cap: MAX_HALFSPACE_NORMALS,
        });
    }
    let mut a = DMatrix::zeros(k, n);
    let mut b = DVector::zeros(k);
    for (i, nv) in normals.iter().enumerate() {
        a.set_row(i, &nv.transpose());
        b[i] = set.support_exact(nv)?;
    }
    let rounds = if n <= 2 { 3 } else { 30 };
    let scale = b.amax().max(1e-300);
    let template = Template {
        normals: &normals,
        a: &a,
        t: &t,
        pt: &pt,
        delta,
    };
    let (mut invariant, mut max_raise) = template.raise_offsets(&mut b, rounds, rho)?;
    if !invariant && template.scale_offsets(&mut b)? {
        max_raise = f64::INFINITY;
        invariant = true;
    }
    if max_raise > 1e-6 * scale {
        set.exact_h = false;
    }
    if !invariant {
        return Err(RpiError::NotInvariant {
            normals: k,
            iterations: rounds,
        });
    }
    // The redundancy removal runs in the coordinates x̃ = T⁻¹x (each state of order 1), so
    // that its tolerance, a distance, is relative to every state's extent; rows mapped back.
    let scaled = HPolytope::new(DMatrix::from_fn(a.nrows(), n, |i, j| a[(i, j)] * t[j]), b)?;
    let size = scaled.with_unit_rows().b().amax().max(f64::MIN_POSITIVE);
    let reduced = scaled.remove_redundant(1e-10 * size)?;
    let back = DMatrix::from_fn(reduced.a().nrows(), n, |i, j| reduced.a()[(i, j)] / t[j]);
    let poly = HPolytope::new(back, reduced.b().clone())?.with_unit_rows();
    set.bounding_box = poly.bounding_box()?;
    set.h_mat = poly.a().clone();
    set.h_vec = poly.b().clone();
    Ok(())
}

/// E's extent per state, max(σ_E(e_j), σ_E(−e_j)) in modulus (1 where it is 0 or not finite):
/// the diagonal of T in the coordinates x̃ = T⁻¹x the normals are generated in.
///
/// Every state is of order 1 in x̃: the normals' de-duplication (a cosine test) and unit
/// length then mean the same in any units. In the states' own units, with x1 in thousandths
/// and x2 in thousands, normals that differ only in x1 looked equal, facets were lost and the
/// outer template gave robust tube MPC a 4× input back-off. A normal ñ of x̃ is the normal
/// T⁻¹ñ of x.
fn state_extents(set: &RpiSet) -> Result<Vec<f64>, RpiError> {
    let n = set.phi.nrows();
    let mut t = vec![1.0f64; n];
    for (j, tj) in t.iter_mut().enumerate() {
        let mut e = DVector::zeros(n);
        e[j] = 1.0;
        let up = set.support_exact(&e)?;
        let dn = set.support_exact(&(-e))?;
        let r = up.abs().max(dn.abs());
        if r.is_finite() && r > 0.0 {
            *tj = r;
        }
    }
    Ok(t)
}

/// Adds the unit normal of `v` with both signs to `normals`, unless it is (near-)zero or
/// (near-)duplicates one already there: for large i the edges Φ^i t align with the dominant
/// eigenvector and would repeat the same normal many times.
fn push_normal(v: DVector<f64>, normals: &mut Vec<DVector<f64>>) {
    let nv = v.norm();
    if nv <= 1e-300 {
        return;
    }
    let u = &v / nv;
    for sgn in [1.0, -1.0] {
        let c = &u * sgn;
        if !normals.iter().any(|m| m.dot(&c) > 1.0 - 1e-12) {
            normals.push(c);
        }
    }
}

/// The template's normals, generated in the coordinates x̃ = T⁻¹x with T = diag(`t`)
/// ([`state_extents`]) and returned in the states' units with unit length there: ±e_j, the
/// rows of `extra_normals`, and in 2-D the normals of the edges Φ^i (edge of Δ̂), i < s, for
/// n > 2 the normals of Δ̂ and their images under Φ'^k, k ≤ n.
fn template_normals(
    phi: &DMatrix<f64>,
    t: &[f64],
    rows: &DMatrix<f64>,
    extra_normals: &DMatrix<f64>,
    s: usize,
) -> Vec<DVector<f64>> {
    let n = phi.nrows();
    let t_inv = DVector::from_iterator(n, t.iter().map(|v| 1.0 / v));
    // Φ̃ = T⁻¹ Φ T, rows (covectors) r̃ = T r.
    let phi_s = DMatrix::from_fn(n, n, |i, j| phi[(i, j)] * t[j] / t[i]);
    let pt_s = phi_s.transpose();
    let scale_cols = |m: &DMatrix<f64>| DMatrix::from_fn(m.nrows(), n, |i, j| m[(i, j)] * t[j]);
    let rows_s = scale_cols(rows);
    let extra_s = scale_cols(extra_normals);
    let mut normals: Vec<DVector<f64>> = Vec::new();
    for j in 0..n {
        let mut e = DVector::zeros(n);
        e[j] = 1.0;
        push_normal(e, &mut normals);
    }
    for r in 0..extra_s.nrows() {
        push_normal(extra_s.row(r).transpose(), &mut normals);
    }
    if n == 1 {
        // ±e_1 already describes an interval exactly.
    } else if n == 2 {
        for r in 0..rows_s.nrows() {
            let mut edge = rot90(&rows_s.row(r).transpose());
            for _ in 0..s {
                push_normal(rot90(&edge), &mut normals);
                edge = &phi_s * edge;
                if normals.len() > MAX_HALFSPACE_NORMALS {
                    break;
                }
            }
        }
    } else {
        for r in 0..rows_s.nrows() {
            let mut d = rows_s.row(r).transpose();
            for _ in 0..=n {
                push_normal(d.clone(), &mut normals);
                d = &pt_s * d;
            }
        }
    }
    // Back to the states' units, unit length there.
    normals
        .into_iter()
        .map(|v| {
            let w = v.component_mul(&t_inv);
            let nw = w.norm();
            w / nw
        })
        .collect()
}

/// The template polytope `{x : a x <= b}` of [`halfspace_form`] whose offsets b are made
/// invariant: raised to σ_Ê(Φ'n) + σ_Δ̂(n) for a few rounds (in 2-D the offsets are E's exact
/// supports, so this only absorbs LP round-off); if that has not converged, scaled: with
/// λ = max σ_Ê(Φ'n_i)/c_i < 1 (Ê is λ-contractive) and μ = max σ_Δ̂(n_i)/c_i, the set γÊ with
/// γ = max(1, μ/(1 − λ)) is invariant, since Φ γÊ ⊕ Δ̂ ⊆ (γλ + μ) Ê ⊆ γÊ.
struct Template<'a> {
    /// The unit normals n_i (the rows of `a`).
    normals: &'a [DVector<f64>],
    /// The normals as a matrix.
    a: &'a DMatrix<f64>,
    /// E's extent per state ([`state_extents`]).
    t: &'a [f64],
    /// Φ'.
    pt: &'a DMatrix<f64>,
    /// Δ̂.
    delta: &'a DisturbanceSet,
}

impl Template<'_> {
    /// Up to `rounds` rounds of raises; whether the offsets became invariant, and the largest
    /// raise.
    fn raise_offsets(
        &self,
        b: &mut DVector<f64>,
        rounds: usize,
        rho: f64,
    ) -> Result<(bool, f64), RpiError> {
        let n = self.a.ncols();
        let k = self.normals.len();
        // For n > 2 the raises shrink roughly like ρ(Φ)^round; extrapolating them by the
        // geometric series ρ/(1 − ρ) reaches an invariant (slightly larger) set in a few
        // rounds instead of hundreds for slow loops.
        let extrapolate = if n <= 2 { 0.0 } else { rho / (1.0 - rho) };
        // In 2-D, raises of ~1e-8 along some normals come from LP accuracy; they count as
        // exact.
        let mut max_raise = 0.0f64;
        for _ in 0..rounds {
            // The k LPs of a round share their rows: each starts from the previous vertex.
            let mut lp = HPolytope::new(self.a.clone(), b.clone())?.prepared()?;
            let mut changed = false;
            for i in 0..k {
                let nv = &self.normals[i];
                let need = support_of(&mut lp, &(self.pt * nv))? + self.delta.support(nv)?;
                // Relative to the normal's own scale Σ_j |n_j| t_j (E's extent along it, per
                // state): an absolute part (1e-9 · (1 + |b_i|)) let a set stated in units of
                // 1e-9 grow by its whole size unnoticed, and one global size (the largest
                // offset) was hundreds of times a small-unit state's extent in a per-state mix.
                let own: f64 = nv.iter().zip(self.t).map(|(n, tj)| n.abs() * tj).sum();
                if need > b[i] + 1e-9 * (own + b[i].abs()) {
                    max_raise = max_raise.max(need - b[i]);
                    b[i] = need + (need - b[i]) * extrapolate;
                    changed = true;
                }
            }
            if !changed {
                return Ok((true, max_raise));
            }
        }
        Ok((false, max_raise))
    }

    /// Scales the offsets by γ (1 + 1e-9) when Ê is λ-contractive; whether it was.
    fn scale_offsets(&self, b: &mut DVector<f64>) -> Result<bool, RpiError> {
        let mut lp = HPolytope::new(self.a.clone(), b.clone())?.prepared()?;
        let (mut lam, mut mu) = (0.0f64, 0.0f64);
        for i in 0..self.normals.len() {
            let nv = &self.normals[i];
            lam = lam.max(support_of(&mut lp, &(self.pt * nv))? / b[i]);
            mu = mu.max(self.delta.support(nv)? / b[i]);
        }
        if lam < 1.0 {
            let gamma = (mu / (1.0 - lam)).max(1.0);
            *b *= gamma * (1.0 + 1e-9);
            return Ok(true);
        }
        Ok(false)
    }
}

#[cfg(test)]
#[path = "robust_tests.rs"]
mod tests;
