//! Exact zero-order-hold discretisation with Van Loan's process-noise
//! covariance (ESTIMATOR.md section 3), and a small cache keyed by the
//! sample interval.

use nalgebra::{DMatrix, SMatrix};

/// One hypothesis discretised over an interval dt.
#[derive(Clone, Debug, PartialEq)]
pub struct Discrete<const N: usize, const M: usize> {
    /// Phi = exp(A dt).
    pub phi: SMatrix<f64, N, N>,
    /// Gamma = int_0^dt exp(A s) ds B2.
    pub gamma: SMatrix<f64, N, M>,
    /// Qd = int_0^dt exp(A s) B1 W B1' exp(A' s) ds.
    pub qd: SMatrix<f64, N, N>,
}

/// Largest Frobenius norm of a matrix handed to nalgebra's `exp`: its
/// scaling and squaring needs the 10th power finite (beyond, the squaring
/// count overflows to u64::MAX and `exp` never returns), and an exponential
/// that large has overflowed anyway.
const MAX_EXP_NORM: f64 = 1e30;

/// exp(m), or all NaN when m is too large for it to be represented.
fn exp_or_nan(m: DMatrix<f64>) -> DMatrix<f64> {
    if m.norm() <= MAX_EXP_NORM {
        m.exp()
    } else {
        DMatrix::from_element(m.nrows(), m.ncols(), f64::NAN)
    }
}

/// Discretises x' = A x + B2 u + B1 w, E[w w'] = W delta, over `dt`.
/// `bwb` is B1 W B1'. Phi and Gamma come from exp([[A, B2], [0, 0]] dt);
/// Qd from Van Loan: exp([[-A, BWB'], [0, A']] dt) = [[., F12], [0, F22]],
/// Phi = F22', Qd = F22' F12. An interval whose exponentials cannot be
/// represented (|A dt| or |B1 W B1' dt| above 1e30) gives NaN matrices.
pub fn zoh<const N: usize, const M: usize>(
    a: &SMatrix<f64, N, N>,
    b2: &SMatrix<f64, N, M>,
    bwb: &SMatrix<f64, N, N>,
    dt: f64,
) -> Discrete<N, M> {
    let mut ab = DMatrix::<f64>::zeros(N + M, N + M);
    ab.view_mut((0, 0), (N, N)).copy_from(&(a * dt));
    ab.view_mut((0, N), (N, M)).copy_from(&(b2 * dt));
    let e = exp_or_nan(ab);
    let phi: SMatrix<f64, N, N> = e.fixed_view::<N, N>(0, 0).into_owned();
    let gamma: SMatrix<f64, N, M> = e.fixed_view::<N, M>(0, N).into_owned();

    let mut vl = DMatrix::<f64>::zeros(2 * N, 2 * N);
    vl.view_mut((0, 0), (N, N)).copy_from(&(-a * dt));
    vl.view_mut((0, N), (N, N)).copy_from(&(bwb * dt));
    vl.view_mut((N, N), (N, N)).copy_from(&(a.transpose() * dt));
    let f = exp_or_nan(vl);
    let f12: SMatrix<f64, N, N> = f.fixed_view::<N, N>(0, N).into_owned();
    let f22: SMatrix<f64, N, N> = f.fixed_view::<N, N>(N, N).into_owned();
    let mut qd = f22.transpose() * f12;
    qd = (qd + qd.transpose()) * 0.5;
    Discrete { phi, gamma, qd }
}

/// Cache key for an interval: dt rounded to 40 significant bits, so that
/// intervals that differ only by the rounding of `t_j - t_{j-1}` share one
/// discretisation (relative difference below 1e-12).
pub fn interval_key(dt: f64) -> u64 {
    (dt.to_bits().wrapping_add(1 << 11)) >> 12
}

/// A bounded cache of per-interval values, most recently used first.
#[derive(Clone, Debug)]
pub struct IntervalCache<V> {
    entries: Vec<(u64, V)>,
    capacity: usize,
}

impl<V> IntervalCache<V> {
    /// An empty cache holding at most `capacity` distinct intervals.
    pub fn new(capacity: usize) -> Self {
        Self {
            entries: Vec::with_capacity(capacity),
            capacity: capacity.max(1),
        }
    }

    /// The value for `dt`, computed by `make` on a miss.
    pub fn get_or_insert_with(&mut self, dt: f64, make: impl FnOnce() -> V) -> &V {
        let key = interval_key(dt);
        if let Some(pos) = self.entries.iter().position(|(k, _)| *k == key) {
            if pos != 0 {
                self.entries[..=pos].rotate_right(1);
            }
        } else {
            if self.entries.len() == self.capacity {
                self.entries.pop();
            }
            self.entries.insert(0, (key, make()));
        }
        &self.entries[0].1
    }

    /// The values held, most recently used first.
    pub fn values(&self) -> impl Iterator<Item = &V> {
        self.entries.iter().map(|(_, v)| v)
    }

    /// Number of intervals held.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// True when nothing is cached.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}
