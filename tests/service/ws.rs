//! Both WebSocket roles at once, error frames, slow subscribers, keep-alive,
//! shutdown, and the server end's RFC 6455 behaviour (pings, fragments,
//! masking, the close handshake, refused upgrades).

use std::time::Duration;

use crate::support::Config;
use crate::support::{
    close_code, code, hts_model, next_json, read_close, replay, samples, send_text, start,
};
use futures_util::{SinkExt, StreamExt};
use serde_json::Value;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn producer_and_subscribers_match_replay() {
    let s = start(crate::support::config()).await;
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
        ..crate::support::config()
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
    assert_eq!(close_code(&mut prod).await, Some(CloseCode::Size));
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
        ..crate::support::config()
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
        ..crate::support::config()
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
    assert_eq!(close_code(&mut sub).await, Some(CloseCode::Normal));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_closes_sockets_with_close_frame() {
    let s = start(crate::support::config()).await;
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
        assert_eq!(close_code(ws).await, Some(CloseCode::Away));
    }
    drop(sub);
    drop(prod);
    stop.await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_server_end_follows_rfc_6455() {
    use sved::wire::websocket::{self, Role, TEXT};
    use tokio::io::AsyncWriteExt;
    let s = start(crate::support::config()).await;
    let (id, token) = s.create(&hts_model()).await;
    let path = format!("/v1/sessions/{id}/stream?token={token}");

    // A client's ping is answered with a pong carrying its payload.
    let mut prod = s.ws(&path).await;
    prod.send(Message::Ping(b"are you there".to_vec().into()))
        .await
        .unwrap();
    let pong = loop {
        match prod.next().await {
            Some(Ok(Message::Pong(p))) => break p,
            Some(Ok(Message::Ping(_))) => continue,
            other => panic!("expected a pong: {other:?}"),
        }
    };
    assert_eq!(&pong[..], b"are you there");

    // A Sample split over three fragments is answered like a whole one.
    let sample = r#"{"t": 0.01, "y": [0.3, 0.0], "u": [1.5]}"#.as_bytes();
    let (a, rest) = sample.split_at(10);
    let (b, c) = rest.split_at(12);
    let key = [7, 1, 8, 2];
    let mut frames = Vec::new();
    websocket::encode(TEXT, a, Role::Client { key }, &mut frames);
    // FIN cleared on all but the last fragment.
    frames[0] &= 0x7F;
    let mid = frames.len();
    websocket::encode(
        websocket::CONTINUATION,
        b,
        Role::Client { key },
        &mut frames,
    );
    frames[mid] &= 0x7F;
    websocket::encode(
        websocket::CONTINUATION,
        c,
        Role::Client { key },
        &mut frames,
    );
    let mut tcp = crate::support::raw_ws(&s.addr.to_string(), &path).await;
    tcp.write_all(&frames).await.unwrap();
    // The answer arrives as one text frame; the second socket then goes on
    // as the first did (same session, t = 0.01 again is a stale sample).
    let mut r = websocket::Reader::new(Role::Client { key }, 1 << 20, &[]);
    let answer = loop {
        if let Some(websocket::Message::Text(t)) = r.next_message().unwrap() {
            break serde_json::from_slice::<Value>(t).unwrap();
        }
        use tokio::io::AsyncReadExt;
        let n = tcp.read(r.spare()).await.unwrap();
        assert!(n > 0);
        r.filled(n);
    };
    assert_eq!(answer["t"], 0.01, "{answer}");
    assert!(answer["centre"].is_array(), "{answer}");

    // A client frame without a mask fails the connection with 1002.
    let mut unmasked = Vec::new();
    websocket::encode(TEXT, sample, Role::Server, &mut unmasked);
    tcp.write_all(&unmasked).await.unwrap();
    assert_eq!(read_close(&mut tcp).await, Some(1002));

    // A client's close is echoed with its code, and the stream then ends.
    let mut prod = s.ws(&path).await;
    prod.send(Message::Close(Some(
        tokio_tungstenite::tungstenite::protocol::CloseFrame {
            code: CloseCode::Library(4000),
            reason: "done".into(),
        },
    )))
    .await
    .unwrap();
    let echo = loop {
        match prod.next().await {
            Some(Ok(Message::Close(f))) => break f,
            Some(Ok(_)) => continue,
            other => panic!("expected the close echo: {other:?}"),
        }
    };
    assert_eq!(echo.map(|f| f.code), Some(CloseCode::Library(4000)));
    assert!(
        prod.next().await.is_none(),
        "the stream ends after the echo"
    );

    // Upgrades that are not WebSocket handshakes: 426 with the reason.
    for (name, value, why) in [
        ("sec-websocket-version", "8", "Version"),
        ("upgrade", "h2c", "Upgrade"),
    ] {
        let mut headers = reqwest::header::HeaderMap::new();
        for (n, v) in [
            ("connection", "upgrade"),
            ("upgrade", "websocket"),
            ("sec-websocket-version", "13"),
            ("sec-websocket-key", "dGhlIHNhbXBsZSBub25jZQ=="),
            (name, value),
        ] {
            headers.insert(n, v.parse().unwrap());
        }
        let r = s
            .http
            .get(s.url(&path))
            .headers(headers)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 426);
        let v: Value = r.json().await.unwrap();
        assert_eq!(code(&v), "upgrade_required", "{v}");
        let msg = v["error"]["message"].as_str().unwrap();
        assert!(msg.contains(why), "{msg}");
    }
    s.stop().await;
}

/// Sends a close frame with `payload` on a fresh raw socket of `path`: the
/// close code the server answers with. Its close ends the handshake, the
/// client's having come first (even a malformed one: RFC 6455 section
/// 7.1.1, Autobahn cases 7.3.2, 7.5.1, 7.9.*): the server then ends the
/// connection at once, awaiting no second close.
async fn close_answer(s: &crate::support::Server, path: &str, payload: &[u8]) -> Option<u16> {
    use sved::wire::websocket::{self, CLOSE, Role};
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut tcp = crate::support::raw_ws(&s.addr.to_string(), path).await;
    let mut frame = Vec::new();
    websocket::encode(
        CLOSE,
        payload,
        Role::Client { key: [3, 1, 4, 1] },
        &mut frame,
    );
    tcp.write_all(&frame).await.unwrap();
    let code = tokio::time::timeout(Duration::from_secs(20), read_close(&mut tcp))
        .await
        .expect("a close frame within 20 s");
    // Well before the 5 s a peer that owes its close is given.
    let mut rest = Vec::new();
    tokio::time::timeout(Duration::from_secs(2), tcp.read_to_end(&mut rest))
        .await
        .expect("the server ends the connection after its close")
        .unwrap();
    assert!(rest.is_empty(), "nothing after the close frame: {rest:?}");
    code
}

/// RFC 6455 section 8.1: a text message that is not UTF-8 fails the
/// connection with 1007 on both roles' sockets, a subscriber's too, though
/// the server reads nothing a consumer sends (Autobahn cases 6.3-6.21), and
/// in one message of several fragments (6.4: detected at its end).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_text_message_that_is_not_utf8_is_closed_with_1007() {
    use sved::wire::websocket::{self, CONTINUATION, Role, TEXT};
    use tokio::io::AsyncWriteExt;
    let s = start(crate::support::config()).await;
    let (id, token) = s.create(&hts_model()).await;
    let stream = format!("/v1/sessions/{id}/stream?token={token}");
    let subscribe = format!("/v1/sessions/{id}/subscribe");
    let client = Role::Client { key: [2, 7, 1, 8] };
    for path in [&stream, &subscribe] {
        for fragments in [1, 3] {
            let mut tcp = crate::support::raw_ws(&s.addr.to_string(), path).await;
            let text = b"\xce\xba\xe1\xbd\xb9\xcf\x83\xce\xbc\xce\xb5\xed\xa0\x80edited";
            let mut wire = Vec::new();
            if fragments == 1 {
                websocket::encode(TEXT, text, client, &mut wire);
            } else {
                // Fragments as encode writes them, FIN cleared on the first two.
                for (i, part) in text.chunks(text.len().div_ceil(3)).enumerate() {
                    let at = wire.len();
                    let opcode = if i == 0 { TEXT } else { CONTINUATION };
                    websocket::encode(opcode, part, client, &mut wire);
                    if i < 2 {
                        wire[at] &= 0x7F;
                    }
                }
            }
            tcp.write_all(&wire).await.unwrap();
            let code = tokio::time::timeout(Duration::from_secs(20), read_close(&mut tcp))
                .await
                .expect("a close frame within 20 s");
            assert_eq!(code, Some(1007), "{path}, {fragments} fragment(s)");
        }
    }
    // Valid UTF-8 to a subscriber is ignored: the socket stays open.
    let mut sub = s.ws(&subscribe).await;
    send_text(&mut sub, "κόσμε".into()).await;
    let mut prod = s.ws(&stream).await;
    send_text(&mut prod, r#"{"t": 0.01}"#.into()).await;
    assert_eq!(next_json(&mut prod).await["t"], 0.01);
    assert_eq!(next_json(&mut sub).await["t"], 0.01);
    s.stop().await;
}

/// RFC 6455 section 7.4: a close code no endpoint may send (0-999, 1004,
/// 1005, 1006, 1015, 1016-2999, 5000 and up) fails the connection with 1002
/// instead of being echoed; a close reason that is not UTF-8, with 1007.
/// Codes an endpoint may send are echoed, on both roles' sockets.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_close_code_no_endpoint_may_send_is_answered_with_1002() {
    use sved::wire::websocket::close_payload;
    let s = start(crate::support::config()).await;
    let (id, token) = s.create(&hts_model()).await;
    let stream = format!("/v1/sessions/{id}/stream?token={token}");
    let subscribe = format!("/v1/sessions/{id}/subscribe");
    for path in [&stream, &subscribe] {
        for code in [0u16, 999, 1004, 1005, 1006, 1015, 1016, 2999, 5000, 65535] {
            let answer = close_answer(&s, path, &close_payload(code, "bye")).await;
            assert_eq!(answer, Some(1002), "{path}: close code {code}");
        }
        for code in [1000u16, 1001, 1003, 1011, 1013, 3000, 4999] {
            let answer = close_answer(&s, path, &close_payload(code, "bye")).await;
            assert_eq!(answer, Some(code), "{path}: close code {code} is echoed");
        }
        let mut bad_reason = 1000u16.to_be_bytes().to_vec();
        bad_reason.extend([b'b', 0xff, b'e']);
        assert_eq!(
            close_answer(&s, path, &bad_reason).await,
            Some(1007),
            "{path}"
        );
    }
    // The session is untouched.
    let mut prod = s.ws(&stream).await;
    send_text(&mut prod, r#"{"t": 0.01}"#.into()).await;
    assert_eq!(next_json(&mut prod).await["t"], 0.01);
    s.stop().await;
}

/// `--max-session-sockets` caps a session's producers and subscribers
/// together (`--max-subscribers` still caps subscribers alone): an upgrade
/// over it is refused with 503 `too_many_sockets`, and a place is free again
/// once a socket closes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_holds_at_most_max_session_sockets() {
    let config = Config {
        max_session_sockets: 3,
        max_subscribers: 2,
        ..crate::support::config()
    };
    let s = start(config).await;
    let (id, token) = s.create(&hts_model()).await;
    let (other, other_token) = s.create(&hts_model()).await;
    let stream = format!("/v1/sessions/{id}/stream?token={token}");
    let subscribe = format!("/v1/sessions/{id}/subscribe");
    let refused = |path: String| async move {
        match tokio_tungstenite::connect_async(path).await {
            Err(tokio_tungstenite::tungstenite::Error::Http(r)) => {
                let body: Value = serde_json::from_slice(r.body().as_deref().unwrap_or(b"{}"))
                    .unwrap_or(Value::Null);
                (r.status().as_u16(), code(&body).to_string())
            }
            other => panic!("expected a refusal: {other:?}"),
        }
    };
    let p1 = s.ws(&stream).await;
    let p2 = s.ws(&stream).await;
    let sub1 = s.ws(&subscribe).await;
    let too_many = (503, "too_many_sockets".to_string());
    assert_eq!(refused(s.ws_url(&stream)).await, too_many);
    assert_eq!(refused(s.ws_url(&subscribe)).await, too_many);
    // Another session is not affected.
    let mut p = s
        .ws(&format!("/v1/sessions/{other}/stream?token={other_token}"))
        .await;
    send_text(&mut p, r#"{"t": 0.01}"#.into()).await;
    assert_eq!(next_json(&mut p).await["t"], 0.01);
    // A producer closes: a subscriber takes its place.
    drop(p1);
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    let sub2 = loop {
        match tokio_tungstenite::connect_async(s.ws_url(&subscribe)).await {
            Ok((ws, _)) => break ws,
            Err(_) if std::time::Instant::now() < deadline => {
                tokio::time::sleep(Duration::from_millis(50)).await
            }
            Err(e) => panic!("the place was not given back: {e}"),
        }
    };
    // Subscribers alone are held to --max-subscribers.
    drop(p2);
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    loop {
        let (_, v) = s.get_json(&format!("/v1/sessions/{id}")).await;
        if v["producers"] == 0 {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the producer stays: {v}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(
        refused(s.ws_url(&subscribe)).await,
        (503, "too_many_subscribers".to_string())
    );
    let (_, v) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(
        (&v["producers"], &v["subscribers"]),
        (&0.into(), &2.into()),
        "{v}"
    );
    drop((sub1, sub2));
    s.stop().await;
}
