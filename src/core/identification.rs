//! Online identification (docs/estimator.md sections 4 and 8): the MMAE's
//! probability mass over the grid of the unknown parameter (the HTS's rider
//! mass, or a parametric model's theta), approximated by a Gaussian, gives a
//! confidence interval; for the HTS the extremes of alpha and beta over it
//! give the nominal model and the norm bounds k_alpha, k_beta of (21).

use super::hts::ParameterTable;

/// Settings of the interval rule.
#[derive(Clone, Debug, PartialEq)]
pub struct IntervalRule {
    /// c: the interval is mu +- c sigma.
    pub confidence: f64,
    /// h_min: least half-width (the MMAE's resolution).
    pub min_half_width: f64,
    /// Admissible range [M_lo, M_hi] (a parametric model: [theta_1, theta_N]).
    pub range: (f64, f64),
}

/// Nominal parameters and norm bounds of the HTS uncertain model (20)-(21).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NormBounds {
    /// Nominal alpha = (max + min) / 2 over the interval.
    pub alpha: f64,
    /// Nominal beta.
    pub beta: f64,
    /// k_alpha = (max - min) / 2 of alpha.
    pub k_alpha: f64,
    /// k_beta = (max - min) / 2 of beta.
    pub k_beta: f64,
}

/// The Gaussian summary of the posterior over the grid and the interval it gives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParameterInterval {
    /// mu = sum p_i M_i.
    pub mean: f64,
    /// sigma = sqrt(sum p_i (M_i - mu)^2).
    pub std: f64,
    /// [mu - c sigma, mu + c sigma], widened to h_min and clipped to the range.
    pub interval: (f64, f64),
}

impl IntervalRule {
    /// The identified interval for probabilities `p` over the grid `masses`.
    pub fn interval(&self, masses: &[f64], p: &[f64]) -> ParameterInterval {
        let mean: f64 = masses.iter().zip(p).map(|(m, p)| m * p).sum();
        let var: f64 = masses
            .iter()
            .zip(p)
            .map(|(m, p)| p * (m - mean) * (m - mean))
            .sum();
        let std = var.max(0.0).sqrt();
        let half = (self.confidence * std).max(self.min_half_width);
        let (lo, hi) = self.range;
        let a = (mean - half).clamp(lo, hi);
        let b = (mean + half).clamp(lo, hi);
        ParameterInterval {
            mean,
            std,
            interval: (a, b),
        }
    }
}

/// Nominal values and norm bounds over the mass interval [a, b].
pub fn norm_bounds(table: &ParameterTable, (a, b): (f64, f64)) -> NormBounds {
    let e = table.extremes(a, b);
    NormBounds {
        alpha: 0.5 * (e.alpha.1 + e.alpha.0),
        beta: 0.5 * (e.beta.1 + e.beta.0),
        k_alpha: 0.5 * (e.alpha.1 - e.alpha.0),
        k_beta: 0.5 * (e.beta.1 - e.beta.0),
    }
}
