//! The set-valued state estimator (ESTIMATOR.md section 2).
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
    /// lambda, the forgetting rate of the discounted IQC (ESTIMATOR.md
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
/// function: (y - Cx)'R(y - Cx) - |Kd x + Gd u|^2 (ESTIMATOR.md section 2).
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

    /// Integrates (8), (10) and (12) over `dt` seconds with u held constant;
    /// returns the number of RK4 steps taken.
    pub fn propagate(
        &mut self,
        params: &SveParams<N>,
        input: &IntervalInput<N>,
        dt: f64,
        integrator: &Integrator,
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
            let rate = 2.0 * (params.a_norm + (&self.p * &params.t).norm()) + params.lambda;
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
            self.rk4_step(params, input, h);
            steps += 1;
            if !self.p_is_sound() {
                self.escape();
                return Ok(steps);
            }
        }
        Ok(steps)
    }

    /// One classical Runge-Kutta step of the joint ODE for (P, xhat, rho).
    fn rk4_step(&mut self, params: &SveParams<N>, input: &IntervalInput<N>, h: f64) {
        let (k1p, k1x, k1r) = derivative(params, input, &self.p, &self.xhat, self.rho);
        let p2 = &self.p + &k1p * (0.5 * h);
        let x2 = &self.xhat + &k1x * (0.5 * h);
        let (k2p, k2x, k2r) = derivative(params, input, &p2, &x2, self.rho + 0.5 * h * k1r);
        let p3 = &self.p + &k2p * (0.5 * h);
        let x3 = &self.xhat + &k2x * (0.5 * h);
        let (k3p, k3x, k3r) = derivative(params, input, &p3, &x3, self.rho + 0.5 * h * k2r);
        let p4 = &self.p + &k3p * h;
        let x4 = &self.xhat + &k3x * h;
        let (k4p, k4x, k4r) = derivative(params, input, &p4, &x4, self.rho + h * k3r);
        let w = h / 6.0;
        self.p += (k1p + (k2p + k3p) * 2.0 + k4p) * w;
        self.xhat += (k1x + (k2x + k3x) * 2.0 + k4x) * w;
        self.rho += (k1r + 2.0 * (k2r + k3r) + k4r) * w;
        symmetrize(&mut self.p);
    }

    /// Applies the corrected jump of ESTIMATOR.md section 2 for one sample.
    pub fn jump(&mut self, terms: &JumpTerms<N>) {
        if !self.verifiable {
            return;
        }
        let Some(m_minus) = spd_inverse(&self.p) else {
            self.escape();
            return;
        };
        let m_plus = &m_minus + &terms.h_mat;
        let Some(mut p_plus) = spd_inverse(&m_plus) else {
            self.escape();
            return;
        };
        symmetrize(&mut p_plus);
        let gain_rhs = &terms.h_vec - &terms.h_mat * &self.xhat;
        let delta = &p_plus * gain_rhs;
        let x_plus = &self.xhat + &delta;
        let overshoot = delta.dot(&(&m_minus * &delta));
        let q = x_plus.dot(&(&terms.h_mat * &x_plus)) - 2.0 * x_plus.dot(&terms.h_vec) + terms.c;
        self.rho -= overshoot + q;
        self.p = p_plus;
        self.xhat = x_plus;
        if !self.p_is_sound() || !self.rho.is_finite() {
            self.escape();
        }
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

/// Right-hand side of (8), (10) and (12) with the forgetting terms of
/// section 7: P' = AP + PA' + S + P T P + lambda P,
/// xhat' = A xhat + P(T xhat + K'Gu) + B2 u,
/// rho' = |K xhat + G u|^2 - lambda rho = xhat'T xhat + 2 xhat'K'Gu + |Gu|^2 - lambda rho.
fn derivative<N: Dim>(
    params: &SveParams<N>,
    input: &IntervalInput<N>,
    p: &OMatrix<f64, N, N>,
    x: &OVector<f64, N>,
    rho: f64,
) -> (OMatrix<f64, N, N>, OVector<f64, N>, f64)
where
    DefaultAllocator: Allocator<N, N> + Allocator<N>,
{
    let ap = &params.a * p;
    let pt = p * &params.t;
    let mut dp = &ap + ap.transpose() + &params.s + &pt * p;
    let tx = &params.t * x;
    let dx = &params.a * x + p * (&tx + &input.kg) + &input.b;
    let mut dr = x.dot(&tx) + 2.0 * x.dot(&input.kg) + input.gg;
    if params.lambda != 0.0 {
        dp += p * params.lambda;
        dr -= params.lambda * rho;
    }
    (dp, dx, dr)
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
