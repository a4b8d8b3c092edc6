//! A line's fields: the delimiter a line shows (comma, semicolon, tab, else runs of blanks),
//! quoted cells (that may hold the delimiter, `""` a quote in them), and the values of a
//! cell as compared and grouped (`--where`, `--split-by`).

use std::borrow::Cow;
use std::collections::HashMap;
use std::sync::Arc;

/// How fields are separated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Delimiter {
    Char(char),
    Whitespace,
}

impl Delimiter {
    pub(super) fn detect(line: &str) -> Delimiter {
        for c in [',', ';', '\t'] {
            if line.contains(c) {
                return Delimiter::Char(c);
            }
        }
        Delimiter::Whitespace
    }

    pub(super) fn from_option(c: char) -> Delimiter {
        if c == ' ' {
            Delimiter::Whitespace
        } else {
            Delimiter::Char(c)
        }
    }

    /// The line's fields, unquoted and trimmed, into `out`. A quoted cell may hold the
    /// delimiter; `""` in it is a quote.
    pub(super) fn split<'a>(self, line: &'a str, out: &mut Vec<Cow<'a, str>>) {
        out.clear();
        match self {
            Delimiter::Whitespace => out.extend(line.split_whitespace().map(|t| unquote(t).into())),
            Delimiter::Char(c) if !line.contains('"') => {
                out.extend(line.split(c).map(|t| unquote(t.trim()).into()))
            }
            Delimiter::Char(c) => split_quoted(line, c, out),
        }
    }
}

/// [`Delimiter::split`] of a line with quotes in it.
fn split_quoted<'a>(line: &'a str, c: char, out: &mut Vec<Cow<'a, str>>) {
    let mut field = String::new();
    let (mut quoted, mut chars) = (false, line.chars().peekable());
    while let Some(ch) = chars.next() {
        match ch {
            '"' if quoted && chars.peek() == Some(&'"') => {
                field.push('"');
                chars.next();
            }
            '"' => quoted = !quoted,
            ch if ch == c && !quoted => {
                out.push(std::mem::take(&mut field).trim().to_owned().into())
            }
            ch => field.push(ch),
        }
    }
    out.push(field.trim().to_owned().into());
}

/// A cell without one pair of surrounding quotes (`"pan"`, `'0'`).
pub(super) fn unquote(t: &str) -> &str {
    let b = t.as_bytes();
    if b.len() >= 2 && (b[0] == b'"' || b[0] == b'\'') && b[b.len() - 1] == b[0] {
        &t[1..t.len() - 1]
    } else {
        t
    }
}

/// A cell's value for comparing and grouping: numbers as numbers (`21`, `21.0` and `2.1e1`
/// are all `21`), other text as written.
pub(crate) fn normalize(v: &str) -> String {
    let v = unquote(v.trim());
    match v.parse::<f64>() {
        Ok(x) if x.is_finite() => format!("{x}"),
        _ => v.to_owned(),
    }
}

/// Interns the values of the key column, so that a chunk holds a pointer per sample.
#[derive(Default)]
pub(crate) struct Keys(HashMap<String, Arc<str>>);

impl Keys {
    pub(crate) fn get(&mut self, normalized: String) -> Arc<str> {
        self.0
            .entry(normalized)
            .or_insert_with_key(|k| Arc::from(k.as_str()))
            .clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fields(d: Delimiter, line: &str) -> Vec<String> {
        let mut out = Vec::new();
        d.split(line, &mut out);
        out.into_iter().map(Cow::into_owned).collect()
    }

    #[test]
    fn the_delimiter_is_the_first_of_comma_semicolon_tab_a_line_holds() {
        assert_eq!(Delimiter::detect("1,2;3\t4"), Delimiter::Char(','));
        assert_eq!(Delimiter::detect("1;2\t4"), Delimiter::Char(';'));
        assert_eq!(Delimiter::detect("1\t2 3"), Delimiter::Char('\t'));
        assert_eq!(Delimiter::detect("1  2 3"), Delimiter::Whitespace);
        assert_eq!(Delimiter::from_option(' '), Delimiter::Whitespace);
        assert_eq!(Delimiter::from_option('|'), Delimiter::Char('|'));
    }

    #[test]
    fn fields_are_trimmed_unquoted_and_quotes_may_hold_the_delimiter() {
        let comma = Delimiter::Char(',');
        assert_eq!(fields(comma, " 1 , 2.5,'x' "), ["1", "2.5", "x"]);
        assert_eq!(fields(comma, "1,,3"), ["1", "", "3"]);
        assert_eq!(
            fields(comma, r#""a,b", "say ""hi""",3"#),
            ["a,b", r#"say "hi""#, "3"]
        );
        // An unclosed quote runs to the line's end, as one field.
        assert_eq!(fields(comma, r#"1,"2,3"#), ["1", "2,3"]);
        assert_eq!(
            fields(Delimiter::Whitespace, "  1 \t 2   \"3\"  "),
            ["1", "2", "3"]
        );
        assert_eq!(fields(Delimiter::Char(';'), "1,5;2,25"), ["1,5", "2,25"]);
    }

    #[test]
    fn one_pair_of_quotes_comes_off_and_only_a_matching_pair() {
        assert_eq!(unquote("\"pan\""), "pan");
        assert_eq!(unquote("'0'"), "0");
        assert_eq!(unquote("\"'x'\""), "'x'");
        assert_eq!(unquote("\"x'"), "\"x'");
        assert_eq!(unquote("\""), "\"");
        assert_eq!(unquote(""), "");
    }

    #[test]
    fn numbers_compare_as_numbers_and_text_as_written() {
        assert_eq!(normalize("21"), normalize("21.0"));
        assert_eq!(normalize(" 2.1e1 "), "21");
        assert_eq!(normalize("\"7\""), "7");
        assert_eq!(normalize("Run A"), "Run A");
        // Not finite: kept as written, not all one `NaN` group.
        assert_eq!(normalize("nan"), "nan");
        assert_ne!(normalize("inf"), normalize("-inf"));
    }

    #[test]
    fn a_key_is_interned_once() {
        let mut keys = Keys::default();
        let (a, b) = (keys.get("1".into()), keys.get("1".into()));
        assert!(Arc::ptr_eq(&a, &b));
        assert!(!Arc::ptr_eq(&a, &keys.get("2".into())));
    }
}
