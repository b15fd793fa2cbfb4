//! The samples a session with a reorder window can go back over: those
//! applied within the window, in time order, each with the seq of its
//! current estimate, and the estimator before every [`EVERY`]th of them (a
//! checkpoint). A late sample is put in its place by starting from the
//! checkpoint before it and re-applying what follows (docs/api.md, late
//! and out-of-order samples); what is older than the window is let go.

use std::collections::VecDeque;

use crate::core::Estimator;
use crate::wire::Sample;

/// A checkpoint is taken before every `EVERY`th sample held: a late sample
/// re-applies at most `EVERY - 1` samples before its place.
pub const EVERY: u64 = 8;

/// The most samples held: a window at a high rate is shortened to them.
pub const MAX_HELD: usize = 2048;

/// The largest reorder window, seconds.
pub const MAX_WINDOW: f64 = 3600.0;

/// A sample held, and the seq of its current estimate.
#[derive(Clone, Debug)]
pub struct HeldSample {
    /// The sample as it came.
    pub sample: Sample,
    /// The seq of its latest estimate.
    pub seq: u64,
}

/// Why a late sample cannot be put in its place.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error(
    "t = {t} is before {from}, the earliest time a late sample can still be put in its place ({why})"
)]
pub struct TooLate {
    /// The sample's time.
    pub t: f64,
    /// The earliest time accepted.
    pub from: f64,
    /// What sets it.
    pub why: &'static str,
}

/// Where a late sample goes: before `samples[at]`, starting from
/// checkpoint `checkpoint`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Place {
    /// Its index among the samples held (after those with the same or an
    /// earlier time).
    pub at: usize,
    /// The checkpoint to start from (the latest at or before `at`).
    pub checkpoint: usize,
}

/// The samples a session can go back over.
#[derive(Clone, Debug)]
pub struct Reorder {
    window: f64,
    /// No late sample may be before this: the last sample let go (or the
    /// estimator's start, or a reset).
    floor: f64,
    /// Samples held, in time order (ties in arrival order).
    samples: VecDeque<HeldSample>,
    /// (position, the estimator before the sample at that position),
    /// positions counted over every sample ever held: the first is `base`.
    checkpoints: VecDeque<(u64, Estimator)>,
    /// Position of `samples[0]`.
    base: u64,
}

impl Reorder {
    /// An empty window of `window` seconds whose estimator stands at `t`.
    pub fn new(window: f64, t: f64) -> Self {
        Self {
            window,
            floor: t,
            samples: VecDeque::new(),
            checkpoints: VecDeque::new(),
            base: 0,
        }
    }

    /// The window, seconds.
    pub fn window(&self) -> f64 {
        self.window
    }

    /// Lets go of every sample: the estimator restarted at `t` (a reset,
    /// a model change); nothing before it can be re-applied.
    pub fn clear(&mut self, t: f64) {
        *self = Self::new(self.window, t);
    }

    /// Where a sample at `t`, before the last sample time `last`, goes; or
    /// why it is too late.
    pub fn place(&self, t: f64, last: f64) -> Result<Place, TooLate> {
        let from_window = last - self.window;
        if t < from_window {
            return Err(TooLate {
                t,
                from: from_window,
                why: "the session's reorder_window before its last sample",
            });
        }
        if t < self.floor || self.checkpoints.is_empty() {
            return Err(TooLate {
                t,
                from: self.floor,
                why: "the oldest sample still held for reordering",
            });
        }
        let at = self.samples.partition_point(|h| h.sample.t <= t);
        let pos = self.base + at as u64;
        let checkpoint = self.checkpoints.partition_point(|(p, _)| *p <= pos) - 1;
        Ok(Place { at, checkpoint })
    }

    /// The checkpoint `k`: its index among the samples held, and its estimator.
    pub fn checkpoint(&self, k: usize) -> (usize, &Estimator) {
        let (pos, est) = &self.checkpoints[k];
        ((*pos - self.base) as usize, est)
    }

    /// The samples held.
    pub fn samples(&self) -> &VecDeque<HeldSample> {
        &self.samples
    }

    /// Whether a checkpoint is due before the sample at index `at`.
    pub fn due(&self, at: usize) -> bool {
        (self.base + at as u64).is_multiple_of(EVERY)
    }

    /// Before an in-order sample is applied to `est`: its checkpoint, if due.
    pub fn before(&mut self, est: &Estimator) {
        let at = self.samples.len();
        let pos = self.base + at as u64;
        let taken = self.checkpoints.back().is_some_and(|(p, _)| *p == pos);
        if !taken && (self.checkpoints.is_empty() || self.due(at)) {
            self.checkpoints.push_back((pos, est.clone()));
        }
    }

    /// After an in-order sample was applied (its estimate `seq`; the
    /// estimator now at `last`): held, and what the window no longer needs
    /// let go.
    pub fn after(&mut self, sample: &Sample, seq: u64, last: f64) {
        self.samples.push_back(HeldSample {
            sample: sample.clone(),
            seq,
        });
        self.trim(last);
    }

    /// Takes the late sample's re-application: `sample` now held at
    /// `place.at`, the later ones' new `seqs`, and the checkpoints taken
    /// on the way (`taken`: positions relative to the samples held, after
    /// the insertion).
    pub fn insert(
        &mut self,
        place: Place,
        sample: HeldSample,
        seqs: &[u64],
        taken: Vec<(usize, Estimator)>,
        last: f64,
    ) {
        let pos = self.base + place.at as u64;
        // Checkpoints after the late sample's place held the old future.
        while self.checkpoints.back().is_some_and(|(p, _)| *p > pos) {
            self.checkpoints.pop_back();
        }
        let base = self.base;
        for (at, est) in taken {
            let p = base + at as u64;
            if self.checkpoints.back().is_none_or(|(q, _)| *q < p) {
                self.checkpoints.push_back((p, est));
            }
        }
        self.samples.insert(place.at, sample);
        for (h, seq) in self.samples.iter_mut().skip(place.at + 1).zip(seqs) {
            h.seq = *seq;
        }
        self.trim(last);
    }

    /// Lets go of the oldest checkpoint's samples while they are all older
    /// than the window, or too many are held.
    fn trim(&mut self, last: f64) {
        while self.checkpoints.len() >= 2 {
            let next = (self.checkpoints[1].0 - self.base) as usize;
            let newest_dropped = self.samples[next - 1].sample.t;
            let old = newest_dropped < last - self.window;
            if !(old || self.samples.len() > MAX_HELD) {
                break;
            }
            self.checkpoints.pop_front();
            self.samples.drain(..next);
            self.base += next as u64;
            self.floor = self.floor.max(newest_dropped);
        }
    }

    /// What a snapshot keeps of it: its floor, the first checkpoint's
    /// position and estimator, and the samples held (the later checkpoints
    /// are re-made by [`Reorder::rebuilt`]).
    pub fn parts(&self) -> Option<(f64, u64, &Estimator, &VecDeque<HeldSample>)> {
        let (pos, est) = self.checkpoints.front()?;
        debug_assert_eq!(*pos, self.base);
        Some((self.floor, self.base, est, &self.samples))
    }

    /// The window re-made from a snapshot's [`Reorder::parts`]: each held
    /// sample re-applied from the first checkpoint `est` to re-make the
    /// later ones; `None` if a held sample no longer applies.
    pub fn rebuilt(
        window: f64,
        floor: f64,
        base: u64,
        mut est: Estimator,
        samples: Vec<HeldSample>,
    ) -> Option<Self> {
        let mut r = Self {
            window,
            floor,
            samples: VecDeque::with_capacity(samples.len()),
            checkpoints: VecDeque::new(),
            base,
        };
        let mut placed = Vec::new();
        for h in samples {
            r.before(&est);
            let m = h
                .sample
                .measurement_of(est.sensors(), est.outputs(), &mut placed)
                .ok()?;
            est.step(&m).ok()?;
            r.samples.push_back(h);
        }
        Some(r)
    }

    /// Bytes it may hold at most, for a model whose estimator takes
    /// `estimator_bytes` and whose samples take about `sample_bytes`.
    pub fn bytes(estimator_bytes: u64, sample_bytes: u64) -> u64 {
        let held = MAX_HELD as u64 + EVERY;
        held * (sample_bytes + 48) + (held / EVERY + 2) * estimator_bytes
    }
}
