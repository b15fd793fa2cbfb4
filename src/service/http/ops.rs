//! The server's own resources: `/healthz`, `/readyz`, `/metrics`,
//! `/v1/quarantine`, the OpenAPI document, the example models, the
//! dashboard and the answers to unknown routes and methods.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{Method, StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};
use serde_json::{Value, json};

use crate::service::app::App;
use crate::service::error::ApiError;
use crate::service::store::StoreState;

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
fn add_store_fields(app: &App, state: Option<&StoreState>, v: &mut Value) {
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
pub const OPENAPI_YAML: &str = include_str!("../../../openapi.yaml");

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
        include_str!("../static/index.html"),
    )
        .into_response()
}

/// The dashboard's script and style sheet, embedded in the binary (no CDN).
pub async fn static_file(Path(file): Path<String>) -> Result<Response, ApiError> {
    let (body, kind) = match file.as_str() {
        "app.js" => (
            include_str!("../static/app.js"),
            "text/javascript; charset=utf-8",
        ),
        "style.css" => (
            include_str!("../static/style.css"),
            "text/css; charset=utf-8",
        ),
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
