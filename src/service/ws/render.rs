//! How estimates go out: the fields a client asked for (`?fields=`), in the
//! encoding a socket asked for (`?encoding=json|cbor`), each written as it
//! goes out from the estimate as the session holds it
//! ([`EstimateJson`]: its whole text is written once, when a full-JSON
//! reader needs it; a selection and CBOR straight from the estimator's
//! output).

use std::cell::RefCell;

use axum::http::Uri;

use crate::service::error::ApiError;
use crate::service::http::query::{fields_of, query_param};
use crate::service::session::EstimateJson;
use crate::service::session::estimate::json_array_into;
use crate::service::ws::socket::ServerSocket;
use crate::wire::batch::Shape;
use crate::wire::cbor::{json_to_cbor, push_array_head};
use crate::wire::fields::Fields;

thread_local! {
    /// Where a selection or a CBOR item is written before it is queued.
    static TEXT: RefCell<String> = RefCell::new(String::with_capacity(4096));
    static BYTES: RefCell<Vec<u8>> = RefCell::new(Vec::with_capacity(4096));
}

/// The encoding of a socket's frames, both ways.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Encoding {
    /// JSON in text frames.
    #[default]
    Json,
    /// CBOR (RFC 8949) in binary frames.
    Cbor,
}

/// An answer to send, written in the socket's fields and encoding as it
/// is queued: no copy of an estimate is made for it.
pub enum Wire {
    /// Estimates, in the frame's shape (one, or an array).
    Estimates(Vec<EstimateJson>, Shape),
    /// A frame that is not an estimate: an error, or null (nothing to answer).
    Notice(EstimateJson),
}

/// What a client gets of each estimate, and how.
#[derive(Clone, Copy, Debug)]
pub struct Render {
    /// The fields.
    pub fields: Fields,
    /// The encoding.
    pub encoding: Encoding,
}

impl Default for Render {
    fn default() -> Self {
        Self {
            fields: Fields::ALL,
            encoding: Encoding::Json,
        }
    }
}

impl Render {
    /// A socket's `?fields=` and `?encoding=` (default JSON).
    pub fn of(uri: &Uri) -> Result<Self, ApiError> {
        let encoding = match query_param(uri, "encoding").as_deref() {
            None | Some("json") => Encoding::Json,
            Some("cbor") => Encoding::Cbor,
            Some(other) => {
                return Err(ApiError::InvalidRequest(format!(
                    "query parameter encoding={other:?}: must be json or cbor"
                )));
            }
        };
        Ok(Self {
            fields: fields_of(uri)?,
            encoding,
        })
    }

    /// Queues estimate `e` on `socket`, its fields selected.
    pub fn queue_estimate(&self, socket: &mut ServerSocket, e: &EstimateJson) {
        match self.encoding {
            Encoding::Json if self.fields.is_all() => socket.queue_text(e.as_str()),
            Encoding::Json => TEXT.with_borrow_mut(|text| {
                text.clear();
                e.select_into(self.fields, text);
                socket.queue_text(text);
            }),
            Encoding::Cbor => BYTES.with_borrow_mut(|bytes| {
                bytes.clear();
                e.cbor_into(self.fields, bytes);
                socket.queue_binary(bytes);
            }),
        }
    }

    /// Queues the JSON frame `json` on `socket` as it is: an event, an
    /// error or a notice.
    pub fn queue_notice(&self, socket: &mut ServerSocket, json: &str) {
        match self.encoding {
            Encoding::Json => socket.queue_text(json),
            Encoding::Cbor => BYTES.with_borrow_mut(|bytes| {
                bytes.clear();
                // The server's own JSON: it transcodes.
                let _ = json_to_cbor(json, bytes);
                socket.queue_binary(bytes);
            }),
        }
    }

    /// Queues the answer `wire` on `socket`.
    pub fn queue(&self, socket: &mut ServerSocket, wire: &Wire) {
        match wire {
            Wire::Estimates(out, Shape::One) if out.len() == 1 => {
                self.queue_estimate(socket, &out[0]);
            }
            Wire::Estimates(out, _) => self.queue_array(socket, out),
            Wire::Notice(json) => self.queue_notice(socket, json.as_str()),
        }
    }

    /// Queues estimates `out` on `socket` as one array.
    fn queue_array(&self, socket: &mut ServerSocket, out: &[EstimateJson]) {
        match self.encoding {
            Encoding::Json => TEXT.with_borrow_mut(|text| {
                text.clear();
                json_array_into(out, self.fields, text);
                socket.queue_text(text);
            }),
            Encoding::Cbor => BYTES.with_borrow_mut(|bytes| {
                bytes.clear();
                push_array_head(bytes, out.len());
                for e in out {
                    e.cbor_into(self.fields, bytes);
                }
                socket.queue_binary(bytes);
            }),
        }
    }
}
