"""Resumption: a stream with ``resume=`` survives the server being killed
(``kill -9``) and restarted on the same port and data directory several
times, and still yields exactly the estimates of an uninterrupted
``sved replay``, each once, in order."""

from __future__ import annotations

import asyncio
import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from conftest import _free_port, _require_bin, replay, wait_until
from websockets.exceptions import ConnectionClosedError

import sved

SEED = 20261212
KILLS = 4
DURATION = 30  # s of simulated samples at 10 ms: 3000 samples


class RestartableServer:
    """``sved serve --data-dir`` on a fixed port, killed and restarted at will."""

    def __init__(self, data_dir: Path, log_dir: Path) -> None:
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.data_dir = data_dir
        self.log_dir = log_dir
        self.proc: subprocess.Popen[bytes] | None = None
        self.starts = 0

    def start(self) -> None:
        self.starts += 1
        log = self.log_dir / f"sved-{self.starts}.log"
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            with open(log, "ab") as out:
                self.proc = subprocess.Popen(
                    [
                        str(_require_bin()),
                        "serve",
                        "--listen",
                        f"127.0.0.1:{self.port}",
                        "--data-dir",
                        str(self.data_dir),
                        "--no-demo",
                        "--idle-timeout",
                        "0",
                    ],
                    stdout=out,
                    stderr=subprocess.STDOUT,
                    stdin=subprocess.DEVNULL,
                )
            while time.monotonic() < deadline and self.proc.poll() is None:
                try:
                    if httpx.get(self.url + "/healthz", timeout=2).status_code == 200:
                        return
                except httpx.HTTPError:
                    pass
                time.sleep(0.02)
            time.sleep(0.1)  # exited (the port not free yet?): try again
        raise AssertionError(f"sved serve did not start again:\n{log.read_text()[-2000:]}")

    def kill(self) -> None:
        assert self.proc is not None
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)


class Killer(threading.Thread):
    """Kills the server when the stream has taken given numbers of samples
    from its input, and restarts it after a short random delay."""

    def __init__(
        self,
        server: RestartableServer,
        rng: random.Random,
        total: int,
        events: list[sved.Resumed],
    ) -> None:
        super().__init__(daemon=True)
        self.server = server
        self.events = events
        self.points = sorted(rng.sample(range(total // 10, total * 8 // 10), KILLS))
        self.delays = [rng.uniform(0.05, 0.4) for _ in range(KILLS)]
        self.taken = 0  # updated by the input generator
        self.kills = 0
        self.error: BaseException | None = None
        self.finished = threading.Event()

    def run(self) -> None:
        try:
            for point, delay in zip(self.points, self.delays, strict=True):
                while self.taken < point:
                    time.sleep(0.001)
                self.server.kill()
                self.kills += 1
                time.sleep(delay)
                self.server.start()
                # The next kill is in the next outage: after the stream resumed.
                deadline = time.monotonic() + 20
                while len(self.events) < self.kills and time.monotonic() < deadline:
                    time.sleep(0.001)
        except BaseException as e:  # reported by the test
            self.error = e
        finally:
            self.finished.set()

    def paced(self, samples: list[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        """The samples, slowly enough (about 1 ms each) that the kills land
        in the middle of the stream."""
        for s in samples:
            self.taken += 1
            time.sleep(0.0005)
            yield s


def policy(events: list[sved.Resumed]) -> sved.ResumePolicy:
    return sved.ResumePolicy(
        max_attempts=100,
        deadline=20.0,
        initial_delay=0.02,
        max_delay=0.2,
        on_resume=events.append,
    )


@pytest.fixture(scope="module")
def sim30(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim30")
    subprocess.run(
        [
            str(_require_bin()),
            "simulate",
            "--mass",
            "75",
            "--duration",
            str(DURATION),
            "--out",
            str(out),
            "--no-figures",
        ],
        check=True,
        stdin=subprocess.DEVNULL,
    )
    return out / "samples.jsonl"


@pytest.fixture
def restartable(tmp_path: Path) -> Iterator[RestartableServer]:
    server = RestartableServer(tmp_path / "data", tmp_path)
    server.start()
    yield server
    server.stop()


def _check(
    got: list[sved.Estimate],
    expected: list[dict[str, Any]],
    killer: Killer,
    events: list[sved.Resumed],
    info: dict[str, Any],
) -> None:
    assert killer.finished.wait(30) and killer.error is None, killer.error
    assert killer.kills == KILLS
    assert len(events) == KILLS, events  # one resumption per kill
    assert [e["t"] for e in got] == [e["t"] for e in expected]  # none missing or doubled
    assert got == expected  # number for number
    assert info["samples"] == len(expected) and info["last_t"] == expected[-1]["t"]


@pytest.mark.parametrize("seed", [SEED, SEED + 1])
def test_sync_stream_resumes_across_server_kills(
    seed: int, restartable: RestartableServer, sim30: Path, tmp_path: Path
) -> None:
    model = sved.hts_model()
    expected = replay(model, sim30, tmp_path)
    samples = list(sved.read_samples(sim30))
    assert len(expected) == len(samples) == 100 * DURATION

    events: list[sved.Resumed] = []
    killer = Killer(restartable, random.Random(seed), len(samples), events)
    with sved.Client(restartable.url, timeout=10) as client:
        session = client.create_session(model)
        killer.start()
        got = list(
            session.stream(killer.paced(samples), batch=25, max_in_flight=8, resume=policy(events))
        )
        killer.join(30)
        info = session.info()
    _check(got, expected, killer, events, info)


def test_async_stream_resumes_across_server_kills(
    restartable: RestartableServer, sim30: Path, tmp_path: Path
) -> None:
    model = sved.hts_model()
    expected = replay(model, sim30, tmp_path)
    samples = list(sved.read_samples(sim30))
    events: list[sved.Resumed] = []
    killer = Killer(restartable, random.Random(SEED + 2), len(samples), events)

    async def run() -> tuple[list[sved.Estimate], dict[str, Any]]:
        async with sved.AsyncClient(restartable.url, timeout=10) as client:
            session = await client.create_session(model)
            killer.start()
            got = [
                e
                async for e in session.stream(
                    killer.paced(samples), batch=25, max_in_flight=8, resume=policy(events)
                )
            ]
            await asyncio.to_thread(killer.join, 30)
            return got, await session.info()

    got, info = asyncio.run(run())
    _check(got, expected, killer, events, info)


# -- answers lost in flight: estimates recovered from the history -------------


class Counted:
    """An input that counts the samples the stream took from it."""

    def __init__(self, samples: list[dict[str, Any]]) -> None:
        self.samples = samples
        self.taken = 0

    def __iter__(self) -> Iterator[dict[str, Any]]:
        for s in self.samples:
            self.taken += 1
            yield s


def _dropped() -> ConnectionClosedError:
    return ConnectionClosedError(None, None)  # no close frame: the connection dropped


def _drop_answers_at(
    monkeypatch: pytest.MonkeyPatch, session: Any, client: sved.Client, call: int, source: Counted
) -> None:
    """On the ``call``-th wait for an answer, drops the connection after the
    server applied every frame sent (their answers are lost), as a network
    failure would: the stream must then recover their estimates."""
    original = session._recv
    calls = 0

    def recv(ws: Any) -> Any:
        nonlocal calls
        calls += 1
        if calls == call:
            ws.close()  # the server applies what it read, then its answers are discarded
            wait_until(
                lambda: client.session(session.id).info()["samples"] == source.taken,
                "the server to apply every frame sent",
            )
            raise _dropped()
        return original(ws)

    monkeypatch.setattr(session, "_recv", recv)


def test_answers_lost_in_flight_are_recovered_from_history(
    client: sved.Client, samples: list[dict[str, Any]], monkeypatch: pytest.MonkeyPatch
) -> None:
    expected = client.create_session(sved.hts_model()).post_samples(samples)
    s = client.create_session(sved.hts_model())
    source = Counted(samples)
    _drop_answers_at(monkeypatch, s, client, 3, source)
    events: list[sved.Resumed] = []
    got = list(s.stream(source, batch=50, max_in_flight=8, resume=policy(events)))
    assert got == expected
    # Frames of 50, at most 256 samples unanswered: 5 frames in flight. At
    # the 3rd wait 2 frames were answered, 5 more sent and applied: their
    # answers lost, their estimates recovered from the history.
    [ev] = events
    assert (ev.recovered, ev.resent, ev.index, ev.attempts) == (250, 0, 350, 1)
    assert ev.last_t == samples[349]["t"]
    assert isinstance(ev.cause, sved.ConnectionLost)


async def test_async_answers_lost_in_flight_are_recovered_from_history(
    client: sved.Client,
    aclient: sved.AsyncClient,
    samples: list[dict[str, Any]],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    expected = client.create_session(sved.hts_model()).post_samples(samples)
    s = await aclient.create_session(sved.hts_model())
    original = s._recv
    calls = 0
    source = Counted(samples)

    async def recv(ws: Any) -> Any:
        nonlocal calls
        calls += 1
        if calls == 2:
            await ws.close()
            deadline = time.monotonic() + 30
            while (await s.info())["samples"] != source.taken:
                assert time.monotonic() < deadline
                await asyncio.sleep(0.02)
            raise _dropped()
        return await original(ws)

    monkeypatch.setattr(s, "_recv", recv)
    events: list[sved.Resumed] = []
    got = [e async for e in s.stream(source, batch=64, resume=policy(events))]
    assert got == expected
    [ev] = events
    # 4 frames of 64 in flight (256 at most), the 2nd wait: 1 answered, 4 lost.
    assert (ev.recovered, ev.resent, ev.index) == (256, 0, 320)


def test_estimates_gone_from_history_cannot_be_resumed(
    client: sved.Client, samples: list[dict[str, Any]], monkeypatch: pytest.MonkeyPatch
) -> None:
    s = client.create_session(sved.hts_model())
    source = Counted(samples)
    _drop_answers_at(monkeypatch, s, client, 1, source)
    # 500 samples in flight, but the server keeps only the latest 256 estimates.
    too_big = sved.ResumePolicy(history=1000, initial_delay=0.01)
    with pytest.raises(sved.ConnectionLost) as ei:
        list(s.stream(source, batch=100, max_in_flight=5, resume=too_big))
    assert "cannot be resumed" in str(ei.value) and "history" in str(ei.value)
    assert ei.value.last_acknowledged is None and ei.value.sent == 500


def test_policy_exhausted_raises_connection_lost(
    restartable: RestartableServer, samples: list[dict[str, Any]], monkeypatch: pytest.MonkeyPatch
) -> None:
    with sved.Client(restartable.url, timeout=5) as client:
        s = client.create_session(sved.hts_model())
        original = s._recv
        calls = 0

        def recv(ws: Any) -> Any:
            nonlocal calls
            calls += 1
            if calls == 3:
                restartable.kill()  # and not restarted
            return original(ws)

        monkeypatch.setattr(s, "_recv", recv)
        got: list[dict[str, Any]] = []
        quick = sved.ResumePolicy(max_attempts=3, initial_delay=0.01)
        t0 = time.monotonic()
        with pytest.raises(sved.ConnectionLost) as ei:
            for e in s.stream(samples, batch=50, max_in_flight=2, resume=quick):
                got.append(e)
        assert time.monotonic() - t0 < 5
    err = ei.value
    assert "not resumed after 3 attempt(s)" in str(err)
    assert err.last_acknowledged == len(got) - 1 and len(got) >= 100
    assert [e["t"] for e in got] == [x["t"] for x in samples[: len(got)]]


def test_resume_arguments() -> None:
    with pytest.raises(ValueError):
        sved.ResumePolicy(max_attempts=0)
    with pytest.raises(ValueError):
        sved.ResumePolicy(deadline=0)
    with pytest.raises(ValueError):
        sved.ResumePolicy(multiplier=0.5)
    p = sved.ResumePolicy(initial_delay=0.1, multiplier=3, max_delay=1)
    assert [p.delay(n) for n in (1, 2, 3, 4)] == [0.1, 0.30000000000000004, 0.9, 1]
    with sved.Client("http://127.0.0.1:9") as c:
        s = sved.Session(c, {"id": "x"}, "tok")
        with pytest.raises(ValueError, match="history"):
            s.stream([], batch=300, resume=True)
        with pytest.raises(TypeError):
            s.stream([], resume="yes")  # type: ignore[arg-type]


def test_replay_command_resumes(
    restartable: RestartableServer, sim30: Path, tmp_path: Path
) -> None:
    """``sved-client replay --resume``, samples from stdin, the server killed
    and restarted mid-stream: the output equals ``sved replay``."""
    model = sved.hts_model()
    model_file = tmp_path / "model.json"
    model_file.write_text(json.dumps(model))
    lines = sim30.read_text().splitlines(keepends=True)
    out = tmp_path / "est.jsonl"
    cmd = [sys.executable, "-m", "sved", "replay", str(model_file), "-", "--url", restartable.url]
    proc = subprocess.Popen(
        [*cmd, "--resume", "--output", str(out)],
        stdin=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdin is not None
    try:
        proc.stdin.writelines(lines[:1000])
        proc.stdin.flush()

        def progressed() -> bool:
            listed = httpx.get(restartable.url + "/v1/sessions", timeout=5).json()
            return bool(listed) and listed[0]["samples"] >= 900

        wait_until(progressed, "the command to stream 900 samples")
        restartable.kill()
        time.sleep(0.2)
        restartable.start()
        proc.stdin.writelines(lines[1000:])
        proc.stdin.close()
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.stderr is not None
    stderr = proc.stderr.read()
    assert proc.returncode == 0, stderr
    assert "resumed at sample index" in stderr and "3000 estimates" in stderr
    got = [json.loads(line) for line in out.read_text().splitlines()]
    assert got == replay(model, sim30, tmp_path)
