"""The synchronous client: :class:`Client`, :class:`Session`, :class:`Subscription`."""

from __future__ import annotations

import time
from collections.abc import Callable, Generator, Iterable, Mapping, Sequence
from itertools import islice
from types import TracebackType
from typing import Any, Generic, TypeVar, cast, overload

import httpx
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import ClientConnection, connect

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

__all__ = ["Client", "Session", "Subscription"]

T = TypeVar("T")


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

    def _call(self, call: Call[T]) -> T:
        resp = self._request(call.method, call.path, call.content, call.headers, call.params)
        return call.result(resp.status_code, resp.content)

    def _request(
        self,
        method: str,
        path: str,
        content: str | None,
        headers: dict[str, str],
        params: dict[str, Any] | None,
    ) -> httpx.Response:
        """One request, sent again while a cluster answers ``session_moved``."""
        resp = self._http.request(method, path, content=content, headers=headers, params=params)
        for delay in _api.moved_delays():
            if not _api.moved(resp.status_code, resp.content):
                break
            time.sleep(delay)
            resp = self._http.request(method, path, content=content, headers=headers, params=params)
        return resp

    def _ws_connect(
        self, path: str, token: str | None, query: Mapping[str, str] | None = None
    ) -> ClientConnection:
        up = Upgrade.of(self.url, path, token, self.api_key, query)
        try:
            # Entering the context is what every websockets version supports
            # (>= 17 warns when connect() is not used as a context manager);
            # the connection is closed by its owner with close().
            return connect(
                up.url,
                additional_headers=up.headers,
                max_size=MAX_MESSAGE,
                open_timeout=self.timeout,
                compression=None,
            ).__enter__()
        except InvalidStatus as e:
            raise Upgrade.refused(e.response.status_code, e.response.body) from None

    # -- API ----------------------------------------------------------------

    def health(self) -> dict[str, Any]:
        """``GET /healthz``: ``{"status", "version", "sessions", "uptime_seconds"}``."""
        return self._call(_api.health())

    def create_session(
        self,
        model: Mapping[str, Any],
        label: str | None = None,
        *,
        diagnostics: bool | None = None,
        state: Mapping[str, Any] | None = None,
        reorder_window: float | None = None,
    ) -> Session:
        """Creates an estimator session (``POST /v1/sessions``).

        Args:
            model: A Model object: :func:`hts_model`, :func:`linear_model`,
                :func:`parametric_model`, an :meth:`example`, or a dict.
            label: Free text shown in listings.
            diagnostics: ``True``: every estimate carries ``diagnostics``
                (innovation, energy, budget, budget share, the filters'
                log-likelihoods; see :func:`sved.diagnostics_of`). Server
                default off.
            state: An estimator state to continue from: the ``state`` of
                :meth:`Session.state` (with that export's ``model``; see
                :meth:`import_state`). The session's ``last_t`` is then the
                state's time.
            reorder_window: Seconds a sample may come late (server default
                0: a sample before the session's ``last_t`` is refused as
                stale). A late sample within the window is put in its place:
                its producer gets its estimate (a new seq), and the
                estimates of the samples after it are revised: subscribers
                and the history get new estimates of them that carry
                ``revises`` (the seq each replaces). :class:`sved.Timeline`
                applies them.

        Returns:
            The new :class:`Session`, holding its write token.

        Raises:
            ServerError: ``invalid_model`` (422) if the model is refused,
                ``invalid_state`` (422) if the state does not fit it.
        """
        view = self._call(
            _api.create_session(
                model, label, diagnostics=diagnostics, state=state, reorder_window=reorder_window
            )
        )
        return Session(self, view, view.get("token"))

    def import_state(self, exported: Mapping[str, Any], label: str | None = None) -> Session:
        """Creates a session that continues an exported one exactly
        (``POST /v1/sessions`` with the answer of :meth:`Session.state`):
        given the same samples, its estimates are the original's, to the bit.

        Args:
            exported: ``{"model", "state", "diagnostics"}``, as :meth:`state`
                returns it (or as read from a file).
            label: Free text shown in listings.

        Raises:
            ServerError: ``invalid_state`` (422) if the state does not parse
                or fit the model.
        """
        view = self._call(_api.import_state(exported, label))
        return Session(self, view, view.get("token"))

    def reset(
        self,
        session: Session | str,
        token: str | None = None,
        *,
        t: float | None = None,
        x0: Vector | None = None,
        p0: Matrix | None = None,
        p0_inv: Matrix | None = None,
        probabilities: Vector | None = None,
    ) -> Estimate:
        """Restarts a session's estimator (``POST /v1/sessions/{id}/reset``);
        see :meth:`Session.reset`.

        Args:
            session: A :class:`Session` (its token is used) or a session id.
            token: The write token, when ``session`` is an id.
        """
        sid, tok = _api.target_of(session, token)
        body = _api.reset_body(t, x0, p0, p0_inv, probabilities)
        return self._call(_api.reset(sid, tok, body))

    def set_model(
        self,
        session: Session | str,
        model: Mapping[str, Any],
        reset: bool = False,
        *,
        token: str | None = None,
    ) -> dict[str, Any]:
        """Gives a session another model (``PUT /v1/sessions/{id}/model``);
        see :meth:`Session.set_model`. ``token``: when ``session`` is an id."""
        sid, tok = _api.target_of(session, token)
        view = self._call(_api.set_model(sid, tok, model, reset))
        if isinstance(session, Session):
            session.data = {k: v for k, v in view.items() if k != "token"}
        return view

    def state(self, session: Session | str, token: str | None = None) -> StateExport:
        """Exports a session's model and estimator state
        (``GET /v1/sessions/{id}/state``, needs the token); see :meth:`Session.state`."""
        return self._call(_api.get_state(*_api.target_of(session, token)))

    def predict(self, session: Session | str, t: float, token: str | None = None) -> Estimate:
        """The estimate a session would give at ``t``, nothing changed
        (``GET /v1/sessions/{id}/predict?t=``); see :meth:`Session.predict`."""
        sid, tok = _api.target_of(session, token)
        return self._call(_api.predict(sid, t, tok))

    def start_simulation(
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
    ) -> Session:
        """Starts a simulator session (``POST /v1/simulations``): the server
        simulates a system and feeds its own estimator with the samples;
        subscribers get each estimate with ``"truth"`` (the true state, one
        entry per state) added.

        Two forms. The HTS (no ``model``, or an ``"hts"`` one): a rider of
        ``mass`` kg, with ``identification``, ``disturbance``, ``noise``
        ``(theta, rate)``. Any linear or parametric ``model``
        (:func:`linear_model`, :func:`parametric_model`, an example of
        :meth:`examples`): the true system is the model itself, with the
        parameter at ``theta``, driven by ``input``, with ``process_noise``
        through B1 and ``noise`` on the outputs. A model that sets no
        ``forgetting`` gets 0.1 (shown in the session's ``model``).

        Args:
            mass: True rider mass, kg (HTS only, required there).
            duration: Length of the run, s (server default 20).
            speed: Simulated seconds per wall-clock second; 0 runs as fast as
                possible (server default 1).
            seed: Noise seed (server default 1).
            identification: Online identification (server default on); HTS
                only, and only without ``model``.
            disturbance: Sinusoid on the measured angle (HTS only):
                ``{"amplitude": rad, "frequency": Hz}`` or ``(amplitude, frequency)``.
            noise: Measurement-noise standard deviations, one per output
                (HTS: ``(theta, rate)``).
            model: The estimator's model: ``"hts"`` (default the paper's),
                ``"linear"`` or ``"parametric"``.
            initial_state: True initial state, one entry per state.
            label: Free text.
            theta: The true parameter of a parametric model (required
                there; within its grid).
            process_noise: Standard deviations of the process noise, one per
                column of B1 (linear and parametric models).
            input: The known input u: ``{"kind": "multisine", "amplitude"?}``,
                ``{"kind": "sine", "amplitude", "frequency"}``,
                ``{"kind": "step", "amplitude"}``, ``{"kind": "zero"}``, or
                the kind alone as a string (linear and parametric models).
            period: Sample period, s (linear and parametric models).

        Returns:
            The :class:`Session` (kind ``"simulation"``: read-only, its samples
            come from the simulator).

        Raises:
            ServerError: ``invalid_request`` (400) naming the field (e.g.
                ``theta: required for a parametric model``), or
                ``invalid_model`` (422).
        """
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
        view = self._call(_api.start_simulation(spec))
        return Session(self, view, view.get("token"))

    def examples(self) -> list[dict[str, Any]]:
        """``GET /v1/examples``: the server's ready models, each
        ``{"name", "kind", "description", "links"}`` (e.g. ``hts_paper``,
        ``mass_spring_damper``)."""
        return self._call(_api.examples())

    def example(self, name: str) -> dict[str, Any]:
        """``GET /v1/examples/{name}``: one ready model, a Model object for
        :meth:`create_session` or :meth:`start_simulation`.

        Raises:
            ServerError: ``not_found`` (404) if there is no such example.
        """
        return self._call(_api.example(name))

    def sessions(self) -> list[dict[str, Any]]:
        """``GET /v1/sessions``: every session's summary (id, kind, label,
        created_at, status, model, counters, links), oldest first (the
        server's pages, followed by their ``Link: rel="next"`` headers).
        From a cluster's node, every session of the cluster, each with its
        ``node``; the counters only for that node's own."""
        call = _api.list_sessions()
        out: list[dict[str, Any]] = []
        path, params = call.path, call.params
        while True:
            resp = self._request("GET", path, None, call.headers, params)
            out.extend(call.result(resp.status_code, resp.content))
            next_page = resp.links.get("next", {}).get("url")
            if not next_page:
                return out
            path, params = next_page, None

    def session(self, session_id: str, token: str | None = None) -> Session:
        """A handle on an existing session (``GET /v1/sessions/{id}``).

        Args:
            session_id: The session's id.
            token: Its write token, if you have it (needed for samples,
                streams and delete; reading and subscribing need it only
                on a server run with ``--read-access token``).

        Raises:
            ServerError: ``not_found`` (404) if there is no such session.
        """
        view = self._call(_api.get_session(session_id, token))
        return Session(self, view, token)

    def delete(self, session: Session | str, token: str | None = None) -> None:
        """Ends a session (``DELETE /v1/sessions/{id}``); its sockets close.

        Args:
            session: A :class:`Session` (its token is used) or a session id.
            token: The write token, when ``session`` is an id.
        """
        self._call(_api.delete_session(*_api.target_of(session, token)))


class Session(SessionView):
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
        super().__init__(view, token)
        self._client = client

    def info(self) -> dict[str, Any]:
        """``GET /v1/sessions/{id}``: model, counters (``samples``,
        ``last_t``, ...), status and the ``latest`` estimate."""
        view = self._client._call(_api.get_session(self.id, self.token))
        self.data = dict(view)
        return view

    def history(
        self,
        since: float | None = None,
        limit: int | None = None,
        *,
        since_seq: int | None = None,
        fields: Fields = None,
    ) -> list[Estimate]:
        """Recent estimates from the server's bounded history
        (``GET /v1/sessions/{id}/estimates``), in seq order. Also
        :meth:`estimates`.

        Args:
            since: Only estimates with ``t > since`` (the first ``limit`` of them).
            limit: At most this many (without ``since`` or ``since_seq``:
                the latest ``limit``).
            since_seq: Only estimates with ``seq > since_seq`` (the first
                ``limit`` of them): to read on from the last seq read.
                Not with ``since``.
            fields: Only these top-level fields of each estimate (names, or
                ``"t,centre"``; see :data:`sved.FIELDS`).

        Raises:
            HistoryGap: ``since_seq`` is older than the history: it no
                longer holds ``since_seq + 1`` (HTTP 410; ``first_held``
                says where it starts).
        """
        return self._client._call(
            _api.history(self.id, since, limit, self.token, since_seq=since_seq, fields=fields)
        )

    #: The same as :meth:`history` (``GET .../estimates``).
    estimates = history

    def post_samples(
        self, samples: Iterable[Sample], *, ndjson: bool = False, fields: Fields = None
    ) -> list[Estimate]:
        """Processes a batch of samples over HTTP (``POST .../samples``), in
        order, all or nothing.

        Args:
            samples: Sample objects ``{"t", "y"?, "u"?}``; at most the server's
                ``--max-batch`` (default 10000).
            ndjson: Send NDJSON (``application/x-ndjson``) instead of a JSON array.
            fields: Only these top-level fields of each estimate (see
                :data:`sved.FIELDS`).

        Returns:
            One Estimate per sample (a late sample's: its own; the revised
            estimates of the samples after it go to subscribers and the
            history).

        Raises:
            ServerError: e.g. ``invalid_sample`` (422), ``stale_sample`` (409),
                ``unauthorized``/``forbidden`` (401/403); the batch changed nothing.
        """
        return self._client._call(_api.post_samples(self.id, self.token, samples, ndjson, fields))

    def stream(
        self,
        samples: Iterable[Sample],
        *,
        batch: int = 100,
        max_in_flight: int = 4,
        resume: bool | ResumePolicy = False,
        fields: Fields = None,
        encoding: str = "json",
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

        ``fields``: only these top-level fields of each estimate (names, or
        ``"t,centre"``; see :data:`sved.FIELDS`). ``encoding="cbor"``: the
        frames are binary CBOR both ways (the same schema; less to encode
        and parse than JSON).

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
        query = _api.stream_query(fields, encoding)
        ledger = Ledger(batch, max_in_flight, policy, cbor=is_cbor(encoding))
        return self._stream(samples, ledger, query, fields)

    def _stream(
        self,
        samples: Iterable[Sample],
        ledger: Ledger,
        query: dict[str, str],
        fields: Fields,
    ) -> Generator[Estimate, None, None]:
        # The driver of the sans-I/O stream (sved._stream): performs its operations.
        it = iter(samples)
        recover_fields, strip_t = _api.recovery_fields(fields)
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
                    # Estimates read back from the history have the t they
                    # were matched by: taken out when not asked for.
                    yield from (
                        (_api.without_t(e) for e in op.estimates) if strip_t else op.estimates
                    )
                    continue
                try:
                    if isinstance(op, Recv):
                        assert ws is not None
                        reply = self._recv(ws)
                    elif isinstance(op, Send):
                        assert ws is not None
                        ws.send(op.text)
                    elif isinstance(op, Pull):
                        reply = list(islice(it, op.count))
                    elif isinstance(op, Connect):
                        if ws is not None:
                            ws.close()
                            ws = None
                        ws = self._client._ws_connect(
                            session_path(self.id, "/stream"), self.token, query
                        )
                    elif isinstance(op, Sleep):
                        time.sleep(op.seconds)
                    elif isinstance(op, GetInfo):
                        reply = self.info()
                    elif isinstance(op, GetHistory):
                        reply = self.history(op.since, op.limit, fields=recover_fields)
                except Exception as e:
                    error = e
        finally:
            machine.close()
            if ws is not None:
                ws.close()

    def _recv(self, ws: ClientConnection) -> str | bytes:
        return ws.recv(timeout=self._client.timeout)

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
    ) -> Subscription[Estimate | Lagged | ControlEvent]: ...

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
    ) -> Subscription[Estimate | ControlEvent]: ...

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
    ) -> Subscription[Estimate | Lagged]: ...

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
    ) -> Subscription[Estimate]: ...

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
    ) -> Subscription[Any]:
        """Subscribes to every estimate the session produces, from any
        producer (``WS .../subscribe``), each once and in seq order. Sends
        the session's token, if the handle has one (needed under
        ``--read-access token``).

        The subscription is live when this returns: nothing produced after
        that is missed (unless the subscriber falls behind past the
        session's history).

        Args:
            on_lagged: Called with the number of estimates missed when the
                server reports that this subscriber fell behind. Without it,
                the subscription yields a :class:`Lagged` item instead.
            timeout: Seconds to wait for the next item before ``TimeoutError``
                (default: for ever).
            on_event: Called with each :class:`ControlEvent` (the session
                was reset or its model changed). Without it, the
                subscription yields the :class:`ControlEvent` as an item.
            on_gap: Called with each :class:`Gap` (the history no longer
                held the estimates after the seq the subscription started
                or resumed after). Without it, a gap goes where lagged
                notices go (``on_lagged`` with its ``missed``, else the
                :class:`Gap` as an item: it is a kind of :class:`Lagged`).
            since_seq: Start after this seq: first every estimate the
                history holds after it, then the live stream.
            epoch: The session's epoch that ``since_seq`` is of (its
                ``epoch``): if the session's differs (its history was
                lost), the subscription starts from what it holds, a
                :class:`Gap` saying what is lost.
            fields: Only these top-level fields of each estimate (names,
                or ``"t,centre"``; see :data:`sved.FIELDS`); ``seq`` and
                ``revises`` are always added (the subscription resumes by
                seq; a :class:`sved.Timeline` applies revisions by both).
            encoding: ``"cbor"``: binary CBOR frames (the same schema).
            resume: ``True`` or a :class:`ResumePolicy`: a lost socket
                (network drop, server restart; not the session's deletion)
                is reopened with backoff after the last seq delivered, so
                that every estimate is delivered exactly once, in order
                (what the history no longer holds by then: a :class:`Gap`).
                The subscription then starts after the session's ``seq``
                (read first) unless ``since_seq`` is given.

        Returns:
            A :class:`Subscription`: iterate it for estimates (and ``Lagged``
            and ``Gap`` notices and ``ControlEvent`` items); use it as a
            context manager or ``close()`` it. ``reconnect()`` reopens it
            after its last seq at any time.

        Raises:
            ServerError: The upgrade was refused (e.g. ``invalid_request``
                for an unknown field, ``not_found``).
        """
        sub: Subscription[Any] = Subscription(
            self._client,
            self.id,
            on_lagged,
            timeout,
            on_event,
            token=self.token,
            on_gap=on_gap,
            since_seq=since_seq,
            epoch=epoch,
            fields=fields,
            encoding=encoding,
            policy=policy_of(resume),
        )
        sub._open()
        return sub

    def reset(
        self,
        *,
        t: float | None = None,
        x0: Vector | None = None,
        p0: Matrix | None = None,
        p0_inv: Matrix | None = None,
        probabilities: Vector | None = None,
    ) -> Estimate:
        """Restarts the estimator from a stated set (``POST .../reset``,
        needs the token); what is not given comes from the model.

        The control last given stays held (it is the plant's input), and so
        do the history, the subscribers and the diagnostics setting; the
        session's ``last_t`` becomes ``t``. Subscribers get a
        :class:`ControlEvent` ``"reset"``. A simulation can be reset too,
        but only at its last sample time (no ``t``).

        Args:
            t: The restart time, not before ``last_t`` (default ``last_t``;
                before any sample, the model's ``t0``).
            x0: The centre (default the model's).
            p0: P0, or ``p0_inv`` = P0^-1 (default the model's).
            probabilities: The MMAE's probabilities, one per grid point,
                summing to 1 (models that identify; default the model's prior).

        Returns:
            The Estimate of the restarted set at ``t``.

        Raises:
            ServerError: ``invalid_reset`` (422) naming the field (``t``
                before ``last_t``, ``x0``'s length, a ``p0`` not positive
                definite, both ``p0`` and ``p0_inv``, ``probabilities``),
                ``invalid_request`` (400), ``unauthorized``/``forbidden``.
        """
        return self._client.reset(
            self, t=t, x0=x0, p0=p0, p0_inv=p0_inv, probabilities=probabilities
        )

    def set_model(self, model: Mapping[str, Any], reset: bool = False) -> dict[str, Any]:
        """Gives the session another model (``PUT .../model``, needs the token).

        Without ``reset``, the estimator's state (the set, the held control
        and, over the same grid, the MMAE's filters) carries over to the new
        model, which brings its own ``d``, noise weights and the rest. A
        model of another kind, dimensions or grid cannot take the state
        over: ``ServerError`` ``incompatible_model`` (409), and nothing
        changes; ``reset=True`` restarts the estimator with the new model at
        ``last_t`` instead. Subscribers get a :class:`ControlEvent` ``"model"``.

        Returns:
            The session's view with its new model (also in :attr:`data`);
            its ``latest`` is the estimate as the estimator now stands.

        Raises:
            ServerError: ``incompatible_model`` (409), ``invalid_model``
                (422), ``unauthorized``/``forbidden``.
        """
        return self._client.set_model(self, model, reset)

    def state(self) -> StateExport:
        """Exports the session's model and estimator state (``GET
        .../state``; needs the token whatever ``--read-access`` says):
        ``{"model", "state", "diagnostics"}``, JSON-ready. :meth:`Client.import_state`
        of it (on this server or another, or ``sved replay --state``)
        continues exactly where this session is."""
        return self._client.state(self)

    def predict(self, t: float) -> Estimate:
        """The Estimate the session would give at ``t`` if a sample without
        a measurement came then (``GET .../predict?t=``); the session does
        not change.

        Raises:
            ServerError: ``invalid_sample`` (422) if ``t`` is before
                ``last_t`` (or the interval is past the server's CPU budget).
        """
        return self._client.predict(self, t)

    def delete(self) -> None:
        """Ends the session (``DELETE /v1/sessions/{id}``, needs the token)."""
        self._client.delete(self)


class Subscription(SubscriptionState, Generic[T]):
    """An open subscriber WebSocket: an iterator of estimates (and
    :class:`Lagged` and :class:`Gap` notices when no ``on_lagged`` /
    ``on_gap`` callback was given, and :class:`ControlEvent` items when no
    ``on_event`` callback was given).

    Iteration ends when the server closes the socket normally (the session
    was deleted) or after :meth:`close`; any other drop raises
    :class:`ConnectionLost`, unless the subscription is resumable
    (``resume=``): it then reopens after the last seq delivered.

    Attributes:
        received: Estimates received so far (not counting control events).
        missed: Estimates the server reported as lost (lagged, gaps) so far.
        events: Control events (resets, model changes) received so far.
        gaps: Gap notices received so far.
        last_seq: The seq of the last estimate delivered (``None`` before
            the first, unless the subscription started after a seq).
        epoch: The session's epoch those seqs are of, when known.
        reconnects: Sockets opened after the first (resumptions and
            :meth:`reconnect`).
        duplicates: Estimates received again after a reconnection and
            not delivered (the server sends none; counted to tell).
    """

    def __init__(
        self,
        client: Client,
        session_id: str,
        on_lagged: Callable[[int], object] | None,
        timeout: float | None,
        on_event: Callable[[ControlEvent], object] | None = None,
        *,
        token: str | None = None,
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

    def _info(self) -> dict[str, Any]:
        return self._client._call(_api.get_session(self._session_id, self._token))

    def _connect(self) -> ClientConnection:
        return self._client._ws_connect(
            session_path(self._session_id, "/subscribe"), self._token, self.query()
        )

    def _open(self) -> None:
        # The first socket (a resumable subscription reads the session's seq and epoch first).
        if self.needs_info():
            self.start(self._info())
        self._ws = self._connect()
        self.opened(again=False)

    def _resume(self) -> None:
        # Reopens a lost socket, with the policy's backoff.
        while True:
            time.sleep(self.next_delay())
            try:
                self.reopen(self._info())
                self._ws = self._connect()
            except Exception as e:
                self.attempt_failed(e)
                continue
            self.resumed()
            return

    def reconnect(self) -> None:
        """Closes the socket and opens another that resumes after the last
        seq delivered (and its epoch): the estimates produced meanwhile are
        delivered from the history, none twice.

        Raises:
            ServerError: The session is gone (``not_found``), or the
                upgrade was refused.
        """
        if self._closed:
            raise ValueError("the subscription is closed")
        if self._ws is not None:
            self._ws.close()
            self._ws = None
        self.reopen(self._info())
        self._ws = self._connect()
        self.opened(again=True)

    def __iter__(self) -> Subscription[T]:
        return self

    def __next__(self) -> T:
        while not self._closed:
            if self._ws is None:
                self._resume()
            ws = self._ws
            assert ws is not None
            try:
                data = ws.recv(timeout=self._timeout)
            except ConnectionClosed as e:
                lost = self.ended(e)
                if lost is None:
                    raise StopIteration from None
                if self._closed:
                    raise lost from None
                self._ws = None
                continue
            except TimeoutError:
                raise self.timed_out(self._timeout) from None
            deliver, item = self.frame(data)
            if deliver:
                return cast(T, item)
        raise StopIteration

    def close(self) -> None:
        """Closes the socket (normal closure); iteration ends."""
        self._closed = True
        if self._ws is not None:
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
