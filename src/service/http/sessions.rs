//! The session resources: `POST /v1/sessions` and `/v1/simulations`,
//! `GET /v1/sessions` (paged), `GET` and `DELETE /v1/sessions/{id}`.

use axum::Json;
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::Value;

use crate::service::app::list::Mark;
use crate::service::app::{App, Durability};
use crate::service::config::ReadAccess;
use crate::service::error::ApiError;
use crate::service::http::auth::{authorize, authorize_read_of};
use crate::service::http::extract::{JsonBody, SessionId};
use crate::service::http::query::{parsed, query_param};
use crate::service::session::reorder::MAX_WINDOW;
use crate::service::session::{Session, SessionInit, SessionLimits, View};
use crate::service::tasks::simulation::{self, SimulationRequest};
use crate::wire::model::parse_model;
use crate::wire::session::Kind;
use crate::wire::state::parse_state;

/// The body of `POST /v1/sessions`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CreateSession {
    /// The model (docs/estimator.md section 6), as its text (see [`parse_model`]).
    pub model: Box<serde_json::value::RawValue>,
    /// Free text.
    #[serde(default)]
    pub label: Option<String>,
    /// An estimator state to continue from (`GET .../state`'s `state`),
    /// as its text; none: the model's initial set.
    #[serde(default)]
    pub state: Option<Box<serde_json::value::RawValue>>,
    /// The per-sample diagnostics on (default off); checked by
    /// `diagnostics()`, so that a wrong value's message names the field.
    #[serde(default, deserialize_with = "present")]
    pub diagnostics: Option<Value>,
    /// How late a sample may come, seconds before the last, and still be
    /// put in its place (default 0: a sample before the last is stale);
    /// checked by `reorder_window()`.
    #[serde(default, deserialize_with = "present")]
    pub reorder_window: Option<Value>,
}

/// A field that is there, whatever its value (`null` included): absent
/// fields are `None` by their default.
fn present<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<Value>, D::Error> {
    Value::deserialize(d).map(Some)
}

/// `diagnostics`: true or false (default false).
fn diagnostics(v: Option<Value>) -> Result<bool, ApiError> {
    match v {
        None => Ok(false),
        Some(Value::Bool(b)) => Ok(b),
        Some(other) => Err(ApiError::InvalidRequest(format!(
            "diagnostics: {other} is not true or false"
        ))),
    }
}

/// The reorder window asked for: seconds in [0, MAX_WINDOW] (default 0).
fn reorder_window(v: Option<Value>) -> Result<f64, ApiError> {
    let w = match v {
        None => return Ok(0.0),
        Some(Value::Number(n)) => n.as_f64(),
        Some(_) => None,
    };
    match w {
        Some(w) if (0.0..=MAX_WINDOW).contains(&w) => Ok(w),
        _ => Err(ApiError::InvalidRequest(format!(
            "reorder_window: must be a number of seconds in [0, {MAX_WINDOW}]"
        ))),
    }
}

/// The answer to a creation: the session's view with its token (shown
/// once), once the store has it.
async fn created(app: &App, session: &Session, token: String) -> Result<Response, ApiError> {
    app.confirm(session).await?;
    let mut v = session.view(View::Summary).await;
    v["token"] = Value::String(token);
    if app.leases().is_some() && session.kind != Kind::Simulation {
        // A cluster's node lets a new session go at once: the node the
        // proxy routes its id to takes it at its first request. (A
        // simulation runs where it was made.)
        app.let_go(session).await;
    }
    let location = format!("/v1/sessions/{}", session.id);
    Ok((StatusCode::CREATED, [(header::LOCATION, location)], Json(v)).into_response())
}

/// `POST /v1/sessions`.
pub async fn create_session(
    State(app): State<App>,
    JsonBody(req): JsonBody<CreateSession>,
) -> Result<Response, ApiError> {
    let (spec, model) = parse_model(req.model.get())?;
    let state = req.state.map(|s| parse_state(s.get())).transpose()?;
    let init = SessionInit {
        kind: Kind::Estimator,
        label: req.label,
        spec,
        model,
        simulation: None,
        limits: SessionLimits::of(&app.config),
        state,
        diagnostics: diagnostics(req.diagnostics)?,
        reorder_window: reorder_window(req.reorder_window)?,
        epoch: None,
    };
    let (session, token) = app.create(init, Durability::Stored)?;
    created(&app, &session, token).await
}

/// `POST /v1/simulations`.
pub async fn create_simulation(
    State(app): State<App>,
    JsonBody(req): JsonBody<SimulationRequest>,
) -> Result<Response, ApiError> {
    let (session, token) = simulation::start(&app, req, Durability::Stored)?;
    created(&app, &session, token).await
}

/// What `GET /v1/sessions` shows of a session with `--read-access token`:
/// enough to find it (id, kind, creation time, status, links), nothing that
/// reading the session itself would need its token for (label, model,
/// counters, last_t, estimates).
pub const SUMMARY_FIELDS: [&str; 5] = ["id", "kind", "created_at", "status", "links"];

/// `GET /v1/sessions`: every session in full (`--read-access public`), or
/// only its [`SUMMARY_FIELDS`] (`token`); on a cluster's node, every
/// session of the cluster ([`App::page`]).
pub async fn list_sessions(State(app): State<App>, uri: Uri) -> Result<Response, ApiError> {
    let limit = parsed::<usize>(&uri, "limit")?.unwrap_or(DEFAULT_PAGE);
    if !(1..=MAX_PAGE).contains(&limit) {
        return Err(ApiError::InvalidRequest(format!(
            "query parameter limit={limit}: must be in 1..={MAX_PAGE}"
        )));
    }
    let after = query_param(&uri, "cursor")
        .map(|c| parse_cursor(&c))
        .transpose()?;
    let mut page = app.page(after.as_ref(), limit).await?;
    if app.config.read_access == ReadAccess::Token {
        for v in &mut page.sessions {
            if let Value::Object(map) = v {
                map.retain(|k, _| SUMMARY_FIELDS.contains(&k.as_str()));
            }
        }
    }
    let mut response = Json(page.sessions).into_response();
    if let Some((ns, id)) = page.next {
        let next = format!("</v1/sessions?limit={limit}&cursor={ns}.{id}>; rel=\"next\"");
        if let Ok(v) = header::HeaderValue::from_str(&next) {
            response.headers_mut().insert(header::LINK, v);
        }
    }
    Ok(response)
}

/// Sessions in one page of `GET /v1/sessions` unless `limit` says otherwise.
pub const DEFAULT_PAGE: usize = 100;
/// The most sessions one page may have.
pub const MAX_PAGE: usize = 1000;

/// Where a page of the session list ended, as the `Link` header wrote it:
/// the last session's creation time (decimal ns) and id. Opaque to
/// clients, who follow the header.
fn parse_cursor(text: &str) -> Result<Mark, ApiError> {
    let bad = || {
        ApiError::InvalidRequest(format!(
            "query parameter cursor={text:?}: not a cursor of this list"
        ))
    };
    let (ns, id) = text.split_once('.').ok_or_else(bad)?;
    let digits = !ns.is_empty() && ns.bytes().all(|b| b.is_ascii_digit());
    let hex = id.len() == 16 && id.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'));
    if !(digits && hex) {
        return Err(bad());
    }
    Ok((ns.parse().map_err(|_| bad())?, id.to_string()))
}

/// `GET /v1/sessions/{id}`.
pub async fn get_session(
    State(app): State<App>,
    SessionId(id): SessionId,
    headers: HeaderMap,
    uri: Uri,
) -> Result<Json<Value>, ApiError> {
    let s = app.session(&id).await?;
    authorize_read_of(&app, &s, &headers, &uri)?;
    Ok(Json(s.view(View::Detail).await))
}

/// `DELETE /v1/sessions/{id}`.
pub async fn delete_session(
    State(app): State<App>,
    SessionId(id): SessionId,
    headers: HeaderMap,
    uri: Uri,
) -> Result<StatusCode, ApiError> {
    let s = app.session(&id).await?;
    authorize(s.token(), &headers, &uri)?;
    app.delete(&id).await?;
    Ok(StatusCode::NO_CONTENT)
}
