//! One sample through the whole pipeline, in the order of ESTIMATOR.md
//! section 4: SVE propagate and jump; MMAE predict, update, posterior;
//! identification sets the SVE parameters used from t_j on.

use nalgebra::{DMatrix, DVector, Dyn, Matrix2, U2, Vector1, Vector2};

use super::hts::ParameterTable;
use super::identification::{IntervalRule, MassInterval, NormBounds, norm_bounds};
use super::mmae::{Hypothesis, Mmae, MmaeConfig, MmaeState, Observation};
use super::model::{HtsModel, LinearSystem, Model};
use super::sve::{IntervalInput, JumpTerms, Sve, SveError, SveParams};

/// Largest number of measured outputs (masks are 64-bit).
pub const MAX_OUTPUTS: usize = 64;

/// One sample as the core sees it: y may be empty (no measurement) or have
/// `None` entries (outputs missing); u absent keeps the held control.
#[derive(Clone, Copy, Debug)]
pub struct Measurement<'a> {
    /// Sample time t_j.
    pub t: f64,
    /// y_j, empty when the sample carries no measurement.
    pub y: &'a [Option<f64>],
    /// Control applied from t_j on, if the sample sets one.
    pub u: Option<&'a [f64]>,
}

/// Why a sample cannot be applied. Nothing is changed when one is returned.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StepError {
    /// t went backwards.
    #[error("t = {t} is before the previous sample time {last}")]
    TimeWentBack { t: f64, last: f64 },
    /// A field is not finite.
    #[error("{field} is not a finite number")]
    NotFinite { field: &'static str },
    /// A vector has the wrong length.
    #[error("{field} has {got} entries, the model has {expected}")]
    WrongLength {
        field: &'static str,
        expected: usize,
        got: usize,
    },
    /// The integrator refused the interval.
    #[error(transparent)]
    Integration(#[from] SveError),
}

/// What identification reports after a sample.
#[derive(Clone, Debug)]
pub struct IdentificationState {
    /// Gaussian summary and interval of masses.
    pub interval: MassInterval,
    /// Nominal parameters and norm bounds set for the next interval.
    pub bounds: NormBounds,
}

/// An estimator for either kind of model.
#[derive(Clone, Debug)]
pub enum Estimator {
    /// HTS: fixed-size, allocation-free, optional identification.
    Hts(Box<HtsEstimator>),
    /// General linear system.
    Linear(Box<LinearEstimator>),
}

impl Estimator {
    /// A fresh estimator at t0.
    pub fn new(model: &Model) -> Self {
        match model {
            Model::Hts(m) => Estimator::Hts(Box::new(HtsEstimator::new(m))),
            Model::Linear(m) => Estimator::Linear(Box::new(LinearEstimator::new(m))),
        }
    }

    /// Applies one sample; on error nothing changes.
    pub fn step(&mut self, s: &Measurement) -> Result<(), StepError> {
        self.step_counted(s).map(|_| ())
    }

    /// [`Estimator::step`], returning the RK4 steps the interval took (what
    /// the sample cost: a caller can bound the work of a batch with it).
    pub fn step_counted(&mut self, s: &Measurement) -> Result<u32, StepError> {
        match self {
            Estimator::Hts(e) => e.step(s),
            Estimator::Linear(e) => e.step(s),
        }
    }

    /// Time of the last applied sample (t0 before any).
    pub fn t(&self) -> f64 {
        match self {
            Estimator::Hts(e) => e.t,
            Estimator::Linear(e) => e.t,
        }
    }

    /// The SVE state as plain slices: (centre, P column-major, rho, d, verifiable).
    pub fn sve_view(&self) -> SveView<'_> {
        match self {
            Estimator::Hts(e) => SveView {
                centre: e.sve.xhat.as_slice(),
                p: e.sve.p.as_slice(),
                rho: e.sve.rho,
                d: e.sve.d,
                verifiable: e.sve.verifiable,
            },
            Estimator::Linear(e) => SveView {
                centre: e.sve.xhat.as_slice(),
                p: e.sve.p.as_slice(),
                rho: e.sve.rho,
                d: e.sve.d,
                verifiable: e.sve.verifiable,
            },
        }
    }

    /// Identification outputs, where identification is on.
    pub fn identification(&self) -> Option<IdentificationView<'_>> {
        match self {
            Estimator::Hts(e) => e.ident.as_ref().map(|id| IdentificationView {
                probabilities: id.mmae.probabilities(),
                masses: &id.masses,
                state: &id.state,
                mmae_centre: id.mmae.mean().as_slice(),
                mmae_p: id.mmae.covariance().as_slice(),
            }),
            Estimator::Linear(_) => None,
        }
    }
}

/// Borrowed SVE state.
#[derive(Clone, Copy, Debug)]
pub struct SveView<'a> {
    /// xhat.
    pub centre: &'a [f64],
    /// P, column-major (symmetric, so also row-major).
    pub p: &'a [f64],
    /// rho.
    pub rho: f64,
    /// d.
    pub d: f64,
    /// P finite and positive definite so far.
    pub verifiable: bool,
}

impl SveView<'_> {
    /// d + rho >= 0 (and verifiable).
    pub fn realizable(&self) -> bool {
        self.verifiable && self.d + self.rho >= 0.0
    }
}

/// Borrowed identification state.
#[derive(Clone, Copy, Debug)]
pub struct IdentificationView<'a> {
    /// MMAE posterior probabilities.
    pub probabilities: &'a [f64],
    /// The mass grid.
    pub masses: &'a [f64],
    /// Interval and bounds.
    pub state: &'a IdentificationState,
    /// MMAE mixture mean.
    pub mmae_centre: &'a [f64],
    /// MMAE mixture covariance, column-major.
    pub mmae_p: &'a [f64],
}

fn check_time(t: f64, last: f64) -> Result<f64, StepError> {
    if !t.is_finite() {
        return Err(StepError::NotFinite { field: "t" });
    }
    if t < last {
        return Err(StepError::TimeWentBack { t, last });
    }
    Ok(t - last)
}

fn check_len(field: &'static str, expected: usize, got: usize) -> Result<(), StepError> {
    if expected != got {
        return Err(StepError::WrongLength {
            field,
            expected,
            got,
        });
    }
    Ok(())
}

fn check_finite(field: &'static str, v: &[f64]) -> Result<(), StepError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(StepError::NotFinite { field })
    }
}

/// Validates y and returns the mask of observed outputs (0 when y is empty).
fn check_y(y: &[Option<f64>], p: usize) -> Result<u64, StepError> {
    if y.is_empty() {
        return Ok(0);
    }
    check_len("y", p, y.len())?;
    let mut mask = 0u64;
    for (i, v) in y.iter().enumerate() {
        if let Some(v) = v {
            if !v.is_finite() {
                return Err(StepError::NotFinite { field: "y" });
            }
            mask |= 1 << i;
        }
    }
    Ok(mask)
}

/// R restricted to the observed outputs by the Schur complement
/// R_oo - R_om R_mm^+ R_mo, placed back in a p x p matrix with zero rows and
/// columns for the missing outputs (ESTIMATOR.md section 2).
pub fn effective_weight(r: &DMatrix<f64>, mask: u64) -> DMatrix<f64> {
    let p = r.nrows();
    let obs: Vec<usize> = (0..p).filter(|i| mask & (1 << i) != 0).collect();
    let mis: Vec<usize> = (0..p).filter(|i| mask & (1 << i) == 0).collect();
    let mut out = DMatrix::zeros(p, p);
    if obs.is_empty() {
        return out;
    }
    let pick = |rows: &[usize], cols: &[usize]| {
        DMatrix::from_fn(rows.len(), cols.len(), |i, j| r[(rows[i], cols[j])])
    };
    let mut roo = pick(&obs, &obs);
    if !mis.is_empty() {
        let rom = pick(&obs, &mis);
        let rmm = pick(&mis, &mis);
        let pinv = rmm
            .clone()
            .pseudo_inverse(1e-12 * rmm.norm().max(f64::MIN_POSITIVE))
            .unwrap_or_else(|_| DMatrix::zeros(mis.len(), mis.len()));
        roo -= &rom * pinv * rom.transpose();
    }
    for (a, &i) in obs.iter().enumerate() {
        for (b, &j) in obs.iter().enumerate() {
            out[(i, j)] = 0.5 * (roo[(a, b)] + roo[(b, a)]);
        }
    }
    out
}

// ---------------------------------------------------------------- HTS

/// The MMAE bank and the interval rule of an HTS session.
#[derive(Clone, Debug)]
pub struct HtsIdentification {
    mmae: Mmae<2, 1, 2>,
    masses: Vec<f64>,
    rule: IntervalRule,
    state: IdentificationState,
}

/// Estimator for the HTS: SVE on 2 x 2 stack matrices, optional MMAE.
#[derive(Clone, Debug)]
pub struct HtsEstimator {
    model: HtsModel,
    table: ParameterTable,
    sve: Sve<U2>,
    params: SveParams<U2>,
    bounds: NormBounds,
    /// R_eff for each of the four observation masks.
    weights: [Matrix2<f64>; 4],
    ident: Option<HtsIdentification>,
    t: f64,
    u: f64,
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
        Self {
            sve: Sve::new(model.p0, model.x0, model.d),
            model: model.clone(),
            table,
            params,
            bounds,
            weights,
            ident,
            t: model.t0,
            u: 0.0,
        }
    }

    /// A = [[0, 1], [alpha, 0]], B1 Q^-1 B1' = diag(0, 1/q), K'K = diag(k_alpha^2, 0).
    fn sve_params(model: &HtsModel, b: &NormBounds) -> SveParams<U2> {
        SveParams::new(
            Matrix2::new(0.0, 1.0, b.alpha, 0.0),
            Matrix2::new(0.0, 0.0, 0.0, 1.0 / model.q),
            Matrix2::new(b.k_alpha * b.k_alpha, 0.0, 0.0, 0.0),
        )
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
    pub fn mmae(&self) -> Option<&Mmae<2, 1, 2>> {
        self.ident.as_ref().map(|i| &i.mmae)
    }

    fn step(&mut self, s: &Measurement) -> Result<u32, StepError> {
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
        let mut sve = self.sve.clone();
        let b = &self.bounds;
        let input = IntervalInput {
            b: Vector2::new(0.0, b.beta * self.u),
            kg: Vector2::new(b.k_alpha * b.k_beta * self.u, 0.0),
            gg: (b.k_beta * self.u).powi(2),
        };
        let steps = sve.propagate(&self.params, &input, dt, &self.model.integrator)?;
        let y0 = Vector2::new(
            s.y.first().copied().flatten().unwrap_or(0.0),
            s.y.get(1).copied().flatten().unwrap_or(0.0),
        );
        let w = &self.weights[mask as usize];
        let wy = w * y0;
        sve.jump(&JumpTerms {
            h_mat: *w,
            h_vec: wy,
            c: y0.dot(&wy),
        });
        self.sve = sve;
        if let Some(id) = &mut self.ident {
            let obs = Observation { values: y0, mask };
            id.mmae
                .step(dt, &Vector1::new(self.u), (mask != 0).then_some(&obs));
            let interval = id.rule.interval(&id.masses, id.mmae.probabilities());
            let bounds = norm_bounds(&self.table, interval.interval);
            id.state = IdentificationState { interval, bounds };
            self.bounds = bounds;
            self.params = Self::sve_params(&self.model, &bounds);
        }
        self.t = s.t;
        self.u = u_new;
        Ok(steps)
    }
}

// ---------------------------------------------------------------- linear

/// Estimator for a general linear uncertain system (dynamic sizes).
#[derive(Clone, Debug)]
pub struct LinearEstimator {
    model: LinearSystem,
    sve: Sve<Dyn>,
    params: SveParams<Dyn>,
    /// K'G, G'G (for the interval input).
    kg: DMatrix<f64>,
    gg: DMatrix<f64>,
    /// R_eff per mask, for the masks seen so far (bounded).
    weights: Vec<(u64, DMatrix<f64>)>,
    t: f64,
    u: DVector<f64>,
}

impl LinearEstimator {
    /// Builds the estimator at t0 with u = 0.
    pub fn new(m: &LinearSystem) -> Self {
        let q_inv =
            m.q.clone()
                .cholesky()
                .map(|c| c.inverse())
                .unwrap_or_else(|| DMatrix::zeros(m.q.nrows(), m.q.ncols()));
        let s = &m.b1 * q_inv * m.b1.transpose();
        let t = m.k.transpose() * &m.k;
        Self {
            sve: Sve::new(m.p0.clone(), m.x0.clone(), m.d),
            params: SveParams::new(m.a.clone(), s, t),
            kg: m.k.transpose() * &m.g,
            gg: m.g.transpose() * &m.g,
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
        if self.weights.len() < 16 {
            self.weights.push((mask, w.clone()));
        }
        w
    }

    fn step(&mut self, s: &Measurement) -> Result<u32, StepError> {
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
        let input = IntervalInput {
            b: &m.b2 * &self.u,
            kg: &self.kg * &self.u,
            gg: self.u.dot(&(&self.gg * &self.u)),
        };
        let steps = sve.propagate(&self.params, &input, dt, &m.integrator)?;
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

// ---------------------------------------------------------------- state

/// The SVE's state as plain data (matrices column-major).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SveState {
    /// P.
    pub p: Vec<f64>,
    /// xhat.
    pub xhat: Vec<f64>,
    /// rho.
    pub rho: f64,
    /// d.
    pub d: f64,
    /// Verifiable so far.
    pub verifiable: bool,
}

/// Identification's state as plain data.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct IdentificationStateData {
    /// The MMAE bank.
    pub mmae: MmaeState,
    /// Posterior mean mass.
    pub mean: f64,
    /// Posterior standard deviation.
    pub std: f64,
    /// The identified interval.
    pub interval: (f64, f64),
    /// Norm bounds set for the next interval: alpha, beta, k_alpha, k_beta.
    pub bounds: [f64; 4],
}

/// Everything an [`Estimator`] has learnt from its samples, as plain data:
/// [`Estimator::state`] exports it and [`Estimator::restore`] rebuilds the
/// estimator from it and the model, bit for bit. What follows from the model
/// alone (tables, weights, parameters) is not in it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EstimatorState {
    /// The SVE.
    pub sve: SveState,
    /// Time of the last applied sample.
    pub t: f64,
    /// The held control.
    pub u: Vec<f64>,
    /// Identification (HTS models with identification only).
    pub identification: Option<IdentificationStateData>,
}

/// Why a state does not fit a model.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("estimator state does not fit the model: {0}")]
pub struct RestoreError(pub String);

fn sve_state<N: nalgebra::Dim>(s: &Sve<N>) -> SveState
where
    nalgebra::DefaultAllocator:
        nalgebra::allocator::Allocator<N, N> + nalgebra::allocator::Allocator<N>,
{
    SveState {
        p: s.p.as_slice().to_vec(),
        xhat: s.xhat.as_slice().to_vec(),
        rho: s.rho,
        d: s.d,
        verifiable: s.verifiable,
    }
}

fn bad(what: &str) -> RestoreError {
    RestoreError(what.to_string())
}

impl Estimator {
    /// The estimator's state as plain data.
    pub fn state(&self) -> EstimatorState {
        match self {
            Estimator::Hts(e) => EstimatorState {
                sve: sve_state(&e.sve),
                t: e.t,
                u: vec![e.u],
                identification: e.ident.as_ref().map(|id| {
                    let b = id.state.bounds;
                    IdentificationStateData {
                        mmae: id.mmae.state(),
                        mean: id.state.interval.mean,
                        std: id.state.interval.std,
                        interval: id.state.interval.interval,
                        bounds: [b.alpha, b.beta, b.k_alpha, b.k_beta],
                    }
                }),
            },
            Estimator::Linear(e) => EstimatorState {
                sve: sve_state(&e.sve),
                t: e.t,
                u: e.u.as_slice().to_vec(),
                identification: None,
            },
        }
    }

    /// The estimator for `model` in `state` (taken from [`Estimator::state`]
    /// of an estimator of the same model): it continues exactly as the
    /// original would have.
    pub fn restore(model: &Model, state: &EstimatorState) -> Result<Self, RestoreError> {
        let mut est = Estimator::new(model);
        match &mut est {
            Estimator::Hts(e) => {
                let s = &state.sve;
                if s.p.len() != 4 || s.xhat.len() != 2 {
                    return Err(bad("sve: the HTS has 2 states"));
                }
                let [u] = state.u[..] else {
                    return Err(bad("u: the HTS has 1 control"));
                };
                e.sve.p = Matrix2::from_column_slice(&s.p);
                e.sve.xhat = Vector2::from_column_slice(&s.xhat);
                e.sve.rho = s.rho;
                e.sve.d = s.d;
                e.sve.verifiable = s.verifiable;
                e.t = state.t;
                e.u = u;
                match (&mut e.ident, &state.identification) {
                    (None, None) => {}
                    (Some(id), Some(data)) => {
                        id.mmae.set_state(&data.mmae).map_err(RestoreError)?;
                        let [alpha, beta, k_alpha, k_beta] = data.bounds;
                        let bounds = NormBounds {
                            alpha,
                            beta,
                            k_alpha,
                            k_beta,
                        };
                        id.state = IdentificationState {
                            interval: MassInterval {
                                mean: data.mean,
                                std: data.std,
                                interval: data.interval,
                            },
                            bounds,
                        };
                        e.bounds = bounds;
                        e.params = HtsEstimator::sve_params(&e.model, &bounds);
                    }
                    _ => return Err(bad("identification: on in one, off in the other")),
                }
            }
            Estimator::Linear(e) => {
                let n = e.sve.xhat.len();
                let s = &state.sve;
                if s.p.len() != n * n || s.xhat.len() != n {
                    return Err(bad("sve: wrong number of states"));
                }
                if state.u.len() != e.u.len() {
                    return Err(bad("u: wrong number of controls"));
                }
                if state.identification.is_some() {
                    return Err(bad("identification: a linear model has none"));
                }
                e.sve.p = DMatrix::from_column_slice(n, n, &s.p);
                e.sve.xhat = DVector::from_column_slice(&s.xhat);
                e.sve.rho = s.rho;
                e.sve.d = s.d;
                e.sve.verifiable = s.verifiable;
                e.t = state.t;
                e.u = DVector::from_column_slice(&state.u);
            }
        }
        Ok(est)
    }
}
