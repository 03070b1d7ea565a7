//! Mergeable streaming quantiles (DDSketch, Masson et al. 2019) and exact fixed-point sums, so
//! that Monte Carlo statistics use memory independent of the number of realizations, do not
//! depend on how realizations are grouped (threads, shards), and merge exactly.

use serde::{Deserialize, Serialize};

/// Relative accuracy of [`QuantileSketch`]: a reported quantile q̂ of a value q satisfies
/// |q̂ − q| ≤ α|q| (for |q| ≥ [`SKETCH_FLOOR`]).
pub const SKETCH_ALPHA: f64 = 0.005;
/// Magnitudes below this are counted as zero.
pub const SKETCH_FLOOR: f64 = 1e-9;

/// A DDSketch with buckets `⌈log_γ |x|⌉`, γ = (1 + α)/(1 − α), for each sign, and a zero bucket.
/// Counts are integers, so merging is exact and associative.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct QuantileSketch {
    pos_offset: i32,
    pos: Vec<u64>,
    neg_offset: i32,
    neg: Vec<u64>,
    zero: u64,
    count: u64,
}

fn ln_gamma() -> f64 {
    ((1.0 + SKETCH_ALPHA) / (1.0 - SKETCH_ALPHA)).ln()
}

fn bucket(v: f64) -> i32 {
    (v.ln() / ln_gamma()).ceil() as i32
}

fn add_to(buckets: &mut Vec<u64>, offset: &mut i32, idx: i32, n: u64) {
    if buckets.is_empty() {
        *offset = idx;
        buckets.push(n);
        return;
    }
    if idx < *offset {
        let grow = (*offset - idx) as usize;
        let mut v = vec![0u64; grow];
        v.extend_from_slice(buckets);
        *buckets = v;
        *offset = idx;
    }
    let pos = (idx - *offset) as usize;
    if pos >= buckets.len() {
        buckets.resize(pos + 1, 0);
    }
    buckets[pos] += n;
}

impl QuantileSketch {
    /// Adds a value (non-finite values are ignored).
    pub fn add(&mut self, x: f64) {
        if !x.is_finite() {
            return;
        }
        self.count += 1;
        if x.abs() < SKETCH_FLOOR {
            self.zero += 1;
        } else if x > 0.0 {
            add_to(&mut self.pos, &mut self.pos_offset, bucket(x), 1);
        } else {
            add_to(&mut self.neg, &mut self.neg_offset, bucket(-x), 1);
        }
    }

    /// Adds every value counted by `other`.
    pub fn merge(&mut self, other: &Self) {
        self.count += other.count;
        self.zero += other.zero;
        for (i, c) in other.pos.iter().enumerate() {
            if *c > 0 {
                add_to(
                    &mut self.pos,
                    &mut self.pos_offset,
                    other.pos_offset + i as i32,
                    *c,
                );
            }
        }
        for (i, c) in other.neg.iter().enumerate() {
            if *c > 0 {
                add_to(
                    &mut self.neg,
                    &mut self.neg_offset,
                    other.neg_offset + i as i32,
                    *c,
                );
            }
        }
    }

    /// Number of values.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The q-quantile (0 ≤ q ≤ 1), as the representative 2γ^i/(γ + 1) of the bucket holding the
    /// value of rank ⌊q (count − 1)⌋; NaN when empty.
    pub fn quantile(&self, q: f64) -> f64 {
        if self.count == 0 {
            return f64::NAN;
        }
        let rank = (q.clamp(0.0, 1.0) * (self.count - 1) as f64).floor() as u64;
        let g = ln_gamma().exp();
        let value = |idx: i32| 2.0 * g.powi(idx) / (g + 1.0);
        let mut seen = 0u64;
        // Negative values from the most negative up: largest |x| first.
        for (i, c) in self.neg.iter().enumerate().rev() {
            seen += c;
            if seen > rank {
                return -value(self.neg_offset + i as i32);
            }
        }
        seen += self.zero;
        if seen > rank {
            return 0.0;
        }
        for (i, c) in self.pos.iter().enumerate() {
            seen += c;
            if seen > rank {
                return value(self.pos_offset + i as i32);
            }
        }
        f64::NAN
    }
}

/// Resolution of [`FixedSum`]: values are rounded to multiples of 2^-40 (about 9.1e-13).
pub const FIXED_SCALE: f64 = 1_099_511_627_776.0;

/// The largest magnitude a [`FixedSum`] adds exactly (2^87 / 2^40 ≈ 1.4e14 would overflow only
/// after ~1e9 such values; 1e20 · 2^40 ≈ 1.1e32 < i128::MAX / 1e6).
pub const FIXED_SUM_LIMIT: f64 = 1e20;

/// An exact sum of values rounded to multiples of 2^-40, in 128-bit integers: the result does not
/// depend on the order of additions, so parallel and sharded runs agree bit for bit. Values it
/// cannot hold (non-finite, or of magnitude ≥ [`FIXED_SUM_LIMIT`]) are counted, and the sum
/// then reads as NaN: a mean over them is not a number, never a silently smaller one.
///
/// Serialized as the decimal string of the integer sum, with `!N` appended when N values were
/// not held (the plain string of earlier files reads as N = 0).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FixedSum {
    sum: i128,
    dropped: u64,
}

impl Serialize for FixedSum {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        if self.dropped == 0 {
            s.serialize_str(&self.sum.to_string())
        } else {
            s.serialize_str(&format!("{}!{}", self.sum, self.dropped))
        }
    }
}

impl<'de> Deserialize<'de> for FixedSum {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        let (sum, dropped) = match text.split_once('!') {
            Some((a, b)) => (a, b.parse().map_err(serde::de::Error::custom)?),
            None => (text.as_str(), 0),
        };
        Ok(Self {
            sum: sum.parse().map_err(serde::de::Error::custom)?,
            dropped,
        })
    }
}

impl FixedSum {
    /// Adds a value; one it cannot hold is counted instead (see the type's doc).
    pub fn add(&mut self, x: f64) {
        if x.is_finite() && x.abs() < FIXED_SUM_LIMIT {
            self.sum = self.sum.saturating_add((x * FIXED_SCALE).round() as i128);
        } else {
            self.dropped = self.dropped.saturating_add(1);
        }
    }
    /// Adds another sum.
    pub fn merge(&mut self, other: &Self) {
        self.sum = self.sum.saturating_add(other.sum);
        self.dropped = self.dropped.saturating_add(other.dropped);
    }
    /// The sum as a float: NaN when some value could not be held.
    pub fn value(&self) -> f64 {
        if self.dropped > 0 {
            f64::NAN
        } else {
            self.sum as f64 / FIXED_SCALE
        }
    }
    /// How many values were not held.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn quantiles_within_relative_accuracy(v in proptest::collection::vec(-100.0f64..100.0, 1..400), q in 0.0f64..1.0) {
            let mut s = QuantileSketch::default();
            for x in &v { s.add(*x); }
            let mut sorted = v.clone();
            sorted.sort_by(|a, b| a.total_cmp(b));
            let exact = sorted[(q * (sorted.len() - 1) as f64).floor() as usize];
            let est = s.quantile(q);
            prop_assert!((est - exact).abs() <= SKETCH_ALPHA * exact.abs() + SKETCH_FLOOR, "{est} vs {exact}");
        }

        #[test]
        fn merge_equals_single_sketch(a in proptest::collection::vec(-5.0f64..5.0, 0..100), b in proptest::collection::vec(-5.0f64..50.0, 0..100)) {
            let mut whole = QuantileSketch::default();
            let (mut sa, mut sb) = (QuantileSketch::default(), QuantileSketch::default());
            for x in &a { whole.add(*x); sa.add(*x); }
            for x in &b { whole.add(*x); sb.add(*x); }
            sa.merge(&sb);
            for q in [0.0, 0.05, 0.5, 0.95, 1.0] {
                prop_assert_eq!(sa.quantile(q).to_bits(), whole.quantile(q).to_bits());
            }
            let (mut f1, mut f2, mut f3) = (FixedSum::default(), FixedSum::default(), FixedSum::default());
            for x in &a { f1.add(*x); f3.add(*x); }
            for x in &b { f2.add(*x); f3.add(*x); }
            f1.merge(&f2);
            prop_assert_eq!(f1, f3);
        }
    }
}
