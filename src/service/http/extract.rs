//! Request extractors whose rejections are [`ApiError`]s (so that bad JSON, a
//! wrong Content-Type or a body over the limit answer in the service's shape).

use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::request::Parts;
use axum::http::{HeaderMap, StatusCode, header};
use serde::de::DeserializeOwned;

use crate::service::app::App;
use crate::service::error::ApiError;
use crate::service::net::deadline::BodyTimeout;
use crate::wire::batch::BatchError;

/// What a body's Content-Type says it is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BodyKind {
    /// `application/json` (or `+json`).
    Json,
    /// `application/x-ndjson` (or `application/jsonl`).
    Ndjson,
}

/// The body kind of a request, from its Content-Type.
pub fn body_kind(headers: &HeaderMap) -> Option<BodyKind> {
    let ct = headers.get(header::CONTENT_TYPE)?.to_str().ok()?;
    let essence = ct.split(';').next()?.trim().to_ascii_lowercase();
    match essence.as_str() {
        "application/json" => Some(BodyKind::Json),
        "application/x-ndjson" | "application/jsonl" | "application/x-jsonlines" => {
            Some(BodyKind::Ndjson)
        }
        e if e.starts_with("application/") && e.ends_with("+json") => Some(BodyKind::Json),
        _ => None,
    }
}

/// The raw body, within the server's size limit.
pub struct Body(pub Bytes);

impl FromRequest<App> for Body {
    type Rejection = ApiError;
    async fn from_request(req: Request, state: &App) -> Result<Self, ApiError> {
        // The limit itself is the router's DefaultBodyLimit.
        let limit = state.config.max_body_bytes;
        Bytes::from_request(req, state)
            .await
            .map(Body)
            .map_err(|r| {
                if r.status() == StatusCode::PAYLOAD_TOO_LARGE {
                    ApiError::PayloadTooLarge {
                        what: "request body",
                        max: limit,
                    }
                } else if let Some(t) = BodyTimeout::find(&r) {
                    ApiError::RequestTimeout(t.to_string())
                } else {
                    ApiError::InvalidRequest(format!("reading the body: {r}"))
                }
            })
    }
}

/// A JSON body (Content-Type `application/json`) deserialized as `T`.
pub struct JsonBody<T>(pub T);

impl<T: DeserializeOwned> FromRequest<App> for JsonBody<T> {
    type Rejection = ApiError;
    async fn from_request(req: Request, state: &App) -> Result<Self, ApiError> {
        if body_kind(req.headers()) != Some(BodyKind::Json) {
            return Err(ApiError::UnsupportedMediaType(
                "Content-Type must be application/json".into(),
            ));
        }
        let Body(bytes) = Body::from_request(req, state).await?;
        serde_json::from_slice(&bytes)
            .map(JsonBody)
            .map_err(|e| BatchError::shape(e, "").into())
    }
}

/// The `{id}` of a session path.
pub struct SessionId(pub String);

impl FromRequestParts<App> for SessionId {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut Parts, state: &App) -> Result<Self, ApiError> {
        axum::extract::Path::<String>::from_request_parts(parts, state)
            .await
            .map(|p| SessionId(p.0))
            .map_err(|e| ApiError::InvalidRequest(format!("session id: {e}")))
    }
}
