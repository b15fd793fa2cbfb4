//! Exact zero-order-hold discretisation with Van Loan's process-noise
//! covariance (docs/estimator.md section 3), and a small cache keyed by the
//! sample interval. Generic over nalgebra's dimensions: the HTS bank's are
//! fixed (`U2`, `U1`), a parametric model's dynamic.

use nalgebra::allocator::Allocator;
use nalgebra::{DMatrix, DefaultAllocator, Dim, OMatrix, SMatrix};

/// One hypothesis discretised over an interval dt.
#[derive(Clone, Debug, PartialEq)]
pub struct Discrete<N: Dim, M: Dim>
where
    DefaultAllocator: Allocator<N, N> + Allocator<N, M>,
{
    /// Phi = exp(A dt).
    pub phi: OMatrix<f64, N, N>,
    /// Gamma = int_0^dt exp(A s) ds B2.
    pub gamma: OMatrix<f64, N, M>,
    /// Qd = int_0^dt exp(A s) B1 W B1' exp(A' s) ds.
    pub qd: OMatrix<f64, N, N>,
}

/// Largest Frobenius norm of a matrix handed to nalgebra's `exp`: its
/// scaling and squaring needs the 10th power finite (beyond, the squaring
/// count overflows to u64::MAX and `exp` never returns), and an exponential
/// that large has overflowed anyway.
const MAX_EXP_NORM: f64 = 1e30;

/// Largest augmented matrix (N + M or 2 N) exponentiated with stack-allocated
/// fixed-size matrices; larger ones go through `DMatrix`. Fixed sizes are
/// about four times faster (the HTS bank's 3 x 3 and 4 x 4: 0.30 and 0.45 us
/// against 1.2 and 1.5), which is what a sample with a new interval costs
/// once per hypothesis.
const MAX_STACK: usize = 6;

/// exp of the k x k column-major matrix `m` into `out`, or all NaN when `m`
/// is too large for its exponential to be represented.
fn exp_into(k: usize, m: &[f64], out: &mut [f64]) {
    if !representable(m) {
        out.fill(f64::NAN);
        return;
    }
    macro_rules! on_stack {
        ($($k:literal)*) => {
            match k {
                $($k => out.copy_from_slice(
                    SMatrix::<f64, $k, $k>::from_column_slice(m).exp().as_slice(),
                ),)*
                _ => out.copy_from_slice(DMatrix::from_column_slice(k, k, m).exp().as_slice()),
            }
        };
    }
    on_stack!(1 2 3 4 5 6);
}

/// A square matrix of side k <= MAX_STACK in a stack buffer, column-major.
struct Square {
    k: usize,
    data: [f64; MAX_STACK * MAX_STACK],
}

impl Square {
    fn zeros(k: usize) -> Self {
        Self {
            k,
            data: [0.0; MAX_STACK * MAX_STACK],
        }
    }

    fn set(&mut self, row: usize, col: usize, v: f64) {
        self.data[col * self.k + row] = v;
    }

    fn get(&self, row: usize, col: usize) -> f64 {
        self.data[col * self.k + row]
    }

    fn exp(&self) -> Self {
        let n = self.k * self.k;
        let mut out = Self::zeros(self.k);
        exp_into(self.k, &self.data[..n], &mut out.data[..n]);
        out
    }
}

/// Discretises x' = A x + B2 u + B1 w, E[w w'] = W delta, over `dt`.
/// `bwb` is B1 W B1'. Phi and Gamma come from exp([[A, B2], [0, 0]] dt);
/// Qd from Van Loan: exp([[-A, BWB'], [0, A']] dt) = [[., F12], [0, F22]],
/// Phi = F22', Qd = F22' F12. An interval whose exponentials cannot be
/// represented (|A dt| or |B1 W B1' dt| above 1e30) gives NaN matrices.
pub fn zoh<N: Dim, M: Dim>(
    a: &OMatrix<f64, N, N>,
    b2: &OMatrix<f64, N, M>,
    bwb: &OMatrix<f64, N, N>,
    dt: f64,
) -> Discrete<N, M>
where
    DefaultAllocator: Allocator<N, N> + Allocator<N, M>,
{
    let (nd, md) = b2.shape_generic();
    let (n, m) = (nd.value(), md.value());
    if n + m > MAX_STACK || 2 * n > MAX_STACK {
        return zoh_dynamic(a, b2, bwb, dt);
    }
    let mut ab = Square::zeros(n + m);
    let mut vl = Square::zeros(2 * n);
    for j in 0..n {
        for i in 0..n {
            ab.set(i, j, a[(i, j)] * dt);
            vl.set(i, j, -a[(i, j)] * dt);
            vl.set(i, n + j, bwb[(i, j)] * dt);
            vl.set(n + i, n + j, a[(j, i)] * dt);
        }
    }
    for j in 0..m {
        for i in 0..n {
            ab.set(i, n + j, b2[(i, j)] * dt);
        }
    }
    let e = ab.exp();
    let f = vl.exp();
    let phi = OMatrix::from_fn_generic(nd, nd, |i, j| e.get(i, j));
    let gamma = OMatrix::from_fn_generic(nd, md, |i, j| e.get(i, n + j));
    let f12 = OMatrix::<f64, N, N>::from_fn_generic(nd, nd, |i, j| f.get(i, n + j));
    let f22 = OMatrix::<f64, N, N>::from_fn_generic(nd, nd, |i, j| f.get(n + i, n + j));
    let qd = symmetric_part(f22.transpose() * f12);
    Discrete { phi, gamma, qd }
}

/// [`zoh`] through heap-allocated matrices, for augmented sizes beyond
/// `MAX_STACK` (and the reference the stack path is tested against).
pub fn zoh_dynamic<N: Dim, M: Dim>(
    a: &OMatrix<f64, N, N>,
    b2: &OMatrix<f64, N, M>,
    bwb: &OMatrix<f64, N, N>,
    dt: f64,
) -> Discrete<N, M>
where
    DefaultAllocator: Allocator<N, N> + Allocator<N, M>,
{
    let (nd, md) = b2.shape_generic();
    let (n, m) = (nd.value(), md.value());
    let mut ab = DMatrix::<f64>::zeros(n + m, n + m);
    let mut vl = DMatrix::<f64>::zeros(2 * n, 2 * n);
    for j in 0..n {
        for i in 0..n {
            ab[(i, j)] = a[(i, j)] * dt;
            vl[(i, j)] = -a[(i, j)] * dt;
            vl[(i, n + j)] = bwb[(i, j)] * dt;
            vl[(n + i, n + j)] = a[(j, i)] * dt;
        }
    }
    for j in 0..m {
        for i in 0..n {
            ab[(i, n + j)] = b2[(i, j)] * dt;
        }
    }
    let e = exp_or_nan(ab);
    let phi = OMatrix::from_fn_generic(nd, nd, |i, j| e[(i, j)]);
    let gamma = OMatrix::from_fn_generic(nd, md, |i, j| e[(i, n + j)]);
    let f = exp_or_nan(vl);
    let f12 = OMatrix::<f64, N, N>::from_fn_generic(nd, nd, |i, j| f[(i, n + j)]);
    let f22 = OMatrix::<f64, N, N>::from_fn_generic(nd, nd, |i, j| f[(n + i, n + j)]);
    let qd = symmetric_part(f22.transpose() * f12);
    Discrete { phi, gamma, qd }
}

/// (X + X') / 2.
fn symmetric_part<N: Dim>(x: OMatrix<f64, N, N>) -> OMatrix<f64, N, N>
where
    DefaultAllocator: Allocator<N, N>,
{
    (&x + x.transpose()) * 0.5
}

/// True when the matrix with entries `m` has a representable exponential:
/// its Frobenius norm is at most `MAX_EXP_NORM` (a NaN norm is not).
fn representable(m: &[f64]) -> bool {
    m.iter().map(|x| x * x).sum::<f64>().sqrt() <= MAX_EXP_NORM
}

/// exp(m), or all NaN when m is too large for it to be represented.
fn exp_or_nan(m: DMatrix<f64>) -> DMatrix<f64> {
    if representable(m.as_slice()) {
        m.exp()
    } else {
        DMatrix::from_element(m.nrows(), m.ncols(), f64::NAN)
    }
}

/// Largest |A|_F |delta| for which [`zoh_extend`] derives an interval from a
/// cached one: the Taylor series below then converge to rounding within
/// `TAYLOR_TERMS` terms ((2 |A delta|)^13 / 13! < 1e-18).
pub const EXTEND_MAX_A_DELTA: f64 = 0.1;

/// Smallest |delta| / dt0 for which an interval is derived from a cached one
/// rather than computed and cached itself. Intervals that differ only by the
/// rounding of `t_j - t_{j-1}` (1e-16 relative) mostly share a cache key
/// ([`interval_key`]), but those that straddle a rounding boundary do not:
/// cached, they cost one discretisation once, where deriving them would cost
/// an extension on every sample.
pub const EXTEND_MIN_RELATIVE: f64 = 1e-9;

/// Terms of the Taylor series in [`zoh_extend`].
const TAYLOR_TERMS: usize = 13;

/// The discretisation over `dt0 + delta` from the one over `dt0`, by the
/// semigroup identities of the zero-order hold (exact, for either sign of
/// delta): Phi = Phi_d Phi_0, Gamma = Phi_d Gamma_0 + Gamma_d,
/// Qd = Phi_d Qd_0 Phi_d' + Qd_d, where the delta terms are Taylor series:
/// Phi_d = sum (A delta)^k / k!, Gamma_d = sum A^k delta^(k+1) / (k+1)! B2,
/// Qd_d = sum delta^(k+1) / (k+1)! L^k(B1 W B1'), L(X) = A X + X A'.
/// For |A| |delta| <= [`EXTEND_MAX_A_DELTA`] this agrees with [`zoh`] over
/// dt0 + delta to rounding, at a fraction of its cost: time stamps that
/// jitter make every interval new, and each is then a small step from one
/// already cached.
pub fn zoh_extend<N: Dim, M: Dim>(
    base: &Discrete<N, M>,
    a: &OMatrix<f64, N, N>,
    b2: &OMatrix<f64, N, M>,
    bwb: &OMatrix<f64, N, N>,
    delta: f64,
) -> Discrete<N, M>
where
    DefaultAllocator: Allocator<N, N> + Allocator<N, M>,
{
    let nd = a.shape_generic().0;
    let eye = OMatrix::<f64, N, N>::identity_generic(nd, nd);
    let mut phi_d = eye.clone();
    // int_0^delta exp(A s) ds, whose product with B2 is Gamma_d.
    let mut int_d = &eye * delta;
    let mut qd_d = bwb * delta;
    // (A delta)^k / k! and L^k(BWB) delta^(k+1) / (k+1)!.
    let mut power = eye;
    let mut lyap = bwb * delta;
    for k in 1..TAYLOR_TERMS {
        let kf = k as f64;
        power = a * power * (delta / kf);
        phi_d += &power;
        int_d += &power * (delta / (kf + 1.0));
        lyap = (a * &lyap + &lyap * a.transpose()) * (delta / (kf + 1.0));
        qd_d += &lyap;
    }
    let phi = &phi_d * &base.phi;
    let gamma = &phi_d * &base.gamma + int_d * b2;
    let qd = symmetric_part(&phi_d * &base.qd * phi_d.transpose() + qd_d);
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

    /// The value for `dt`, computed by `make` on a miss. `make` is handed the
    /// value it evicts, if the cache is full, so that its storage can be
    /// reused: with intervals that never repeat (jittered time stamps), a miss
    /// on every sample then allocates nothing.
    pub fn get_or_insert_with(&mut self, dt: f64, make: impl FnOnce(Option<V>) -> V) -> &V {
        if !self.promote(dt) {
            let evicted = if self.entries.len() == self.capacity {
                self.entries.pop().map(|(_, v)| v)
            } else {
                None
            };
            self.entries.insert(0, (interval_key(dt), make(evicted)));
        }
        &self.entries[0].1
    }

    /// True if `dt` is held, and then its value is made the most recent.
    pub fn promote(&mut self, dt: f64) -> bool {
        let key = interval_key(dt);
        match self.entries.iter().position(|(k, _)| *k == key) {
            Some(pos) => {
                self.entries[..=pos].rotate_right(1);
                true
            }
            None => false,
        }
    }

    /// The most recently used value.
    pub fn front(&self) -> Option<&V> {
        self.entries.first().map(|(_, v)| v)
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs().max(1e-300)
    }

    /// x' = a x + b u + w, E[w w'] = q: Phi = e^(a dt),
    /// Gamma = b (e^(a dt) - 1) / a, Qd = q (e^(2 a dt) - 1) / (2 a).
    #[test]
    fn a_scalar_system_matches_its_closed_form() {
        for (a, b, q, dt) in [
            (-0.7, 2.0, 0.3, 0.05),
            (3.1, -0.4, 2.0, 0.01),
            (-40.0, 1.0, 1.0, 0.2),
        ] {
            let d = zoh(
                &SMatrix::<f64, 1, 1>::new(a),
                &SMatrix::<f64, 1, 1>::new(b),
                &SMatrix::<f64, 1, 1>::new(q),
                dt,
            );
            let e = (a * dt).exp();
            assert!(rel(d.phi[0], e) < 1e-14, "{a}: phi {} vs {e}", d.phi[0]);
            let gamma = b * (e - 1.0) / a;
            assert!(
                rel(d.gamma[0], gamma) < 1e-13,
                "{a}: gamma {} vs {gamma}",
                d.gamma[0]
            );
            let qd = q * ((2.0 * a * dt).exp() - 1.0) / (2.0 * a);
            assert!(rel(d.qd[0], qd) < 1e-13, "{a}: qd {} vs {qd}", d.qd[0]);
        }
    }

    #[test]
    fn an_unrepresentable_interval_is_nan_on_the_stack_path_too() {
        let d = zoh(
            &SMatrix::<f64, 2, 2>::new(0.0, 1.0, 30.0, -0.1),
            &SMatrix::<f64, 2, 1>::new(0.0, 1.0),
            &SMatrix::<f64, 2, 2>::identity(),
            1e46,
        );
        assert!(
            d.phi
                .iter()
                .chain(d.gamma.iter())
                .chain(d.qd.iter())
                .all(|x| x.is_nan())
        );
    }

    fn matrix<const R: usize, const C: usize>(v: &[f64]) -> SMatrix<f64, R, C> {
        SMatrix::from_column_slice(&v[..R * C])
    }

    fn close<const R: usize, const C: usize>(
        x: &SMatrix<f64, R, C>,
        y: &SMatrix<f64, R, C>,
    ) -> bool {
        (x - y).norm() <= 1e-12 * (1.0 + y.norm())
    }

    /// A (2 x 2), B2 (2 x 1) and B1 W B1' = L L' (2 x 2, L from the next
    /// four) of an HTS-sized system from the first ten entries of `v`.
    fn hts_sized(v: &[f64]) -> (SMatrix<f64, 2, 2>, SMatrix<f64, 2, 1>, SMatrix<f64, 2, 2>) {
        let l: SMatrix<f64, 2, 2> = matrix(&v[6..10]);
        (matrix(&v[..4]), matrix(&v[4..6]), l * l.transpose())
    }

    proptest! {
        /// Extending a cached interval by delta gives the direct
        /// discretisation of the longer (or shorter) one.
        #[test]
        fn an_extended_interval_agrees_with_its_direct_discretisation(
            v in prop::collection::vec(-3.0..3.0f64, 4 + 2 + 4),
            dt0 in 1e-3..0.2f64,
            share in -1.0..1.0f64,
        ) {
            let (a, b2, bwb) = hts_sized(&v);
            let delta = (share * EXTEND_MAX_A_DELTA / a.norm().max(1e-9)).max(-0.9 * dt0);
            let base = zoh(&a, &b2, &bwb, dt0);
            let x = zoh_extend(&base, &a, &b2, &bwb, delta);
            let d = zoh(&a, &b2, &bwb, dt0 + delta);
            prop_assert!(close(&x.phi, &d.phi), "phi {} vs {}", x.phi, d.phi);
            prop_assert!(close(&x.gamma, &d.gamma), "gamma {} vs {}", x.gamma, d.gamma);
            prop_assert!(close(&x.qd, &d.qd), "qd {} vs {}", x.qd, d.qd);
        }
    }

    #[test]
    fn the_cache_keeps_the_most_recent_intervals_and_hands_back_what_it_evicts() {
        let mut cache = IntervalCache::new(2);
        let mut made = Vec::new();
        let mut get = |cache: &mut IntervalCache<f64>, dt: f64| {
            *cache.get_or_insert_with(dt, |evicted| {
                made.push((dt, evicted));
                dt * 10.0
            })
        };
        assert_eq!(get(&mut cache, 0.01), 0.1);
        assert_eq!(get(&mut cache, 0.02), 0.2);
        // 0.03 - 0.02 is 0.009999999999999998: the same interval.
        assert_eq!(get(&mut cache, 0.03 - 0.02), 0.1);
        assert_eq!(get(&mut cache, 0.05), 0.5);
        assert_eq!(cache.values().copied().collect::<Vec<_>>(), [0.5, 0.1]);
        assert_eq!(made, [(0.01, None), (0.02, None), (0.05, Some(0.2))]);
    }

    proptest! {
        /// The stack path and the heap path compute the same discretisation
        /// (the same algorithm: they may differ only by rounding).
        #[test]
        fn the_stack_path_agrees_with_the_heap_path(
            v in prop::collection::vec(-3.0..3.0f64, 9 + 6 + 9),
            dt in 1e-4..0.5f64,
        ) {
            let a: SMatrix<f64, 3, 3> = matrix(&v[..9]);
            let b2: SMatrix<f64, 3, 2> = matrix(&v[9..15]);
            let l: SMatrix<f64, 3, 3> = matrix(&v[15..]);
            let bwb = l * l.transpose();
            let s = zoh(&a, &b2, &bwb, dt);
            let h = zoh_dynamic(&a, &b2, &bwb, dt);
            prop_assert!(close(&s.phi, &h.phi), "phi {} vs {}", s.phi, h.phi);
            prop_assert!(close(&s.gamma, &h.gamma), "gamma {} vs {}", s.gamma, h.gamma);
            prop_assert!(close(&s.qd, &h.qd), "qd {} vs {}", s.qd, h.qd);
            prop_assert!(s.qd == s.qd.transpose());
            // The HTS bank's size.
            let (a, b2, bwb) = hts_sized(&v);
            let s = zoh(&a, &b2, &bwb, dt);
            let h = zoh_dynamic(&a, &b2, &bwb, dt);
            prop_assert!(close(&s.phi, &h.phi) && close(&s.gamma, &h.gamma) && close(&s.qd, &h.qd));
        }
    }
}
