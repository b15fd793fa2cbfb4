"""The example script and numpy output, against the real server."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

import sved

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "simulate_and_stream.py"


def test_example_simulates_and_streams(client: sved.Client, url: str) -> None:
    before = {v["id"] for v in client.sessions()}
    result = subprocess.run(
        [sys.executable, str(EXAMPLE), "--url", url, "--duration", "3", "--mass", "75"],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert "final estimate at t = 3.00 s:" in result.stdout
    assert "realizable  True, verifiable True" in result.stdout
    assert "rider mass" in result.stdout
    assert {v["id"] for v in client.sessions()} == before


def test_as_arrays_of_server_estimates(client: sved.Client, samples: list[dict[str, Any]]) -> None:
    np = pytest.importorskip("numpy")
    s = client.create_session(sved.hts_model())
    est = s.post_samples(samples)
    s.delete()
    a = sved.as_arrays(est)
    assert a["t"].shape == (500,) and a["centre"].shape == (500, 2)
    assert a["bounds"].shape == (500, 2, 2) and a["p"].shape == (500, 2, 2)
    assert a["probabilities"].shape == (500, 11) and a["verifiable"].all()
    assert np.array_equal(a["centre"][-1], np.array(est[-1]["centre"]))
    assert (a["bounds"][:, :, 0] <= a["centre"]).all() and (
        a["centre"] <= a["bounds"][:, :, 1]
    ).all()
