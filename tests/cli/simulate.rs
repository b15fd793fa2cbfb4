//! `sved simulate` end to end: the built binary writes the JSON-lines files
//! (one line per sample, parsing as the wire types) and figures 4-13 as PNG.

use std::path::Path;

use sved::wire::{Estimate, Sample, Truth};

use crate::support::sved;

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];

const FIGURES: [&str; 10] = [
    "fig04_theta.png",
    "fig05_theta_dot.png",
    "fig06_mmae_probabilities.png",
    "fig07_k_alpha.png",
    "fig08_k_beta.png",
    "fig09_theta_id.png",
    "fig10_theta_dot_id.png",
    "fig11_theta_mass50.png",
    "fig12_theta_mass100.png",
    "fig13_ellipses.png",
];

fn lines<T: serde::de::DeserializeOwned>(path: &Path) -> Vec<T> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .enumerate()
        .map(|(i, l)| {
            serde_json::from_str(l)
                .unwrap_or_else(|e| panic!("{} line {}: {e}", path.display(), i + 1))
        })
        .collect()
}

fn simulate(dir: &Path, extra: &[&str]) -> String {
    let out = sved()
        .args(["simulate", "--mass", "75", "--duration", "3", "--out"])
        .arg(dir)
        .args(extra)
        .output()
        .expect("running sved");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "sved simulate failed: {stderr}");
    stderr
}

#[test]
fn simulate_with_identification_writes_data_and_figures() {
    let dir = tempfile::tempdir().unwrap();
    let stderr = simulate(dir.path(), &["--identification"]);
    let n = (3.0f64 / 0.01).round() as usize;

    let samples: Vec<Sample> = lines(&dir.path().join("samples.jsonl"));
    let truth: Vec<Truth> = lines(&dir.path().join("truth.jsonl"));
    let asked: Vec<Estimate> = lines(&dir.path().join("estimates.jsonl"));
    let constant: Vec<Estimate> = lines(&dir.path().join("estimates_constant.jsonl"));
    for (name, len) in [
        ("samples", samples.len()),
        ("truth", truth.len()),
        ("estimates", asked.len()),
        ("estimates_constant", constant.len()),
    ] {
        assert_eq!(len, n, "{name}.jsonl has {len} lines, expected {n}");
    }
    for (((s, x), a), c) in samples.iter().zip(&truth).zip(&asked).zip(&constant) {
        assert_eq!(s.t, x.t);
        assert_eq!(s.t, a.t);
        assert_eq!(s.t, c.t);
        assert!(
            a.identification.is_some(),
            "identification missing at t = {}",
            a.t
        );
        assert!(
            c.identification.is_none(),
            "constant run identified at t = {}",
            c.t
        );
        assert!(a.truth.is_none() && c.truth.is_none());
    }
    assert!((samples[n - 1].t - 3.0).abs() < 1e-9);

    for name in FIGURES {
        let path = dir.path().join(name);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(bytes[..8], PNG_SIGNATURE, "{name} is not a PNG");
        assert!(bytes.len() > 20_000, "{name} is only {} bytes", bytes.len());
    }

    assert!(stderr.contains("ratio"), "no summary line: {stderr}");
    assert!(
        stderr.contains("most probable mass"),
        "no mass in summary: {stderr}"
    );
}

#[test]
fn simulate_without_identification_and_figures() {
    let dir = tempfile::tempdir().unwrap();
    simulate(dir.path(), &["--no-figures"]);
    let asked: Vec<Estimate> = lines(&dir.path().join("estimates.jsonl"));
    let identified: Vec<Estimate> = lines(&dir.path().join("estimates_identification.jsonl"));
    assert_eq!(asked.len(), 300);
    assert_eq!(identified.len(), 300);
    assert!(asked.iter().all(|e| e.identification.is_none()));
    assert!(identified.iter().all(|e| e.identification.is_some()));
    for name in FIGURES {
        assert!(
            !dir.path().join(name).exists(),
            "{name} written with --no-figures"
        );
    }
}

/// `sved simulate` with `args` (no implicit --mass), its exit status and stderr.
fn run(args: &[&str]) -> (bool, String) {
    let out = sved()
        .arg("simulate")
        .args(args)
        .output()
        .expect("running sved");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn example(name: &str) -> String {
    format!("{}/examples/{name}.json", env!("CARGO_MANIFEST_DIR"))
}

/// A parametric model's run: the true system at theta, the estimates as
/// the model says (with identification) and without, every state's figure,
/// the set on the chosen plane, the posterior over the grid and the
/// half-widths; truth of the model's dimension.
#[test]
fn simulate_a_parametric_model_writes_its_data_and_figures() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let model = example("mass_spring_damper");
    let (ok, stderr) = run(&[
        "--model",
        &model,
        "--theta",
        "0.83",
        "--duration",
        "6",
        "--period",
        "0.02",
        "--input",
        "multisine:1",
        "--plane",
        "1,0",
        "--out",
        out,
    ]);
    assert!(ok, "{stderr}");
    let samples: Vec<Sample> = lines(&dir.path().join("samples.jsonl"));
    let truth: Vec<Truth> = lines(&dir.path().join("truth.jsonl"));
    let asked: Vec<Estimate> = lines(&dir.path().join("estimates.jsonl"));
    let constant: Vec<Estimate> = lines(&dir.path().join("estimates_constant.jsonl"));
    assert_eq!(
        (samples.len(), truth.len(), asked.len(), constant.len()),
        (300, 300, 300, 300)
    );
    assert_eq!(samples[299].t, 6.0);
    assert!(truth.iter().all(|x| x.x.len() == 2));
    assert!(
        samples
            .iter()
            .all(|s| s.y.as_ref().is_some_and(|y| y.len() == 1))
    );
    let last = asked.last().unwrap().identification.as_ref().unwrap();
    assert!(last.parametric().is_some(), "{last:?}");
    assert!(constant.iter().all(|e| e.identification.is_none()));
    for name in [
        "fig_state_x1.png",
        "fig_state_x2.png",
        "fig_set.png",
        "fig_posterior.png",
        "fig_half_widths.png",
    ] {
        let bytes = std::fs::read(dir.path().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(bytes[..8], PNG_SIGNATURE, "{name} is not a PNG");
    }
    assert!(stderr.contains("most probable mass 0.8"), "{stderr}");
    assert!(stderr.contains("without identification"), "{stderr}");
}

/// Every ready model of examples/ runs through `sved simulate --model`.
#[test]
fn every_example_model_simulates() {
    for (name, extra) in [
        ("hts_paper", vec!["--theta", "65"]),
        ("hts_forgetting", vec!["--mass", "80"]),
        ("mass_spring_damper", vec!["--theta", "1.27"]),
        ("dc_motor", vec!["--theta", "0.012"]),
        ("linear_oscillator", vec![]),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let model = example(name);
        let mut args = vec![
            "--model",
            &model,
            "--duration",
            "2",
            "--no-figures",
            "--out",
        ];
        args.push(dir.path().to_str().unwrap());
        args.extend(extra);
        let (ok, stderr) = run(&args);
        assert!(ok, "{name}: {stderr}");
        let asked: Vec<Estimate> = lines(&dir.path().join("estimates.jsonl"));
        assert_eq!(asked.len(), 200, "{name}");
        assert!(
            asked.iter().all(|e| e.realizable && e.verifiable),
            "{name}: invalidated"
        );
    }
}

/// Bad arguments of a model's run are refused by name.
#[test]
fn simulate_refuses_what_does_not_fit_the_model() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let msd = example("mass_spring_damper");
    let lin = example("linear_oscillator");
    for (args, expected) in [
        (vec!["--model", msd.as_str()], "--theta"),
        (
            vec!["--model", msd.as_str(), "--theta", "3"],
            "outside the grid",
        ),
        (
            vec![
                "--model",
                msd.as_str(),
                "--theta",
                "1",
                "--noise",
                "0.1,0.1",
            ],
            "--noise",
        ),
        (
            vec!["--model", msd.as_str(), "--theta", "1", "--plane", "0,2"],
            "--plane",
        ),
        (
            vec!["--model", msd.as_str(), "--theta", "1", "--forgetting=-1"],
            "--forgetting",
        ),
        (
            vec!["--model", lin.as_str(), "--theta", "1"],
            "no parameter",
        ),
        (vec!["--theta", "1"], "--model"),
        (vec!["--noise", "0.1"], "2 outputs"),
    ] {
        let mut args = args;
        args.extend(["--duration", "1", "--no-figures", "--out", out]);
        let (ok, stderr) = run(&args);
        assert!(!ok, "{args:?} accepted");
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
    }
}
