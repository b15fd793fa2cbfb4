"""Graceful shutdown, seen by the ``websockets`` library the client is built
on: after SIGTERM the server answers every frame it received, sends its
close frame (1001) and waits for the client's, so the client sees each
answer and a clean close; with ``--data-dir`` every answered sample is in
the store when the server starts again."""

from __future__ import annotations

import asyncio
import json
import os
import signal
from pathlib import Path

import httpx
import pytest
import websockets
from conftest import start_server, synthetic_samples
from websockets.exceptions import ConnectionClosedOK

import sved

TRIALS = 4
FRAMES = 30
PER_FRAME = 10


async def _stream_then_terminate(url: str, session_id: str, token: str, proc_pid: int) -> int:
    """Sends every frame, then SIGTERM; returns how many frames were answered
    before the close frame, which must be 1001 and complete (ConnectionClosedOK)."""
    ws_url = url.replace("http://", "ws://") + f"/v1/sessions/{session_id}/stream?token={token}"
    samples = synthetic_samples(FRAMES * PER_FRAME)
    frames = [samples[k : k + PER_FRAME] for k in range(0, len(samples), PER_FRAME)]
    answered = 0
    async with websockets.connect(ws_url, max_size=None) as ws:
        for f in frames:
            await ws.send(json.dumps(f))
        os.kill(proc_pid, signal.SIGTERM)
        with pytest.raises(ConnectionClosedOK) as closed:
            while True:
                answer = json.loads(await asyncio.wait_for(ws.recv(), 20))
                assert isinstance(answer, list) and len(answer) == PER_FRAME, answer
                assert answer[0]["t"] == frames[answered][0]["t"]
                answered += 1
        # Both close frames exchanged: the server's 1001, and the client's reply.
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 1001, closed.value
        assert closed.value.sent is not None, closed.value
    return answered


@pytest.mark.parametrize("durable", [False, True])
def test_sigterm_answers_every_frame_and_closes_cleanly(tmp_path: Path, durable: bool) -> None:
    for trial in range(TRIALS):
        data = tmp_path / f"data-{trial}"
        args = ("--data-dir", str(data)) if durable else ()
        server = start_server(tmp_path, *args)
        try:
            with sved.Client(server.url) as c:
                session = c.create_session(sved.hts_model())
            assert session.token is not None
            answered = asyncio.run(
                _stream_then_terminate(server.url, session.id, session.token, server.proc.pid)
            )
            assert answered == FRAMES, f"trial {trial}: {answered} of {FRAMES} frames answered"
            assert server.proc.wait(timeout=30) == 0
        finally:
            server.stop()
        if durable:
            again = start_server(tmp_path, *args)
            try:
                view = httpx.get(f"{again.url}/v1/sessions/{session.id}", timeout=10).json()
                assert view["samples"] == FRAMES * PER_FRAME, view
            finally:
                again.stop()
