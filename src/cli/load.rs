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

mod http;
mod server_metrics;
mod stats;

use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;
use futures_util::{SinkExt, StreamExt};
use serde::Serialize;
use tokio::sync::{Semaphore, mpsc, watch};
use tokio::time::Instant;
use tokio_tungstenite::tungstenite::protocol::WebSocketConfig;
use tokio_tungstenite::tungstenite::{Message, Utf8Bytes};

use crate::core::simulation::{Simulation, SimulationConfig};
use crate::wire::{Control, Sample};
use http::{Target, request};
use server_metrics::ServerLatency;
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
    /// Worker threads of the generator (0: one per core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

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
    /// Subscribers (with `--subscribers`).
    pub subscribers: Option<SubscriberReport>,
    /// In-process `replay` rate of the same samples (unpaced runs), samples/s.
    pub replay_rate: Option<f64>,
}

impl Report {
    /// Whether the run had no error of any kind.
    pub fn clean(&self) -> bool {
        self.error_frames == 0
            && self.missing_frames == 0
            && self.failures.is_empty()
            && self
                .subscribers
                .as_ref()
                .is_none_or(|s| s.complete == s.count)
    }
}

/// The frames of a run, shared by every session.
struct Plan {
    frames: Vec<Utf8Bytes>,
    sizes: Vec<u64>,
    /// Frame period (paced), or None (unpaced).
    interval: Option<Duration>,
    samples: Vec<Sample>,
}

fn model_json(identification: bool) -> serde_json::Value {
    if identification {
        let v = SimulationConfig::default().matched_measurement_noise();
        serde_json::json!({"kind": "hts",
            "identification": {"measurement_noise": [[v[0], 0.0], [0.0, v[1]]]}})
    } else {
        serde_json::json!({"kind": "hts"})
    }
}

fn plan(a: &LoadArgs) -> Result<Plan> {
    let n = if a.rate > 0.0 {
        (a.rate * a.duration).ceil() as usize
    } else {
        a.samples
    };
    if n == 0 {
        bail!("no sample to send: raise --rate, --duration or --samples");
    }
    let config = SimulationConfig {
        duration: (n as f64 + 1.0) * 0.01,
        ..SimulationConfig::default()
    };
    let samples: Vec<Sample> = Simulation::new(config)
        .take(n)
        .map(|s| Sample {
            t: s.t,
            y: Some(vec![Some(s.y[0]), Some(s.y[1])]),
            u: Some(Control(vec![s.u])),
        })
        .collect();
    if samples.len() < n {
        bail!("the simulation stopped after {} samples", samples.len());
    }
    let mut frames = Vec::new();
    let mut sizes = Vec::new();
    for chunk in samples.chunks(a.batch) {
        let text = if a.batch == 1 {
            serde_json::to_string(&chunk[0])?
        } else {
            serde_json::to_string(chunk)?
        };
        frames.push(Utf8Bytes::from(text));
        sizes.push(chunk.len() as u64);
    }
    let interval = (a.rate > 0.0).then(|| Duration::from_secs_f64(a.batch as f64 / a.rate));
    Ok(Plan {
        frames,
        sizes,
        interval,
        samples,
    })
}

fn replay_rate(p: &Plan, identification: bool) -> Result<f64> {
    let spec: crate::wire::ModelSpec = serde_json::from_value(model_json(identification))?;
    let model = spec.validate()?;
    let mut input = Vec::new();
    for s in &p.samples {
        serde_json::to_writer(&mut input, s)?;
        input.push(b'\n');
    }
    let start = std::time::Instant::now();
    let n = super::replay::replay(&model, &input[..], std::io::sink())?;
    Ok(n as f64 / start.elapsed().as_secs_f64())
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

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn connect(url: String) -> Result<Ws> {
    // A small read buffer: tungstenite zero-fills all of it before each read.
    let config = WebSocketConfig::default().read_buffer_size(8 << 10);
    let (ws, _) = tokio_tungstenite::connect_async_with_config(&url, Some(config), true)
        .await
        .with_context(|| format!("connecting {url}"))?;
    Ok(ws)
}

#[derive(Default)]
struct SocketResult {
    latency: Samples,
    by_second: Vec<Samples>,
    lag: Samples,
    frames_sent: u64,
    samples_sent: u64,
    frames_answered: u64,
    samples_answered: u64,
    errors: u64,
    last_answer: Option<Instant>,
    failure: Option<String>,
}

/// Intended send time of frame `k` of a session starting at `start`.
fn intended(start: Instant, interval: Duration, k: usize) -> Instant {
    start + interval.mul_f64(k as f64)
}

async fn produce(
    ws: Ws,
    plan: Arc<Plan>,
    run_start: Instant,
    start: Instant,
    end: Instant,
    window: usize,
) -> SocketResult {
    let (mut tx, mut rx) = ws.split();
    let (times_tx, mut times_rx) = mpsc::unbounded_channel::<Instant>();
    let permits = Arc::new(Semaphore::new(window.max(1)));
    let sender = {
        let plan = plan.clone();
        let permits = permits.clone();
        async move {
            let mut lag = Samples::default();
            let (mut frames, mut samples) = (0u64, 0u64);
            for (k, frame) in plan.frames.iter().enumerate() {
                let due = match plan.interval {
                    Some(iv) => {
                        let due = intended(start, iv, k);
                        tokio::time::sleep_until(due).await;
                        due
                    }
                    None => {
                        if Instant::now() >= end {
                            break;
                        }
                        match permits.acquire().await {
                            Ok(p) => p.forget(),
                            Err(_) => break,
                        }
                        Instant::now()
                    }
                };
                lag.push(Instant::now().saturating_duration_since(due));
                if times_tx.send(due).is_err() {
                    break;
                }
                if let Err(e) = tx.send(Message::Text(frame.clone())).await {
                    return (lag, frames, samples, Some(format!("send: {e}")), tx);
                }
                frames += 1;
                samples += plan.sizes[k];
            }
            (lag, frames, samples, None, tx)
        }
    };
    let receiver = async {
        let mut r = SocketResult::default();
        let mut k = 0usize;
        while let Some(due) = times_rx.recv().await {
            let msg = match tokio::time::timeout(Duration::from_secs(30), rx.next()).await {
                Err(_) => {
                    r.failure = Some("no answer for 30 s".into());
                    break;
                }
                Ok(None) => {
                    r.failure = Some("socket closed".into());
                    break;
                }
                Ok(Some(Err(e))) => {
                    r.failure = Some(format!("receive: {e}"));
                    break;
                }
                Ok(Some(Ok(m))) => m,
            };
            let now = Instant::now();
            match msg {
                Message::Text(t) => {
                    let latency = now.saturating_duration_since(due);
                    r.latency.push(latency);
                    let second = due.saturating_duration_since(run_start).as_secs() as usize;
                    if r.by_second.len() <= second {
                        r.by_second.resize_with(second + 1, Samples::default);
                    }
                    r.by_second[second].push(latency);
                    r.frames_answered += 1;
                    if t.as_str().starts_with("{\"error\"") {
                        r.errors += 1;
                    } else {
                        r.samples_answered += plan.sizes[k];
                    }
                    r.last_answer = Some(now);
                    k += 1;
                    permits.add_permits(1);
                }
                Message::Close(_) => {
                    r.failure = Some("closed by the server".into());
                    break;
                }
                _ => {}
            }
        }
        // Unblock a sender waiting for a window slot.
        permits.close();
        r
    };
    let ((lag, frames, samples, send_failure, mut tx), mut r) = tokio::join!(sender, receiver);
    let _ = tx.close().await;
    r.lag = lag;
    r.frames_sent = frames;
    r.samples_sent = samples;
    if r.failure.is_none() {
        r.failure = send_failure;
    }
    r
}

struct SubscriberResult {
    received: u64,
    lagged: u64,
    in_order: bool,
    latency: Samples,
}

async fn subscribe(
    mut ws: Ws,
    plan: Arc<Plan>,
    start: Instant,
    expected: u64,
    mut stop: watch::Receiver<bool>,
) -> SubscriberResult {
    let batch = plan.sizes.first().copied().unwrap_or(1).max(1);
    let mut r = SubscriberResult {
        received: 0,
        lagged: 0,
        in_order: true,
        latency: Samples::default(),
    };
    let mut index = 0u64;
    let mut last_t = f64::NEG_INFINITY;
    while index < expected {
        let msg = tokio::select! {
            m = ws.next() => m,
            _ = stop.changed() => break,
        };
        let Some(Ok(Message::Text(text))) = msg else {
            if matches!(msg, Some(Ok(_))) {
                continue;
            }
            break;
        };
        let now = Instant::now();
        let v: serde_json::Value = serde_json::from_str(text.as_str()).unwrap_or_default();
        if let Some(n) = v.get("lagged").and_then(|n| n.as_u64()) {
            r.lagged += n;
            index += n;
            continue;
        }
        let t = v.get("t").and_then(|t| t.as_f64()).unwrap_or(f64::NAN);
        if t.is_nan() || t < last_t {
            r.in_order = false;
        }
        last_t = t;
        if let Some(iv) = plan.interval {
            let due = intended(start, iv, (index / batch) as usize);
            r.latency.push(now.saturating_duration_since(due));
        }
        r.received += 1;
        index += 1;
    }
    let _ = ws.close(None).await;
    r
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
        let url = target.ws(&format!(
            "/v1/sessions/{}/subscribe?x=1{}",
            sessions[0].id,
            key_query(a)
        ));
        subscriber_sockets = futures_util::stream::iter(0..a.subscribers)
            .map(|_| connect(url.clone()))
            .buffer_unordered(32)
            .collect::<Vec<_>>()
            .await
            .into_iter()
            .collect::<Result<_>>()?;
    }
    let producers: Vec<Ws> = futures_util::stream::iter(&sessions)
        .map(|s| {
            connect(target.ws(&format!(
                "/v1/sessions/{}/stream?token={}{}",
                s.id,
                s.token,
                key_query(a)
            )))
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

fn print(a: &LoadArgs, r: &Report) {
    let pace = if r.rate > 0.0 {
        format!("{} samples/s each", r.rate)
    } else {
        format!("unpaced ({} frames in flight)", a.window)
    };
    println!(
        "sved load -> {}: {} session(s), {pace}, batch {}, {} s, identification {}",
        a.url,
        r.sessions,
        r.batch,
        a.duration,
        if r.identification { "on" } else { "off" }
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
    println!("  latency    (intended send -> answer)  {}", r.latency);
    println!("  send lag   (actual - intended send)   {}", r.send_lag);
    if let Some(s) = &r.server {
        println!(
            "  server     (frame read -> answer written, {} frames)  p50 <= {} ms  p99 <= {} ms",
            s.frames, s.p50, s.p99
        );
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
    if let Some(rr) = r.replay_rate {
        println!(
            "  in-process replay of the same samples: {rr:.0} samples/s; service / replay = {:.2}",
            r.throughput / rr
        );
    }
}

/// Runs `sved load`.
pub fn command(a: LoadArgs) -> Result<()> {
    let mut builder = tokio::runtime::Builder::new_multi_thread();
    if a.threads > 0 {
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
        print(&a, &report);
    }
    if !report.clean() {
        bail!("the run had errors");
    }
    Ok(())
}
