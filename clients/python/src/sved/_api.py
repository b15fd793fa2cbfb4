"""The HTTP API without I/O, shared by the sync and async clients: for each
endpoint, the request to make (:class:`Call`) and how to read its answer;
the WebSocket upgrade's options and error; the session view; the handling
of subscriber frames.

The clients only execute: ``Client._call`` sends a :class:`Call` with
httpx's sync client, ``AsyncClient._call`` with its async client, and both
hand the status and body back to :meth:`Call.result`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar, cast
from urllib.parse import quote

from ._errors import ConnectionLost, ProtocolError, ServerError
from ._models import Matrix, Vector, _rows, _vector
from ._wire import (
    ControlEvent,
    Estimate,
    Lagged,
    SimulationSpec,
    StateExport,
    auth_headers,
    batch_body,
    close_info,
    describe_close,
    dumps,
    estimates_of,
    loads,
    session_path,
    subscription_item,
    ws_url,
)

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


def health() -> Call[dict[str, Any]]:
    """``GET /healthz``."""
    return Call("GET", "/healthz", _object("healthz"))


def create_session(
    model: Mapping[str, Any],
    label: str | None,
    *,
    diagnostics: bool | None = None,
    state: Mapping[str, Any] | None = None,
) -> Call[dict[str, Any]]:
    """``POST /v1/sessions``: the session's view, with its token. ``state``:
    an estimator state (the ``state`` of ``GET .../state``) to continue from."""
    body: dict[str, Any] = {"model": dict(model)}
    if label is not None:
        body["label"] = label
    if diagnostics is not None:
        body["diagnostics"] = bool(diagnostics)
    if state is not None:
        body["state"] = dict(state)
    return Call("POST", "/v1/sessions", _object("session"), content=dumps(body))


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
    return Call("POST", "/v1/simulations", _object("session"), content=dumps(spec.body()))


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
    return Call("GET", session_path(session_id), _object("session"), token=token)


def delete_session(session_id: str, token: str | None) -> Call[None]:
    """``DELETE /v1/sessions/{id}``."""
    return Call("DELETE", session_path(session_id), _nothing, token=token)


def history(
    session_id: str, since: float | None, limit: int | None, token: str | None = None
) -> Call[list[Estimate]]:
    """``GET /v1/sessions/{id}/estimates?since=&limit=``."""
    params: dict[str, Any] = {}
    if since is not None:
        params["since"] = repr(float(since))
    if limit is not None:
        params["limit"] = int(limit)
    parse = cast(Callable[[bytes], list[Estimate]], _array("estimates"))
    return Call("GET", session_path(session_id, "/estimates"), parse, token=token, params=params)


def post_samples(
    session_id: str, token: str | None, samples: Iterable[Any], ndjson: bool
) -> Call[list[Estimate]]:
    """``POST /v1/sessions/{id}/samples``: one estimate per sample."""
    content, count, ctype = batch_body(samples, ndjson)

    def parse(body: bytes) -> list[Estimate]:
        return estimates_of(loads(body, "samples answer"), count, "samples answer")

    return Call(
        "POST",
        session_path(session_id, "/samples"),
        parse,
        token=token,
        content=content,
        content_type=ctype,
    )


def _estimate(what: str) -> Callable[[bytes], Estimate]:
    return _object(what)  # an Estimate is a dict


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
        _object("session"),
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
    def of(base: str, path: str, token: str | None, api_key: str | None) -> Upgrade:
        return Upgrade(ws_url(base, path), auth_headers(token, api_key))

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


class SubscriptionState:
    """Counting and interpretation of a subscriber socket's frames and end."""

    def __init__(
        self,
        session_id: str,
        on_lagged: Callable[[int], object] | None,
        on_event: Callable[[ControlEvent], object] | None = None,
    ) -> None:
        self._session_id = session_id
        self._on_lagged = on_lagged
        self._on_event = on_event
        self._closed = False
        self.received = 0
        self.missed = 0
        self.events = 0

    def frame(self, text: str | bytes) -> tuple[bool, Estimate | Lagged | ControlEvent]:
        """(deliver it?, item) of one frame: a lagged notice goes to the
        ``on_lagged`` callback when there is one, a control event to the
        ``on_event`` callback, and is then not delivered."""
        item = subscription_item(text)
        if isinstance(item, Lagged):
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
            self.received += 1
        return True, item

    def ended(self, exc: BaseException) -> ConnectionLost | None:
        """The socket closed (websockets' ``ConnectionClosed``): ``None`` if
        normally (the session was deleted: iteration ends), else the error."""
        self._closed = True
        code, reason = close_info(exc)
        if code == 1000:
            return None
        return ConnectionLost(
            f"subscription to session {self._session_id} lost "
            f"({describe_close(code, reason)}) after {self.received} estimates",
            close_code=code,
            close_reason=reason,
        )

    def timed_out(self, timeout: float | None) -> TimeoutError:
        return TimeoutError(f"no estimate from session {self._session_id} within {timeout} s")
