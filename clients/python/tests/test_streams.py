"""Streams for the real world: seqs, resumable subscriptions (a subscriber
dropped and reopened, the server killed and restarted), gaps and the
history_gap error, late samples and their revisions (a Timeline), and
field selection and CBOR giving the values of full JSON."""

from __future__ import annotations

import asyncio
import random
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import Server, bare, start_server, synthetic_samples, wait_until
from test_resume import RestartableServer

import sved

# The HTS without identification: cheap estimates.
MODEL = sved.hts_model(identification=False)


@pytest.fixture(scope="module")
def deep(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """A server whose history holds every estimate of these tests."""
    s = start_server(tmp_path_factory.mktemp("deep"), "--history", "20000")
    yield s
    s.stop()


@pytest.fixture(scope="module")
def shallow(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """A server whose history holds the last 20 estimates of a session."""
    s = start_server(tmp_path_factory.mktemp("shallow"), "--history", "20")
    yield s
    s.stop()


def quick_policy(events: list[sved.Resumed] | None = None) -> sved.ResumePolicy:
    return sved.ResumePolicy(
        max_attempts=200,
        deadline=30.0,
        initial_delay=0.01,
        max_delay=0.2,
        on_resume=events.append if events is not None else None,
    )


def paced(samples: list[dict[str, Any]], every: float = 0.0005) -> Iterator[dict[str, Any]]:
    """The samples, slowly enough for a subscriber to be dropped mid-run."""
    for s in samples:
        time.sleep(every)
        yield s


def drop(sub: sved.Subscription[Any]) -> None:
    """Cuts a subscription's TCP connection under it (no close frame): to
    the client, the network dropped."""
    ws = sub._ws
    assert ws is not None
    ws.socket.shutdown(socket.SHUT_RDWR)


def take(sub: Any, k: int) -> list[sved.Estimate]:
    """The next ``k`` items of a subscription, all estimates."""
    out = [next(sub) for _ in range(k)]
    assert all(isinstance(e, sved.Estimate) for e in out), out
    return out


def seqs(items: list[Any]) -> list[int | None]:
    return [e.seq if isinstance(e, sved.Estimate) else None for e in items]


# -- resumable subscriptions ----------------------------------------------------


def test_subscriber_dropped_and_reconnected_gets_every_seq_once_in_order(deep: Server) -> None:
    n = 3000
    events: list[sved.Resumed] = []
    with sved.Client(deep.url, timeout=30) as client:
        s = client.create_session(MODEL)
        produced: list[sved.Estimate] = []
        failure: list[BaseException] = []

        def produce() -> None:
            try:
                produced.extend(s.stream(paced(synthetic_samples(n)), batch=10, max_in_flight=4))
            except BaseException as e:  # reported below
                failure.append(e)

        with s.subscribe(resume=quick_policy(events), timeout=30) as sub:
            producer = threading.Thread(target=produce, daemon=True)
            producer.start()
            got: list[Any] = []
            drops = reconnects = 0
            while len(got) < n:
                got.append(next(sub))
                if len(got) % 250 == 0 and len(got) < n:
                    # Alternately: the connection drops, the client reconnects itself.
                    if (len(got) // 250) % 2:
                        drop(sub)
                        drops += 1
                    else:
                        sub.reconnect()
                        reconnects += 1
            producer.join(60)
            assert not failure, failure
            assert all(isinstance(e, sved.Estimate) for e in got), [
                e for e in got if not isinstance(e, sved.Estimate)
            ]
            assert seqs(got) == list(range(1, n + 1))  # every seq, once, in order
            assert got == produced
            assert sub.reconnects == drops + reconnects and sub.duplicates == 0
            assert len(events) == drops and sub.missed == 0 and sub.last_seq == n
        s.delete()


def test_async_subscriber_dropped_and_reconnected_gets_every_seq_once_in_order(
    deep: Server,
) -> None:
    n = 1500

    async def run() -> None:
        async with sved.AsyncClient(deep.url, timeout=30) as client:
            s = await client.create_session(MODEL)
            sub = await s.subscribe(resume=quick_policy(), timeout=30)

            async def produce() -> list[sved.Estimate]:
                async def slow() -> Any:
                    for x in synthetic_samples(n):
                        await asyncio.sleep(0.0005)
                        yield x

                return [e async for e in s.stream(slow(), batch=10)]

            producer = asyncio.create_task(produce())
            got: list[Any] = []
            async for item in sub:
                got.append(item)
                if len(got) == n:
                    break
                if len(got) % 200 == 0:
                    if (len(got) // 200) % 2:
                        assert sub._ws is not None
                        sub._ws.transport.abort()  # the connection drops
                    else:
                        await sub.reconnect()
            produced = await producer
            await sub.aclose()
            assert seqs(got) == list(range(1, n + 1))
            assert got == produced
            assert sub.reconnects == (n - 1) // 200 and sub.duplicates == 0 and sub.missed == 0
            await s.delete()

    asyncio.run(run())


def test_subscriber_resumes_across_server_kills(tmp_path: Path) -> None:
    """The durable server killed (kill -9) and restarted on its data
    directory, three times, while a resumable producer streams and a
    resumable subscriber reads: the subscriber gets every seq once, in
    order, the producer's estimates."""
    server = RestartableServer(tmp_path / "data", tmp_path)
    server.start()
    n = 2000
    try:
        with sved.Client(server.url, timeout=10) as client:
            s = client.create_session(MODEL)
            produced: list[sved.Estimate] = []
            failure: list[BaseException] = []
            taken = [0]

            def samples() -> Iterator[dict[str, Any]]:
                for x in synthetic_samples(n):
                    taken[0] += 1
                    time.sleep(0.001)
                    yield x

            def produce() -> None:
                try:
                    produced.extend(s.stream(samples(), batch=10, resume=quick_policy()))
                except BaseException as e:
                    failure.append(e)

            def kill() -> None:
                try:
                    for at in (400, 900, 1400):
                        while taken[0] < at:
                            time.sleep(0.001)
                        server.kill()
                        time.sleep(0.2)
                        server.start()
                except BaseException as e:
                    failure.append(e)

            events: list[sved.Resumed] = []
            with s.subscribe(resume=quick_policy(events), timeout=30) as sub:
                threads = [threading.Thread(target=f, daemon=True) for f in (produce, kill)]
                for t in threads:
                    t.start()
                got = [next(sub) for _ in range(n)]
                for t in threads:
                    t.join(60)
                assert not failure, failure
                assert seqs(got) == list(range(1, n + 1))
                assert got == produced
                assert len(events) == 3 and sub.duplicates == 0 and sub.missed == 0
                assert sub.epoch == s.info()["epoch"]
    finally:
        server.stop()


# -- gaps -----------------------------------------------------------------------


def test_gap_on_a_since_seq_older_than_the_history(shallow: Server) -> None:
    with sved.Client(shallow.url) as client:
        s = client.create_session(MODEL)
        out = s.post_samples(synthetic_samples(100))
        assert seqs(out) == list(range(1, 101))
        epoch = s.info()["epoch"]
        assert isinstance(epoch, str) and s.info()["seq"] == 100

        # The history holds 81..100: after 5, the 75 between are lost.
        with s.subscribe(since_seq=5, timeout=30) as sub:
            gap = next(sub)
            assert gap == sved.Gap(missed=75, after=5, next=81, epoch=epoch)
            assert isinstance(gap, sved.Lagged) and gap.missed == 75
            assert [next(sub) for _ in range(20)] == out[80:]
            more = s.post_samples(synthetic_samples(3, start=101))
            assert [next(sub) for _ in range(3)] == more  # then the live stream
            assert (sub.gaps, sub.missed, sub.last_seq) == (1, 75, 103)

        # Held: no gap.
        with s.subscribe(since_seq=90, timeout=30) as sub:
            assert [next(sub) for _ in range(13)] == out[90:] + more

        # Another epoch: the seqs are not this history's; from what it holds.
        gaps: list[sved.Gap] = []
        with s.subscribe(since_seq=90, epoch="0000", on_gap=gaps.append, timeout=30) as sub:
            assert [next(sub) for _ in range(20)] == out[83:] + more
            assert gaps == [sved.Gap(missed=83, after=0, next=84, epoch=epoch)]
            assert sub.epoch == epoch

        # A gap goes to on_lagged when there is no on_gap.
        lagged: list[int] = []
        with s.subscribe(lagged.append, since_seq=1, timeout=30) as sub:
            assert next(sub) == out[83]
            assert lagged == [82]
        s.delete()


def test_resumed_subscription_reports_what_the_history_lost_meanwhile(shallow: Server) -> None:
    with sved.Client(shallow.url) as client:
        s = client.create_session(MODEL)
        with s.subscribe(resume=quick_policy(), timeout=30) as sub:
            first = s.post_samples(synthetic_samples(10))
            assert [next(sub) for _ in range(10)] == first
            drop(sub)
            # Produced while the subscriber is away: more than the history holds.
            later = s.post_samples(synthetic_samples(50, start=11))
            gap = next(sub)
            assert gap == sved.Gap(missed=30, after=10, next=41, epoch=s.info()["epoch"])
            assert [next(sub) for _ in range(20)] == later[30:]
            assert sub.reconnects == 1 and sub.missed == 30
        s.delete()


def test_history_gap_error(shallow: Server) -> None:
    with sved.Client(shallow.url) as client:
        s = client.create_session(MODEL)
        out = s.post_samples(synthetic_samples(100))
        with pytest.raises(sved.HistoryGap) as e:
            s.estimates(since_seq=5)
        err = e.value
        assert isinstance(err, sved.ServerError)
        assert (err.status, err.code, err.first_held) == (410, "history_gap", 81)
        assert err.epoch == s.info()["epoch"]
        assert err.first_held is not None
        assert s.estimates(since_seq=err.first_held - 1) == out[80:]  # reads on from there
        assert s.history(since_seq=95, limit=2) == out[95:97]
        assert s.history(since_seq=100) == []
        with pytest.raises(ValueError):
            s.history(since=0.5, since_seq=3)

        async def run() -> None:
            async with sved.AsyncClient(shallow.url) as ac:
                a = await ac.session(s.id)
                with pytest.raises(sved.HistoryGap) as e:
                    await a.estimates(since_seq=0)
                assert e.value.first_held == 81
                assert await a.history(since_seq=98) == out[98:]

        asyncio.run(run())
        s.delete()


# -- late samples: revisions ----------------------------------------------------


def late_order(samples: list[dict[str, Any]], seed: int, most: int) -> list[dict[str, Any]]:
    """The samples in an arrival order where about one in five comes up to
    ``most`` places late."""
    rng = random.Random(seed)
    keyed = [
        (i + (rng.randint(1, most) if rng.random() < 0.2 else 0) + 0.5 * (i / len(samples)), s)
        for i, s in enumerate(samples)
    ]
    return [s for _, s in sorted(keyed, key=lambda k: k[0])]


def test_late_samples_revised_timeline_equals_the_samples_in_time_order(deep: Server) -> None:
    n = 400
    samples = synthetic_samples(n)  # t = 0.01 ... 4.00
    arrival = late_order(samples, 7, 12)
    assert arrival != samples and sorted(arrival, key=lambda x: x["t"]) == samples
    with sved.Client(deep.url) as client:
        late = client.create_session(sved.hts_model(), reorder_window=0.5)
        assert late.data["reorder_window"] == 0.5
        in_time = client.create_session(sved.hts_model())
        expected = in_time.post_samples(samples)

        with late.subscribe(timeout=30) as sub:
            own: list[sved.Estimate] = []
            # Both producers: the socket and HTTP batches.
            own += late.stream(arrival[:200], batch=7)
            for k in range(200, n, 25):
                own += late.post_samples(arrival[k : k + 25])
            total = late.info()["seq"]
            items = take(sub, total)

        # The producers got each sample's own estimate (never a revision):
        # that of the samples in time order once every earlier one had come.
        assert [e.t for e in own] == [x["t"] for x in arrival]
        assert all(e.revises is None for e in own)
        index = {x["t"]: i for i, x in enumerate(samples)}
        came: set[int] = set()
        prefix = complete = 0  # samples 0 .. prefix - 1 have all come
        for x, e in zip(arrival, own, strict=True):
            i = index[x["t"]]
            came.add(i)
            while prefix in came:
                prefix += 1
            if prefix > i:  # every earlier sample has come
                assert bare(e) == bare(expected[i])
                complete += 1
        assert 0 < complete < n

        timeline = sved.Timeline(items)
        assert len(timeline) == n and timeline.unmatched == 0
        assert timeline.revised == total - n > 0
        revisions = [e for e in items if e.revises is not None]
        assert len(revisions) == total - n
        assert all(e.t == timeline_t(items, e.revises) for e in revisions)
        # Everything but seq and revises: the estimates of the samples in time order.
        assert [e.without("seq", "revises") for e in timeline] == bare(expected)
        # The same from the history.
        history = sved.Timeline(late.history(since_seq=0, limit=10000))
        assert history.estimates() == timeline.estimates()
        assert timeline.latest == timeline[-1] and timeline[-1].t == samples[-1]["t"]
        late.delete()
        in_time.delete()


def timeline_t(items: list[sved.Estimate], seq: int | None) -> float | None:
    return next(e.t for e in items if e.seq == seq)


# -- fields and CBOR ------------------------------------------------------------

SOME = ("t", "centre", "bounds", "realizable", "identification")


def project(e: dict[str, Any], names: tuple[str, ...]) -> dict[str, Any]:
    return {k: v for k, v in e.items() if k in names}


def test_fields_and_cbor_give_the_values_of_full_json(deep: Server) -> None:
    n = 120
    samples = synthetic_samples(n)
    with sved.Client(deep.url) as client:
        s = client.create_session(sved.hts_model(gate=0.5), diagnostics=True)
        subs = {
            "json": s.subscribe(timeout=30),
            "json fields": s.subscribe(fields=SOME, timeout=30),
            "cbor": s.subscribe(encoding="cbor", timeout=30),
            "cbor fields": s.subscribe(fields=",".join(SOME), encoding="cbor", timeout=30),
        }
        answers = {
            "cbor stream": list(s.stream(samples[:40], batch=9, encoding="cbor")),
            "cbor stream fields": list(
                s.stream(samples[40:80], batch=9, encoding="cbor", fields=SOME)
            ),
            "json stream fields": list(s.stream(samples[80:100], batch=9, fields=["t", "rho"])),
            "http fields": s.post_samples(samples[100:], fields="seq,t,volume"),
        }
        got = {name: take(sub, n) for name, sub in subs.items()}
        for sub in subs.values():
            sub.close()
        full = got["json"]
        assert seqs(full) == list(range(1, n + 1))
        assert all(e.diagnostics is not None and e.gated is not None for e in full)
        # CBOR: the same values, the same types (integers are integers).
        assert got["cbor"] == full
        assert [type(v) for e in got["cbor"] for v in e.values()] == [
            type(v) for e in full for v in e.values()
        ]
        with_seq = ("seq", "revises", *SOME)  # a subscription adds seq and revises
        assert got["json fields"] == [project(e, with_seq) for e in full]
        assert got["cbor fields"] == got["json fields"]
        # The server's order (no revises: none is a revision).
        assert [list(e) for e in got["json fields"]] == [["seq", *SOME]] * n
        assert answers["cbor stream"] == full[:40]
        assert answers["cbor stream fields"] == [project(e, SOME) for e in full[40:80]]
        assert answers["json stream fields"] == [project(e, ("t", "rho")) for e in full[80:100]]
        assert answers["http fields"] == [project(e, ("seq", "t", "volume")) for e in full[100:]]
        assert s.history(since_seq=0, fields=["volume", "t"], limit=n) == [
            project(e, ("t", "volume")) for e in full
        ]
        # Missing fields are None on the estimate objects; as_arrays takes them.
        e = answers["json stream fields"][0]
        assert e.centre is None and e.seq is None and e.rho == full[80]["rho"]
        arrays = sved.as_arrays(got["json fields"])
        assert arrays["seq"].tolist() == list(range(1, n + 1)) and "rho" not in arrays
        assert arrays["bounds"].shape == (n, 2, 2)

        # An unknown field is refused, on every route.
        for call in (
            lambda: s.post_samples(samples[:1], fields=["t", "nope"]),
            lambda: s.history(fields="nope"),
            lambda: s.subscribe(fields=["nope"]),
            lambda: list(s.stream(samples[:1], fields=["nope"])),
        ):
            with pytest.raises(sved.ServerError) as err:
                call()
            assert (err.value.status, err.value.code) == (400, "invalid_request")
        assert s.info()["samples"] == n  # nothing applied
        s.delete()


def test_async_cbor_stream_and_subscription(deep: Server) -> None:
    samples = synthetic_samples(60)

    async def run() -> None:
        async with sved.AsyncClient(deep.url) as client:
            s = await client.create_session(MODEL)
            async with s.subscribe(encoding="cbor", fields=SOME, timeout=30) as sub:
                out = [e async for e in s.stream(samples, batch=8, encoding="cbor")]
                got = [await sub.__anext__() for _ in range(60)]
            assert seqs(out) == list(range(1, 61))
            assert got == [project(e, ("seq", "revises", *SOME)) for e in out]
            assert await s.history(since_seq=0, limit=60) == out
            await s.delete()

    asyncio.run(run())


def test_a_resumed_cbor_stream_with_fields_recovers_what_it_asked_for(deep: Server) -> None:
    """A producer with fields and CBOR resumes (its socket cut in the
    middle): the estimates read back from the history have only its fields."""
    n = 600
    with sved.Client(deep.url, timeout=30) as client:
        s = client.create_session(MODEL)
        ref = client.create_session(MODEL)
        expected = ref.post_samples(synthetic_samples(n))
        stream = s.stream(
            paced(synthetic_samples(n)),
            batch=10,
            max_in_flight=8,
            resume=quick_policy(),
            fields=["centre", "rho"],
            encoding="cbor",
        )
        got: list[sved.Estimate] = []
        for e in stream:
            got.append(e)
            if len(got) in (150, 400):
                frame = getattr(stream, "gi_frame")  # noqa: B009
                assert frame is not None
                ws = frame.f_locals["ws"]
                ws.socket.shutdown(socket.SHUT_RDWR)
        assert got == [project(e, ("centre", "rho")) for e in expected]
        wait_until(lambda: s.info()["samples"] == n, "every sample applied")
        s.delete()
        ref.delete()


def test_readme_streams_snippet_runs(url: str, tmp_path: Path) -> None:
    """The README's snippet of its section on streams runs as written."""
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme.split("## Streams for the real world", 1)[1]
    snippet = section.split("```python\n", 1)[1].split("```", 1)[0]
    assert "reorder_window" in snippet and "Timeline" in snippet
    result = subprocess.run(
        [sys.executable, "-c", snippet.replace("http://127.0.0.1:8080", url)],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout == "[0.01, 0.02, 0.03] 1\n"
