//! The setpoints a design can reach after its tightening.

use nalgebra::DVector;
use serde::Serialize;

use crate::design::{DesignError, Problem};
use crate::target::TargetCalculator;

/// The setpoints a design can reach after its tightening ([`TrackingDesign::admissible_setpoints`](super::TrackingDesign::admissible_setpoints)):
/// per output, the range of the admissible artificial steady states' outputs.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct AdmissibleSetpoints {
    /// Per output, the smallest admissible steady-state output (−∞ when unbounded below).
    pub lower: Vec<f64>,
    /// Per output, the largest (+∞ when unbounded above).
    pub upper: Vec<f64>,
}

impl AdmissibleSetpoints {
    /// Whether `s` lies in the per-output ranges (a box around the admissible set: exact for
    /// one output; for several, a setpoint outside is certainly not admissible, one inside
    /// may still not be).
    pub fn contains(&self, s: &[f64]) -> bool {
        s.len() == self.lower.len()
            && s.iter()
                .zip(self.lower.iter().zip(&self.upper))
                .all(|(v, (lo, hi))| {
                    // Relative to the finite ends only: an infinite end must not make the
                    // tolerance of the other one infinite.
                    let size = [*lo, *hi]
                        .iter()
                        .filter(|e| e.is_finite())
                        .fold(0.0f64, |m, e| m.max(e.abs()));
                    let tol = 1e-9 * (size + v.abs());
                    v.is_finite() && *v >= lo - tol && *v <= hi + tol
                })
    }
}

/// The per-output range of N_θ θ over H M_x θ ≤ λ(f − η̄), G M_u θ ≤ λ(g − μ̄), scaled about
/// an interior steady state when the origin is not one ([`crate::target::scaled_steady_state_rhs`]).
pub(super) fn admissible_setpoints(
    problem: &Problem,
    target: &TargetCalculator,
    state_bar: &DVector<f64>,
    input_bar: &DVector<f64>,
) -> Result<AdmissibleSetpoints, DesignError> {
    let c = &problem.constraints;
    let lambda = problem.controller.terminal.lambda;
    let (a, bar) =
        target.steady_state_rows(&c.h, &(&c.f - state_bar), &c.g, &(&c.g_rhs - input_bar));
    let set_error = |e| DesignError::Set {
        context: "the admissible setpoints after tightening".into(),
        cause: e,
    };
    // The same scaled set as the terminal set's steady-state rows.
    let ranges =
        match crate::target::scaled_steady_state_rhs(&a, &bar, lambda).map_err(set_error)? {
            Some(b) => target.output_ranges(&a, &b).map_err(set_error)?,
            None => None,
        };
    // No steady state inside the tightened constraints: no setpoint is reachable. Said as an
    // error, not as NaN ranges (which JSON and Python would read as unbounded).
    let (lower, upper) = ranges.ok_or_else(|| DesignError::TighteningEmpties {
        set: "the set of admissible steady states (the terminal set for tracking's θ)".into(),
        detail: "no steady state (x̄, ū) of the model lies inside the tightened constraints, so no setpoint can be tracked".into(),
    })?;
    Ok(AdmissibleSetpoints { lower, upper })
}

#[cfg(test)]
mod admissible_tests {
    use super::AdmissibleSetpoints;

    /// One end unbounded: the other still decides (an infinite end once made the tolerance of
    /// both infinite); a NaN setpoint is never admissible.
    #[test]
    fn an_unbounded_end_leaves_the_other_in_force() {
        let a = AdmissibleSetpoints {
            lower: vec![f64::NEG_INFINITY],
            upper: vec![1.5],
        };
        assert!(a.contains(&[-1e300]));
        assert!(a.contains(&[1.5]));
        assert!(!a.contains(&[1.6]));
        assert!(!a.contains(&[f64::NAN]));
        assert!(!a.contains(&[1.0, 2.0]));
    }
}
