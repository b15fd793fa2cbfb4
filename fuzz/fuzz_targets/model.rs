//! The Model parser and validation on arbitrary bytes: no panic; a model
//! that validates gives an estimator whose first estimate is clean.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sved::core::Estimator;
use sved::wire::{Estimate, ModelSpec};

fuzz_target!(|data: &[u8]| {
    let Ok(spec) = serde_json::from_slice::<ModelSpec>(data) else {
        return;
    };
    if let Ok(model) = spec.validate() {
        let est = Estimator::new(&model);
        let text = serde_json::to_string(&Estimate::of(&est)).expect("serializes");
        sved_fuzz::check_estimate_json(&text);
    }
});
