//! Derived outputs of the set X = {x : (x - xhat)' E^-1 (x - xhat) <= 1},
//! E = (d + rho) P: per-state bounds, semi-axes, directions and volume.

use nalgebra::DMatrix;

/// Semi-axes (descending) and their unit directions (one per row) of the
/// ellipsoid with shape matrix `e` (n x n, column-major, symmetric), and its
/// volume (area for n = 2). Negative eigenvalues (an empty set) count as 0.
pub fn axes(n: usize, e: &[f64]) -> (Vec<f64>, Vec<Vec<f64>>, f64) {
    let (mut pairs, volume_factor) = if n == 2 {
        (eigen2(e[0], e[1], e[3]), std::f64::consts::PI)
    } else {
        let m = DMatrix::from_column_slice(n, n, e);
        let eig = m.symmetric_eigen();
        let pairs = (0..n)
            .map(|i| {
                (
                    eig.eigenvalues[i],
                    eig.eigenvectors.column(i).iter().copied().collect(),
                )
            })
            .collect();
        (pairs, unit_ball_volume(n))
    };
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0));
    let semi: Vec<f64> = pairs.iter().map(|(l, _)| l.max(0.0).sqrt()).collect();
    let volume = volume_factor * semi.iter().product::<f64>();
    (semi, pairs.into_iter().map(|(_, v)| v).collect(), volume)
}

/// Eigenpairs of [[a, b], [b, c]] in closed form.
fn eigen2(a: f64, b: f64, c: f64) -> Vec<(f64, Vec<f64>)> {
    let mean = 0.5 * (a + c);
    let r = (0.25 * (a - c) * (a - c) + b * b).sqrt();
    let (l1, l2) = (mean + r, mean - r);
    // Direction of the larger eigenvalue: angle phi with tan(2 phi) = 2b / (a - c).
    let phi = 0.5 * (2.0 * b).atan2(a - c);
    let (s, co) = phi.sin_cos();
    vec![(l1, vec![co, s]), (l2, vec![-s, co])]
}

/// Volume of the unit ball in n dimensions, pi^(n/2) / Gamma(n/2 + 1).
pub fn unit_ball_volume(n: usize) -> f64 {
    // V_n = V_{n-2} * 2 pi / n, V_0 = 1, V_1 = 2.
    let mut v = if n % 2 == 0 { 1.0 } else { 2.0 };
    let mut k = if n % 2 == 0 { 2 } else { 3 };
    while k <= n {
        v *= 2.0 * std::f64::consts::PI / k as f64;
        k += 2;
    }
    v
}
