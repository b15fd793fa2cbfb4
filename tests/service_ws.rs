//! Both WebSocket roles at once, error frames, slow subscribers, keep-alive,
//! shutdown.

mod common;

use std::time::Duration;

use common::{code, hts_model, next_json, replay, samples, send_text, start};
use futures_util::{SinkExt, StreamExt};
use serde_json::Value;
use sved::service::Config;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn producer_and_subscribers_match_replay() {
    let s = start(common::config()).await;
    let model = hts_model();
    let data = samples(400, 11);
    let expected = replay(&model, &data);
    let (id, token) = s.create(&model).await;

    let mut sub1 = s.ws(&format!("/v1/sessions/{id}/subscribe")).await;
    let mut sub2 = s.ws(&format!("/v1/sessions/{id}/subscribe")).await;
    let mut prod = s
        .ws(&format!("/v1/sessions/{id}/stream?token={token}"))
        .await;

    let mut answers: Vec<Value> = Vec::new();
    // Single samples: answered with single estimates.
    for x in &data[..50] {
        send_text(&mut prod, serde_json::to_string(x).unwrap()).await;
        let v = next_json(&mut prod).await;
        assert!(v.is_object(), "{v}");
        answers.push(v);
    }
    // A bad frame of each kind: error frame, nothing changes, socket stays open.
    send_text(&mut prod, "{not json".into()).await;
    assert_eq!(code(&next_json(&mut prod).await), "invalid_json");
    send_text(&mut prod, r#"{"t": 9, "q": 1}"#.into()).await;
    assert_eq!(code(&next_json(&mut prod).await), "invalid_sample");
    send_text(&mut prod, "[1, 2]".into()).await;
    assert_eq!(code(&next_json(&mut prod).await), "invalid_sample");
    send_text(&mut prod, "42".into()).await;
    assert_eq!(code(&next_json(&mut prod).await), "invalid_request");
    let stale = serde_json::to_string(&data[..3]).unwrap();
    send_text(&mut prod, stale).await;
    let e = next_json(&mut prod).await;
    assert_eq!(code(&e), "stale_sample");
    assert!(
        e["error"]["message"]
            .as_str()
            .unwrap()
            .starts_with("sample 0:")
    );
    prod.send(Message::Binary(vec![1, 2, 3].into()))
        .await
        .unwrap();
    assert_eq!(code(&next_json(&mut prod).await), "unsupported_frame");
    // Arrays: answered with arrays of the same length, in order; pipelined.
    let chunks: Vec<_> = data[50..].chunks(70).collect();
    for c in &chunks {
        send_text(&mut prod, serde_json::to_string(c).unwrap()).await;
    }
    for c in &chunks {
        let v = next_json(&mut prod).await;
        let arr = v.as_array().expect("array answer");
        assert_eq!(arr.len(), c.len());
        answers.extend(arr.iter().cloned());
    }
    // An empty array: an empty answer.
    send_text(&mut prod, "[]".into()).await;
    assert_eq!(next_json(&mut prod).await, Value::Array(vec![]));

    assert_eq!(answers, expected, "WebSocket estimates equal replay");
    for sub in [&mut sub1, &mut sub2] {
        let mut got = Vec::new();
        while got.len() < expected.len() {
            got.push(next_json(sub).await);
        }
        assert_eq!(got, expected, "subscriber got every estimate, in order");
    }
    // The HTTP path agrees with the same session state.
    let (_, v) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(v["samples"], 400);
    assert_eq!(v["producers"], 1);
    assert_eq!(v["subscribers"], 2);
    prod.close(None).await.unwrap();
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websocket_upgrade_errors() {
    let config = Config {
        max_subscribers: 1,
        max_frame_bytes: 1000,
        ..common::config()
    };
    let s = start(config).await;
    let (id, token) = s.create(&hts_model()).await;
    let connect = |path: String| async move {
        tokio_tungstenite::connect_async(path)
            .await
            .map(|_| ())
            .map_err(|e| match e {
                tokio_tungstenite::tungstenite::Error::Http(r) => {
                    let body: Value = serde_json::from_slice(r.body().as_deref().unwrap_or(b"{}"))
                        .unwrap_or(Value::Null);
                    (r.status().as_u16(), code(&body).to_string())
                }
                other => panic!("unexpected {other}"),
            })
    };
    let stream = format!("/v1/sessions/{id}/stream");
    assert_eq!(
        connect(s.ws_url(&stream)).await,
        Err((401, "unauthorized".into()))
    );
    assert_eq!(
        connect(s.ws_url(&format!("{stream}?token=abc"))).await,
        Err((403, "forbidden".into()))
    );
    assert_eq!(
        connect(s.ws_url("/v1/sessions/ffffffffffffffff/subscribe")).await,
        Err((404, "not_found".into()))
    );
    let _first = s.ws(&format!("/v1/sessions/{id}/subscribe")).await;
    assert_eq!(
        connect(s.ws_url(&format!("/v1/sessions/{id}/subscribe"))).await,
        Err((503, "too_many_subscribers".into()))
    );
    // A frame over --max-frame-bytes: an error frame, the socket stays.
    let mut prod = s.ws(&format!("{stream}?token={token}")).await;
    send_text(&mut prod, format!("[{}]", " ".repeat(1200))).await;
    assert_eq!(code(&next_json(&mut prod).await), "payload_too_large");
    send_text(&mut prod, r#"{"t": 0.01}"#.into()).await;
    assert_eq!(next_json(&mut prod).await["t"], 0.01);
    // Beyond the hard limit (twice the limit, at least 64 KiB): closed with 1009.
    send_text(&mut prod, format!("[{}]", " ".repeat(70_000))).await;
    let closed = tokio::time::timeout(Duration::from_secs(20), async {
        loop {
            match prod.next().await {
                Some(Ok(Message::Close(f))) => return f.map(|f| f.code),
                Some(Ok(_)) => continue,
                _ => return None,
            }
        }
    })
    .await
    .expect("closed");
    assert_eq!(closed, Some(CloseCode::Size));
    // Producers on a simulation: read_only_session.
    let r = s
        .http
        .post(s.url("/v1/simulations"))
        .json(&serde_json::json!({"mass": 80, "duration": 0.1, "speed": 0}))
        .send()
        .await
        .unwrap();
    let sim: Value = r.json().await.unwrap();
    let path = format!(
        "/v1/sessions/{}/stream?token={}",
        sim["id"].as_str().unwrap(),
        sim["token"].as_str().unwrap()
    );
    assert_eq!(
        connect(s.ws_url(&path)).await,
        Err((409, "read_only_session".into()))
    );
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_subscriber_does_not_stall_anyone() {
    let config = Config {
        subscriber_buffer: 512,
        ..common::config()
    };
    let s = start(config).await;
    let model = hts_model();
    let (id, token) = s.create(&model).await;
    let sub_path = format!("/v1/sessions/{id}/subscribe");
    // Never reads, with a tiny receive buffer: its server-side queue overflows.
    let mut slow = s.ws_small_buffer(&sub_path).await;
    let mut fast = s.ws(&sub_path).await;
    let mut prod = s
        .ws(&format!("/v1/sessions/{id}/stream?token={token}"))
        .await;
    let data = samples(12_000, 5);
    let run = async {
        for c in data.chunks(100) {
            send_text(&mut prod, serde_json::to_string(c).unwrap()).await;
            let v = next_json(&mut prod).await;
            assert_eq!(v.as_array().map(Vec::len), Some(c.len()));
            for x in c {
                let e = next_json(&mut fast).await;
                assert_eq!(e["t"], x.t, "fast subscriber in order, nothing missed");
            }
        }
    };
    tokio::time::timeout(Duration::from_secs(120), run)
        .await
        .expect("the producer and the fast subscriber are not stalled");

    // The slow one, reading at last, is told it lagged.
    let mut lagged = 0u64;
    let mut seen = 0u64;
    while seen < 12_000 {
        let v = next_json(&mut slow).await;
        if let Some(n) = v.get("lagged") {
            lagged += n.as_u64().unwrap();
        }
        seen += 1;
        if lagged > 0 && v.get("t").map(|t| t == data[11_999].t).unwrap_or(false) {
            break;
        }
    }
    assert!(lagged > 0, "the slow subscriber was told it lagged");
    let text = s
        .http
        .get(s.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(!text.contains("sved_lagged_messages_total 0\n"));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keepalive_pings_and_delete_closes() {
    let config = Config {
        ping_interval: Duration::from_millis(200),
        ..common::config()
    };
    let s = start(config).await;
    let (id, token) = s.create(&hts_model()).await;
    let mut sub = s.ws(&format!("/v1/sessions/{id}/subscribe")).await;
    let ping = tokio::time::timeout(Duration::from_secs(20), async {
        loop {
            match sub.next().await {
                Some(Ok(Message::Ping(_))) => return,
                Some(Ok(_)) => continue,
                other => panic!("socket ended: {other:?}"),
            }
        }
    })
    .await;
    assert!(ping.is_ok(), "the server pings");
    let r = s
        .http
        .delete(s.url(&format!("/v1/sessions/{id}")))
        .bearer_auth(&token)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    let close = tokio::time::timeout(Duration::from_secs(20), async {
        loop {
            match sub.next().await {
                Some(Ok(Message::Close(f))) => return f,
                Some(Ok(_)) => continue,
                other => panic!("socket ended without a close frame: {other:?}"),
            }
        }
    })
    .await
    .expect("a close frame");
    assert_eq!(close.map(|f| f.code), Some(CloseCode::Normal));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_closes_sockets_with_close_frame() {
    let s = start(common::config()).await;
    let (id, token) = s.create(&hts_model()).await;
    let mut sub = s.ws(&format!("/v1/sessions/{id}/subscribe")).await;
    let mut prod = s
        .ws(&format!("/v1/sessions/{id}/stream?token={token}"))
        .await;
    send_text(&mut prod, r#"{"t": 0.01}"#.into()).await;
    assert_eq!(next_json(&mut prod).await["t"], 0.01);
    assert_eq!(next_json(&mut sub).await["t"], 0.01);
    let stop = tokio::spawn(s.stop());
    for ws in [&mut sub, &mut prod] {
        let f = tokio::time::timeout(Duration::from_secs(20), async {
            loop {
                match ws.next().await {
                    Some(Ok(Message::Close(f))) => return f,
                    Some(Ok(_)) => continue,
                    other => panic!("no close frame: {other:?}"),
                }
            }
        })
        .await
        .expect("close frame");
        assert_eq!(f.map(|f| f.code), Some(CloseCode::Away));
    }
    drop(sub);
    drop(prod);
    stop.await.unwrap();
}
