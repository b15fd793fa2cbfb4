//! `--read-access`: with `token`, reads need the session's own token (the
//! list shows only what finds a session); with `public` (the default) they
//! need none.

use serde_json::Value;

use super::{Cred, get_with, ws_status};
use crate::support::{
    Config, ReadAccess, code, config, linear_model, linear_samples, next_json, start,
};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_read_access_token_reads_need_the_sessions_own_token() {
    let config = Config {
        read_access: ReadAccess::Token,
        ..config()
    };
    let s = start(config).await;
    let model = linear_model();
    let r = s
        .http
        .post(s.url("/v1/sessions"))
        .json(&serde_json::json!({"model": model, "label": "secret label"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let created: Value = r.json().await.unwrap();
    let a = created["id"].as_str().unwrap().to_string();
    let token_a = created["token"].as_str().unwrap().to_string();
    let (b, token_b) = s.create(&model).await;
    let data = linear_samples(10);
    let (st, _) = s.post_samples(&a, &token_a, &data[..5]).await;
    assert_eq!(st, 200);

    let session_path = format!("/v1/sessions/{a}");
    let estimates_path = format!("/v1/sessions/{a}/estimates");
    let subscribe_path = format!("/v1/sessions/{a}/subscribe");
    let refused: Vec<(Cred, u16, &str)> = vec![
        (Cred::None, 401, "unauthorized"),
        (
            Cred::Header(format!("Basic {token_a}")),
            401,
            "unauthorized",
        ),
        (Cred::Header("Bearer wrong".into()), 403, "forbidden"),
        (Cred::Header(format!("Bearer {token_b}")), 403, "forbidden"),
        (Cred::Query("wrong".into()), 403, "forbidden"),
        (Cred::Query(token_b.clone()), 403, "forbidden"),
        (
            Cred::Both {
                header: format!("Bearer {token_b}"),
                query: token_a.clone(),
            },
            403,
            "forbidden",
        ),
    ];
    for (cred, status, want) in &refused {
        for path in [&session_path, &estimates_path] {
            let (st, body) = get_with(&s, path, cred).await;
            assert_eq!(st, *status, "GET {path} with {cred:?}: {body}");
            assert_eq!(code(&body), *want, "GET {path} with {cred:?}: {body}");
            if *status == 401 {
                let msg = body["error"]["message"].as_str().unwrap();
                assert!(msg.contains("--read-access token"), "{msg}");
            }
            assert!(!body.to_string().contains("secret label"));
        }
        assert_eq!(
            ws_status(&s, &cred.path(&subscribe_path), cred.header()).await,
            Err((*status, want.to_string())),
            "subscribe with {cred:?}"
        );
    }
    // The right token, in the header or the query, reads.
    for cred in [
        Cred::Header(format!("Bearer {token_a}")),
        Cred::Query(token_a.clone()),
    ] {
        let (st, view) = get_with(&s, &session_path, &cred).await;
        assert_eq!(st, 200, "{cred:?}: {view}");
        assert_eq!(view["samples"], 5);
        assert_eq!(view["label"], "secret label");
        assert_eq!(view["latest"]["t"], data[4].t);
        let (st, history) = get_with(&s, &estimates_path, &cred).await;
        assert_eq!(st, 200, "{cred:?}: {history}");
        assert_eq!(history.as_array().unwrap().len(), 5);
        assert_eq!(
            ws_status(&s, &cred.path(&subscribe_path), cred.header()).await,
            Ok(())
        );
    }
    // A subscriber with the token gets the estimates.
    let mut sub = s.ws(&format!("{subscribe_path}?token={token_a}")).await;
    let (st, _) = s.post_samples(&a, &token_a, &data[5..6]).await;
    assert_eq!(st, 200);
    assert_eq!(next_json(&mut sub).await["t"], data[5].t);
    sub.close(None).await.unwrap();
    // Another session's own token reads that session, not this one.
    let (st, _) = get_with(
        &s,
        &format!("/v1/sessions/{b}"),
        &Cred::Query(token_b.clone()),
    )
    .await;
    assert_eq!(st, 200);
    // An unknown session is still 404.
    let (st, body) = get_with(&s, "/v1/sessions/0000000000000000", &Cred::None).await;
    assert_eq!((st, code(&body)), (404, "not_found"));

    // The list still shows every session, but only what finds it.
    let (st, list) = s.get_json("/v1/sessions").await;
    assert_eq!(st, 200);
    let list = list.as_array().unwrap();
    let ids: Vec<&str> = list.iter().map(|v| v["id"].as_str().unwrap()).collect();
    assert_eq!(ids, [a.as_str(), b.as_str()]);
    for v in list {
        let mut keys: Vec<&str> = v.as_object().unwrap().keys().map(|k| k.as_str()).collect();
        keys.sort_unstable();
        assert_eq!(keys, ["created_at", "id", "kind", "links", "status"], "{v}");
        assert_eq!(v["kind"], "estimator");
    }
    // Writes are as before.
    let (st, body) = s.post_samples(&a, &token_b, &data[6..]).await;
    assert_eq!((st, code(&body)), (403, "forbidden"));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_read_access_public_reads_need_no_token() {
    let s = start(config()).await;
    assert_eq!(config().read_access, ReadAccess::Public);
    let (a, token_a) = s.create(&linear_model()).await;
    let (_b, token_b) = s.create(&linear_model()).await;
    let data = linear_samples(4);
    let (st, _) = s.post_samples(&a, &token_a, &data[..3]).await;
    assert_eq!(st, 200);
    // Without a token, and with a wrong one (ignored on reads).
    for cred in [Cred::None, Cred::Header(format!("Bearer {token_b}"))] {
        let (st, view) = get_with(&s, &format!("/v1/sessions/{a}"), &cred).await;
        assert_eq!((st, &view["samples"]), (200, &Value::from(3)), "{cred:?}");
        let (st, h) = get_with(&s, &format!("/v1/sessions/{a}/estimates"), &cred).await;
        assert_eq!((st, h.as_array().unwrap().len()), (200, 3), "{cred:?}");
        assert_eq!(
            ws_status(&s, &format!("/v1/sessions/{a}/subscribe"), cred.header()).await,
            Ok(())
        );
    }
    let mut sub = s.ws(&format!("/v1/sessions/{a}/subscribe")).await;
    let (st, _) = s.post_samples(&a, &token_a, &data[3..]).await;
    assert_eq!(st, 200);
    assert_eq!(next_json(&mut sub).await["t"], data[3].t);
    // The list shows sessions in full.
    let (_, list) = s.get_json("/v1/sessions").await;
    let first = &list.as_array().unwrap()[0];
    assert_eq!(first["id"], a.as_str());
    assert_eq!(first["samples"], 4);
    assert!(first["model"].is_object() && first.get("label").is_some());
    s.stop().await;
}
