//! The report of a run, and its text form.

use serde::Serialize;

use super::LoadArgs;
use super::answer::Encoding;
use super::server_metrics::ServerLatency;
use super::stats::Summary;

/// What the subscribers saw.
#[derive(Debug, Serialize)]
pub struct SubscriberReport {
    /// Subscribers.
    pub count: usize,
    /// Estimates each should have received.
    pub expected: u64,
    /// Subscribers that received every estimate, in order, and no `lagged`.
    pub complete: usize,
    /// Fewest estimates one subscriber received.
    pub min_received: u64,
    /// Estimates reported missed (`lagged`), all subscribers together.
    pub lagged: u64,
    /// Intended send time of the sample to the estimate's arrival (paced runs).
    pub latency: Summary,
}

/// The result of a run.
#[derive(Debug, Serialize)]
pub struct Report {
    /// Sessions.
    pub sessions: usize,
    /// Samples per second per session (0: unpaced).
    pub rate: f64,
    /// Samples per frame.
    pub batch: usize,
    /// Identification on.
    pub identification: bool,
    /// The producers' encoding (`--encoding`).
    pub encoding: Encoding,
    /// The Estimate fields asked for (`--fields`): a list, or "all".
    pub fields: String,
    /// Samples sent.
    pub samples_sent: u64,
    /// Frames sent.
    pub frames_sent: u64,
    /// Samples answered with an estimate.
    pub samples_answered: u64,
    /// First send to last answer, s.
    pub elapsed: f64,
    /// Answered samples per second.
    pub throughput: f64,
    /// Error frames received.
    pub error_frames: u64,
    /// Answers neither an error frame nor estimates of the frame's shape
    /// and encoding, or with other fields than asked for.
    pub unexpected_answers: u64,
    /// Why: the first unexpected answer of each socket that had one.
    pub unexpected: Vec<String>,
    /// Mean payload of an answer, bytes.
    pub answer_bytes: f64,
    /// Frames sent but never answered.
    pub missing_frames: u64,
    /// Connection problems.
    pub failures: Vec<String>,
    /// Intended send time to answer received, per frame.
    pub latency: Summary,
    /// Actual minus intended send time, per frame.
    pub send_lag: Summary,
    /// Latency of the frames intended in each second of the run.
    pub timeline: Vec<Summary>,
    /// The server's own frame latency (read to answer written) over the run.
    pub server: Option<ServerLatency>,
    /// Where the CPU went (Linux `/proc`; the server's share from its
    /// `/metrics`).
    pub cpu: Option<CpuUse>,
    /// Subscribers (with `--subscribers`).
    pub subscribers: Option<SubscriberReport>,
    /// In-process `replay` rate of the same samples (unpaced runs), samples/s.
    pub replay_rate: Option<f64>,
    /// This machine's speed beside the run.
    pub reference: Option<Reference>,
}

/// What one sample costs in process (estimator step and Estimate JSON, no
/// I/O), µs, timed just before and just after the run: the machine's speed
/// at the time, by which runs of different hours compare.
#[derive(Clone, Debug, Serialize)]
pub struct Reference {
    /// Before the run, µs per sample.
    pub before_us: f64,
    /// After the run, µs per sample.
    pub after_us: f64,
}

impl Report {
    /// Whether the run had no error of any kind.
    pub fn clean(&self) -> bool {
        self.error_frames == 0
            && self.unexpected_answers == 0
            && self.missing_frames == 0
            && self.failures.is_empty()
            && self
                .subscribers
                .as_ref()
                .is_none_or(|s| s.complete == s.count)
    }
}

/// CPU spent during the run, per frame answered and in cores.
#[derive(Clone, Debug, Serialize)]
pub struct CpuUse {
    pub generator_us_per_frame: f64,
    pub generator_cores: f64,
    pub server_us_per_frame: Option<f64>,
    pub server_cores: Option<f64>,
    /// Busy share of this machine's cores (every process on it).
    pub machine_busy: Option<f64>,
    /// Cores of this machine.
    pub cores: usize,
    /// The generator's scheduling policy (`normal`, `SCHED_FIFO 1`, ...).
    pub generator_scheduling: Option<String>,
}

/// What the generator's scheduling means for the latency it reports.
fn scheduling_note(policy: &str) -> &'static str {
    if crate::service::ops::process::is_realtime(policy) {
        "it runs as soon as it is due, so its own waits for a core are not in the latency"
    } else {
        "it shares the cores with the server, and its waits for one count in the latency \
         (send lag shows them; `chrt -f 1 sved load ...` leaves them out)"
    }
}

/// Prints the report as text.
pub fn print(a: &LoadArgs, r: &Report) {
    let pace = if r.rate > 0.0 {
        format!("{} samples/s each", r.rate)
    } else {
        format!("unpaced ({} frames in flight)", a.window)
    };
    println!(
        "sved load -> {}: {} session(s), {pace}, batch {}, {} s, identification {}, encoding {}, fields {}",
        a.url,
        r.sessions,
        r.batch,
        a.duration,
        if r.identification { "on" } else { "off" },
        r.encoding.name(),
        r.fields
    );
    println!(
        "  sent       {} samples in {} frames",
        r.samples_sent, r.frames_sent
    );
    println!(
        "  answered   {} samples in {:.2} s: {:.0} samples/s; {} error frames, {} unanswered frames, {} failures",
        r.samples_answered,
        r.elapsed,
        r.throughput,
        r.error_frames,
        r.missing_frames,
        r.failures.len()
    );
    for f in r.failures.iter().take(5) {
        println!("    failure: {f}");
    }
    if r.unexpected_answers > 0 {
        println!("  unexpected {} answers", r.unexpected_answers);
        for why in r.unexpected.iter().take(5) {
            println!("    unexpected: {why}");
        }
    }
    println!("  answers    {:.0} bytes each on average", r.answer_bytes);
    println!("  latency    (intended send -> answer)  {}", r.latency);
    println!("  send lag   (actual - intended send)   {}", r.send_lag);
    if let Some(s) = &r.server {
        println!(
            "  server     (frame read -> answer written, {} frames)  p50 <= {} ms  p99 <= {} ms",
            s.frames, s.p50, s.p99
        );
    }
    if let Some(c) = &r.cpu {
        let server = match (c.server_us_per_frame, c.server_cores) {
            (Some(f), Some(n)) => format!("server {f:.1} µs/frame ({n:.2} cores), "),
            _ => String::new(),
        };
        let machine = c
            .machine_busy
            .map(|b| format!("; this machine {:.0} % busy ({} cores)", b * 100.0, c.cores))
            .unwrap_or_default();
        println!(
            "  cpu        {server}generator {:.1} µs/frame ({:.2} cores){machine}",
            c.generator_us_per_frame, c.generator_cores
        );
        if let Some(policy) = &c.generator_scheduling {
            println!(
                "  scheduling generator {policy}: {}",
                scheduling_note(policy)
            );
        }
    }
    if a.timeline {
        for (i, s) in r.timeline.iter().enumerate() {
            println!("    second {i:>3}: {s}");
        }
    }
    if let Some(s) = &r.subscribers {
        println!(
            "  subscribers {}: {} got all {} estimates in order (fewest {}), {} lagged",
            s.count, s.complete, s.expected, s.min_received, s.lagged
        );
        if r.rate > 0.0 {
            println!(
                "  subscriber latency (intended send -> estimate)  {}",
                s.latency
            );
        }
    }
    if let Some(m) = &r.reference {
        println!(
            "  machine    in-process step + estimate JSON {:.2} µs/sample before the run, {:.2} after: \
             this machine's speed at the time (it varies by hour; compare runs by it)",
            m.before_us, m.after_us
        );
    }
    if let Some(rr) = r.replay_rate {
        println!(
            "  in-process replay of the same samples: {rr:.0} samples/s; service / replay = {:.2}",
            r.throughput / rr
        );
    }
}
