//! How numbers are written in questions and answers (the book's
//! `docs/src/conventions.md`, "Answer text"): positions and angles signed with one decimal (`+12.3`, `-4.5`, `0.0` when
//! they round to zero), sizes and distances unsigned with one decimal.

/// Round to 0.1, halves away from zero.
pub fn round1(v: f64) -> f64 {
    (v * 10.0).round() / 10.0
}

/// `+12.3`, `-4.5`, `0.0`.
pub fn signed(v: f64) -> String {
    let r = round1(v);
    if r == 0.0 {
        "0.0".to_string()
    } else {
        format!("{r:+.1}")
    }
}

/// `4.5`.
pub fn unsigned(v: f64) -> String {
    let r = round1(v);
    if r == 0.0 {
        "0.0".to_string()
    } else {
        format!("{r:.1}")
    }
}

/// `(+12.3, -4.5)`.
pub fn point(p: [f64; 2]) -> String {
    format!("({}, {})", signed(p[0]), signed(p[1]))
}

/// A pixel coordinate, rounded to a whole pixel.
pub fn pixel(v: f64) -> String {
    format!("{}", v.round() as i64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn appendix_b_numbers() {
        assert_eq!(signed(12.34), "+12.3");
        assert_eq!(signed(-4.46), "-4.5");
        assert_eq!(signed(-0.04), "0.0");
        assert_eq!(signed(0.05), "+0.1");
        assert_eq!(unsigned(4.449), "4.4");
        assert_eq!(point([3.0, -1.0]), "(+3.0, -1.0)");
        assert_eq!(pixel(1206.57), "1207");
    }
}
