//! What reads of a session show: its JSON view and its history, by time
//! or after a seq (with the gap when the history no longer holds it).

use std::sync::atomic::Ordering;

use serde_json::{Value, json};

use crate::service::ops::time::rfc3339;
use crate::service::session::live::Session;
use crate::service::session::records::SessionRecord;
use crate::service::session::shown::{Held, Shown};
use crate::wire::session::{Kind, Status};

/// How much a view of a session shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum View {
    /// Everything but the token and the latest estimate (lists, creation).
    Summary,
    /// And the latest estimate (`GET /v1/sessions/{id}`).
    Detail,
}

/// Where a read of the history starts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Since {
    /// The latest estimates.
    Latest,
    /// Estimates of samples after this time.
    Time(f64),
    /// Estimates after this seq, in seq order.
    Seq(u64),
}

/// Estimates after a `since_seq` that the history no longer holds.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "since_seq={after}: the estimates after it are no longer held: the history of this session      (epoch {epoch}) starts at seq {next}; ask for since_seq={} to read on from there",
    next - 1
)]
pub struct Gap {
    /// The seq asked after.
    pub after: u64,
    /// The first seq held (the latest plus one when none is).
    pub next: u64,
    /// The session's epoch.
    pub epoch: String,
}

impl Gap {
    /// The frame that tells a subscriber: `{"gap":{"after","next","missed","epoch"}}`.
    pub fn frame(&self) -> String {
        format!(
            "{{\"gap\":{{\"after\":{},\"next\":{},\"missed\":{},\"epoch\":\"{}\"}}}}",
            self.after,
            self.next,
            self.next - self.after - 1,
            self.epoch
        )
    }
}

impl Session {
    /// The estimates `since` asks for (the first `limit`), or, after a seq,
    /// the gap if the history no longer holds the next one.
    pub async fn estimates(&self, since: Since, limit: usize) -> Result<Vec<Held>, Gap> {
        let state = self.state.lock().await;
        self.held_after(&state.shown, since, limit)
    }

    /// [`Session::estimates`] of `shown`.
    pub(super) fn held_after(
        &self,
        shown: &Shown,
        since: Since,
        limit: usize,
    ) -> Result<Vec<Held>, Gap> {
        let all = &shown.history;
        let from = match since {
            Since::Latest => all.len().saturating_sub(limit),
            Since::Time(t) => {
                let out = all.iter().filter(|h| h.t > t).take(limit).cloned();
                return Ok(out.collect());
            }
            Since::Seq(after) if after >= shown.seq => all.len(),
            Since::Seq(after) => {
                let next = shown.oldest().unwrap_or(shown.seq + 1);
                if next > after + 1 {
                    return Err(Gap {
                        after,
                        next,
                        epoch: self.epoch.clone(),
                    });
                }
                all.partition_point(|h| h.seq <= after)
            }
        };
        Ok(all.range(from..).take(limit).cloned().collect())
    }

    /// The seq of the latest estimate shown.
    pub async fn seq(&self) -> u64 {
        self.state.lock().await.shown.seq
    }

    /// The session as JSON: everything but the token; the latest estimate
    /// with [`View::Detail`].
    pub async fn view(&self, view: View) -> Value {
        let (last_t, latest, model, diagnostics, seq) = {
            let state = self.state.lock().await;
            (
                state.shown.last_t,
                state.shown.latest.clone(),
                serde_json::to_value(&state.fit.spec).unwrap_or(Value::Null),
                state.track.est.diagnostics_enabled(),
                state.shown.seq,
            )
        };
        let id = &self.id;
        let mut v = json!({
            "id": id,
            "kind": self.kind.as_str(),
            "label": self.label,
            "created_at": rfc3339(self.created_at),
            "status": self.status().as_str(),
            "model": model,
            "diagnostics": diagnostics,
            "reorder_window": self.reorder_window,
            "epoch": self.epoch,
            "seq": seq,
            "samples": self.samples(),
            "rejected": self.rejected(),
            "last_t": last_t,
            "producers": self.producers.load(Ordering::Relaxed),
            "subscribers": self.subscribers.load(Ordering::Relaxed),
            "links": links(id),
        });
        if let Some(sim) = &self.simulation {
            v["simulation"] = sim.clone();
        }
        if view == View::Detail {
            v["latest"] = latest
                .and_then(|e| serde_json::from_str(e.as_str()).ok())
                .unwrap_or(Value::Null);
        }
        v
    }
}

/// A session's links, by id.
fn links(id: &str) -> Value {
    json!({
        "self": format!("/v1/sessions/{id}"),
        "samples": format!("/v1/sessions/{id}/samples"),
        "estimates": format!("/v1/sessions/{id}/estimates"),
        "stream": format!("/v1/sessions/{id}/stream"),
        "subscribe": format!("/v1/sessions/{id}/subscribe"),
        "reset": format!("/v1/sessions/{id}/reset"),
        "model": format!("/v1/sessions/{id}/model"),
        "state": format!("/v1/sessions/{id}/state"),
        "predict": format!("/v1/sessions/{id}/predict"),
    })
}

/// A session another node of a cluster serves (or none does), as its
/// creation record shows it.
pub struct Stored(SessionRecord);

impl Stored {
    /// The creation record `record`.
    pub fn parse(record: &[u8]) -> Result<Self, serde_json::Error> {
        serde_json::from_slice(record).map(Self)
    }

    /// Its id.
    pub fn id(&self) -> &str {
        &self.0.id
    }

    /// Whether it is a simulation (whose status only its snapshot knows).
    pub fn is_simulation(&self) -> bool {
        self.0.kind == Kind::Simulation.as_str()
    }

    /// What [`Session::view`] shows but the counters that live on its node
    /// (seq, samples, last_t, sockets), with the `node` holding its lease.
    /// A simulation's status is its latest snapshot's (`snapshot_status`),
    /// and `interrupted` if no node runs it: a takeover restores it so
    /// (simulations are not resumed).
    pub fn view(self, snapshot_status: Option<&str>, node: Option<&str>) -> Value {
        let r = self.0;
        let created = std::time::UNIX_EPOCH + std::time::Duration::from_nanos(r.created_at_ns);
        let running = Status::Running.as_str();
        let status = match (r.kind == Kind::Simulation.as_str(), snapshot_status, node) {
            (false, _, _) => running,
            (true, None, None) => Status::Interrupted.as_str(),
            (true, Some(s), None) if s == running => Status::Interrupted.as_str(),
            (true, status, _) => status.unwrap_or(running),
        };
        let mut v = json!({
            "id": r.id,
            "kind": r.kind,
            "label": r.label,
            "created_at": rfc3339(created),
            "status": status,
            "model": r.model,
            "diagnostics": r.diagnostics,
            "reorder_window": r.reorder_window,
            "epoch": r.epoch_of(),
            "node": node,
            "links": links(&r.id),
        });
        if let Some(sim) = r.simulation {
            v["simulation"] = sim;
        }
        v
    }
}
