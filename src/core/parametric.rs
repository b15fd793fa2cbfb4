//! Parametric models (docs/estimator.md section 8): a linear system whose A and
//! B2 depend on one unknown constant theta through coefficients given on a
//! grid, A(theta) = A + sum_k a_k(theta) A_k, B2(theta) = B2 + sum_l b_l(theta) B2_l.
//!
//! [`Family`] turns an interval [lo, hi] of theta into the SVE's flow: each
//! coefficient's nominal value and half-width over the interval, the nominal
//! A and B2, and one uncertainty channel per term whose half-width is not
//! zero, entering the quadratic forms through the square roots of the term's
//! Gram matrices (computed once, here, from its singular value decomposition).

use nalgebra::DMatrix;

use super::model::LinearSystem;

/// One term of A(theta) or B2(theta): a fixed matrix and its coefficient's
/// value at each grid point (piecewise linear in between).
#[derive(Clone, Debug, PartialEq)]
pub struct Term {
    /// A_k (n x n) or B2_l (n x m); not all zero.
    pub matrix: DMatrix<f64>,
    /// The coefficient at each grid point.
    pub values: Vec<f64>,
}

/// MMAE settings of a parametric model (docs/estimator.md sections 3, 4 and 8).
#[derive(Clone, Debug, PartialEq)]
pub struct ParametricIdentification {
    /// W (r x r), the process-noise intensity entering through B1.
    pub process_noise: DMatrix<f64>,
    /// V (p x p), the measurement-noise covariance.
    pub measurement_noise: DMatrix<f64>,
    /// c of the interval mu +- c sigma.
    pub confidence: f64,
    /// Least half-width of the interval (default half the largest grid spacing).
    pub min_half_width: f64,
    /// Floor applied to each probability.
    pub probability_floor: f64,
    /// Prior probabilities of the grid points (summing to 1); `None` = uniform.
    pub prior: Option<Vec<f64>>,
}

/// A validated parametric model.
#[derive(Clone, Debug)]
pub struct ParametricModel {
    /// The parameter's name, for labels.
    pub name: Option<String>,
    /// theta_1 < ... < theta_N, N >= 2.
    pub grid: Vec<f64>,
    /// Everything of the linear kind; its `a` and `b2` are the constant parts.
    pub system: LinearSystem,
    /// The terms of A(theta).
    pub a_terms: Vec<Term>,
    /// The terms of B2(theta).
    pub b2_terms: Vec<Term>,
    /// MMAE identification over the grid, or constant bounds over the whole grid.
    pub identification: Option<ParametricIdentification>,
}

impl ParametricModel {
    /// The whole grid, [theta_1, theta_N].
    pub fn range(&self) -> (f64, f64) {
        (self.grid[0], self.grid[self.grid.len() - 1])
    }

    /// A(theta) and B2(theta) at any theta in the grid's range (the
    /// coefficients interpolated; exact at the grid points).
    pub fn system_at(&self, theta: f64) -> (DMatrix<f64>, DMatrix<f64>) {
        let mut a = self.system.a.clone();
        for t in &self.a_terms {
            a += &t.matrix * interpolate(&self.grid, &t.values, theta);
        }
        let mut b2 = self.system.b2.clone();
        for t in &self.b2_terms {
            b2 += &t.matrix * interpolate(&self.grid, &t.values, theta);
        }
        (a, b2)
    }

    /// The same model without identification: constant bounds over the grid.
    pub fn without_identification(&self) -> Self {
        Self {
            identification: None,
            ..self.clone()
        }
    }
}

/// The piecewise-linear interpolant of `values` over `grid` at `theta`
/// (clamped to the grid's ends).
pub fn interpolate(grid: &[f64], values: &[f64], theta: f64) -> f64 {
    let last = grid.len() - 1;
    if theta <= grid[0] {
        return values[0];
    }
    if theta >= grid[last] {
        return values[last];
    }
    // The first grid point above theta: 1 <= i <= last.
    let i = grid.partition_point(|g| *g <= theta).clamp(1, last);
    let w = (theta - grid[i - 1]) / (grid[i] - grid[i - 1]);
    values[i - 1] + w * (values[i] - values[i - 1])
}

/// (min, max) of the interpolant over [lo, hi]: among its values at the two
/// ends and at the grid points strictly inside.
pub fn extremes(grid: &[f64], values: &[f64], (lo, hi): (f64, f64)) -> (f64, f64) {
    let (a, b) = (interpolate(grid, values, lo), interpolate(grid, values, hi));
    let mut range = (a.min(b), a.max(b));
    for (g, v) in grid.iter().zip(values) {
        if *g > lo && *g < hi {
            range = (range.0.min(*v), range.1.max(*v));
        }
    }
    range
}

/// A term's square-root Gram matrices, from A_k = U S V' (thin SVD):
/// `left` = (A_k A_k')^{1/2} = U S U' and `right` = (A_k' A_k)^{1/2} = V S V'.
#[derive(Clone, Debug)]
struct Channel {
    left: DMatrix<f64>,
    right: DMatrix<f64>,
}

impl Channel {
    fn of(m: &DMatrix<f64>) -> Self {
        let svd = m.clone().svd(true, true);
        let (u, vt) = match (&svd.u, &svd.v_t) {
            (Some(u), Some(vt)) => (u, vt),
            // nalgebra computes both when asked; zero channels are harmless.
            _ => {
                return Self {
                    left: DMatrix::zeros(m.nrows(), m.nrows()),
                    right: DMatrix::zeros(m.ncols(), m.ncols()),
                };
            }
        };
        let s = DMatrix::from_diagonal(&svd.singular_values);
        let sym = |x: DMatrix<f64>| (&x + x.transpose()) * 0.5;
        Self {
            left: sym(u * &s * u.transpose()),
            right: sym(vt.transpose() * &s * vt),
        }
    }
}

/// The per-interval pieces of the SVE's flow: nominal A and B2, and the
/// quadratic forms with the channels added (docs/estimator.md section 8).
#[derive(Clone, Debug, PartialEq)]
pub struct IntervalSystem {
    /// Nominal A.
    pub a: DMatrix<f64>,
    /// Nominal B2.
    pub b2: DMatrix<f64>,
    /// B1 Q^-1 B1' + sum h_k (A_k A_k')^{1/2} (a- and b2-terms).
    pub s: DMatrix<f64>,
    /// K'K + sum h_k (A_k' A_k)^{1/2} (a-terms).
    pub t: DMatrix<f64>,
    /// G'G + sum h_l (B2_l' B2_l)^{1/2} (b2-terms).
    pub gg: DMatrix<f64>,
    /// c_k, a-terms first, then b2-terms.
    pub coefficients: Vec<f64>,
    /// h_k, same order.
    pub half_widths: Vec<f64>,
}

/// A parametric model's interval-independent pieces, computed once: the
/// user's own quadratic forms and each term's channel.
#[derive(Clone, Debug)]
pub struct Family {
    grid: Vec<f64>,
    a0: DMatrix<f64>,
    b20: DMatrix<f64>,
    s0: DMatrix<f64>,
    t0: DMatrix<f64>,
    gg0: DMatrix<f64>,
    a_terms: Vec<(Term, Channel)>,
    b2_terms: Vec<(Term, Channel)>,
}

impl Family {
    /// The family of `model`, with the user's B1 Q^-1 B1', K'K and G'G.
    pub fn new(model: &ParametricModel) -> Self {
        let sys = &model.system;
        let with = |terms: &[Term]| {
            terms
                .iter()
                .map(|t| (t.clone(), Channel::of(&t.matrix)))
                .collect()
        };
        Self {
            grid: model.grid.clone(),
            a0: sys.a.clone(),
            b20: sys.b2.clone(),
            s0: sys.input_weight(),
            t0: sys.k.transpose() * &sys.k,
            gg0: sys.g.transpose() * &sys.g,
            a_terms: with(&model.a_terms),
            b2_terms: with(&model.b2_terms),
        }
    }

    /// The SVE's nominal system and channels for theta in [lo, hi].
    pub fn over(&self, interval: (f64, f64)) -> IntervalSystem {
        let mut out = self.assemble(Vec::new(), Vec::new());
        self.over_into(interval, &mut out);
        out
    }

    /// [`Family::over`] into `out` (one of this family's), without allocating.
    pub fn over_into(&self, interval: (f64, f64), out: &mut IntervalSystem) {
        out.coefficients.clear();
        out.half_widths.clear();
        for (term, _) in self.a_terms.iter().chain(&self.b2_terms) {
            let (c, h) = self.nominal(term, interval);
            out.coefficients.push(c);
            out.half_widths.push(h);
        }
        self.assemble_into(out);
    }

    /// Number of terms (a-terms and b2-terms).
    pub fn terms(&self) -> usize {
        self.a_terms.len() + self.b2_terms.len()
    }

    /// The nominal system and channels for the given nominal coefficients and
    /// half-widths (a-terms first, then b2-terms; [`Family::terms`] of each,
    /// or none to be filled in later).
    pub fn assemble(&self, coefficients: Vec<f64>, half_widths: Vec<f64>) -> IntervalSystem {
        let mut out = IntervalSystem {
            a: self.a0.clone(),
            b2: self.b20.clone(),
            s: self.s0.clone(),
            t: self.t0.clone(),
            gg: self.gg0.clone(),
            coefficients,
            half_widths,
        };
        if out.coefficients.len() == self.terms() {
            self.assemble_into(&mut out);
        }
        out
    }

    /// Recomputes `out`'s matrices from its coefficients and half-widths.
    fn assemble_into(&self, out: &mut IntervalSystem) {
        out.a.copy_from(&self.a0);
        out.b2.copy_from(&self.b20);
        out.s.copy_from(&self.s0);
        out.t.copy_from(&self.t0);
        out.gg.copy_from(&self.gg0);
        let add =
            |m: &mut DMatrix<f64>, x: &DMatrix<f64>, c: f64| m.zip_apply(x, |a, b| *a += c * b);
        let na = self.a_terms.len();
        for (k, (term, ch)) in self.a_terms.iter().enumerate() {
            let (c, h) = (out.coefficients[k], out.half_widths[k]);
            add(&mut out.a, &term.matrix, c);
            if h > 0.0 {
                add(&mut out.s, &ch.left, h);
                add(&mut out.t, &ch.right, h);
            }
        }
        for (k, (term, ch)) in self.b2_terms.iter().enumerate() {
            let (c, h) = (out.coefficients[na + k], out.half_widths[na + k]);
            add(&mut out.b2, &term.matrix, c);
            if h > 0.0 {
                add(&mut out.s, &ch.left, h);
                add(&mut out.gg, &ch.right, h);
            }
        }
    }

    /// (c_k, h_k) = ((max + min) / 2, (max - min) / 2) of a coefficient over the interval.
    fn nominal(&self, term: &Term, interval: (f64, f64)) -> (f64, f64) {
        let (lo, hi) = extremes(&self.grid, &term.values, interval);
        (0.5 * (hi + lo), 0.5 * (hi - lo))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_interpolant_is_exact_at_the_grid_and_linear_between() {
        let grid = [0.0, 1.0, 3.0];
        let values = [2.0, 4.0, -2.0];
        assert_eq!(interpolate(&grid, &values, 1.0), 4.0);
        assert_eq!(interpolate(&grid, &values, 0.5), 3.0);
        assert_eq!(interpolate(&grid, &values, 2.0), 1.0);
        assert_eq!(interpolate(&grid, &values, -1.0), 2.0);
        assert_eq!(interpolate(&grid, &values, 3.0), -2.0);
    }

    #[test]
    fn extremes_take_the_grid_points_inside_the_interval() {
        let grid = [0.0, 1.0, 3.0];
        let values = [2.0, 4.0, -2.0];
        assert_eq!(extremes(&grid, &values, (0.5, 2.0)), (1.0, 4.0));
        assert_eq!(extremes(&grid, &values, (1.5, 2.0)), (1.0, 2.5));
        assert_eq!(extremes(&grid, &values, (0.0, 3.0)), (-2.0, 4.0));
    }

    /// U S U' and V S V' are the square roots of A A' and A' A.
    #[test]
    fn the_channels_are_the_square_roots_of_the_gram_matrices() {
        let m = DMatrix::from_row_slice(3, 2, &[1.0, 2.0, -0.5, 0.3, 0.0, 4.0]);
        let ch = Channel::of(&m);
        let close = |x: &DMatrix<f64>, y: &DMatrix<f64>| (x - y).norm() < 1e-12 * y.norm();
        assert!(close(&(&ch.left * &ch.left), &(&m * m.transpose())));
        assert!(close(&(&ch.right * &ch.right), &(m.transpose() * &m)));
    }
}
