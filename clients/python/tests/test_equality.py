"""The key property: the client's estimates equal ``sved replay`` on the same
model and samples, number for number (exact equality of the parsed JSON)."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import pytest
from conftest import replay

import sved


def _linear_hts(mass: float = 75.0) -> dict[str, Any]:
    # The HTS linearised at `mass` (docs/estimator.md (19)-(23)), as a linear model.
    m1, l2, i2, g = 80.0, 0.9, 10.0, 9.81
    m0 = mass * l2 - (mass + m1) * (mass * l2**2 + i2) / (mass * l2)
    alpha, beta = -(mass + m1) * g / m0, 1.0 / m0
    return {
        "kind": "linear",
        "a": [[0, 1], [alpha, 0]],
        "b1": [[0], [1]],
        "b2": [[0], [beta]],
        "k": [[0.5, 0]],
        "g": [[1e-4]],
        "c": [[1, 0], [0, 1]],
        "q": [[1]],
        "r": [[1, 0], [0, 1]],
        "p0_inv": [[0.2742, 0], [0, 0.0027]],
        "x0": [0.3, 0],
        "d": 1,
    }


MODELS = {
    "hts-identification": sved.hts_model(),
    "hts-constant-bounds": sved.hts_model(identification=False),
    "hts-custom": sved.hts_model(
        (60, 95),
        p0=[[4, 0], [0, 400]],
        x0=[0.1, 0],
        d=2,
        identification={"masses": [60, 65, 70, 75, 80, 85, 90, 95], "confidence": 2.5},
    ),
    "linear": _linear_hts(),
}


@pytest.mark.parametrize("name", sorted(MODELS))
def test_client_equals_sved_replay(
    name: str, client: sved.Client, url: str, sim_dir: Path, tmp_path: Path
) -> None:
    model = MODELS[name]
    samples_file = sim_dir / "samples.jsonl"
    expected = replay(model, samples_file, tmp_path)
    assert len(expected) == 500

    samples = list(sved.read_samples(samples_file))
    s = client.create_session(model)
    assert s.send_file(samples_file) == expected  # WebSocket, batches of 100
    s.delete()

    s = client.create_session(model)
    assert s.post_samples(samples) == expected  # HTTP, one batch
    s.delete()

    s = client.create_session(model)
    assert s.post_samples(samples[:123], ndjson=True) == expected[:123]
    assert list(s.stream(samples[123:], batch=17, max_in_flight=5)) == expected[123:]
    assert s.history(limit=500) == expected[-256:]
    s.delete()

    async def run_async() -> list[sved.Estimate]:
        async with sved.AsyncClient(url) as ac:
            a = await ac.create_session(model)
            got = [e async for e in a.stream(samples, batch=50)]
            await a.delete()
            return got

    assert asyncio.run(run_async()) == expected


def test_replay_of_the_simulators_own_estimates(client: sved.Client, sim_dir: Path) -> None:
    """``sved simulate`` (no identification) wrote estimates.jsonl with the
    paper's model: the server gives the same ones for its samples."""
    expected = list(sved.read_samples(sim_dir / "estimates.jsonl"))
    s = client.create_session({"kind": "hts"})
    # estimates.jsonl numbers its own; the session's are the same here
    assert s.send_file(sim_dir / "samples.jsonl") == expected
    s.delete()
