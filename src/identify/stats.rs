//! The distributions behind the intervals and tests of identification: normal, Student t and
//! chi-square quantiles, the normal CDF, and the scenario approach's sample bound.
//!
//! Closed forms and classical expansions, accurate far beyond what a confidence level needs
//! (each function states its error), so that no statistics crate is needed.

/// The standard normal CDF Φ(z) (through `erfc`, relative error below 1.2e-7).
pub fn normal_cdf(z: f64) -> f64 {
    0.5 * erfc(-z / std::f64::consts::SQRT_2)
}

/// The complementary error function (Numerical Recipes' Chebyshev fit, fractional error below
/// 1.2e-7 everywhere).
pub fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

/// The standard normal quantile Φ⁻¹(p) for p in (0, 1) (Acklam's rational approximation,
/// relative error below 1.2e-9). NaN outside (0, 1).
pub fn normal_quantile(p: f64) -> f64 {
    if !(p > 0.0 && p < 1.0) {
        return f64::NAN;
    }
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    const LOW: f64 = 0.024_25;
    if p < LOW {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - LOW {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// `P[|T| ≤ t]` for Student's t with `dof` ≥ 1 degrees of freedom and t ≥ 0: the finite series
/// of Abramowitz & Stegun 26.7.3–26.7.4 in θ = atan(t/√ν) (exact up to rounding).
pub fn student_t_central(t: f64, dof: usize) -> f64 {
    let th = (t / (dof as f64).sqrt()).atan();
    let (s, c) = th.sin_cos();
    let c2 = c * c;
    if dof % 2 == 1 {
        if dof == 1 {
            return 2.0 * th / std::f64::consts::PI;
        }
        // θ + sinθ (cosθ + 2/3 cos³θ + … + (2·4⋯(ν−3))/(1·3⋯(ν−2)) cos^(ν−2)θ)
        let (mut term, mut sum) = (c, c);
        let mut k = 2;
        while k + 1 < dof {
            term *= c2 * k as f64 / (k + 1) as f64;
            sum += term;
            k += 2;
        }
        2.0 / std::f64::consts::PI * (th + s * sum)
    } else {
        // sinθ (1 + 1/2 cos²θ + (1·3)/(2·4) cos⁴θ + … )
        let (mut term, mut sum) = (1.0, 1.0);
        let mut k = 1;
        while k + 1 < dof {
            term *= c2 * k as f64 / (k + 1) as f64;
            sum += term;
            k += 2;
        }
        s * sum
    }
}

/// The quantile of Student's t with `dof` degrees of freedom at probability p in (0, 1). Below
/// 1000 degrees of freedom, by bisection on the exact [`student_t_central`] (to 1e-12
/// relative); from 1000 on, the expansion of Abramowitz & Stegun 26.7.5 in 1/ν (its error
/// there is below 1e-12 relative at p = 0.9995, less than that of Φ⁻¹ it starts from).
pub fn student_t_quantile(p: f64, dof: usize) -> f64 {
    if !(p > 0.0 && p < 1.0) || dof == 0 {
        return f64::NAN;
    }
    if p < 0.5 {
        return -student_t_quantile(1.0 - p, dof);
    }
    if dof < 1000 {
        let target = 2.0 * p - 1.0;
        let mut hi = 1.0;
        while student_t_central(hi, dof) < target && hi < 1e300 {
            hi *= 2.0;
        }
        let mut lo = 0.0;
        while hi - lo > 1e-12 * hi {
            let mid = 0.5 * (lo + hi);
            if student_t_central(mid, dof) < target {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        return 0.5 * (lo + hi);
    }
    let z = normal_quantile(p);
    let v = dof as f64;
    let z2 = z * z;
    let g1 = (z2 + 1.0) * z / 4.0;
    let g2 = ((5.0 * z2 + 16.0) * z2 + 3.0) * z / 96.0;
    let g3 = (((3.0 * z2 + 19.0) * z2 + 17.0) * z2 - 15.0) * z / 384.0;
    let g4 = ((((79.0 * z2 + 776.0) * z2 + 1482.0) * z2 - 1920.0) * z2 - 945.0) * z / 92160.0;
    z + g1 / v + g2 / (v * v) + g3 / (v * v * v) + g4 / (v * v * v * v)
}

/// The chi-square quantile with `dof` degrees of freedom at probability p (Wilson–Hilferty,
/// relative error below 1 % for dof ≥ 3 at the 0.99 level, which is how it is used: a
/// critical value for the Ljung–Box statistic).
pub fn chi_square_quantile(p: f64, dof: usize) -> f64 {
    let k = dof as f64;
    let z = normal_quantile(p);
    let c = 2.0 / (9.0 * k);
    k * (1.0 - c + z * c.sqrt()).powi(3)
}

/// The scenario approach's violation level (Campi & Garatti 2008): the smallest ε such that
/// a convex program with `decisions` variables, fitted to `samples` i.i.d. samples, violates
/// a fresh sample with probability above ε with confidence at most `beta`, that is
/// `Σ_{i<decisions} C(N, i) ε^i (1 − ε)^(N − i) ≤ β`. Found by bisection (to 1e-12); 1 when
/// there are not more samples than decisions.
pub fn scenario_violation_level(samples: usize, decisions: usize, beta: f64) -> f64 {
    if samples <= decisions || !(beta > 0.0 && beta < 1.0) {
        return 1.0;
    }
    let n = samples as f64;
    // ln C(N, i) incrementally; the binomial tail is decreasing in ε.
    let tail = |eps: f64| -> f64 {
        let (le, l1) = (eps.ln(), (-eps).ln_1p());
        let mut ln_c = 0.0;
        let mut sum = 0.0;
        for i in 0..decisions {
            if i > 0 {
                ln_c += (n - (i as f64 - 1.0)).ln() - (i as f64).ln();
            }
            sum += (ln_c + i as f64 * le + (n - i as f64) * l1).exp();
        }
        sum
    };
    let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
    while hi - lo > 1e-12 {
        let mid = 0.5 * (lo + hi);
        if mid > 0.0 && tail(mid) <= beta {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_match_tables() {
        // Reference values: scipy.stats (norm.ppf, chi2.ppf, t.ppf at 1 and 2 degrees of freedom) and
        // high-resolution quadrature of the t density (the other t quantiles).
        assert!((normal_quantile(0.975) - 1.959_963_984_540_054).abs() < 1e-8);
        assert!((normal_quantile(0.0005) + 3.290_526_731_491_926).abs() < 1e-7);
        assert!((normal_cdf(1.959_963_984_540_054) - 0.975).abs() < 1e-7);
        assert!((student_t_quantile(0.975, 1) - 12.706_204_736_174_7).abs() < 1e-9);
        assert!((student_t_quantile(0.975, 2) - 4.302_652_729_749_464).abs() < 1e-9);
        assert!((student_t_quantile(0.975, 10) - 2.228_138_851_986_274).abs() < 1e-9);
        assert!((student_t_quantile(0.9995, 3) - 12.923_978_636_688_6).abs() < 1e-8);
        assert!((student_t_quantile(0.9995, 30) - 3.645_958_635_002_5).abs() < 1e-8);
        assert!((student_t_quantile(0.9995, 100) - 3.390_491_311_115_1).abs() < 1e-8);
        // Either side of the switch to the expansion: continuous to the expansion's accuracy.
        let (a, b) = (
            student_t_quantile(0.9995, 999),
            student_t_quantile(0.9995, 1000),
        );
        assert!(a > b && a - b < 1e-5, "{a} {b}");
        assert!((student_t_quantile(0.025, 4) + 2.776_445_105_197_799).abs() < 1e-9);
        assert!((chi_square_quantile(0.99, 20) - 37.566_234_786_625_1).abs() / 37.57 < 0.01);
        assert!(normal_quantile(0.0).is_nan() && student_t_quantile(1.0, 4).is_nan());
    }

    #[test]
    fn scenario_level_solves_the_binomial_tail() {
        // One decision variable: (1 − ε)^N = β, ε = 1 − β^(1/N).
        let e = scenario_violation_level(1000, 1, 1e-6);
        assert!((e - (1.0 - 1e-6_f64.powf(1.0 / 1000.0))).abs() < 1e-9);
        // More decisions, larger ε; more samples, smaller ε.
        assert!(scenario_violation_level(1000, 4, 1e-6) > e);
        assert!(
            scenario_violation_level(10_000, 4, 1e-6) < scenario_violation_level(1000, 4, 1e-6)
        );
        assert_eq!(scenario_violation_level(3, 3, 1e-6), 1.0);
    }
}
