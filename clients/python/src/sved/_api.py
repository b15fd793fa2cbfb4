"""The HTTP API without I/O, shared by the sync and async clients: for each
endpoint, the request to make (:class:`Call`) and how to read its answer;
the WebSocket upgrade's options and error; the session view; the handling
of subscriber frames.

The clients only execute: ``Client._call`` sends a :class:`Call` with
httpx's sync client, ``AsyncClient._call`` with its async client, and both
hand the status and body back to :meth:`Call.result`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar, cast
from urllib.parse import quote

from ._errors import ConnectionLost, ProtocolError, ServerError
from ._models import Matrix, Vector, _rows, _vector
from ._resume import Outage, Resumed, ResumePolicy, is_transient
from ._wire import (
    ControlEvent,
    Estimate,
    Gap,
    Lagged,
    SimulationSpec,
    StateExport,
    auth_headers,
    batch_body,
    close_info,
    describe_close,
    dumps,
    estimate,
    estimate_list,
    estimates_of,
    fields_param,
    is_cbor,
    loads,
    session_path,
    subscription_item,
    ws_url,
)

#: What a ``fields=`` argument may be: names, as an iterable or a
#: comma-separated string (see :data:`sved.FIELDS`); ``None``: every field.
Fields = str | Iterable[str] | None

T = TypeVar("T")

#: Default server URL.
DEFAULT_URL = "http://127.0.0.1:8080"
#: Largest WebSocket message the client accepts (answers to big frames are big).
MAX_MESSAGE = 256 << 20


@dataclass(frozen=True)
class Call(Generic[T]):
    """One HTTP request and the reading of its answer."""

    method: str
    path: str
    parse: Callable[[bytes], T]
    token: str | None = None
    content: str | None = None
    content_type: str = "application/json"
    params: dict[str, Any] | None = None
    headers: dict[str, str] = field(init=False)

    def __post_init__(self) -> None:
        headers = auth_headers(self.token, None)
        if self.content is not None:
            headers["Content-Type"] = self.content_type
        object.__setattr__(self, "headers", headers)

    def result(self, status: int, body: bytes) -> T:
        """The parsed answer, or the :class:`ServerError` of a 4xx/5xx."""
        if status >= 400:
            raise ServerError.from_body(status, body)
        return self.parse(body)


# A cluster's node answers ``503 session_moved`` while a session's lease
# moves to it (another node is letting the session go, in well under a
# second): nothing was applied, so the request is sent again, after these
# delays, for at most ``MOVED_DEADLINE`` seconds.
MOVED_DELAYS = (0.05, 0.1, 0.2, 0.4, 0.8)
MOVED_DEADLINE = 15.0


def moved(status: int, body: bytes) -> bool:
    """Whether an answer is ``503 session_moved`` (sent again)."""
    return status == 503 and b'"session_moved"' in body


def moved_delays() -> Iterable[float]:
    """The waits before each resend of a ``session_moved`` request."""
    waited, k = 0.0, 0
    while waited < MOVED_DEADLINE:
        d = MOVED_DELAYS[min(k, len(MOVED_DELAYS) - 1)]
        yield d
        waited, k = waited + d, k + 1


def _object(what: str) -> Callable[[bytes], dict[str, Any]]:
    def parse(body: bytes) -> dict[str, Any]:
        value = loads(body, what)
        if not isinstance(value, dict):
            raise ProtocolError(f"{what}: expected an object, got {str(value)[:200]}")
        return value

    return parse


def _array(what: str) -> Callable[[bytes], list[Any]]:
    def parse(body: bytes) -> list[Any]:
        value = loads(body, what)
        if not isinstance(value, list):
            raise ProtocolError(f"{what}: expected an array, got {str(value)[:200]}")
        return value

    return parse


def _nothing(body: bytes) -> None:
    return None


def _session(what: str) -> Callable[[bytes], dict[str, Any]]:
    # A session's view; its latest estimate an Estimate.
    parse = _object(what)

    def session(body: bytes) -> dict[str, Any]:
        view = parse(body)
        if isinstance(view.get("latest"), dict):
            view["latest"] = estimate(view["latest"], f"{what}: latest")
        return view

    return session


def health() -> Call[dict[str, Any]]:
    """``GET /healthz``."""
    return Call("GET", "/healthz", _object("healthz"))


def create_session(
    model: Mapping[str, Any],
    label: str | None,
    *,
    diagnostics: bool | None = None,
    state: Mapping[str, Any] | None = None,
    reorder_window: float | None = None,
) -> Call[dict[str, Any]]:
    """``POST /v1/sessions``: the session's view, with its token. ``state``:
    an estimator state (the ``state`` of ``GET .../state``) to continue
    from; ``reorder_window``: seconds a late sample may be behind."""
    body: dict[str, Any] = {"model": dict(model)}
    if label is not None:
        body["label"] = label
    if diagnostics is not None:
        body["diagnostics"] = bool(diagnostics)
    if state is not None:
        body["state"] = dict(state)
    if reorder_window is not None:
        if isinstance(reorder_window, bool):
            raise TypeError("reorder_window must be a number of seconds")
        body["reorder_window"] = float(reorder_window)
    return Call("POST", "/v1/sessions", _session("session"), content=dumps(body))


def import_state(exported: Mapping[str, Any], label: str | None) -> Call[dict[str, Any]]:
    """``POST /v1/sessions`` with an export of ``GET .../state`` (``model``,
    ``state``, ``diagnostics``) as the body: a session that continues it."""
    missing = [key for key in ("model", "state") if key not in exported]
    if missing:
        raise ValueError(
            f"an exported state has model, state and diagnostics (GET .../state); "
            f"missing: {', '.join(missing)}"
        )
    diagnostics = exported.get("diagnostics")
    return create_session(
        exported["model"],
        label,
        diagnostics=None if diagnostics is None else bool(diagnostics),
        state=exported["state"],
    )


def start_simulation(spec: SimulationSpec) -> Call[dict[str, Any]]:
    """``POST /v1/simulations``: the session's view."""
    return Call("POST", "/v1/simulations", _session("session"), content=dumps(spec.body()))


def examples() -> Call[list[dict[str, Any]]]:
    """``GET /v1/examples``: the server's ready models (name, kind,
    description, links)."""
    return cast(Call[list[dict[str, Any]]], Call("GET", "/v1/examples", _array("examples")))


def example(name: str) -> Call[dict[str, Any]]:
    """``GET /v1/examples/{name}``: one ready model, a Model object."""
    return Call("GET", f"/v1/examples/{quote(name, safe='')}", _object("example"))


#: Sessions asked for per page of ``GET /v1/sessions`` (the server's most).
PAGE = 1000


def list_sessions() -> Call[list[dict[str, Any]]]:
    """``GET /v1/sessions``, the first page (the next ones are in its ``Link`` header)."""
    return cast(
        Call[list[dict[str, Any]]],
        Call("GET", "/v1/sessions", _array("sessions"), params={"limit": PAGE}),
    )


def get_session(session_id: str, token: str | None = None) -> Call[dict[str, Any]]:
    """``GET /v1/sessions/{id}`` (the token is needed under ``--read-access token``)."""
    return Call("GET", session_path(session_id), _session("session"), token=token)


def delete_session(session_id: str, token: str | None) -> Call[None]:
    """``DELETE /v1/sessions/{id}``."""
    return Call("DELETE", session_path(session_id), _nothing, token=token)


def history(
    session_id: str,
    since: float | None,
    limit: int | None,
    token: str | None = None,
    *,
    since_seq: int | None = None,
    fields: Fields = None,
) -> Call[list[Estimate]]:
    """``GET /v1/sessions/{id}/estimates?since=&since_seq=&limit=&fields=``;
    a ``since_seq`` the history no longer holds: :class:`HistoryGap` (410)."""
    if since is not None and since_seq is not None:
        raise ValueError("give since (a time) or since_seq (a seq), not both")
    params: dict[str, Any] = {}
    if since is not None:
        params["since"] = repr(float(since))
    if since_seq is not None:
        params["since_seq"] = _seq(since_seq, "since_seq")
    if limit is not None:
        params["limit"] = int(limit)
    chosen = fields_param(fields)
    if chosen is not None:
        params["fields"] = chosen

    def parse(body: bytes) -> list[Estimate]:
        return estimate_list(loads(body, "estimates"), "estimates")

    return Call("GET", session_path(session_id, "/estimates"), parse, token=token, params=params)


def _seq(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{what} must be a seq (an integer >= 0), got {value!r}")
    return value


def post_samples(
    session_id: str,
    token: str | None,
    samples: Iterable[Any],
    ndjson: bool,
    fields: Fields = None,
) -> Call[list[Estimate]]:
    """``POST /v1/sessions/{id}/samples?fields=``: one estimate per sample."""
    content, count, ctype = batch_body(samples, ndjson)
    chosen = fields_param(fields)

    def parse(body: bytes) -> list[Estimate]:
        return estimates_of(loads(body, "samples answer"), count, "samples answer")

    return Call(
        "POST",
        session_path(session_id, "/samples"),
        parse,
        token=token,
        content=content,
        content_type=ctype,
        params={"fields": chosen} if chosen is not None else None,
    )


def stream_query(fields: Fields, encoding: str) -> dict[str, str]:
    """The query of the producer socket: ``fields``, ``encoding``."""
    query: dict[str, str] = {}
    chosen = fields_param(fields)
    if chosen is not None:
        query["fields"] = chosen
    if is_cbor(encoding):
        query["encoding"] = "cbor"
    return query


def recovery_fields(fields: Fields) -> tuple[str | None, bool]:
    """The ``fields`` with which a resumed stream reads back the estimates
    lost in flight (it matches them to its samples by ``t``), and whether
    ``t`` is then to be taken out of them (not asked for)."""
    chosen = fields_param(fields)
    if chosen is None:
        return None, False
    names = chosen.split(",")
    return fields_param(names, need=("t",)), "t" not in names


def without_t(e: Estimate) -> Estimate:
    """``e`` without its ``t`` (see :func:`recovery_fields`)."""
    if "t" not in e:
        return e
    return Estimate((k, v) for k, v in e.items() if k != "t")


def _estimate(what: str) -> Callable[[bytes], Estimate]:
    parse = _object(what)
    return lambda body: estimate(parse(body), what)


def reset_body(
    t: float | None,
    x0: Vector | None,
    p0: Matrix | None,
    p0_inv: Matrix | None,
    probabilities: Vector | None,
) -> dict[str, Any]:
    """The body of ``POST .../reset``: only the fields given (the server
    takes the others from the model, ``t`` from the session's ``last_t``)."""
    body: dict[str, Any] = {}
    if t is not None:
        body["t"] = float(t)
    if x0 is not None:
        body["x0"] = _vector(x0, "x0")
    if p0 is not None:
        body["p0"] = _rows(p0, "p0")
    if p0_inv is not None:
        body["p0_inv"] = _rows(p0_inv, "p0_inv")
    if probabilities is not None:
        body["probabilities"] = _vector(probabilities, "probabilities")
    return body


def reset(session_id: str, token: str | None, body: Mapping[str, Any]) -> Call[Estimate]:
    """``POST /v1/sessions/{id}/reset``: the Estimate of the restarted set."""
    return Call(
        "POST",
        session_path(session_id, "/reset"),
        _estimate("reset answer"),
        token=token,
        content=dumps(dict(body)),
    )


def set_model(
    session_id: str, token: str | None, model: Mapping[str, Any], reset: bool
) -> Call[dict[str, Any]]:
    """``PUT /v1/sessions/{id}/model?reset=``: the session's view (its
    ``latest`` the estimate as the estimator now stands)."""
    return Call(
        "PUT",
        session_path(session_id, "/model"),
        _session("session"),
        token=token,
        content=dumps(dict(model)),
        params={"reset": "true"} if reset else None,
    )


def get_state(session_id: str, token: str | None) -> Call[StateExport]:
    """``GET /v1/sessions/{id}/state``: ``{"model", "state", "diagnostics"}``."""

    def parse(body: bytes) -> StateExport:
        value = _object("state export")(body)
        if not {"model", "state", "diagnostics"} <= value.keys():
            raise ProtocolError(f"state export: no model, state, diagnostics: {sorted(value)}")
        return cast(StateExport, value)

    return Call("GET", session_path(session_id, "/state"), parse, token=token)


def predict(session_id: str, t: float, token: str | None) -> Call[Estimate]:
    """``GET /v1/sessions/{id}/predict?t=``: the Estimate at ``t``, nothing changed."""
    return Call(
        "GET",
        session_path(session_id, "/predict"),
        _estimate("prediction"),
        token=token,
        params={"t": repr(float(t))},
    )


@dataclass(frozen=True)
class Upgrade:
    """A WebSocket upgrade: URL and headers (``websockets.connect`` options)."""

    url: str
    headers: dict[str, str]

    @staticmethod
    def of(
        base: str,
        path: str,
        token: str | None,
        api_key: str | None,
        query: Mapping[str, str] | None = None,
    ) -> Upgrade:
        return Upgrade(ws_url(base, path, query), auth_headers(token, api_key))

    @staticmethod
    def refused(status: int, body: bytes | bytearray | None) -> ServerError:
        """The :class:`ServerError` of a refused upgrade (websockets' ``InvalidStatus``)."""
        return ServerError.from_body(status, bytes(body or b""))


def target_of(session: Any, token: str | None) -> tuple[str, str | None]:
    """(id, token) of a ``delete`` argument: a session handle (its token
    unless one is given) or an id."""
    if isinstance(session, str):
        return session, token
    return str(session.id), token if token is not None else session.token


class SessionView:
    """The attributes of a session handle (sync or async)."""

    def __init__(self, view: Mapping[str, Any], token: str | None) -> None:
        self.id: str = str(view["id"])
        self.token = token
        self.kind: str = str(view.get("kind", ""))
        self.created_at: str | None = view.get("created_at")
        self.label: str | None = view.get("label")
        self.data: dict[str, Any] = {k: v for k, v in view.items() if k != "token"}

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(id={self.id!r}, kind={self.kind!r}, "
            f"token={'***' if self.token else None})"
        )


#: Seconds a re-opened subscriber socket must stay up (unless it delivers a
#: frame before) for the outage that it ended to be over: a socket that is
#: accepted and dropped at once counts as a failed attempt of the same outage.
SETTLED = 1.0


class SubscriptionState:
    """A subscription without I/O: counting and interpretation of its
    frames, where a new socket resumes (``since_seq``, ``epoch``), and the
    outages of a resumable one."""

    def __init__(
        self,
        session_id: str,
        on_lagged: Callable[[int], object] | None,
        on_event: Callable[[ControlEvent], object] | None = None,
        on_gap: Callable[[Gap], object] | None = None,
        *,
        since_seq: int | None = None,
        epoch: str | None = None,
        fields: Fields = None,
        encoding: str = "json",
        policy: ResumePolicy | None = None,
    ) -> None:
        self._session_id = session_id
        self._on_lagged = on_lagged
        self._on_event = on_event
        self._on_gap = on_gap
        self._closed = False
        # A subscription reads the seq of every estimate (it is how it
        # resumes), and revises where there is one (to apply revisions).
        self._fields = fields_param(fields, need=("seq", "revises"))
        self._cbor = is_cbor(encoding)
        if epoch is not None and not isinstance(epoch, str):
            raise TypeError(f"epoch must be a string, got {epoch!r}")
        self.policy = policy
        #: The seq of the last estimate delivered (before the first: the
        #: ``since_seq`` the subscription started after, if any).
        self.last_seq: int | None = None if since_seq is None else _seq(since_seq, "since_seq")
        #: The epoch of those seqs (the session's ``epoch``).
        self.epoch: str | None = epoch
        self.received = 0
        self.missed = 0
        self.events = 0
        self.gaps = 0
        self.reconnects = 0
        self.duplicates = 0
        self._outage: Outage | None = None
        self._opened_at = 0.0
        self._heard = False

    @property
    def resumable(self) -> bool:
        """Whether a lost socket is reopened (a :class:`ResumePolicy`)."""
        return self.policy is not None

    def needs_info(self) -> bool:
        """Whether the first socket needs the session's view first: a
        resumable subscription starts after the session's seq, and resumes
        with its epoch."""
        return self.policy is not None and (self.last_seq is None or self.epoch is None)

    def start(self, info: Mapping[str, Any]) -> None:
        """The session's view before the first socket: its epoch (unless one
        was given) and, with no ``since_seq``, its seq, to start after."""
        epoch = info.get("epoch")
        if self.epoch is None and isinstance(epoch, str):
            self.epoch = epoch
        seq = info.get("seq")
        if self.last_seq is None and isinstance(seq, int) and not isinstance(seq, bool):
            self.last_seq = seq

    def reopen(self, info: Mapping[str, Any]) -> None:
        """The session's view before a new socket. An epoch other than the
        one of the seqs delivered means that the session's history was lost:
        its seqs are not those, and the subscription starts over from
        what the history holds (a :class:`Gap` first, if it no longer
        holds seq 1)."""
        epoch = info.get("epoch")
        if not isinstance(epoch, str):
            return
        if self.epoch is not None and epoch != self.epoch and self.last_seq is not None:
            self.last_seq = 0
        self.epoch = epoch

    def query(self) -> dict[str, str]:
        """The query of the next socket: ``since_seq`` and ``epoch`` (after
        the last estimate delivered), ``fields``, ``encoding``."""
        q: dict[str, str] = {}
        if self.last_seq is not None:
            q["since_seq"] = str(self.last_seq)
            if self.epoch is not None:
                q["epoch"] = self.epoch
        if self._fields is not None:
            q["fields"] = self._fields
        if self._cbor:
            q["encoding"] = "cbor"
        return q

    def opened(self, *, again: bool) -> None:
        """A socket is open (``again``: not the first)."""
        self._opened_at = time.monotonic()
        self._heard = False
        if again:
            self.reconnects += 1

    def resumed(self) -> None:
        """A lost socket was reopened: the policy's ``on_resume`` is told."""
        outage = self._outage
        self.opened(again=True)
        if outage is not None and self.policy is not None and self.policy.on_resume is not None:
            self.policy.on_resume(
                Resumed(
                    attempts=outage.attempts,
                    downtime=time.monotonic() - outage.started,
                    last_t=None,
                    recovered=0,
                    resent=0,
                    index=self.received,
                    cause=outage.cause,
                )
            )

    def frame(self, data: str | bytes) -> tuple[bool, Estimate | Lagged | ControlEvent]:
        """(deliver it?, item) of one frame: a lagged notice goes to the
        ``on_lagged`` callback when there is one, a gap to ``on_gap`` (else
        to ``on_lagged``), a control event to ``on_event``, and is then not
        delivered; an estimate whose seq was delivered already is not
        delivered again."""
        item = subscription_item(data, self._cbor)
        self._heard = True
        self._outage = None
        if isinstance(item, Gap):
            self.missed += item.missed
            self.gaps += 1
            self.last_seq = item.next - 1
            if item.epoch is not None:
                self.epoch = item.epoch
            if self._on_gap is not None:
                self._on_gap(item)
                return False, item
            if self._on_lagged is not None:
                self._on_lagged(item.missed)
                return False, item
        elif isinstance(item, Lagged):
            self.missed += item.missed
            if self._on_lagged is not None:
                self._on_lagged(item.missed)
                return False, item
        elif isinstance(item, ControlEvent):
            self.events += 1
            if self._on_event is not None:
                self._on_event(item)
                return False, item
        else:
            seq = item.get("seq")
            if isinstance(seq, int) and not isinstance(seq, bool):
                if self.last_seq is not None and seq <= self.last_seq:
                    self.duplicates += 1
                    return False, item
                self.last_seq = seq
            self.received += 1
        return True, item

    def ended(self, exc: BaseException) -> ConnectionLost | None:
        """The socket closed (websockets' ``ConnectionClosed``): ``None`` if
        normally (the session was deleted: iteration ends), else the error
        (a resumable subscription then reopens: see :meth:`next_delay`)."""
        code, reason = close_info(exc)
        if code == 1000:
            self._closed = True
            return None
        lost = ConnectionLost(
            f"subscription to session {self._session_id} lost "
            f"({describe_close(code, reason)}) after {self.received} estimates",
            close_code=code,
            close_reason=reason,
        )
        if self.policy is None:
            self._closed = True
            return lost
        now = time.monotonic()
        if self._outage is not None and (self._heard or now - self._opened_at >= SETTLED):
            self._outage = None
        if self._outage is None:
            self._outage = Outage(self.policy, lost, now)
        return lost

    def next_delay(self) -> float:
        """Seconds to wait before the next attempt to reopen, or the final
        :class:`ConnectionLost` when the policy is exhausted."""
        outage = self._outage
        assert outage is not None and self.policy is not None
        delay = outage.next_delay(time.monotonic())
        if delay is None:
            self._closed = True
            cause = outage.cause
            raise ConnectionLost(
                f"subscription to session {self._session_id} lost and not resumed after "
                f"{outage.attempts} attempt(s) (policy: max_attempts={self.policy.max_attempts}, "
                f"deadline={self.policy.deadline} s); last error: {outage.last_error}; "
                f"first: {cause}; {self.received} estimates received, the last seq "
                f"{self.last_seq}",
                close_code=cause.close_code if isinstance(cause, ConnectionLost) else None,
                close_reason=cause.close_reason if isinstance(cause, ConnectionLost) else "",
            ) from None
        return delay

    def attempt_failed(self, exc: Exception) -> None:
        """An attempt to reopen failed: raises ``exc`` unless it may go away
        by trying again."""
        if not is_transient(exc) or self._outage is None:
            self._closed = True
            raise exc
        self._outage.failed(exc)

    def timed_out(self, timeout: float | None) -> TimeoutError:
        return TimeoutError(f"no estimate from session {self._session_id} within {timeout} s")
