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
mod http;
mod plan;
mod report;
mod server_metrics;
mod socket;
mod stats;

use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;
use futures_util::StreamExt;
use tokio::sync::watch;
use tokio::time::Instant;

use client::{Client, connect};
use http::{Target, request};
use plan::{model_json, plan, replay_rate};
pub use report::{Report, SubscriberReport};
use socket::{produce, subscribe};
use stats::{Samples, Summary};

/// Arguments of `sved load`.
#[derive(Args, Debug, Clone)]
pub struct LoadArgs {
    /// The server.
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
    /// Threads of the generator: 1 runs every socket on one thread (the
    /// leanest, leaving the other cores to the server); N > 1 a work-stealing
    /// runtime of N threads; 0 one thread per core.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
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
    let target = Target::parse(&a.url)?;
    let identification = !a.no_identification;
    let plan = Arc::new(plan(a)?);
    let replay = if plan.interval.is_none() {
        Some(replay_rate(&plan, identification)?)
    } else {
        None
    };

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
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut subscriber_sockets = Vec::new();
    if a.subscribers > 0 {
        let path = format!(
            "/v1/sessions/{}/subscribe?x=1{}",
            sessions[0].id,
            key_query(a)
        );
        subscriber_sockets = futures_util::stream::iter(0..a.subscribers)
            .map(|_| connect(&target.authority, &path, plan.key))
            .buffer_unordered(32)
            .collect::<Vec<_>>()
            .await
            .into_iter()
            .collect::<Result<_>>()?;
    }
    let producers: Vec<Client> = futures_util::stream::iter(&sessions)
        .map(|s| {
            let path = format!(
                "/v1/sessions/{}/stream?token={}{}",
                s.id,
                s.token,
                key_query(a)
            );
            let (authority, key) = (&target.authority, plan.key);
            async move { connect(authority, &path, key).await }
        })
        .buffered(64)
        .collect::<Vec<_>>()
        .await
        .into_iter()
        .collect::<Result<_>>()?;

    let before = server_metrics::scrape(&target, &key_headers(a)).await.ok();
    // Sessions start staggered over one frame period.
    let start = Instant::now() + Duration::from_millis(1000);
    let end = start + Duration::from_secs_f64(a.duration);
    let n = a.sessions;
    let subscriber_start = start;
    let expected = plan.samples.len() as u64;
    let subs: Vec<_> = subscriber_sockets
        .into_iter()
        .map(|ws| {
            tokio::spawn(subscribe(
                ws,
                plan.clone(),
                subscriber_start,
                expected,
                stop_rx.clone(),
            ))
        })
        .collect();
    let tasks: Vec<_> = producers
        .into_iter()
        .enumerate()
        .map(|(i, ws)| {
            let offset = plan
                .interval
                .map(|iv| iv.mul_f64(i as f64 / n as f64))
                .unwrap_or_default();
            tokio::spawn(produce(
                ws,
                plan.clone(),
                start,
                start + offset,
                end,
                a.window,
            ))
        })
        .collect();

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
        subscribers: None,
        replay_rate: replay,
    };
    let mut last = start;
    let mut first_session_answered = 0;
    for (i, t) in tasks.into_iter().enumerate() {
        let r = t.await.context("producer task")?;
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

    if !subs.is_empty() {
        // Estimates still in flight get a few seconds.
        let stopper = tokio::spawn(async move {
            tokio::time::sleep(Duration::from_secs(10)).await;
            let _ = stop_tx.send(true);
        });
        let count = subs.len();
        let mut sr = SubscriberReport {
            count,
            expected: first_session_answered,
            complete: 0,
            min_received: u64::MAX,
            lagged: 0,
            latency: Summary::default(),
        };
        let mut sub_latency = Samples::default();
        for s in subs {
            let r = s.await.context("subscriber task")?;
            if r.received == sr.expected && r.lagged == 0 && r.in_order {
                sr.complete += 1;
            }
            sr.min_received = sr.min_received.min(r.received);
            sr.lagged += r.lagged;
            sub_latency.extend(r.latency);
        }
        stopper.abort();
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
    let mut builder = if a.threads == 1 {
        tokio::runtime::Builder::new_current_thread()
    } else {
        tokio::runtime::Builder::new_multi_thread()
    };
    if a.threads > 1 {
        builder.worker_threads(a.threads);
    }
    let runtime = builder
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
