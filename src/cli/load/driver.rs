//! The run itself: the producer and subscriber sockets of a shard on one
//! thread, polled with mio.
//!
//! A paced run wakes on a tick (`--tick`, 1 ms by default): at each tick the
//! thread sends the frames now due and reads every answer that has arrived,
//! so a thousand sockets cost one wake-up per tick, not one per answer (on a
//! machine shared with the server, wake-ups are most of what a frame costs).
//! Answers are timed when they are read, so a latency is overstated by at
//! most one tick and never understated. An unpaced run, or `--tick 0`, waits
//! on the sockets themselves and handles each answer as it comes.

use std::collections::VecDeque;
use std::io::{ErrorKind, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use mio::event::{Event, Source};
use mio::net::{TcpStream, UnixStream};
use mio::{Events, Interest, Poll, Registry, Token};

use super::answer::{Verdict, check_fields, verdict};
use super::client::close_frame;
use super::http;
use super::plan::Plan;
use super::stats::Samples;
use crate::wire::websocket::{Message, Reader};

/// Longest wait for an answer before the socket is declared stuck.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(30);
/// Longest wait for the server's close frame at the end.
const CLOSE_TIMEOUT: Duration = Duration::from_secs(2);
/// How long subscribers may still receive after the last producer is done.
const SUBSCRIBER_GRACE: Duration = Duration::from_secs(10);
/// Readiness events taken per poll.
const EVENTS: usize = 1024;
/// Period of the stuck-socket and end-of-run checks.
const HOUSEKEEPING: Duration = Duration::from_millis(100);

/// What one producer socket saw.
#[derive(Default)]
pub struct SocketResult {
    pub latency: Samples,
    pub by_second: Vec<Samples>,
    pub lag: Samples,
    pub frames_sent: u64,
    pub samples_sent: u64,
    pub frames_answered: u64,
    pub samples_answered: u64,
    pub errors: u64,
    /// Answers neither an estimate of the frame's shape nor an error frame,
    /// or whose fields are not those asked for.
    pub unexpected: u64,
    /// Why the first unexpected answer was.
    pub unexpected_why: Option<String>,
    /// Payload bytes of the answers.
    pub answer_bytes: u64,
    pub last_answer: Option<Instant>,
    pub failure: Option<String>,
}

/// What one subscriber saw.
pub struct SubscriberResult {
    pub received: u64,
    pub lagged: u64,
    pub in_order: bool,
    pub latency: Samples,
}

/// A socket registered with the poller, of either kind.
enum Stream {
    Tcp(TcpStream),
    Unix(UnixStream),
}

impl std::io::Read for Stream {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self {
            Self::Tcp(s) => s.read(buf),
            Self::Unix(s) => s.read(buf),
        }
    }
}

impl Write for Stream {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match self {
            Self::Tcp(s) => s.write(buf),
            Self::Unix(s) => s.write(buf),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Source for Stream {
    fn register(&mut self, r: &Registry, t: Token, i: Interest) -> std::io::Result<()> {
        match self {
            Self::Tcp(s) => s.register(r, t, i),
            Self::Unix(s) => s.register(r, t, i),
        }
    }

    fn reregister(&mut self, r: &Registry, t: Token, i: Interest) -> std::io::Result<()> {
        match self {
            Self::Tcp(s) => s.reregister(r, t, i),
            Self::Unix(s) => s.reregister(r, t, i),
        }
    }

    fn deregister(&mut self, r: &Registry) -> std::io::Result<()> {
        match self {
            Self::Tcp(s) => s.deregister(r),
            Self::Unix(s) => s.deregister(r),
        }
    }
}

/// An open WebSocket: the socket, its reader and the bytes the kernel has
/// not taken yet.
pub struct Conn {
    io: Stream,
    reader: Reader,
    out: Vec<u8>,
    /// Registered for writability too (only while bytes are queued).
    writable: bool,
}

impl Conn {
    /// A connected socket (non-blocking) and what followed its handshake.
    pub fn new(stream: http::Stream, reader: Reader) -> std::io::Result<Self> {
        // Taken off the runtime's poller (non-blocking still) onto the driver's.
        let io = match stream {
            http::Stream::Tcp(s) => Stream::Tcp(TcpStream::from_std(s.into_std()?)),
            http::Stream::Unix(s) => Stream::Unix(UnixStream::from_std(s.into_std()?)),
        };
        Ok(Self {
            io,
            reader,
            out: Vec::new(),
            writable: false,
        })
    }

    /// Asks for writability events only while bytes wait for the kernel: a
    /// socket registered for them gets one each time the server reads (the
    /// kernel reports send space freed), which costs both sides a callback
    /// and the poller an event per frame.
    fn update_interest(&mut self, r: &Registry, t: Token) -> std::io::Result<()> {
        let want = !self.out.is_empty() || !self.reader.replies.is_empty();
        if want != self.writable {
            let i = if want {
                Interest::READABLE | Interest::WRITABLE
            } else {
                Interest::READABLE
            };
            self.io.reregister(r, t, i)?;
            self.writable = want;
        }
        Ok(())
    }

    /// Writes `frame` after whatever is queued; what the kernel does not take
    /// now is queued (and written when the socket is writable again).
    fn send(&mut self, frame: &[u8]) -> std::io::Result<()> {
        if self.out.is_empty() && self.reader.replies.is_empty() {
            let n = write_some(&mut self.io, frame)?;
            self.out.extend_from_slice(&frame[n..]);
            Ok(())
        } else {
            self.out.extend_from_slice(frame);
            self.flush()
        }
    }

    /// Writes queued bytes (and the reader's control replies) while the
    /// socket takes them.
    fn flush(&mut self) -> std::io::Result<()> {
        if !self.reader.replies.is_empty() {
            self.out.append(&mut self.reader.replies);
        }
        let n = write_some(&mut self.io, &self.out)?;
        self.out.drain(..n);
        Ok(())
    }

    /// Reads all that has arrived; true at the end of the stream.
    fn fill(&mut self) -> std::io::Result<bool> {
        loop {
            match self.reader.read_from(&mut self.io) {
                Ok((0, _)) => return Ok(true),
                Ok((_, true)) => continue,
                // A short read drained the socket (edge-triggered readiness).
                Ok((_, false)) => return Ok(false),
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(false),
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            }
        }
    }
}

/// Writes as much of `bytes` as the socket takes now.
fn write_some(io: &mut impl Write, bytes: &[u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < bytes.len() {
        match io.write(&bytes[n..]) {
            Ok(0) => return Err(ErrorKind::WriteZero.into()),
            Ok(k) => n += k,
            Err(e) if e.kind() == ErrorKind::WouldBlock => break,
            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

/// Where a socket is in its life.
#[derive(PartialEq, Eq)]
enum Phase {
    Running,
    /// Close frame sent at this time; waiting for the server's.
    Closing(Instant),
    Done,
}

/// One producer: sends the plan's frames, reads the answers in order.
struct Producer {
    conn: Conn,
    /// Intended time of this session's first frame.
    start: Instant,
    next: usize,
    answered: usize,
    /// Intended send times of the frames sent and not yet answered.
    dues: VecDeque<Instant>,
    last_progress: Instant,
    phase: Phase,
    /// The fields of an estimate answer have been checked (the first one's).
    fields_checked: bool,
    r: SocketResult,
}

impl Producer {
    /// A producer whose first frame is intended at `start`.
    fn new(conn: Conn, start: Instant, now: Instant) -> Self {
        Self {
            conn,
            start,
            next: 0,
            answered: 0,
            dues: VecDeque::new(),
            last_progress: now,
            phase: Phase::Running,
            fields_checked: false,
            r: SocketResult::default(),
        }
    }

    /// Handles a readiness event: writes what is queued, reads the answers,
    /// refills an unpaced window and closes once everything is answered.
    fn on_event(&mut self, ev: &Event, registry: &Registry, t: Token, run: &Run, paced: bool) {
        if self.phase == Phase::Done {
            return;
        }
        if ev.is_writable()
            && let Err(e) = self.conn.flush()
        {
            return self.fail(format!("send: {e}"));
        }
        if ev.is_readable() || ev.is_read_closed() || ev.is_error() {
            self.on_readable(&run.plan, run.start);
        }
        if !paced {
            self.fill_window(&run.plan, run.end, run.window);
        }
        self.maybe_close(&run.plan, run.end, paced);
        self.update_interest(registry, t);
    }

    fn fail(&mut self, why: String) {
        if self.r.failure.is_none() {
            self.r.failure = Some(why);
        }
        self.phase = Phase::Done;
    }

    /// Sends frame `next`, intended at `due`.
    fn send_next(&mut self, plan: &Plan, due: Instant) {
        let now = Instant::now();
        self.r.lag.push(now.saturating_duration_since(due));
        if self.dues.is_empty() {
            self.last_progress = now;
        }
        if let Err(e) = self.conn.send(&plan.frames[self.next]) {
            return self.fail(format!("send: {e}"));
        }
        self.dues.push_back(due);
        self.r.frames_sent += 1;
        self.r.samples_sent += plan.sizes[self.next];
        self.next += 1;
    }

    /// See [`Conn::update_interest`]; a failure ends the socket.
    fn update_interest(&mut self, r: &Registry, t: Token) {
        if self.phase != Phase::Done
            && let Err(e) = self.conn.update_interest(r, t)
        {
            self.fail(format!("poll: {e}"));
        }
    }

    /// Unpaced: keeps `window` frames in flight until `end`.
    fn fill_window(&mut self, plan: &Plan, end: Instant, window: usize) {
        while self.phase == Phase::Running
            && self.next < plan.frames.len()
            && self.dues.len() < window
            && Instant::now() < end
        {
            self.send_next(plan, Instant::now());
        }
    }

    /// Reads and accounts the answers that have arrived.
    fn on_readable(&mut self, plan: &Plan, run_start: Instant) {
        let eof = match self.conn.fill() {
            Ok(eof) => eof,
            Err(e) => return self.fail(format!("receive: {e}")),
        };
        let now = Instant::now();
        loop {
            let msg = match self.conn.reader.next_message() {
                Ok(Some(Message::Close(_))) => {
                    if self.phase == Phase::Running {
                        self.fail("closed by the server".into());
                    }
                    self.phase = Phase::Done;
                    let _ = self.conn.flush();
                    return;
                }
                Ok(Some(msg)) => msg,
                Ok(None) => break,
                Err(e) => return self.fail(format!("receive: {e:#}")),
            };
            let Some(due) = self.dues.pop_front() else {
                return self.fail("an answer to no frame".into());
            };
            let size = plan.sizes[self.answered];
            let mut v = verdict(&msg, plan.encoding, size);
            if v == Verdict::Estimates && !self.fields_checked {
                // Once per socket: the one answer decoded in full.
                self.fields_checked = true;
                if let Err(why) = check_fields(&msg, plan.fields) {
                    v = Verdict::Unexpected(why);
                }
            }
            self.r.answer_bytes += match msg {
                Message::Text(b) | Message::Binary(b) => b.len() as u64,
                Message::Close(_) => 0,
            };
            let latency = now.saturating_duration_since(due);
            self.r.latency.push(latency);
            let second = due.saturating_duration_since(run_start).as_secs() as usize;
            if self.r.by_second.len() <= second {
                self.r.by_second.resize_with(second + 1, Samples::default);
            }
            self.r.by_second[second].push(latency);
            self.r.frames_answered += 1;
            match v {
                Verdict::Estimates => self.r.samples_answered += size,
                Verdict::Error => self.r.errors += 1,
                Verdict::Unexpected(why) => {
                    self.r.unexpected += 1;
                    self.r.unexpected_why.get_or_insert(why);
                }
            }
            self.answered += 1;
            self.r.last_answer = Some(now);
            self.last_progress = now;
        }
        if let Err(e) = self.conn.flush() {
            return self.fail(format!("send: {e}"));
        }
        if eof {
            match self.phase {
                Phase::Running if self.conn.reader.mid_frame() => {
                    self.fail("socket closed inside a frame".into())
                }
                Phase::Running => self.fail("socket closed".into()),
                _ => self.phase = Phase::Done,
            }
        }
    }

    /// Starts the closing handshake once every frame is sent and answered.
    fn maybe_close(&mut self, plan: &Plan, end: Instant, paced: bool) {
        let sent_all = self.next >= plan.frames.len() || (!paced && Instant::now() >= end);
        if self.phase == Phase::Running && sent_all && self.dues.is_empty() {
            self.conn.reader.closing = true;
            match self.conn.send(&close_frame(plan.key)) {
                Ok(()) => self.phase = Phase::Closing(Instant::now()),
                Err(_) => self.phase = Phase::Done,
            }
        }
    }

    /// The stuck-socket and close timeouts.
    fn housekeeping(&mut self, now: Instant) {
        match self.phase {
            Phase::Running
                if !self.dues.is_empty() && now - self.last_progress >= ANSWER_TIMEOUT =>
            {
                self.fail("no answer for 30 s".into())
            }
            Phase::Closing(since) if now - since >= CLOSE_TIMEOUT => self.phase = Phase::Done,
            _ => {}
        }
    }
}

/// One subscriber: counts the estimates and checks their order.
struct Subscriber {
    conn: Conn,
    index: u64,
    last_t: f64,
    done: bool,
    r: SubscriberResult,
}

impl Subscriber {
    /// A subscriber that has received nothing yet.
    fn new(conn: Conn) -> Self {
        Self {
            conn,
            index: 0,
            last_t: f64::NEG_INFINITY,
            done: false,
            r: SubscriberResult {
                received: 0,
                lagged: 0,
                in_order: true,
                latency: Samples::default(),
            },
        }
    }

    /// Handles a readiness event (none once done).
    fn on_event(&mut self, registry: &Registry, t: Token, run: &Run) {
        if self.done {
            return;
        }
        self.on_readable(&run.plan, run.start, run.expected_now());
        if self.conn.update_interest(registry, t).is_err() {
            self.done = true;
        }
    }

    /// Reads the estimates that have arrived, up to `expected`.
    fn on_readable(&mut self, plan: &Plan, start: Instant, expected: u64) {
        let eof = self.conn.fill();
        let now = Instant::now();
        let batch = plan.sizes.first().copied().unwrap_or(1).max(1);
        while self.index < expected {
            let text = match self.conn.reader.next_message() {
                Ok(Some(Message::Text(text) | Message::Binary(text))) => text,
                Ok(Some(Message::Close(_))) | Err(_) => {
                    self.done = true;
                    break;
                }
                Ok(None) => break,
            };
            let (t, lagged) = leading_number(std::str::from_utf8(text).unwrap_or_default());
            if let Some(n) = lagged {
                self.r.lagged += n;
                self.index += n;
                continue;
            }
            if t.is_nan() || t < self.last_t {
                self.r.in_order = false;
            }
            self.last_t = t;
            if let Some(iv) = plan.interval {
                let due = start + iv.mul_f64((self.index / batch) as f64);
                self.r.latency.push(now.saturating_duration_since(due));
            }
            self.r.received += 1;
            self.index += 1;
        }
        let _ = self.conn.flush();
        if self.index >= expected || !matches!(eof, Ok(false)) {
            self.done = true;
        }
    }
}

/// The sockets one thread drives. Producers are in the order of their
/// sessions' start offsets, so frames fall due round-robin.
#[derive(Default)]
pub struct Shard {
    pub producers: Vec<(Conn, Instant)>,
    pub subscribers: Vec<Conn>,
    /// Its first producer is the first session's, the one subscribed to.
    pub first_session: bool,
}

/// How a shard runs.
pub struct Run {
    pub plan: Arc<Plan>,
    /// The run's start (second 0 of the timeline).
    pub start: Instant,
    /// Unpaced runs stop sending here.
    pub end: Instant,
    pub window: usize,
    /// Paced runs: wake every `tick` (zero: wake on the sockets).
    pub tick: Duration,
    /// Estimates each subscriber must receive, at most.
    pub expected: u64,
    /// Samples the first session's producer had answered, once it is done
    /// (`u64::MAX` until then): an unpaced run sends fewer than planned, and
    /// its subscribers then expect just those, not the grace period's end.
    pub first_answered: Arc<AtomicU64>,
    /// Producers not done yet, over all shards.
    pub producers_left: Arc<AtomicUsize>,
}

impl Run {
    /// Estimates each subscriber is to receive, as far as known now.
    fn expected_now(&self) -> u64 {
        self.expected
            .min(self.first_answered.load(Ordering::Acquire))
    }
}

/// A shard's producers in [`Run::producers_left`] until released.
struct Counted<'a> {
    left: &'a AtomicUsize,
    mine: usize,
    done: std::cell::Cell<bool>,
}

impl Counted<'_> {
    fn release(&self) {
        if !self.done.replace(true) {
            self.left.fetch_sub(self.mine, Ordering::AcqRel);
        }
    }
}

impl Drop for Counted<'_> {
    fn drop(&mut self) {
        self.release();
    }
}

/// What a shard's sockets saw: its producers', then its subscribers'.
pub type ShardResults = (Vec<SocketResult>, Vec<SubscriberResult>);

/// Drives a shard to the end of the run.
pub fn drive(shard: Shard, run: &Run) -> Result<ShardResults> {
    ShardDriver::new(shard, run)?.run_to_end()
}

/// A shard's sockets. A poll token is a producer's index, or the number of
/// producers plus a subscriber's.
struct Sockets {
    producers: Vec<Producer>,
    subscribers: Vec<Subscriber>,
}

impl Sockets {
    /// The shard's connections, none of them started.
    fn new(producers: Vec<(Conn, Instant)>, subscribers: Vec<Conn>, now: Instant) -> Self {
        Self {
            producers: producers
                .into_iter()
                .map(|(conn, start)| Producer::new(conn, start, now))
                .collect(),
            subscribers: subscribers.into_iter().map(Subscriber::new).collect(),
        }
    }

    /// Registers every socket under its token.
    fn register(&mut self, registry: &Registry) -> std::io::Result<()> {
        let conns = self
            .producers
            .iter_mut()
            .map(|p| &mut p.conn)
            .chain(self.subscribers.iter_mut().map(|s| &mut s.conn));
        for (t, conn) in conns.enumerate() {
            registry.register(&mut conn.io, Token(t), Interest::READABLE)?;
            conn.update_interest(registry, Token(t))?;
        }
        Ok(())
    }

    /// Hands a readiness event to the socket it is for.
    fn on_event(&mut self, ev: &Event, registry: &Registry, run: &Run, paced: bool) {
        let t = ev.token();
        let np = self.producers.len();
        if let Some(p) = self.producers.get_mut(t.0) {
            p.on_event(ev, registry, t, run, paced);
        } else if let Some(s) = self.subscribers.get_mut(t.0 - np) {
            s.on_event(registry, t, run);
        }
    }
}

/// Paced runs: the next frame due is frame `k` of producer `i`, round-robin.
struct Schedule {
    k: usize,
    i: usize,
    interval: Duration,
}

impl Schedule {
    /// When the next frame falls due, if one is left.
    fn next_due(&self, producers: &[Producer], frames: usize) -> Option<Instant> {
        let p = producers.get(self.i).filter(|_| self.k < frames)?;
        Some(p.start + self.interval.mul_f64(self.k as f64))
    }

    /// Sends, in turn, every frame due by `now`.
    fn send_due(&mut self, producers: &mut [Producer], plan: &Plan, r: &Registry, now: Instant) {
        while let Some(due) = self.next_due(producers, plan.frames.len())
            && due <= now
        {
            let p = &mut producers[self.i];
            if p.phase == Phase::Running && p.next == self.k {
                p.send_next(plan, due);
                p.update_interest(r, Token(self.i));
            }
            self.i += 1;
            if self.i == producers.len() {
                (self.i, self.k) = (0, self.k + 1);
            }
        }
    }
}

/// A shard on its thread: the poller, the sockets and where the run is.
struct ShardDriver<'a> {
    run: &'a Run,
    /// However the shard ends (done, an error, a panic), its producers stop
    /// counting, so that the other shards' subscribers are not waited for.
    counted: Counted<'a>,
    /// Its first producer is the first session's (see [`Shard`]).
    first_session: bool,
    paced: bool,
    /// Paced with a tick: sleep to each tick, then poll without waiting.
    poll_ticks: bool,
    poll: Poll,
    events: Events,
    sockets: Sockets,
    schedule: Schedule,
    next_tick: Instant,
    last_housekeeping: Instant,
    /// Every producer of this shard is done (and released from the count).
    mine_done: bool,
    /// Subscribers receive until here once every producer is done.
    grace_end: Option<Instant>,
}

impl<'a> ShardDriver<'a> {
    /// Takes the shard's sockets onto a poller of its own.
    fn new(shard: Shard, run: &'a Run) -> Result<Self> {
        let counted = Counted {
            left: &run.producers_left,
            mine: shard.producers.len(),
            done: std::cell::Cell::new(false),
        };
        let paced = run.plan.interval.is_some();
        let poll = Poll::new().context("creating the poller")?;
        let now = Instant::now();
        let mut sockets = Sockets::new(shard.producers, shard.subscribers, now);
        sockets.register(poll.registry())?;
        Ok(Self {
            run,
            counted,
            first_session: shard.first_session,
            paced,
            poll_ticks: paced && !run.tick.is_zero(),
            poll,
            events: Events::with_capacity(EVENTS),
            sockets,
            schedule: Schedule {
                k: 0,
                i: 0,
                interval: run.plan.interval.unwrap_or_default(),
            },
            next_tick: run.start,
            last_housekeeping: now,
            mine_done: false,
            grace_end: None,
        })
    }

    /// Runs until the shard's producers are done and its subscribers have
    /// every estimate (or the grace period is over).
    fn run_to_end(mut self) -> Result<ShardResults> {
        if !self.paced {
            self.start_unpaced();
        }
        loop {
            let now = Instant::now();
            if self.paced {
                let registry = self.poll.registry();
                let producers = &mut self.sockets.producers;
                self.schedule
                    .send_due(producers, &self.run.plan, registry, now);
            }
            let timeout = self.wait(now);
            self.take_events(timeout)?;
            let now = Instant::now();
            if now - self.last_housekeeping < HOUSEKEEPING {
                continue;
            }
            self.last_housekeeping = now;
            if self.housekeeping(now) {
                break;
            }
        }
        Ok(self.finish())
    }

    /// Unpaced: waits for the run's start, then fills every window.
    fn start_unpaced(&mut self) {
        let run = self.run;
        std::thread::sleep(run.start.saturating_duration_since(Instant::now()));
        for (i, p) in self.sockets.producers.iter_mut().enumerate() {
            p.fill_window(&run.plan, run.end, run.window);
            p.update_interest(self.poll.registry(), Token(i));
        }
    }

    /// How long the next poll may wait. A ticked run sleeps to its next tick
    /// here and then does not wait; others wait for the next frame due. At
    /// most one housekeeping period either way.
    fn wait(&mut self, now: Instant) -> Duration {
        let frames = self.run.plan.frames.len();
        let timeout = if self.poll_ticks {
            while self.next_tick <= now {
                self.next_tick += self.run.tick;
            }
            std::thread::sleep(self.next_tick - now);
            Duration::ZERO
        } else if self.paced
            && let Some(due) = self.schedule.next_due(&self.sockets.producers, frames)
        {
            due.saturating_duration_since(now)
        } else {
            HOUSEKEEPING
        };
        timeout.min(HOUSEKEEPING)
    }

    /// Polls once and handles the events, and again at once while a poll
    /// fills the whole set.
    fn take_events(&mut self, mut timeout: Duration) -> Result<()> {
        loop {
            match self.poll.poll(&mut self.events, Some(timeout)) {
                Ok(()) => {}
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => return Err(e).context("polling the sockets"),
            }
            let mut count = 0;
            for ev in self.events.iter() {
                count += 1;
                self.sockets
                    .on_event(ev, self.poll.registry(), self.run, self.paced);
            }
            // A full set of events may have left others ready: take them now.
            if count < EVENTS {
                return Ok(());
            }
            timeout = Duration::ZERO;
        }
    }

    /// The periodic checks (stuck sockets, the closing handshakes, the end of
    /// the run); true once the shard is done.
    fn housekeeping(&mut self, now: Instant) -> bool {
        let run = self.run;
        let producers = &mut self.sockets.producers;
        for (i, p) in producers.iter_mut().enumerate() {
            p.maybe_close(&run.plan, run.end, self.paced);
            p.housekeeping(now);
            p.update_interest(self.poll.registry(), Token(i));
        }
        if self.first_session
            && let Some(first) = producers.first()
            && first.phase == Phase::Done
        {
            run.first_answered
                .fetch_min(first.r.samples_answered, Ordering::AcqRel);
        }
        if !self.mine_done && producers.iter().all(|p| p.phase == Phase::Done) {
            self.mine_done = true;
            self.counted.release();
        }
        if !self.mine_done || run.producers_left.load(Ordering::Acquire) != 0 {
            return false;
        }
        let grace = *self.grace_end.get_or_insert(now + SUBSCRIBER_GRACE);
        let expected = run.expected_now();
        now >= grace
            || self
                .sockets
                .subscribers
                .iter()
                .all(|s| s.done || s.index >= expected)
    }

    /// Closes the subscribers and hands back what every socket saw.
    fn finish(mut self) -> ShardResults {
        for s in &mut self.sockets.subscribers {
            let _ = s.conn.send(&close_frame(self.run.plan.key));
        }
        let Sockets {
            producers,
            subscribers,
        } = self.sockets;
        (
            producers.into_iter().map(|p| p.r).collect(),
            subscribers.into_iter().map(|s| s.r).collect(),
        )
    }
}

/// The `t` of an estimate (`{"seq":N,"t": ...` or `{"t": ...` first, as the
/// server writes it), or the `n` of `{"lagged": n}`, without parsing the
/// whole object.
fn leading_number(text: &str) -> (f64, Option<u64>) {
    let number = |rest: &str| {
        let end = rest.find([',', '}']).unwrap_or(rest.len());
        rest[..end].trim().to_string()
    };
    if let Some(rest) = text.strip_prefix("{\"lagged\":") {
        return (f64::NAN, number(rest).parse().ok());
    }
    // Past a leading seq (its digits and a comma) to the t after it.
    let members = text.strip_prefix('{').unwrap_or_default();
    let members = members
        .strip_prefix("\"seq\":")
        .and_then(|rest| {
            let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
            rest[digits..].strip_prefix(',')
        })
        .unwrap_or(members);
    if let Some(rest) = members.strip_prefix("\"t\":") {
        return (number(rest).parse().unwrap_or(f64::NAN), None);
    }
    let v: serde_json::Value = serde_json::from_str(text).unwrap_or_default();
    match v.get("lagged").and_then(|n| n.as_u64()) {
        Some(n) => (f64::NAN, Some(n)),
        None => (
            v.get("t").and_then(|t| t.as_f64()).unwrap_or(f64::NAN),
            None,
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::leading_number;

    #[test]
    fn reads_t_and_lagged() {
        assert_eq!(leading_number(r#"{"t":0.25,"centre":[1]}"#), (0.25, None));
        assert_eq!(
            leading_number(r#"{"seq":41,"t":0.5,"centre":[1]}"#),
            (0.5, None)
        );
        assert_eq!(leading_number(r#"{"lagged":7}"#).1, Some(7));
        assert_eq!(leading_number(r#"{"centre":[1],"t":2}"#), (2.0, None));
        assert!(leading_number("nonsense").0.is_nan());
    }
}
