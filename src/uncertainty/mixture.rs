//! Distributions with independent coordinates on boxes, and finite mixtures of them: the beta
//! distribution (a = b = ½ is the arcsine law, the noise of a sinusoid sampled at random
//! times), and bimodal noise as a mixture. They exist so that the simulated plant can have
//! noise the model does not assume (`[plant.noise]`), and are usable on the model
//! side too (`[uncertainty.stochastic]`), where their exact moments feed the Chebyshev bound.

use nalgebra::{DMatrix, DVector};
use rand::Rng;
use rand_distr::{Beta, Distribution, StandardNormal};

use crate::sets::BoxSet;

/// The shape of one component on its box; every coordinate is independent.
#[derive(Debug, Clone, PartialEq)]
pub enum ComponentShape {
    /// Uniform on the box.
    Uniform,
    /// Per coordinate i, `lower_i + (upper_i − lower_i)·B_i` with `B_i ~ Beta(a_i, b_i)`.
    Beta {
        /// First shape parameter per coordinate (> 0).
        a: DVector<f64>,
        /// Second shape parameter per coordinate (> 0).
        b: DVector<f64>,
    },
    /// Per coordinate, N(mean_i, variance_i) truncated to [lower_i, upper_i] (sampled by
    /// rejection; construction refuses an acceptance below `MIN_ACCEPTANCE`).
    TruncatedGaussian {
        /// Mean before truncation.
        mean: DVector<f64>,
        /// Variance before truncation (> 0), per coordinate.
        variance: DVector<f64>,
    },
}

/// One component of a mixture: a weight, a box inside W and a shape.
#[derive(Debug, Clone, PartialEq)]
pub struct MixtureComponent {
    /// The probability of the component (the weights of a mixture sum to 1).
    pub weight: f64,
    /// The box the component lives on (inside W).
    pub support: BoxSet,
    /// Its shape.
    pub shape: ComponentShape,
}

/// Panels of the composite Simpson rule of the truncated-Gaussian moments of a box in the far
/// tail ([`truncated_normal_moments`]).
const SIMPSON_PANELS: usize = 4000;

/// E[x] and E[x²] of N(mean, var) truncated to [lo, hi]: Kronrod panels one standard deviation
/// wide over the standardized interval ([`super::moments`]), accurate however wide the box is
/// against σ. A fixed Simpson grid over [lo, hi] loses the Gaussian once the box is some
/// thousand σ wide (found in review: E[x²] of σ = 1e-4 on [−1, 1] came out 3.7e-12, not
/// 1e-8); it remains only for a box in the far tail (beyond 40 σ), where the standardized
/// density underflows and the grid's peak shift keeps the weights of order one.
fn truncated_normal_moments(mean: f64, var: f64, lo: f64, hi: f64) -> (f64, f64) {
    if hi <= lo {
        return (lo, lo * lo);
    }
    let sd = var.sqrt();
    let [m0, m1, m2] = super::moments::inner_moments((lo - mean) / sd, (hi - mean) / sd, mean, sd);
    if m0 > 1e-300 && m0.is_finite() && m1.is_finite() && m2.is_finite() {
        return (m1 / m0, m2 / m0);
    }
    let h = (hi - lo) / SIMPSON_PANELS as f64;
    let (mut m0, mut m1, mut m2) = (0.0, 0.0, 0.0);
    // The log-density is shifted by its largest value on [lo, hi], so that a box in the far
    // tail still has weights of order one (no underflow to 0/0).
    let peak = mean.clamp(lo, hi);
    let log_peak = -0.5 * (peak - mean).powi(2) / var;
    for k in 0..=SIMPSON_PANELS {
        let x = lo + h * k as f64;
        let wgt = if k == 0 || k == SIMPSON_PANELS {
            1.0
        } else if k % 2 == 1 {
            4.0
        } else {
            2.0
        };
        let phi = (-0.5 * (x - mean).powi(2) / var - log_peak).exp();
        m0 += wgt * phi;
        m1 += wgt * x * phi;
        m2 += wgt * x * x * phi;
    }
    (m1 / m0, m2 / m0)
}

impl MixtureComponent {
    /// Per coordinate (E\[x_i\], E\[x_i²\]), exact (closed forms; adaptive quadrature for the
    /// truncated Gaussian).
    pub fn coordinate_moments(&self) -> Vec<(f64, f64)> {
        let (lo, hi) = (self.support.lower(), self.support.upper());
        (0..lo.len())
            .map(|i| {
                let (l, w) = (lo[i], hi[i] - lo[i]);
                match &self.shape {
                    ComponentShape::Uniform => (l + 0.5 * w, l * l + l * w + w * w / 3.0),
                    ComponentShape::Beta { a, b } => {
                        let (a, b) = (a[i], b[i]);
                        let mb = a / (a + b);
                        let vb = a * b / ((a + b).powi(2) * (a + b + 1.0));
                        let m = l + w * mb;
                        (m, m * m + w * w * vb)
                    }
                    ComponentShape::TruncatedGaussian { mean, variance } => {
                        truncated_normal_moments(mean[i], variance[i], lo[i], hi[i])
                    }
                }
            })
            .collect()
    }

    /// The component's mean.
    pub fn mean(&self) -> DVector<f64> {
        DVector::from_iterator(
            self.support.dim(),
            self.coordinate_moments().into_iter().map(|(m, _)| m),
        )
    }

    /// E[w w'] of the component (independent coordinates: m m' off the diagonal).
    pub fn second_moment(&self) -> DMatrix<f64> {
        let mom = self.coordinate_moments();
        let n = mom.len();
        DMatrix::from_fn(n, n, |i, j| {
            if i == j {
                mom[i].1
            } else {
                mom[i].0 * mom[j].0
            }
        })
    }

    /// Draws one realization into `out` (no allocation). A truncated-Gaussian coordinate whose
    /// rejection loop reaches `cap` proposals takes the nearest point of its interval to the
    /// mean (construction makes that event of probability far below e^-1000).
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R, out: &mut DVector<f64>, cap: usize) {
        let (lo, hi) = (self.support.lower(), self.support.upper());
        for i in 0..out.len() {
            let (l, h) = (lo[i], hi[i]);
            out[i] = match &self.shape {
                ComponentShape::Uniform => l + (h - l) * rng.random::<f64>(),
                ComponentShape::Beta { a, b } => match Beta::new(a[i], b[i]) {
                    Ok(beta) => l + (h - l) * beta.sample(rng),
                    // Validated at construction; unreachable for a checked component.
                    Err(_) => 0.5 * (l + h),
                },
                ComponentShape::TruncatedGaussian { mean, variance } => {
                    let sd = variance[i].sqrt();
                    let mut v = mean[i].clamp(l, h);
                    for _ in 0..cap {
                        let z: f64 = StandardNormal.sample(rng);
                        let c = mean[i] + sd * z;
                        if c >= l && c <= h {
                            v = c;
                            break;
                        }
                    }
                    v
                }
            };
        }
    }

    /// The smallest acceptance rate of the per-coordinate rejection loops (1 for shapes that
    /// are sampled directly), measured by a pilot of `trials` proposals per coordinate.
    pub fn acceptance_rate<R: Rng + ?Sized>(&self, rng: &mut R, trials: usize) -> f64 {
        let ComponentShape::TruncatedGaussian { mean, variance } = &self.shape else {
            return 1.0;
        };
        let (lo, hi) = (self.support.lower(), self.support.upper());
        let mut worst: f64 = 1.0;
        for i in 0..mean.len() {
            let sd = variance[i].sqrt();
            let acc = (0..trials)
                .filter(|_| {
                    let z: f64 = StandardNormal.sample(rng);
                    let c = mean[i] + sd * z;
                    c >= lo[i] && c <= hi[i]
                })
                .count();
            worst = worst.min(acc as f64 / trials as f64);
        }
        worst
    }

    /// Checks the shape's parameters against the dimension `n`; `key` names the component.
    pub fn check(&self, n: usize, key: &str) -> Result<(), String> {
        let vec_ok = |v: &DVector<f64>, what: &str, lo: f64, hi: f64| -> Result<(), String> {
            if v.len() != n {
                return Err(format!(
                    "{key}.{what}: expected {n} entries (one per state), found {}",
                    v.len()
                ));
            }
            if let Some(x) = v.iter().find(|x| !(x.is_finite() && **x > lo && **x <= hi)) {
                return Err(format!(
                    "{key}.{what}: {x} is not in ({lo}, {hi}] (finite, positive)"
                ));
            }
            Ok(())
        };
        if !(self.weight.is_finite() && self.weight > 0.0 && self.weight <= 1.0) {
            return Err(format!("{key}.weight: {} must lie in (0, 1]", self.weight));
        }
        match &self.shape {
            ComponentShape::Uniform => Ok(()),
            // Beyond 1e6 the beta density is a spike narrower than rounding of its mean.
            ComponentShape::Beta { a, b } => {
                vec_ok(a, "a", 0.0, 1e6)?;
                vec_ok(b, "b", 0.0, 1e6)
            }
            ComponentShape::TruncatedGaussian { mean, variance } => {
                if mean.len() != n {
                    return Err(format!(
                        "{key}.mean: expected {n} entries (one per state), found {}",
                        mean.len()
                    ));
                }
                if let Some(x) = mean.iter().find(|x| !x.is_finite()) {
                    return Err(format!("{key}.mean: {x} is not finite"));
                }
                vec_ok(variance, "variance", 0.0, f64::MAX)
            }
        }
    }
}

/// The mean of a mixture: Σ weight_c · mean_c.
pub fn mixture_mean(components: &[MixtureComponent], n: usize) -> DVector<f64> {
    components
        .iter()
        .fold(DVector::zeros(n), |acc, c| acc + c.mean() * c.weight)
}

/// E[w w'] of a mixture: Σ weight_c · E_c[w w'] (exact when each component's is).
pub fn mixture_second_moment(components: &[MixtureComponent], n: usize) -> DMatrix<f64> {
    components.iter().fold(DMatrix::zeros(n, n), |acc, c| {
        acc + c.second_moment() * c.weight
    })
}

/// Picks the component of a uniform draw `u ∈ [0, 1)` by the cumulative weights (the last
/// component takes what rounding leaves over).
pub fn pick_component(components: &[MixtureComponent], u: f64) -> usize {
    let mut acc = 0.0;
    for (i, c) in components.iter().enumerate() {
        acc += c.weight;
        if u < acc {
            return i;
        }
    }
    components.len().saturating_sub(1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn boxed(lo: f64, hi: f64) -> BoxSet {
        BoxSet::new(DVector::from_element(1, lo), DVector::from_element(1, hi)).unwrap()
    }

    /// The class of the review's finding on the centred truncated Gaussian: a box thousands of
    /// σ wide. σ = 1e-4 on [−1, 1] around a mean 0.3: E[x] = 0.3, E[x²] = 0.09 + 1e-8 to
    /// rounding (the Simpson grid alone gave E[x²] off by orders of magnitude in the variance).
    #[test]
    fn a_narrow_gaussian_component_in_a_wide_box_keeps_its_moments() {
        let (m1, m2) = truncated_normal_moments(0.3, 1e-8, -1.0, 1.0);
        assert!((m1 - 0.3).abs() < 1e-15, "{m1}");
        assert!(
            ((m2 - m1 * m1) - 1e-8).abs() < 1e-14,
            "variance {}",
            m2 - m1 * m1
        );
        // The box [μ − σ, μ + 40σ] (one-sided, to rounding): E[x] = μ + σ φ(1)/Φ(1).
        let (lo, hi) = (0.3 - 1e-4, 0.3 + 40.0 * 1e-4);
        let (m1, _) = truncated_normal_moments(0.3, 1e-8, lo, hi);
        let phi1 = (-0.5f64).exp() / (2.0 * std::f64::consts::PI).sqrt();
        let mass = 0.841_344_746_068_542_9; // Φ(1)
        assert!((m1 - (0.3 + 1e-4 * phi1 / mass)).abs() < 1e-15, "{m1}");
        // Beyond 40 σ the standardized density underflows; the peak-shifted grid answers.
        let (m1, m2) = truncated_normal_moments(0.0, 1e-8, 0.01, 0.0101);
        assert!(m1 > 0.01 && m1 < 0.0101 && m2.is_finite(), "{m1} {m2}");
    }

    /// The closed forms against sample moments (200 000 draws: 5 standard errors).
    #[test]
    fn moments_match_samples() {
        let shapes = [
            ComponentShape::Uniform,
            ComponentShape::Beta {
                a: DVector::from_element(1, 0.5),
                b: DVector::from_element(1, 0.5),
            },
            ComponentShape::Beta {
                a: DVector::from_element(1, 2.0),
                b: DVector::from_element(1, 5.0),
            },
            ComponentShape::TruncatedGaussian {
                mean: DVector::from_element(1, 0.06),
                variance: DVector::from_element(1, 0.02f64.powi(2)),
            },
        ];
        for shape in shapes {
            let c = MixtureComponent {
                weight: 1.0,
                support: boxed(-0.1, 0.1),
                shape: shape.clone(),
            };
            let (m, m2) = c.coordinate_moments()[0];
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            let mut x = DVector::zeros(1);
            let n = 200_000;
            let (mut s1, mut s2) = (0.0, 0.0);
            for _ in 0..n {
                c.sample(&mut rng, &mut x, 1_000_000);
                assert!(x[0] >= -0.1 && x[0] <= 0.1);
                s1 += x[0];
                s2 += x[0] * x[0];
            }
            let (s1, s2) = (s1 / n as f64, s2 / n as f64);
            // |x| ≤ 0.1: sd(x) ≤ 0.1, sd(x²) ≤ 0.01.
            let se = 0.1 / (n as f64).sqrt();
            assert!((s1 - m).abs() < 5.0 * se, "{shape:?}: mean {s1} vs {m}");
            assert!(
                (s2 - m2).abs() < 5.0 * 0.1 * se,
                "{shape:?}: E[x²] {s2} vs {m2}"
            );
        }
        // The arcsine law on [−0.1, 0.1]: E[x²] = 0.2² / (4 · 2) = 0.005.
        let arcsine = MixtureComponent {
            weight: 1.0,
            support: boxed(-0.1, 0.1),
            shape: ComponentShape::Beta {
                a: DVector::from_element(1, 0.5),
                b: DVector::from_element(1, 0.5),
            },
        };
        let (m, m2) = arcsine.coordinate_moments()[0];
        assert!(m.abs() < 1e-15 && (m2 - 0.005).abs() < 1e-15, "{m} {m2}");
    }

    #[test]
    fn a_symmetric_mixture_has_mean_zero_and_its_moment_sums() {
        let comp = |mu: f64| MixtureComponent {
            weight: 0.5,
            support: BoxSet::new(
                DVector::from_vec(vec![-0.1, -0.1]),
                DVector::from_vec(vec![0.1, 0.1]),
            )
            .unwrap(),
            shape: ComponentShape::TruncatedGaussian {
                mean: DVector::from_vec(vec![mu, mu]),
                variance: DVector::from_vec(vec![4e-4, 4e-4]),
            },
        };
        let cs = [comp(0.06), comp(-0.06)];
        let m = mixture_mean(&cs, 2);
        assert!(m.amax() < 1e-12, "{m}");
        let s = mixture_second_moment(&cs, 2);
        // Off the diagonal the two modes agree in sign: E[w1 w2] = m1 m2 of either mode.
        let (m1, m2) = cs[0].coordinate_moments()[0];
        assert!((s[(0, 0)] - m2).abs() < 1e-15);
        assert!((s[(0, 1)] - m1 * m1).abs() < 1e-15 && s[(0, 1)] > 0.003);
        assert_eq!(pick_component(&cs, 0.49), 0);
        assert_eq!(pick_component(&cs, 0.51), 1);
        assert_eq!(pick_component(&cs, 0.999_999_999_999), 1);
    }

    #[test]
    fn bad_parameters_are_named() {
        let c = MixtureComponent {
            weight: 1.0,
            support: boxed(-1.0, 1.0),
            shape: ComponentShape::Beta {
                a: DVector::from_element(1, 0.0),
                b: DVector::from_element(1, 1.0),
            },
        };
        let e = c.check(1, "plant.noise").unwrap_err();
        assert!(e.starts_with("plant.noise.a: 0 is not in"), "{e}");
        let c = MixtureComponent {
            weight: f64::NAN,
            ..c
        };
        assert!(c.check(1, "k").unwrap_err().starts_with("k.weight"));
    }
}
