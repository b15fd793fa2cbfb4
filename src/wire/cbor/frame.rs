//! Binary WebSocket frames of samples: one CBOR Sample map or an array of
//! them, read into the same [`Sample`]s with the same checks and errors as
//! the JSON text frames of [`parse_frame`](crate::wire::batch::parse_frame).

use serde::de::{DeserializeOwned, IgnoredAny};

use crate::wire::Sample;
use crate::wire::batch::{BatchError, Frame};

#[cfg(test)]
mod tests;

/// How deep ciborium may recurse into one item (serde_json's limit; a
/// Sample needs 2).
const RECURSION_LIMIT: usize = 128;

type DeError = ciborium::de::Error<std::io::Error>;

/// One binary WebSocket frame: a CBOR Sample (a map) or an array of at most
/// `max_batch` Samples. A number may be any CBOR float or an integer. An
/// error names the sample ("sample 3: ..."), as for a text frame; an array
/// longer than `max_batch` is refused before its samples are read.
pub fn parse_cbor_frame(bytes: &[u8], max_batch: usize) -> Result<Frame, BatchError> {
    let Some(&first) = bytes.first() else {
        return Err(syntax(String::new(), "an empty frame".into()));
    };
    let mut rest = bytes;
    let frame = match first >> 5 {
        5 => Frame::One(item::<Sample>(&mut rest, bytes.len(), None)?),
        4 => Frame::Many(array(&mut rest, bytes.len(), max_batch)?),
        _ => {
            item::<IgnoredAny>(&mut rest, bytes.len(), None).map_err(as_syntax)?;
            end(rest, bytes.len())?;
            return Err(BatchError::Shape {
                what: "a binary frame holds one CBOR Sample map or an array of Samples".into(),
            });
        }
    };
    end(rest, bytes.len())?;
    Ok(frame)
}

/// The samples of the array at the start of `rest`, which is left after it.
fn array(rest: &mut &[u8], total: usize, max: usize) -> Result<Vec<Sample>, BatchError> {
    let (len, head) = array_head(rest)?;
    if len.is_some_and(|n| n > max as u64) {
        return Err(BatchError::TooLarge { max });
    }
    *rest = &rest[head..];
    // A Sample takes 4 bytes at least: no claimed length reserves more.
    let capacity = len.map_or(0, |n| n as usize).min(rest.len() / 4);
    let mut samples = Vec::with_capacity(capacity);
    loop {
        match len {
            Some(n) if samples.len() as u64 == n => break,
            None if rest.first() == Some(&0xff) => {
                *rest = &rest[1..];
                break;
            }
            _ if samples.len() >= max => return Err(BatchError::TooLarge { max }),
            _ => samples.push(item::<Sample>(rest, total, Some(samples.len()))?),
        }
    }
    Ok(samples)
}

/// The length of the array whose head starts `bytes` (None when of
/// indefinite length) and the head's size.
fn array_head(bytes: &[u8]) -> Result<(Option<u64>, usize), BatchError> {
    let size = match bytes[0] & 0x1f {
        n @ 0..=23 => return Ok((Some(n.into()), 1)),
        24 => 1,
        25 => 2,
        26 => 4,
        27 => 8,
        31 => return Ok((None, 1)),
        _ => return Err(syntax(String::new(), "a malformed array head".into())),
    };
    match bytes.get(1..=size) {
        Some(arg) => Ok((
            Some(arg.iter().fold(0, |n, &b| n << 8 | u64::from(b))),
            1 + size,
        )),
        None => Err(syntax(String::new(), "cut short".into())),
    }
}

/// The data item at the start of `rest`, which is left after it; `index`
/// is the sample's in an array (for the error's message), `total` the
/// frame's length (for the error's byte offset).
fn item<T: DeserializeOwned>(
    rest: &mut &[u8],
    total: usize,
    index: Option<usize>,
) -> Result<T, BatchError> {
    let offset = total - rest.len();
    let at = || index.map_or_else(|| "sample".to_string(), |i| format!("sample {i}"));
    ciborium::de::from_reader_with_recursion_limit(&mut *rest, RECURSION_LIMIT).map_err(
        |e: DeError| match e {
            DeError::Semantic(_, what) => BatchError::CborSample { at: at(), what },
            DeError::Io(_) => syntax(at(), "cut short".into()),
            DeError::Syntax(o) => syntax(at(), format!("a malformed item at byte {}", offset + o)),
            DeError::RecursionLimitExceeded => syntax(at(), "nested too deep".into()),
        },
    )
}

/// Refuses bytes after the frame's item.
fn end(rest: &[u8], total: usize) -> Result<(), BatchError> {
    match rest.is_empty() {
        true => Ok(()),
        false => Err(syntax(
            String::new(),
            format!(
                "trailing bytes after the item (from byte {})",
                total - rest.len()
            ),
        )),
    }
}

fn syntax(at: String, what: String) -> BatchError {
    BatchError::CborSyntax { at, what }
}

/// An error reading what is no sample: of CBOR (a break or an unknown
/// simple value where an item should be is malformed too).
fn as_syntax(e: BatchError) -> BatchError {
    match e {
        BatchError::CborSample { what, .. } => syntax(String::new(), what),
        BatchError::CborSyntax { what, .. } => syntax(String::new(), what),
        e => e,
    }
}
