"""Resumption of a producer stream after a lost connection, without I/O.

Shared by the sync and asyncio clients, which do the sockets, the HTTP
requests and the sleeping; this module decides everything else:

- :class:`ResumePolicy`: how long and how often to try again (public).
- :class:`Outage`: the attempts of one outage against the policy (backoff).
- :class:`Ledger`: the samples taken from the input but not yet
  acknowledged, kept so that they can be re-sent; given the session's
  ``last_t`` after a reconnection, which of them the server had applied
  (their estimates are fetched from the history) and which to re-send.

How the caller gets every estimate exactly once: an estimate is yielded only
when it is acknowledged (received), and the ledger then forgets its sample.
After a reconnection, ``GET /v1/sessions/{id}`` gives ``last_t``; the
unacknowledged samples with ``t <= last_t`` were applied by the server (it
applies in order and answers only once durable) but their answers were lost:
their estimates are read back from ``GET .../estimates?since=..&limit=k`` and
checked sample by sample (``t`` for ``t``). The others are re-sent. To make
sure the history still holds them, a resumable stream keeps at most
``ResumePolicy.history`` samples unacknowledged (the server's ``--history``,
256 by default). The design assumes this stream is the session's only
producer while it runs.
"""

from __future__ import annotations

import asyncio
import math
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from itertools import islice
from typing import Any

import httpx
from websockets.exceptions import WebSocketException

from ._errors import ConnectionLost, ProtocolError, ServerError
from ._wire import Estimate, Pipeline, Sample, estimate

__all__ = ["ResumePolicy", "Resumed"]


@dataclass(frozen=True)
class Resumed:
    """What a resumption did; passed to ``ResumePolicy.on_resume``.

    Attributes:
        attempts: Connection attempts this outage took (1 = the first worked).
        downtime: Seconds from the loss to the new stream.
        last_t: The session's ``last_t`` as the server reported it.
        recovered: Estimates fetched from the history (samples the server had
            applied whose answers were lost in flight).
        resent: Samples re-sent on the new socket (sent before, never applied).
        index: Input index of the first sample whose estimate was not yet
            yielded when the new stream started.
        cause: The error that ended the previous connection.
    """

    attempts: int
    downtime: float
    last_t: float | None
    recovered: int
    resent: int
    index: int
    cause: BaseException


@dataclass(frozen=True)
class ResumePolicy:
    """How :meth:`Session.stream` resumes after a lost connection (``resume=``).

    On a lost socket (the server restarted, the network dropped) the stream
    reconnects, asks the session for ``last_t``, fetches from the history the
    estimates of samples that were applied but not answered, re-sends the
    rest and carries on: the caller gets every estimate exactly once, in
    order. One outage is given up after ``max_attempts`` failed connection
    attempts or ``deadline`` seconds, whichever comes first; then the stream
    raises :class:`ConnectionLost` as without a policy. An outage ends with
    the first answer on a new socket (the counts start again at the next one).

    Args:
        max_attempts: Connection attempts per outage (>= 1).
        deadline: Seconds per outage, from the loss (> 0).
        initial_delay: Seconds before the first attempt; the delay is
            multiplied by ``multiplier`` after each failed attempt...
        multiplier: ... (>= 1) ...
        max_delay: ... up to this many seconds.
        history: The most samples kept unacknowledged (in flight), so that
            the estimates of samples applied by the server whose answers were
            lost are still in its bounded history: set it to at most the
            server's ``--history`` (default 256). ``batch`` must not exceed it.
        on_resume: Called with a :class:`Resumed` after each resumption (for
            logging).
    """

    max_attempts: int = 20
    deadline: float = 60.0
    initial_delay: float = 0.05
    multiplier: float = 2.0
    max_delay: float = 2.0
    history: int = 256
    on_resume: Callable[[Resumed], object] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.max_attempts, int) or self.max_attempts < 1:
            raise ValueError(f"max_attempts must be a positive integer, got {self.max_attempts!r}")
        if not self.deadline > 0:
            raise ValueError(f"deadline must be positive, got {self.deadline!r}")
        if not (self.initial_delay >= 0 and self.max_delay >= 0):
            raise ValueError("initial_delay and max_delay must not be negative")
        if not self.multiplier >= 1:
            raise ValueError(f"multiplier must be at least 1, got {self.multiplier!r}")
        if not isinstance(self.history, int) or self.history < 1:
            raise ValueError(f"history must be a positive integer, got {self.history!r}")

    def delay(self, attempt: int) -> float:
        """Seconds to wait before attempt number ``attempt`` (from 1)."""
        d = self.initial_delay * self.multiplier ** min(attempt - 1, 64)
        return float(min(d, self.max_delay))


def policy_of(resume: bool | ResumePolicy | None) -> ResumePolicy | None:
    """The policy of a ``resume=`` argument (``True``: the defaults)."""
    if resume is None or resume is False:
        return None
    if resume is True:
        return ResumePolicy()
    if isinstance(resume, ResumePolicy):
        return resume
    raise TypeError(f"resume must be a bool or a ResumePolicy, got {type(resume).__name__}")


def is_transient(exc: BaseException) -> bool:
    """Whether a failure to reach the server may go away by trying again: a
    refused or dropped connection, a timeout, a failed handshake, or a 502,
    503 or 504 answer (a server or proxy starting or stopping)."""
    if isinstance(exc, ServerError):
        return exc.status in (502, 503, 504)
    return isinstance(
        exc,
        (OSError, asyncio.TimeoutError, httpx.TransportError, WebSocketException),
    )


class Outage:
    """The attempts to get a stream back, counted against a policy."""

    def __init__(self, policy: ResumePolicy, cause: BaseException, now: float) -> None:
        self.policy = policy
        self.cause = cause
        self.started = now
        self.attempts = 0
        self.last_error: BaseException = cause

    def next_delay(self, now: float) -> float | None:
        """Seconds to wait before the next attempt, or ``None`` when the
        policy is exhausted. Counts the attempt."""
        if self.attempts >= self.policy.max_attempts:
            return None
        left = self.started + self.policy.deadline - now
        if left <= 0:
            return None
        self.attempts += 1
        return min(self.policy.delay(self.attempts), left)

    def failed(self, exc: BaseException) -> None:
        """Records why an attempt failed."""
        self.last_error = exc


@dataclass(frozen=True)
class Plan:
    """What to do after a reconnection, given the session's ``last_t``."""

    last_t: float | None
    #: Samples at the head of the ledger applied by the server (answers lost).
    recover: int
    #: ``since`` for the history request (``t`` just below the first of them).
    since: float | None


def _t(sample: Sample) -> float | None:
    t = sample.get("t")
    if isinstance(t, bool):
        return None
    try:
        f = float(t)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def last_t_of(info: Any) -> float | None:
    """The ``last_t`` of a ``GET /v1/sessions/{id}`` answer."""
    if not isinstance(info, dict):
        raise ProtocolError(f"session: expected an object, got {str(info)[:200]}")
    last_t = info.get("last_t")
    if last_t is None:
        return None
    if isinstance(last_t, (int, float)) and not isinstance(last_t, bool):
        return float(last_t)
    raise ProtocolError(f"session: expected last_t to be a number or null, got {last_t!r}")


class Ledger:
    """The samples of a stream taken from the input and not yet acknowledged,
    in order, and the count of estimates yielded."""

    def __init__(
        self, batch: int, max_in_flight: int, policy: ResumePolicy | None, *, cbor: bool = False
    ) -> None:
        if policy is not None and batch > policy.history:
            raise ValueError(
                f"batch ({batch}) must not exceed the resume policy's history "
                f"({policy.history}): estimates lost in flight must still be in the server's "
                "history"
            )
        self.batch = batch
        self.max_in_flight = max_in_flight
        self.policy = policy
        #: Frames are CBOR both ways.
        self.cbor = cbor
        self.unacked: deque[Sample] = deque()
        #: Estimates yielded so far: the input index of ``unacked[0]``.
        self.acked = 0
        #: ``t`` of the last acknowledged sample.
        self.last_acked_t: float | None = None
        #: How many samples at the tail of ``unacked`` are to be (re-)sent.
        self.unsent = 0

    @property
    def taken(self) -> int:
        """Samples taken from the input so far."""
        return self.acked + len(self.unacked)

    def pipeline(self, resuming: bool) -> Pipeline:
        """The accounting of a new connection: indices continue from the
        first unacknowledged sample; a resumed stream sends one frame alone
        first (a probe, see :meth:`resync_needed`)."""
        pipe = Pipeline(self.batch, self.max_in_flight, start=self.acked, cbor=self.cbor)
        if self.policy is not None:
            pipe.max_unacked = self.policy.history
        pipe.probe = resuming
        return pipe

    def to_resend(self) -> list[Sample]:
        """The next frame of samples to re-send (up to ``batch``), if any."""
        n = min(self.unsent, self.batch)
        if not n:
            return []
        start = len(self.unacked) - self.unsent
        self.unsent -= n
        return list(islice(self.unacked, start, start + n))

    def retain(self, samples: Sequence[Sample]) -> None:
        """Keeps new samples from the input until they are acknowledged."""
        self.unacked.extend(samples)

    def ack(self, estimates: Sequence[Mapping[str, Any]]) -> None:
        """The oldest ``len(estimates)`` samples were answered."""
        n = len(estimates)
        if n:
            for _ in range(n - 1):
                self.unacked.popleft()
            self.last_acked_t = _t(self.unacked.popleft())
            self.acked += n

    def plan(self, last_t: float | None) -> Plan:
        """Given the session's ``last_t`` after a reconnection: how many of
        the unacknowledged samples the server applied (the leading ones,
        strictly increasing, with ``t <= last_t``, as the server applies them).

        Raises :class:`ConnectionLost` if ``last_t`` is older than the last
        acknowledged sample (the session lost acknowledged samples, or it is
        not the same session)."""
        if self.last_acked_t is not None and (last_t is None or last_t < self.last_acked_t):
            raise self._unresumable(
                f"the session's last_t ({last_t}) is before the last acknowledged sample "
                f"(t = {self.last_acked_t})"
            )
        k = 0
        prev = self.last_acked_t
        if last_t is not None:
            for s in self.unacked:
                t = _t(s)
                if t is None or t > last_t or (prev is not None and t <= prev):
                    break
                prev = t
                k += 1
        since = None
        if k:
            first = _t(self.unacked[0])
            assert first is not None
            since = math.nextafter(first, -math.inf)
        return Plan(last_t, k, since)

    def recover(self, plan: Plan, history: Sequence[Mapping[str, Any]]) -> list[Estimate]:
        """Checks the history answer against the applied samples and
        acknowledges them; the rest are queued for re-sending. Returns the
        estimates to yield.

        Raises :class:`ConnectionLost` if the history no longer holds them."""
        k = plan.recover
        got = [estimate(e, "history") for e in history[:k]]
        want = [_t(s) for s in islice(self.unacked, 0, k)]
        have = [_t_of_estimate(e) for e in got]
        if have != want:
            raise self._unresumable(
                f"{k} sample(s) from index {self.acked} were applied (last_t = {plan.last_t}) "
                f"but the history holds {len(got)} of their estimates (t {have[:3]}...): "
                "lost from the server's bounded history (lower ResumePolicy.history to at "
                "most the server's --history), or another producer wrote to the session"
            )
        self.ack(got)
        self.unsent = len(self.unacked)
        return got

    def resync_needed(self, pipe: Pipeline, err: ServerError) -> bool:
        """Whether a refused frame means the plan was stale rather than the
        input bad: the probe of a resumed stream refused as ``stale_sample``
        (a frame of the old connection was applied after ``last_t`` was read).
        The stream then resumes again."""
        return self.policy is not None and pipe.probe and err.code == "stale_sample"

    def resumed(self, outage: Outage, plan: Plan | None, recovered: int, now: float) -> Resumed:
        """The event of a successful resumption."""
        return Resumed(
            attempts=outage.attempts,
            downtime=now - outage.started,
            last_t=plan.last_t if plan is not None else None,
            recovered=recovered,
            resent=self.unsent,
            index=self.acked,
            cause=outage.cause,
        )

    def gave_up(self, outage: Outage) -> ConnectionLost:
        """The :class:`ConnectionLost` of an exhausted policy."""
        cause = outage.cause
        return ConnectionLost(
            f"WebSocket stream lost and not resumed after {outage.attempts} attempt(s) "
            f"(policy: {self._limits()}); last error: {outage.last_error}; first: {cause}; "
            f"{self._acked_text()}",
            last_acknowledged=self.acked - 1 if self.acked else None,
            sent=self.taken,
            close_code=cause.close_code if isinstance(cause, ConnectionLost) else None,
            close_reason=cause.close_reason if isinstance(cause, ConnectionLost) else "",
        )

    def _limits(self) -> str:
        p = self.policy
        assert p is not None
        return f"max_attempts={p.max_attempts}, deadline={p.deadline} s"

    def _acked_text(self) -> str:
        if self.acked:
            ack = f"last acknowledged sample index {self.acked - 1} ({self.acked} yielded)"
        else:
            ack = "no sample acknowledged"
        return f"{ack}; {len(self.unacked)} sample(s) sent but not acknowledged"

    def _unresumable(self, why: str) -> ConnectionLost:
        return ConnectionLost(
            f"WebSocket stream lost and cannot be resumed: {why}; {self._acked_text()}",
            last_acknowledged=self.acked - 1 if self.acked else None,
            sent=self.taken,
        )


def _t_of_estimate(e: Mapping[str, Any]) -> float | None:
    t = e.get("t")
    if isinstance(t, (int, float)) and not isinstance(t, bool):
        return float(t)
    return None
