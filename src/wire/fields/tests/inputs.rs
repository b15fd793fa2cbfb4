//! The inputs of the `select` and CBOR tests: random Estimates and sets of
//! fields, and the estimator's own output.

use proptest::collection::vec;
use proptest::option::of;
use proptest::prelude::*;

use crate::core::{Estimator, Measurement};
use crate::wire::examples::example;
use crate::wire::fields::{ESTIMATE_FIELDS, Fields, Members};
use crate::wire::{
    DiagnosticsOut, Estimate, HtsIdentificationOut, IdentificationOut, ModelSpec,
    ParametricIdentificationOut, Stamp, write_stamped,
};

/// Any number: NaN and infinities (serde_json writes null) as well as
/// subnormals, zeros and ordinary values.
fn num() -> impl Strategy<Value = f64> {
    prop_oneof![
        2 => proptest::num::f64::ANY,
        3 => -1e3f64..1e3,
        1 => Just(-0.0),
    ]
}

fn rows(n: usize) -> impl Strategy<Value = Vec<Vec<f64>>> {
    vec(vec(num(), n), n)
}

fn interval() -> impl Strategy<Value = [f64; 2]> {
    proptest::array::uniform2(num())
}

fn hts(n: usize) -> impl Strategy<Value = HtsIdentificationOut> {
    let stats = (num(), num(), interval(), num(), num(), num(), num());
    (vec(num(), 1..6), stats, vec(num(), n), rows(n)).prop_map(
        |(probabilities, (mean, std, iv, alpha, beta, ka, kb), mmae_centre, mmae_p)| {
            HtsIdentificationOut {
                probabilities,
                mass_mean: mean,
                mass_std: std,
                mass_interval: iv,
                alpha,
                beta,
                k_alpha: ka,
                k_beta: kb,
                mmae_centre,
                mmae_p,
            }
        },
    )
}

fn parametric(n: usize) -> impl Strategy<Value = ParametricIdentificationOut> {
    let stats = (num(), num(), interval(), vec(num(), 0..4), vec(num(), 0..4));
    (vec(num(), 1..6), stats, vec(num(), n), rows(n)).prop_map(
        |(probabilities, (mean, std, iv, coefficients, half_widths), mmae_centre, mmae_p)| {
            ParametricIdentificationOut {
                probabilities,
                parameter_mean: mean,
                parameter_std: std,
                parameter_interval: iv,
                coefficients,
                half_widths,
                mmae_centre,
                mmae_p,
            }
        },
    )
}

fn diagnostics() -> impl Strategy<Value = DiagnosticsOut> {
    let ll = of(vec(num(), 0..5));
    (vec(of(num()), 0..4), of(num()), of(num()), of(num()), ll).prop_map(
        |(innovation, energy, budget, budget_share, log_likelihoods)| DiagnosticsOut {
            innovation,
            energy,
            budget,
            budget_share,
            log_likelihoods,
        },
    )
}

/// Random Estimates of 1 to 4 states, every optional part present or not.
pub(crate) fn estimates() -> impl Strategy<Value = Estimate> {
    (1usize..5).prop_flat_map(|n| {
        let numbering = (of(any::<u64>()), of(any::<u64>()), num());
        let set = (of(vec(num(), n)), of(rows(n)), of(num()), of(rows(n)));
        let derived = (
            of(vec(interval(), n)),
            of(vec(num(), n)),
            of(rows(n)),
            of(num()),
        );
        let id = of(prop_oneof![
            hts(n).prop_map(IdentificationOut::Hts),
            parametric(n).prop_map(IdentificationOut::Parametric),
        ]);
        let rest = (any::<[bool; 2]>(), id, of(any::<bool>()), of(diagnostics()));
        (numbering, set, derived, rest, of(vec(num(), n))).prop_map(
            |((seq, revises, t), (centre, p, rho, shape), derived, rest, truth)| {
                let (bounds, semi_axes, axes, volume) = derived;
                let ([realizable, verifiable], identification, gated, diagnostics) = rest;
                Estimate {
                    seq,
                    revises,
                    t,
                    centre,
                    p,
                    rho,
                    shape,
                    bounds,
                    semi_axes,
                    axes,
                    volume,
                    realizable,
                    verifiable,
                    identification,
                    gated,
                    diagnostics,
                    truth,
                }
            },
        )
    })
}

/// Any set of fields, all of them and none among them.
pub(crate) fn fields() -> impl Strategy<Value = Fields> {
    prop_oneof![
        6 => any::<u32>().prop_map(Fields::from_bits),
        1 => Just(Fields::ALL),
        1 => Just(Fields::NONE),
        2 => (0..ESTIMATE_FIELDS.len()).prop_map(|i| Fields::from_bits(1 << i)),
    ]
}
/// One estimate as the estimator writes it (`write_stamped`), where its
/// members lie, and its reference Estimate.
pub(crate) struct Output {
    pub(crate) json: String,
    pub(crate) members: Members,
    pub(crate) estimate: Estimate,
}

/// Runs the estimator over a few models (HTS and parametric
/// identification, a gate, diagnostics) and gives `each` every state it
/// reaches, with a stamp and a true state that vary: with and without a
/// seq, a revised seq and a true state.
pub(crate) fn estimator_runs(mut each: impl FnMut(&Estimator, Stamp, Option<&[f64]>)) {
    let hts_gated = r#"{"kind":"hts","identification":{},"gate":{"budget_share":0.01}}"#;
    let models = [
        (example("hts_paper").expect("example"), false),
        (example("mass_spring_damper").expect("example"), true),
        (hts_gated, true),
    ];
    for (model, diagnostics) in models {
        let spec = ModelSpec::parse(model).expect("model parses");
        let mut est = Estimator::new(&spec.validate().expect("model is valid"));
        est.set_diagnostics(diagnostics);
        for k in 1..=40u64 {
            let t = 0.01 * k as f64;
            let y: Vec<Option<f64>> = (0..est.outputs())
                .map(|i| (k % 7 != 3).then(|| 0.1 * (t + i as f64).sin()))
                .collect();
            est.step(&Measurement { t, y: &y, u: None }).expect("step");
            let stamp = Stamp {
                seq: (k % 3 != 0).then_some(k),
                revises: (k % 4 == 1).then_some(k / 2),
            };
            let truth = (k % 5 == 2).then(|| vec![t; est.sve_view().centre.len()]);
            each(&est, stamp, truth.as_deref());
        }
    }
}

/// What the estimator writes over [`estimator_runs`] and the reference
/// Estimates.
pub(crate) fn estimator_outputs() -> Vec<Output> {
    let mut outputs = Vec::new();
    estimator_runs(|est, stamp, truth| {
        // Written after other text: the members are the estimate's own.
        let mut json = String::from("[1,");
        let members = write_stamped(est, stamp, truth, &mut json);
        let mut estimate = Estimate::of(est);
        (estimate.seq, estimate.revises) = (stamp.seq, stamp.revises);
        estimate.truth = truth.map(<[f64]>::to_vec);
        outputs.push(Output {
            json: json.split_off(3),
            members,
            estimate,
        });
    });
    outputs
}
