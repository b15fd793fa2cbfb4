//! The routes served are the routes documented, and the error codes
//! documented the codes used.

use super::*;

#[test]
fn routes_served_are_the_routes_documented() {
    let spec = spec();
    assert_eq!(spec["openapi"], "3.1.0");
    let served: BTreeSet<(String, String)> = crate::support::routes::served()
        .into_iter()
        .map(|(m, p)| (m, p.to_string()))
        .collect();
    assert_eq!(
        served,
        spec_routes(&spec),
        "router and openapi.yaml disagree"
    );
}

#[test]
fn error_codes_documented_are_the_codes_used() {
    let spec = spec();
    let documented: BTreeSet<String> = spec["components"]["schemas"]["ErrorCode"]["enum"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap().to_string())
        .collect();
    let used: BTreeSet<String> = ErrorCode::ALL
        .iter()
        .map(|c| c.as_str().to_string())
        .collect();
    assert_eq!(documented, used);
    let description = spec["components"]["schemas"]["ErrorCode"]["description"]
        .as_str()
        .unwrap();
    for c in ErrorCode::ALL {
        if c != ErrorCode::UnsupportedFrame {
            let entry = format!(
                "`{}` {}",
                c.as_str(),
                sved::service::error::status(c).as_u16()
            );
            assert!(description.contains(&entry), "ErrorCode lacks {entry}");
        }
    }
}

/// Every documented route answers as a route (not the fallback's "no route").
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_documented_route_is_served() {
    let spec = spec();
    let s = start(crate::support::config()).await;
    let (id, _) = s.create(&hts_model()).await;
    for (method, path) in spec_routes(&spec) {
        let url = s.url(&path.replace("{id}", &id).replace("{name}", "dc_motor"));
        let m = reqwest::Method::from_bytes(method.as_bytes()).unwrap();
        let r = s.http.request(m, &url).send().await.unwrap();
        let status = r.status().as_u16();
        let body = r.text().await.unwrap();
        assert_ne!(status, 405, "{method} {path}: {body}");
        assert!(!body.contains("no route for"), "{method} {path}: {body}");
    }
    s.stop().await;
}
