//! Containment of the truth in Monte Carlo runs of random mass-spring-dampers
//! (noise admissible for the discounted IQC), its negative control, and
//! identification narrowing the set.

use super::*;

// ------------------------------------------------------------ truth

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
