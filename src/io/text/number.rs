//! A cell's number: `.` or `,` (for semicolon, tab or space separated European exports) as
//! the decimal mark; finite values beyond f32 reported, not turned into infinities; and a
//! time cell in its column's unit or as a clock time.

/// A time cell in seconds, as f64 (seconds since boot in milliseconds outgrow f32's 24 bits
/// within hours): a number in the column's unit (`scale` seconds each), or a clock time
/// `HH:MM:SS(.fff)`, seconds since midnight. Anything else is no time (NaN), not a bad line:
/// the time is not part of the sample, and a column named `time` may hold dates pantilt does
/// not read.
pub(super) fn time_cell(tok: &str, comma: bool, scale: f64) -> f64 {
    let num = |t: &str| {
        if comma && t.contains(',') {
            t.replace(',', ".").parse::<f64>().ok()
        } else {
            t.parse::<f64>().ok()
        }
    };
    if let Some(v) = num(tok).filter(|v| v.is_finite()) {
        return v * scale;
    }
    let parts: Vec<&str> = tok.trim().split(':').collect();
    let clock = match parts[..] {
        [h, m, s] => {
            let (h, m) = (h.parse::<u32>().ok(), m.parse::<u32>().ok());
            match (h, m, num(s)) {
                (Some(h), Some(m), Some(s)) if h < 24 && m < 60 && (0.0..61.0).contains(&s) => {
                    Some(h as f64 * 3600.0 + m as f64 * 60.0 + s)
                }
                _ => None,
            }
        }
        _ => None,
    };
    clock.unwrap_or(f64::NAN)
}

/// A used cell's value. One rule for numbers beyond f32: a number too large for a 32-bit float
/// (`1e308`, and `1e309`, which is beyond f64 too) is no value pantilt can use, and makes the
/// line bad; `inf` and `nan` written as such are values, and make the sample invalid
/// (non-finite), as they do in raw records.
pub(super) fn number(tok: &str, comma: bool) -> std::result::Result<f32, NumberError> {
    let parsed = if comma && tok.contains(',') {
        tok.replace(',', ".").parse::<f64>()
    } else {
        tok.parse::<f64>()
    };
    let v = parsed.map_err(|_| NumberError::NotANumber)?;
    let written_infinite = || {
        let t = tok.trim_start_matches(['+', '-']).to_ascii_lowercase();
        t == "inf" || t == "infinity"
    };
    if v.abs() > f32::MAX as f64 && !(v.is_infinite() && written_infinite()) {
        return Err(NumberError::BeyondF32);
    }
    Ok(v as f32)
}

/// Why a cell is no value.
#[derive(Debug, PartialEq)]
pub(super) enum NumberError {
    /// Not a number at all.
    NotANumber,
    /// Finite, but beyond f32's range.
    BeyondF32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_decimal_comma_only_where_the_line_uses_one() {
        assert_eq!(number("2,5", true), Ok(2.5));
        assert_eq!(number("2,5", false), Err(NumberError::NotANumber));
        assert_eq!(number(" 2.5", false), Err(NumberError::NotANumber));
        assert_eq!(number("-1.25e2", true), Ok(-125.0));
        assert_eq!(number("", false), Err(NumberError::NotANumber));
        assert_eq!(number("12cm", false), Err(NumberError::NotANumber));
    }

    #[test]
    fn beyond_f32_is_refused_and_infinities_written_as_such_are_values() {
        assert_eq!(number("3.4e38", false), Ok(3.4e38));
        assert_eq!(number("3.5e38", false), Err(NumberError::BeyondF32));
        assert_eq!(number("-1e300", false), Err(NumberError::BeyondF32));
        // Beyond f64 too: parsed as an infinity, but not written as one.
        assert_eq!(number("1e309", false), Err(NumberError::BeyondF32));
        for inf in ["inf", "-Infinity", "+INF"] {
            assert!(number(inf, false).unwrap().is_infinite(), "{inf}");
        }
        assert!(number("NaN", false).unwrap().is_nan());
        // Below f32's smallest: zero, a value (a range of 1e-50 m is no range anyway).
        assert_eq!(number("1e-50", false), Ok(0.0));
    }

    #[test]
    fn a_time_is_a_number_in_its_unit_or_a_clock_time_else_none() {
        assert_eq!(time_cell("1500", false, 1e-3), 1.5);
        // Milliseconds since boot past f32's 24 bits keep their last digit.
        assert_eq!(time_cell("86400001", false, 1e-3), 86_400.001);
        assert_eq!(time_cell("1,25", true, 1.0), 1.25);
        assert_eq!(time_cell("12:34:56.5", false, 1e-3), 45_296.5);
        assert_eq!(time_cell("00:00:07,5", true, 1.0), 7.5);
        for none in ["25:00:00", "12:60:00", "2026-12-24", "12:34", "", "inf"] {
            assert!(time_cell(none, false, 1.0).is_nan(), "{none}");
        }
    }
}
