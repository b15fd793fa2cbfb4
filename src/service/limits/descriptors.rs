//! The process's descriptor limit (RLIMIT_NOFILE) and the connection limit
//! it gives: every connection holds a descriptor, and a server out of
//! descriptors can accept nobody, not even `/healthz` (measured: 20,000 idle
//! connections left `accept` failing with EMFILE).

// Without the command line (`raise_limit` is called by `sved serve`), parts are unused.
#![cfg_attr(not(feature = "cli"), allow(dead_code))]

use rustix::process::{Resource, Rlimit, getrlimit, setrlimit};

/// Soft limit used when the hard limit is "unlimited" (Linux refuses
/// RLIM_INFINITY for RLIMIT_NOFILE; `fs.nr_open` defaults to this).
const UNLIMITED_CAP: u64 = 1 << 20;

/// Descriptors kept free of connections: the listener, the runtime's epoll
/// and wakers, the store's files, standard streams, and slack for the files
/// the server opens now and then.
fn reserve(limit: u64) -> u64 {
    64 + limit / 16
}

/// Raises the soft descriptor limit to the hard one, where allowed. Returns
/// (before, after) soft limits; an error leaves the limit as it was.
pub fn raise_limit() -> std::io::Result<(u64, u64)> {
    let Rlimit { current, maximum } = getrlimit(Resource::Nofile);
    let before = current.unwrap_or(UNLIMITED_CAP);
    let target = maximum.unwrap_or(UNLIMITED_CAP).max(before);
    if target > before {
        setrlimit(
            Resource::Nofile,
            Rlimit {
                current: Some(target),
                maximum,
            },
        )?;
    }
    Ok((before, soft_limit()))
}

/// The soft descriptor limit now.
pub fn soft_limit() -> u64 {
    getrlimit(Resource::Nofile).current.unwrap_or(UNLIMITED_CAP)
}

/// The connection limit: `configured`, or if zero what the soft descriptor
/// limit `limit` leaves after [`reserve`] for connections that hold
/// `per_connection` descriptors each (at least 1).
pub fn max_connections(configured: usize, limit: u64, per_connection: u64) -> usize {
    if configured > 0 {
        return configured;
    }
    let free = limit.saturating_sub(reserve(limit));
    usize::try_from(free / per_connection.max(1))
        .unwrap_or(usize::MAX)
        .max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_limit_leaves_a_reserve() {
        assert_eq!(max_connections(0, 20_000, 1), 20_000 - 64 - 1_250);
        assert_eq!(max_connections(0, 1_024, 1), 1_024 - 64 - 64);
        assert_eq!(max_connections(0, 1_024, 2), (1_024 - 128) / 2);
        assert_eq!(max_connections(0, 10, 1), 1, "never zero");
        assert_eq!(max_connections(7, 20_000, 1), 7, "configured wins");
    }

    #[test]
    fn raising_keeps_the_soft_limit_at_most_the_hard_one() {
        let (before, after) = raise_limit().expect("raise");
        assert!(after >= before);
        let hard = getrlimit(Resource::Nofile).maximum.unwrap_or(UNLIMITED_CAP);
        assert!(after <= hard.max(before));
    }
}
