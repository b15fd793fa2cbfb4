"""Parametric models, forgetting, simulations of any model and the server's
ready models, against the real server."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from conftest import example_file, msd_samples, replay, wait_until

import sved

#: The grid of examples/mass_spring_damper.json (the unknown mass, kg).
GRID = [0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5]
SPRING, DAMPER = 2.0, 0.4
EXAMPLES = {"hts_paper", "hts_forgetting", "mass_spring_damper", "dc_motor", "linear_oscillator"}
PARAMETRIC_FIELDS = set(sved.ParametricIdentification.__required_keys__)


def msd_model(**changes: Any) -> dict[str, Any]:
    """examples/mass_spring_damper.json built by :func:`sved.parametric_model`:
    m x'' = u - k x - c x' with m unknown. The system is written out here
    (the example's values have 6 decimals, hence the rounding; each form of
    term is used once: a function, a list, a mapping with a function); the
    tuning (q, r, p0, d, forgetting, identification) is the file's."""
    tuning = example_file("mass_spring_damper")
    args: dict[str, Any] = {
        "name": "mass",
        "a_terms": [
            ([[0, 0], [1, 0]], lambda m: round(-SPRING / m, 6)),
            ([[0, 0], [0, 1]], [round(-DAMPER / m, 6) for m in GRID]),
        ],
        "b2": [[0], [0]],
        "b2_terms": [{"matrix": [[0], [1]], "values": lambda m: round(1 / m, 6)}],
        **{k: tuning[k] for k in ("q", "r", "p0", "d", "forgetting", "identification")},
    }
    args.update(changes)
    return sved.parametric_model(GRID, [[0, 1], [0, 0]], [[0], [1]], [[1, 0]], **args)


def test_parametric_model_equals_the_example_file(client: sved.Client, tmp_path: Path) -> None:
    """A session of ``parametric_model(...)`` gives exactly the estimates of
    one created from the raw JSON of examples/mass_spring_damper.json (and
    of ``sved replay``), over HTTP and the WebSocket."""
    raw = example_file("mass_spring_damper")
    built = msd_model()
    assert built == raw
    assert json.loads(sved._wire.dumps(built)) == raw

    samples = msd_samples(500)
    samples_file = tmp_path / "samples.jsonl"
    samples_file.write_text("".join(json.dumps(s) + "\n" for s in samples))
    expected = replay(raw, samples_file, tmp_path)
    assert len(expected) == 500

    from_raw = client.create_session(raw)
    from_helper = client.create_session(built, label="parametric")
    assert from_helper.data["model"] == from_raw.data["model"] == raw
    got_raw = from_raw.post_samples(samples)
    got_helper = list(from_helper.stream(samples, batch=64))
    assert got_helper == got_raw == expected

    last = sved.identification_of(got_helper[-1])
    assert last is not None and set(last) == PARAMETRIC_FIELDS
    assert "parameter_interval" in last
    lo, hi = last["parameter_interval"]
    assert lo <= 1.2 <= hi and hi - lo < 0.5  # the true mass, identified
    assert len(last["probabilities"]) == len(GRID)
    assert len(last["coefficients"]) == len(last["half_widths"]) == 3
    assert all(e["realizable"] and e["verifiable"] for e in got_helper)
    from_raw.delete()
    from_helper.delete()


def test_parametric_simulation_runs_to_the_end(client: sved.Client) -> None:
    model = client.example("mass_spring_damper")
    s = client.start_simulation(
        model=model,
        theta=1.2,
        duration=2,
        speed=0,
        seed=4,
        noise=[0.01],
        process_noise=[0.05],
        input={"kind": "sine", "amplitude": 1, "frequency": 0.5},
        period=0.02,
        initial_state=[0.1, 0],
        label="msd",
    )
    assert s.kind == "simulation" and s.label == "msd" and s.token
    sim = s.data["simulation"]
    assert sim["samples"] == 100 and sim["period"] == 0.02 and sim["seed"] == 4
    assert sim["noise"] == [0.01] and sim["process_noise"] == [0.05]
    assert sim["initial_state"] == [0.1, 0]
    assert s.data["model"]["forgetting"] == 0.2  # the model's own
    wait_until(lambda: s.info()["status"] != "running", "the simulation to finish")
    assert s.data["status"] == "finished" and s.data["samples"] == 100

    history = s.history(limit=1000)
    assert len(history) == 100 and history[-1]["t"] == 2.0
    for e in history:
        assert len(e["truth"]) == 2 and len(e["centre"]) == 2
        ident = sved.identification_of(e)
        assert ident is not None and "coefficients" in ident
        assert set(ident) == PARAMETRIC_FIELDS
        assert len(ident["probabilities"]) == len(GRID) and len(ident["coefficients"]) == 3
        for (lo, hi), x in zip(e["bounds"], e["truth"], strict=True):
            assert lo <= x <= hi  # the set holds the true state
    last = sved.identification_of(history[-1])
    assert last is not None and "parameter_interval" in last
    assert last["parameter_interval"][0] <= 1.2 <= last["parameter_interval"][1]

    np = pytest.importorskip("numpy")
    a = sved.as_arrays(history)
    assert a["truth"].shape == (100, 2) and a["parameter_interval"].shape == (100, 2)
    assert a["coefficients"].shape == (100, 3) and a["half_widths"].shape == (100, 3)
    assert a["probabilities"].shape == (100, 11) and "mass_mean" not in a
    assert np.array_equal(a["truth"][-1], np.array(history[-1]["truth"]))
    s.delete()


def test_simulations_of_linear_models_and_their_default_forgetting(client: sved.Client) -> None:
    # A model that sets no forgetting gets 0.1; one that sets 0 keeps it.
    s = client.start_simulation(
        model=msd_model(forgetting=None), theta=0.7, duration=0.5, speed=0, input="multisine"
    )
    assert s.data["model"]["forgetting"] == 0.1
    s.delete()
    s = client.start_simulation(model=msd_model(forgetting=0), theta=0.7, duration=0.5, speed=0)
    assert s.data["model"]["forgetting"] == 0
    s.delete()

    linear = client.example("linear_oscillator")
    s = client.start_simulation(
        model=linear, duration=1, speed=0, input={"kind": "step", "amplitude": 0.5}, period=0.05
    )
    assert s.data["simulation"]["samples"] == 20
    wait_until(lambda: s.info()["status"] != "running", "the simulation to finish")
    history = s.history()
    assert len(history) == 20 and all(len(e["truth"]) == 2 for e in history)
    assert all("identification" not in e for e in history)
    s.delete()


def test_forgetting_is_passed_through(
    client: sved.Client, samples: list[dict[str, Any]], sim_dir: Path, tmp_path: Path
) -> None:
    # hts_model and linear_model rebuild the server's ready models with forgetting.
    ex = client.example("hts_forgetting")
    assert ex["forgetting"] > 0
    hts = sved.hts_model(
        ex["mass_range"],
        plant=ex["plant"],
        p0_inv=ex["p0_inv"],
        x0=ex["x0"],
        d=ex["d"],
        q=ex["q"],
        r=ex["r"],
        identification=ex["identification"],
        forgetting=ex["forgetting"],
    )
    assert hts == ex and "forgetting" not in sved.hts_model()
    s = client.create_session(sved.hts_model(forgetting=0.05))
    assert s.data["model"]["forgetting"] == 0.05
    got = s.post_samples(samples)
    assert got == replay(sved.hts_model(forgetting=0.05), sim_dir / "samples.jsonl", tmp_path)
    without = client.create_session(sved.hts_model())
    assert "forgetting" not in without.data["model"]
    plain = without.post_samples(samples)
    assert got[0]["rho"] != plain[0]["rho"]  # the discount acts from the first sample
    assert got[-1]["rho"] > plain[-1]["rho"]  # and keeps the budget from running out
    s.delete()
    without.delete()

    ex = client.example("linear_oscillator")
    linear = sved.linear_model(
        ex["a"],
        ex["b1"],
        ex["c"],
        b2=ex["b2"],
        k=ex["k"],
        g=ex["g"],
        q=ex["q"],
        r=ex["r"],
        p0=ex["p0"],
        x0=ex["x0"],
        d=ex["d"],
        forgetting=0.3,
    )
    assert linear == dict(ex, forgetting=0.3)
    s = client.create_session(linear)
    assert s.data["model"]["forgetting"] == 0.3
    s.delete()

    s = client.create_session(msd_model(forgetting=0.5))
    assert s.data["model"]["forgetting"] == 0.5
    s.delete()


def test_examples_are_listed_and_fetched(client: sved.Client) -> None:
    listed = client.examples()
    by_name = {e["name"]: e for e in listed}
    assert EXAMPLES <= set(by_name)
    assert by_name["mass_spring_damper"]["kind"] == "parametric"
    assert by_name["linear_oscillator"]["kind"] == "linear"
    for name, entry in by_name.items():
        assert entry["description"] and entry["links"]["model"] == f"/v1/examples/{name}"
        model = client.example(name)
        assert model["kind"] == entry["kind"]
        s = client.create_session(model)  # every ready model is accepted as it is
        assert s.data["model"] == model
        s.delete()
    with pytest.raises(sved.ServerError) as ei:
        client.example("no_such_model")
    assert (ei.value.status, ei.value.code) == (404, "not_found")
    assert "no_such_model" in ei.value.message


async def test_examples_and_parametric_simulation_async(aclient: sved.AsyncClient) -> None:
    listed = await aclient.examples()
    assert EXAMPLES <= {e["name"] for e in listed}
    model = await aclient.example("dc_motor")
    assert model["kind"] == "parametric" and model["parameter"]["name"] == "inertia"
    with pytest.raises(sved.ServerError) as ei:
        await aclient.example("nope")
    assert ei.value.code == "not_found"

    s = await aclient.start_simulation(model=model, theta=0.01, duration=0.5, speed=0, seed=2)
    assert s.kind == "simulation" and s.data["simulation"]["samples"] == 50
    for _ in range(1500):
        if (await s.info())["status"] != "running":
            break
        await asyncio.sleep(0.02)
    assert s.data["status"] == "finished"
    history = await s.history()
    assert len(history) == 50 and all(len(e["truth"]) == 3 for e in history)
    ident = sved.identification_of(history[-1])
    assert ident is not None and set(ident) == PARAMETRIC_FIELDS
    await s.delete()

    with pytest.raises(sved.ServerError) as ei:
        await aclient.create_session(_bad_grid())
    assert ei.value.code == "invalid_model" and ei.value.message.startswith("model.parameter.grid:")


def _bad_grid() -> dict[str, Any]:
    model = msd_model()
    model["parameter"]["grid"] = list(reversed(GRID))
    return model


def _wrong_term_shape() -> dict[str, Any]:
    terms = [([[0, 0], [1, 0]], lambda m: -SPRING / m), ([[0, 1]], [0.0] * len(GRID))]
    return msd_model(a_terms=terms)


BAD_MODELS: dict[str, tuple[Any, str]] = {
    "grid not increasing": (_bad_grid, "model.parameter.grid"),
    "term matrix of the wrong shape": (_wrong_term_shape, "model.a_terms[1].matrix"),
    "values not one per grid point": (
        lambda: msd_model(b2_terms=[([[0], [1]], [1.0, 2.0])]),
        "model.b2_terms[0].values",
    ),
    "negative forgetting": (lambda: msd_model(forgetting=-1), "model.forgetting"),
    "identification without W": (
        lambda: msd_model(identification={"measurement_noise": [[1e-4]]}),
        "model.identification.process_noise",
    ),
    "V of the wrong size": (
        lambda: msd_model(identification={"process_noise": [[1]], "measurement_noise": [[1, 0]]}),
        "model.identification.measurement_noise",
    ),
    "no term": (lambda: msd_model(a_terms=(), b2_terms=()), "model.a_terms"),
}


@pytest.mark.parametrize("case", sorted(BAD_MODELS))
def test_bad_parametric_model_names_the_field(client: sved.Client, case: str) -> None:
    build, field = BAD_MODELS[case]
    with pytest.raises(sved.ServerError) as ei:
        client.create_session(build())
    e = ei.value
    assert (e.status, e.code) == (422, "invalid_model")
    assert e.message.startswith(f"{field}:"), e.message


def test_bad_simulation_names_the_field(client: sved.Client) -> None:
    model = msd_model()
    cases: list[tuple[dict[str, Any], str]] = [
        ({"model": model}, "theta:"),  # required for a parametric model
        ({"model": model, "theta": 3.0}, "theta:"),  # outside the grid
        ({"model": model, "theta": 1.0, "noise": [0.1, 0.1]}, "noise:"),  # one per output
        ({"model": model, "theta": 1.0, "mass": 75}, "mass:"),  # the HTS's
        ({"mass": 75, "theta": 1.0}, "theta:"),
    ]
    for kwargs, prefix in cases:
        with pytest.raises(sved.ServerError) as ei:
            client.start_simulation(**kwargs)
        assert (ei.value.status, ei.value.code) == (400, "invalid_request")
        assert ei.value.message.startswith(prefix), ei.value.message
    bad = dict(model, forgetting=-1)
    with pytest.raises(sved.ServerError) as ei:
        client.start_simulation(model=bad, theta=1.0)
    assert "forgetting" in ei.value.message


def test_readme_parametric_snippet_runs(url: str) -> None:
    """The README's snippet of section "Parametric models and forgetting" runs
    as it is written (against the test server)."""
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme.split("## Parametric models and forgetting", 1)[1]
    snippet = section.split("```python\n", 1)[1].split("```", 1)[0]
    assert "sved.parametric_model(" in snippet and "forgetting=" in snippet
    result = subprocess.run(
        [sys.executable, "-c", snippet.replace("http://127.0.0.1:8080", url)],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("mass in [1.1")
