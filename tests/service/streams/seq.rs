//! Seqs: gapless per session, shown with its epoch; `since_seq` reads of
//! the history with the gap told; subscriptions that resume with no gap and
//! no duplicate across the boundary with the live stream, that catch up
//! from the history, and that survive kill -9 of a durable session.

use futures_util::StreamExt;
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

use super::*;
use crate::durability::Sved;
use crate::support::{code, config, hts_model, next_json, samples, start};

#[tokio::test]
async fn every_estimate_has_its_seq_and_reads_resume_after_one() {
    let s = start(config()).await;
    let model = hts_model();
    let (id, token) = s.create(&model).await;
    let data = samples(60, 3);
    let (status, first) = s.post_samples(&id, &token, &data[..25]).await;
    assert_eq!(status, 200, "{first}");
    assert_eq!(seqs(&first), (1..=25).collect::<Vec<_>>());
    let (_, second) = s.post_samples(&id, &token, &data[25..]).await;
    assert_eq!(seqs(&second), (26..=60).collect::<Vec<_>>());
    // The seqs are a replay's numbering of the same samples.
    let all: Vec<Value> = [first, second]
        .iter()
        .flat_map(|a| a.as_array().unwrap().clone())
        .collect();
    assert_eq!(all, replay(&model, &data));
    let (_, view) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(view["seq"], 60);
    assert_eq!(view["latest"]["seq"], 60);
    let epoch = view["epoch"].as_str().expect("an epoch").to_string();
    assert!(!epoch.is_empty());
    let (status, after) = estimates(&s, &id, &token, "since_seq=40&limit=5").await;
    assert_eq!(status, 200);
    assert_eq!(seqs(&after), vec![41, 42, 43, 44, 45]);
    assert_eq!(after[0], all[40]);
    let (_, none) = estimates(&s, &id, &token, "since_seq=60").await;
    assert_eq!(none, json!([]));
    let (_, from0) = estimates(&s, &id, &token, "since_seq=0").await;
    assert_eq!(seqs(&from0), (1..=60).collect::<Vec<_>>());
    let (status, both) = estimates(&s, &id, &token, "since_seq=1&since=0.1").await;
    assert_eq!((status, code(&both)), (400, "invalid_request"), "{both}");
    let (status, bad) = estimates(&s, &id, &token, "since_seq=-1").await;
    assert_eq!(status, 400, "{bad}");
    // Another session numbers its own from 1, in an epoch of its own.
    let (other, tother) = s.create(&model).await;
    let (_, e) = s.post_samples(&other, &tother, &data[..1]).await;
    assert_eq!(e[0]["seq"], 1);
    let (_, v) = s.get_json(&format!("/v1/sessions/{other}")).await;
    assert_ne!(v["epoch"], json!(epoch));
    s.stop().await;
}

#[tokio::test]
async fn a_seq_older_than_the_history_is_a_gap_said_so() {
    let mut c = config();
    c.history = 10;
    let s = start(c).await;
    let (id, token) = s.create(&hts_model()).await;
    s.post_samples(&id, &token, &samples(50, 4)).await;
    let (status, gap) = estimates(&s, &id, &token, "since_seq=5").await;
    assert_eq!((status, code(&gap)), (410, "history_gap"), "{gap}");
    let message = gap["error"]["message"].as_str().unwrap();
    assert!(message.contains("starts at seq 41"), "{message}");
    assert!(message.contains("since_seq=40"), "{message}");
    // Asking from where it starts reads on.
    let (_, on) = estimates(&s, &id, &token, "since_seq=40").await;
    assert_eq!(seqs(&on), (41..=50).collect::<Vec<_>>());
    // A subscriber from seq 5 is told what it lost, then gets what is held.
    let mut ws = s
        .ws(&format!("/v1/sessions/{id}/subscribe?since_seq=5"))
        .await;
    let (_, view) = s.get_json(&format!("/v1/sessions/{id}")).await;
    let told = next_json(&mut ws).await;
    assert_eq!(
        told,
        json!({"gap": {"after": 5, "next": 41, "missed": 35, "epoch": view["epoch"]}})
    );
    for seq in 41..=50 {
        assert_eq!(next_json(&mut ws).await["seq"], seq);
    }
    // Of another epoch: everything held, after the gap from the start.
    let mut ws = s
        .ws(&format!(
            "/v1/sessions/{id}/subscribe?since_seq=45&epoch=nope"
        ))
        .await;
    let told = next_json(&mut ws).await;
    assert_eq!(told["gap"]["after"], 0);
    assert_eq!(told["gap"]["next"], 41);
    assert_eq!(next_json(&mut ws).await["seq"], 41);
    s.stop().await;
}

/// Reads `n` estimates from a subscriber socket, skipping nothing.
async fn read_seqs<S>(ws: &mut tokio_tungstenite::WebSocketStream<S>, n: usize) -> Vec<u64>
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    let mut got = Vec::with_capacity(n);
    while got.len() < n {
        let v = next_json(ws).await;
        got.push(
            v["seq"]
                .as_u64()
                .unwrap_or_else(|| panic!("an estimate: {v}")),
        );
    }
    got
}

#[tokio::test]
async fn a_resumed_subscription_has_no_gap_and_no_duplicate_at_the_live_boundary() {
    let s = start(config()).await;
    let (id, token) = s.create(&hts_model()).await;
    let data = samples(400, 5);
    s.post_samples(&id, &token, &data[..100]).await;
    // Subscribing while batches keep coming: what was held, then live.
    let producer = {
        let (api, id, token, rest) = (
            Api::clone(&s),
            id.clone(),
            token.clone(),
            data[100..].to_vec(),
        );
        tokio::spawn(async move {
            for chunk in rest.chunks(3) {
                let (status, _) = api.post_samples(&id, &token, chunk).await;
                assert_eq!(status, 200);
            }
        })
    };
    let mut ws = s
        .ws(&format!("/v1/sessions/{id}/subscribe?since_seq=37"))
        .await;
    let got = read_seqs(&mut ws, 363).await;
    assert_eq!(got, (38..=400).collect::<Vec<_>>());
    producer.await.unwrap();
    s.stop().await;
}

#[tokio::test]
async fn a_subscriber_that_falls_behind_catches_up_from_the_history() {
    let mut c = config();
    c.subscriber_buffer = 4;
    let s = start(c).await;
    let (id, token) = s.create(&hts_model()).await;
    let mut ws = s
        .ws_small_buffer(&format!("/v1/sessions/{id}/subscribe"))
        .await;
    // Not read while 300 estimates go out, far more than its buffer.
    let data = samples(300, 6);
    for chunk in data.chunks(50) {
        s.post_samples(&id, &token, chunk).await;
    }
    let mut got = Vec::new();
    while got.len() < 300 {
        let msg = tokio::time::timeout(std::time::Duration::from_secs(30), ws.next())
            .await
            .expect("a frame")
            .expect("open")
            .expect("frame");
        if let Message::Text(t) = msg {
            let v: Value = serde_json::from_str(t.as_str()).unwrap();
            assert!(
                v.get("lagged").is_none(),
                "nothing is lost while the history holds it"
            );
            got.push(v["seq"].as_u64().unwrap());
        }
    }
    assert_eq!(got, (1..=300).collect::<Vec<_>>());
    s.stop().await;
}

#[tokio::test]
async fn seqs_are_gapless_across_kill_9_and_resume_there() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut server = Sved::start(dir.path(), &["--snapshot-every", "70"]).await;
    let model = hts_model();
    let (id, token) = server.create(&model).await;
    let data = samples(240, 7);
    let mut all = Vec::new();
    for chunk in data[..150].chunks(20) {
        let (status, e) = server.post_samples(&id, &token, chunk).await;
        assert_eq!(status, 200, "{e}");
        all.extend(e.as_array().unwrap().clone());
    }
    let (_, before) = server.get(&format!("/v1/sessions/{id}")).await;
    server.restart_after_kill().await;
    let (_, after) = server.get(&format!("/v1/sessions/{id}")).await;
    assert_eq!(
        after["epoch"], before["epoch"],
        "the history survived: same epoch"
    );
    assert_eq!(after["seq"], 150);
    let epoch = before["epoch"].as_str().unwrap();
    let path = format!("/v1/sessions/{id}/subscribe?since_seq=140&epoch={epoch}");
    let (mut ws, _) = tokio_tungstenite::connect_async(server.ws_url(&path))
        .await
        .expect("subscribe");
    for chunk in data[150..].chunks(30) {
        let (_, e) = server.post_samples(&id, &token, chunk).await;
        all.extend(e.as_array().unwrap().clone());
    }
    assert_eq!(
        read_seqs(&mut ws, 100).await,
        (141..=240).collect::<Vec<_>>()
    );
    let numbered: Vec<u64> = all.iter().map(|e| e["seq"].as_u64().unwrap()).collect();
    assert_eq!(numbered, (1..=240).collect::<Vec<_>>());
    assert_eq!(all, replay(&model, &data), "as if never interrupted");
    let (_, held) = estimates(&server, &id, &token, "since_seq=0").await;
    assert_eq!(held.as_array().unwrap(), &all);
}
