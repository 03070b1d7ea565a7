//! Checks of the stochastic premises, made by the simulator with what the controller does not
//! see: the plant's drawn w_k against the model's W, and the w-part of the tube errors against
//! the back-offs η_i^w the controller was designed with.

use nalgebra::{DMatrix, DVector};

use crate::tightening::Tubes;
use crate::uncertainty::DisturbanceSet;

/// The check of w_k ∈ W (the model's W) for the plant's drawn noise. When the plant's noise is
/// the assumed one, w_k ∈ W by construction; with `[plant.noise]` it need not be.
#[derive(Debug, Clone)]
pub struct NoiseMonitor {
    /// The model's W.
    pub set: DisturbanceSet,
    /// The absolute tolerance: [`super::MISMATCH_TOLERANCE`] × the largest bound of W.
    pub tolerance: f64,
}

impl NoiseMonitor {
    /// The monitor for the model's W.
    pub fn new(set: DisturbanceSet) -> Self {
        let scale = set
            .bounding_box()
            .map(|bb| bb.lower().amax().max(bb.upper().amax()))
            .unwrap_or(0.0);
        Self {
            set,
            tolerance: super::MISMATCH_TOLERANCE * scale,
        }
    }
}

/// The check of the distributional premise of (11): for each state row j and step i = 1..=N,
/// the w-part of the i-step error, `e_i^w = Σ_{t<i} Φ^{i−1−t} w_{k+t}`, should exceed η_i^w
/// (the design's own estimate, before the running maximum) with probability at most ε_j.
///
/// The windows start at k = 0, N, 2N, … and are disjoint, so with independent w_k they are
/// independent draws of e_i^w: the exceedance count of a row is binomial under the premise,
/// which lets `verify` flag a rate above ε_j by more than sampling can explain. Realizations of
/// the plant's own noise (`[plant.noise]`) are what makes the check able to fail: the
/// controller's design assumed a distribution, the plant draws from another.
#[derive(Debug, Clone)]
pub struct TighteningMonitor {
    /// Φ = A + BK of the design.
    pub phi: DMatrix<f64>,
    /// The state rows h_j' (r × n).
    pub rows: DMatrix<f64>,
    /// η_i^w for i = 1..=N (index i − 1), as estimated step by step.
    pub eta_w: Vec<DVector<f64>>,
}

impl TighteningMonitor {
    /// The monitor of a design with tubes, over its horizon N (at most the tubes' length).
    pub fn new(phi: &DMatrix<f64>, rows: &DMatrix<f64>, tubes: &Tubes, horizon: usize) -> Self {
        let n = tubes.eta_w_raw.len().saturating_sub(1).min(horizon);
        Self {
            phi: phi.clone(),
            rows: rows.clone(),
            eta_w: tubes.eta_w_raw[1..=n].to_vec(),
        }
    }

    /// The horizon N of the windows.
    pub fn horizon(&self) -> usize {
        self.eta_w.len()
    }

    /// Counts, for the disturbance sequence `w` (n × T), the disjoint windows and, per row j
    /// and step i, those where `h_j' e_i^w > η_i^w` (`exceed[j][i − 1]`); a non-finite value
    /// counts as an exceedance.
    pub fn count(&self, w: &DMatrix<f64>, exceed: &mut [Vec<u64>]) -> u64 {
        let n_h = self.horizon();
        if n_h == 0 {
            return 0;
        }
        let mut windows = 0;
        let mut e = DVector::zeros(self.phi.nrows());
        let mut next = DVector::zeros(self.phi.nrows());
        let mut k = 0;
        while k + n_h <= w.ncols() {
            e.fill(0.0);
            for i in 1..=n_h {
                next.gemv(1.0, &self.phi, &e, 0.0);
                next += w.column(k + i - 1);
                std::mem::swap(&mut e, &mut next);
                for (j, row) in exceed.iter_mut().enumerate() {
                    let v = self.rows.row(j).dot(&e.transpose());
                    if !(v <= self.eta_w[i - 1][j]) {
                        row[i - 1] += 1;
                    }
                }
            }
            windows += 1;
            k += n_h;
        }
        windows
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn monitor(phi: f64) -> TighteningMonitor {
        TighteningMonitor {
            phi: DMatrix::from_element(1, 1, phi),
            rows: DMatrix::from_element(1, 1, 1.0),
            eta_w: vec![DVector::from_element(1, 0.5); 2],
        }
    }

    #[test]
    fn windows_are_disjoint_and_errors_accumulate_through_phi() {
        let w = DMatrix::from_row_slice(1, 5, &[0.6, 0.1, 0.7, 0.4, 0.9]);
        // Φ = 0: e_i = w_{k+i−1}; windows at k = 0, 2 (k = 4 has one step left).
        let mut ex = vec![vec![0; 2]];
        assert_eq!(monitor(0.0).count(&w, &mut ex), 2);
        assert_eq!(ex, vec![vec![2, 0]]);
        // Φ = 1: e_2 = w_k + w_{k+1} = 0.7 and 1.1, both above 0.5.
        let mut ex = vec![vec![0; 2]];
        assert_eq!(monitor(1.0).count(&w, &mut ex), 2);
        assert_eq!(ex, vec![vec![2, 2]]);
    }

    #[test]
    fn a_non_finite_error_counts_as_an_exceedance() {
        let w = DMatrix::from_row_slice(1, 2, &[f64::NAN, 0.0]);
        let mut ex = vec![vec![0; 2]];
        assert_eq!(monitor(0.5).count(&w, &mut ex), 1);
        assert_eq!(ex, vec![vec![1, 1]]);
    }
}
