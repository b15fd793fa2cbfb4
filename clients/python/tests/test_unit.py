"""Unit tests that need no server."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

import sved
from sved._wire import Pipeline, batch_body, subscription_item, ws_url
from sved.cli import format_estimate


def test_hts_model_defaults_are_the_papers() -> None:
    m = sved.hts_model()
    assert m == {
        "kind": "hts",
        "mass_range": [50.0, 100.0],
        "p0_inv": [[0.2742, 0.0], [0.0, 0.0027]],
        "x0": [0.3, 0.0],
        "d": 1.0,
        "identification": {},
    }
    assert sved.Client.hts_model is sved.hts_model or sved.Client.hts_model() == m


def test_hts_model_options() -> None:
    m = sved.hts_model(
        (60, 90), p0=[[4, 0], [0, 300]], identification={"confidence": 2}, plant={"m1": 70}
    )
    assert m["mass_range"] == [60.0, 90.0]
    assert m["p0"] == [[4.0, 0.0], [0.0, 300.0]] and "p0_inv" not in m
    assert m["identification"] == {"confidence": 2}
    assert m["plant"] == {"m1": 70}
    assert "identification" not in sved.hts_model(identification=False)
    assert "identification" not in sved.hts_model(identification=None)
    with pytest.raises(ValueError):
        sved.hts_model(p0=[[1, 0], [0, 1]], p0_inv=[[1, 0], [0, 1]])


def test_error_bodies() -> None:
    e = sved.ServerError.from_body(
        422, b'{"error":{"code":"invalid_model","message":"model.d: bad"}}'
    )
    assert (e.status, e.code, e.message) == (422, "invalid_model", "model.d: bad")
    assert "invalid_model" in str(e) and "model.d: bad" in str(e) and "422" in str(e)
    e = sved.ServerError.from_body(502, b"<html>bad gateway</html>")
    assert (e.status, e.code) == (502, "http_error") and "bad gateway" in e.message
    assert isinstance(e, sved.SvedError)


def test_subscription_frames() -> None:
    assert subscription_item('{"lagged":7}') == sved.Lagged(7)
    assert subscription_item('{"t":1,"centre":null}') == {"t": 1, "centre": None}
    with pytest.raises(sved.ServerError) as ei:
        subscription_item('{"error":{"code":"x","message":"y"}}')
    assert ei.value.code == "x" and ei.value.status is None
    with pytest.raises(sved.ProtocolError):
        subscription_item("not json")


def test_sample_encoding() -> None:
    body, n, ctype = batch_body([{"t": 0.01, "y": [1, None]}, {"t": 0.02, "u": 3}], False)
    assert (n, ctype) == (2, "application/json")
    assert json.loads(body) == [{"t": 0.01, "y": [1, None]}, {"t": 0.02, "u": 3}]
    body, n, ctype = batch_body([{"t": 0.01}, {"t": 0.02}], True)
    assert ctype == "application/x-ndjson" and body == '{"t":0.01}\n{"t":0.02}\n'
    with pytest.raises(ValueError, match="sample 1"):
        batch_body([{"t": 0.01}, {"t": math.nan}], False)


def test_numpy_values_are_encoded() -> None:
    np = pytest.importorskip("numpy")
    body, _, _ = batch_body([{"t": np.float64(0.5), "y": np.array([1.0, 2.0])}], False)
    assert json.loads(body) == [{"t": 0.5, "y": [1.0, 2.0]}]


def test_pipeline_accounting() -> None:
    p = Pipeline(batch=2, max_in_flight=2)
    p.frame([{"t": 1}, {"t": 2}])
    p.frame([{"t": 3}])
    assert not p.can_send() and p.sent == 3
    assert p.answer('[{"t":1},{"t":2}]') == [{"t": 1}, {"t": 2}]
    err = p.answer('{"error":{"code":"invalid_sample","message":"sample 0: bad"}}')
    assert isinstance(err, sved.ServerError) and err.index == 2
    lost = p.lost(Exception("gone"))
    assert lost.last_acknowledged == 1 and "last acknowledged sample index 1" in str(lost)
    with pytest.raises(sved.ProtocolError):
        p.frame([{"t": 4}])
        p.answer("[]")


def test_ws_urls() -> None:
    assert ws_url("http://h:1", "/v1/x") == "ws://h:1/v1/x"
    assert ws_url("https://h/base/", "/v1/x") == "wss://h/base/v1/x"
    with pytest.raises(ValueError):
        ws_url("ftp://h", "/v1/x")


def test_read_samples(tmp_path: Path) -> None:
    f = tmp_path / "s.jsonl"
    f.write_text('{"t":0.01}\n\n{"t":0.02,"y":[1,2]}\n')
    assert list(sved.read_samples(f)) == [{"t": 0.01}, {"t": 0.02, "y": [1, 2]}]
    f.write_text('{"t":0.01}\n[1]\n')
    with pytest.raises(ValueError, match="line 2"):
        list(sved.read_samples(f))


def test_format_estimate() -> None:
    line = format_estimate(
        {
            "t": 0.01,
            "centre": [0.25, -0.5],
            "bounds": [[0, 0.5], [-1, 0]],
            "realizable": True,
            "verifiable": True,
            "identification": {"mass_interval": [50, 100]},
        }
    )
    assert line == (
        "t=0.01 centre=[0.25, -0.5] bounds=[[0, 0.5], [-1, 0]] realizable=true "
        "verifiable=true mass=[50, 100]"
    )
    assert "centre=null" in format_estimate({"t": 1, "centre": None, "bounds": None})


def test_as_arrays() -> None:
    np = pytest.importorskip("numpy")
    est: list[dict[str, Any] | sved.Lagged] = [
        {
            "t": 0.01,
            "centre": [1.0, 2.0],
            "p": [[1, 0], [0, 1]],
            "rho": 0.5,
            "shape": [[1.5, 0], [0, 1.5]],
            "bounds": [[0, 2], [1, 3]],
            "semi_axes": [1.2, 1.2],
            "axes": [[1, 0], [0, 1]],
            "volume": 4.7,
            "realizable": True,
            "verifiable": True,
            "identification": {
                "probabilities": [0.5, 0.5],
                "mass_mean": 75,
                "mass_std": 2,
                "mass_interval": [70, 80],
                "alpha": 16,
                "beta": -0.0105,
                "k_alpha": 1,
                "k_beta": 0.0001,
                "mmae_centre": [1, 2],
                "mmae_p": [[1, 0], [0, 1]],
            },
        },
        sved.Lagged(3),
        {
            "t": 0.02,
            "centre": None,
            "p": None,
            "rho": None,
            "shape": None,
            "bounds": None,
            "semi_axes": None,
            "axes": None,
            "volume": None,
            "realizable": False,
            "verifiable": False,
            "identification": None,
        },
    ]
    a = sved.as_arrays(est)
    assert a["t"].tolist() == [0.01, 0.02]
    assert a["centre"].shape == (2, 2) and a["centre"][0].tolist() == [1.0, 2.0]
    assert np.isnan(a["centre"][1]).all() and np.isnan(a["rho"][1])
    assert a["bounds"].shape == (2, 2, 2) and a["bounds"][0, 1].tolist() == [1.0, 3.0]
    assert a["p"].shape == (2, 2, 2) and a["verifiable"].tolist() == [True, False]
    assert a["probabilities"].shape == (2, 2) and a["mass_interval"][0].tolist() == [70, 80]
    assert np.isnan(a["mass_mean"][1])
    assert "truth" not in a
    assert sved.as_arrays([])["t"].shape == (0,)


def test_as_arrays_without_numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins

    real_import = builtins.__import__

    def fake_import(name: str, *args: object, **kwargs: object) -> object:
        if name == "numpy" or name.startswith("numpy."):
            raise ImportError("no numpy")
        return real_import(name, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(ImportError, match=r"sved-client\[numpy\]"):
        sved.as_arrays([])


def test_stream_arguments_are_checked() -> None:
    with sved.Client("http://127.0.0.1:1") as c:
        s = sved.Session(c, {"id": "x", "kind": "estimator"}, "s3cr3t")
        with pytest.raises(ValueError):
            s.stream([], batch=0)
        with pytest.raises(ValueError):
            s.stream([], max_in_flight=0)
        assert "s3cr3t" not in repr(s)


def test_resume_ledger_plan_and_recover() -> None:
    from sved._resume import Ledger

    led = Ledger(batch=2, max_in_flight=4, policy=sved.ResumePolicy())
    samples = [{"t": 0.01 * k} for k in range(1, 8)]
    led.retain(samples[:6])
    led.ack([{"t": 0.01}, {"t": 0.02}])
    assert (led.acked, led.last_acked_t, len(led.unacked)) == (2, 0.02, 4)

    plan = led.plan(0.04)  # samples 2 and 3 applied, answers lost
    assert (plan.recover, plan.last_t) == (2, 0.04)
    assert plan.since is not None and plan.since < 0.03 and math.nextafter(plan.since, 1) == 0.03
    with pytest.raises(sved.ConnectionLost, match="cannot be resumed"):
        led.recover(plan, [{"t": 0.04}])  # the history lost one of them
    got = led.recover(plan, [{"t": 0.03, "n": 1}, {"t": 0.04, "n": 2}, {"t": 0.05}])
    assert got == [{"t": 0.03, "n": 1}, {"t": 0.04, "n": 2}]
    assert (led.acked, led.unsent, led.last_acked_t) == (4, 2, 0.04)
    assert led.to_resend() == samples[4:6] and led.to_resend() == []

    pipe = led.pipeline(resuming=True)
    assert (pipe.sent, pipe.acked, pipe.probe) == (4, 4, True)
    pipe.frame(samples[4:6])
    assert not pipe.can_send()  # a resumed stream probes with one frame first
    assert pipe.answer('[{"t":0.05},{"t":0.06}]') == [{"t": 0.05}, {"t": 0.06}]
    assert pipe.can_send() and pipe.answered

    # The session went back before an acknowledged sample: not resumable.
    with pytest.raises(sved.ConnectionLost, match="before the last acknowledged"):
        led.plan(0.03)
    with pytest.raises(sved.ConnectionLost):
        led.plan(None)
    # Nothing applied: everything is re-sent, in order.
    led.retain(samples[6:])
    assert led.plan(0.04).recover == 0


def test_resume_ledger_stops_at_samples_the_server_would_refuse() -> None:
    from sved._resume import Ledger

    led = Ledger(batch=10, max_in_flight=1, policy=None)
    led.retain([{"t": 0.1}, {"t": 0.2}, {"t": 0.2}, {"t": 0.3}])
    assert led.plan(0.3).recover == 2  # the repeated t was refused, not applied
    led = Ledger(batch=10, max_in_flight=1, policy=None)
    led.retain([{"t": 0.1}, {"y": [1, 2]}, {"t": 0.3}])
    assert led.plan(0.3).recover == 1


def test_resume_pipeline_keeps_at_most_history_unanswered() -> None:
    from sved._resume import Ledger

    led = Ledger(batch=100, max_in_flight=8, policy=sved.ResumePolicy(history=256))
    pipe = led.pipeline(resuming=False)
    frames = 0
    while pipe.can_send():
        pipe.frame([{"t": 1.0 + i} for i in range(100)])
        frames += 1
    assert frames == 2  # 300 would not fit in a history of 256


def test_stream_machine_resumes_and_resyncs_after_a_stale_probe() -> None:
    """The sans-I/O stream, driven by hand: a lost connection, estimates
    recovered from the history, a resumed first frame refused as stale (the
    session moved on meanwhile), a second resumption, the end."""
    from websockets.exceptions import ConnectionClosedError

    from sved import _stream as st
    from sved._resume import Ledger

    events: list[sved.Resumed] = []
    policy = sved.ResumePolicy(initial_delay=0.01, on_resume=events.append)
    machine = st.produce(Ledger(2, 2, policy), "sid", 5.0)
    s = [{"t": k / 100} for k in range(1, 7)]
    e = [{"t": k / 100, "n": k} for k in range(1, 7)]
    emitted: list[Any] = []
    stale = '{"error":{"code":"stale_sample","message":"sample 0: t not after last_t"}}'
    script: list[tuple[type, Any]] = [
        (st.Connect, None),
        (st.Pull, s[0:2]),
        (st.Send, None),
        (st.Pull, s[2:4]),
        (st.Send, None),
        (st.Recv, ConnectionClosedError(None, None)),  # both frames' answers lost
        (st.Sleep, None),
        (st.GetInfo, {"last_t": 0.02}),  # the first frame was applied
        (st.GetHistory, e[0:2]),
        (st.Connect, None),
        (st.Send, None),  # s[2:4] again, alone
        (st.Recv, stale),  # applied meanwhile by the old connection
        (st.Sleep, None),
        (st.GetInfo, {"last_t": 0.04}),
        (st.GetHistory, e[2:4]),
        (st.Connect, None),
        (st.Pull, s[4:6]),
        (st.Send, None),
        (st.Recv, json.dumps(e[4:6])),
        (st.Pull, []),
    ]
    reply: Any = None
    for kind, result in script:
        op = machine.send(reply) if not isinstance(reply, BaseException) else machine.throw(reply)
        while isinstance(op, st.Emit):
            emitted.extend(op.estimates)
            op = machine.send(None)
        assert isinstance(op, kind), (op, kind)
        if isinstance(op, st.GetHistory):
            assert op.limit == 2 and op.since is not None
        reply = result
    with pytest.raises(StopIteration):
        op = machine.send(reply)
        while isinstance(op, st.Emit):
            emitted.extend(op.estimates)
            op = machine.send(None)
    assert emitted == e
    assert [(v.recovered, v.resent, v.index) for v in events] == [(2, 2, 2), (2, 0, 4)]


def test_hts_and_linear_models_take_forgetting() -> None:
    assert sved.hts_model(forgetting=0.05)["forgetting"] == 0.05
    assert "forgetting" not in sved.hts_model()
    m = sved.linear_model(
        [[0, 1], [-1, 0]], [[0], [1]], [[1, 0]], q=[[1]], r=[[2]], p0=[[1, 0], [0, 1]]
    )
    assert m == {
        "kind": "linear",
        "a": [[0.0, 1.0], [-1.0, 0.0]],
        "b1": [[0.0], [1.0]],
        "c": [[1.0, 0.0]],
        "q": [[1.0]],
        "r": [[2.0]],
        "p0": [[1.0, 0.0], [0.0, 1.0]],
        "x0": [0.0, 0.0],  # zeros by default
    }
    m = sved.linear_model(
        [[0]], [[1]], [[1]], q=[[1]], r=[[1]], p0_inv=[[1]], b2=[[1]], forgetting=0, d=2
    )
    assert m["forgetting"] == 0.0 and m["b2"] == [[1.0]] and m["d"] == 2.0
    with pytest.raises(ValueError, match="p0 or p0_inv"):
        sved.linear_model([[0]], [[1]], [[1]], q=[[1]], r=[[1]], p0=[[1]], p0_inv=[[1]])
    assert sved.Client.linear_model is sved.linear_model
    assert sved.AsyncClient.parametric_model is sved.parametric_model


def test_parametric_model_terms() -> None:
    grid = [1.0, 2.0, 4.0]
    m = sved.parametric_model(
        grid,
        [[0, 1], [0, 0]],
        [[0], [1]],
        [[1, 0]],
        q=[[1]],
        r=[[1]],
        p0=[[1, 0], [0, 1]],
        name="m",
        a_terms=[([[0, 0], [1, 0]], lambda m: -2 / m), ([[0, 0], [0, 1]], [3, 2, 1])],
        b2_terms=[{"matrix": [[0], [1]], "values": lambda m: 1 / m}],
        forgetting=0.25,
        identification={"process_noise": [[1e-4]], "measurement_noise": [[1e-3]], "confidence": 2},
    )
    assert m["kind"] == "parametric" and m["parameter"] == {"name": "m", "grid": grid}
    assert m["a_terms"] == [
        {"matrix": [[0.0, 0.0], [1.0, 0.0]], "values": [-2.0, -1.0, -0.5]},
        {"matrix": [[0.0, 0.0], [0.0, 1.0]], "values": [3.0, 2.0, 1.0]},
    ]
    assert m["b2_terms"] == [{"matrix": [[0.0], [1.0]], "values": [1.0, 0.5, 0.25]}]
    assert "b2" not in m and m["x0"] == [0.0, 0.0] and m["forgetting"] == 0.25
    assert m["identification"] == {
        "process_noise": [[1e-4]],
        "measurement_noise": [[1e-3]],
        "confidence": 2,
    }
    assert list(m)[:4] == ["kind", "parameter", "a", "a_terms"]  # as the example files
    plain = sved.parametric_model(
        [0, 1], [[0]], [[1]], [[1]], q=[[1]], r=[[1]], p0=[[1]], b2_terms=[([[1]], [1, 2])]
    )
    assert plain["parameter"] == {"grid": [0.0, 1.0]}
    assert "identification" not in plain and "forgetting" not in plain and "a_terms" not in plain


def test_parametric_model_client_side_errors() -> None:
    base: dict[str, Any] = {"q": [[1]], "r": [[1]], "p0": [[1]]}
    with pytest.raises(ValueError, match=r"a_terms\[0\]\.values: .* at theta = 0"):
        sved.parametric_model(
            [0, 1],
            [[0]],
            [[1]],
            [[1]],
            a_terms=[([[1]], lambda m: 1 / m if m else math.inf)],
            **base,
        )
    with pytest.raises(TypeError, match=r"b2_terms\[0\]"):
        sved.parametric_model([0, 1], [[0]], [[1]], [[1]], b2_terms=[[[1]]], **base)  # type: ignore[list-item]
    with pytest.raises(ValueError, match=r"a_terms\[0\]: a term needs"):
        sved.parametric_model([0, 1], [[0]], [[1]], [[1]], a_terms=[{"matrix": [[1]]}], **base)
    with pytest.raises(TypeError, match=r"^a: must be a matrix"):
        sved.parametric_model([0, 1], [0], [[1]], [[1]], a_terms=[([[1]], [1, 2])], **base)  # type: ignore[list-item]
    with pytest.raises(TypeError, match="identification"):
        sved.parametric_model([0, 1], [[0]], [[1]], [[1]], identification=True, **base)  # type: ignore[arg-type]


def test_parametric_model_of_numpy_arrays() -> None:
    np = pytest.importorskip("numpy")
    grid = np.linspace(1.0, 2.0, 3)
    m = sved.parametric_model(
        grid,
        np.zeros((2, 2)),
        np.array([[0.0], [1.0]]),
        np.eye(1, 2),
        q=np.eye(1),
        r=np.eye(1),
        p0=np.eye(2),
        x0=np.array([0.5, 0.0]),
        a_terms=[(np.array([[0, 0], [1, 0]]), lambda m: -np.float64(1) / m)],
        b2_terms=[(np.array([[0], [1]]), 1 / grid)],
        identification={"process_noise": np.eye(1), "measurement_noise": np.eye(1)},
    )
    text = sved._wire.dumps(m)
    assert json.loads(text) == m  # plain floats throughout
    assert all(type(v) is float for v in m["parameter"]["grid"] + m["a_terms"][0]["values"])
    assert m["a_terms"][0]["values"] == [-1.0, -1 / 1.5, -0.5] and m["x0"] == [0.5, 0.0]
    assert m["identification"]["process_noise"] == [[1.0]]


def test_simulation_bodies() -> None:
    from sved._wire import SimulationSpec

    assert SimulationSpec(75).body() == {"mass": 75}
    hts = SimulationSpec(65, 1, 0, 9, False, (0.01, 1.0), (0.001, 0.005), None, (0.05, 0), "x")
    assert hts.body() == {
        "mass": 65,
        "duration": 1,
        "speed": 0,
        "seed": 9,
        "identification": False,
        "disturbance": {"amplitude": 0.01, "frequency": 1.0},
        "noise": [0.001, 0.005],
        "initial_state": [0.05, 0],
        "label": "x",
    }
    model = {"kind": "parametric"}
    body = SimulationSpec(
        model=model,
        theta=1.2,
        noise=[0.01],
        process_noise=(0.1,),
        input="multisine",
        period=0.02,
        initial_state=[0, 0, 0],
    ).body()
    assert body == {
        "theta": 1.2,
        "period": 0.02,
        "noise": [0.01],
        "process_noise": [0.1],
        "initial_state": [0, 0, 0],
        "input": {"kind": "multisine"},
        "model": model,
    }
    sine = {"kind": "sine", "amplitude": 1, "frequency": 0.5}
    assert SimulationSpec(model=model, theta=1, input=sine).body()["input"] == sine


PARAMETRIC_IDENT: dict[str, Any] = {
    "probabilities": [0.25, 0.75, 0.0],
    "parameter_mean": 1.7,
    "parameter_std": 0.1,
    "parameter_interval": [1.5, 1.9],
    "coefficients": [-1.2, 0.6],
    "half_widths": [0.1, 0.05],
    "mmae_centre": [0.1, 0.2, 0.3],
    "mmae_p": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
}


def test_identification_shapes() -> None:
    hts = {
        "probabilities": [1.0],
        "mass_mean": 75,
        "mass_std": 1,
        "mass_interval": [70, 80],
        "alpha": 16,
        "beta": -0.01,
        "k_alpha": 1,
        "k_beta": 0.001,
        "mmae_centre": [0, 0],
        "mmae_p": [[1, 0], [0, 1]],
    }
    assert sved.identification_of({"t": 1, "identification": hts}) == hts
    ident = sved.identification_of({"t": 1, "identification": PARAMETRIC_IDENT})
    assert ident is not None and "parameter_interval" in ident
    assert ident["parameter_interval"] == [1.5, 1.9]
    assert sved.identification_of({"t": 1}) is None
    assert sved.identification_of({"t": 1, "identification": None}) is None
    with pytest.raises(sved.ProtocolError, match="neither"):
        sved.identification_of({"t": 1, "identification": {"probabilities": []}})
    line = format_estimate({"t": 1, "centre": None, "bounds": None, "identification": ident})
    assert line.endswith(" theta=[1.5, 1.9]")


def test_as_arrays_of_parametric_estimates() -> None:
    np = pytest.importorskip("numpy")
    est: list[dict[str, Any]] = [
        {
            "t": 0.01,
            "centre": [1.0, 2.0, 3.0],
            "bounds": [[0, 2], [1, 3], [2, 4]],
            "realizable": True,
            "verifiable": True,
            "identification": PARAMETRIC_IDENT,
            "truth": [1.1, 2.1, 2.9],
        },
        {
            "t": 0.02,
            "centre": None,
            "bounds": None,
            "realizable": False,
            "verifiable": False,
            "truth": [1.0, 2.0, 3.0],
        },
    ]
    a = sved.as_arrays(est)
    assert a["truth"].shape == (2, 3) and a["truth"][1].tolist() == [1.0, 2.0, 3.0]
    assert a["parameter_interval"].shape == (2, 2) and a["parameter_interval"][0].tolist() == [
        1.5,
        1.9,
    ]
    assert a["coefficients"].shape == (2, 2) and a["half_widths"][0].tolist() == [0.1, 0.05]
    assert a["parameter_mean"][0] == 1.7 and np.isnan(a["parameter_std"][1])
    assert a["probabilities"].shape == (2, 3) and a["mmae_p"].shape == (2, 3, 3)
    assert "mass_mean" not in a and "mass_interval" not in a


# -- streams for the real world: seqs, gaps, revisions, fields, CBOR --------------


def test_estimate_objects() -> None:
    e = sved.Estimate({"seq": 3, "t": 0.5, "centre": [1.0, 2.0], "realizable": True})
    assert (e.seq, e.revises, e.t, e.centre, e.realizable) == (3, None, 0.5, [1.0, 2.0], True)
    for name in sved.FIELDS:
        assert getattr(e, name) == e.get(name)  # every field an attribute, None when absent
    assert e.rho is None and e.identification is None and e.truth is None
    assert e == {"seq": 3, "t": 0.5, "centre": [1.0, 2.0], "realizable": True}
    assert json.loads(json.dumps(e)) == e
    assert e.without("seq") == {"t": 0.5, "centre": [1.0, 2.0], "realizable": True}
    assert sved.Estimate({"seq": 9, "revises": 4}).revises == 4
    assert sved.FIELDS[:3] == ("seq", "revises", "t") and len(sved.FIELDS) == 17


def test_gap_and_cbor_frames() -> None:
    import cbor2

    gap = subscription_item('{"gap":{"after":5,"next":81,"missed":75,"epoch":"e1"}}')
    assert gap == sved.Gap(missed=75, after=5, next=81, epoch="e1")
    assert isinstance(gap, sved.Lagged) and gap != sved.Lagged(75)
    est = subscription_item('{"seq":1,"t":0.01}')
    assert isinstance(est, sved.Estimate) and est.seq == 1
    with pytest.raises(sved.ProtocolError):
        subscription_item('{"gap":{"after":"x"}}')
    # CBOR: binary frames of a socket opened with encoding=cbor.
    item = {"seq": 2, "t": 0.02, "centre": [0.5, -1.0], "bounds": [[0.0, 1.0]], "ok": None}
    got = subscription_item(cbor2.dumps(item), cbor=True)
    assert got == item and isinstance(got, sved.Estimate) and type(got["seq"]) is int
    assert subscription_item(cbor2.dumps({"lagged": 4}), cbor=True) == sved.Lagged(4)
    g = subscription_item(cbor2.dumps({"gap": {"after": 0, "next": 3, "missed": 2}}), cbor=True)
    assert g == sved.Gap(missed=2, after=0, next=3, epoch=None)
    with pytest.raises(sved.ServerError) as ei:
        err = {"error": {"code": "unsupported_frame", "message": "binary"}}
        subscription_item(cbor2.dumps(err), cbor=True)
    assert ei.value.code == "unsupported_frame"
    with pytest.raises(sved.ProtocolError, match="not CBOR"):
        subscription_item(b"\xff\xff", cbor=True)
    # A text frame on a CBOR socket is still JSON.
    assert subscription_item('{"lagged":1}', cbor=True) == sved.Lagged(1)


def test_cbor_producer_frames() -> None:
    import cbor2

    np = pytest.importorskip("numpy")
    p = Pipeline(batch=3, max_in_flight=2, cbor=True)
    frame = p.frame([{"t": np.float64(0.01), "y": np.array([1.0, 2.0]), "u": [1]}, {"t": 0.02}])
    assert isinstance(frame, bytes)
    assert frame[:1] == b"\x82" and b"\xfb" in frame  # an array of 2; float64 numbers
    assert cbor2.loads(frame) == [{"t": 0.01, "y": [1.0, 2.0], "u": [1]}, {"t": 0.02}]
    assert p.answer(cbor2.dumps([{"seq": 1, "t": 0.01}, {"seq": 2, "t": 0.02}])) == [
        {"seq": 1, "t": 0.01},
        {"seq": 2, "t": 0.02},
    ]
    with pytest.raises(ValueError, match="sample 2"):
        p.frame([{"t": math.inf}])
    with pytest.raises(TypeError, match="sample 2"):
        p.frame([{"t": object()}])


def test_fields_and_encoding_arguments() -> None:
    from sved._api import recovery_fields, stream_query, without_t
    from sved._wire import fields_param

    assert fields_param(None) is None
    assert fields_param("t, centre") == "t,centre"
    assert fields_param(["t", "centre", "t"]) == "t,centre"
    assert fields_param(("centre",), need=("seq",)) == "centre,seq"
    assert fields_param(None, need=("seq",)) is None  # every field: seq with them
    with pytest.raises(ValueError):
        fields_param([])
    with pytest.raises(TypeError):
        fields_param([1])  # type: ignore[list-item]
    assert stream_query(["t"], "cbor") == {"fields": "t", "encoding": "cbor"}
    assert stream_query(None, "json") == {}
    with pytest.raises(ValueError, match="encoding"):
        stream_query(None, "msgpack")
    assert recovery_fields(None) == (None, False)
    assert recovery_fields("centre") == ("centre,t", True)
    assert recovery_fields(["t", "rho"]) == ("t,rho", False)
    assert without_t(sved.Estimate({"seq": 1, "t": 2.0, "rho": 0.5})) == {"seq": 1, "rho": 0.5}
    assert ws_url("http://h:1", "/v1/s", {"fields": "t,seq", "since_seq": "4"}) == (
        "ws://h:1/v1/s?fields=t,seq&since_seq=4"
    )


def test_history_gap_error_body() -> None:
    body = (
        b'{"error":{"code":"history_gap","message":"since_seq=2: the estimates after it are '
        b"no longer held: the history of this session (epoch 2fdaac09) starts at seq 27; "
        b'ask for since_seq=26 to read on from there"}}'
    )
    e = sved.ServerError.from_body(410, body)
    assert isinstance(e, sved.HistoryGap) and isinstance(e, sved.ServerError)
    assert (e.status, e.code, e.first_held, e.epoch) == (410, "history_gap", 27, "2fdaac09")
    plain = sved.ServerError.from_body(410, b'{"error":{"code":"history_gap","message":"?"}}')
    assert isinstance(plain, sved.HistoryGap) and plain.first_held is None


def test_subscription_state_resumes_after_the_last_seq() -> None:
    from sved._api import SubscriptionState

    def frame(value: Any) -> str:
        return json.dumps(value)

    st = SubscriptionState("sid", None, fields=["t"], policy=sved.ResumePolicy())
    assert st.needs_info() and st.query() == {"fields": "t,seq,revises"}
    st.start({"epoch": "e1", "seq": 7})
    assert (st.last_seq, st.epoch) == (7, "e1")
    assert st.query() == {"since_seq": "7", "epoch": "e1", "fields": "t,seq,revises"}
    assert st.frame(frame({"seq": 8, "t": 0.08})) == (True, {"seq": 8, "t": 0.08})
    assert st.frame(frame({"seq": 8, "t": 0.08}))[0] is False  # delivered already
    assert st.duplicates == 1 and st.last_seq == 8 and st.received == 1
    event = {"event": "reset", "t": 0.08, "estimate": {"t": 0.08}}
    deliver, item = st.frame(frame(event))
    assert deliver and isinstance(item, sved.ControlEvent) and st.last_seq == 8
    deliver, item = st.frame(frame({"gap": {"after": 8, "next": 20, "missed": 11}}))
    assert deliver and item == sved.Gap(missed=11, after=8, next=20)
    assert (st.last_seq, st.missed, st.gaps) == (19, 11, 1)
    # The same epoch: on from the last seq; another: from what the history holds.
    st.reopen({"epoch": "e1"})
    assert st.query()["since_seq"] == "19"
    st.reopen({"epoch": "e2"})
    assert st.query() == {"since_seq": "0", "epoch": "e2", "fields": "t,seq,revises"}
    assert st.frame(frame({"seq": 1}))[0] is True

    # Callbacks: a gap goes to on_gap, else to on_lagged.
    gaps: list[sved.Gap] = []
    lagged: list[int] = []
    st = SubscriptionState("sid", lagged.append, on_gap=gaps.append, since_seq=3)
    assert not st.needs_info() and st.query() == {"since_seq": "3"}
    assert st.frame(frame({"gap": {"after": 3, "next": 6, "missed": 2, "epoch": "x"}}))[0] is False
    assert st.frame(frame({"lagged": 4}))[0] is False
    assert (gaps, lagged, st.epoch) == ([sved.Gap(2, 3, 6, "x")], [4], "x")
    st = SubscriptionState("sid", lagged.append, encoding="cbor")
    assert st.frame(frame({"gap": {"after": 0, "next": 2, "missed": 1}}))[0] is False
    assert lagged == [4, 1] and st.query() == {"since_seq": "1", "encoding": "cbor"}
    with pytest.raises(ValueError):
        SubscriptionState("sid", None, since_seq=-1)


def test_timeline_applies_revisions() -> None:
    def est(seq: int, t: float, v: float, revises: int | None = None) -> dict[str, Any]:
        e: dict[str, Any] = {"seq": seq, "t": t, "v": v}
        if revises is not None:
            e["revises"] = revises
        return e

    # Samples at 1, 2, 3 came in time; 1.5 late (its own estimate, seq 4),
    # then 2 and 3 revised (5, 6); then 2.5 late (7): 3 revised again (8).
    items: list[Any] = [est(1, 1, 10), est(2, 2, 20), sved.Lagged(0), est(3, 3, 30)]
    items += [est(4, 1.5, 15), est(5, 2, 21, revises=2), est(6, 3, 31, revises=3)]
    items += [sved.ControlEvent("model", 3, sved.Estimate({"t": 3}), False)]
    items += [est(7, 2.5, 25), est(8, 3, 32, revises=6)]
    tl = sved.Timeline(items)
    assert [(e.t, e["v"]) for e in tl] == [(1, 10), (1.5, 15), (2, 21), (2.5, 25), (3, 32)]
    assert (len(tl), tl.revised, tl.unmatched) == (5, 3, 0)
    assert tl.get(6) is None and tl.get(8) == est(8, 3, 32, revises=6) and 8 in tl and 3 not in tl
    assert tl.latest == tl[-1] and tl[1:3] == [est(4, 1.5, 15), est(5, 2, 21, revises=2)]
    # A revision of an estimate it never held is a sample's estimate.
    assert tl.add(est(9, 4, 40, revises=99)) is None and tl.unmatched == 1 and len(tl) == 6
    assert tl.add(est(10, 4, 41, revises=9)) == est(9, 4, 40, revises=99)
    # Without t (fields=), in arrival order.
    bare = sved.Timeline([{"seq": 1}, {"seq": 2}, {"seq": 3, "revises": 1}])
    assert bare.estimates() == [{"seq": 3, "revises": 1}, {"seq": 2}]


def test_as_arrays_of_chosen_fields() -> None:
    pytest.importorskip("numpy")
    est = [
        {"seq": 1, "t": 0.1, "centre": [1.0, 2.0]},
        {"seq": 2, "revises": 1, "t": 0.1, "centre": [1.5, 2.5]},
    ]
    a = sved.as_arrays(est)
    assert set(a) == {"seq", "revises", "t", "centre"}
    assert a["seq"].tolist() == [1, 2] and a["revises"].tolist() == [0, 1]
    assert a["centre"].shape == (2, 2)
    b = sved.as_arrays([{"bounds": [[0.0, 1.0]]}])
    assert set(b) == {"bounds"} and b["bounds"].shape == (1, 1, 2)
