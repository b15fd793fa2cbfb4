//! The estimator of a general linear uncertain system (ESTIMATOR.md
//! sections 1 and 2), on dynamic-size matrices. Its flow between samples is
//! a value of its own ([`LinearFlow`]) so that a parametric model can set a
//! new one after every sample.

use nalgebra::{DMatrix, DVector, Dyn};

use super::effective_weight;
use super::{Measurement, StepError, check_finite, check_len, check_time, check_y};
use crate::core::model::LinearSystem;
use crate::core::parametric::IntervalSystem;
use crate::core::sve::{IntervalInput, JumpTerms, Sve, SveParams};

/// The matrices of the flow (8), (10), (12) for one interval: A, B1 Q^-1 B1',
/// K'K and lambda in [`SveParams`], and what the held control contributes.
#[derive(Clone, Debug)]
pub struct LinearFlow {
    pub(super) params: SveParams<Dyn>,
    /// B2.
    b2: DMatrix<f64>,
    /// K'G.
    kg: DMatrix<f64>,
    /// G'G.
    gg: DMatrix<f64>,
}

impl LinearFlow {
    /// The flow of a linear system.
    pub fn of(m: &LinearSystem) -> Self {
        Self {
            params: SveParams::new(m.a.clone(), m.input_weight(), m.k.transpose() * &m.k)
                .with_forgetting(m.forgetting),
            b2: m.b2.clone(),
            kg: m.k.transpose() * &m.g,
            gg: m.g.transpose() * &m.g,
        }
    }

    /// The flow of a parametric model's nominal system over one interval of
    /// its parameter (the channels' rows add nothing to K'G).
    pub fn of_interval(m: &LinearSystem, sys: &IntervalSystem) -> Self {
        Self {
            params: SveParams::new(sys.a.clone(), sys.s.clone(), sys.t.clone())
                .with_forgetting(m.forgetting),
            b2: sys.b2.clone(),
            kg: m.k.transpose() * &m.g,
            gg: sys.gg.clone(),
        }
    }
}

/// Observation masks whose weights are kept (a sensor set rarely has more).
const WEIGHT_CACHE: usize = 16;

/// Estimator for a general linear uncertain system (dynamic sizes).
#[derive(Clone, Debug)]
pub struct LinearEstimator {
    pub(super) model: LinearSystem,
    pub(super) sve: Sve<Dyn>,
    pub(super) flow: LinearFlow,
    /// R_eff per mask, for the masks seen so far (bounded).
    weights: Vec<(u64, DMatrix<f64>)>,
    pub(super) t: f64,
    pub(super) u: DVector<f64>,
}

impl LinearEstimator {
    /// Builds the estimator at t0 with u = 0.
    pub fn new(m: &LinearSystem) -> Self {
        Self::with_flow(m, LinearFlow::of(m))
    }

    /// The estimator at t0 with u = 0 and the given flow.
    pub fn with_flow(m: &LinearSystem, flow: LinearFlow) -> Self {
        Self {
            sve: Sve::new(m.p0.clone(), m.x0.clone(), m.d),
            flow,
            weights: Vec::new(),
            t: m.t0,
            u: DVector::zeros(m.controls()),
            model: m.clone(),
        }
    }

    /// The SVE.
    pub fn sve(&self) -> &Sve<Dyn> {
        &self.sve
    }

    fn weight(&mut self, mask: u64) -> DMatrix<f64> {
        if let Some((_, w)) = self.weights.iter().find(|(k, _)| *k == mask) {
            return w.clone();
        }
        let w = effective_weight(&self.model.r, mask);
        if self.weights.len() < WEIGHT_CACHE {
            self.weights.push((mask, w.clone()));
        }
        w
    }

    pub(super) fn step(&mut self, s: &Measurement) -> Result<u32, StepError> {
        let m = &self.model;
        let dt = check_time(s.t, self.t)?;
        let mask = check_y(s.y, m.outputs())?;
        let u_new = match s.u {
            Some(u) => {
                check_len("u", m.controls(), u.len())?;
                check_finite("u", u)?;
                DVector::from_column_slice(u)
            }
            None => self.u.clone(),
        };
        let mut sve = self.sve.clone();
        let f = &self.flow;
        let input = IntervalInput {
            b: &f.b2 * &self.u,
            kg: &f.kg * &self.u,
            gg: self.u.dot(&(&f.gg * &self.u)),
        };
        let steps = sve.propagate(&f.params, &input, dt, &m.integrator)?;
        let p = m.outputs();
        let y0 = DVector::from_fn(p, |i, _| s.y.get(i).copied().flatten().unwrap_or(0.0));
        let w = self.weight(mask);
        let m = &self.model;
        let ct_w = m.c.transpose() * &w;
        let wy = &w * &y0;
        let mut h_mat = &ct_w * &m.c;
        let mut h_vec = m.c.transpose() * &wy;
        let mut c = y0.dot(&wy);
        if let (Some(kd), Some(gd)) = (&m.kd, &m.gd) {
            let gdu = gd * &u_new;
            h_mat -= kd.transpose() * kd;
            h_vec += kd.transpose() * &gdu;
            c -= gdu.dot(&gdu);
        }
        sve.jump(&JumpTerms { h_mat, h_vec, c });
        self.sve = sve;
        self.t = s.t;
        self.u = u_new;
        Ok(steps)
    }
}
