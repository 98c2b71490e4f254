//! What messages show of foreign text and of numbers.
//!
//! A message quotes at most [`EXCERPT_CHARS`] characters of a file's text, with anything
//! that is not printable escaped, so a binary or hostile file cannot flood or garble a
//! terminal. Numbers are shown with the precision that means something: four significant
//! digits (0.4869, not 0.48690000000000005), and in exponent form when huge or tiny (1e300,
//! not a 301-digit number).

use std::fmt;

/// Most characters of a file's text a message quotes.
pub const EXCERPT_CHARS: usize = 40;

/// At most [`EXCERPT_CHARS`] characters of `text`, control and other unprintable characters
/// escaped (`\n`, `\u{1b}`), with `...` when cut.
pub fn excerpt(text: &str) -> String {
    let mut out = String::new();
    for (n, c) in text.chars().enumerate() {
        if n == EXCERPT_CHARS {
            out.push_str("...");
            break;
        }
        if c.is_control() || c == '\u{fffd}' {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// The 1-based line of `text` that byte `offset` lies on (the last line when `offset` is past
/// the end): parsers give spans in bytes, and messages name lines.
pub fn line_at(text: &str, offset: usize) -> usize {
    let end = offset.min(text.len());
    text.as_bytes()[..end]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// A measured or computed value for a message: up to four significant digits, trailing
/// zeros dropped; exponent form from 1e6 up and below 1e-4; `inf`, `-inf`, `NaN` as such.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Num(pub f64);

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let x = self.0;
        if !x.is_finite() || x == 0.0 {
            return write!(f, "{}", if x == 0.0 { 0.0 } else { x });
        }
        let a = x.abs();
        if !(1e-4..1e6).contains(&a) {
            return f.write_str(&exponent(x));
        }
        // Four significant digits, then the shortest text of that rounded value.
        let digits = 3 - a.log10().floor() as i32;
        let scale = 10f64.powi(digits);
        let r = (x * scale).round() / scale;
        let s = format!("{:.*}", digits.max(0) as usize, r);
        f.write_str(trim(&s))
    }
}

/// A count of cells or bytes: exact up to 1e15, in exponent form beyond.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Count(pub f64);

impl fmt::Display for Count {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let x = self.0;
        if x.is_finite() && x.abs() < 1e15 {
            write!(f, "{}", x.round())
        } else if x.is_finite() {
            f.write_str(&exponent(x))
        } else {
            write!(f, "{x}")
        }
    }
}

/// `1.235e300`, trailing zeros of the mantissa dropped (`1e300`).
fn exponent(x: f64) -> String {
    let s = format!("{x:.3e}");
    match s.split_once('e') {
        Some((m, e)) => format!("{}e{e}", trim(m)),
        None => s,
    }
}

/// The messages of an error chain (outermost first) joined with `: `, each cause left out
/// when its text already appears in what is written so far: `cannot write x: File exists
/// (os error 17)`, never `...: File exists (os error 17): File exists (os error 17)`.
pub fn join_causes<I, S>(messages: I) -> String
where
    I: IntoIterator<Item = S>,
    S: AsRef<str>,
{
    let mut out = String::new();
    for m in messages {
        let m = m.as_ref().trim();
        if m.is_empty() || out.contains(m) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(m);
    }
    out
}

/// A point for a message: `[0.4869, 0.08]`, each coordinate as [`Num`].
pub fn point(x: &[f64]) -> String {
    let parts: Vec<String> = x.iter().map(|v| Num(*v).to_string()).collect();
    format!("[{}]", parts.join(", "))
}

/// Drops trailing zeros after a decimal point, and the point itself if nothing follows.
fn trim(s: &str) -> &str {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_keep_what_means_something() {
        let check = |x: f64, want: &str| assert_eq!(Num(x).to_string(), want, "{x}");
        check(0.48690000000000005, "0.4869");
        check(-1.0, "-1");
        check(0.5, "0.5");
        check(1.5, "1.5");
        check(0.001, "0.001");
        check(123456.0, "123500");
        check(1e300, "1e300");
        check(-2.5e-320, "-2.5e-320");
        check(f64::INFINITY, "inf");
        check(f64::NAN, "NaN");
        check(0.0, "0");
        check(1e-4, "0.0001");
        check(9.99996, "10");
        assert_eq!(Count(1e10).to_string(), "10000000000");
        assert_eq!(Count(5e299).to_string(), "5e299");
    }

    #[test]
    fn a_byte_offset_is_on_its_line() {
        let check = |text: &str, offset: usize, want: usize| {
            assert_eq!(line_at(text, offset), want, "{text:?} at {offset}");
        };
        let text = "a = 1\nb = 2\n\nc = [\n  3,\n]";
        check(text, 0, 1);
        check(text, 5, 1); // the newline ends its line
        check(text, 6, 2);
        check(text, 12, 3);
        check(text, 13, 4);
        check(text, 21, 5);
        check(text, text.len(), 6);
        check(text, usize::MAX, 6);
        check("", 3, 1);
    }

    #[test]
    fn each_cause_is_said_once() {
        let check = |chain: &[&str], want: &str| assert_eq!(join_causes(chain), want);
        check(
            &[
                "cannot write x.npy: File exists (os error 17)",
                "File exists (os error 17)",
            ],
            "cannot write x.npy: File exists (os error 17)",
        );
        check(
            &[
                "t.toml:3: space.cell: axis 1 has no cells",
                "axis 1 has no cells",
            ],
            "t.toml:3: space.cell: axis 1 has no cells",
        );
        check(
            &["reading the speed map", "s.npy: dtype is <i8"],
            "reading the speed map: s.npy: dtype is <i8",
        );
        assert_eq!(point(&[0.48690000000000005, 1e300]), "[0.4869, 1e300]");
    }

    #[test]
    fn excerpts_are_short_and_printable() {
        assert_eq!(excerpt("t,x,z"), "t,x,z");
        assert_eq!(excerpt("a\u{1b}[2Jb\n"), "a\\u{1b}[2Jb\\n");
        let long = "x".repeat(100);
        assert_eq!(excerpt(&long), format!("{}...", "x".repeat(EXCERPT_CHARS)));
    }
}
