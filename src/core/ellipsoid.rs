//! Derived outputs of the set X = {x : (x - xhat)' E^-1 (x - xhat) <= 1},
//! E = (d + rho) P: per-state bounds, semi-axes, directions and volume.

use nalgebra::DMatrix;

/// Semi-axes (descending) and their unit directions (one per row) of the
/// ellipsoid with shape matrix `e` (n x n, column-major, symmetric), and its
/// volume (area for n = 2). Negative eigenvalues (an empty set) count as 0.
pub fn axes(n: usize, e: &[f64]) -> (Vec<f64>, Vec<Vec<f64>>, f64) {
    if n == 2 {
        let (semi, dirs, volume) = axes2([e[0], e[1], e[2], e[3]]);
        return (
            semi.to_vec(),
            dirs.iter().map(|d| d.to_vec()).collect(),
            volume,
        );
    }
    let m = DMatrix::from_column_slice(n, n, e);
    let eig = m.symmetric_eigen();
    let mut pairs: Vec<(f64, Vec<f64>)> = (0..n)
        .map(|i| {
            (
                eig.eigenvalues[i],
                eig.eigenvectors.column(i).iter().copied().collect(),
            )
        })
        .collect();
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0));
    let semi: Vec<f64> = pairs.iter().map(|(l, _)| l.max(0.0).sqrt()).collect();
    let volume = unit_ball_volume(n) * semi.iter().product::<f64>();
    (semi, pairs.into_iter().map(|(_, v)| v).collect(), volume)
}

/// [`axes`] for n = 2 without allocating: the eigenpairs of [[a, b], [b, c]]
/// in closed form (`e` column-major), the larger first, and the area.
pub fn axes2(e: [f64; 4]) -> ([f64; 2], [[f64; 2]; 2], f64) {
    let (a, b, c) = (e[0], e[1], e[3]);
    let mean = 0.5 * (a + c);
    let r = (0.25 * (a - c) * (a - c) + b * b).sqrt();
    let (l1, l2) = (mean + r, mean - r);
    // Direction of the larger eigenvalue: angle phi with tan(2 phi) = 2b / (a - c).
    let phi = 0.5 * (2.0 * b).atan2(a - c);
    let (s, co) = phi.sin_cos();
    let mut pairs = [(l1, [co, s]), (l2, [-s, co])];
    // l1 >= l2 unless r is NaN: ordered as the general case orders them.
    if pairs[1].0.total_cmp(&pairs[0].0).is_gt() {
        pairs.swap(0, 1);
    }
    let semi = [pairs[0].0.max(0.0).sqrt(), pairs[1].0.max(0.0).sqrt()];
    let volume = std::f64::consts::PI * (semi[0] * semi[1]);
    (semi, [pairs[0].1, pairs[1].1], volume)
}

/// Volume of the unit ball in n dimensions, pi^(n/2) / Gamma(n/2 + 1).
pub fn unit_ball_volume(n: usize) -> f64 {
    // V_n = V_{n-2} * 2 pi / n, V_0 = 1, V_1 = 2.
    let mut v = if n.is_multiple_of(2) { 1.0 } else { 2.0 };
    let mut k = if n.is_multiple_of(2) { 2 } else { 3 };
    while k <= n {
        v *= 2.0 * std::f64::consts::PI / k as f64;
        k += 2;
    }
    v
}
