//! Text for people: numbers with sensible precision, user-supplied strings
//! made safe for a terminal or an SVG, and long input lines cut around a column.

/// Longest quote of user input in an error message (characters).
pub const QUOTE_MAX: usize = 200;

/// Four significant digits in scientific notation (`4.000e-13`); `NaN` and
/// infinities as words, so a message never reads "λ2 = 0.000000".
pub fn sci(x: f64) -> String {
    if x.is_nan() {
        "NaN (unknown)".into()
    } else if x.is_infinite() {
        if x > 0.0 { "∞" } else { "−∞" }.into()
    } else {
        format!("{x:.3e}")
    }
}

/// A number for a sentence: six decimals between 1e−3 and 1e6 (as the tables
/// print them), [`sci`] outside, so neither `0.000000` nor 150 digits appear.
pub fn num(x: f64) -> String {
    let a = x.abs();
    if x == 0.0 || (a.is_finite() && (1e-3..1e6).contains(&a)) {
        format!("{x:.6}")
    } else {
        sci(x)
    }
}

/// A number the user wrote, quoted back in an error: the shortest form that
/// reads back to the same `f64` (`-0.01`, `20`), and [`sci`] outside
/// 1e−4 ≤ |x| < 1e15, where that form would be hundreds of digits (1e300).
pub fn given(x: f64) -> String {
    let a = x.abs();
    if x == 0.0 || (a.is_finite() && (1e-4..1e15).contains(&a)) {
        format!("{x}")
    } else {
        sci(x)
    }
}

/// `s` with control characters (ESC, CR, LF, …, DEL and the C1 range) escaped
/// as `\u{1b}`-style sequences, and cut to [`QUOTE_MAX`] characters with an
/// ellipsis and the full length: safe to print on a terminal or in a report.
pub fn escape(s: &str) -> String {
    let mut out = String::new();
    for (shown, c) in s.chars().enumerate() {
        if shown >= QUOTE_MAX {
            out.push_str(&format!("… ({} characters in all)", s.chars().count()));
            return out;
        }
        if c.is_control() {
            out.extend(c.escape_unicode());
        } else {
            out.push(c);
        }
    }
    out
}

/// Cuts every line of `msg` longer than [`QUOTE_MAX`] characters to a window
/// of about [`QUOTE_MAX`] characters; `column` (1-based, when known) is kept
/// inside the window of the line that holds it, the others keep their start.
/// Control characters are escaped. For messages that quote input (parser
/// errors), so that a 1 MB line is not echoed.
pub fn cut_long_lines(msg: &str, column: Option<usize>) -> String {
    let mut out = String::with_capacity(msg.len().min(64 * 1024));
    for (k, line) in msg.split('\n').enumerate() {
        if k > 0 {
            out.push('\n');
        }
        let chars: Vec<char> = line.chars().collect();
        let safe = |cs: &[char]| -> String {
            cs.iter()
                .flat_map(|c| {
                    if c.is_control() && *c != '\t' {
                        c.escape_unicode().collect::<Vec<_>>()
                    } else {
                        vec![*c]
                    }
                })
                .collect()
        };
        if chars.len() <= QUOTE_MAX {
            out.push_str(&safe(&chars));
            continue;
        }
        // Keep a gutter such as "12 | " of a parser's quote in front.
        let gutter = line
            .find(" | ")
            .filter(|&g| g < 16 && line[..g].trim().chars().all(|c| c.is_ascii_digit()))
            .map_or(0, |g| line[..g + 3].chars().count());
        let col = column.map(|c| c.saturating_sub(1) + gutter);
        let half = QUOTE_MAX / 2;
        let (from, to) = match col {
            Some(c) if c < chars.len() => {
                let from = c.saturating_sub(half).max(gutter);
                (from, (from + QUOTE_MAX).min(chars.len()))
            }
            _ => (gutter, (gutter + QUOTE_MAX).min(chars.len())),
        };
        out.push_str(&safe(&chars[..gutter]));
        if from > gutter {
            out.push('…');
        }
        out.push_str(&safe(&chars[from..to]));
        if to < chars.len() {
            out.push('…');
        }
        let caret_line = chars[gutter..].iter().all(|c| *c == ' ' || *c == '^');
        if caret_line {
            continue;
        }
        out.push_str(&format!(
            " [line of {} characters cut to {}–{}]",
            chars.len() - gutter,
            from - gutter + 1,
            to - gutter
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_have_sensible_precision() {
        assert_eq!(num(3.0), "3.000000");
        assert_eq!(num(4e-13), "4.000e-13");
        assert_eq!(num(1e150), "1.000e150");
        assert_eq!(num(0.0), "0.000000");
        assert_eq!(sci(f64::NAN), "NaN (unknown)");
        assert!(num(f64::MAX).len() < 12);
    }

    #[test]
    fn control_characters_are_escaped_and_long_names_cut() {
        let e = escape("a\u{1b}[31mb\r\nc");
        assert!(!e.chars().any(|c| c.is_control()), "{e}");
        assert!(e.contains("\\u{1b}") && e.contains("\\u{d}") && e.contains("\\u{a}"));
        let long = "x".repeat(10_000_000);
        let e = escape(&long);
        assert!(e.chars().count() < QUOTE_MAX + 40, "{}", e.len());
        assert!(e.contains("10000000 characters"));
    }

    #[test]
    fn long_lines_are_cut_around_the_column() {
        let mut line = "1".repeat(100_000);
        line.replace_range(70_000..70_003, "XYZ");
        let msg = format!("TOML parse error at line 3, column 70001\n  |\n3 | {line}\n  |  ^\nbad");
        let cut = cut_long_lines(&msg, Some(70_001));
        assert!(cut.len() < 2_000, "{}", cut.len());
        assert!(cut.contains("XYZ"), "{cut}");
        assert!(cut.contains("3 | …"), "{cut}");
        assert!(cut.ends_with("bad"));
        // Short lines pass unchanged.
        assert_eq!(cut_long_lines("a\nb", None), "a\nb");
    }
}
