//! Field selection and the CBOR encoding: a selection is the Estimate's
//! serde output with only those fields, over HTTP and on both sockets; a
//! CBOR frame decodes to the values of its JSON, both ways.

use futures_util::{SinkExt, StreamExt};
use serde_json::{Map, Value, json};
use tokio_tungstenite::tungstenite::Message;

use super::*;
use crate::support::{code, config, hts_model, next_json, samples, send_text, start};

const COMPACT: &str = "t,centre,bounds,realizable,verifiable";

/// `e` with only `fields`, in the Estimate's order (serde_json's map keeps
/// keys sorted, so the order is checked on the texts elsewhere).
fn only(e: &Value, fields: &[&str]) -> Value {
    let o = e.as_object().unwrap();
    Value::Object(
        o.iter()
            .filter(|(k, _)| fields.contains(&k.as_str()))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect::<Map<_, _>>(),
    )
}

/// The next frame, which must be binary, decoded from CBOR.
async fn next_cbor<S>(ws: &mut tokio_tungstenite::WebSocketStream<S>) -> Value
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    loop {
        let msg = tokio::time::timeout(std::time::Duration::from_secs(30), ws.next())
            .await
            .expect("a frame")
            .expect("open")
            .expect("frame");
        match msg {
            Message::Binary(b) => return ciborium::from_reader(&b[..]).expect("CBOR"),
            Message::Ping(_) | Message::Pong(_) => continue,
            other => panic!("expected a binary frame, got {other:?}"),
        }
    }
}

/// The CBOR of `v`.
fn cbor(v: &impl serde::Serialize) -> Vec<u8> {
    let mut out = Vec::new();
    ciborium::into_writer(v, &mut out).unwrap();
    out
}

#[tokio::test]
async fn selected_fields_over_http_are_the_estimates_with_only_those() {
    let s = start(config()).await;
    let model = hts_model();
    let (id, token) = s.create(&model).await;
    let data = samples(30, 21);
    let full = replay(&model, &data);
    let names: Vec<&str> = COMPACT.split(',').collect();
    let r = s
        .http
        .post(s.url(&format!("/v1/sessions/{id}/samples?fields={COMPACT}")))
        .bearer_auth(&token)
        .json(&data[..20])
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let text = r.text().await.unwrap();
    assert!(
        text.starts_with("[{\"t\":"),
        "in the Estimate's order: {text}"
    );
    let got: Value = serde_json::from_str(&text).unwrap();
    let want: Vec<Value> = full[..20].iter().map(|e| only(e, &names)).collect();
    assert_eq!(got, json!(want));
    s.post_samples(&id, &token, &data[20..]).await;
    let (_, read) = estimates(&s, &id, &token, "since_seq=25&fields=seq,identification").await;
    let want: Vec<Value> = full[25..]
        .iter()
        .map(|e| only(e, &["seq", "identification"]))
        .collect();
    assert_eq!(read, json!(want));
    for bad in ["centr", "", "t,,centre"] {
        let (status, e) = estimates(&s, &id, &token, &format!("fields={bad}")).await;
        assert_eq!((status, code(&e)), (400, "invalid_request"), "{bad}: {e}");
        assert!(
            e["error"]["message"]
                .as_str()
                .unwrap()
                .starts_with("fields"),
            "{e}"
        );
    }
    s.stop().await;
}

#[tokio::test]
async fn a_producer_and_a_subscriber_in_cbor_get_the_values_of_the_json() {
    let s = start(config()).await;
    let model = hts_model();
    let (id, token) = s.create(&model).await;
    let data = samples(40, 22);
    let full = replay(&model, &data);
    let mut sub = s
        .ws(&format!(
            "/v1/sessions/{id}/subscribe?encoding=cbor&fields=seq,t,centre"
        ))
        .await;
    let mut json_sub = s
        .ws(&format!("/v1/sessions/{id}/subscribe?fields=seq,t,centre"))
        .await;
    let mut ws = s
        .ws(&format!(
            "/v1/sessions/{id}/stream?token={token}&encoding=cbor"
        ))
        .await;
    // One sample per frame, then arrays of them; CBOR and JSON frames alike.
    for (i, sample) in data[..10].iter().enumerate() {
        if i % 2 == 0 {
            ws.send(Message::Binary(cbor(sample).into())).await.unwrap();
        } else {
            send_text(&mut ws, serde_json::to_string(sample).unwrap()).await;
        }
        assert_eq!(next_cbor(&mut ws).await, full[i], "sample {i}");
    }
    ws.send(Message::Binary(cbor(&data[10..40].to_vec()).into()))
        .await
        .unwrap();
    assert_eq!(next_cbor(&mut ws).await, json!(full[10..40]));
    // An error frame comes in CBOR too; the socket stays open.
    ws.send(Message::Binary(vec![0xa1, 0x61, 0x74].into()))
        .await
        .unwrap();
    let e = next_cbor(&mut ws).await;
    assert_eq!(e["error"]["code"], "invalid_json", "{e}");
    for want in &full {
        let picked = only(want, &["seq", "t", "centre"]);
        assert_eq!(next_cbor(&mut sub).await, picked);
        assert_eq!(next_json(&mut json_sub).await, picked);
    }
    s.stop().await;
}

#[tokio::test]
async fn compact_fields_on_the_producer_stream_and_binary_frames_need_cbor() {
    let s = start(config()).await;
    let model = hts_model();
    let (id, token) = s.create(&model).await;
    let data = samples(5, 23);
    let full = replay(&model, &data);
    let mut ws = s
        .ws(&format!(
            "/v1/sessions/{id}/stream?token={token}&fields={COMPACT}"
        ))
        .await;
    send_text(&mut ws, serde_json::to_string(&data[0]).unwrap()).await;
    let names: Vec<&str> = COMPACT.split(',').collect();
    assert_eq!(next_json(&mut ws).await, only(&full[0], &names));
    ws.send(Message::Binary(cbor(&data[1]).into()))
        .await
        .unwrap();
    let e = next_json(&mut ws).await;
    assert_eq!(e["error"]["code"], "unsupported_frame", "{e}");
    send_text(&mut ws, serde_json::to_string(&data[1..3]).unwrap()).await;
    let want: Vec<Value> = full[1..3].iter().map(|e| only(e, &names)).collect();
    assert_eq!(next_json(&mut ws).await, json!(want));
    // A bad fields list or encoding refuses the upgrade.
    for query in ["fields=nope", "encoding=xml"] {
        let r = s
            .http
            .get(s.url(&format!("/v1/sessions/{id}/subscribe?{query}")))
            .header("connection", "upgrade")
            .header("upgrade", "websocket")
            .header("sec-websocket-version", "13")
            .header("sec-websocket-key", "dGhlIHNhbXBsZSBub25jZQ==")
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 400, "{query}");
    }
    s.stop().await;
}
