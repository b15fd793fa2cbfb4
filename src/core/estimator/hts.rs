//! The HTS estimator: the SVE on 2 x 2 stack matrices, with the optional
//! MMAE over rider masses narrowing alpha, beta, k_alpha and k_beta
//! (docs/estimator.md sections 4 and 5).

use nalgebra::{DMatrix, Matrix2, U1, U2, Vector1, Vector2};

use super::{
    IdentificationState, IdentifiedBounds, Measurement, StepError, check_finite, check_len,
    check_time, check_y, effective_weight,
};
use crate::core::cost::Work;
use crate::core::hts::ParameterTable;
use crate::core::identification::{IntervalRule, NormBounds, norm_bounds};
use crate::core::inspection::Inspection;
use crate::core::mmae::{Hypothesis, Mmae, MmaeConfig, Observation};
use crate::core::model::HtsModel;
use crate::core::sve::{IntervalInput, JumpTerms, Sve, SveParams, SveWork};

/// The MMAE bank and the interval rule of an HTS session.
#[derive(Clone, Debug)]
pub struct HtsIdentification {
    pub(super) mmae: Mmae<U2, U1, U2>,
    pub(super) masses: Vec<f64>,
    rule: IntervalRule,
    pub(super) state: IdentificationState<NormBounds>,
}

/// Estimator for the HTS: SVE on 2 x 2 stack matrices, optional MMAE.
#[derive(Clone, Debug)]
pub struct HtsEstimator {
    pub(super) model: HtsModel,
    table: ParameterTable,
    pub(super) sve: Sve<U2>,
    pub(super) params: SveParams<U2>,
    pub(super) bounds: NormBounds,
    /// R_eff for each of the four observation masks.
    weights: [Matrix2<f64>; 4],
    pub(super) ident: Option<HtsIdentification>,
    /// The SVE a sample is applied to before it is accepted, and the
    /// integrator's scratch space.
    scratch: Sve<U2>,
    work: SveWork<U2>,
    pub(super) t: f64,
    pub(super) u: f64,
    /// The last sample's diagnostics, where they are on.
    pub(super) diag: Option<Box<super::Diagnostics>>,
    /// Whether the gate refused the last sample's measurement.
    pub(super) gated: bool,
}

impl HtsEstimator {
    /// Builds the estimator; bounds come from the initial (uniform) posterior
    /// with identification, or from the whole admissible range without.
    pub fn new(model: &HtsModel) -> Self {
        let table = ParameterTable::new(model.plant, model.mass_range.0, model.mass_range.1);
        let r = DMatrix::from_column_slice(2, 2, model.r.as_slice());
        let weights = [0u64, 1, 2, 3].map(|mask| {
            let w = effective_weight(&r, mask);
            Matrix2::new(w[(0, 0)], w[(0, 1)], w[(1, 0)], w[(1, 1)])
        });
        let ident = model.identification.as_ref().map(|cfg| {
            let plant = model.plant;
            let hyps = cfg
                .masses
                .iter()
                .map(|&m| Hypothesis {
                    a: Matrix2::new(0.0, 1.0, plant.alpha(m), 0.0),
                    b2: Vector2::new(0.0, plant.beta(m)),
                })
                .collect();
            let config = MmaeConfig {
                c: Matrix2::identity(),
                bwb: Matrix2::new(0.0, 0.0, 0.0, cfg.process_noise),
                v: cfg.measurement_noise,
                probability_floor: cfg.probability_floor,
            };
            let mmae = Mmae::new(hyps, config, model.x0, model.p0);
            let mmae = match &cfg.prior {
                Some(p) => mmae.with_prior(p),
                None => mmae,
            };
            let rule = IntervalRule {
                confidence: cfg.confidence,
                min_half_width: cfg.min_half_width,
                range: model.mass_range,
            };
            let interval = rule.interval(&cfg.masses, mmae.probabilities());
            let bounds = norm_bounds(&table, interval.interval);
            HtsIdentification {
                mmae,
                masses: cfg.masses.clone(),
                rule,
                state: IdentificationState { interval, bounds },
            }
        });
        let bounds = match &ident {
            Some(id) => id.state.bounds,
            None => norm_bounds(&table, model.mass_range),
        };
        let params = Self::sve_params(model, &bounds);
        let sve = Sve::new(model.p0, model.x0, model.d);
        Self {
            scratch: sve.clone(),
            work: SveWork::for_sve(&sve),
            sve,
            model: model.clone(),
            table,
            params,
            bounds,
            weights,
            ident,
            t: model.t0,
            u: 0.0,
            diag: None,
            gated: false,
        }
    }

    /// A = [[0, 1], [alpha, 0]], B1 Q^-1 B1' = diag(0, 1/q), K'K = diag(k_alpha^2, 0),
    /// with the model's forgetting rate.
    pub(super) fn sve_params(model: &HtsModel, b: &NormBounds) -> SveParams<U2> {
        SveParams::new(
            Matrix2::new(0.0, 1.0, b.alpha, 0.0),
            Matrix2::new(0.0, 0.0, 0.0, 1.0 / model.q),
            Matrix2::new(b.k_alpha * b.k_alpha, 0.0, 0.0, 0.0),
        )
        .with_forgetting(model.forgetting)
    }

    /// The norm bounds in force for the next interval.
    pub fn bounds(&self) -> &NormBounds {
        &self.bounds
    }

    /// The SVE.
    pub fn sve(&self) -> &Sve<U2> {
        &self.sve
    }

    /// The MMAE bank, where identification is on.
    pub fn mmae(&self) -> Option<&Mmae<U2, U1, U2>> {
        self.ident.as_ref().map(|i| &i.mmae)
    }

    /// The identification outputs, where identification is on.
    pub(super) fn identification(&self) -> Option<super::IdentificationView<'_>> {
        self.ident.as_ref().map(|id| super::IdentificationView {
            probabilities: id.mmae.probabilities(),
            grid: &id.masses,
            interval: &id.state.interval,
            bounds: IdentifiedBounds::Hts(&id.state.bounds),
            mmae_centre: id.mmae.mean().as_slice(),
            mmae_p: id.mmae.covariance().as_slice(),
        })
    }

    /// Identification after a sample (section 4): the interval of the
    /// posterior, and the bounds it sets for the next interval.
    pub(super) fn identify(&mut self) {
        if let Some(id) = &mut self.ident {
            let interval = id.rule.interval(&id.masses, id.mmae.probabilities());
            let bounds = norm_bounds(&self.table, interval.interval);
            id.state = IdentificationState { interval, bounds };
            self.bounds = bounds;
            self.params = Self::sve_params(&self.model, &bounds);
        }
    }

    pub(super) fn step(&mut self, s: &Measurement, max_steps: u32) -> Result<Work, StepError> {
        let dt = check_time(s.t, self.t)?;
        let mask = check_y(s.y, 2)?;
        let u_new = match s.u {
            Some(u) => {
                check_len("u", 1, u.len())?;
                check_finite("u", u)?;
                u[0]
            }
            None => self.u,
        };
        // SVE propagate with the held control, on a copy so that an error changes nothing.
        let sve = &mut self.scratch;
        sve.copy_from(&self.sve);
        let b = &self.bounds;
        let input = IntervalInput {
            b: Vector2::new(0.0, b.beta * self.u),
            kg: Vector2::new(b.k_alpha * b.k_beta * self.u, 0.0),
            gg: (b.k_beta * self.u).powi(2),
        };
        let integrator = self.model.integrator.limited_to(max_steps);
        let steps = sve.propagate(&self.params, &input, dt, &integrator, &mut self.work)?;
        let mut y0 = Vector2::new(
            s.y.first().copied().flatten().unwrap_or(0.0),
            s.y.get(1).copied().flatten().unwrap_or(0.0),
        );
        let jump_terms = |w: &Matrix2<f64>, y0: &Vector2<f64>| {
            let wy = w * y0;
            JumpTerms {
                h_mat: *w,
                h_vec: wy,
                c: y0.dot(&wy),
            }
        };
        let terms = jump_terms(&self.weights[mask as usize], &y0);
        let mut mask = mask;
        self.gated = false;
        if self.diag.is_some() || self.model.gate.is_some() {
            // C = I and no Kd: the jump is all measurement.
            let mut look = Inspection {
                measurement: terms.clone(),
                without: jump_terms(&self.weights[0], &Vector2::zeros()),
                measured: mask != 0,
                gate: self.model.gate,
                xhat_minus: Vector2::zeros(),
                energy: None,
                budget: 0.0,
                gated: false,
            };
            sve.inspect_and_jump(&terms, &mut look, &mut self.work);
            if let Some(d) = &mut self.diag {
                d.record(s.y, |i| look.xhat_minus[i], look.energy, look.budget);
            }
            self.gated = look.gated;
            if look.gated {
                // The rest of the sample sees no y either.
                mask = 0;
                y0 = Vector2::zeros();
            }
        } else {
            sve.jump(&terms, &mut self.work);
        }
        std::mem::swap(&mut self.sve, &mut self.scratch);
        let mut work = Work::of_steps(steps);
        if let Some(id) = &mut self.ident {
            let obs = Observation { values: y0, mask };
            work.discretisations =
                id.mmae
                    .step(dt, &Vector1::new(self.u), (mask != 0).then_some(&obs));
            work.filters = id.masses.len() as u32;
            if let Some(d) = &mut self.diag {
                d.record_likelihoods(id.mmae.log_likelihoods());
            }
            self.identify();
        }
        self.t = s.t;
        self.u = u_new;
        Ok(work)
    }
}
