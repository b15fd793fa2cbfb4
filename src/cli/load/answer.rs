//! What the producers' answers are checked for, in either encoding: an
//! error frame (`{"error": ...}`, JSON or CBOR), the frame's shape (an
//! Estimate for a bare Sample, an array of as many for an array) read from
//! its first bytes only, and, once per socket, the Estimate's top-level
//! fields against the `--fields` asked for (the one full decode).

use std::fmt::Write as _;

use clap::ValueEnum;
use serde::Serialize;

use crate::wire::fields::Fields;
use crate::wire::websocket::Message;

/// The encoding of the producer sockets' frames, both ways.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Encoding {
    /// JSON in text frames.
    #[default]
    Json,
    /// CBOR (RFC 8949) in binary frames (`?encoding=cbor`).
    Cbor,
}

impl Encoding {
    /// Its name, as on the command line and in `?encoding=`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Json => "json",
            Self::Cbor => "cbor",
        }
    }
}

/// What an answer was, as far as the cheap checks tell.
#[derive(Debug, PartialEq, Eq)]
pub enum Verdict {
    /// An Estimate, or an array of them, of the frame's size.
    Estimates,
    /// An error frame.
    Error,
    /// Something else: why.
    Unexpected(String),
}

/// The key `"error"` as a CBOR text string: its head (major type 3, length
/// 5) and bytes.
const CBOR_ERROR_KEY: &[u8] = b"\x65error";

/// An answer to a frame of `samples` samples, on a socket of `encoding`:
/// its verdict from the frame's type and first bytes.
pub fn verdict(msg: &Message<'_>, encoding: Encoding, samples: u64) -> Verdict {
    match (msg, encoding) {
        (Message::Text(t), _) if t.starts_with(b"{\"error\"") => Verdict::Error,
        (Message::Binary(b), _) if is_cbor_error(b) => Verdict::Error,
        (Message::Text(t), Encoding::Json) => json_shape(t, samples),
        (Message::Binary(b), Encoding::Cbor) => cbor_shape(b, samples),
        (Message::Text(_), Encoding::Cbor) => Verdict::Unexpected(
            "a text frame on a socket opened with ?encoding=cbor (binary expected)".into(),
        ),
        (Message::Binary(_), Encoding::Json) => {
            Verdict::Unexpected("a binary frame on a JSON socket (text expected)".into())
        }
        (Message::Close(_), _) => Verdict::Unexpected("a close frame".into()),
    }
}

/// Whether a binary frame is a CBOR map whose first key is `"error"`.
fn is_cbor_error(b: &[u8]) -> bool {
    b.first().is_some_and(|&h| h >> 5 == 5 && h & 0x1f != 0) && b[1..].starts_with(CBOR_ERROR_KEY)
}

/// A JSON answer's shape: an object for one sample, an array else.
fn json_shape(t: &[u8], samples: u64) -> Verdict {
    match (t.first(), samples) {
        (Some(b'{'), 1) | (Some(b'['), 2..) => Verdict::Estimates,
        _ => Verdict::Unexpected(format!(
            "for a frame of {samples} sample(s), an answer starting {:?}",
            String::from_utf8_lossy(&t[..t.len().min(24)])
        )),
    }
}

/// A CBOR answer's shape: a map for one sample, an array of `samples`
/// items else (the array's head read, nothing after it).
fn cbor_shape(b: &[u8], samples: u64) -> Verdict {
    let Some(&h) = b.first() else {
        return Verdict::Unexpected("an empty binary frame".into());
    };
    let (major, info) = (h >> 5, h & 0x1f);
    let ok = match (major, samples) {
        (5, 1) => true,
        (4, 2..) => array_len(info, &b[1..]) == Some(samples),
        _ => false,
    };
    if ok {
        Verdict::Estimates
    } else {
        Verdict::Unexpected(format!(
            "for a frame of {samples} sample(s), a CBOR item of major type {major} (head {h:#04x})"
        ))
    }
}

/// The length in a CBOR array head whose additional information is `info`
/// and whose argument bytes start `rest` (None if indefinite or cut short).
fn array_len(info: u8, rest: &[u8]) -> Option<u64> {
    let size = match info {
        0..=23 => return Some(info.into()),
        24 => 1,
        25 => 2,
        26 => 4,
        27 => 8,
        _ => return None,
    };
    let arg = rest.get(..size)?;
    Some(arg.iter().fold(0, |n, &b| n << 8 | u64::from(b)))
}

/// The top-level keys of an Estimate, in their order on the wire, or of the
/// first Estimate of an array; the values skipped (read, not kept).
struct Keys(Vec<String>);

impl<'de> serde::Deserialize<'de> for Keys {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(KeysVisitor)
    }
}

struct KeysVisitor;

impl<'de> serde::de::Visitor<'de> for KeysVisitor {
    type Value = Keys;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("an Estimate (a map) or an array of them")
    }

    fn visit_map<A: serde::de::MapAccess<'de>>(self, mut m: A) -> Result<Keys, A::Error> {
        let mut keys = Vec::new();
        while let Some((k, _)) = m.next_entry::<String, serde::de::IgnoredAny>()? {
            keys.push(k);
        }
        Ok(Keys(keys))
    }

    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut s: A) -> Result<Keys, A::Error> {
        let first: Keys = s
            .next_element()?
            .ok_or_else(|| serde::de::Error::custom("an empty array"))?;
        while s.next_element::<serde::de::IgnoredAny>()?.is_some() {}
        Ok(first)
    }
}

/// The top-level keys of an answer's (first) Estimate, the whole answer read.
fn estimate_keys(msg: &Message<'_>) -> Result<Vec<String>, String> {
    let keys: Keys = match msg {
        Message::Text(t) => serde_json::from_slice(t).map_err(|e| format!("not JSON: {e}"))?,
        Message::Binary(b) => ciborium::from_reader(*b).map_err(|e| format!("not CBOR: {e}"))?,
        Message::Close(_) => return Err("a close frame".into()),
    };
    Ok(keys.0)
}

/// Checks that an Estimate answer holds only fields of `fields`, in their
/// order on the wire, and its `t` if that is one of them: the reason if not.
/// (Fields an estimate may leave out, such as `revises`, are not required.)
pub fn check_fields(msg: &Message<'_>, fields: Fields) -> Result<(), String> {
    let keys = estimate_keys(msg)?;
    let mut last = None;
    for k in &keys {
        let Some(i) = Fields::position(k).filter(|_| fields.contains(k)) else {
            return Err(format!(
                "field \"{k}\" in an answer (asked for: {}); its fields: {}",
                list(fields),
                keys.join(",")
            ));
        };
        if last.is_some_and(|l| l > i) {
            return Err(format!("fields out of order: {}", keys.join(",")));
        }
        last = Some(i);
    }
    if fields.contains("t") && !keys.iter().any(|k| k == "t") {
        return Err(format!("no \"t\" in an answer: {}", keys.join(",")));
    }
    Ok(())
}

/// `fields` as a list, or "all".
pub fn list(fields: Fields) -> String {
    if fields.is_all() {
        return "all".into();
    }
    let mut s = String::new();
    let _ = write!(s, "{fields}");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cbor(json: &str) -> Vec<u8> {
        let mut out = Vec::new();
        crate::wire::cbor::json_to_cbor(json, &mut out).unwrap();
        out
    }

    #[test]
    fn tells_errors_from_estimates_in_both_encodings() {
        let err = r#"{"error":{"code":"invalid_sample","message":"x"}}"#;
        let one = r#"{"t":0.01,"centre":[1,2]}"#;
        let two = r#"[{"t":0.01},{"t":0.02}]"#;
        use Encoding::*;
        use Message::*;
        assert_eq!(verdict(&Text(err.as_bytes()), Json, 1), Verdict::Error);
        assert_eq!(verdict(&Binary(&cbor(err)), Cbor, 1), Verdict::Error);
        // An error is told as an error whatever the frame type.
        assert_eq!(verdict(&Text(err.as_bytes()), Cbor, 3), Verdict::Error);
        assert_eq!(verdict(&Text(one.as_bytes()), Json, 1), Verdict::Estimates);
        assert_eq!(verdict(&Binary(&cbor(one)), Cbor, 1), Verdict::Estimates);
        assert_eq!(verdict(&Text(two.as_bytes()), Json, 2), Verdict::Estimates);
        assert_eq!(verdict(&Binary(&cbor(two)), Cbor, 2), Verdict::Estimates);
        // Wrong shapes and frame types.
        for (m, e, n) in [
            (Binary(&cbor(two)), Cbor, 3),
            (Binary(&cbor(one)), Cbor, 2),
            (Binary(&cbor(two)), Cbor, 1),
            (Text(one.as_bytes()), Cbor, 1),
            (Binary(&cbor(one)), Json, 1),
            (Text(two.as_bytes()), Json, 1),
            (Text(b"null"), Json, 1),
            (Binary(b""), Cbor, 1),
        ] {
            assert!(matches!(verdict(&m, e, n), Verdict::Unexpected(_)), "{m:?}");
        }
        // A long array's head (24 items and more take an argument byte).
        let long = format!("[{}]", vec!["{}"; 30].join(","));
        assert_eq!(verdict(&Binary(&cbor(&long)), Cbor, 30), Verdict::Estimates);
        // A map whose first key is not "error" is no error.
        let not = cbor(r#"{"errors":1}"#);
        assert!(!is_cbor_error(&not));
    }

    #[test]
    fn checks_the_fields_asked_for() {
        let f = Fields::parse("t,centre,bounds").unwrap();
        let ok = r#"{"t":0.01,"centre":[1],"bounds":[[0,1]]}"#;
        let extra = r#"{"seq":1,"t":0.01,"centre":[1]}"#;
        let order = r#"{"centre":[1],"t":0.01}"#;
        let no_t = r#"{"centre":[1]}"#;
        for m in [Message::Text(ok.as_bytes()), Message::Binary(&cbor(ok))] {
            assert_eq!(check_fields(&m, f), Ok(()));
        }
        let batch = format!("[{ok},{ok}]");
        assert_eq!(check_fields(&Message::Binary(&cbor(&batch)), f), Ok(()));
        for bad in [extra, order, no_t] {
            assert!(check_fields(&Message::Text(bad.as_bytes()), f).is_err());
            assert!(check_fields(&Message::Binary(&cbor(bad)), f).is_err());
        }
        assert_eq!(
            check_fields(&Message::Text(extra.as_bytes()), Fields::ALL),
            Ok(())
        );
        assert_eq!(list(Fields::ALL), "all");
        assert_eq!(list(f), "t,centre,bounds");
    }
}
