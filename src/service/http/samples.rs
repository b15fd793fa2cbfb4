//! A session's samples and estimates over HTTP: `POST .../samples` (a JSON
//! array or NDJSON, answered with the estimates) and `GET .../estimates`.

use std::time::Instant;

use axum::extract::State;
use axum::http::{HeaderMap, Uri, header};
use axum::response::{IntoResponse, Response};

use crate::service::app::App;
use crate::service::error::ApiError;
use crate::service::http::auth::{authorize, authorize_read_of};
use crate::service::http::extract::{Body, BodyKind, SessionId, body_kind};
use crate::service::http::query::{fields_of, parsed, query_param};
use crate::service::session::estimate::json_array;
use crate::service::session::view::Since;
use crate::service::session::{Batch, EstimateJson};
use crate::wire::batch::{Shape, parse_array, parse_ndjson};
use crate::wire::session::Kind;

fn json_response(body: String) -> Response {
    ([(header::CONTENT_TYPE, "application/json")], body).into_response()
}

/// The JSON array of `items`, streamed: each estimate goes out as the
/// string it already is (shared with the history and the subscribers),
/// never copied into one answer-sized buffer.
fn json_array_streamed(items: Vec<EstimateJson>) -> Response {
    use axum::body::Bytes;
    let last = items.len();
    let chunks = items.into_iter().enumerate().flat_map(move |(i, e)| {
        let open: &'static [u8] = if i == 0 { b"[" } else { b"," };
        let close: &'static [u8] = if i + 1 == last { b"]" } else { b"" };
        [
            Bytes::from_static(open),
            Bytes::from_owner(e),
            Bytes::from_static(close),
        ]
    });
    let chunks: Vec<Result<Bytes, std::convert::Infallible>> = if last == 0 {
        vec![Ok(Bytes::from_static(b"[]"))]
    } else {
        chunks.filter(|b| !b.is_empty()).map(Ok).collect()
    };
    let body = axum::body::Body::from_stream(futures_util::stream::iter(chunks));
    ([(header::CONTENT_TYPE, "application/json")], body).into_response()
}

/// `POST /v1/sessions/{id}/samples`.
pub async fn post_samples(
    State(app): State<App>,
    SessionId(id): SessionId,
    headers: HeaderMap,
    uri: Uri,
    Body(bytes): Body,
) -> Result<Response, ApiError> {
    let start = Instant::now();
    let session = app.session(&id).await?;
    authorize(session.token(), &headers, &uri)?;
    if session.kind == Kind::Simulation {
        return Err(ApiError::ReadOnlySession(id));
    }
    // Checked before anything is applied; all fields: streamed as held.
    let fields = Some(fields_of(&uri)?).filter(|f| !f.is_all());
    let max = app.config.max_batch;
    let parsed = match body_kind(&headers) {
        Some(BodyKind::Json) => parse_array(&bytes, max),
        Some(BodyKind::Ndjson) => parse_ndjson(&bytes, max),
        None => {
            return Err(ApiError::UnsupportedMediaType(
                "Content-Type must be application/json (an array of samples) \
                 or application/x-ndjson (one sample per line)"
                    .into(),
            ));
        }
    };
    let samples = parsed.inspect_err(|_| session.reject())?;
    let out = session
        .apply(Batch::of(&samples, Shape::Many), &app.metrics)
        .await?;
    let response = match fields {
        Some(fields) => json_response(json_array(&out, fields)),
        None => json_array_streamed(out),
    };
    app.metrics.latency_http.observe(start.elapsed());
    Ok(response)
}

/// `GET /v1/sessions/{id}/estimates?since=t&limit=n` (or `?since_seq=N`).
pub async fn get_estimates(
    State(app): State<App>,
    SessionId(id): SessionId,
    headers: HeaderMap,
    uri: Uri,
) -> Result<Response, ApiError> {
    let session = app.session(&id).await?;
    authorize_read_of(&app, &session, &headers, &uri)?;
    let since = since_param(&uri)?;
    let fields = fields_of(&uri)?;
    let limit = limit_param(&uri)?.unwrap_or(app.config.history);
    let out = session.estimates(since, limit).await?;
    let out: Vec<EstimateJson> = out.into_iter().map(|h| h.json).collect();
    Ok(json_response(json_array(&out, fields)))
}

/// `?since=t` (finite) or `?since_seq=N`, not both; neither: the latest.
fn since_param(uri: &Uri) -> Result<Since, ApiError> {
    let since: Option<f64> = parsed(uri, "since")?;
    let since_seq: Option<u64> = parsed(uri, "since_seq")?;
    match (since, since_seq) {
        (Some(_), Some(_)) => Err(ApiError::InvalidRequest(
            "since and since_seq: give one of them (a time, or the seq read last)".into(),
        )),
        (Some(s), None) if !s.is_finite() => Err(ApiError::InvalidRequest(
            "since: must be a finite number".into(),
        )),
        (Some(s), None) => Ok(Since::Time(s)),
        (None, Some(n)) => Ok(Since::Seq(n)),
        (None, None) => Ok(Since::Latest),
    }
}

/// `?limit=n`: a non-negative integer; one too large for the machine means
/// "no limit" (OpenAPI's integer has no upper bound).
fn limit_param(uri: &Uri) -> Result<Option<usize>, ApiError> {
    match query_param(uri, "limit") {
        Some(v) if !v.trim().is_empty() && v.trim().bytes().all(|b| b.is_ascii_digit()) => {
            Ok(Some(v.trim().parse().unwrap_or(usize::MAX)))
        }
        Some(_) => parsed(uri, "limit"),
        None => Ok(None),
    }
}
