//! One serialized Estimate (or the text of a frame made of them), shared by
//! the answer, the history and every subscriber: written once,
//! reference-counted, never copied again; a client's selection of its
//! fields is cut from that text.

use std::sync::Arc;

use crate::wire::fields::{Fields, select};

/// A JSON text sent to clients as it is: an Estimate, an array of them, or
/// an error frame.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EstimateJson(Arc<str>);

impl EstimateJson {
    /// The JSON text.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// Its length, bytes.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// Whether it is empty (never, for a written estimate).
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

impl From<&str> for EstimateJson {
    fn from(s: &str) -> Self {
        Self(Arc::from(s))
    }
}

impl From<String> for EstimateJson {
    fn from(s: String) -> Self {
        Self(Arc::from(s))
    }
}

impl AsRef<[u8]> for EstimateJson {
    fn as_ref(&self) -> &[u8] {
        self.0.as_bytes()
    }
}

/// A JSON array of the `fields` of pre-serialized estimates (all of them:
/// each as it is).
pub fn json_array(items: &[EstimateJson], fields: Fields) -> String {
    let len = items.iter().map(|e| e.len() + 1).sum::<usize>() + 2;
    let mut s = String::with_capacity(len);
    s.push('[');
    for (i, e) in items.iter().enumerate() {
        if i > 0 {
            s.push(',');
        }
        select(e.as_str(), fields, &mut s);
    }
    s.push(']');
    s
}

/// The `fields` of one pre-serialized estimate.
pub fn selected(e: &EstimateJson, fields: Fields) -> EstimateJson {
    if fields.is_all() {
        return e.clone();
    }
    let mut s = String::with_capacity(e.len());
    select(e.as_str(), fields, &mut s);
    s.into()
}
