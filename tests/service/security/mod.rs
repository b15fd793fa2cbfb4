//! Security, by surface: writes and their tokens (`writes`), CORS (`cors`),
//! `--read-access` (`reads`), WebSocket origins (`origin`) and Host names
//! (`hosts`); here the credentials and WebSocket probes they share, and the
//! log capture of `writes`.

mod cors;
mod hosts;
mod origin;
mod reads;
mod writes;

use std::future::Future;
use std::io::Write;
use std::sync::{Arc, Mutex};

use serde_json::Value;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::http::HeaderValue;

use crate::support::{Server, code};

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

/// Runs `test` on a runtime of its own (two workers, as the other tests'
/// `#[tokio::test(flavor = "multi_thread", worker_threads = 2)]`) whose
/// threads, and only they, log into a buffer: what was logged.
///
/// The subscriber is each of the runtime's threads' default (blocking pool
/// included, set as each starts), not the process's global one: the other
/// tests of this binary run in the same process, and must neither log into
/// this buffer nor pay for TRACE logging.
fn with_captured_logs(test: impl Future<Output = ()>) -> String {
    let buf = LogBuffer::default();
    let writer = buf.clone();
    let subscriber = tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::new(
            "sved=trace,tower_http=trace,axum=trace",
        ))
        .with_writer(move || writer.clone())
        .with_ansi(false)
        .finish();
    let dispatch = tracing::Dispatch::new(subscriber);
    let each_thread = dispatch.clone();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .on_thread_start(move || {
            // For the thread's whole life: the guard would reset it.
            std::mem::forget(tracing::dispatcher::set_default(&each_thread));
        })
        .build()
        .expect("runtime");
    {
        let _guard = tracing::dispatcher::set_default(&dispatch);
        runtime.block_on(test);
    }
    drop(runtime);
    String::from_utf8_lossy(&buf.0.lock().unwrap()).into_owned()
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
