//! Accepted Unix-socket connections, registered with the reactor for
//! readability only.
//!
//! tokio registers a socket for both directions at once (edge-triggered).
//! On a Unix stream socket the kernel signals writability every time the
//! peer reads what was sent (`unix_write_space` on each consumed buffer), so
//! each answered frame cost the server a second epoll event, and the peer's
//! read a wake-up call into the server's epoll: 2.0 events per frame,
//! measured at 1,000 sessions. A [`Conn`] asks to hear of writability only
//! while a write is blocked, through a duplicate of its descriptor
//! registered for that alone (epoll registers descriptors, not sockets).

use std::io::{self, IoSlice, Write};
use std::net::Shutdown;
use std::os::fd::{AsFd, OwnedFd};
use std::os::unix::net::UnixStream;
use std::pin::Pin;
use std::task::{Context, Poll, ready};

use tokio::io::unix::AsyncFd;
use tokio::io::{AsyncRead, AsyncWrite, Interest, ReadBuf};
use tokio::net::UnixListener;
use tokio::net::unix::SocketAddr;

/// Types that own their descriptor: it stays open, and the same, for as
/// long as the value lives.
trait OwnsFd: std::os::fd::AsRawFd {}
impl OwnsFd for UnixStream {}
impl OwnsFd for OwnedFd {}

/// Registers `owner` with the reactor for `interest`.
fn register<T: OwnsFd>(owner: T, interest: Interest) -> io::Result<AsyncFd<T>> {
    // SAFETY: `owner` owns its descriptor (`OwnsFd`), which therefore stays
    // open and refers to the same socket for as long as the `AsyncFd` holds
    // `owner`: what `register_with_interest` requires.
    unsafe { AsyncFd::register_with_interest(owner, interest) }.map_err(|e| e.into_parts().1)
}

/// A connected Unix stream socket: readable interest always, writable
/// interest only while a write waits.
pub struct Conn {
    sock: AsyncFd<UnixStream>,
    /// A duplicate of `sock`'s descriptor registered for writability, while
    /// a write is blocked.
    blocked: Option<AsyncFd<OwnedFd>>,
}

impl Conn {
    /// Registers `sock` (made non-blocking) for readability.
    pub fn new(sock: UnixStream) -> io::Result<Self> {
        sock.set_nonblocking(true)?;
        Ok(Self {
            sock: register(sock, Interest::READABLE)?,
            blocked: None,
        })
    }

    /// Runs the write `op` until it does not block, registering for
    /// writability only once it has blocked, and dropping that registration
    /// once a write goes through.
    fn poll_write_with<R>(
        &mut self,
        cx: &mut Context<'_>,
        mut op: impl FnMut(&UnixStream) -> io::Result<R>,
    ) -> Poll<io::Result<R>> {
        let Self { sock, blocked } = self;
        if blocked.is_none() {
            match op(sock.get_ref()) {
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    let dup = sock.get_ref().as_fd().try_clone_to_owned()?;
                    *blocked = Some(register(dup, Interest::WRITABLE)?);
                }
                done => return Poll::Ready(done),
            }
        }
        let Some(waiting) = blocked.as_ref() else {
            unreachable!("registered above")
        };
        loop {
            let mut guard = ready!(waiting.poll_write_ready(cx))?;
            if let Ok(done) = guard.try_io(|_| op(sock.get_ref())) {
                drop(guard);
                if done.is_ok() {
                    *blocked = None;
                }
                return Poll::Ready(done);
            }
        }
    }
}

impl AsyncRead for Conn {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        loop {
            let mut guard = ready!(this.sock.poll_read_ready(cx))?;
            // SAFETY: only `recv` writes to these bytes, and it never writes
            // uninitialised ones (socket2's promise); none is de-initialised.
            // Read into uninitialised memory: hyper hands every read a buffer
            // it calls uninitialised, and zero-filling 8 KiB per frame first
            // cost 2 % of the server's time.
            let dst = unsafe { buf.unfilled_mut() };
            let want = dst.len();
            match guard.try_io(|s| socket2::SockRef::from(s.get_ref()).recv(dst)) {
                Ok(Ok(n)) => {
                    // A short read drained the socket: no need to find that
                    // out with one more read (tokio's own streams do the same;
                    // data arriving meanwhile raises a new event).
                    if n < want {
                        guard.clear_ready();
                    }
                    // SAFETY: `recv` initialised the first `n` bytes.
                    unsafe { buf.assume_init(n) };
                    buf.advance(n);
                    return Poll::Ready(Ok(()));
                }
                Ok(Err(e)) => return Poll::Ready(Err(e)),
                Err(_would_block) => continue,
            }
        }
    }
}

impl AsyncWrite for Conn {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        self.get_mut().poll_write_with(cx, |mut s| s.write(buf))
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        self.get_mut()
            .poll_write_with(cx, |mut s| s.write_vectored(bufs))
    }

    fn is_write_vectored(&self) -> bool {
        true
    }

    fn poll_flush(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(Ok(()))
    }

    fn poll_shutdown(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(self.sock.get_ref().shutdown(Shutdown::Write))
    }
}

/// A Unix listener for `axum::serve` whose connections are [`Conn`]s.
pub struct Accept(pub UnixListener);

impl axum::serve::Listener for Accept {
    type Io = Conn;
    type Addr = SocketAddr;

    async fn accept(&mut self) -> (Conn, SocketAddr) {
        loop {
            // axum's own accept loop: it retries (and backs off) on errors.
            let (sock, addr) = axum::serve::Listener::accept(&mut self.0).await;
            match sock.into_std().and_then(Conn::new) {
                Ok(conn) => return (conn, addr),
                Err(e) => tracing::warn!(error = %e, "accepted connection not registered"),
            }
        }
    }

    fn local_addr(&self) -> io::Result<SocketAddr> {
        self.0.local_addr()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};

    fn pair() -> (Conn, UnixStream) {
        let (a, b) = UnixStream::pair().unwrap();
        (Conn::new(a).unwrap(), b)
    }

    #[tokio::test]
    async fn reads_and_writes_both_ways() {
        let (mut conn, mut peer) = pair();
        peer.write_all(b"ping").unwrap();
        let mut got = [0u8; 4];
        conn.read_exact(&mut got).await.unwrap();
        assert_eq!(&got, b"ping");
        conn.write_all(b"pong").await.unwrap();
        let mut back = [0u8; 4];
        peer.read_exact(&mut back).unwrap();
        assert_eq!(&back, b"pong");
        // Into uninitialised spare capacity, as hyper reads.
        peer.write_all(b"uninit").unwrap();
        let mut spare = Vec::with_capacity(64);
        let n = conn.read_buf(&mut spare).await.unwrap();
        assert_eq!((n, &spare[..]), (6, &b"uninit"[..]));
        conn.shutdown().await.unwrap();
        assert_eq!(peer.read(&mut back).unwrap(), 0, "EOF after shutdown");
    }

    #[tokio::test]
    async fn a_read_waits_for_data_and_sees_eof() {
        let (mut conn, peer) = pair();
        let reader = tokio::spawn(async move {
            let mut all = Vec::new();
            conn.read_to_end(&mut all).await.unwrap();
            all
        });
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        let mut peer = peer;
        peer.write_all(b"late").unwrap();
        drop(peer);
        assert_eq!(reader.await.unwrap(), b"late");
    }

    /// A write that fills the socket's buffer waits for the peer to read
    /// (through the writable registration) and then completes; the
    /// registration is dropped once the writes go through again.
    #[tokio::test]
    async fn a_blocked_write_completes_once_the_peer_reads() {
        let (mut conn, mut peer) = pair();
        let total = 8 << 20; // far beyond any socket buffer
        let data: Vec<u8> = (0..total).map(|i| (i % 251) as u8).collect();
        let expect = data.clone();
        let writer = tokio::spawn(async move {
            conn.write_all(&data).await.unwrap();
            assert!(conn.blocked.is_none(), "writable interest dropped");
            conn
        });
        let reader = std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(50));
            let mut got = vec![0u8; total];
            peer.read_exact(&mut got).unwrap();
            got
        });
        let _conn = writer.await.unwrap();
        assert!(reader.join().unwrap() == expect, "every byte, in order");
    }
}
