//! Memory limits in bytes, not only in counts: what one estimate of a
//! model can take as JSON, and from it the largest answer a batch may have
//! (`--max-answer-bytes`), the history a session may keep
//! (`--max-history-bytes`), and a session's footprint against the server's
//! budget for all sessions (`--max-sessions-memory-mb`, a 503 when it is
//! reached). A 179 KB request of 10,000 bare time stamps on a 32-state
//! model once produced a 630 MB answer, and 40 such sessions' histories
//! held 687 MB.

use std::sync::atomic::{AtomicU64, Ordering};

use crate::core::Model;
use crate::wire::fields::Members;
use crate::wire::output::Output;

/// Default of `--max-answer-bytes`.
pub const DEFAULT_MAX_ANSWER_BYTES: usize = 32 << 20;
/// Default of `--max-history-bytes`.
pub const DEFAULT_MAX_HISTORY_BYTES: usize = 4 << 20;
/// Default of `--max-sessions-memory-mb`.
pub const DEFAULT_MAX_SESSIONS_MEMORY_MB: u64 = 2048;

/// Longest a number is written (`-1.2345678901234567e-308`) and its comma.
const NUMBER_BYTES: usize = 25;
/// The keys, brackets and flags of an Estimate, a simulation's truth key,
/// where its members lie ([`Members`], kept beside the text), and the
/// estimator's output it is written from ([`Output`], kept with it).
const ESTIMATE_FIXED_BYTES: usize =
    512 + std::mem::size_of::<Members>() + std::mem::size_of::<Output>();
/// What a session holds besides its estimator and history (its maps,
/// locks, channel, counters): measured about 100 KiB per HTS session with
/// identification in all (`tests/service/abuse/memory.rs`).
const SESSION_FIXED_BYTES: u64 = 32 << 10;

/// The sizes that follow from a session's model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Footprint {
    /// The most bytes one Estimate of the model takes, as JSON and as the
    /// output it is written from.
    pub estimate_bytes: usize,
    /// The estimator's own state, bytes (about).
    pub estimator_bytes: u64,
}

impl Footprint {
    /// The footprint of `model`'s session.
    pub fn of(model: &Model) -> Self {
        let n = model.states();
        // Identification's filters, the numbers its bounds are written
        // with (the HTS's four, or a parametric model's coefficients and
        // their half-widths) and the coefficients among them.
        let (hypotheses, terms, coefficients) = match model {
            Model::Hts(h) => (
                h.identification.as_ref().map_or(0, |i| i.masses.len()),
                4,
                0,
            ),
            Model::Linear(_) => (0, 0, 0),
            Model::Parametric(p) => {
                let c = p.a_terms.len() + p.b2_terms.len();
                (
                    p.identification.as_ref().map_or(0, |_| p.grid.len()),
                    2 * c,
                    c,
                )
            }
        };
        // centre, p, shape, bounds, semi-axes, axes, rho, volume, t, truth;
        // identification: probabilities, summary, terms, the mixture.
        let numbers = n + 3 * n * n + 2 * n + n + 3 + n;
        let identified = if hypotheses > 0 {
            hypotheses + 4 + terms + n + n * n
        } else {
            0
        };
        let copied = Output::count(n, hypotheses, coefficients, true);
        // The SVE and its scratch space (about 16 n x n matrices), and per
        // filter its state, its cached discretisations (8 intervals of 3 n x n).
        let matrices = 16 + hypotheses * (2 + 24);
        Self {
            estimate_bytes: (numbers + identified) * NUMBER_BYTES
                + copied * std::mem::size_of::<f64>()
                + ESTIMATE_FIXED_BYTES,
            estimator_bytes: (matrices * n * n * 8) as u64,
        }
    }

    /// The most estimates a history of `max_bytes` holds (at most `count`).
    pub fn history(&self, count: usize, max_bytes: usize) -> usize {
        count.min(max_bytes / self.estimate_bytes)
    }

    /// The most samples a batch whose answer may take `max_bytes` can have.
    pub fn batch(&self, max_bytes: usize) -> usize {
        (max_bytes / self.estimate_bytes).max(1)
    }

    /// What a session with a history of `history` estimates holds, bytes.
    pub fn session_bytes(&self, history: usize) -> u64 {
        SESSION_FIXED_BYTES + self.estimator_bytes + (history * self.estimate_bytes) as u64
    }
}

/// The server's memory budget for sessions: what each holds, reserved at
/// creation and given back at deletion.
#[derive(Debug)]
pub struct MemoryBudget {
    max: u64,
    used: AtomicU64,
}

impl MemoryBudget {
    /// A budget of `max_mb` MiB.
    pub fn new(max_mb: u64) -> Self {
        Self {
            max: max_mb.saturating_mul(1 << 20),
            used: AtomicU64::new(0),
        }
    }

    /// Reserves `bytes`, unless the budget would be passed.
    pub fn reserve(&self, bytes: u64) -> bool {
        self.used
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |used| {
                (used.saturating_add(bytes) <= self.max).then_some(used + bytes)
            })
            .is_ok()
    }

    /// Reserves `bytes` whatever the budget (sessions read back from the store).
    pub fn force(&self, bytes: u64) {
        self.used.fetch_add(bytes, Ordering::AcqRel);
    }

    /// Gives `bytes` back.
    pub fn release(&self, bytes: u64) {
        let _ = self
            .used
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |used| {
                Some(used.saturating_sub(bytes))
            });
    }

    /// Bytes reserved now.
    pub fn used(&self) -> u64 {
        self.used.load(Ordering::Acquire)
    }

    /// The budget, MiB.
    pub fn max_mb(&self) -> u64 {
        self.max >> 20
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::model::HtsModel;
    use crate::core::{Estimator, Measurement};
    use crate::wire::write_estimate;

    /// The bound holds for the HTS with identification (the estimate measured
    /// 1.35 KB) and is not wildly above it.
    #[test]
    fn an_estimate_fits_in_its_bound() {
        let model = Model::Hts(HtsModel::paper_with_identification());
        let f = Footprint::of(&model);
        let mut est = Estimator::new(&model);
        est.step(&Measurement {
            t: 0.01,
            y: &[Some(-1.2345678901234567e-300), Some(0.1)],
            u: Some(&[-12.5]),
        })
        .unwrap();
        let mut out = String::new();
        write_estimate(&est, Some(&[1.0, -2.0]), &mut out);
        assert!(
            out.len() <= f.estimate_bytes,
            "{} > {}",
            out.len(),
            f.estimate_bytes
        );
        assert!(f.estimate_bytes < 4 * out.len());
    }

    #[test]
    fn the_budget_refuses_what_would_pass_it_and_takes_back_what_is_released() {
        let b = MemoryBudget::new(1);
        assert!(b.reserve(1 << 19));
        assert!(!b.reserve(1 << 20));
        b.release(1 << 19);
        assert!(b.reserve(1 << 20));
        assert_eq!(b.used(), 1 << 20);
    }
}
