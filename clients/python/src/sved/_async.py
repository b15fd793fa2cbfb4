"""The asyncio client: :class:`AsyncClient`, :class:`AsyncSession`,
:class:`AsyncSubscription`."""

from __future__ import annotations

import asyncio
import time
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
from contextlib import aclosing
from itertools import islice
from types import TracebackType
from typing import Any, Generic, TypeVar, cast, overload

import httpx
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidStatus

from ._errors import ConnectionLost, ProtocolError, ServerError
from ._models import hts_model
from ._resume import Ledger, Outage, Plan, ResumePolicy, is_transient, last_t_of, policy_of
from ._sync import DEFAULT_URL, MAX_MESSAGE, _check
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

__all__ = ["AsyncClient", "AsyncSession", "AsyncSubscription"]

T = TypeVar("T")


def _json(resp: httpx.Response, what: str) -> Any:
    return loads(resp.content, what)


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

    #: The HTS model helper, also available as :func:`sved.hts_model`.
    hts_model = staticmethod(hts_model)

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

    async def _request(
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
        resp = await self._http.request(
            method, path, content=content, headers=headers, params=params
        )
        return _check(resp)

    async def _ws_connect(self, path: str, token: str | None) -> ClientConnection:
        url = ws_url(self.url, path)
        try:
            return await connect(
                url,
                additional_headers=auth_headers(token, self.api_key),
                max_size=MAX_MESSAGE,
                open_timeout=self.timeout,
                compression=None,
            )
        except InvalidStatus as e:
            raise ServerError.from_body(
                e.response.status_code, bytes(e.response.body or b"")
            ) from None

    async def health(self) -> dict[str, Any]:
        """``GET /healthz``."""
        return cast(dict[str, Any], _json(await self._request("GET", "/healthz"), "healthz"))

    async def create_session(
        self, model: Mapping[str, Any], label: str | None = None
    ) -> AsyncSession:
        """Creates an estimator session; see :meth:`Client.create_session`."""
        body: dict[str, Any] = {"model": dict(model)}
        if label is not None:
            body["label"] = label
        view = _json(await self._request("POST", "/v1/sessions", body=body), "session")
        return AsyncSession(self, view, view.get("token"))

    async def start_simulation(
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
    ) -> AsyncSession:
        """Starts a simulator session; see :meth:`Client.start_simulation`."""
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
        view = _json(await self._request("POST", "/v1/simulations", body=body), "session")
        return AsyncSession(self, view, view.get("token"))

    async def sessions(self) -> list[dict[str, Any]]:
        """``GET /v1/sessions``: every session's summary, oldest first."""
        resp = await self._request("GET", "/v1/sessions")
        return cast(list[dict[str, Any]], _json(resp, "sessions"))

    async def session(self, session_id: str, token: str | None = None) -> AsyncSession:
        """A handle on an existing session; see :meth:`Client.session`."""
        view = _json(await self._request("GET", session_path(session_id)), "session")
        return AsyncSession(self, view, token)

    async def delete(self, session: AsyncSession | str, token: str | None = None) -> None:
        """Ends a session; see :meth:`Client.delete`."""
        if isinstance(session, AsyncSession):
            session_id, token = session.id, token if token is not None else session.token
        else:
            session_id = session
        await self._request("DELETE", session_path(session_id), token=token)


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


class AsyncSession:
    """One session on the server, as seen by an :class:`AsyncClient`.

    Same attributes as :class:`Session`: ``id``, ``token``, ``kind``,
    ``created_at``, ``label``, ``data``.
    """

    def __init__(self, client: AsyncClient, view: Mapping[str, Any], token: str | None) -> None:
        self._client = client
        self.id: str = str(view["id"])
        self.token = token
        self.kind: str = str(view.get("kind", ""))
        self.created_at: str | None = view.get("created_at")
        self.label: str | None = view.get("label")
        self.data: dict[str, Any] = {k: v for k, v in view.items() if k != "token"}

    def __repr__(self) -> str:
        return (
            f"AsyncSession(id={self.id!r}, kind={self.kind!r}, "
            f"token={'***' if self.token else None})"
        )

    async def info(self) -> dict[str, Any]:
        """``GET /v1/sessions/{id}``; see :meth:`Session.info`."""
        view = _json(await self._client._request("GET", session_path(self.id)), "session")
        self.data = dict(view)
        return cast(dict[str, Any], view)

    async def history(self, since: float | None = None, limit: int | None = None) -> list[Estimate]:
        """Recent estimates; see :meth:`Session.history`."""
        params: dict[str, Any] = {}
        if since is not None:
            params["since"] = repr(float(since))
        if limit is not None:
            params["limit"] = int(limit)
        resp = await self._client._request(
            "GET", session_path(self.id, "/estimates"), params=params
        )
        value = _json(resp, "estimates")
        if not isinstance(value, list):
            raise ProtocolError(f"estimates: expected an array, got {str(value)[:200]}")
        return cast(list[Estimate], value)

    async def post_samples(
        self, samples: Iterable[Sample], *, ndjson: bool = False
    ) -> list[Estimate]:
        """A batch over HTTP; see :meth:`Session.post_samples`."""
        content, count, ctype = batch_body(samples, ndjson)
        resp = await self._client._request(
            "POST",
            session_path(self.id, "/samples"),
            token=self.token,
            content=content,
            content_type=ctype,
        )
        return estimates_of(_json(resp, "samples answer"), count, "samples answer")

    def stream(
        self,
        samples: Iterable[Sample] | AsyncIterable[Sample],
        *,
        batch: int = 100,
        max_in_flight: int = 4,
        resume: bool | ResumePolicy = False,
    ) -> AsyncGenerator[Estimate, None]:
        """Streams samples (a plain or an async iterable) over the producer
        WebSocket; an async iterator of their estimates, in order. Same
        batching, back-pressure, resumption (``resume``) and errors as
        :meth:`Session.stream`.

        A frame is sent once ``batch`` samples are at hand (or the input
        ends): for a live source, use a small ``batch``. To close the socket
        promptly when you stop early, ``await`` its ``aclose()`` or wrap it in
        ``contextlib.aclosing``.
        """
        check_stream_args(batch, max_in_flight)
        ledger = Ledger(batch, max_in_flight, policy_of(resume))
        return self._stream(samples, ledger)

    async def _stream(
        self, samples: Iterable[Sample] | AsyncIterable[Sample], ledger: Ledger
    ) -> AsyncGenerator[Estimate, None]:
        it: Iterator[Sample] | AsyncIterator[Sample] = (
            samples.__aiter__() if isinstance(samples, AsyncIterable) else iter(samples)
        )
        policy = ledger.policy
        outage: Outage | None = None
        while True:
            plan: Plan | None = None
            recovered = 0
            if outage is not None and ledger.unacked:
                try:
                    plan = ledger.plan(last_t_of(await self.info()))
                    got = await self.history(plan.since, plan.recover) if plan.recover else []
                except Exception as e:
                    if not is_transient(e):
                        raise
                    outage = await self._backoff(ledger, outage, e)
                    continue
                recovered = plan.recover
                for estimate in ledger.recover(plan, got):
                    yield estimate
            try:
                ws = await self._client._ws_connect(session_path(self.id, "/stream"), self.token)
            except Exception as e:
                if policy is None or not is_transient(e):
                    raise
                outage = await self._backoff(ledger, outage, e)
                continue
            pipe = ledger.pipeline(resuming=outage is not None)
            if outage is not None and policy is not None and policy.on_resume is not None:
                policy.on_resume(ledger.resumed(outage, plan, recovered, time.monotonic()))
            try:
                async with aclosing(self._run(ws, it, ledger, pipe)) as run:
                    async for estimate in run:
                        yield estimate
                return
            except ConnectionLost as e:
                if policy is None:
                    raise
                if pipe.answered:
                    outage = None  # that outage is over: this one is new
                outage = await self._backoff(ledger, outage, e)
            finally:
                await ws.close()

    async def _backoff(self, ledger: Ledger, outage: Outage | None, exc: BaseException) -> Outage:
        """Counts a failed attempt and sleeps before the next, or raises the
        final :class:`ConnectionLost`."""
        assert ledger.policy is not None
        if outage is None:
            outage = Outage(ledger.policy, exc, time.monotonic())
        outage.failed(exc)
        delay = outage.next_delay(time.monotonic())
        if delay is None:
            raise ledger.gave_up(outage) from None
        await asyncio.sleep(delay)
        return outage

    async def _run(
        self,
        ws: ClientConnection,
        it: Iterator[Sample] | AsyncIterator[Sample],
        ledger: Ledger,
        pipe: Pipeline,
    ) -> AsyncGenerator[Estimate, None]:
        done = False
        broken: ConnectionClosed | None = None
        while True:
            while not done and broken is None and pipe.can_send():
                chunk = ledger.to_resend()
                if not chunk:
                    chunk = await _take(it, ledger.batch)
                    if not chunk:
                        done = True
                        break
                    ledger.retain(chunk)
                text = pipe.frame(chunk)
                try:
                    await ws.send(text)
                except ConnectionClosed as e:
                    pipe.unsend()
                    broken = e
            if not pipe.pending:
                if broken is not None:
                    raise pipe.lost(broken)
                return
            result = pipe.answer(await self._recv(ws, pipe))
            if isinstance(result, ServerError):
                if ledger.resync_needed(pipe, result):
                    raise pipe.stale(result)
                raise await self._refused(ws, pipe, result)
            ledger.ack(result)
            for estimate in result:
                yield estimate

    async def _recv(self, ws: ClientConnection, pipe: Pipeline) -> str | bytes:
        timeout = self._client.timeout
        try:
            return await asyncio.wait_for(ws.recv(), timeout)
        except ConnectionClosed as e:
            raise pipe.lost(e) from None
        except asyncio.TimeoutError:
            raise TimeoutError(
                f"no answer from the server within {timeout} s on the stream of session "
                f"{self.id} ({pipe.acked} of {pipe.sent} samples acknowledged)"
            ) from None

    async def _refused(self, ws: ClientConnection, pipe: Pipeline, err: ServerError) -> ServerError:
        applied = refused = 0
        while pipe.pending:
            count = pipe.pending[0][1]
            r = pipe.answer(await self._recv(ws, pipe))
            if isinstance(r, ServerError):
                refused += 1
            else:
                applied += count
        return pipe.refused(err, applied, refused)

    async def send_file(
        self, path: PathLike, *, batch: int = 100, max_in_flight: int = 4
    ) -> list[Estimate]:
        """Streams a JSON-lines file of samples; returns all its estimates."""
        return [
            e
            async for e in self.stream(read_samples(path), batch=batch, max_in_flight=max_in_flight)
        ]

    @overload
    def subscribe(
        self, on_lagged: None = None, *, timeout: float | None = None
    ) -> AsyncSubscription[Estimate | Lagged]: ...

    @overload
    def subscribe(
        self, on_lagged: Callable[[int], object], *, timeout: float | None = None
    ) -> AsyncSubscription[Estimate]: ...

    def subscribe(
        self, on_lagged: Callable[[int], object] | None = None, *, timeout: float | None = None
    ) -> AsyncSubscription[Any]:
        """Subscribes to every estimate of the session; see
        :meth:`Session.subscribe`.

        Returns an :class:`AsyncSubscription`, live once it is open:
        ``async with session.subscribe() as sub:`` or
        ``sub = await session.subscribe()``; then ``async for item in sub``.
        """
        return AsyncSubscription(self._client, self.id, on_lagged, timeout)

    async def delete(self) -> None:
        """Ends the session (needs the token)."""
        await self._client.delete(self)


class AsyncSubscription(Generic[T]):
    """A subscriber WebSocket as an async iterator of estimates (and
    :class:`Lagged` notices when no ``on_lagged`` callback was given).

    Open it with ``await`` or ``async with`` (iterating opens it too, but
    then estimates produced before the first ``__anext__`` are not seen).
    Iteration ends when the server closes the socket normally (the session
    was deleted) or after :meth:`aclose`; any other drop raises
    :class:`ConnectionLost`.

    Attributes:
        received: Estimates received so far.
        missed: Estimates the server reported as missed (lagged) so far.
    """

    def __init__(
        self,
        client: AsyncClient,
        session_id: str,
        on_lagged: Callable[[int], object] | None,
        timeout: float | None,
    ) -> None:
        self._client = client
        self._session_id = session_id
        self._on_lagged = on_lagged
        self._timeout = timeout
        self._ws: ClientConnection | None = None
        self._closed = False
        self.received = 0
        self.missed = 0

    async def open(self) -> AsyncSubscription[T]:
        """Opens the socket (once); the subscription is live when this returns."""
        if self._ws is None:
            self._ws = await self._client._ws_connect(
                session_path(self._session_id, "/subscribe"), None
            )
        return self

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
        ws = self._ws if self._ws is not None else (await self.open())._ws
        assert ws is not None
        while True:
            if self._closed:
                raise StopAsyncIteration
            try:
                text = await asyncio.wait_for(ws.recv(), self._timeout)
            except ConnectionClosed as e:
                self._closed = True
                code, reason = close_info(e)
                if code == 1000:
                    raise StopAsyncIteration from None
                raise ConnectionLost(
                    f"subscription to session {self._session_id} lost "
                    f"({describe_close(code, reason)}) after {self.received} estimates",
                    close_code=code,
                    close_reason=reason,
                ) from None
            except asyncio.TimeoutError:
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

    async def aclose(self) -> None:
        """Closes the socket (normal closure); iteration ends."""
        self._closed = True
        if self._ws is not None:
            await self._ws.close()
