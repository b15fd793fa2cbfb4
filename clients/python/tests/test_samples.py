"""Samples over HTTP and the producer WebSocket; history (sync API)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import synthetic_samples

import sved


def test_post_samples_json_and_ndjson(client: sved.Client, samples: list[dict[str, Any]]) -> None:
    a = client.create_session(sved.hts_model())
    b = client.create_session(sved.hts_model())
    ea = a.post_samples(samples[:200])
    eb = b.post_samples(samples[:200], ndjson=True)
    assert len(ea) == 200 and ea == eb
    assert [e["t"] for e in ea] == [s["t"] for s in samples[:200]]
    e = ea[-1]
    assert e["realizable"] and e["verifiable"] and len(e["centre"]) == 2
    assert len(e["bounds"]) == 2 and "identification" in e
    assert a.post_samples([]) == []
    a.delete()
    b.delete()


@pytest.mark.parametrize(("batch", "max_in_flight"), [(1, 1), (7, 3), (100, 4), (1000, 2)])
def test_stream_matches_post_samples(
    client: sved.Client, samples: list[dict[str, Any]], batch: int, max_in_flight: int
) -> None:
    ref = client.create_session(sved.hts_model())
    expected = ref.post_samples(samples)
    s = client.create_session(sved.hts_model())
    got = list(s.stream(iter(samples), batch=batch, max_in_flight=max_in_flight))
    assert got == expected
    assert s.info()["samples"] == len(samples)
    ref.delete()
    s.delete()


def test_stream_reads_input_lazily(client: sved.Client) -> None:
    """Back-pressure: the input is read only as far as the window allows."""
    pulled = 0

    def source() -> Iterator[dict[str, Any]]:
        nonlocal pulled
        for sample in synthetic_samples(1000):
            pulled += 1
            yield sample

    s = client.create_session(sved.hts_model(identification=False))
    it = s.stream(source(), batch=10, max_in_flight=3)
    first = next(it)
    assert first["t"] == 0.01
    assert pulled == 30  # three frames of ten in flight, no more
    rest = list(it)
    assert len(rest) == 999 and pulled == 1000
    s.delete()


def test_send_file(client: sved.Client, sim_dir: Path, samples: list[dict[str, Any]]) -> None:
    s = client.create_session(sved.hts_model())
    got = s.send_file(sim_dir / "samples.jsonl", batch=64)
    ref = client.create_session(sved.hts_model())
    assert got == ref.post_samples(samples)
    s.delete()
    ref.delete()


def test_refused_frame_mid_stream(client: sved.Client) -> None:
    """A bad frame changes nothing; frames already in flight behind it are
    applied, and the error says so."""
    data = synthetic_samples(60)
    data[15] = {"t": 0.001, "y": [0.0, 0.0]}  # before sample 14: stale
    s = client.create_session(sved.hts_model(identification=False))
    got: list[dict[str, Any]] = []
    with pytest.raises(sved.ServerError) as ei:
        for e in s.stream(data, batch=10, max_in_flight=4):
            got.append(e)
    err = ei.value
    assert err.status is None and err.code == "stale_sample"
    assert err.index == 10 and "sample 5" in err.message
    # Frames 2, 3 and 4 were in flight behind the refused frame 1.
    assert err.detail and "30 later sample(s)" in err.detail and "index 49" in err.detail
    assert len(got) == 10
    info = s.info()
    assert info["samples"] == 40 and info["rejected"] == 1 and info["last_t"] == 0.5
    s.delete()


def test_bad_frame_keeps_the_socket_usable(client: sved.Client) -> None:
    s = client.create_session(sved.hts_model(identification=False))
    s.post_samples(synthetic_samples(5))
    with pytest.raises(sved.ServerError) as ei:
        list(s.stream([{"t": 0.01}]))  # stale
    assert ei.value.code == "stale_sample" and ei.value.index == 0
    assert ei.value.detail and "no later sample was applied" in ei.value.detail
    assert len(list(s.stream(synthetic_samples(5, start=6)))) == 5
    s.delete()


def test_connection_lost_names_last_acknowledged(client: sved.Client) -> None:
    s = client.create_session(sved.hts_model(identification=False))
    it = s.stream(synthetic_samples(20000), batch=10, max_in_flight=1)
    assert next(it)["t"] == 0.01
    s.delete()  # the server closes the producer socket (1000, "session deleted")
    seen = 1
    with pytest.raises(sved.ConnectionLost) as ei:
        for _ in it:
            seen += 1
    lost = ei.value
    assert lost.close_code == 1000 and "session deleted" in lost.close_reason
    assert lost.last_acknowledged == seen - 1
    assert f"last acknowledged sample index {seen - 1}" in str(lost)
    assert seen < 20000


def test_encoding_error_names_the_sample(client: sved.Client) -> None:
    s = client.create_session(sved.hts_model())
    data = synthetic_samples(3)
    data[2]["y"] = [float("nan"), 0.0]
    with pytest.raises(ValueError, match="sample 2"):
        list(s.stream(data))
    with pytest.raises(ValueError, match="sample 2"):
        s.post_samples(data)
    s.delete()


def test_history(client: sved.Client) -> None:
    s = client.create_session(sved.hts_model(identification=False))
    out = s.post_samples(synthetic_samples(300))
    assert s.history() == out[-256:]  # the server keeps 256 by default
    assert s.history(limit=3) == out[-3:]
    assert s.history(since=2.5) == out[250:]
    assert s.history(since=2.5, limit=4) == out[250:254]
    assert s.history(since=10) == []
    with pytest.raises(sved.ServerError) as ei:
        s.history(limit=-1)
    assert ei.value.code == "invalid_request"
    s.delete()
