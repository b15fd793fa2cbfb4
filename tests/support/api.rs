//! The one HTTP client of the tests, for a server in this process and for
//! the real binary alike: [`Api`] holds the base URL and a `reqwest` client;
//! the servers of `server.rs` (and the tests' own) dereference to it.

use serde_json::{Value, json};
use sved::wire::Sample;

/// An HTTP client of one server.
#[derive(Clone, Debug)]
pub struct Api {
    /// `http://host:port`.
    pub base: String,
    /// An HTTP client.
    pub http: reqwest::Client,
}

/// GET the JSON document at `url` with `http`: the status and the parsed body.
pub async fn get_json(http: &reqwest::Client, url: &str) -> (u16, Value) {
    let r = http.get(url).send().await.expect("get");
    let status = r.status().as_u16();
    (status, r.json().await.expect("json body"))
}

impl Api {
    /// A client of the server at `base` (`http://host:port`).
    pub fn new(base: String) -> Self {
        Self {
            base,
            http: reqwest::Client::new(),
        }
    }

    /// `base + path`.
    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// `ws://host:port + path`.
    pub fn ws_url(&self, path: &str) -> String {
        format!("{}{path}", self.base.replacen("http://", "ws://", 1))
    }

    /// `host:port`.
    pub fn authority(&self) -> &str {
        self.base.trim_start_matches("http://")
    }

    /// GET a JSON document.
    pub async fn get_json(&self, path: &str) -> (u16, Value) {
        get_json(&self.http, &self.url(path)).await
    }

    /// Every entry of `GET /v1/sessions`, `limit` per page, following each
    /// page's `Link: <...>; rel="next"`; and how many pages there were.
    pub async fn list_all(&self, limit: usize) -> (Vec<Value>, usize) {
        let mut url = self.url(&format!("/v1/sessions?limit={limit}"));
        let (mut seen, mut pages) = (Vec::new(), 0);
        loop {
            let r = self.http.get(&url).send().await.expect("list");
            assert_eq!(r.status(), 200);
            let next = r
                .headers()
                .get("link")
                .map(|v| v.to_str().expect("ascii").to_string());
            let page: Vec<Value> = r.json().await.expect("json");
            assert!(
                page.len() <= limit,
                "{} entries on a page of {limit}",
                page.len()
            );
            seen.extend(page);
            pages += 1;
            let Some(link) = next else { break };
            assert!(link.ends_with("rel=\"next\""), "{link}");
            url = self.url(
                link.trim_start_matches('<')
                    .split('>')
                    .next()
                    .expect("<path>"),
            );
        }
        (seen, pages)
    }

    /// POSTs `body` to /v1/sessions, expecting 201; returns (id, token).
    pub async fn create_with(&self, body: &Value) -> (String, String) {
        let r = self
            .http
            .post(self.url("/v1/sessions"))
            .json(body)
            .send()
            .await
            .expect("create");
        assert_eq!(r.status(), 201, "create session");
        let v: Value = r.json().await.expect("json");
        (
            v["id"].as_str().expect("id").to_string(),
            v["token"].as_str().expect("token").to_string(),
        )
    }

    /// Creates an estimator session of `model`; returns (id, token).
    pub async fn create(&self, model: &Value) -> (String, String) {
        self.create_with(&json!({"model": model})).await
    }

    /// POST samples as a JSON array.
    pub async fn post_samples(&self, id: &str, token: &str, samples: &[Sample]) -> (u16, Value) {
        let r = self
            .http
            .post(self.url(&format!("/v1/sessions/{id}/samples")))
            .bearer_auth(token)
            .json(samples)
            .send()
            .await
            .expect("post");
        let status = r.status().as_u16();
        (status, r.json().await.expect("json body"))
    }

    /// DELETE a session with its token: the status.
    pub async fn delete(&self, id: &str, token: &str) -> u16 {
        self.http
            .delete(self.url(&format!("/v1/sessions/{id}")))
            .bearer_auth(token)
            .send()
            .await
            .expect("delete")
            .status()
            .as_u16()
    }
}

/// The error code of an error body.
pub fn code(v: &Value) -> &str {
    v["error"]["code"].as_str().unwrap_or("<no error code>")
}
