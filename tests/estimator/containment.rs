//! Monte Carlo containment (docs/estimator.md sections 1-2): whenever the true
//! system satisfies the IQC at every horizon, its state lies in the SVE's set
//! X(s) = {x : (x - xhat)'P^-1(x - xhat) <= d + rho} at every sample.
//!
//! The true systems are linear uncertain systems with an admissible
//! uncertainty w(t) = Delta(t) z(t), |Delta(t)| <= 1 and Q = I (so
//! w'Qw <= |z|^2 pointwise), an initial state with
//! (x(0)-x0)'N(x(0)-x0) <= 0.45 d and measurement noise with
//! sum_j v_j'R v_j <= 0.45 d over the whole run (plus, in the family with
//! Kd/Gd, a noise part bounded by the discrete uncertainty output). The truth
//! is integrated by RK4 at a step 100x below the sample period, together with
//! the IQC's integrals, and the IQC is checked at every sample before the
//! set is.
//!
//! Containment follows from a sharper statement, also checked: the value
//! function at the true state is at most the cost of the true trajectory,
//! V(x(s), s) <= (x(0)-x0)'N(x(0)-x0) + int (w'Qw - |z|^2) + sum (v'Rv - |z_d|^2),
//! because the true (x(0), w, v) is one of the candidates V minimises over.
//!
//! A negative control (noise energy 50x the budget) shows the check can fail.

use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use sved::core::model::{HtsModel, LinearSystem};
use sved::core::simulation::{Simulation, SimulationConfig};
use sved::core::sve::Integrator;
use sved::core::{Estimator, Measurement, Model};

use crate::support::{randn, random_matrix, random_spd, shifted_a, unit_vector};

/// Sample period of the linear runs, s.
const PERIOD: f64 = 0.1;
/// Samples per run (5 s).
const SAMPLES: usize = 50;
/// RK4 steps of the truth per sample period.
const SUBSTEPS: usize = 100;
/// Share of d given to the initial state and to the measurement noise each.
const SHARE: f64 = 0.45;

// ------------------------------------------------------------ scenarios

/// Time-varying uncertainty Delta(t) (r x q) with |Delta(t)| <= a <= 1.
#[derive(Clone, Debug)]
enum Uncertainty {
    /// a sin(omega t + phase), scalar (r = q = 1).
    Sine { a: f64, omega: f64, phase: f64 },
    /// +-a, the sign flipping at random RK4-step boundaries, scalar.
    Switching { a: f64, flip_probability: f64 },
    /// a times a rotation by omega t + phase (r = q = 2): |Delta| = a exactly.
    Rotation { a: f64, omega: f64, phase: f64 },
}

/// Measurement noise shape before it is scaled to its energy budget.
#[derive(Clone, Copy, Debug)]
enum NoiseShape {
    White,
    /// White plus a few large spikes holding most of the energy.
    Bursts,
    /// Slow sinusoids per output (correlated in time).
    Sinusoidal,
}

#[derive(Clone, Copy, Debug)]
enum Family {
    /// n = 2, sinusoidal Delta, open-loop sinusoidal control.
    SineN2,
    /// n = 2, switching-sign Delta, output feedback on y_j.
    SwitchingFeedbackN2,
    /// n = 3, two uncertainty channels with a rotating Delta, C 2 x 3.
    RotationN3,
    /// n = 2, Kd/Gd with a discrete uncertainty acting on the measurement.
    DiscreteN2,
}

struct Scenario {
    family: Family,
    sys: LinearSystem,
    delta: Uncertainty,
    /// x(0).
    x_init: DVector<f64>,
    /// Noise v_j not tied to z_d (already scaled to its energy).
    noise: Vec<DVector<f64>>,
    /// Discrete uncertainty: v_j also gets L^-T e_j delta_j z_d(t_j) / sqrt(2).
    discrete: Vec<(DVector<f64>, f64)>,
    /// u_j = amp sin(omega t_j) - F y_(j or j-1).
    u_amp: f64,
    u_omega: f64,
    feedback: Option<DMatrix<f64>>,
}

fn family_of(run: usize) -> Family {
    match run % 4 {
        0 => Family::SineN2,
        1 => Family::SwitchingFeedbackN2,
        2 => Family::RotationN3,
        _ => Family::DiscreteN2,
    }
}

/// Builds run `run`'s scenario. `noise_factor` scales the energy of the free
/// noise relative to its admissible budget (1 = admissible, up to the budget).
fn scenario(run: usize, noise_factor: f64) -> Scenario {
    let family = family_of(run);
    let mut rng = StdRng::seed_from_u64(1000 + run as u64);
    let (n, ch) = match family {
        Family::RotationN3 => (3, 2),
        _ => (2, 1),
    };
    let (m, p) = (1usize, 2usize);
    let a = shifted_a(&mut rng, n, -0.8..0.3);
    let b1 = random_matrix(&mut rng, n, ch, 0.6);
    let b2 = random_matrix(&mut rng, n, m, 1.0);
    let k = random_matrix(&mut rng, ch, n, 0.3);
    let g = random_matrix(&mut rng, ch, m, 0.2);
    let c = random_matrix(&mut rng, p, n, 1.0) + DMatrix::identity(p, n);
    let r = random_spd(&mut rng, p, 0.4, 0.5);
    let p0 = random_spd(&mut rng, n, 0.4, 0.3);
    let x0 = DVector::from_fn(n, |_, _| randn(&mut rng));
    let d = rng.random_range(0.5..2.0);
    let (kd, gd) = match family {
        Family::DiscreteN2 => {
            // Kd'Kd <= C'RC / 2, so that a sample never removes information
            // (M + C'RC - Kd'Kd stays positive definite: the set stays bounded).
            let mut kd = random_matrix(&mut rng, 1, n, 0.3);
            let floor = (c.transpose() * &r * &c).symmetric_eigenvalues().min();
            let cap = (0.5 * floor).sqrt();
            if kd.norm() > cap {
                kd *= cap / kd.norm();
            }
            (Some(kd), Some(random_matrix(&mut rng, 1, m, 0.2)))
        }
        _ => (None, None),
    };
    let sys = LinearSystem {
        a,
        b1,
        b2,
        k,
        g,
        c,
        q: DMatrix::identity(ch, ch),
        r,
        kd,
        gd,
        p0,
        x0,
        d,
        t0: 0.0,
        forgetting: 0.0,
        integrator: Integrator::default(),
        sensors: Vec::new(),
        gate: None,
    };

    let amp = rng.random_range(0.3..=1.0);
    let delta = match family {
        Family::SineN2 | Family::DiscreteN2 => Uncertainty::Sine {
            a: amp * if rng.random::<bool>() { 1.0 } else { -1.0 },
            omega: rng.random_range(0.5..8.0),
            phase: rng.random_range(0.0..std::f64::consts::TAU),
        },
        Family::SwitchingFeedbackN2 => Uncertainty::Switching {
            a: amp,
            flip_probability: rng.random_range(0.001..0.05),
        },
        Family::RotationN3 => Uncertainty::Rotation {
            a: amp,
            omega: rng.random_range(0.5..5.0),
            phase: rng.random_range(0.0..std::f64::consts::TAU),
        },
    };

    // x(0) = x0 + sqrt(share d) zeta L e with P0 = L L', |e| = 1, zeta <= 1:
    // (x(0)-x0)'N(x(0)-x0) = share d zeta^2.
    let l0 = sys.p0.clone().cholesky().expect("P0 positive definite").l();
    let zeta = rng.random_range(0.5..=1.0);
    let x_init = &sys.x0 + &l0 * unit_vector(&mut rng, n) * ((SHARE * d).sqrt() * zeta);

    // Free noise, scaled to its energy: share d (share d / 2 in the Kd/Gd
    // family, where |a + b|_R^2 <= 2|a|_R^2 + 2|b|_R^2 splits v in two).
    let shape = match rng.random_range(0..3) {
        0 => NoiseShape::White,
        1 => NoiseShape::Bursts,
        _ => NoiseShape::Sinusoidal,
    };
    let freq: Vec<f64> = (0..p).map(|_| rng.random_range(0.2..2.0)).collect();
    let mut noise: Vec<DVector<f64>> = (1..=SAMPLES)
        .map(|j| {
            let t = j as f64 * PERIOD;
            DVector::from_fn(p, |i, _| match shape {
                NoiseShape::White => randn(&mut rng),
                NoiseShape::Bursts => {
                    let spike = if rng.random::<f64>() < 0.05 {
                        20.0
                    } else {
                        1.0
                    };
                    spike * randn(&mut rng)
                }
                NoiseShape::Sinusoidal => (std::f64::consts::TAU * freq[i] * t + i as f64).sin(),
            })
        })
        .collect();
    let energy: f64 = noise.iter().map(|v| v.dot(&(&sys.r * v))).sum();
    let budget = match family {
        Family::DiscreteN2 => SHARE * d / 2.0,
        _ => SHARE * d,
    };
    let fill = rng.random_range(0.8..=1.0);
    let scale = (noise_factor * fill * budget / energy).sqrt();
    for v in &mut noise {
        *v *= scale;
    }
    let discrete = match family {
        Family::DiscreteN2 => (0..SAMPLES)
            .map(|_| (unit_vector(&mut rng, p), rng.random_range(-1.0..=1.0)))
            .collect(),
        _ => Vec::new(),
    };
    let feedback = match family {
        Family::SwitchingFeedbackN2 => Some(sys.b2.transpose() * 0.3),
        _ => None,
    };
    Scenario {
        family,
        delta,
        x_init,
        noise,
        discrete,
        u_amp: rng.random_range(0.0..2.0),
        u_omega: rng.random_range(0.5..4.0),
        feedback,
        sys,
    }
}

// ------------------------------------------------------------ the truth

/// Delta at time t; `sign` is the switching sign held over the current RK4 step.
fn delta_at(delta: &Uncertainty, t: f64, sign: f64) -> DMatrix<f64> {
    match *delta {
        Uncertainty::Sine { a, omega, phase } => {
            DMatrix::from_element(1, 1, a * (omega * t + phase).sin())
        }
        Uncertainty::Switching { a, .. } => DMatrix::from_element(1, 1, a * sign),
        Uncertainty::Rotation { a, omega, phase } => {
            let (s, c) = (omega * t + phase).sin_cos();
            DMatrix::from_row_slice(2, 2, &[a * c, -a * s, a * s, a * c])
        }
    }
}

/// d/dt of (x, int w'Qw, int |z|^2) for the true system, Q = I.
fn truth_rhs(
    sys: &LinearSystem,
    delta: &DMatrix<f64>,
    x: &DVector<f64>,
    u: &DVector<f64>,
) -> (DVector<f64>, f64, f64) {
    let z = &sys.k * x + &sys.g * u;
    let w = delta * &z;
    let dx = &sys.a * x + &sys.b1 * &w + &sys.b2 * u;
    (dx, w.norm_squared(), z.norm_squared())
}

/// What a run found: the worst containment ratio and whether every check held.
struct RunResult {
    /// Largest (x - xhat)'P^-1(x - xhat) / (d + rho) over the samples.
    worst_ratio: f64,
    /// First sample at which the truth was outside, unrealizable or unverifiable.
    failure: Option<(usize, String)>,
    /// First sample at which the IQC was violated (expected only in the negative control).
    iqc_violated: Option<usize>,
    /// Smallest (cost of the true trajectory) - V(truth) over the samples.
    min_slack: f64,
}

/// Runs one scenario. With `strict`, panics at the first failed check (run,
/// sample and margin in the message); otherwise reports it.
fn run(run: usize, sc: &Scenario, strict: bool) -> RunResult {
    let sys = &sc.sys;
    let n = sys.states();
    let nmat = sys.p0.clone().cholesky().expect("P0").inverse();
    let lr = sys.r.clone().cholesky().expect("R").l();
    let e0 = &sc.x_init - &sys.x0;
    let init_cost = e0.dot(&(&nmat * &e0));
    let mut est = Estimator::new(&Model::Linear(sys.clone()));
    let mut rng = StdRng::seed_from_u64(77 + run as u64);

    let mut x = sc.x_init.clone();
    let mut u = DVector::<f64>::zeros(sys.controls());
    let mut y_prev = DVector::<f64>::zeros(sys.outputs());
    let (mut int_w, mut int_z, mut sum_v, mut sum_zd) = (0.0, 0.0, 0.0, 0.0);
    let mut sign = 1.0;
    let h = PERIOD / SUBSTEPS as f64;
    let mut result = RunResult {
        worst_ratio: 0.0,
        failure: None,
        iqc_violated: None,
        min_slack: f64::INFINITY,
    };
    for j in 1..=SAMPLES {
        // Truth over (t_{j-1}, t_j] with u held.
        let t_start = (j - 1) as f64 * PERIOD;
        for i in 0..SUBSTEPS {
            let t = t_start + i as f64 * h;
            if let Uncertainty::Switching {
                flip_probability, ..
            } = sc.delta
                && rng.random::<f64>() < flip_probability
            {
                sign = -sign;
            }
            let d1 = delta_at(&sc.delta, t, sign);
            let d2 = delta_at(&sc.delta, t + 0.5 * h, sign);
            let d3 = delta_at(&sc.delta, t + h, sign);
            let (k1, w1, z1) = truth_rhs(sys, &d1, &x, &u);
            let x2 = &x + &k1 * (0.5 * h);
            let (k2, w2, z2) = truth_rhs(sys, &d2, &x2, &u);
            let x3 = &x + &k2 * (0.5 * h);
            let (k3, w3, z3) = truth_rhs(sys, &d2, &x3, &u);
            let x4 = &x + &k3 * h;
            let (k4, w4, z4) = truth_rhs(sys, &d3, &x4, &u);
            x += (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
            int_w += (w1 + 2.0 * (w2 + w3) + w4) * (h / 6.0);
            int_z += (z1 + 2.0 * (z2 + z3) + z4) * (h / 6.0);
        }
        let t = j as f64 * PERIOD;
        // Control applied from t_j on; with Kd/Gd it must not depend on y_j
        // (v_j depends on z_d(t_j) = Kd x + Gd u_j), so it uses y_{j-1}.
        let mut v = sc.noise[j - 1].clone();
        let y_fb = match sc.family {
            Family::DiscreteN2 => y_prev.clone(),
            _ => &sys.c * &x + &v,
        };
        let mut u_new = DVector::from_element(1, sc.u_amp * (sc.u_omega * t).sin());
        if let Some(f) = &sc.feedback {
            u_new -= f * &y_fb;
        }
        if let (Some(kd), Some(gd)) = (&sys.kd, &sys.gd) {
            let zd = kd * &x + gd * &u_new;
            let (e, dj) = &sc.discrete[j - 1];
            // a = L^-T e dj z_d / sqrt(2): a'Ra = |e dj z_d|^2 / 2 <= |z_d|^2 / 2.
            let a = lr
                .transpose()
                .solve_upper_triangular(&(e * (dj * zd[0] / 2f64.sqrt())))
                .expect("R factor");
            v += a;
            sum_zd += zd.norm_squared();
        }
        sum_v += v.dot(&(&sys.r * &v));
        let y = &sys.c * &x + &v;
        y_prev = y.clone();
        u = u_new;

        let lhs = init_cost + int_w + sum_v;
        let rhs = sys.d + int_z + sum_zd;
        if lhs > rhs && result.iqc_violated.is_none() {
            result.iqc_violated = Some(j);
        }
        if strict {
            assert!(
                lhs <= rhs,
                "run {run} ({:?}), sample {j}: test construction broke the IQC: {lhs:.6e} > {rhs:.6e}",
                sc.family
            );
        }

        let yv: Vec<Option<f64>> = y.iter().map(|&v| Some(v)).collect();
        est.step(&Measurement {
            t,
            y: &yv,
            u: Some(u.as_slice()),
        })
        .unwrap_or_else(|e| panic!("run {run}, sample {j}: step refused: {e}"));
        let view = est.sve_view();
        let fail = |msg: String, result: &mut RunResult| {
            if strict {
                panic!(
                    "run {run} ({:?}), sample {j} (t = {t:.2}): {msg}",
                    sc.family
                );
            }
            if result.failure.is_none() {
                result.failure = Some((j, msg));
            }
        };
        if !view.verifiable {
            fail("not verifiable".into(), &mut result);
            continue;
        }
        let p = DMatrix::from_column_slice(n, n, view.p);
        let Some(chol) = p.clone().cholesky() else {
            fail("P not positive definite".into(), &mut result);
            continue;
        };
        let xhat = DVector::from_column_slice(view.centre);
        let e = &x - &xhat;
        let q = e.dot(&chol.solve(&e));
        let level = view.d + view.rho;
        let bound = level * (1.0 + 1e-9) + 1e-12;
        if !view.realizable() {
            fail(
                format!("not realizable: d + rho = {level:.6e}"),
                &mut result,
            );
            continue;
        }
        result.worst_ratio = result.worst_ratio.max(q / level);
        if q > bound {
            fail(
                format!(
                    "truth outside the set: (x-xhat)'P^-1(x-xhat) = {q:.9e} > (d + rho) = {level:.9e}, margin {:.3e}",
                    bound - q
                ),
                &mut result,
            );
            continue;
        }
        if strict {
            // The sharper statement: V(x(t_j)) <= cost of the true trajectory.
            let value = q - view.rho;
            let cost = init_cost + int_w - int_z + sum_v - sum_zd;
            let tol = 1e-7 * (1.0 + q + view.rho.abs() + cost.abs());
            result.min_slack = result.min_slack.min(cost - value);
            assert!(
                value <= cost + tol,
                "run {run} ({:?}), sample {j}: V(truth) = {value:.9e} exceeds the true \
                 trajectory's cost {cost:.9e} (margin {:.3e})",
                sc.family,
                cost + tol - value
            );
        }
    }
    result
}

/// Number of runs in the Monte Carlo (each family gets a quarter).
const RUNS: usize = 120;

#[test]
fn truth_stays_in_the_set_for_admissible_uncertainty() {
    let started = std::time::Instant::now();
    let mut worst = [0.0f64; 4];
    let mut slack = f64::INFINITY;
    for r in 0..RUNS {
        let sc = scenario(r, 1.0);
        let res = run(r, &sc, true);
        assert!(res.failure.is_none() && res.iqc_violated.is_none());
        let f = r % 4;
        worst[f] = worst[f].max(res.worst_ratio);
        slack = slack.min(res.min_slack);
    }
    println!(
        "{RUNS} admissible runs x {SAMPLES} samples: all contained; worst (x-xhat)'P^-1(x-xhat)/(d+rho) \
         per family [SineN2, SwitchingFeedbackN2, RotationN3, DiscreteN2] = {:.3?}; \
         smallest (true cost - V(truth)) = {slack:.3e}; {:.2} s",
        worst,
        started.elapsed().as_secs_f64()
    );
}

/// Negative control: the same runs with 50x the admissible noise energy.
/// The IQC is then violated and the check must fail (truth outside the set,
/// or the model invalidated) in a clear majority of runs.
#[test]
fn excessive_noise_breaks_containment_in_most_runs() {
    let mut failed = 0usize;
    let mut unrealizable = 0usize;
    let mut violated = 0usize;
    for r in 0..RUNS {
        let sc = scenario(r, 50.0);
        let res = run(r, &sc, false);
        if res.iqc_violated.is_some() {
            violated += 1;
        }
        if let Some((_, msg)) = &res.failure {
            failed += 1;
            if msg.starts_with("not realizable") {
                unrealizable += 1;
            }
        }
    }
    println!(
        "negative control: {failed}/{RUNS} runs failed the check ({unrealizable} by d + rho < 0), \
         IQC violated in {violated}/{RUNS}"
    );
    assert!(
        failed * 4 >= RUNS * 3,
        "with 50x the noise budget only {failed}/{RUNS} runs failed the containment check: \
         the check looks vacuous"
    );
}

/// The HTS path (paper's model, constant bounds over 50..100 kg) against the
/// nonlinear simulator at 75 kg for 20 s. Empirical: the nonlinear plant is
/// not exactly inside the linear uncertain model, so this is not a theorem.
#[test]
fn hts_truth_stays_in_the_set() {
    let model = HtsModel::paper();
    let mut est = Estimator::new(&Model::Hts(model));
    let sim = Simulation::new(SimulationConfig {
        mass: 75.0,
        duration: 20.0,
        ..Default::default()
    });
    let mut worst: f64 = 0.0;
    let mut count = 0usize;
    for s in sim {
        est.step(&Measurement {
            t: s.t,
            y: &[Some(s.y[0]), Some(s.y[1])],
            u: Some(&[s.u]),
        })
        .unwrap_or_else(|e| panic!("HTS sample {}: step refused: {e}", s.index));
        let view = est.sve_view();
        assert!(
            view.verifiable && view.realizable(),
            "HTS sample {} (t = {:.2}): verifiable {}, d + rho = {:.6e}",
            s.index,
            s.t,
            view.verifiable,
            view.d + view.rho
        );
        let p = DMatrix::from_column_slice(2, 2, view.p);
        let e = DVector::from_column_slice(&s.x) - DVector::from_column_slice(view.centre);
        let q = e.dot(&p.cholesky().expect("P positive definite").solve(&e));
        let level = view.d + view.rho;
        let bound = level * (1.0 + 1e-9) + 1e-12;
        assert!(
            q <= bound,
            "HTS sample {} (t = {:.2}): truth outside the set: {q:.9e} > d + rho = {level:.9e}, margin {:.3e}",
            s.index,
            s.t,
            bound - q
        );
        worst = worst.max(q / level);
        count += 1;
    }
    assert_eq!(count, 2000, "the simulation stopped early (fallen?)");
    println!(
        "HTS 75 kg, {count} samples: contained; worst (x-xhat)'P^-1(x-xhat)/(d+rho) = {worst:.4}"
    );
}
