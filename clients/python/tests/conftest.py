"""Fixtures: the real ``sved`` server binary, started on a free port.

The binary is ``$SVED_BIN``, else ``<repo root>/target/release/sved``
(``scripts/test-python`` builds it when it is missing).
"""

from __future__ import annotations

import json
import math
import os
import random
import socket
import subprocess
import time
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

import sved

REPO_ROOT = Path(__file__).resolve().parents[3]


def sved_bin() -> Path:
    """The server binary under test."""
    return Path(os.environ.get("SVED_BIN") or REPO_ROOT / "target" / "release" / "sved")


def _require_bin() -> Path:
    path = sved_bin()
    if not path.is_file():
        pytest.fail(
            f"sved binary not found at {path}: build it (cargo build --release) or set SVED_BIN",
            pytrace=False,
        )
    return path


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Server:
    """A running ``sved serve``."""

    url: str
    proc: subprocess.Popen[bytes]
    log: Path

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)


def start_server(log_dir: Path, *args: str) -> Server:
    """Starts the server on a free port and waits for ``GET /healthz``."""
    binary = _require_bin()
    for _ in range(3):
        port = _free_port()
        url = f"http://127.0.0.1:{port}"
        log = log_dir / f"sved-{port}.log"
        with open(log, "wb") as out:
            proc = subprocess.Popen(
                [
                    str(binary),
                    "serve",
                    "--listen",
                    f"127.0.0.1:{port}",
                    "--no-demo",
                    "--idle-timeout",
                    "0",
                    *args,
                ],
                stdout=out,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
            )
        server = Server(url, proc, log)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                if httpx.get(url + "/healthz", timeout=2).status_code == 200:
                    return server
            except httpx.HTTPError:
                pass
            time.sleep(0.05)
        server.stop()  # exited (the port was taken meanwhile?) or never answered: retry
    tail = log.read_text(errors="replace")[-2000:]
    pytest.fail(f"sved serve did not start; its log:\n{tail}", pytrace=False)


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """The main server (default limits)."""
    s = start_server(tmp_path_factory.mktemp("server"))
    yield s
    s.stop()


API_KEY = "test-api-key"


@pytest.fixture(scope="session")
def aux_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """A server with an API key and a one-estimate subscriber buffer."""
    s = start_server(
        tmp_path_factory.mktemp("aux"), "--api-key", API_KEY, "--subscriber-buffer", "1"
    )
    yield s
    s.stop()


@pytest.fixture
def url(server: Server) -> str:
    return server.url


@pytest.fixture
def client(server: Server) -> Iterator[sved.Client]:
    with sved.Client(server.url) as c:
        yield c


@pytest.fixture
async def aclient(server: Server) -> AsyncIterator[sved.AsyncClient]:
    async with sved.AsyncClient(server.url) as c:
        yield c


@pytest.fixture(scope="session")
def sim_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``sved simulate --mass 75 --duration 5``: samples.jsonl, truth.jsonl, estimates.jsonl."""
    out = tmp_path_factory.mktemp("sim75")
    subprocess.run(
        [
            str(_require_bin()),
            "simulate",
            "--mass",
            "75",
            "--duration",
            "5",
            "--out",
            str(out),
            "--no-figures",
        ],
        check=True,
        stdin=subprocess.DEVNULL,
    )
    return out


@pytest.fixture(scope="session")
def samples(sim_dir: Path) -> list[dict[str, Any]]:
    """The 500 simulated samples."""
    return list(sved.read_samples(sim_dir / "samples.jsonl"))


def replay(model: dict[str, Any], samples_file: Path, tmp: Path) -> list[dict[str, Any]]:
    """``sved replay`` of a model and a samples file: the estimates, parsed."""
    model_file = tmp / "model.json"
    model_file.write_text(json.dumps(model))
    result = subprocess.run(
        [str(_require_bin()), "replay", "--model", str(model_file), "--samples", str(samples_file)],
        check=True,
        capture_output=True,
        stdin=subprocess.DEVNULL,
    )
    return [json.loads(line) for line in result.stdout.decode().splitlines() if line.strip()]


def synthetic_samples(n: int, start: int = 1) -> list[dict[str, Any]]:
    """``n`` cheap, valid HTS samples at 10 ms."""
    return [
        {"t": k * 0.01, "y": [0.01 * math.sin(0.1 * k), 0.001 * math.cos(0.1 * k)], "u": [0.5]}
        for k in range(start, start + n)
    ]


def msd_samples(
    n: int,
    mass: float = 1.2,
    spring: float = 2.0,
    damper: float = 0.4,
    period: float = 0.01,
    noise: float = 0.01,
    seed: int = 1,
) -> list[dict[str, Any]]:
    """``n`` samples of the mass-spring-damper of examples/mass_spring_damper.json
    (m x'' = u - spring x - damper x', position measured with noise), RK4 at
    period / 10 with u held over each period (a two-sine input)."""
    rng = random.Random(seed)
    x, v = 0.0, 0.0
    h = period / 10
    out = []

    def f(x: float, v: float, u: float) -> tuple[float, float]:
        return v, (u - spring * x - damper * v) / mass

    for j in range(1, n + 1):
        t = (j - 1) * period
        u = math.sin(2 * math.pi * 0.5 * t) + 0.5 * math.sin(2 * math.pi * 1.3 * t)
        for _ in range(10):
            k1 = f(x, v, u)
            k2 = f(x + h / 2 * k1[0], v + h / 2 * k1[1], u)
            k3 = f(x + h / 2 * k2[0], v + h / 2 * k2[1], u)
            k4 = f(x + h * k3[0], v + h * k3[1], u)
            x += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            v += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        out.append({"t": round(j * period, 10), "y": [x + rng.gauss(0, noise)], "u": [u]})
    return out


def example_file(name: str) -> dict[str, Any]:
    """A ready model of the repository's examples/ directory, parsed."""
    value: dict[str, Any] = json.loads((REPO_ROOT / "examples" / f"{name}.json").read_text())
    return value


def bare(x: Any) -> Any:
    """An estimate (or a list of them) without ``seq`` and ``revises``: what
    two sessions (or a session and a file of estimates without seqs) given
    the same samples have in common."""
    if isinstance(x, list):
        return [bare(e) for e in x]
    return {k: v for k, v in x.items() if k not in ("seq", "revises")}


def wait_until(predicate: Any, what: str, timeout: float = 30.0) -> None:
    """Polls ``predicate`` until it is true (state on the server, not timing)."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.02)
