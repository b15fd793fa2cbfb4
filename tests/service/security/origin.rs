//! WebSocket upgrades from a foreign Origin are refused (403) before anything
//! else; the server's own origin, configured origins and clients without an
//! Origin are accepted.

use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::http::HeaderValue;

use super::ws_open;
use crate::support::{
    Config, code, config, linear_model, linear_samples, next_json, send_text, start,
};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websocket_upgrades_from_a_foreign_origin_are_refused() {
    let s = start(config()).await;
    let (a, token) = s.create(&linear_model()).await;
    let stream = format!("/v1/sessions/{a}/stream?token={token}");
    let subscribe = format!("/v1/sessions/{a}/subscribe");
    let origin = |o: &str| vec![("origin", o.to_string())];
    for path in [&stream, &subscribe] {
        for evil in [
            "http://evil.example",
            "https://evil.example",
            "null",
            // Same host, other port: another origin.
            &format!("http://127.0.0.1:{}", s.addr.port() + 1),
            // Another name for the same machine is another origin too.
            &format!("http://localhost:{}", s.addr.port()),
        ] {
            let (status, body) = ws_open(&s, path, &origin(evil)).await.unwrap_err();
            assert_eq!(
                (status, code(&body)),
                (403, "forbidden"),
                "{path} from {evil}"
            );
            let msg = body["error"]["message"].as_str().unwrap();
            assert!(msg.contains(evil) && msg.contains("origin"), "{msg}");
        }
        // The server's own origin (its dashboard) and non-browser clients
        // (no Origin) are accepted.
        assert_eq!(ws_open(&s, path, &origin(&s.base)).await, Ok(()), "{path}");
        assert_eq!(ws_open(&s, path, &[]).await, Ok(()), "{path}");
    }
    // Refused before anything else: a foreign page learns nothing of the session.
    let (status, body) = ws_open(
        &s,
        &format!("/v1/sessions/{a}/stream"),
        &origin("http://evil.example"),
    )
    .await
    .unwrap_err();
    assert_eq!((status, code(&body)), (403, "forbidden"));
    // A producer from its own origin streams as before.
    let mut req = s.ws_url(&stream).into_client_request().unwrap();
    req.headers_mut()
        .insert("origin", HeaderValue::from_str(&s.base).unwrap());
    let (mut prod, _) = tokio_tungstenite::connect_async(req).await.unwrap();
    let x = &linear_samples(1)[0];
    send_text(&mut prod, serde_json::to_string(x).unwrap()).await;
    assert_eq!(next_json(&mut prod).await["t"], x.t);
    prod.close(None).await.unwrap();
    // Plain HTTP requests are unaffected by their Origin (CORS governs them).
    let r = s
        .http
        .get(s.url(&format!("/v1/sessions/{a}")))
        .header("origin", "http://evil.example")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    s.stop().await;

    // A configured origin is accepted, others still refused; `*` accepts any.
    let dash = "http://dash.example:8080";
    let s = start(Config {
        cors_origins: vec![dash.into()],
        ..config()
    })
    .await;
    let (a, token) = s.create(&linear_model()).await;
    for path in [
        format!("/v1/sessions/{a}/stream?token={token}"),
        format!("/v1/sessions/{a}/subscribe"),
    ] {
        assert_eq!(ws_open(&s, &path, &origin(dash)).await, Ok(()), "{path}");
        assert_eq!(ws_open(&s, &path, &origin(&s.base)).await, Ok(()), "{path}");
        let (status, _) = ws_open(&s, &path, &origin("http://evil.example"))
            .await
            .unwrap_err();
        assert_eq!(status, 403, "{path}");
    }
    s.stop().await;
    let s = start(Config {
        cors_origins: vec!["*".into()],
        ..config()
    })
    .await;
    let (a, _) = s.create(&linear_model()).await;
    assert_eq!(
        ws_open(
            &s,
            &format!("/v1/sessions/{a}/subscribe"),
            &origin("http://evil.example")
        )
        .await,
        Ok(())
    );
    s.stop().await;
}
