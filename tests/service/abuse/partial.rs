//! Frames that never finish: trickled a byte at a time (closed at the frame
//! timeout), unfinished frames sharing one memory budget (the rest told to
//! retry, 1013), two hundred trickling sockets on the real binary.

use std::time::{Duration, Instant};

use serde_json::Value;

use super::frames::round_trip;
use crate::support::{Config, ServerProcess, get_json, linear_model, raw_ws, read_close, start};

/// The header (and masking key) of a client's text frame of `len` bytes.
fn frame_header(len: u64) -> Vec<u8> {
    let mut h = vec![0x81, 0x80 | 127];
    h.extend_from_slice(&len.to_be_bytes());
    h.extend_from_slice(&[0, 0, 0, 0]);
    h
}

/// A raw socket that has begun a frame and sends one more byte of it every
/// `period` (space: with a zero mask, a text frame of blanks), until the
/// server closes it: the close code and when it came.
async fn trickle(
    mut tcp: tokio::net::TcpStream,
    len: u64,
    period: Duration,
) -> (Option<u16>, Duration) {
    use sved::wire::websocket::{Message as Frame, Reader, Role};
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let started = Instant::now();
    tcp.write_all(&frame_header(len)).await.unwrap();
    let (mut rx, mut tx) = tcp.into_split();
    let writer = tokio::spawn(async move {
        for _ in 1..len {
            tokio::time::sleep(period).await;
            if tx.write_all(b" ").await.is_err() {
                break;
            }
        }
        tx
    });
    let mut r = Reader::new(Role::Client { key: [0; 4] }, 1 << 20, &[]);
    let code = loop {
        match r.next_message() {
            Ok(Some(Frame::Close(code))) => break code,
            Ok(Some(_)) => continue,
            Ok(None) => {}
            Err(e) => panic!("{e}"),
        }
        match rx.read(r.spare()).await {
            Ok(0) | Err(_) => break None,
            Ok(n) => r.filled(n),
        }
    };
    writer.abort();
    (code, started.elapsed())
}

/// A frame begun and then trickled a byte at a time, each byte well within
/// the keep-alive (which counts any byte as life), is closed with 1008 at
/// the frame timeout, on a producer and on a subscriber; another producer
/// is served meanwhile. Without the timeout it stayed open for ever,
/// holding the room reserved for the whole frame.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frame_trickled_a_byte_at_a_time_is_closed_at_the_frame_timeout() {
    let timeout = Duration::from_secs(3);
    let config = Config {
        ping_interval: Duration::from_millis(500),
        frame_timeout: timeout,
        ..crate::support::config()
    };
    let s = start(config).await;
    let (id, token) = s.create(&linear_model()).await;
    let addr = s.addr.to_string();
    let stream = format!("/v1/sessions/{id}/stream?token={token}");
    let period = Duration::from_millis(100);
    let producer = trickle(raw_ws(&addr, &stream).await, 1 << 20, period);
    let sub = raw_ws(&addr, &format!("/v1/sessions/{id}/subscribe")).await;
    let subscriber = trickle(sub, 32 << 10, period);
    let served = async {
        let mut prod = s.ws(&stream).await;
        for j in 1..=20 {
            round_trip(&mut prod, j as f64 * 0.01).await;
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    };
    // Without the frame timeout both stay open for ever: a failure, not a hang.
    let ((p_code, p_after), (s_code, s_after), ()) =
        tokio::time::timeout(Duration::from_secs(120), async {
            tokio::join!(producer, subscriber, served)
        })
        .await
        .expect("the trickling sockets are closed within 120 s");
    println!("trickling producer closed after {p_after:?}, subscriber after {s_after:?}");
    for (code, after) in [(p_code, p_after), (s_code, s_after)] {
        assert_eq!(code, Some(1008));
        // Past three ping periods (the keep-alive alone would have kept it),
        // at the timeout (a generous margin after it for a busy machine).
        assert!(after >= timeout && after < timeout * 10, "{after:?}");
    }
    s.stop().await;
}

/// Unfinished frames share one budget (`--max-partial-frame-bytes`): with
/// room for five 1 MB frames (5.5 MiB), of eight sockets that have begun
/// one, five are held and three are closed with 1013 (try again later);
/// once a frame is complete (and the socket reads on) its room is free for
/// another. Without the budget all eight are held.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unfinished_frames_share_one_budget_and_the_rest_are_told_to_retry() {
    use tokio::io::AsyncWriteExt;
    let config = Config {
        max_partial_frame_bytes: (11 << 20) / 2,
        frame_timeout: Duration::from_secs(300),
        ..crate::support::config()
    };
    let s = start(config).await;
    let (id, token) = s.create(&linear_model()).await;
    let addr = s.addr.to_string();
    let stream = format!("/v1/sessions/{id}/stream?token={token}");
    // A text frame of an empty array padded with blanks, just under 1 MiB.
    let len = 1_000_000u64;
    let mut sockets = Vec::new();
    for _ in 0..8 {
        let mut tcp = raw_ws(&addr, &stream).await;
        tcp.write_all(&frame_header(len)).await.unwrap();
        tcp.write_all(b"[").await.unwrap();
        sockets.push(tcp);
    }
    // Three are refused (whichever came last to the budget): their tasks end.
    wait_for_tasks(&s, 5).await;
    let mut held = Vec::new();
    let mut refused = 0;
    for mut tcp in sockets {
        // A refused socket's close frame was written before its task ended;
        // a held one sends nothing.
        match tokio::time::timeout(Duration::from_secs(2), read_close(&mut tcp)).await {
            Ok(code) => {
                assert_eq!(code, Some(1013));
                refused += 1;
            }
            Err(_) => held.push(tcp),
        }
    }
    assert_eq!((held.len(), refused), (5, 3));
    // One completes its frame and is answered; its next message (read
    // after the big one is given back) too.
    let mut first = held.remove(0);
    let mut rest = vec![b' '; len as usize - 2];
    rest.push(b']');
    first.write_all(&rest).await.unwrap();
    assert_eq!(read_text(&mut first).await, "[]");
    first.write_all(&text_frame(b"[]")).await.unwrap();
    assert_eq!(read_text(&mut first).await, "[]");
    // Its room is free again: a new socket's whole frame fits.
    let mut again = raw_ws(&addr, &stream).await;
    again.write_all(&frame_header(len)).await.unwrap();
    again.write_all(b"[").await.unwrap();
    again.write_all(&rest).await.unwrap();
    assert_eq!(read_text(&mut again).await, "[]");
    drop(held);
    s.stop().await;
}

/// A client's text frame holding `payload` (zero mask).
fn text_frame(payload: &[u8]) -> Vec<u8> {
    let mut f = frame_header(payload.len() as u64);
    f.extend_from_slice(payload);
    f
}

/// Waits (up to 60 s) until the server runs `n` tasks (sockets).
async fn wait_for_tasks(s: &crate::support::Server, n: u64) {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let (_, h) = s.get_json("/healthz").await;
        if h["tasks"] == n {
            return;
        }
        assert!(Instant::now() < deadline, "not {n} tasks: {h}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The next text message the server sends on `tcp`.
async fn read_text(tcp: &mut tokio::net::TcpStream) -> String {
    use sved::wire::websocket::{Message as Frame, Reader, Role};
    use tokio::io::AsyncReadExt;
    let mut r = Reader::new(Role::Client { key: [0; 4] }, 1 << 20, &[]);
    tokio::time::timeout(Duration::from_secs(30), async {
        loop {
            match r.next_message().unwrap() {
                Some(Frame::Text(t)) => return String::from_utf8(t.to_vec()).unwrap(),
                Some(other) => panic!("{other:?}"),
                None => {}
            }
            let n = tcp.read(r.spare()).await.unwrap();
            assert!(n > 0, "closed");
            r.filled(n);
        }
    })
    .await
    .expect("an answer within 30 s")
}

/// Memory held by 200 sockets that have each begun a 2 MiB frame and
/// trickle it (the real binary, its VmRSS): without the limits every one
/// holds the room of its whole frame; with the defaults all of them
/// together hold at most `--max-partial-frame-bytes` (128 MiB), the others
/// are closed with 1013, and the frame timeout (10 s) closes the rest.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_hundred_trickling_sockets_hold_at_most_the_budget() {
    use tokio::io::AsyncWriteExt;
    const N: usize = 200;
    let unlimited: &[&str] = &["--max-partial-frame-bytes", "0", "--frame-timeout", "0"];
    let mut held = Vec::new();
    for (args, label) in [(unlimited, "no limits"), (&[][..], "defaults")] {
        let server = ServerProcess::start(args);
        let (http, url) = (&server.http, |p: &str| server.url(p));
        let r = http
            .post(url("/v1/sessions"))
            .json(&serde_json::json!({"model": linear_model()}))
            .send()
            .await
            .unwrap();
        let v: Value = r.json().await.unwrap();
        let path = format!(
            "/v1/sessions/{}/stream?token={}",
            v["id"].as_str().unwrap(),
            v["token"].as_str().unwrap()
        );
        tokio::time::sleep(Duration::from_millis(300)).await;
        let rss0 = server.rss_kib();
        let mut sockets = Vec::with_capacity(N);
        for _ in 0..N {
            let mut tcp = raw_ws(&server.addr, &path).await;
            tcp.write_all(&frame_header((2 << 20) - 64)).await.unwrap();
            sockets.push(tcp);
        }
        // Trickled: a byte per socket every 500 ms for 4 s.
        let begun = Instant::now();
        while begun.elapsed() < Duration::from_secs(4) {
            for tcp in &mut sockets {
                let _ = tcp.write_all(b" ").await;
            }
            tokio::time::sleep(Duration::from_millis(500)).await;
        }
        let rss1 = server.rss_kib();
        let (_, h) = get_json(http, &url("/healthz")).await;
        let open = h["tasks"].as_u64().unwrap();
        println!(
            "{label}: {N} sockets trickling 2 MiB frames: VmRSS {rss0} KiB before, {rss1} KiB \
             after 4 s (+{} MiB), {open} sockets open",
            rss1.saturating_sub(rss0) / 1024
        );
        held.push((rss1.saturating_sub(rss0), open));
        if label == "defaults" {
            // The frame timeout closes the rest; their memory is given back.
            let deadline = Instant::now() + Duration::from_secs(30);
            loop {
                let (_, h) = get_json(http, &url("/healthz")).await;
                if h["tasks"] == 0 {
                    break;
                }
                assert!(Instant::now() < deadline, "sockets still open: {h}");
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
            tokio::time::sleep(Duration::from_millis(500)).await;
            println!(
                "defaults: every socket closed after {:?}: VmRSS {} KiB",
                begun.elapsed(),
                server.rss_kib()
            );
        }
    }
    let (unlimited, open_unlimited) = held[0];
    let (limited, open_limited) = held[1];
    assert_eq!(
        open_unlimited, N as u64,
        "without limits every socket is held"
    );
    assert!(
        open_limited < 70,
        "{open_limited} sockets held with the budget"
    );
    assert!(limited < 200 << 10, "{limited} KiB held with the defaults");
    assert!(unlimited > 2 * limited, "{unlimited} KiB vs {limited} KiB");
}
