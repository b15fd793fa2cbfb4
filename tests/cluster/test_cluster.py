"""A cluster through HAProxy (scripts/cluster, run by scripts/test-cluster):
the Python client's resumable streams survive a node killed with SIGKILL
mid-stream, a rolling restart of every node and a node added to the
proxy, each session ending with exactly the estimates of an uninterrupted
``sved replay``; the node added takes a share of the sessions.

Needs ``SVED_CLUSTER_DIR``: a cluster started by ``scripts/cluster start``.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import httpx

import sved

DIR = Path(os.environ["SVED_CLUSTER_DIR"])
ROOT = Path(__file__).resolve().parents[2]
URL = (DIR / "proxy.url").read_text().strip()
BIN = os.environ.get("SVED_BIN") or str(ROOT / "target" / "release" / "sved")


def samples(n: int) -> list[dict[str, Any]]:
    """``n`` samples of the HTS at 75 kg (``sved simulate``)."""
    out = DIR / f"sim-{n}"
    if not (out / "samples.jsonl").exists():
        duration = (n + 0.5) * 0.01
        subprocess.run(
            [BIN, "simulate", "--mass", "75", "--duration", str(duration), "--out", str(out),
             "--no-figures"],
            check=True, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
        )
    return list(sved.read_samples(out / "samples.jsonl"))[:n]


def replay(model: dict[str, Any], data: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """``sved replay``: the oracle."""
    (DIR / "model.json").write_text(json.dumps(model))
    (DIR / "replay.jsonl").write_text("".join(json.dumps(s) + "\n" for s in data))
    out = subprocess.run(
        [BIN, "replay", "--model", str(DIR / "model.json"), "--samples", str(DIR / "replay.jsonl")],
        check=True, capture_output=True, stdin=subprocess.DEVNULL,
    ).stdout.decode()
    return [json.loads(line) for line in out.splitlines() if line.strip()]


def pid(name: str) -> int:
    return int((DIR / "nodes" / f"{name}.pid").read_text())


def restart(name: str) -> None:
    subprocess.run([str(ROOT / "scripts" / "cluster"), "node", str(DIR), name], check=True)


def wait_ready(name: str) -> None:
    port = (DIR / "nodes" / f"{name}.port").read_text().strip()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/readyz", timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.05)
    raise AssertionError(f"node {name} did not come up")


def policy(events: list[sved.Resumed]) -> sved.ResumePolicy:
    return sved.ResumePolicy(
        max_attempts=200, deadline=30.0, initial_delay=0.05, max_delay=0.5,
        on_resume=events.append,
    )


async def paced(data: list[dict[str, Any]], pace: float, progress: list[int]):
    """The samples, ``pace`` seconds apart per 10, counted in ``progress``."""
    for k, s in enumerate(data):
        if k % 10 == 0:
            await asyncio.sleep(pace)
        progress[0] += 1
        yield s


async def stream_all(
    n: int, data: list[dict[str, Any]], pace: float, during: Any
) -> tuple[list[list[sved.Estimate]], list[sved.Resumed], list[dict[str, Any]]]:
    """``n`` sessions, each streaming ``data`` through the proxy with
    resume, while ``during(progress)`` runs: their estimates, the
    resumptions, the sessions' views at the end."""
    events: list[sved.Resumed] = []
    progress = [0]
    async with sved.AsyncClient(URL, timeout=30) as client:
        sessions = [await client.create_session(sved.hts_model()) for _ in range(n)]

        async def one(s: Any) -> list[sved.Estimate]:
            return [
                e async for e in s.stream(
                    paced(data, pace, progress), batch=10, max_in_flight=4, resume=policy(events)
                )
            ]

        work = asyncio.gather(*(one(s) for s in sessions))
        await asyncio.gather(during(progress, n * len(data)), asyncio.shield(work))
        got = await work
        infos = [await s.info() for s in sessions]
    return got, events, infos


def test_a_node_killed_mid_stream_loses_no_acknowledged_sample() -> None:
    data = samples(600)
    expected = replay(sved.hts_model(), data)
    killed_at: list[float] = []

    async def kill_b(progress: list[int], total: int) -> None:
        while progress[0] < total * 0.4:
            await asyncio.sleep(0.01)
        os.kill(pid("b"), signal.SIGKILL)
        killed_at.append(time.monotonic())

    got, events, infos = asyncio.run(stream_all(300, data, 0.05, kill_b))
    assert killed_at, "the node was killed mid-stream"
    for k, (g, info) in enumerate(zip(got, infos)):
        assert [e["t"] for e in g] == [e["t"] for e in expected], f"session {k}: missing or doubled"
        assert g == expected, f"session {k}: not a replay"
        assert info["samples"] == len(data)
    moved = len(events)
    downtime = max((e.downtime for e in events), default=0.0)
    print(f"\n300 sessions x 600 samples through HAProxy, node b killed: {moved} "
          f"resumptions, longest downtime {downtime:.3f} s")
    assert moved > 0, "b's sessions moved"
    restart("b")
    wait_ready("b")


def test_a_rolling_restart_under_load_loses_nothing() -> None:
    data = samples(1000)
    expected = replay(sved.hts_model(), data)

    async def roll(progress: list[int], total: int) -> None:
        for name in ("a", "b", "c"):
            await asyncio.sleep(1.0)
            os.kill(pid(name), signal.SIGTERM)
            await asyncio.to_thread(_wait_gone, pid(name))
            await asyncio.to_thread(restart, name)

    got, events, infos = asyncio.run(stream_all(60, data, 0.05, roll))
    for k, (g, info) in enumerate(zip(got, infos)):
        assert g == expected, f"session {k}: not a replay"
        assert info["samples"] == len(data)
    print(f"\nrolling restart of a, b, c under 60 streams: {len(events)} resumptions, "
          f"longest downtime {max((e.downtime for e in events), default=0.0):.3f} s")


def _wait_gone(p: int) -> None:
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            os.kill(p, 0)
        except ProcessLookupError:
            return
        time.sleep(0.02)
    raise AssertionError(f"node {p} did not stop")


def test_a_node_added_takes_a_share_and_loses_no_session() -> None:
    data = samples(600)
    expected = replay(sved.hts_model(), data)

    async def add_d(progress: list[int], total: int) -> None:
        while progress[0] < total * 0.3:
            await asyncio.sleep(0.01)
        cluster = [str(ROOT / "scripts" / "cluster"), "add", str(DIR), "d"]
        await asyncio.to_thread(subprocess.run, cluster, check=True)

    got, events, infos = asyncio.run(stream_all(60, data, 0.05, add_d))
    for k, (g, info) in enumerate(zip(got, infos)):
        assert g == expected, f"session {k}: not a replay"
        assert info["samples"] == len(data)
    # New sessions: d serves its share of them (about a quarter).
    with sved.Client(URL, timeout=30) as client:
        fresh = [client.create_session(sved.hts_model()) for _ in range(40)]
        for s in fresh:
            assert len(s.post_samples(data[:10])) == 10
        # The list, from whichever node the proxy picks, is the cluster's:
        # every session once, each with the node serving it.
        listed = client.sessions()
    ids = [v["id"] for v in listed]
    assert len(ids) == len(set(ids))
    node_of = {v["id"]: v["node"] for v in listed}
    assert {s.id for s in fresh} <= node_of.keys()
    share = sum(1 for s in fresh if node_of[s.id] == "d")
    print(f"\nnode d added under 60 streams: {len(events)} resumptions; "
          f"it serves {share} of 40 new sessions")
    assert 0 < share < 40
