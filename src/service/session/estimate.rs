//! One Estimate (or the text of a frame made of them), shared by the
//! answer, the history and every subscriber: reference-counted, never
//! copied. An estimate a session produces is held as the estimator's output
//! ([`Output`]) and written as JSON once, when a reader first needs the
//! whole of it; a client's selection of its fields is written straight
//! from the output, or cut from the text once there is one.

use std::cell::RefCell;
use std::sync::{Arc, OnceLock};

use crate::wire::cbor::{json_to_cbor, write_cbor};
use crate::wire::estimate_json::write_parts;
use crate::wire::fields::{Fields, Members, select};
use crate::wire::output::Output;

thread_local! {
    /// Where an estimate's text is written before its exact-size copy is
    /// made: a buffer that stays in cache. Written straight into a new
    /// allocation, the estimate's small writes land on memory freed from
    /// some session's history long ago (cold); profiles of 1,000 sessions
    /// put that at a quarter of the writer's time.
    static SCRATCH: RefCell<String> = RefCell::new(String::with_capacity(4096));
}

/// An Estimate, an array of them, or an error frame, sent to clients as
/// JSON.
#[derive(Clone, Debug)]
pub struct EstimateJson(Arc<Inner>);

// Behind an Arc, made once: the small variant (frames, restored estimates)
// is the rare one.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
enum Inner {
    /// A text as it came: a frame, or an estimate read back from the store.
    Text(Box<str>),
    /// An estimator's output, and its text once written.
    Output {
        output: Output,
        text: OnceLock<(Box<str>, Members)>,
    },
}

impl EstimateJson {
    /// The estimate of `output`, its text not written yet.
    pub fn of(output: Output) -> Self {
        Self(Arc::new(Inner::Output {
            output,
            text: OnceLock::new(),
        }))
    }

    /// The JSON text (for an estimator's output, written now if it was not).
    pub fn as_str(&self) -> &str {
        match &*self.0 {
            Inner::Text(json) => json,
            Inner::Output { output, text } => &text.get_or_init(|| write_whole(output)).0,
        }
    }

    /// Appends its `fields` to `out` (the text as it is unless it is an
    /// Estimate's object): from the estimator's output, or cut from the
    /// text; the same bytes either way.
    pub fn select_into(&self, fields: Fields, out: &mut String) {
        match &*self.0 {
            Inner::Text(json) => select(json, fields, out),
            Inner::Output { output, text } => match text.get() {
                Some((json, members)) => members.select(json, fields, out),
                None if fields.is_all() => out.push_str(self.as_str()),
                None => {
                    write_parts(&output.parts(), fields, out);
                }
            },
        }
    }

    /// Appends the CBOR of its `fields` to `out`: straight from the
    /// estimator's output (raw doubles, no digits), or transcoded from the
    /// text's selection; the same bytes either way.
    pub fn cbor_into(&self, fields: Fields, out: &mut Vec<u8>) {
        match &*self.0 {
            Inner::Output { output, .. } => write_cbor(&output.parts(), fields, out),
            Inner::Text(json) => with_scratch(|text| {
                select(json, fields, text);
                // The server's own JSON: it transcodes.
                let _ = json_to_cbor(text, out);
            }),
        }
    }
}

/// The whole text of `output` and where its members lie.
fn write_whole(output: &Output) -> (Box<str>, Members) {
    with_scratch(|buf| {
        let members = write_parts(&output.parts(), Fields::ALL, buf);
        (Box::from(buf.as_str()), members)
    })
}

/// Runs `write` on the scratch buffer, emptied (on a buffer of its own if
/// the scratch one is in use further up the stack).
fn with_scratch<R>(write: impl FnOnce(&mut String) -> R) -> R {
    SCRATCH.with(|scratch| match scratch.try_borrow_mut() {
        Ok(mut buf) => {
            buf.clear();
            write(&mut buf)
        }
        Err(_) => write(&mut String::with_capacity(4096)),
    })
}

/// Equal texts are equal estimates, whichever way they were made.
impl PartialEq for EstimateJson {
    fn eq(&self, other: &Self) -> bool {
        self.as_str() == other.as_str()
    }
}

impl Eq for EstimateJson {}

impl From<&str> for EstimateJson {
    fn from(s: &str) -> Self {
        Self(Arc::new(Inner::Text(s.into())))
    }
}

impl From<String> for EstimateJson {
    fn from(s: String) -> Self {
        Self(Arc::new(Inner::Text(s.into_boxed_str())))
    }
}

impl AsRef<[u8]> for EstimateJson {
    fn as_ref(&self) -> &[u8] {
        self.as_str().as_bytes()
    }
}

/// A JSON array of the `fields` of estimates (all of them: each as it is).
pub fn json_array(items: &[EstimateJson], fields: Fields) -> String {
    let mut s = String::with_capacity(256 * items.len() + 2);
    json_array_into(items, fields, &mut s);
    s
}

/// Appends [`json_array`] of `items` to `out`.
pub fn json_array_into(items: &[EstimateJson], fields: Fields, out: &mut String) {
    out.push('[');
    for (i, e) in items.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        e.select_into(fields, out);
    }
    out.push(']');
}
