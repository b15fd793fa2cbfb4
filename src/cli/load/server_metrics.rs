//! The server's own view of a run: its frame-latency histogram
//! (`sved_batch_latency_seconds{transport="websocket"}`) and its CPU time
//! (`process_cpu_seconds_total`), read from `/metrics` before and after, so
//! that a tail on the wire is told apart from one in the server, and the
//! server's CPU per frame is known.

use anyhow::Result;
use serde::Serialize;

use super::http::{Target, request};

/// Cumulative bucket counts: (upper bound s, count).
pub type Buckets = Vec<(f64, u64)>;

/// What one read of `/metrics` gives.
pub struct Scrape {
    pub buckets: Buckets,
    /// The server's CPU seconds, if it reports them.
    pub cpu_seconds: Option<f64>,
}

/// Reads `/metrics`.
pub async fn scrape(target: &Target, headers: &[(&str, &str)]) -> Result<Scrape> {
    let (_, text) = request(target, "GET", "/metrics", headers, "").await?;
    Ok(parse(&text))
}

/// The frame-latency buckets and the CPU time in a `/metrics` text.
fn parse(text: &str) -> Scrape {
    let prefix = "sved_batch_latency_seconds_bucket{transport=\"websocket\",le=\"";
    let cpu_seconds = text
        .lines()
        .find_map(|l| l.strip_prefix("process_cpu_seconds_total "))
        .and_then(|v| v.trim().parse().ok());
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
    Scrape {
        buckets: out,
        cpu_seconds,
    }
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
    /// The server's CPU seconds over the run, if it reports them.
    pub cpu_seconds: Option<f64>,
}

/// The percentiles of the frames counted between `before` and `after`, and
/// the CPU time spent meanwhile.
pub fn between(before: &Scrape, after: &Scrape) -> ServerLatency {
    let cpu_seconds = match (before.cpu_seconds, after.cpu_seconds) {
        (Some(b), Some(a)) => Some(a - b),
        _ => None,
    };
    let (before, after) = (&before.buckets, &after.buckets);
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
        cpu_seconds,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_buckets_and_cpu_and_takes_differences() {
        let text = |n: u64, cpu: f64| {
            format!(
                "sved_batch_latency_seconds_bucket{{transport=\"websocket\",le=\"0.001\"}} {n}\n\
                 sved_batch_latency_seconds_bucket{{transport=\"websocket\",le=\"+Inf\"}} {}\n\
                 process_cpu_seconds_total {cpu}\n",
                n + 1
            )
        };
        let (b, a) = (parse(&text(10, 1.5)), parse(&text(110, 4.0)));
        let d = between(&b, &a);
        assert_eq!((d.frames, d.p50, d.p99), (100, 1.0, 1.0));
        assert_eq!(d.cpu_seconds, Some(2.5));
        assert_eq!(parse("x 1").cpu_seconds, None);
    }
}
