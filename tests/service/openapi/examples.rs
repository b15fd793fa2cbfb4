//! The examples routes, and the request examples of openapi.yaml (accepted).

use super::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn examples_routes_validate_against_the_schemas() {
    let spec = spec();
    let s = start(crate::support::config()).await;
    let (st, list) = s.get_json("/v1/examples").await;
    assert_eq!(st, 200);
    let list = list.as_array().unwrap();
    let names: Vec<&str> = list.iter().map(|e| e["name"].as_str().unwrap()).collect();
    let embedded: Vec<&str> = sved::wire::examples::EXAMPLES.iter().map(|e| e.0).collect();
    assert_eq!(names, embedded);
    for summary in list {
        assert_valid(&spec, "ExampleSummary", summary);
        let name = summary["name"].as_str().unwrap();
        let link = summary["links"]["model"].as_str().unwrap();
        assert_eq!(link, format!("/v1/examples/{name}"));
        let r = s.http.get(s.url(link)).send().await.unwrap();
        assert_eq!(r.status(), 200, "{link}");
        let content_type = r.headers()["content-type"].to_str().unwrap().to_string();
        assert!(
            content_type.starts_with("application/json"),
            "{content_type}"
        );
        let model: Value = r.json().await.unwrap();
        assert_valid(&spec, "Model", &model);
        assert_eq!(model["kind"], summary["kind"], "{name}");
        assert_eq!(model, example(name));
        // Valid as it is, as the description promises.
        s.create(&model).await;
    }
    let (st, e) = s.get_json("/v1/examples/nope").await;
    assert_eq!(st, 404);
    assert_valid(&spec, "Error", &e);
    assert_eq!(e["error"]["code"], "not_found");
    assert!(documented_statuses(&spec, "get", "/v1/examples/{name}").contains(&404));

    // The spec's own examples are the server's.
    let ops = &spec["paths"];
    let shown =
        &ops["/v1/examples"]["get"]["responses"]["200"]["content"]["application/json"]["example"];
    for entry in shown.as_array().unwrap() {
        assert!(
            list.contains(entry),
            "listExamples example {entry} is not served"
        );
    }
    let parameter = &ops["/v1/examples/{name}"]["get"]["parameters"][0];
    for e in parameter["examples"].as_object().unwrap().values() {
        assert!(names.contains(&e["value"].as_str().unwrap()), "{e}");
    }
    s.stop().await;
}

/// The request examples of the spec are real: valid against their schemas,
/// accepted by the server, and the parametric one is examples/mass_spring_damper.json.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn request_examples_are_accepted() {
    let spec = spec();
    let s = start(crate::support::config()).await;
    for (path, schema) in [
        ("/v1/sessions", "SessionRequest"),
        ("/v1/simulations", "SimulationRequest"),
    ] {
        let examples = request_examples(&spec, path);
        assert!(examples.iter().any(|(n, _)| n == "parametric"), "{path}");
        for (name, body) in examples {
            assert_valid(&spec, schema, &body);
            if name == "parametric" {
                assert_eq!(body["model"], example("mass_spring_damper"), "{path}");
            }
            let r = s.http.post(s.url(path)).json(&body).send().await.unwrap();
            let status = r.status().as_u16();
            let answer: Value = r.json().await.unwrap();
            assert_eq!(status, 201, "{path} example {name}: {answer}");
            assert_valid(&spec, "CreatedSession", &answer);
        }
    }
    s.stop().await;
}
