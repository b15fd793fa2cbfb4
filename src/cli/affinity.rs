//! `sved serve --pin-workers`: each runtime worker thread bound to its own CPU.
//!
//! Left to the kernel, two busy workers that wake each other are often
//! placed on one CPU while the other runs something else (a load generator,
//! say), and then each waits for the other: measured over a Unix socket at
//! 100,000 frames/s on 2 cores, the workers spent 500-600 ms per second
//! waiting for a CPU while the machine was a third idle. Bound one per CPU,
//! they wait only for what else runs on their own CPU, and tokio's work
//! stealing moves tasks off a worker that is kept waiting.

use std::io;
use std::sync::atomic::{AtomicUsize, Ordering};

use rustix::thread::{CpuSet, sched_getaffinity, sched_setaffinity};

/// Hands the CPUs the process may use to the runtime's first `workers`
/// threads, one each, round-robin when there are more workers than CPUs.
///
/// Tokio starts its worker threads while the runtime is built, before any
/// blocking thread, so the first `workers` thread starts are the workers;
/// later threads (the blocking pool) keep the whole set.
#[derive(Debug)]
pub struct WorkerPins {
    cpus: Vec<usize>,
    workers: usize,
    started: AtomicUsize,
}

impl WorkerPins {
    /// Pins for `workers` threads over the CPUs this process is allowed on.
    pub fn new(workers: usize) -> io::Result<Self> {
        let allowed = sched_getaffinity(None)?;
        let cpus: Vec<usize> = (0..CpuSet::MAX_CPU)
            .filter(|&c| allowed.is_set(c))
            .collect();
        if cpus.is_empty() {
            return Err(io::Error::other("the process may run on no CPU"));
        }
        Ok(Self {
            cpus,
            workers,
            started: AtomicUsize::new(0),
        })
    }

    /// The CPU of the `i`th worker.
    pub fn cpu_of(&self, i: usize) -> usize {
        self.cpus[i % self.cpus.len()]
    }

    /// Binds the calling thread if it is one of the first `workers` to start
    /// (for `tokio::runtime::Builder::on_thread_start`). A refusal is logged,
    /// not fatal: the worker then runs unpinned.
    pub fn on_thread_start(&self) {
        let i = self.started.fetch_add(1, Ordering::Relaxed);
        if i >= self.workers {
            return;
        }
        let cpu = self.cpu_of(i);
        let mut set = CpuSet::new();
        set.set(cpu);
        match sched_setaffinity(None, &set) {
            Ok(()) => tracing::debug!(worker = i, cpu, "runtime worker pinned"),
            Err(e) => tracing::warn!(worker = i, cpu, error = %e, "cannot pin runtime worker"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn workers_are_dealt_the_allowed_cpus_round_robin() {
        let pins = WorkerPins::new(3).unwrap();
        let n = pins.cpus.len();
        assert!(pins.cpus.windows(2).all(|w| w[0] < w[1]));
        for i in 0..3 {
            assert_eq!(pins.cpu_of(i), pins.cpus[i % n]);
        }
    }

    #[test]
    fn only_the_first_threads_are_pinned() {
        let pins = std::sync::Arc::new(WorkerPins::new(1).unwrap());
        let allowed = sched_getaffinity(None).unwrap().count();
        let count = |pins: &std::sync::Arc<WorkerPins>| {
            let pins = pins.clone();
            std::thread::spawn(move || {
                pins.on_thread_start();
                sched_getaffinity(None).unwrap().count()
            })
            .join()
            .unwrap()
        };
        assert_eq!(count(&pins), 1, "the first thread is bound to one CPU");
        assert_eq!(count(&pins), allowed, "a later thread keeps the whole set");
    }
}
