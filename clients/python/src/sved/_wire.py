"""Wire helpers shared by the sync and async clients: JSON encoding of
samples, parsing of answers and frames, JSON-lines files, URLs, request
bodies, and the accounting of a pipelined stream."""

from __future__ import annotations

import json
import math
import os
from collections import deque
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeAlias, TypedDict, Union, cast, final
from urllib.parse import quote, urlencode, urlsplit, urlunsplit

import cbor2

from ._errors import ConnectionLost, ProtocolError, ServerError, error

__all__ = [
    "Estimate",
    "Sample",
    "Lagged",
    "Gap",
    "ControlEvent",
    "FIELDS",
    "Diagnostics",
    "diagnostics_of",
    "StateExport",
    "HtsIdentification",
    "ParametricIdentification",
    "Identification",
    "identification_of",
    "SimulationInput",
    "read_samples",
    "dumps",
]

#: The top-level fields of an Estimate, in the server's order: what
#: ``fields=`` may choose from (``seq`` and ``revises`` first).
FIELDS: tuple[str, ...] = (
    "seq",
    "revises",
    "t",
    "centre",
    "p",
    "rho",
    "shape",
    "bounds",
    "semi_axes",
    "axes",
    "volume",
    "realizable",
    "verifiable",
    "identification",
    "gated",
    "diagnostics",
    "truth",
)


class Estimate(dict[str, Any]):
    """One Estimate object (docs/estimator.md section 6): the server's JSON
    (or CBOR) object as a ``dict``, its fields also readable as attributes.

    ``seq`` (1, 2, ... gapless per session) comes first; a revised estimate
    (a late sample came within the session's ``reorder_window``) carries
    ``revises``, the seq of the estimate it replaces (same ``t``). Then
    ``t``, ``centre``, ``p``, ``rho``, ``shape``, ``bounds``, ``semi_axes``,
    ``axes``, ``volume``, ``realizable``, ``verifiable``, and where they
    apply ``identification`` (an HTS's or a parametric model's: see
    :func:`identification_of`), ``gated`` (a model with a ``gate``),
    ``diagnostics`` (a session created with ``diagnostics=True``: see
    :func:`diagnostics_of`) and ``truth`` (simulations: the true state).

    A request with ``fields=`` gets only those fields: every attribute of a
    field that is absent is ``None`` (``e["rho"]`` still raises ``KeyError``).
    It is a plain ``dict`` otherwise: it compares equal to the dict of the
    same items, and ``json.dumps`` takes it as is.
    """

    __slots__ = ()

    @property
    def seq(self) -> int | None:
        """The estimate's number in its session (1, 2, ...)."""
        return self.get("seq")

    @property
    def revises(self) -> int | None:
        """The seq of the estimate this one replaces, or ``None`` (not a revision)."""
        return self.get("revises")

    @property
    def t(self) -> float | None:
        """The sample time, s."""
        return self.get("t")

    @property
    def centre(self) -> list[float] | None:
        """The centre of the set (``None`` when unbounded)."""
        return self.get("centre")

    @property
    def p(self) -> list[list[float]] | None:
        return self.get("p")

    @property
    def rho(self) -> float | None:
        return self.get("rho")

    @property
    def shape(self) -> list[list[float]] | None:
        return self.get("shape")

    @property
    def bounds(self) -> list[list[float]] | None:
        """Per state, ``[lo, hi]``."""
        return self.get("bounds")

    @property
    def semi_axes(self) -> list[float] | None:
        return self.get("semi_axes")

    @property
    def axes(self) -> list[list[float]] | None:
        return self.get("axes")

    @property
    def volume(self) -> float | None:
        return self.get("volume")

    @property
    def realizable(self) -> bool | None:
        return self.get("realizable")

    @property
    def verifiable(self) -> bool | None:
        return self.get("verifiable")

    @property
    def identification(self) -> dict[str, Any] | None:
        """The raw identification outputs; typed: :func:`identification_of`."""
        return self.get("identification")

    @property
    def gated(self) -> bool | None:
        return self.get("gated")

    @property
    def diagnostics(self) -> dict[str, Any] | None:
        """The raw diagnostics; typed: :func:`diagnostics_of`."""
        return self.get("diagnostics")

    @property
    def truth(self) -> list[float] | None:
        return self.get("truth")

    def without(self, *names: str) -> dict[str, Any]:
        """A plain dict of this estimate's fields but ``names``
        (``e.without("seq", "revises")`` compares estimates of two sessions)."""
        return {k: v for k, v in self.items() if k not in names}


def estimate(value: Any, what: str = "estimate") -> Estimate:
    """A parsed Estimate object as an :class:`Estimate` (or :class:`ProtocolError`)."""
    if isinstance(value, Estimate):
        return value
    if not isinstance(value, dict):
        raise ProtocolError(f"{what}: expected an estimate object, got {str(value)[:200]}")
    return Estimate(value)


@final
class Diagnostics(TypedDict):
    """What one sample told the estimator: an estimate's ``diagnostics``,
    in sessions created with ``diagnostics=True``."""

    #: y - C xhat(t_j-), one per output of the model (the default sensor's,
    #: then each named sensor's); ``None`` where the output was missing.
    innovation: list[float | None]
    #: The drop of rho the measurement causes alone; ``None`` without a
    #: measurement (or for a set that escaped).
    energy: float | None
    #: d + rho(t_j-), the budget left before the sample.
    budget: float | None
    #: ``energy / budget``, >= 0; ``None`` without either. The outlier gate
    #: (a model's ``gate``) refuses a measurement whose share passes its
    #: ``budget_share``.
    budget_share: float | None
    #: Each MMAE filter's log-likelihood of the measurement; ``None``
    #: without identification or without a measurement.
    log_likelihoods: list[float] | None


def diagnostics_of(estimate: Mapping[str, Any]) -> Diagnostics | None:
    """An estimate's ``diagnostics``, typed, or ``None`` when it has none
    (a session created without ``diagnostics=True``).

    Raises:
        ProtocolError: ``diagnostics`` is not an object with the fields of
            :class:`Diagnostics`.
    """
    diag = estimate.get("diagnostics")
    if diag is None:
        return None
    if not isinstance(diag, dict) or not Diagnostics.__required_keys__ <= diag.keys():
        raise ProtocolError(f"diagnostics: not the expected object: {str(diag)[:200]}")
    return cast(Diagnostics, diag)


class StateExport(TypedDict):
    """``GET /v1/sessions/{id}/state``: the session's model, its
    estimator's state (opaque: hand it back whole; numbers that are not
    finite travel as ``"NaN"``, ``"inf"``, ``"-inf"``) and whether its
    estimates carry diagnostics. What :meth:`Client.import_state` (or
    ``create_session(model, state=...)``) and ``sved replay --state``
    continue from."""

    model: dict[str, Any]
    state: dict[str, Any]
    diagnostics: bool


@final
class HtsIdentification(TypedDict):
    """The identification outputs of an HTS estimate (rider masses)."""

    #: Posterior probability of each mass of the grid.
    probabilities: list[float]
    mass_mean: float
    mass_std: float
    #: Identified interval of masses, kg.
    mass_interval: list[float]
    #: Nominal alpha and beta for the next interval, and their norm bounds.
    alpha: float
    beta: float
    k_alpha: float
    k_beta: float
    #: MMAE mixture mean and covariance.
    mmae_centre: list[float]
    mmae_p: list[list[float]]


@final
class ParametricIdentification(TypedDict):
    """The identification outputs of a parametric model's estimate (theta)."""

    #: Posterior probability of each grid point.
    probabilities: list[float]
    parameter_mean: float
    parameter_std: float
    #: Identified interval of theta.
    parameter_interval: list[float]
    #: Each term's coefficient c_k and half-width h_k (a_terms first, then b2_terms).
    coefficients: list[float]
    half_widths: list[float]
    #: MMAE mixture mean and covariance.
    mmae_centre: list[float]
    mmae_p: list[list[float]]


#: Either shape; tell them apart by ``"mass_interval" in i`` or
#: ``"parameter_interval" in i``.
Identification: TypeAlias = HtsIdentification | ParametricIdentification

_SHAPES: tuple[tuple[str, frozenset[str]], ...] = (
    ("hts", HtsIdentification.__required_keys__),
    ("parametric", ParametricIdentification.__required_keys__),
)


def identification_kind(ident: Mapping[str, Any]) -> str:
    """``"hts"`` or ``"parametric"``: which shape an identification object
    has (by its fields), or :class:`ProtocolError`."""
    for kind, fields in _SHAPES:
        if fields <= ident.keys():
            return kind
    raise ProtocolError(
        f"identification: neither the HTS's nor a parametric model's fields: {sorted(ident)}"
    )


def identification_of(estimate: Mapping[str, Any]) -> Identification | None:
    """The identification outputs of an estimate, typed by their shape
    (:class:`HtsIdentification` or :class:`ParametricIdentification`), or
    ``None`` when it has none.

    Raises:
        ProtocolError: ``identification`` is neither shape.
    """
    ident = estimate.get("identification")
    if ident is None:
        return None
    if not isinstance(ident, dict):
        raise ProtocolError(f"identification: expected an object, got {str(ident)[:200]}")
    identification_kind(ident)
    return cast(Identification, ident)


#: One Sample: a mapping with ``t`` and optionally ``y`` and ``u``
#: (``{"t": 0.01, "y": [0.29, -0.1], "u": [12.5]}``).
Sample = Mapping[str, Any]

PathLike = Union[str, "os.PathLike[str]"]


@dataclass(frozen=True)
class Lagged:
    """``missed`` estimates are lost to this subscriber for good: it fell
    behind past the session's history (the server's ``{"lagged": n}``
    frame).

    Yielded by a subscription in place of the missing estimates, unless an
    ``on_lagged`` callback was given. A :class:`Gap` is a kind of ``Lagged``.
    """

    missed: int


@dataclass(frozen=True)
class Gap(Lagged):
    """A subscription started (or resumed) after seq ``after``, but the
    session's history no longer holds ``after + 1``: the estimates ``after +
    1`` to ``next - 1`` (``missed`` of them) are lost, the next one
    delivered is ``next`` (the server's ``{"gap": {...}}`` frame).

    Yielded by a subscription in place of the missing estimates, unless an
    ``on_gap`` callback was given (else an ``on_lagged`` one, with
    ``missed``). ``epoch``: the session's epoch, which a subscription that
    asked with another epoch (its seqs are of a history since lost) starts
    over from (``after`` is then 0).
    """

    after: int
    next: int
    epoch: str | None = None


@dataclass(frozen=True)
class ControlEvent:
    """The session was reset or its model changed: the subscriber frame
    ``{"event": "reset" | "model", "t", "reset"?, "estimate"}``, in order
    with the estimates.

    Yielded by a subscription as an item of its own (not an estimate),
    unless an ``on_event`` callback was given.

    Attributes:
        event: ``"reset"`` (``POST .../reset``) or ``"model"`` (``PUT .../model``).
        t: The estimator's time (a reset's ``t``; the session's ``last_t``).
        estimate: The estimate of the estimator as it now stands (for a
            reset: the restarted set, the answer of ``reset``).
        reset: Whether the estimator restarted: always ``True`` for a
            reset; for a model change, whether it was sent with ``reset=True``.
    """

    event: str
    t: float
    estimate: Estimate
    reset: bool


def _default(obj: Any) -> Any:
    # numpy arrays and scalars (and anything else with tolist) become lists/numbers.
    tolist = getattr(obj, "tolist", None)
    if callable(tolist):
        return tolist()
    raise TypeError(f"{type(obj).__name__} is not JSON serializable")


def dumps(obj: Any) -> str:
    """Compact JSON for the server. NaN and infinities are refused
    (``ValueError``): the wire format has no non-finite numbers (use ``None``
    for a missing output). numpy arrays and scalars are accepted."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False, default=_default)


def loads(text: str | bytes, what: str) -> Any:
    """Parses JSON from the server, or raises :class:`ProtocolError`."""
    try:
        return json.loads(text)
    except ValueError as e:
        shown = text[:200] if isinstance(text, str) else text[:200].decode("utf-8", "replace")
        raise ProtocolError(f"{what} is not JSON ({e}): {shown!r}") from None


def is_error(value: Any) -> bool:
    """Whether a parsed body or frame is the service's error shape."""
    return isinstance(value, dict) and isinstance(value.get("error"), dict)


def error_of(status: int | None, value: Any) -> ServerError:
    """The :class:`ServerError` of a parsed error body or frame."""
    err = value["error"]
    return error(status, str(err.get("code", "unknown")), str(err.get("message", "")))


def decode(data: str | bytes, what: str, cbor: bool = False) -> Any:
    """A frame or body from the server: a binary frame of a socket opened
    with ``encoding=cbor`` is one CBOR item, anything else JSON."""
    if cbor and isinstance(data, (bytes, bytearray, memoryview)):
        try:
            return cbor2.loads(bytes(data))
        except Exception as e:  # cbor2 raises several types for bad input
            raise ProtocolError(f"{what} is not CBOR ({e}): {bytes(data)[:60]!r}") from None
    return loads(data if not isinstance(data, memoryview) else bytes(data), what)


def estimate_list(value: Any, what: str) -> list[Estimate]:
    """Checks that ``value`` is a list of estimate objects."""
    if not isinstance(value, list) or not all(isinstance(e, dict) for e in value):
        raise ProtocolError(f"{what}: expected an array of estimates, got {str(value)[:200]}")
    return [Estimate(e) for e in value]


def estimates_of(value: Any, expected: int, what: str) -> list[Estimate]:
    """Checks that ``value`` is a list of ``expected`` estimate objects."""
    out = estimate_list(value, what)
    if len(out) != expected:
        raise ProtocolError(f"{what}: {len(out)} estimates for {expected} samples")
    return out


def fields_param(fields: str | Iterable[str] | None, *, need: Sequence[str] = ()) -> str | None:
    """The ``fields=`` query value of a ``fields`` argument (a string
    ``"t,centre"`` or an iterable of names; ``None``: every field), with the
    names of ``need`` added when missing. The server refuses an unknown name
    (``ServerError`` ``invalid_request``); see :data:`FIELDS`."""
    if fields is None:
        return None
    if isinstance(fields, str):
        names = [f.strip() for f in fields.split(",")]
    else:
        names = []
        for f in fields:
            if not isinstance(f, str):
                raise TypeError(f"fields: names are strings, got {f!r}")
            names.append(f.strip())
    names = [n for n in names if n]
    if not names and not need:
        raise ValueError("fields: name at least one field (None: all of them)")
    for n in need:
        if n not in names:
            names.append(n)
    return ",".join(dict.fromkeys(names))


def is_cbor(encoding: str) -> bool:
    """Whether an ``encoding`` argument asks for CBOR (``"json"`` or ``"cbor"``)."""
    if encoding not in ("json", "cbor"):
        raise ValueError(f'encoding must be "json" or "cbor", got {encoding!r}')
    return encoding == "cbor"


def _plain(obj: Any) -> Any:
    """``obj`` as CBOR-ready plain values, with the JSON encoder's rules:
    non-finite numbers refused, numpy arrays and scalars as lists and numbers."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        if not math.isfinite(obj):
            raise ValueError(f"Out of range float values are not allowed: {obj!r}")
        return float(obj)
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    tolist = getattr(obj, "tolist", None)
    if callable(tolist):
        return _plain(tolist())
    raise TypeError(f"{type(obj).__name__} is not CBOR serializable")


def cbor_dumps(obj: Any) -> bytes:
    """One CBOR item for the server (floats as float64, definite lengths)."""
    out: bytes = cbor2.dumps(_plain(obj))
    return out


def control_event(value: Mapping[str, Any]) -> ControlEvent:
    """The :class:`ControlEvent` of a parsed ``{"event": ...}`` frame."""
    event, t, estimate = value.get("event"), value.get("t"), value.get("estimate")
    if (
        not isinstance(event, str)
        or isinstance(t, bool)
        or not isinstance(t, (int, float))
        or not isinstance(estimate, dict)
    ):
        raise ProtocolError(f"subscription frame: not a control event: {str(value)[:200]}")
    return ControlEvent(
        event, float(t), Estimate(estimate), bool(value.get("reset", event == "reset"))
    )


def _count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def gap_of(value: Mapping[str, Any]) -> Gap:
    """The :class:`Gap` of a parsed ``{"gap": {after, next, missed, epoch}}`` frame."""
    g = value.get("gap")
    if (
        not isinstance(g, dict)
        or not _count(g.get("after"))
        or not _count(g.get("next"))
        or not isinstance(g.get("epoch", ""), (str, type(None)))
    ):
        raise ProtocolError(f"subscription frame: not a gap notice: {str(value)[:200]}")
    after: int = g["after"]
    nxt: int = g["next"]
    missed: int = g["missed"] if _count(g.get("missed")) else max(0, nxt - after - 1)
    return Gap(missed=missed, after=after, next=nxt, epoch=g.get("epoch"))


def subscription_item(
    text: str | bytes, cbor: bool = False
) -> Estimate | Lagged | Gap | ControlEvent:
    """One subscriber frame: an :class:`Estimate`, a :class:`Lagged` or
    :class:`Gap` notice, or a :class:`ControlEvent`."""
    value = decode(text, "subscription frame", cbor)
    if is_error(value):
        raise error_of(None, value)
    if isinstance(value, dict):
        if set(value) == {"lagged"} and _count(value["lagged"]):
            return Lagged(value["lagged"])
        if set(value) == {"gap"}:
            return gap_of(value)
        if "event" in value:
            return control_event(value)
        return Estimate(value)
    raise ProtocolError(f"subscription frame: expected an object, got {str(value)[:200]}")


def read_samples(path: PathLike) -> Iterator[dict[str, Any]]:
    """Reads a JSON-lines file of samples lazily (one object per line; blank
    lines skipped), e.g. the ``samples.jsonl`` written by ``sved simulate``.

    Raises ``ValueError`` naming the line of a line that is not a JSON object.
    """
    with open(path, encoding="utf-8") as f:
        for lineno, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                value = json.loads(line)
            except ValueError as e:
                raise ValueError(f"{os.fspath(path)}: line {lineno}: invalid JSON: {e}") from None
            if not isinstance(value, dict):
                raise ValueError(
                    f"{os.fspath(path)}: line {lineno}: a sample must be a JSON object"
                )
            yield value


def batch_body(samples: Iterable[Sample], ndjson: bool) -> tuple[str, int, str]:
    """The body of ``POST .../samples``: (text, number of samples, content type)."""
    items = []
    for i, s in enumerate(samples):
        try:
            items.append(dumps(s if isinstance(s, dict) else dict(s)))
        except (TypeError, ValueError) as e:
            raise type(e)(f"sample {i}: {e}") from None
    if ndjson:
        return "".join(i + "\n" for i in items), len(items), "application/x-ndjson"
    return "[" + ",".join(items) + "]", len(items), "application/json"


def ws_url(base: str, path: str, query: Mapping[str, str] | None = None) -> str:
    """The ``ws://``/``wss://`` URL of ``path`` (and its query) on the server at ``base``."""
    parts = urlsplit(base)
    scheme = {"http": "ws", "https": "wss", "ws": "ws", "wss": "wss"}.get(parts.scheme)
    if scheme is None:
        raise ValueError(f"server URL must be http(s):// or ws(s)://, got {base!r}")
    prefix = parts.path.rstrip("/")
    qs = urlencode(dict(query), safe=",") if query else ""
    return urlunsplit((scheme, parts.netloc, prefix + path, qs, ""))


def session_path(session_id: str, tail: str = "") -> str:
    """``/v1/sessions/{id}{tail}`` with the id percent-encoded."""
    return f"/v1/sessions/{quote(session_id, safe='')}{tail}"


def auth_headers(token: str | None, api_key: str | None) -> dict[str, str]:
    """The headers of a request: bearer token (writes) and API key (operator)."""
    h: dict[str, str] = {}
    if token is not None:
        h["Authorization"] = f"Bearer {token}"
    if api_key is not None:
        h["X-Api-Key"] = api_key
    return h


#: The input signal of a simulation of a linear or parametric model:
#: ``{"kind": "multisine", "amplitude"?}``, ``{"kind": "sine", "amplitude",
#: "frequency"}``, ``{"kind": "step", "amplitude"}`` or ``{"kind": "zero"}``;
#: a string is the kind alone (``"zero"``, or ``"multisine"`` at the
#: server's amplitude).
SimulationInput: TypeAlias = str | Mapping[str, Any]


@dataclass(frozen=True)
class SimulationSpec:
    """The fields of ``POST /v1/simulations``; ``None`` leaves a field to
    the server. ``mass``, ``identification`` and ``disturbance`` are the
    HTS's; ``theta``, ``process_noise``, ``input`` and ``period`` those of
    a linear or parametric ``model``."""

    mass: float | None = None
    duration: float | None = None
    speed: float | None = None
    seed: int | None = None
    identification: bool | None = None
    disturbance: Mapping[str, float] | Sequence[float] | None = None
    noise: Sequence[float] | None = None
    model: Mapping[str, Any] | None = None
    initial_state: Sequence[float] | None = None
    label: str | None = None
    theta: float | None = None
    process_noise: Sequence[float] | None = None
    input: SimulationInput | None = None
    period: float | None = None

    def body(self) -> dict[str, Any]:
        """The request body (only the fields given)."""
        body: dict[str, Any] = {}
        if self.mass is not None:
            body["mass"] = self.mass
        if self.theta is not None:
            body["theta"] = self.theta
        for key in ("duration", "speed", "seed", "identification", "period"):
            value = getattr(self, key)
            if value is not None:
                body[key] = value
        if self.disturbance is not None:
            if isinstance(self.disturbance, Mapping):
                body["disturbance"] = dict(self.disturbance)
            else:
                amplitude, frequency = self.disturbance
                body["disturbance"] = {"amplitude": amplitude, "frequency": frequency}
        for key in ("noise", "process_noise", "initial_state"):
            value = getattr(self, key)
            if value is not None:
                body[key] = list(value)
        if self.input is not None:
            body["input"] = (
                {"kind": self.input} if isinstance(self.input, str) else dict(self.input)
            )
        if self.model is not None:
            body["model"] = dict(self.model)
        if self.label is not None:
            body["label"] = self.label
        return body


def check_stream_args(batch: int, max_in_flight: int) -> None:
    """Validates the batching arguments of a stream."""
    if not isinstance(batch, int) or batch < 1:
        raise ValueError(f"batch must be a positive integer, got {batch!r}")
    if not isinstance(max_in_flight, int) or max_in_flight < 1:
        raise ValueError(f"max_in_flight must be a positive integer, got {max_in_flight!r}")


def close_info(exc: BaseException) -> tuple[int | None, str]:
    """(close code, reason) of a websockets ``ConnectionClosed``, if any."""
    rcvd = getattr(exc, "rcvd", None)
    if rcvd is not None:
        return int(rcvd.code), str(rcvd.reason)
    return None, ""


def describe_close(code: int | None, reason: str) -> str:
    """Human text for a close code and reason."""
    if code is None:
        return "no close frame: the connection dropped"
    return f"close code {code}" + (f" {reason!r}" if reason else "")


class Pipeline:
    """Accounting of a pipelined producer stream: which frames are in flight,
    how many samples were sent and acknowledged."""

    def __init__(
        self, batch: int, max_in_flight: int, *, start: int = 0, cbor: bool = False
    ) -> None:
        self.batch = batch
        #: Frames are CBOR (binary) both ways, else JSON text.
        self.cbor = cbor
        self.max_in_flight = max_in_flight
        self.pending: deque[tuple[int, int]] = deque()  # (first index, count)
        #: Input index of the next sample to send, and of the first not acknowledged.
        self.sent = start
        self.acked = start
        self.start = start
        #: At most this many samples unanswered (besides ``max_in_flight``).
        self.max_unacked: int | None = None
        #: Send one frame alone until it is answered (a resumed stream).
        self.probe = False

    def can_send(self) -> bool:
        """Whether another frame may be sent (back-pressure)."""
        if not self.pending:
            return True
        if self.probe or len(self.pending) >= self.max_in_flight:
            return False
        return self.max_unacked is None or self.sent - self.acked + self.batch <= self.max_unacked

    def frame(self, samples: Sequence[Sample]) -> str | bytes:
        """Encodes ``samples`` as one frame (a JSON array, or with ``cbor``
        a CBOR array) and records it as in flight."""
        items: list[Any] = []
        for i, s in enumerate(samples):
            try:
                items.append(
                    _plain(s) if self.cbor else dumps(s if isinstance(s, dict) else dict(s))
                )
            except (TypeError, ValueError) as e:
                raise type(e)(f"sample {self.sent + i}: {e}") from None
        text: str | bytes = cbor2.dumps(items) if self.cbor else "[" + ",".join(items) + "]"
        self.pending.append((self.sent, len(samples)))
        self.sent += len(samples)
        return text

    @property
    def answered(self) -> bool:
        """Whether a frame of this connection was acknowledged."""
        return self.acked > self.start

    def unsend(self) -> None:
        """Forgets the newest frame (its send failed)."""
        _, count = self.pending.pop()
        self.sent -= count

    def answer(self, text: str | bytes) -> list[Estimate] | ServerError:
        """Takes the answer to the oldest frame in flight."""
        first, count = self.pending.popleft()
        value = decode(text, "stream answer", self.cbor)
        if is_error(value):
            e = error_of(None, value)
            e.index = first
            return e
        out = estimates_of(value, count, f"stream answer to samples {first}..{first + count - 1}")
        self.acked = first + count
        self.probe = False
        return out

    def lost(self, exc: BaseException) -> ConnectionLost:
        """The :class:`ConnectionLost` for a socket that dropped now."""
        code, reason = close_info(exc)
        if self.acked:
            ack = (
                f"last acknowledged sample index {self.acked - 1} ({self.acked} estimates received)"
            )
        else:
            ack = "no sample acknowledged"
        unacked = self.sent - self.acked
        msg = (
            f"WebSocket stream lost ({describe_close(code, reason)}): {ack}; "
            f"{unacked} sample(s) sent but not acknowledged"
        )
        return ConnectionLost(
            msg,
            last_acknowledged=self.acked - 1 if self.acked else None,
            sent=self.sent,
            close_code=code,
            close_reason=reason,
        )

    def stale(self, err: ServerError) -> ConnectionLost:
        """The :class:`ConnectionLost` of a resumed stream whose first frame
        was refused as stale: it resumes again."""
        return ConnectionLost(
            f"resumed stream: the frame of samples from index {err.index} was refused as stale "
            f"({err.message}): the session moved on after its last_t was read",
            last_acknowledged=self.acked - 1 if self.acked else None,
            sent=self.sent,
        )

    def refused(self, err: ServerError, later_applied: int, later_refused: int) -> ServerError:
        """Adds to ``err`` which samples were refused and what happened to the
        frames that were already in flight behind it."""
        assert err.index is not None
        first = err.index
        parts = [f"stream: the frame of samples from index {first} was refused and changed nothing"]
        if later_applied:
            parts.append(
                f"{later_applied} later sample(s), already in flight, were applied "
                f"(last acknowledged index {self.acked - 1}); their estimates were discarded"
            )
        if later_refused:
            parts.append(f"{later_refused} later frame(s) in flight were refused too")
        if not later_applied and not later_refused:
            parts.append("no later sample was applied")
        err.detail = "; ".join(parts)
        return err
