//! The service on a Unix socket: HTTP, the producer WebSocket (estimates
//! equal to `sved replay`) and the load generator's both roles, all over
//! `unix:PATH` instead of TCP; a subscriber that stops reading over a Unix
//! socket (the server's writes to it block) stalls nobody and, once it reads
//! again, is told what it missed and gets the rest.

use std::path::{Path, PathBuf};

use futures_util::{SinkExt, StreamExt};
use serde_json::Value;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{UnixListener, UnixStream};
use tokio::sync::oneshot;
use tokio_tungstenite::tungstenite::Message;

use crate::support::{Config, next_json};
use sved::cli::load::{Encoding, LoadArgs, run};

/// A socket path of this test's own.
fn socket_path(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("sved-test-{}-{name}.sock", std::process::id()))
}

/// One HTTP/1.1 request over the socket: (status, JSON body).
async fn http(path: &Path, method: &str, uri: &str, body: &str) -> (u16, Value) {
    let mut s = UnixStream::connect(path).await.expect("connect");
    let req = format!(
        "{method} {uri} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\
         Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    s.write_all(req.as_bytes()).await.expect("write");
    let mut raw = String::new();
    s.read_to_string(&mut raw).await.expect("read");
    let (head, body) = raw.split_once("\r\n\r\n").expect("head");
    let status = head.split_whitespace().nth(1).unwrap().parse().unwrap();
    (status, serde_json::from_str(body).expect("json body"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn http_websocket_and_load_over_a_unix_socket() {
    let (path, stop, server) = start("all", crate::support::config()).await;

    let (status, health) = http(&path, "GET", "/healthz", "").await;
    assert_eq!((status, health["status"].as_str()), (200, Some("ok")));

    // A session fed over the producer WebSocket answers what replay gives.
    let model = crate::support::hts_model();
    let (id, token) = create(&path, &model).await;
    let mut prod = ws(&path, &format!("/v1/sessions/{id}/stream?token={token}")).await;
    let samples = crate::support::samples(50, 3);
    let mut got = Vec::new();
    for s in &samples {
        prod.send(Message::Text(serde_json::to_string(s).unwrap().into()))
            .await
            .unwrap();
        let Some(Ok(Message::Text(t))) = prod.next().await else {
            panic!("no answer");
        };
        got.push(serde_json::from_str::<Value>(t.as_str()).unwrap());
    }
    assert_eq!(got, crate::support::replay(&model, &samples));
    let _ = prod.close(None).await;

    // The load generator, both roles, over the same socket.
    let a = LoadArgs {
        url: format!("unix:{}", path.display()),
        sessions: 3,
        rate: 100.0,
        batch: 2,
        duration: 1.0,
        subscribers: 2,
        window: 2,
        samples: 100,
        no_identification: false,
        api_key: None,
        json: false,
        keep: false,
        timeline: false,
        threads: 2,
        tick: 1.0,
        fields: None,
        encoding: Encoding::Json,
    };
    let r = run(&a).await.expect("load run");
    assert!(r.clean(), "{r:?}");
    assert_eq!((r.samples_sent, r.samples_answered), (300, 300));
    let subs = r.subscribers.as_ref().expect("subscribers");
    assert_eq!((subs.count, subs.complete, subs.expected), (2, 2, 100));

    let _ = stop.send(());
    server.await.unwrap().expect("clean shutdown");
    let _ = std::fs::remove_file(&path);
}

/// Starts the server on a socket of its own: (path, stop, server task).
async fn start(
    name: &str,
    config: Config,
) -> (
    PathBuf,
    oneshot::Sender<()>,
    tokio::task::JoinHandle<std::io::Result<()>>,
) {
    let path = socket_path(name);
    let _ = std::fs::remove_file(&path);
    let listener = UnixListener::bind(&path).expect("bind");
    let (stop, stopped) = oneshot::channel::<()>();
    let server = tokio::spawn(crate::support::serve_with_shutdown(
        config,
        listener,
        async move {
            let _ = stopped.await;
        },
    ));
    (path, stop, server)
}

/// Creates a session of `model`: (id, token).
async fn create(path: &Path, model: &Value) -> (String, String) {
    let body = serde_json::json!({ "model": model }).to_string();
    let (status, created) = http(path, "POST", "/v1/sessions", &body).await;
    assert_eq!(status, 201, "{created}");
    let field = |k: &str| created[k].as_str().unwrap().to_string();
    (field("id"), field("token"))
}

type Ws = tokio_tungstenite::WebSocketStream<UnixStream>;

async fn ws(path: &Path, uri: &str) -> Ws {
    let stream = UnixStream::connect(path).await.expect("connect");
    let (ws, _) = tokio_tungstenite::client_async(format!("ws://localhost{uri}"), stream)
        .await
        .expect("upgrade");
    ws
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_subscriber_that_stops_reading_over_a_unix_socket_stalls_nobody() {
    let config = Config {
        subscriber_buffer: 256,
        ..crate::support::config()
    };
    let (path, stop, server) = start("slow", config).await;
    let model = crate::support::hts_model();
    let (id, token) = create(&path, &model).await;
    let sub = format!("/v1/sessions/{id}/subscribe");
    let mut slow = ws(&path, &sub).await;
    let mut fast = ws(&path, &sub).await;
    let mut prod = ws(&path, &format!("/v1/sessions/{id}/stream?token={token}")).await;
    // About 15 MB of estimates: far more than a Unix socket buffers, so the
    // server's writes to the slow subscriber block, and stay blocked.
    let data = crate::support::samples(12_000, 7);
    let run = async {
        for c in data.chunks(100) {
            prod.send(Message::Text(serde_json::to_string(c).unwrap().into()))
                .await
                .unwrap();
            let v = next_json(&mut prod).await;
            assert_eq!(v.as_array().map(Vec::len), Some(c.len()), "{v}");
            for x in c {
                let e = next_json(&mut fast).await;
                assert_eq!(e["t"], x.t, "fast subscriber in order, nothing missed");
            }
        }
    };
    tokio::time::timeout(std::time::Duration::from_secs(120), run)
        .await
        .expect("the producer and the fast subscriber are not stalled");

    // Reading again, the slow one gets what was queued, is told it lagged,
    // and then the latest estimates: its blocked writes resumed.
    let last = data.last().unwrap().t;
    let (mut lagged, mut estimates) = (0u64, 0u64);
    let drain = async {
        loop {
            let v = next_json(&mut slow).await;
            if let Some(n) = v.get("lagged") {
                lagged += n.as_u64().unwrap();
                continue;
            }
            estimates += 1;
            if v["t"] == last {
                break;
            }
        }
    };
    tokio::time::timeout(std::time::Duration::from_secs(60), drain)
        .await
        .expect("the slow subscriber gets the last estimate once it reads");
    assert!(lagged > 0, "told it lagged");
    assert_eq!(
        lagged + estimates,
        data.len() as u64,
        "every estimate either delivered or counted as missed"
    );

    let _ = stop.send(());
    server.await.unwrap().expect("clean shutdown");
    let _ = std::fs::remove_file(&path);
}
