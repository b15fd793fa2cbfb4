//! Writes need the session's own token, in the header or as `?token=` (the
//! header wins), and nothing changes when they are refused; tokens are long,
//! random and distinct, and never shown again or logged.

use serde_json::Value;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::http::HeaderValue;

use super::{Cred, snapshot, with_captured_logs, ws_status};
use crate::support::{
    Server, code, config, linear_model, linear_samples, next_json, send_text, start,
};
use sved::wire::Sample;

/// Credentials a write of session A is refused with (A's token `a`, another
/// session's `b`): the status and the error code.
fn refused_credentials(a: &str, b: &str) -> Vec<(Cred, u16, &'static str)> {
    vec![
        (Cred::None, 401, "unauthorized"),
        (
            Cred::Header("Basic Zm9vOmJhcg==".into()),
            401,
            "unauthorized",
        ),
        (Cred::Header(format!("Basic {a}")), 401, "unauthorized"),
        (Cred::Header(format!("Token {a}")), 401, "unauthorized"),
        (Cred::Header("Bearer wrong".into()), 403, "forbidden"),
        (Cred::Header("Bearer ".into()), 401, "unauthorized"),
        (
            Cred::Header(format!("Bearer {}", &a[..63])),
            403,
            "forbidden",
        ),
        (
            Cred::Header(format!("Bearer {}", a.to_uppercase())),
            403,
            "forbidden",
        ),
        (Cred::Header(format!("Bearer {b}")), 403, "forbidden"),
        (Cred::Query("wrong".into()), 403, "forbidden"),
        (Cred::Query(String::new()), 403, "forbidden"),
        (Cred::Query(b.to_string()), 403, "forbidden"),
        // The header wins over the query: another session's bearer is refused
        // even with the right ?token=.
        (
            Cred::Both {
                header: format!("Bearer {b}"),
                query: a.to_string(),
            },
            403,
            "forbidden",
        ),
    ]
}

/// Every write of session `id` with `cred` (POST samples as JSON and as
/// NDJSON, DELETE, the producer stream) gets `status` and `want`.
async fn every_write_refused(s: &Server, id: &str, data: &[Sample], refusal: &(Cred, u16, &str)) {
    let (cred, status, want) = refusal;
    let samples_path = format!("/v1/sessions/{id}/samples");
    let session_path = format!("/v1/sessions/{id}");
    let stream_path = format!("/v1/sessions/{id}/stream");
    let r = cred
        .apply(s.http.post(s.url(&cred.path(&samples_path))))
        .json(data)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), *status, "POST samples with {cred:?}");
    let body: Value = r.json().await.unwrap();
    assert_eq!(code(&body), *want, "{cred:?}: {body}");
    let ndjson: String = data
        .iter()
        .map(|x| serde_json::to_string(x).unwrap() + "\n")
        .collect();
    let r = cred
        .apply(s.http.post(s.url(&cred.path(&samples_path))))
        .header("content-type", "application/x-ndjson")
        .body(ndjson)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), *status, "NDJSON samples with {cred:?}");
    let r = cred
        .apply(s.http.delete(s.url(&cred.path(&session_path))))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), *status, "DELETE with {cred:?}");
    let body: Value = r.json().await.unwrap();
    assert_eq!(code(&body), *want, "{cred:?}: {body}");
    assert_eq!(
        ws_status(s, &cred.path(&stream_path), cred.header()).await,
        Err((*status, want.to_string())),
        "stream with {cred:?}"
    );
}

/// The right token, every way it may be given, writes: the stream opens
/// with `?token=` and with a Bearer header (any case), a proxy's Basic
/// header does not hide `?token=`; `data[10..]` is applied.
async fn the_right_token_writes(s: &Server, id: &str, token: &str, data: &[Sample]) {
    let samples_path = format!("/v1/sessions/{id}/samples");
    let stream_path = format!("/v1/sessions/{id}/stream");
    assert_eq!(
        ws_status(s, &format!("{stream_path}?token={token}"), None).await,
        Ok(())
    );
    assert_eq!(
        ws_status(s, &stream_path, Some(format!("bearer {token}"))).await,
        Ok(())
    );
    let basic = Some("Basic Zm9vOmJhcg==".to_string());
    assert_eq!(
        ws_status(s, &format!("{stream_path}?token={token}"), basic.clone()).await,
        Ok(())
    );
    let mut req = s
        .ws_url(&format!("{stream_path}?token={token}"))
        .into_client_request()
        .unwrap();
    req.headers_mut().insert(
        "authorization",
        HeaderValue::from_str("Basic Zm9vOmJhcg==").unwrap(),
    );
    let (mut prod, _) = tokio_tungstenite::connect_async(req).await.unwrap();
    send_text(&mut prod, serde_json::to_string(&data[10]).unwrap()).await;
    assert_eq!(next_json(&mut prod).await["t"], data[10].t);
    prod.close(None).await.unwrap();
    let r = s
        .http
        .post(s.url(&format!("{samples_path}?token={token}")))
        .json(&data[11..])
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let (_, v) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(v["samples"], data.len());
}

/// Nothing the server answers about session `id` shows any of `tokens`.
async fn no_answer_shows_a_token(s: &Server, id: &str, tokens: &[&str]) {
    let session_path = format!("/v1/sessions/{id}");
    for path in [
        session_path.clone(),
        "/v1/sessions".into(),
        format!("{session_path}/estimates"),
        "/metrics".into(),
    ] {
        let text = s
            .http
            .get(s.url(&path))
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        assert!(tokens.iter().all(|t| !text.contains(t)), "{path}");
    }
}

/// A test of its own runtime, whose threads' logs are captured (see
/// [`with_captured_logs`]): hence `#[test]`.
#[test]
fn writes_need_the_sessions_own_token_and_refusals_change_nothing() {
    let mut tokens = Vec::new();
    let logs = with_captured_logs(async {
        let s = start(config()).await;
        let model = linear_model();
        let (a, token_a) = s.create(&model).await;
        let (_b, token_b) = s.create(&model).await;
        let data = linear_samples(20);
        let (st, _) = s.post_samples(&a, &token_a, &data[..10]).await;
        assert_eq!(st, 200);
        let before = snapshot(&s, &a).await;
        assert_eq!(before.0["samples"], 10);
        for refusal in &refused_credentials(&token_a, &token_b) {
            every_write_refused(&s, &a, &data[10..], refusal).await;
        }
        assert_eq!(
            snapshot(&s, &a).await,
            before,
            "refused writes changed nothing"
        );
        the_right_token_writes(&s, &a, &token_a, &data).await;
        no_answer_shows_a_token(&s, &a, &[&token_a, &token_b]).await;
        assert_eq!(s.delete(&a, &token_a).await, 204);
        let (st, _) = s.get_json(&format!("/v1/sessions/{a}")).await;
        assert_eq!(st, 404);
        s.stop().await;
        tokens = vec![token_a, token_b];
    });
    assert!(
        logs.contains("session created") && logs.contains("session deleted"),
        "the capture works: {} bytes",
        logs.len()
    );
    assert_eq!(tokens.len(), 2);
    for t in &tokens {
        assert!(!logs.contains(t.as_str()), "a token was logged");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tokens_are_long_random_and_distinct() {
    let s = start(config()).await;
    let mut seen = std::collections::HashSet::new();
    let mut ones = 0u32;
    let mut bits = 0u32;
    for _ in 0..64 {
        let (_, token) = s.create(&linear_model()).await;
        assert!(token.len() * 4 >= 128, "at least 128 bits: {token}");
        assert!(token.bytes().all(|c| c.is_ascii_hexdigit()), "{token}");
        for c in token.chars() {
            let d = c.to_digit(16).unwrap();
            ones += d.count_ones();
            bits += 4;
        }
        assert!(seen.insert(token), "tokens are distinct");
    }
    // A crude randomness check (not a proof): about half the bits are set.
    let share = f64::from(ones) / f64::from(bits);
    assert!((0.45..0.55).contains(&share), "share of ones {share}");
    s.stop().await;
}
