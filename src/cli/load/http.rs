//! A minimal HTTP/1.1 client for the load generator's few control requests
//! (create and delete sessions): one connection per request, over TCP or a
//! Unix socket.

use std::pin::Pin;
use std::task::{Context as TaskContext, Poll};

use anyhow::{Context, Result, bail};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, ReadBuf};
use tokio::net::{TcpStream, UnixStream};

/// The server: `http://host[:port]` or `unix:PATH` (a Unix socket).
#[derive(Clone, Debug)]
pub struct Target {
    pub addr: Addr,
    /// What the Host header says.
    pub host: String,
}

/// Where the server listens.
#[derive(Clone, Debug)]
pub enum Addr {
    /// `host:port`.
    Tcp(String),
    /// A Unix socket's path.
    Unix(std::path::PathBuf),
}

impl Target {
    /// Parses `http://host[:port][/]` or `unix:PATH`.
    pub fn parse(url: &str) -> Result<Self> {
        if let Some(path) = url.strip_prefix("unix:") {
            if path.is_empty() {
                bail!("{url}: no socket path");
            }
            return Ok(Self {
                addr: Addr::Unix(path.into()),
                host: "localhost".into(),
            });
        }
        let rest = url
            .strip_prefix("http://")
            .with_context(|| format!("{url}: only http:// and unix: URLs are supported"))?;
        let host = rest.split('/').next().unwrap_or_default();
        if host.is_empty() {
            bail!("{url}: no host");
        }
        let authority = if host.contains(':') {
            host.to_string()
        } else {
            format!("{host}:80")
        };
        Ok(Self {
            addr: Addr::Tcp(authority.clone()),
            host: authority,
        })
    }
}

/// A connected stream to the server, of either kind.
pub enum Stream {
    Tcp(TcpStream),
    Unix(UnixStream),
}

impl Stream {
    /// Connects (TCP with TCP_NODELAY: paced frames must not wait for ACKs).
    pub async fn connect(target: &Target) -> Result<Self> {
        Ok(match &target.addr {
            Addr::Tcp(a) => {
                let tcp = TcpStream::connect(a)
                    .await
                    .with_context(|| format!("connecting to {a}"))?;
                tcp.set_nodelay(true)?;
                Self::Tcp(tcp)
            }
            Addr::Unix(p) => Self::Unix(
                UnixStream::connect(p)
                    .await
                    .with_context(|| format!("connecting to {}", p.display()))?,
            ),
        })
    }
}

impl AsyncRead for Stream {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut TaskContext<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        match self.get_mut() {
            Self::Tcp(s) => Pin::new(s).poll_read(cx, buf),
            Self::Unix(s) => Pin::new(s).poll_read(cx, buf),
        }
    }
}

impl AsyncWrite for Stream {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut TaskContext<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        match self.get_mut() {
            Self::Tcp(s) => Pin::new(s).poll_write(cx, buf),
            Self::Unix(s) => Pin::new(s).poll_write(cx, buf),
        }
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut TaskContext<'_>) -> Poll<std::io::Result<()>> {
        match self.get_mut() {
            Self::Tcp(s) => Pin::new(s).poll_flush(cx),
            Self::Unix(s) => Pin::new(s).poll_flush(cx),
        }
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut TaskContext<'_>) -> Poll<std::io::Result<()>> {
        match self.get_mut() {
            Self::Tcp(s) => Pin::new(s).poll_shutdown(cx),
            Self::Unix(s) => Pin::new(s).poll_shutdown(cx),
        }
    }
}

/// Sends one request; returns (status, body).
pub async fn request(
    target: &Target,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: &str,
) -> Result<(u16, String)> {
    let mut stream = Stream::connect(target).await?;
    let mut req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {}\r\nConnection: close\r\nContent-Length: {}\r\n",
        target.host,
        body.len()
    );
    if !body.is_empty() {
        req.push_str("Content-Type: application/json\r\n");
    }
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    req.push_str("\r\n");
    req.push_str(body);
    stream.write_all(req.as_bytes()).await?;
    let mut raw = Vec::new();
    stream.read_to_end(&mut raw).await?;
    let text = String::from_utf8_lossy(&raw);
    let (head, body) = text
        .split_once("\r\n\r\n")
        .context("malformed HTTP response")?;
    let status = head
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .context("malformed HTTP status line")?;
    let chunked = head
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked");
    let body = if chunked {
        dechunk(body)
    } else {
        body.to_string()
    };
    Ok((status, body))
}

fn dechunk(mut s: &str) -> String {
    let mut out = String::new();
    while let Some((size, rest)) = s.split_once("\r\n") {
        let n = usize::from_str_radix(size.trim(), 16).unwrap_or(0);
        let (Some(chunk), Some(tail)) = (rest.get(..n), rest.get(n..)) else {
            break;
        };
        if n == 0 {
            break;
        }
        out.push_str(chunk);
        s = tail.trim_start_matches("\r\n");
    }
    out
}
