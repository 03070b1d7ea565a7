//! η^w, μ^w from data: quantile bounds from disjoint blocks of a measured disturbance sequence
//! (`[uncertainty.stochastic] tightening = "blocks"`), valid for the true, unknown law.
//!
//! The premise: the samples w_1, …, w_M are independent draws of the law the plant's w has (the
//! residuals of an identification, in time order). The error at step i of the tubes is
//! e_i = Σ_{t<i} Φ^t w_t; over the disjoint blocks b = 0, …, ⌊M/i⌋ − 1,
//! Y_b = Σ_{t<i} r_j'Φ^t w_{bi+t} are ⌊M/i⌋ independent draws of r_j'e_i. Their order
//! statistic Y_(s−k), k = the largest count with P[Bin(s, ε) ≤ k] ≤ β (the scenario count of
//! one decision variable, [`max_discarded`]), is at least the true (1 − ε)-quantile of r_j'e_i
//! with probability at least 1 − β over the data: it falls below only if s − k or more of the s
//! draws fall below that quantile, an event of probability at most P[Bin(s, 1 − ε) ≥ s − k].
//! No distribution is assumed, only independence. Steps with too few blocks for that bound are
//! covered from the last step that has enough, by the sure bound Σ σ_W(Φ'^t r_j) of what the
//! later steps add (as the scenario method does beyond L).

use nalgebra::{DMatrix, DVector};

use super::scenario_count::max_discarded;
use super::TighteningError;

/// The block quantiles of one design.
#[derive(Debug, Clone)]
pub(crate) struct BlockQuantiles {
    /// η_i^w (rows of `rows`) for i = 0..=sampled (index i; i = 0 is zero).
    pub per_step: Vec<DVector<f64>>,
    /// The discards of step 1, per row.
    pub discarded: Vec<usize>,
}

/// The quantile bounds of r_j'e_i for i = 1..=`steps` (fewer when the later steps have too few
/// blocks: the result holds the steps that have enough). `rows` are the directions r_j' (one
/// per row), `eps` their ε_j, `samples` the sequence (n × M, in order), `key(j)` the scenario
/// key of row j's ε for errors.
///
/// # Errors
/// [`TighteningError::TooFewBlocks`] when even step 1 (one sample per block) has too few
/// samples for the bound at ε_j and β.
pub(crate) fn block_quantiles(
    phi: &DMatrix<f64>,
    rows: &DMatrix<f64>,
    eps: &[f64],
    beta: f64,
    samples: &DMatrix<f64>,
    steps: usize,
    key: impl Fn(usize) -> String,
) -> Result<BlockQuantiles, TighteningError> {
    let nr = rows.nrows();
    let m = samples.ncols();
    // r_j'Φ^t w for every sample and t < steps: proj[t] is nr × M.
    let mut proj: Vec<DMatrix<f64>> = Vec::with_capacity(steps);
    let mut dirs = rows.clone();
    for _ in 0..steps {
        proj.push(&dirs * samples);
        dirs = &dirs * phi;
    }
    let mut per_step = vec![DVector::zeros(nr)];
    let mut first_discards = Vec::new();
    let mut buf = Vec::with_capacity(m);
    for i in 1..=steps {
        let s = m / i;
        let discards: Option<Vec<usize>> = eps.iter().map(|&e| max_discarded(s, e, beta)).collect();
        let Some(discards) = discards else {
            if i == 1 {
                let (j, &e) = eps
                    .iter()
                    .enumerate()
                    .find(|(_, &e)| max_discarded(m, e, beta).is_none())
                    .unwrap_or((0, &eps[0]));
                return Err(TighteningError::TooFewBlocks {
                    key: key(j),
                    eps: e,
                    beta,
                    samples: m,
                    // (1 − ε)^s ≤ β: the fewest draws for which the largest one is a bound.
                    minimum: (beta.ln() / (-e).ln_1p()).ceil() as usize,
                });
            }
            break;
        };
        let mut q = DVector::zeros(nr);
        for j in 0..nr {
            buf.clear();
            for b in 0..s {
                let mut y = 0.0;
                for (t, p) in proj.iter().enumerate().take(i) {
                    y += p[(j, b * i + t)];
                }
                buf.push(y);
            }
            let idx = s - 1 - discards[j];
            q[j] = *buf.select_nth_unstable_by(idx, |a, b| a.total_cmp(b)).1;
        }
        if i == 1 {
            first_discards = discards;
        }
        per_step.push(q);
    }
    Ok(BlockQuantiles {
        per_step,
        discarded: first_discards,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The bound covers the true quantile with the stated confidence: over many data sets of
    /// a uniform w on ±1 (scalar, Φ = 0.5), the step-1 and step-2 bounds fall below the exact
    /// quantiles about as often as β allows (here β = 0.05, so the count is checked against a
    /// binomial bound at that rate), and they are close to them (the data are plentiful).
    #[test]
    fn block_bounds_cover_the_true_quantile_at_the_stated_rate() {
        let phi = DMatrix::from_element(1, 1, 0.5);
        let rows = DMatrix::from_element(1, 1, 1.0);
        let eps = [0.2];
        let beta = 0.05;
        // Exact quantiles: w ~ U(−1, 1): q1 = 0.6. Step 2: w_0 + 0.5 w_1 has a trapezoidal
        // density on [−1.5, 1.5], 1/2 on [−0.5, 0.5] and (1.5 − y)/2 beyond, so
        // P[> y] = (1.5 − y)²/4 for y ∈ [0.5, 1.5]: 0.2 at y = 1.5 − √0.8.
        let q = [0.6, 1.5 - 0.8f64.sqrt()];
        let trials = 400;
        let mut below = [0usize; 2];
        for seed in 0..trials {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let data = DMatrix::from_fn(1, 4000, |_, _| rng.random_range(-1.0..1.0));
            let b = block_quantiles(&phi, &rows, &eps, beta, &data, 2, |_| "e".into()).unwrap();
            assert_eq!(b.per_step.len(), 3);
            for i in 0..2 {
                let v = b.per_step[i + 1][0];
                assert!((v - q[i]).abs() < 0.1, "step {}: {v} vs {}", i + 1, q[i]);
                below[i] += usize::from(v < q[i]);
            }
        }
        // Bin(400, 0.05): mean 20, sd 4.4; 40 is beyond 4.5 sd.
        for (i, &c) in below.iter().enumerate() {
            assert!(
                c <= 40,
                "step {}: {c}/{trials} bounds below the quantile",
                i + 1
            );
        }
    }

    /// The blocks are disjoint: step i uses ⌊M/i⌋ of them; a step without enough blocks ends
    /// the sampled steps, and step 1 without enough samples is an error naming the row.
    #[test]
    fn too_few_blocks_end_the_steps_and_too_few_samples_are_an_error() {
        let phi = DMatrix::from_element(1, 1, 0.5);
        let rows = DMatrix::from_element(1, 1, 1.0);
        // ln(1e-6)/ln(0.8) = 61.9: 62 draws at least for any bound at ε = 0.2, β = 1e-6.
        let data = DMatrix::from_fn(1, 130, |_, k| ((k * 37) % 130) as f64 / 65.0 - 1.0);
        let b = block_quantiles(&phi, &rows, &[0.2], 1e-6, &data, 5, |_| "e".into()).unwrap();
        assert_eq!(
            b.per_step.len(),
            3,
            "steps 1 (130 blocks) and 2 (65), not 3 (43)"
        );
        let few = DMatrix::from_element(1, 61, 0.0);
        let err =
            block_quantiles(&phi, &rows, &[0.2], 1e-6, &few, 5, |_| "the.key".into()).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("the.key") && text.contains("62"), "{text}");
    }
}
