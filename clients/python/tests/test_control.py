"""Session control against the real server: reset, model change, state
export and import, predict, diagnostics, the gate and named sensors, and
the control events subscribers see (sync and async).

Estimates are compared as parsed JSON, float for float (exact equality)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from conftest import bare, example_file, msd_samples, synthetic_samples

import sved
from sved._api import reset_body
from sved._wire import subscription_item


def _held_zero(samples: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The samples with the last one's control set to 0: a fresh session
    holds u = 0 before its first sample, and a reset keeps the control held,
    so the two only agree if that control is 0."""
    out = [dict(s) for s in samples]
    out[-1]["u"] = [0.0]
    return out


# -- reset ---------------------------------------------------------------------

#: Where the estimator restarts: (x0, p0), per model.
RESETS: dict[str, tuple[list[float], list[list[float]]]] = {
    "hts": ([0.1, -0.02], [[2.0, 0.0], [0.0, 40.0]]),
    "msd": ([0.05, 0.0], [[0.5, 0.1], [0.1, 0.3]]),
}


def _model_and_samples(name: str) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    if name == "hts":
        return sved.hts_model(), synthetic_samples(300)
    return example_file("mass_spring_damper"), msd_samples(300)


@pytest.mark.parametrize("name", sorted(RESETS))
def test_reset_equals_a_fresh_session_started_there(client: sved.Client, name: str) -> None:
    """After ``reset(t, x0, p0)`` the estimates are those of a new session
    whose model starts there (``x0``, ``p0``, ``t0`` = the reset's time),
    given the same later samples, number for number."""
    model, samples = _model_and_samples(name)
    before, after = _held_zero(samples[:150]), samples[150:]
    x0, p0 = RESETS[name]
    t_reset = before[-1]["t"] + 0.004

    s = client.create_session(model)
    s.post_samples(before)
    restarted = s.reset(t=t_reset, x0=x0, p0=p0)
    assert restarted["t"] == t_reset and restarted["centre"] == x0
    assert restarted["p"] == p0 and restarted["rho"] == 0
    info = s.info()
    assert info["last_t"] == t_reset and info["latest"] == restarted
    assert info["samples"] == 150  # a reset is not a sample
    got = s.post_samples(after)

    fresh_model = {**model, "x0": x0, "p0": p0, "t0": t_reset}
    fresh_model.pop("p0_inv", None)
    fresh = client.create_session(fresh_model)
    assert bare(fresh.post_samples(after)) == bare(got)  # another session: other seqs
    for x in (s, fresh):
        x.delete()


def test_reset_with_probabilities_equals_a_fresh_session_with_that_prior(
    client: sved.Client,
) -> None:
    """A reset's ``probabilities`` restart the MMAE there: the same as a
    model whose ``identification.prior`` they are (and ``p0_inv`` as P0^-1)."""
    model, samples = _model_and_samples("msd")
    prior = [0.3, 0.2, 0.1, 0.1, 0.05, 0.05, 0.05, 0.05, 0.04, 0.03, 0.03]
    p0_inv = [[4.0, 0.0], [0.0, 2.0]]
    before, after = _held_zero(samples[:100]), samples[100:200]

    s = client.create_session(model)
    s.post_samples(before)
    restarted = client.reset(s.id, s.token, x0=[0.02, 0.01], p0_inv=p0_inv, probabilities=prior)
    assert restarted["t"] == before[-1]["t"]  # default: last_t
    assert restarted["identification"]["probabilities"] == pytest.approx(prior, abs=1e-12)
    got = s.post_samples(after)

    fresh_model = {
        **model,
        "x0": [0.02, 0.01],
        "p0_inv": p0_inv,
        "t0": before[-1]["t"],
        "identification": {**model["identification"], "prior": prior},
    }
    fresh_model.pop("p0")
    fresh = client.create_session(fresh_model)
    assert bare(fresh.post_samples(after)) == bare(got)
    for x in (s, fresh):
        x.delete()


def test_empty_reset_restarts_at_the_models_initial_set(client: sved.Client) -> None:
    model = sved.hts_model(identification=False)
    s = client.create_session(model)
    s.post_samples(synthetic_samples(20))
    restarted = s.reset()
    assert restarted["t"] == 0.2 and restarted["centre"] == list(sved.PAPER_X0)
    assert restarted["rho"] == 0 and restarted["realizable"] and restarted["verifiable"]
    s.delete()


# -- model change ----------------------------------------------------------------


def test_set_model_with_the_same_model_changes_nothing(client: sved.Client) -> None:
    model = sved.hts_model()
    samples = synthetic_samples(200)
    ref = client.create_session(model)
    expected = ref.post_samples(samples)

    s = client.create_session(model)
    first = s.post_samples(samples[:120])
    with s.subscribe(timeout=30) as sub:
        view = s.set_model(model)
        assert view["id"] == s.id and view["model"] == model and "token" not in s.data
        assert bare(view["latest"]) == bare(first[-1]) and view["last_t"] == first[-1]["t"]
        assert s.data["model"] == model
        event = next(sub)
        assert isinstance(event, sved.ControlEvent)
        assert (event.event, event.t, event.reset) == ("model", first[-1]["t"], False)
        assert bare(event.estimate) == bare(first[-1])
    assert bare(first + s.post_samples(samples[120:])) == bare(expected)
    for x in (ref, s):
        x.delete()


def test_set_model_carries_the_state_over_or_resets(client: sved.Client) -> None:
    model = sved.hts_model(identification=False)
    s = client.create_session(model)
    out = s.post_samples(synthetic_samples(50))
    other = example_file("mass_spring_damper")
    with pytest.raises(sved.ServerError) as ei:
        s.set_model(other)
    assert (ei.value.status, ei.value.code) == (409, "incompatible_model")
    assert s.info()["model"] == model  # refused: nothing changed

    # Another d: the set carries over (same centre), the model is the new one.
    wider = sved.hts_model(identification=False, d=2.0)
    view = client.set_model(s.id, wider, token=s.token)
    assert view["model"] == wider and view["latest"]["centre"] == out[-1]["centre"]

    view = s.set_model(other, reset=True)
    assert view["model"] == other and view["last_t"] == out[-1]["t"]
    assert view["latest"]["centre"] == other["x0"] and s.data["model"] == other
    assert len(s.post_samples(msd_samples(3, period=0.5))) == 3  # now a parametric session
    s.delete()


# -- state export and import -------------------------------------------------------


@pytest.mark.parametrize("diagnostics", [False, True])
def test_state_export_and_import_continue_exactly(client: sved.Client, diagnostics: bool) -> None:
    """An exported session, imported (after a trip through JSON text, as to a
    file), gives the same estimates as the original for the same samples."""
    model = sved.hts_model()
    samples = synthetic_samples(300)
    a = client.create_session(model, diagnostics=diagnostics)
    a.post_samples(samples[:180])
    exported = a.state()
    assert set(exported) == {"model", "state", "diagnostics"}
    assert exported["model"] == model and exported["diagnostics"] is diagnostics
    assert exported["state"]["t"] == samples[179]["t"]

    b = client.import_state(json.loads(json.dumps(exported)), label="copy")
    assert b.label == "copy" and b.data["diagnostics"] is diagnostics and b.token != a.token
    assert b.info()["last_t"] == samples[179]["t"] and b.data["samples"] == 0
    assert b.state() == exported

    # The same through create_session(model, state=...).
    c = client.create_session(model, state=exported["state"], diagnostics=diagnostics)
    later = samples[180:]
    expected = a.post_samples(later)
    assert bare(b.post_samples(later)) == bare(expected)
    assert bare(list(c.stream(later, batch=25))) == bare(expected)
    assert ("diagnostics" in expected[0]) is diagnostics
    for x in (a, b, c):
        x.delete()


async def test_async_state_export_and_import_continue_exactly(
    aclient: sved.AsyncClient,
) -> None:
    model = example_file("mass_spring_damper")
    samples = msd_samples(300)
    a = await aclient.create_session(model, diagnostics=True)
    await a.post_samples(samples[:200])
    exported = await a.state()
    b = await aclient.import_state(exported)
    assert (await aclient.state(b.id, b.token)) == exported
    expected = await a.post_samples(samples[200:])
    assert bare([e async for e in b.stream(samples[200:], batch=30)]) == bare(expected)
    assert all(sved.diagnostics_of(e) is not None for e in expected)
    for x in (a, b):
        await x.delete()


# -- predict -------------------------------------------------------------------------


def test_predict_changes_nothing_and_is_a_sample_without_y(client: sved.Client) -> None:
    model = sved.hts_model()
    samples = synthetic_samples(200)
    ref = client.create_session(model)
    expected = ref.post_samples(samples)

    s = client.create_session(model)
    s.post_samples(samples[:100])
    before = s.state()
    last_t = samples[99]["t"]
    at = last_t + 0.015
    predicted = s.predict(at)
    assert predicted["t"] == at
    assert s.predict(at) == predicted and client.predict(s.id, at, s.token) == predicted
    assert s.predict(last_t)["t"] == last_t
    assert s.state() == before  # nothing changed
    info = s.info()
    assert (info["samples"], info["last_t"]) == (100, last_t)

    # The same as a sample {t} without y on a copy.
    copy = client.import_state(before)
    assert bare(copy.post_samples([{"t": at}])) == [predicted]  # a prediction has no seq
    # And the session goes on as if there had been no prediction.
    assert bare(s.post_samples(samples[100:])) == bare(expected[100:])
    for x in (ref, s, copy):
        x.delete()


async def test_async_predict_and_reset(aclient: sved.AsyncClient) -> None:
    s = await aclient.create_session(sved.hts_model())
    await s.post_samples(_held_zero(synthetic_samples(50)))
    predicted = await s.predict(0.52)
    copy = await aclient.import_state(await s.state())
    assert bare(await copy.post_samples([{"t": 0.52}])) == [predicted]
    restarted = await s.reset(x0=[0.2, 0.0])
    assert restarted["centre"] == [0.2, 0.0] and restarted["t"] == 0.5
    again = await aclient.reset(s.id, s.token)  # the model's own initial set
    assert again["centre"] == list(sved.PAPER_X0) and (await s.info())["latest"] == again
    with pytest.raises(sved.ServerError) as ei:
        await s.predict(0.1)
    assert (ei.value.status, ei.value.code) == (422, "invalid_sample")
    for x in (s, copy):
        await x.delete()


# -- diagnostics, the gate, sensors --------------------------------------------------


def test_diagnostics_at_creation(client: sved.Client) -> None:
    s = client.create_session(sved.hts_model(), diagnostics=True)
    assert s.data["diagnostics"] is True
    samples = synthetic_samples(100)
    samples[10] = {"t": samples[10]["t"]}  # no measurement
    out = s.post_samples(samples)
    for k, e in enumerate(out):
        d = sved.diagnostics_of(e)
        assert d is not None and len(d["innovation"]) == 2
        assert d["budget"] is not None and d["budget"] > 0
        if k == 10:
            assert d["energy"] is None and d["budget_share"] is None
            assert d["innovation"] == [None, None] and d["log_likelihoods"] is None
        else:
            assert d["budget_share"] is not None and d["budget_share"] >= 0
            assert d["energy"] is not None and d["energy"] >= 0
            assert d["log_likelihoods"] is not None and len(d["log_likelihoods"]) == 11
        assert "gated" not in e  # no gate in the model
    arrays = sved.as_arrays(out)
    assert arrays["budget_share"].shape == (100,) and arrays["innovation"].shape == (100, 2)

    plain = client.create_session(sved.hts_model())
    assert plain.data["diagnostics"] is False
    assert sved.diagnostics_of(plain.post_samples(synthetic_samples(1))[0]) is None
    for x in (s, plain):
        x.delete()


def test_gate_and_named_sensors(client: sved.Client) -> None:
    """A linear model with a second, named sensor (the velocity) and a gate:
    a sample names its sensor, an outlier is gated, a wrong sensor is refused."""
    model = sved.linear_model(
        [[0, 1], [-2, -0.4]],
        [[0], [1]],
        [[1, 0]],
        q=[[100]],
        r=[[10]],
        b2=[[0], [1]],
        p0=[[0.25, 0], [0, 0.25]],
        d=1,
        sensors=[sved.sensor("velocity", [[0, 1]], [[5]])],
        gate=0.3,
    )
    assert model["sensors"] == [{"name": "velocity", "c": [[0.0, 1.0]], "r": [[5.0]]}]
    assert model["gate"] == {"budget_share": 0.3}
    s = client.create_session(model, diagnostics=True)
    out = s.post_samples(
        [
            {"t": 0.01, "y": [0.01], "u": [1.0]},
            {"t": 0.02, "y": [0.02], "sensor": "velocity"},
            {"t": 0.03, "y": [50.0]},  # far outside: more than 0.3 of the budget
        ]
    )
    assert [e["gated"] for e in out] == [False, False, True]
    diags = [sved.diagnostics_of(e) for e in out]
    assert diags[0] is not None and diags[0]["innovation"][1] is None  # the velocity is missing
    assert diags[1] is not None and diags[1]["innovation"][0] is None  # the position is
    assert diags[2] is not None and (diags[2]["budget_share"] or 0) > 0.3
    assert sved.as_arrays(out)["gated"].tolist() == [False, False, True]
    with pytest.raises(sved.ServerError) as ei:
        s.post_samples([{"t": 0.04, "y": [1.0], "sensor": "gps"}])
    assert (ei.value.status, ei.value.code) == (422, "invalid_sample")
    assert "gps" in ei.value.message
    s.delete()


def test_identification_prior(client: sved.Client) -> None:
    prior = [0.5] + [0.05] * 10
    model = example_file("mass_spring_damper")
    model["identification"]["prior"] = prior
    s = client.create_session(model)
    e = s.post_samples([{"t": 0.01}])[0]  # no measurement: the prior as it was
    assert e["identification"]["probabilities"] == pytest.approx(prior, abs=1e-12)
    s.delete()
    model["identification"]["prior"] = [0.5] * 11
    with pytest.raises(sved.ServerError) as ei:
        client.create_session(model)
    assert ei.value.code == "invalid_model" and "prior" in ei.value.message


# -- events ------------------------------------------------------------------------


def test_subscribers_see_the_reset(client: sved.Client) -> None:
    s = client.create_session(sved.hts_model())
    with s.subscribe(timeout=30) as sub, s.subscribe(timeout=30, on_event=lambda e: None) as quiet:
        first = s.post_samples(synthetic_samples(5))
        restarted = s.reset(x0=[0.0, 0.0])
        later = s.post_samples(synthetic_samples(5, start=6))
        items = [next(sub) for _ in range(11)]
        assert items[:5] == first and items[6:] == later
        event = items[5]
        assert isinstance(event, sved.ControlEvent)
        assert (event.event, event.t, event.reset) == ("reset", 0.05, True)
        assert event.estimate == restarted
        assert sub.received == 10 and sub.events == 1
        # With on_event, the iteration has estimates only.
        assert [next(quiet) for _ in range(10)] == first + later and quiet.events == 1
    s.delete()


async def test_async_subscribers_see_the_reset_and_the_model_change(
    aclient: sved.AsyncClient,
) -> None:
    model = sved.hts_model()
    s = await aclient.create_session(model)
    seen: list[sved.ControlEvent] = []
    async with s.subscribe(timeout=30) as sub, s.subscribe(timeout=30, on_event=seen.append) as cb:
        out = await s.post_samples(synthetic_samples(3))
        restarted = await s.reset()
        await s.set_model(model, reset=True)
        items = [await sub.__anext__() for _ in range(5)]
        assert items[:3] == out
        assert [(e.event, e.reset) for e in items[3:] if isinstance(e, sved.ControlEvent)] == [
            ("reset", True),
            ("model", True),
        ]
        assert isinstance(items[3], sved.ControlEvent) and items[3].estimate == restarted
        assert [await cb.__anext__() for _ in range(3)] == out
        more = await s.post_samples(synthetic_samples(1, start=4))
        assert await cb.__anext__() == more[0]
        assert [e.event for e in seen] == ["reset", "model"]
    await s.delete()


# -- errors ------------------------------------------------------------------------


def test_control_errors_carry_the_servers_code(client: sved.Client) -> None:
    s = client.create_session(sved.hts_model())
    s.post_samples(synthetic_samples(10))

    def code(call: Any) -> tuple[int | None, str]:
        with pytest.raises(sved.ServerError) as ei:
            call()
        return ei.value.status, ei.value.code

    assert code(lambda: s.reset(t=0.01)) == (422, "invalid_reset")  # before last_t
    assert code(lambda: s.reset(x0=[1.0])) == (422, "invalid_reset")
    assert code(lambda: s.reset(p0=[[1, 0], [0, 1]], p0_inv=[[1, 0], [0, 1]])) == (
        422,
        "invalid_reset",
    )
    assert code(lambda: s.reset(probabilities=[1.0])) == (422, "invalid_reset")
    assert code(lambda: client.reset(s.id)) == (401, "unauthorized")
    assert code(lambda: client.reset(s.id, "0" * 64)) == (403, "forbidden")
    assert code(lambda: client.reset("0123456789abcdef", "0" * 64)) == (404, "not_found")
    assert code(lambda: s.set_model({"kind": "nope"})) == (422, "invalid_model")
    assert code(lambda: client.set_model(s.id, sved.hts_model())) == (401, "unauthorized")
    assert code(lambda: client.state(s.id)) == (401, "unauthorized")
    assert code(lambda: client.create_session(sved.hts_model(), state={"bogus": 1})) == (
        422,
        "invalid_state",
    )
    assert code(lambda: s.predict(0.05)) == (422, "invalid_sample")
    assert s.info()["samples"] == 10 and s.info()["last_t"] == 0.1  # nothing changed
    with pytest.raises(ValueError):
        client.import_state({"model": sved.hts_model()})  # not an export
    s.delete()


def test_readme_control_snippet_runs(url: str, tmp_path: Path) -> None:
    """The README's snippet of section "Session control" runs as it is
    written (against the test server, in a scratch directory)."""
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme.split("## Session control", 1)[1]
    snippet = section.split("```python\n", 1)[1].split("```", 1)[0]
    assert "session.reset(" in snippet and "import_state(" in snippet
    result = subprocess.run(
        [sys.executable, "-c", snippet.replace("http://127.0.0.1:8080", url)],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout == "True\n"


# -- no server ---------------------------------------------------------------------


def test_control_frames_and_bodies() -> None:
    est = sved.Estimate({"t": 1.0, "centre": [0.0]})
    item = subscription_item(json.dumps({"event": "reset", "t": 1.0, "estimate": est}))
    assert item == sved.ControlEvent("reset", 1.0, est, True)
    item = subscription_item(
        json.dumps({"event": "model", "t": 2, "reset": False, "estimate": est})
    )
    assert item == sved.ControlEvent("model", 2.0, est, False)
    with pytest.raises(sved.ProtocolError):
        subscription_item('{"event":"reset","t":1}')
    assert reset_body(None, None, None, None, None) == {}
    assert reset_body(1, (0, 1), None, [[2, 0], [0, 2]], (0.5, 0.5)) == {
        "t": 1.0,
        "x0": [0.0, 1.0],
        "p0_inv": [[2.0, 0.0], [0.0, 2.0]],
        "probabilities": [0.5, 0.5],
    }
    with pytest.raises(TypeError):
        reset_body(None, 3, None, None, None)  # type: ignore[arg-type]
    assert sved.hts_model(gate=0.1)["gate"] == {"budget_share": 0.1}
    assert sved.hts_model(gate={"budget_share": 2})["gate"] == {"budget_share": 2}
    with pytest.raises(TypeError):
        sved.hts_model(gate=True)
    m = sved.hts_model(identification={"prior": (0.5, 0.5), "masses": [60, 90]})
    assert m["identification"]["prior"] == [0.5, 0.5]
    with pytest.raises(TypeError):
        sved.linear_model([[0]], [[1]], [[1]], q=[[1]], r=[[1]], p0=[[1]], sensors=[{"name": "a"}])
    assert sved.sensor("s", [[1]], [[1]], measurement_noise=[[0.1]]) == {
        "name": "s",
        "c": [[1.0]],
        "r": [[1.0]],
        "measurement_noise": [[0.1]],
    }
    assert sved.diagnostics_of({"t": 0}) is None
    with pytest.raises(sved.ProtocolError):
        sved.diagnostics_of({"diagnostics": {"energy": 1}})
