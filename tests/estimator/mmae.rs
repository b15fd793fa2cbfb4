//! The MMAE (docs/estimator.md section 3) against a plain textbook Kalman filter
//! and Bayes' rule written here, independently of the crate; and the bank's
//! behaviour on the HTS.

use nalgebra::{Matrix2, SMatrix, U1, U2, Vector1, Vector2};
use proptest::prelude::*;
use sved::core::estimator::{Estimator, Measurement};
use sved::core::mmae::{Hypothesis, Mmae, MmaeConfig, Observation};
use sved::core::model::{HtsModel, Model};
use sved::core::simulation::{Simulation, SimulationConfig};

/// exp(M) by its Taylor series (fine for the small |M| of one sample interval).
fn expm_series(m: &Matrix2<f64>) -> Matrix2<f64> {
    let mut term = Matrix2::identity();
    let mut sum = Matrix2::identity();
    for k in 1..40 {
        term = term * m / k as f64;
        sum += term;
    }
    sum
}

/// Textbook discretisation by quadrature: Phi = e^{A dt}, Gamma = int e^{As} ds B,
/// Qd = int e^{As} B1 W B1' e^{A's} ds (composite Simpson, 400 panels).
fn discretise(
    a: &Matrix2<f64>,
    b: &Vector2<f64>,
    bwb: &Matrix2<f64>,
    dt: f64,
) -> (Matrix2<f64>, Vector2<f64>, Matrix2<f64>) {
    let n = 400;
    let h = dt / n as f64;
    let mut gamma = Vector2::zeros();
    let mut qd = Matrix2::zeros();
    for i in 0..=n {
        let w = if i == 0 || i == n {
            1.0
        } else if i % 2 == 1 {
            4.0
        } else {
            2.0
        };
        let e = expm_series(&(a * (i as f64 * h)));
        gamma += e * b * (w * h / 3.0);
        qd += e * bwb * e.transpose() * (w * h / 3.0);
    }
    (expm_series(&(a * dt)), gamma, qd)
}

struct Textbook {
    x: Vector2<f64>,
    p: Matrix2<f64>,
}

impl Textbook {
    fn predict(&mut self, d: &(Matrix2<f64>, Vector2<f64>, Matrix2<f64>), u: f64) {
        self.x = d.0 * self.x + d.1 * u;
        self.p = d.0 * self.p * d.0.transpose() + d.2;
    }
    /// Update with C = I and V; returns the Gaussian likelihood of the residual.
    fn update(&mut self, y: &Vector2<f64>, v: &Matrix2<f64>) -> f64 {
        let s = self.p + v;
        let si = s.try_inverse().unwrap();
        let r = y - self.x;
        let k = self.p * si;
        self.x += k * r;
        self.p = (Matrix2::identity() - k) * self.p;
        (-0.5 * r.dot(&(si * r))).exp() / (2.0 * std::f64::consts::PI * s.determinant().sqrt())
    }
}

/// The HTS-sized bank: 2 states, 1 control, 2 outputs.
type Bank = Mmae<U2, U1, U2>;

fn bank(masses: &[f64], floor: f64) -> (Bank, Vec<Hypothesis<U2, U1>>, MmaeConfig<U2, U2>) {
    let plant = sved::core::hts::HtsPlant::default();
    let hyps: Vec<_> = masses
        .iter()
        .map(|&m| Hypothesis {
            a: Matrix2::new(0.0, 1.0, plant.alpha(m), 0.0),
            b2: SMatrix::<f64, 2, 1>::new(0.0, plant.beta(m)),
        })
        .collect();
    let config = MmaeConfig {
        c: Matrix2::identity(),
        bwb: Matrix2::new(0.0, 0.0, 0.0, 3e-4),
        v: Matrix2::new(4e-6, 0.0, 0.0, 1e-4),
        probability_floor: floor,
    };
    let mmae = Mmae::new(
        hyps.clone(),
        config.clone(),
        Vector2::new(0.3, 0.0),
        Matrix2::new(3.6, 0.0, 0.0, 370.0),
    );
    (mmae, hyps, config)
}

#[test]
fn each_filter_matches_a_textbook_kalman_filter_and_bayes_rule() {
    let mmae = against_textbook(|_| 0.01);
    assert_eq!(mmae.state().cached_intervals, [0.01]);
}

/// Time stamps that jitter make every interval new: the bank derives each
/// from the one it holds ([`sved::core::discretize::zoh_extend`]), and must
/// still match the textbook filter discretised over the actual interval.
#[test]
fn with_jittered_intervals_each_filter_still_matches_the_textbook_filter() {
    let mmae = against_textbook(|k| 0.01 + 4e-4 * (k as f64 * 2.399).sin());
    assert_eq!(
        mmae.state().cached_intervals.len(),
        1,
        "every later interval derived from the first"
    );
}

/// Runs a 3-hypothesis bank and the textbook filters over 1 s of the HTS
/// simulation, sample k predicted over `dt(k)`; returns the bank.
fn against_textbook(dt: impl Fn(usize) -> f64) -> Bank {
    let masses = [55.0, 75.0, 95.0];
    let (mut mmae, hyps, cfg) = bank(&masses, 0.0);
    let mut kf: Vec<Textbook> = (0..3)
        .map(|_| Textbook {
            x: Vector2::new(0.3, 0.0),
            p: Matrix2::new(3.6, 0.0, 0.0, 370.0),
        })
        .collect();
    let mut prob = [1.0 / 3.0; 3];
    let sim = Simulation::new(SimulationConfig {
        mass: 75.0,
        duration: 1.0,
        ..Default::default()
    });
    let mut u_prev = 0.0;
    for (k, step) in sim.enumerate() {
        let dt = dt(k);
        let y = Vector2::new(step.y[0], step.y[1]);
        mmae.step(
            dt,
            &Vector1::new(u_prev),
            Some(&Observation {
                values: y,
                mask: 0b11,
            }),
        );
        let mut lik = [0.0; 3];
        for i in 0..3 {
            let d = discretise(&hyps[i].a, &Vector2::new(0.0, hyps[i].b2[1]), &cfg.bwb, dt);
            kf[i].predict(&d, u_prev);
            lik[i] = kf[i].update(&y, &cfg.v);
        }
        let ll = mmae.log_likelihoods().expect("a measurement was scored");
        for i in 0..3 {
            let d = (ll[i] - lik[i].ln()).abs();
            assert!(
                d < 1e-8,
                "t = {}: log-likelihood {i} differs by {d:e}",
                step.t
            );
        }
        let total: f64 = (0..3).map(|i| prob[i] * lik[i]).sum();
        if total > 0.0 && total.is_finite() {
            for i in 0..3 {
                prob[i] = prob[i] * lik[i] / total;
            }
        }
        for i in 0..3 {
            let f = &mmae.filters()[i];
            let ex = (f.x - kf[i].x).norm() / kf[i].x.norm().max(1e-3);
            let ep = (f.p - kf[i].p).norm() / kf[i].p.norm();
            assert!(
                ex < 1e-8,
                "t = {}: filter {i} mean differs by {ex:e}",
                step.t
            );
            assert!(
                ep < 1e-8,
                "t = {}: filter {i} covariance differs by {ep:e}",
                step.t
            );
            let dp = (mmae.probabilities()[i] - prob[i]).abs();
            assert!(
                dp < 1e-9,
                "t = {}: probability {i} differs by {dp:e}",
                step.t
            );
        }
        u_prev = step.u;
    }
    mmae
}

#[test]
fn missing_outputs_use_the_marginal_and_no_output_leaves_the_probabilities() {
    let (mut mmae, hyps, cfg) = bank(&[60.0, 80.0], 1e-9);
    let mut kf = Textbook {
        x: Vector2::new(0.3, 0.0),
        p: Matrix2::new(3.6, 0.0, 0.0, 370.0),
    };
    // Only theta observed: a scalar update with V_oo = V[0][0].
    mmae.step(
        0.01,
        &Vector1::new(0.0),
        Some(&Observation {
            values: Vector2::new(0.28, 0.0),
            mask: 0b01,
        }),
    );
    let d = discretise(
        &hyps[0].a,
        &Vector2::new(0.0, hyps[0].b2[1]),
        &cfg.bwb,
        0.01,
    );
    kf.predict(&d, 0.0);
    let s = kf.p[(0, 0)] + cfg.v[(0, 0)];
    let k = kf.p.column(0) / s;
    let r = 0.28 - kf.x[0];
    kf.x += k * r;
    kf.p -= k * kf.p.row(0);
    assert!((mmae.filters()[0].x - kf.x).norm() < 1e-9);
    assert!((mmae.filters()[0].p - kf.p).norm() < 1e-9 * kf.p.norm());
    // No output at all: predict only, probabilities unchanged.
    let before = mmae.probabilities().to_vec();
    mmae.step(
        0.01,
        &Vector1::new(5.0),
        Some(&Observation {
            values: Vector2::zeros(),
            mask: 0,
        }),
    );
    assert_eq!(before, mmae.probabilities());
    mmae.step(0.01, &Vector1::new(5.0), None);
    assert_eq!(before, mmae.probabilities());
}

/// Time from which the most probable class is `class` until the end of a 20 s run.
fn locked_from(mass: f64, class: usize) -> Option<f64> {
    let mut est = Estimator::new(&Model::Hts(HtsModel::paper_with_identification()));
    let mut since = None;
    for s in Simulation::new(SimulationConfig {
        mass,
        ..Default::default()
    }) {
        est.step(&Measurement {
            t: s.t,
            y: &[Some(s.y[0]), Some(s.y[1])],
            u: Some(&[s.u]),
        })
        .unwrap();
        let p = est.identification().unwrap().probabilities;
        let sum: f64 = p.iter().sum();
        assert!((sum - 1.0).abs() < 1e-12, "probabilities sum to {sum}");
        let best = (0..p.len()).max_by(|a, b| p[*a].total_cmp(&p[*b])).unwrap();
        if best == class {
            since.get_or_insert(s.t);
        } else {
            since = None;
        }
    }
    since
}

#[test]
fn most_probable_class_becomes_the_true_one_and_stays() {
    // Classes are 0-based here: 75 kg is the paper's class 6, 65 kg its class 4.
    let t75 = locked_from(75.0, 5).expect("75 kg never locked");
    let t65 = locked_from(65.0, 3).expect("65 kg never locked");
    println!("locked on the true class from t = {t75} s (75 kg) and t = {t65} s (65 kg)");
    assert!(t75 < 10.0, "75 kg locked only from {t75} s");
    assert!(t65 < 10.0, "65 kg locked only from {t65} s");
}

proptest! {
    #![proptest_config(crate::support::beside_source(ProptestConfig::default()))]

    #[test]
    fn posterior_sums_to_one_and_respects_the_floor(
        ys in proptest::collection::vec((-1.0f64..1.0, -5.0f64..5.0, 0u64..4, -500.0f64..500.0), 1..40),
        floor in 0.0f64..1e-3,
    ) {
        let (mut mmae, _, _) = bank(&[50.0, 62.5, 75.0, 87.5, 100.0], floor);
        for (a, b, mask, u) in ys {
            mmae.step(0.01, &Vector1::new(u), Some(&Observation { values: Vector2::new(a, b), mask }));
            let p = mmae.probabilities();
            let sum: f64 = p.iter().sum();
            prop_assert!((sum - 1.0).abs() < 1e-12);
            for v in p {
                prop_assert!(v.is_finite());
                prop_assert!(*v >= floor / (1.0 + 5.0 * floor) * (1.0 - 1e-12));
            }
        }
    }
}
