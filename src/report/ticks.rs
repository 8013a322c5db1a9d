//! Axis labels as a paper prints them: no needless decimals (-1400, 0.25), counts in SI form
//! (250K, 1.1M), integers only on an integer axis (K).

/// `v` with at most 3 significant decimals and no trailing zeros; thousands and up in SI form.
pub fn number(v: &f64) -> String {
    let v = *v;
    let a = v.abs();
    let (scaled, suffix) = if a >= 1e9 {
        (v / 1e9, "G")
    } else if a >= 1e6 {
        (v / 1e6, "M")
    } else if a >= 1e4 {
        (v / 1e3, "K")
    } else {
        (v, "")
    };
    let decimals = if scaled.abs() >= 100.0 || scaled == 0.0 {
        0
    } else if scaled.abs() >= 10.0 {
        1
    } else if scaled.abs() >= 1.0 {
        2
    } else {
        3
    };
    let text = format!("{scaled:.decimals$}");
    let text = if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    };
    let text = if text == "-0" { "0".to_string() } else { text };
    format!("{text}{suffix}")
}

/// A step count (environment steps, updates): SI form.
pub fn count(v: &u64) -> String {
    number(&(*v as f64))
}

/// On an axis of integers drawn over reals (K): the integer at an integer, nothing between.
pub fn integer(v: &f64) -> String {
    if (v - v.round()).abs() < 1e-9 {
        format!("{}", v.round() as i64)
    } else {
        String::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_drop_needless_decimals_and_use_si_counts() {
        let cases = [
            (-1400.0, "-1400"),
            (0.25, "0.25"),
            (0.5, "0.5"),
            (2.0, "2"),
            (12.5, "12.5"),
            (1_100_000.0, "1.1M"),
            (250_000.0, "250K"),
            (0.0, "0"),
            (-0.0001, "0"),
        ];
        for (v, text) in cases {
            assert_eq!(number(&v), text, "{v}");
        }
        assert_eq!(count(&10_000_000), "10M");
        assert_eq!(
            (integer(&3.0), integer(&3.5)),
            ("3".to_string(), String::new())
        );
    }
}
