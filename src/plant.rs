//! The true plant, seen only by the simulator: `x⁺ = A_p x + B_p u + p_k + w_k`, with its own
//! matrices, a schedule of persistent disturbances p_k and its own process noise w_k.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::uncertainty::StochasticDisturbance;

/// A piecewise-constant schedule entry: `value` from step `from_step` on (until the next one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleEntry {
    /// First step at which the value applies.
    pub from_step: usize,
    /// The value.
    pub value: Vec<f64>,
}

/// The value of a schedule at step k (the last entry with `from_step ≤ k`), or `None` before
/// the first entry.
pub fn schedule_value(schedule: &[ScheduleEntry], k: usize) -> Option<&[f64]> {
    schedule
        .iter()
        .filter(|e| e.from_step <= k)
        .max_by_key(|e| e.from_step)
        .map(|e| e.value.as_slice())
}

/// The true system.
#[derive(Debug, Clone)]
pub struct Plant {
    /// A_p.
    pub a: DMatrix<f64>,
    /// B_p.
    pub b: DMatrix<f64>,
    /// The persistent disturbance p_k (zero before the first entry).
    pub persistent: Vec<ScheduleEntry>,
    /// The plant's own process noise w_k (`[plant.noise]`), which may differ from the model's
    /// assumed W and distribution; `None`: the model's (what the controllers assume).
    pub noise: Option<StochasticDisturbance>,
}

impl Plant {
    /// The noise the simulator draws: the plant's own, else the model's `assumed` one.
    pub fn noise_or<'a>(&'a self, assumed: &'a StochasticDisturbance) -> &'a StochasticDisturbance {
        self.noise.as_ref().unwrap_or(assumed)
    }

    /// `x⁺ = A_p x + B_p u + p_k + w` into `out` (no allocation).
    pub fn step(
        &self,
        x: &DVector<f64>,
        u: &DVector<f64>,
        k: usize,
        w: &DVector<f64>,
        out: &mut DVector<f64>,
    ) {
        out.gemv(1.0, &self.a, x, 0.0);
        out.gemv(1.0, &self.b, u, 1.0);
        *out += w;
        if let Some(p) = schedule_value(&self.persistent, k) {
            for (o, v) in out.iter_mut().zip(p.iter()) {
                *o += v;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_switches() {
        let s = vec![
            ScheduleEntry {
                from_step: 5,
                value: vec![0.1],
            },
            ScheduleEntry {
                from_step: 2,
                value: vec![0.05],
            },
        ];
        assert_eq!(schedule_value(&s, 0), None);
        assert_eq!(schedule_value(&s, 3), Some(&[0.05][..]));
        assert_eq!(schedule_value(&s, 9), Some(&[0.1][..]));
    }
}
