//! The ready model files of `examples/`, embedded: a user starts from one
//! (`GET /v1/examples/{name}`, the dashboard's model chooser), and the tests
//! check that each is a valid model.

/// (name, what it is, the model's JSON).
pub const EXAMPLES: [(&str, &str, &str); 5] = [
    (
        "hts_paper",
        "the HTS as in the paper: 50..100 kg, identification over 11 masses",
        include_str!("../../examples/hts_paper.json"),
    ),
    (
        "hts_forgetting",
        "the paper's HTS with forgetting 0.05 1/s, for runs of hours",
        include_str!("../../examples/hts_forgetting.json"),
    ),
    (
        "mass_spring_damper",
        "a mass-spring-damper whose mass (0.5..1.5 kg) is unknown; position measured",
        include_str!("../../examples/mass_spring_damper.json"),
    ),
    (
        "dc_motor",
        "a DC motor whose load inertia is unknown; angle and current measured",
        include_str!("../../examples/dc_motor.json"),
    ),
    (
        "linear_oscillator",
        "a plain linear system: a damped oscillator with an uncertain spring",
        include_str!("../../examples/linear_oscillator.json"),
    ),
];

/// The example called `name`.
pub fn example(name: &str) -> Option<&'static str> {
    EXAMPLES
        .iter()
        .find(|(n, _, _)| *n == name)
        .map(|(_, _, json)| *json)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::ModelSpec;

    #[test]
    fn every_example_is_a_valid_model() {
        for (name, _, json) in EXAMPLES {
            if let Err(e) = ModelSpec::from_json(json) {
                panic!("examples/{name}.json: {e}");
            }
        }
        assert!(example("dc_motor").is_some() && example("nope").is_none());
    }
}
