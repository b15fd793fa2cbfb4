"""The producer stream without I/O, shared by the sync and async clients.

:func:`produce` is a generator that says what to do next: it yields
operations (:class:`Connect`, :class:`Send`, :class:`Recv`, :class:`Pull`,
:class:`Sleep`, :class:`GetInfo`, :class:`GetHistory`, :class:`Emit`), and the
client's driver performs each one and sends back its result (``send``) or
throws its exception in (``throw``): a refused connection, a socket closed
(websockets' ``ConnectionClosed``), ``TimeoutError`` for an answer that did
not come. All the logic (pipelining, back-pressure, refused frames, lost
connections and their resumption) is here; the drivers only do I/O.
"""

from __future__ import annotations

import time
from collections.abc import Generator
from dataclasses import dataclass
from typing import Any

from websockets.exceptions import ConnectionClosed

from ._errors import ConnectionLost, ServerError
from ._resume import Ledger, Outage, Plan, is_transient, last_t_of
from ._wire import Estimate, Pipeline


@dataclass(frozen=True)
class Connect:
    """Open the producer socket (closing the previous one). Result: ``None``."""


@dataclass(frozen=True)
class Send:
    """Send a frame: text (JSON), or binary (CBOR). Result: ``None``."""

    text: str | bytes


@dataclass(frozen=True)
class Recv:
    """Wait for the next frame, at most the client's timeout. Result: its data."""


@dataclass(frozen=True)
class Pull:
    """Take up to ``count`` samples from the input. Result: a list (empty at its end)."""

    count: int


@dataclass(frozen=True)
class Sleep:
    """Wait. Result: ``None``."""

    seconds: float


@dataclass(frozen=True)
class GetInfo:
    """``GET /v1/sessions/{id}``. Result: the session's view."""


@dataclass(frozen=True)
class GetHistory:
    """``GET .../estimates?since=&limit=``. Result: the estimates."""

    since: float | None
    limit: int


@dataclass(frozen=True)
class Emit:
    """Give these estimates to the caller, in order. Result: ``None``."""

    estimates: list[Estimate]


Op = Connect | Send | Recv | Pull | Sleep | GetInfo | GetHistory | Emit
#: The type of :func:`produce`.
Machine = Generator[Op, Any, None]


def produce(ledger: Ledger, session_id: str, timeout: float | None) -> Machine:
    """The operations of one ``Session.stream`` (see the module's doc)."""
    policy = ledger.policy
    outage: Outage | None = None
    while True:
        plan: Plan | None = None
        if outage is not None and ledger.unacked:
            try:
                plan = ledger.plan(last_t_of((yield GetInfo())))
                got = (yield GetHistory(plan.since, plan.recover)) if plan.recover else []
            except Exception as e:
                if not is_transient(e):
                    raise
                outage = yield from _backoff(ledger, outage, e)
                continue
            yield Emit(ledger.recover(plan, got))
        try:
            yield Connect()
        except Exception as e:
            if policy is None or not is_transient(e):
                raise
            outage = yield from _backoff(ledger, outage, e)
            continue
        pipe = ledger.pipeline(resuming=outage is not None)
        if outage is not None and policy is not None and policy.on_resume is not None:
            recovered = plan.recover if plan is not None else 0
            policy.on_resume(ledger.resumed(outage, plan, recovered, time.monotonic()))
        try:
            yield from _connection(ledger, pipe, session_id, timeout)
            return
        except ConnectionLost as e:
            if policy is None:
                raise
            if pipe.answered:
                outage = None  # that outage is over: this one is new
            outage = yield from _backoff(ledger, outage, e)


def _backoff(
    ledger: Ledger, outage: Outage | None, exc: BaseException
) -> Generator[Op, Any, Outage]:
    """Counts a failed attempt and sleeps before the next, or raises the
    final :class:`ConnectionLost`."""
    assert ledger.policy is not None
    if outage is None:
        outage = Outage(ledger.policy, exc, time.monotonic())
    outage.failed(exc)
    delay = outage.next_delay(time.monotonic())
    if delay is None:
        raise ledger.gave_up(outage) from None
    yield Sleep(delay)
    return outage


def _connection(
    ledger: Ledger, pipe: Pipeline, session_id: str, timeout: float | None
) -> Generator[Op, Any, None]:
    """One producer socket, until the input is exhausted and answered."""
    done = False
    broken: ConnectionClosed | None = None
    while True:
        while not done and broken is None and pipe.can_send():
            chunk = ledger.to_resend()
            if not chunk:
                chunk = yield Pull(ledger.batch)
                if not chunk:
                    done = True
                    break
                ledger.retain(chunk)
            text = pipe.frame(chunk)
            try:
                yield Send(text)
            except ConnectionClosed as e:
                pipe.unsend()
                broken = e  # answers already received are still delivered
        if not pipe.pending:
            if broken is not None:
                raise pipe.lost(broken)
            return
        result = pipe.answer((yield from _recv(pipe, session_id, timeout)))
        if isinstance(result, ServerError):
            if ledger.resync_needed(pipe, result):
                raise pipe.stale(result)
            applied = refused = 0
            try:
                while pipe.pending:
                    count = pipe.pending[0][1]
                    r = pipe.answer((yield from _recv(pipe, session_id, timeout)))
                    if isinstance(r, ServerError):
                        refused += 1
                    else:
                        applied += count
            except ConnectionLost:
                pass  # the refusal is the news; not a connection to resume
            err = pipe.refused(result, applied, refused)
            if pipe.pending:
                err.detail = (
                    f"{err.detail}; the connection dropped before the answers to "
                    f"{len(pipe.pending)} later frame(s)"
                )
            raise err
        ledger.ack(result)
        yield Emit(result)


def _recv(pipe: Pipeline, session_id: str, timeout: float | None) -> Generator[Op, Any, Any]:
    try:
        return (yield Recv())
    except ConnectionClosed as e:
        raise pipe.lost(e) from None
    except TimeoutError:
        raise TimeoutError(
            f"no answer from the server within {timeout} s on the stream of session "
            f"{session_id} ({pipe.acked} of {pipe.sent} samples acknowledged)"
        ) from None
