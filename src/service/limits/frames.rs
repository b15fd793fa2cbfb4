//! The bytes all WebSockets together may hold for messages still arriving
//! (`--max-partial-frame-bytes`). Without it a peer that sends the header
//! of a 2 MiB frame, then trickles the payload, makes the server reserve
//! 2 MiB for as long as it keeps trickling: 200 such sockets held 978 MB.
//! Each socket holds a share ([`Held`]) sized to what its reader holds, and
//! may not read on when the budget has no room for it.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The shared budget (zero capacity: no limit).
#[derive(Debug)]
pub struct FrameBudget {
    cap: usize,
    used: AtomicUsize,
}

/// A socket's share would take the budget over its capacity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "{want} bytes for an unfinished message would take the server over its {cap} bytes for all of them ({used} in use)"
)]
pub struct OverBudget {
    /// The share asked for.
    pub want: usize,
    /// What the other sockets held then.
    pub used: usize,
    /// The capacity.
    pub cap: usize,
}

impl OverBudget {
    /// Whether the share alone is over the capacity (it can never fit).
    pub fn alone(&self) -> bool {
        self.want > self.cap
    }
}

impl FrameBudget {
    /// A budget of `cap` bytes; 0: unlimited.
    pub fn new(cap: usize) -> Arc<Self> {
        Arc::new(Self {
            cap,
            used: AtomicUsize::new(0),
        })
    }

    /// Bytes held now by all sockets.
    pub fn used(&self) -> usize {
        self.used.load(Ordering::Relaxed)
    }

    /// Takes `more` bytes, if there is room.
    fn take(&self, more: usize) -> Result<(), OverBudget> {
        let cap = self.cap;
        self.used
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |used| {
                let next = used.checked_add(more)?;
                (cap == 0 || next <= cap).then_some(next)
            })
            .map(|_| ())
            .map_err(|used| OverBudget {
                want: more,
                used,
                cap,
            })
    }

    fn give(&self, less: usize) {
        self.used.fetch_sub(less, Ordering::AcqRel);
    }
}

/// One socket's share of a budget, given back when dropped.
#[derive(Debug)]
pub struct Held {
    budget: Arc<FrameBudget>,
    bytes: usize,
}

impl Held {
    /// No bytes of `budget` yet.
    pub fn new(budget: Arc<FrameBudget>) -> Self {
        Self { budget, bytes: 0 }
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.bytes
    }

    /// Holds `bytes` in all, more or fewer than now; growing fails (and
    /// holds what it held) when the budget has no room.
    pub fn resize(&mut self, bytes: usize) -> Result<(), OverBudget> {
        if bytes > self.bytes {
            self.budget
                .take(bytes - self.bytes)
                .map_err(|e| OverBudget { want: bytes, ..e })?;
        } else {
            self.budget.give(self.bytes - bytes);
        }
        self.bytes = bytes;
        Ok(())
    }
}

impl Drop for Held {
    fn drop(&mut self) {
        self.budget.give(self.bytes);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shares_fit_the_capacity_together_and_are_given_back() {
        let b = FrameBudget::new(100);
        let mut x = Held::new(b.clone());
        let mut y = Held::new(b.clone());
        x.resize(60).unwrap();
        let e = y.resize(50).unwrap_err();
        assert_eq!((e.want, e.used, e.cap, e.alone()), (50, 60, 100, false));
        assert_eq!((y.bytes(), b.used()), (0, 60), "a refusal takes nothing");
        y.resize(40).unwrap();
        assert!(y.resize(101).unwrap_err().alone());
        x.resize(10).unwrap();
        assert_eq!(b.used(), 50);
        drop(x);
        assert_eq!(b.used(), 40);
        drop(y);
        assert_eq!(b.used(), 0);
        let unlimited = FrameBudget::new(0);
        Held::new(unlimited.clone()).resize(usize::MAX / 2).unwrap();
        assert_eq!(unlimited.used(), 0);
    }
}
