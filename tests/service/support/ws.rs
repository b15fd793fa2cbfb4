//! WebSocket clients: reading and sending text frames with
//! tokio-tungstenite, the close code that ends a socket, and a raw socket
//! (the handshake written by hand) for frames no client library would send.

use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use serde_json::Value;
use tokio::net::TcpStream;
use tokio_tungstenite::WebSocketStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;

/// The next text frame, parsed (pings and pongs skipped); panics on timeout.
pub async fn next_json<S>(ws: &mut WebSocketStream<S>) -> Value
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    loop {
        let msg = tokio::time::timeout(Duration::from_secs(30), ws.next())
            .await
            .expect("a frame within 30 s")
            .expect("socket open")
            .expect("frame");
        match msg {
            Message::Text(t) => return serde_json::from_str(t.as_str()).expect("json frame"),
            Message::Ping(_) | Message::Pong(_) => continue,
            other => panic!("unexpected frame {other:?}"),
        }
    }
}

/// Sends a text frame.
pub async fn send_text<S>(ws: &mut WebSocketStream<S>, text: String)
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    ws.send(Message::Text(text.into())).await.expect("send");
}

/// The code of the close frame that ends `ws` (other frames skipped; None:
/// a close frame without a code). Panics if the socket ends without a close
/// frame, or has none within 30 s.
pub async fn close_code<S>(ws: &mut WebSocketStream<S>) -> Option<CloseCode>
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    tokio::time::timeout(Duration::from_secs(30), async {
        loop {
            match ws.next().await {
                Some(Ok(Message::Close(f))) => return f.map(|f| f.code),
                Some(Ok(_)) => continue,
                other => panic!("socket ended without a close frame: {other:?}"),
            }
        }
    })
    .await
    .expect("a close frame within 30 s")
}

/// Opens `path` on `addr` over a raw TCP connection (the handshake written
/// by hand, its accept key checked), so that a test can send frames no
/// WebSocket client library would, or a frame a byte at a time.
pub async fn raw_ws(addr: &str, path: &str) -> TcpStream {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut tcp = TcpStream::connect(addr).await.unwrap();
    let req = format!(
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
    );
    tcp.write_all(req.as_bytes()).await.unwrap();
    let mut head = Vec::new();
    while !head.ends_with(b"\r\n\r\n") {
        let mut b = [0u8; 1];
        tcp.read_exact(&mut b).await.unwrap();
        head.push(b[0]);
    }
    let head = String::from_utf8(head).unwrap();
    assert!(head.starts_with("HTTP/1.1 101"), "{head}");
    // RFC 6455 section 1.3's worked example of the accept key.
    assert!(
        head.to_ascii_lowercase()
            .contains("sec-websocket-accept: s3pplmbitxaq9kygzzhzrbk+xoo="),
        "{head}"
    );
    tcp
}

/// The code of the first close frame the server sends on a raw socket
/// (other frames skipped; None: the connection ended without one).
pub async fn read_close(tcp: &mut TcpStream) -> Option<u16> {
    use sved::wire::websocket::{Message as Frame, Reader, Role};
    use tokio::io::AsyncReadExt;
    let mut r = Reader::new(Role::Client { key: [0; 4] }, 1 << 20, &[]);
    loop {
        while let Some(m) = r.next_message().unwrap() {
            if let Frame::Close(code) = m {
                return code;
            }
        }
        match tcp.read(r.spare()).await {
            Ok(0) | Err(_) => return None,
            Ok(n) => r.filled(n),
        }
    }
}
