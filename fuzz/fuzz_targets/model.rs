//! The Model parser and validation on arbitrary bytes: no panic; a spec that
//! parses writes back as the same spec; a model that validates gives an
//! estimator whose first estimate, and the one after one short step, is clean.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sved::core::model::Model;
use sved::core::{Estimator, Measurement};
use sved::wire::{Estimate, ModelSpec};

fuzz_target!(|data: &[u8]| {
    let Ok(spec) = serde_json::from_slice::<ModelSpec>(data) else {
        return;
    };
    let text = serde_json::to_string(&spec).expect("a ModelSpec serializes");
    let back: ModelSpec = serde_json::from_str(&text).expect("a ModelSpec reads back");
    assert_eq!(back, spec, "{text}");
    let Ok(mut model) = spec.validate() else {
        return;
    };
    // As in the step target: a hostile model's huge step costs milliseconds.
    let (t0, ny, nu) = match &mut model {
        Model::Hts(h) => {
            h.integrator.max_steps_per_interval = 2_000;
            (h.t0, 2, 1)
        }
        Model::Linear(l) => {
            l.integrator.max_steps_per_interval = 2_000;
            (l.t0, l.outputs(), l.controls())
        }
        Model::Parametric(p) => {
            let l = &mut p.system;
            l.integrator.max_steps_per_interval = 2_000;
            (l.t0, l.outputs(), l.controls())
        }
    };
    let mut est = Estimator::new(&model);
    let estimate = |est: &Estimator| {
        let text = serde_json::to_string(&Estimate::of(est)).expect("an Estimate serializes");
        sved_fuzz::check_estimate_json(&text);
    };
    estimate(&est);
    let y = vec![Some(0.5); ny];
    let u = vec![1.0; nu];
    let s = Measurement {
        t: t0 + 0.01,
        y: &y,
        u: Some(&u),
    };
    if est.step(&s).is_ok() {
        assert_eq!(est.t(), s.t);
    }
    estimate(&est);
});
