//! The Estimate wire format: one object per processed sample (docs/estimator.md
//! section 6). Numbers the estimator cannot give are null, never NaN.

use serde::{Deserialize, Serialize};

use crate::core::Estimator;
use crate::core::ellipsoid;
use crate::core::estimator::{Diagnostics, IdentificationView, IdentifiedBounds};

/// A matrix as a list of rows.
pub type Rows = Vec<Vec<f64>>;

/// The estimate after one sample.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct Estimate {
    /// The estimate's sequence number, where its sender numbers them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seq: Option<u64>,
    /// The `seq` of an earlier estimate this one revises, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub revises: Option<u64>,
    /// Sample time.
    pub t: f64,
    /// xhat, the centre of the set (13).
    pub centre: Option<Vec<f64>>,
    /// P.
    pub p: Option<Rows>,
    /// rho.
    pub rho: Option<f64>,
    /// E = (d + rho) P: X = {x : (x - xhat)' E^-1 (x - xhat) <= 1}.
    pub shape: Option<Rows>,
    /// xhat_i -+ sqrt(max(d + rho, 0) P_ii) per state.
    pub bounds: Option<Vec<[f64; 2]>>,
    /// Semi-axes of the ellipsoid, largest first.
    #[serde(default)]
    pub semi_axes: Option<Vec<f64>>,
    /// Unit directions of the semi-axes, one per row.
    #[serde(default)]
    pub axes: Option<Rows>,
    /// Volume of the set (area for n = 2).
    #[serde(default)]
    pub volume: Option<f64>,
    /// d + rho >= 0: the data do not invalidate the model.
    pub realizable: bool,
    /// P finite and positive definite: the set is bounded.
    pub verifiable: bool,
    /// MMAE identification outputs, where identification is on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub identification: Option<IdentificationOut>,
    /// The gate refused this sample's measurement (models with a gate).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gated: Option<bool>,
    /// What the sample told the estimator (sessions with diagnostics).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diagnostics: Option<DiagnosticsOut>,
    /// True state (simulator sessions only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truth: Option<Vec<f64>>,
}

/// What one sample told the estimator (docs/estimator.md, diagnostics).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DiagnosticsOut {
    /// y - C xhat(t_j-), one per output of the model; null where missing.
    pub innovation: Vec<Option<f64>>,
    /// e'(W^-1 + C P(t_j-) C')^-1 e: the drop of rho the measurement causes
    /// alone; null without a measurement or an escaped set.
    pub energy: Option<f64>,
    /// d + rho(t_j-), the budget left before the sample.
    pub budget: Option<f64>,
    /// energy / budget, in [0, inf); null without either.
    pub budget_share: Option<f64>,
    /// Each MMAE filter's log-likelihood of the measurement; null without
    /// identification or without a measurement.
    pub log_likelihoods: Option<Vec<f64>>,
}

impl DiagnosticsOut {
    /// The estimator's diagnostics.
    pub fn of(d: &Diagnostics) -> Self {
        Self {
            innovation: d.innovation.clone(),
            energy: d.energy,
            budget: Some(d.budget),
            budget_share: d.budget_share(),
            log_likelihoods: d.log_likelihoods().map(<[f64]>::to_vec),
        }
    }
}

/// Identification outputs of one sample: the HTS's (rider masses, alpha,
/// beta and their norm bounds) or a parametric model's (theta, each term's
/// coefficient and half-width). The two have no field name in common but
/// the MMAE's, so a reader tells them apart by their fields.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(untagged)]
pub enum IdentificationOut {
    /// The HTS (docs/estimator.md section 6).
    Hts(HtsIdentificationOut),
    /// A parametric model (docs/estimator.md section 8).
    Parametric(ParametricIdentificationOut),
}

/// The HTS's identification outputs.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HtsIdentificationOut {
    /// Posterior probability of each mass of the grid.
    pub probabilities: Vec<f64>,
    /// mu.
    pub mass_mean: f64,
    /// sigma.
    pub mass_std: f64,
    /// Identified interval of masses.
    pub mass_interval: [f64; 2],
    /// Nominal alpha set for the next interval.
    pub alpha: f64,
    /// Nominal beta.
    pub beta: f64,
    /// k_alpha.
    pub k_alpha: f64,
    /// k_beta.
    pub k_beta: f64,
    /// MMAE mixture mean.
    pub mmae_centre: Vec<f64>,
    /// MMAE mixture covariance.
    pub mmae_p: Rows,
}

/// A parametric model's identification outputs.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ParametricIdentificationOut {
    /// Posterior probability of each grid point.
    pub probabilities: Vec<f64>,
    /// mu.
    pub parameter_mean: f64,
    /// sigma.
    pub parameter_std: f64,
    /// Identified interval of theta.
    pub parameter_interval: [f64; 2],
    /// c_k, a-terms first, then b2-terms.
    pub coefficients: Vec<f64>,
    /// h_k, same order.
    pub half_widths: Vec<f64>,
    /// MMAE mixture mean.
    pub mmae_centre: Vec<f64>,
    /// MMAE mixture covariance.
    pub mmae_p: Rows,
}

impl IdentificationOut {
    /// The posterior over the grid.
    pub fn probabilities(&self) -> &[f64] {
        match self {
            IdentificationOut::Hts(h) => &h.probabilities,
            IdentificationOut::Parametric(p) => &p.probabilities,
        }
    }

    /// (mu, sigma) of the parameter.
    pub fn mean_std(&self) -> (f64, f64) {
        match self {
            IdentificationOut::Hts(h) => (h.mass_mean, h.mass_std),
            IdentificationOut::Parametric(p) => (p.parameter_mean, p.parameter_std),
        }
    }

    /// The identified interval of the parameter.
    pub fn interval(&self) -> [f64; 2] {
        match self {
            IdentificationOut::Hts(h) => h.mass_interval,
            IdentificationOut::Parametric(p) => p.parameter_interval,
        }
    }

    /// The MMAE's mixture mean.
    pub fn mmae_centre(&self) -> &[f64] {
        match self {
            IdentificationOut::Hts(h) => &h.mmae_centre,
            IdentificationOut::Parametric(p) => &p.mmae_centre,
        }
    }

    /// The HTS's outputs, if these are.
    pub fn hts(&self) -> Option<&HtsIdentificationOut> {
        match self {
            IdentificationOut::Hts(h) => Some(h),
            IdentificationOut::Parametric(_) => None,
        }
    }

    /// The parametric model's outputs, if these are.
    pub fn parametric(&self) -> Option<&ParametricIdentificationOut> {
        match self {
            IdentificationOut::Hts(_) => None,
            IdentificationOut::Parametric(p) => Some(p),
        }
    }

    /// Whether every number is finite (absurd measurements can overflow the
    /// MMAE mixture; such an output is left out rather than sent with nulls).
    fn is_finite(&self) -> bool {
        let (mean, std) = self.mean_std();
        let common = finite(self.probabilities())
            && finite(&[mean, std])
            && finite(&self.interval())
            && finite(self.mmae_centre());
        common
            && match self {
                IdentificationOut::Hts(h) => {
                    finite(&[h.alpha, h.beta, h.k_alpha, h.k_beta])
                        && h.mmae_p.iter().all(|r| finite(r))
                }
                IdentificationOut::Parametric(p) => {
                    finite(&p.coefficients)
                        && finite(&p.half_widths)
                        && p.mmae_p.iter().all(|r| finite(r))
                }
            }
    }

    /// The outputs of an estimator's identification view.
    fn of(id: &IdentificationView, n: usize) -> Self {
        let iv = id.interval;
        let interval = [iv.interval.0, iv.interval.1];
        let (probabilities, mmae_centre) = (id.probabilities.to_vec(), id.mmae_centre.to_vec());
        let mmae_p = rows(n, id.mmae_p);
        match id.bounds {
            IdentifiedBounds::Hts(b) => IdentificationOut::Hts(HtsIdentificationOut {
                probabilities,
                mass_mean: iv.mean,
                mass_std: iv.std,
                mass_interval: interval,
                alpha: b.alpha,
                beta: b.beta,
                k_alpha: b.k_alpha,
                k_beta: b.k_beta,
                mmae_centre,
                mmae_p,
            }),
            IdentifiedBounds::Parametric {
                coefficients,
                half_widths,
            } => IdentificationOut::Parametric(ParametricIdentificationOut {
                probabilities,
                parameter_mean: iv.mean,
                parameter_std: iv.std,
                parameter_interval: interval,
                coefficients: coefficients.to_vec(),
                half_widths: half_widths.to_vec(),
                mmae_centre,
                mmae_p,
            }),
        }
    }
}

fn rows(n: usize, col_major: &[f64]) -> Rows {
    (0..n)
        .map(|i| (0..n).map(|j| col_major[i + j * n]).collect())
        .collect()
}

fn finite_or_none(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// `v` if every number in it is finite, else `None`: serde_json would write a
/// non-finite number as `null` inside an array of numbers.
fn all_finite<T: AsRef<[f64]>>(v: Vec<T>) -> Option<Vec<T>> {
    v.iter().all(|r| finite(r.as_ref())).then_some(v)
}

impl Estimate {
    /// The estimate at `t` of a set that is not bounded (P escaped or
    /// overflowed): every number of the set is null, never NaN.
    pub fn unbounded(t: f64, identification: Option<IdentificationOut>) -> Self {
        Self {
            seq: None,
            revises: None,
            t,
            centre: None,
            p: None,
            rho: None,
            shape: None,
            bounds: None,
            semi_axes: None,
            axes: None,
            volume: None,
            realizable: false,
            verifiable: false,
            identification,
            gated: None,
            diagnostics: None,
            truth: None,
        }
    }

    /// The estimate of the estimator's current state.
    pub fn of(est: &Estimator) -> Self {
        let sve = est.sve_view();
        let n = sve.centre.len();
        let identification = est
            .identification()
            .map(|id| IdentificationOut::of(&id, n))
            .filter(IdentificationOut::is_finite);
        // Verifiable means P finite and positive definite; a centre that
        // overflowed is no bounded set either.
        if !sve.verifiable || !finite(sve.centre) || !finite(sve.p) {
            return Self {
                gated: est.has_gate().then_some(est.gated()),
                diagnostics: est.diagnostics().map(DiagnosticsOut::of),
                ..Self::unbounded(est.t(), identification)
            };
        }
        let scale = sve.d + sve.rho;
        let shape: Vec<f64> = sve.p.iter().map(|v| v * scale).collect();
        let half = scale.max(0.0);
        let bounds = (0..n)
            .map(|i| {
                let w = (half * sve.p[i * n + i]).sqrt();
                [sve.centre[i] - w, sve.centre[i] + w]
            })
            .collect();
        // The derived quantities overflow for huge d + rho: each is then null.
        let (semi, dirs, volume) = if finite(&shape) {
            ellipsoid::axes(n, &shape)
        } else {
            (vec![f64::NAN], vec![], f64::NAN)
        };
        Self {
            seq: None,
            revises: None,
            t: est.t(),
            centre: Some(sve.centre.to_vec()),
            p: Some(rows(n, sve.p)),
            rho: finite_or_none(sve.rho),
            shape: all_finite(rows(n, &shape)),
            bounds: all_finite(bounds),
            semi_axes: finite(&semi).then_some(semi),
            axes: (!dirs.is_empty()).then_some(dirs).and_then(all_finite),
            volume: finite_or_none(volume),
            realizable: sve.realizable(),
            verifiable: true,
            identification,
            gated: est.has_gate().then_some(est.gated()),
            diagnostics: est.diagnostics().map(DiagnosticsOut::of),
            truth: None,
        }
    }
}
