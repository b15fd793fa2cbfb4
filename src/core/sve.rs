//! The set-valued state estimator (docs/estimator.md section 2).
//!
//! The estimator is written on quadratic forms so that it is generic over the
//! state dimension only: the model layer turns `B1, B2, K, G, C, R, Kd, Gd`
//! and the data into the few `n`-dimensional terms that (8), (10), (12) and
//! the corrected jumps need ([`SveParams`], [`IntervalInput`], [`JumpTerms`]).
//! With `N = U2` every matrix is stack-allocated and no step allocates.

use nalgebra::allocator::Allocator;
use nalgebra::{DefaultAllocator, Dim, OMatrix, OVector};

/// Parameters of the flow between samples, constant over one interval.
#[derive(Clone, Debug)]
pub struct SveParams<N: Dim>
where
    DefaultAllocator: Allocator<N, N>,
{
    /// A, the state matrix.
    pub a: OMatrix<f64, N, N>,
    /// B1 Q^-1 B1', the uncertainty-input weight of (8).
    pub s: OMatrix<f64, N, N>,
    /// K'K, the continuous uncertainty-output weight of (8).
    pub t: OMatrix<f64, N, N>,
    /// lambda, the forgetting rate of the discounted IQC (docs/estimator.md
    /// section 7), 1/s: (8) gains lambda P and (12) gains -lambda rho.
    pub lambda: f64,
    /// Frobenius norm of A, for step-size control.
    a_norm: f64,
}

impl<N: Dim> SveParams<N>
where
    DefaultAllocator: Allocator<N, N>,
{
    /// Bundles A, B1 Q^-1 B1' and K'K, without forgetting.
    pub fn new(a: OMatrix<f64, N, N>, s: OMatrix<f64, N, N>, t: OMatrix<f64, N, N>) -> Self {
        let a_norm = a.norm();
        Self {
            a,
            s,
            t,
            lambda: 0.0,
            a_norm,
        }
    }

    /// Sets A, B1 Q^-1 B1' and K'K to those given (of the same size), without allocating.
    pub fn set(&mut self, a: &OMatrix<f64, N, N>, s: &OMatrix<f64, N, N>, t: &OMatrix<f64, N, N>) {
        self.a.copy_from(a);
        self.s.copy_from(s);
        self.t.copy_from(t);
        self.a_norm = a.norm();
    }

    /// The same flow with forgetting rate `lambda` >= 0 (section 7).
    pub fn with_forgetting(mut self, lambda: f64) -> Self {
        self.lambda = lambda;
        self
    }
}

/// The control's contribution over one interval, u held constant (zero-order hold).
#[derive(Clone, Debug)]
pub struct IntervalInput<N: Dim>
where
    DefaultAllocator: Allocator<N>,
{
    /// B2 u.
    pub b: OVector<f64, N>,
    /// K'G u.
    pub kg: OVector<f64, N>,
    /// |G u|^2.
    pub gg: f64,
}

/// The quadratic q(x) = x'H x - 2 x'h + c that a sample adds to the value
/// function: (y - Cx)'R(y - Cx) - |Kd x + Gd u|^2 (docs/estimator.md section 2).
#[derive(Clone, Debug)]
pub struct JumpTerms<N: Dim>
where
    DefaultAllocator: Allocator<N, N> + Allocator<N>,
{
    /// H = C'R C - Kd'Kd (observed rows of C, Schur-complement weight).
    pub h_mat: OMatrix<f64, N, N>,
    /// h = C'R y + Kd'Gd u.
    pub h_vec: OVector<f64, N>,
    /// c = y'R y - |Gd u|^2.
    pub c: f64,
}

/// Integrator settings: classical RK4 with a step limited both absolutely and
/// by the local rate of the flow (8), `h <= step_factor / (2 (|A| + |P K'K|) + lambda)`:
/// the linearisation of (8) about P is
/// dP -> A dP + dP A' + dP K'K P + P K'K dP + lambda dP.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Integrator {
    /// Largest step in seconds.
    pub max_step: f64,
    /// Step times the local rate; the RK4 local error scales with its fifth power.
    pub step_factor: f64,
    /// Upper bound on RK4 steps for one interval (protects against hostile models).
    pub max_steps_per_interval: u32,
}

impl Integrator {
    /// These settings with at most `max_steps` RK4 steps per interval.
    pub fn limited_to(&self, max_steps: u32) -> Self {
        Self {
            max_steps_per_interval: self.max_steps_per_interval.min(max_steps),
            ..*self
        }
    }
}

impl Default for Integrator {
    fn default() -> Self {
        Self {
            max_step: 0.01,
            step_factor: 0.2,
            max_steps_per_interval: 200_000,
        }
    }
}

/// Norm of P beyond which the set is taken to have escaped (P is no longer
/// representable in double precision with any useful accuracy).
const ESCAPE_NORM: f64 = 1e100;

/// Why a propagation could not be carried out.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum SveError {
    /// The interval needs more integration steps than allowed.
    #[error(
        "sample interval of {dt} s needs more than {limit} integration steps for this model's dynamics"
    )]
    TooManySteps { dt: f64, limit: u32 },
}

/// State of the SVE: P, xhat, rho of (13) and the verifiability flag.
#[derive(Clone, Debug)]
pub struct Sve<N: Dim>
where
    DefaultAllocator: Allocator<N, N> + Allocator<N>,
{
    /// P(s), the shape of the set up to the factor d + rho.
    pub p: OMatrix<f64, N, N>,
    /// xhat(s), the centre of the set.
    pub xhat: OVector<f64, N>,
    /// rho(s), the generalised error of (12).
    pub rho: f64,
    /// d, the IQC bound.
    pub d: f64,
    /// False for ever once P has escaped (not finite or not positive definite).
    pub verifiable: bool,
}

impl<N: Dim> Sve<N>
where
    DefaultAllocator: Allocator<N, N> + Allocator<N>,
{
    /// Initial values P(0) = P0, xhat(0) = x0, rho(0) = 0.
    pub fn new(p0: OMatrix<f64, N, N>, x0: OVector<f64, N>, d: f64) -> Self {
        let verifiable = is_positive_definite(&p0);
        Self {
            p: p0,
            xhat: x0,
            rho: 0.0,
            d,
            verifiable,
        }
    }

    /// d + rho >= 0: the set is non-empty and the data do not invalidate the model.
    pub fn realizable(&self) -> bool {
        self.verifiable && self.d + self.rho >= 0.0
    }

    /// Sets this SVE to `other` without allocating (both of one dimension).
    pub fn copy_from(&mut self, other: &Self) {
        self.p.copy_from(&other.p);
        self.xhat.copy_from(&other.xhat);
        self.rho = other.rho;
        self.d = other.d;
        self.verifiable = other.verifiable;
    }

    /// Integrates (8), (10) and (12) over `dt` seconds with u held constant;
    /// returns the number of RK4 steps taken. `work` holds the stages (no
    /// step allocates).
    pub fn propagate(
        &mut self,
        params: &SveParams<N>,
        input: &IntervalInput<N>,
        dt: f64,
        integrator: &Integrator,
        work: &mut SveWork<N>,
    ) -> Result<u32, SveError> {
        if !self.verifiable || dt <= 0.0 {
            return Ok(0);
        }
        let mut elapsed = 0.0;
        let mut steps = 0u32;
        while elapsed < dt {
            if steps >= integrator.max_steps_per_interval {
                return Err(SveError::TooManySteps {
                    dt,
                    limit: integrator.max_steps_per_interval,
                });
            }
            // The rate of (8) about P: |P K'K| bounds its quadratic term's
            // linearisation, and is far below |P| |K'K| when P is large only
            // where K does not look (the HTS's P0: 401 steps against 8).
            work.tmp.gemm(1.0, &self.p, &params.t, 0.0);
            let rate = 2.0 * (params.a_norm + work.tmp.norm()) + params.lambda;
            let mut h = integrator.max_step;
            if rate * h > integrator.step_factor {
                h = integrator.step_factor / rate;
            }
            let remaining = dt - elapsed;
            // Take the rest in one step when it is within a hair of h, so that
            // an interval equal to a multiple of h is not followed by a sliver.
            if h >= remaining * (1.0 - 1e-9) {
                h = remaining;
                elapsed = dt;
            } else {
                // Equal steps over the interval, as close to h as possible.
                let n = (remaining / h).ceil();
                h = remaining / n;
                elapsed += h;
            }
            self.rk4_step(params, input, h, work);
            steps += 1;
            if !self.p_is_sound() {
                self.escape();
                return Ok(steps);
            }
        }
        Ok(steps)
    }

    /// One classical Runge-Kutta step of the joint ODE for (P, xhat, rho).
    fn rk4_step(
        &mut self,
        params: &SveParams<N>,
        input: &IntervalInput<N>,
        h: f64,
        w: &mut SveWork<N>,
    ) {
        let [k1, k2, k3, k4] = &mut w.k;
        let (sp, sx, tmp, tx) = (&mut w.stage_p, &mut w.stage_x, &mut w.tmp, &mut w.tx);
        k1.r = derivative(params, input, &self.p, &self.xhat, self.rho, k1, tmp, tx);
        stage(sp, sx, self, k1, 0.5 * h);
        k2.r = derivative(
            params,
            input,
            sp,
            sx,
            self.rho + 0.5 * h * k1.r,
            k2,
            tmp,
            tx,
        );
        stage(sp, sx, self, k2, 0.5 * h);
        k3.r = derivative(
            params,
            input,
            sp,
            sx,
            self.rho + 0.5 * h * k2.r,
            k3,
            tmp,
            tx,
        );
        stage(sp, sx, self, k3, h);
        k4.r = derivative(params, input, sp, sx, self.rho + h * k3.r, k4, tmp, tx);
        let c = h / 6.0;
        let combine = |y: &mut [f64], a: &[f64], b: &[f64], e: &[f64], f: &[f64]| {
            for (i, y) in y.iter_mut().enumerate() {
                *y += (a[i] + (b[i] + e[i]) * 2.0 + f[i]) * c;
            }
        };
        combine(
            self.p.as_mut_slice(),
            k1.p.as_slice(),
            k2.p.as_slice(),
            k3.p.as_slice(),
            k4.p.as_slice(),
        );
        combine(
            self.xhat.as_mut_slice(),
            k1.x.as_slice(),
            k2.x.as_slice(),
            k3.x.as_slice(),
            k4.x.as_slice(),
        );
        self.rho += (k1.r + 2.0 * (k2.r + k3.r) + k4.r) * c;
        symmetrize(&mut self.p);
    }

    /// Applies the corrected jump of docs/estimator.md section 2 for one sample.
    pub fn jump(&mut self, terms: &JumpTerms<N>, w: &mut SveWork<N>) {
        if !self.verifiable {
            return;
        }
        if !self.solve_jump(terms, w) {
            self.escape();
            return;
        }
        // x_plus = xhat + delta.
        w.tx.gemv(1.0, &w.m_minus, &w.stage_x, 0.0);
        let overshoot = w.stage_x.dot(&w.tx);
        self.xhat += &w.stage_x;
        w.tx.gemv(1.0, &terms.h_mat, &self.xhat, 0.0);
        let q = self.xhat.dot(&w.tx) - 2.0 * self.xhat.dot(&terms.h_vec) + terms.c;
        self.rho -= overshoot + q;
        self.p.copy_from(&w.stage_p);
        if !self.p_is_sound() || !self.rho.is_finite() {
            self.escape();
        }
    }

    /// The drop of rho that the quadratic q of `terms` alone would cause at
    /// a jump: min over x of (x - xhat)'M(x - xhat) + q(x), which is
    /// q(xhat) - g'(M + H)^-1 g with g = h - H xhat. For a measurement's
    /// terms it is the innovation energy e'(W^-1 + C P C')^-1 e (the exact
    /// jump of docs/estimator.md section 2 with Kd = 0). `None` once P has
    /// escaped or the inverses fail.
    pub fn jump_drop(&self, terms: &JumpTerms<N>, w: &mut SveWork<N>) -> Option<f64> {
        if !self.verifiable || !self.solve_jump(terms, w) {
            return None;
        }
        let g_term = w.tx.dot(&w.stage_x);
        w.tx.gemv(1.0, &terms.h_mat, &self.xhat, 0.0);
        let q = self.xhat.dot(&w.tx) - 2.0 * self.xhat.dot(&terms.h_vec) + terms.c;
        let drop = q - g_term;
        drop.is_finite().then_some(drop)
    }

    /// The linear algebra a jump of `terms` starts with, shared by
    /// [`Sve::jump`] and [`Sve::jump_drop`]: M(t_j-) = P^-1 into
    /// `w.m_minus`, P(t_j) = (M(t_j-) + H)^-1 into `w.stage_p`, g = h - H xhat
    /// into `w.tx` and delta = P(t_j) g into `w.stage_x`. False when an
    /// inverse fails.
    fn solve_jump(&self, terms: &JumpTerms<N>, w: &mut SveWork<N>) -> bool {
        if !spd_inverse_into(&self.p, &mut w.m_minus, &mut w.chol) {
            return false;
        }
        w.tmp.copy_from(&w.m_minus);
        w.tmp += &terms.h_mat;
        if !spd_inverse_into(&w.tmp, &mut w.stage_p, &mut w.chol) {
            return false;
        }
        w.tx.copy_from(&terms.h_vec);
        w.tx.gemv(-1.0, &terms.h_mat, &self.xhat, 1.0);
        w.stage_x.gemv(1.0, &w.stage_p, &w.tx, 0.0);
        true
    }

    fn p_is_sound(&self) -> bool {
        let norm = self.p.norm();
        norm.is_finite() && norm < ESCAPE_NORM && self.xhat.iter().all(|v| v.is_finite())
    }

    /// Marks the set as unbounded for ever after.
    fn escape(&mut self) {
        self.verifiable = false;
    }
}

/// One stage of RK4: dP, dxhat, drho.
#[derive(Clone, Debug)]
struct Slope<N: Dim>
where
    DefaultAllocator: Allocator<N, N> + Allocator<N>,
{
    p: OMatrix<f64, N, N>,
    x: OVector<f64, N>,
    r: f64,
}

/// The SVE's scratch space: the RK4 stages and the jump's inverses, sized
/// once for the dimension, so that neither the flow nor the jump allocates.
#[derive(Clone, Debug)]
pub struct SveWork<N: Dim>
where
    DefaultAllocator: Allocator<N, N> + Allocator<N>,
{
    k: [Slope<N>; 4],
    stage_p: OMatrix<f64, N, N>,
    stage_x: OVector<f64, N>,
    tmp: OMatrix<f64, N, N>,
    tx: OVector<f64, N>,
    m_minus: OMatrix<f64, N, N>,
    /// The Cholesky factorisations' storage (taken and given back).
    chol: Option<OMatrix<f64, N, N>>,
}

impl<N: Dim> SveWork<N>
where
    DefaultAllocator: Allocator<N, N> + Allocator<N>,
{
    /// Scratch space for SVEs of the dimension of `like`.
    pub fn for_sve(like: &Sve<N>) -> Self {
        let (nd, _) = like.p.shape_generic();
        let mat = || OMatrix::<f64, N, N>::zeros_generic(nd, nd);
        let vec = || OVector::<f64, N>::zeros_generic(nd, nalgebra::U1);
        let slope = || Slope {
            p: mat(),
            x: vec(),
            r: 0.0,
        };
        Self {
            k: [slope(), slope(), slope(), slope()],
            stage_p: mat(),
            stage_x: vec(),
            tmp: mat(),
            tx: vec(),
            m_minus: mat(),
            chol: Some(mat()),
        }
    }
}

/// The RK4 stage state: (sp, sx) = (P, xhat) + c k.
fn stage<N: Dim>(
    sp: &mut OMatrix<f64, N, N>,
    sx: &mut OVector<f64, N>,
    sve: &Sve<N>,
    k: &Slope<N>,
    c: f64,
) where
    DefaultAllocator: Allocator<N, N> + Allocator<N>,
{
    sp.zip_zip_apply(&sve.p, &k.p, |s, a, b| *s = a + b * c);
    sx.zip_zip_apply(&sve.xhat, &k.x, |s, a, b| *s = a + b * c);
}

/// Right-hand side of (8), (10) and (12) with the forgetting terms of
/// section 7, into `out` (returning drho): P' = AP + PA' + S + P T P + lambda P,
/// xhat' = A xhat + P(T xhat + K'Gu) + B2 u,
/// rho' = |K xhat + G u|^2 - lambda rho = xhat'T xhat + 2 xhat'K'Gu + |Gu|^2 - lambda rho.
#[allow(clippy::too_many_arguments)]
fn derivative<N: Dim>(
    params: &SveParams<N>,
    input: &IntervalInput<N>,
    p: &OMatrix<f64, N, N>,
    x: &OVector<f64, N>,
    rho: f64,
    out: &mut Slope<N>,
    tmp: &mut OMatrix<f64, N, N>,
    tx: &mut OVector<f64, N>,
) -> f64
where
    DefaultAllocator: Allocator<N, N> + Allocator<N>,
{
    // dP = A P + (A P)' + S + (P T) P.
    tmp.gemm(1.0, &params.a, p, 0.0);
    out.p.copy_from(&params.s);
    out.p += &*tmp;
    let n = p.nrows();
    for j in 0..n {
        for i in 0..n {
            out.p[(i, j)] += tmp[(j, i)];
        }
    }
    tmp.gemm(1.0, p, &params.t, 0.0);
    out.p.gemm(1.0, tmp, p, 1.0);
    // dx = A x + P (T x + K'G u) + B2 u; drho = x'T x + 2 x'K'G u + |G u|^2.
    tx.gemv(1.0, &params.t, x, 0.0);
    let mut dr = x.dot(tx) + 2.0 * x.dot(&input.kg) + input.gg;
    *tx += &input.kg;
    out.x.copy_from(&input.b);
    out.x.gemv(1.0, &params.a, x, 1.0);
    out.x.gemv(1.0, p, tx, 1.0);
    if params.lambda != 0.0 {
        let l = params.lambda;
        out.p.zip_apply(p, |d, v| *d += l * v);
        dr -= l * rho;
    }
    dr
}

/// Replaces a square matrix by its symmetric part.
pub fn symmetrize<N: Dim>(m: &mut OMatrix<f64, N, N>)
where
    DefaultAllocator: Allocator<N, N>,
{
    let n = m.nrows();
    for i in 0..n {
        for j in (i + 1)..n {
            let v = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
}

/// True when the symmetric matrix is finite and positive definite (Cholesky succeeds).
pub fn is_positive_definite<N: Dim>(m: &OMatrix<f64, N, N>) -> bool
where
    DefaultAllocator: Allocator<N, N>,
{
    m.iter().all(|v| v.is_finite()) && m.clone().cholesky().is_some()
}

/// `out` = m^-1 for a symmetric positive definite m, through the Cholesky
/// factor built in `chol`'s storage (taken and given back: no allocation
/// unless the factorisation fails); false when m is not one.
fn spd_inverse_into<N: Dim>(
    m: &OMatrix<f64, N, N>,
    out: &mut OMatrix<f64, N, N>,
    chol: &mut Option<OMatrix<f64, N, N>>,
) -> bool
where
    DefaultAllocator: Allocator<N, N>,
{
    if !m.iter().all(|v| v.is_finite()) {
        return false;
    }
    let (nd, _) = m.shape_generic();
    let mut buf = chol
        .take()
        .unwrap_or_else(|| OMatrix::zeros_generic(nd, nd));
    buf.copy_from(m);
    let Some(c) = buf.cholesky() else {
        *chol = Some(OMatrix::zeros_generic(nd, nd));
        return false;
    };
    out.fill_with_identity();
    c.solve_mut(out);
    *chol = Some(c.unpack_dirty());
    symmetrize(out);
    true
}

/// Inverse of a symmetric positive definite matrix, or None when it is not one.
pub fn spd_inverse<N: Dim>(m: &OMatrix<f64, N, N>) -> Option<OMatrix<f64, N, N>>
where
    DefaultAllocator: Allocator<N, N>,
{
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    let mut inv = m.clone().cholesky()?.inverse();
    symmetrize(&mut inv);
    Some(inv)
}
