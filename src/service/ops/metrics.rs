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
    resets: AtomicU64,
    model_changes: AtomicU64,
    gated: AtomicU64,
    late: AtomicU64,
    revised: AtomicU64,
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

    /// Counts a session's estimator reset (`POST .../reset`).
    pub fn reset_done(&self) {
        self.resets.fetch_add(1, Ordering::Relaxed);
    }

    /// Counts a session's model changed (`PUT .../model`).
    pub fn model_changed(&self) {
        self.model_changes.fetch_add(1, Ordering::Relaxed);
    }

    /// Counts samples whose measurement the outlier gate refused.
    pub fn gated(&self, n: u64) {
        self.gated.fetch_add(n, Ordering::Relaxed);
    }

    /// Counts late samples put in their place, and the estimates of later
    /// samples they revised.
    pub fn reordered(&self, late: u64, revised: u64) {
        self.late.fetch_add(late, Ordering::Relaxed);
        self.revised.fetch_add(revised, Ordering::Relaxed);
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
        self.render_samples(&mut o, sessions);
        self.render_latency(&mut o);
        self.render_sockets(&mut o);
        self.render_control(&mut o);
        self.render_answers(&mut o);
        render_process(&mut o);
        o
    }

    /// Sessions held and samples applied, by kind; a sample's processing time.
    fn render_samples(&self, o: &mut String, sessions: (usize, usize)) {
        family(o, "sved_sessions", "gauge", "Sessions held, by kind.");
        let _ = writeln!(o, "sved_sessions{{kind=\"estimator\"}} {}", sessions.0);
        let _ = writeln!(o, "sved_sessions{{kind=\"simulation\"}} {}", sessions.1);
        let name = "sved_samples_total";
        family(o, name, "counter", "Samples applied, by session kind.");
        for (k, c) in [
            ("estimator", &self.samples_estimator),
            ("simulation", &self.samples_simulation),
        ] {
            let _ = writeln!(o, "{name}{{kind=\"{k}\"}} {}", c.get());
        }
        let name = "sved_sample_processing_seconds";
        let help = "Time to step, describe and serialize one sample.";
        family(o, name, "histogram", help);
        self.processing.render(o, name, "");
    }

    /// Batch latency by transport, and the store's commit latency.
    fn render_latency(&self, o: &mut String) {
        let name = "sved_batch_latency_seconds";
        let help = "Batch received to its answer written, by transport.";
        family(o, name, "histogram", help);
        self.latency_http.render(o, name, "transport=\"http\"");
        self.latency_ws.render(o, name, "transport=\"websocket\"");
        let name = "sved_store_commit_seconds";
        let help = "Batch sent to the store to its group commit acknowledged.";
        family(o, name, "histogram", help);
        self.commit.render(o, name, "");
    }

    /// WebSockets open and opened, by role; estimates subscribers missed.
    fn render_sockets(&self, o: &mut String) {
        let (open, opened) = (
            "sved_websocket_connections",
            "sved_websocket_connections_total",
        );
        family(o, open, "gauge", "Open WebSockets, by role.");
        family(o, opened, "counter", "WebSockets opened, by role.");
        for (i, r) in ["producer", "subscriber"].iter().enumerate() {
            let (n, total) = (
                self.open[i].load(Ordering::Relaxed),
                self.opened[i].load(Ordering::Relaxed),
            );
            let _ = writeln!(o, "{open}{{role=\"{r}\"}} {n}");
            let _ = writeln!(o, "{opened}{{role=\"{r}\"}} {total}");
        }
        let name = "sved_lagged_messages_total";
        family(o, name, "counter", "Estimates subscribers missed.");
        let _ = writeln!(o, "{name} {}", self.lagged.load(Ordering::Relaxed));
    }

    /// Resets, model changes, gated and late samples of sessions.
    fn render_control(&self, o: &mut String) {
        for (name, help, n) in [
            (
                "sved_resets_total",
                "Session estimators reset.",
                &self.resets,
            ),
            (
                "sved_model_changes_total",
                "Session models changed.",
                &self.model_changes,
            ),
            (
                "sved_samples_gated_total",
                "Samples whose measurement the outlier gate refused (applied without y).",
                &self.gated,
            ),
            (
                "sved_samples_late_total",
                "Samples before a session's last one put in their place (reorder_window).",
                &self.late,
            ),
            (
                "sved_estimates_revised_total",
                "Estimates of later samples revised by a late sample.",
                &self.revised,
            ),
        ] {
            family(o, name, "counter", help);
            let _ = writeln!(o, "{name} {}", n.load(Ordering::Relaxed));
        }
    }

    /// Errors answered, by code; HTTP requests received.
    fn render_answers(&self, o: &mut String) {
        let name = "sved_errors_total";
        family(o, name, "counter", "Errors answered, by code.");
        for (c, n) in ErrorCode::ALL.iter().zip(&self.errors) {
            let (code, n) = (c.as_str(), n.load(Ordering::Relaxed));
            let _ = writeln!(o, "{name}{{code=\"{code}\"}} {n}");
        }
        let name = "sved_http_requests_total";
        family(o, name, "counter", "HTTP requests received.");
        let _ = writeln!(o, "{name} {}", self.requests.load(Ordering::Relaxed));
    }
}

/// The `# HELP` and `# TYPE` lines of a metric family.
fn family(o: &mut String, name: &str, kind: &str, help: &str) {
    let _ = writeln!(o, "# HELP {name} {help}");
    let _ = writeln!(o, "# TYPE {name} {kind}");
}

/// The server process's CPU time and resident memory, where the OS tells.
fn render_process(o: &mut String) {
    if let Some(cpu) = crate::service::ops::process::cpu_seconds() {
        let name = "process_cpu_seconds_total";
        family(
            o,
            name,
            "counter",
            "User and system CPU time of the server.",
        );
        let _ = writeln!(o, "{name} {cpu}");
    }
    if let Some(rss) = crate::service::ops::process::resident_bytes() {
        let name = "process_resident_memory_bytes";
        family(o, name, "gauge", "Resident memory of the server.");
        let _ = writeln!(o, "{name} {rss}");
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
        m.reset_done();
        m.model_changed();
        m.model_changed();
        let text = m.render((2, 1));
        assert!(text.contains("\nsved_resets_total 1\n"), "{text}");
        assert!(text.contains("\nsved_model_changes_total 2\n"), "{text}");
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
