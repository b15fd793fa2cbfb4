//! Estimators that run for hours (docs/estimator.md section 7): one simulated
//! hour of the demo's set-up (what `sved serve` runs unless `--no-demo`, the
//! server's defaults for a simulation with forgetting), replayed in process:
//! it stays realizable and verifiable, the truth inside the set, the budget
//! d + rho away from zero and the set's area bounded. Without forgetting the
//! same run is invalidated (the negative control).

use crate::support::{DEFAULT_FORGETTING, PlantConfig, ServiceConfig, SimulationRequest};
use nalgebra::{Matrix2, Vector2};
use sved::core::simulation::Simulation;
use sved::core::{Estimator, Measurement, Model};

/// The demo's session (model and plant), as the server plans it.
fn demo(duration: f64) -> (Model, sved::core::simulation::SimulationConfig) {
    let plan = SimulationRequest {
        mass: Some(75.0),
        duration: Some(duration),
        speed: Some(1.0),
        identification: Some(true),
        label: Some("demo".into()),
        ..SimulationRequest::default()
    }
    .plan(&ServiceConfig::default())
    .expect("the demo's request is valid");
    let PlantConfig::Hts(config) = plan.plant else {
        panic!("the demo simulates the HTS")
    };
    (plan.init.model, config)
}

/// What a run showed: the samples, the first invalidated one, the least
/// budget and largest area after the first minute, and how close the truth
/// came to the set's edge ((x - xhat)' E^-1 (x - xhat), at most 1 inside).
struct Run {
    samples: u64,
    invalidated_at: Option<f64>,
    least_budget: f64,
    largest_area: f64,
    closest_to_edge: f64,
}

fn run(model: &Model, config: sved::core::simulation::SimulationConfig) -> Run {
    let mut est = Estimator::new(model);
    let mut r = Run {
        samples: 0,
        invalidated_at: None,
        least_budget: f64::INFINITY,
        largest_area: 0.0,
        closest_to_edge: 0.0,
    };
    for s in Simulation::new(config) {
        est.step(&Measurement {
            t: s.t,
            y: &[Some(s.y[0]), Some(s.y[1])],
            u: Some(&[s.u]),
        })
        .expect("a simulated sample is valid");
        r.samples += 1;
        let v = est.sve_view();
        if !v.realizable() {
            r.invalidated_at.get_or_insert(s.t);
            continue;
        }
        let budget = v.d + v.rho;
        let p = Matrix2::from_column_slice(v.p);
        let e = Vector2::new(s.x[0], s.x[1]) - Vector2::from_column_slice(v.centre);
        let inverse = p.try_inverse().expect("a verifiable P is invertible");
        r.closest_to_edge = r.closest_to_edge.max(e.dot(&(inverse * e)) / budget);
        if s.t >= 60.0 {
            r.least_budget = r.least_budget.min(budget);
            let area = std::f64::consts::PI * budget * p.determinant().sqrt();
            r.largest_area = r.largest_area.max(area);
        }
    }
    r
}

#[test]
fn the_demo_runs_for_an_hour_realizable_with_the_truth_inside() {
    let (model, config) = demo(3600.0);
    assert_eq!(model.forgetting(), DEFAULT_FORGETTING);
    let r = run(&model, config);
    println!(
        "one hour of the demo: {} samples, least d + rho {:.4}, largest area {:.5}, truth at most {:.4} of the way to the edge",
        r.samples, r.least_budget, r.largest_area, r.closest_to_edge
    );
    assert_eq!(r.samples, 360_000);
    assert_eq!(r.invalidated_at, None, "the demo was invalidated");
    assert!(
        r.closest_to_edge <= 1.0,
        "the truth left the set ({})",
        r.closest_to_edge
    );
    assert!(
        r.least_budget > 0.5,
        "the budget ran down to {}",
        r.least_budget
    );
    // The area settles near 0.06 (identification at 75 kg): it must not grow.
    assert!(
        r.largest_area < 0.2,
        "the set grew to an area of {}",
        r.largest_area
    );
}

#[test]
fn without_forgetting_the_same_run_is_invalidated_within_minutes() {
    let (Model::Hts(mut h), config) = demo(600.0) else {
        panic!("the demo's model is the HTS")
    };
    h.forgetting = 0.0;
    let r = run(&Model::Hts(h), config);
    let t = r
        .invalidated_at
        .expect("without forgetting the budget runs out");
    println!("without forgetting: invalidated at t = {t:.2} s");
    assert!(t < 600.0);
}
