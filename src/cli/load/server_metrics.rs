//! The server's own view of a run: its frame-latency histogram
//! (`sved_batch_latency_seconds{transport="websocket"}`), read from `/metrics`
//! before and after, so that a tail on the wire is told apart from one in the
//! server.

use anyhow::Result;
use serde::Serialize;

use super::http::{Target, request};

/// Cumulative bucket counts: (upper bound s, count).
pub type Buckets = Vec<(f64, u64)>;

/// Reads the WebSocket frame-latency buckets from `/metrics`.
pub async fn scrape(target: &Target, headers: &[(&str, &str)]) -> Result<Buckets> {
    let (_, text) = request(target, "GET", "/metrics", headers, "").await?;
    let prefix = "sved_batch_latency_seconds_bucket{transport=\"websocket\",le=\"";
    let mut out = Vec::new();
    for line in text.lines() {
        let Some(rest) = line.strip_prefix(prefix) else {
            continue;
        };
        let Some((le, count)) = rest.split_once("\"} ") else {
            continue;
        };
        let le = if le == "+Inf" {
            f64::INFINITY
        } else {
            le.parse().unwrap_or(f64::INFINITY)
        };
        out.push((le, count.trim().parse().unwrap_or(0)));
    }
    Ok(out)
}

/// Server-side frame latency over the run, ms (bucket upper bounds).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct ServerLatency {
    /// Frames the server answered during the run.
    pub frames: u64,
    /// Median is at most this.
    pub p50: f64,
    /// 99th percentile is at most this.
    pub p99: f64,
}

/// The percentiles of the frames counted between `before` and `after`.
pub fn between(before: &Buckets, after: &Buckets) -> ServerLatency {
    let delta: Vec<(f64, u64)> = after
        .iter()
        .map(|(le, n)| {
            let b = before
                .iter()
                .find(|(l, _)| l == le)
                .map(|(_, m)| *m)
                .unwrap_or(0);
            (*le, n.saturating_sub(b))
        })
        .collect();
    let total = delta.last().map(|(_, n)| *n).unwrap_or(0);
    let q = |p: f64| {
        let want = (total as f64 * p).ceil() as u64;
        delta
            .iter()
            .find(|(_, n)| *n >= want)
            .map(|(le, _)| le * 1000.0)
            .unwrap_or(f64::INFINITY)
    };
    ServerLatency {
        frames: total,
        p50: q(0.5),
        p99: q(0.99),
    }
}
