//! Inputs found by the cargo-fuzz targets (fuzz/, `scripts/fuzz`), minimised
//! and kept as ordinary tests; the raw inputs are in fuzz/regressions/.

use std::sync::mpsc;
use std::time::Duration;

use nalgebra::{Matrix2, Vector2};
use sved::core::discretize::zoh;
use sved::core::{Estimator, Measurement};
use sved::wire::{Estimate, ModelSpec};

/// Runs `f` on a thread and fails if it takes longer than `secs` (a hang
/// must fail the test, not stall the suite).
fn within<T: Send + 'static>(secs: u64, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(Duration::from_secs(secs))
        .unwrap_or_else(|_| panic!("did not finish within {secs} s"))
}

fn clean(est: &Estimator) {
    let text = serde_json::to_string(&Estimate::of(est)).unwrap();
    assert!(!text.contains("NaN") && !text.contains("inf"), "{text}");
}

/// fuzz/regressions/step/timeout-01fc3d3a...: with identification, once the
/// SVE has escaped (it then integrates nothing), a sample 3.5e46 s later
/// reached the MMAE's matrix exponential with |A dt| so large (its 8th power
/// overflows, without NaN) that nalgebra's scaling-and-squaring count became
/// u64::MAX: the step never returned, and the session's task spun for ever.
#[test]
fn a_huge_interval_after_an_escape_does_not_hang_the_mmae() {
    let model = ModelSpec::from_json(r#"{"kind": "hts", "identification": {}}"#).unwrap();
    let est = within(30, move || {
        let mut est = Estimator::new(&model);
        let y = [Some(1e300), Some(1e300)];
        est.step(&Measurement {
            t: 0.0,
            y: &y,
            u: None,
        })
        .unwrap();
        assert!(!est.sve_view().verifiable, "the set should have escaped");
        est.step(&Measurement {
            t: 3.5e46,
            y: &[],
            u: None,
        })
        .unwrap();
        est
    });
    assert_eq!(est.t(), 3.5e46);
    clean(&est);
}

/// zoh itself: an interval whose exponential is beyond f64 gives NaN (the
/// MMAE then scores no hypothesis), promptly; an ordinary one is unchanged.
#[test]
fn zoh_of_an_unrepresentable_interval_is_nan_not_a_hang() {
    let a = Matrix2::new(0.0, 1.0, 14.0, 0.0);
    let b2 = Vector2::new(0.0, -0.01);
    let bwb = Matrix2::new(0.0, 0.0, 0.0, 1e-3);
    let d = within(30, move || zoh(&a, &b2, &bwb, 1e46));
    assert!(d.phi.iter().all(|v| v.is_nan()), "{}", d.phi);
    let d = zoh(&a, &b2, &bwb, 0.01);
    let exact = (14f64.sqrt() * 0.01).cosh();
    assert!((d.phi[(0, 0)] - exact).abs() < 1e-12, "{}", d.phi);
}
