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
