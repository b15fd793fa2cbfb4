"""The asyncio API against the real server."""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator
from typing import Any

import pytest
from conftest import synthetic_samples

import sved


async def test_async_sessions(aclient: sved.AsyncClient) -> None:
    s = await aclient.create_session(sved.hts_model(), label="async")
    assert s.kind == "estimator" and s.token and s.label == "async"
    assert s.id in {v["id"] for v in await aclient.sessions()}
    other = await aclient.session(s.id)
    assert other.token is None and (await other.info())["id"] == s.id
    await s.delete()
    with pytest.raises(sved.ServerError) as ei:
        await aclient.session(s.id)
    assert (ei.value.status, ei.value.code) == (404, "not_found")
    assert (await aclient.health())["status"] == "ok"


async def test_async_samples_stream_history(
    aclient: sved.AsyncClient, samples: list[dict[str, Any]]
) -> None:
    ref = await aclient.create_session(sved.hts_model())
    expected = await ref.post_samples(samples)
    assert await ref.history(since=4.0, limit=5) == expected[400:405]

    async def source() -> AsyncIterator[dict[str, Any]]:
        for sample in samples:
            yield sample

    s = await aclient.create_session(sved.hts_model())
    got = [e async for e in s.stream(source(), batch=33, max_in_flight=3)]
    assert got == expected
    ndj = await aclient.create_session(sved.hts_model())
    assert await ndj.post_samples(samples, ndjson=True) == expected
    for x in (ref, s, ndj):
        await x.delete()


async def test_async_subscribe_while_streaming(aclient: sved.AsyncClient) -> None:
    s = await aclient.create_session(sved.hts_model())
    async with s.subscribe(timeout=30) as sub:
        streamed = [e async for e in s.stream(synthetic_samples(300), batch=25)]
        got = []
        async for item in sub:
            got.append(item)
            if len(got) == len(streamed):
                break
        assert got == streamed and sub.received == 300
    sub2 = await s.subscribe(timeout=30)
    out = await s.post_samples(synthetic_samples(1, start=301))
    assert await sub2.__anext__() == out[0]
    await s.delete()
    assert [e async for e in sub2] == []  # ends at the server's normal close


async def test_async_errors(aclient: sved.AsyncClient) -> None:
    with pytest.raises(sved.ServerError) as ei:
        await aclient.create_session({"kind": "nope"})
    assert (ei.value.status, ei.value.code) == (422, "invalid_model")
    s = await aclient.create_session(sved.hts_model(identification=False))
    wrong = sved.AsyncSession(aclient, s.data, "f" * 64)
    with pytest.raises(sved.ServerError) as ei:
        await wrong.post_samples(synthetic_samples(1))
    assert ei.value.code == "forbidden"
    with pytest.raises(sved.ServerError) as ei:
        [e async for e in wrong.stream(synthetic_samples(1))]
    assert (ei.value.status, ei.value.code) == (403, "forbidden")

    await s.post_samples(synthetic_samples(3))
    with pytest.raises(sved.ServerError) as ei:
        [e async for e in s.stream([{"t": 0.0}])]
    assert ei.value.code == "stale_sample" and ei.value.index == 0

    it = s.stream(synthetic_samples(20000, start=4), batch=10, max_in_flight=1)
    async with contextlib.aclosing(it):
        first = await it.__anext__()
        assert first["t"] == 0.04
        await s.delete()
        seen = 1
        with pytest.raises(sved.ConnectionLost) as lost:
            async for _ in it:
                seen += 1
        assert lost.value.close_code == 1000 and lost.value.last_acknowledged == seen - 1


async def test_async_simulation(aclient: sved.AsyncClient) -> None:
    s = await aclient.start_simulation(80, duration=0.2, speed=0, identification=True)
    assert s.kind == "simulation" and s.data["simulation"]["mass"] == 80
    with pytest.raises(sved.ServerError) as ei:
        await s.post_samples(synthetic_samples(1))
    assert ei.value.code == "read_only_session"
    await s.delete()
