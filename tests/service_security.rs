//! Security: writes need the session's own token (and nothing changes when
//! they are refused), `?token=` for WebSockets, tokens are random, never shown
//! again, never logged; CORS allows no other origin unless configured.

mod common;

use std::io::Write;
use std::sync::{Arc, Mutex, OnceLock};

use common::{Server, code, linear_model, linear_samples, next_json, send_text, start};
use serde_json::Value;
use sved::service::Config;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::http::HeaderValue;

/// Everything the server's own code, axum and tower-http log, at TRACE.
#[derive(Clone, Default)]
struct LogBuffer(Arc<Mutex<Vec<u8>>>);

impl Write for LogBuffer {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Installs the capturing subscriber once for this test binary.
fn logs() -> &'static LogBuffer {
    static LOGS: OnceLock<LogBuffer> = OnceLock::new();
    LOGS.get_or_init(|| {
        let buf = LogBuffer::default();
        let writer = buf.clone();
        let subscriber = tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::new(
                "sved=trace,tower_http=trace,axum=trace",
            ))
            .with_writer(move || writer.clone())
            .with_ansi(false)
            .finish();
        tracing::subscriber::set_global_default(subscriber).expect("one subscriber");
        buf
    })
}

/// How a write is (not) authorized.
#[derive(Clone, Debug)]
enum Cred {
    None,
    Header(String),
    Query(String),
    Both { header: String, query: String },
}

impl Cred {
    fn path(&self, path: &str) -> String {
        match self {
            Cred::Query(t) | Cred::Both { query: t, .. } => format!("{path}?token={t}"),
            _ => path.to_string(),
        }
    }
    fn header(&self) -> Option<String> {
        match self {
            Cred::Header(h) | Cred::Both { header: h, .. } => Some(h.clone()),
            _ => None,
        }
    }
    fn apply(&self, b: reqwest::RequestBuilder) -> reqwest::RequestBuilder {
        match self.header() {
            Some(h) => b.header("authorization", h),
            None => b,
        }
    }
}

/// What a refused write must leave untouched.
async fn snapshot(s: &Server, id: &str) -> (Value, Value, Value) {
    let (st, view) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(st, 200, "session {id} still there: {view}");
    let (_, history) = s.get_json(&format!("/v1/sessions/{id}/estimates")).await;
    let (_, list) = s.get_json("/v1/sessions").await;
    (view, history, list)
}

async fn ws_status(s: &Server, path: &str, header: Option<String>) -> Result<(), (u16, String)> {
    let mut req = s.ws_url(path).into_client_request().unwrap();
    if let Some(h) = header {
        req.headers_mut()
            .insert("authorization", HeaderValue::from_str(&h).unwrap());
    }
    match tokio_tungstenite::connect_async(req).await {
        Ok((mut ws, _)) => {
            let _ = ws.close(None).await;
            Ok(())
        }
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => {
            let body: Value =
                serde_json::from_slice(r.body().as_deref().unwrap_or(b"{}")).unwrap_or_default();
            Err((r.status().as_u16(), code(&body).to_string()))
        }
        Err(e) => panic!("unexpected websocket error {e}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn writes_need_the_sessions_own_token_and_refusals_change_nothing() {
    let logs = logs();
    let s = start(common::config()).await;
    let model = linear_model();
    let (a, token_a) = s.create(&model).await;
    let (_b, token_b) = s.create(&model).await;
    let data = linear_samples(20);
    let (st, _) = s.post_samples(&a, &token_a, &data[..10]).await;
    assert_eq!(st, 200);
    let before = snapshot(&s, &a).await;
    assert_eq!(before.0["samples"], 10);

    let refused: Vec<(Cred, u16, &str)> = vec![
        (Cred::None, 401, "unauthorized"),
        (
            Cred::Header("Basic Zm9vOmJhcg==".into()),
            401,
            "unauthorized",
        ),
        (
            Cred::Header(format!("Basic {token_a}")),
            401,
            "unauthorized",
        ),
        (
            Cred::Header(format!("Token {token_a}")),
            401,
            "unauthorized",
        ),
        (Cred::Header("Bearer wrong".into()), 403, "forbidden"),
        (Cred::Header("Bearer ".into()), 401, "unauthorized"),
        (
            Cred::Header(format!("Bearer {}", &token_a[..63])),
            403,
            "forbidden",
        ),
        (
            Cred::Header(format!("Bearer {}", token_a.to_uppercase())),
            403,
            "forbidden",
        ),
        (Cred::Header(format!("Bearer {token_b}")), 403, "forbidden"),
        (Cred::Query("wrong".into()), 403, "forbidden"),
        (Cred::Query(String::new()), 403, "forbidden"),
        (Cred::Query(token_b.clone()), 403, "forbidden"),
        // The header wins over the query: another session's bearer is refused
        // even with the right ?token=.
        (
            Cred::Both {
                header: format!("Bearer {token_b}"),
                query: token_a.clone(),
            },
            403,
            "forbidden",
        ),
    ];
    let samples_path = format!("/v1/sessions/{a}/samples");
    let session_path = format!("/v1/sessions/{a}");
    let stream_path = format!("/v1/sessions/{a}/stream");
    for (cred, status, want) in &refused {
        // POST samples (JSON and NDJSON).
        let r = cred
            .apply(s.http.post(s.url(&cred.path(&samples_path))))
            .json(&data[10..])
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), *status, "POST samples with {cred:?}");
        let body: Value = r.json().await.unwrap();
        assert_eq!(code(&body), *want, "{cred:?}: {body}");
        let ndjson: String = data[10..]
            .iter()
            .map(|x| serde_json::to_string(x).unwrap() + "\n")
            .collect();
        let r = cred
            .apply(s.http.post(s.url(&cred.path(&samples_path))))
            .header("content-type", "application/x-ndjson")
            .body(ndjson)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), *status, "NDJSON samples with {cred:?}");
        // DELETE.
        let r = cred
            .apply(s.http.delete(s.url(&cred.path(&session_path))))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), *status, "DELETE with {cred:?}");
        let body: Value = r.json().await.unwrap();
        assert_eq!(code(&body), *want, "{cred:?}: {body}");
        // Producer stream upgrade.
        assert_eq!(
            ws_status(&s, &cred.path(&stream_path), cred.header()).await,
            Err((*status, want.to_string())),
            "stream with {cred:?}"
        );
    }
    assert_eq!(
        snapshot(&s, &a).await,
        before,
        "refused writes changed nothing"
    );

    // The right token, every way it may be given, works.
    assert_eq!(
        ws_status(&s, &format!("{stream_path}?token={token_a}"), None).await,
        Ok(())
    );
    assert_eq!(
        ws_status(&s, &stream_path, Some(format!("bearer {token_a}"))).await,
        Ok(())
    );
    // A non-Bearer Authorization header (a proxy's Basic) does not hide ?token=.
    let basic = Some("Basic Zm9vOmJhcg==".to_string());
    assert_eq!(
        ws_status(&s, &format!("{stream_path}?token={token_a}"), basic.clone()).await,
        Ok(())
    );
    let mut req = s
        .ws_url(&format!("{stream_path}?token={token_a}"))
        .into_client_request()
        .unwrap();
    req.headers_mut().insert(
        "authorization",
        HeaderValue::from_str("Basic Zm9vOmJhcg==").unwrap(),
    );
    let (mut prod, _) = tokio_tungstenite::connect_async(req).await.unwrap();
    send_text(&mut prod, serde_json::to_string(&data[10]).unwrap()).await;
    assert_eq!(next_json(&mut prod).await["t"], data[10].t);
    prod.close(None).await.unwrap();
    let r = s
        .http
        .post(s.url(&format!("{samples_path}?token={token_a}")))
        .json(&data[11..])
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let (_, v) = s.get_json(&session_path).await;
    assert_eq!(v["samples"], 20);

    // Nothing the server answers or logs shows a token again.
    for path in [
        session_path.clone(),
        "/v1/sessions".into(),
        format!("{session_path}/estimates"),
        "/metrics".into(),
    ] {
        let text = s
            .http
            .get(s.url(&path))
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        assert!(
            !text.contains(&token_a) && !text.contains(&token_b),
            "{path}"
        );
    }
    let r = s
        .http
        .delete(s.url(&session_path))
        .bearer_auth(&token_a)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    let (st, _) = s.get_json(&session_path).await;
    assert_eq!(st, 404);
    s.stop().await;

    let text = String::from_utf8_lossy(&logs.0.lock().unwrap()).into_owned();
    assert!(
        text.contains("session created") && text.contains("session deleted"),
        "the capture works: {} bytes",
        text.len()
    );
    for t in [&token_a, &token_b] {
        assert!(!text.contains(t.as_str()), "a token was logged");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tokens_are_long_random_and_distinct() {
    let s = start(common::config()).await;
    let mut seen = std::collections::HashSet::new();
    let mut ones = 0u32;
    let mut bits = 0u32;
    for _ in 0..64 {
        let (_, token) = s.create(&linear_model()).await;
        assert!(token.len() * 4 >= 128, "at least 128 bits: {token}");
        assert!(token.bytes().all(|c| c.is_ascii_hexdigit()), "{token}");
        for c in token.chars() {
            let d = c.to_digit(16).unwrap();
            ones += d.count_ones();
            bits += 4;
        }
        assert!(seen.insert(token), "tokens are distinct");
    }
    // A crude randomness check (not a proof): about half the bits are set.
    let share = f64::from(ones) / f64::from(bits);
    assert!((0.45..0.55).contains(&share), "share of ones {share}");
    s.stop().await;
}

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
    let s = start(common::config()).await;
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
        ..common::config()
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
    assert!(
        sved::service::routes::cors(&["*".into()])
            .unwrap()
            .is_some()
    );
    assert!(sved::service::routes::cors(&["evil.example".into()]).is_err());
    assert!(sved::service::routes::cors(&[]).unwrap().is_none());
}
