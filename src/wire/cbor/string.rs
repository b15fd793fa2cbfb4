//! JSON strings transcoded to CBOR text strings, unescaped on the way.

use super::{CborError, Transcoder, push_head};

impl Transcoder<'_> {
    /// A string (at its opening quote) as a text string: its unescaped
    /// length first, then its bytes.
    pub(super) fn string(&mut self) -> Result<(), CborError> {
        let start = self.at + 1;
        let (mut i, mut len, mut escaped) = (start, 0usize, false);
        loop {
            match self.s.get(i) {
                Some(b'"') => break,
                Some(b'\\') => {
                    let (c, step) = self.escape(i)?;
                    (len, i, escaped) = (len + c.len_utf8(), i + step, true);
                }
                Some(0..0x20) => {
                    self.at = i;
                    return self.fail("control character in a string");
                }
                Some(_) => (len, i) = (len + 1, i + 1),
                None => {
                    self.at = i;
                    return self.fail("cut short: string not closed");
                }
            }
        }
        push_head(self.out, 3, len as u64);
        if !escaped {
            self.out.extend_from_slice(&self.s[start..i]);
        } else {
            let mut run = start;
            let mut j = start;
            while j < i {
                if self.s[j] == b'\\' {
                    self.out.extend_from_slice(&self.s[run..j]);
                    let (c, step) = self.escape(j)?;
                    let mut utf8 = [0u8; 4];
                    self.out
                        .extend_from_slice(c.encode_utf8(&mut utf8).as_bytes());
                    j += step;
                    run = j;
                } else {
                    j += 1;
                }
            }
            self.out.extend_from_slice(&self.s[run..i]);
        }
        self.at = i + 1;
        Ok(())
    }

    /// The character of the escape at `i` (its backslash) and the escape's
    /// length: `\n`-style, `\uXXXX`, or a surrogate pair `\uD83D\uDE00`.
    fn escape(&self, i: usize) -> Result<(char, usize), CborError> {
        let bad = |what| Err(CborError { at: i, what });
        let c = match self.s.get(i + 1) {
            Some(b'"') => '"',
            Some(b'\\') => '\\',
            Some(b'/') => '/',
            Some(b'b') => '\u{8}',
            Some(b'f') => '\u{c}',
            Some(b'n') => '\n',
            Some(b'r') => '\r',
            Some(b't') => '\t',
            Some(b'u') => {
                let Some(hi) = self.hex4(i + 2) else {
                    return bad("expected 4 hex digits after \\u");
                };
                if !(0xd800..0xe000).contains(&hi) {
                    return Ok((char::from_u32(hi).unwrap_or('\u{fffd}'), 6));
                }
                if hi >= 0xdc00 || self.s.get(i + 6..i + 8) != Some(b"\\u") {
                    return bad("lone surrogate in a \\u escape");
                }
                return match self.hex4(i + 8) {
                    Some(lo @ 0xdc00..0xe000) => {
                        let c = 0x10000 + ((hi - 0xd800) << 10) + (lo - 0xdc00);
                        Ok((char::from_u32(c).unwrap_or('\u{fffd}'), 12))
                    }
                    _ => bad("lone surrogate in a \\u escape"),
                };
            }
            _ => return bad("invalid escape"),
        };
        Ok((c, 2))
    }

    fn hex4(&self, i: usize) -> Option<u32> {
        let digits = self.s.get(i..i + 4)?;
        digits
            .iter()
            .try_fold(0u32, |v, &d| Some(v << 4 | char::from(d).to_digit(16)?))
    }
}
