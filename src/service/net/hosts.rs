//! The hosts requests may be addressed to: the defence against DNS
//! rebinding. A page of `evil.example` whose name is made to resolve to
//! this server's address is, to the browser, same-origin with it: it could
//! read every session. Its requests still say `Host: evil.example:PORT`,
//! so the server refuses (421 `misdirected_request`) every request whose
//! `Host` is not
//!
//! - an IP address (v4, or v6 in brackets) or `localhost`, on any port: a
//!   rebinding page's requests always carry its own DNS name, never these,
//!   so allowing them costs nothing and keeps port mappings (a container's
//!   `-p 9000:8080`) and access by address working;
//! - a name the operator allowed (`--allowed-host NAME[:PORT]`; without a
//!   port, any port);
//! - anything, with `--allowed-host '*'` (behind a proxy that checks `Host`).
//!
//! A request without `Host` (HTTP/1.0, a raw client: never a browser) is
//! not refused. Unix-socket clients send `Host: localhost`.

use std::net::{Ipv4Addr, Ipv6Addr};

use axum::http::{HeaderMap, Uri, header};

use crate::service::error::ApiError;

/// An `--allowed-host` entry that is not `NAME`, `NAME:PORT` or `*`.
#[derive(Debug, thiserror::Error)]
#[error("--allowed-host {0:?}: expected a host name, NAME:PORT, or * for any")]
pub struct BadHost(pub String);

/// The hosts requests may name (see the module's documentation).
#[derive(Clone, Debug, Default)]
pub struct AllowedHosts {
    any: bool,
    names: Vec<(String, Option<u16>)>,
}

/// `host` and `port` of an authority (`host[:port]`, `[v6][:port]`),
/// host lower case; `None` if it is not one.
fn split(authority: &str) -> Option<(String, Option<u16>)> {
    let a = authority.trim().to_ascii_lowercase();
    let (host, port) = if let Some(rest) = a.strip_prefix('[') {
        let (v6, after) = rest.split_once(']')?;
        (
            format!("[{v6}]"),
            after.strip_prefix(':').map(str::to_string),
        )
    } else {
        match a.split_once(':') {
            Some((h, p)) => (h.to_string(), Some(p.to_string())),
            None => (a.clone(), None),
        }
    };
    let port = match port.as_deref() {
        None | Some("") => None,
        Some(p) if p.bytes().all(|b| b.is_ascii_digit()) => Some(p.parse().ok()?),
        Some(_) => return None,
    };
    let name_ok = |h: &str| {
        !h.is_empty()
            && h.bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'.' || b == b'_')
    };
    if !(host.starts_with('[') || name_ok(&host)) {
        return None;
    }
    Some((host, port))
}

/// Whether `host` (lower case, from [`split`]) is an IP address literal.
fn is_ip(host: &str) -> bool {
    match host.strip_prefix('[').and_then(|h| h.strip_suffix(']')) {
        Some(v6) => v6.parse::<Ipv6Addr>().is_ok(),
        None => host.parse::<Ipv4Addr>().is_ok(),
    }
}

impl AllowedHosts {
    /// The defaults and these `--allowed-host` entries.
    pub fn new(entries: &[String]) -> Result<Self, BadHost> {
        let mut hosts = Self::default();
        for e in entries.iter().map(|e| e.trim()).filter(|e| !e.is_empty()) {
            if e == "*" {
                hosts.any = true;
                continue;
            }
            let (name, port) = split(e).ok_or_else(|| BadHost(e.to_string()))?;
            hosts.names.push((name, port));
        }
        Ok(hosts)
    }

    /// Whether a request may name `authority` (`host[:port]`).
    pub fn allows(&self, authority: &str) -> bool {
        if self.any {
            return true;
        }
        let Some((host, port)) = split(authority) else {
            return false;
        };
        is_ip(&host)
            || host == "localhost"
            || self
                .names
                .iter()
                .any(|(n, p)| *n == host && (p.is_none() || *p == port))
    }

    /// Refuses a request addressed to a host not allowed (by its `Host`
    /// headers or an absolute-form target).
    pub fn check(&self, headers: &HeaderMap, uri: &Uri) -> Result<(), ApiError> {
        let named = headers
            .get_all(header::HOST)
            .iter()
            .map(|h| String::from_utf8_lossy(h.as_bytes()).into_owned())
            .chain(uri.authority().map(|a| a.to_string()));
        for host in named {
            if !self.allows(&host) {
                return Err(ApiError::MisdirectedRequest(format!(
                    "this server does not answer for host {host:?}: address it by IP address, \
                     localhost or a name its operator allowed (--allowed-host)"
                )));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hosts(entries: &[&str]) -> AllowedHosts {
        AllowedHosts::new(&entries.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap()
    }

    #[test]
    fn addresses_and_localhost_on_any_port_and_the_names_allowed() {
        let h = hosts(&["sved.example.org", "Dash.Example:3000"]);
        for ok in [
            "127.0.0.1:8080",
            "127.0.0.1",
            "10.1.2.3:9000",
            "[::1]:8080",
            "[::1]",
            "[2001:db8::1]:80",
            "localhost",
            "LOCALHOST:1234",
            "sved.example.org",
            "sved.example.org:443",
            "dash.example:3000",
        ] {
            assert!(h.allows(ok), "{ok}");
        }
        for refused in [
            "evil.example:8080",
            "evil.example",
            "dash.example:3001",
            "dash.example",
            "localhost.evil.example",
            "127.0.0.1.evil.example",
            "[::1",
            "::1",
            "[nonsense]:80",
            "user@127.0.0.1",
            "127.0.0.1:99999",
            "127.0.0.1:x",
            "",
            "bad host",
        ] {
            assert!(!h.allows(refused), "{refused}");
        }
        assert!(hosts(&["*"]).allows("evil.example:8080"));
    }

    #[test]
    fn entries_are_checked() {
        assert!(AllowedHosts::new(&["a b".into()]).is_err());
        assert!(AllowedHosts::new(&["host:port".into()]).is_err());
        assert!(AllowedHosts::new(&["ok.example:8080".into(), " ".into()]).is_ok());
    }

    #[test]
    fn every_host_named_is_checked() {
        let h = hosts(&[]);
        let mut headers = HeaderMap::new();
        let uri: Uri = "/healthz".parse().unwrap();
        assert!(h.check(&headers, &uri).is_ok(), "no Host: not a browser");
        headers.insert(header::HOST, "127.0.0.1:8080".parse().unwrap());
        assert!(h.check(&headers, &uri).is_ok());
        headers.append(header::HOST, "evil.example".parse().unwrap());
        assert!(h.check(&headers, &uri).is_err(), "a second Host is checked");
        headers.remove(header::HOST);
        let absolute: Uri = "http://evil.example:8080/healthz".parse().unwrap();
        let e = h.check(&headers, &absolute).unwrap_err();
        assert!(e.to_string().contains("evil.example"), "{e}");
    }
}
