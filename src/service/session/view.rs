//! What reads of a session show: its JSON view and its history.

use std::sync::atomic::Ordering;

use serde_json::{Value, json};

use crate::service::ops::time::rfc3339;
use crate::service::session::estimate::EstimateJson;
use crate::service::session::live::Session;

/// How much a view of a session shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum View {
    /// Everything but the token and the latest estimate (lists, creation).
    Summary,
    /// And the latest estimate (`GET /v1/sessions/{id}`).
    Detail,
}

impl Session {
    /// Estimates with `t > since` (the first `limit`), or the latest `limit`.
    pub async fn estimates(&self, since: Option<f64>, limit: usize) -> Vec<EstimateJson> {
        let state = self.state.lock().await;
        let all = state.shown.history.iter();
        match since {
            Some(since) => all
                .filter(|(t, _)| *t > since)
                .take(limit)
                .map(|(_, e)| e.clone())
                .collect(),
            None => {
                let skip = state.shown.history.len().saturating_sub(limit);
                all.skip(skip).map(|(_, e)| e.clone()).collect()
            }
        }
    }

    /// The session as JSON: everything but the token; the latest estimate
    /// with [`View::Detail`].
    pub async fn view(&self, view: View) -> Value {
        let (last_t, latest, model, diagnostics) = {
            let state = self.state.lock().await;
            (
                state.shown.last_t,
                state.shown.latest.clone(),
                serde_json::to_value(&state.fit.spec).unwrap_or(Value::Null),
                state.est.diagnostics_enabled(),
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
            "samples": self.samples(),
            "rejected": self.rejected(),
            "last_t": last_t,
            "producers": self.producers.load(Ordering::Relaxed),
            "subscribers": self.subscribers.load(Ordering::Relaxed),
            "links": {
                "self": format!("/v1/sessions/{id}"),
                "samples": format!("/v1/sessions/{id}/samples"),
                "estimates": format!("/v1/sessions/{id}/estimates"),
                "stream": format!("/v1/sessions/{id}/stream"),
                "subscribe": format!("/v1/sessions/{id}/subscribe"),
                "reset": format!("/v1/sessions/{id}/reset"),
                "model": format!("/v1/sessions/{id}/model"),
                "state": format!("/v1/sessions/{id}/state"),
                "predict": format!("/v1/sessions/{id}/predict"),
            },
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
