//! A jump looked at before it is applied (docs/estimator.md, diagnostics
//! and outlier gating): the energy its measurement would spend, the budget
//! left, and the gate's verdict; the jump is then applied with or without
//! the measurement. Generic over the state dimension, so that the
//! fixed-size path and the dynamic one decide alike.

use nalgebra::allocator::Allocator;
use nalgebra::{DefaultAllocator, Dim, OVector};

use super::sve::{JumpTerms, Sve, SveWork};

/// What is looked at, and what was found.
#[derive(Clone, Debug)]
pub struct Inspection<N: Dim>
where
    DefaultAllocator: Allocator<N, N> + Allocator<N>,
{
    /// The measurement's part of the jump: C'W C, C'W y, y'W y.
    pub measurement: JumpTerms<N>,
    /// The jump without the measurement (what a sample without y adds).
    pub without: JumpTerms<N>,
    /// Whether the sample has a measurement at all.
    pub measured: bool,
    /// The gate's budget share S, if any.
    pub gate: Option<f64>,
    /// Found: xhat(t_j-).
    pub xhat_minus: OVector<f64, N>,
    /// Found: the measurement's energy, the drop of rho it causes alone.
    pub energy: Option<f64>,
    /// Found: d + rho(t_j-).
    pub budget: f64,
    /// Found: the gate refused the measurement.
    pub gated: bool,
}

/// Whether the gate of budget share `share` refuses a measurement of
/// `energy` when `budget` = d + rho(t_j-) is left: it would spend more than
/// that share (a set already empty, budget <= 0, has nothing to protect).
pub fn gated(share: Option<f64>, energy: Option<f64>, budget: f64) -> bool {
    match (share, energy) {
        (Some(s), Some(e)) => budget > 0.0 && e > s * budget,
        _ => false,
    }
}

impl<N: Dim> Sve<N>
where
    DefaultAllocator: Allocator<N, N> + Allocator<N>,
{
    /// The jump of `terms`, looked at first: records in `look` what the
    /// measurement would spend and, if the gate refuses it, applies
    /// `look.without` instead.
    pub fn inspect_and_jump(
        &mut self,
        terms: &JumpTerms<N>,
        look: &mut Inspection<N>,
        w: &mut SveWork<N>,
    ) {
        look.xhat_minus.copy_from(&self.xhat);
        look.energy = if look.measured {
            self.jump_drop(&look.measurement, w)
        } else {
            None
        };
        look.budget = self.d + self.rho;
        look.gated = gated(look.gate, look.energy, look.budget);
        self.jump(if look.gated { &look.without } else { terms }, w);
    }
}
