//! The checks of user input shared by the constructors of the problem's values
//! ([`crate::design::Constraints::new`], [`crate::design::ControllerSettings::validate`],
//! [`crate::design::Problem::new`]) and the scenario parser, so that a value gets the same
//! verdict and the same message whether it came from TOML, the Rust API or Python. Each error
//! names the input by its scenario key (`constraints.state[1].h`, `controller.Q`), the names
//! `docs/errors.md` lists.

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use crate::display::Num;
use crate::linalg::{is_symmetric, min_symmetric_eigenvalue};
use crate::sets::SupportFunction;
use crate::uncertainty::DisturbanceSet;

/// An input value that was rejected: which one (its scenario key) and why.
///
/// ```
/// use dsmpc::design::ControllerSettings;
/// use nalgebra::DMatrix;
///
/// let err = ControllerSettings::new(0, DMatrix::identity(2, 2), DMatrix::identity(1, 1))
///     .unwrap_err();
/// assert_eq!(err.key, "controller.horizon");
/// assert_eq!(err.to_string(), "controller.horizon: must be at least 1");
/// ```
#[derive(Debug, Error, Clone, PartialEq)]
#[error("{key}: {reason}")]
#[non_exhaustive]
pub struct InputError {
    /// The input, named by its scenario key (e.g. `controller.R`, `constraints.state[0].h`).
    pub key: String,
    /// Why it was rejected.
    pub reason: String,
}

impl InputError {
    /// An error about `key`.
    pub fn new(key: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            reason: reason.into(),
        }
    }
}

pub(crate) fn invalid(key: &str, reason: impl Into<String>) -> InputError {
    InputError::new(key, reason)
}

/// The largest prediction horizon N accepted (the condensed QP is dense).
pub const MAX_HORIZON: usize = 1000;
/// The largest terminal horizon N̂ accepted.
pub const MAX_TERMINAL_HORIZON: usize = 10_000;
/// The largest `controller.terminal.max_n_star` accepted.
pub const MAX_N_STAR: usize = 100_000;
/// The largest number of entries of the dense constraint matrix of the condensed QP accepted
/// (an estimate made before the design: (N m + n + m) variables by (N + 1)(r + q) rows).
pub const MAX_QP_ENTRIES: u128 = 50_000_000;
/// The largest `controller.tightening.max_samples` (and `samples`) accepted.
pub const MAX_SAMPLES: usize = 10_000_000;
/// The largest `controller.rpi_max_s` accepted.
pub const MAX_RPI_S: usize = 100_000;
/// Smallest ratio disturbance_variance / measurement_variance of the Kalman estimator (and
/// the reciprocal of the largest).
pub const MIN_VARIANCE_RATIO: f64 = 1e-100;
/// Largest distance `|f_j| / |h_j|` of a constraint's boundary from the origin. The design
/// multiplies these bounds by gains, scalings and sums of tubes; beyond this they overflow,
/// and such a bound constrains no state the design can represent anyway.
pub const MAX_CONSTRAINT_OFFSET: f64 = 1e150;

/// A matrix of the given shape with finite entries.
pub(crate) fn shape(
    key: &str,
    m: &DMatrix<f64>,
    rows: usize,
    cols: usize,
) -> Result<(), InputError> {
    if m.shape() != (rows, cols) {
        return Err(invalid(
            key,
            format!(
                "expected a {rows}x{cols} matrix, found {}x{}",
                m.nrows(),
                m.ncols()
            ),
        ));
    }
    finite_matrix(key, m)
}

/// Every entry finite; the first one that is not is named (1-based).
pub(crate) fn finite_matrix(key: &str, m: &DMatrix<f64>) -> Result<(), InputError> {
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            if !m[(i, j)].is_finite() {
                return Err(invalid(
                    key,
                    format!("entry ({}, {}) is not a finite number", i + 1, j + 1),
                ));
            }
        }
    }
    Ok(())
}

/// A vector of `len` entries (when given), all finite.
pub(crate) fn finite_vector(key: &str, v: &[f64], len: Option<usize>) -> Result<(), InputError> {
    if let Some(l) = len {
        if v.len() != l {
            return Err(invalid(
                key,
                format!("expected {l} entries, found {}", v.len()),
            ));
        }
    }
    if let Some(j) = v.iter().position(|x| !x.is_finite()) {
        return Err(invalid(
            key,
            format!("entry {} is not a finite number", j + 1),
        ));
    }
    Ok(())
}

/// A constraint's boundary within [`MAX_CONSTRAINT_OFFSET`] of the origin.
pub(crate) fn offset(key: &str, bound: f64, norm: f64, what: &str) -> Result<(), InputError> {
    let distance = bound.abs() / norm;
    if !(distance <= MAX_CONSTRAINT_OFFSET) {
        return Err(invalid(
            key,
            format!(
                "{} puts the constraint's boundary {} from the origin, beyond {}: products with it \
                    overflow in the design, and a bound this far out constrains nothing \
                    representable; remove the row, or rescale the {what}",
                Num(bound),
                Num(distance),
                Num(MAX_CONSTRAINT_OFFSET)
            ),
        ));
    }
    Ok(())
}

/// A constraint row must be nonzero, and its length within [1e-154, 1e154]: the set
/// computations normalize rows, and a norm that underflows (or overflows) would divide by
/// zero (or infinity). `rescale` names what to scale together.
pub(crate) fn row_scale(key: &str, row: &[f64], rescale: &str) -> Result<(), InputError> {
    let amax = row.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    if amax == 0.0 {
        return Err(invalid(key, "must not be the zero vector"));
    }
    let norm = row.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !(norm > f64::MIN_POSITIVE.sqrt() && norm < f64::MAX.sqrt()) {
        return Err(invalid(
            key,
            format!(
                "its largest entry {} is too {} for the row to be normalized (its length must lie in [1e-154, 1e154]); scale {rescale} by the same positive number",
                Num(amax),
                if amax < 1.0 { "small" } else { "large" }
            ),
        ));
    }
    Ok(())
}

/// A probability in the open interval (0, 1).
pub(crate) fn probability(key: &str, p: f64) -> Result<f64, InputError> {
    if !(p > 0.0 && p < 1.0) {
        return Err(invalid(
            key,
            format!(
                "a probability must lie in the open interval (0, 1), got {}",
                Num(p)
            ),
        ));
    }
    Ok(p)
}

/// The ε of a state row: in [0, 1), where 0 makes the row hard (tightened for the worst case
/// over D ⊕ W rather than in probability).
pub(crate) fn state_probability(key: &str, p: f64) -> Result<f64, InputError> {
    if !(0.0..1.0).contains(&p) {
        return Err(invalid(
            key,
            format!(
                "must lie in [0, 1) (a violation probability; 0 makes the row a hard constraint), got {}",
                Num(p)
            ),
        ));
    }
    Ok(p)
}

/// A symmetric n×n weight, positive definite (`definite`) or semidefinite.
pub(crate) fn weight(
    key: &str,
    m: &DMatrix<f64>,
    n: usize,
    definite: bool,
) -> Result<(), InputError> {
    shape(key, m, n, n)?;
    let tol = 1e-12 * (1.0 + m.amax());
    if !is_symmetric(m, tol) {
        let (i, j) = (0..n)
            .flat_map(|i| (0..n).map(move |j| (i, j)))
            .max_by(|&(a, b), &(c, d)| {
                (m[(a, b)] - m[(b, a)])
                    .abs()
                    .total_cmp(&(m[(c, d)] - m[(d, c)]).abs())
            })
            .unwrap_or((0, 0));
        return Err(invalid(
            key,
            format!(
                "must be symmetric: entry ({}, {}) = {} but entry ({}, {}) = {}",
                i + 1,
                j + 1,
                Num(m[(i, j)]),
                j + 1,
                i + 1,
                Num(m[(j, i)])
            ),
        ));
    }
    let e = min_symmetric_eigenvalue(m);
    if e.is_nan() {
        return Err(invalid(
            key,
            "the eigenvalue computation failed; cannot check definiteness",
        ));
    }
    if definite && e <= 0.0 {
        return Err(invalid(
            key,
            format!("must be positive definite (smallest eigenvalue {e:.3e})"),
        ));
    }
    if !definite && e < -tol {
        return Err(invalid(
            key,
            format!("must be positive semidefinite (smallest eigenvalue {e:.3e})"),
        ));
    }
    Ok(())
}

/// W must contain the mean of w, 0, and be symmetric about it (both distributions are
/// symmetric on W, so their mean is the centre of W; the model (1) takes E[w] = 0).
pub(crate) fn w_centred(key: &str, w: &DisturbanceSet) -> Result<(), InputError> {
    // Relative to W's own size, so a W of any scale gets the same verdict.
    const TOL: f64 = 1e-9;
    let shift = "; give W centred at 0 and move a nonzero mean into the model (e.g. into the persistent disturbance or D)";
    match w {
        DisturbanceSet::Box(b) => {
            let (lo, hi) = (b.lower(), b.upper());
            if let Some(i) = (0..lo.len()).find(|&i| lo[i] > 0.0 || hi[i] < 0.0) {
                return Err(invalid(
                    key,
                    format!(
                        "W does not contain the mean of w (which must be 0): lower[{0}] = {1}, upper[{0}] = {2} excludes w = 0{shift}",
                        i + 1,
                        Num(lo[i]),
                        Num(hi[i])
                    ),
                ));
            }
            if let Some(i) = (0..lo.len()).find(|&i| (lo[i] + hi[i]).abs() > TOL * (hi[i] - lo[i]))
            {
                return Err(invalid(
                    key,
                    format!(
                        "W is not symmetric about the mean of w (which must be 0): lower[{0}] = {1} but upper[{0}] = {2}, need lower = -upper{shift}",
                        i + 1,
                        Num(lo[i]),
                        Num(hi[i])
                    ),
                ));
            }
        }
        DisturbanceSet::Polytope(p) => {
            if let Some(j) = (0..p.n_constraints()).find(|&j| p.b()[j] < 0.0) {
                return Err(invalid(
                    key,
                    format!(
                        "W does not contain the mean of w (which must be 0): row {} of H w <= h has h = {} < 0, which excludes w = 0{shift}",
                        j + 1,
                        Num(p.b()[j])
                    ),
                ));
            }
            let scale = p.b().amax();
            for j in 0..p.n_constraints() {
                let row: DVector<f64> = -p.a().row(j).transpose();
                let s = p.support(&row).map_err(|e| invalid(key, e.to_string()))?;
                let bj = p.b()[j];
                if s > bj + TOL * (scale + bj.abs()) {
                    return Err(invalid(
                        key,
                        format!(
                            "W is not symmetric about the mean of w (which must be 0): its reflection -W violates row {} of H w <= h by {:.6} (the largest -H_{} w over W is {:.6} > h = {:.6}){shift}",
                            j + 1,
                            Num(s - bj),
                            j + 1,
                            Num(s),
                            Num(bj)
                        ),
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Why [`read_bounded_text`] could not read a file as text.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum ReadFailure {
    /// The operating system's error (missing, no permission, …).
    Io(String),
    /// Not a regular file: a directory (`true`), or a device, a pipe or a socket.
    NotRegular {
        /// Whether it is a directory.
        is_dir: bool,
    },
    /// Larger than the bound: its size when known before reading, `None` when it grew past
    /// the bound while being read.
    TooLarge(Option<u64>),
    /// Not UTF-8: the 1-based line and the byte offset of the first invalid byte.
    NotUtf8 {
        /// Line.
        line: usize,
        /// Byte offset.
        byte: usize,
    },
}

/// Reads `path` as UTF-8 text of at most `max` bytes: checked to be a regular file before it
/// is opened (a named pipe is never opened, so it cannot block; `/dev/zero` is refused), and
/// read one byte past the bound at most (a file may grow after the check). The one reader of
/// the scenario and the identification data files; each formats the failure in its words.
pub(crate) fn read_bounded_text(path: &std::path::Path, max: u64) -> Result<String, ReadFailure> {
    use std::io::Read;
    let io = |e: std::io::Error| ReadFailure::Io(e.to_string());
    let meta = std::fs::metadata(path).map_err(io)?;
    if !meta.is_file() {
        return Err(ReadFailure::NotRegular {
            is_dir: meta.is_dir(),
        });
    }
    if meta.len() > max {
        return Err(ReadFailure::TooLarge(Some(meta.len())));
    }
    let file = std::fs::File::open(path).map_err(io)?;
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    file.take(max + 1).read_to_end(&mut bytes).map_err(io)?;
    if bytes.len() as u64 > max {
        return Err(ReadFailure::TooLarge(None));
    }
    String::from_utf8(bytes).map_err(|e| {
        let byte = e.utf8_error().valid_up_to();
        let line = e.as_bytes()[..byte].iter().filter(|&&b| b == b'\n').count() + 1;
        ReadFailure::NotUtf8 { line, byte }
    })
}
