//! Sample counts of the scenario approach with sample discarding (Campi & Garatti 2011) for
//! the one-dimensional chance-constrained programs that define η_i^w (Proposition 2).
//!
//! For the program `min η s.t. η ≥ h'e^(s)` over S samples with the k largest discarded
//! (one decision variable, so one support constraint), the violation probability V of the
//! solution satisfies `P[V > ε] ≤ Σ_{i=0}^{k} C(S,i) ε^i (1−ε)^{S−i}` — the binomial CDF at k.

/// `ln P[Bin(s, eps) ≤ k]`, stable for s up to ~1e8.
///
/// The terms t_i = C(s,i) eps^i (1−eps)^(s−i) are summed in linear scale relative to
/// t_0 = (1−eps)^s, by the ratio t_{i+1}/t_i = (s−i)/(i+1) · eps/(1−eps), with the running sum
/// and term rescaled by 2^−600 whenever the sum passes 2^600 (the scale goes into the
/// logarithm). One multiplication and one addition per term, no transcendental function but the
/// final logarithms: the sample-count searches call this thousands of times.
pub fn ln_binomial_cdf(k: usize, s: usize, eps: f64) -> f64 {
    if k >= s {
        return 0.0;
    }
    let odds = eps / (1.0 - eps);
    const BIG: f64 = 4.149515568880993e180; // 2^600
    let ln_big = 600.0 * std::f64::consts::LN_2;
    let mut term = 1.0f64;
    let mut acc = 1.0f64;
    let mut shifts = 0.0f64;
    for i in 0..k {
        term *= (s - i) as f64 / (i + 1) as f64 * odds;
        acc += term;
        if acc > BIG {
            acc /= BIG;
            term /= BIG;
            shifts += 1.0;
        }
    }
    let ln = s as f64 * (-eps).ln_1p() + shifts * ln_big + acc.ln();
    ln.min(0.0)
}

/// The largest number of samples k that may be discarded from `s` samples so that the
/// empirical solution violates with probability at most `eps` with confidence `1 − beta`;
/// `None` when even k = 0 is not enough.
pub fn max_discarded(s: usize, eps: f64, beta: f64) -> Option<usize> {
    let lb = beta.ln();
    if ln_binomial_cdf(0, s, eps) > lb {
        return None;
    }
    // The CDF is increasing in k: bisection on [0, s).
    let (mut lo, mut hi) = (0usize, s);
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if ln_binomial_cdf(mid, s, eps) <= lb {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(lo)
}

/// The smallest sample count S (searched by doubling, then bisection) such that discarding
/// `floor((1 − slack) ε S)` samples keeps the guarantee `P[V > ε] ≤ β`, i.e. the empirical
/// quantile is taken at level `1 − (1 − slack) ε`. `None` if no S ≤ `cap` works.
pub fn required_samples(eps: f64, beta: f64, slack: f64, cap: usize) -> Option<usize> {
    let ok = |s: usize| {
        let k = ((1.0 - slack) * eps * s as f64).floor() as usize;
        ln_binomial_cdf(k, s, eps) <= beta.ln()
    };
    let mut hi = 16usize;
    while !ok(hi) {
        if hi >= cap {
            return None;
        }
        hi = (hi * 2).min(cap);
    }
    let mut lo = hi / 2;
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if ok(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Some(hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdf_matches_direct_sum() {
        // Bin(10, 0.3): P[X <= 2] = 0.3827827864 (exact rational arithmetic).
        let v = ln_binomial_cdf(2, 10, 0.3).exp();
        assert!((v - 0.382_782_786_4).abs() < 1e-9, "{v}");
        assert_eq!(ln_binomial_cdf(10, 10, 0.3), 0.0);
    }

    /// The log-space sum the linear-scale recursion replaced, as the reference.
    fn ln_cdf_log_space(k: usize, s: usize, eps: f64) -> f64 {
        let (le, l1e) = (eps.ln(), (1.0 - eps).ln());
        let mut ln_term = s as f64 * l1e;
        let mut acc = ln_term;
        for i in 0..k {
            ln_term += ((s - i) as f64).ln() - ((i + 1) as f64).ln() + le - l1e;
            let (hi, lo) = if acc > ln_term {
                (acc, ln_term)
            } else {
                (ln_term, acc)
            };
            acc = hi + (lo - hi).exp().ln_1p();
        }
        acc
    }

    #[test]
    fn linear_scale_sum_matches_log_space_sum() {
        // Including sums far past 2^600 (s = 1e6, k near the mode) and tiny tails.
        for &(k, s, eps) in &[
            (0usize, 62usize, 0.2),
            (1500, 8814, 0.2),
            (1762, 8814, 0.2),
            (5000, 8814, 0.2),
            (150_000, 1_000_000, 0.2),
            (210_000, 1_000_000, 0.2),
            (3, 100_000, 1e-4),
            (40, 1_000, 0.05),
        ] {
            let a = ln_binomial_cdf(k, s, eps);
            let b = ln_cdf_log_space(k, s, eps).min(0.0);
            // Near the top (CDF ≈ 1) the log-space sum carries ~1e-9 of rounding itself.
            assert!(
                (a - b).abs() <= 1e-8 + 1e-9 * b.abs(),
                "k={k} s={s} eps={eps}: {a} vs {b}"
            );
        }
    }

    #[test]
    fn no_discard_count_is_classic_formula() {
        // k = 0: (1-eps)^S <= beta  <=>  S >= ln(beta)/ln(1-eps) = 61.9 for eps=0.2, beta=1e-6.
        assert!(max_discarded(61, 0.2, 1e-6).is_none());
        assert_eq!(max_discarded(62, 0.2, 1e-6), Some(0));
    }

    #[test]
    fn required_samples_satisfy_the_bound_and_are_minimal_nearby() {
        let s = required_samples(0.2, 1e-6, 0.1, 10_000_000).unwrap();
        let k = (0.9 * 0.2 * s as f64).floor() as usize;
        assert!(ln_binomial_cdf(k, s, 0.2) <= 1e-6f64.ln());
        // Normal approximation: 0.02 S / sqrt(0.16 S) >= 4.75 gives S ~ 9000.
        assert!(s > 5_000 && s < 15_000, "{s}");
        let k2 = max_discarded(s, 0.2, 1e-6).unwrap();
        assert!(k2 >= k);
    }
}
