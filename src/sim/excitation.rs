//! Identification data from the true plant: open-loop experiments with a
//! bounded excitation, so that D and W can be identified from data end to end
//! (`dsmpc simulate`). Each experiment r draws its inputs and its w from
//! [`realization_rng`]`(seed, r)`, so the data do not depend on the number of threads.

use nalgebra::{DMatrix, DVector};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::realization_rng;
use crate::plant::Plant;
use crate::sets::BoxSet;
use crate::uncertainty::StochasticDisturbance;

/// The shape of the excitation signal.
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExcitationKind {
    /// A pseudo-random binary sequence: each input at the centre of its range ± the amplitude,
    /// the sign redrawn (fair coin) every `hold` steps.
    #[cfg_attr(
        feature = "cli",
        value(help = "Pseudo-random binary: each input at the centre of U ± the amplitude")
    )]
    Prbs,
    /// Independent Gaussian inputs around the centre of the range with standard deviation a
    /// third of the amplitude, clipped to centre ± amplitude; held for `hold` steps.
    #[cfg_attr(
        feature = "cli",
        value(
            help = "Gaussian around the centre of U, sd amplitude/3, clipped to ± the amplitude"
        )
    )]
    Gaussian,
}

impl ExcitationKind {
    /// The name as `dsmpc simulate --excitation` and the serde form write it (`prbs`,
    /// `gaussian`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Prbs => "prbs",
            Self::Gaussian => "gaussian",
        }
    }
}

/// The excitation of an open-loop experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExcitationSettings {
    /// The signal.
    pub kind: ExcitationKind,
    /// The amplitude as a fraction in (0, 1] of each input's half-range in U (the bounding box
    /// of `G u ≤ g`), so the inputs always satisfy the hard constraints. Default 0.5.
    pub amplitude: f64,
    /// Steps each value is held (≥ 1): longer holds excite the low frequencies. Default 1.
    pub hold: usize,
}

impl Default for ExcitationSettings {
    fn default() -> Self {
        Self {
            kind: ExcitationKind::Prbs,
            amplitude: 0.5,
            hold: 1,
        }
    }
}

/// Measured trajectories of experiments (open or closed loop).
#[derive(Debug, Clone, PartialEq)]
pub struct IdentificationData {
    /// Per experiment, x_0..x_T (n × (T + 1)).
    pub states: Vec<DMatrix<f64>>,
    /// Per experiment, u_0..u_{T−1} (m × T).
    pub inputs: Vec<DMatrix<f64>>,
    /// Per experiment, the realization of w it saw: experiments with the same index saw the
    /// same w_0, w_1, … step by step (the controllers of one realization of `dsmpc run`, whose
    /// `trajectories.csv` names it in the `run` column). Identification treats them as one
    /// cluster. Empty: every experiment saw its own realization.
    pub realization: Vec<usize>,
}

/// Why an experiment could not be simulated.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ExcitationError {
    /// A setting is out of range. The message names it by [`ExcitationField::name`]; a front
    /// end names it in its own words (the command line: `--amplitude`).
    #[error("{}: {reason}", .field.name())]
    Settings {
        /// The setting.
        field: ExcitationField,
        /// Why.
        reason: String,
    },
    /// The plant, W, U, x0 or the gain do not fit together (the API's inputs, not a setting).
    #[error("{what}: {reason}")]
    Input {
        /// Which input: `scenario` or `gain`.
        what: &'static str,
        /// Why.
        reason: String,
    },
    /// The open-loop plant left every representable range: open-loop data of an unstable
    /// plant cannot identify anything.
    #[error("experiment {run}: the state reached {magnitude:e} at step {step} (the plant is not \
        stable in this loop, or the excitation is too strong); {}", if *.closed_loop { "lower the \
        amplitude or the steps (the loop is closed with the model's LQR gain, which does not \
        stabilize the plant)" } else { "lower the amplitude or the steps, or close the loop \
        (closed-loop experiments)" })]
    Diverged {
        /// The experiment.
        run: usize,
        /// The step.
        step: usize,
        /// The largest |x_i| reached (infinite or NaN included).
        magnitude: f64,
        /// Whether the experiments were closed-loop (the advice differs).
        closed_loop: bool,
    },
}

/// A setting of the identification experiments, named in errors: [`Self::name`] in the
/// library's words, and each front end in its own (`--amplitude` on the command line).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ExcitationField {
    /// [`ExcitationSettings::amplitude`].
    Amplitude,
    /// [`ExcitationSettings::hold`].
    Hold,
    /// The steps per experiment.
    Steps,
    /// The number of experiments.
    Runs,
}

impl ExcitationField {
    /// The setting's name: `amplitude`, `hold`, `steps`, `runs`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Amplitude => "amplitude",
            Self::Hold => "hold",
            Self::Steps => "steps",
            Self::Runs => "runs",
        }
    }
}

/// A state beyond this many times its scale counts as diverged (the residuals of such data
/// would lose all digits). The scale of state i is the largest of |x0_i|, W's extent in i and
/// the reach Σ_j |B_ij| |u_j| of one input in U ([`experiment_scales`]): relative, so that the
/// same plant in other units diverges alike (an absolute 1e12 refused DC-DC stated in units of
/// 1e12).
pub const MAX_EXPERIMENT_STATE: f64 = 1e12;

/// Per state, the scale [`MAX_EXPERIMENT_STATE`] is relative to (see there); a state with no
/// positive scale gets the largest of the others (1 if none has one).
pub fn experiment_scales(
    plant: &Plant,
    w: &StochasticDisturbance,
    u_box: &BoxSet,
    x0: &DVector<f64>,
) -> Vec<f64> {
    let n = x0.len();
    let w_box = w.set().bounding_box().ok();
    let reach = |v: f64| if v.is_finite() { v.abs() } else { 0.0 };
    let mut scales: Vec<f64> = (0..n)
        .map(|i| {
            let mut s = reach(x0[i]);
            if let Some(b) = &w_box {
                if i < b.dim() {
                    s = s.max(reach(b.lower()[i])).max(reach(b.upper()[i]));
                }
            }
            if i < plant.b.nrows() {
                let u: f64 = (0..plant.b.ncols().min(u_box.dim()))
                    .map(|j| {
                        reach(plant.b[(i, j)])
                            * reach(u_box.lower()[j]).max(reach(u_box.upper()[j]))
                    })
                    .sum();
                s = s.max(reach(u));
            }
            s
        })
        .collect();
    let top = scales.iter().copied().fold(0.0f64, f64::max);
    let fill = if top > 0.0 { top } else { 1.0 };
    scales
        .iter_mut()
        .filter(|s| !(**s > 0.0))
        .for_each(|s| *s = fill);
    scales
}

/// The most data one call holds in memory (4 GiB, as a study's trajectories).
pub const MAX_DATA_BYTES: u128 = 4 << 30;

/// Runs `runs` open-loop experiments of `steps` steps on `plant` from `x0` with w drawn from
/// `w` and inputs from `excitation` inside `u_box` (the bounding box of U).
pub fn simulate_open_loop(
    plant: &Plant,
    w: &StochasticDisturbance,
    u_box: &BoxSet,
    x0: &DVector<f64>,
    excitation: &ExcitationSettings,
    sizes: (usize, usize, u64),
) -> Result<IdentificationData, ExcitationError> {
    experiments(plant, w, u_box, x0, None, excitation, sizes)
}

/// Runs `runs` closed-loop experiments with a dithered linear controller: `u_k = sat(K x_k +
/// δ_k)`, δ_k the excitation's signal around 0 (centre ± amplitude · half-range of `u_box`)
/// and `sat` the clip to `u_box`. The loop keeps the states near the operating point where an
/// unstable or high-gain plant would leave it in open loop, while δ keeps u informative
/// (u is not a function of x alone, so ΔA and ΔB separate).
pub fn simulate_closed_loop(
    plant: &Plant,
    w: &StochasticDisturbance,
    u_box: &BoxSet,
    x0: &DVector<f64>,
    gain: &DMatrix<f64>,
    excitation: &ExcitationSettings,
    sizes: (usize, usize, u64),
) -> Result<IdentificationData, ExcitationError> {
    experiments(plant, w, u_box, x0, Some(gain), excitation, sizes)
}

/// Refuses excitation settings out of range, data too large to hold, and inputs that do not
/// fit the plant.
fn check_request(
    plant: &Plant,
    w: &StochasticDisturbance,
    u_box: &BoxSet,
    x0: &DVector<f64>,
    gain: Option<&DMatrix<f64>>,
    excitation: &ExcitationSettings,
    (steps, runs): (usize, usize),
) -> Result<(), ExcitationError> {
    let bad = |field, reason: String| ExcitationError::Settings { field, reason };
    if !(excitation.amplitude > 0.0 && excitation.amplitude <= 1.0) {
        return Err(bad(
            ExcitationField::Amplitude,
            format!(
                "must lie in (0, 1], got {}",
                crate::display::Num(excitation.amplitude)
            ),
        ));
    }
    if excitation.hold == 0 {
        return Err(bad(ExcitationField::Hold, "must be at least 1".into()));
    }
    if steps == 0 || runs == 0 {
        return Err(bad(
            if steps == 0 {
                ExcitationField::Steps
            } else {
                ExcitationField::Runs
            },
            "must be at least 1".into(),
        ));
    }
    let (n, m) = (plant.a.nrows(), plant.b.ncols());
    let bytes = (steps as u128 + 1) * runs as u128 * (n + m) as u128 * 8;
    if bytes > MAX_DATA_BYTES {
        // Name the steps when one experiment alone is too large, the runs otherwise.
        let one = (steps as u128 + 1) * (n + m) as u128 * 8;
        return Err(bad(
            if one > MAX_DATA_BYTES {
                ExcitationField::Steps
            } else {
                ExcitationField::Runs
            },
            format!(
                "{runs} experiments of {steps} steps would hold about {:.1} GiB of data (at most {} GiB); lower the steps or the runs",
                bytes as f64 / (1u128 << 30) as f64,
                MAX_DATA_BYTES >> 30
            ),
        ));
    }
    if x0.len() != n || u_box.dim() != m || w.dim() != n {
        return Err(ExcitationError::Input {
            what: "scenario",
            reason: format!(
                "x0 has {} entries, U {} and W {} dimensions, for a plant of {n} states and {m} inputs",
                x0.len(),
                u_box.dim(),
                w.dim()
            ),
        });
    }
    if let Some(k) = gain {
        if k.nrows() != m || k.ncols() != n || !k.iter().all(|v| v.is_finite()) {
            return Err(ExcitationError::Input {
                what: "gain",
                reason: format!(
                    "expected a finite {m}x{n} matrix (u = K x), found {}x{}",
                    k.nrows(),
                    k.ncols()
                ),
            });
        }
    }
    Ok(())
}

/// One draw of the excitation's level in [-1, 1]: ±1 (PRBS), or a standard normal over 3,
/// clipped.
fn excitation_level(kind: ExcitationKind, rng: &mut impl Rng) -> f64 {
    match kind {
        ExcitationKind::Prbs => {
            if rng.random::<bool>() {
                1.0
            } else {
                -1.0
            }
        }
        ExcitationKind::Gaussian => {
            let g: f64 = StandardNormal.sample(rng);
            (g / 3.0).clamp(-1.0, 1.0)
        }
    }
}

/// Runs `runs` experiments of `steps` steps, each with its own generator from `seed`: open
/// loop about U's centre without `gain`, else u = K x plus the dither, clipped to U.
fn experiments(
    plant: &Plant,
    w: &StochasticDisturbance,
    u_box: &BoxSet,
    x0: &DVector<f64>,
    gain: Option<&DMatrix<f64>>,
    excitation: &ExcitationSettings,
    (steps, runs, seed): (usize, usize, u64),
) -> Result<IdentificationData, ExcitationError> {
    check_request(plant, w, u_box, x0, gain, excitation, (steps, runs))?;
    let (n, m) = (plant.a.nrows(), plant.b.ncols());
    let centre = (u_box.lower() + u_box.upper()) * 0.5;
    let half = (u_box.upper() - u_box.lower()) * (0.5 * excitation.amplitude);
    let mut data = IdentificationData {
        states: Vec::with_capacity(runs),
        inputs: Vec::with_capacity(runs),
        realization: (0..runs).collect(),
    };
    let limits: Vec<f64> = experiment_scales(plant, w, u_box, x0)
        .into_iter()
        .map(|s| MAX_EXPERIMENT_STATE * s)
        .collect();
    let (mut x, mut xn) = (x0.clone(), DVector::zeros(n));
    let (mut u, mut wk) = (DVector::zeros(m), DVector::zeros(n));
    let mut dither = DVector::zeros(m);
    for run in 0..runs {
        let mut rng = realization_rng(seed, run as u64);
        let mut states = DMatrix::zeros(n, steps + 1);
        let mut inputs = DMatrix::zeros(m, steps);
        x.copy_from(x0);
        states.set_column(0, &x);
        for k in 0..steps {
            if k % excitation.hold == 0 {
                for i in 0..m {
                    dither[i] = excitation_level(excitation.kind, &mut rng) * half[i];
                }
            }
            match gain {
                // Open loop: around the centre of U.
                None => u.copy_from(&(&centre + &dither)),
                Some(kg) => {
                    u.gemv(1.0, kg, &x, 0.0);
                    u += &dither;
                    for i in 0..m {
                        u[i] = u[i].clamp(u_box.lower()[i], u_box.upper()[i]);
                    }
                }
            }
            w.sample(&mut rng, &mut wk);
            plant.step(&x, &u, k, &wk, &mut xn);
            let magnitude = xn.iter().fold(0.0_f64, |a, v| {
                if v.is_finite() {
                    a.max(v.abs())
                } else {
                    f64::INFINITY
                }
            });
            if xn.iter().zip(&limits).any(|(v, l)| !(v.abs() <= *l)) {
                return Err(ExcitationError::Diverged {
                    run,
                    step: k + 1,
                    magnitude,
                    closed_loop: gain.is_some(),
                });
            }
            inputs.set_column(k, &u);
            std::mem::swap(&mut x, &mut xn);
            states.set_column(k + 1, &x);
        }
        data.states.push(states);
        data.inputs.push(inputs);
    }
    Ok(data)
}

/// Writes the data as CSV: the header `run,step,x1..xn,u1..um` and one row per step, u empty
/// at the last step of each experiment — the columns of `trajectories.csv` that
/// identification reads, in the same layout. `run` is the experiment's index, so each
/// experiment is read back as its own realization.
pub fn write_identification_csv(
    w: &mut impl std::io::Write,
    data: &IdentificationData,
) -> std::io::Result<()> {
    let (n, m) = match (data.states.first(), data.inputs.first()) {
        (Some(s), Some(u)) => (s.nrows(), u.nrows()),
        _ => return Ok(()),
    };
    let mut header = vec!["run".to_string(), "step".to_string()];
    header.extend((1..=n).map(|i| format!("x{i}")));
    header.extend((1..=m).map(|i| format!("u{i}")));
    writeln!(w, "{}", header.join(","))?;
    for (run, (s, u)) in data.states.iter().zip(&data.inputs).enumerate() {
        for k in 0..s.ncols() {
            write!(w, "{run},{k}")?;
            for i in 0..n {
                write!(w, ",{}", s[(i, k)])?;
            }
            for i in 0..m {
                if k < u.ncols() {
                    write!(w, ",{}", u[(i, k)])?;
                } else {
                    w.write_all(b",")?;
                }
            }
            writeln!(w)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    fn dcdc_parts() -> (Scenario, BoxSet) {
        let sc = Scenario::default_dcdc().expect("dcdc");
        let c = &sc.problem.constraints;
        let u_box = crate::sets::HPolytope::new(c.g.clone(), c.g_rhs.clone())
            .and_then(|p| p.bounding_box())
            .expect("U is a bounded polytope");
        (sc, u_box)
    }

    #[test]
    fn prbs_stays_in_u_and_follows_the_true_plant() {
        let (sc, u_box) = dcdc_parts();
        let ex = ExcitationSettings {
            hold: 3,
            ..ExcitationSettings::default()
        };
        let d = simulate_open_loop(
            &sc.plant,
            &sc.problem.w,
            &u_box,
            &sc.simulation.x0,
            &ex,
            (60, 3, 7),
        )
        .expect("data");
        assert_eq!(
            (d.states.len(), d.states[0].shape(), d.inputs[0].shape()),
            (3, (2, 61), (1, 60))
        );
        for u in &d.inputs {
            // ±0.4 = half of |u| ≤ 0.8, switching only at multiples of the hold.
            assert!(u.iter().all(|v| (v.abs() - 0.4).abs() < 1e-15));
            for k in 1..60 {
                if k % 3 != 0 {
                    assert_eq!(u[(0, k)], u[(0, k - 1)]);
                }
            }
        }
        // Residuals of the true plant (with its persistent p from step 5) stay inside W.
        for (s, u) in d.states.iter().zip(&d.inputs) {
            for k in 0..60 {
                let mut r = s.column(k + 1) - &sc.plant.a * s.column(k) - &sc.plant.b * u.column(k);
                if k >= 5 {
                    r -= DVector::from_element(2, 0.1);
                }
                assert!(r.amax() <= 0.1 + 1e-12, "k = {k}: {r}");
            }
        }
        // Reproducible experiment by experiment.
        let again = simulate_open_loop(
            &sc.plant,
            &sc.problem.w,
            &u_box,
            &sc.simulation.x0,
            &ex,
            (60, 1, 7),
        )
        .unwrap();
        assert_eq!(again.states[0], d.states[0]);
    }

    #[test]
    fn gaussian_is_clipped_and_settings_are_checked() {
        let (sc, u_box) = dcdc_parts();
        let run = |ex: &ExcitationSettings, sizes| {
            simulate_open_loop(
                &sc.plant,
                &sc.problem.w,
                &u_box,
                &sc.simulation.x0,
                ex,
                sizes,
            )
        };
        let g = ExcitationSettings {
            kind: ExcitationKind::Gaussian,
            amplitude: 1.0,
            hold: 1,
        };
        let d = run(&g, (500, 1, 1)).expect("data");
        assert!(d.inputs[0].amax() <= 0.8);
        assert!(d.inputs[0].iter().any(|v| v.abs() < 0.4), "not binary");
        for (ex, key) in [
            (
                ExcitationSettings {
                    amplitude: 0.0,
                    ..g.clone()
                },
                ExcitationField::Amplitude,
            ),
            (
                ExcitationSettings {
                    amplitude: f64::NAN,
                    ..g.clone()
                },
                ExcitationField::Amplitude,
            ),
            (
                ExcitationSettings {
                    hold: 0,
                    ..g.clone()
                },
                ExcitationField::Hold,
            ),
        ] {
            let e = run(&ex, (10, 1, 0)).unwrap_err();
            assert!(
                matches!(&e, ExcitationError::Settings { field, .. } if *field == key),
                "{e}"
            );
        }
        assert!(run(&g, (0, 1, 0)).is_err() && run(&g, (1, 0, 0)).is_err());
        // Sizes whose data would not fit are refused before anything is allocated.
        let e = run(&g, (usize::MAX, usize::MAX, 0)).unwrap_err();
        assert!(e.to_string().starts_with("steps: "), "{e}");
        // Regression: `--runs 18446744073709551615` with a few steps names --runs.
        let e = run(&g, (10, usize::MAX, 0)).unwrap_err();
        assert!(e.to_string().starts_with("runs: "), "{e}");
    }

    /// Regression: a closed loop that diverges is not told to close the loop.
    #[test]
    fn a_diverging_closed_loop_gets_advice_that_fits() {
        let (mut sc, u_box) = dcdc_parts();
        sc.plant.a = DMatrix::identity(2, 2) * 3.0;
        let k = DMatrix::zeros(1, 2);
        let e = simulate_closed_loop(
            &sc.plant,
            &sc.problem.w,
            &u_box,
            &sc.simulation.x0,
            &k,
            &ExcitationSettings::default(),
            (100, 1, 0),
        )
        .unwrap_err();
        let text = e.to_string();
        assert!(
            matches!(
                e,
                ExcitationError::Diverged {
                    closed_loop: true,
                    ..
                }
            ),
            "{text}"
        );
        assert!(!text.contains("close the loop"), "{text}");
    }

    #[test]
    fn an_unstable_open_loop_is_reported_not_written() {
        let (mut sc, u_box) = dcdc_parts();
        sc.plant.a = DMatrix::identity(2, 2) * 3.0;
        let e = simulate_open_loop(
            &sc.plant,
            &sc.problem.w,
            &u_box,
            &sc.simulation.x0,
            &ExcitationSettings::default(),
            (100, 1, 0),
        )
        .unwrap_err();
        assert!(matches!(e, ExcitationError::Diverged { run: 0, .. }), "{e}");
    }

    #[test]
    fn csv_has_the_trajectories_layout() {
        let data = IdentificationData {
            states: vec![DMatrix::from_row_slice(1, 3, &[1.0, 2.0, 3.0])],
            inputs: vec![DMatrix::from_row_slice(1, 2, &[0.5, -0.5])],
            realization: vec![0],
        };
        let mut out = Vec::new();
        write_identification_csv(&mut out, &data).unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "run,step,x1,u1\n0,0,1,0.5\n0,1,2,-0.5\n0,2,3,\n"
        );
    }
}
