//! Streams for the real world: seqs and resumable reads
//! ([`seq`]), late and out-of-order samples ([`reorder`]), field selection
//! and the CBOR encoding ([`encoding`]).

use serde_json::{Value, json};

use crate::support::{Api, replay};
use sved::wire::Sample;

mod encoding;
mod reorder;
mod seq;

/// `GET .../estimates` with `query` (the token given): status and JSON.
async fn estimates(api: &Api, id: &str, token: &str, query: &str) -> (u16, Value) {
    let r = api
        .http
        .get(api.url(&format!("/v1/sessions/{id}/estimates?{query}")))
        .bearer_auth(token)
        .send()
        .await
        .expect("get estimates");
    let status = r.status().as_u16();
    (status, r.json().await.expect("json"))
}

/// The seqs of `estimates`, in order.
fn seqs(estimates: &Value) -> Vec<u64> {
    estimates
        .as_array()
        .expect("an array")
        .iter()
        .map(|e| e["seq"].as_u64().expect("a seq"))
        .collect()
}

/// `sved replay` of `samples` sorted by time: what a session's final
/// estimates must be, whatever order the samples came in.
fn sorted_replay(model: &Value, samples: &[Sample]) -> Vec<Value> {
    let mut sorted = samples.to_vec();
    sorted.sort_by(|a, b| a.t.total_cmp(&b.t));
    replay(model, &sorted).iter().map(bare).collect()
}

/// An estimate without its place in the stream (`seq`, `revises`).
fn bare(e: &Value) -> Value {
    let mut e = e.clone();
    if let Some(o) = e.as_object_mut() {
        o.remove("seq");
        o.remove("revises");
    }
    e
}

/// The final estimate of each sample time among `held` (seq order: a later
/// one replaces an earlier one of its time), in time order; checks that
/// every `revises` names the estimate it replaces.
fn finals(held: &[Value]) -> Vec<Value> {
    let mut by_t: Vec<(f64, u64, Value)> = Vec::new();
    for e in held {
        let t = e["t"].as_f64().expect("t");
        let seq = e["seq"].as_u64().expect("seq");
        match by_t.iter_mut().find(|(u, _, _)| *u == t) {
            Some(slot) => {
                assert_eq!(
                    e["revises"],
                    json!(slot.1),
                    "seq {seq} revises the last of t = {t}"
                );
                *slot = (t, seq, e.clone());
            }
            None => {
                assert!(
                    e.get("revises").is_none(),
                    "seq {seq}: a first estimate revises nothing"
                );
                by_t.push((t, seq, e.clone()));
            }
        }
    }
    by_t.sort_by(|a, b| a.0.total_cmp(&b.0));
    by_t.into_iter().map(|(_, _, e)| bare(&e)).collect()
}
