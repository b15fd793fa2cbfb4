//! Without identification a parametric model is the linear kind with its
//! channels written out (a single grid interval too), and a parametric
//! estimator restores exactly from its saved state.

use super::*;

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
