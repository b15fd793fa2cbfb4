//! The servers under test: [`Server`], the service in this process on an
//! ephemeral port, and [`ServerProcess`], the real binary (a child process);
//! both dereference to the one HTTP client, [`Api`].

use std::io::BufRead;
use std::net::SocketAddr;
use std::ops::Deref;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use tokio::net::{TcpListener, TcpSocket, TcpStream};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream};

use super::api::Api;
use sved::service::Config;

/// A client WebSocket.
pub type Ws = WebSocketStream<MaybeTlsStream<TcpStream>>;

/// The default test configuration (no demo, short keep-alive off).
pub fn config() -> Config {
    Config::default()
}

/// A server running in this process.
pub struct Server {
    /// Where it listens.
    pub addr: SocketAddr,
    api: Api,
    stop: Option<oneshot::Sender<()>>,
    join: Option<JoinHandle<std::io::Result<()>>>,
}

impl Deref for Server {
    type Target = Api;
    fn deref(&self) -> &Api {
        &self.api
    }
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
        api: Api::new(format!("http://{addr}")),
        stop: Some(tx),
        join: Some(join),
    }
}

impl Server {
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

/// The binary under test (cargo builds it for the integration tests).
pub fn sved() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sved"))
}

/// `sved serve --no-demo --listen 127.0.0.1:0` of the binary under test,
/// logging at `RUST_LOG=warn` (a caller may set another level).
pub fn serve_command() -> Command {
    let mut cmd = sved();
    cmd.args(["serve", "--no-demo", "--listen", "127.0.0.1:0"])
        .env("RUST_LOG", "warn");
    cmd
}

/// Spawns `cmd` (a `sved serve --listen 127.0.0.1:0 ...`; its stderr as the
/// caller set it) and reads the address it prints: the child and
/// `http://127.0.0.1:PORT`.
pub fn spawn_server(cmd: &mut Command) -> (Child, String) {
    let mut child = cmd.stdout(Stdio::piped()).spawn().expect("start sved");
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    // "sved 0.1.0 serving; dashboard: http://127.0.0.1:PORT/"
    let base = line
        .split_whitespace()
        .last()
        .unwrap_or_default()
        .trim_end_matches('/')
        .to_string();
    assert!(base.starts_with("http://"), "no address line: {line:?}");
    (child, base)
}

/// The real server binary, on an ephemeral port; killed when dropped.
pub struct ServerProcess {
    child: Child,
    api: Api,
    /// `host:port`.
    pub addr: String,
}

impl Deref for ServerProcess {
    type Target = Api;
    fn deref(&self) -> &Api {
        &self.api
    }
}

impl ServerProcess {
    /// Starts `sved serve --no-demo` with `args`.
    pub fn start(args: &[&str]) -> Self {
        Self::start_with_env(args, &[])
    }

    /// Starts `sved serve --no-demo` with `args` and the environment `env`
    /// added to this process's; its stderr discarded.
    pub fn start_with_env(args: &[&str], env: &[(&str, &str)]) -> Self {
        let mut cmd = serve_command();
        cmd.args(args)
            .envs(env.iter().copied())
            .stderr(Stdio::null());
        Self::spawn(&mut cmd)
    }

    /// Starts `cmd`, a [`serve_command`] the caller completed.
    pub fn spawn(cmd: &mut Command) -> Self {
        let (child, base) = spawn_server(cmd);
        let addr = base.trim_start_matches("http://").to_string();
        Self {
            child,
            api: Api::new(base),
            addr,
        }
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

    /// The child itself (to wait for its exit).
    pub fn child(&mut self) -> &mut Child {
        &mut self.child
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Polls `GET /healthz` of `api` until it answers 200 (up to 200 tries,
/// 25 ms apart): false if it never did.
pub async fn wait_healthy(api: &Api) -> bool {
    for _ in 0..200 {
        if let Ok(r) = api.http.get(api.url("/healthz")).send().await
            && r.status() == 200
        {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
    false
}
