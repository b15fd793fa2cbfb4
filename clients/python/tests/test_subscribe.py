"""Subscriber WebSockets (sync API)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from conftest import API_KEY, Server, start_server, synthetic_samples, wait_until

import sved


def test_subscribe_while_streaming(client: sved.Client, samples: list[dict[str, Any]]) -> None:
    s = client.create_session(sved.hts_model())
    with s.subscribe(timeout=30) as sub, client.session(s.id).subscribe(timeout=30) as sub2:
        assert s.info()["subscribers"] == 2
        streamed = list(s.stream(samples, batch=50))
        posted = s.post_samples(synthetic_samples(10, start=501))
        got = [next(sub) for _ in range(len(streamed) + len(posted))]
        assert got == streamed + posted  # every estimate, from every producer, in order
        assert sub.received == 510 and sub.missed == 0
        assert [next(sub2) for _ in range(510)] == got
    wait_until(lambda: s.info()["subscribers"] == 0, "the subscribers to be gone")
    s.delete()


def test_subscription_ends_when_the_session_is_deleted(client: sved.Client) -> None:
    s = client.create_session(sved.hts_model())
    sub = s.subscribe(timeout=30)
    out = s.post_samples(synthetic_samples(2))
    assert [next(sub), next(sub)] == out
    s.delete()
    assert list(sub) == []  # the server's normal close ends the iteration


def test_simulation_subscribers_get_the_truth(client: sved.Client) -> None:
    s = client.start_simulation(75, duration=60, speed=1, seed=2)
    with s.subscribe(timeout=30) as sub:
        first = next(sub)
        assert isinstance(first, dict) and len(first["truth"]) == 2
        assert "identification" in first
    s.delete()


def _lagging(server: Server, on_lagged: bool) -> None:
    n = 2000
    with sved.Client(server.url, api_key=API_KEY) as c:
        s = c.create_session(sved.hts_model(identification=False))
        notices: list[int] = []
        sub: Any = s.subscribe(notices.append, timeout=30) if on_lagged else s.subscribe(timeout=30)
        with sub:
            # One batch: the server broadcasts 2000 estimates at once into a
            # one-estimate subscriber buffer.
            out = s.post_samples(synthetic_samples(n))
            got: list[dict[str, Any]] = []
            lagged: list[sved.Lagged] = []
            while len(got) + sum(x.missed for x in lagged) + sum(notices) < n:
                item = next(sub)
                if isinstance(item, sved.Lagged):
                    assert not on_lagged
                    lagged.append(item)
                else:
                    got.append(item)
            missed = sum(notices) if on_lagged else sum(x.missed for x in lagged)
            assert missed > 0 and sub.missed == missed and sub.received == len(got)
            assert got[-1] == out[-1]  # the newest estimate is never dropped
            ts = [e["t"] for e in got]
            assert ts == sorted(ts) and set(ts) <= {e["t"] for e in out}
        s.delete()


def test_lagged_notices_as_items(aux_server: Server) -> None:
    _lagging(aux_server, on_lagged=False)


def test_lagged_notices_to_a_callback(aux_server: Server) -> None:
    _lagging(aux_server, on_lagged=True)


def test_token_only_reads_use_the_sessions_token(tmp_path: Path) -> None:
    server = start_server(tmp_path, "--read-access", "token")
    try:
        with sved.Client(server.url) as client:
            s = client.create_session(sved.hts_model())
            with s.subscribe(timeout=30) as sub:
                out = s.post_samples(synthetic_samples(3))
                assert [next(sub) for _ in range(3)] == out
            assert s.info()["samples"] == 3
            assert s.history() == out
            again = client.session(s.id, s.token)
            assert again.history(limit=1) == out[-1:]
            # Without the token, reading is refused.
            with pytest.raises(sved.ServerError) as e:
                client.session(s.id)
            assert (e.value.status, e.value.code) == (401, "unauthorized")
            s.delete()
    finally:
        server.stop()
