//! The router, built from one table of (method, path, handler) that is also
//! what the OpenAPI test checks against.

use axum::Router;
use axum::error_handling::HandleErrorLayer;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::Method;
use axum::http::{HeaderName, HeaderValue, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{MethodFilter, MethodRouter, on};
use tokio::sync::Semaphore;
use tower::limit::GlobalConcurrencyLimitLayer;
use tower::timeout::TimeoutLayer;
use tower::{BoxError, ServiceBuilder};
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::cors::{AllowOrigin, CorsLayer};
use tower_http::trace::TraceLayer;

use std::sync::Arc;
use std::time::Duration;

use crate::service::app::App;
use crate::service::error::{ApiError, ErrorCode};
use crate::service::http::auth::check_api_key;
use crate::service::http::{control, ops, samples, sessions};
use crate::service::net::hosts::AllowedHosts;
use crate::service::ws::{self, stream, subscribe};

/// One served route.
pub struct Route {
    /// HTTP method.
    pub method: Method,
    /// Path, with `{id}` parameters as in OpenAPI.
    pub path: &'static str,
    handler: MethodRouter<App>,
}

fn route<H, T>(method: Method, path: &'static str, handler: H) -> Route
where
    H: axum::handler::Handler<T, App>,
    T: 'static,
{
    let filter = MethodFilter::try_from(method.clone()).unwrap_or(MethodFilter::GET);
    Route {
        method,
        path,
        handler: on(filter, handler),
    }
}

/// Every route the server serves.
pub fn table() -> Vec<Route> {
    use Method as M;
    vec![
        route(M::GET, "/", ops::index),
        route(M::GET, "/static/{file}", ops::static_file),
        route(M::GET, "/healthz", ops::healthz),
        route(M::GET, "/readyz", ops::readyz),
        route(M::GET, "/metrics", ops::metrics),
        route(M::GET, "/openapi.yaml", ops::openapi),
        route(M::POST, "/v1/sessions", sessions::create_session),
        route(M::GET, "/v1/sessions", sessions::list_sessions),
        route(M::POST, "/v1/simulations", sessions::create_simulation),
        route(M::GET, "/v1/examples", ops::list_examples),
        route(M::GET, "/v1/examples/{name}", ops::get_example),
        route(M::GET, "/v1/quarantine", ops::list_quarantine),
        route(M::GET, "/v1/sessions/{id}", sessions::get_session),
        route(M::DELETE, "/v1/sessions/{id}", sessions::delete_session),
        route(M::POST, "/v1/sessions/{id}/samples", samples::post_samples),
        route(
            M::GET,
            "/v1/sessions/{id}/estimates",
            samples::get_estimates,
        ),
        route(M::POST, "/v1/sessions/{id}/reset", control::post_reset),
        route(M::PUT, "/v1/sessions/{id}/model", control::put_model),
        route(M::GET, "/v1/sessions/{id}/state", control::get_state),
        route(M::GET, "/v1/sessions/{id}/predict", control::get_predict),
        route(M::GET, "/v1/sessions/{id}/stream", stream::stream),
        route(M::GET, "/v1/sessions/{id}/subscribe", subscribe::subscribe),
    ]
}

/// (method, path) of every route, as served.
pub fn served() -> Vec<(String, &'static str)> {
    table()
        .into_iter()
        .map(|r| (r.method.to_string(), r.path))
        .collect()
}

/// The operator's API key on `/v1` and `/metrics` (if configured).
async fn api_key(State(app): State<App>, req: Request, next: Next) -> Response {
    if let Some(key) = &app.config.api_key {
        let path = req.uri().path();
        if (path.starts_with("/v1/") || path == "/v1" || path == "/metrics")
            && let Err(e) = check_api_key(key, req.headers(), req.uri())
        {
            return e.into_response();
        }
    }
    next.run(req).await
}

/// What the host and origin checks need.
#[derive(Clone)]
struct Gate {
    app: App,
    hosts: Arc<AllowedHosts>,
}

/// Refuses a request for a host this server does not answer for (see
/// [`AllowedHosts`]), before anything else, on every route.
async fn host(State(gate): State<Gate>, req: Request, next: Next) -> Response {
    if let Err(e) = gate.hosts.check(req.headers(), req.uri()) {
        // Outside `count`: counted here.
        gate.app.metrics.request();
        gate.app.metrics.error(e.code());
        return e.into_response();
    }
    next.run(req).await
}

/// Refuses a WebSocket upgrade from a foreign page (see [`ws::check_origin`]),
/// before any handler (so such a page learns nothing about the session).
async fn ws_origin(State(gate): State<Gate>, req: Request, next: Next) -> Response {
    let cors = &gate.app.config.cors_origins;
    if ws::is_upgrade(req.headers())
        && let Err(e) = ws::check_origin(req.headers(), req.uri(), cors, &gate.hosts)
    {
        return e.into_response();
    }
    next.run(req).await
}

/// Counts requests and errors by code.
async fn count(State(app): State<App>, req: Request, next: Next) -> Response {
    app.metrics.request();
    let response = next.run(req).await;
    if let Some(code) = response.extensions().get::<ErrorCode>() {
        app.metrics.error(*code);
    }
    response
}

/// A handler that panicked answers 500 `internal` (and the server goes on).
fn panicked(_: Box<dyn std::any::Any + Send + 'static>) -> Response {
    tracing::error!("a handler panicked");
    ApiError::Internal("the request could not be completed".into()).into_response()
}

/// The CORS policy for `origins` (see [`Config::cors_origins`](super::Config)):
/// `None` when empty, so that no cross-origin page may read an answer or pass
/// a preflight. Origins that are not valid header values are an error.
pub fn cors(origins: &[String]) -> Result<Option<CorsLayer>, String> {
    if origins.is_empty() {
        return Ok(None);
    }
    let allow = if origins.iter().any(|o| o.trim() == "*") {
        AllowOrigin::any()
    } else {
        let list = origins
            .iter()
            .map(|o| {
                let o = o.trim().trim_end_matches('/');
                if !(o.starts_with("http://") || o.starts_with("https://")) {
                    return Err(format!("CORS origin {o:?}: expected scheme://host[:port]"));
                }
                HeaderValue::from_str(o).map_err(|e| format!("CORS origin {o:?}: {e}"))
            })
            .collect::<Result<Vec<_>, _>>()?;
        AllowOrigin::list(list)
    };
    Ok(Some(
        CorsLayer::new()
            .allow_origin(allow)
            .allow_methods([Method::GET, Method::POST, Method::PUT, Method::DELETE])
            .allow_headers([
                header::AUTHORIZATION,
                header::CONTENT_TYPE,
                HeaderName::from_static("x-api-key"),
            ])
            .expose_headers([header::LOCATION]),
    ))
}

/// The whole service, answering requests for `hosts`.
pub fn router(app: App, hosts: AllowedHosts) -> Router {
    let gate = Gate {
        app: app.clone(),
        hosts: Arc::new(hosts),
    };
    // Zero: no limit (tokio's timer takes a duration past its range as never).
    let timeout = Some(app.config.request_timeout)
        .filter(|t| !t.is_zero())
        .unwrap_or(Duration::MAX);
    let limit = match app.config.max_concurrent_requests {
        0 => Semaphore::MAX_PERMITS,
        n => n.min(Semaphore::MAX_PERMITS),
    };
    let mut r = Router::new();
    for route in table() {
        r = r.route(route.path, route.handler);
    }
    let mut r = r
        .fallback(ops::no_route)
        .method_not_allowed_fallback(ops::wrong_method)
        .layer(DefaultBodyLimit::max(app.config.max_body_bytes))
        .layer(CatchPanicLayer::custom(panicked))
        .layer(middleware::from_fn_with_state(app.clone(), api_key))
        .layer(middleware::from_fn_with_state(gate.clone(), ws_origin))
        // tower's request timeout and concurrency limit (--request-timeout,
        // --max-concurrent-requests): a request waits for its turn, and its
        // wait counts towards its time.
        .layer(
            ServiceBuilder::new()
                .layer(HandleErrorLayer::<_, ()>::new(
                    move |_: BoxError| async move { ApiError::Timeout(timeout).into_response() },
                ))
                .layer(TimeoutLayer::new(timeout))
                .layer(GlobalConcurrencyLimitLayer::new(limit)),
        )
        .layer(middleware::from_fn_with_state(app.clone(), count));
    // Outside the API key check: a preflight carries no credentials.
    match cors(&app.config.cors_origins) {
        Ok(Some(layer)) => r = r.layer(layer),
        Ok(None) => {}
        Err(e) => tracing::error!(error = %e, "no CORS origin allowed"),
    }
    // Outermost but for the trace: a foreign host reaches nothing, not even CORS.
    r.layer(middleware::from_fn_with_state(gate, host))
        .layer(
            TraceLayer::new_for_http().make_span_with(|req: &Request| {
                tracing::info_span!("request", method = %req.method(), path = %req.uri().path())
            }),
        )
        .with_state(app)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_answers_internal() {
        let r = panicked(Box::new("boom"));
        assert_eq!(r.status(), 500);
        assert_eq!(
            r.extensions().get::<ErrorCode>(),
            Some(&ErrorCode::Internal)
        );
    }

    #[test]
    fn table_has_no_duplicates() {
        let mut s = served();
        let n = s.len();
        s.sort();
        s.dedup();
        assert_eq!(s.len(), n);
    }
}
