//! The ultralytics `names` metadata: a Python dict literal such as
//! `{0: 'upstairs', 1: "down\'stairs"}` (not JSON). A small parser for
//! exactly that grammar: integer keys, single- or double-quoted string
//! values with Python escapes, optional trailing comma.

/// Why a `names` literal could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("at byte {at}: {what}")]
pub struct NamesError {
    pub at: usize,
    pub what: String,
}

fn err(at: usize, what: impl Into<String>) -> NamesError {
    NamesError { at, what: what.into() }
}

struct Cursor<'a> {
    s: &'a [u8],
    i: usize,
}

impl Cursor<'_> {
    fn skip_ws(&mut self) {
        while self.i < self.s.len() && self.s[self.i].is_ascii_whitespace() {
            self.i += 1;
        }
    }
    fn peek(&self) -> Option<u8> {
        self.s.get(self.i).copied()
    }
    fn expect(&mut self, c: u8) -> Result<(), NamesError> {
        self.skip_ws();
        if self.peek() == Some(c) {
            self.i += 1;
            Ok(())
        } else {
            Err(err(self.i, format!("expected `{}`", c as char)))
        }
    }
    fn int(&mut self) -> Result<usize, NamesError> {
        self.skip_ws();
        let start = self.i;
        while self.peek().is_some_and(|c| c.is_ascii_digit()) {
            self.i += 1;
        }
        let digits = std::str::from_utf8(&self.s[start..self.i]).map_err(|_| err(start, "invalid UTF-8"))?;
        digits.parse::<usize>().map_err(|_| err(start, "expected a non-negative integer key"))
    }
    fn string(&mut self) -> Result<String, NamesError> {
        self.skip_ws();
        let start = self.i;
        let quote = match self.peek() {
            Some(q @ (b'\'' | b'"')) => q,
            _ => return Err(err(self.i, "expected a quoted string")),
        };
        self.i += 1;
        let mut out: Vec<u8> = Vec::new();
        loop {
            let Some(c) = self.peek() else { return Err(err(start, "unterminated string")) };
            self.i += 1;
            if c == quote {
                break;
            }
            if c != b'\\' {
                out.push(c);
                continue;
            }
            let Some(e) = self.peek() else { return Err(err(start, "unterminated string")) };
            self.i += 1;
            match e {
                b'\\' => out.push(b'\\'),
                b'\'' => out.push(b'\''),
                b'"' => out.push(b'"'),
                b'n' => out.push(b'\n'),
                b't' => out.push(b'\t'),
                b'r' => out.push(b'\r'),
                b'0' => out.push(0),
                b'x' | b'u' | b'U' => {
                    let n = match e {
                        b'x' => 2,
                        b'u' => 4,
                        _ => 8,
                    };
                    let hex = self.s.get(self.i..self.i + n).ok_or_else(|| err(self.i, "short escape"))?;
                    let hex = std::str::from_utf8(hex).map_err(|_| err(self.i, "bad escape"))?;
                    let v = u32::from_str_radix(hex, 16).map_err(|_| err(self.i, "bad hex escape"))?;
                    let ch = char::from_u32(v).ok_or_else(|| err(self.i, "escape is no Unicode scalar"))?;
                    let mut buf = [0u8; 4];
                    out.extend_from_slice(ch.encode_utf8(&mut buf).as_bytes());
                    self.i += n;
                }
                other => return Err(err(self.i - 1, format!("unsupported escape `\\{}`", other as char))),
            }
        }
        String::from_utf8(out).map_err(|_| err(start, "string is not UTF-8"))
    }
}

/// Parses a `names` literal into class names indexed by class id. Keys must
/// be exactly 0..n (each once), as ultralytics writes them.
pub fn parse_names(text: &str) -> Result<Vec<String>, NamesError> {
    let mut c = Cursor { s: text.as_bytes(), i: 0 };
    c.expect(b'{')?;
    let mut pairs: Vec<(usize, String)> = Vec::new();
    loop {
        c.skip_ws();
        if c.peek() == Some(b'}') {
            c.i += 1;
            break;
        }
        let key_at = c.i;
        let k = c.int()?;
        c.expect(b':')?;
        let v = c.string()?;
        if pairs.iter().any(|(kk, _)| *kk == k) {
            return Err(err(key_at, format!("duplicate key {k}")));
        }
        pairs.push((k, v));
        c.skip_ws();
        match c.peek() {
            Some(b',') => c.i += 1,
            Some(b'}') => {}
            _ => return Err(err(c.i, "expected `,` or `}`")),
        }
    }
    c.skip_ws();
    if c.i != c.s.len() {
        return Err(err(c.i, "trailing characters after the dict"));
    }
    if pairs.is_empty() {
        return Err(err(0, "no classes"));
    }
    pairs.sort_by_key(|(k, _)| *k);
    for (want, (k, _)) in pairs.iter().enumerate() {
        if *k != want {
            return Err(err(0, format!("class ids must be 0..{}: id {want} is missing", pairs.len())));
        }
    }
    Ok(pairs.into_iter().map(|(_, v)| v).collect())
}

/// The `imgsz` metadata (`[320, 320]`): (height, width).
pub fn parse_imgsz(text: &str) -> Option<(usize, usize)> {
    let inner = text.trim().strip_prefix('[')?.strip_suffix(']')?;
    let mut it = inner.split(',').map(|s| s.trim().parse::<usize>());
    let h = it.next()?.ok()?;
    let w = it.next()?.ok()?;
    it.next().is_none().then_some((h, w))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_ultralytics_literals() {
        assert_eq!(parse_names("{0: 'upstairs', 1: 'downstairs'}").unwrap(), ["upstairs", "downstairs"]);
        assert_eq!(parse_names("{1: \"b\", 0: 'a',}").unwrap(), ["a", "b"]);
        assert_eq!(
            parse_names(r#"{0: 'it\'s', 1: "say \"hi\"", 2: 'a\\b', 3: '\u00e9\x41'}"#).unwrap(),
            ["it's", "say \"hi\"", "a\\b", "éA"]
        );
        assert_eq!(parse_names("{0: 'a, b: c}'}").unwrap(), ["a, b: c}"]);
        assert_eq!(parse_names(" {\n 0 : 'x' \n} ").unwrap(), ["x"]);
    }

    #[test]
    fn rejects_what_is_not_a_names_dict() {
        for bad in [
            "",
            "[0, 1]",
            "{0: 'a'",
            "{0: a}",
            "{'a': 0}",
            "{0: 'a', 0: 'b'}",
            "{0: 'a', 2: 'c'}",
            "{}",
            "{0: 'a'} x",
            "{0: 'a\\q'}",
            "{0: 'unterminated}",
            "{-1: 'a'}",
        ] {
            assert!(parse_names(bad).is_err(), "{bad:?} accepted");
        }
    }

    #[test]
    fn imgsz() {
        assert_eq!(parse_imgsz("[320, 320]"), Some((320, 320)));
        assert_eq!(parse_imgsz("[480,640]"), Some((480, 640)));
        assert_eq!(parse_imgsz("320"), None);
        assert_eq!(parse_imgsz("[1, 2, 3]"), None);
    }
}
