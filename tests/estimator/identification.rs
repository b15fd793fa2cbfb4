//! Online identification (docs/estimator.md section 4) on the HTS: the interval
//! shrinks to the MMAE's resolution, k_alpha and k_beta saturate at their
//! lowest admissible values, and the set at t = 20 s is smaller than with
//! constant bounds.

use sved::core::estimator::{Estimator, IdentifiedBounds, Measurement};
use sved::core::hts::HtsPlant;
use sved::core::identification::NormBounds;
use sved::core::model::{HtsModel, Model};
use sved::core::simulation::{Simulation, SimulationConfig};
use sved::wire::Estimate;

fn run(model: HtsModel, mass: f64) -> Vec<Estimate> {
    let mut est = Estimator::new(&Model::Hts(model));
    Simulation::new(SimulationConfig {
        mass,
        ..Default::default()
    })
    .map(|s| {
        est.step(&Measurement {
            t: s.t,
            y: &[Some(s.y[0]), Some(s.y[1])],
            u: Some(&[s.u]),
        })
        .unwrap();
        Estimate::of(&est)
    })
    .collect()
}

#[test]
fn before_the_first_sample_the_interval_is_the_whole_range() {
    let est = Estimator::new(&Model::Hts(HtsModel::paper_with_identification()));
    let id = est.identification().unwrap();
    assert_eq!(id.interval.interval, (50.0, 100.0));
    let plant = HtsPlant::default();
    let (a50, a100) = (plant.alpha(50.0), plant.alpha(100.0));
    let b = hts_bounds(id.bounds);
    assert!((b.k_alpha - 0.5 * (a50 - a100).abs()).abs() < 1e-12);
    assert!((b.alpha - 0.5 * (a50 + a100)).abs() < 1e-12);
}

fn hts_bounds(b: IdentifiedBounds) -> NormBounds {
    match b {
        IdentifiedBounds::Hts(b) => *b,
        IdentifiedBounds::Parametric { .. } => panic!("an HTS model reports norm bounds"),
    }
}

#[test]
fn interval_shrinks_to_the_resolution_and_the_bounds_saturate() {
    let est = run(HtsModel::paper_with_identification(), 75.0);
    let first = est[0].identification.as_ref().unwrap().hts().unwrap();
    let last = est
        .last()
        .unwrap()
        .identification
        .as_ref()
        .unwrap()
        .hts()
        .unwrap();
    let [lo, hi] = last.mass_interval;
    // h_min = 2.5 kg (half the grid spacing): the interval ends at width 5 kg around the mean.
    assert!(
        ((hi - lo) - 5.0).abs() < 1e-9,
        "final interval [{lo}, {hi}]"
    );
    assert!((0.5 * (lo + hi) - last.mass_mean).abs() < 1e-9);
    assert!(
        (last.mass_mean - 75.0).abs() < 2.5,
        "mass mean {}",
        last.mass_mean
    );
    // The lowest admissible k_alpha: half the spread of alpha over a 5 kg interval at the mean.
    let plant = HtsPlant::default();
    let floor_ka = 0.5 * (plant.alpha(lo) - plant.alpha(hi)).abs();
    let floor_kb = 0.5 * (plant.beta(lo) - plant.beta(hi)).abs();
    assert!((last.k_alpha - floor_ka).abs() < 1e-12 && (last.k_beta - floor_kb).abs() < 1e-15);
    // Saturated: over the last 5 s k_alpha moves by less than 1 % and sits at ~1/10 of its start.
    let tail: Vec<f64> = est[1500..]
        .iter()
        .map(|e| e.identification.as_ref().unwrap().hts().unwrap().k_alpha)
        .collect();
    let (mn, mx) = tail
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
    assert!((mx - mn) / mn < 0.01, "k_alpha still moving: {mn}..{mx}");
    assert!(
        last.k_alpha < 0.15 * first.k_alpha,
        "k_alpha {} vs {}",
        last.k_alpha,
        first.k_alpha
    );
    assert!(last.k_beta < 0.15 * first.k_beta);
}

#[test]
fn identification_makes_the_set_smaller_at_twenty_seconds() {
    let with = run(HtsModel::paper_with_identification(), 75.0);
    let without = run(HtsModel::paper(), 75.0);
    let (aw, ao) = (
        with.last().unwrap().volume.unwrap(),
        without.last().unwrap().volume.unwrap(),
    );
    println!(
        "area at t = 20 s, 75 kg: {aw:.5} with identification, {ao:.5} without, ratio {:.3}",
        aw / ao
    );
    assert!(aw < ao, "with {aw} >= without {ao}");
}

#[test]
fn identified_bounds_are_the_ones_used_for_the_next_interval() {
    let mut est = Estimator::new(&Model::Hts(HtsModel::paper_with_identification()));
    for s in Simulation::new(SimulationConfig {
        duration: 1.0,
        ..Default::default()
    }) {
        est.step(&Measurement {
            t: s.t,
            y: &[Some(s.y[0]), Some(s.y[1])],
            u: Some(&[s.u]),
        })
        .unwrap();
        let reported = hts_bounds(est.identification().unwrap().bounds);
        let Estimator::Hts(h) = &est else {
            unreachable!()
        };
        assert_eq!(*h.bounds(), reported);
    }
}
