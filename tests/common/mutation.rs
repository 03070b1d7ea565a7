//! Random edits of a text (a scenario, a CSV file, a JSON file) for the mutation tests: a
//! number replaced by an extreme or degenerate value or rescaled, a line deleted or
//! duplicated, an array entry dropped.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Replacements for a number: degenerate, extreme, wrong-sign and non-finite values.
pub const VALUES: &[&str] = &[
    "0",
    "0.0",
    "1",
    "-1",
    "2",
    "0.5",
    "1e9",
    "1e-9",
    "1e300",
    "-1e300",
    "1e-300",
    "5e-324",
    "1.7976931348623157e308",
    "nan",
    "inf",
    "-inf",
    "9223372036854775807",
    "18446744073709551615",
    "-7",
    "1000",
    "0.999999",
];

/// Byte ranges of the numbers in `text` (outside comments and strings).
pub fn numbers(text: &str) -> Vec<(usize, usize)> {
    let bytes = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    let (mut in_comment, mut in_string) = (false, false);
    while i < bytes.len() {
        let c = bytes[i];
        match c {
            b'\n' => in_comment = false,
            b'#' if !in_string => in_comment = true,
            b'"' if !in_comment => in_string = !in_string,
            _ => {}
        }
        let starts = !in_comment
            && !in_string
            && (c.is_ascii_digit()
                || (c == b'-' && bytes.get(i + 1).is_some_and(u8::is_ascii_digit)))
            && (i == 0 || !(bytes[i - 1].is_ascii_alphanumeric() || bytes[i - 1] == b'_'));
        if starts {
            let mut j = i + 1;
            while j < bytes.len()
                && (bytes[j].is_ascii_digit()
                    || matches!(bytes[j], b'.' | b'e' | b'E' | b'_')
                    || (matches!(bytes[j], b'+' | b'-') && matches!(bytes[j - 1], b'e' | b'E')))
            {
                j += 1;
            }
            out.push((i, j));
            i = j;
            continue;
        }
        i += 1;
    }
    out
}

/// One random edit of `text`.
pub fn mutate(text: &str, rng: &mut ChaCha8Rng) -> String {
    let lines: Vec<&str> = text.lines().collect();
    match rng.random_range(0..10) {
        // Most edits change a number: that is where the hostile cases were.
        0..=5 => {
            let nums = numbers(text);
            let (a, b) = nums[rng.random_range(0..nums.len())];
            let v = VALUES[rng.random_range(0..VALUES.len())];
            format!("{}{}{}", &text[..a], v, &text[b..])
        }
        6 => {
            let nums = numbers(text);
            let (a, b) = nums[rng.random_range(0..nums.len())];
            let scale = [1e-12, 1e-6, 1e6, 1e12][rng.random_range(0..4)];
            let v: f64 = text[a..b].replace('_', "").parse().unwrap_or(1.0);
            format!("{}{:e}{}", &text[..a], v * scale, &text[b..])
        }
        7 => {
            let k = rng.random_range(0..lines.len());
            let mut out: Vec<&str> = lines.clone();
            out.remove(k);
            out.join("\n")
        }
        8 => {
            let k = rng.random_range(0..lines.len());
            let mut out: Vec<&str> = lines.clone();
            out.insert(k, lines[k]);
            out.join("\n")
        }
        _ => {
            // Drop an array entry: ", <number>" or "<number>, ".
            let nums = numbers(text);
            let (a, b) = nums[rng.random_range(0..nums.len())];
            if text[b..].starts_with(", ") {
                format!("{}{}", &text[..a], &text[b + 2..])
            } else if text[..a].ends_with(", ") {
                format!("{}{}", &text[..a - 2], &text[b..])
            } else {
                format!("{}{}", &text[..a], &text[b..])
            }
        }
    }
}
