//! A WebSocket's place on its session, taken before the upgrade is
//! answered and given back when the socket ends: producers and subscribers
//! together at most `--max-session-sockets`, subscribers alone at most
//! `--max-subscribers`.
//!
//! Each role has its own counter on the session; a place is taken by
//! counting it first, then checking the sum (sequentially consistent), so
//! that of two sockets racing for the last place at least one sees both
//! and gives its place back: the sum never goes over.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::service::error::ApiError;
use crate::service::session::Session;

/// Which counter a slot is on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Role {
    Producer,
    Subscriber,
}

/// A socket's place on a session, held while the socket is open.
pub struct Slot {
    session: Arc<Session>,
    role: Role,
}

fn counter(s: &Session, role: Role) -> &AtomicUsize {
    match role {
        Role::Producer => &s.producers,
        Role::Subscriber => &s.subscribers,
    }
}

fn sockets(s: &Session) -> usize {
    s.producers.load(Ordering::SeqCst) + s.subscribers.load(Ordering::SeqCst)
}

impl Slot {
    /// A producer's place, if the session has fewer than `max_sockets`.
    pub fn producer(s: &Arc<Session>, max_sockets: usize) -> Result<Self, ApiError> {
        s.producers.fetch_add(1, Ordering::SeqCst);
        Self::checked(s, Role::Producer, max_sockets)
    }

    /// A subscriber's place, if the session has fewer than `max_subscribers`
    /// subscribers and fewer than `max_sockets` sockets.
    pub fn subscriber(
        s: &Arc<Session>,
        max_subscribers: usize,
        max_sockets: usize,
    ) -> Result<Self, ApiError> {
        s.subscribers
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| {
                (n < max_subscribers).then_some(n + 1)
            })
            .map_err(|_| ApiError::TooManySubscribers(max_subscribers))?;
        Self::checked(s, Role::Subscriber, max_sockets)
    }

    /// Keeps the place just counted if the sum is within `max_sockets`.
    fn checked(s: &Arc<Session>, role: Role, max_sockets: usize) -> Result<Self, ApiError> {
        if sockets(s) > max_sockets {
            counter(s, role).fetch_sub(1, Ordering::SeqCst);
            return Err(ApiError::TooManySockets(max_sockets));
        }
        s.touch();
        Ok(Self {
            session: s.clone(),
            role,
        })
    }

    /// The session.
    pub fn session(&self) -> &Arc<Session> {
        &self.session
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        counter(&self.session, self.role).fetch_sub(1, Ordering::SeqCst);
        self.session.touch();
    }
}
