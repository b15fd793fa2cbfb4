//! WebSocket frames that abuse a socket: oversized, binary and non-UTF-8
//! frames, a flood of frames (another session is not hurt), clients that
//! never read (dropped, holding nothing).

use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use serde_json::Value;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::frame::Frame;
use tokio_tungstenite::tungstenite::protocol::frame::coding::{CloseCode, Data, OpCode};

use crate::support::{
    Config, Ws, close_code, code, hts_model, linear_model, linear_samples, next_json, send_text,
    start,
};

/// One round trip on a producer; its time.
pub(super) async fn round_trip(prod: &mut Ws, t: f64) -> Duration {
    let start = Instant::now();
    send_text(prod, format!(r#"{{"t": {t}, "y": [0.01]}}"#)).await;
    let v = next_json(prod).await;
    assert_eq!(v["t"], t, "{v}");
    start.elapsed()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_frames_get_clear_answers() {
    let config = Config {
        max_frame_bytes: 1000,
        ..crate::support::config()
    };
    let s = start(config).await;
    let (id, token) = s.create(&linear_model()).await;
    let path = format!("/v1/sessions/{id}/stream?token={token}");
    let mut prod = s.ws(&path).await;
    // Binary: an error frame, and the socket stays usable.
    for _ in 0..3 {
        prod.send(Message::Binary(vec![0xff; 10].into()))
            .await
            .unwrap();
        assert_eq!(code(&next_json(&mut prod).await), "unsupported_frame");
    }
    round_trip(&mut prod, 0.01).await;
    // Over the limit: an error frame; the socket stays.
    send_text(&mut prod, format!("[{}]", " ".repeat(1500))).await;
    assert_eq!(code(&next_json(&mut prod).await), "payload_too_large");
    round_trip(&mut prod, 0.02).await;
    // Far over it: closed with 1009.
    send_text(&mut prod, " ".repeat(200_000)).await;
    assert_eq!(close_code(&mut prod).await, Some(CloseCode::Size));

    // A text frame that is not UTF-8 (a raw frame: tungstenite's Text type
    // cannot hold one): closed with 1007, invalid frame payload data.
    let mut prod = s.ws(&path).await;
    let raw = Frame::message(vec![b'{', 0xff, 0xfe, b'}'], OpCode::Data(Data::Text), true);
    prod.send(Message::Frame(raw)).await.unwrap();
    assert_eq!(close_code(&mut prod).await, Some(CloseCode::Invalid));
    // The session is untouched and takes new producers.
    let mut prod = s.ws(&path).await;
    round_trip(&mut prod, 0.03).await;
    let (_, v) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(v["samples"], 3);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_of_frames_does_not_hurt_another_session() {
    let s = start(crate::support::config()).await;
    let (flood_id, flood_token) = s.create(&linear_model()).await;
    let (other_id, other_token) = s.create(&linear_model()).await;
    let mut other = s
        .ws(&format!(
            "/v1/sessions/{other_id}/stream?token={other_token}"
        ))
        .await;
    let base = round_trip(&mut other, 0.01).await;

    let flood = s
        .ws(&format!(
            "/v1/sessions/{flood_id}/stream?token={flood_token}"
        ))
        .await;
    let (mut tx, mut rx) = flood.split();
    const N: usize = 5_000;
    // Sent as fast as possible, answers not read for a while.
    let sender = tokio::spawn(async move {
        for s in linear_samples(N) {
            let text = serde_json::to_string(&s).unwrap();
            tx.send(Message::Text(text.into())).await.unwrap();
        }
        tx
    });
    let mut worst = Duration::ZERO;
    for j in 0..50 {
        worst = worst.max(round_trip(&mut other, 0.02 + j as f64 * 0.01).await);
    }
    let (st, h) = s.get_json("/healthz").await;
    assert_eq!((st, h["status"].as_str()), (200, Some("ok")));
    // Now read every answer, in order.
    let mut got = 0;
    while got < N {
        let msg = tokio::time::timeout(Duration::from_secs(60), rx.next())
            .await
            .expect("answers keep coming")
            .expect("open")
            .expect("frame");
        if let Message::Text(t) = msg {
            let v: Value = serde_json::from_str(t.as_str()).unwrap();
            got += 1;
            assert_eq!(v["t"], got as f64 * 0.01, "in order");
        }
    }
    let _tx = tokio::time::timeout(Duration::from_secs(60), sender)
        .await
        .expect("the flood is sent")
        .unwrap();
    println!(
        "flood of {N} frames: another session's round trip {:.2} ms before, worst {:.2} ms during",
        base.as_secs_f64() * 1e3,
        worst.as_secs_f64() * 1e3
    );
    assert!(worst < Duration::from_secs(10), "another session is served");
    let (_, v) = s.get_json(&format!("/v1/sessions/{flood_id}")).await;
    assert_eq!(v["samples"], N);
    s.stop().await;
}

/// A raw WebSocket whose receive buffer is tiny, that never reads.
async fn never_reads(
    s: &crate::support::Server,
    path: &str,
) -> tokio_tungstenite::WebSocketStream<tokio::net::TcpStream> {
    s.ws_small_buffer(path).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn clients_that_never_read_are_dropped_and_hold_nothing() {
    let config = Config {
        ping_interval: Duration::from_millis(300),
        subscriber_buffer: 64,
        ..crate::support::config()
    };
    let s = start(config).await;
    let (id, token) = s.create(&hts_model()).await;
    // A subscriber that never reads and a producer that never reads its answers.
    let _sub = never_reads(&s, &format!("/v1/sessions/{id}/subscribe")).await;
    let mut deaf = never_reads(&s, &format!("/v1/sessions/{id}/stream?token={token}")).await;
    let data = crate::support::samples(20_000, 3);
    let push = async {
        for c in data.chunks(50) {
            let text = serde_json::to_string(c).unwrap();
            if deaf.send(Message::Text(text.into())).await.is_err() {
                break;
            }
        }
    };
    // Its sends block once the buffers fill, or fail once it is dropped.
    let _ = tokio::time::timeout(Duration::from_secs(20), push).await;
    // Meanwhile the server is healthy and another producer is served.
    let (other, other_token) = s.create(&linear_model()).await;
    let mut prod = s
        .ws(&format!("/v1/sessions/{other}/stream?token={other_token}"))
        .await;
    round_trip(&mut prod, 0.01).await;
    // Both deaf sockets are dropped within a few write limits (3 pings each).
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let (_, v) = s.get_json(&format!("/v1/sessions/{id}")).await;
        if v["producers"] == 0 && v["subscribers"] == 0 {
            break;
        }
        assert!(Instant::now() < deadline, "deaf sockets still held: {v}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    // Deleting the session then frees it at once.
    let r = s
        .http
        .delete(s.url(&format!("/v1/sessions/{id}")))
        .bearer_auth(&token)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    // (`prod`, idle and unread, has meanwhile been closed by the keep-alive.)
    let mut prod = s
        .ws(&format!("/v1/sessions/{other}/stream?token={other_token}"))
        .await;
    round_trip(&mut prod, 0.02).await;
    let (_, h) = s.get_json("/healthz").await;
    assert_eq!(h["sessions"], 1);
    s.stop().await;
}
