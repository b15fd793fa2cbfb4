//! Parametric and linear sessions and simulations: their responses validate
//! against the schemas, their errors are the documented ones.

use super::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn parametric_and_linear_responses_validate_against_the_schemas() {
    let spec = spec();
    let s = start(crate::support::config()).await;
    let msd = example("mass_spring_damper");
    let motor = example("dc_motor");
    for m in [&msd, &motor, &example("linear_oscillator")] {
        assert_valid(&spec, "Model", m);
    }

    // A parametric estimator session: created, detail, estimates with the
    // parametric identification (11 grid points, 2 a-terms + 1 b2-term).
    let r = s
        .http
        .post(s.url("/v1/sessions"))
        .json(&json!({"model": msd, "label": "msd"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let created: Value = r.json().await.unwrap();
    assert_valid(&spec, "CreatedSession", &created);
    let id = created["id"].as_str().unwrap();
    let token = created["token"].as_str().unwrap();
    let data = parametric_samples(&msd, 0.83, 0.5);
    assert_eq!(data.len(), 50);
    for x in &data {
        assert_valid(&spec, "Sample", &serde_json::to_value(x).unwrap());
    }
    let (st, estimates) = s.post_samples(id, token, &data).await;
    assert_eq!(st, 200, "{estimates}");
    let estimates = estimates.as_array().unwrap().clone();
    for e in &estimates {
        assert_valid(&spec, "Estimate", e);
        assert_parametric_identification(&spec, e, 11, 3);
    }
    let (_, detail) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_valid(&spec, "SessionDetail", &detail);
    assert_eq!(detail["model"]["kind"], "parametric");
    let (_, hist) = s.get_json(&format!("/v1/sessions/{id}/estimates")).await;
    for e in hist.as_array().unwrap() {
        assert_valid(&spec, "Estimate", e);
    }

    // A parametric simulation: the linear plant's info, truth of n = 2, the
    // model's own forgetting kept.
    let (created, detail, sim_estimates) = run_simulation(
        &s,
        &json!({"model": msd, "theta": 0.83, "duration": 1, "period": 0.02, "speed": 0,
                "input": {"kind": "multisine", "amplitude": 1}, "seed": 3}),
    )
    .await;
    assert_valid(&spec, "CreatedSession", &created);
    assert_valid(&spec, "SessionDetail", &detail);
    assert_eq!(detail["status"], "finished");
    assert_valid(&spec, "LinearSimulationInfo", &detail["simulation"]);
    assert!(!validator(&spec, "HtsSimulationInfo").is_valid(&detail["simulation"]));
    assert_eq!(detail["simulation"]["samples"], 50);
    assert_eq!(detail["model"]["forgetting"], 0.2);
    assert_eq!(detail["latest"]["truth"].as_array().unwrap().len(), 2);
    assert_eq!(sim_estimates.len(), 50);
    for e in &sim_estimates {
        assert_valid(&spec, "Estimate", e);
        assert_parametric_identification(&spec, e, 11, 3);
    }

    // The DC motor: three states, two outputs, a sine input.
    let (_, detail, motor_estimates) = run_simulation(
        &s,
        &json!({"model": motor, "theta": 0.01, "duration": 0.3, "speed": 0,
                "input": {"kind": "sine", "amplitude": 1, "frequency": 0.5},
                "noise": [0.001, 0.01], "initial_state": [0, 0, 0]}),
    )
    .await;
    assert_valid(&spec, "SessionDetail", &detail);
    assert_valid(&spec, "LinearSimulationInfo", &detail["simulation"]);
    assert_eq!(detail["simulation"]["noise"], json!([0.001, 0.01]));
    for e in &motor_estimates {
        assert_valid(&spec, "Estimate", e);
        assert_eq!(e["truth"].as_array().unwrap().len(), 3);
        assert_parametric_identification(&spec, e, 13, 2);
    }

    // A linear simulation without forgetting in its model: 0.1 by default;
    // no identification in its estimates.
    let (_, detail, linear_estimates) = run_simulation(
        &s,
        &json!({"model": crate::support::linear_model(), "duration": 0.2, "speed": 0,
                "input": {"kind": "step", "amplitude": 0.5}, "process_noise": [0.1],
                "noise": [0.02], "initial_state": [0.1, 0]}),
    )
    .await;
    assert_valid(&spec, "SessionDetail", &detail);
    assert_valid(&spec, "LinearSimulationInfo", &detail["simulation"]);
    assert_eq!(detail["model"]["forgetting"], 0.1);
    assert_eq!(detail["simulation"]["process_noise"], json!([0.1]));
    for e in &linear_estimates {
        assert_valid(&spec, "Estimate", e);
        assert!(e.get("identification").is_none());
    }

    // An HTS simulation's info is the HTS's shape, not the linear plant's.
    let (_, detail, _) =
        run_simulation(&s, &json!({"mass": 70, "duration": 0.1, "speed": 0})).await;
    assert_valid(&spec, "HtsSimulationInfo", &detail["simulation"]);
    assert!(!validator(&spec, "LinearSimulationInfo").is_valid(&detail["simulation"]));
    assert_valid(
        &spec,
        "HtsIdentificationOutput",
        &detail["latest"]["identification"],
    );

    let (_, list) = s.get_json("/v1/sessions").await;
    for x in list.as_array().unwrap() {
        assert_valid(&spec, "Session", x);
    }
    s.stop().await;

    // The validation is not vacuous: the two identification shapes do not mix,
    // and the models' rules that JSON Schema can state are stated.
    let estimate = &sim_estimates[sim_estimates.len() - 1];
    let mut mixed = estimate.clone();
    mixed["identification"]["mass_mean"] = json!(70.0);
    assert!(!validator(&spec, "Estimate").is_valid(&mixed));
    let mut partial = estimate.clone();
    partial["identification"]
        .as_object_mut()
        .unwrap()
        .remove("coefficients");
    assert!(!validator(&spec, "Estimate").is_valid(&partial));
    let mut wider = estimate.clone();
    wider["truth"] = json!([1.0, 2.0, 3.0, 4.0]);
    assert!(
        validator(&spec, "Estimate").is_valid(&wider),
        "truth has any length"
    );
    let model = validator(&spec, "Model");
    let with = |base: &Value, key: &str, v: Value| {
        let mut m = base.clone();
        m[key] = v;
        m
    };
    assert!(!model.is_valid(&with(&msd, "extra", json!(1))));
    assert!(!model.is_valid(&with(&msd, "parameter", json!({"grid": [1.0]}))));
    assert!(!model.is_valid(&with(&msd, "parameter", json!({"grid": [1.0, 1.0]}))));
    assert!(!model.is_valid(&with(
        &msd,
        "parameter",
        json!({"name": "x".repeat(65), "grid": [1.0, 2.0]})
    )));
    assert!(!model.is_valid(&with(
        &msd,
        "identification",
        json!({"process_noise": [[1.0]]})
    )));
    assert!(!model.is_valid(&with(&msd, "a_terms", json!([{"matrix": [[1.0]]}]))));
    let mut no_parameter = msd.clone();
    no_parameter.as_object_mut().unwrap().remove("parameter");
    assert!(!model.is_valid(&no_parameter));
    for m in [
        &msd,
        &crate::support::linear_model(),
        &json!({"kind": "hts"}),
    ] {
        assert!(model.is_valid(&with(m, "forgetting", json!(0.5))));
        assert!(!model.is_valid(&with(m, "forgetting", json!(-0.1))), "{m}");
    }
    let input = validator(&spec, "SimulationInput");
    assert!(input.is_valid(&json!({"kind": "multisine"})));
    assert!(input.is_valid(&json!({"kind": "zero"})));
    assert!(!input.is_valid(&json!({"kind": "sine", "amplitude": 1})));
    assert!(!input.is_valid(&json!({"kind": "step", "amplitude": 1, "frequency": 1})));
    assert!(!input.is_valid(&json!({"kind": "chirp"})));
}

/// Each field of a simulation request that belongs to the other kind of
/// plant, or is out of range, is refused as the spec says (400
/// invalid_request for the request, 422 invalid_model for the model), with
/// a message that names the field.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn simulation_errors_are_the_documented_ones() {
    let spec = spec();
    let documented = documented_statuses(&spec, "post", "/v1/simulations");
    let request = validator(&spec, "SimulationRequest");
    let s = start(crate::support::config()).await;
    let msd = example("mass_spring_damper");
    let linear = example("linear_oscillator");
    let mut no_grid = msd.clone();
    no_grid["parameter"]["grid"] = json!([1.0]);
    let mut typo = msd.clone();
    typo["forgeting"] = json!(0.1);
    // (request, status, the field the message starts with, whether the
    // schema alone already refuses it)
    let cases = [
        (json!({}), 400, "mass", false),
        (json!({"mass": 70, "theta": 1}), 400, "theta", false),
        (json!({"mass": 70, "period": 0.02}), 400, "period", false),
        (
            json!({"mass": 70, "input": {"kind": "zero"}}),
            400,
            "input",
            false,
        ),
        (
            json!({"mass": 70, "process_noise": [0.1]}),
            400,
            "process_noise",
            false,
        ),
        (json!({"mass": 70, "noise": [0.1]}), 400, "noise", false),
        (
            json!({"mass": 70, "initial_state": [0, 0, 0]}),
            400,
            "initial_state",
            false,
        ),
        (json!({"model": msd}), 400, "theta", false),
        (json!({"model": msd, "theta": 2.0}), 400, "theta", false),
        (
            json!({"model": msd, "theta": 1, "mass": 70}),
            400,
            "mass",
            false,
        ),
        (
            json!({"model": msd, "theta": 1, "identification": true}),
            400,
            "identification",
            false,
        ),
        (
            json!({"model": msd, "theta": 1, "disturbance": {"amplitude": 0, "frequency": 0}}),
            400,
            "disturbance",
            false,
        ),
        (
            json!({"model": msd, "theta": 1, "noise": [0.1, 0.1]}),
            400,
            "noise",
            false,
        ),
        (
            json!({"model": msd, "theta": 1, "process_noise": [0.1, 0.1]}),
            400,
            "process_noise",
            false,
        ),
        (
            json!({"model": msd, "theta": 1, "initial_state": [0]}),
            400,
            "initial_state",
            false,
        ),
        (
            json!({"model": msd, "theta": 1, "period": 0.0001}),
            400,
            "period",
            true,
        ),
        (
            json!({"model": msd, "theta": 1, "input": {"kind": "sine", "amplitude": 1, "frequency": -1}}),
            400,
            "input.frequency",
            true,
        ),
        (json!({"model": linear, "theta": 1}), 400, "theta", false),
        (
            json!({"model": no_grid, "theta": 1}),
            422,
            "model.parameter.grid",
            true,
        ),
        (json!({"model": typo, "theta": 1}), 422, "model", true),
        (json!({"model": {"kind": "bogus"}}), 422, "model", true),
    ];
    for (body, status, field, schema_refuses) in cases {
        assert!(documented.contains(&status), "{status} not documented");
        assert_eq!(!request.is_valid(&body), schema_refuses, "schema on {body}");
        let r = s
            .http
            .post(s.url("/v1/simulations"))
            .json(&body)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), status, "{body}");
        let e: Value = r.json().await.unwrap();
        assert_valid(&spec, "Error", &e);
        let code = if status == 400 {
            "invalid_request"
        } else {
            "invalid_model"
        };
        assert_eq!(e["error"]["code"], code, "{body}");
        let message = e["error"]["message"].as_str().unwrap();
        assert!(
            message.starts_with(&format!("{field}:")),
            "{body}: {message} does not name {field}"
        );
    }
    s.stop().await;
}
