//! Security: writes need the session's own token (and nothing changes when
//! they are refused), `?token=` for WebSockets, tokens are random, never shown
//! again, never logged; CORS allows no other origin unless configured; with
//! `--read-access token` reads need the token too; WebSocket upgrades from a
//! foreign Origin are refused.

mod common;

use std::io::Write;
use std::sync::{Arc, Mutex, OnceLock};

use common::{Server, code, linear_model, linear_samples, next_json, send_text, start};
use serde_json::Value;
use sved::service::{Config, ReadAccess};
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
    let headers: Vec<(&str, String)> = header.map(|h| ("authorization", h)).into_iter().collect();
    ws_open(s, path, &headers)
        .await
        .map_err(|(status, body)| (status, code(&body).to_string()))
}

/// Opens (and closes) a WebSocket with these extra headers; the refusal's
/// status and body otherwise.
async fn ws_open(s: &Server, path: &str, headers: &[(&str, String)]) -> Result<(), (u16, Value)> {
    let mut req = s.ws_url(path).into_client_request().unwrap();
    for (name, value) in headers {
        let name = tokio_tungstenite::tungstenite::http::HeaderName::from_bytes(name.as_bytes());
        req.headers_mut()
            .insert(name.unwrap(), HeaderValue::from_str(value).unwrap());
    }
    match tokio_tungstenite::connect_async(req).await {
        Ok((mut ws, _)) => {
            let _ = ws.close(None).await;
            Ok(())
        }
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => {
            let body: Value =
                serde_json::from_slice(r.body().as_deref().unwrap_or(b"{}")).unwrap_or_default();
            Err((r.status().as_u16(), body))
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

/// GET `path` with `cred`: (status, body).
async fn get_with(s: &Server, path: &str, cred: &Cred) -> (u16, Value) {
    let r = cred
        .apply(s.http.get(s.url(&cred.path(path))))
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    (status, r.json().await.unwrap())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_read_access_token_reads_need_the_sessions_own_token() {
    let config = Config {
        read_access: ReadAccess::Token,
        ..common::config()
    };
    let s = start(config).await;
    let model = linear_model();
    let r = s
        .http
        .post(s.url("/v1/sessions"))
        .json(&serde_json::json!({"model": model, "label": "secret label"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let created: Value = r.json().await.unwrap();
    let a = created["id"].as_str().unwrap().to_string();
    let token_a = created["token"].as_str().unwrap().to_string();
    let (b, token_b) = s.create(&model).await;
    let data = linear_samples(10);
    let (st, _) = s.post_samples(&a, &token_a, &data[..5]).await;
    assert_eq!(st, 200);

    let session_path = format!("/v1/sessions/{a}");
    let estimates_path = format!("/v1/sessions/{a}/estimates");
    let subscribe_path = format!("/v1/sessions/{a}/subscribe");
    let refused: Vec<(Cred, u16, &str)> = vec![
        (Cred::None, 401, "unauthorized"),
        (
            Cred::Header(format!("Basic {token_a}")),
            401,
            "unauthorized",
        ),
        (Cred::Header("Bearer wrong".into()), 403, "forbidden"),
        (Cred::Header(format!("Bearer {token_b}")), 403, "forbidden"),
        (Cred::Query("wrong".into()), 403, "forbidden"),
        (Cred::Query(token_b.clone()), 403, "forbidden"),
        (
            Cred::Both {
                header: format!("Bearer {token_b}"),
                query: token_a.clone(),
            },
            403,
            "forbidden",
        ),
    ];
    for (cred, status, want) in &refused {
        for path in [&session_path, &estimates_path] {
            let (st, body) = get_with(&s, path, cred).await;
            assert_eq!(st, *status, "GET {path} with {cred:?}: {body}");
            assert_eq!(code(&body), *want, "GET {path} with {cred:?}: {body}");
            if *status == 401 {
                let msg = body["error"]["message"].as_str().unwrap();
                assert!(msg.contains("--read-access token"), "{msg}");
            }
            assert!(!body.to_string().contains("secret label"));
        }
        assert_eq!(
            ws_status(&s, &cred.path(&subscribe_path), cred.header()).await,
            Err((*status, want.to_string())),
            "subscribe with {cred:?}"
        );
    }
    // The right token, in the header or the query, reads.
    for cred in [
        Cred::Header(format!("Bearer {token_a}")),
        Cred::Query(token_a.clone()),
    ] {
        let (st, view) = get_with(&s, &session_path, &cred).await;
        assert_eq!(st, 200, "{cred:?}: {view}");
        assert_eq!(view["samples"], 5);
        assert_eq!(view["label"], "secret label");
        assert_eq!(view["latest"]["t"], data[4].t);
        let (st, history) = get_with(&s, &estimates_path, &cred).await;
        assert_eq!(st, 200, "{cred:?}: {history}");
        assert_eq!(history.as_array().unwrap().len(), 5);
        assert_eq!(
            ws_status(&s, &cred.path(&subscribe_path), cred.header()).await,
            Ok(())
        );
    }
    // A subscriber with the token gets the estimates.
    let mut sub = s.ws(&format!("{subscribe_path}?token={token_a}")).await;
    let (st, _) = s.post_samples(&a, &token_a, &data[5..6]).await;
    assert_eq!(st, 200);
    assert_eq!(next_json(&mut sub).await["t"], data[5].t);
    sub.close(None).await.unwrap();
    // Another session's own token reads that session, not this one.
    let (st, _) = get_with(
        &s,
        &format!("/v1/sessions/{b}"),
        &Cred::Query(token_b.clone()),
    )
    .await;
    assert_eq!(st, 200);
    // An unknown session is still 404.
    let (st, body) = get_with(&s, "/v1/sessions/0000000000000000", &Cred::None).await;
    assert_eq!((st, code(&body)), (404, "not_found"));

    // The list still shows every session, but only what finds it.
    let (st, list) = s.get_json("/v1/sessions").await;
    assert_eq!(st, 200);
    let list = list.as_array().unwrap();
    let ids: Vec<&str> = list.iter().map(|v| v["id"].as_str().unwrap()).collect();
    assert_eq!(ids, [a.as_str(), b.as_str()]);
    for v in list {
        let mut keys: Vec<&str> = v.as_object().unwrap().keys().map(|k| k.as_str()).collect();
        keys.sort_unstable();
        assert_eq!(keys, ["created_at", "id", "kind", "links", "status"], "{v}");
        assert_eq!(v["kind"], "estimator");
    }
    // Writes are as before.
    let (st, body) = s.post_samples(&a, &token_b, &data[6..]).await;
    assert_eq!((st, code(&body)), (403, "forbidden"));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_read_access_public_reads_need_no_token() {
    let s = start(common::config()).await;
    assert_eq!(common::config().read_access, ReadAccess::Public);
    let (a, token_a) = s.create(&linear_model()).await;
    let (_b, token_b) = s.create(&linear_model()).await;
    let data = linear_samples(4);
    let (st, _) = s.post_samples(&a, &token_a, &data[..3]).await;
    assert_eq!(st, 200);
    // Without a token, and with a wrong one (ignored on reads).
    for cred in [Cred::None, Cred::Header(format!("Bearer {token_b}"))] {
        let (st, view) = get_with(&s, &format!("/v1/sessions/{a}"), &cred).await;
        assert_eq!((st, &view["samples"]), (200, &Value::from(3)), "{cred:?}");
        let (st, h) = get_with(&s, &format!("/v1/sessions/{a}/estimates"), &cred).await;
        assert_eq!((st, h.as_array().unwrap().len()), (200, 3), "{cred:?}");
        assert_eq!(
            ws_status(&s, &format!("/v1/sessions/{a}/subscribe"), cred.header()).await,
            Ok(())
        );
    }
    let mut sub = s.ws(&format!("/v1/sessions/{a}/subscribe")).await;
    let (st, _) = s.post_samples(&a, &token_a, &data[3..]).await;
    assert_eq!(st, 200);
    assert_eq!(next_json(&mut sub).await["t"], data[3].t);
    // The list shows sessions in full.
    let (_, list) = s.get_json("/v1/sessions").await;
    let first = &list.as_array().unwrap()[0];
    assert_eq!(first["id"], a.as_str());
    assert_eq!(first["samples"], 4);
    assert!(first["model"].is_object() && first.get("label").is_some());
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websocket_upgrades_from_a_foreign_origin_are_refused() {
    let s = start(common::config()).await;
    let (a, token) = s.create(&linear_model()).await;
    let stream = format!("/v1/sessions/{a}/stream?token={token}");
    let subscribe = format!("/v1/sessions/{a}/subscribe");
    let origin = |o: &str| vec![("origin", o.to_string())];
    for path in [&stream, &subscribe] {
        for evil in [
            "http://evil.example",
            "https://evil.example",
            "null",
            // Same host, other port: another origin.
            &format!("http://127.0.0.1:{}", s.addr.port() + 1),
            // Another name for the same machine is another origin too.
            &format!("http://localhost:{}", s.addr.port()),
        ] {
            let (status, body) = ws_open(&s, path, &origin(evil)).await.unwrap_err();
            assert_eq!(
                (status, code(&body)),
                (403, "forbidden"),
                "{path} from {evil}"
            );
            let msg = body["error"]["message"].as_str().unwrap();
            assert!(msg.contains(evil) && msg.contains("origin"), "{msg}");
        }
        // The server's own origin (its dashboard) and non-browser clients
        // (no Origin) are accepted.
        assert_eq!(ws_open(&s, path, &origin(&s.base)).await, Ok(()), "{path}");
        assert_eq!(ws_open(&s, path, &[]).await, Ok(()), "{path}");
    }
    // Refused before anything else: a foreign page learns nothing of the session.
    let (status, body) = ws_open(
        &s,
        &format!("/v1/sessions/{a}/stream"),
        &origin("http://evil.example"),
    )
    .await
    .unwrap_err();
    assert_eq!((status, code(&body)), (403, "forbidden"));
    // A producer from its own origin streams as before.
    let mut req = s.ws_url(&stream).into_client_request().unwrap();
    req.headers_mut()
        .insert("origin", HeaderValue::from_str(&s.base).unwrap());
    let (mut prod, _) = tokio_tungstenite::connect_async(req).await.unwrap();
    let x = &linear_samples(1)[0];
    send_text(&mut prod, serde_json::to_string(x).unwrap()).await;
    assert_eq!(next_json(&mut prod).await["t"], x.t);
    prod.close(None).await.unwrap();
    // Plain HTTP requests are unaffected by their Origin (CORS governs them).
    let r = s
        .http
        .get(s.url(&format!("/v1/sessions/{a}")))
        .header("origin", "http://evil.example")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    s.stop().await;

    // A configured origin is accepted, others still refused; `*` accepts any.
    let dash = "http://dash.example:8080";
    let s = start(Config {
        cors_origins: vec![dash.into()],
        ..common::config()
    })
    .await;
    let (a, token) = s.create(&linear_model()).await;
    for path in [
        format!("/v1/sessions/{a}/stream?token={token}"),
        format!("/v1/sessions/{a}/subscribe"),
    ] {
        assert_eq!(ws_open(&s, &path, &origin(dash)).await, Ok(()), "{path}");
        assert_eq!(ws_open(&s, &path, &origin(&s.base)).await, Ok(()), "{path}");
        let (status, _) = ws_open(&s, &path, &origin("http://evil.example"))
            .await
            .unwrap_err();
        assert_eq!(status, 403, "{path}");
    }
    s.stop().await;
    let s = start(Config {
        cors_origins: vec!["*".into()],
        ..common::config()
    })
    .await;
    let (a, _) = s.create(&linear_model()).await;
    assert_eq!(
        ws_open(
            &s,
            &format!("/v1/sessions/{a}/subscribe"),
            &origin("http://evil.example")
        )
        .await,
        Ok(())
    );
    s.stop().await;
}

/// One request over its own connection (`Connection: close`): the status and
/// the body, parsed as JSON (`Null` if it is not, or for a 101).
async fn raw_request(s: &Server, head: &str) -> (u16, Value) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut tcp = tokio::net::TcpStream::connect(s.addr).await.unwrap();
    tcp.write_all(head.as_bytes()).await.unwrap();
    let mut raw = Vec::new();
    while !raw.ends_with(b"\r\n\r\n") {
        let mut b = [0u8; 1];
        if tcp.read(&mut b).await.unwrap() == 0 {
            break;
        }
        raw.push(b[0]);
    }
    let status = String::from_utf8_lossy(&raw)
        .get(9..12)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    if status == 101 {
        return (status, Value::Null);
    }
    let mut body = Vec::new();
    tcp.read_to_end(&mut body).await.unwrap();
    (status, serde_json::from_slice(&body).unwrap_or_default())
}

fn request(method: &str, path: &str, host: &str, extra: &str) -> String {
    format!("{method} {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n{extra}\r\n")
}

/// A WebSocket upgrade's extra headers, from the page at `origin`.
fn upgrade_from(origin: &str) -> String {
    format!(
        "Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nOrigin: {origin}\r\n"
    )
}

/// DNS rebinding: a page of evil.example whose name now resolves to this
/// server is same-origin with it for the browser, but its requests say
/// `Host: evil.example:PORT`. Every route refuses them (421
/// `misdirected_request`) before anything else runs, WebSocket upgrades
/// included (whose Origin matches that Host); the server's own names are
/// answered, `--allowed-host` adds names, `*` any.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn requests_for_a_foreign_host_are_refused_on_every_route() {
    let s = start(common::config()).await;
    let (a, token) = s.create(&linear_model()).await;
    let port = s.addr.port();
    let evil = format!("evil.example:{port}");
    let mut routes = sved::service::routes::served();
    routes.push(("OPTIONS".into(), "/v1/sessions"));
    for (method, path) in routes {
        let path = path
            .replace("{id}", &a)
            .replace("{name}", "dc_motor")
            .replace("{file}", "app.js");
        let extra = format!("Authorization: Bearer {token}\r\nContent-Length: 0\r\n");
        let (status, body) = raw_request(&s, &request(&method, &path, &evil, &extra)).await;
        assert_eq!(
            (status, code(&body)),
            (421, "misdirected_request"),
            "{method} {path}: {body}"
        );
    }
    // The rebinding page opening a socket: Origin and Host agree, both foreign.
    for path in [
        format!("/v1/sessions/{a}/subscribe"),
        format!("/v1/sessions/{a}/stream?token={token}"),
    ] {
        let head = request(
            "GET",
            &path,
            &evil,
            &upgrade_from(&format!("http://{evil}")),
        );
        let (status, body) = raw_request(&s, &head).await;
        assert_eq!(
            (status, code(&body)),
            (421, "misdirected_request"),
            "{path}"
        );
    }
    // Nothing was touched; the session is still there, as it was.
    let (_, view) = s.get_json(&format!("/v1/sessions/{a}")).await;
    assert_eq!(view["samples"], 0);
    // This server's own names (any port: a published container port).
    for host in [
        format!("127.0.0.1:{port}"),
        format!("localhost:{port}"),
        format!("[::1]:{port}"),
        "localhost".to_string(),
        "127.0.0.1:9000".to_string(),
    ] {
        let (status, _) = raw_request(&s, &request("GET", "/healthz", &host, "")).await;
        assert_eq!(status, 200, "{host}");
    }
    // A request without Host (HTTP/1.0, no browser) is answered.
    let (status, _) = raw_request(&s, "GET /healthz HTTP/1.0\r\n\r\n").await;
    assert_eq!(status, 200);
    s.stop().await;

    // A deployment's own name, allowed: its dashboard's sockets too.
    let s = start(Config {
        allowed_hosts: vec!["sved.example".into()],
        ..common::config()
    })
    .await;
    let (a, _) = s.create(&linear_model()).await;
    let port = s.addr.port();
    let ours = format!("sved.example:{port}");
    let (status, _) = raw_request(&s, &request("GET", "/healthz", &ours, "")).await;
    assert_eq!(status, 200);
    let sub = format!("/v1/sessions/{a}/subscribe");
    let own_page = upgrade_from(&format!("http://{ours}"));
    let (status, _) = raw_request(&s, &request("GET", &sub, &ours, &own_page)).await;
    assert_eq!(
        status, 101,
        "the dashboard at an allowed name opens its sockets"
    );
    let (status, _) = raw_request(&s, &request("GET", "/healthz", &evil, "")).await;
    assert_eq!(status, 421);
    s.stop().await;

    // Any host (behind a proxy that checks Host): answered; a socket's
    // Origin must still be the Host's.
    let s = start(Config {
        allowed_hosts: vec!["*".into()],
        ..common::config()
    })
    .await;
    let (a, _) = s.create(&linear_model()).await;
    let sub = format!("/v1/sessions/{a}/subscribe");
    let (status, _) = raw_request(&s, &request("GET", "/healthz", &evil, "")).await;
    assert_eq!(status, 200);
    let proxied = "public.example";
    let own_page = upgrade_from(&format!("https://{proxied}"));
    let (status, _) = raw_request(
        &s,
        &request("GET", &sub, &format!("{proxied}:443"), &own_page),
    )
    .await;
    assert_eq!(status, 101);
    let other = upgrade_from("https://evil.example");
    let (status, body) = raw_request(&s, &request("GET", &sub, proxied, &other)).await;
    assert_eq!((status, code(&body)), (403, "forbidden"));
    s.stop().await;
}
