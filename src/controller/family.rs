//! Controllers as families of tightenings of one OCP: every controller of the crate is the
//! tracking OCP (17) with the law (18) and the setpoint shift (20); what tells them apart is how
//! the constraints are backed off per prediction step and which options are on. A
//! [`ControllerFamily`] produces that [`Specification`] from the problem and the feedback; the
//! crate turns it into the QP, the terminal set and the online controller
//! ([`TrackingDesign::from_family`], [`super::TrackingMpc`]).
//!
//! The built-in controllers are the closed family [`ControllerKind`] (an enum, it implements
//! the trait); a user adds one by implementing the trait on a type of their own, without
//! editing the crate (see `examples/custom_controller.rs`).

use super::guarantee::Guarantee;
use super::kind::ControllerKind;
use super::spec::TrackingSpec;
use crate::design::{feedback_design, DesignError, FeedbackDesign, Problem};
use crate::tightening::{RpiSet, Tubes};

/// What a [`ControllerFamily`] makes for one problem: the OCP's specification and, for the
/// reports, the sets it was computed from.
#[derive(Debug, Clone)]
pub struct Specification {
    /// The back-offs per prediction step and the options of the OCP (17).
    pub tracking: TrackingSpec,
    /// The probabilistic tubes of Proposition 2 the back-offs came from, if any (reports show
    /// them; the OCP uses only `tracking`).
    pub tubes: Option<Tubes>,
    /// The RPI set E the back-offs came from, if any (robust tube MPC; reports and the phase
    /// plane show it). The OCP uses only `tracking` (E enters it through
    /// [`TrackingSpec::initial_set`]).
    pub rpi: Option<RpiSet>,
    /// What the controller promises about the closed loop ([`Guarantee`]): what `verify`
    /// tests and the reports list. Empty: no promise beyond inputs in U (nominal MPC, and a
    /// user's family until it declares one).
    pub guarantees: Vec<Guarantee>,
}

impl Specification {
    /// A specification without tubes or RPI set to report, and without guarantees.
    pub fn new(tracking: TrackingSpec) -> Self {
        Self {
            tracking,
            tubes: None,
            rpi: None,
            guarantees: Vec::new(),
        }
    }

    /// The same specification, promising `guarantees` ([`Specification::guarantees`]).
    #[must_use]
    pub fn with_guarantees(mut self, guarantees: Vec<Guarantee>) -> Self {
        self.guarantees = guarantees;
        self
    }
}

/// A family of tracking MPCs: given the problem, it chooses the feedback K of the law (18) and
/// the constraint back-offs (η_i, μ_i) of the OCP (17), and whether the disturbance is
/// estimated for the setpoint shift (20). The crate does the rest (terminal set for tracking of
/// Section 4.3, condensed QP, online step); [`TrackingDesign::from_family`](super::TrackingDesign::from_family) designs a family.
///
/// Implementations must be deterministic (a design is reproducible) and must not panic; a
/// specification that does not fit the problem (wrong dimensions, non-finite numbers, a
/// tightening that empties a set) is refused by the design with a [`DesignError`].
///
/// ```
/// use dsmpc::controller::{ControllerFamily, Specification, TrackingDesign, TrackingSpec};
/// use dsmpc::design::{DesignError, FeedbackDesign, Problem};
/// use dsmpc::scenario::Scenario;
/// use nalgebra::DVector;
///
/// /// Every state bound backed off by 10 % of itself at every step, the inputs not at all.
/// struct TenPercent;
/// impl ControllerFamily for TenPercent {
///     fn name(&self) -> &str { "ten_percent" }
///     fn label(&self) -> &str { "10 % back-off" }
///     fn specify(&self, p: &Problem, _: &FeedbackDesign) -> Result<Specification, DesignError> {
///         let steps = p.controller.horizon + p.controller.terminal.terminal_horizon + 1;
///         let (x, u) = (p.constraints.f.abs() * 0.1, DVector::zeros(p.constraints.g.nrows()));
///         Ok(Specification::new(TrackingSpec {
///             state_backoff: vec![x.clone(); steps], input_backoff: vec![u.clone(); steps],
///             state_bar: x, input_bar: u, initial_set: None, first_step: false,
///             estimate_disturbance: true, recursion: None,
///         }))
///     }
/// }
/// let problem = Scenario::default_dcdc()?.problem;
/// let design = TrackingDesign::from_family(&problem, &TenPercent)?;
/// assert_eq!((design.name.as_str(), design.kind), ("ten_percent", None));
/// assert!((design.state_backoff[3][0] - 0.2).abs() < 1e-15); // 10 % of x1 ≤ 2
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub trait ControllerFamily: Send + Sync {
    /// The short name, the controller's key in every output (`summary.json`, CSV columns,
    /// tables, the design JSON): letters, digits and `_` by convention.
    fn name(&self) -> &str;

    /// A readable label (figure legends).
    fn label(&self) -> &str;

    /// The feedback K (u = K x + c of (18)), with Φ = A + BK and the terminal weight P of
    /// Section 4.1. Default: the scenario's gain ([`feedback_design`]: LQR unless
    /// `controller.feedback` names another).
    fn feedback(&self, problem: &Problem) -> Result<FeedbackDesign, DesignError> {
        feedback_design(problem)
    }

    /// The specification of the OCP (17) for `problem` with the feedback `fb` made by
    /// [`Self::feedback`]: back-offs for the prediction steps i = 0..=N + N̂ and their bounds
    /// beyond, and the options.
    fn specify(&self, problem: &Problem, fb: &FeedbackDesign)
        -> Result<Specification, DesignError>;

    /// The built-in controller this family is, so that the reports add what they know about
    /// it (DS-RMPC's tube tables, robust tube MPC's E). `None` — the default, and the right
    /// answer for a user's family — treats the controller by its specification alone.
    fn builtin(&self) -> Option<ControllerKind> {
        None
    }
}
