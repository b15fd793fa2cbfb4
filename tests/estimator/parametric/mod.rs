//! Parametric models (docs/estimator.md section 8) against independent oracles:
//! the linear kind with the channels written out by hand, a textbook Kalman
//! filter bank written here, and containment of the truth in Monte Carlo
//! runs whose noise is admissible for the discounted IQC.

use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use sved::core::model::LinearSystem;
use sved::core::parametric::ParametricModel;
use sved::core::sve::Integrator;
use sved::core::{Estimator, Measurement, Model};
use sved::wire::{Estimate, ModelSpec};

use crate::support::{expm, random_matrix};

mod equivalence;
mod mmae;
mod parsing;
mod truth;

// ------------------------------------------------------------ helpers

fn parametric(json: &str) -> ParametricModel {
    match ModelSpec::from_json(json).expect("valid model") {
        Model::Parametric(p) => p,
        other => panic!("not parametric: {other:?}"),
    }
}

/// The mass-spring-damper of examples/mass_spring_damper.json.
fn msd() -> ParametricModel {
    parametric(crate::support::MSD_JSON)
}

/// The piecewise-linear interpolant, written again here.
fn interp(grid: &[f64], values: &[f64], theta: f64) -> f64 {
    let i = (1..grid.len())
        .find(|&i| grid[i] >= theta)
        .unwrap_or(grid.len() - 1);
    let w = (theta - grid[i - 1]) / (grid[i] - grid[i - 1]);
    values[i - 1] + w * (values[i] - values[i - 1])
}

/// A(theta), B2(theta) of a parametric model, computed here.
fn system_at(m: &ParametricModel, theta: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let mut a = m.system.a.clone();
    for t in &m.a_terms {
        a += &t.matrix * interp(&m.grid, &t.values, theta);
    }
    let mut b2 = m.system.b2.clone();
    for t in &m.b2_terms {
        b2 += &t.matrix * interp(&m.grid, &t.values, theta);
    }
    (a, b2)
}

/// The balanced factors L = U S^{1/2}, R = S^{1/2} V' of a matrix, from the
/// eigen-decomposition of M'M (not from an SVD routine): M'M = V S^2 V',
/// R = S^{1/2} V', L = M V S^{-1/2}, over the non-zero singular values.
fn balanced_factors(m: &DMatrix<f64>) -> (DMatrix<f64>, DMatrix<f64>) {
    let eig = (m.transpose() * m).symmetric_eigen();
    let top = eig.eigenvalues.max();
    let keep: Vec<usize> = (0..eig.eigenvalues.len())
        .filter(|&i| eig.eigenvalues[i] > 1e-24 * top.max(1e-300))
        .collect();
    let (rows, cols) = (m.nrows(), m.ncols());
    let mut l = DMatrix::zeros(rows, keep.len());
    let mut r = DMatrix::zeros(keep.len(), cols);
    for (k, &i) in keep.iter().enumerate() {
        let s = eig.eigenvalues[i].sqrt();
        let v = eig.eigenvectors.column(i);
        r.row_mut(k).copy_from(&(v.transpose() * s.sqrt()));
        l.column_mut(k).copy_from(&(m * v / s.sqrt()));
    }
    (l, r)
}

/// The linear model the parametric one stands for over the whole grid,
/// written out by hand: nominal matrices from the coefficients' midpoints,
/// and each term with h_k > 0 as b1 columns sqrt(h_k) L_k (unit weight in q)
/// and k rows sqrt(h_k) R_k on x (a-terms) or g rows on u (b2-terms).
fn channels_written_out(m: &ParametricModel) -> LinearSystem {
    let sys = &m.system;
    let (n, mu) = (sys.states(), sys.controls());
    let mut a = sys.a.clone();
    let mut b2 = sys.b2.clone();
    let mut b1_cols: Vec<DMatrix<f64>> = vec![sys.b1.clone()];
    let mut k_rows: Vec<DMatrix<f64>> = vec![sys.k.clone()];
    let mut g_rows: Vec<DMatrix<f64>> = vec![sys.g.clone()];
    let mut unit = 0;
    let half = |values: &[f64]| {
        let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (0.5 * (lo + hi), 0.5 * (hi - lo))
    };
    for t in &m.a_terms {
        let (c, h) = half(&t.values);
        a += &t.matrix * c;
        if h > 0.0 {
            let (l, r) = balanced_factors(&t.matrix);
            b1_cols.push(l * h.sqrt());
            k_rows.push(&r * h.sqrt());
            g_rows.push(DMatrix::zeros(r.nrows(), mu));
            unit += r.nrows();
        }
    }
    for t in &m.b2_terms {
        let (c, h) = half(&t.values);
        b2 += &t.matrix * c;
        if h > 0.0 {
            let (l, r) = balanced_factors(&t.matrix);
            b1_cols.push(l * h.sqrt());
            k_rows.push(DMatrix::zeros(r.nrows(), n));
            g_rows.push(&r * h.sqrt());
            unit += r.nrows();
        }
    }
    let hcat = |blocks: &[DMatrix<f64>]| {
        let cols: usize = blocks.iter().map(|b| b.ncols()).sum();
        let mut out = DMatrix::zeros(blocks[0].nrows(), cols);
        let mut at = 0;
        for b in blocks {
            out.columns_mut(at, b.ncols()).copy_from(b);
            at += b.ncols();
        }
        out
    };
    let vcat = |blocks: &[DMatrix<f64>]| {
        hcat(&blocks.iter().map(|b| b.transpose()).collect::<Vec<_>>()).transpose()
    };
    let r0 = sys.q.nrows();
    let mut q = DMatrix::zeros(r0 + unit, r0 + unit);
    q.view_mut((0, 0), (r0, r0)).copy_from(&sys.q);
    q.view_mut((r0, r0), (unit, unit)).fill_with_identity();
    LinearSystem {
        a,
        b1: hcat(&b1_cols),
        b2,
        k: vcat(&k_rows),
        g: vcat(&g_rows),
        q,
        ..sys.clone()
    }
}

/// A random parametric model: n 2..4 states, 1..2 controls and outputs, a
/// grid of 2..6 points, one or two a-terms (one of them rank one) and zero
/// or one b2-term, K and G, Kd sometimes, forgetting sometimes.
fn random_model(seed: u64) -> ParametricModel {
    let mut rng = StdRng::seed_from_u64(seed);
    let n = rng.random_range(2..=4);
    let m = rng.random_range(1..=2);
    let p = rng.random_range(1..=2);
    let points = rng.random_range(2..=6);
    let mut grid = vec![rng.random_range(-1.0..1.0)];
    for _ in 1..points {
        let last = grid[grid.len() - 1];
        grid.push(last + rng.random_range(0.1..1.0));
    }
    let mut sys_a = random_matrix(&mut rng, n, n, 0.6);
    sys_a -= DMatrix::identity(n, n) * 1.5;
    let values = |rng: &mut StdRng| (0..points).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut a_terms = vec![sved::core::parametric::Term {
        matrix: random_matrix(&mut rng, n, n, 0.2),
        values: values(&mut rng),
    }];
    if rng.random_bool(0.5) {
        let u = random_matrix(&mut rng, n, 1, 0.4);
        let v = random_matrix(&mut rng, 1, n, 0.4);
        a_terms.push(sved::core::parametric::Term {
            matrix: u * v,
            values: values(&mut rng),
        });
    }
    let b2_terms = if rng.random_bool(0.6) {
        vec![sved::core::parametric::Term {
            matrix: random_matrix(&mut rng, n, m, 0.5),
            values: values(&mut rng),
        }]
    } else {
        vec![]
    };
    let r = rng.random_range(1..=2);
    let kd = rng
        .random_bool(0.4)
        .then(|| random_matrix(&mut rng, 1, n, 0.2));
    let gd = kd.as_ref().map(|_| random_matrix(&mut rng, 1, m, 0.2));
    let l = random_matrix(&mut rng, p, p, 0.3);
    let system = LinearSystem {
        a: sys_a,
        b1: random_matrix(&mut rng, n, r, 0.5),
        b2: random_matrix(&mut rng, n, m, 1.0),
        k: random_matrix(&mut rng, 1, n, 0.1),
        g: random_matrix(&mut rng, 1, m, 0.2),
        c: random_matrix(&mut rng, p, n, 1.0),
        q: DMatrix::identity(r, r) * 2.0,
        r: &l * l.transpose() + DMatrix::identity(p, p),
        kd,
        gd,
        p0: DMatrix::identity(n, n) * 0.5,
        x0: random_matrix(&mut rng, n, 1, 0.5).column(0).into_owned(),
        d: 1.0,
        t0: 0.0,
        forgetting: if rng.random_bool(0.5) { 0.3 } else { 0.0 },
        integrator: Integrator::default(),
        sensors: Vec::new(),
        gate: None,
    };
    ParametricModel {
        name: None,
        grid,
        system,
        a_terms,
        b2_terms,
        identification: None,
    }
}

/// Random samples for a model with `p` outputs and `m` controls, some
/// outputs missing, some samples without y.
fn random_samples(
    seed: u64,
    p: usize,
    m: usize,
    count: usize,
) -> Vec<(f64, Vec<Option<f64>>, Vec<f64>)> {
    let mut rng = StdRng::seed_from_u64(seed);
    (1..=count)
        .map(|j| {
            let t = 0.02 * j as f64;
            let y = if j % 9 == 0 {
                vec![]
            } else {
                (0..p)
                    .map(|i| (j % 7 != 3 || i != 0).then(|| rng.sample::<f64, _>(StandardNormal)))
                    .collect()
            };
            let u = (0..m).map(|_| rng.random_range(-1.0..1.0)).collect();
            (t, y, u)
        })
        .collect()
}

fn step(est: &mut Estimator, (t, y, u): &(f64, Vec<Option<f64>>, Vec<f64>)) {
    est.step(&Measurement {
        t: *t,
        y,
        u: Some(u),
    })
    .expect("step");
}

/// Largest relative difference of the two estimators' P, centre and rho.
fn difference(a: &Estimator, b: &Estimator) -> f64 {
    let (x, y) = (a.sve_view(), b.sve_view());
    let rel = |u: &[f64], v: &[f64]| {
        let d: f64 = u
            .iter()
            .zip(v)
            .map(|(p, q)| (p - q).powi(2))
            .sum::<f64>()
            .sqrt();
        let s: f64 = v.iter().map(|q| q * q).sum::<f64>().sqrt();
        d / (1.0 + s)
    };
    rel(x.p, y.p)
        .max(rel(x.centre, y.centre))
        .max((x.rho - y.rho).abs() / (1.0 + y.rho.abs()))
}

/// A run of the true system at theta: x' = A(theta) x + B2(theta) u + B1 w
/// with w constant over each sample period (a bounded disturbance, so that
/// its energy is known exactly), y_j = C x(t_j) + v_j. Exact: the augmented
/// matrix exponential over one period, computed here.
struct TruthRun {
    t: Vec<f64>,
    y: Vec<Vec<Option<f64>>>,
    u: Vec<Vec<f64>>,
    x: Vec<DVector<f64>>,
    /// The discounted IQC's left-hand side at each sample (docs/estimator.md
    /// section 7), for the initial error, w'Qw and v'Rv: at most d means
    /// the run is admissible (the channels' and K's terms only lower it).
    energy: Vec<f64>,
}

struct Noise {
    v_sd: f64,
    w_sd: f64,
    /// Constant added to every measurement (the negative control).
    bias: f64,
}

fn simulate(
    model: &ParametricModel,
    theta: f64,
    seconds: f64,
    noise: &Noise,
    seed: u64,
) -> TruthRun {
    let mut rng = StdRng::seed_from_u64(seed);
    let sys = &model.system;
    let (n, m, r) = (sys.states(), sys.controls(), sys.b1.ncols());
    let (a, b2) = system_at(model, theta);
    let period = 0.02;
    let mut aug = DMatrix::zeros(n + m + r, n + m + r);
    aug.view_mut((0, 0), (n, n)).copy_from(&(&a * period));
    aug.view_mut((0, n), (n, m)).copy_from(&(&b2 * period));
    aug.view_mut((0, n + m), (n, r))
        .copy_from(&(&sys.b1 * period));
    let e = expm(&aug);
    let (phi, gu, gw) = (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
        e.view((0, n + m), (n, r)).into_owned(),
    );
    let lambda = sys.forgetting;
    let decay = (-lambda * period).exp();
    let w_int = if lambda > 0.0 {
        -(-lambda * period).exp_m1() / lambda
    } else {
        period
    };
    // The truth starts inside the initial set: (x - x0)'N(x - x0) = 0.3.
    let dir = DVector::from_fn(n, |_, _| rng.sample::<f64, _>(StandardNormal));
    let l = sys.p0.clone().cholesky().unwrap().l();
    let mut x = &sys.x0 + &l * &dir * (0.3f64.sqrt() / dir.norm());
    let mut energy = 0.3;
    let mut run = TruthRun {
        t: vec![],
        y: vec![],
        u: vec![],
        x: vec![],
        energy: vec![],
    };
    let mut u = DVector::zeros(m);
    let steps = (seconds / period).round() as usize;
    for j in 1..=steps {
        let w = DVector::from_fn(r, |_, _| noise.w_sd * rng.sample::<f64, _>(StandardNormal));
        x = &phi * &x + &gu * &u + &gw * &w;
        let t = j as f64 * 0.02;
        let v = DVector::from_fn(sys.outputs(), |_, _| {
            noise.v_sd * rng.sample::<f64, _>(StandardNormal) + noise.bias
        });
        let y = &sys.c * &x + &v;
        // Discounted from the previous sample to this one: the old terms
        // decay, the interval's w'Qw is weighted by e^{-lambda (t_j - t)}.
        energy = energy * decay + w.dot(&(&sys.q * &w)) * w_int + v.dot(&(&sys.r * &v));
        // The input: a multi-sine for excitation.
        u = DVector::from_fn(m, |i, _| {
            [(0.13, 1.0), (0.37, 0.7), (0.71, 0.5), (1.3, 0.3)]
                .iter()
                .enumerate()
                .map(|(k, (f, amp))| {
                    amp * (2.0 * std::f64::consts::PI * f * t + (k + i) as f64).sin()
                })
                .sum()
        });
        run.t.push(t);
        run.y.push(y.iter().map(|v| Some(*v)).collect());
        run.u.push(u.as_slice().to_vec());
        run.x.push(x.clone());
        run.energy.push(energy);
    }
    run
}
