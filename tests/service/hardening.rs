//! Attacks on the connections themselves, from anyone who can reach the
//! port: heads and bodies that never finish (slowloris), silent and idle
//! connections, more connections than descriptors; and what shutdown owes
//! a producer (every frame it sent answered, then a clean close).

use std::io::Read;
use std::time::{Duration, Instant};

use crate::support::Config;
use crate::support::{
    code, linear_model, linear_samples, next_json, send_text, serve_command, spawn_server, start,
};
use futures_util::StreamExt;
use serde_json::Value;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;

fn secs(s: f64) -> Duration {
    Duration::from_secs_f64(s)
}

/// Reads until the server closes the connection (a FIN, or a reset: the
/// server closed with bytes unread); what came before, or `None` if it was
/// still open after `limit`.
async fn until_closed(tcp: &mut TcpStream, limit: Duration) -> Option<Vec<u8>> {
    let mut got = Vec::new();
    let read = async {
        let mut buf = [0u8; 4096];
        loop {
            match tcp.read(&mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(n) => got.extend_from_slice(&buf[..n]),
            }
        }
    };
    tokio::time::timeout(limit, read).await.ok()?;
    Some(got)
}

/// One HTTP answer read off a keep-alive connection: (status, body).
async fn read_answer(tcp: &mut TcpStream) -> (u16, String) {
    let mut head = Vec::new();
    while !head.ends_with(b"\r\n\r\n") {
        let mut b = [0u8; 1];
        tcp.read_exact(&mut b).await.expect("an answer");
        head.push(b[0]);
    }
    let head = String::from_utf8(head).unwrap().to_ascii_lowercase();
    let status = head[9..12].parse().unwrap();
    let len: usize = head
        .lines()
        .find_map(|l| l.strip_prefix("content-length:"))
        .map_or(0, |v| v.trim().parse().unwrap());
    let mut body = vec![0u8; len];
    tcp.read_exact(&mut body).await.unwrap();
    (status, String::from_utf8(body).unwrap())
}

fn get(path: &str, host: &str) -> String {
    format!("GET {path} HTTP/1.1\r\nHost: {host}\r\n\r\n")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn heads_that_never_finish_are_cut_at_the_header_timeout() {
    let s = start(Config {
        header_read_timeout: secs(1.0),
        connection_idle_timeout: secs(60.0),
        ..crate::support::config()
    })
    .await;
    let t0 = Instant::now();
    // Connected, and never a byte.
    let mut silent = TcpStream::connect(s.addr).await.unwrap();
    // Slowloris: a header byte every 100 ms, never the blank line.
    let slow = TcpStream::connect(s.addr).await.unwrap();
    let (mut slow_r, mut slow_w) = slow.into_split();
    let trickle = tokio::spawn(async move {
        let head = b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ".iter();
        for b in head.chain(std::iter::repeat(&b'a')) {
            if slow_w.write_all(&[*b]).await.is_err() {
                return;
            }
            tokio::time::sleep(secs(0.1)).await;
        }
    });
    let got = until_closed(&mut silent, secs(10.0)).await;
    assert_eq!(got.as_deref(), Some(&b""[..]), "silent connection closed");
    let waited = t0.elapsed();
    assert!(waited >= secs(0.9) && waited < secs(5.0), "{waited:?}");
    let mut rest = Vec::new();
    let closed = tokio::time::timeout(secs(10.0), slow_r.read_to_end(&mut rest)).await;
    assert!(closed.is_ok(), "the trickling head was cut");
    assert!(t0.elapsed() < secs(5.0), "{:?}", t0.elapsed());
    trickle.await.unwrap();
    // A head that comes at once is served as ever.
    let mut tcp = TcpStream::connect(s.addr).await.unwrap();
    tcp.write_all(get("/healthz", "127.0.0.1").as_bytes())
        .await
        .unwrap();
    assert_eq!(read_answer(&mut tcp).await.0, 200);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_body_that_does_not_arrive_in_time_is_answered_408() {
    let s = start(Config {
        body_read_timeout: secs(1.0),
        ..crate::support::config()
    })
    .await;
    let mut tcp = TcpStream::connect(s.addr).await.unwrap();
    let t0 = Instant::now();
    tcp.write_all(
        b"POST /v1/sessions HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n\
          Content-Length: 1000\r\n\r\n{\"model\": ",
    )
    .await
    .unwrap();
    let (status, body) = tokio::time::timeout(secs(10.0), read_answer(&mut tcp))
        .await
        .expect("answered");
    assert_eq!(status, 408, "{body}");
    let v: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(code(&v), "request_timeout", "{v}");
    assert!(t0.elapsed() >= secs(0.9), "{:?}", t0.elapsed());
    assert!(
        until_closed(&mut tcp, secs(5.0)).await.is_some(),
        "and closed"
    );
    // Nothing was created.
    let (_, list) = s.get_json("/v1/sessions").await;
    assert_eq!(list.as_array().map(Vec::len), Some(0), "{list}");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_keep_alive_connections_are_closed_but_websockets_are_not() {
    let s = start(Config {
        connection_idle_timeout: secs(1.0),
        ping_interval: secs(60.0),
        ..crate::support::config()
    })
    .await;
    let (id, token) = s.create(&linear_model()).await;
    let mut prod = s
        .ws(&format!("/v1/sessions/{id}/stream?token={token}"))
        .await;
    // A connection in use stays open past the idle timeout...
    let mut tcp = TcpStream::connect(s.addr).await.unwrap();
    let t0 = Instant::now();
    let mut last = t0;
    while t0.elapsed() < secs(2.0) {
        tokio::time::sleep(secs(0.4)).await;
        tcp.write_all(get("/healthz", "127.0.0.1").as_bytes())
            .await
            .unwrap();
        assert_eq!(read_answer(&mut tcp).await.0, 200);
        last = Instant::now();
    }
    // ...and is closed once silent for it.
    assert_eq!(
        until_closed(&mut tcp, secs(10.0)).await.as_deref(),
        Some(&b""[..])
    );
    let waited = last.elapsed();
    assert!(waited >= secs(0.9) && waited < secs(5.0), "{waited:?}");
    // The WebSocket has been silent all along (no ping within 60 s): open.
    let data = linear_samples(2);
    send_text(&mut prod, serde_json::to_string(&data[0]).unwrap()).await;
    assert_eq!(next_json(&mut prod).await["t"], data[0].t);
    prod.close(None).await.unwrap();
    s.stop().await;
}

/// Fills every connection slot with silent connections: a fresh one still
/// gets `/healthz` answered (the longest-idle, and only it, is closed to
/// make room; CI once saw the wrong one go, and one go too early). Slots
/// held by WebSockets are never taken: a new connection then waits in the
/// backlog until one closes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_connection_limit_holds_and_idle_connections_make_room() {
    let s = start(Config {
        max_connections: 8,
        header_read_timeout: secs(60.0),
        connection_idle_timeout: secs(60.0),
        ..crate::support::config()
    })
    .await;
    let mut silent = Vec::new();
    for _ in 0..8 {
        silent.push(TcpStream::connect(s.addr).await.unwrap());
    }
    tokio::time::sleep(secs(0.2)).await;
    let t0 = Instant::now();
    let mut tcp = TcpStream::connect(s.addr).await.unwrap();
    tcp.write_all(get("/healthz", "127.0.0.1").as_bytes())
        .await
        .unwrap();
    let answered = tokio::time::timeout(secs(5.0), read_answer(&mut tcp)).await;
    assert_eq!(answered.expect("answered").0, 200, "{:?}", t0.elapsed());
    // The first silent connection made room, and only it: nothing is
    // evicted before a connection beyond the limit is there.
    assert!(until_closed(&mut silent[0], secs(5.0)).await.is_some());
    for (i, c) in silent.iter_mut().enumerate().skip(1) {
        let closed = until_closed(c, secs(0.1)).await;
        assert!(closed.is_none(), "silent connection {i} was closed too");
    }
    drop(silent);
    drop(tcp);

    let (id, _) = s.create(&linear_model()).await;
    let path = format!("/v1/sessions/{id}/subscribe");
    let mut subs = Vec::new();
    for _ in 0..8 {
        subs.push(s.ws(&path).await);
    }
    let mut waiting = TcpStream::connect(s.addr).await.unwrap();
    waiting
        .write_all(get("/healthz", "127.0.0.1").as_bytes())
        .await
        .unwrap();
    let early = tokio::time::timeout(secs(1.0), read_answer(&mut waiting)).await;
    assert!(early.is_err(), "served beyond the limit");
    let mut first = subs.remove(0);
    first.close(None).await.unwrap();
    while first.next().await.is_some() {}
    let answered = tokio::time::timeout(secs(5.0), read_answer(&mut waiting)).await;
    assert_eq!(answered.expect("served once a slot was free").0, 200);
    drop(subs);
    s.stop().await;
}

/// The server binary with a descriptor limit of `nofile` (soft and hard),
/// its log (info) in `log`: the child and its `host:port`.
fn spawn_limited(
    nofile: u64,
    args: &[&str],
    log: &std::path::Path,
) -> (std::process::Child, String) {
    use std::os::unix::process::CommandExt;
    let mut cmd = serve_command();
    cmd.args(args)
        .env("RUST_LOG", "info")
        .env("NO_COLOR", "1")
        .stderr(std::fs::File::create(log).unwrap());
    // SAFETY: setrlimit is async-signal-safe; nothing else runs in the child.
    // (pre_exec runs in the forked child only: the limit never reaches this
    // process, which the other tests share.)
    unsafe {
        cmd.pre_exec(move || {
            let lim = libc::rlimit {
                rlim_cur: nofile,
                rlim_max: nofile,
            };
            if libc::setrlimit(libc::RLIMIT_NOFILE, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let (child, base) = spawn_server(&mut cmd);
    (child, base.trim_start_matches("http://").to_string())
}

fn open_descriptors(pid: u32) -> usize {
    std::fs::read_dir(format!("/proc/{pid}/fd"))
        .unwrap()
        .count()
}

/// With 256 descriptors, 400 silent connections (and timeouts too long to
/// help) used to leave `accept` failing with EMFILE and `/healthz`
/// unanswered for ever; the connection limit keeps descriptors in reserve.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn silent_connections_cannot_exhaust_the_descriptors() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("sved.log");
    let (mut child, addr) = spawn_limited(
        256,
        &[
            "--header-read-timeout",
            "600",
            "--connection-idle-timeout",
            "600",
        ],
        &log,
    );
    let mut silent = Vec::new();
    for _ in 0..400 {
        match tokio::time::timeout(secs(5.0), TcpStream::connect(&addr)).await {
            Ok(Ok(c)) => silent.push(c),
            _ => break,
        }
    }
    assert!(silent.len() >= 300, "{} connected", silent.len());
    tokio::time::sleep(secs(0.5)).await;
    let fds = open_descriptors(child.id());
    let t0 = Instant::now();
    let mut tcp = TcpStream::connect(&addr).await.unwrap();
    tcp.write_all(get("/healthz", "127.0.0.1").as_bytes())
        .await
        .unwrap();
    let answered = tokio::time::timeout(secs(15.0), read_answer(&mut tcp)).await;
    let took = t0.elapsed();
    let _ = child.kill();
    let _ = child.wait();
    let mut text = String::new();
    std::fs::File::open(&log)
        .unwrap()
        .read_to_string(&mut text)
        .unwrap();
    assert_eq!(answered.expect("/healthz answered").0, 200, "{took:?}");
    assert!(fds < 256, "{fds} descriptors open");
    assert!(!text.contains("Too many open files"), "{text}");
    assert!(text.contains("max_connections=176"), "{text}");
}

/// `listening` is logged (and the address line printed) once the store is
/// open, not before.
#[test]
fn listening_is_said_once_the_store_is_open() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("sved.log");
    let data = dir.path().join("data");
    let data = data.to_str().unwrap();
    let (child, addr) = spawn_limited(4096, &["--data-dir", data], &log);
    let http = std::net::TcpStream::connect(&addr);
    // SAFETY: a plain system call on our own child.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{:?}", out.status);
    assert!(http.is_ok());
    let text = std::fs::read_to_string(&log).unwrap();
    let restored = text.find("sessions restored").expect(&text);
    let listening = text.find("listening").expect(&text);
    assert!(restored < listening, "{text}");
}

/// Frames sent before the shutdown are all answered, then the socket closes
/// with 1001 (the close handshake completed: no reset loses either); with
/// `--data-dir`, the store then holds exactly the samples answered.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_answers_every_frame_sent_then_closes_cleanly() {
    for durable in [false, true] {
        for _trial in 0..3 {
            let dir = tempfile::tempdir().unwrap();
            let config = Config {
                data_dir: durable.then(|| dir.path().to_path_buf()),
                ..crate::support::config()
            };
            let s = start(config.clone()).await;
            let (id, token) = s.create(&linear_model()).await;
            let mut prod = s
                .ws(&format!("/v1/sessions/{id}/stream?token={token}"))
                .await;
            let data = linear_samples(120);
            let frames: Vec<_> = data.chunks(10).collect();
            for f in &frames {
                send_text(&mut prod, serde_json::to_string(f).unwrap()).await;
            }
            let stop = tokio::spawn(s.stop());
            let mut answered = 0;
            let close = loop {
                match tokio::time::timeout(secs(20.0), prod.next())
                    .await
                    .expect("frames")
                {
                    Some(Ok(Message::Text(t))) => {
                        let v: Value = serde_json::from_str(t.as_str()).unwrap();
                        let a = v.as_array().expect("estimates");
                        assert_eq!(a.len(), 10, "{v}");
                        assert_eq!(a[0]["t"], frames[answered][0].t);
                        answered += 1;
                    }
                    Some(Ok(Message::Close(f))) => break f,
                    Some(Ok(_)) => {}
                    other => panic!("durable {durable}: no close frame: {other:?}"),
                }
            };
            assert_eq!(close.map(|f| f.code), Some(CloseCode::Away));
            assert_eq!(answered, frames.len(), "durable {durable}");
            while prod.next().await.is_some() {}
            stop.await.unwrap();
            if durable {
                let s = start(config).await;
                let (_, view) = s.get_json(&format!("/v1/sessions/{id}")).await;
                assert_eq!(view["samples"], data.len(), "{view}");
                s.stop().await;
            }
        }
    }
}

/// A request hyper cannot parse is answered by hyper itself; the answer
/// still carries the API's error body (400 `invalid_request`, 431
/// `headers_too_large`), and a well-formed request on a fresh connection is
/// answered as before.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unparsable_requests_get_the_stable_error_body() {
    let s = start(crate::support::config()).await;
    let host = s.addr.to_string();
    let many_headers: String = (0..200).map(|k| format!("X-H{k}: {k}\r\n")).collect();
    let cases = [
        (
            "GET /healthz HTTP/1.1\r\nHost: h\r\nBad Header\r\n\r\n".to_string(),
            400,
            "invalid_request",
        ),
        (
            "GET /he\x01lthz HTTP/1.1\r\n\r\n".to_string(),
            400,
            "invalid_request",
        ),
        (
            format!("GET /healthz HTTP/1.1\r\nHost: {host}\r\n{many_headers}\r\n"),
            431,
            "headers_too_large",
        ),
    ];
    for (request, status, expected) in cases {
        let mut tcp = TcpStream::connect(s.addr).await.unwrap();
        tcp.write_all(request.as_bytes()).await.unwrap();
        let (got, body) = tokio::time::timeout(secs(10.0), read_answer(&mut tcp))
            .await
            .expect("an answer");
        assert_eq!(got, status, "{request:?}: {body}");
        let v: Value = serde_json::from_str(&body).unwrap_or_else(|e| panic!("{body:?}: {e}"));
        assert_eq!(code(&v), expected, "{v}");
        assert!(
            v["error"]["message"]
                .as_str()
                .is_some_and(|m| !m.is_empty())
        );
        assert!(
            until_closed(&mut tcp, secs(10.0)).await.is_some(),
            "closed after"
        );
    }
    let mut tcp = TcpStream::connect(s.addr).await.unwrap();
    tcp.write_all(get("/healthz", &host).as_bytes())
        .await
        .unwrap();
    assert_eq!(read_answer(&mut tcp).await.0, 200);
    s.stop().await;
}

/// A client that asks for a large answer and never reads it (the write
/// timeout): once the answer has moved no byte for the idle timeout, the
/// server closes the connection and drops the rest of the answer, rather
/// than holding it for ever. The client, reading at last, gets a truncated
/// answer and the end of the stream.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_answer_never_read_is_dropped_at_the_idle_timeout() {
    let config = Config {
        connection_idle_timeout: secs(2.0),
        ..crate::support::config()
    };
    let s = start(config).await;
    let (id, token) = s.create(&crate::support::hts_model()).await;
    // About 9 MB of estimates: more than the kernel buffers hold.
    let samples = crate::support::samples(8_000, 7);
    let whole = serde_json::to_string(&crate::support::replay(
        &crate::support::hts_model(),
        &samples,
    ))
    .unwrap()
    .len();
    let body = serde_json::to_string(&samples).unwrap();
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    let mut tcp = socket.connect(s.addr).await.unwrap();
    let head = format!(
        "POST /v1/sessions/{id}/samples HTTP/1.1\r\nHost: {}\r\nAuthorization: Bearer {token}\r\n\
         Content-Type: application/json\r\nContent-Length: {}\r\n\r\n",
        s.addr,
        body.len()
    );
    tcp.write_all(head.as_bytes()).await.unwrap();
    tcp.write_all(body.as_bytes()).await.unwrap();
    tokio::time::sleep(secs(8.0)).await;
    let got = until_closed(&mut tcp, secs(30.0))
        .await
        .expect("the server closed the connection");
    let text = String::from_utf8_lossy(&got);
    assert!(
        text.starts_with("HTTP/1.1 200"),
        "{}",
        &text[..text.len().min(200)]
    );
    println!(
        "{} of the answer's {whole} bytes reached a client that read too late",
        got.len()
    );
    assert!(
        got.len() < whole,
        "the whole answer ({} bytes) was kept for a client that did not read",
        got.len()
    );
    // The server is unharmed.
    let (st, _) = s.get_json("/healthz").await;
    assert_eq!(st, 200);
    s.stop().await;
}
