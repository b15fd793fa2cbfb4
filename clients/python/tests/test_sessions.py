"""Sessions, simulations and errors against the real server (sync API)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from conftest import API_KEY, Server, replay, sved_bin, synthetic_samples, wait_until

import sved


def test_create_list_get_delete(client: sved.Client) -> None:
    model = sved.hts_model(identification=False)
    s = client.create_session(model, label="unit test")
    assert s.kind == "estimator" and s.label == "unit test"
    assert len(s.id) == 16 and s.token and len(s.token) == 64
    assert s.created_at and s.created_at.endswith("Z")
    assert "token" not in s.data and s.data["model"] == model

    listed = {v["id"]: v for v in client.sessions()}
    assert s.id in listed and "token" not in listed[s.id]
    assert listed[s.id]["label"] == "unit test"

    info = s.info()
    assert info["id"] == s.id and info["samples"] == 0 and info["last_t"] is None
    assert info["latest"] is None and info["status"] == "running"

    other = client.session(s.id)
    assert other.id == s.id and other.kind == "estimator" and other.token is None

    s.delete()
    assert s.id not in {v["id"] for v in client.sessions()}
    with pytest.raises(sved.ServerError) as ei:
        s.info()
    assert (ei.value.status, ei.value.code) == (404, "not_found")


def test_delete_by_id_and_token(client: sved.Client) -> None:
    s = client.create_session(sved.hts_model())
    with pytest.raises(sved.ServerError) as ei:
        client.delete(s.id)
    assert (ei.value.status, ei.value.code) == (401, "unauthorized")
    client.delete(s.id, s.token)
    with pytest.raises(sved.ServerError) as ei:
        client.session(s.id)
    assert ei.value.code == "not_found"


def test_counters_and_latest(client: sved.Client) -> None:
    s = client.create_session(sved.hts_model())
    out = s.post_samples(synthetic_samples(5))
    info = s.info()
    assert info["samples"] == 5 and info["last_t"] == 0.05
    assert info["latest"] == out[-1]
    s.delete()


def test_errors_carry_code_and_message(client: sved.Client) -> None:
    with pytest.raises(sved.ServerError) as ei:
        client.create_session({"kind": "hts", "no_such_field": 1})
    e = ei.value
    assert (e.status, e.code) == (422, "invalid_model") and "no_such_field" in e.message

    with pytest.raises(sved.ServerError) as ei:
        client.create_session(sved.hts_model(d=-1))
    assert ei.value.code == "invalid_model" and "d" in ei.value.message

    with pytest.raises(sved.ServerError) as ei:
        client.session("0123456789abcdef")
    assert (ei.value.status, ei.value.code) == (404, "not_found")

    s = client.create_session(sved.hts_model())
    wrong = sved.Session(client, s.data, "0" * 64)
    with pytest.raises(sved.ServerError) as ei:
        wrong.post_samples(synthetic_samples(1))
    assert (ei.value.status, ei.value.code) == (403, "forbidden")
    with pytest.raises(sved.ServerError) as ei:
        list(wrong.stream(synthetic_samples(1)))
    assert (ei.value.status, ei.value.code) == (403, "forbidden")
    with pytest.raises(sved.ServerError) as ei:
        client.session(s.id).post_samples(synthetic_samples(1))
    assert (ei.value.status, ei.value.code) == (401, "unauthorized")

    s.post_samples(synthetic_samples(3))
    with pytest.raises(sved.ServerError) as ei:
        s.post_samples([{"t": 0.5}, {"t": 0.001}])
    assert (ei.value.status, ei.value.code) == (409, "stale_sample")
    assert "sample 1" in ei.value.message
    with pytest.raises(sved.ServerError) as ei:
        s.post_samples([{"t": 0.5}, {"t": 0.6, "bogus": 1}])
    assert (ei.value.status, ei.value.code) == (422, "invalid_sample")
    assert "sample 1" in ei.value.message
    assert s.info()["samples"] == 3  # bad batches changed nothing
    s.delete()


def test_simulation_session(client: sved.Client, tmp_path: Path) -> None:
    """A simulator session at full speed equals ``sved simulate`` number for
    number when its model sets no forgetting (``sved simulate`` has none);
    by default it gets forgetting 0.1, and equals ``sved replay`` of its
    model on the simulator's samples."""
    s = client.start_simulation(75, duration=1, speed=0, seed=3, label="sim")
    assert s.kind == "simulation" and s.token
    assert s.data["simulation"]["samples"] == 100
    model = s.data["model"]
    assert model["kind"] == "hts" and model["forgetting"] == 0.1  # the simulations' default
    wait_until(lambda: s.info()["status"] != "running", "the simulation to finish")
    assert s.data["status"] == "finished" and s.data["samples"] == 100

    with pytest.raises(sved.ServerError) as ei:
        s.post_samples(synthetic_samples(1))
    assert (ei.value.status, ei.value.code) == (409, "read_only_session")

    history = s.history(limit=1000)
    truth = [e.pop("truth") for e in history]
    subprocess.run(
        [
            str(sved_bin()),
            "simulate",
            "--mass",
            "75",
            "--duration",
            "1",
            "--seed",
            "3",
            "--identification",
            "--out",
            str(tmp_path),
            "--no-figures",
        ],
        check=True,
    )
    true_x = [json.loads(x)["x"] for x in (tmp_path / "truth.jsonl").read_text().splitlines()]
    assert truth == true_x
    assert history == replay(model, tmp_path / "samples.jsonl", tmp_path)
    s.delete()

    s = client.start_simulation(75, duration=1, speed=0, seed=3, model=dict(model, forgetting=0))
    assert s.data["model"]["forgetting"] == 0
    wait_until(lambda: s.info()["status"] != "running", "the simulation to finish")
    history = s.history(limit=1000)
    assert [e.pop("truth") for e in history] == true_x
    lines = (tmp_path / "estimates.jsonl").read_text().splitlines()
    # Both numbered from 1, as a session numbers them.
    assert history == [json.loads(x) for x in lines]
    s.delete()


def test_simulation_options_and_errors(client: sved.Client) -> None:
    s = client.start_simulation(
        65,
        duration=0.5,
        speed=0,
        seed=9,
        noise=(0.001, 0.005),
        disturbance=(0.01, 1.0),
        identification=False,
        initial_state=(0.05, 0.0),
    )
    sim = s.data["simulation"]
    assert sim["mass"] == 65 and sim["noise"] == [0.001, 0.005]
    assert sim["disturbance"] == {"amplitude": 0.01, "frequency": 1.0}
    assert "identification" not in s.data["model"]
    s.delete()
    with pytest.raises(sved.ServerError) as ei:
        client.start_simulation(75, duration=-1)
    assert (ei.value.status, ei.value.code) == (400, "invalid_request")
    with pytest.raises(sved.ServerError) as ei:
        client.start_simulation(75, model={"kind": "hts"}, identification=True)
    assert ei.value.code == "invalid_request"


def test_api_key(aux_server: Server) -> None:
    with sved.Client(aux_server.url) as anonymous:
        with pytest.raises(sved.ServerError) as ei:
            anonymous.sessions()
        assert (ei.value.status, ei.value.code) == (401, "unauthorized")
        assert anonymous.health()["status"] == "ok"  # operations stay open
    with sved.Client(aux_server.url, api_key="wrong") as wrong:
        with pytest.raises(sved.ServerError) as ei:
            wrong.sessions()
        assert ei.value.code == "forbidden"
    with sved.Client(aux_server.url, api_key=API_KEY) as c:
        s = c.create_session(sved.hts_model())
        with s.subscribe(timeout=30) as sub:
            got = list(s.stream(synthetic_samples(1)))  # WebSocket upgrade with the key
            assert next(sub) == got[0]
        with sved.Client(aux_server.url) as anonymous:
            handle = sved.Session(anonymous, {"id": s.id}, s.token)
            with pytest.raises(sved.ServerError) as ei:
                handle.subscribe()  # the upgrade is refused without the key
            assert (ei.value.status, ei.value.code) == (401, "unauthorized")
        s.delete()
