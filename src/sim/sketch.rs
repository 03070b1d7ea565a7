//! Mergeable streaming quantiles (DDSketch, Masson et al. 2019) and exact sums (at any magnitude), so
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

/// A state this many times its scale (the largest |f_j / h_ji| of the state rows that bound
/// it, [`state_scales`]) marks a diverged closed loop. Relative, so that the same problem
/// stated in other units diverges alike: an absolute 1e20 (the earlier limit, also on the
/// sums) turned every mean cost of the DC-DC problem in units of 1e9 into NaN.
pub const DIVERGENCE_FACTOR: f64 = 1e20;

/// Per state i, the largest |f_j / h_ji| over the state rows h_j'x ≤ f_j with h_ji ≠ 0 and
/// f_j ≠ 0: the extent the constraints give state i, in its own units. A state no such row
/// touches gets the largest scale of the others (1 when no row has one).
pub fn state_scales(h: &nalgebra::DMatrix<f64>, f: &nalgebra::DVector<f64>) -> Vec<f64> {
    let n = h.ncols();
    let mut scales = vec![0.0f64; n];
    for j in 0..h.nrows().min(f.len()) {
        if f[j] == 0.0 || !f[j].is_finite() {
            continue;
        }
        for (i, s) in scales.iter_mut().enumerate() {
            let hji = h[(j, i)];
            if hji != 0.0 && hji.is_finite() {
                let v = (f[j] / hji).abs();
                if v.is_finite() {
                    *s = s.max(v);
                }
            }
        }
    }
    let top = scales.iter().copied().fold(0.0f64, f64::max);
    let fill = if top > 0.0 { top } else { 1.0 };
    scales
        .into_iter()
        .map(|s| if s > 0.0 { s } else { fill })
        .collect()
}

/// Bit position of 2^0 in an [`ExactSum`]: limb k holds the bits of 2^(64k − 1074) and up, so
/// the smallest subnormal f64, 2^−1074, is bit 0 and every finite f64 is an integer multiple.
const BIT_OF_ONE: i64 = 1074;
const LIMB: i128 = 1 << 64;

/// An exact sum of f64 values, at any magnitude (a sparse Kulisch accumulator: the sum as an
/// integer multiple of 2^−1074 in 64-bit limbs, only the limbs its values reach stored): the
/// result does not depend on the order of additions nor on the values' scale, so parallel
/// and sharded runs agree bit for bit, and sums of 1e-16 or of 1e12 are as exact as sums of
/// 1 (the fixed-point sum at 2^−40 this replaces read every value below 4.5e-13 as 0).
/// [`Self::value`] is the exact sum rounded once to the nearest f64. Values it cannot sum
/// (non-finite) are counted, and the sum then reads as NaN: a mean over them is not a
/// number, never a silently smaller one.
///
/// Serialized canonically as `[-]<hex>p<e>` (the sum is the hexadecimal integer times 2^e;
/// `0` for zero), with `!N` appended when N values were not summed. A plain decimal integer
/// (the fixed-point format of earlier files) reads as that integer times 2^−40.
#[derive(Debug, Clone, Default)]
pub struct ExactSum {
    /// Index of `limbs[0]`.
    base: i32,
    /// Limb values; each add puts less than 2^64 into a limb, so an i128 takes 2^63 adds
    /// before carries must be propagated (they are, when read).
    limbs: Vec<i128>,
    dropped: u64,
}

/// An [`ExactSum`] in canonical form: sign, index of the lowest limb, and the magnitude's
/// limbs (each < 2^64, lowest and highest nonzero); zero is `(false, 0, [])`.
#[derive(Debug, PartialEq, Eq)]
struct Canonical {
    negative: bool,
    base: i32,
    magnitude: Vec<u64>,
}

fn carry(limbs: &mut Vec<i128>) {
    let mut c: i128 = 0;
    for l in limbs.iter_mut() {
        let t = *l + c;
        *l = t.rem_euclid(LIMB);
        c = t.div_euclid(LIMB);
    }
    // c is the (signed) value above the last limb; it is small (|c| < 2^64 after one pass of
    // limbs below 2^127), so one more limb holds it.
    if c != 0 {
        limbs.push(c);
    }
}

impl ExactSum {
    /// Adds `v · 2^(bit − 1074)`, |v| < 2^64, bit ≥ 0.
    fn add_piece(&mut self, v: i128, bit: i64) {
        if v == 0 {
            return;
        }
        let k = (bit / 64) as i32;
        let shifted = v << (bit % 64);
        let lo = shifted.rem_euclid(LIMB);
        let hi = shifted.div_euclid(LIMB);
        self.add_limb(k, lo);
        self.add_limb(k + 1, hi);
    }

    fn add_limb(&mut self, k: i32, v: i128) {
        if v == 0 {
            return;
        }
        if self.limbs.is_empty() {
            self.base = k;
            self.limbs.push(v);
            return;
        }
        if k < self.base {
            let grow = (self.base - k) as usize;
            self.limbs.splice(0..0, std::iter::repeat_n(0, grow));
            self.base = k;
        }
        let i = (k - self.base) as usize;
        if i >= self.limbs.len() {
            self.limbs.resize(i + 1, 0);
        }
        self.limbs[i] += v;
    }

    fn canonical(&self) -> Canonical {
        let mut limbs = self.limbs.clone();
        carry(&mut limbs);
        let negative = limbs.last().is_some_and(|&t| t < 0);
        if negative {
            limbs.iter_mut().for_each(|l| *l = -*l);
            carry(&mut limbs);
        }
        let mut base = self.base;
        let first = limbs.iter().position(|&l| l != 0);
        let Some(first) = first else {
            return Canonical {
                negative: false,
                base: 0,
                magnitude: Vec::new(),
            };
        };
        let last = limbs.iter().rposition(|&l| l != 0).unwrap_or(first);
        base += first as i32;
        let magnitude = limbs[first..=last].iter().map(|&l| l as u64).collect();
        Canonical {
            negative,
            base,
            magnitude,
        }
    }

    /// Adds a value; one it does not sum is counted instead (see the type's doc).
    pub fn add(&mut self, x: f64) {
        if !x.is_finite() {
            self.dropped = self.dropped.saturating_add(1);
            return;
        }
        if x == 0.0 {
            return;
        }
        let bits = x.to_bits();
        let exp = ((bits >> 52) & 0x7ff) as i64;
        let frac = (bits & ((1u64 << 52) - 1)) as i128;
        // x = ±m · 2^(e − 1074) with e = bit position of m's lowest bit.
        let (m, bit) = if exp == 0 {
            (frac, 0)
        } else {
            (frac | (1i128 << 52), exp - 1)
        };
        let m = if x < 0.0 { -m } else { m };
        self.add_piece(m, bit);
    }

    /// Adds another sum.
    pub fn merge(&mut self, other: &Self) {
        for (i, &l) in other.limbs.iter().enumerate() {
            // Split so that each limb still receives less than 2^64 per operation.
            let k = other.base + i as i32;
            self.add_limb(k, l.rem_euclid(LIMB));
            self.add_limb(k + 1, l.div_euclid(LIMB));
        }
        self.dropped = self.dropped.saturating_add(other.dropped);
    }

    /// The sum rounded to the nearest f64: NaN when some value was not summed.
    pub fn value(&self) -> f64 {
        if self.dropped > 0 {
            return f64::NAN;
        }
        let c = self.canonical();
        let Some(&top) = c.magnitude.last() else {
            return 0.0;
        };
        let len = c.magnitude.len();
        // The top 128 bits, with any lower bit as a sticky bit: `u128 as f64` rounds to
        // nearest, and with at least 65 significant bits the sticky bit only breaks ties.
        let (mant, low_limb) = if len >= 2 {
            let mut m = ((top as u128) << 64) | c.magnitude[len - 2] as u128;
            if c.magnitude[..len - 2].iter().any(|&l| l != 0) {
                m |= 1;
            }
            (m, c.base as i64 + len as i64 - 2)
        } else {
            (top as u128, c.base as i64)
        };
        let mut v = mant as f64;
        // Scale by 2^(64·low_limb − 1074) in steps that stay in range.
        let mut e = 64 * low_limb - BIT_OF_ONE;
        while e != 0 {
            let step = e.clamp(-1000, 1000);
            v *= 2f64.powi(step as i32);
            e -= step;
        }
        if c.negative {
            -v
        } else {
            v
        }
    }

    /// How many values were not summed.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

impl PartialEq for ExactSum {
    fn eq(&self, other: &Self) -> bool {
        self.dropped == other.dropped && self.canonical() == other.canonical()
    }
}

impl Eq for ExactSum {}

impl Serialize for ExactSum {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let c = self.canonical();
        let mut text = String::new();
        match c.magnitude.split_last() {
            None => text.push('0'),
            Some((top, rest)) => {
                if c.negative {
                    text.push('-');
                }
                text.push_str(&format!("{top:x}"));
                for l in rest.iter().rev() {
                    text.push_str(&format!("{l:016x}"));
                }
                text.push_str(&format!("p{}", 64 * c.base as i64 - BIT_OF_ONE));
            }
        }
        if self.dropped > 0 {
            text.push_str(&format!("!{}", self.dropped));
        }
        s.serialize_str(&text)
    }
}

impl<'de> Deserialize<'de> for ExactSum {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let text = String::deserialize(d)?;
        let (sum, dropped) = match text.split_once('!') {
            Some((a, b)) => (a, b.parse().map_err(D::Error::custom)?),
            None => (text.as_str(), 0),
        };
        let mut out = ExactSum {
            dropped,
            ..Default::default()
        };
        match sum.split_once('p') {
            // The fixed-point format: an integer count of 2^−40.
            None => {
                let v: i128 = sum.parse().map_err(D::Error::custom)?;
                let bit = BIT_OF_ONE - 40;
                out.add_piece(v.rem_euclid(LIMB), bit);
                out.add_piece(v.div_euclid(LIMB), bit + 64);
            }
            Some((digits, exp)) => {
                let exp: i64 = exp.parse().map_err(D::Error::custom)?;
                let (negative, digits) = match digits.strip_prefix('-') {
                    Some(rest) => (true, rest),
                    None => (false, digits),
                };
                let bit = exp + BIT_OF_ONE;
                if bit < 0 || bit % 64 != 0 || bit > 64 * 64 || digits.is_empty() {
                    return Err(D::Error::custom(format!("not an exact sum: \"{text}\"")));
                }
                let bytes = digits.as_bytes();
                let mut end = bytes.len();
                let mut k = bit / 64;
                while end > 0 {
                    let start = end.saturating_sub(16);
                    let chunk =
                        std::str::from_utf8(&bytes[start..end]).map_err(D::Error::custom)?;
                    let limb = u64::from_str_radix(chunk, 16).map_err(D::Error::custom)? as i128;
                    out.add_limb(k as i32, if negative { -limb } else { limb });
                    k += 1;
                    end = start;
                }
            }
        }
        Ok(out)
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
            let (mut f1, mut f2, mut f3) = (ExactSum::default(), ExactSum::default(), ExactSum::default());
            for x in &a { f1.add(*x); f3.add(*x); }
            for x in &b { f2.add(*x); f3.add(*x); }
            f1.merge(&f2);
            prop_assert_eq!(&f1, &f3);
            prop_assert_eq!(f1.value().to_bits(), f3.value().to_bits());
        }

        /// The sum is exact at any scale: s·v summed equals s times v summed, for s a power of
        /// two (so that s·v is exact), from 2^-1000 to 2^1000.
        #[test]
        fn exact_sum_is_scale_free(v in proptest::collection::vec(-5.0f64..5.0, 1..50), e in -1000i32..1000) {
            let s = 2f64.powi(e);
            let (mut a, mut b) = (ExactSum::default(), ExactSum::default());
            for x in &v { a.add(*x); b.add(*x * s); }
            prop_assert_eq!(b.value(), a.value() * s);
        }
    }

    fn sum(values: &[f64]) -> ExactSum {
        let mut s = ExactSum::default();
        values.iter().for_each(|v| s.add(*v));
        s
    }

    /// Cancellation and tiny values: what naive and fixed-point sums lose.
    #[test]
    fn exact_sum_keeps_every_digit() {
        assert_eq!(sum(&[1e16, 1.0, -1e16]).value(), 1.0);
        // Exactly 100·x, rounded once.
        assert_eq!(sum(&[3.8e-18; 100]).value(), 100.0 * 3.8e-18);
        let x = 2.5e-9;
        assert_eq!(sum(&[x; 100]).value() / 100.0, x);
        // The doubles nearest 0.1, 0.2 and 0.3 sum to exactly 2^-55 (a naive sum says 2^-54).
        assert_eq!(sum(&[0.1, 0.2, -0.3]).value(), 2f64.powi(-55));
        assert_eq!(
            sum(&[f64::MIN_POSITIVE / 4.0, -f64::MIN_POSITIVE / 8.0]).value(),
            f64::MIN_POSITIVE / 8.0
        );
        assert_eq!(sum(&[-1e19, -5e18]).value(), -1.5e19);
        assert_eq!(sum(&[]).value(), 0.0);
        assert!(sum(&[1.0, f64::NAN]).value().is_nan());
    }

    /// Serialization round-trips, is canonical (equal sums, equal text), and reads the
    /// fixed-point strings of earlier files.
    #[test]
    fn exact_sum_text() {
        for values in [
            vec![],
            vec![2.5],
            vec![-1e-300, 3.0],
            vec![1e19, -1e-19],
            vec![-7.0],
        ] {
            let s = sum(&values);
            let text = serde_json::to_string(&s).unwrap();
            let back: ExactSum = serde_json::from_str(&text).unwrap();
            assert_eq!(back, s, "{text}");
            assert_eq!(serde_json::to_string(&back).unwrap(), text);
        }
        let (a, b) = (sum(&[1.0, 2.0, -0.5]), sum(&[-0.5, 2.0, 1.0]));
        assert_eq!(
            serde_json::to_string(&a).unwrap(),
            serde_json::to_string(&b).unwrap()
        );
        // 2.5 = 5 · 2^49 · 2^-50, limb 16 of 2^-1074.
        assert_eq!(
            serde_json::to_string(&sum(&[2.5])).unwrap(),
            "\"a000000000000p-50\""
        );
        let old: ExactSum = serde_json::from_str("\"2748779069440\"").unwrap();
        assert_eq!(old.value(), 2.5);
        let old: ExactSum = serde_json::from_str("\"-1099511627776!2\"").unwrap();
        assert_eq!(old.dropped(), 2);
        assert!(serde_json::from_str::<ExactSum>("\"1p-3\"").is_err());
    }
}
