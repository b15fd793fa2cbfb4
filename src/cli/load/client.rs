//! A lean WebSocket client (RFC 6455) for the load generator: the opening
//! handshake, frames encoded once when the run is planned, and a reader that
//! parses frames in place from one reusable buffer. The generator shares the
//! machine with the server it measures, so its own cost per frame is kept to
//! the two system calls (one write, one read) it cannot avoid.

use anyhow::{Context, Result, bail};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

use super::http::{Stream, Target};
use tokio_tungstenite::tungstenite::handshake::client::generate_key;
use tokio_tungstenite::tungstenite::handshake::derive_accept_key;

/// Longest message accepted from the server.
const MAX_MESSAGE: usize = 64 << 20;
/// Longest handshake response head.
const MAX_HEAD: usize = 16 << 10;
/// Free space kept in the read buffer before each read.
const READ_CHUNK: usize = 16 << 10;

const TEXT: u8 = 0x1;
const BINARY: u8 = 0x2;
const CONTINUATION: u8 = 0x0;
const CLOSE: u8 = 0x8;
const PING: u8 = 0x9;
const PONG: u8 = 0xA;

/// A client frame (FIN set, masked with `key`, RFC 6455 section 5.3) of
/// `opcode` carrying `payload`.
pub fn frame(opcode: u8, payload: &[u8], key: [u8; 4]) -> Vec<u8> {
    let mut out = Vec::with_capacity(payload.len() + 14);
    out.push(0x80 | opcode);
    match payload.len() {
        n @ 0..=125 => out.push(0x80 | n as u8),
        n @ 126..=0xFFFF => {
            out.push(0x80 | 126);
            out.extend_from_slice(&(n as u16).to_be_bytes());
        }
        n => {
            out.push(0x80 | 127);
            out.extend_from_slice(&(n as u64).to_be_bytes());
        }
    }
    out.extend_from_slice(&key);
    out.extend(payload.iter().zip(key.iter().cycle()).map(|(b, k)| b ^ k));
    out
}

/// A masked text frame: what the plan pre-encodes for every sample frame.
pub fn text_frame(payload: &[u8], key: [u8; 4]) -> Vec<u8> {
    frame(TEXT, payload, key)
}

/// A frame header read from the server.
#[derive(Debug, PartialEq, Eq)]
struct Header {
    fin: bool,
    opcode: u8,
    /// Header bytes (2, 4 or 10: server frames are not masked).
    size: usize,
    /// Payload bytes.
    len: usize,
}

/// Parses the header at the start of `b`; `None` until it is complete.
fn header(b: &[u8]) -> Result<Option<Header>> {
    let [b0, b1, ..] = *b else { return Ok(None) };
    if b0 & 0x70 != 0 {
        bail!("frame with reserved bits set (no extension was negotiated)");
    }
    if b1 & 0x80 != 0 {
        bail!("masked frame from the server (RFC 6455 section 5.1)");
    }
    let (size, len) = match b1 & 0x7F {
        126 => match b.get(2..4) {
            Some(l) => (4, u16::from_be_bytes([l[0], l[1]]) as usize),
            None => return Ok(None),
        },
        127 => match b.get(2..10) {
            Some(l) => {
                let n = u64::from_be_bytes(l.try_into().expect("8 bytes"));
                (10, usize::try_from(n).unwrap_or(usize::MAX))
            }
            None => return Ok(None),
        },
        n => (2, n as usize),
    };
    let opcode = b0 & 0x0F;
    let fin = b0 & 0x80 != 0;
    if opcode >= CLOSE && (!fin || len > 125) {
        bail!("control frame fragmented or over 125 bytes");
    }
    if len > MAX_MESSAGE {
        bail!("frame of {len} bytes (limit {MAX_MESSAGE})");
    }
    Ok(Some(Header {
        fin,
        opcode,
        size,
        len,
    }))
}

/// What the server sent.
#[derive(Debug, PartialEq, Eq)]
pub enum Message<'a> {
    /// A whole text (or binary) message.
    Text(&'a [u8]),
    /// The server closed the WebSocket.
    Close,
}

/// Where the next message's payload is.
enum Found {
    Buffer(std::ops::Range<usize>),
    Assembled,
    Close,
}

/// The receiving half of a client WebSocket, without I/O: bytes go in with
/// [`Reader::read_from`] (or [`Reader::push`]), messages come out of
/// [`Reader::next`]; control replies (pong, close) are queued in `replies`
/// for the socket's writer.
pub struct Reader {
    /// Initialized storage; the unparsed bytes are `buf[start..end]`.
    buf: Vec<u8>,
    start: usize,
    end: usize,
    /// A fragmented message being assembled, and whether it is complete
    /// (returned, to be cleared on the next call).
    partial: Vec<u8>,
    assembling: bool,
    assembled: bool,
    /// Control frames to write back, masked with `key`.
    pub replies: Vec<u8>,
    /// Set once this side has sent its close frame: the server's close then
    /// ends the handshake and is not echoed.
    pub closing: bool,
    key: [u8; 4],
}

impl Reader {
    /// A reader whose first bytes (after the handshake) are `leftover`.
    pub fn new(leftover: &[u8], key: [u8; 4]) -> Self {
        let mut r = Self {
            buf: Vec::new(),
            start: 0,
            end: 0,
            partial: Vec::new(),
            assembling: false,
            assembled: false,
            replies: Vec::new(),
            closing: false,
            key,
        };
        r.push(leftover);
        r
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.make_room(bytes.len());
        self.buf[self.end..self.end + bytes.len()].copy_from_slice(bytes);
        self.end += bytes.len();
    }

    /// Reads once from `io` into the buffer: the bytes read (0 at the end of
    /// the stream) and whether the read filled all the room it had (then the
    /// socket may hold more).
    pub fn read_from(&mut self, io: &mut impl std::io::Read) -> std::io::Result<(usize, bool)> {
        self.make_room(READ_CHUNK / 4);
        let room = self.buf.len() - self.end;
        let n = io.read(&mut self.buf[self.end..])?;
        self.end += n;
        Ok((n, n == room))
    }

    /// Keeps at least `need` bytes of room after the unparsed bytes, moving
    /// them to the front or growing the buffer (zero-filled once, not per read).
    fn make_room(&mut self, need: usize) {
        if self.start == self.end {
            (self.start, self.end) = (0, 0);
        }
        if self.buf.len() - self.end >= need {
            return;
        }
        if self.start > 0 {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
        if self.buf.len() - self.end < need {
            let grow = need.max(self.buf.len()).max(READ_CHUNK);
            self.buf.resize(self.buf.len() + grow, 0);
        }
    }

    /// Whether a frame is cut short (bytes pending that make no message).
    pub fn mid_frame(&self) -> bool {
        self.start < self.end || self.assembling
    }

    /// The next complete message in the buffer, if any. Pings are answered
    /// (a pong queued in `replies`), fragments assembled.
    pub fn next(&mut self) -> Result<Option<Message<'_>>> {
        if self.assembled {
            self.partial.clear();
            self.assembled = false;
        }
        let found = loop {
            let Some(h) = header(&self.buf[self.start..self.end])? else {
                return Ok(None);
            };
            let total = h.size + h.len;
            if self.end - self.start < total {
                return Ok(None);
            }
            let payload = self.start + h.size..self.start + total;
            self.start += total;
            if let Some(found) = self.take(h, payload)? {
                break found;
            }
        };
        Ok(Some(match found {
            Found::Buffer(range) => Message::Text(&self.buf[range]),
            Found::Assembled => Message::Text(&self.partial),
            Found::Close => Message::Close,
        }))
    }

    /// Acts on one complete frame; `Some` when it ends a message.
    fn take(&mut self, h: Header, payload: std::ops::Range<usize>) -> Result<Option<Found>> {
        match (h.opcode, self.assembling) {
            (TEXT | BINARY, false) if h.fin => Ok(Some(Found::Buffer(payload))),
            (TEXT | BINARY, false) => {
                self.partial.extend_from_slice(&self.buf[payload]);
                self.assembling = true;
                Ok(None)
            }
            (CONTINUATION, true) => {
                if self.partial.len() + payload.len() > MAX_MESSAGE {
                    bail!("fragmented message over {MAX_MESSAGE} bytes");
                }
                self.partial.extend_from_slice(&self.buf[payload]);
                if h.fin {
                    self.assembling = false;
                    self.assembled = true;
                    return Ok(Some(Found::Assembled));
                }
                Ok(None)
            }
            (TEXT | BINARY, true) | (CONTINUATION, false) => {
                bail!("data frame out of sequence (opcode {})", h.opcode)
            }
            (PING, _) => {
                let reply = frame(PONG, &self.buf[payload], self.key);
                self.replies.extend_from_slice(&reply);
                Ok(None)
            }
            (PONG, _) => Ok(None),
            (CLOSE, _) if self.closing => Ok(Some(Found::Close)),
            (CLOSE, _) => {
                // Echo the status code (RFC 6455 section 5.5.1).
                self.closing = true;
                let code = self
                    .buf
                    .get(payload)
                    .and_then(|p| p.get(..2))
                    .unwrap_or(&[]);
                let reply = frame(CLOSE, code, self.key);
                self.replies.extend_from_slice(&reply);
                Ok(Some(Found::Close))
            }
            (op, _) => bail!("unknown opcode {op}"),
        }
    }
}

/// A close frame (1000, normal closure) masked with `key`.
pub fn close_frame(key: [u8; 4]) -> Vec<u8> {
    frame(CLOSE, &1000u16.to_be_bytes(), key)
}

/// Opens the WebSocket at `path` on the server: the stream and a reader
/// holding what followed the handshake.
pub async fn connect(target: &Target, path: &str, key: [u8; 4]) -> Result<(Stream, Reader)> {
    let mut stream = Stream::connect(target).await?;
    let leftover = handshake(&mut stream, &target.host, path)
        .await
        .with_context(|| format!("opening the WebSocket {path}"))?;
    Ok((stream, Reader::new(&leftover, key)))
}

/// The opening handshake (RFC 6455 section 4.1) on a connected stream: the
/// bytes received after the response head.
pub async fn handshake<S: AsyncRead + AsyncWrite + Unpin>(
    io: &mut S,
    host: &str,
    path: &str,
) -> Result<Vec<u8>> {
    let nonce = generate_key();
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
    if accept.as_deref() != Some(derive_accept_key(nonce.as_bytes()).as_str()) {
        bail!("bad Sec-WebSocket-Accept in the handshake response");
    }
    Ok(buf.split_off(end))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream, duplex};

    /// An unmasked server frame.
    fn server_frame(first: u8, payload: &[u8]) -> Vec<u8> {
        let mut f = vec![first];
        match payload.len() {
            n @ 0..=125 => f.push(n as u8),
            n @ 126..=0xFFFF => {
                f.push(126);
                f.extend_from_slice(&(n as u16).to_be_bytes());
            }
            n => {
                f.push(127);
                f.extend_from_slice(&(n as u64).to_be_bytes());
            }
        }
        f.extend_from_slice(payload);
        f
    }

    /// Unmasks a client frame: (opcode, payload).
    fn unmask(f: &[u8]) -> (u8, Vec<u8>) {
        assert_eq!(f[0] & 0x80, 0x80, "FIN");
        assert_eq!(f[1] & 0x80, 0x80, "masked");
        let (size, len) = match f[1] & 0x7F {
            126 => (4, u16::from_be_bytes([f[2], f[3]]) as usize),
            127 => (
                10,
                u64::from_be_bytes(f[2..10].try_into().unwrap()) as usize,
            ),
            n => (2, n as usize),
        };
        let key = &f[size..size + 4];
        assert_eq!(f.len(), size + 4 + len);
        let p = f[size + 4..]
            .iter()
            .enumerate()
            .map(|(i, b)| b ^ key[i % 4])
            .collect();
        (f[0] & 0x0F, p)
    }

    #[test]
    fn client_frames_are_masked_with_the_right_length_encoding() {
        for n in [0, 1, 125, 126, 1000, 0xFFFF, 0x10000] {
            let payload: Vec<u8> = (0..n).map(|i| (i % 251) as u8).collect();
            let f = text_frame(&payload, [1, 2, 3, 4]);
            assert_eq!(unmask(&f), (TEXT, payload), "length {n}");
        }
    }

    #[test]
    fn headers_need_all_their_bytes_and_reject_what_a_server_must_not_send() {
        let f = server_frame(0x81, &[b'x'; 300]);
        assert_eq!(header(&f[..3]).unwrap(), None);
        let h = header(&f).unwrap().unwrap();
        assert_eq!((h.fin, h.opcode, h.size, h.len), (true, TEXT, 4, 300));
        assert!(header(&[0x81, 0x85]).is_err(), "masked");
        assert!(header(&[0xC1, 0x05]).is_err(), "RSV1");
        assert!(header(&[0x09, 0x00]).is_err(), "fragmented ping");
        let mut big = vec![0x82, 127];
        big.extend_from_slice(&u64::MAX.to_be_bytes());
        assert!(header(&big).is_err(), "over the limit");
    }

    #[test]
    fn messages_split_anywhere_fragments_and_pings_come_out_whole() {
        let big = vec![b'a'; 70_000];
        let mut wire = server_frame(0x81, b"{\"t\":1}");
        wire.extend(server_frame(0x89, b"hi"));
        wire.extend(server_frame(0x01, b"{\"t\":"));
        wire.extend(server_frame(0x8A, b""));
        wire.extend(server_frame(0x80, b"2}"));
        wire.extend(server_frame(0x81, &big));
        let mut r = Reader::new(&wire[..3], [9, 8, 7, 6]);
        let mut got = Vec::new();
        // Delivered a few bytes at a time, through read_from.
        let mut rest = &wire[3..];
        loop {
            while let Some(m) = r.next().unwrap() {
                match m {
                    Message::Text(t) => got.push(t.to_vec()),
                    Message::Close => panic!("no close was sent"),
                }
            }
            if rest.is_empty() {
                break;
            }
            let mut chunk = &rest[..rest.len().min(7)];
            let (n, _) = r.read_from(&mut chunk).unwrap();
            rest = &rest[n..];
        }
        assert_eq!(got, vec![b"{\"t\":1}".to_vec(), b"{\"t\":2}".to_vec(), big]);
        assert!(!r.mid_frame());
        // The ping was answered with a masked pong carrying its payload.
        assert_eq!(unmask(&r.replies), (PONG, b"hi".to_vec()));
    }

    #[test]
    fn a_server_close_is_echoed() {
        let mut r = Reader::new(&server_frame(0x88, &1001u16.to_be_bytes()), [1; 4]);
        assert_eq!(r.next().unwrap(), Some(Message::Close));
        assert_eq!(unmask(&r.replies), (CLOSE, 1001u16.to_be_bytes().to_vec()));
        assert_eq!(
            unmask(&close_frame([3; 4])),
            (CLOSE, 1000u16.to_be_bytes().to_vec())
        );
        // The answer to a close this side sent first is not echoed.
        let mut r = Reader::new(&server_frame(0x88, &1000u16.to_be_bytes()), [1; 4]);
        r.closing = true;
        assert_eq!(r.next().unwrap(), Some(Message::Close));
        assert!(r.replies.is_empty());
    }

    #[test]
    fn a_frame_cut_short_is_pending_and_a_stray_continuation_is_an_error() {
        let mut r = Reader::new(&server_frame(0x81, b"abcdef")[..4], [0; 4]);
        assert_eq!(r.next().unwrap(), None);
        assert!(r.mid_frame());
        let mut r = Reader::new(&server_frame(0x80, b"x"), [0; 4]);
        assert!(r.next().is_err());
    }

    #[test]
    fn a_full_read_says_the_socket_may_hold_more() {
        let mut r = Reader::new(b"", [0; 4]);
        let data = vec![0x81u8; 1 << 20];
        let (n, full) = r.read_from(&mut &data[..]).unwrap();
        assert!(full && n < data.len());
        let (n, full) = r.read_from(&mut &data[..10]).unwrap();
        assert!(!full && n == 10);
    }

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
            derive_accept_key(nonce.as_bytes())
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
        let mut r = Reader::new(&leftover, [0; 4]);
        assert_eq!(r.next().unwrap(), Some(Message::Text(b"x")));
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
