//! `sved load`: a load generator for the service. It opens N HTS sessions,
//! streams pre-generated simulator samples to each over a producer WebSocket
//! at a given rate, and reports throughput and latency percentiles.
//!
//! Frames are scheduled at their intended send times and latency is measured
//! from the intended time, not the actual one (no coordinated omission); the
//! generator's own send lag (actual minus intended) is reported beside it, so a
//! tail caused by the machine's timers is told apart from one caused by the
//! server. With `--subscribers S`, S consumers on the first session check that
//! each of them receives every estimate. With `--fields` and `--encoding
//! cbor`, the producers ask for a selection of the Estimate's fields and for
//! CBOR in binary frames, both ways; the answers are checked for either.

mod answer;
mod client;
mod driver;
mod http;
mod plan;
mod report;
mod server_metrics;
mod stats;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use futures_util::StreamExt;

pub use answer::Encoding;
use client::connect;
use driver::{Conn, Run, Shard, ShardResults, SocketResult, SubscriberResult, drive};
use http::{Target, request};
use plan::{Plan, model_json, plan, reference_cost, replay_rate};
pub use report::{CpuUse, Reference, Report, SubscriberReport};
use server_metrics::ServerLatency;

use crate::service::ops::process;
use crate::wire::fields::Fields;
use crate::wire::websocket::Reader;
use stats::{Samples, Summary};

/// Arguments of `sved load`.
#[derive(Args, Debug, Clone)]
pub struct LoadArgs {
    /// The server: http://HOST:PORT, or unix:PATH (`sved serve --listen unix:PATH`).
    #[arg(long, env = "SVED_URL", default_value = "http://127.0.0.1:8080")]
    pub url: String,
    /// Sessions, one producer socket each.
    #[arg(long, default_value_t = 1)]
    pub sessions: usize,
    /// Samples per second per session; 0 = as fast as answers come
    /// (`--window` frames in flight per socket).
    #[arg(long, default_value_t = 100.0)]
    pub rate: f64,
    /// Samples per frame (1: a bare Sample per frame; more: an array).
    #[arg(long, default_value_t = 1)]
    pub batch: usize,
    /// Length of the run, s.
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// Subscribers on the first session; each must receive every estimate.
    #[arg(long, default_value_t = 0)]
    pub subscribers: usize,
    /// Frames in flight per socket at `--rate 0`.
    #[arg(long, default_value_t = 2)]
    pub window: usize,
    /// Samples per session at `--rate 0` (the run also stops after `--duration`).
    #[arg(long, default_value_t = 300_000)]
    pub samples: usize,
    /// Sessions without online identification.
    #[arg(long)]
    pub no_identification: bool,
    /// The server's API key, if it requires one.
    #[arg(long, env = "SVED_API_KEY", hide_env_values = true)]
    pub api_key: Option<String>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Leave the sessions on the server at the end.
    #[arg(long)]
    pub keep: bool,
    /// Also print latency percentiles for each second of the run.
    #[arg(long)]
    pub timeline: bool,
    /// Threads driving the sockets, each a share of them (0: one per core).
    /// One leaves the most CPU to a server on the same machine.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Paced runs: read answers and send frames every TICK ms, so that the
    /// generator wakes once per tick rather than once per answer (latency is
    /// overstated by at most one tick); 0 wakes on each answer.
    #[arg(long, default_value_t = 1.0)]
    pub tick: f64,
    /// The Estimate fields the producers ask for (`?fields=LIST` on their
    /// sockets), comma-separated, e.g. `t,centre,bounds,realizable,verifiable`;
    /// every field when not given.
    #[arg(long, value_name = "LIST")]
    pub fields: Option<String>,
    /// The producers' encoding, both ways: `json` (text frames) or `cbor`
    /// (`?encoding=cbor`: samples and estimates as CBOR in binary frames).
    #[arg(long, value_enum, default_value_t = Encoding::Json)]
    pub encoding: Encoding,
}

struct Session {
    id: String,
    token: String,
}

fn key_headers(a: &LoadArgs) -> Vec<(&str, &str)> {
    a.api_key
        .as_deref()
        .map(|k| vec![("X-Api-Key", k)])
        .unwrap_or_default()
}

fn key_query(a: &LoadArgs) -> String {
    a.api_key
        .as_ref()
        .map(|k| format!("&api_key={k}"))
        .unwrap_or_default()
}

async fn create_session(a: &LoadArgs, t: &Target, body: &str) -> Result<Session> {
    let (status, text) = request(t, "POST", "/v1/sessions", &key_headers(a), body).await?;
    if status != 201 {
        bail!("creating a session: {status} {text}");
    }
    let v: serde_json::Value = serde_json::from_str(&text)?;
    Ok(Session {
        id: v["id"].as_str().context("no id")?.to_string(),
        token: v["token"].as_str().context("no token")?.to_string(),
    })
}

/// A point of the run: (wall time, own CPU seconds, machine (busy, total)).
type CpuMark = (Instant, Option<f64>, Option<(f64, f64)>);

/// Where the CPU went between two marks: per frame answered, in cores, and
/// the machine's busy share (with the server's CPU when it reports it).
fn cpu_use(
    start: Instant,
    before: CpuMark,
    after: CpuMark,
    frames: u64,
    server: Option<&ServerLatency>,
) -> Option<CpuUse> {
    // From the run's start (the lead-in before it is idle) to the drivers' end.
    let wall = after
        .0
        .saturating_duration_since(before.0.max(start))
        .as_secs_f64();
    let own = after.1? - before.1?;
    if wall <= 0.0 || frames == 0 {
        return None;
    }
    let per_frame = |cpu: f64| cpu / frames as f64 * 1e6;
    let server_cpu = server.and_then(|s| s.cpu_seconds);
    let machine_busy = match (before.2, after.2) {
        // Clamped: the kernel's idle and iowait counters may step back (a
        // machine all busy then reads a little over 1; CI saw it).
        (Some((b0, t0)), Some((b1, t1))) if t1 > t0 => {
            Some(((b1 - b0) / (t1 - t0)).clamp(0.0, 1.0))
        }
        _ => None,
    };
    Some(CpuUse {
        generator_us_per_frame: per_frame(own),
        generator_cores: own / wall,
        server_us_per_frame: server_cpu.map(per_frame),
        server_cores: server_cpu.map(|c| c / wall),
        machine_busy,
        cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
        generator_scheduling: process::scheduling(),
    })
}

/// Checks the flags' ranges, which clap does not.
fn check_args(a: &LoadArgs) -> Result<()> {
    if a.sessions == 0 || a.batch == 0 {
        bail!("--sessions and --batch must be at least 1");
    }
    if !(a.rate == 0.0 || (0.01..=1e7).contains(&a.rate)) {
        bail!("--rate must be 0 or in [0.01, 1e7] samples/s");
    }
    if !(a.duration > 0.0 && a.duration <= 86_400.0) {
        bail!("--duration must be in (0, 86400] s");
    }
    if !(0.0..=1000.0).contains(&a.tick) {
        bail!("--tick must be in [0, 1000] ms");
    }
    if a.threads > 1024 {
        bail!("--threads must be at most 1024");
    }
    if let Some(list) = &a.fields {
        Fields::parse(list).map_err(|e| anyhow::anyhow!("--{e}"))?;
    }
    Ok(())
}

/// A WebSocket opened by the runtime, before a driver thread takes it over.
type Socket = (http::Stream, Reader);

/// Every result of `futures`, or the first error once all have ended.
async fn all_ok<T>(futures: impl futures_util::Stream<Item = Result<T>>) -> Result<Vec<T>> {
    futures.collect::<Vec<_>>().await.into_iter().collect()
}

/// The CPU figures now.
fn cpu_mark() -> CpuMark {
    (Instant::now(), process::cpu_seconds(), process::machine())
}

/// One run of the load: its flags, the server and the frames to send.
struct Load<'a> {
    args: &'a LoadArgs,
    target: Target,
    identification: bool,
    plan: Arc<Plan>,
    /// In-process `replay` rate of the plan's samples (unpaced runs).
    replay: Option<f64>,
    /// In-process cost of a sample before the run, µs.
    reference_before: f64,
}

impl<'a> Load<'a> {
    /// Checks the flags and prepares the frames and the in-process figures.
    fn prepare(args: &'a LoadArgs) -> Result<Self> {
        check_args(args)?;
        let target = Target::parse(&args.url)?;
        let identification = !args.no_identification;
        let plan = Arc::new(plan(args)?);
        let replay = if plan.interval.is_none() {
            Some(replay_rate(&plan, identification)?)
        } else {
            None
        };
        let reference_before = reference_cost(&plan, identification)?;
        Ok(Self {
            args,
            target,
            identification,
            plan,
            replay,
            reference_before,
        })
    }

    /// Creates the `--sessions` sessions.
    async fn create_sessions(&self) -> Result<Vec<Session>> {
        let body = serde_json::json!({"model": model_json(self.identification), "label": "load"})
            .to_string();
        let creations =
            (0..self.args.sessions).map(|_| create_session(self.args, &self.target, &body));
        all_ok(futures_util::stream::iter(creations).buffer_unordered(32)).await
    }

    /// Opens the `--subscribers` sockets on the first session.
    async fn connect_subscribers(&self, first: &Session) -> Result<Vec<Socket>> {
        if self.args.subscribers == 0 {
            return Ok(Vec::new());
        }
        let path = format!(
            "/v1/sessions/{}/subscribe?x=1{}",
            first.id,
            key_query(self.args)
        );
        let opens = (0..self.args.subscribers).map(|_| connect(&self.target, &path, self.plan.key));
        all_ok(futures_util::stream::iter(opens).buffer_unordered(32)).await
    }

    /// The producers' `&fields=` and `&encoding=` (none for the defaults).
    fn render_query(&self) -> String {
        let mut q = String::new();
        if !self.plan.fields.is_all() {
            q.push_str(&format!("&fields={}", self.plan.fields));
        }
        if self.plan.encoding != Encoding::Json {
            q.push_str(&format!("&encoding={}", self.plan.encoding.name()));
        }
        q
    }

    /// Opens a producer socket on each session, in session order.
    async fn connect_producers(&self, sessions: &[Session]) -> Result<Vec<Socket>> {
        let render = self.render_query();
        let opens = sessions.iter().map(|s| {
            let path = format!(
                "/v1/sessions/{}/stream?token={}{}{render}",
                s.id,
                s.token,
                key_query(self.args)
            );
            async move { connect(&self.target, &path, self.plan.key).await }
        });
        all_ok(futures_util::stream::iter(opens).buffered(64)).await
    }

    /// Driver threads: `--threads` (0: one per core), no more than sockets.
    fn threads(&self) -> usize {
        match self.args.threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            t => t,
        }
        .min(self.args.sessions + self.args.subscribers)
    }

    /// Deals the sockets to `threads` shards. Sessions start staggered over
    /// one frame period, dealt round-robin to the shards (each keeps them in
    /// start order); session 0, the one subscribed to, is the first producer
    /// of shard 0.
    fn deal(
        &self,
        producers: Vec<Socket>,
        subscribers: Vec<Socket>,
        threads: usize,
        start: Instant,
    ) -> Result<Vec<Shard>> {
        let n = self.args.sessions;
        let mut shards: Vec<Shard> = (0..threads).map(|_| Shard::default()).collect();
        shards[0].first_session = n > 0;
        for (i, (stream, reader)) in producers.into_iter().enumerate() {
            let offset = self
                .plan
                .interval
                .map(|iv| iv.mul_f64(i as f64 / n as f64))
                .unwrap_or_default();
            shards[i % threads]
                .producers
                .push((Conn::new(stream, reader)?, start + offset));
        }
        for (i, (stream, reader)) in subscribers.into_iter().enumerate() {
            shards[(n + i) % threads]
                .subscribers
                .push(Conn::new(stream, reader)?);
        }
        Ok(shards)
    }

    /// What the shards share: the plan, the run's times and its counters.
    fn run_state(&self, start: Instant) -> Run {
        Run {
            plan: self.plan.clone(),
            start,
            end: start + Duration::from_secs_f64(self.args.duration),
            window: self.args.window.max(1),
            tick: Duration::from_secs_f64(self.args.tick / 1000.0),
            expected: self.plan.samples.len() as u64,
            first_answered: Arc::new(AtomicU64::new(u64::MAX)),
            producers_left: Arc::new(AtomicUsize::new(self.args.sessions)),
        }
    }

    /// Runs the sockets to the end and reports what they, the server and
    /// the CPU figures saw.
    async fn measure(&self, producers: Vec<Socket>, subscribers: Vec<Socket>) -> Result<Report> {
        let headers = key_headers(self.args);
        let before = server_metrics::scrape(&self.target, &headers).await.ok();
        let cpu_before = cpu_mark();
        let start = Instant::now() + Duration::from_millis(1000);
        let threads = self.threads();
        let shards = self.deal(producers, subscribers, threads, start)?;
        let outcomes = drive_shards(shards, self.run_state(start)).await?;
        let cpu_after = cpu_mark();
        let (producer_results, subscriber_results) =
            in_session_order(outcomes, self.args.sessions, threads);
        let first_session_answered = producer_results.first().map_or(0, |r| r.samples_answered);

        let mut report = self.empty_report();
        add_producers(&mut report, producer_results, start);
        if let (Some(b), Ok(after)) = (
            &before,
            server_metrics::scrape(&self.target, &headers).await,
        ) {
            report.server = Some(server_metrics::between(b, &after));
        }
        let frames = report.frames_sent - report.missing_frames;
        report.cpu = cpu_use(start, cpu_before, cpu_after, frames, report.server.as_ref());
        // Timed after the CPU marks, so that it is not in the run's figures.
        report.reference = Some(Reference {
            before_us: self.reference_before,
            after_us: reference_cost(&self.plan, self.identification)?,
        });
        report.subscribers = subscriber_report(subscriber_results, first_session_answered);
        Ok(report)
    }

    /// The report of this run before any socket's figures are in.
    fn empty_report(&self) -> Report {
        let a = self.args;
        Report {
            sessions: a.sessions,
            rate: a.rate,
            batch: a.batch,
            identification: self.identification,
            encoding: self.plan.encoding,
            fields: answer::list(self.plan.fields),
            samples_sent: 0,
            frames_sent: 0,
            samples_answered: 0,
            elapsed: 0.0,
            throughput: 0.0,
            error_frames: 0,
            unexpected_answers: 0,
            unexpected: Vec::new(),
            answer_bytes: 0.0,
            missing_frames: 0,
            failures: Vec::new(),
            latency: Summary::default(),
            send_lag: Summary::default(),
            timeline: Vec::new(),
            server: None,
            cpu: None,
            subscribers: None,
            replay_rate: self.replay,
            reference: None,
        }
    }

    /// Deletes the sessions (errors ignored: the report is what matters).
    async fn delete_sessions(&self, sessions: &[Session]) {
        for s in sessions {
            let auth = format!("Bearer {}", s.token);
            let mut h = key_headers(self.args);
            h.push(("Authorization", &auth));
            let path = format!("/v1/sessions/{}", s.id);
            let _ = request(&self.target, "DELETE", &path, &h, "").await;
        }
    }
}

/// Runs each shard on a thread of its own; their results in shard order.
async fn drive_shards(shards: Vec<Shard>, run: Run) -> Result<Vec<ShardResults>> {
    let run = Arc::new(run);
    tokio::task::spawn_blocking(move || {
        std::thread::scope(|scope| {
            let handles: Vec<_> = shards
                .into_iter()
                .map(|shard| {
                    let run = &run;
                    scope.spawn(move || drive(shard, run))
                })
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join()
                        .unwrap_or_else(|_| Err(anyhow::anyhow!("a driver thread panicked")))
                })
                .collect::<Result<Vec<_>>>()
        })
    })
    .await
    .context("driver threads")?
}

/// The shards' producer results back in session order (result i of shard j
/// is session i * threads + j), and all the subscribers' results.
fn in_session_order(
    outcomes: Vec<ShardResults>,
    sessions: usize,
    threads: usize,
) -> (Vec<SocketResult>, Vec<SubscriberResult>) {
    let mut producer_results = Vec::new();
    let mut subscriber_results = Vec::new();
    for (p, s) in outcomes {
        producer_results.push(p);
        subscriber_results.extend(s);
    }
    let ordered = (0..sessions)
        .map(|i| std::mem::take(&mut producer_results[i % threads][i / threads]))
        .collect();
    (ordered, subscriber_results)
}

/// Adds the producers' counts, latencies and failures into `report`.
fn add_producers(report: &mut Report, results: Vec<SocketResult>, start: Instant) {
    let mut latency = Samples::default();
    let mut lag = Samples::default();
    let mut by_second: Vec<Samples> = Vec::new();
    let mut last = start;
    let mut bytes = 0;
    let mut answers = 0;
    for r in results {
        latency.extend(r.latency);
        lag.extend(r.lag);
        if by_second.len() < r.by_second.len() {
            by_second.resize_with(r.by_second.len(), Samples::default);
        }
        for (all, mine) in by_second.iter_mut().zip(r.by_second) {
            all.extend(mine);
        }
        report.samples_sent += r.samples_sent;
        report.frames_sent += r.frames_sent;
        report.samples_answered += r.samples_answered;
        report.error_frames += r.errors;
        report.unexpected_answers += r.unexpected;
        report.unexpected.extend(r.unexpected_why);
        bytes += r.answer_bytes;
        answers += r.frames_answered;
        report.missing_frames += r.frames_sent.saturating_sub(r.frames_answered);
        if let Some(f) = r.failure {
            report.failures.push(f);
        }
        if let Some(l) = r.last_answer {
            last = last.max(l);
        }
    }
    report.answer_bytes = bytes as f64 / answers.max(1) as f64;
    report.elapsed = last.saturating_duration_since(start).as_secs_f64();
    report.throughput = report.samples_answered as f64 / report.elapsed.max(1e-9);
    report.latency = latency.summary();
    report.send_lag = lag.summary();
    report.timeline = by_second.iter_mut().map(Samples::summary).collect();
}

/// What the subscribers saw, each expected to receive `expected` estimates
/// (none without `--subscribers`).
fn subscriber_report(results: Vec<SubscriberResult>, expected: u64) -> Option<SubscriberReport> {
    if results.is_empty() {
        return None;
    }
    let mut sr = SubscriberReport {
        count: results.len(),
        expected,
        complete: 0,
        min_received: u64::MAX,
        lagged: 0,
        latency: Summary::default(),
    };
    let mut latency = Samples::default();
    for r in results {
        if r.received == sr.expected && r.lagged == 0 && r.in_order {
            sr.complete += 1;
        }
        sr.min_received = sr.min_received.min(r.received);
        sr.lagged += r.lagged;
        latency.extend(r.latency);
    }
    sr.latency = latency.summary();
    Some(sr)
}

/// Runs the load and returns its report.
pub async fn run(a: &LoadArgs) -> Result<Report> {
    let load = Load::prepare(a)?;
    let sessions = load.create_sessions().await?;
    let subscribers = load.connect_subscribers(&sessions[0]).await?;
    let producers = load.connect_producers(&sessions).await?;
    let report = load.measure(producers, subscribers).await?;
    if !a.keep {
        load.delete_sessions(&sessions).await;
    }
    Ok(report)
}

/// Runs `sved load`.
pub fn command(a: LoadArgs) -> Result<()> {
    // Set-up and the control requests only: the sockets are driven by
    // threads of their own (`driver`).
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    let report = runtime.block_on(run(&a))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        report::print(&a, &report);
    }
    if !report.clean() {
        bail!("the run had errors");
    }
    Ok(())
}
