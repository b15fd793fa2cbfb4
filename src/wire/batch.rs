//! Parsing batches of samples (JSON array, NDJSON, WebSocket frame) with
//! errors that name the sample index, before anything is applied.

use std::cell::Cell;

use serde::de::{self, DeserializeSeed, IgnoredAny, SeqAccess, Visitor};
use serde_json::error::Category;

use crate::wire::{ErrorCode, Sample};

/// What one WebSocket text frame holds.
#[derive(Debug)]
pub enum Frame {
    /// A single Sample object: answered with a single Estimate.
    One(Sample),
    /// An array of Samples: answered with an array of Estimates.
    Many(Vec<Sample>),
}

/// How a batch came: one Sample (answered with one Estimate, its errors
/// about "sample") or an array (answered with an array, its errors naming
/// the index).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    /// A single Sample object.
    One,
    /// An array of Samples (an HTTP batch, an array frame).
    Many,
}

impl Frame {
    /// How the frame came.
    pub fn shape(&self) -> Shape {
        match self {
            Frame::One(_) => Shape::One,
            Frame::Many(_) => Shape::Many,
        }
    }

    /// The samples of the frame.
    pub fn samples(&self) -> &[Sample] {
        match self {
            Frame::One(s) => std::slice::from_ref(s),
            Frame::Many(v) => v,
        }
    }
}

/// serde_json's message without its " at line L column C" suffix.
pub fn message(e: &serde_json::Error) -> String {
    let s = e.to_string();
    let suffix = format!(" at line {} column {}", e.line(), e.column());
    s.strip_suffix(&suffix).map(str::to_string).unwrap_or(s)
}

/// `"{what}: "`, or nothing for an empty `what`.
fn prefix(what: &str) -> String {
    if what.is_empty() {
        String::new()
    } else {
        format!("{what}: ")
    }
}

/// Why a batch of samples (or one frame) was refused, before anything was
/// applied; the message names the sample (and NDJSON line).
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    /// More samples than `max`.
    #[error("batch has more than {max} samples (the server's --max-batch)")]
    TooLarge {
        /// The limit.
        max: usize,
    },
    /// Not JSON, or cut short.
    #[error("{}invalid JSON: {} (line {}, column {})", prefix(at), message(json), json.line(), json.column())]
    Syntax {
        /// Which sample ("sample 3", "sample 0 (line 2)"), or empty.
        at: String,
        /// serde_json's account.
        json: serde_json::Error,
    },
    /// A sample of the wrong shape (unknown field, `t` not a number, ...).
    #[error("{at}: {}", message(json))]
    Sample {
        /// Which sample.
        at: String,
        /// serde_json's account.
        json: serde_json::Error,
    },
    /// A binary frame that is not CBOR, or cut short, or with bytes after
    /// its item.
    #[error("{}invalid CBOR: {what}", prefix(at))]
    CborSyntax {
        /// Which sample ("sample 3"), or empty.
        at: String,
        /// What is wrong, and where.
        what: String,
    },
    /// A CBOR sample of the wrong shape (unknown field, `t` not a number, ...).
    #[error("{at}: {what}")]
    CborSample {
        /// Which sample.
        at: String,
        /// ciborium's (serde's) account.
        what: String,
    },
    /// JSON (or CBOR), but not a batch (or frame) of samples.
    #[error("{what}")]
    Shape {
        /// What was expected, and serde_json's account if any.
        what: String,
    },
}

impl BatchError {
    /// The error's code in the API's vocabulary.
    pub fn code(&self) -> ErrorCode {
        match self {
            BatchError::TooLarge { .. } => ErrorCode::BatchTooLarge,
            BatchError::Syntax { .. } | BatchError::CborSyntax { .. } => ErrorCode::InvalidJson,
            BatchError::Sample { .. } | BatchError::CborSample { .. } => ErrorCode::InvalidSample,
            BatchError::Shape { .. } => ErrorCode::InvalidRequest,
        }
    }

    /// `json`, a failure to read sample `at`: of syntax, or of shape.
    fn sample(json: serde_json::Error, at: String) -> Self {
        match json.classify() {
            Category::Data => BatchError::Sample { at, json },
            _ => BatchError::Syntax { at, json },
        }
    }

    /// `json`, a failure to read something that is not a sample (a batch's
    /// array, a frame, a request body): of syntax, or (with `expected` before
    /// serde_json's message) of shape.
    pub fn shape(json: serde_json::Error, expected: &str) -> Self {
        match json.classify() {
            Category::Data => BatchError::Shape {
                what: format!("{expected}{}", message(&json)),
            },
            _ => BatchError::Syntax {
                at: String::new(),
                json,
            },
        }
    }
}

struct BatchSeed<'a> {
    max: usize,
    at: &'a Cell<Option<usize>>,
    too_many: &'a Cell<bool>,
}

impl<'de> DeserializeSeed<'de> for BatchSeed<'_> {
    type Value = Vec<Sample>;
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Vec<Sample>, D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de> Visitor<'de> for BatchSeed<'_> {
    type Value = Vec<Sample>;
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("an array of samples")
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<Sample>, A::Error> {
        let mut v = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(self.max));
        loop {
            self.at.set(Some(v.len()));
            match seq.next_element::<Sample>()? {
                Some(_) if v.len() >= self.max => {
                    self.too_many.set(true);
                    return Err(de::Error::custom("too many samples"));
                }
                Some(s) => v.push(s),
                None => break,
            }
        }
        self.at.set(None);
        Ok(v)
    }
}

/// A JSON array of at most `max` samples.
pub fn parse_array(bytes: &[u8], max: usize) -> Result<Vec<Sample>, BatchError> {
    let at = Cell::new(None);
    let too_many = Cell::new(false);
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let seed = BatchSeed {
        max,
        at: &at,
        too_many: &too_many,
    };
    let result = seed.deserialize(&mut de).and_then(|v| de.end().map(|()| v));
    result.map_err(|e| {
        if too_many.get() {
            return BatchError::TooLarge { max };
        }
        match at.get() {
            Some(i) => BatchError::sample(e, format!("sample {i}")),
            None => BatchError::shape(e, "expected a JSON array of samples: "),
        }
    })
}

/// Newline-delimited samples (blank lines skipped), at most `max`.
pub fn parse_ndjson(bytes: &[u8], max: usize) -> Result<Vec<Sample>, BatchError> {
    let mut v = Vec::new();
    for (line_no, line) in bytes.split(|&b| b == b'\n').enumerate() {
        if line.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        if v.len() >= max {
            return Err(BatchError::TooLarge { max });
        }
        let what = format!("sample {} (line {})", v.len(), line_no + 1);
        match serde_json::from_slice::<Sample>(line) {
            Ok(s) => v.push(s),
            Err(e) => return Err(BatchError::sample(e, what)),
        }
    }
    Ok(v)
}

/// One WebSocket text frame: a Sample or an array of at most `max` Samples.
pub fn parse_frame(text: &str, max: usize) -> Result<Frame, BatchError> {
    match text.trim_start().as_bytes().first() {
        Some(b'[') => parse_array(text.as_bytes(), max).map(Frame::Many),
        Some(b'{') => serde_json::from_str::<Sample>(text)
            .map(Frame::One)
            .map_err(|e| BatchError::sample(e, "sample".into())),
        _ => match serde_json::from_str::<IgnoredAny>(text) {
            Ok(_) => Err(BatchError::Shape {
                what: "a frame holds one Sample object or an array of Samples".into(),
            }),
            Err(e) => Err(BatchError::shape(e, "")),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_errors_name_the_index() {
        let ok = parse_array(br#"[{"t":0.1,"y":[1,2]},{"t":0.2,"u":3}]"#, 10).unwrap();
        assert_eq!(ok.len(), 2);
        let e = parse_array(br#"[{"t":0.1},{"t":0.2,"x":1}]"#, 10).unwrap_err();
        assert_eq!(e.code(), ErrorCode::InvalidSample);
        assert!(e.to_string().starts_with("sample 1: unknown field"), "{e}");
        let e = parse_array(br#"[{"t":0.1},{"t":0.2"#, 10).unwrap_err();
        assert_eq!(e.code(), ErrorCode::InvalidJson);
        assert!(e.to_string().starts_with("sample 1: invalid JSON"), "{e}");
        let e = parse_array(br#"{"t":0.1}"#, 10).unwrap_err();
        assert_eq!(e.code(), ErrorCode::InvalidRequest, "{e}");
        let e = parse_array(br#"[{"t":1},{"t":2},{"t":3}]"#, 2).unwrap_err();
        assert_eq!(e.code(), ErrorCode::BatchTooLarge);
        let e = parse_array(br#"[{"t":1}] x"#, 2).unwrap_err();
        assert_eq!(e.code(), ErrorCode::InvalidJson);
        assert!(parse_array(b"[]", 2).unwrap().is_empty());
    }

    #[test]
    fn ndjson_and_frames() {
        let v = parse_ndjson(b"{\"t\":1}\n\n{\"t\":2}\n", 5).unwrap();
        assert_eq!(v.len(), 2);
        let e = parse_ndjson(b"{\"t\":1}\n{\"t\":\"a\"}\n", 5).unwrap_err();
        assert!(e.to_string().starts_with("sample 1 (line 2)"), "{e}");
        assert!(matches!(
            parse_frame(r#" {"t":1}"#, 5).unwrap(),
            Frame::One(_)
        ));
        assert!(matches!(parse_frame("[]", 5).unwrap(), Frame::Many(_)));
        assert_eq!(
            parse_frame("5", 5).unwrap_err().code(),
            ErrorCode::InvalidRequest
        );
        assert_eq!(
            parse_frame("nope", 5).unwrap_err().code(),
            ErrorCode::InvalidJson
        );
    }
}
