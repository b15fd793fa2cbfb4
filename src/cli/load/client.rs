//! A lean WebSocket client (RFC 6455) for the load generator: the opening
//! handshake, frames encoded once when the run is planned, and a reader that
//! parses frames in place from one reusable buffer. The generator shares the
//! machine with the server it measures, so its own cost per frame is kept to
//! the two system calls (one write, one read) it cannot avoid.

use anyhow::{Context, Result, bail};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

use super::http::{Stream, Target};
use crate::wire::handshake::{accept_key, new_key};
use crate::wire::websocket::{self, Reader, Role};

/// Longest message accepted from the server.
const MAX_MESSAGE: usize = 64 << 20;
/// Longest handshake response head.
const MAX_HEAD: usize = 16 << 10;

/// A masked text frame: what the plan pre-encodes for every sample frame.
pub fn text_frame(payload: &[u8], key: [u8; 4]) -> Vec<u8> {
    let mut out = Vec::new();
    websocket::encode(websocket::TEXT, payload, Role::Client { key }, &mut out);
    out
}

/// A masked binary frame: what the plan pre-encodes for every sample frame
/// with `--encoding cbor`.
pub fn binary_frame(payload: &[u8], key: [u8; 4]) -> Vec<u8> {
    let mut out = Vec::new();
    websocket::encode(websocket::BINARY, payload, Role::Client { key }, &mut out);
    out
}

/// A close frame (1000, normal closure) masked with `key`.
pub fn close_frame(key: [u8; 4]) -> Vec<u8> {
    let mut out = Vec::new();
    let payload = websocket::close_payload(websocket::CLOSE_NORMAL, "");
    websocket::encode(websocket::CLOSE, &payload, Role::Client { key }, &mut out);
    out
}

/// The client's reader of a WebSocket whose first bytes are `leftover`.
pub fn reader(leftover: &[u8], key: [u8; 4]) -> Reader {
    Reader::new(Role::Client { key }, MAX_MESSAGE, leftover)
}

/// Opens the WebSocket at `path` on the server: the stream and a reader
/// holding what followed the handshake.
pub async fn connect(target: &Target, path: &str, key: [u8; 4]) -> Result<(Stream, Reader)> {
    let mut stream = Stream::connect(target).await?;
    let leftover = handshake(&mut stream, &target.host, path)
        .await
        .with_context(|| format!("opening the WebSocket {path}"))?;
    Ok((stream, reader(&leftover, key)))
}

/// The opening handshake (RFC 6455 section 4.1) on a connected stream: the
/// bytes received after the response head.
pub async fn handshake<S: AsyncRead + AsyncWrite + Unpin>(
    io: &mut S,
    host: &str,
    path: &str,
) -> Result<Vec<u8>> {
    let nonce = new_key();
    let request = format!(
        "GET {path} HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\n\
         Connection: Upgrade\r\nSec-WebSocket-Key: {nonce}\r\n\
         Sec-WebSocket-Version: 13\r\n\r\n"
    );
    io.write_all(request.as_bytes()).await?;
    let mut buf = Vec::with_capacity(4096);
    let end = loop {
        if let Some(i) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            break i + 4;
        }
        if buf.len() > MAX_HEAD {
            bail!("handshake response head over {MAX_HEAD} bytes");
        }
        if io.read_buf(&mut buf).await? == 0 {
            bail!("connection closed during the handshake");
        }
    };
    let head = String::from_utf8_lossy(&buf[..end]).into_owned();
    let status = head.lines().next().unwrap_or_default();
    if status.split_whitespace().nth(1) != Some("101") {
        let body = String::from_utf8_lossy(&buf[end..]);
        bail!("upgrade refused: {status} {}", body.trim());
    }
    let accept = head.lines().find_map(|l| {
        let (name, value) = l.split_once(':')?;
        name.trim()
            .eq_ignore_ascii_case("sec-websocket-accept")
            .then(|| value.trim().to_string())
    });
    if accept.as_deref() != Some(accept_key(nonce.as_bytes()).as_str()) {
        bail!("bad Sec-WebSocket-Accept in the handshake response");
    }
    Ok(buf.split_off(end))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream, duplex};

    /// A scripted server end of the handshake on an in-memory pipe.
    async fn accept(mut b: DuplexStream, extra: &'static [u8]) {
        let mut req = Vec::new();
        while !req.ends_with(b"\r\n\r\n") {
            let mut byte = [0u8; 1];
            b.read_exact(&mut byte).await.unwrap();
            req.push(byte[0]);
        }
        let req = String::from_utf8(req).unwrap();
        assert!(req.starts_with("GET /p HTTP/1.1\r\nHost: h\r\n"), "{req}");
        let nonce = req
            .lines()
            .find_map(|l| l.strip_prefix("Sec-WebSocket-Key: "))
            .unwrap();
        let resp = format!(
            "HTTP/1.1 101 Switching Protocols\r\nupgrade: websocket\r\n\
             connection: upgrade\r\nsec-websocket-accept: {}\r\n\r\n",
            accept_key(nonce.as_bytes())
        );
        b.write_all(resp.as_bytes()).await.unwrap();
        b.write_all(extra).await.unwrap();
        // Held open until the client is done.
        let _ = b.read(&mut [0u8; 1]).await;
    }

    #[tokio::test]
    async fn the_handshake_checks_the_accept_key_and_keeps_what_follows() {
        let (mut a, b) = duplex(1 << 16);
        let server = tokio::spawn(accept(b, b"\x81\x01x"));
        let mut leftover = handshake(&mut a, "h", "/p").await.unwrap();
        while leftover.len() < 3 {
            a.read_buf(&mut leftover).await.unwrap();
        }
        let mut r = reader(&leftover, [0; 4]);
        assert_eq!(
            r.next_message().unwrap(),
            Some(websocket::Message::Text(b"x"))
        );
        drop(a);
        server.await.unwrap();
    }

    /// The error of a handshake whose response is `reply`.
    async fn refused(reply: &'static [u8]) -> String {
        let (mut a, mut b) = duplex(1 << 16);
        tokio::spawn(async move {
            let mut req = [0u8; 512];
            let _ = b.read(&mut req).await;
            b.write_all(reply).await.unwrap();
            b
        });
        handshake(&mut a, "h", "/p")
            .await
            .expect_err("the handshake fails")
            .to_string()
    }

    #[tokio::test]
    async fn a_refused_upgrade_names_the_status_and_body() {
        let e = refused(b"HTTP/1.1 404 Not Found\r\ncontent-length: 9\r\n\r\nno such\n").await;
        assert!(e.contains("404") && e.contains("no such"), "{e}");
    }

    #[tokio::test]
    async fn a_wrong_accept_key_is_refused() {
        let e = refused(b"HTTP/1.1 101 OK\r\nsec-websocket-accept: nope\r\n\r\n").await;
        assert!(e.contains("Sec-WebSocket-Accept"), "{e}");
    }
}
