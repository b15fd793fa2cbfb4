//! The default SVE integrator against a tight-tolerance integration of the
//! same equations (docs/estimator.md section 2, 'Accuracy'): over a 20 s HTS run,
//! P, xhat and rho agree to a relative error of 1e-6 or better.
//!
//! The reference is written here, independently of the crate: an adaptive
//! Dormand-Prince 5(4) integrator at relative tolerance 1e-11, and the
//! sample jump in its Kalman form (valid for Kd = 0):
//! K = P- C'(R^-1 + C P- C')^-1, xhat = xhat- + K e, P = P- - K C P-,
//! rho = rho- - e'(R^-1 + C P- C')^-1 e, e = y - C xhat-.

use nalgebra::{Matrix2, Vector2};
use sved::core::estimator::{Estimator, Measurement};
use sved::core::model::{HtsModel, Model};
use sved::core::simulation::{Simulation, SimulationConfig};

/// (P11, P12, P22, x1, x2, rho).
type State = [f64; 6];

#[derive(Clone, Copy)]
struct Flow {
    alpha: f64,
    beta: f64,
    k_alpha: f64,
    k_beta: f64,
    q: f64,
    u: f64,
}

impl Flow {
    /// P' = AP + PA' + B1 Q^-1 B1' + P K'K P, xhat' = (A + PK'K) xhat + (B2 + PK'G) u,
    /// rho' = |K xhat + G u|^2 with A = [[0,1],[alpha,0]], K = [k_alpha, 0], G = k_beta.
    fn f(&self, s: &State) -> State {
        let p = Matrix2::new(s[0], s[1], s[1], s[2]);
        let x = Vector2::new(s[3], s[4]);
        let a = Matrix2::new(0.0, 1.0, self.alpha, 0.0);
        let k = Vector2::new(self.k_alpha, 0.0);
        let kk = k * k.transpose();
        let dp = a * p + p * a.transpose() + Matrix2::new(0.0, 0.0, 0.0, 1.0 / self.q) + p * kk * p;
        let z = k.dot(&x) + self.k_beta * self.u;
        let dx = (a + p * kk) * x + (Vector2::new(0.0, self.beta) + p * k * self.k_beta) * self.u;
        [dp[(0, 0)], dp[(0, 1)], dp[(1, 1)], dx[0], dx[1], z * z]
    }
}

fn axpy(y: &State, h: f64, terms: &[(f64, &State)]) -> State {
    let mut out = *y;
    for (c, k) in terms {
        for i in 0..6 {
            out[i] += h * c * k[i];
        }
    }
    out
}

/// Adaptive Dormand-Prince 5(4) from 0 to `dt`.
fn dopri(flow: &Flow, mut y: State, dt: f64, rtol: f64) -> State {
    let mut t = 0.0;
    let mut h = dt / 4.0;
    while t < dt {
        if t + h > dt {
            h = dt - t;
        }
        let k1 = flow.f(&y);
        let k2 = flow.f(&axpy(&y, h, &[(1.0 / 5.0, &k1)]));
        let k3 = flow.f(&axpy(&y, h, &[(3.0 / 40.0, &k1), (9.0 / 40.0, &k2)]));
        let k4 = flow.f(&axpy(
            &y,
            h,
            &[(44.0 / 45.0, &k1), (-56.0 / 15.0, &k2), (32.0 / 9.0, &k3)],
        ));
        let k5 = flow.f(&axpy(
            &y,
            h,
            &[
                (19372.0 / 6561.0, &k1),
                (-25360.0 / 2187.0, &k2),
                (64448.0 / 6561.0, &k3),
                (-212.0 / 729.0, &k4),
            ],
        ));
        let k6 = flow.f(&axpy(
            &y,
            h,
            &[
                (9017.0 / 3168.0, &k1),
                (-355.0 / 33.0, &k2),
                (46732.0 / 5247.0, &k3),
                (49.0 / 176.0, &k4),
                (-5103.0 / 18656.0, &k5),
            ],
        ));
        let y5 = axpy(
            &y,
            h,
            &[
                (35.0 / 384.0, &k1),
                (500.0 / 1113.0, &k3),
                (125.0 / 192.0, &k4),
                (-2187.0 / 6784.0, &k5),
                (11.0 / 84.0, &k6),
            ],
        );
        let k7 = flow.f(&y5);
        let y4 = axpy(
            &y,
            h,
            &[
                (5179.0 / 57600.0, &k1),
                (7571.0 / 16695.0, &k3),
                (393.0 / 640.0, &k4),
                (-92097.0 / 339200.0, &k5),
                (187.0 / 2100.0, &k6),
                (1.0 / 40.0, &k7),
            ],
        );
        let mut err: f64 = 0.0;
        for i in 0..6 {
            let sc = 1e-14 + rtol * y[i].abs().max(y5[i].abs());
            err = err.max((y5[i] - y4[i]).abs() / sc);
        }
        if err <= 1.0 {
            t += h;
            y = y5;
        }
        let factor = if err == 0.0 {
            5.0
        } else {
            (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
        };
        h *= factor;
    }
    y
}

/// The Kalman-form jump with C = I.
fn jump(s: &State, r: &Matrix2<f64>, y: &Vector2<f64>) -> State {
    let p = Matrix2::new(s[0], s[1], s[1], s[2]);
    let x = Vector2::new(s[3], s[4]);
    let sm = r.try_inverse().unwrap() + p;
    let sinv = sm.try_inverse().unwrap();
    let e = y - x;
    let gain = p * sinv;
    let xn = x + gain * e;
    let pn = p - gain * p;
    let rho = s[5] - e.dot(&(sinv * e));
    [
        pn[(0, 0)],
        0.5 * (pn[(0, 1)] + pn[(1, 0)]),
        pn[(1, 1)],
        xn[0],
        xn[1],
        rho,
    ]
}

struct Errors {
    p: f64,
    x: f64,
    rho: f64,
}

/// Runs sved and the reference side by side and returns the worst relative
/// errors: P in Frobenius norm relative to |P_ref|; xhat and rho relative to
/// their largest magnitude over the run (both pass through zero).
fn compare(model: HtsModel, mass: f64) -> Errors {
    let sim = Simulation::new(SimulationConfig {
        mass,
        duration: 20.0,
        ..SimulationConfig::default()
    });
    let mut est = Estimator::new(&Model::Hts(model.clone()));
    let mut reference: State = [
        model.p0[(0, 0)],
        model.p0[(0, 1)],
        model.p0[(1, 1)],
        model.x0[0],
        model.x0[1],
        0.0,
    ];
    let mut t_prev = 0.0;
    let mut u_prev = 0.0;
    let (mut ep, mut ex, mut er) = (0.0f64, 0.0f64, 0.0f64);
    let (mut xmax, mut rmax) = (0.0f64, 0.0f64);
    for step in sim {
        let b = match &est {
            Estimator::Hts(h) => *h.bounds(),
            _ => unreachable!(),
        };
        let flow = Flow {
            alpha: b.alpha,
            beta: b.beta,
            k_alpha: b.k_alpha,
            k_beta: b.k_beta,
            q: model.q,
            u: u_prev,
        };
        reference = dopri(&flow, reference, step.t - t_prev, 1e-11);
        reference = jump(&reference, &model.r, &Vector2::new(step.y[0], step.y[1]));
        est.step(&Measurement {
            t: step.t,
            y: &[Some(step.y[0]), Some(step.y[1])],
            u: Some(&[step.u]),
        })
        .unwrap();
        t_prev = step.t;
        u_prev = step.u;
        let v = est.sve_view();
        assert!(v.verifiable);
        let pr = Matrix2::new(reference[0], reference[1], reference[1], reference[2]);
        let ps = Matrix2::from_column_slice(v.p);
        ep = ep.max((ps - pr).norm() / pr.norm());
        ex = ex.max(
            ((v.centre[0] - reference[3]).powi(2) + (v.centre[1] - reference[4]).powi(2)).sqrt(),
        );
        er = er.max((v.rho - reference[5]).abs());
        xmax = xmax.max((reference[3].powi(2) + reference[4].powi(2)).sqrt());
        rmax = rmax.max(reference[5].abs());
    }
    Errors {
        p: ep,
        x: ex / xmax,
        rho: er / rmax,
    }
}

fn check(name: &str, e: Errors) {
    println!(
        "{name}: relative error P {:.2e}, xhat {:.2e}, rho {:.2e}",
        e.p, e.x, e.rho
    );
    assert!(e.p <= 1e-6, "{name}: P relative error {:.3e} > 1e-6", e.p);
    assert!(
        e.x <= 1e-6,
        "{name}: xhat relative error {:.3e} > 1e-6",
        e.x
    );
    assert!(
        e.rho <= 1e-6,
        "{name}: rho relative error {:.3e} > 1e-6",
        e.rho
    );
}

#[test]
fn default_integrator_matches_tight_reference_without_identification() {
    check("constant bounds, 75 kg", compare(HtsModel::paper(), 75.0));
}

#[test]
fn default_integrator_matches_tight_reference_with_identification() {
    check(
        "identification, 75 kg",
        compare(HtsModel::paper_with_identification(), 75.0),
    );
}

#[test]
fn default_integrator_matches_tight_reference_at_the_range_ends() {
    check("constant bounds, 50 kg", compare(HtsModel::paper(), 50.0));
    check(
        "identification, 100 kg",
        compare(HtsModel::paper_with_identification(), 100.0),
    );
}

/// The step rule bounds the flow's rate by |P K'K| rather than |P| |K'K|:
/// the paper's P0 is large (370) only in the velocity, which K does not see,
/// so the first interval needs a few steps, not the 401 the looser bound
/// asked for (a 25-fold cost on every session's first sample). The
/// accuracy tests above start from that P0, so they cover this interval.
#[test]
fn the_first_interval_from_p0_takes_a_few_steps() {
    for model in [HtsModel::paper(), HtsModel::paper_with_identification()] {
        let mut est = Estimator::new(&Model::Hts(model));
        let steps = est
            .step_within(
                &Measurement {
                    t: 0.01,
                    y: &[Some(0.3), Some(0.0)],
                    u: Some(&[0.0]),
                },
                u32::MAX,
            )
            .unwrap()
            .rk4_steps;
        assert!((1..=10).contains(&steps), "{steps} RK4 steps");
    }
}
