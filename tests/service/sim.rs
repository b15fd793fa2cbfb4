//! Simulator sessions: a whole run at speed 0, the wall clock at speed 1,
//! request errors, deletion.

use std::time::{Duration, Instant};

use crate::support::Config;
use crate::support::DEFAULT_FORGETTING;
use crate::support::{code, start};
use serde_json::{Value, json};
use sved::core::linear_simulation::{LinearSimulation, LinearSimulationConfig, TruthOptions};
use sved::core::model::{HtsModel, IdentificationConfig};
use sved::core::simulation::SimulationConfig;
use sved::core::{Estimator, Measurement};
use sved::wire::{Estimate, ModelSpec};

async fn create_sim(s: &crate::support::Server, body: Value) -> (u16, Value) {
    let r = s
        .http
        .post(s.url("/v1/simulations"))
        .json(&body)
        .send()
        .await
        .unwrap();
    (r.status().as_u16(), r.json().await.unwrap())
}

async fn wait_finished(s: &crate::support::Server, id: &str, limit: Duration) -> Value {
    let deadline = Instant::now() + limit;
    loop {
        let (_, v) = s.get_json(&format!("/v1/sessions/{id}")).await;
        if v["status"] != "running" {
            return v;
        }
        assert!(Instant::now() < deadline, "simulation did not finish: {v}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn speed_zero_produces_the_whole_run() {
    let config = Config {
        history: 1_000,
        ..crate::support::config()
    };
    let s = start(config).await;
    let (st, v) = create_sim(
        &s,
        json!({"mass": 62.5, "duration": 5, "speed": 0, "seed": 4, "noise": [0.003, 0.02],
               "disturbance": {"amplitude": 0.01, "frequency": 0.5}, "initial_state": [0.05, 0]}),
    )
    .await;
    assert_eq!(st, 201, "{v}");
    assert_eq!(v["kind"], "simulation");
    let id = v["id"].as_str().unwrap().to_string();
    let done = wait_finished(&s, &id, Duration::from_secs(120)).await;
    assert_eq!(done["status"], "finished");
    assert_eq!(done["samples"], 500);
    assert_eq!(done["last_t"], json!(5.0));
    assert_eq!(done["simulation"]["samples"], 500);

    // Number for number what `sved simulate` computes for the same run.
    let mut config = SimulationConfig {
        mass: 62.5,
        duration: 5.0,
        seed: 4,
        noise_sd: [0.003, 0.02],
        initial_state: [0.05, 0.0],
        ..SimulationConfig::default()
    };
    config.disturbance[0].amplitude = 0.01;
    config.disturbance[0].frequency = 0.5;
    let mut model = HtsModel::paper();
    model.forgetting = DEFAULT_FORGETTING;
    let mut id_cfg = IdentificationConfig::defaults_for(model.mass_range);
    let nv = config.matched_measurement_noise();
    id_cfg.measurement_noise = nalgebra::Matrix2::new(nv[0], 0.0, 0.0, nv[1]);
    model.identification = Some(id_cfg);
    let run = sved::cli::simulate::run(&config, &model, |_| {});
    // Numbered as the session numbers them.
    let expected: Vec<Value> = (1..)
        .zip(&run.estimates)
        .map(|(seq, e)| {
            let mut e = e.clone();
            e.seq = Some(seq);
            serde_json::to_value(e).unwrap()
        })
        .collect();
    let (_, got) = s
        .get_json(&format!("/v1/sessions/{id}/estimates?limit=1000"))
        .await;
    assert_eq!(got.as_array().unwrap(), &expected);
    assert!(got[0]["truth"].is_array());
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn speed_one_follows_the_wall_clock() {
    let s = start(crate::support::config()).await;
    let t0 = Instant::now();
    let (st, v) = create_sim(&s, json!({"mass": 75, "duration": 1.0, "speed": 1})).await;
    assert_eq!(st, 201, "{v}");
    let id = v["id"].as_str().unwrap().to_string();
    let mut sub = s.ws(&format!("/v1/sessions/{id}/subscribe")).await;
    let mut last_t = 0.0;
    let mut received = 0;
    while last_t < 0.995 {
        let e = crate::support::next_json(&mut sub).await;
        let t = e["t"].as_f64().expect("an estimate");
        let wall = t0.elapsed().as_secs_f64();
        // Never ahead of real time (the run started after t0).
        assert!(wall + 0.02 >= t, "sample t = {t} delivered at {wall} s");
        last_t = t;
        received += 1;
    }
    let wall = t0.elapsed().as_secs_f64();
    assert!(wall >= 0.98, "1 s of simulation took {wall} s");
    assert!(wall < 10.0, "1 s of simulation took {wall} s");
    assert!(received > 10);
    let done = wait_finished(&s, &id, Duration::from_secs(30)).await;
    assert_eq!(done["samples"], 100);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn simulation_request_errors_and_delete() {
    let s = start(crate::support::config()).await;
    for (body, status, c) in [
        (json!({"duration": 1}), 400, "invalid_request"),
        (json!({"mass": "heavy"}), 400, "invalid_request"),
        (json!({"mass": 75, "speed": -1}), 400, "invalid_request"),
        (json!({"mass": 75, "speed": 0.001}), 400, "invalid_request"),
        (json!({"mass": 75, "duration": 0}), 400, "invalid_request"),
        (json!({"mass": 75, "wind": 3}), 400, "invalid_request"),
        (json!({"mass": -5}), 400, "invalid_request"),
        (
            json!({"mass": 75, "initial_state": [2.0, 0]}),
            400,
            "invalid_request",
        ),
        (
            json!({"mass": 75, "model": {"kind": "hts"}, "identification": true}),
            400,
            "invalid_request",
        ),
        (
            json!({"mass": 75, "model": crate::support::linear_model()}),
            400,
            "invalid_request",
        ),
        (json!({"model": msd()}), 400, "invalid_request"),
        (
            json!({"model": msd(), "theta": 2.0}),
            400,
            "invalid_request",
        ),
        (
            json!({"model": msd(), "theta": 1.0, "noise": [0.1, 0.1]}),
            400,
            "invalid_request",
        ),
        (
            json!({"model": msd(), "theta": 1.0, "input": {"kind": "sine", "amplitude": 1}}),
            400,
            "invalid_request",
        ),
        (
            json!({"model": msd(), "theta": 1.0, "period": 0.0}),
            400,
            "invalid_request",
        ),
        (json!({"mass": 75, "theta": 1.0}), 400, "invalid_request"),
        (
            json!({"mass": 75, "process_noise": [1.0]}),
            400,
            "invalid_request",
        ),
        (
            json!({"model": crate::support::linear_model(), "theta": 1.0}),
            400,
            "invalid_request",
        ),
        (
            json!({"mass": 75, "model": {"kind": "hts", "d": 0}}),
            422,
            "invalid_model",
        ),
    ] {
        let (st, v) = create_sim(&s, body.clone()).await;
        assert_eq!((st, code(&v)), (status, c), "{body} -> {v}");
    }
    // A long run, deleted: it stops.
    let (st, v) = create_sim(
        &s,
        json!({"mass": 75, "duration": 600, "speed": 0, "model": {"kind": "hts"}}),
    )
    .await;
    assert_eq!(st, 201, "{v}");
    let id = v["id"].as_str().unwrap();
    let token = v["token"].as_str().unwrap();
    let r = s
        .http
        .delete(s.url(&format!("/v1/sessions/{id}")))
        .bearer_auth(token)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    let (st, _) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(st, 404);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn demo_session_runs() {
    let config = Config {
        demo: true,
        ..crate::support::config()
    };
    let s = start(config).await;
    let (_, list) = s.get_json("/v1/sessions").await;
    let demo = &list.as_array().unwrap()[0];
    assert_eq!(demo["kind"], "simulation");
    assert_eq!(demo["label"], "demo");
    assert_eq!(demo["status"], "running");
    assert_eq!(demo["simulation"]["mass"], 75.0);
    assert!(demo["model"]["identification"].is_object());
    assert_eq!(demo["model"]["forgetting"], DEFAULT_FORGETTING);
    let mut sub = s
        .ws(&format!(
            "/v1/sessions/{}/subscribe",
            demo["id"].as_str().unwrap()
        ))
        .await;
    let e = crate::support::next_json(&mut sub).await;
    assert!(
        e["truth"].is_array() && e["identification"].is_object(),
        "{e}"
    );
    s.stop().await;
}

/// examples/mass_spring_damper.json.
fn msd() -> Value {
    serde_json::from_str(crate::support::MSD_JSON).unwrap()
}

/// A parametric model simulated on the server: the true linear system at
/// theta, its samples through the model's estimator; every estimate (with
/// its truth) is what the same run gives locally, number for number.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_parametric_simulation_is_the_true_linear_system_at_theta() {
    let s = start(Config {
        history: 1_000,
        ..crate::support::config()
    })
    .await;
    let body = json!({"model": msd(), "theta": 0.83, "duration": 4, "speed": 0, "seed": 5,
                      "input": {"kind": "multisine", "amplitude": 2}, "period": 0.02});
    let (st, v) = create_sim(&s, body).await;
    assert_eq!(st, 201, "{v}");
    let id = v["id"].as_str().unwrap().to_string();
    let done = wait_finished(&s, &id, Duration::from_secs(60)).await;
    assert_eq!(
        (done["status"].as_str(), done["samples"].as_u64()),
        (Some("finished"), Some(200))
    );
    // The model it was given, with the simulations' default forgetting (it set its own: 0.2).
    assert_eq!(done["model"]["forgetting"], 0.2);
    assert_eq!(done["simulation"]["noise"], json!([0.01]));

    let spec: ModelSpec = serde_json::from_value(msd()).unwrap();
    let model = spec.validate().unwrap();
    let config = LinearSimulationConfig::of_model(
        &model,
        TruthOptions {
            theta: Some(0.83),
            duration: 4.0,
            period: Some(0.02),
            input: Some(sved::core::linear_simulation::InputSignal::MultiSine { amplitude: 2.0 }),
            seed: 5,
            ..TruthOptions::default()
        },
    )
    .unwrap();
    let mut est = Estimator::new(&model);
    let expected: Vec<Value> = (1..)
        .zip(LinearSimulation::new(config))
        .map(|(seq, step)| {
            let y: Vec<Option<f64>> = step.y.iter().map(|v| Some(*v)).collect();
            est.step(&Measurement {
                t: step.t,
                y: &y,
                u: Some(&step.u),
            })
            .unwrap();
            let mut e = Estimate::of(&est);
            e.seq = Some(seq);
            e.truth = Some(step.x);
            serde_json::to_value(e).unwrap()
        })
        .collect();
    let (_, got) = s
        .get_json(&format!("/v1/sessions/{id}/estimates?limit=1000"))
        .await;
    assert_eq!(got.as_array().unwrap(), &expected);
    let last = &got[199];
    assert_eq!(last["t"], 4.0);
    assert_eq!(last["truth"].as_array().unwrap().len(), 2);
    assert!(
        last["identification"]["parameter_interval"].is_array(),
        "{last}"
    );
    // A model without a forgetting rate gets the default one.
    let mut plain = msd();
    plain.as_object_mut().unwrap().remove("forgetting");
    let (st, v) = create_sim(
        &s,
        json!({"model": plain, "theta": 1.2, "duration": 1, "speed": 0}),
    )
    .await;
    assert_eq!(st, 201, "{v}");
    assert_eq!(v["model"]["forgetting"], DEFAULT_FORGETTING, "{v}");
    s.stop().await;
}

/// A zero measurement-noise component is a valid request (the schema allows
/// 0): the default model's MMAE noise is floored, not refused (it was
/// refused with a message about `measurement_noise`, a field the client
/// never sent); the run finishes. A noise that is refused is named as the
/// client sent it, `noise`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_noise_free_output_is_accepted() {
    let s = start(crate::support::config()).await;
    for noise in [json!([0, 0.01]), json!([0.002, 0]), json!([0, 0])] {
        let (st, v) = create_sim(
            &s,
            json!({"mass": 75, "noise": noise, "duration": 1, "speed": 0}),
        )
        .await;
        assert_eq!(st, 201, "{noise}: {v}");
        let id = v["id"].as_str().unwrap();
        let done = wait_finished(&s, id, Duration::from_secs(60)).await;
        assert_eq!(
            (&done["status"], &done["samples"]),
            (&json!("finished"), &json!(100)),
            "{noise}: {done}"
        );
    }
    let (st, v) = create_sim(
        &s,
        json!({"model": msd(), "theta": 1.0, "noise": [0], "duration": 1, "speed": 0}),
    )
    .await;
    assert_eq!(st, 201, "{v}");
    for noise in [json!([-1, 0.01]), json!([0.01])] {
        let (st, v) = create_sim(&s, json!({"mass": 75, "noise": noise, "speed": 0})).await;
        let msg = v["error"]["message"].as_str().unwrap();
        assert_eq!(st, 400, "{v}");
        assert!(
            msg.starts_with("noise") && !msg.contains("measurement_noise"),
            "{msg}"
        );
    }
    s.stop().await;
}
