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

// ------------------------------------------------------------ equivalence

/// Without identification a parametric model is the linear kind with its
/// nominal matrices and the channels written out as b1/k/g columns and rows:
/// the same P, centre and rho at every sample, to rounding (1e-8 relative;
/// a channel of the wrong size, h for sqrt(h), shows as 1e-1), on random models
/// (with K, G, Kd, missing outputs, samples without y and forgetting).
#[test]
fn parametric_without_identification_is_the_linear_kind_with_its_channels_written_out() {
    let mut compared = 0;
    for seed in 0..40 {
        let model = random_model(seed);
        let linear = channels_written_out(&model);
        let (p, m) = (model.system.outputs(), model.system.controls());
        let mut a = Estimator::new(&Model::Parametric(model.clone()));
        let mut b = Estimator::new(&Model::Linear(linear));
        for (j, s) in random_samples(seed + 100, p, m, 100).iter().enumerate() {
            step(&mut a, s);
            step(&mut b, s);
            // Near a finite escape of the Riccati flow (|P| growing without
            // bound) rounding is amplified without bound too: compare
            // while |P| is of the order of P0.
            let v = a.sve_view();
            if !v.verifiable || v.p.iter().map(|x| x * x).sum::<f64>().sqrt() > 10.0 {
                break;
            }
            compared += 1;
            let d = difference(&a, &b);
            // Rounding only: the two build B1 Q^-1 B1' and K'K in another order.
            assert!(
                d < 1e-8,
                "seed {seed}, sample {j}: parametric and linear differ by {d:.3e}"
            );
        }
    }
    assert!(
        compared >= 3_000,
        "only {compared} of 4,000 samples compared: the random models escape too often"
    );
}

/// A grid of two points is a single interval: identification or not, the
/// bounds are those of the whole grid before the first sample, and without
/// identification the model is the linear one with that interval's channels.
#[test]
fn a_single_grid_interval_reduces_to_the_linear_kind() {
    let mut model = msd();
    model.grid = vec![0.7, 1.2];
    for t in model.a_terms.iter_mut().chain(model.b2_terms.iter_mut()) {
        t.values = vec![t.values[2], t.values[7]];
    }
    let with_id = Estimator::new(&Model::Parametric(model.clone()));
    let id = with_id.identification().expect("identification on");
    assert_eq!(id.interval.interval, (0.7, 1.2));
    model.identification = None;
    let linear = channels_written_out(&model);
    let mut a = Estimator::new(&Model::Parametric(model));
    let mut b = Estimator::new(&Model::Linear(linear));
    for s in random_samples(5, 1, 1, 300) {
        step(&mut a, &s);
        step(&mut b, &s);
        assert!(difference(&a, &b) < 1e-9);
    }
}

// ------------------------------------------------------------ truth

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

/// (x - xhat)' P^-1 (x - xhat) / (d + rho): at most 1 inside the set;
/// infinite when the set is empty or unbounded.
fn set_ratio(est: &Estimator, x: &DVector<f64>) -> f64 {
    let v = est.sve_view();
    let n = x.len();
    let scale = v.d + v.rho;
    if !v.verifiable || scale < 0.0 {
        return f64::INFINITY;
    }
    let p = DMatrix::from_column_slice(n, n, v.p);
    let e = x - DVector::from_column_slice(v.centre);
    let Some(chol) = p.cholesky() else {
        return f64::INFINITY;
    };
    e.dot(&chol.solve(&e)) / scale
}

/// Runs the estimator of `model` over `run`; returns the largest set ratio
/// over the samples and the final estimate.
fn track(model: &ParametricModel, run: &TruthRun) -> (f64, Estimate) {
    let mut est = Estimator::new(&Model::Parametric(model.clone()));
    let mut worst: f64 = 0.0;
    for j in 0..run.t.len() {
        est.step(&Measurement {
            t: run.t[j],
            y: &run.y[j],
            u: Some(&run.u[j]),
        })
        .expect("step");
        worst = worst.max(set_ratio(&est, &run.x[j]));
    }
    (worst, Estimate::of(&est))
}

/// A mass-spring-damper family with random stiffness, damping and grid
/// span, and a true mass strictly between two grid points.
fn random_msd(rng: &mut StdRng) -> (ParametricModel, f64) {
    let k = rng.random_range(1.0..3.0);
    let c = rng.random_range(0.2..0.6);
    let lo = rng.random_range(0.4..0.7);
    let step = rng.random_range(0.08..0.12);
    let grid: Vec<f64> = (0..11).map(|i| lo + step * i as f64).collect();
    let mut model = msd();
    model.a_terms[0].values = grid.iter().map(|mass| -k / mass).collect();
    model.a_terms[1].values = grid.iter().map(|mass| -c / mass).collect();
    model.b2_terms[0].values = grid.iter().map(|mass| 1.0 / mass).collect();
    let cell = rng.random_range(0..10);
    let theta = grid[cell] + step * rng.random_range(0.15..0.85);
    model.grid = grid;
    if let Some(id) = &mut model.identification {
        id.min_half_width = 0.5 * step;
    }
    (model, theta)
}

/// 100 runs of random mass-spring-dampers, the true mass off the grid,
/// noise admissible for the discounted IQC (checked along each run): with
/// and without identification, the truth is inside the set at every sample
/// of every run; with identification the final set is smaller.
#[test]
fn the_truth_stays_inside_the_set_in_100_runs_with_and_without_identification() {
    let mut rng = StdRng::seed_from_u64(2026);
    let noise = Noise {
        v_sd: 0.01,
        w_sd: 0.005,
        bias: 0.0,
    };
    let (mut worst_with, mut worst_without, mut narrower) = (0f64, 0f64, 0);
    for run_no in 0..100 {
        let (model, theta) = random_msd(&mut rng);
        let run = simulate(&model, theta, 10.0, &noise, run_no);
        let peak = run.energy.iter().copied().fold(0.0, f64::max);
        assert!(
            peak <= model.system.d,
            "run {run_no}: inadmissible noise, energy {peak}"
        );
        let (with, end_with) = track(&model, &run);
        let (without, end_without) = track(&model.without_identification(), &run);
        assert!(
            with <= 1.0 + 1e-9,
            "run {run_no} (mass {theta}): truth outside the identified set ({with})"
        );
        assert!(
            without <= 1.0 + 1e-9,
            "run {run_no} (mass {theta}): truth outside the set ({without})"
        );
        worst_with = worst_with.max(with);
        worst_without = worst_without.max(without);
        if end_with.volume.unwrap() < end_without.volume.unwrap() {
            narrower += 1;
        }
    }
    println!(
        "largest (x - xhat)'E^-1(x - xhat): {worst_with:.3} with identification, {worst_without:.3} without; identification narrower at the end in {narrower} of 100"
    );
    assert!(
        narrower >= 95,
        "identification narrowed the final set in only {narrower} of 100 runs"
    );
}

/// The negative control: a measurement bias far beyond what d admits, and
/// the truth leaves the set (or the data invalidate the model).
#[test]
fn noise_far_beyond_d_takes_the_truth_out_of_the_set() {
    let mut rng = StdRng::seed_from_u64(7);
    let (model, theta) = random_msd(&mut rng);
    let noise = Noise {
        v_sd: 0.01,
        w_sd: 0.005,
        bias: 0.5,
    };
    let run = simulate(&model, theta, 10.0, &noise, 1);
    assert!(run.energy.last().unwrap() > &(20.0 * model.system.d));
    for m in [model.clone(), model.without_identification()] {
        let (worst, _) = track(&m, &run);
        assert!(
            worst > 1.0,
            "with a 0.5 bias on every measurement the truth stayed inside ({worst})"
        );
    }
}

/// docs/estimator.md section 8's example: the mass-spring-damper of the
/// examples, true mass 0.83, 15 s at 50 Hz, forgetting 0.2. The MMAE
/// settles on 0.8, the interval on [0.75, 0.85], and the final set is far
/// smaller than with the bounds of the whole grid.
#[test]
fn identification_narrows_the_set_of_the_mass_spring_damper() {
    let model = msd();
    let noise = Noise {
        v_sd: 0.01,
        w_sd: 0.005,
        bias: 0.0,
    };
    let run = simulate(&model, 0.83, 15.0, &noise, 42);
    let (with, end_with) = track(&model, &run);
    let (without, end_without) = track(&model.without_identification(), &run);
    assert!(with <= 1.0 && without <= 1.0);
    let id = end_with
        .identification
        .as_ref()
        .unwrap()
        .parametric()
        .unwrap();
    let best = id
        .probabilities
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .unwrap()
        .0;
    let (aw, ao) = (end_with.volume.unwrap(), end_without.volume.unwrap());
    println!(
        "mass-spring-damper, true mass 0.83, 15 s: most probable {}, interval {:?}, area {aw:.4} with identification, {ao:.4} without (ratio {:.3})",
        model.grid[best],
        id.parameter_interval,
        aw / ao
    );
    assert!(
        (model.grid[best] - 0.8).abs() < 1e-9,
        "most probable {}",
        model.grid[best]
    );
    let [lo, hi] = id.parameter_interval;
    assert!(
        lo <= 0.83 && 0.83 <= hi && hi - lo <= 0.2 + 1e-9,
        "interval [{lo}, {hi}]"
    );
    assert!(aw < 0.5 * ao, "area {aw} with identification, {ao} without");
}

// ------------------------------------------------------------ the MMAE

/// A textbook Kalman filter bank over the grid, written here: the
/// discretisation by series and Simpson quadrature, predict, update,
/// Gaussian likelihood, Bayes' rule with the probability floor.
struct Bank {
    filters: Vec<(DVector<f64>, DMatrix<f64>)>,
    p: Vec<f64>,
}

fn discretise(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    bwb: &DMatrix<f64>,
    dt: f64,
) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let n = a.nrows();
    let panels = 200;
    let h = dt / panels as f64;
    let mut gamma = DMatrix::zeros(n, b.ncols());
    let mut qd = DMatrix::zeros(n, n);
    for i in 0..=panels {
        let w = if i == 0 || i == panels {
            1.0
        } else if i % 2 == 1 {
            4.0
        } else {
            2.0
        };
        let e = expm(&(a * (i as f64 * h)));
        gamma += &e * b * (w * h / 3.0);
        qd += &e * bwb * e.transpose() * (w * h / 3.0);
    }
    (expm(&(a * dt)), gamma, qd)
}

/// The MMAE of a parametric model against the textbook bank: every
/// probability and every filter's mean agree to 1e-7 over 10 s of the
/// mass-spring-damper, and the posterior settles on the grid point nearest
/// the true mass.
#[test]
fn the_mmae_over_the_grid_is_a_textbook_kalman_filter_bank() {
    let model = msd();
    let cfg = model.identification.clone().unwrap();
    let sys = &model.system;
    let noise = Noise {
        v_sd: 0.01,
        w_sd: 0.005,
        bias: 0.0,
    };
    let theta = 1.13;
    let run = simulate(&model, theta, 10.0, &noise, 9);
    let k = model.grid.len();
    let bwb = &sys.b1 * &cfg.process_noise * sys.b1.transpose();
    let disc: Vec<_> = model
        .grid
        .iter()
        .map(|&g| {
            let (a, b2) = system_at(&model, g);
            discretise(&a, &b2, &bwb, 0.02)
        })
        .collect();
    let mut bank = Bank {
        filters: vec![(sys.x0.clone(), sys.p0.clone()); k],
        p: vec![1.0 / k as f64; k],
    };
    let mut est = Estimator::new(&Model::Parametric(model.clone()));
    let mut u_prev = DVector::zeros(1);
    for j in 0..run.t.len() {
        let y = DVector::from_iterator(1, run.y[j].iter().map(|v| v.unwrap()));
        let mut like = vec![0.0; k];
        for (i, (x, p)) in bank.filters.iter_mut().enumerate() {
            let (phi, gamma, qd) = &disc[i];
            *x = phi * &*x + gamma * &u_prev;
            *p = phi * &*p * phi.transpose() + qd;
            let s = &sys.c * &*p * sys.c.transpose() + &cfg.measurement_noise;
            let si = s.clone().try_inverse().unwrap();
            let r = &y - &sys.c * &*x;
            let gain = &*p * sys.c.transpose() * &si;
            *x += &gain * &r;
            *p = (DMatrix::identity(2, 2) - &gain * &sys.c) * &*p;
            like[i] = (-0.5 * r.dot(&(&si * &r))).exp()
                / (2.0 * std::f64::consts::PI * s.determinant()).sqrt();
        }
        let total: f64 = bank.p.iter().zip(&like).map(|(p, l)| p * l).sum();
        for (p, l) in bank.p.iter_mut().zip(&like) {
            *p = (*p * l / total).max(cfg.probability_floor);
        }
        let total: f64 = bank.p.iter().sum();
        bank.p.iter_mut().for_each(|p| *p /= total);
        u_prev = DVector::from_column_slice(&run.u[j]);
        est.step(&Measurement {
            t: run.t[j],
            y: &run.y[j],
            u: Some(&run.u[j]),
        })
        .unwrap();
        let Estimator::Parametric(e) = &est else {
            unreachable!()
        };
        let mmae = e.mmae().unwrap();
        let filters = mmae.state().filters;
        for (i, ((x, _), (textbook, _))) in filters.iter().zip(&bank.filters).enumerate() {
            let (p, q) = (mmae.probabilities()[i], bank.p[i]);
            assert!((p - q).abs() < 1e-7, "sample {j}, p[{i}]: {p} vs {q}");
            let dx = (DVector::from_column_slice(x) - textbook).norm();
            assert!(
                dx < 1e-7 * (1.0 + textbook.norm()),
                "sample {j}, filter {i}: |dx| = {dx:.3e}"
            );
        }
    }
    let best = (0..k)
        .max_by(|a, b| bank.p[*a].total_cmp(&bank.p[*b]))
        .unwrap();
    assert!(
        (model.grid[best] - 1.1).abs() < 1e-9,
        "posterior settled on {}",
        model.grid[best]
    );
    assert!(bank.p[best] > 0.9, "p = {}", bank.p[best]);
}

// ------------------------------------------------------------ state

/// A parametric estimator with identification restores bit for bit from
/// its exported state, at any sample.
#[test]
fn a_parametric_estimator_restores_exactly() {
    let model = Model::Parametric(msd());
    let noise = Noise {
        v_sd: 0.01,
        w_sd: 0.005,
        bias: 0.0,
    };
    let run = simulate(&msd(), 0.93, 6.0, &noise, 3);
    let mut a = Estimator::new(&model);
    let mut b = Estimator::new(&model);
    for j in 0..run.t.len() {
        if j % 37 == 5 {
            let state = b.state();
            b = Estimator::restore(&model, &state).expect("restore");
            assert_eq!(b.state(), state);
        }
        let m = Measurement {
            t: run.t[j],
            y: &run.y[j],
            u: Some(&run.u[j]),
        };
        a.step(&m).unwrap();
        b.step(&m).unwrap();
        let (ea, eb) = (Estimate::of(&a), Estimate::of(&b));
        assert_eq!(
            serde_json::to_string(&ea).unwrap(),
            serde_json::to_string(&eb).unwrap(),
            "sample {j}"
        );
    }
    let other = Model::Parametric(msd().without_identification());
    assert!(Estimator::restore(&other, &a.state()).is_err());
}

// ------------------------------------------------------------ parsing

fn msd_json() -> serde_json::Value {
    serde_json::from_str(crate::support::MSD_JSON).unwrap()
}

/// The error of `v` names `field` (and says `words`).
fn refused(v: &serde_json::Value, field: &str, words: &str) -> Result<(), String> {
    match ModelSpec::from_json(&v.to_string()) {
        Ok(_) => Err(format!("accepted: {v}")),
        Err(e) if e.field == field && e.to_string().contains(words) => Ok(()),
        Err(e) => Err(format!("expected {field} ({words}), got {e}")),
    }
}

/// Every kind of bad parametric model is refused, naming the field.
#[test]
fn every_bad_parametric_model_gets_an_error_naming_the_field() {
    use serde_json::json;
    let cases: Vec<(&str, serde_json::Value, &str)> = vec![
        ("parameter.grid", json!([1.0]), "needs 2 to 256 points"),
        (
            "parameter.grid",
            json!([1.0, 1.0, 2.0]),
            "strictly increasing",
        ),
        (
            "parameter.grid",
            json!([0.0, 2.0, 1.0]),
            "strictly increasing",
        ),
        (
            "parameter.name",
            json!("x".repeat(65)),
            "at most 64 characters",
        ),
        ("parameter.name", json!("a\nb"), "control characters"),
        ("a_terms[0].matrix", json!([[1, 0]]), "must have 2 rows"),
        (
            "a_terms[0].matrix",
            json!([[0, 0], [0, 0]]),
            "must not be all zero",
        ),
        (
            "a_terms[1].values",
            json!([1, 2, 3]),
            "one value per grid point (11)",
        ),
        (
            "b2_terms[0].matrix",
            json!([[0, 1], [1, 0]]),
            "must have 1 columns",
        ),
        ("forgetting", json!(-0.1), "must be >= 0"),
        (
            "identification.process_noise",
            json!([[1, 0], [0, 1]]),
            "must have 1 rows",
        ),
        (
            "identification.measurement_noise",
            json!([[0]]),
            "positive definite",
        ),
        (
            "identification.probability_floor",
            json!(0.5),
            "must be in [0, 1/11)",
        ),
        ("identification.confidence", json!(0), "must be > 0"),
    ];
    for (field, value, words) in cases {
        let mut v = msd_json();
        let (path, last) = field.rsplit_once('.').map_or(("", field), |(p, l)| (p, l));
        let mut target = &mut v;
        for part in path.split('.').filter(|p| !p.is_empty()) {
            target = match part.split_once('[') {
                Some((name, index)) => {
                    let i: usize = index.trim_end_matches(']').parse().unwrap();
                    &mut target[name][i]
                }
                None => &mut target[part],
            };
        }
        match last.split_once('[') {
            Some((name, index)) => {
                let i: usize = index.trim_end_matches(']').parse().unwrap();
                target[name][i] = value;
            }
            None => target[last] = value,
        }
        refused(&v, field, words).unwrap();
    }
    // Fields that must be there, and fields that must not.
    let mut v = msd_json();
    v.as_object_mut().unwrap().remove("a_terms");
    v.as_object_mut().unwrap().remove("b2_terms");
    refused(&v, "a_terms", "at least one term").unwrap();
    let mut v = msd_json();
    v["identification"]
        .as_object_mut()
        .unwrap()
        .remove("process_noise");
    refused(&v, "identification.process_noise", "required").unwrap();
    let mut v = msd_json();
    v["a_terms"][0]["scale"] = json!(2);
    refused(&v, "model", "unknown field `scale`").unwrap();
    let mut v = msd_json();
    v["masses"] = json!([1, 2]);
    refused(&v, "model", "unknown field `masses`").unwrap();
}

proptest::proptest! {
    #![proptest_config(crate::support::beside_source(proptest::prelude::ProptestConfig { cases: 256, ..Default::default() }))]

    /// One random fault in an otherwise valid parametric model: the parser
    /// refuses it and names the faulty field; a model without a fault parses.
    #[test]
    fn a_random_fault_is_refused_by_its_field(
        fault in 0usize..8, size in 0usize..40, value in -1e3f64..1e3, term in 0usize..2,
    ) {
        use serde_json::json;
        let mut v = msd_json();
        let field = match fault {
            0 => {
                v["parameter"]["grid"] = json!((0..size).map(|_| value).collect::<Vec<_>>());
                "parameter.grid"
            }
            1 => {
                let len = if size == 11 { 12 } else { size };
                v["a_terms"][term]["values"] = json!(vec![value; len]);
                if term == 0 { "a_terms[0].values" } else { "a_terms[1].values" }
            }
            2 => {
                let rows = if size == 2 { 3 } else { size.min(32) };
                v["a_terms"][term]["matrix"] = json!(vec![vec![value, 1.0]; rows]);
                if term == 0 { "a_terms[0].matrix" } else { "a_terms[1].matrix" }
            }
            3 => {
                v["forgetting"] = json!(-(value.abs() + 1e-9));
                "forgetting"
            }
            4 => {
                let n = if size == 1 { 2 } else { size.min(32) };
                v["identification"]["measurement_noise"] = json!(vec![vec![value.abs() + 1.0; n]; n]);
                "identification.measurement_noise"
            }
            5 => {
                v["b2_terms"][0]["matrix"] = json!([[0.0], [0.0]]);
                "b2_terms[0].matrix"
            }
            6 => {
                let mut g: Vec<f64> = (0..11).map(|i| i as f64).collect();
                g[size % 10 + 1] = g[size % 10];
                v["parameter"]["grid"] = json!(g);
                "parameter.grid"
            }
            _ => {
                // No fault: a valid model parses.
                proptest::prop_assert!(ModelSpec::from_json(&v.to_string()).is_ok());
                return Ok(());
            }
        };
        match ModelSpec::from_json(&v.to_string()) {
            Ok(_) if fault == 0 && (2..=256).contains(&size) => {}
            Ok(_) => proptest::prop_assert!(false, "accepted a fault in {field}: {v}"),
            Err(e) => proptest::prop_assert!(
                e.field == field || (fault == 0 && e.field.starts_with("a_terms")) || (fault == 0 && e.field.starts_with("b2_terms")),
                "fault in {field}, error names {}: {e}", e.field
            ),
        }
    }
}
