"""The ``sved-client`` console command."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import replay, synthetic_samples, wait_until

import sved
from sved.cli import main


def _command() -> list[str]:
    script = shutil.which("sved-client", path=str(Path(sys.executable).parent))
    return [script] if script else [sys.executable, "-m", "sved"]


def test_replay_command_equals_sved_replay(
    client: sved.Client, url: str, sim_dir: Path, tmp_path: Path
) -> None:
    model = sved.hts_model()
    model_file = tmp_path / "model.json"
    model_file.write_text(json.dumps(model))
    out = tmp_path / "est.jsonl"
    before = {v["id"] for v in client.sessions()}
    result = subprocess.run(
        [
            *_command(),
            "replay",
            str(model_file),
            str(sim_dir / "samples.jsonl"),
            "--url",
            url,
            "--output",
            str(out),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert "500 estimates" in result.stderr
    got = [json.loads(line) for line in out.read_text().splitlines()]
    assert got == replay(model, sim_dir / "samples.jsonl", tmp_path)
    assert {v["id"] for v in client.sessions()} == before  # the session was deleted


def test_replay_keep_and_stdout(
    client: sved.Client, url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    model_file = tmp_path / "model.json"
    model_file.write_text(json.dumps(sved.hts_model(identification=False)))
    samples_file = tmp_path / "s.jsonl"
    samples_file.write_text("".join(json.dumps(s) + "\n" for s in synthetic_samples(3)))
    assert main(["replay", str(model_file), str(samples_file), "--url", url, "--keep"]) == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert [json.loads(x)["t"] for x in lines] == [0.01, 0.02, 0.03]
    kept = captured.err.split("session ")[1].split()[0]
    token = captured.err.split("(token ")[1].split(")")[0]
    assert client.session(kept).info()["samples"] == 3
    client.delete(kept, token)


def test_replay_errors_exit_nonzero(
    url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    model_file = tmp_path / "model.json"
    model_file.write_text('{"kind": "hts", "oops": true}')
    samples_file = tmp_path / "s.jsonl"
    samples_file.write_text('{"t": 0.01}\n')
    assert main(["replay", str(model_file), str(samples_file), "--url", url]) == 1
    err = capsys.readouterr().err
    assert "sved-client: error:" in err and "invalid_model" in err and "oops" in err


def test_watch_command(client: sved.Client, url: str) -> None:
    s = client.create_session(sved.hts_model())
    proc = subprocess.Popen(
        [*_command(), "watch", s.id, "--url", url, "--count", "3"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_until(lambda: s.info()["subscribers"] == 1, "watch to subscribe")
        s.post_samples(synthetic_samples(2))
        s.reset()  # reported on stderr, not an estimate line
        s.post_samples(synthetic_samples(1, start=3))
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr
    assert "reset at t=0.02" in stderr
    lines = stdout.splitlines()
    assert len(lines) == 3
    assert lines[0].startswith("t=0.01 centre=[")
    for line in lines:
        assert " bounds=[[" in line and "realizable=true" in line and "verifiable=true" in line
        assert " mass=[" in line
    s.delete()


def test_watch_unknown_session(url: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["watch", "0000000000000000", "--url", url]) == 1
    assert "not_found" in capsys.readouterr().err
