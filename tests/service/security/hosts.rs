//! DNS rebinding: requests whose Host is not one of the server's names are
//! refused (421) on every route, WebSocket upgrades included;
//! `--allowed-host` adds names.

use serde_json::Value;

use crate::support::{Config, Server, code, config, linear_model, routes, start};

/// One request over its own connection (`Connection: close`): the status and
/// the body, parsed as JSON (`Null` if it is not, or for a 101).
async fn raw_request(s: &Server, head: &str) -> (u16, Value) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut tcp = tokio::net::TcpStream::connect(s.addr).await.unwrap();
    tcp.write_all(head.as_bytes()).await.unwrap();
    let mut raw = Vec::new();
    while !raw.ends_with(b"\r\n\r\n") {
        let mut b = [0u8; 1];
        if tcp.read(&mut b).await.unwrap() == 0 {
            break;
        }
        raw.push(b[0]);
    }
    let status = String::from_utf8_lossy(&raw)
        .get(9..12)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    if status == 101 {
        return (status, Value::Null);
    }
    let mut body = Vec::new();
    tcp.read_to_end(&mut body).await.unwrap();
    (status, serde_json::from_slice(&body).unwrap_or_default())
}

fn request(method: &str, path: &str, host: &str, extra: &str) -> String {
    format!("{method} {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n{extra}\r\n")
}

/// A WebSocket upgrade's extra headers, from the page at `origin`.
fn upgrade_from(origin: &str) -> String {
    format!(
        "Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nOrigin: {origin}\r\n"
    )
}

/// DNS rebinding: a page of evil.example whose name now resolves to this
/// server is same-origin with it for the browser, but its requests say
/// `Host: evil.example:PORT`. Every route refuses them (421
/// `misdirected_request`) before anything else runs, WebSocket upgrades
/// included (whose Origin matches that Host); the server's own names are
/// answered, `--allowed-host` adds names, `*` any.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn requests_for_a_foreign_host_are_refused_on_every_route() {
    let s = start(config()).await;
    let (a, token) = s.create(&linear_model()).await;
    let port = s.addr.port();
    let evil = format!("evil.example:{port}");
    let mut routes = routes::served();
    routes.push(("OPTIONS".into(), "/v1/sessions"));
    for (method, path) in routes {
        let path = path
            .replace("{id}", &a)
            .replace("{name}", "dc_motor")
            .replace("{file}", "app.js");
        let extra = format!("Authorization: Bearer {token}\r\nContent-Length: 0\r\n");
        let (status, body) = raw_request(&s, &request(&method, &path, &evil, &extra)).await;
        assert_eq!(
            (status, code(&body)),
            (421, "misdirected_request"),
            "{method} {path}: {body}"
        );
    }
    // The rebinding page opening a socket: Origin and Host agree, both foreign.
    for path in [
        format!("/v1/sessions/{a}/subscribe"),
        format!("/v1/sessions/{a}/stream?token={token}"),
    ] {
        let head = request(
            "GET",
            &path,
            &evil,
            &upgrade_from(&format!("http://{evil}")),
        );
        let (status, body) = raw_request(&s, &head).await;
        assert_eq!(
            (status, code(&body)),
            (421, "misdirected_request"),
            "{path}"
        );
    }
    // Nothing was touched; the session is still there, as it was.
    let (_, view) = s.get_json(&format!("/v1/sessions/{a}")).await;
    assert_eq!(view["samples"], 0);
    // This server's own names (any port: a published container port).
    for host in [
        format!("127.0.0.1:{port}"),
        format!("localhost:{port}"),
        format!("[::1]:{port}"),
        "localhost".to_string(),
        "127.0.0.1:9000".to_string(),
    ] {
        let (status, _) = raw_request(&s, &request("GET", "/healthz", &host, "")).await;
        assert_eq!(status, 200, "{host}");
    }
    // A request without Host (HTTP/1.0, no browser) is answered.
    let (status, _) = raw_request(&s, "GET /healthz HTTP/1.0\r\n\r\n").await;
    assert_eq!(status, 200);
    s.stop().await;

    // A deployment's own name, allowed: its dashboard's sockets too.
    let s = start(Config {
        allowed_hosts: vec!["sved.example".into()],
        ..config()
    })
    .await;
    let (a, _) = s.create(&linear_model()).await;
    let port = s.addr.port();
    let ours = format!("sved.example:{port}");
    let (status, _) = raw_request(&s, &request("GET", "/healthz", &ours, "")).await;
    assert_eq!(status, 200);
    let sub = format!("/v1/sessions/{a}/subscribe");
    let own_page = upgrade_from(&format!("http://{ours}"));
    let (status, _) = raw_request(&s, &request("GET", &sub, &ours, &own_page)).await;
    assert_eq!(
        status, 101,
        "the dashboard at an allowed name opens its sockets"
    );
    let (status, _) = raw_request(&s, &request("GET", "/healthz", &evil, "")).await;
    assert_eq!(status, 421);
    s.stop().await;

    // Any host (behind a proxy that checks Host): answered; a socket's
    // Origin must still be the Host's.
    let s = start(Config {
        allowed_hosts: vec!["*".into()],
        ..config()
    })
    .await;
    let (a, _) = s.create(&linear_model()).await;
    let sub = format!("/v1/sessions/{a}/subscribe");
    let (status, _) = raw_request(&s, &request("GET", "/healthz", &evil, "")).await;
    assert_eq!(status, 200);
    let proxied = "public.example";
    let own_page = upgrade_from(&format!("https://{proxied}"));
    let (status, _) = raw_request(
        &s,
        &request("GET", &sub, &format!("{proxied}:443"), &own_page),
    )
    .await;
    assert_eq!(status, 101);
    let other = upgrade_from("https://evil.example");
    let (status, body) = raw_request(&s, &request("GET", &sub, proxied, &other)).await;
    assert_eq!((status, code(&body)), (403, "forbidden"));
    s.stop().await;
}
