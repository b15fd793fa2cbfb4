//! The estimator of a general linear uncertain system (docs/estimator.md
//! sections 1 and 2), on dynamic-size matrices. Its flow between samples is
//! a value of its own ([`LinearFlow`]) so that a parametric model can set a
//! new one after every sample.

use nalgebra::{DMatrix, DVector, Dyn};

use super::effective_weight;
use super::{Measurement, StepError, check_finite, check_len, check_time, check_y};
use crate::core::inspection::Inspection;
use crate::core::model::LinearSystem;
use crate::core::parametric::IntervalSystem;
use crate::core::sve::{IntervalInput, JumpTerms, Sve, SveParams, SveWork};
use crate::core::sve_fixed::propagate_and_jump;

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

    /// Sets this flow (one of the same model) to that of another interval,
    /// without allocating.
    pub fn set_interval(&mut self, sys: &IntervalSystem) {
        self.params.set(&sys.a, &sys.s, &sys.t);
        self.b2.copy_from(&sys.b2);
        self.gg.copy_from(&sys.gg);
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

/// Observation masks whose jump terms are kept (a sensor set rarely has more).
const WEIGHT_CACHE: usize = 16;

/// What a measurement with one observation mask adds at a jump, apart from
/// y and u: the Schur-complement weight W, C'W and H = C'W C - Kd'Kd.
#[derive(Clone, Debug)]
struct MaskTerms {
    mask: u64,
    w: DMatrix<f64>,
    ctw: DMatrix<f64>,
    /// C'W C, the measurement's part of H.
    cwc: DMatrix<f64>,
    h_mat: DMatrix<f64>,
}

impl MaskTerms {
    fn of(m: &LinearSystem, mask: u64) -> Self {
        let w = effective_weight(&m.r, mask);
        let ctw = m.c.transpose() * &w;
        let cwc = &ctw * &m.c;
        let mut h_mat = cwc.clone();
        if let Some(kd) = &m.kd {
            h_mat -= kd.transpose() * kd;
        }
        Self {
            mask,
            w,
            ctw,
            cwc,
            h_mat,
        }
    }

    /// The jump's terms for `y0` (zeros at missing outputs) and Gd u:
    /// H = C'W C - Kd'Kd, h = C'W y + Kd'Gd u, c = y'W y - |Gd u|^2. With
    /// `look`, also the measurement's part alone.
    fn fill(
        &self,
        m: &LinearSystem,
        y0: &DVector<f64>,
        wy: &mut DVector<f64>,
        gdu: &DVector<f64>,
        terms: &mut JumpTerms<Dyn>,
        look: Option<&mut JumpTerms<Dyn>>,
    ) {
        terms.h_mat.copy_from(&self.h_mat);
        terms.h_vec.gemv(1.0, &self.ctw, y0, 0.0);
        wy.gemv(1.0, &self.w, y0, 0.0);
        terms.c = y0.dot(wy);
        if let Some(look) = look {
            look.h_mat.copy_from(&self.cwc);
            look.h_vec.copy_from(&terms.h_vec);
            look.c = terms.c;
        }
        if let Some(kd) = &m.kd {
            terms.h_vec.gemv_tr(1.0, kd, gdu, 1.0);
            terms.c -= gdu.dot(gdu);
        }
    }
}

/// The per-sample scratch space of a linear estimator: nothing on its
/// per-sample path allocates once the masks it sees are cached.
#[derive(Clone, Debug)]
struct LinearWork {
    scratch: Sve<Dyn>,
    sve: SveWork<Dyn>,
    input: IntervalInput<Dyn>,
    terms: JumpTerms<Dyn>,
    /// y with zeros at missing outputs (p).
    y0: DVector<f64>,
    /// W y0 (p).
    wy: DVector<f64>,
    /// G'G u (m).
    ggu: DVector<f64>,
    /// Gd u (qd).
    gdu: DVector<f64>,
    /// The control from this sample on (m).
    u_next: DVector<f64>,
    /// The jump looked at first (diagnostics, the gate).
    look: Inspection<Dyn>,
    /// The terms of a sample without y, and zeros for its y (p).
    without: MaskTerms,
    zeros: DVector<f64>,
}

impl LinearWork {
    fn new(m: &LinearSystem, sve: &Sve<Dyn>) -> Self {
        let (n, mu, p) = (m.states(), m.controls(), m.outputs());
        let qd = m.kd.as_ref().map_or(0, |kd| kd.nrows());
        Self {
            scratch: sve.clone(),
            sve: SveWork::for_sve(sve),
            input: IntervalInput {
                b: DVector::zeros(n),
                kg: DVector::zeros(n),
                gg: 0.0,
            },
            terms: JumpTerms {
                h_mat: DMatrix::zeros(n, n),
                h_vec: DVector::zeros(n),
                c: 0.0,
            },
            y0: DVector::zeros(p),
            wy: DVector::zeros(p),
            ggu: DVector::zeros(mu),
            gdu: DVector::zeros(qd),
            u_next: DVector::zeros(mu),
            look: Inspection {
                measurement: JumpTerms {
                    h_mat: DMatrix::zeros(n, n),
                    h_vec: DVector::zeros(n),
                    c: 0.0,
                },
                without: JumpTerms {
                    h_mat: DMatrix::zeros(n, n),
                    h_vec: DVector::zeros(n),
                    c: 0.0,
                },
                measured: false,
                gate: m.gate,
                xhat_minus: DVector::zeros(n),
                energy: None,
                budget: 0.0,
                gated: false,
            },
            without: MaskTerms::of(m, 0),
            zeros: DVector::zeros(p),
        }
    }
}

/// Estimator for a general linear uncertain system (dynamic sizes).
#[derive(Clone, Debug)]
pub struct LinearEstimator {
    pub(super) model: LinearSystem,
    pub(super) sve: Sve<Dyn>,
    pub(super) flow: LinearFlow,
    /// Jump terms per mask, for the masks seen so far (bounded).
    masks: Vec<MaskTerms>,
    work: LinearWork,
    pub(super) t: f64,
    pub(super) u: DVector<f64>,
    /// The last sample's diagnostics, where they are on.
    pub(super) diag: Option<Box<super::Diagnostics>>,
    /// Whether the gate refused the last sample's measurement.
    pub(super) gated: bool,
}

impl LinearEstimator {
    /// Builds the estimator at t0 with u = 0.
    pub fn new(m: &LinearSystem) -> Self {
        Self::with_flow(m, LinearFlow::of(m))
    }

    /// The estimator at t0 with u = 0 and the given flow.
    pub fn with_flow(m: &LinearSystem, flow: LinearFlow) -> Self {
        let sve = Sve::new(m.p0.clone(), m.x0.clone(), m.d);
        Self {
            work: LinearWork::new(m, &sve),
            sve,
            flow,
            masks: Vec::new(),
            t: m.t0,
            u: DVector::zeros(m.controls()),
            model: m.clone(),
            diag: None,
            gated: false,
        }
    }

    /// The SVE.
    pub fn sve(&self) -> &Sve<Dyn> {
        &self.sve
    }

    /// The jump terms of `mask`, cached (the first [`WEIGHT_CACHE`] masks).
    fn mask_terms(&mut self, mask: u64) -> usize {
        if let Some(i) = self.masks.iter().position(|t| t.mask == mask) {
            return i;
        }
        let terms = MaskTerms::of(&self.model, mask);
        if self.masks.len() >= WEIGHT_CACHE {
            self.masks.pop();
        }
        self.masks.push(terms);
        self.masks.len() - 1
    }

    pub(super) fn step(&mut self, s: &Measurement, max_steps: u32) -> Result<u32, StepError> {
        let m = &self.model;
        let dt = check_time(s.t, self.t)?;
        let mask = check_y(s.y, m.outputs())?;
        if let Some(u) = s.u {
            check_len("u", m.controls(), u.len())?;
            check_finite("u", u)?;
        }
        let k = self.mask_terms(mask);
        let (m, f, w) = (&self.model, &self.flow, &mut self.work);
        match s.u {
            Some(u) => w.u_next.copy_from_slice(u),
            None => w.u_next.copy_from(&self.u),
        }
        // The flow's input with the held control.
        w.input.b.gemv(1.0, &f.b2, &self.u, 0.0);
        w.input.kg.gemv(1.0, &f.kg, &self.u, 0.0);
        w.ggu.gemv(1.0, &f.gg, &self.u, 0.0);
        w.input.gg = self.u.dot(&w.ggu);
        for i in 0..w.y0.len() {
            w.y0[i] = s.y.get(i).copied().flatten().unwrap_or(0.0);
        }
        if let (Some(_), Some(gd)) = (&m.kd, &m.gd) {
            w.gdu.gemv(1.0, gd, &w.u_next, 0.0);
        }
        let inspecting = self.diag.is_some() || m.gate.is_some();
        let look = inspecting.then_some(&mut w.look.measurement);
        self.masks[k].fill(m, &w.y0, &mut w.wy, &w.gdu, &mut w.terms, look);
        if inspecting {
            let without = &mut w.look.without;
            w.without
                .fill(m, &w.zeros, &mut w.wy, &w.gdu, without, None);
            w.look.measured = mask != 0;
        }
        // Both on the scratch SVE, so that an error changes nothing.
        w.scratch.copy_from(&self.sve);
        let steps = propagate_and_jump(
            &mut w.scratch,
            &f.params,
            &w.input,
            dt,
            &m.integrator.limited_to(max_steps),
            &w.terms,
            inspecting.then_some(&mut w.look),
            &mut w.sve,
        )?;
        self.gated = inspecting && w.look.gated;
        if let Some(d) = &mut self.diag {
            let look = &w.look;
            // C xhat(t_j-), into wy (free again).
            w.wy.gemv(1.0, &m.c, &look.xhat_minus, 0.0);
            d.record(s.y, |i| w.wy[i], look.energy, look.budget);
        }
        std::mem::swap(&mut self.sve, &mut w.scratch);
        std::mem::swap(&mut self.u, &mut w.u_next);
        self.t = s.t;
        Ok(steps)
    }
}
