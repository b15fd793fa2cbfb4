//! A session under its user's control over HTTP: `POST .../reset` and `PUT
//! .../model` (writes: the token), `GET .../state` (an export of
//! everything: the token too), and `GET .../predict?t=` (the token too: it
//! changes nothing, but spends CPU up to a request's budget).

use axum::Json;
use axum::extract::State;
use axum::http::{HeaderMap, Uri, header};
use axum::response::{IntoResponse, Response};
use serde_json::Value;
use serde_json::value::RawValue;

use crate::service::app::App;
use crate::service::error::ApiError;
use crate::service::http::auth::authorize;
use crate::service::http::extract::{Body, BodyKind, SessionId, body_kind};
use crate::service::http::query::parsed;
use crate::service::session::View;
use crate::wire::batch::BatchError;
use crate::wire::model::{ResetSpec, parse_model};

fn json_response(body: impl Into<String>) -> Response {
    ([(header::CONTENT_TYPE, "application/json")], body.into()).into_response()
}

/// A JSON object body: 415 unless its Content-Type says JSON, 400 unless
/// it is JSON and an object (serde would take a struct from an array too).
fn json_body<'a, T: serde::Deserialize<'a>>(
    headers: &HeaderMap,
    bytes: &'a [u8],
    what: &str,
) -> Result<T, ApiError> {
    if body_kind(headers) != Some(BodyKind::Json) {
        return Err(ApiError::UnsupportedMediaType(
            "Content-Type must be application/json".into(),
        ));
    }
    let shape = |e| ApiError::from(BatchError::shape(e, what));
    let raw: &RawValue = serde_json::from_slice(bytes).map_err(shape)?;
    if !raw.get().starts_with('{') {
        return Err(ApiError::InvalidRequest(format!(
            "{what}the body must be a JSON object"
        )));
    }
    serde_json::from_str(raw.get()).map_err(shape)
}

/// `POST /v1/sessions/{id}/reset`: an empty body (or `{}`) restarts at the
/// model's initial set at `last_t`.
pub async fn post_reset(
    State(app): State<App>,
    SessionId(id): SessionId,
    headers: HeaderMap,
    uri: Uri,
    Body(bytes): Body,
) -> Result<Response, ApiError> {
    let session = app.session(&id).await?;
    authorize(session.token(), &headers, &uri)?;
    let spec: ResetSpec = if bytes.iter().all(u8::is_ascii_whitespace) {
        ResetSpec::default()
    } else {
        json_body(&headers, &bytes, "reset: ")?
    };
    let estimate = session.reset(&spec, &app.metrics).await?;
    Ok(json_response(estimate.as_str()))
}

/// `PUT /v1/sessions/{id}/model?reset=`: answered with the session's view.
pub async fn put_model(
    State(app): State<App>,
    SessionId(id): SessionId,
    headers: HeaderMap,
    uri: Uri,
    Body(bytes): Body,
) -> Result<Json<Value>, ApiError> {
    let session = app.session(&id).await?;
    authorize(session.token(), &headers, &uri)?;
    let reset = parsed::<bool>(&uri, "reset")?.unwrap_or(false);
    let raw: &RawValue = json_body(&headers, &bytes, "model: ")?;
    let (spec, model) = parse_model(raw.get())?;
    session
        .change_model(spec, model, reset, &app.registry, &app.metrics)
        .await?;
    Ok(Json(session.view(View::Detail).await))
}

/// `GET /v1/sessions/{id}/state`: `{"model", "state", "diagnostics"}`.
pub async fn get_state(
    State(app): State<App>,
    SessionId(id): SessionId,
    headers: HeaderMap,
    uri: Uri,
) -> Result<Response, ApiError> {
    let session = app.session(&id).await?;
    authorize(session.token(), &headers, &uri)?;
    Ok(json_response(session.export().await?))
}

/// `GET /v1/sessions/{id}/predict?t=T`: the Estimate at T, nothing changed.
pub async fn get_predict(
    State(app): State<App>,
    SessionId(id): SessionId,
    headers: HeaderMap,
    uri: Uri,
) -> Result<Response, ApiError> {
    let session = app.session(&id).await?;
    authorize(session.token(), &headers, &uri)?;
    let t = match parsed::<f64>(&uri, "t")? {
        Some(t) if t.is_finite() => t,
        Some(t) => {
            return Err(ApiError::InvalidRequest(format!(
                "query parameter t={t}: must be a finite number"
            )));
        }
        None => {
            return Err(ApiError::InvalidRequest(
                "query parameter t: required (the time to predict the estimate at)".into(),
            ));
        }
    };
    let estimate = session.predict(t, &app.metrics).await?;
    Ok(json_response(estimate.as_str()))
}
