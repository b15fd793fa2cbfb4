//! Shared helpers of the service tests: an in-process server on an ephemeral
//! port, sample generation, the replay reference, WebSocket clients.
#![allow(dead_code)]

use std::net::SocketAddr;
use std::time::Duration;

use std::io::BufRead;

use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use tokio::net::{TcpListener, TcpSocket, TcpStream};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream};

use sved::core::simulation::{Simulation, SimulationConfig};
use sved::service::Config;
use sved::wire::{Control, ModelSpec, Sample};

/// A client WebSocket.
pub type Ws = WebSocketStream<MaybeTlsStream<TcpStream>>;

/// GET the JSON document at `url` with `http`: the status and the parsed body.
/// Shared by [`Server::get_json`] and the tests of a [`ServerProcess`].
pub async fn get_json(http: &reqwest::Client, url: &str) -> (u16, Value) {
    let r = http.get(url).send().await.expect("get");
    let status = r.status().as_u16();
    (status, r.json().await.expect("json body"))
}

/// A server running in this process.
pub struct Server {
    /// Where it listens.
    pub addr: SocketAddr,
    /// `http://addr`.
    pub base: String,
    /// An HTTP client.
    pub http: reqwest::Client,
    stop: Option<oneshot::Sender<()>>,
    join: Option<JoinHandle<std::io::Result<()>>>,
}

/// The default test configuration (no demo, short keep-alive off).
pub fn config() -> Config {
    Config::default()
}

/// Starts a server with `config` on 127.0.0.1:0.
pub async fn start(config: Config) -> Server {
    let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let addr = listener.local_addr().expect("addr");
    let (tx, rx) = oneshot::channel::<()>();
    let join = tokio::spawn(sved::service::serve_with_shutdown(
        config,
        listener,
        async move {
            let _ = rx.await;
        },
    ));
    Server {
        addr,
        base: format!("http://{addr}"),
        http: reqwest::Client::new(),
        stop: Some(tx),
        join: Some(join),
    }
}

impl Server {
    /// `base + path`.
    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// `ws://addr + path`.
    pub fn ws_url(&self, path: &str) -> String {
        format!("ws://{}{path}", self.addr)
    }

    /// Shuts the server down and waits for it.
    pub async fn stop(mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(j) = self.join.take() {
            let r = tokio::time::timeout(Duration::from_secs(30), j)
                .await
                .expect("server stops within 30 s");
            r.expect("server task").expect("server result");
        }
    }

    /// Creates an estimator session; returns (id, token).
    pub async fn create(&self, model: &Value) -> (String, String) {
        let r = self
            .http
            .post(self.url("/v1/sessions"))
            .json(&json!({"model": model}))
            .send()
            .await
            .expect("create");
        assert_eq!(r.status(), 201, "create session");
        let v: Value = r.json().await.expect("json");
        (
            v["id"].as_str().expect("id").to_string(),
            v["token"].as_str().expect("token").to_string(),
        )
    }

    /// GET a JSON document.
    pub async fn get_json(&self, path: &str) -> (u16, Value) {
        get_json(&self.http, &self.url(path)).await
    }

    /// POST samples as a JSON array.
    pub async fn post_samples(&self, id: &str, token: &str, samples: &[Sample]) -> (u16, Value) {
        let r = self
            .http
            .post(self.url(&format!("/v1/sessions/{id}/samples")))
            .bearer_auth(token)
            .json(samples)
            .send()
            .await
            .expect("post");
        let status = r.status().as_u16();
        (status, r.json().await.expect("json body"))
    }

    /// Opens a WebSocket (TCP_NODELAY).
    pub async fn ws(&self, path: &str) -> Ws {
        let (ws, _) = tokio_tungstenite::connect_async_with_config(self.ws_url(path), None, true)
            .await
            .expect("websocket connect");
        ws
    }

    /// Opens a WebSocket with a tiny receive buffer (a subscriber that never reads).
    pub async fn ws_small_buffer(&self, path: &str) -> WebSocketStream<TcpStream> {
        let socket = TcpSocket::new_v4().expect("socket");
        socket.set_recv_buffer_size(4096).expect("rcvbuf");
        let tcp = socket.connect(self.addr).await.expect("connect");
        let (ws, _) = tokio_tungstenite::client_async(self.ws_url(path), tcp)
            .await
            .expect("websocket handshake");
        ws
    }
}

/// The HTS model with identification matched to the default simulation.
pub fn hts_model() -> Value {
    let v = SimulationConfig::default().matched_measurement_noise();
    json!({"kind": "hts", "identification": {"measurement_noise": [[v[0], 0.0], [0.0, v[1]]]}})
}

/// A small linear model (fast to step).
pub fn linear_model() -> Value {
    json!({"kind": "linear", "a": [[0.0, 1.0], [-1.0, -0.5]], "b1": [[0.0], [1.0]],
           "c": [[1.0, 0.0]], "q": [[1.0]], "r": [[1.0]], "p0": [[1.0, 0.0], [0.0, 1.0]],
           "x0": [0.0, 0.0]})
}

/// The parametric mass-spring-damper of examples/ (one output, one control).
pub fn parametric_model() -> Value {
    serde_json::from_str(include_str!("../../examples/mass_spring_damper.json")).expect("example")
}

/// `n` simulated HTS samples (seed `seed`).
pub fn samples(n: usize, seed: u64) -> Vec<Sample> {
    let config = SimulationConfig {
        duration: (n as f64 + 0.5) * 0.01,
        seed,
        ..SimulationConfig::default()
    };
    let v: Vec<Sample> = Simulation::new(config)
        .take(n)
        .map(|s| Sample {
            t: s.t,
            y: Some(vec![Some(s.y[0]), Some(s.y[1])]),
            u: Some(Control(vec![s.u])),
        })
        .collect();
    assert_eq!(v.len(), n, "simulation long enough");
    v
}

/// Samples for a one-output linear model (y: first entry only).
pub fn linear_samples(n: usize) -> Vec<Sample> {
    (1..=n)
        .map(|j| {
            let t = j as f64 * 0.01;
            Sample {
                t,
                y: Some(vec![Some((t * 3.0).sin() * 0.1)]),
                u: None,
            }
        })
        .collect()
}

/// What `sved replay` gives for these samples, one Value per estimate.
pub fn replay(model: &Value, samples: &[Sample]) -> Vec<Value> {
    let spec: ModelSpec = serde_json::from_value(model.clone()).expect("model");
    let model = spec.validate().expect("valid model");
    let mut input = Vec::new();
    for s in samples {
        serde_json::to_writer(&mut input, s).expect("sample json");
        input.push(b'\n');
    }
    let mut out = Vec::new();
    sved::cli::replay::replay(&model, &input[..], &mut out).expect("replay");
    String::from_utf8(out)
        .expect("utf8")
        .lines()
        .map(|l| serde_json::from_str(l).expect("estimate json"))
        .collect()
}

/// The next text frame, parsed (pings and pongs skipped); panics on timeout.
pub async fn next_json<S>(ws: &mut WebSocketStream<S>) -> Value
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    loop {
        let msg = tokio::time::timeout(Duration::from_secs(30), ws.next())
            .await
            .expect("a frame within 30 s")
            .expect("socket open")
            .expect("frame");
        match msg {
            Message::Text(t) => return serde_json::from_str(t.as_str()).expect("json frame"),
            Message::Ping(_) | Message::Pong(_) => continue,
            other => panic!("unexpected frame {other:?}"),
        }
    }
}

/// Sends a text frame.
pub async fn send_text<S>(ws: &mut WebSocketStream<S>, text: String)
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    ws.send(Message::Text(text.into())).await.expect("send");
}

/// The error code of an error body.
pub fn code(v: &Value) -> &str {
    v["error"]["code"].as_str().unwrap_or("<no error code>")
}

/// The real server binary, on an ephemeral port.
pub struct ServerProcess {
    child: std::process::Child,
    /// `http://addr`.
    pub base: String,
    /// `host:port`.
    pub addr: String,
}

/// Spawns `cmd` (a `sved serve --listen 127.0.0.1:0 ...`, stderr discarded)
/// and reads the address it prints: the child and `http://127.0.0.1:PORT`.
pub fn spawn_server(cmd: &mut std::process::Command) -> (std::process::Child, String) {
    let mut child = cmd
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start sved");
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    // "sved 0.1.0 serving; dashboard: http://127.0.0.1:PORT/"
    let base = line
        .split_whitespace()
        .last()
        .expect("address line")
        .trim_end_matches('/')
        .to_string();
    (child, base)
}

impl ServerProcess {
    /// Starts `sved serve --no-demo` with `args`.
    pub fn start(args: &[&str]) -> Self {
        Self::start_with_env(args, &[])
    }

    /// Starts `sved serve --no-demo` with `args` and the environment `env`
    /// added to this process's.
    pub fn start_with_env(args: &[&str], env: &[(&str, &str)]) -> Self {
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_sved"));
        cmd.args(["serve", "--no-demo", "--listen", "127.0.0.1:0"])
            .args(args)
            .env("RUST_LOG", "warn")
            .envs(env.iter().copied());
        let (child, base) = spawn_server(&mut cmd);
        let addr = base.trim_start_matches("http://").to_string();
        Self { child, base, addr }
    }

    /// The server's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The server's resident memory, KiB.
    pub fn rss_kib(&self) -> u64 {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())).unwrap();
        status
            .lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.split_whitespace().next()?.parse().ok())
            .expect("VmRSS")
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Opens `path` on `addr` over a raw TCP connection (the handshake written
/// by hand, its accept key checked), so that a test can send frames no
/// WebSocket client library would, or a frame a byte at a time.
pub async fn raw_ws(addr: &str, path: &str) -> TcpStream {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut tcp = TcpStream::connect(addr).await.unwrap();
    let req = format!(
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
    );
    tcp.write_all(req.as_bytes()).await.unwrap();
    let mut head = Vec::new();
    while !head.ends_with(b"\r\n\r\n") {
        let mut b = [0u8; 1];
        tcp.read_exact(&mut b).await.unwrap();
        head.push(b[0]);
    }
    let head = String::from_utf8(head).unwrap();
    assert!(head.starts_with("HTTP/1.1 101"), "{head}");
    // RFC 6455 section 1.3's worked example of the accept key.
    assert!(
        head.to_ascii_lowercase()
            .contains("sec-websocket-accept: s3pplmbitxaq9kygzzhzrbk+xoo="),
        "{head}"
    );
    tcp
}
