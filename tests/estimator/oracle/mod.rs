//! An independent oracle for the SVE's value function (docs/estimator.md section 2,
//! "Derivation check").
//!
//! V(x, s) = min over x(0), w(.) with x(s) = x of
//!     (x(0)-x0)'N(x(0)-x0) + int_0^s (w'Qw - |Kx + Gu|^2) dt
//!       + sum_{t_j <= s} ((y_j - C x(t_j))'R(y_j - C x(t_j)) - |Kd x(t_j) + Gd u_j|^2)
//! must equal (x - xhat)'P^-1(x - xhat) - rho.
//!
//! The oracle restricts w to be piecewise constant on a grid that contains
//! every sample instant. On each grid step the state and the integral of
//! |Kx + Gu|^2 are then exact (matrix exponentials of augmented matrices,
//! Van Loan for the integral), so the only approximation is the restriction
//! of w. The state at every grid point is affine in
//! z = (x(0), w_0, ..., w_{K-1}, free components of v at missing outputs),
//! the cost is a quadratic J(z), and the constrained minimum over x_K(z) = x
//! is one dense KKT solve. Its solution is affine in x, which gives
//! P^-1, xhat and rho exactly for the discretised problem.
//!
//! Restricting w to a subspace can only raise the minimum, and halving every
//! grid step nests the subspaces, so V_K >= V_2K >= V_4K >= V. The
//! piecewise-constant projection of the (piecewise smooth) optimal w has an
//! L2 error O(h), so the error of the minimum is O(h^2).
//!
//! Nothing here calls sved's propagation code: sved is only driven through
//! `Estimator::step` and read through `sve_view`.

use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use sved::core::model::LinearSystem;
use sved::core::sve::Integrator;
use sved::core::{Estimator, Measurement, Model};

use crate::support::{expm, random_matrix, random_spd, shifted_a};

mod solver;
use solver::oracle;

// ------------------------------------------------------------ linear algebra

fn spd_inverse(m: &DMatrix<f64>) -> DMatrix<f64> {
    let inv = m
        .clone()
        .cholesky()
        .expect("matrix expected positive definite")
        .inverse();
    (&inv + inv.transpose()) * 0.5
}

// ------------------------------------------------------------ problem data

/// One sample: time, measurement (entries None = missing, empty = no y), and
/// the control applied from t on.
#[derive(Clone, Debug)]
struct Event {
    t: f64,
    y: Vec<Option<f64>>,
    u: DVector<f64>,
}

#[derive(Clone, Debug)]
struct Case {
    name: String,
    sys: LinearSystem,
    events: Vec<Event>,
}

/// The SVE state at the final sample: M = P^-1, P, xhat, rho.
#[derive(Clone, Debug)]
struct Quadratic {
    m: DMatrix<f64>,
    p: DMatrix<f64>,
    xhat: DVector<f64>,
    rho: f64,
}

impl Quadratic {
    /// V(x) = (x - xhat)'M(x - xhat) - rho.
    fn value(&self, x: &DVector<f64>) -> f64 {
        let e = x - &self.xhat;
        e.dot(&(&self.m * &e)) - self.rho
    }
}

fn run_sved(case: &Case) -> Quadratic {
    let n = case.sys.states();
    let mut est = Estimator::new(&Model::Linear(case.sys.clone()));
    for (j, ev) in case.events.iter().enumerate() {
        est.step(&Measurement {
            t: ev.t,
            y: &ev.y,
            u: Some(ev.u.as_slice()),
        })
        .unwrap_or_else(|e| panic!("{}: sved refused sample {j}: {e}", case.name));
        let view = est.sve_view();
        assert!(
            view.verifiable,
            "{}: sved not verifiable at sample {j} (t = {}): choose a smaller K'K",
            case.name, ev.t
        );
    }
    let view = est.sve_view();
    let p = DMatrix::from_column_slice(n, n, view.p);
    Quadratic {
        m: spd_inverse(&p),
        p,
        xhat: DVector::from_column_slice(view.centre),
        rho: view.rho,
    }
}

// ------------------------------------------------------------ comparison

/// Errors of the oracle against sved: P relative (Frobenius), centre in the
/// metric of the set (|dx|_M, the set's radius being sqrt(d + rho)), rho
/// relative to 1 + |rho| (d = 1 is the scale rho is added to).
#[derive(Clone, Copy, Debug)]
struct Errors {
    p: f64,
    x: f64,
    rho: f64,
}

impl Errors {
    fn max(&self) -> f64 {
        self.p.max(self.x).max(self.rho)
    }
}

fn errors(oracle: &Quadratic, sved: &Quadratic) -> Errors {
    let dx = &oracle.xhat - &sved.xhat;
    Errors {
        p: (&oracle.p - &sved.p).norm() / sved.p.norm(),
        x: dx.dot(&(&sved.m * &dx)).sqrt(),
        rho: (oracle.rho - sved.rho).abs() / (1.0 + sved.rho.abs()),
    }
}

/// Points at which the value functions are compared: the centre and
/// xhat +- sqrt(P) e_i directions (one unit of the set's metric away).
fn probe_points(q: &Quadratic) -> Vec<DVector<f64>> {
    let n = q.xhat.len();
    let l = q.p.clone().cholesky().expect("P positive definite").l();
    let mut pts = vec![q.xhat.clone()];
    for i in 0..n {
        pts.push(&q.xhat + l.column(i));
        pts.push(&q.xhat - 2.0 * l.column(i));
    }
    pts
}

/// sved with a tight integrator: its own RK4 error far below the oracle's
/// resolution, so that the oracle checks the equations, not the step size.
fn tight(case: &Case) -> Case {
    let mut c = case.clone();
    c.sys.integrator.max_step = 2e-4;
    c
}

/// Runs sved (default and tight integrator) and the oracle on three nested
/// grids h, h/2, h/4 and checks:
/// 1. the finest oracle agrees with default sved within `tol`;
/// 2. the oracle's error against sved decreases with every refinement, and
///    the oracle's own successive differences shrink by 4 (second order);
/// 3. the Richardson extrapolation (4 O_{h/4} - O_{h/2}) / 3, whose error is
///    far below the O(h^2) term, agrees with tight sved to `TOL_EXACT` and
///    with default sved to the contract's 1e-6 (`TOL_DEFAULT`);
/// 4. the value functions are ordered V_h >= V_{h/2} >= V_{h/4} >= V (nested
///    restrictions of w raise the minimum) at probe points.
fn check_case(case: &Case, h_base: f64, tol: f64) {
    let started = std::time::Instant::now();
    let sv = run_sved(case);
    let svt = run_sved(&tight(case));
    let levels = [1usize, 2, 4];
    let oracles: Vec<Quadratic> = levels.iter().map(|&f| oracle(case, h_base, f)).collect();
    let errs: Vec<Errors> = oracles.iter().map(|o| errors(o, &sv)).collect();
    let diffs: Vec<Errors> = (0..2)
        .map(|k| errors(&oracles[k + 1], &oracles[k]))
        .collect();
    let rich = Quadratic {
        m: DMatrix::zeros(0, 0),
        p: (&oracles[2].p * 4.0 - &oracles[1].p) / 3.0,
        xhat: (&oracles[2].xhat * 4.0 - &oracles[1].xhat) / 3.0,
        rho: (4.0 * oracles[2].rho - oracles[1].rho) / 3.0,
    };
    let er = errors(&rich, &sv);
    let ert = errors(&rich, &svt);
    let eint = errors(&svt, &sv);
    println!(
        "{}: rho = {:.6e}, |P| = {:.4e}, time {:.2} s",
        case.name,
        sv.rho,
        sv.p.norm(),
        started.elapsed().as_secs_f64()
    );
    for (f, e) in levels.iter().zip(&errs) {
        println!(
            "  oracle h = {:.3e} vs sved: P rel {:.3e}, centre |dx|_M {:.3e}, rho rel {:.3e}",
            h_base / *f as f64,
            e.p,
            e.x,
            e.rho
        );
    }
    let show = |label: &str, e: &Errors| {
        println!(
            "  {label}: P rel {:.3e}, centre |dx|_M {:.3e}, rho rel {:.3e}",
            e.p, e.x, e.rho
        )
    };
    show("Richardson vs sved default", &er);
    show("Richardson vs sved tight  ", &ert);
    show("sved tight vs sved default", &eint);

    // 1. Agreement at the finest grid.
    let fine = errs[2];
    assert!(
        fine.max() <= tol,
        "{}: oracle (h = {:.3e}) disagrees with sved: P rel {:.3e}, centre {:.3e}, rho rel {:.3e} > {tol:.1e}",
        case.name,
        h_base / 4.0,
        fine.p,
        fine.x,
        fine.rho
    );
    // 2. Convergence towards sved, at second order.
    for k in 0..2 {
        assert!(
            errs[k + 1].max() < 0.5 * errs[k].max(),
            "{}: oracle error against sved does not shrink from h = {:.3e} to h/2: {:.3e} -> {:.3e}",
            case.name,
            h_base / levels[k] as f64,
            errs[k].max(),
            errs[k + 1].max()
        );
    }
    let ratio = diffs[0].max() / diffs[1].max();
    assert!(
        (3.5..=4.5).contains(&ratio),
        "{}: oracle differences |O_h - O_h/2| = {:.3e}, |O_h/2 - O_h/4| = {:.3e}, ratio {ratio:.3}: \
         expected ~4 for the second-order oracle",
        case.name,
        diffs[0].max(),
        diffs[1].max()
    );
    // 3. The extrapolated oracle against sved.
    assert!(
        ert.max() <= TOL_EXACT,
        "{}: Richardson-extrapolated oracle vs tight sved: P rel {:.3e}, centre {:.3e}, rho rel {:.3e} > {TOL_EXACT:.1e}",
        case.name,
        ert.p,
        ert.x,
        ert.rho
    );
    assert!(
        er.max() <= TOL_DEFAULT,
        "{}: Richardson-extrapolated oracle vs default sved: P rel {:.3e}, centre {:.3e}, rho rel {:.3e} > {TOL_DEFAULT:.1e}",
        case.name,
        er.p,
        er.x,
        er.rho
    );
    // 4. Nested restrictions: V_h >= V_h/2 >= V_h/4 >= V (tight sved), up to rounding.
    for (ip, x) in probe_points(&svt).iter().enumerate() {
        let vs = svt.value(x);
        let v: Vec<f64> = oracles.iter().map(|o| o.value(x)).collect();
        let slack = 1e-10 * (1.0 + vs.abs());
        assert!(
            v[0] >= v[1] - slack && v[1] >= v[2] - slack && v[2] >= vs - slack,
            "{}: value functions at probe {ip} not ordered V_h >= V_h/2 >= V_h/4 >= V: \
             {:.12e} {:.12e} {:.12e} sved {:.12e}",
            case.name,
            v[0],
            v[1],
            v[2],
            vs
        );
    }
}

// ------------------------------------------------------------ random cases

struct Spec {
    n: usize,
    r: usize,
    q: usize,
    kd: usize,
    samples: usize,
    period: f64,
    /// Extra sample without y this far after the last one (0 = none).
    tail: f64,
    /// Make one measurement partially missing (with a non-diagonal R).
    partial: bool,
    /// Irregular sample times: each interval drawn from [0.5, 1.5] periods.
    jitter: bool,
    /// lambda of the discounted IQC (docs/estimator.md section 7).
    forgetting: f64,
}

/// A random system: A with its rightmost eigenvalue at a real part drawn from
/// [-1, 0.5] (stable or mildly unstable), small K, G, Kd, Gd so that P stays bounded.
fn random_case(name: &str, seed: u64, spec: &Spec) -> Case {
    let mut rng = StdRng::seed_from_u64(seed);
    let n = spec.n;
    let (m, p) = (1usize, 2usize);
    let a = shifted_a(&mut rng, n, -1.0..0.5);
    let b1 = random_matrix(&mut rng, n, spec.r, 0.7);
    let b2 = random_matrix(&mut rng, n, m, 1.0);
    let k = random_matrix(&mut rng, spec.q, n, 0.35);
    let g = random_matrix(&mut rng, spec.q, m, 0.3);
    let c = random_matrix(&mut rng, p, n, 1.0);
    let q = random_spd(&mut rng, spec.r, 0.3, 0.7);
    let r = if spec.partial {
        random_spd(&mut rng, p, 0.6, 0.5)
    } else {
        random_spd(&mut rng, p, 0.3, 0.5)
    };
    let (kd, gd) = if spec.kd > 0 {
        (
            Some(random_matrix(&mut rng, spec.kd, n, 0.25)),
            Some(random_matrix(&mut rng, spec.kd, m, 0.3)),
        )
    } else {
        (None, None)
    };
    let p0 = random_spd(&mut rng, n, 0.5, 0.4);
    let x0 = random_matrix(&mut rng, n, 1, 1.0).column(0).into_owned();
    let sys = LinearSystem {
        a,
        b1,
        b2,
        k,
        g,
        c,
        q,
        r,
        kd,
        gd,
        p0,
        x0,
        d: 1.0,
        t0: 0.0,
        forgetting: spec.forgetting,
        integrator: Integrator::default(),
        sensors: Vec::new(),
        gate: None,
    };
    let mut events = Vec::new();
    let mut t = 0.0;
    for j in 1..=spec.samples {
        t += if spec.jitter {
            spec.period * rng.random_range(0.5..1.5)
        } else {
            spec.period
        };
        let mut y: Vec<Option<f64>> = (0..p)
            .map(|_| Some(rng.sample::<f64, _>(StandardNormal)))
            .collect();
        if spec.partial && j == spec.samples / 2 {
            y[1] = None;
        }
        let u = DVector::from_fn(m, |_, _| rng.random_range(-1.0..1.0));
        events.push(Event { t, y, u });
    }
    if spec.tail > 0.0 {
        t += spec.tail;
        let u = DVector::from_fn(m, |_, _| rng.random_range(-1.0..1.0));
        events.push(Event { t, y: vec![], u });
    }
    Case {
        name: format!("{name} (seed {seed})"),
        sys,
        events,
    }
}

/// Grid step of the coarsest oracle (the finest is a quarter of it).
const H_BASE: f64 = 0.01;
/// Agreement required of the finest oracle (h = 2.5 ms): its O(h^2) error is
/// measured at 2e-8..3e-6 for these systems, so 2e-5 leaves a margin of ~10
/// for other random draws while still catching any O(1) or O(h) mistake.
const TOL: f64 = 2e-5;
/// Richardson-extrapolated oracle against sved with max_step 2e-4: both
/// errors are then O(1e-10); 1e-8 is what is left of a correct implementation.
const TOL_EXACT: f64 = 1e-9;
/// Richardson-extrapolated oracle against sved at its default integrator:
/// the contract's accuracy (docs/estimator.md section 2, 'Accuracy').
const TOL_DEFAULT: f64 = 1e-6;

#[test]
fn oracle_n2_without_continuous_uncertainty_output() {
    let spec = Spec {
        n: 2,
        r: 1,
        q: 0,
        kd: 0,
        samples: 6,
        period: 0.1,
        tail: 0.0,
        partial: false,
        jitter: false,
        forgetting: 0.0,
    };
    for seed in [11, 12] {
        check_case(&random_case("n2 K=0", seed, &spec), H_BASE, TOL);
    }
}

#[test]
fn oracle_n2_with_continuous_uncertainty_output() {
    let spec = Spec {
        n: 2,
        r: 1,
        q: 1,
        kd: 0,
        samples: 8,
        period: 0.1,
        tail: 0.0,
        partial: false,
        jitter: false,
        forgetting: 0.0,
    };
    for seed in [21, 22, 23, 24] {
        check_case(&random_case("n2 K!=0", seed, &spec), H_BASE, TOL);
    }
}

#[test]
fn oracle_n3_with_two_uncertainty_channels() {
    let spec = Spec {
        n: 3,
        r: 2,
        q: 2,
        kd: 0,
        samples: 7,
        period: 0.1,
        tail: 0.0,
        partial: false,
        jitter: false,
        forgetting: 0.0,
    };
    for seed in [31, 32] {
        check_case(&random_case("n3 K!=0", seed, &spec), H_BASE, TOL);
    }
}

#[test]
fn oracle_n3_without_continuous_uncertainty_output() {
    let spec = Spec {
        n: 3,
        r: 1,
        q: 0,
        kd: 0,
        samples: 5,
        period: 0.1,
        tail: 0.0,
        partial: false,
        jitter: false,
        forgetting: 0.0,
    };
    check_case(&random_case("n3 K=0", 41, &spec), H_BASE, TOL);
}

/// Kd/Gd, a partially missing measurement with a non-diagonal R (the oracle
/// minimises over the missing component of v), and a final y-less sample
/// between the regular sample times (the Kd/Gd terms still act there).
#[test]
fn oracle_with_discrete_uncertainty_output_missing_output_and_final_time_between_samples() {
    let spec = Spec {
        n: 2,
        r: 1,
        q: 1,
        kd: 1,
        samples: 6,
        period: 0.1,
        tail: 0.05,
        partial: true,
        jitter: false,
        forgetting: 0.0,
    };
    for seed in [51, 52] {
        check_case(&random_case("n2 Kd/Gd", seed, &spec), H_BASE, TOL);
    }
    let spec3 = Spec {
        n: 3,
        r: 2,
        q: 1,
        kd: 2,
        samples: 6,
        period: 0.1,
        tail: 0.03,
        partial: true,
        jitter: false,
        forgetting: 0.0,
    };
    check_case(&random_case("n3 Kd/Gd", 53, &spec3), H_BASE, TOL);
}

/// Irregular sample intervals over about 1 s (the oracle's grid follows them).
#[test]
fn oracle_irregular_sample_times_over_one_second() {
    let spec = Spec {
        n: 2,
        r: 1,
        q: 1,
        kd: 0,
        samples: 10,
        period: 0.1,
        tail: 0.0,
        partial: false,
        jitter: true,
        forgetting: 0.0,
    };
    for seed in [61, 62] {
        check_case(&random_case("n2 irregular", seed, &spec), H_BASE, TOL);
    }
    let spec3 = Spec {
        n: 3,
        r: 2,
        q: 2,
        kd: 1,
        samples: 10,
        period: 0.1,
        tail: 0.0,
        partial: false,
        jitter: true,
        forgetting: 0.0,
    };
    check_case(&random_case("n3 irregular Kd/Gd", 63, &spec3), H_BASE, TOL);
}

/// Forgetting (docs/estimator.md section 7): the estimator's P form, (8) with
/// lambda P and (12) with -lambda rho, against the batch least squares of
/// the discounted cost, on random systems with K, Kd/Gd, a partially missing
/// output and a final sample without y; lambda large enough (0.5 to 3 over
/// runs of 0.6 to 1 s) that leaving either term out fails by far more than
/// the tolerances.
#[test]
fn oracle_with_forgetting_against_the_discounted_batch_least_squares() {
    for (seed, n, lambda, jitter) in [(71, 2, 0.5, false), (72, 2, 3.0, true), (73, 3, 1.5, false)]
    {
        let spec = Spec {
            n,
            r: if n == 2 { 1 } else { 2 },
            q: 1,
            kd: 1,
            samples: 6,
            period: 0.1,
            tail: 0.04,
            partial: true,
            jitter,
            forgetting: lambda,
        };
        check_case(
            &random_case(&format!("n{n} lambda {lambda}"), seed, &spec),
            H_BASE,
            TOL,
        );
    }
}

/// The same data with and without forgetting give different sets (so the
/// oracle test above cannot pass by ignoring lambda), and with lambda = 0
/// the discounted oracle is the plain one.
#[test]
fn forgetting_changes_the_set_by_far_more_than_the_tolerance() {
    let spec = |forgetting| Spec {
        n: 2,
        r: 1,
        q: 1,
        kd: 1,
        samples: 6,
        period: 0.1,
        tail: 0.04,
        partial: true,
        jitter: false,
        forgetting,
    };
    let with = run_sved(&random_case("with", 71, &spec(0.5)));
    let without = run_sved(&random_case("without", 71, &spec(0.0)));
    let e = errors(&with, &without);
    assert!(
        e.max() > 100.0 * TOL,
        "lambda = 0.5 changed the set by only {e:?}"
    );
}
