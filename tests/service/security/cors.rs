//! CORS: no other origin is allowed unless configured (`--cors-origin`),
//! the dashboard's own origin works, and malformed origins are refused.

use crate::support::{Config, Server, config, linear_model, routes, start};

async fn preflight(s: &Server, origin: &str) -> (u16, Option<String>) {
    let r = s
        .http
        .request(reqwest::Method::OPTIONS, s.url("/v1/sessions"))
        .header("origin", origin)
        .header("access-control-request-method", "POST")
        .header("access-control-request-headers", "content-type")
        .send()
        .await
        .unwrap();
    let allow = r
        .headers()
        .get("access-control-allow-origin")
        .map(|v| v.to_str().unwrap().to_string());
    (r.status().as_u16(), allow)
}

async fn allow_origin(s: &Server, path: &str, origin: &str) -> Option<String> {
    let r = s
        .http
        .get(s.url(path))
        .header("origin", origin)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200, "{path}");
    r.headers()
        .get("access-control-allow-origin")
        .map(|v| v.to_str().unwrap().to_string())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cors_allows_no_other_origin_by_default() {
    let s = start(config()).await;
    let evil = "http://evil.example";
    for path in ["/healthz", "/v1/sessions", "/openapi.yaml", "/"] {
        assert_eq!(allow_origin(&s, path, evil).await, None, "{path}");
    }
    let (status, allow) = preflight(&s, evil).await;
    assert_eq!(allow, None);
    assert!(status >= 400, "preflight refused: {status}");
    // The dashboard, same origin: its page, script and API calls work (a
    // browser sends Origin on a same-origin POST; the server ignores it).
    let own = s.base.clone();
    assert_eq!(allow_origin(&s, "/", &own).await, None);
    assert_eq!(allow_origin(&s, "/static/app.js", &own).await, None);
    let r = s
        .http
        .post(s.url("/v1/sessions"))
        .header("origin", &own)
        .json(&serde_json::json!({"model": linear_model()}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cors_origin_flag_allows_only_those_origins() {
    let dash = "http://dash.example:8080";
    let config = Config {
        cors_origins: vec![dash.into()],
        ..config()
    };
    let s = start(config).await;
    let (status, allow) = preflight(&s, dash).await;
    assert_eq!(status, 200);
    assert_eq!(allow.as_deref(), Some(dash));
    assert_eq!(
        allow_origin(&s, "/v1/sessions", dash).await.as_deref(),
        Some(dash)
    );
    let (_, allow) = preflight(&s, "http://evil.example").await;
    assert_eq!(allow, None);
    assert_eq!(
        allow_origin(&s, "/v1/sessions", "http://evil.example").await,
        None
    );
    s.stop().await;

    // `*` is an explicit opt-in; malformed origins are refused up front.
    assert!(routes::cors(&["*".into()]).unwrap().is_some());
    assert!(routes::cors(&["evil.example".into()]).is_err());
    assert!(routes::cors(&[]).unwrap().is_none());
}
