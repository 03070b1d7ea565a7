//! Numbers in messages: readable at every magnitude.
//!
//! Rust's `{}` never switches to exponent notation, so `1e-308` prints as 308 digits and `1e300`
//! as 301. Every number a message shows goes through [`Num`], which keeps the plain form for
//! ordinary magnitudes and switches to the shortest exponent form outside them.

use std::fmt;

/// Plain notation is used for magnitudes in `[PLAIN_MIN, PLAIN_MAX)` (and for zero).
const PLAIN_MIN: f64 = 1e-4;
/// See [`PLAIN_MIN`].
const PLAIN_MAX: f64 = 1e9;

/// A number formatted for a message: `{}` gives the shortest form that reads back as the same
/// number (`0.75`, `2.5e300`, `1e-308`); a precision (`{:.4}`) gives that many digits after the
/// point in either notation. NaN and infinities print as `NaN`, `inf`, `-inf`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Num(pub f64);

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let x = self.0;
        let plain = !x.is_finite() || x == 0.0 || (PLAIN_MIN..PLAIN_MAX).contains(&x.abs());
        match (plain, f.precision()) {
            (true, Some(p)) => write!(f, "{x:.p$}"),
            (true, None) => write!(f, "{x}"),
            (false, Some(p)) => write!(f, "{x:.p$e}"),
            (false, None) => write!(f, "{x:e}"),
        }
    }
}

/// A vector of numbers for a message: `[0.1, 2e-300]`.
#[derive(Debug, Clone, Copy)]
pub struct Nums<'a>(pub &'a [f64]);

impl fmt::Display for Nums<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("[")?;
        for (i, &x) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            match f.precision() {
                Some(p) => write!(f, "{:.p$}", Num(x))?,
                None => write!(f, "{}", Num(x))?,
            }
        }
        f.write_str("]")
    }
}

/// Numbers rounded to `digits` significant digits and written as [`Num`] writes them
/// (`[0.10225, -2.6e-5]`): what a report for a reader prints, where `{:?}` of a `Vec<f64>`
/// printed 17 digits. A vector as `[a, b]`; rows of a matrix as `[[..], [..]]`
/// through [`SigRows`].
#[derive(Debug, Clone, Copy)]
pub struct SigNums<'a>(pub &'a [f64], pub usize);

/// `x` rounded to `digits` significant digits (non-finite and 0 unchanged).
pub fn round_significant(x: f64, digits: usize) -> f64 {
    if !x.is_finite() || x == 0.0 {
        return x;
    }
    let d = digits.clamp(1, 17);
    format!("{x:.*e}", d - 1).parse().unwrap_or(x)
}

impl fmt::Display for SigNums<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("[")?;
        for (i, &x) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            write!(f, "{}", Num(round_significant(x, self.1)))?;
        }
        f.write_str("]")
    }
}

/// The rows of a matrix (as `Vec<Vec<f64>>`) through [`SigNums`].
#[derive(Debug, Clone, Copy)]
pub struct SigRows<'a>(pub &'a [Vec<f64>], pub usize);

impl fmt::Display for SigRows<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("[")?;
        for (i, row) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            write!(f, "{}", SigNums(row, self.1))?;
        }
        f.write_str("]")
    }
}

/// Text for one line of a message, a comment or a terminal: every control character (a
/// newline, a tab, BEL, ESC) is written as its escape (`\n`, `\t`, `\u{7}`), so a file name
/// or a label cannot break the line it is pasted into, inject a line into a file, or drive the
/// terminal. Other text is unchanged.
#[derive(Debug, Clone, Copy)]
pub struct OneLine<'a>(pub &'a str);

impl fmt::Display for OneLine<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for c in self.0.chars() {
            if c.is_control() {
                write!(f, "{}", c.escape_debug())?;
            } else {
                write!(f, "{c}")?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_characters_are_escaped_on_one_line() {
        assert_eq!(
            OneLine("evil\nname = \"x\"\u{7}\té").to_string(),
            "evil\\nname = \"x\"\\u{7}\\té"
        );
        assert_eq!(OneLine("plain/path.csv").to_string(), "plain/path.csv");
    }

    #[test]
    fn plain_for_ordinary_magnitudes_exponent_outside() {
        assert_eq!(Num(0.75).to_string(), "0.75");
        assert_eq!(Num(2.0).to_string(), "2");
        assert_eq!(Num(0.0).to_string(), "0");
        assert_eq!(Num(-3.5e8).to_string(), "-350000000");
        assert_eq!(Num(1e-308).to_string(), "1e-308");
        assert_eq!(Num(2.5e300).to_string(), "2.5e300");
        assert_eq!(Num(-1e9).to_string(), "-1e9");
        assert_eq!(Num(f64::NAN).to_string(), "NaN");
        assert_eq!(Num(f64::NEG_INFINITY).to_string(), "-inf");
    }

    #[test]
    fn precision_applies_in_both_notations() {
        assert_eq!(format!("{:.3}", Num(0.123456)), "0.123");
        assert_eq!(format!("{:.3}", Num(1.47378e300)), "1.474e300");
        assert_eq!(format!("{:.2}", Nums(&[1.0, 1e-300])), "[1.00, 1.00e-300]");
    }

    #[test]
    fn every_magnitude_stays_short() {
        let mut x = f64::MIN_POSITIVE;
        while x.is_finite() {
            assert!(Num(x).to_string().len() <= 24, "{x:e}: {}", Num(x));
            assert!(format!("{:.6}", Num(-x)).len() <= 24);
            x *= 7.3;
        }
    }
}
