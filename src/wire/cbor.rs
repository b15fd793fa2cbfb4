//! CBOR (RFC 8949), the binary encoding of the wire formats. An Estimate is
//! written straight from the estimator's output
//! ([`write_cbor`](crate::wire::cbor::write_cbor)), any other JSON the
//! server sends is transcoded from its text
//! ([`json_to_cbor`](crate::wire::cbor::json_to_cbor): one pass, no value
//! built), the same bytes either way: definite lengths, every non-integer
//! a float64. Binary sample frames are decoded into
//! [`Sample`](crate::wire::Sample)s
//! ([`parse_cbor_frame`](crate::wire::cbor::parse_cbor_frame)).

mod estimate;
mod frame;
mod string;
#[cfg(test)]
mod tests;

pub use estimate::write_cbor;
pub use frame::parse_cbor_frame;

/// How many arrays and objects may nest in one another: 127, serde_json's
/// own limit.
const MAX_DEPTH: usize = 127;

/// Why a text could not be transcoded: it is not one JSON value.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("invalid JSON at byte {at}: {what}")]
pub struct CborError {
    /// The byte offset in the text.
    pub at: usize,
    /// What is wrong there.
    pub what: &'static str,
}

/// Appends to `out` the CBOR data item of the JSON text `json` (one value,
/// whitespace around it allowed): objects as maps with text keys, arrays,
/// both of definite length; integers that fit an u64 (an i64 when negative)
/// as integers, every other number as a float64; strings unescaped. On an
/// error `out` is left as it was.
pub fn json_to_cbor(json: &str, out: &mut Vec<u8>) -> Result<(), CborError> {
    let start = out.len();
    let mut t = Transcoder {
        s: json.as_bytes(),
        text: json,
        at: 0,
        out,
    };
    let result = t.document();
    if result.is_err() {
        out.truncate(start);
    }
    result
}

/// Appends the head of an array of `n` items (each then appended).
pub fn push_array_head(out: &mut Vec<u8>, n: usize) {
    push_head(out, 4, n as u64);
}

/// Appends the shortest head of major type `major` with argument `n`.
fn push_head(out: &mut Vec<u8>, major: u8, n: u64) {
    let mut head = [0u8; 9];
    let len = head_of(major, n, &mut head);
    out.extend_from_slice(&head[..len]);
}

/// The shortest head of major type `major` with argument `n`, in `head`;
/// its length.
fn head_of(major: u8, n: u64, head: &mut [u8; 9]) -> usize {
    let m = major << 5;
    let bytes = n.to_be_bytes();
    let (info, len) = match n {
        0..=23 => {
            head[0] = m | n as u8;
            return 1;
        }
        24..=0xff => (24, 1),
        0x100..=0xffff => (25, 2),
        0x1_0000..=0xffff_ffff => (26, 4),
        _ => (27, 8),
    };
    head[0] = m | info;
    head[1..=len].copy_from_slice(&bytes[8 - len..]);
    len + 1
}

struct Transcoder<'a> {
    s: &'a [u8],
    text: &'a str,
    at: usize,
    out: &'a mut Vec<u8>,
}

impl Transcoder<'_> {
    fn fail<T>(&self, what: &'static str) -> Result<T, CborError> {
        Err(CborError { at: self.at, what })
    }

    fn peek(&self) -> Option<u8> {
        self.s.get(self.at).copied()
    }

    fn ws(&mut self) {
        while matches!(self.peek(), Some(b' ' | b'\t' | b'\n' | b'\r')) {
            self.at += 1;
        }
    }

    fn document(&mut self) -> Result<(), CborError> {
        self.value(0)?;
        self.ws();
        if self.at < self.s.len() {
            return self.fail("trailing characters");
        }
        Ok(())
    }

    fn value(&mut self, depth: usize) -> Result<(), CborError> {
        self.ws();
        match self.peek() {
            Some(b'{') => self.container(depth, b'}', 5),
            Some(b'[') => self.container(depth, b']', 4),
            Some(b'"') => self.string(),
            Some(b't') => self.literal("true", 0xf5),
            Some(b'f') => self.literal("false", 0xf4),
            Some(b'n') => self.literal("null", 0xf6),
            Some(b'-' | b'0'..=b'9') => self.number(),
            Some(_) => self.fail("expected a value"),
            None => self.fail("cut short: expected a value"),
        }
    }

    fn literal(&mut self, word: &str, simple: u8) -> Result<(), CborError> {
        if !self.s[self.at..].starts_with(word.as_bytes()) {
            return self.fail("expected true, false or null");
        }
        self.at += word.len();
        self.out.push(simple);
        Ok(())
    }

    /// An object (major type 5, `close` b'}') or an array (4, b']'): a
    /// one-byte head, widened when closing if it holds 24 members or more.
    fn container(&mut self, depth: usize, close: u8, major: u8) -> Result<(), CborError> {
        if depth >= MAX_DEPTH {
            return self.fail("nested too deep");
        }
        self.at += 1;
        let head_at = self.out.len();
        self.out.push(major << 5);
        let mut n = 0u64;
        self.ws();
        if self.peek() == Some(close) {
            self.at += 1;
            return Ok(());
        }
        loop {
            if major == 5 {
                self.ws();
                if self.peek() != Some(b'"') {
                    return self.fail("expected a key");
                }
                self.string()?;
                self.ws();
                if self.peek() != Some(b':') {
                    return self.fail("expected ':'");
                }
                self.at += 1;
            }
            self.value(depth + 1)?;
            n += 1;
            self.ws();
            match self.peek() {
                Some(b',') => self.at += 1,
                Some(c) if c == close => break,
                _ if major == 5 => return self.fail("expected ',' or '}'"),
                _ => return self.fail("expected ',' or ']'"),
            }
        }
        self.at += 1;
        let mut head = [0u8; 9];
        let len = head_of(major, n, &mut head);
        if len > 1 {
            let end = self.out.len();
            self.out.resize(end + len - 1, 0);
            self.out.copy_within(head_at + 1..end, head_at + len);
        }
        self.out[head_at..head_at + len].copy_from_slice(&head[..len]);
        Ok(())
    }

    /// A number: an integer (major type 0 or 1) when it has no fraction nor
    /// exponent and fits, else a float64, never a shorter float.
    fn number(&mut self) -> Result<(), CborError> {
        let start = self.at;
        let digits = |s: &[u8], mut i: usize| {
            while s.get(i).is_some_and(u8::is_ascii_digit) {
                i += 1;
            }
            i
        };
        let s = self.s;
        let mut i = start + usize::from(s[start] == b'-');
        match s.get(i) {
            Some(b'0') => i += 1,
            Some(b'1'..=b'9') => i = digits(s, i),
            _ => return self.fail("expected a digit"),
        }
        let integral = !matches!(s.get(i), Some(b'.' | b'e' | b'E'));
        if s.get(i) == Some(&b'.') {
            let end = digits(s, i + 1);
            if end == i + 1 {
                self.at = end;
                return self.fail("expected a digit after '.'");
            }
            i = end;
        }
        if matches!(s.get(i), Some(b'e' | b'E')) {
            i += 1 + usize::from(matches!(s.get(i + 1), Some(b'+' | b'-')));
            let end = digits(s, i);
            if end == i {
                self.at = end;
                return self.fail("expected a digit in the exponent");
            }
            i = end;
        }
        let text = &self.text[start..i];
        if integral {
            if let Ok(v) = text.parse::<u64>() {
                push_head(self.out, 0, v);
                self.at = i;
                return Ok(());
            }
            // "-0" is no integer: it is a float -0.0, as for serde_json.
            if let Ok(v @ ..0) = text.parse::<i64>() {
                push_head(self.out, 1, !v as u64);
                self.at = i;
                return Ok(());
            }
        }
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() => {
                self.out.push(0xfb);
                self.out.extend_from_slice(&v.to_bits().to_be_bytes());
                self.at = i;
                Ok(())
            }
            _ => self.fail("number out of range"),
        }
    }
}
