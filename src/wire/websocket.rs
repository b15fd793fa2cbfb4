//! WebSocket framing (RFC 6455 section 5) without I/O, for both ends: the
//! server's sockets and the load generator's client. Frames are parsed in
//! place from one reusable buffer (zero-filled once, not per read; a
//! client's frames unmasked where they lie), so a small message costs no
//! allocation and no copy on its way in.

use thiserror::Error;

/// Opcode of a continuation frame.
pub const CONTINUATION: u8 = 0x0;
/// Opcode of a text frame.
pub const TEXT: u8 = 0x1;
/// Opcode of a binary frame.
pub const BINARY: u8 = 0x2;
/// Opcode of a close frame.
pub const CLOSE: u8 = 0x8;
/// Opcode of a ping frame.
pub const PING: u8 = 0x9;
/// Opcode of a pong frame.
pub const PONG: u8 = 0xA;

/// Close code: normal closure.
pub const CLOSE_NORMAL: u16 = 1000;
/// Close code: going away (server shutdown, keep-alive timeout).
pub const CLOSE_AWAY: u16 = 1001;
/// Close code: protocol error.
pub const CLOSE_PROTOCOL: u16 = 1002;
/// Close code: invalid frame payload data (a text message that is not UTF-8).
pub const CLOSE_INVALID_DATA: u16 = 1007;
/// Close code: policy violation (a frame not completed in time).
pub const CLOSE_POLICY: u16 = 1008;
/// Close code: message too big.
pub const CLOSE_TOO_BIG: u16 = 1009;
/// Close code: try again later (IANA registry; the server is holding too much).
pub const CLOSE_TRY_AGAIN: u16 = 1013;

/// Whether a peer may send `code` in a close frame (RFC 6455 section 7.4):
/// the codes it defines that an endpoint may send (not 1004, nor 1005,
/// 1006 and 1015, which only say what an endpoint saw), the IANA-registered
/// 1012-1014, and 3000-4999 (libraries, frameworks, applications). Anything
/// else (0-999, 1016-2999, 5000 and up) fails the connection with 1002.
pub fn close_code_allowed(code: u16) -> bool {
    matches!(code, 1000..=1003 | 1007..=1014 | 3000..=4999)
}

/// Free space kept in a reader's buffer before each read.
const READ_CHUNK: usize = 8 << 10;
/// A buffer grown past this for a large message is given back once empty
/// (a socket's server then holds no more than this while idle).
const KEEP_BUFFER: usize = 64 << 10;

/// Which end of the connection this is: a client masks what it sends with
/// `key` (section 5.3) and reads unmasked frames; a server the reverse.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// The client, masking with this key.
    Client {
        /// The masking key of every frame sent.
        key: [u8; 4],
    },
    /// The server.
    Server,
}

/// A frame the peer must not have sent: the connection fails with
/// [`FrameError::close_code`].
#[derive(Clone, Debug, Error, PartialEq, Eq)]
pub enum FrameError {
    /// RSV1-3 set without a negotiated extension.
    #[error("frame with reserved bits set (no extension was negotiated)")]
    Reserved,
    /// A client frame without a mask, or a server frame with one.
    #[error("{0} (RFC 6455 section 5.1)")]
    Masking(&'static str),
    /// A control frame that is fragmented or longer than 125 bytes.
    #[error("control frame fragmented or over 125 bytes")]
    BadControl,
    /// A message longer than the reader's limit.
    #[error("message of {len} bytes or more (limit {max})")]
    TooBig {
        /// Bytes seen so far.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// A continuation without a message, or a new message inside one.
    #[error("data frame out of sequence (opcode {0})")]
    OutOfSequence(u8),
    /// An opcode RFC 6455 does not define.
    #[error("unknown opcode {0}")]
    UnknownOpcode(u8),
    /// A close frame whose payload is a single byte.
    #[error("close frame with a 1-byte payload")]
    BadClose,
    /// A close frame with a status code a peer may not send.
    #[error(
        "close frame with status code {0}, which an endpoint may not send (RFC 6455 section 7.4)"
    )]
    BadCloseCode(u16),
    /// A close frame whose reason is not UTF-8 (section 5.5.1).
    #[error("close frame whose reason is not UTF-8")]
    CloseReasonNotUtf8,
}

impl FrameError {
    /// The close code that fails the connection (section 7.4.1).
    pub fn close_code(&self) -> u16 {
        match self {
            FrameError::TooBig { .. } => CLOSE_TOO_BIG,
            FrameError::CloseReasonNotUtf8 => CLOSE_INVALID_DATA,
            _ => CLOSE_PROTOCOL,
        }
    }
}

/// Appends one frame (FIN set) of `opcode` carrying `payload`, masked if
/// `role` is a client's.
pub fn encode(opcode: u8, payload: &[u8], role: Role, out: &mut Vec<u8>) {
    let mask_bit = if matches!(role, Role::Client { .. }) {
        0x80
    } else {
        0
    };
    out.reserve(payload.len() + 14);
    out.push(0x80 | opcode);
    match payload.len() {
        n @ 0..=125 => out.push(mask_bit | n as u8),
        n @ 126..=0xFFFF => {
            out.push(mask_bit | 126);
            out.extend_from_slice(&(n as u16).to_be_bytes());
        }
        n => {
            out.push(mask_bit | 127);
            out.extend_from_slice(&(n as u64).to_be_bytes());
        }
    }
    let start = out.len();
    match role {
        Role::Client { key } => {
            out.extend_from_slice(&key);
            out.extend_from_slice(payload);
            apply_mask(&mut out[start + 4..], key);
        }
        Role::Server => out.extend_from_slice(payload),
    }
}

/// A close frame's payload: the code, then the reason (section 5.5.1).
pub fn close_payload(code: u16, reason: &str) -> Vec<u8> {
    let mut p = code.to_be_bytes().to_vec();
    // A control frame carries at most 125 bytes.
    let mut cut = reason.len().min(123);
    while !reason.is_char_boundary(cut) {
        cut -= 1;
    }
    p.extend_from_slice(&reason.as_bytes()[..cut]);
    p
}

/// XORs `buf` with the repeated `key` (section 5.3), eight bytes at a time.
fn apply_mask(buf: &mut [u8], key: [u8; 4]) {
    let k = u64::from(u32::from_ne_bytes(key));
    let k8 = (k | (k << 32)).to_ne_bytes();
    let word = u64::from_ne_bytes(k8);
    let mut chunks = buf.chunks_exact_mut(8);
    for c in &mut chunks {
        let v = u64::from_ne_bytes((&*c).try_into().expect("8 bytes")) ^ word;
        c.copy_from_slice(&v.to_ne_bytes());
    }
    // The rest starts at a multiple of 8, so the key's phase is 0 again.
    for (b, k) in chunks.into_remainder().iter_mut().zip(key.iter().cycle()) {
        *b ^= k;
    }
}

/// A frame header.
#[derive(Debug, PartialEq, Eq)]
struct Header {
    fin: bool,
    opcode: u8,
    /// Header bytes, masking key included.
    size: usize,
    /// Payload bytes.
    len: usize,
    mask: Option<[u8; 4]>,
}

/// Parses the header at the start of `b` as `role` reads it; `None` until
/// it is complete.
fn header(b: &[u8], role: Role, max: usize) -> Result<Option<Header>, FrameError> {
    let [b0, b1, ..] = *b else { return Ok(None) };
    if b0 & 0x70 != 0 {
        return Err(FrameError::Reserved);
    }
    let masked = b1 & 0x80 != 0;
    match role {
        Role::Server if !masked => return Err(FrameError::Masking("unmasked frame from a client")),
        Role::Client { .. } if masked => {
            return Err(FrameError::Masking("masked frame from a server"));
        }
        _ => {}
    }
    let (at, len) = match b1 & 0x7F {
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
        return Err(FrameError::BadControl);
    }
    if len > max {
        return Err(FrameError::TooBig { len, max });
    }
    let (size, mask) = if masked {
        match b.get(at..at + 4) {
            Some(k) => (at + 4, Some(k.try_into().expect("4 bytes"))),
            None => return Ok(None),
        }
    } else {
        (at, None)
    };
    Ok(Some(Header {
        fin,
        opcode,
        size,
        len,
        mask,
    }))
}

/// A whole message, or the peer's close.
#[derive(Debug, PartialEq, Eq)]
pub enum Message<'a> {
    /// A text message's bytes (the reader does not check their UTF-8).
    Text(&'a [u8]),
    /// A binary message.
    Binary(&'a [u8]),
    /// The peer closed, with this status code if it gave one.
    Close(Option<u16>),
}

/// Where the next message's payload is.
enum Found {
    Buffer(u8, std::ops::Range<usize>),
    Assembled(u8),
    Close(Option<u16>),
}

/// The receiving half of a WebSocket, without I/O: bytes go in through
/// [`Reader::spare`] and [`Reader::filled`] (or [`Reader::push`]), messages
/// come out of [`Reader::next_message`]. Pings are answered and the peer's close is
/// echoed by frames queued in `replies` for the socket's writer.
pub struct Reader {
    role: Role,
    max: usize,
    /// Initialized storage; the unparsed bytes are `buf[start..end]`.
    buf: Vec<u8>,
    start: usize,
    end: usize,
    /// A fragmented message being assembled (its opcode), and whether it is
    /// complete (returned, to be cleared on the next call).
    partial: Vec<u8>,
    assembling: Option<u8>,
    assembled: bool,
    /// The message the last [`Reader::advance`] completed.
    found: Option<Found>,
    /// Header and payload bytes of the frame being received, once its header
    /// is in (0 otherwise): [`Reader::spare`] makes room for all of it.
    want: usize,
    /// Control frames to write back (pongs, the close echo).
    pub replies: Vec<u8>,
    /// Set once this side has sent its close frame: the peer's close then
    /// ends the handshake and is not echoed.
    pub closing: bool,
    /// Set once the peer's close frame has arrived, even a malformed one
    /// (a code no endpoint may send, a reason not UTF-8): the peer sends
    /// nothing after it (section 5.5.1), so the close this side then sends
    /// ends the handshake and no other close is to be awaited.
    pub peer_closed: bool,
}

impl Reader {
    /// A reader for `role` of messages up to `max` bytes, whose first bytes
    /// (after the opening handshake) are `leftover`.
    pub fn new(role: Role, max: usize, leftover: &[u8]) -> Self {
        let mut r = Self {
            role,
            max,
            buf: Vec::new(),
            start: 0,
            end: 0,
            partial: Vec::new(),
            assembling: None,
            assembled: false,
            found: None,
            want: 0,
            replies: Vec::new(),
            closing: false,
            peer_closed: false,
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

    /// Room to read into (at least a quarter of the read chunk, and all the
    /// rest of a frame whose header is in, so that it need not be moved
    /// again); say how much was read with [`Reader::filled`].
    pub fn spare(&mut self) -> &mut [u8] {
        self.make_room(self.spare_need());
        &mut self.buf[self.end..]
    }

    /// The room [`Reader::spare`] makes.
    fn spare_need(&self) -> usize {
        let have = self.end - self.start;
        self.want.saturating_sub(have).max(READ_CHUNK / 4)
    }

    /// Bytes the buffers will hold once [`Reader::spare`] has made its room:
    /// what this reader costs in memory, most of it for a message still
    /// arriving (a frame's whole length is reserved once its header is in).
    /// A socket checks this against its budget before reading on.
    pub fn holding(&self) -> usize {
        self.len_after(self.spare_need()) + self.partial.capacity()
    }

    /// `n` bytes were read into [`Reader::spare`].
    pub fn filled(&mut self, n: usize) {
        self.end = (self.end + n).min(self.buf.len());
    }

    /// Reads once from `io`: the bytes read (0 at the end of the stream) and
    /// whether the read filled all the room it had (then more may wait).
    pub fn read_from(&mut self, io: &mut impl std::io::Read) -> std::io::Result<(usize, bool)> {
        let spare = self.spare();
        let room = spare.len();
        let n = io.read(spare)?;
        self.filled(n);
        Ok((n, n == room))
    }

    /// The buffer's length once [`Reader::make_room`] has kept `need` bytes of room.
    fn len_after(&self, need: usize) -> usize {
        let empty = self.start == self.end;
        let len = if empty && self.buf.len() > KEEP_BUFFER {
            0
        } else {
            self.buf.len()
        };
        // Room after the unparsed bytes where they are, or once moved to the front.
        let end = if empty { 0 } else { self.end };
        let used = self.end - self.start;
        if len - end >= need || len - used >= need {
            len
        } else {
            len + need.max(len).max(READ_CHUNK)
        }
    }

    /// Keeps at least `need` bytes of room after the unparsed bytes, moving
    /// them to the front or growing the buffer (zero-filled once, not per read).
    fn make_room(&mut self, need: usize) {
        // What `message` would point at may move.
        self.found = None;
        let len = self.len_after(need);
        if self.start == self.end {
            (self.start, self.end) = (0, 0);
            if self.buf.len() > KEEP_BUFFER {
                self.buf = Vec::new();
            }
        }
        if self.buf.len() - self.end >= need {
            return;
        }
        if self.start > 0 {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
        if self.buf.len() < len {
            self.buf.resize(len, 0);
        }
    }

    /// Whether a frame is cut short (bytes pending that make no message).
    pub fn mid_frame(&self) -> bool {
        self.start < self.end || self.assembling.is_some()
    }

    /// The next complete message in the buffer, if any.
    pub fn next_message(&mut self) -> Result<Option<Message<'_>>, FrameError> {
        Ok(if self.advance()? {
            Some(self.message())
        } else {
            None
        })
    }

    /// Parses up to the end of the next message: true when one is complete
    /// (then read it with [`Reader::message`]). Split from [`Reader::next_message`]
    /// so that an I/O loop can test for a message before borrowing it.
    pub fn advance(&mut self) -> Result<bool, FrameError> {
        if self.assembled {
            self.partial.clear();
            if self.partial.capacity() > KEEP_BUFFER {
                self.partial = Vec::new();
            }
            self.assembled = false;
        }
        self.found = None;
        loop {
            self.want = 0;
            let Some(h) = header(&self.buf[self.start..self.end], self.role, self.max)? else {
                return Ok(false);
            };
            let total = h.size + h.len;
            if self.end - self.start < total {
                // The next `spare` makes room for the rest of the frame.
                self.want = total;
                return Ok(false);
            }
            let payload = self.start + h.size..self.start + total;
            self.start += total;
            if let Some(key) = h.mask {
                apply_mask(&mut self.buf[payload.clone()], key);
            }
            if let Some(found) = self.take(h.fin, h.opcode, payload)? {
                self.found = Some(found);
                return Ok(true);
            }
        }
    }

    /// The message [`Reader::advance`] completed.
    ///
    /// # Panics
    /// If the last `advance` did not return true, or bytes were added since.
    pub fn message(&self) -> Message<'_> {
        match self.found.as_ref().expect("advance() found a message") {
            Found::Buffer(TEXT, range) => Message::Text(&self.buf[range.clone()]),
            Found::Buffer(_, range) => Message::Binary(&self.buf[range.clone()]),
            Found::Assembled(TEXT) => Message::Text(&self.partial),
            Found::Assembled(_) => Message::Binary(&self.partial),
            Found::Close(code) => Message::Close(*code),
        }
    }

    /// Acts on one complete frame; `Some` when it ends a message.
    fn take(
        &mut self,
        fin: bool,
        opcode: u8,
        payload: std::ops::Range<usize>,
    ) -> Result<Option<Found>, FrameError> {
        match (opcode, self.assembling) {
            (TEXT | BINARY, None) if fin => Ok(Some(Found::Buffer(opcode, payload))),
            (TEXT | BINARY, None) => {
                self.partial.extend_from_slice(&self.buf[payload]);
                self.assembling = Some(opcode);
                Ok(None)
            }
            (CONTINUATION, Some(first)) => {
                if self.partial.len() + payload.len() > self.max {
                    return Err(FrameError::TooBig {
                        len: self.partial.len() + payload.len(),
                        max: self.max,
                    });
                }
                self.partial.extend_from_slice(&self.buf[payload]);
                if fin {
                    self.assembling = None;
                    self.assembled = true;
                    return Ok(Some(Found::Assembled(first)));
                }
                Ok(None)
            }
            (TEXT | BINARY, Some(_)) | (CONTINUATION, None) => {
                Err(FrameError::OutOfSequence(opcode))
            }
            (PING, _) => {
                if !self.closing {
                    encode(PONG, &self.buf[payload], self.role, &mut self.replies);
                }
                Ok(None)
            }
            (PONG, _) => Ok(None),
            (CLOSE, _) => {
                self.peer_closed = true;
                let code = match &self.buf[payload] {
                    [] => None,
                    [_] => return Err(FrameError::BadClose),
                    [a, b, reason @ ..] => {
                        let code = u16::from_be_bytes([*a, *b]);
                        if !close_code_allowed(code) {
                            return Err(FrameError::BadCloseCode(code));
                        }
                        if std::str::from_utf8(reason).is_err() {
                            return Err(FrameError::CloseReasonNotUtf8);
                        }
                        Some(code)
                    }
                };
                if !self.closing {
                    // Echo the status code (section 5.5.1).
                    self.closing = true;
                    let echo = code.map(u16::to_be_bytes);
                    encode(
                        CLOSE,
                        echo.as_ref().map_or(&[], |c| &c[..]),
                        self.role,
                        &mut self.replies,
                    );
                }
                Ok(Some(Found::Close(code)))
            }
            (op, _) => Err(FrameError::UnknownOpcode(op)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CLIENT: Role = Role::Client { key: [9, 8, 7, 6] };
    const MAX: usize = 1 << 20;

    /// Decodes one whole frame the way the other end would: (first byte, payload).
    fn decode(f: &[u8]) -> (u8, Vec<u8>) {
        let (size, len) = match f[1] & 0x7F {
            126 => (4, u16::from_be_bytes([f[2], f[3]]) as usize),
            127 => (
                10,
                u64::from_be_bytes(f[2..10].try_into().unwrap()) as usize,
            ),
            n => (2, n as usize),
        };
        if f[1] & 0x80 == 0 {
            assert_eq!(f.len(), size + len);
            return (f[0], f[size..].to_vec());
        }
        let key = &f[size..size + 4];
        assert_eq!(f.len(), size + 4 + len);
        let p = f[size + 4..]
            .iter()
            .enumerate()
            .map(|(i, b)| b ^ key[i % 4])
            .collect();
        (f[0], p)
    }

    fn frame(first: u8, payload: &[u8], role: Role) -> Vec<u8> {
        let mut out = Vec::new();
        encode(first & 0x0F, payload, role, &mut out);
        out[0] = first;
        out
    }

    /// Feeds `wire` to `r` in reads of the sizes in `chunks` (cycled; each
    /// read at most what [`Reader::read_from`] has room for): every message,
    /// as (opcode, payload).
    fn read_all(r: &mut Reader, wire: &[u8], chunks: &[usize]) -> Vec<(u8, Vec<u8>)> {
        let mut got = Vec::new();
        let mut rest = wire;
        for &size in chunks.iter().cycle() {
            while let Some(m) = r.next_message().unwrap() {
                match m {
                    Message::Text(t) => got.push((TEXT, t.to_vec())),
                    Message::Binary(b) => got.push((BINARY, b.to_vec())),
                    Message::Close(_) => panic!("no close was sent"),
                }
            }
            if rest.is_empty() {
                break;
            }
            let mut chunk = &rest[..rest.len().min(size)];
            let (n, _) = r.read_from(&mut chunk).unwrap();
            rest = &rest[n..];
        }
        got
    }

    #[test]
    fn frames_carry_their_payload_with_the_right_length_encoding_and_mask() {
        for n in [0, 1, 7, 8, 9, 125, 126, 1000, 0xFFFF, 0x10000] {
            let payload: Vec<u8> = (0..n).map(|i| (i % 251) as u8).collect();
            for role in [CLIENT, Role::Server] {
                let mut f = Vec::new();
                encode(TEXT, &payload, role, &mut f);
                assert_eq!(f[1] & 0x80 != 0, role != Role::Server, "mask bit");
                assert_eq!(decode(&f), (0x81, payload.clone()), "length {n}");
            }
        }
    }

    #[test]
    fn each_end_reads_what_the_other_sends_split_anywhere() {
        let big = vec![b'a'; 70_000];
        for (send, read) in [(CLIENT, Role::Server), (Role::Server, CLIENT)] {
            let mut wire = frame(0x81, b"{\"t\":1}", send);
            wire.extend(frame(0x89, b"hi", send));
            wire.extend(frame(0x01, b"{\"t\":", send));
            wire.extend(frame(0x8A, b"", send));
            wire.extend(frame(0x80, b"2}", send));
            wire.extend(frame(0x82, &[1, 2, 3], send));
            wire.extend(frame(0x81, &big, send));
            let mut r = Reader::new(read, MAX, &wire[..3]);
            // Delivered 7 bytes at a time.
            let got = read_all(&mut r, &wire[3..], &[7]);
            let want = vec![
                (TEXT, b"{\"t\":1}".to_vec()),
                (TEXT, b"{\"t\":2}".to_vec()),
                (BINARY, vec![1, 2, 3]),
                (TEXT, big.clone()),
            ];
            assert_eq!(got, want);
            assert!(!r.mid_frame());
            // The ping was answered with a pong carrying its payload, masked by a client.
            assert_eq!(decode(&r.replies), (0x8A, b"hi".to_vec()));
            assert_eq!(r.replies[1] & 0x80 != 0, read != Role::Server);
        }
    }

    #[test]
    fn headers_need_all_their_bytes_and_refuse_what_the_peer_must_not_send() {
        let f = frame(0x81, &[b'x'; 300], Role::Server);
        assert_eq!(header(&f[..3], CLIENT, MAX).unwrap(), None);
        let h = header(&f, CLIENT, MAX).unwrap().unwrap();
        assert_eq!((h.fin, h.opcode, h.size, h.len), (true, TEXT, 4, 300));
        let f = frame(0x81, b"abc", CLIENT);
        assert_eq!(header(&f[..5], Role::Server, MAX).unwrap(), None, "key cut");
        let h = header(&f, Role::Server, MAX).unwrap().unwrap();
        assert_eq!((h.size, h.len, h.mask), (6, 3, Some([9, 8, 7, 6])));
        let err = |b: &[u8], role| header(b, role, MAX).unwrap_err();
        assert!(matches!(err(&[0x81, 0x85], CLIENT), FrameError::Masking(_)));
        assert!(matches!(
            err(&[0x81, 0x05], Role::Server),
            FrameError::Masking(_)
        ));
        assert_eq!(err(&[0xC1, 0x05], CLIENT), FrameError::Reserved);
        assert_eq!(err(&[0x09, 0x00], CLIENT), FrameError::BadControl);
        assert_eq!(err(&[0x89, 126, 0, 200], CLIENT), FrameError::BadControl);
        let mut big = vec![0x82, 127];
        big.extend_from_slice(&u64::MAX.to_be_bytes());
        let e = err(&big, CLIENT);
        assert!(matches!(e, FrameError::TooBig { .. }));
        assert_eq!(e.close_code(), CLOSE_TOO_BIG);
        assert_eq!(FrameError::Reserved.close_code(), CLOSE_PROTOCOL);
    }

    #[test]
    fn a_message_over_the_limit_is_refused_whole_or_in_fragments() {
        let mut r = Reader::new(Role::Server, 10, &frame(0x81, &[b'x'; 11], CLIENT));
        assert!(matches!(
            r.next_message(),
            Err(FrameError::TooBig { len: 11, max: 10 })
        ));
        let mut wire = frame(0x01, &[b'x'; 6], CLIENT);
        wire.extend(frame(0x80, &[b'x'; 6], CLIENT));
        let mut r = Reader::new(Role::Server, 10, &wire);
        assert!(matches!(
            r.next_message(),
            Err(FrameError::TooBig { len: 12, max: 10 })
        ));
    }

    #[test]
    fn a_close_is_echoed_unless_this_side_closed_first() {
        let close = frame(0x88, &close_payload(1001, "bye"), CLIENT);
        let mut r = Reader::new(Role::Server, MAX, &close);
        assert_eq!(r.next_message().unwrap(), Some(Message::Close(Some(1001))));
        assert_eq!(decode(&r.replies), (0x88, 1001u16.to_be_bytes().to_vec()));
        // A ping after the close is not answered.
        r.replies.clear();
        r.push(&frame(0x89, b"", CLIENT));
        assert_eq!(r.next_message().unwrap(), None);
        assert!(r.replies.is_empty());
        let mut r = Reader::new(CLIENT, MAX, &frame(0x88, &[], Role::Server));
        r.closing = true;
        assert_eq!(r.next_message().unwrap(), Some(Message::Close(None)));
        assert!(r.replies.is_empty());
        let mut r = Reader::new(CLIENT, MAX, &frame(0x88, &[3], Role::Server));
        assert_eq!(r.next_message(), Err(FrameError::BadClose));
    }

    #[test]
    fn a_close_code_a_peer_may_not_send_or_a_reason_not_utf8_fails_the_connection() {
        for code in [
            0u16, 999, 1004, 1005, 1006, 1015, 1016, 2000, 2999, 5000, 65535,
        ] {
            let close = frame(0x88, &close_payload(code, "bye"), CLIENT);
            let mut r = Reader::new(Role::Server, MAX, &close);
            let e = r.next_message().unwrap_err();
            assert_eq!(e, FrameError::BadCloseCode(code));
            assert_eq!(e.close_code(), CLOSE_PROTOCOL);
            assert!(r.replies.is_empty() && !r.closing, "{code} is not echoed");
        }
        for code in [
            1000u16, 1001, 1002, 1003, 1007, 1008, 1009, 1010, 1011, 1012, 1013, 1014, 3000, 3999,
            4000, 4999,
        ] {
            let close = frame(0x88, &close_payload(code, "bye"), CLIENT);
            let mut r = Reader::new(Role::Server, MAX, &close);
            assert_eq!(r.next_message().unwrap(), Some(Message::Close(Some(code))));
        }
        let mut payload = 1000u16.to_be_bytes().to_vec();
        payload.extend([b'o', 0xff, 0xfe]);
        let mut r = Reader::new(Role::Server, MAX, &frame(0x88, &payload, CLIENT));
        let e = r.next_message().unwrap_err();
        assert_eq!(e, FrameError::CloseReasonNotUtf8);
        assert_eq!(e.close_code(), CLOSE_INVALID_DATA);
        assert!(r.replies.is_empty());
    }

    #[test]
    fn a_frame_gets_its_room_only_when_read_on_and_holding_says_how_much_in_advance() {
        let wire = frame(0x82, &vec![7; 1 << 20], CLIENT);
        let mut r = Reader::new(Role::Server, 2 << 20, &wire[..100]);
        assert_eq!(r.next_message().unwrap(), None);
        assert!(r.mid_frame());
        // The header is in: nothing is reserved yet, but `holding` says what will be.
        assert!(r.buf.len() <= 2 * READ_CHUNK, "{}", r.buf.len());
        let holding = r.holding();
        assert!(holding >= wire.len(), "{holding}");
        let room = r.spare().len();
        assert_eq!(r.buf.len(), holding, "holding predicted the buffer");
        assert!(
            room >= wire.len() - 100,
            "room for the rest at once: {room}"
        );
        r.filled(0);
        let mut rest = &wire[100..];
        loop {
            let (n, _) = r.read_from(&mut rest).unwrap();
            assert_eq!(r.buf.len(), holding, "never moved nor grown again");
            if let Some(m) = r.next_message().unwrap() {
                assert!(matches!(m, Message::Binary(b) if b.len() == 1 << 20));
                break;
            }
            assert!(n > 0);
        }
        // Once emptied, the big buffer is given back (and `holding` says so first).
        assert!(r.holding() <= 2 * READ_CHUNK, "{}", r.holding());
        r.spare();
        assert!(r.buf.len() <= 2 * READ_CHUNK);
        // Small frames: holding stays at the base buffer.
        let mut r = Reader::new(Role::Server, MAX, &frame(0x81, b"{}", CLIENT)[..3]);
        assert_eq!(r.next_message().unwrap(), None);
        assert!(r.holding() <= 2 * READ_CHUNK);
    }

    #[test]
    fn a_cut_frame_is_pending_and_stray_frames_are_errors() {
        let mut r = Reader::new(CLIENT, MAX, &frame(0x81, b"abcdef", Role::Server)[..4]);
        assert_eq!(r.next_message().unwrap(), None);
        assert!(r.mid_frame());
        let mut r = Reader::new(CLIENT, MAX, &frame(0x80, b"x", Role::Server));
        assert_eq!(
            r.next_message(),
            Err(FrameError::OutOfSequence(CONTINUATION))
        );
        let mut wire = frame(0x01, b"x", Role::Server);
        wire.extend(frame(0x81, b"y", Role::Server));
        let mut r = Reader::new(CLIENT, MAX, &wire);
        assert_eq!(r.next_message(), Err(FrameError::OutOfSequence(TEXT)));
        let mut r = Reader::new(CLIENT, MAX, &frame(0x83, b"", Role::Server));
        assert_eq!(r.next_message(), Err(FrameError::UnknownOpcode(3)));
    }

    #[test]
    fn a_full_read_says_more_may_wait_and_a_big_buffer_is_given_back() {
        let mut r = Reader::new(CLIENT, 4 << 20, b"");
        let data = vec![0x81u8; 1 << 20];
        let (n, full) = r.read_from(&mut &data[..]).unwrap();
        assert!(full && n < data.len());
        let (n, full) = r.read_from(&mut &data[..10]).unwrap();
        assert!(!full && n == 10);
        let mut r = Reader::new(
            CLIENT,
            4 << 20,
            &frame(0x82, &vec![0; 3 << 20], Role::Server),
        );
        assert!(
            matches!(r.next_message().unwrap(), Some(Message::Binary(b)) if b.len() == 3 << 20)
        );
        assert!(r.spare().len() <= 2 * READ_CHUNK);
    }

    #[test]
    fn masking_matches_the_bytewise_definition_at_every_length() {
        for n in 0..40 {
            let data: Vec<u8> = (0..n).map(|i| (i * 37 % 256) as u8).collect();
            let key = [0xA1, 0x02, 0xF3, 0x54];
            let mut fast = data.clone();
            apply_mask(&mut fast, key);
            let slow: Vec<u8> = data
                .iter()
                .enumerate()
                .map(|(i, b)| b ^ key[i % 4])
                .collect();
            assert_eq!(fast, slow, "length {n}");
        }
    }

    #[test]
    fn a_close_reason_is_cut_at_a_character_boundary_within_125_bytes() {
        let p = close_payload(1000, &"é".repeat(100));
        assert!(p.len() <= 125);
        assert!(std::str::from_utf8(&p[2..]).is_ok());
        assert_eq!(&p[..2], &1000u16.to_be_bytes());
    }

    mod properties {
        use super::*;
        use proptest::prelude::*;

        /// One message to send: opcode, payload, fragment sizes, and
        /// whether a ping goes between its fragments.
        fn message() -> impl Strategy<Value = (u8, Vec<u8>, Vec<usize>, bool)> {
            let payload = prop_oneof![
                4 => prop::collection::vec(any::<u8>(), 0..200),
                1 => prop::collection::vec(any::<u8>(), 0..70_000),
            ];
            (
                prop_oneof![Just(TEXT), Just(BINARY)],
                payload,
                prop::collection::vec(1usize..5_000, 0..4),
                any::<bool>(),
            )
        }

        /// Encodes `m` by `role`, fragmented at the given sizes.
        fn encode_message(m: &(u8, Vec<u8>, Vec<usize>, bool), role: Role, out: &mut Vec<u8>) {
            let (opcode, payload, cuts, ping) = m;
            let mut rest = &payload[..];
            let mut first = true;
            for &n in cuts {
                if n >= rest.len() {
                    break;
                }
                let (piece, tail) = rest.split_at(n);
                let at = out.len();
                encode(if first { *opcode } else { CONTINUATION }, piece, role, out);
                out[at] &= 0x7F;
                if *ping {
                    encode(PING, b"p", role, out);
                }
                first = false;
                rest = tail;
            }
            encode(if first { *opcode } else { CONTINUATION }, rest, role, out);
        }

        proptest! {
            #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

            #[test]
            fn what_one_end_sends_the_other_reads_however_it_is_cut(
                messages in prop::collection::vec(message(), 1..6),
                chunks in prop::collection::vec(1usize..9_000, 1..20),
                client_sends in any::<bool>(),
            ) {
                let (send, read) = if client_sends {
                    (Role::Client { key: [3, 1, 4, 1] }, Role::Server)
                } else {
                    (Role::Server, Role::Client { key: [2, 7, 1, 8] })
                };
                let mut wire = Vec::new();
                for m in &messages {
                    encode_message(m, send, &mut wire);
                }
                let mut r = Reader::new(read, 1 << 20, &[]);
                let got = read_all(&mut r, &wire, &chunks);
                let want: Vec<_> = messages.iter().map(|(o, p, _, _)| (*o, p.clone())).collect();
                prop_assert_eq!(got, want);
                prop_assert!(!r.mid_frame());
                // One pong per ping, each a whole frame.
                let pings = messages
                    .iter()
                    .map(|(_, p, cuts, ping)| {
                        let mut left = p.len();
                        let mut n = 0;
                        for &c in cuts {
                            if c >= left { break; }
                            left -= c;
                            n += usize::from(*ping);
                        }
                        n
                    })
                    .sum::<usize>();
                let mut pongs = Reader::new(send, 1 << 20, &r.replies);
                prop_assert_eq!(pongs.next_message().unwrap(), None);
                prop_assert!(!pongs.mid_frame());
                let pong_len = if read == Role::Server { 3 } else { 7 };
                prop_assert_eq!(r.replies.len(), pings * pong_len);
            }

            #[test]
            fn random_bytes_never_panic(
                bytes in prop::collection::vec(any::<u8>(), 0..2_000),
                chunk in 1usize..300,
                server in any::<bool>(),
            ) {
                let role = if server { Role::Server } else { Role::Client { key: [0; 4] } };
                let mut r = Reader::new(role, 1_000, &[]);
                'feed: for piece in bytes.chunks(chunk) {
                    r.push(piece);
                    loop {
                        match r.next_message() {
                            Ok(Some(_)) => continue,
                            Ok(None) => break,
                            // A refusal ends the connection: nothing more is read.
                            Err(e) => {
                                prop_assert!([CLOSE_PROTOCOL, CLOSE_TOO_BIG, CLOSE_INVALID_DATA].contains(&e.close_code()));
                                break 'feed;
                            }
                        }
                    }
                }
            }
        }
    }
}
