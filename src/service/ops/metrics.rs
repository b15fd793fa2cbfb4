//! Counters and histograms, rendered in the Prometheus text format by hand.
//! Everything is a relaxed atomic: nothing here takes a lock; what the
//! per-sample path adds to is sharded per thread.

use std::fmt::Write;
use std::sync::atomic::{AtomicI64, AtomicU64, AtomicUsize, Ordering};
use std::time::Duration;

use crate::wire::ErrorCode;
use crate::wire::session::Kind;

/// Upper bounds of the latency buckets, seconds.
const BUCKETS: [f64; 20] = [
    5e-6, 1e-5, 2.5e-5, 5e-5, 1e-4, 2.5e-4, 5e-4, 1e-3, 2.5e-3, 5e-3, 1e-2, 2.5e-2, 5e-2, 0.1,
    0.25, 0.5, 1.0, 2.5, 5.0, 10.0,
];

/// Shards per metric written on the per-sample path.
const SHARDS: usize = 8;

/// One shard, a cache line pair of its own.
#[derive(Default)]
#[repr(align(128))]
struct Padded<T>(T);

/// A metric in shards: each thread adds to its own, so that the workers do
/// not pull one cache line back and forth for every sample (at 100k samples/s
/// on two cores a shared line moved a few times per sample); readers sum.
struct Sharded<T>([Padded<T>; SHARDS]);

impl<T: Default> Default for Sharded<T> {
    fn default() -> Self {
        Self(std::array::from_fn(|_| Padded::default()))
    }
}

impl<T> Sharded<T> {
    /// This thread's shard (threads are dealt shards round-robin).
    fn mine(&self) -> &T {
        static NEXT: AtomicUsize = AtomicUsize::new(0);
        thread_local! {
            static MINE: usize = NEXT.fetch_add(1, Ordering::Relaxed) % SHARDS;
        }
        &self.0[MINE.with(|i| *i)].0
    }

    fn all(&self) -> impl Iterator<Item = &T> {
        self.0.iter().map(|p| &p.0)
    }
}

/// A counter added to on the per-sample path.
#[derive(Default)]
struct Counter(Sharded<AtomicU64>);

impl Counter {
    fn add(&self, n: u64) {
        self.0.mine().fetch_add(n, Ordering::Relaxed);
    }

    fn get(&self) -> u64 {
        self.0.all().map(|c| c.load(Ordering::Relaxed)).sum()
    }
}

/// A histogram's counts in one shard.
#[derive(Default)]
struct Buckets {
    counts: [AtomicU64; BUCKETS.len() + 1],
    sum_ns: AtomicU64,
}

/// A fixed-bucket histogram of durations.
#[derive(Default)]
pub struct Histogram(Sharded<Buckets>);

impl Histogram {
    /// Records one duration.
    pub fn observe(&self, d: Duration) {
        let s = d.as_secs_f64();
        let i = BUCKETS
            .iter()
            .position(|b| s <= *b)
            .unwrap_or(BUCKETS.len());
        let b = self.0.mine();
        b.counts[i].fetch_add(1, Ordering::Relaxed);
        b.sum_ns
            .fetch_add(d.as_nanos().min(u64::MAX as u128) as u64, Ordering::Relaxed);
    }

    /// Observations in bucket `i`, over the shards.
    fn count(&self, i: usize) -> u64 {
        self.0
            .all()
            .map(|b| b.counts[i].load(Ordering::Relaxed))
            .sum()
    }

    fn render(&self, out: &mut String, name: &str, labels: &str) {
        let sep = if labels.is_empty() { "" } else { "," };
        let mut cumulative = 0;
        for (i, b) in BUCKETS.iter().enumerate() {
            cumulative += self.count(i);
            let _ = writeln!(out, "{name}_bucket{{{labels}{sep}le=\"{b}\"}} {cumulative}");
        }
        cumulative += self.count(BUCKETS.len());
        let _ = writeln!(
            out,
            "{name}_bucket{{{labels}{sep}le=\"+Inf\"}} {cumulative}"
        );
        let sum_ns: u64 = self.0.all().map(|b| b.sum_ns.load(Ordering::Relaxed)).sum();
        let sum = sum_ns as f64 * 1e-9;
        let braces = if labels.is_empty() {
            String::new()
        } else {
            format!("{{{labels}}}")
        };
        let _ = writeln!(out, "{name}_sum{braces} {sum}");
        let _ = writeln!(out, "{name}_count{braces} {cumulative}");
    }
}

/// Which WebSocket endpoint a connection is on.
#[derive(Clone, Copy, Debug)]
pub enum Role {
    /// `/stream`.
    Producer,
    /// `/subscribe`.
    Subscriber,
}

/// The server's metrics.
#[derive(Default)]
pub struct Metrics {
    samples_estimator: Counter,
    samples_simulation: Counter,
    /// Time to step, describe and serialize one sample.
    pub processing: Histogram,
    /// Request received to answer written, HTTP sample batches.
    pub latency_http: Histogram,
    /// Frame received to answer written, producer WebSockets.
    pub latency_ws: Histogram,
    /// Batch sent to the store's writer to its commit acknowledged (`--data-dir`).
    pub commit: Histogram,
    open: [AtomicI64; 2],
    opened: [AtomicU64; 2],
    lagged: AtomicU64,
    errors: [AtomicU64; ErrorCode::ALL.len()],
    requests: AtomicU64,
}

impl Metrics {
    /// Counts applied samples.
    pub fn samples(&self, kind: Kind, n: u64) {
        match kind {
            Kind::Estimator => &self.samples_estimator,
            Kind::Simulation => &self.samples_simulation,
        }
        .add(n);
    }

    /// Counts an error answered (HTTP or WebSocket frame).
    pub fn error(&self, code: ErrorCode) {
        if let Some(i) = ErrorCode::ALL.iter().position(|c| *c == code) {
            self.errors[i].fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Counts an HTTP request.
    pub fn request(&self) {
        self.requests.fetch_add(1, Ordering::Relaxed);
    }

    /// Counts estimates a subscriber missed.
    pub fn lagged(&self, n: u64) {
        self.lagged.fetch_add(n, Ordering::Relaxed);
    }

    /// Counts a WebSocket connection open until the guard drops.
    pub fn connection(self: &std::sync::Arc<Self>, role: Role) -> ConnectionGuard {
        self.open[role as usize].fetch_add(1, Ordering::Relaxed);
        self.opened[role as usize].fetch_add(1, Ordering::Relaxed);
        ConnectionGuard {
            metrics: self.clone(),
            role,
        }
    }

    /// The Prometheus text exposition; `sessions` is (estimator, simulation).
    pub fn render(&self, sessions: (usize, usize)) -> String {
        let mut o = String::with_capacity(8 << 10);
        let _ = writeln!(o, "# HELP sved_sessions Sessions held, by kind.");
        let _ = writeln!(o, "# TYPE sved_sessions gauge");
        let _ = writeln!(o, "sved_sessions{{kind=\"estimator\"}} {}", sessions.0);
        let _ = writeln!(o, "sved_sessions{{kind=\"simulation\"}} {}", sessions.1);
        let _ = writeln!(
            o,
            "# HELP sved_samples_total Samples applied, by session kind."
        );
        let _ = writeln!(o, "# TYPE sved_samples_total counter");
        for (k, c) in [
            ("estimator", &self.samples_estimator),
            ("simulation", &self.samples_simulation),
        ] {
            let _ = writeln!(o, "sved_samples_total{{kind=\"{k}\"}} {}", c.get());
        }
        let _ = writeln!(
            o,
            "# HELP sved_sample_processing_seconds Time to step, describe and serialize one sample."
        );
        let _ = writeln!(o, "# TYPE sved_sample_processing_seconds histogram");
        self.processing
            .render(&mut o, "sved_sample_processing_seconds", "");
        let _ = writeln!(
            o,
            "# HELP sved_batch_latency_seconds Batch received to its answer written, by transport."
        );
        let _ = writeln!(o, "# TYPE sved_batch_latency_seconds histogram");
        self.latency_http
            .render(&mut o, "sved_batch_latency_seconds", "transport=\"http\"");
        self.latency_ws.render(
            &mut o,
            "sved_batch_latency_seconds",
            "transport=\"websocket\"",
        );
        let _ = writeln!(
            o,
            "# HELP sved_store_commit_seconds Batch sent to the store to its group commit acknowledged."
        );
        let _ = writeln!(o, "# TYPE sved_store_commit_seconds histogram");
        self.commit.render(&mut o, "sved_store_commit_seconds", "");
        let _ = writeln!(
            o,
            "# HELP sved_websocket_connections Open WebSockets, by role."
        );
        let _ = writeln!(o, "# TYPE sved_websocket_connections gauge");
        let _ = writeln!(
            o,
            "# HELP sved_websocket_connections_total WebSockets opened, by role."
        );
        let _ = writeln!(o, "# TYPE sved_websocket_connections_total counter");
        for (i, r) in ["producer", "subscriber"].iter().enumerate() {
            let open = self.open[i].load(Ordering::Relaxed);
            let opened = self.opened[i].load(Ordering::Relaxed);
            let _ = writeln!(o, "sved_websocket_connections{{role=\"{r}\"}} {open}");
            let _ = writeln!(
                o,
                "sved_websocket_connections_total{{role=\"{r}\"}} {opened}"
            );
        }
        let _ = writeln!(
            o,
            "# HELP sved_lagged_messages_total Estimates subscribers missed."
        );
        let _ = writeln!(o, "# TYPE sved_lagged_messages_total counter");
        let _ = writeln!(
            o,
            "sved_lagged_messages_total {}",
            self.lagged.load(Ordering::Relaxed)
        );
        let _ = writeln!(o, "# HELP sved_errors_total Errors answered, by code.");
        let _ = writeln!(o, "# TYPE sved_errors_total counter");
        for (c, n) in ErrorCode::ALL.iter().zip(&self.errors) {
            let _ = writeln!(
                o,
                "sved_errors_total{{code=\"{}\"}} {}",
                c.as_str(),
                n.load(Ordering::Relaxed)
            );
        }
        let _ = writeln!(o, "# HELP sved_http_requests_total HTTP requests received.");
        let _ = writeln!(o, "# TYPE sved_http_requests_total counter");
        let _ = writeln!(
            o,
            "sved_http_requests_total {}",
            self.requests.load(Ordering::Relaxed)
        );
        if let Some(cpu) = crate::service::ops::process::cpu_seconds() {
            let _ = writeln!(
                o,
                "# HELP process_cpu_seconds_total User and system CPU time of the server."
            );
            let _ = writeln!(o, "# TYPE process_cpu_seconds_total counter");
            let _ = writeln!(o, "process_cpu_seconds_total {cpu}");
        }
        if let Some(rss) = crate::service::ops::process::resident_bytes() {
            let _ = writeln!(
                o,
                "# HELP process_resident_memory_bytes Resident memory of the server."
            );
            let _ = writeln!(o, "# TYPE process_resident_memory_bytes gauge");
            let _ = writeln!(o, "process_resident_memory_bytes {rss}");
        }
        o
    }
}

/// Keeps a WebSocket counted as open.
pub struct ConnectionGuard {
    metrics: std::sync::Arc<Metrics>,
    role: Role,
}

impl Drop for ConnectionGuard {
    fn drop(&mut self) {
        self.metrics.open[self.role as usize].fetch_sub(1, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_histogram_cumulatively() {
        let m = Metrics::default();
        m.processing.observe(Duration::from_micros(3));
        m.processing.observe(Duration::from_millis(3));
        m.processing.observe(Duration::from_secs(30));
        m.error(ErrorCode::StaleSample);
        let text = m.render((2, 1));
        assert!(text.contains("sved_sample_processing_seconds_bucket{le=\"0.000005\"} 1"));
        assert!(text.contains("sved_sample_processing_seconds_bucket{le=\"0.005\"} 2"));
        assert!(text.contains("sved_sample_processing_seconds_bucket{le=\"+Inf\"} 3"));
        assert!(text.contains("sved_sample_processing_seconds_count 3"));
        assert!(text.contains("sved_errors_total{code=\"stale_sample\"} 1"));
        assert!(text.contains("sved_sessions{kind=\"estimator\"} 2"));
        // Observed on many threads (more than the shards): all summed.
        std::thread::scope(|s| {
            for _ in 0..2 * SHARDS {
                s.spawn(|| {
                    m.latency_ws.observe(Duration::from_micros(20));
                    m.samples(Kind::Estimator, 5);
                });
            }
        });
        let text = m.render((0, 0));
        let n = 2 * SHARDS;
        assert!(
            text.contains(&format!(
                "sved_batch_latency_seconds_bucket{{transport=\"websocket\",le=\"0.000025\"}} {n}"
            )),
            "{text}"
        );
        assert!(text.contains(&format!(
            "sved_samples_total{{kind=\"estimator\"}} {}",
            5 * n
        )));
        let sum = format!(
            "sved_batch_latency_seconds_sum{{transport=\"websocket\"}} {}",
            n as f64 * 20e-6
        );
        assert!(text.contains(&sum), "{text}");
        if std::path::Path::new("/proc/self/stat").exists() {
            assert!(text.contains("\nprocess_cpu_seconds_total "), "{text}");
            assert!(text.contains("\nprocess_resident_memory_bytes "), "{text}");
        }
    }
}
