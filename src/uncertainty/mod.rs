//! The uncertainty of (1): the deterministic set `D` and the stochastic disturbance `w ∈ W`
//! with its distribution.

use nalgebra::{DMatrix, DVector};
use rand::Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::linalg::{all_finite, is_symmetric, min_symmetric_eigenvalue};
use crate::sets::{BoxSet, HPolytope, SetError, SupportFunction};

mod mixture;
pub use mixture::{ComponentShape, MixtureComponent};
mod moments;

pub use moments::{
    polytope_radius, polytope_vertices, second_moment_margin, truncated_gaussian_box_second_moment,
    uniform_polytope_second_moment, MomentError, MAX_SIMPLICES, MAX_VERTEX_CANDIDATES,
    SECOND_MOMENT_BETA,
};

/// Why an uncertainty description was rejected. `key` names the scenario key.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum UncertaintyError {
    /// A generic invalid value, with the key and the reason.
    #[error("{key}: {reason}")]
    Invalid {
        /// Scenario key.
        key: String,
        /// Why.
        reason: String,
    },
}

fn invalid(key: &str, reason: impl Into<String>) -> UncertaintyError {
    UncertaintyError::Invalid {
        key: key.to_string(),
        reason: reason.into(),
    }
}

/// A bounded convex disturbance set: a box or an H-polytope.
#[derive(Debug, Clone)]
pub enum DisturbanceSet {
    /// `{x : lower ≤ x ≤ upper}`.
    Box(BoxSet),
    /// `{x : H x ≤ h}` (checked bounded and nonempty).
    Polytope(HPolytope),
}

impl DisturbanceSet {
    /// Builds a polytope set after checking that it is nonempty and bounded; `key` names it in
    /// errors.
    pub fn polytope(p: HPolytope, key: &str) -> Result<Self, UncertaintyError> {
        // Unit rows: the same set, and the checks below are then independent of H's scale.
        let p = p.with_unit_rows();
        match p.is_empty() {
            Ok(false) => {}
            Ok(true) => return Err(invalid(key, "the polytope H x <= h is empty")),
            Err(e) => return Err(invalid(key, e.to_string())),
        }
        match p.is_bounded() {
            Ok(true) => {}
            Ok(false) => return Err(invalid(key, "the polytope H x <= h is unbounded")),
            Err(e) => return Err(invalid(key, e.to_string())),
        }
        Ok(Self::Polytope(p))
    }

    /// The smallest box containing the set.
    pub fn bounding_box(&self) -> Result<BoxSet, SetError> {
        match self {
            Self::Box(b) => Ok(b.clone()),
            Self::Polytope(p) => p.bounding_box(),
        }
    }

    /// How far `x` lies outside the set: the largest violation of a bound of the box, or of
    /// a row of the polytope (whose rows have unit norm, so it is a distance to that
    /// half-space); 0 inside. Not finite for a non-finite `x`.
    pub fn excursion(&self, x: &DVector<f64>) -> f64 {
        if !x.iter().all(|v| v.is_finite()) {
            return f64::INFINITY;
        }
        match self {
            Self::Box(b) => x
                .iter()
                .zip(b.lower().iter().zip(b.upper().iter()))
                .map(|(&v, (&lo, &hi))| (lo - v).max(v - hi))
                .fold(0.0, f64::max),
            Self::Polytope(p) => (0..p.n_constraints())
                .map(|j| (p.a().row(j) * x)[(0, 0)] - p.b()[j])
                .fold(0.0, f64::max),
        }
    }

    /// Whether `x` lies in the set (with tolerance `tol`).
    pub fn contains(&self, x: &DVector<f64>, tol: f64) -> bool {
        match self {
            Self::Box(b) => b.contains(x, tol).unwrap_or(false),
            Self::Polytope(p) => p.contains(x, tol).unwrap_or(false),
        }
    }

    /// Whether the set equals its reflection `−S` (so that a symmetric density on it has zero
    /// mean).
    pub fn is_centrally_symmetric(&self, tol: f64) -> Result<bool, SetError> {
        match self {
            Self::Box(b) => Ok(b.is_symmetric_about_origin(tol)),
            Self::Polytope(p) => {
                // S ⊆ −S  iff  σ_S(−a_j) ≤ b_j for every row; for S = −S that is all we need,
                // since the converse inclusion is the same statement reflected.
                for j in 0..p.n_constraints() {
                    let row: DVector<f64> = -p.a().row(j).transpose();
                    if p.support(&row)? > p.b()[j] + tol * (1.0 + p.b()[j].abs()) {
                        return Ok(false);
                    }
                }
                Ok(true)
            }
        }
    }
}

impl SupportFunction for DisturbanceSet {
    fn dim(&self) -> usize {
        match self {
            Self::Box(b) => b.dim(),
            Self::Polytope(p) => p.dim(),
        }
    }
    fn support(&self, direction: &DVector<f64>) -> Result<f64, SetError> {
        match self {
            Self::Box(b) => b.support(direction),
            Self::Polytope(p) => p.support(direction),
        }
    }
}

/// A bound on the plant–model mismatch `d = ΔA x + ΔB u + p` over an operating region, from
/// which `D` is derived by interval arithmetic (Section 5 and the notes: "bound the stated
/// mismatch over a stated operating region of states and inputs, plus the range of p").
///
/// ```
/// use dsmpc::sets::BoxSet;
/// use dsmpc::uncertainty::MismatchBound;
/// use nalgebra::{dmatrix, dvector};
///
/// // The DC-DC converter's D: ΔA = 0.02 I, ΔB = [0.02; 0], p ∈ [0, 0.1]², |x| ≤ 3, |u| ≤ 0.8.
/// let bound = MismatchBound {
///     delta_a: dmatrix![0.02, 0.0; 0.0, 0.02],
///     delta_b: dmatrix![0.02; 0.0],
///     delta_a_radius: dmatrix![0.0, 0.0; 0.0, 0.0],
///     delta_b_radius: dmatrix![0.0; 0.0],
///     persistent: BoxSet::new(dvector![0.0, 0.0], dvector![0.1, 0.1])?,
///     state_region: BoxSet::new(dvector![-3.0, -3.0], dvector![3.0, 3.0])?,
///     input_region: BoxSet::new(dvector![-0.8], dvector![0.8])?,
/// };
/// let d = bound.to_box()?;
/// assert!((d.lower()[0] + 0.076).abs() < 1e-12 && (d.upper()[1] - 0.16).abs() < 1e-12);
/// # Ok::<(), dsmpc::sets::SetError>(())
/// ```
#[derive(Debug, Clone)]
pub struct MismatchBound {
    /// ΔA (n×n): the mismatch on A.
    pub delta_a: DMatrix<f64>,
    /// ΔB (n×m): the mismatch on B.
    pub delta_b: DMatrix<f64>,
    /// Entrywise half-widths (≥ 0, n×n) of intervals around ΔA: each entry may be anywhere in
    /// `ΔA_ij ± radius_ij` (the confidence intervals of `dsmpc identify`; zero for a known ΔA).
    pub delta_a_radius: DMatrix<f64>,
    /// Entrywise half-widths (≥ 0, n×m) of intervals around ΔB.
    pub delta_b_radius: DMatrix<f64>,
    /// The range of the persistent disturbance p (a box in R^n).
    pub persistent: BoxSet,
    /// The operating region of the states (a box in R^n).
    pub state_region: BoxSet,
    /// The operating region of the inputs (a box in R^m).
    pub input_region: BoxSet,
}

impl MismatchBound {
    /// The tightest box containing `{ΔA x + ΔB u + p}` over x, u and p in their boxes and
    /// every entry of ΔA, ΔB in its interval; exact, since each component is a sum of
    /// independent products of scalar intervals (each at an endpoint pair).
    pub fn to_box(&self) -> Result<BoxSet, SetError> {
        let n = self.delta_a.nrows();
        for (what, rad, mat) in [
            ("the radius of ΔA", &self.delta_a_radius, &self.delta_a),
            ("the radius of ΔB", &self.delta_b_radius, &self.delta_b),
        ] {
            if rad.shape() != mat.shape() {
                return Err(SetError::DimensionMismatch {
                    what,
                    expected: mat.len(),
                    found: rad.len(),
                });
            }
            // A negative radius is an empty interval: as meaningless as a NaN.
            if rad.iter().any(|r| !(r.is_finite() && *r >= 0.0)) {
                return Err(SetError::NonFinite { what });
            }
        }
        let mut lo = self.persistent.lower().clone();
        let mut hi = self.persistent.upper().clone();
        for i in 0..n {
            for (mat, rad, region) in [
                (&self.delta_a, &self.delta_a_radius, &self.state_region),
                (&self.delta_b, &self.delta_b_radius, &self.input_region),
            ] {
                for j in 0..mat.ncols() {
                    let (c, r) = (mat[(i, j)], rad[(i, j)]);
                    let (xl, xh) = (region.lower()[j], region.upper()[j]);
                    let corners = [(c - r) * xl, (c - r) * xh, (c + r) * xl, (c + r) * xh];
                    lo[i] += corners.iter().copied().fold(f64::INFINITY, f64::min);
                    hi[i] += corners.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                }
            }
        }
        BoxSet::new(lo, hi)
    }
}

/// The distribution of w.
#[derive(Debug, Clone, PartialEq)]
pub enum StochasticKind {
    /// A zero-mean Gaussian with the given covariance, truncated to W (sampled by rejection).
    TruncatedGaussian {
        /// Covariance of the Gaussian before truncation.
        covariance: DMatrix<f64>,
    },
    /// Uniform on W.
    Uniform,
    /// The empirical distribution of measured samples (resampling, as `dsmpc identify`
    /// writes it): each draw is one of the columns of `samples` (n × S), chosen uniformly.
    /// The samples must lie in W and have mean zero.
    Empirical {
        /// The samples, one per column.
        samples: DMatrix<f64>,
    },
    /// Independent beta coordinates on the box W: `w_i = lower_i + (upper_i − lower_i)·B_i`,
    /// `B_i ~ Beta(a_i, b_i)`; a = b = ½ is the arcsine law. W must be a box, and the mean
    /// zero (on a symmetric box: a = b).
    Beta {
        /// First shape parameter per coordinate.
        a: DVector<f64>,
        /// Second shape parameter per coordinate.
        b: DVector<f64>,
    },
    /// A finite mixture (bimodal noise, say): with probability `weight_c`, a draw from
    /// component c, each on its own box inside W. The weights sum to 1, the mean is zero.
    Mixture {
        /// The components.
        components: Vec<MixtureComponent>,
    },
}

/// Where the tubes' stochastic part η^w, μ^w comes from.
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TighteningSource {
    // Blocks first: `dsmpc identify --tightening` lists its values in this order.
    /// From the empirical distribution's samples taken as a sequence of independent draws of
    /// the true, unknown law (measured residuals, in time order): step i's quantile is an order
    /// statistic of sums over disjoint blocks of i consecutive samples, an upper bound of the
    /// true quantile with confidence 1 − β (`docs/method.md`, "Tightening from data").
    #[cfg_attr(
        feature = "cli",
        value(
            help = "From the residuals, by disjoint blocks (a confidence statement for the true law)"
        )
    )]
    Blocks,
    /// From the stated distribution, by `controller.tightening.method` (the scenario approach
    /// on draws of it, or the Chebyshev bound of its second moment): a promise that holds if
    /// w has exactly this law.
    #[cfg_attr(
        feature = "cli",
        value(help = "From the fitted distribution (an assumption)")
    )]
    #[default]
    Distribution,
}

impl TighteningSource {
    /// The scenario-file name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Distribution => "distribution",
            Self::Blocks => "blocks",
        }
    }
}

/// The most samples an empirical distribution holds.
pub const MAX_EMPIRICAL_SAMPLES: usize = 1_000_000;

/// Rejection sampling gives up on a realization after this many proposals and returns the
/// set's centre (the mean). Construction refuses distributions whose acceptance rate is below
/// [`MIN_ACCEPTANCE`], so reaching the cap has probability below `(1 − 1e-4)^(1e7) ≈ e^-1000`.
pub const MAX_REJECTION_ATTEMPTS: usize = 10_000_000;
/// The smallest acceptance rate of the rejection sampler that construction accepts.
pub const MIN_ACCEPTANCE: f64 = 1e-4;
/// Samples used to estimate E[ww'] when no closed form applies (fixed seed, reproducible).
pub const SECOND_MOMENT_SAMPLES: usize = 200_000;

/// How the E[ww'] of a [`StochasticDisturbance`] was obtained.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SecondMomentAccuracy {
    /// Exact: in closed form (uniform box, empirical distribution), by simplicial
    /// decomposition (uniform polytope) or by quadrature to below 1e-10 relative (truncated
    /// Gaussian on a box with a diagonal covariance, or in one or two dimensions).
    Exact,
    /// A Monte Carlo estimate M̂ from `samples` seeded draws, with E[ww'] ⪯ M̂ + δ I with
    /// probability at least 1 − `beta` ([`second_moment_margin`]).
    Estimated {
        /// The number of draws S.
        samples: usize,
        /// The margin δ.
        delta: f64,
        /// The probability β_M that the margin fails ([`SECOND_MOMENT_BETA`]).
        beta: f64,
        /// The bound R of ‖w‖₂ over W that δ uses (exact for a box and for a polytope whose
        /// vertices could be enumerated, from its bounding box otherwise).
        radius: f64,
    },
}

/// The stochastic disturbance: a zero-mean random vector w with realizations in W.
///
/// ```
/// use dsmpc::sets::BoxSet;
/// use dsmpc::uncertainty::{DisturbanceSet, StochasticDisturbance, StochasticKind};
/// use nalgebra::{dvector, DVector};
/// use rand::SeedableRng;
///
/// let set = DisturbanceSet::Box(BoxSet::new(dvector![-0.1, -0.1], dvector![0.1, 0.1])?);
/// let w = StochasticDisturbance::new(set, StochasticKind::Uniform, "uncertainty.stochastic")?;
/// // E[ww'] of the uniform distribution on [-0.1, 0.1]: 0.01 / 3 on the diagonal.
/// assert!((w.second_moment()[(0, 0)] - 0.01 / 3.0).abs() < 1e-12);
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
/// let mut sample = DVector::zeros(2);
/// w.sample(&mut rng, &mut sample);
/// assert!(sample.amax() <= 0.1);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone)]
pub struct StochasticDisturbance {
    set: DisturbanceSet,
    kind: StochasticKind,
    bbox: BoxSet,
    /// Lower Cholesky factor of the covariance (Gaussian only).
    chol: Option<DMatrix<f64>>,
    /// Gaussian with diagonal covariance on a box: coordinates are independent, so each is
    /// sampled by its own rejection loop (acceptance per coordinate instead of the product).
    independent: bool,
    /// Per coordinate (lower bound, width, 1/(2σ²)) when every coordinate is independent and
    /// narrow enough for [`Self::sample_fast`]'s uniform proposal; computed once.
    narrow: Option<Vec<(f64, f64, f64)>>,
    /// The components of a beta (one, on W's box) or mixture distribution.
    components: Vec<MixtureComponent>,
    second_moment: DMatrix<f64>,
    tightening: TighteningSource,
    /// The second moment itself when exact, M̂ + δ I when estimated.
    second_moment_bound: DMatrix<f64>,
    accuracy: SecondMomentAccuracy,
    /// A bound ε_W on P[w ∉ W] when W comes from data ([`Self::with_outside_probability`]).
    outside_probability: Option<f64>,
}

impl StochasticDisturbance {
    /// Validates and builds the disturbance. `key` is the scenario table, used in errors.
    ///
    /// Requires W to be centrally symmetric (so that both distributions have zero mean, as the
    /// paper assumes), a symmetric positive definite covariance, and an acceptance rate of the
    /// rejection sampler of at least [`MIN_ACCEPTANCE`].
    pub fn new(
        set: DisturbanceSet,
        kind: StochasticKind,
        key: &str,
    ) -> Result<Self, UncertaintyError> {
        let n = set.dim();
        let sym = set
            .is_centrally_symmetric(1e-9)
            .map_err(|e| invalid(key, e.to_string()))?;
        if !sym {
            return Err(invalid(
                key,
                "W must be symmetric about the origin so that w has zero mean (the mean must lie in W and be 0); shift the model instead",
            ));
        }
        let bbox = set
            .bounding_box()
            .map_err(|e| invalid(key, e.to_string()))?;
        let mut chol = None;
        let mut independent = false;
        if let StochasticKind::TruncatedGaussian { covariance } = &kind {
            let ck = format!("{key}.covariance");
            if covariance.nrows() != n || covariance.ncols() != n {
                return Err(invalid(
                    &ck,
                    format!(
                        "expected a {n}x{n} matrix, found {}x{}",
                        covariance.nrows(),
                        covariance.ncols()
                    ),
                ));
            }
            if !all_finite(covariance) {
                return Err(invalid(&ck, "contains a NaN or infinite entry"));
            }
            if !is_symmetric(covariance, 1e-12) {
                return Err(invalid(&ck, "is not symmetric"));
            }
            if min_symmetric_eigenvalue(covariance) <= 0.0 {
                return Err(invalid(&ck, "is not positive definite"));
            }
            let l = covariance
                .clone()
                .cholesky()
                .ok_or_else(|| invalid(&ck, "is not positive definite"))?
                .l();
            independent = matches!(set, DisturbanceSet::Box(_))
                && (0..n).all(|i| (0..n).all(|j| i == j || covariance[(i, j)] == 0.0));
            chol = Some(l);
        }
        if let StochasticKind::Empirical { samples } = &kind {
            check_empirical(&set, samples, &format!("{key}.samples"))?;
        }
        let components = match &kind {
            StochasticKind::Beta { a, b } => {
                if !matches!(set, DisturbanceSet::Box(_)) {
                    return Err(invalid(
                        &format!("{key}.distribution"),
                        "the beta distribution lives on a box: give W as lower/upper",
                    ));
                }
                vec![MixtureComponent {
                    weight: 1.0,
                    support: bbox.clone(),
                    shape: ComponentShape::Beta {
                        a: a.clone(),
                        b: b.clone(),
                    },
                }]
            }
            StochasticKind::Mixture { components } => components.clone(),
            _ => Vec::new(),
        };
        if !components.is_empty() {
            check_components(&set, &components, key)?;
        }
        let narrow = match (&chol, independent) {
            (Some(l), true) => (0..n)
                .map(|i| {
                    let (lo, hi, sd) = (bbox.lower()[i], bbox.upper()[i], l[(i, i)]);
                    (sd > 0.0 && lo.abs().max(hi.abs()) < 1.25 * sd)
                        .then(|| (lo, hi - lo, 0.5 / (sd * sd)))
                })
                .collect::<Option<Vec<_>>>(),
            _ => None,
        };
        let mut me = Self {
            set,
            kind,
            bbox,
            chol,
            independent,
            narrow,
            components,
            second_moment: DMatrix::zeros(n, n),
            tightening: TighteningSource::Distribution,
            second_moment_bound: DMatrix::zeros(n, n),
            accuracy: SecondMomentAccuracy::Exact,
            outside_probability: None,
        };
        // A pilot run measures the acceptance rate, so that sampling never spins for ever.
        let acceptance = me.acceptance_rate(20_000);
        if acceptance < MIN_ACCEPTANCE {
            return Err(invalid(
                key,
                format!(
                    "the rejection sampler accepts only {acceptance:.2e} of its proposals (minimum {MIN_ACCEPTANCE:e}); W is too small for this distribution"
                ),
            ));
        }
        let (m, accuracy) = me.compute_second_moment();
        me.second_moment_bound = match accuracy {
            SecondMomentAccuracy::Exact => m.clone(),
            SecondMomentAccuracy::Estimated { delta, .. } => &m + DMatrix::identity(n, n) * delta,
        };
        me.second_moment = m;
        me.accuracy = accuracy;
        Ok(me)
    }

    /// The disturbance with its tubes computed from `source`. [`TighteningSource::Blocks`]
    /// needs an empirical distribution (the samples are the data), and enough samples for
    /// a block bound of step 1 at the design's ε and β (checked by the design).
    ///
    /// # Errors
    /// `Blocks` with a distribution other than `empirical`, named by `key`.
    pub fn with_tightening(
        mut self,
        source: TighteningSource,
        key: &str,
    ) -> Result<Self, UncertaintyError> {
        if source == TighteningSource::Blocks
            && !matches!(self.kind, StochasticKind::Empirical { .. })
        {
            return Err(invalid(
                &format!("{key}.tightening"),
                "\"blocks\" computes the tubes from measured samples: it needs distribution = \"empirical\" with the samples in time order",
            ));
        }
        self.tightening = source;
        Ok(self)
    }

    /// Where the tubes' stochastic part comes from ([`Self::with_tightening`]).
    pub fn tightening(&self) -> TighteningSource {
        self.tightening
    }

    /// The disturbance with a bound ε_W on P[w ∉ W] (`outside_probability` of
    /// `[uncertainty.stochastic]`): W is then not a sure support but one from data, as the
    /// scenario approach gives it in `dsmpc identify`, and a promise for every w ∈ W holds
    /// over T steps with probability at least 1 − T·ε_W (union bound). `None`: w ∈ W surely.
    /// The caller checks 0 ≤ ε_W < 1 (the scenario parser names the key).
    pub fn with_outside_probability(mut self, bound: Option<f64>) -> Self {
        self.outside_probability = bound;
        self
    }

    /// The bound ε_W on P[w ∉ W], if W is declared to hold only in probability
    /// ([`Self::with_outside_probability`]).
    pub fn outside_probability(&self) -> Option<f64> {
        self.outside_probability
    }

    /// The probability, at least, with which every w_0..w_{T−1} of a run of `steps` steps lies
    /// in W: 1 when W is sure, max(0, 1 − T·ε_W) with a bound ε_W (union bound over the steps).
    pub fn inside_probability(&self, steps: usize) -> f64 {
        match self.outside_probability {
            None => 1.0,
            Some(e) => (1.0 - steps as f64 * e).max(0.0),
        }
    }

    /// The samples in their order, when the tubes come from them
    /// ([`TighteningSource::Blocks`]; n × M, one per column).
    pub fn block_samples(&self) -> Option<&DMatrix<f64>> {
        match (&self.kind, self.tightening) {
            (StochasticKind::Empirical { samples }, TighteningSource::Blocks) => Some(samples),
            _ => None,
        }
    }

    /// Dimension of w.
    pub fn dim(&self) -> usize {
        self.set.dim()
    }

    /// The support set W.
    pub fn set(&self) -> &DisturbanceSet {
        &self.set
    }

    /// The distribution.
    pub fn kind(&self) -> &StochasticKind {
        &self.kind
    }

    /// E[w w'] of the (truncated) distribution: exact or the best estimate
    /// ([`Self::second_moment_accuracy`]), for the Kalman filter and the reports. The
    /// Chebyshev bound (14) uses [`Self::second_moment_bound`].
    pub fn second_moment(&self) -> &DMatrix<f64> {
        &self.second_moment
    }

    /// An upper bound of E[w w'] in the Loewner order: the second moment itself when it is
    /// exact, M̂ + δ I when it is a Monte Carlo estimate (valid with probability at least
    /// 1 − β_M, [`SecondMomentAccuracy::Estimated`]). Since P ↦ Φ P Φ' + M is monotone, the
    /// Chebyshev tubes (14) built on it bound those of the true E[ww'].
    pub fn second_moment_bound(&self) -> &DMatrix<f64> {
        &self.second_moment_bound
    }

    /// Whether [`Self::second_moment`] is exact, and the Monte Carlo margin if not.
    pub fn second_moment_accuracy(&self) -> SecondMomentAccuracy {
        self.accuracy
    }

    fn propose<R: Rng + ?Sized>(&self, rng: &mut R, out: &mut DVector<f64>) {
        match &self.chol {
            Some(l) => {
                let n = out.len();
                for i in 0..n {
                    out[i] = StandardNormal.sample(rng);
                }
                // out ← L z in place: row i needs z_0..z_i, so go from the last row up.
                for i in (0..n).rev() {
                    let mut s = 0.0;
                    for j in 0..=i {
                        s += l[(i, j)] * out[j];
                    }
                    out[i] = s;
                }
            }
            None => {
                for i in 0..out.len() {
                    let (lo, hi) = (self.bbox.lower()[i], self.bbox.upper()[i]);
                    out[i] = lo + (hi - lo) * rng.random::<f64>();
                }
            }
        }
    }

    /// Draws one realization of w into `out` (length [`Self::dim`]). No allocation.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R, out: &mut DVector<f64>) {
        if let StochasticKind::Empirical { samples } = &self.kind {
            out.copy_from(&samples.column(rng.random_range(0..samples.ncols())));
            return;
        }
        if !self.components.is_empty() {
            let c = if self.components.len() == 1 {
                0
            } else {
                mixture::pick_component(&self.components, rng.random::<f64>())
            };
            self.components[c].sample(rng, out, MAX_REJECTION_ATTEMPTS);
            return;
        }
        if self.independent {
            // Diagonal covariance on a box: the truncated density factorizes.
            if let Some(l) = &self.chol {
                for i in 0..out.len() {
                    let (lo, hi) = (self.bbox.lower()[i], self.bbox.upper()[i]);
                    let mut v = 0.0;
                    for _ in 0..MAX_REJECTION_ATTEMPTS {
                        let z: f64 = StandardNormal.sample(rng);
                        let c = l[(i, i)] * z;
                        if c >= lo && c <= hi {
                            v = c;
                            break;
                        }
                    }
                    out[i] = v;
                }
                return;
            }
        }
        if matches!(self.kind, StochasticKind::Uniform)
            && matches!(self.set, DisturbanceSet::Box(_))
        {
            self.propose(rng, out);
            return;
        }
        for _ in 0..MAX_REJECTION_ATTEMPTS {
            self.propose(rng, out);
            if self.set.contains(out, 0.0) {
                return;
            }
        }
        out.fill(0.0);
    }

    /// Draws one realization of w from the same distribution as [`Self::sample`], faster
    /// where the truncation is narrow: for independent coordinates (diagonal covariance on a
    /// box, which is symmetric, so each interval contains 0) with a half-width below 1.25 σ,
    /// z is proposed uniformly on the interval and accepted with probability exp(−z²/2σ²)
    /// (Robert 1995; exact, acceptance ≥ 0.46), with the squeeze 1 − z²/2σ² ≤ exp(−z²/2σ²)
    /// saving most exponentials. Otherwise it is [`Self::sample`]. Its random stream differs
    /// from `sample`'s, so it is used for the design's scenario samples only; the simulator
    /// keeps `sample` and thereby the streams of earlier studies. No allocation.
    pub fn sample_fast<R: Rng + ?Sized>(&self, rng: &mut R, out: &mut DVector<f64>) {
        let Some(narrow) = &self.narrow else {
            self.sample(rng, out);
            return;
        };
        for (o, &(lo, width, inv_two_var)) in out.iter_mut().zip(narrow) {
            let mut v = 0.0;
            for _ in 0..MAX_REJECTION_ATTEMPTS {
                // [lo, hi) instead of [lo, hi]: the endpoint has probability zero.
                let z = lo + width * rng.random::<f64>();
                let a = z * z * inv_two_var;
                let u: f64 = rng.random();
                if u <= 1.0 - a || u <= (-a).exp() {
                    v = z;
                    break;
                }
            }
            *o = v;
        }
    }

    fn acceptance_rate(&self, trials: usize) -> f64 {
        if matches!(self.kind, StochasticKind::Empirical { .. }) {
            // Every sample was checked to lie in W: nothing is rejected.
            return 1.0;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(0x5eed);
        if !self.components.is_empty() {
            return self
                .components
                .iter()
                .map(|c| c.acceptance_rate(&mut rng, trials))
                .fold(1.0, f64::min);
        }
        let n = self.dim();
        let mut x = DVector::zeros(n);
        if self.independent {
            // Per-coordinate acceptance: the worst coordinate decides.
            let mut worst: f64 = 1.0;
            if let Some(l) = &self.chol {
                for i in 0..n {
                    let (lo, hi) = (self.bbox.lower()[i], self.bbox.upper()[i]);
                    let mut acc = 0usize;
                    for _ in 0..trials {
                        let z: f64 = StandardNormal.sample(&mut rng);
                        let c = l[(i, i)] * z;
                        if c >= lo && c <= hi {
                            acc += 1;
                        }
                    }
                    worst = worst.min(acc as f64 / trials as f64);
                }
            }
            return worst;
        }
        let mut acc = 0usize;
        for _ in 0..trials {
            self.propose(&mut rng, &mut x);
            if self.set.contains(&x, 0.0) {
                acc += 1;
            }
        }
        acc as f64 / trials as f64
    }

    /// E[ww'] and how it was obtained: exact where a closed form, a decomposition or a
    /// quadrature applies, a seeded Monte Carlo estimate with its Hoeffding margin otherwise
    /// (also when an exact method declines, e.g. a polytope beyond its vertex cap).
    fn compute_second_moment(&self) -> (DMatrix<f64>, SecondMomentAccuracy) {
        let n = self.dim();
        let exact = |m: DMatrix<f64>| (m, SecondMomentAccuracy::Exact);
        match (&self.kind, &self.set) {
            (StochasticKind::Beta { .. } | StochasticKind::Mixture { .. }, _) => {
                let m = mixture::mixture_second_moment(&self.components, n);
                return exact((&m + m.transpose()) * 0.5);
            }
            (StochasticKind::Empirical { samples }, _) => {
                let m = samples * samples.transpose() / samples.ncols() as f64;
                return exact((&m + m.transpose()) * 0.5);
            }
            (StochasticKind::Uniform, DisturbanceSet::Box(_)) => {
                let mut m = DMatrix::zeros(n, n);
                for i in 0..n {
                    let w = self.bbox.upper()[i] - self.bbox.lower()[i];
                    m[(i, i)] = w * w / 12.0;
                }
                return exact(m);
            }
            (StochasticKind::TruncatedGaussian { covariance }, DisturbanceSet::Box(_))
                if self.independent =>
            {
                // The box is symmetric, so E[w_i w_j] = E[w_i] E[w_j] = 0 off the diagonal.
                let mut m = DMatrix::zeros(n, n);
                for i in 0..n {
                    m[(i, i)] = truncated_normal_second_moment(
                        covariance[(i, i)].sqrt(),
                        self.bbox.lower()[i],
                        self.bbox.upper()[i],
                    );
                }
                // Not finite only if the quadrature failed: then the estimate below.
                if m.iter().all(|v| v.is_finite()) {
                    return exact(m);
                }
            }
            (StochasticKind::TruncatedGaussian { covariance }, DisturbanceSet::Box(b)) => {
                // Correlated: quadrature in one or two dimensions; otherwise (or if it fails)
                // the estimate below.
                if let Ok(m) =
                    truncated_gaussian_box_second_moment(covariance, b.lower(), b.upper())
                {
                    return exact(m);
                }
            }
            (StochasticKind::Uniform, DisturbanceSet::Polytope(p)) => {
                if let Ok(m) = uniform_polytope_second_moment(p) {
                    return exact(m);
                }
            }
            (StochasticKind::TruncatedGaussian { .. }, DisturbanceSet::Polytope(_)) => {}
        }
        let mut rng = ChaCha8Rng::seed_from_u64(0x2d0e);
        let mut x = DVector::zeros(n);
        let mut m = DMatrix::zeros(n, n);
        for _ in 0..SECOND_MOMENT_SAMPLES {
            self.sample(&mut rng, &mut x);
            m.ger(1.0, &x, &x, 1.0);
        }
        m /= SECOND_MOMENT_SAMPLES as f64;
        // Symmetric by construction up to rounding; enforce it exactly.
        let m = (&m + m.transpose()) * 0.5;
        let corner = self
            .bbox
            .lower()
            .iter()
            .zip(self.bbox.upper().iter())
            .map(|(l, u)| l.abs().max(u.abs()).powi(2))
            .sum::<f64>()
            .sqrt();
        // The box's corner is its farthest point; a polytope's is one of its vertices.
        let radius = match &self.set {
            DisturbanceSet::Polytope(p) => polytope_radius(p).map_or(corner, |r| r.min(corner)),
            DisturbanceSet::Box(_) => corner,
        };
        let delta = second_moment_margin(radius, SECOND_MOMENT_SAMPLES, n, SECOND_MOMENT_BETA);
        (
            m,
            SecondMomentAccuracy::Estimated {
                samples: SECOND_MOMENT_SAMPLES,
                delta,
                beta: SECOND_MOMENT_BETA,
                radius,
            },
        )
    }
}

/// The checks of a beta or mixture distribution: each component's parameters, its box inside
/// W, weights summing to 1, and mean zero (to 1e-9 of W's extent).
fn check_components(
    set: &DisturbanceSet,
    components: &[MixtureComponent],
    key: &str,
) -> Result<(), UncertaintyError> {
    let n = set.dim();
    if components.is_empty() || components.len() > MAX_MIXTURE_COMPONENTS {
        return Err(invalid(
            &format!("{key}.components"),
            format!(
                "needs between 1 and {MAX_MIXTURE_COMPONENTS} components, found {}",
                components.len()
            ),
        ));
    }
    let single = components.len() == 1 && components[0].weight == 1.0;
    for (c, comp) in components.iter().enumerate() {
        let ck = if single {
            key.to_string()
        } else {
            format!("{key}.components[{c}]")
        };
        comp.check(n, &ck)
            .map_err(|reason| match reason.split_once(": ") {
                Some((k, r)) => invalid(k, r),
                None => invalid(&ck, reason),
            })?;
        if comp.support.dim() != n {
            return Err(invalid(
                &ck,
                format!(
                    "its box needs {n} entries (one per state), found {}",
                    comp.support.dim()
                ),
            ));
        }
        // A box lies in W iff its support along each of W's rows is within W's bound.
        let inside = match set {
            DisturbanceSet::Box(b) => (0..n).all(|i| {
                comp.support.lower()[i] >= b.lower()[i] && comp.support.upper()[i] <= b.upper()[i]
            }),
            DisturbanceSet::Polytope(p) => (0..p.n_constraints()).all(|j| {
                let row: DVector<f64> = p.a().row(j).transpose();
                comp.support
                    .support(&row)
                    .map(|s| s <= p.b()[j] + 1e-12 * (1.0 + p.b()[j].abs()))
                    .unwrap_or(false)
            }),
        };
        if !inside {
            return Err(invalid(&ck, "its box (lower/upper) must lie inside W"));
        }
    }
    let total: f64 = components.iter().map(|c| c.weight).sum();
    if (total - 1.0).abs() > 1e-9 {
        return Err(invalid(
            &format!("{key}.components"),
            format!("the weights sum to {total}, not 1"),
        ));
    }
    let mean = mixture::mixture_mean(components, n);
    let scale = set
        .bounding_box()
        .map(|b| b.upper().amax().max(b.lower().amax()))
        .unwrap_or(1.0)
        .max(f64::MIN_POSITIVE);
    if mean.amax() > 1e-9 * scale {
        return Err(invalid(
            key,
            format!(
                "the distribution's mean is [{}], not zero; w must have mean zero (make the shape symmetric, e.g. a = b, or move the mean into the model or D)",
                mean.iter().map(|v| format!("{v:.6e}")).collect::<Vec<_>>().join(", ")
            ),
        ));
    }
    Ok(())
}

/// The most components a mixture holds.
pub const MAX_MIXTURE_COMPONENTS: usize = 64;

/// The checks of an empirical distribution's samples: shape, finiteness, inside W, mean 0
/// (to rounding: 1e-9 of the samples' largest magnitude per component).
fn check_empirical(
    set: &DisturbanceSet,
    samples: &DMatrix<f64>,
    key: &str,
) -> Result<(), UncertaintyError> {
    let n = set.dim();
    if samples.nrows() != n {
        return Err(invalid(
            key,
            format!(
                "each sample needs {n} entries (one per state), found {}",
                samples.nrows()
            ),
        ));
    }
    let s = samples.ncols();
    if s == 0 || s > MAX_EMPIRICAL_SAMPLES {
        return Err(invalid(
            key,
            format!("needs between 1 and {MAX_EMPIRICAL_SAMPLES} samples, found {s}"),
        ));
    }
    for j in 0..s {
        let c = samples.column(j).into_owned();
        if !c.iter().all(|v| v.is_finite()) {
            return Err(invalid(
                key,
                format!("sample {} has a NaN or infinite entry", j + 1),
            ));
        }
        let scale = c.amax().max(f64::MIN_POSITIVE);
        if set.excursion(&c) > 1e-9 * scale {
            return Err(invalid(
                key,
                format!(
                    "sample {} lies outside W (by {:.3e})",
                    j + 1,
                    set.excursion(&c)
                ),
            ));
        }
    }
    for i in 0..n {
        let row = samples.row(i);
        let mean = row.sum() / s as f64;
        if mean.abs() > 1e-9 * row.amax() {
            return Err(invalid(
                key,
                format!("the samples' mean of component {} is {mean:e}; w must have mean zero, so subtract it (and move it into the model or D)", i + 1),
            ));
        }
    }
    Ok(())
}

/// E\[x²\] for x ~ N(0, σ²) truncated to \[lo, hi\], by the standardised adaptive
/// Gauss–Kronrod quadrature of [`truncated_gaussian_box_second_moment`] (below 1e-10
/// relative for any ratio of the interval to σ); lo² for the point lo = hi (a noise-free
/// component), NaN when σ is not positive or the interval is empty or has no mass.
///
/// (A fixed Simpson rule on \[lo, hi\] was used before: it lost the Gaussian once the
/// interval spanned more than about 1000 σ, e.g. E\[x²\] = 3.7e-12 instead of 1e-8 for
/// σ = 1e-4 on \[−1, 1\].)
pub fn truncated_normal_second_moment(sigma: f64, lo: f64, hi: f64) -> f64 {
    if !(sigma > 0.0) {
        return f64::NAN;
    }
    if lo == hi && lo.is_finite() {
        return lo * lo;
    }
    truncated_gaussian_box_second_moment(
        &DMatrix::from_element(1, 1, sigma * sigma),
        &DVector::from_element(1, lo),
        &DVector::from_element(1, hi),
    )
    .map_or(f64::NAN, |m| m[(0, 0)])
}

#[cfg(test)]
mod tests;
