//! The HTTP handlers: sessions, simulations, samples, estimates, operations.

use std::sync::Arc;
use std::time::Instant;

use axum::Json;
use axum::extract::{FromRequestParts, Path, State};
use axum::http::request::Parts;
use axum::http::{HeaderMap, Method, StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::{Value, json};

use super::auth::{TokenHash, authorize, authorize_read, new_id, new_token};
use super::batch::{parse_array, parse_ndjson};
use super::budget::Budget;
use super::config::ReadAccess;
use super::error::ApiError;
use super::extract::{Body, BodyKind, JsonBody, body_kind};
use super::query::{parsed, query_param};
use super::session::{EstimateJson, Kind, Session, SessionInit, SessionLimits};
use super::simulation::{SimulationRequest, drive, model_from_json};
use super::state::App;

/// Longest label, characters.
pub const MAX_LABEL: usize = 200;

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

/// The body of `POST /v1/sessions`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CreateSession {
    /// The model (docs/estimator.md section 6), as its text (see [`model_from_json`]).
    pub model: Box<serde_json::value::RawValue>,
    /// Free text.
    #[serde(default)]
    pub label: Option<String>,
}

fn check_label(label: &Option<String>) -> Result<(), ApiError> {
    match label {
        Some(l) if l.chars().count() > MAX_LABEL => Err(ApiError::InvalidRequest(format!(
            "label: at most {MAX_LABEL} characters"
        ))),
        _ => Ok(()),
    }
}

/// Registers a new session; returns it and its token.
pub fn create(app: &App, init: SessionInit) -> Result<(Arc<Session>, String), ApiError> {
    create_with(app, init, true)
}

/// [`create`]; `durable`: in the store when the server has one.
pub fn create_with(
    app: &App,
    init: SessionInit,
    durable: bool,
) -> Result<(Arc<Session>, String), ApiError> {
    Budget::new(&init.model, app.config.max_request).check_model()?;
    let token = new_token();
    let hash = TokenHash::of(&token);
    let mut session = Session::new(new_id(), hash, init);
    let store = app.store.as_ref().filter(|_| durable);
    if let Some(store) = store {
        // Sent before anything can be logged for it; durable by the barrier of `created`.
        store.create_later(&session.id, super::durable::record_json(&session));
        session = session.with_store(store.clone(), app.config.snapshot_every);
    }
    let session = Arc::new(session);
    if let Err(e) = app.registry.insert(session.clone()) {
        if let Some(store) = store {
            store.delete_later(&session.id);
        }
        return Err(e);
    }
    session.touch();
    tracing::info!(session = %session.id, kind = session.kind.as_str(), "session created");
    Ok((session, token))
}

async fn created(app: &App, session: &Session, token: String) -> Result<Response, ApiError> {
    if let Some(store) = &app.store
        && let Err(e) = store.barrier().await
    {
        app.registry.remove(&session.id);
        store.delete_later(&session.id);
        return Err(ApiError::StorageUnavailable(e.0));
    }
    let mut v = session.view(false).await;
    v["token"] = Value::String(token);
    let location = format!("/v1/sessions/{}", session.id);
    Ok((StatusCode::CREATED, [(header::LOCATION, location)], Json(v)).into_response())
}

/// `POST /v1/sessions`.
pub async fn create_session(
    State(app): State<App>,
    JsonBody(req): JsonBody<CreateSession>,
) -> Result<Response, ApiError> {
    check_label(&req.label)?;
    let (spec, model) = model_from_json(&req.model)?;
    let init = SessionInit {
        kind: Kind::Estimator,
        label: req.label,
        spec,
        model,
        simulation: None,
        limits: SessionLimits::of(&app.config),
    };
    let (session, token) = create(&app, init)?;
    created(&app, &session, token).await
}

/// Creates a simulator session and starts its run.
pub fn start_simulation(
    app: &App,
    req: SimulationRequest,
) -> Result<(Arc<Session>, String), ApiError> {
    start_simulation_with(app, req, true)
}

/// [`start_simulation`]; `durable`: in the store when the server has one.
pub fn start_simulation_with(
    app: &App,
    req: SimulationRequest,
    durable: bool,
) -> Result<(Arc<Session>, String), ApiError> {
    check_label(&req.label)?;
    let plan = req.plan(&app.config)?;
    let (session, token) = create_with(app, plan.init, durable)?;
    tokio::spawn(drive(app.clone(), session.clone(), plan.plant, plan.speed));
    Ok((session, token))
}

/// `POST /v1/simulations`.
pub async fn create_simulation(
    State(app): State<App>,
    JsonBody(req): JsonBody<SimulationRequest>,
) -> Result<Response, ApiError> {
    let (session, token) = start_simulation(&app, req)?;
    created(&app, &session, token).await
}

/// Checks a read of `session` (its view, estimates, subscription): always
/// allowed with `--read-access public`; with `token`, it needs the session's
/// token exactly as a write does (401 without, 403 with a wrong one).
pub fn authorize_read_of(
    app: &App,
    session: &Session,
    headers: &HeaderMap,
    uri: &Uri,
) -> Result<(), ApiError> {
    match app.config.read_access {
        ReadAccess::Public => Ok(()),
        ReadAccess::Token => authorize_read(session.token(), headers, uri),
    }
}

/// What `GET /v1/sessions` shows of a session with `--read-access token`:
/// enough to find it (id, kind, creation time, status, links), nothing that
/// reading the session itself would need its token for (label, model,
/// counters, last_t, estimates).
pub const SUMMARY_FIELDS: [&str; 5] = ["id", "kind", "created_at", "status", "links"];

/// `GET /v1/sessions`: every session in full (`--read-access public`), or
/// only its [`SUMMARY_FIELDS`] (`token`).
pub async fn list_sessions(State(app): State<App>, uri: Uri) -> Result<Response, ApiError> {
    let limit = parsed::<usize>(&uri, "limit")?.unwrap_or(DEFAULT_PAGE);
    if !(1..=MAX_PAGE).contains(&limit) {
        return Err(ApiError::InvalidRequest(format!(
            "query parameter limit={limit}: must be in 1..={MAX_PAGE}"
        )));
    }
    let after = query_param(&uri, "cursor")
        .map(|c| Cursor::parse(&c))
        .transpose()?;
    let all = app.registry.list();
    let start = after.map_or(0, |c| all.partition_point(|s| Cursor::of(s) <= c));
    let page = &all[start..all.len().min(start + limit)];
    let mut out = Vec::with_capacity(page.len());
    for s in page {
        let mut v = s.view(false).await;
        if app.config.read_access == ReadAccess::Token
            && let Value::Object(map) = &mut v
        {
            map.retain(|k, _| SUMMARY_FIELDS.contains(&k.as_str()));
        }
        out.push(v);
    }
    let mut response = Json(out).into_response();
    if let (Some(last), true) = (page.last(), start + limit < all.len()) {
        let next = format!(
            "</v1/sessions?limit={limit}&cursor={}>; rel=\"next\"",
            Cursor::of(last)
        );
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

/// Where a page of the session list ends: the last session's creation time
/// (ns) and id, the order the list is in (oldest first). Opaque to clients,
/// who follow the `Link: <...>; rel="next"` header.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
struct Cursor(u128, String);

impl Cursor {
    fn of(s: &Session) -> Self {
        let ns = s
            .created_at
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        Self(ns, s.id.clone())
    }

    fn parse(text: &str) -> Result<Self, ApiError> {
        let bad = || {
            ApiError::InvalidRequest(format!(
                "query parameter cursor={text:?}: not a cursor of this list"
            ))
        };
        let (ns, id) = text.split_once('.').ok_or_else(bad)?;
        // Exactly the form `of` writes: decimal nanoseconds, a session id.
        let digits = !ns.is_empty() && ns.bytes().all(|b| b.is_ascii_digit());
        let hex = id.len() == 16 && id.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'));
        if !(digits && hex) {
            return Err(bad());
        }
        Ok(Self(ns.parse().map_err(|_| bad())?, id.to_string()))
    }
}

impl std::fmt::Display for Cursor {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "{}.{}", self.0, self.1)
    }
}

/// `GET /v1/sessions/{id}`.
pub async fn get_session(
    State(app): State<App>,
    SessionId(id): SessionId,
    headers: HeaderMap,
    uri: Uri,
) -> Result<Json<Value>, ApiError> {
    let s = app.registry.get(&id)?;
    authorize_read_of(&app, &s, &headers, &uri)?;
    Ok(Json(s.view(true).await))
}

/// `DELETE /v1/sessions/{id}`.
pub async fn delete_session(
    State(app): State<App>,
    SessionId(id): SessionId,
    headers: HeaderMap,
    uri: Uri,
) -> Result<StatusCode, ApiError> {
    let s = app.registry.get(&id)?;
    authorize(s.token(), &headers, &uri)?;
    if let Some(store) = &app.store {
        store
            .delete(&id)
            .await
            .map_err(|e| ApiError::StorageUnavailable(e.0))?;
    }
    app.registry.remove(&id);
    tracing::info!(session = %id, "session deleted");
    Ok(StatusCode::NO_CONTENT)
}

/// A JSON array of pre-serialized estimates.
pub fn json_array(items: &[EstimateJson]) -> String {
    let len = items.iter().map(|e| e.len() + 1).sum::<usize>() + 2;
    let mut s = String::with_capacity(len);
    s.push('[');
    for (i, e) in items.iter().enumerate() {
        if i > 0 {
            s.push(',');
        }
        s.push_str(e.as_str());
    }
    s.push(']');
    s
}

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
            Bytes::from(e),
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
    let session = app.registry.get(&id)?;
    authorize(session.token(), &headers, &uri)?;
    if session.kind == Kind::Simulation {
        return Err(ApiError::ReadOnlySession(id));
    }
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
    let out = session.apply(&samples, None, true, &app.metrics).await?;
    let response = json_array_streamed(out);
    app.metrics.latency_http.observe(start.elapsed());
    Ok(response)
}

/// `GET /v1/sessions/{id}/estimates?since=t&limit=n`.
pub async fn get_estimates(
    State(app): State<App>,
    SessionId(id): SessionId,
    headers: HeaderMap,
    uri: Uri,
) -> Result<Response, ApiError> {
    let session = app.registry.get(&id)?;
    authorize_read_of(&app, &session, &headers, &uri)?;
    let since: Option<f64> = parsed(&uri, "since")?;
    if let Some(s) = since
        && !s.is_finite()
    {
        return Err(ApiError::InvalidRequest(
            "since: must be a finite number".into(),
        ));
    }
    let limit = limit_param(&uri)?.unwrap_or(app.config.history);
    let out = session.estimates(since, limit).await;
    Ok(json_response(json_array(&out)))
}

/// `?limit=n`: a non-negative integer; one too large for the machine means
/// "no limit" (OpenAPI's integer has no upper bound).
fn limit_param(uri: &Uri) -> Result<Option<usize>, ApiError> {
    match super::query::query_param(uri, "limit") {
        Some(v) if !v.trim().is_empty() && v.trim().bytes().all(|b| b.is_ascii_digit()) => {
            Ok(Some(v.trim().parse().unwrap_or(usize::MAX)))
        }
        Some(_) => parsed(uri, "limit"),
        None => Ok(None),
    }
}

/// `GET /healthz`: the server's liveness. 200 while it works; 503 with
/// `"status": "degraded"` once its store cannot commit (redb then refuses
/// every write until the server restarts: restart it).
pub async fn healthz(State(app): State<App>) -> Response {
    let store = app.store.as_ref().map(|s| s.state());
    let failed = store.as_ref().is_some_and(|s| !s.can_commit());
    let status = match (app.shutting_down(), failed) {
        (true, _) => "shutting_down",
        (false, true) => "degraded",
        (false, false) => "ok",
    };
    let mut v = json!({
        "status": status,
        "version": env!("CARGO_PKG_VERSION"),
        "sessions": app.registry.len(),
        "tasks": app.tasks(),
        "uptime_seconds": app.started.elapsed().as_secs_f64(),
    });
    add_store_fields(&app, store.as_ref(), &mut v);
    let code = if failed {
        StatusCode::SERVICE_UNAVAILABLE
    } else {
        StatusCode::OK
    };
    (code, Json(v)).into_response()
}

/// The `store` fields of `/healthz` and `/readyz`: `"none"` without
/// `--data-dir`; else its state and the count of quarantined sessions.
fn add_store_fields(app: &App, state: Option<&super::store::StoreState>, v: &mut Value) {
    let (Some(store), Some(state), Some(obj)) = (&app.store, state, v.as_object_mut()) else {
        v["store"] = json!("none");
        return;
    };
    if let Value::Object(fields) = state.json() {
        obj.extend(fields);
    }
    obj.insert("quarantined".into(), json!(store.quarantined().len()));
}

/// `GET /readyz`: whether to send the server work. 200 `ready`; 503
/// `not_ready`, with the reasons, while its store cannot commit or it is
/// shutting down.
pub async fn readyz(State(app): State<App>) -> Response {
    let state = app.store.as_ref().map(|s| s.state());
    let mut reasons = Vec::new();
    if app.shutting_down() {
        reasons.push("the server is shutting down");
    }
    if state.as_ref().is_some_and(|s| !s.can_commit()) {
        reasons.push("the store cannot commit: every write fails until the server restarts");
    }
    let ready = reasons.is_empty();
    let mut v = json!({
        "status": if ready { "ready" } else { "not_ready" },
        "reasons": reasons,
    });
    add_store_fields(&app, state.as_ref(), &mut v);
    let code = if ready {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (code, Json(v)).into_response()
}

/// `GET /v1/quarantine`: the sessions set aside at start because their
/// records did not restore (id, reason, when); empty without `--data-dir`.
pub async fn list_quarantine(State(app): State<App>) -> Json<Value> {
    let list = app
        .store
        .as_ref()
        .map(|s| s.quarantined().iter().map(|q| q.json()).collect())
        .unwrap_or_default();
    Json(Value::Array(list))
}

/// `GET /metrics` (Prometheus text format).
pub async fn metrics(State(app): State<App>) -> Response {
    let body = app.metrics.render(app.registry.count_by_kind());
    (
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        body,
    )
        .into_response()
}

/// The OpenAPI document, embedded at build time.
pub const OPENAPI_YAML: &str = include_str!("../../openapi.yaml");

/// `GET /openapi.yaml`.
pub async fn openapi() -> Response {
    ([(header::CONTENT_TYPE, "application/yaml")], OPENAPI_YAML).into_response()
}

/// `GET /v1/examples`: the ready models, by name.
pub async fn list_examples() -> Json<Value> {
    let list: Vec<Value> = crate::wire::examples::EXAMPLES
        .iter()
        .map(|(name, about, json)| {
            let kind = serde_json::from_str::<Value>(json)
                .ok()
                .and_then(|m| m.get("kind").cloned())
                .unwrap_or(Value::Null);
            serde_json::json!({"name": name, "kind": kind, "description": about,
                               "links": {"model": format!("/v1/examples/{name}")}})
        })
        .collect();
    Json(Value::Array(list))
}

/// `GET /v1/examples/{name}`: one ready model, as JSON.
pub async fn get_example(Path(name): Path<String>) -> Result<Response, ApiError> {
    let json = crate::wire::examples::example(&name)
        .ok_or_else(|| ApiError::NotFound(format!("no example model called {name:?}")))?;
    Ok(([(header::CONTENT_TYPE, "application/json")], json).into_response())
}

/// `GET /`: the dashboard page.
pub async fn index() -> Response {
    (
        [(header::CONTENT_TYPE, "text/html; charset=utf-8")],
        include_str!("static/index.html"),
    )
        .into_response()
}

/// The dashboard's script and style sheet, embedded in the binary (no CDN).
pub async fn static_file(Path(file): Path<String>) -> Result<Response, ApiError> {
    let (body, kind) = match file.as_str() {
        "app.js" => (
            include_str!("static/app.js"),
            "text/javascript; charset=utf-8",
        ),
        "style.css" => (include_str!("static/style.css"), "text/css; charset=utf-8"),
        _ => return Err(ApiError::NotFound(format!("no static file {file}"))),
    };
    Ok((
        [
            (header::CONTENT_TYPE, kind),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response())
}

/// Any path no route serves.
pub async fn no_route(method: Method, uri: Uri) -> ApiError {
    ApiError::NotFound(format!("no route for {method} {}", uri.path()))
}

/// A served path with a method it does not serve.
pub async fn wrong_method(method: Method, uri: Uri) -> ApiError {
    ApiError::MethodNotAllowed {
        method: method.to_string(),
        path: uri.path().to_string(),
    }
}
