//! Multiple Model Adaptive Estimator: a bank of discrete-time Kalman filters
//! with a log-domain posterior over the hypotheses, (14)-(16) of the paper as
//! corrected in docs/estimator.md section 3. Generic over nalgebra's dimensions
//! (N states, M controls, P outputs): the HTS bank is `Mmae<U2, U1, U2>` on
//! the stack, a parametric model's bank `Mmae<Dyn, Dyn, Dyn>`.

use nalgebra::allocator::Allocator;
use nalgebra::{DefaultAllocator, Dim, OMatrix, OVector};

use super::discretize::{
    Discrete, EXTEND_MAX_A_DELTA, EXTEND_MIN_RELATIVE, IntervalCache, zoh, zoh_extend,
};
use super::sve::symmetrize;

/// ln(2 pi).
const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// The matrices a bank of N states, M controls and P outputs is made of.
pub trait BankAllocator<N: Dim, M: Dim, P: Dim>:
    Allocator<N, N>
    + Allocator<N, M>
    + Allocator<P, N>
    + Allocator<N, P>
    + Allocator<P, P>
    + Allocator<N>
    + Allocator<M>
    + Allocator<P>
{
}

impl<T, N: Dim, M: Dim, P: Dim> BankAllocator<N, M, P> for T where
    T: Allocator<N, N>
        + Allocator<N, M>
        + Allocator<P, N>
        + Allocator<N, P>
        + Allocator<P, P>
        + Allocator<N>
        + Allocator<M>
        + Allocator<P>
{
}

/// One hypothesis theta_i: its continuous-time A_i and B2_i.
#[derive(Clone, Debug)]
pub struct Hypothesis<N: Dim, M: Dim>
where
    DefaultAllocator: Allocator<N, N> + Allocator<N, M>,
{
    /// A_i.
    pub a: OMatrix<f64, N, N>,
    /// B2_i.
    pub b2: OMatrix<f64, N, M>,
}

/// What the filters share: output matrix, noise intensities, floor.
#[derive(Clone, Debug)]
pub struct MmaeConfig<N: Dim, P: Dim>
where
    DefaultAllocator: Allocator<P, N> + Allocator<N, N> + Allocator<P, P>,
{
    /// C, the measurement matrix.
    pub c: OMatrix<f64, P, N>,
    /// B1 W B1', the process-noise intensity seen by the state.
    pub bwb: OMatrix<f64, N, N>,
    /// V, the measurement-noise covariance.
    pub v: OMatrix<f64, P, P>,
    /// Lower bound applied to every probability after each update.
    pub probability_floor: f64,
}

/// One Kalman filter of the bank.
#[derive(Clone, Debug)]
pub struct Filter<N: Dim>
where
    DefaultAllocator: Allocator<N, N> + Allocator<N>,
{
    /// Posterior mean.
    pub x: OVector<f64, N>,
    /// Posterior covariance.
    pub p: OMatrix<f64, N, N>,
}

/// An observation with some outputs possibly missing: `values[i]` is used
/// only where bit i of `mask` is set.
#[derive(Clone, Debug)]
pub struct Observation<P: Dim>
where
    DefaultAllocator: Allocator<P>,
{
    /// The measurement, zero where missing.
    pub values: OVector<f64, P>,
    /// Bit i set when output i is observed.
    pub mask: u64,
}

impl<P: Dim> Observation<P>
where
    DefaultAllocator: Allocator<P>,
{
    /// Number of observed outputs.
    pub fn count(&self) -> u32 {
        self.mask.count_ones()
    }
}

/// A bank's state as plain data: what [`Mmae::state`] exports and
/// [`Mmae::set_state`] imports. Matrices are column-major.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MmaeState {
    /// Each filter's (x, P).
    pub filters: Vec<(Vec<f64>, Vec<f64>)>,
    /// Log-probabilities.
    pub log_p: Vec<f64>,
    /// Probabilities.
    pub probabilities: Vec<f64>,
    /// Mixture mean.
    pub mean: Vec<f64>,
    /// Mixture covariance.
    pub cov: Vec<f64>,
    /// The exact intervals of the discretisation cache, most recent first.
    pub cached_intervals: Vec<f64>,
}

/// The bank's scratch space, sized once: predict and update allocate nothing.
#[derive(Clone, Debug)]
struct BankWork<N: Dim, P: Dim>
where
    DefaultAllocator: BankAllocator<N, N, P>,
{
    /// C and V with the missing outputs' rows zeroed (V's diagonal 1 there), and C'.
    c: OMatrix<f64, P, N>,
    v: OMatrix<f64, P, P>,
    ct: OMatrix<f64, N, P>,
    /// The residual r and S^-1 r.
    r: OVector<f64, P>,
    sr: OVector<f64, P>,
    /// P C', and K' = S^-1 C P.
    pct: OMatrix<f64, N, P>,
    kt: OMatrix<f64, P, N>,
    /// The Cholesky factor of S (taken and given back).
    s: Option<OMatrix<f64, P, P>>,
    /// P c_i' of one output (the sequential update).
    pc: OVector<f64, N>,
    /// Phi' and Phi P.
    nn: OMatrix<f64, N, N>,
    prod: OMatrix<f64, N, N>,
    x: OVector<f64, N>,
}

impl<N: Dim, P: Dim> BankWork<N, P>
where
    DefaultAllocator: BankAllocator<N, N, P>,
{
    fn new(c: &OMatrix<f64, P, N>) -> Self {
        let (pd, nd) = c.shape_generic();
        Self {
            c: c.clone(),
            v: OMatrix::zeros_generic(pd, pd),
            ct: c.transpose(),
            r: OVector::zeros_generic(pd, nalgebra::U1),
            sr: OVector::zeros_generic(pd, nalgebra::U1),
            pct: OMatrix::zeros_generic(nd, pd),
            kt: OMatrix::zeros_generic(pd, nd),
            s: Some(OMatrix::zeros_generic(pd, pd)),
            pc: OVector::zeros_generic(nd, nalgebra::U1),
            nn: OMatrix::zeros_generic(nd, nd),
            prod: OMatrix::zeros_generic(nd, nd),
            x: OVector::zeros_generic(nd, nalgebra::U1),
        }
    }
}

/// The bank of filters and its posterior probabilities.
#[derive(Clone, Debug)]
pub struct Mmae<N: Dim, M: Dim, P: Dim>
where
    DefaultAllocator: BankAllocator<N, M, P>,
{
    hypotheses: Vec<Hypothesis<N, M>>,
    config: MmaeConfig<N, P>,
    filters: Vec<Filter<N>>,
    log_p: Vec<f64>,
    probabilities: Vec<f64>,
    /// Each filter's log-likelihood of the last sample's measurement
    /// (-0.5 r'S^-1 r - 0.5 log det(2 pi S)), while `scored`.
    log_likelihoods: Vec<f64>,
    /// Whether the last sample had a measurement to score.
    scored: bool,
    /// Keyed by the rounded interval; each entry keeps the exact dt it was
    /// computed from, so that a restored bank can rebuild the same entries.
    cache: IntervalCache<(f64, Vec<Discrete<N, M>>)>,
    /// The discretisations of an interval derived from a cached one
    /// ([`zoh_extend`]): not cached, so that the cache holds only direct
    /// discretisations and a restored bank rebuilds it exactly.
    extended: Vec<Discrete<N, M>>,
    /// How far from a cached interval [`zoh_extend`] may reach:
    /// `EXTEND_MAX_A_DELTA / max_i |A_i|_F`, seconds.
    reach: f64,
    mean: OVector<f64, N>,
    cov: OMatrix<f64, N, N>,
    /// V is diagonal: the outputs are updated one at a time, through C'.
    sequential: bool,
    c_t: OMatrix<f64, N, P>,
    work: BankWork<N, P>,
}

impl<N: Dim, M: Dim, P: Dim> Mmae<N, M, P>
where
    DefaultAllocator: BankAllocator<N, M, P>,
{
    /// A bank with uniform prior probabilities, every filter at (x0, P0).
    pub fn new(
        hypotheses: Vec<Hypothesis<N, M>>,
        config: MmaeConfig<N, P>,
        x0: OVector<f64, N>,
        p0: OMatrix<f64, N, N>,
    ) -> Self {
        let k = hypotheses.len();
        let uniform = 1.0 / k as f64;
        let filters = vec![
            Filter {
                x: x0.clone(),
                p: p0.clone()
            };
            k
        ];
        let a_norm_max = hypotheses.iter().map(|h| h.a.norm()).fold(0.0, f64::max);
        let reach = EXTEND_MAX_A_DELTA / a_norm_max.max(f64::MIN_POSITIVE);
        let mut bank = Self {
            hypotheses,
            filters,
            log_p: vec![uniform.ln(); k],
            probabilities: vec![uniform; k],
            log_likelihoods: vec![0.0; k],
            scored: false,
            cache: IntervalCache::new(8),
            extended: Vec::with_capacity(k),
            reach,
            mean: x0,
            cov: p0,
            work: BankWork::new(&config.c),
            sequential: is_diagonal(&config.v),
            c_t: config.c.transpose(),
            config,
        };
        bank.mix();
        bank
    }

    /// The bank with prior probabilities `prior` (one per hypothesis,
    /// summing to 1) instead of uniform ones.
    pub fn with_prior(mut self, prior: &[f64]) -> Self {
        if prior.len() == self.probabilities.len() {
            self.probabilities.copy_from_slice(prior);
            for (lp, p) in self.log_p.iter_mut().zip(prior) {
                *lp = p.ln();
            }
            self.mix();
        }
        self
    }

    /// Posterior probabilities p_i, summing to 1.
    pub fn probabilities(&self) -> &[f64] {
        &self.probabilities
    }

    /// Each filter's log-likelihood of the last sample's measurement, in
    /// hypothesis order; `None` when that sample had none (section 3).
    pub fn log_likelihoods(&self) -> Option<&[f64]> {
        self.scored.then_some(&self.log_likelihoods[..])
    }

    /// The filters, in hypothesis order.
    pub fn filters(&self) -> &[Filter<N>] {
        &self.filters
    }

    /// Mixture mean sum p_i xhat_i.
    pub fn mean(&self) -> &OVector<f64, N> {
        &self.mean
    }

    /// Mixture covariance sum p_i (P_i + (xhat_i - xhat)(xhat_i - xhat)').
    pub fn covariance(&self) -> &OMatrix<f64, N, N> {
        &self.cov
    }

    /// The bank's state as plain data (see [`MmaeState`]).
    pub fn state(&self) -> MmaeState {
        MmaeState {
            filters: self
                .filters
                .iter()
                .map(|f| (f.x.as_slice().to_vec(), f.p.as_slice().to_vec()))
                .collect(),
            log_p: self.log_p.clone(),
            probabilities: self.probabilities.clone(),
            mean: self.mean.as_slice().to_vec(),
            cov: self.cov.as_slice().to_vec(),
            cached_intervals: self.cache.values().map(|(dt, _)| *dt).collect(),
        }
    }

    /// Sets the bank to `state` (taken from a bank with the same hypotheses):
    /// filters, posterior, mixture and the discretisation cache, rebuilt from
    /// the intervals it held, in the same order (the result is bit for bit
    /// the bank that `state` was taken from).
    pub fn set_state(&mut self, state: &MmaeState) -> Result<(), String> {
        let k = self.hypotheses.len();
        if state.filters.len() != k || state.log_p.len() != k || state.probabilities.len() != k {
            return Err(format!("mmae: expected {k} filters"));
        }
        let nd = self.mean.shape_generic().0;
        let n = nd.value();
        if state.mean.len() != n || state.cov.len() != n * n {
            return Err("mmae: mixture of the wrong size".into());
        }
        let mut filters = Vec::with_capacity(k);
        for (x, p) in &state.filters {
            if x.len() != n || p.len() != n * n {
                return Err("mmae: filter of the wrong size".into());
            }
            filters.push(Filter {
                x: OVector::from_column_slice_generic(nd, nalgebra::U1, x),
                p: OMatrix::from_column_slice_generic(nd, nd, p),
            });
        }
        if state
            .cached_intervals
            .iter()
            .any(|dt| !(dt.is_finite() && *dt > 0.0))
        {
            return Err("mmae: cached interval not a positive number".into());
        }
        self.filters = filters;
        self.log_p = state.log_p.clone();
        self.probabilities = state.probabilities.clone();
        self.mean = OVector::from_column_slice_generic(nd, nalgebra::U1, &state.mean);
        self.cov = OMatrix::from_column_slice_generic(nd, nd, &state.cov);
        self.cache = IntervalCache::new(8);
        let hyps = &self.hypotheses;
        let bwb = &self.config.bwb;
        for &dt in state.cached_intervals.iter().rev() {
            self.cache.get_or_insert_with(dt, |_| {
                (dt, hyps.iter().map(|h| zoh(&h.a, &h.b2, bwb, dt)).collect())
            });
        }
        Ok(())
    }

    /// Index of the most probable hypothesis.
    pub fn most_probable(&self) -> usize {
        let mut best = 0;
        for (i, p) in self.probabilities.iter().enumerate() {
            if *p > self.probabilities[best] {
                best = i;
            }
        }
        best
    }

    /// One sample: predict over `dt` with the held control `u`, then (if any
    /// output is observed) update every filter and the posterior. Returns how
    /// many filters' discretisations of the interval were computed (0 when
    /// the interval was cached, else one per filter).
    pub fn step(&mut self, dt: f64, u: &OVector<f64, M>, obs: Option<&Observation<P>>) -> u32 {
        let mut computed = 0;
        if dt > 0.0 {
            let (disc, fresh) = discretisation(
                &mut self.cache,
                &mut self.extended,
                &self.hypotheses,
                &self.config.bwb,
                self.reach,
                dt,
            );
            if fresh {
                computed = disc.len() as u32;
            }
            let w = &mut self.work;
            for (f, d) in self.filters.iter_mut().zip(disc.iter()) {
                w.x.copy_from(&f.x);
                f.x.gemv(1.0, &d.phi, &w.x, 0.0);
                f.x.gemv(1.0, &d.gamma, u, 1.0);
                d.phi.transpose_to(&mut w.nn);
                w.prod.gemm(1.0, &d.phi, &f.p, 0.0);
                f.p.copy_from(&d.qd);
                f.p.gemm(1.0, &w.prod, &w.nn, 1.0);
                symmetrize(&mut f.p);
            }
        }
        self.scored = false;
        if let Some(obs) = obs.filter(|o| o.count() > 0) {
            self.scored = true;
            self.update(obs);
            self.mix();
        } else if dt > 0.0 {
            self.mix();
        }
        computed
    }

    /// Kalman update of every filter and the log-domain posterior.
    fn update(&mut self, obs: &Observation<P>) {
        if self.sequential {
            self.update_sequentially(obs);
        } else {
            self.update_jointly(obs);
        }
        self.normalise();
    }

    /// The update for a diagonal V, one observed output at a time: each is a
    /// scalar Kalman update (no factorisation), and with independent noises
    /// the product of the scalar likelihoods is the joint one (the
    /// innovations of the sequence are independent and their variances
    /// multiply to det S), so this is the joint update exactly.
    fn update_sequentially(&mut self, obs: &Observation<P>) {
        let w = &mut self.work;
        let p = self.c_t.ncols();
        let scores = self.log_p.iter_mut().zip(self.log_likelihoods.iter_mut());
        for (f, (log_p, ll)) in self.filters.iter_mut().zip(scores) {
            *ll = 0.0;
            for i in (0..p).filter(|i| obs.mask & (1 << i) != 0) {
                let row = self.c_t.column(i);
                w.pc.gemv(1.0, &f.p, &row, 0.0);
                let s = row.dot(&w.pc) + self.config.v[(i, i)];
                if !(s > 0.0 && s.is_finite()) {
                    // A singular innovation variance cannot score this hypothesis.
                    *log_p = f64::NEG_INFINITY;
                    *ll = f64::NEG_INFINITY;
                    break;
                }
                let r = obs.values[i] - row.dot(&f.x);
                let term = 0.5 * (r * r / s + s.ln() + LN_2PI);
                *log_p -= term;
                *ll -= term;
                f.x.axpy(r / s, &w.pc, 1.0);
                f.p.ger(-1.0 / s, &w.pc, &w.pc, 1.0);
            }
            symmetrize(&mut f.p);
        }
    }

    /// The joint update of all observed outputs, for any V (Cholesky of S).
    fn update_jointly(&mut self, obs: &Observation<P>) {
        // Missing outputs: zero rows of C, unit variance decoupled from the rest,
        // zero residual. The missing block then contributes nothing to
        // r'S^-1 r, log det S or the gain.
        let w = &mut self.work;
        w.c.copy_from(&self.config.c);
        w.v.copy_from(&self.config.v);
        let p = w.c.nrows();
        for i in 0..p {
            if obs.mask & (1 << i) == 0 {
                w.c.row_mut(i).fill(0.0);
                w.v.row_mut(i).fill(0.0);
                w.v.column_mut(i).fill(0.0);
                w.v[(i, i)] = 1.0;
            }
        }
        w.c.transpose_to(&mut w.ct);
        let observed = obs.count() as f64;
        let scores = self.log_p.iter_mut().zip(self.log_likelihoods.iter_mut());
        for (f, (log_p, ll)) in self.filters.iter_mut().zip(scores) {
            w.r.copy_from(&obs.values);
            w.r.gemv(-1.0, &w.c, &f.x, 1.0);
            for i in 0..p {
                if obs.mask & (1 << i) == 0 {
                    w.r[i] = 0.0;
                }
            }
            // S = C P C' + V, factorised in place.
            w.pct.gemm(1.0, &f.p, &w.ct, 0.0);
            let (pd, _) = w.c.shape_generic();
            let mut s = w.s.take().unwrap_or_else(|| OMatrix::zeros_generic(pd, pd));
            s.copy_from(&w.v);
            s.gemm(1.0, &w.c, &w.pct, 1.0);
            let Some(chol) = s.cholesky() else {
                // A singular innovation covariance cannot score this hypothesis.
                w.s = Some(OMatrix::zeros_generic(pd, pd));
                *log_p = f64::NEG_INFINITY;
                *ll = f64::NEG_INFINITY;
                continue;
            };
            w.sr.copy_from(&w.r);
            chol.solve_mut(&mut w.sr);
            let log_det: f64 = 2.0
                * chol
                    .l_dirty()
                    .diagonal()
                    .iter()
                    .map(|d| d.ln())
                    .sum::<f64>();
            let term = 0.5 * w.r.dot(&w.sr) + 0.5 * (log_det + observed * LN_2PI);
            *log_p -= term;
            *ll = -term;
            // K' = S^-1 (P C')', x += K r.
            w.pct.transpose_to(&mut w.kt);
            chol.solve_mut(&mut w.kt);
            w.s = Some(chol.unpack_dirty());
            f.x.gemv_tr(1.0, &w.kt, &w.r, 1.0);
            // P = P - K S K' = P - (P C') S^-1 (C P): the optimal gain's
            // symmetric form (the Joseph form's equal for this gain), at one product.
            f.p.gemm(-1.0, &w.pct, &w.kt, 1.0);
            symmetrize(&mut f.p);
        }
    }

    /// Log-sum-exp normalisation, then the probability floor and a second normalisation.
    fn normalise(&mut self) {
        let max = self.log_p.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if !max.is_finite() {
            // Every hypothesis failed: fall back to uniform rather than NaN.
            let u = 1.0 / self.log_p.len() as f64;
            self.probabilities.fill(u);
        } else {
            let mut sum = 0.0;
            for (p, lp) in self.probabilities.iter_mut().zip(&self.log_p) {
                *p = (lp - max).exp();
                sum += *p;
            }
            let floor = self.config.probability_floor;
            let mut sum2 = 0.0;
            for p in self.probabilities.iter_mut() {
                *p = (*p / sum).max(floor);
                sum2 += *p;
            }
            for p in self.probabilities.iter_mut() {
                *p /= sum2;
            }
        }
        for (lp, p) in self.log_p.iter_mut().zip(&self.probabilities) {
            *lp = p.ln();
        }
    }

    /// Mixture mean and covariance.
    fn mix(&mut self) {
        self.mean.fill(0.0);
        for (f, p) in self.filters.iter().zip(&self.probabilities) {
            self.mean.axpy(*p, &f.x, 1.0);
        }
        self.cov.fill(0.0);
        let e = &mut self.work.x;
        for (f, p) in self.filters.iter().zip(&self.probabilities) {
            e.copy_from(&f.x);
            *e -= &self.mean;
            self.cov.zip_apply(&f.p, |c, x| *c += *p * x);
            self.cov.ger(*p, e, e, 1.0);
        }
        symmetrize(&mut self.cov);
    }
}

/// True when every off-diagonal entry is zero.
fn is_diagonal<P: Dim>(v: &OMatrix<f64, P, P>) -> bool
where
    DefaultAllocator: Allocator<P, P>,
{
    let p = v.nrows();
    (0..p).all(|i| (0..p).all(|j| i == j || v[(i, j)] == 0.0))
}

/// The bank's discretisations over `dt`, and whether they were computed now:
/// the cached ones if `dt` is held; else, if a held interval is within
/// `reach` (|delta| |A_i| <= 0.1), the nearest one extended by delta into
/// `extended` ([`zoh_extend`]), unless it differs from `dt` only by
/// rounding; else computed directly and cached (reusing the storage of the
/// entry it evicts).
fn discretisation<'a, N: Dim, M: Dim>(
    cache: &'a mut IntervalCache<(f64, Vec<Discrete<N, M>>)>,
    extended: &'a mut Vec<Discrete<N, M>>,
    hyps: &[Hypothesis<N, M>],
    bwb: &OMatrix<f64, N, N>,
    reach: f64,
    dt: f64,
) -> (&'a [Discrete<N, M>], bool)
where
    DefaultAllocator: Allocator<N, N> + Allocator<N, M>,
{
    if cache.promote(dt) {
        return (cache.front().map_or(&[], |(_, disc)| disc), false);
    }
    {
        let nearest = cache
            .values()
            .map(|(dt0, disc)| (dt - dt0, *dt0, disc))
            .filter(|(delta, _, _)| delta.abs() <= reach)
            .min_by(|x, y| x.0.abs().total_cmp(&y.0.abs()));
        if let Some((delta, dt0, base)) = nearest
            && delta.abs() >= EXTEND_MIN_RELATIVE * dt0
        {
            extended.clear();
            extended.extend(
                hyps.iter()
                    .zip(base)
                    .map(|(h, b)| zoh_extend(b, &h.a, &h.b2, bwb, delta)),
            );
            return (extended, true);
        }
        cache.get_or_insert_with(dt, |evicted| {
            let mut disc = evicted.map_or_else(|| Vec::with_capacity(hyps.len()), |(_, v)| v);
            disc.clear();
            disc.extend(hyps.iter().map(|h| zoh(&h.a, &h.b2, bwb, dt)));
            (dt, disc)
        });
    }
    (cache.front().map_or(&[], |(_, disc)| disc), true)
}
