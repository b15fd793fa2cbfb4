//! `sved load`: a load generator for the service. It opens N HTS sessions,
//! streams pre-generated simulator samples to each over a producer WebSocket
//! at a given rate, and reports throughput and latency percentiles.
//!
//! Frames are scheduled at their intended send times and latency is measured
//! from the intended time, not the actual one (no coordinated omission); the
//! generator's own send lag (actual minus intended) is reported beside it, so a
//! tail caused by the machine's timers is told apart from one caused by the
//! server. With `--subscribers S`, S consumers on the first session check that
//! each of them receives every estimate.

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

use client::connect;
use driver::{Conn, Run, Shard, drive};
use http::{Target, request};
use plan::{model_json, plan, reference_cost, replay_rate};
pub use report::{CpuUse, Reference, Report, SubscriberReport};
use server_metrics::ServerLatency;

use crate::service::ops::process;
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
        (Some((b0, t0)), Some((b1, t1))) if t1 > t0 => Some((b1 - b0) / (t1 - t0)),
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

/// Runs the load and returns its report.
pub async fn run(a: &LoadArgs) -> Result<Report> {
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
    let target = Target::parse(&a.url)?;
    let identification = !a.no_identification;
    let plan = Arc::new(plan(a)?);
    let replay = if plan.interval.is_none() {
        Some(replay_rate(&plan, identification)?)
    } else {
        None
    };
    let reference_before = reference_cost(&plan, identification)?;

    // Sessions, then sockets.
    let body =
        serde_json::json!({"model": model_json(identification), "label": "load"}).to_string();
    let sessions: Vec<Session> = futures_util::stream::iter(0..a.sessions)
        .map(|_| create_session(a, &target, &body))
        .buffer_unordered(32)
        .collect::<Vec<_>>()
        .await
        .into_iter()
        .collect::<Result<_>>()?;
    let mut subscriber_sockets = Vec::new();
    if a.subscribers > 0 {
        let path = format!(
            "/v1/sessions/{}/subscribe?x=1{}",
            sessions[0].id,
            key_query(a)
        );
        subscriber_sockets = futures_util::stream::iter(0..a.subscribers)
            .map(|_| connect(&target, &path, plan.key))
            .buffer_unordered(32)
            .collect::<Vec<_>>()
            .await
            .into_iter()
            .collect::<Result<_>>()?;
    }
    let producers: Vec<_> = futures_util::stream::iter(&sessions)
        .map(|s| {
            let path = format!(
                "/v1/sessions/{}/stream?token={}{}",
                s.id,
                s.token,
                key_query(a)
            );
            let (target, key) = (&target, plan.key);
            async move { connect(target, &path, key).await }
        })
        .buffered(64)
        .collect::<Vec<_>>()
        .await
        .into_iter()
        .collect::<Result<_>>()?;

    let before = server_metrics::scrape(&target, &key_headers(a)).await.ok();
    let cpu_before = (Instant::now(), process::cpu_seconds(), process::machine());
    // Sessions start staggered over one frame period, dealt round-robin to
    // the shards (each keeps them in start order).
    let start = Instant::now() + Duration::from_millis(1000);
    let end = start + Duration::from_secs_f64(a.duration);
    let n = a.sessions;
    let threads = match a.threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        t => t,
    }
    .min(n + a.subscribers);
    let mut shards: Vec<Shard> = (0..threads).map(|_| Shard::default()).collect();
    // Session 0, the one subscribed to, is the first producer of shard 0.
    shards[0].first_session = n > 0;
    for (i, (stream, reader)) in producers.into_iter().enumerate() {
        let offset = plan
            .interval
            .map(|iv| iv.mul_f64(i as f64 / n as f64))
            .unwrap_or_default();
        shards[i % threads]
            .producers
            .push((Conn::new(stream, reader)?, start + offset));
    }
    for (i, (stream, reader)) in subscriber_sockets.into_iter().enumerate() {
        shards[(n + i) % threads]
            .subscribers
            .push(Conn::new(stream, reader)?);
    }
    let run = Arc::new(Run {
        plan: plan.clone(),
        start,
        end,
        window: a.window.max(1),
        tick: Duration::from_secs_f64(a.tick / 1000.0),
        expected: plan.samples.len() as u64,
        first_answered: Arc::new(AtomicU64::new(u64::MAX)),
        producers_left: Arc::new(AtomicUsize::new(n)),
    });
    let outcomes = tokio::task::spawn_blocking(move || {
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
    .context("driver threads")??;
    let cpu_after = (Instant::now(), process::cpu_seconds(), process::machine());
    let mut producer_results = Vec::new();
    let mut subscriber_results = Vec::new();
    for (p, s) in outcomes {
        producer_results.push(p);
        subscriber_results.extend(s);
    }
    // Back in session order: result i of shard j is session i * threads + j.
    let mut ordered = Vec::with_capacity(n);
    for i in 0..n {
        ordered.push(std::mem::take(
            &mut producer_results[i % threads][i / threads],
        ));
    }

    let mut latency = Samples::default();
    let mut lag = Samples::default();
    let mut by_second: Vec<Samples> = Vec::new();
    let mut report = Report {
        sessions: n,
        rate: a.rate,
        batch: a.batch,
        identification,
        samples_sent: 0,
        frames_sent: 0,
        samples_answered: 0,
        elapsed: 0.0,
        throughput: 0.0,
        error_frames: 0,
        missing_frames: 0,
        failures: Vec::new(),
        latency: Summary::default(),
        send_lag: Summary::default(),
        timeline: Vec::new(),
        server: None,
        cpu: None,
        subscribers: None,
        replay_rate: replay,
        reference: None,
    };
    let mut last = start;
    let mut first_session_answered = 0;
    for (i, r) in ordered.into_iter().enumerate() {
        if i == 0 {
            first_session_answered = r.samples_answered;
        }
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
        report.missing_frames += r.frames_sent.saturating_sub(r.frames_answered);
        if let Some(f) = r.failure {
            report.failures.push(f);
        }
        if let Some(l) = r.last_answer {
            last = last.max(l);
        }
    }
    report.elapsed = last.saturating_duration_since(start).as_secs_f64();
    report.throughput = report.samples_answered as f64 / report.elapsed.max(1e-9);
    report.latency = latency.summary();
    report.send_lag = lag.summary();
    report.timeline = by_second.iter_mut().map(Samples::summary).collect();
    if let (Some(b), Ok(after)) = (
        &before,
        server_metrics::scrape(&target, &key_headers(a)).await,
    ) {
        report.server = Some(server_metrics::between(b, &after));
    }
    let frames = report.frames_sent - report.missing_frames;
    report.cpu = cpu_use(start, cpu_before, cpu_after, frames, report.server.as_ref());
    // Timed after the CPU marks, so that it is not in the run's figures.
    report.reference = Some(Reference {
        before_us: reference_before,
        after_us: reference_cost(&plan, identification)?,
    });

    if !subscriber_results.is_empty() {
        let mut sr = SubscriberReport {
            count: subscriber_results.len(),
            expected: first_session_answered,
            complete: 0,
            min_received: u64::MAX,
            lagged: 0,
            latency: Summary::default(),
        };
        let mut sub_latency = Samples::default();
        for r in subscriber_results {
            if r.received == sr.expected && r.lagged == 0 && r.in_order {
                sr.complete += 1;
            }
            sr.min_received = sr.min_received.min(r.received);
            sr.lagged += r.lagged;
            sub_latency.extend(r.latency);
        }
        sr.latency = sub_latency.summary();
        report.subscribers = Some(sr);
    }

    if !a.keep {
        for s in &sessions {
            let auth = format!("Bearer {}", s.token);
            let mut h = key_headers(a);
            h.push(("Authorization", &auth));
            let _ = request(&target, "DELETE", &format!("/v1/sessions/{}", s.id), &h, "").await;
        }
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
