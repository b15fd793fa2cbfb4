//! `sved replay` end to end: JSON lines in and out, `-` for stdin/stdout,
//! and a bad line stops the run with its line number and a non-zero exit.

use std::io::Write;
use std::process::Stdio;

use crate::support::sved;

fn write_model(dir: &std::path::Path) -> std::path::PathBuf {
    let path = dir.join("model.json");
    std::fs::write(&path, r#"{"kind": "hts", "identification": {}}"#).unwrap();
    path
}

#[test]
fn replay_writes_one_estimate_per_sample_from_stdin_to_stdout() {
    let dir = tempfile::tempdir().unwrap();
    let model = write_model(dir.path());
    let mut child = sved()
        .args([
            "replay",
            "--model",
            model.to_str().unwrap(),
            "--samples",
            "-",
            "--output",
            "-",
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let input = "{\"t\": 0.01, \"y\": [0.29, -0.1], \"u\": 12.5}\n\n{\"t\": 0.02, \"y\": [0.28, null]}\n{\"t\": 0.03}\n";
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let lines: Vec<sved::wire::Estimate> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(
        lines.iter().map(|e| e.t).collect::<Vec<_>>(),
        vec![0.01, 0.02, 0.03]
    );
    assert!(
        lines
            .iter()
            .all(|e| e.identification.is_some() && e.verifiable)
    );
}

#[test]
fn a_bad_line_stops_with_its_number_and_a_nonzero_exit() {
    let dir = tempfile::tempdir().unwrap();
    let model = write_model(dir.path());
    for (bad, words) in [
        (
            "{\"t\": 0.03, \"y\": [1]}",
            "line 3: y has 1 entries, the model has 2",
        ),
        (
            "{\"t\": 0.005}",
            "line 3: t = 0.005 is before the previous sample time 0.02",
        ),
        ("not json", "line 3: invalid sample"),
        (
            "{\"t\": 0.03, \"v\": 1}",
            "line 3: invalid sample: unknown field `v`",
        ),
    ] {
        let samples = dir.path().join("samples.jsonl");
        std::fs::write(
            &samples,
            format!("{{\"t\": 0.01, \"y\": [0.3, 0]}}\n{{\"t\": 0.02}}\n{bad}\n{{\"t\": 0.04}}\n"),
        )
        .unwrap();
        let out_path = dir.path().join("out.jsonl");
        let out = sved()
            .args(["replay", "--model", model.to_str().unwrap()])
            .args([
                "--samples",
                samples.to_str().unwrap(),
                "--output",
                out_path.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert!(!out.status.success(), "{bad} accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(words), "stderr {err:?} does not say {words:?}");
        // The estimates of the lines before the bad one are written.
        assert_eq!(
            std::fs::read_to_string(&out_path).unwrap().lines().count(),
            2
        );
    }
}

#[test]
fn a_bad_model_file_is_refused_with_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("bad.json");
    std::fs::write(&model, r#"{"kind": "hts", "d": -1}"#).unwrap();
    let out = sved()
        .args(["replay", "--model", model.to_str().unwrap()])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("d: must be > 0"));
}

/// `sved replay` of `args` fed `input` on stdin: (success, stdout, stderr).
fn run(args: &[&str], input: &str) -> (bool, String, String) {
    let mut child = sved()
        .arg("replay")
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // A run refused at once does not read its input.
    let _ = child.stdin.take().unwrap().write_all(input.as_bytes());
    let out = child.wait_with_output().unwrap();
    let text = |b: Vec<u8>| String::from_utf8(b).unwrap();
    (out.status.success(), text(out.stdout), text(out.stderr))
}

#[test]
fn replay_state_continues_an_exported_state_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let model = write_model(dir.path());
    let model_path = model.to_str().unwrap();
    let first =
        "{\"t\": 0.01, \"y\": [0.29, -0.1], \"u\": 12.5}\n{\"t\": 0.02, \"y\": [0.28, 0.0]}\n";
    let rest = "{\"t\": 0.03, \"y\": [0.27, null]}\n{\"t\": 0.05}\n";
    let (ok, whole, err) = run(&["--model", model_path], &format!("{first}{rest}"));
    assert!(ok, "{err}");
    // The state after the first two samples, as `GET .../state` exports it.
    let text = std::fs::read_to_string(&model).unwrap();
    let (spec, m) = sved::wire::model::parse_model(&text).unwrap();
    let mut est = sved::core::Estimator::new(&m);
    for line in first.lines() {
        let s: sved::wire::Sample = serde_json::from_str(line).unwrap();
        est.step(&s.measurement()).unwrap();
    }
    let export = sved::wire::state::StateExport::of(&spec, &est);
    let state = dir.path().join("state.json");
    std::fs::write(&state, serde_json::to_string(&export).unwrap()).unwrap();
    // Numbered on from the two estimates before, as the session would.
    let state_arg = state.to_str().unwrap();
    let (ok, continued, err) = run(&["--state", state_arg, "--seq-after", "2"], rest);
    assert!(ok, "{err}");
    let tail: Vec<&str> = whole.lines().skip(2).collect();
    assert_eq!(continued.lines().collect::<Vec<_>>(), tail);
    // Not both; a state file that is not one is refused, naming what is wrong.
    let (ok, _, err) = run(
        &["--state", state.to_str().unwrap(), "--model", model_path],
        rest,
    );
    assert!(!ok && err.contains("--model"), "{err}");
    let (ok, _, err) = run(&[], rest);
    assert!(!ok && err.contains("--model"), "{err}");
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, r#"{"model": {"kind": "hts"}, "state": {"t": 0}}"#).unwrap();
    let (ok, _, err) = run(&["--state", bad.to_str().unwrap()], rest);
    assert!(!ok && err.contains("state: missing field `sve`"), "{err}");
    std::fs::write(&bad, text.replace("identification", "identity")).unwrap();
    let (ok, _, err) = run(&["--state", bad.to_str().unwrap()], rest);
    assert!(!ok && err.contains("state file"), "{err}");
}
