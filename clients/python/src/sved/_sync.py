"""The synchronous client: :class:`Client`, :class:`Session`, :class:`Subscription`."""

from __future__ import annotations

import time
from collections.abc import Callable, Generator, Iterable, Iterator, Mapping, Sequence
from itertools import islice
from types import TracebackType
from typing import Any, Generic, TypeVar, cast, overload

import httpx
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import ClientConnection, connect

from ._errors import ConnectionLost, ProtocolError, ServerError
from ._models import hts_model
from ._resume import Ledger, Outage, Plan, ResumePolicy, is_transient, last_t_of, policy_of
from ._wire import (
    Estimate,
    Lagged,
    PathLike,
    Pipeline,
    Sample,
    auth_headers,
    batch_body,
    check_stream_args,
    close_info,
    describe_close,
    dumps,
    estimates_of,
    loads,
    read_samples,
    session_path,
    simulation_body,
    subscription_item,
    ws_url,
)

__all__ = ["Client", "Session", "Subscription"]

#: Default server URL.
DEFAULT_URL = "http://127.0.0.1:8080"
#: Largest WebSocket message the client accepts (answers to big frames are big).
MAX_MESSAGE = 256 << 20

T = TypeVar("T")


def _check(resp: httpx.Response) -> httpx.Response:
    if resp.status_code >= 400:
        raise ServerError.from_body(resp.status_code, resp.content)
    return resp


def _json(resp: httpx.Response, what: str) -> Any:
    return loads(resp.content, what)


class Client:
    """A synchronous client of one sved server (HTTP with httpx, WebSocket with
    websockets' sync client).

    Args:
        url: The server, e.g. ``"http://127.0.0.1:8080"``.
        api_key: The operator's API key, if the server requires one (sent as
            ``X-Api-Key`` on every request and WebSocket upgrade).
        timeout: Seconds to wait for an HTTP answer, a WebSocket handshake or
            the answer to a streamed frame; ``None`` waits for ever.
        transport: An httpx transport (for tests or custom networking).

    Use as a context manager, or call :meth:`close`.
    """

    #: The HTS model helper, also available as :func:`sved.hts_model`.
    hts_model = staticmethod(hts_model)

    def __init__(
        self,
        url: str = DEFAULT_URL,
        api_key: str | None = None,
        *,
        timeout: float | None = 30.0,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        self.url = url.rstrip("/")
        self.api_key = api_key
        self.timeout = timeout
        self._http = httpx.Client(
            base_url=self.url,
            headers=auth_headers(None, api_key),
            timeout=timeout,
            transport=transport,
        )

    def __enter__(self) -> Client:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Closes the HTTP connection pool (open sockets of streams and
        subscriptions are closed by their own iterators)."""
        self._http.close()

    def __repr__(self) -> str:
        return f"Client({self.url!r})"

    # -- plumbing ---------------------------------------------------------

    def _request(
        self,
        method: str,
        path: str,
        *,
        token: str | None = None,
        body: Any = None,
        content: str | None = None,
        content_type: str = "application/json",
        params: Mapping[str, Any] | None = None,
    ) -> httpx.Response:
        headers = auth_headers(token, None)
        if body is not None:
            content = dumps(body)
        if content is not None:
            headers["Content-Type"] = content_type
        resp = self._http.request(method, path, content=content, headers=headers, params=params)
        return _check(resp)

    def _ws_connect(self, path: str, token: str | None) -> ClientConnection:
        url = ws_url(self.url, path)
        try:
            # Entering the context is what every websockets version supports
            # (>= 17 warns when connect() is not used as a context manager);
            # the connection is closed by its owner with close().
            return connect(
                url,
                additional_headers=auth_headers(token, self.api_key),
                max_size=MAX_MESSAGE,
                open_timeout=self.timeout,
                compression=None,
            ).__enter__()
        except InvalidStatus as e:
            raise ServerError.from_body(
                e.response.status_code, bytes(e.response.body or b"")
            ) from None

    # -- API ----------------------------------------------------------------

    def health(self) -> dict[str, Any]:
        """``GET /healthz``: ``{"status", "version", "sessions", "uptime_seconds"}``."""
        return cast(dict[str, Any], _json(self._request("GET", "/healthz"), "healthz"))

    def create_session(self, model: Mapping[str, Any], label: str | None = None) -> Session:
        """Creates an estimator session (``POST /v1/sessions``).

        Args:
            model: A Model object (see :func:`hts_model`, or a ``"linear"`` model).
            label: Free text shown in listings.

        Returns:
            The new :class:`Session`, holding its write token.

        Raises:
            ServerError: ``invalid_model`` (422) if the model is refused.
        """
        body: dict[str, Any] = {"model": dict(model)}
        if label is not None:
            body["label"] = label
        view = _json(self._request("POST", "/v1/sessions", body=body), "session")
        return Session(self, view, view.get("token"))

    def start_simulation(
        self,
        mass: float,
        duration: float | None = None,
        speed: float | None = None,
        seed: int | None = None,
        identification: bool | None = None,
        disturbance: Mapping[str, float] | Sequence[float] | None = None,
        noise: Sequence[float] | None = None,
        model: Mapping[str, Any] | None = None,
        *,
        initial_state: Sequence[float] | None = None,
        label: str | None = None,
    ) -> Session:
        """Starts a simulator session (``POST /v1/simulations``): the server
        simulates the HTS with a rider of ``mass`` kg and feeds its own
        estimator; subscribers get each estimate with ``"truth"`` added.

        Args:
            mass: True rider mass, kg.
            duration: Length of the run, s (server default 20).
            speed: Simulated seconds per wall-clock second; 0 runs as fast as
                possible (server default 1).
            seed: Noise seed (server default 1).
            identification: Online identification (server default on); only
                without ``model``.
            disturbance: Sinusoid on the measured angle:
                ``{"amplitude": rad, "frequency": Hz}`` or ``(amplitude, frequency)``.
            noise: Measurement-noise standard deviations ``(theta, rate)``.
            model: The estimator's HTS model (default the paper's).
            initial_state: True initial state ``(theta, rate)``.
            label: Free text.

        Returns:
            The :class:`Session` (kind ``"simulation"``: read-only, its samples
            come from the simulator).
        """
        body = simulation_body(
            mass,
            duration,
            speed,
            seed,
            identification,
            disturbance,
            noise,
            model,
            initial_state,
            label,
        )
        view = _json(self._request("POST", "/v1/simulations", body=body), "session")
        return Session(self, view, view.get("token"))

    def sessions(self) -> list[dict[str, Any]]:
        """``GET /v1/sessions``: every session's summary (id, kind, label,
        created_at, status, model, counters, links), oldest first."""
        return cast(list[dict[str, Any]], _json(self._request("GET", "/v1/sessions"), "sessions"))

    def session(self, session_id: str, token: str | None = None) -> Session:
        """A handle on an existing session (``GET /v1/sessions/{id}``).

        Args:
            session_id: The session's id.
            token: Its write token, if you have it (needed for samples,
                streams and delete; reading and subscribing need none).

        Raises:
            ServerError: ``not_found`` (404) if there is no such session.
        """
        view = _json(self._request("GET", session_path(session_id)), "session")
        return Session(self, view, token)

    def delete(self, session: Session | str, token: str | None = None) -> None:
        """Ends a session (``DELETE /v1/sessions/{id}``); its sockets close.

        Args:
            session: A :class:`Session` (its token is used) or a session id.
            token: The write token, when ``session`` is an id.
        """
        if isinstance(session, Session):
            session_id, token = session.id, token if token is not None else session.token
        else:
            session_id = session
        self._request("DELETE", session_path(session_id), token=token)


class Session:
    """One session on the server, as seen by a :class:`Client`.

    Attributes:
        id: The session id.
        token: The write token (``None`` for a read-only handle).
        kind: ``"estimator"`` or ``"simulation"``.
        created_at: Creation time, RFC 3339.
        label: The label given at creation, if any.
        data: The server's view of the session when this handle was made or
            last refreshed by :meth:`info` (without the token).
    """

    def __init__(self, client: Client, view: Mapping[str, Any], token: str | None) -> None:
        self._client = client
        self.id: str = str(view["id"])
        self.token = token
        self.kind: str = str(view.get("kind", ""))
        self.created_at: str | None = view.get("created_at")
        self.label: str | None = view.get("label")
        self.data: dict[str, Any] = {k: v for k, v in view.items() if k != "token"}

    def __repr__(self) -> str:
        return f"Session(id={self.id!r}, kind={self.kind!r}, token={'***' if self.token else None})"

    def info(self) -> dict[str, Any]:
        """``GET /v1/sessions/{id}``: model, counters (``samples``,
        ``last_t``, ...), status and the ``latest`` estimate."""
        view = _json(self._client._request("GET", session_path(self.id)), "session")
        self.data = dict(view)
        return cast(dict[str, Any], view)

    def history(self, since: float | None = None, limit: int | None = None) -> list[Estimate]:
        """Recent estimates from the server's bounded history
        (``GET /v1/sessions/{id}/estimates``).

        Args:
            since: Only estimates with ``t > since`` (the first ``limit`` of them).
            limit: At most this many (without ``since``: the latest ``limit``).
        """
        params: dict[str, Any] = {}
        if since is not None:
            params["since"] = repr(float(since))
        if limit is not None:
            params["limit"] = int(limit)
        resp = self._client._request("GET", session_path(self.id, "/estimates"), params=params)
        value = _json(resp, "estimates")
        if not isinstance(value, list):
            raise ProtocolError(f"estimates: expected an array, got {str(value)[:200]}")
        return cast(list[Estimate], value)

    def post_samples(self, samples: Iterable[Sample], *, ndjson: bool = False) -> list[Estimate]:
        """Processes a batch of samples over HTTP (``POST .../samples``), in
        order, all or nothing.

        Args:
            samples: Sample objects ``{"t", "y"?, "u"?}``; at most the server's
                ``--max-batch`` (default 10000).
            ndjson: Send NDJSON (``application/x-ndjson``) instead of a JSON array.

        Returns:
            One Estimate per sample.

        Raises:
            ServerError: e.g. ``invalid_sample`` (422), ``stale_sample`` (409),
                ``unauthorized``/``forbidden`` (401/403); the batch changed nothing.
        """
        content, count, ctype = batch_body(samples, ndjson)
        resp = self._client._request(
            "POST",
            session_path(self.id, "/samples"),
            token=self.token,
            content=content,
            content_type=ctype,
        )
        return estimates_of(_json(resp, "samples answer"), count, "samples answer")

    def stream(
        self,
        samples: Iterable[Sample],
        *,
        batch: int = 100,
        max_in_flight: int = 4,
        resume: bool | ResumePolicy = False,
    ) -> Generator[Estimate, None, None]:
        """Streams samples over the producer WebSocket and yields their
        estimates, in order, one per sample.

        Samples are sent in frames of up to ``batch``; at most
        ``max_in_flight`` frames are unanswered at any time (back-pressure:
        the input is read only as fast as the server answers). The socket
        opens on the first ``next()`` and closes when the input is exhausted
        and answered, or when the generator is closed (``close()``, or
        garbage-collected after a ``break``; samples in flight then may or may
        not have been applied).

        With ``resume=True`` (or a :class:`ResumePolicy`), a lost connection
        (server restart, network drop, connection refused meanwhile) is
        resumed: the stream reconnects with backoff, reads the session's
        ``last_t``, fetches from the history the estimates of samples the
        server applied but whose answers were lost, and re-sends the others;
        every estimate is still yielded exactly once, in order. At most
        ``ResumePolicy.history`` samples are then in flight. The stream must
        be the session's only producer.

        Raises (from the iterator):
            ServerError: A frame was refused (its samples changed nothing);
                ``index`` is the input index of its first sample, and the
                message says whether frames already in flight behind it were
                applied. Also for a refused upgrade (401, 403, 404, 409).
            ConnectionLost: The socket dropped (with ``resume``: and the
                policy is exhausted, or the lost estimates are no longer in
                the history); says which sample index was the last
                acknowledged.
            TimeoutError: No answer within the client's ``timeout``.
            ValueError: A sample cannot be encoded (NaN, for instance).
        """
        check_stream_args(batch, max_in_flight)
        policy = policy_of(resume)
        ledger = Ledger(batch, max_in_flight, policy)
        return self._stream(samples, ledger)

    def _stream(self, samples: Iterable[Sample], ledger: Ledger) -> Generator[Estimate, None, None]:
        it = iter(samples)
        policy = ledger.policy
        outage: Outage | None = None
        while True:
            plan: Plan | None = None
            recovered = 0
            if outage is not None and ledger.unacked:
                try:
                    plan = ledger.plan(last_t_of(self.info()))
                    got = self.history(plan.since, plan.recover) if plan.recover else []
                except Exception as e:
                    if not is_transient(e):
                        raise
                    outage = self._backoff(ledger, outage, e)
                    continue
                recovered = plan.recover
                yield from ledger.recover(plan, got)
            try:
                ws = self._client._ws_connect(session_path(self.id, "/stream"), self.token)
            except Exception as e:
                if policy is None or not is_transient(e):
                    raise
                outage = self._backoff(ledger, outage, e)
                continue
            pipe = ledger.pipeline(resuming=outage is not None)
            if outage is not None and policy is not None and policy.on_resume is not None:
                policy.on_resume(ledger.resumed(outage, plan, recovered, time.monotonic()))
            try:
                yield from self._run(ws, it, ledger, pipe)
                return
            except ConnectionLost as e:
                if policy is None:
                    raise
                if pipe.answered:
                    outage = None  # that outage is over: this one is new
                outage = self._backoff(ledger, outage, e)
            finally:
                ws.close()

    def _backoff(self, ledger: Ledger, outage: Outage | None, exc: BaseException) -> Outage:
        """Counts a failed attempt and sleeps before the next, or raises the
        final :class:`ConnectionLost`."""
        assert ledger.policy is not None
        if outage is None:
            outage = Outage(ledger.policy, exc, time.monotonic())
        outage.failed(exc)
        delay = outage.next_delay(time.monotonic())
        if delay is None:
            raise ledger.gave_up(outage) from None
        time.sleep(delay)
        return outage

    def _run(
        self, ws: ClientConnection, it: Iterator[Sample], ledger: Ledger, pipe: Pipeline
    ) -> Generator[Estimate, None, None]:
        done = False
        broken: ConnectionClosed | None = None
        while True:
            while not done and broken is None and pipe.can_send():
                chunk = ledger.to_resend()
                if not chunk:
                    chunk = list(islice(it, ledger.batch))
                    if not chunk:
                        done = True
                        break
                    ledger.retain(chunk)
                text = pipe.frame(chunk)
                try:
                    ws.send(text)
                except ConnectionClosed as e:
                    pipe.unsend()
                    broken = e  # answers already received are still delivered
            if not pipe.pending:
                if broken is not None:
                    raise pipe.lost(broken)
                return
            result = pipe.answer(self._recv(ws, pipe))
            if isinstance(result, ServerError):
                if ledger.resync_needed(pipe, result):
                    raise pipe.stale(result)
                raise self._refused(ws, pipe, result)
            ledger.ack(result)
            yield from result

    def _recv(self, ws: ClientConnection, pipe: Pipeline) -> str | bytes:
        timeout = self._client.timeout
        try:
            return ws.recv(timeout=timeout)
        except ConnectionClosed as e:
            raise pipe.lost(e) from None
        except TimeoutError:
            raise TimeoutError(
                f"no answer from the server within {timeout} s on the stream of session "
                f"{self.id} ({pipe.acked} of {pipe.sent} samples acknowledged)"
            ) from None

    def _refused(self, ws: ClientConnection, pipe: Pipeline, err: ServerError) -> ServerError:
        applied = refused = 0
        while pipe.pending:
            count = pipe.pending[0][1]
            r = pipe.answer(self._recv(ws, pipe))
            if isinstance(r, ServerError):
                refused += 1
            else:
                applied += count
        return pipe.refused(err, applied, refused)

    def send_file(
        self, path: PathLike, *, batch: int = 100, max_in_flight: int = 4
    ) -> list[Estimate]:
        """Streams a recorded JSON-lines file of samples (e.g. the
        ``samples.jsonl`` of ``sved simulate``) and returns all its estimates.

        For large files prefer ``session.stream(sved.read_samples(path))``,
        which does not keep every estimate in memory.
        """
        return list(self.stream(read_samples(path), batch=batch, max_in_flight=max_in_flight))

    @overload
    def subscribe(
        self, on_lagged: None = None, *, timeout: float | None = None
    ) -> Subscription[Estimate | Lagged]: ...

    @overload
    def subscribe(
        self, on_lagged: Callable[[int], object], *, timeout: float | None = None
    ) -> Subscription[Estimate]: ...

    def subscribe(
        self, on_lagged: Callable[[int], object] | None = None, *, timeout: float | None = None
    ) -> Subscription[Any]:
        """Subscribes to every estimate the session produces, from any
        producer (``WS .../subscribe``). Needs no token.

        The subscription is live when this returns: nothing produced after
        that is missed (unless the subscriber falls behind).

        Args:
            on_lagged: Called with the number of estimates missed when the
                server reports that this subscriber fell behind. Without it,
                the subscription yields a :class:`Lagged` item instead.
            timeout: Seconds to wait for the next item before ``TimeoutError``
                (default: for ever).

        Returns:
            A :class:`Subscription`: iterate it for estimates (and ``Lagged``
            notices); use it as a context manager or ``close()`` it.
        """
        ws = self._client._ws_connect(session_path(self.id, "/subscribe"), None)
        return Subscription(ws, self.id, on_lagged, timeout)

    def delete(self) -> None:
        """Ends the session (``DELETE /v1/sessions/{id}``, needs the token)."""
        self._client.delete(self)


class Subscription(Generic[T]):
    """An open subscriber WebSocket: an iterator of estimates (and
    :class:`Lagged` notices when no ``on_lagged`` callback was given).

    Iteration ends when the server closes the socket normally (the session
    was deleted) or after :meth:`close`; any other drop raises
    :class:`ConnectionLost`.

    Attributes:
        received: Estimates received so far.
        missed: Estimates the server reported as missed (lagged) so far.
    """

    def __init__(
        self,
        ws: ClientConnection,
        session_id: str,
        on_lagged: Callable[[int], object] | None,
        timeout: float | None,
    ) -> None:
        self._ws = ws
        self._session_id = session_id
        self._on_lagged = on_lagged
        self._timeout = timeout
        self._closed = False
        self.received = 0
        self.missed = 0

    def __iter__(self) -> Subscription[T]:
        return self

    def __next__(self) -> T:
        while True:
            if self._closed:
                raise StopIteration
            try:
                text = self._ws.recv(timeout=self._timeout)
            except ConnectionClosed as e:
                self._closed = True
                code, reason = close_info(e)
                if code == 1000:
                    raise StopIteration from None
                raise ConnectionLost(
                    f"subscription to session {self._session_id} lost "
                    f"({describe_close(code, reason)}) after {self.received} estimates",
                    close_code=code,
                    close_reason=reason,
                ) from None
            except TimeoutError:
                raise TimeoutError(
                    f"no estimate from session {self._session_id} within {self._timeout} s"
                ) from None
            item = subscription_item(text)
            if isinstance(item, Lagged):
                self.missed += item.missed
                if self._on_lagged is not None:
                    self._on_lagged(item.missed)
                    continue
            else:
                self.received += 1
            return cast(T, item)

    def close(self) -> None:
        """Closes the socket (normal closure); iteration ends."""
        self._closed = True
        self._ws.close()

    def __enter__(self) -> Subscription[T]:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
