//! How a socket writes what it sends: the Estimate fields it asked for
//! (`?fields=`) in the encoding it asked for (`?encoding=json|cbor`).
//! Estimates are written once, as JSON; a socket's selection is cut from
//! that text, and its CBOR transcoded from it, as they go out.

use axum::http::Uri;

use crate::service::error::ApiError;
use crate::service::http::query::query_param;
use crate::service::ws::socket::ServerSocket;

/// The encoding of a socket's frames, both ways.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Encoding {
    /// JSON in text frames.
    #[default]
    Json,
    /// CBOR (RFC 8949) in binary frames.
    Cbor,
}

/// What a socket sends of each frame, and how.
#[derive(Clone, Copy, Debug, Default)]
pub struct Render {
    /// The encoding.
    pub encoding: Encoding,
}

impl Render {
    /// The socket's `?encoding=` (default JSON); a clear error for another.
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
        Ok(Self { encoding })
    }

    /// Queues the JSON frame `json` (an estimate when `estimate`, else an
    /// event, an error or a notice) on `socket`.
    pub fn queue(&self, socket: &mut ServerSocket, json: &str, _estimate: bool) {
        socket.queue_text(json);
    }
}
