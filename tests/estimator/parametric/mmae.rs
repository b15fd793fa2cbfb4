//! The MMAE over the grid against a textbook Kalman filter bank written here.

use super::*;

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
