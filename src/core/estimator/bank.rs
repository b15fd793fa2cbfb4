//! A parametric model's MMAE bank, on fixed-size state matrices where the
//! state is small: the filters' covariances are n x n, and their products
//! are the bank's cost, so n = 1..=6 states run as `Mmae<Const<n>, Dyn, Dyn>`
//! (controls and outputs stay dynamic: their products are vectors); larger
//! systems as `Mmae<Dyn, Dyn, Dyn>`. One bank type to the estimator.

use nalgebra::{Const, DMatrix, DVector, Dyn, OMatrix, U1};

use crate::core::mmae::{Hypothesis, Mmae, MmaeConfig, MmaeState, Observation};

/// The bank, by state dimension.
#[derive(Clone, Debug)]
pub enum Bank {
    /// n = 1.
    N1(Mmae<Const<1>, Dyn, Dyn>),
    /// n = 2.
    N2(Mmae<Const<2>, Dyn, Dyn>),
    /// n = 3.
    N3(Mmae<Const<3>, Dyn, Dyn>),
    /// n = 4.
    N4(Mmae<Const<4>, Dyn, Dyn>),
    /// n = 5.
    N5(Mmae<Const<5>, Dyn, Dyn>),
    /// n = 6.
    N6(Mmae<Const<6>, Dyn, Dyn>),
    /// Any n.
    Any(Mmae<Dyn, Dyn, Dyn>),
}

/// `$body` with `$bank` bound to the variant's bank, whatever its size.
macro_rules! each {
    ($self:expr, $bank:ident => $body:expr) => {
        match $self {
            Bank::N1($bank) => $body,
            Bank::N2($bank) => $body,
            Bank::N3($bank) => $body,
            Bank::N4($bank) => $body,
            Bank::N5($bank) => $body,
            Bank::N6($bank) => $body,
            Bank::Any($bank) => $body,
        }
    };
}

/// The bank of `hypotheses` (A_i, B2_i) with output C, B1 W B1' and V.
pub struct BankSpec<'a> {
    /// (A_i, B2_i) per grid point.
    pub hypotheses: Vec<(DMatrix<f64>, DMatrix<f64>)>,
    /// C.
    pub c: &'a DMatrix<f64>,
    /// B1 W B1'.
    pub bwb: DMatrix<f64>,
    /// V.
    pub v: &'a DMatrix<f64>,
    /// The probability floor.
    pub floor: f64,
    /// x0 and P0 of every filter.
    pub x0: &'a DVector<f64>,
    /// P0.
    pub p0: &'a DMatrix<f64>,
    /// Prior probabilities; `None` = uniform.
    pub prior: Option<&'a [f64]>,
}

fn fixed<const N: usize>(spec: &BankSpec) -> Mmae<Const<N>, Dyn, Dyn> {
    let square =
        |m: &DMatrix<f64>| OMatrix::<f64, Const<N>, Const<N>>::from_column_slice(m.as_slice());
    let hyps = spec
        .hypotheses
        .iter()
        .map(|(a, b2)| Hypothesis {
            a: square(a),
            b2: OMatrix::from_column_slice_generic(Const::<N>, Dyn(b2.ncols()), b2.as_slice()),
        })
        .collect();
    let config = MmaeConfig {
        c: OMatrix::from_column_slice_generic(Dyn(spec.c.nrows()), Const::<N>, spec.c.as_slice()),
        bwb: square(&spec.bwb),
        v: spec.v.clone(),
        probability_floor: spec.floor,
    };
    let x0 = OMatrix::from_column_slice_generic(Const::<N>, U1, spec.x0.as_slice());
    let bank = Mmae::new(hyps, config, x0, square(spec.p0));
    match spec.prior {
        Some(p) => bank.with_prior(p),
        None => bank,
    }
}

impl Bank {
    /// A bank with the spec's prior probabilities, every filter at (x0, P0).
    pub fn new(spec: &BankSpec) -> Self {
        match spec.x0.len() {
            1 => Bank::N1(fixed::<1>(spec)),
            2 => Bank::N2(fixed::<2>(spec)),
            3 => Bank::N3(fixed::<3>(spec)),
            4 => Bank::N4(fixed::<4>(spec)),
            5 => Bank::N5(fixed::<5>(spec)),
            6 => Bank::N6(fixed::<6>(spec)),
            _ => {
                let hyps = spec
                    .hypotheses
                    .iter()
                    .map(|(a, b2)| Hypothesis {
                        a: a.clone(),
                        b2: b2.clone(),
                    })
                    .collect();
                let config = MmaeConfig {
                    c: spec.c.clone(),
                    bwb: spec.bwb.clone(),
                    v: spec.v.clone(),
                    probability_floor: spec.floor,
                };
                let bank = Mmae::new(hyps, config, spec.x0.clone(), spec.p0.clone());
                Bank::Any(match spec.prior {
                    Some(p) => bank.with_prior(p),
                    None => bank,
                })
            }
        }
    }

    /// One sample (see [`Mmae::step`]): the discretisations it computed.
    pub fn step(&mut self, dt: f64, u: &DVector<f64>, obs: Option<&Observation<Dyn>>) -> u32 {
        each!(self, b => b.step(dt, u, obs))
    }

    /// Number of filters.
    pub fn len(&self) -> usize {
        self.probabilities().len()
    }

    /// True for a bank without filters (never: a grid has 2 points or more).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Posterior probabilities.
    pub fn probabilities(&self) -> &[f64] {
        each!(self, b => b.probabilities())
    }

    /// Each filter's log-likelihood of the last sample (see
    /// [`Mmae::log_likelihoods`]).
    pub fn log_likelihoods(&self) -> Option<&[f64]> {
        each!(self, b => b.log_likelihoods())
    }

    /// The mixture mean.
    pub fn mean(&self) -> &[f64] {
        each!(self, b => b.mean().as_slice())
    }

    /// The mixture covariance, column-major.
    pub fn covariance(&self) -> &[f64] {
        each!(self, b => b.covariance().as_slice())
    }

    /// The bank's state as plain data.
    pub fn state(&self) -> MmaeState {
        each!(self, b => b.state())
    }

    /// Sets the bank to `state` (see [`Mmae::set_state`]).
    pub fn set_state(&mut self, state: &MmaeState) -> Result<(), String> {
        each!(self, b => b.set_state(state))
    }
}
