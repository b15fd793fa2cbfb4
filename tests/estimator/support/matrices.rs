//! Random matrices and the matrix exponential the estimator tests build
//! their systems and reference solutions from (written here, independent
//! of the code under test).

use nalgebra::{DMatrix, DVector};
use rand::Rng;
use rand::rngs::StdRng;
use rand_distr::StandardNormal;

/// A standard normal draw.
pub fn randn(rng: &mut StdRng) -> f64 {
    rng.sample::<f64, _>(StandardNormal)
}

/// A `rows` x `cols` matrix of independent N(0, scale²) entries.
pub fn random_matrix(rng: &mut StdRng, rows: usize, cols: usize, scale: f64) -> DMatrix<f64> {
    DMatrix::from_fn(rows, cols, |_, _| scale * randn(rng))
}

/// L Lᵀ + floor I with L random of scale `spread`: symmetric positive definite.
pub fn random_spd(rng: &mut StdRng, n: usize, spread: f64, floor: f64) -> DMatrix<f64> {
    let l = random_matrix(rng, n, n, spread);
    &l * l.transpose() + DMatrix::identity(n, n) * floor
}

/// A random unit vector of length `n`.
pub fn unit_vector(rng: &mut StdRng, n: usize) -> DVector<f64> {
    let v = DVector::from_fn(n, |_, _| randn(rng));
    let norm = v.norm();
    v / norm
}

/// A random n x n A (entries N(0, 1)) shifted so that its rightmost
/// eigenvalue has a real part drawn uniformly from `target` (stable, or
/// mildly unstable if the range reaches above 0).
pub fn shifted_a(rng: &mut StdRng, n: usize, target: std::ops::Range<f64>) -> DMatrix<f64> {
    let mut a = random_matrix(rng, n, n, 1.0);
    let max_re = a
        .complex_eigenvalues()
        .iter()
        .map(|e| e.re)
        .fold(f64::NEG_INFINITY, f64::max);
    let target = rng.random_range(target);
    a -= DMatrix::identity(n, n) * (max_re - target);
    a
}

/// exp(A) by scaling and squaring with a Taylor series (1-norm scaled to <= 1/2,
/// 24 terms: truncation below 1e-30 relative).
pub fn expm(a: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    let norm1 = a
        .column_iter()
        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let squarings = if norm1 > 0.5 {
        (norm1 / 0.5).log2().ceil() as i32
    } else {
        0
    };
    let scaled = a / 2f64.powi(squarings);
    let mut term = DMatrix::<f64>::identity(n, n);
    let mut sum = term.clone();
    for k in 1..=24 {
        term = &term * &scaled / k as f64;
        sum += &term;
    }
    for _ in 0..squarings {
        sum = &sum * &sum;
    }
    sum
}
