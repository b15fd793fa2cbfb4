//! One producer socket (paced sender and in-order receiver) and one
//! subscriber socket.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::watch;
use tokio::time::Instant;

use super::client::{Client, Message};
use super::plan::Plan;
use super::stats::Samples;

#[derive(Default)]
/// What one producer socket saw.
pub struct SocketResult {
    pub latency: Samples,
    pub by_second: Vec<Samples>,
    pub lag: Samples,
    pub frames_sent: u64,
    pub samples_sent: u64,
    pub frames_answered: u64,
    pub samples_answered: u64,
    pub errors: u64,
    pub last_answer: Option<Instant>,
    pub failure: Option<String>,
}

/// Intended send time of frame `k` of a session starting at `start`.
fn intended(start: Instant, interval: Duration, k: usize) -> Instant {
    start + interval.mul_f64(k as f64)
}

/// Longest wait for an answer before the socket is declared stuck.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(30);
/// Longest wait for the server's close frame at the end.
const CLOSE_TIMEOUT: Duration = Duration::from_secs(2);

/// Streams the plan's frames on one socket and reads the answers in order.
/// One task does both, without splitting the socket: a paced frame is sent
/// at its intended time (one timer, reset per frame) and latency counts from
/// that time; unpaced, up to `window` frames are in flight.
pub async fn produce(
    mut ws: Client,
    plan: Arc<Plan>,
    run_start: Instant,
    start: Instant,
    end: Instant,
    window: usize,
) -> SocketResult {
    let mut r = SocketResult::default();
    let mut lag = Samples::default();
    // Intended send times of the frames sent and not yet answered.
    let mut dues: VecDeque<Instant> = VecDeque::with_capacity(window.max(4));
    let (mut next, mut answered) = (0usize, 0usize);
    let window = window.max(1);
    let first = plan.interval.map_or(start, |iv| intended(start, iv, 0));
    let mut tick = std::pin::pin!(tokio::time::sleep_until(first));
    // Re-armed only when it fires: no timer operation per answer.
    let mut last_progress = Instant::now();
    let mut stuck = std::pin::pin!(tokio::time::sleep_until(last_progress + ANSWER_TIMEOUT));
    loop {
        let more = next < plan.frames.len();
        let may_send = more
            && match plan.interval {
                Some(_) => true,
                None => dues.len() < window && Instant::now() < end,
            };
        if !may_send && dues.is_empty() {
            break;
        }
        let paced = plan.interval.is_some();
        let send_due = tokio::select! {
            biased;
            msg = ws.next(), if !dues.is_empty() => {
                let text = match msg {
                    Ok(Some(Message::Text(t))) => t,
                    Ok(Some(Message::Close)) => {
                        r.failure = Some("closed by the server".into());
                        break;
                    }
                    Ok(None) => {
                        r.failure = Some("socket closed".into());
                        break;
                    }
                    Err(e) => {
                        r.failure = Some(format!("receive: {e:#}"));
                        break;
                    }
                };
                let now = Instant::now();
                let due = dues.pop_front().expect("an answer is awaited");
                let latency = now.saturating_duration_since(due);
                r.latency.push(latency);
                let second = due.saturating_duration_since(run_start).as_secs() as usize;
                if r.by_second.len() <= second {
                    r.by_second.resize_with(second + 1, Samples::default);
                }
                r.by_second[second].push(latency);
                r.frames_answered += 1;
                if text.starts_with(b"{\"error\"") {
                    r.errors += 1;
                } else {
                    r.samples_answered += plan.sizes[answered];
                }
                answered += 1;
                r.last_answer = Some(now);
                last_progress = now;
                None
            }
            () = &mut stuck, if !dues.is_empty() => {
                if last_progress.elapsed() >= ANSWER_TIMEOUT {
                    r.failure = Some("no answer for 30 s".into());
                    break;
                }
                stuck.as_mut().reset(last_progress + ANSWER_TIMEOUT);
                None
            }
            () = &mut tick, if may_send && paced => Some(intended(start, plan.interval.unwrap_or_default(), next)),
            () = std::future::ready(()), if may_send && !paced => Some(Instant::now()),
        };
        let Some(due) = send_due else { continue };
        lag.push(Instant::now().saturating_duration_since(due));
        if dues.is_empty() {
            last_progress = Instant::now();
        }
        dues.push_back(due);
        if let Err(e) = ws.send(&plan.frames[next]).await {
            r.failure = Some(format!("send: {e:#}"));
            break;
        }
        r.frames_sent += 1;
        r.samples_sent += plan.sizes[next];
        next += 1;
        if let Some(iv) = plan.interval
            && next < plan.frames.len()
        {
            tick.as_mut().reset(intended(start, iv, next));
        }
    }
    if r.failure.is_none() {
        let _ = tokio::time::timeout(CLOSE_TIMEOUT, ws.close()).await;
    }
    r.lag = lag;
    r
}

/// What one subscriber saw.
pub struct SubscriberResult {
    pub received: u64,
    pub lagged: u64,
    pub in_order: bool,
    pub latency: Samples,
}

/// The `t` of an estimate (`{"t": ...` first, as the server writes it), or the
/// `n` of `{"lagged": n}`, without parsing the whole object.
fn leading_number(text: &str) -> (f64, Option<u64>) {
    let number = |rest: &str| {
        let end = rest.find([',', '}']).unwrap_or(rest.len());
        rest[..end].trim().to_string()
    };
    if let Some(rest) = text.strip_prefix("{\"lagged\":") {
        return (f64::NAN, number(rest).parse().ok());
    }
    if let Some(rest) = text.strip_prefix("{\"t\":") {
        return (number(rest).parse().unwrap_or(f64::NAN), None);
    }
    let v: serde_json::Value = serde_json::from_str(text).unwrap_or_default();
    match v.get("lagged").and_then(|n| n.as_u64()) {
        Some(n) => (f64::NAN, Some(n)),
        None => (
            v.get("t").and_then(|t| t.as_f64()).unwrap_or(f64::NAN),
            None,
        ),
    }
}

/// Reads estimates until `expected` or the stop signal.
pub async fn subscribe(
    mut ws: Client,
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
        let Ok(Some(Message::Text(text))) = msg else {
            break;
        };
        let now = Instant::now();
        let (t, lagged) = leading_number(std::str::from_utf8(text).unwrap_or_default());
        if let Some(n) = lagged {
            r.lagged += n;
            index += n;
            continue;
        }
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
    let _ = tokio::time::timeout(CLOSE_TIMEOUT, ws.close()).await;
    r
}

#[cfg(test)]
mod tests {
    use super::leading_number;

    #[test]
    fn reads_t_and_lagged() {
        assert_eq!(leading_number(r#"{"t":0.25,"centre":[1]}"#), (0.25, None));
        assert_eq!(leading_number(r#"{"lagged":7}"#).1, Some(7));
        assert_eq!(leading_number(r#"{"centre":[1],"t":2}"#), (2.0, None));
        assert!(leading_number("nonsense").0.is_nan());
    }
}
