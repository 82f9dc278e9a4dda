//! Text output helpers: HTML escaping and number formatting.
//!
//! Every caller-supplied string goes through [`esc`] before it reaches the page (element text
//! and attribute values alike), so a station name or a warning can never inject markup.
//! Numbers go through [`num`]: missing and non-finite values print as an en dash "–", never
//! "NaN" or "inf".

/// What a missing or non-finite number prints as.
pub const MISSING: &str = "–";

/// Escapes `&`, `<`, `>`, `"` and `'` for HTML/XML text and attribute values.
pub fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 8);
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            // Control characters other than tab/newline are not allowed in XML 1.0 text.
            c if (c as u32) < 0x20 && c != '\t' && c != '\n' && c != '\r' => out.push('\u{FFFD}'),
            c => out.push(c),
        }
    }
    out
}

/// Formats a value with `decimals` decimals; `None` and non-finite give [`MISSING`]. A
/// negative zero after rounding prints without its sign.
pub fn num(v: Option<f64>, decimals: usize) -> String {
    match v {
        Some(x) if x.is_finite() => {
            let s = format!("{x:.decimals$}");
            if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') {
                s[1..].to_string()
            } else {
                s
            }
        }
        _ => MISSING.to_string(),
    }
}

/// Decimals that show about three significant digits of `v` (0 for |v| ≥ 100, 1 for ≥ 10,
/// 2 for ≥ 1, else 3).
pub fn auto_decimals(v: f64) -> usize {
    let a = v.abs();
    if !a.is_finite() || a >= 100.0 {
        0
    } else if a >= 10.0 {
        1
    } else if a >= 1.0 {
        2
    } else {
        3
    }
}

/// Mean of the finite values of an iterator; `None` when there are none.
pub fn finite_mean(values: impl IntoIterator<Item = Option<f64>>) -> Option<f64> {
    let (mut sum, mut n) = (0.0, 0usize);
    for v in values.into_iter().flatten() {
        if v.is_finite() {
            sum += v;
            n += 1;
        }
    }
    (n > 0).then(|| sum / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_markup_and_quotes() {
        assert_eq!(
            esc(r#"<script>alert("x&y")</script>'"#),
            "&lt;script&gt;alert(&quot;x&amp;y&quot;)&lt;/script&gt;&#39;"
        );
        assert_eq!(esc("a\u{1}b"), "a\u{FFFD}b");
    }

    #[test]
    fn non_finite_is_a_dash() {
        assert_eq!(num(Some(f64::NAN), 2), "–");
        assert_eq!(num(Some(f64::INFINITY), 2), "–");
        assert_eq!(num(Some(f64::NEG_INFINITY), 0), "–");
        assert_eq!(num(None, 1), "–");
        assert_eq!(num(Some(1.2345), 2), "1.23");
        assert_eq!(num(Some(-0.0001), 2), "0.00");
        assert_eq!(num(Some(-1.5), 1), "-1.5");
    }

    #[test]
    fn mean_skips_missing_and_non_finite() {
        assert_eq!(
            finite_mean([Some(1.0), None, Some(f64::NAN), Some(3.0)]),
            Some(2.0)
        );
        assert_eq!(finite_mean([None, Some(f64::INFINITY)]), None);
    }
}
