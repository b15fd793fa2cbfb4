"""The asyncio client: :class:`AsyncClient`, :class:`AsyncSession`,
:class:`AsyncSubscription`."""

from __future__ import annotations

import asyncio
from collections.abc import (
    AsyncGenerator,
    AsyncIterable,
    AsyncIterator,
    Callable,
    Generator,
    Iterable,
    Iterator,
    Mapping,
    Sequence,
)
from itertools import islice
from types import TracebackType
from typing import Any, Generic, TypeVar, cast, overload

import httpx
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidStatus

from . import _api
from ._api import (
    DEFAULT_URL,
    MAX_MESSAGE,
    Call,
    Fields,
    SessionView,
    SubscriptionState,
    Upgrade,
)
from ._models import Matrix, Vector, hts_model, linear_model, parametric_model, sensor
from ._resume import Ledger, ResumePolicy, policy_of
from ._stream import Connect, Emit, GetHistory, GetInfo, Pull, Recv, Send, Sleep, produce
from ._wire import (
    ControlEvent,
    Estimate,
    Gap,
    Lagged,
    PathLike,
    Sample,
    SimulationInput,
    SimulationSpec,
    StateExport,
    auth_headers,
    check_stream_args,
    is_cbor,
    read_samples,
    session_path,
)

__all__ = ["AsyncClient", "AsyncSession", "AsyncSubscription"]

T = TypeVar("T")


class AsyncClient:
    """The asyncio client of one sved server (httpx.AsyncClient and
    websockets' asyncio client). Same API as :class:`Client`, with ``await``.

    Args:
        url: The server, e.g. ``"http://127.0.0.1:8080"``.
        api_key: The operator's API key, if the server requires one.
        timeout: Seconds to wait for an HTTP answer, a WebSocket handshake or
            the answer to a streamed frame; ``None`` waits for ever.
        transport: An httpx async transport (for tests or custom networking).

    Use as ``async with AsyncClient(url) as client:``, or ``await client.aclose()``.
    """

    #: The model helpers, also available as :func:`sved.hts_model`,
    #: :func:`sved.linear_model`, :func:`sved.parametric_model` and :func:`sved.sensor`.
    hts_model = staticmethod(hts_model)
    linear_model = staticmethod(linear_model)
    parametric_model = staticmethod(parametric_model)
    sensor = staticmethod(sensor)

    def __init__(
        self,
        url: str = DEFAULT_URL,
        api_key: str | None = None,
        *,
        timeout: float | None = 30.0,
        transport: httpx.AsyncBaseTransport | None = None,
    ) -> None:
        self.url = url.rstrip("/")
        self.api_key = api_key
        self.timeout = timeout
        self._http = httpx.AsyncClient(
            base_url=self.url,
            headers=auth_headers(None, api_key),
            timeout=timeout,
            transport=transport,
        )

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        """Closes the HTTP connection pool."""
        await self._http.aclose()

    def __repr__(self) -> str:
        return f"AsyncClient({self.url!r})"

    async def _call(self, call: Call[T]) -> T:
        resp = await self._request(call.method, call.path, call.content, call.headers, call.params)
        return call.result(resp.status_code, resp.content)

    async def _request(
        self,
        method: str,
        path: str,
        content: str | None,
        headers: dict[str, str],
        params: dict[str, Any] | None,
    ) -> httpx.Response:
        """One request, sent again while a cluster answers ``session_moved``."""
        send = self._http.request
        resp = await send(method, path, content=content, headers=headers, params=params)
        for delay in _api.moved_delays():
            if not _api.moved(resp.status_code, resp.content):
                break
            await asyncio.sleep(delay)
            resp = await send(method, path, content=content, headers=headers, params=params)
        return resp

    async def _ws_connect(
        self, path: str, token: str | None, query: Mapping[str, str] | None = None
    ) -> ClientConnection:
        up = Upgrade.of(self.url, path, token, self.api_key, query)
        try:
            return await connect(
                up.url,
                additional_headers=up.headers,
                max_size=MAX_MESSAGE,
                open_timeout=self.timeout,
                compression=None,
            )
        except InvalidStatus as e:
            raise Upgrade.refused(e.response.status_code, e.response.body) from None

    async def health(self) -> dict[str, Any]:
        """``GET /healthz``."""
        return await self._call(_api.health())

    async def create_session(
        self,
        model: Mapping[str, Any],
        label: str | None = None,
        *,
        diagnostics: bool | None = None,
        state: Mapping[str, Any] | None = None,
        reorder_window: float | None = None,
    ) -> AsyncSession:
        """Creates an estimator session (``diagnostics``, ``state``,
        ``reorder_window``); see :meth:`Client.create_session`."""
        view = await self._call(
            _api.create_session(
                model, label, diagnostics=diagnostics, state=state, reorder_window=reorder_window
            )
        )
        return AsyncSession(self, view, view.get("token"))

    async def import_state(
        self, exported: Mapping[str, Any], label: str | None = None
    ) -> AsyncSession:
        """A session that continues an exported one exactly; see :meth:`Client.import_state`."""
        view = await self._call(_api.import_state(exported, label))
        return AsyncSession(self, view, view.get("token"))

    async def reset(
        self,
        session: AsyncSession | str,
        token: str | None = None,
        *,
        t: float | None = None,
        x0: Vector | None = None,
        p0: Matrix | None = None,
        p0_inv: Matrix | None = None,
        probabilities: Vector | None = None,
    ) -> Estimate:
        """Restarts a session's estimator; see :meth:`Session.reset`."""
        sid, tok = _api.target_of(session, token)
        body = _api.reset_body(t, x0, p0, p0_inv, probabilities)
        return await self._call(_api.reset(sid, tok, body))

    async def set_model(
        self,
        session: AsyncSession | str,
        model: Mapping[str, Any],
        reset: bool = False,
        *,
        token: str | None = None,
    ) -> dict[str, Any]:
        """Gives a session another model; see :meth:`Session.set_model`."""
        sid, tok = _api.target_of(session, token)
        view = await self._call(_api.set_model(sid, tok, model, reset))
        if isinstance(session, AsyncSession):
            session.data = {k: v for k, v in view.items() if k != "token"}
        return view

    async def state(self, session: AsyncSession | str, token: str | None = None) -> StateExport:
        """Exports a session's model and estimator state; see :meth:`Session.state`."""
        return await self._call(_api.get_state(*_api.target_of(session, token)))

    async def predict(
        self, session: AsyncSession | str, t: float, token: str | None = None
    ) -> Estimate:
        """The estimate a session would give at ``t``; see :meth:`Session.predict`."""
        sid, tok = _api.target_of(session, token)
        return await self._call(_api.predict(sid, t, tok))

    async def start_simulation(
        self,
        mass: float | None = None,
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
        theta: float | None = None,
        process_noise: Sequence[float] | None = None,
        input: SimulationInput | None = None,
        period: float | None = None,
    ) -> AsyncSession:
        """Starts a simulator session; see :meth:`Client.start_simulation`."""
        spec = SimulationSpec(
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
            theta=theta,
            process_noise=process_noise,
            input=input,
            period=period,
        )
        view = await self._call(_api.start_simulation(spec))
        return AsyncSession(self, view, view.get("token"))

    async def examples(self) -> list[dict[str, Any]]:
        """``GET /v1/examples``: the server's ready models; see :meth:`Client.examples`."""
        return await self._call(_api.examples())

    async def example(self, name: str) -> dict[str, Any]:
        """``GET /v1/examples/{name}``: one ready model; see :meth:`Client.example`."""
        return await self._call(_api.example(name))

    async def sessions(self) -> list[dict[str, Any]]:
        """``GET /v1/sessions``: every session's summary, oldest first (every page)."""
        call = _api.list_sessions()
        out: list[dict[str, Any]] = []
        path, params = call.path, call.params
        while True:
            resp = await self._request("GET", path, None, call.headers, params)
            out.extend(call.result(resp.status_code, resp.content))
            next_page = resp.links.get("next", {}).get("url")
            if not next_page:
                return out
            path, params = next_page, None

    async def session(self, session_id: str, token: str | None = None) -> AsyncSession:
        """A handle on an existing session; see :meth:`Client.session`."""
        view = await self._call(_api.get_session(session_id, token))
        return AsyncSession(self, view, token)

    async def delete(self, session: AsyncSession | str, token: str | None = None) -> None:
        """Ends a session; see :meth:`Client.delete`."""
        await self._call(_api.delete_session(*_api.target_of(session, token)))


async def _take(it: Iterator[Sample] | AsyncIterator[Sample], n: int) -> list[Sample]:
    if isinstance(it, Iterator):
        return list(islice(it, n))
    out: list[Sample] = []
    while len(out) < n:
        try:
            out.append(await it.__anext__())
        except StopAsyncIteration:
            break
    return out


class AsyncSession(SessionView):
    """One session on the server, as seen by an :class:`AsyncClient`.

    Same attributes as :class:`Session`: ``id``, ``token``, ``kind``,
    ``created_at``, ``label``, ``data``.
    """

    def __init__(self, client: AsyncClient, view: Mapping[str, Any], token: str | None) -> None:
        super().__init__(view, token)
        self._client = client

    async def info(self) -> dict[str, Any]:
        """``GET /v1/sessions/{id}``; see :meth:`Session.info`."""
        view = await self._client._call(_api.get_session(self.id, self.token))
        self.data = dict(view)
        return view

    async def history(
        self,
        since: float | None = None,
        limit: int | None = None,
        *,
        since_seq: int | None = None,
        fields: Fields = None,
    ) -> list[Estimate]:
        """Recent estimates (``since``, ``since_seq``, ``fields``; a
        ``since_seq`` older than the history: :class:`HistoryGap`); see
        :meth:`Session.history`. Also :meth:`estimates`."""
        return await self._client._call(
            _api.history(self.id, since, limit, self.token, since_seq=since_seq, fields=fields)
        )

    #: The same as :meth:`history` (``GET .../estimates``).
    estimates = history

    async def post_samples(
        self, samples: Iterable[Sample], *, ndjson: bool = False, fields: Fields = None
    ) -> list[Estimate]:
        """A batch over HTTP; see :meth:`Session.post_samples`."""
        return await self._client._call(
            _api.post_samples(self.id, self.token, samples, ndjson, fields)
        )

    def stream(
        self,
        samples: Iterable[Sample] | AsyncIterable[Sample],
        *,
        batch: int = 100,
        max_in_flight: int = 4,
        resume: bool | ResumePolicy = False,
        fields: Fields = None,
        encoding: str = "json",
    ) -> AsyncGenerator[Estimate, None]:
        """Streams samples (a plain or an async iterable) over the producer
        WebSocket; an async iterator of their estimates, in order. Same
        batching, back-pressure, resumption (``resume``), ``fields``,
        ``encoding`` and errors as :meth:`Session.stream`.

        A frame is sent once ``batch`` samples are at hand (or the input
        ends): for a live source, use a small ``batch``. To close the socket
        promptly when you stop early, ``await`` its ``aclose()`` or wrap it in
        ``contextlib.aclosing``.
        """
        check_stream_args(batch, max_in_flight)
        query = _api.stream_query(fields, encoding)
        ledger = Ledger(batch, max_in_flight, policy_of(resume), cbor=is_cbor(encoding))
        return self._stream(samples, ledger, query, fields)

    async def _stream(
        self,
        samples: Iterable[Sample] | AsyncIterable[Sample],
        ledger: Ledger,
        query: dict[str, str],
        fields: Fields,
    ) -> AsyncGenerator[Estimate, None]:
        # The driver of the sans-I/O stream (sved._stream): performs its operations.
        recover_fields, strip_t = _api.recovery_fields(fields)
        it: Iterator[Sample] | AsyncIterator[Sample] = (
            samples.__aiter__() if isinstance(samples, AsyncIterable) else iter(samples)
        )
        machine = produce(ledger, self.id, self._client.timeout)
        ws: ClientConnection | None = None
        reply: Any = None
        error: Exception | None = None
        try:
            while True:
                try:
                    op = machine.send(reply) if error is None else machine.throw(error)
                except StopIteration:
                    return
                reply, error = None, None
                if isinstance(op, Emit):
                    for estimate in op.estimates:
                        # Read back from the history with the t they were matched by.
                        yield _api.without_t(estimate) if strip_t else estimate
                    continue
                try:
                    if isinstance(op, Recv):
                        assert ws is not None
                        reply = await self._recv(ws)
                    elif isinstance(op, Send):
                        assert ws is not None
                        await ws.send(op.text)
                    elif isinstance(op, Pull):
                        reply = await _take(it, op.count)
                    elif isinstance(op, Connect):
                        if ws is not None:
                            await ws.close()
                            ws = None
                        ws = await self._client._ws_connect(
                            session_path(self.id, "/stream"), self.token, query
                        )
                    elif isinstance(op, Sleep):
                        await asyncio.sleep(op.seconds)
                    elif isinstance(op, GetInfo):
                        reply = await self.info()
                    elif isinstance(op, GetHistory):
                        reply = await self.history(op.since, op.limit, fields=recover_fields)
                except Exception as e:
                    error = e
        finally:
            machine.close()
            if ws is not None:
                await ws.close()

    async def _recv(self, ws: ClientConnection) -> str | bytes:
        try:
            return await asyncio.wait_for(ws.recv(), self._client.timeout)
        except asyncio.TimeoutError:
            raise TimeoutError from None  # the same type on every Python version

    async def send_file(
        self, path: PathLike, *, batch: int = 100, max_in_flight: int = 4
    ) -> list[Estimate]:
        """Streams a JSON-lines file of samples; returns all its estimates."""
        return [
            e
            async for e in self.stream(read_samples(path), batch=batch, max_in_flight=max_in_flight)
        ]

    async def reset(
        self,
        *,
        t: float | None = None,
        x0: Vector | None = None,
        p0: Matrix | None = None,
        p0_inv: Matrix | None = None,
        probabilities: Vector | None = None,
    ) -> Estimate:
        """Restarts the estimator from a stated set; see :meth:`Session.reset`."""
        return await self._client.reset(
            self, t=t, x0=x0, p0=p0, p0_inv=p0_inv, probabilities=probabilities
        )

    async def set_model(self, model: Mapping[str, Any], reset: bool = False) -> dict[str, Any]:
        """Gives the session another model; see :meth:`Session.set_model`."""
        return await self._client.set_model(self, model, reset)

    async def state(self) -> StateExport:
        """Exports the session's model and estimator state; see :meth:`Session.state`."""
        return await self._client.state(self)

    async def predict(self, t: float) -> Estimate:
        """The Estimate at ``t``, nothing changed; see :meth:`Session.predict`."""
        return await self._client.predict(self, t)

    @overload
    def subscribe(
        self,
        on_lagged: None = None,
        *,
        timeout: float | None = None,
        on_event: None = None,
        on_gap: Callable[[Gap], object] | None = None,
        since_seq: int | None = None,
        epoch: str | None = None,
        fields: Fields = None,
        encoding: str = "json",
        resume: bool | ResumePolicy = False,
    ) -> AsyncSubscription[Estimate | Lagged | ControlEvent]: ...

    @overload
    def subscribe(
        self,
        on_lagged: Callable[[int], object],
        *,
        timeout: float | None = None,
        on_event: None = None,
        on_gap: Callable[[Gap], object] | None = None,
        since_seq: int | None = None,
        epoch: str | None = None,
        fields: Fields = None,
        encoding: str = "json",
        resume: bool | ResumePolicy = False,
    ) -> AsyncSubscription[Estimate | ControlEvent]: ...

    @overload
    def subscribe(
        self,
        on_lagged: None = None,
        *,
        timeout: float | None = None,
        on_event: Callable[[ControlEvent], object],
        on_gap: Callable[[Gap], object] | None = None,
        since_seq: int | None = None,
        epoch: str | None = None,
        fields: Fields = None,
        encoding: str = "json",
        resume: bool | ResumePolicy = False,
    ) -> AsyncSubscription[Estimate | Lagged]: ...

    @overload
    def subscribe(
        self,
        on_lagged: Callable[[int], object],
        *,
        timeout: float | None = None,
        on_event: Callable[[ControlEvent], object],
        on_gap: Callable[[Gap], object] | None = None,
        since_seq: int | None = None,
        epoch: str | None = None,
        fields: Fields = None,
        encoding: str = "json",
        resume: bool | ResumePolicy = False,
    ) -> AsyncSubscription[Estimate]: ...

    def subscribe(
        self,
        on_lagged: Callable[[int], object] | None = None,
        *,
        timeout: float | None = None,
        on_event: Callable[[ControlEvent], object] | None = None,
        on_gap: Callable[[Gap], object] | None = None,
        since_seq: int | None = None,
        epoch: str | None = None,
        fields: Fields = None,
        encoding: str = "json",
        resume: bool | ResumePolicy = False,
    ) -> AsyncSubscription[Any]:
        """Subscribes to every estimate of the session (and its control
        events), each once and in seq order: ``since_seq``/``epoch`` to
        start after a seq, ``fields``, ``encoding``, ``resume`` (reopen a
        lost socket after the last seq delivered), ``on_gap``; see
        :meth:`Session.subscribe`.

        Returns an :class:`AsyncSubscription`, live once it is open:
        ``async with session.subscribe() as sub:`` or
        ``sub = await session.subscribe()``; then ``async for item in sub``.
        """
        return AsyncSubscription(
            self._client,
            self.id,
            on_lagged,
            timeout,
            self.token,
            on_event,
            on_gap=on_gap,
            since_seq=since_seq,
            epoch=epoch,
            fields=fields,
            encoding=encoding,
            policy=policy_of(resume),
        )

    async def delete(self) -> None:
        """Ends the session (needs the token)."""
        await self._client.delete(self)


class AsyncSubscription(SubscriptionState, Generic[T]):
    """A subscriber WebSocket as an async iterator of estimates (and
    :class:`Lagged` and :class:`Gap` notices when no ``on_lagged`` /
    ``on_gap`` callback was given, and :class:`ControlEvent` items when no
    ``on_event`` callback was given).

    Open it with ``await`` or ``async with`` (iterating opens it too, but
    then estimates produced before the first ``__anext__`` are not seen,
    unless it starts after a seq). Iteration ends when the server closes
    the socket normally (the session was deleted) or after :meth:`aclose`;
    any other drop raises :class:`ConnectionLost`, unless the subscription
    is resumable (``resume=``): it then reopens after the last seq delivered.

    Attributes: those of :class:`Subscription` (``received``, ``missed``,
    ``events``, ``gaps``, ``last_seq``, ``epoch``, ``reconnects``,
    ``duplicates``).
    """

    def __init__(
        self,
        client: AsyncClient,
        session_id: str,
        on_lagged: Callable[[int], object] | None,
        timeout: float | None,
        token: str | None = None,
        on_event: Callable[[ControlEvent], object] | None = None,
        *,
        on_gap: Callable[[Gap], object] | None = None,
        since_seq: int | None = None,
        epoch: str | None = None,
        fields: Fields = None,
        encoding: str = "json",
        policy: ResumePolicy | None = None,
    ) -> None:
        super().__init__(
            session_id,
            on_lagged,
            on_event,
            on_gap,
            since_seq=since_seq,
            epoch=epoch,
            fields=fields,
            encoding=encoding,
            policy=policy,
        )
        self._client = client
        self._token = token
        self._timeout = timeout
        self._ws: ClientConnection | None = None
        self._started = False

    async def _info(self) -> dict[str, Any]:
        return await self._client._call(_api.get_session(self._session_id, self._token))

    async def _connect(self) -> ClientConnection:
        return await self._client._ws_connect(
            session_path(self._session_id, "/subscribe"), self._token, self.query()
        )

    async def open(self) -> AsyncSubscription[T]:
        """Opens the socket (once); the subscription is live when this returns."""
        if not self._started:
            if self.needs_info():
                self.start(await self._info())
            self._ws = await self._connect()
            self._started = True
            self.opened(again=False)
        return self

    async def _resume(self) -> None:
        # Reopens a lost socket, with the policy's backoff.
        while True:
            await asyncio.sleep(self.next_delay())
            try:
                self.reopen(await self._info())
                self._ws = await self._connect()
            except Exception as e:
                self.attempt_failed(e)
                continue
            self.resumed()
            return

    async def reconnect(self) -> None:
        """Closes the socket and opens another that resumes after the last
        seq delivered; see :meth:`Subscription.reconnect`."""
        if self._closed:
            raise ValueError("the subscription is closed")
        if not self._started:
            await self.open()
            return
        if self._ws is not None:
            await self._ws.close()
            self._ws = None
        self.reopen(await self._info())
        self._ws = await self._connect()
        self.opened(again=True)

    def __await__(self) -> Generator[Any, None, AsyncSubscription[T]]:
        return self.open().__await__()

    async def __aenter__(self) -> AsyncSubscription[T]:
        return await self.open()

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.aclose()

    def __aiter__(self) -> AsyncSubscription[T]:
        return self

    async def __anext__(self) -> T:
        if not self._started:
            await self.open()
        while not self._closed:
            if self._ws is None:
                await self._resume()
            ws = self._ws
            assert ws is not None
            try:
                data = await asyncio.wait_for(ws.recv(), self._timeout)
            except ConnectionClosed as e:
                lost = self.ended(e)
                if lost is None:
                    raise StopAsyncIteration from None
                if self._closed:
                    raise lost from None
                self._ws = None
                continue
            except asyncio.TimeoutError:
                raise self.timed_out(self._timeout) from None
            deliver, item = self.frame(data)
            if deliver:
                return cast(T, item)
        raise StopAsyncIteration

    async def aclose(self) -> None:
        """Closes the socket (normal closure); iteration ends."""
        self._closed = True
        if self._ws is not None:
            await self._ws.close()
