openapi: 3.1.0
info:
  title: sved — set-valued state estimation service
  version: 0.1.0
  summary: Sessions of an IQC ellipsoidal state estimator with MMAE online identification, over HTTP and WebSocket.
  description: |
    The machine-readable form of the service contract (docs/api.md). Bodies are the
    Model, Sample and Estimate objects of docs/estimator.md section 6.

    **Sessions.** An *estimator* session is fed by clients (HTTP batches or a
    producer WebSocket). A *simulation* session is fed by the server's own
    simulator at real time × `speed` (the HTS's nonlinear plant for an `hts`
    model, the true linear system for a `linear` or `parametric` one); its
    estimates carry `truth`.

    **Models.** Three kinds (the `Model` schema): `hts` (the paper's Human
    Transport System, rider mass identified online), `linear` (any linear
    uncertain system) and `parametric` (a linear system whose A and B2
    depend on one unknown parameter, identified online over a grid,
    docs/estimator.md section 8). Every kind takes `forgetting` (docs/estimator.md
    section 7) for runs of hours. Ready models to start from are served by
    `GET /v1/examples`.

    **Security.** Creating a session returns its `token`, shown only once. Writes
    (samples, stream, delete, reset, model) and the export of a session's
    state need `Authorization: Bearer <token>`; WebSocket
    clients that cannot set headers may pass `?token=`. Reads (a session, its
    estimates, its `/subscribe` WebSocket) are public by default
    (`--read-access public`); with `--read-access token` (`SVED_READ_ACCESS`)
    they need the session's token too, given the same way, and are refused
    exactly like writes (401 `unauthorized` without a token, 403 `forbidden`
    with a wrong one or another session's). `GET /v1/sessions` then still
    lists every session, but only its `id`, `kind`, `created_at`, `status`
    and `links` (`SessionSummary`): enough to find a session, nothing that
    reading it needs the token for (label, model, counters, estimates). An
    operator may also require an API key (`--api-key` / `SVED_API_KEY`) on every
    `/v1` path and `/metrics`: header `X-Api-Key` or `?api_key=`. `/`, `/healthz`,
    `/readyz` and `/openapi.yaml` never need it. The server listens on 127.0.0.1 unless
    told otherwise (`--listen`). Tokens are 256 random bits, kept only as a
    SHA-256 digest, compared in constant time and never logged.

    **CORS.** By default no cross-origin page may call the API: answers carry
    no `Access-Control-Allow-Origin` and a preflight (`OPTIONS`) is refused, so
    only the dashboard the server serves itself (same origin) works.
    `--cors-origin <scheme://host[:port]>` (repeatable, or comma-separated in
    `SVED_CORS_ORIGIN`) allows those origins (methods GET, POST, PUT, DELETE;
    headers `Authorization`, `Content-Type`, `X-Api-Key`); `*` allows any.

    **WebSocket origins.** CORS does not apply to WebSockets, so the server
    checks the `Origin` header browsers send on an upgrade (against
    cross-site WebSocket hijacking): an upgrade whose `Origin` is neither the
    server's own (the same host and port as the request's `Host`) nor one of
    the `--cors-origin` origins (`*`: any) is refused with 403 `forbidden`,
    before anything else is checked. An upgrade without `Origin` (curl,
    Python, other non-browser clients) is not affected. Behind a proxy that
    rewrites `Host`, add the public origin to `--cors-origin`.

    **Errors.** Every 4xx/5xx body is `{"error": {"code", "message"}}` with a
    stable `code` (see the `ErrorCode` schema) and a message naming the field or
    the sample index. Bad input changes no state: a batch with one bad sample is
    rejected whole, before any of it is applied.

    **Limits** (flags of `sved serve`, each with an environment variable):

    | limit | flag | env | default | when exceeded |
    | --- | --- | --- | --- | --- |
    | request body | `--max-body-bytes` | `SVED_MAX_BODY_BYTES` | 8388608 | 413 `payload_too_large` |
    | WebSocket frame | `--max-frame-bytes` | `SVED_MAX_FRAME_BYTES` | 1048576 | error frame `payload_too_large`; above twice the limit (at least 64 KiB) the socket is closed with 1009 |
    | samples per batch (request or frame) | `--max-batch` | `SVED_MAX_BATCH` | 10000 | 413 `batch_too_large` |
    | sessions (both kinds) | `--max-sessions` | `SVED_MAX_SESSIONS` | 10000 | 503 `too_many_sessions` |
    | subscribers per session | `--max-subscribers` | `SVED_MAX_SUBSCRIBERS` | 1000 | 503 `too_many_subscribers` |
    | estimates kept per session | `--history` | `SVED_HISTORY` | 256 | oldest dropped |
    | estimates buffered per subscriber | `--subscriber-buffer` | `SVED_SUBSCRIBER_BUFFER` | 1024 | subscriber gets `{"lagged": n}` |
    | idle-session expiry, s (0 = never) | `--idle-timeout` | `SVED_IDLE_TIMEOUT` | 3600 | session deleted |
    | WebSocket ping period, s | `--ping-interval` | `SVED_PING_INTERVAL` | 30 | silent for 3 periods: closed (1001) |
    | WebSockets per session (producers and subscribers) | `--max-session-sockets` | `SVED_MAX_SESSION_SOCKETS` | 1024 | 503 `too_many_sockets` |
    | time to complete a WebSocket message once begun, s (0 = none) | `--frame-timeout` | `SVED_FRAME_TIMEOUT` | 10 | closed with 1008 |
    | bytes of unfinished WebSocket messages, all sockets together (0 = none) | `--max-partial-frame-bytes` | `SVED_MAX_PARTIAL_FRAME_BYTES` | 134217728 | closed with 1013 (try again later; 1009 if the message alone is larger) |

    A session is idle when no sample has been applied to it, no WebSocket is
    open on it and (simulations) its run is over, for the whole timeout.

    **Durability** (`--data-dir DIR` / `SVED_DATA_DIR`; without it sessions
    live in memory only). Sessions are kept in `DIR/sved.redb` and restored
    on start. A batch or frame is answered only after its samples are in the
    store's write-ahead log (fsync; group commit: the batches that queue up
    while one commit is being written, and those arriving within
    `--commit-interval-ms`, default 0, share the next); if the store fails
    the answer is 503 `storage_unavailable` and nothing is applied. Every
    `--snapshot-every` samples (default 10000) and at graceful shutdown a
    session is snapshotted and its log compacted. The `rejected` counter is
    as of the latest snapshot. A simulation running when the server stopped
    is restored with status `interrupted` (it is not resumed). The demo
    session is never stored.

    **Store health.** Once a commit fails (a full disk), redb refuses every
    later one until the server restarts: `/healthz` and `/readyz` then
    answer 503 (`"status": "degraded"` / `"not_ready"`, `"store": "failed"`
    and the error), so that an orchestrator restarts it. A session whose
    records do not parse or do not restore at start is moved to the store's
    quarantine (`--quarantine-damaged`, default true; false: the server does
    not start), kept byte for byte and tried again at each start; the others
    are served. `GET /v1/quarantine` lists them, `/healthz` counts them.

    **Resuming after a restart.** A producer reads the session's `last_t`
    (`GET /v1/sessions/{id}`) and sends the samples with `t` strictly after
    it. Every answered sample is covered by `last_t`; samples the server
    logged but whose answer was lost in the crash are also covered, and their
    estimates are in `GET .../estimates?since=`. A sample with `t < last_t`
    is refused (409 `stale_sample`); one with `t == last_t` is *accepted* as
    a new sample (repeated timestamps are legitimate), not skipped as a
    duplicate, so a resumed producer must not resend it.

    **WebSocket close codes.** 1000 session deleted; 1001 server shutting down
    or keep-alive timeout; 1002 protocol error (a close code no endpoint may
    send, RFC 6455 section 7.4, included: 0-999, 1004-1006, 1015-2999, 5000
    and up); 1007 a text frame or close reason that is not UTF-8; 1008 a
    message not completed within `--frame-timeout`; 1009 frame too large;
    1013 try again later (the server holds `--max-partial-frame-bytes` of
    unfinished messages). A close the peer sends with a code it may send is
    echoed. A peer that does not read (a write blocked for three ping
    periods) is dropped without a close frame.
    On SIGINT/SIGTERM the server answers in-flight requests and frames, then
    closes every socket with 1001.
  license:
    name: MIT OR Apache-2.0
servers:
  - url: http://127.0.0.1:8080
tags:
  - name: sessions
  - name: streams
  - name: models
  - name: operations
paths:
  /:
    get:
      tags: [operations]
      operationId: dashboard
      summary: The dashboard (HTML page).
      security: []
      responses:
        "200":
          description: The dashboard page.
          content:
            text/html:
              schema: {type: string}
  /static/{file}:
    get:
      tags: [operations]
      operationId: dashboardAsset
      summary: The dashboard's script (app.js) and style sheet (style.css).
      security: []
      parameters:
        - name: file
          in: path
          required: true
          schema: {type: string, enum: [app.js, style.css]}
      responses:
        "200":
          description: The file.
          content:
            text/javascript:
              schema: {type: string}
            text/css:
              schema: {type: string}
        "404": {$ref: "#/components/responses/NotFound"}
  /healthz:
    get:
      tags: [operations]
      operationId: health
      summary: Liveness.
      description: |
        200 while the server works. 503 with `"status": "degraded"` once its
        store (`--data-dir`) cannot commit: redb then refuses every write
        until the server restarts, so restart it. Quarantined sessions are
        counted (`quarantined`) but do not make it fail: a restart would not
        bring them back.
      security: []
      responses:
        "200":
          description: The server is up.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Health"}
        "503":
          description: 'The store cannot commit (`"status": "degraded"`, `"store": "failed"`).'
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Health"}
  /readyz:
    get:
      tags: [operations]
      operationId: ready
      summary: Readiness.
      description: |
        Whether to send the server work: 503 `not_ready`, with the reasons,
        while its store cannot commit (every write would be refused) or it is
        shutting down; else 200 `ready`.
      security: []
      responses:
        "200":
          description: Ready.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Ready"}
        "503":
          description: Not ready (`reasons` says why).
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Ready"}
  /metrics:
    get:
      tags: [operations]
      operationId: metrics
      summary: Prometheus metrics (text exposition format 0.0.4).
      description: |
        `sved_sessions{kind}`, `sved_samples_total{kind}`,
        `sved_sample_processing_seconds` (histogram: step, describe and
        serialize one sample), `sved_batch_latency_seconds{transport}`
        (histogram: batch received to answer written),
        `sved_websocket_connections{role}`, `sved_websocket_connections_total{role}`,
        `sved_lagged_messages_total`, `sved_errors_total{code}`,
        `sved_http_requests_total`.
      security: [{}, {apiKeyHeader: []}, {apiKeyQuery: []}]
      responses:
        "200":
          description: The metrics.
          content:
            text/plain:
              schema: {type: string}
        "401": {$ref: "#/components/responses/Unauthorized"}
        "403": {$ref: "#/components/responses/Forbidden"}
  /openapi.yaml:
    get:
      tags: [operations]
      operationId: openapi
      summary: This document.
      security: []
      responses:
        "200":
          description: The OpenAPI document.
          content:
            application/yaml:
              schema:
                type: object
                description: This OpenAPI document (a YAML mapping).
  /v1/sessions:
    post:
      tags: [sessions]
      operationId: createSession
      summary: Create an estimator session.
      requestBody:
        required: true
        content:
          application/json:
            schema: {$ref: "#/components/schemas/SessionRequest"}
            examples:
              hts:
                summary: The paper's HTS, every field at its default.
                value: {model: {kind: hts}, label: rider 1}
              parametric:
                summary: A mass-spring-damper whose mass is unknown (examples/mass_spring_damper.json).
                value:
                  label: bench rig
                  model: &mass_spring_damper
                    kind: parametric
                    parameter: {name: mass, grid: [0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5]}
                    a: [[0, 1], [0, 0]]
                    a_terms:
                      - matrix: [[0, 0], [1, 0]]
                        values: [-4.0, -3.333333, -2.857143, -2.5, -2.222222, -2.0, -1.818182, -1.666667, -1.538462, -1.428571, -1.333333]
                      - matrix: [[0, 0], [0, 1]]
                        values: [-0.8, -0.666667, -0.571429, -0.5, -0.444444, -0.4, -0.363636, -0.333333, -0.307692, -0.285714, -0.266667]
                    b2: [[0], [0]]
                    b2_terms:
                      - matrix: [[0], [1]]
                        values: [2.0, 1.666667, 1.428571, 1.25, 1.111111, 1.0, 0.909091, 0.833333, 0.769231, 0.714286, 0.666667]
                    b1: [[0], [1]]
                    q: [[100]]
                    c: [[1, 0]]
                    r: [[10]]
                    p0: [[0.25, 0], [0, 0.25]]
                    x0: [0, 0]
                    d: 1
                    forgetting: 0.2
                    identification:
                      process_noise: [[0.0001]]
                      measurement_noise: [[0.0001]]
                      confidence: 3
                      min_half_width: 0.05
                      probability_floor: 1.0e-9
      responses:
        "201":
          description: Created. The token is shown only here.
          headers:
            Location:
              schema: {type: string}
              description: The session's path.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/CreatedSession"}
        "400": {$ref: "#/components/responses/BadRequest"}
        "401": {$ref: "#/components/responses/Unauthorized"}
        "403": {$ref: "#/components/responses/Forbidden"}
        "413": {$ref: "#/components/responses/PayloadTooLarge"}
        "415": {$ref: "#/components/responses/UnsupportedMediaType"}
        "422": {$ref: "#/components/responses/Unprocessable"}
        "503": {$ref: "#/components/responses/Unavailable"}
    get:
      tags: [sessions]
      operationId: listSessions
      summary: List sessions, oldest first, a page at a time.
      description: |
        Sessions in pages of `limit` (default 100): in full (without their
        latest estimate) with `--read-access public`; only their
        `SessionSummary` with `--read-access token`. While more follow, the
        answer has a `Link: </v1/sessions?limit=N&cursor=C>; rel="next"`
        header: follow it as it is (the cursor is opaque). On a cluster's
        node (`--node`), every session of the cluster: the node's own in
        full, with `node`; the others as their creation records show them
        (`StoredSession`).
      parameters:
        - name: limit
          in: query
          description: Sessions in the page.
          schema: {type: integer, minimum: 1, maximum: 1000, default: 100}
        - name: cursor
          in: query
          description: Where the previous page ended (from its `Link` header).
          schema: {type: string, pattern: "^[0-9]+\\.[0-9a-f]{16}$"}
      responses:
        "200":
          description: One page of sessions (without their latest estimate; a `SessionSummary` with `--read-access token`).
          headers:
            Link:
              description: '`<URL>; rel="next"` while more sessions follow.'
              schema: {type: string}
          content:
            application/json:
              schema:
                type: array
                items:
                  anyOf:
                    - $ref: "#/components/schemas/Session"
                    - $ref: "#/components/schemas/StoredSession"
                    - $ref: "#/components/schemas/SessionSummary"
        "400": {$ref: "#/components/responses/BadRequest"}
        "503": {$ref: "#/components/responses/Unavailable"}
        "401": {$ref: "#/components/responses/Unauthorized"}
        "403": {$ref: "#/components/responses/Forbidden"}
  /v1/simulations:
    post:
      tags: [sessions]
      operationId: createSimulation
      summary: Create a simulator session and start its run.
      description: |
        The server simulates a plant and feeds the session's estimator with
        its samples, sample j at creation time + t_j / `speed` (`speed` 0: as
        fast as possible). The plant depends on the model's kind:

        - `hts`, or no `model` (the paper's HTS, with identification matched
          to `noise`): the HTS's nonlinear plant (docs/estimator.md section 5) at
          the true rider `mass` (required) under the default controller,
          t_j = j × 0.01 s; `disturbance` adds a sinusoid to the measured angle.
        - `linear` or `parametric`: the model's own linear system, the true one
          at `theta` for a parametric model (A(theta), B2(theta); `theta`
          required, within the grid), stepped exactly over each `period`
          (zero-order hold; the process noise through b1 with Van Loan's
          covariance), driven by `input`, t_j = t0 + j × `period` for
          j = 1 .. floor(`duration` / `period`). A plant whose state overflows
          (an unstable A) ends its run there.

        A field for the other kind of plant is refused (400 `invalid_request`,
        so a typo does not silently simulate something else): `mass`,
        `disturbance` and `identification` are for the HTS only; `theta`
        for a parametric model only; `process_noise`, `input` and `period`
        for a linear or parametric one only. A model that sets no
        `forgetting` gets 0.1 1/s (docs/estimator.md section 7: the simulated
        white noise would otherwise use up the budget d within minutes and
        invalidate the model); the session's `model` shows the value used.
        Subscribers get each estimate with `truth`, the plant's true state
        (one entry per state). When the run ends the session stays (status
        `finished`, or `fallen` if the vehicle fell) until deleted or
        expired. A request field that is wrong (range, length, a field for
        the other plant) is 400 `invalid_request`; a model that does not
        validate is 422 `invalid_model`.
      requestBody:
        required: true
        content:
          application/json:
            schema: {$ref: "#/components/schemas/SimulationRequest"}
            examples:
              hts:
                summary: The paper's HTS with a 75 kg rider, in real time.
                value: {mass: 75, duration: 20, speed: 1}
              parametric:
                summary: "The mass-spring-damper of docs/estimator.md section 8: true mass 0.83 kg, 15 s at 50 Hz, as fast as possible."
                value:
                  model: *mass_spring_damper
                  theta: 0.83
                  duration: 15
                  period: 0.02
                  speed: 0
                  input: {kind: multisine, amplitude: 1}
      responses:
        "201":
          description: Created and running. The token (to delete it) is shown only here.
          headers:
            Location:
              schema: {type: string}
              description: The session's path.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/CreatedSession"}
        "400": {$ref: "#/components/responses/BadRequest"}
        "401": {$ref: "#/components/responses/Unauthorized"}
        "403": {$ref: "#/components/responses/Forbidden"}
        "413": {$ref: "#/components/responses/PayloadTooLarge"}
        "415": {$ref: "#/components/responses/UnsupportedMediaType"}
        "422": {$ref: "#/components/responses/Unprocessable"}
        "503": {$ref: "#/components/responses/Unavailable"}
  /v1/examples:
    get:
      tags: [models]
      operationId: listExamples
      summary: The ready models (the model files of `examples/`), by name.
      description: |
        Models to start from (the dashboard's model chooser uses them): the
        paper's HTS, the HTS with forgetting, parametric models with an
        unknown parameter and a plain linear system. Each is valid as it is,
        as the `model` of `POST /v1/sessions` or `POST /v1/simulations`.
      responses:
        "200":
          description: Every example, in a fixed order.
          content:
            application/json:
              schema:
                type: array
                items: {$ref: "#/components/schemas/ExampleSummary"}
              example:
                - name: mass_spring_damper
                  kind: parametric
                  description: "a mass-spring-damper whose mass (0.5..1.5 kg) is unknown; position measured"
                  links: {model: /v1/examples/mass_spring_damper}
        "401": {$ref: "#/components/responses/Unauthorized"}
        "403": {$ref: "#/components/responses/Forbidden"}
  /v1/examples/{name}:
    get:
      tags: [models]
      operationId: getExample
      summary: One ready model, as JSON.
      description: The model file exactly as the project ships it (a `Model`), ready to send as a session's or a simulation's `model`.
      parameters:
        - name: name
          in: path
          required: true
          description: The example's `name` (as listed by `GET /v1/examples`).
          schema: {type: string}
          examples:
            mass_spring_damper: {value: mass_spring_damper}
            hts_paper: {value: hts_paper}
      responses:
        "200":
          description: The model.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Model"}
        "401": {$ref: "#/components/responses/Unauthorized"}
        "403": {$ref: "#/components/responses/Forbidden"}
        "404": {$ref: "#/components/responses/NotFound"}
  /v1/quarantine:
    get:
      tags: [operations]
      operationId: listQuarantine
      summary: Sessions set aside at start because their records did not restore.
      description: |
        With `--data-dir` and `--quarantine-damaged` (the default): each
        session whose stored records did not parse or did not restore at a
        start, with the reason. Its records are kept in the store's
        quarantine tables, byte for byte; each start tries it again and
        serves it if it restores then. Empty without `--data-dir`.
      responses:
        "200":
          description: The quarantined sessions.
          content:
            application/json:
              schema:
                type: array
                items: {$ref: "#/components/schemas/Quarantined"}
        "401": {$ref: "#/components/responses/Unauthorized"}
        "403": {$ref: "#/components/responses/Forbidden"}
  /v1/sessions/{id}:
    parameters:
      - $ref: "#/components/parameters/SessionId"
    get:
      tags: [sessions]
      operationId: getSession
      summary: A session, its counters and its latest estimate.
      description: With `--read-access token`, needs the session's token (as a write does).
      security: [{}, {bearer: []}, {tokenQuery: []}]
      parameters:
        - $ref: "#/components/parameters/TokenQuery"
      responses:
        "200":
          description: The session.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/SessionDetail"}
        "401": {$ref: "#/components/responses/Unauthorized"}
        "403": {$ref: "#/components/responses/Forbidden"}
        "404": {$ref: "#/components/responses/NotFound"}
    delete:
      tags: [sessions]
      operationId: deleteSession
      summary: End a session (its sockets are closed with 1000, its simulation stops).
      security: [{bearer: []}]
      responses:
        "204":
          description: Deleted.
        "401": {$ref: "#/components/responses/Unauthorized"}
        "403": {$ref: "#/components/responses/Forbidden"}
        "404": {$ref: "#/components/responses/NotFound"}
        "503": {$ref: "#/components/responses/Unavailable"}
  /v1/sessions/{id}/samples:
    parameters:
      - $ref: "#/components/parameters/SessionId"
    post:
      tags: [sessions]
      operationId: postSamples
      summary: Process a batch of samples, all or nothing.
      description: |
        The batch is parsed and applied in order to a copy of the session's
        estimator, and committed only if every sample succeeds: a rejected batch
        changes nothing, and its message names the sample index (`sample 3: ...`).
        At most `--max-batch` samples; the body at most `--max-body-bytes`.
        With `--data-dir` the answer comes once the batch is in the store's
        log (fsync); a producer resuming after a restart sends samples with
        `t` strictly after the session's `last_t`. A session with a
        `reorder_window` takes a sample up to that many seconds before its
        `last_t` and puts it in its place: the answer is the late sample's own
        estimate; the later samples' revised estimates (each with `revises`)
        go to the history and subscribers.
      security: [{bearer: []}]
      parameters:
        - $ref: "#/components/parameters/Fields"
      requestBody:
        required: true
        content:
          application/json:
            schema:
              type: array
              items: {$ref: "#/components/schemas/Sample"}
          application/x-ndjson:
            schema:
              type: string
              description: One Sample object per line; blank lines are skipped.
      responses:
        "200":
          description: One Estimate per sample, in order (with `fields`, only those fields of each).
          content:
            application/json:
              schema:
                type: array
                items: {$ref: "#/components/schemas/EstimateFields"}
        "400": {$ref: "#/components/responses/BadRequest"}
        "401": {$ref: "#/components/responses/Unauthorized"}
        "403": {$ref: "#/components/responses/Forbidden"}
        "404": {$ref: "#/components/responses/NotFound"}
        "409": {$ref: "#/components/responses/Conflict"}
        "413": {$ref: "#/components/responses/PayloadTooLarge"}
        "415": {$ref: "#/components/responses/UnsupportedMediaType"}
        "422": {$ref: "#/components/responses/Unprocessable"}
        "503": {$ref: "#/components/responses/Unavailable"}
  /v1/sessions/{id}/estimates:
    parameters:
      - $ref: "#/components/parameters/SessionId"
    get:
      tags: [sessions]
      operationId: getEstimates
      summary: Recent estimates from the session's bounded history (`--history`).
      description: With `--read-access token`, needs the session's token (as a write does).
      security: [{}, {bearer: []}, {tokenQuery: []}]
      parameters:
        - $ref: "#/components/parameters/TokenQuery"
        - name: since
          in: query
          required: false
          description: Only estimates with t > since; then the first `limit` of them (oldest first). Without it (and without `since_seq`), the latest `limit`.
          schema: {type: number}
        - name: since_seq
          in: query
          required: false
          description: >-
            Only estimates with seq > since_seq, in seq order (revisions
            included); then the first `limit` of them. If the history no longer
            holds since_seq + 1: 410 `history_gap`, whose message names the first
            seq held. Not with `since`.
          schema: {type: integer, minimum: 0}
        - $ref: "#/components/parameters/Fields"
        - name: limit
          in: query
          required: false
          description: Most estimates returned (default and cap in effect the history size).
          schema: {type: integer, minimum: 0}
      responses:
        "200":
          description: Estimates in seq order (with `fields`, only those fields of each).
          content:
            application/json:
              schema:
                type: array
                items: {$ref: "#/components/schemas/EstimateFields"}
        "400": {$ref: "#/components/responses/BadRequest"}
        "401": {$ref: "#/components/responses/Unauthorized"}
        "403": {$ref: "#/components/responses/Forbidden"}
        "404": {$ref: "#/components/responses/NotFound"}
        "410":
          description: "`history_gap`: the history no longer holds the estimate after `since_seq`."
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Error"}
  /v1/sessions/{id}/reset:
    parameters:
      - $ref: "#/components/parameters/SessionId"
    post:
      tags: [sessions]
      operationId: resetSession
      summary: Restart the session's estimator from a stated set.
      description: |
        Replaces the session's estimator by a fresh one of its model started
        at `t` (default: the session's `last_t`; before any sample, the
        model's `t0`), with `x0` and `p0` (or `p0_inv`) and, where the model
        identifies, the MMAE's `probabilities` where given, the model's
        otherwise. The held control is kept (it is the plant's input, not
        something the estimator learnt), and so are the history, the
        subscribers and the diagnostics setting. An empty body (or `{}`) restarts
        at the model's initial set. `last_t` becomes `t`: later samples must
        not be before it. Subscribers get `{"event": "reset", "t", "estimate"}`
        (`ControlEvent`) in order with the estimates. With `--data-dir` the
        reset is logged like a batch (answered once in the store's log) and
        a restart replays it. A simulation may be reset too (its server-side
        estimator restarts; the simulator goes on), but without `t`: it
        restarts at its last sample time.
      security: [{bearer: []}]
      requestBody:
        required: false
        content:
          application/json:
            schema: {$ref: "#/components/schemas/ResetRequest"}
      responses:
        "200":
          description: The Estimate of the restarted set at `t`.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Estimate"}
        "400": {$ref: "#/components/responses/BadRequest"}
        "401": {$ref: "#/components/responses/Unauthorized"}
        "403": {$ref: "#/components/responses/Forbidden"}
        "404": {$ref: "#/components/responses/NotFound"}
        "413": {$ref: "#/components/responses/PayloadTooLarge"}
        "415": {$ref: "#/components/responses/UnsupportedMediaType"}
        "422": {$ref: "#/components/responses/Unprocessable"}
        "503": {$ref: "#/components/responses/Unavailable"}
  /v1/sessions/{id}/model:
    parameters:
      - $ref: "#/components/parameters/SessionId"
    put:
      tags: [sessions]
      operationId: changeModel
      summary: Give the session another model.
      description: |
        The body is a Model, parsed and checked as at creation. Without
        `reset`, the estimator's state (the set, the held control, and the
        MMAE's filters and probabilities where both models identify over the
        same grid) carries over to the new model, `d` and everything else
        taken from it; a model of another kind, other dimensions, another
        grid, or one that starts identification cannot take the state over
        (409 `incompatible_model`). With `reset=true` the estimator restarts
        with the new model at the session's `last_t` (the held control kept;
        the new model's `t0` is not used). The session's `model` becomes the
        new one, and its CPU budget, history size and largest batch follow
        it. Subscribers get `{"event": "model", "t", "reset", "estimate"}`
        (`ControlEvent`). With `--data-dir` the change is logged like a
        batch. A simulation's model must keep its plant's dimensions.
      security: [{bearer: []}]
      parameters:
        - name: reset
          in: query
          required: false
          description: Restart the estimator with the new model instead of carrying its state over.
          schema: {type: boolean, default: false}
      requestBody:
        required: true
        content:
          application/json:
            schema: {$ref: "#/components/schemas/Model"}
      responses:
        "200":
          description: The session with its new model; `latest` is the estimate of the estimator as it now stands.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/SessionDetail"}
        "400": {$ref: "#/components/responses/BadRequest"}
        "401": {$ref: "#/components/responses/Unauthorized"}
        "403": {$ref: "#/components/responses/Forbidden"}
        "404": {$ref: "#/components/responses/NotFound"}
        "409": {$ref: "#/components/responses/Conflict"}
        "413": {$ref: "#/components/responses/PayloadTooLarge"}
        "415": {$ref: "#/components/responses/UnsupportedMediaType"}
        "422": {$ref: "#/components/responses/Unprocessable"}
        "503": {$ref: "#/components/responses/Unavailable"}
  /v1/sessions/{id}/state:
    parameters:
      - $ref: "#/components/parameters/SessionId"
    get:
      tags: [sessions]
      operationId: getState
      summary: Export the session's model and estimator state.
      description: |
        Everything the estimator has learnt, exactly: `POST /v1/sessions`
        with this body (`model`, `state`, `diagnostics`; a `label` may be
        added) starts a session that continues bit for bit, and so does
        `sved replay --state FILE`. It exports everything, so it needs the
        session's token whatever `--read-access` says.
      security: [{bearer: []}]
      responses:
        "200":
          description: The export.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/StateExport"}
        "401": {$ref: "#/components/responses/Unauthorized"}
        "403": {$ref: "#/components/responses/Forbidden"}
        "404": {$ref: "#/components/responses/NotFound"}
        "503": {$ref: "#/components/responses/Unavailable"}
  /v1/sessions/{id}/predict:
    parameters:
      - $ref: "#/components/parameters/SessionId"
    get:
      tags: [sessions]
      operationId: predict
      summary: The estimate at a later time, nothing changed.
      description: |
        The Estimate the session would give at `t` if a sample without a
        measurement came then (the set propagated over the interval with the
        held control), computed on a copy: the session does not change. `t`
        must not be before `last_t` (422 `invalid_sample`), and the interval
        must fit the server's per-request CPU budget as a sample's does.
        Needs the session's token (a prediction spends CPU as a sample
        does), in the header or as `?token=`.
      security: [{bearer: []}, {tokenQuery: []}]
      parameters:
        - $ref: "#/components/parameters/TokenQuery"
        - name: t
          in: query
          required: true
          description: The time to predict the estimate at, s.
          schema: {type: number}
      responses:
        "200":
          description: The predicted Estimate.
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Estimate"}
        "400": {$ref: "#/components/responses/BadRequest"}
        "401": {$ref: "#/components/responses/Unauthorized"}
        "403": {$ref: "#/components/responses/Forbidden"}
        "404": {$ref: "#/components/responses/NotFound"}
        "422": {$ref: "#/components/responses/Unprocessable"}
        "503": {$ref: "#/components/responses/Unavailable"}
  /v1/sessions/{id}/stream:
    parameters:
      - $ref: "#/components/parameters/SessionId"
    get:
      tags: [streams]
      operationId: stream
      summary: Producer WebSocket.
      description: |
        Upgrades to a WebSocket. Each text frame holds one Sample (answered
        with one Estimate) or a JSON array of Samples (answered with an array of
        Estimates of the same length, in order). Frames are answered in the
        order they arrive. A bad frame is answered with an `Error` object and
        changes nothing; the socket stays open. With `encoding=cbor` every
        frame the server sends is a binary frame holding one CBOR (RFC 8949)
        item of the same schema (numbers as float64, seqs as integers), and the
        producer may send binary CBOR frames (a Sample map or an array of them)
        as well as JSON text; without it, binary frames get an
        `unsupported_frame` error. With `fields`, each Estimate holds only
        those fields. Late samples: see `postSamples`. Frames over `--max-frame-bytes` get
        `payload_too_large`. The server pings every `--ping-interval` and answers
        pings. A message must be completed within `--frame-timeout` of its
        first byte (1008 otherwise) and fit the server's room for unfinished
        messages (1013). Estimator sessions only (`read_only_session`
        otherwise). At most `--max-session-sockets` producers and subscribers
        on a session (503 `too_many_sockets`). An upgrade from a foreign
        `Origin` is refused (403).
      security: [{bearer: []}, {tokenQuery: []}]
      parameters:
        - $ref: "#/components/parameters/TokenQuery"
        - $ref: "#/components/parameters/Fields"
        - $ref: "#/components/parameters/Encoding"
      responses:
        "101":
          description: Switching protocols (WebSocket). Frames as described above.
        "400": {$ref: "#/components/responses/BadRequest"}
        "401": {$ref: "#/components/responses/Unauthorized"}
        "403": {$ref: "#/components/responses/Forbidden"}
        "404": {$ref: "#/components/responses/NotFound"}
        "409": {$ref: "#/components/responses/Conflict"}
        "426": {$ref: "#/components/responses/UpgradeRequired"}
        "503": {$ref: "#/components/responses/Unavailable"}
  /v1/sessions/{id}/subscribe:
    parameters:
      - $ref: "#/components/parameters/SessionId"
    get:
      tags: [streams]
      operationId: subscribe
      summary: Consumer WebSocket (dashboards).
      description: |
        Upgrades to a WebSocket that receives every estimate the session
        produces from the moment of the upgrade, from any producer (or the
        simulator), one Estimate per text frame, each once and in seq order
        (revisions included), and a `ControlEvent` when the session is reset
        or its model changes, in order with them. With `since_seq=N` it first
        receives every estimate the history holds after N, then the live
        stream, with no gap and no duplicate; if the history no longer holds
        N + 1, a `Gap` object comes first. With an `epoch` other than the
        session's, N is taken as 0. A subscriber that falls more than
        `--subscriber-buffer` estimates behind catches up from the history;
        what the history no longer holds is told as a `Lagged` object
        `{"lagged": n}`; it never slows the producer or other subscribers.
        `fields` and `encoding` as on the producer's stream.
        Frames sent by the subscriber are ignored (pongs count as liveness).
        With `--read-access token`, needs the session's token (`?token=` from
        a browser). At most `--max-subscribers` subscribers and
        `--max-session-sockets` sockets in all on a session (503
        `too_many_subscribers`, `too_many_sockets`). An upgrade from a
        foreign `Origin` is refused (403).
      security: [{}, {bearer: []}, {tokenQuery: []}]
      parameters:
        - $ref: "#/components/parameters/TokenQuery"
        - name: since_seq
          in: query
          required: false
          description: Resume after this seq (the last one received).
          schema: {type: integer, minimum: 0}
        - name: epoch
          in: query
          required: false
          description: The epoch the since_seq is of (the session's `epoch` then).
          schema: {type: string}
        - $ref: "#/components/parameters/Fields"
        - $ref: "#/components/parameters/Encoding"
      responses:
        "101":
          description: Switching protocols (WebSocket). Frames of `Estimate`, `ControlEvent`, `Gap` or `Lagged`.
        "400": {$ref: "#/components/responses/BadRequest"}
        "401": {$ref: "#/components/responses/Unauthorized"}
        "403": {$ref: "#/components/responses/Forbidden"}
        "404": {$ref: "#/components/responses/NotFound"}
        "426": {$ref: "#/components/responses/UpgradeRequired"}
        "503": {$ref: "#/components/responses/Unavailable"}
security:
  - {}
  - apiKeyHeader: []
  - apiKeyQuery: []
components:
  securitySchemes:
    bearer:
      type: http
      scheme: bearer
      description: The session token returned at creation.
    tokenQuery:
      type: apiKey
      in: query
      name: token
      description: The session token, for WebSocket clients that cannot set headers.
    apiKeyHeader:
      type: apiKey
      in: header
      name: X-Api-Key
      description: Only when the operator set `--api-key`.
    apiKeyQuery:
      type: apiKey
      in: query
      name: api_key
      description: Only when the operator set `--api-key`.
  parameters:
    SessionId:
      name: id
      in: path
      required: true
      description: Session id (16 hex characters).
      schema: {type: string}
    TokenQuery:
      name: token
      in: query
      required: false
      description: The session token, for clients that cannot set headers (browsers' WebSockets).
      schema: {type: string}
    Fields:
      name: fields
      in: query
      required: false
      description: >-
        A comma-separated subset of the Estimate's top-level fields (seq,
        revises, t, centre, p, rho, shape, bounds, semi_axes, axes, volume,
        realizable, verifiable, identification, gated, diagnostics, truth):
        each estimate holds only those of them that it has, in that order,
        as serde writes them. An unknown name is 400 `invalid_request`.
      schema: {type: string, example: "t,centre,bounds,realizable,verifiable"}
    Encoding:
      name: encoding
      in: query
      required: false
      description: "The socket's frames: `json` (text, the default) or `cbor` (binary, RFC 8949, both ways)."
      schema: {type: string, enum: [json, cbor], default: json}
  responses:
    BadRequest:
      description: "`invalid_json` (body or NDJSON line not JSON) or `invalid_request` (wrong fields, bad query parameter)."
      content:
        application/json:
          schema: {$ref: "#/components/schemas/Error"}
    Unauthorized:
      description: "`unauthorized`: no session token (writes; reads with `--read-access token`), or no API key where one is required."
      content:
        application/json:
          schema: {$ref: "#/components/schemas/Error"}
    Forbidden:
      description: "`forbidden`: the token is not this session's, the API key is wrong, or (WebSocket upgrades) the `Origin` is neither the server's own nor a `--cors-origin`."
      content:
        application/json:
          schema: {$ref: "#/components/schemas/Error"}
    NotFound:
      description: "`not_found`: no such session or example (or no such route)."
      content:
        application/json:
          schema: {$ref: "#/components/schemas/Error"}
    Conflict:
      description: "`stale_sample` (a sample's t is before the session's last_t, or before its reorder_window; a sample at t == last_t is accepted as a new sample, so a producer resuming after a restart sends strictly after last_t), `read_only_session` (samples sent to a simulation) or `incompatible_model` (a new model that cannot take the estimator's state over: send it with `?reset=true`)."
      content:
        application/json:
          schema: {$ref: "#/components/schemas/Error"}
    PayloadTooLarge:
      description: "`payload_too_large` (body over `--max-body-bytes`) or `batch_too_large` (over `--max-batch` samples)."
      content:
        application/json:
          schema: {$ref: "#/components/schemas/Error"}
    UnsupportedMediaType:
      description: "`unsupported_media_type`: Content-Type must be application/json (or application/x-ndjson for samples)."
      content:
        application/json:
          schema: {$ref: "#/components/schemas/Error"}
    Unprocessable:
      description: "`invalid_model` (the model does not parse or validate; the message names the field), `invalid_sample` (a sample does not parse or the estimator refuses it, the message naming the index; a prediction's `t`), `invalid_reset` (a reset that does not fit the model, naming the field) or `invalid_state` (a state to start from that does not parse or fit the model)."
      content:
        application/json:
          schema: {$ref: "#/components/schemas/Error"}
    UpgradeRequired:
      description: "`upgrade_required`: a WebSocket endpoint requested without a WebSocket upgrade."
      content:
        application/json:
          schema: {$ref: "#/components/schemas/Error"}
    Unavailable:
      description: "`too_many_sessions` (`--max-sessions`), `too_many_subscribers` (`--max-subscribers`), `too_many_sockets` (`--max-session-sockets`) or `storage_unavailable` (`--data-dir`: the store could not record the write; nothing was applied)."
      content:
        application/json:
          schema: {$ref: "#/components/schemas/Error"}
    MethodNotAllowed:
      description: "`method_not_allowed`: the path exists, the method does not (any path, any method)."
      content:
        application/json:
          schema: {$ref: "#/components/schemas/Error"}
    Internal:
      description: "`internal`: a failure of the server (any path)."
      content:
        application/json:
          schema: {$ref: "#/components/schemas/Error"}
  schemas:
    ErrorCode:
      type: string
      description: |
        Stable error codes and their HTTP status:
        `invalid_json` 400, `invalid_request` 400, `invalid_model` 422,
        `invalid_sample` 422, `invalid_reset` 422 (a reset's body does not
        fit the session's model), `invalid_state` 422 (a state to start a
        session from does not parse or fit its model), `stale_sample` 409,
        `batch_too_large` 413,
        `payload_too_large` 413, `unsupported_media_type` 415,
        `unsupported_frame` (WebSocket error frames only: a binary frame
        without `?encoding=cbor`), `unauthorized` 401,
        `forbidden` 403, `not_found` 404, `method_not_allowed` 405,
        `read_only_session` 409, `incompatible_model` 409 (a new model that
        cannot take the estimator's state over: `?reset=true` restarts
        with it), `history_gap` 410 (a `since_seq` older than the history
        holds), `too_many_sessions` 503,
        `too_many_subscribers` 503, `too_many_sockets` 503, `upgrade_required` 426,
        `misdirected_request` 421 (the request's Host is not one the server
        answers for: see `--allowed-host`), `request_timeout` 408 (the body
        did not arrive within `--body-read-timeout`), `uri_too_long` 414 and
        `headers_too_large` 431 (a request the server does not read whole),
        `storage_unavailable` 503 (with `--data-dir`: the store could not
        record the samples; nothing was applied), `session_moved` 503 (a
        cluster's node that does not hold the session's lease now: nothing
        was applied; retry), `timeout` 503 (not answered
        within `--request-timeout`: whether a write took effect is unknown),
        `internal` 500.
      enum:
        - invalid_json
        - invalid_request
        - invalid_model
        - invalid_sample
        - invalid_reset
        - invalid_state
        - stale_sample
        - batch_too_large
        - payload_too_large
        - unsupported_media_type
        - unsupported_frame
        - unauthorized
        - forbidden
        - not_found
        - method_not_allowed
        - read_only_session
        - incompatible_model
        - history_gap
        - too_many_sessions
        - too_many_subscribers
        - too_many_sockets
        - upgrade_required
        - misdirected_request
        - request_timeout
        - uri_too_long
        - headers_too_large
        - storage_unavailable
        - session_moved
        - timeout
        - internal
    Error:
      type: object
      description: The body of every 4xx/5xx answer and of every WebSocket error frame.
      required: [error]
      additionalProperties: false
      properties:
        error:
          type: object
          required: [code, message]
          additionalProperties: false
          properties:
            code: {$ref: "#/components/schemas/ErrorCode"}
            message:
              type: string
              description: What was wrong and where (field, sample index).
    Lagged:
      type: object
      description: Sent to a subscriber that missed `lagged` estimates for good (fell behind past the history).
      required: [lagged]
      additionalProperties: false
      properties:
        lagged: {type: integer, minimum: 1}
    Gap:
      type: object
      description: >-
        Sent first to a subscriber whose `since_seq` the history no longer
        follows: the estimates after `after` and before `next` are lost;
        the stream goes on at `next`.
      required: [gap]
      additionalProperties: false
      properties:
        gap:
          type: object
          required: [after, next, missed, epoch]
          additionalProperties: false
          properties:
            after: {type: integer, minimum: 0}
            next: {type: integer, minimum: 1}
            missed: {type: integer, minimum: 0}
            epoch: {type: string}
    Health:
      type: object
      required: [status, version, sessions, uptime_seconds, store]
      properties:
        status:
          type: string
          enum: [ok, degraded, shutting_down]
          description: "`degraded`: the store cannot commit (the answer is 503)."
        version: {type: string}
        sessions: {type: integer, minimum: 0}
        tasks: {type: integer, minimum: 0, description: Open WebSockets and running simulations (each one task).}
        uptime_seconds: {type: number, minimum: 0}
        store: {$ref: "#/components/schemas/StoreState"}
        store_error: {type: string, description: "With `store: failed`: the latest commit's error."}
        store_failed_since: {type: string, format: date-time, description: "With `store: failed`: when the commits began to fail."}
        store_failed_commits: {type: integer, minimum: 1, description: "With `store: failed`: commits failed in a row."}
        quarantined: {type: integer, minimum: 0, description: "With `--data-dir`: sessions in the quarantine (`GET /v1/quarantine`)."}
    StoreState:
      type: string
      enum: [none, ok, failed]
      description: "`none`: no `--data-dir`; `ok`: the last commit succeeded (or none was tried); `failed`: the last commit failed, or the store's writer stopped."
    Ready:
      type: object
      required: [status, reasons, store]
      properties:
        status: {type: string, enum: [ready, not_ready]}
        reasons:
          type: array
          items: {type: string}
          description: Why not ready (empty when ready).
        store: {$ref: "#/components/schemas/StoreState"}
        store_error: {type: string}
        store_failed_since: {type: string, format: date-time}
        store_failed_commits: {type: integer, minimum: 1}
        quarantined: {type: integer, minimum: 0}
    Quarantined:
      type: object
      required: [id, reason, quarantined_at]
      additionalProperties: false
      properties:
        id: {type: string, description: The session's id.}
        reason: {type: string, description: "Which record did not parse or restore, and why (e.g. `session 5d1f...: snapshot: EOF while parsing ...`)."}
        quarantined_at: {type: string, format: date-time}
    Matrix:
      type: array
      description: A matrix as a list of rows.
      items:
        type: array
        items: {type: number}
    Vector:
      type: array
      items: {type: number}
    Interval:
      type: array
      items: {type: number}
      minItems: 2
      maxItems: 2
    Model:
      description: >-
        A model (docs/estimator.md sections 6 to 8), told apart by `kind`; unknown
        fields are an error (422 `invalid_model`, naming the field), so that
        a misspelt field is not silently left at its default.
      oneOf:
        - $ref: "#/components/schemas/HtsModel"
        - $ref: "#/components/schemas/LinearModel"
        - $ref: "#/components/schemas/ParametricModel"
      discriminator:
        propertyName: kind
        mapping:
          hts: "#/components/schemas/HtsModel"
          linear: "#/components/schemas/LinearModel"
          parametric: "#/components/schemas/ParametricModel"
    Forgetting:
      type: number
      minimum: 0
      default: 0
      description: >-
        The forgetting rate lambda, 1/s (docs/estimator.md section 7): d then
        bounds the energy of noise and uncertainty over roughly the last
        1/lambda seconds instead of since t0, so that a long run is not
        invalidated by noise that keeps arriving. 0 = the paper's IQC.
    HtsModel:
      type: object
      description: The Human Transport System preset; absent fields take the paper's values. Give at most one of p0 and p0_inv.
      required: [kind]
      additionalProperties: false
      properties:
        kind: {const: hts}
        mass_range: {$ref: "#/components/schemas/Interval"}
        plant: {$ref: "#/components/schemas/Plant"}
        p0: {$ref: "#/components/schemas/Matrix"}
        p0_inv: {$ref: "#/components/schemas/Matrix"}
        x0: {$ref: "#/components/schemas/Vector"}
        d: {type: number, exclusiveMinimum: 0}
        q: {$ref: "#/components/schemas/Matrix"}
        r: {$ref: "#/components/schemas/Matrix"}
        t0: {type: number}
        forgetting: {$ref: "#/components/schemas/Forgetting"}
        identification:
          description: MMAE online identification; null or absent = constant bounds.
          oneOf:
            - $ref: "#/components/schemas/Identification"
            - type: "null"
        integrator: {$ref: "#/components/schemas/Integrator"}
        gate: {$ref: "#/components/schemas/Gate"}
    Plant:
      type: object
      additionalProperties: false
      properties:
        m1: {type: number}
        l2: {type: number}
        i2: {type: number}
        g: {type: number}
    Identification:
      type: object
      description: The HTS's MMAE settings (docs/estimator.md section 4); absent fields take its defaults.
      additionalProperties: false
      properties:
        masses:
          description: The grid of rider masses, kg, strictly increasing, within mass_range.
          type: array
          items: {type: number}
          minItems: 2
          maxItems: 256
          uniqueItems: true
        confidence: {type: number, exclusiveMinimum: 0, description: "c of the interval mu -+ c sigma."}
        min_half_width: {type: number, minimum: 0, description: Smallest half-width of the interval, kg.}
        process_noise: {$ref: "#/components/schemas/Matrix"}
        measurement_noise: {$ref: "#/components/schemas/Matrix"}
        probability_floor: {type: number, minimum: 0, exclusiveMaximum: 0.5, description: "Smallest probability a mass keeps, in [0, 1/N) for N masses."}
        prior: {$ref: "#/components/schemas/Prior"}
    Integrator:
      type: object
      additionalProperties: false
      properties:
        max_step: {type: number, exclusiveMinimum: 0}
        step_factor: {type: number, exclusiveMinimum: 0, maximum: 1}
    LinearModel:
      type: object
      description: A general linear uncertain system (dimensions at most 32). Give at most one of p0 and p0_inv; one is required.
      required: [kind, a, b1, c, q, r, x0]
      additionalProperties: false
      properties:
        kind: {const: linear}
        a: {$ref: "#/components/schemas/Matrix"}
        b1: {$ref: "#/components/schemas/Matrix"}
        b2: {$ref: "#/components/schemas/Matrix"}
        k: {$ref: "#/components/schemas/Matrix"}
        g: {$ref: "#/components/schemas/Matrix"}
        c: {$ref: "#/components/schemas/Matrix"}
        q: {$ref: "#/components/schemas/Matrix"}
        r: {$ref: "#/components/schemas/Matrix"}
        kd: {$ref: "#/components/schemas/Matrix"}
        gd: {$ref: "#/components/schemas/Matrix"}
        p0: {$ref: "#/components/schemas/Matrix"}
        p0_inv: {$ref: "#/components/schemas/Matrix"}
        x0: {$ref: "#/components/schemas/Vector"}
        d: {type: number, exclusiveMinimum: 0}
        t0: {type: number}
        forgetting: {$ref: "#/components/schemas/Forgetting"}
        integrator: {$ref: "#/components/schemas/Integrator"}
        sensors: {$ref: "#/components/schemas/Sensors"}
        gate: {$ref: "#/components/schemas/Gate"}
    ParametricModel:
      type: object
      description: >-
        A linear uncertain system whose A and B2 depend on one unknown
        constant parameter theta (docs/estimator.md section 8):
        A(theta) = a + sum_k a_k(theta) A_k (`a_terms`) and
        B2(theta) = b2 + sum_l b_l(theta) B2_l (`b2_terms`), each coefficient
        given by its values on the parameter's grid and piecewise linear
        between them. Every other field is the linear kind's, with the same
        meaning and limits (dimensions at most 32; at most one of p0 and
        p0_inv, one required). At least one term in a_terms and b2_terms
        together, at most 32 in all. Without `identification` the estimator
        uses each coefficient's bounds over the whole grid; with it, an
        MMAE (one Kalman filter per grid point) narrows the interval of
        theta, and with it the bounds, at every sample.
      required: [kind, parameter, a, b1, c, q, r, x0]
      additionalProperties: false
      properties:
        kind: {const: parametric}
        parameter: {$ref: "#/components/schemas/Parameter"}
        a: {$ref: "#/components/schemas/Matrix"}
        a_terms:
          description: The terms of A(theta); each matrix n x n.
          type: array
          items: {$ref: "#/components/schemas/Term"}
          maxItems: 32
        b2: {$ref: "#/components/schemas/Matrix"}
        b2_terms:
          description: The terms of B2(theta); each matrix n x m (m = the columns of b2).
          type: array
          items: {$ref: "#/components/schemas/Term"}
          maxItems: 32
        b1: {$ref: "#/components/schemas/Matrix"}
        k: {$ref: "#/components/schemas/Matrix"}
        g: {$ref: "#/components/schemas/Matrix"}
        c: {$ref: "#/components/schemas/Matrix"}
        q: {$ref: "#/components/schemas/Matrix"}
        r: {$ref: "#/components/schemas/Matrix"}
        kd: {$ref: "#/components/schemas/Matrix"}
        gd: {$ref: "#/components/schemas/Matrix"}
        p0: {$ref: "#/components/schemas/Matrix"}
        p0_inv: {$ref: "#/components/schemas/Matrix"}
        x0: {$ref: "#/components/schemas/Vector"}
        d: {type: number, exclusiveMinimum: 0}
        t0: {type: number}
        forgetting: {$ref: "#/components/schemas/Forgetting"}
        integrator: {$ref: "#/components/schemas/Integrator"}
        sensors: {$ref: "#/components/schemas/Sensors"}
        gate: {$ref: "#/components/schemas/Gate"}
        identification:
          description: MMAE online identification of theta; null or absent = the bounds of the whole grid.
          oneOf:
            - $ref: "#/components/schemas/ParametricIdentification"
            - type: "null"
    Parameter:
      type: object
      description: The unknown parameter theta of a parametric model.
      required: [grid]
      additionalProperties: false
      properties:
        name:
          type: string
          maxLength: 64
          pattern: "^[^\\x00-\\x1f\\x7f-\\x9f]*$"
          description: For labels and messages (e.g. `mass`); at most 64 characters, no control characters.
        grid:
          description: theta_1 < ... < theta_N, strictly increasing (N from 2 to 256); the MMAE's grid and the points where the terms' values are given.
          type: array
          items: {type: number}
          minItems: 2
          maxItems: 256
          uniqueItems: true
    Term:
      type: object
      description: One term of A(theta) or B2(theta), coefficient(theta) × matrix.
      required: [matrix, values]
      additionalProperties: false
      properties:
        matrix:
          description: The fixed matrix A_k (n x n) or B2_l (n x m); not all zero.
          $ref: "#/components/schemas/Matrix"
        values:
          description: The coefficient at each grid point, one per point of parameter.grid.
          type: array
          items: {type: number}
          minItems: 2
          maxItems: 256
    ParametricIdentification:
      type: object
      description: >-
        A parametric model's MMAE settings (docs/estimator.md section 8). W and V
        are required (there is no preset to take them from); the interval
        rule's settings take the defaults of section 4.
      required: [process_noise, measurement_noise]
      additionalProperties: false
      properties:
        process_noise:
          description: W (r x r, positive semi-definite), the process-noise intensity entering through b1.
          $ref: "#/components/schemas/Matrix"
        measurement_noise:
          description: V (p x p, positive definite), the measurement-noise covariance.
          $ref: "#/components/schemas/Matrix"
        confidence: {type: number, exclusiveMinimum: 0, default: 3, description: "c of the interval mu -+ c sigma."}
        min_half_width: {type: number, minimum: 0, description: "Smallest half-width of the interval of theta (default: half the largest spacing of the grid)."}
        probability_floor: {type: number, minimum: 0, exclusiveMaximum: 0.5, default: 1.0e-9, description: "Smallest probability a grid point keeps, in [0, 1/N) for N points."}
        prior: {$ref: "#/components/schemas/Prior"}
    Sensors:
      type: array
      description: >-
        Named sensors beside the default one (`c`, `r`): each has its own
        output matrix, IQC weight and, with identification, MMAE
        measurement-noise covariance. The model's outputs are the default
        sensor's followed by each named sensor's (at most 32 in all); a
        Sample names its sensor and carries that sensor's y.
      maxItems: 16
      items: {$ref: "#/components/schemas/Sensor"}
    Sensor:
      type: object
      required: [name, c, r]
      additionalProperties: false
      properties:
        name: {type: string, minLength: 1, maxLength: 64, description: "What samples call it (a Sample's `sensor`); unique within the model."}
        c:
          description: Its output matrix (p_s x n, p_s >= 1).
          $ref: "#/components/schemas/Matrix"
        r:
          description: Its IQC weight (p_s x p_s, positive semi-definite).
          $ref: "#/components/schemas/Matrix"
        measurement_noise:
          description: Its MMAE measurement-noise covariance (p_s x p_s, positive definite); required with identification.
          $ref: "#/components/schemas/Matrix"
    Gate:
      type: object
      description: >-
        Outlier gating: a sample whose measurement would spend more than
        `budget_share` of the budget left, d + rho(t_j-), is applied as a
        sample without y (the set then holds under the weaker assumption
        that that sample's noise is unbounded) and reported `"gated": true`.
      required: [budget_share]
      additionalProperties: false
      properties:
        budget_share: {type: number, exclusiveMinimum: 0}
    Diagnostics:
      type: object
      description: 'What the sample told the estimator (sessions created with `"diagnostics": true`).'
      required: [innovation, energy, budget, budget_share, log_likelihoods]
      additionalProperties: false
      properties:
        innovation:
          description: "e = y - C xhat(t_j-), one entry per output of the model (named sensors' after the default's); null where y is missing."
          type: array
          items: {type: [number, "null"]}
        energy:
          description: "e'(R_o^-1 + C_o P(t_j-) C_o')^-1 e: the drop of rho the measurement causes alone; null without a measurement or once the set is unbounded."
          type: [number, "null"]
        budget: {type: [number, "null"], description: "d + rho(t_j-), the budget left before the sample."}
        budget_share: {type: [number, "null"], minimum: 0, description: "energy / budget; null without either (or with no budget left)."}
        log_likelihoods:
          description: "Each MMAE filter's log-likelihood of the measurement, -0.5 r'S^-1 r - 0.5 log det(2 pi S); null without identification or without a measurement (a filter that cannot score it: null)."
          type: [array, "null"]
          items: {type: [number, "null"]}
    Prior:
      type: array
      description: The MMAE's probabilities before the first sample, one per grid point (mass), each >= 0, summing to 1 (within 1e-6; normalised). Default uniform.
      items: {type: number, minimum: 0}
      minItems: 2
      maxItems: 256
    Sample:
      type: object
      description: One measurement/control sample. t must not decrease within a session.
      required: [t]
      additionalProperties: false
      properties:
        t: {type: number, description: Sample time, s.}
        y:
          description: The measurement at t; null or absent = none; a null entry = that output missing.
          type: [array, "null"]
          items: {type: [number, "null"]}
        u:
          description: Control applied from t on; absent or null = unchanged (zero before the first). For the HTS a bare number is allowed.
          oneOf:
            - type: "null"
            - type: number
            - type: array
              items: {type: number}
        sensor:
          description: The named sensor y comes from (its outputs only); absent or null = the default sensor.
          type: [string, "null"]
    Estimate:
      type: object
      description: >-
        The estimate after one sample. Numbers the estimator cannot give are
        null, never NaN or infinite, and an array holds numbers only: when the
        set is not verifiable, centre, p, shape, bounds, semi_axes, axes and
        volume are null; when it is, centre and p are given and any of shape,
        bounds, semi_axes, axes, volume and rho that overflowed (absurd inputs)
        is null. `identification` is left out of an estimate whose MMAE outputs
        overflowed. Every estimate a session produces carries its `seq`
        (1, 2, ... gapless per session, kept across restarts of a durable
        session); a revision (a late sample re-applied the later ones) also
        carries the seq it `revises`.
      allOf:
        - $ref: "#/components/schemas/EstimateFields"
        - required: [t, centre, p, rho, shape, bounds, realizable, verifiable]
    EstimateFields:
      type: object
      description: >-
        An Estimate, or the fields of one that a `fields` query asked for (in
        the Estimate's order).
      additionalProperties: false
      properties:
        seq: {type: integer, minimum: 1, description: "The estimate's place in its session's stream."}
        revises: {type: integer, minimum: 1, description: The seq of the estimate (of the same sample) this one replaces.}
        t: {type: number}
        centre:
          description: xhat, the centre of the set.
          type: [array, "null"]
          items: {type: number}
        p:
          type: [array, "null"]
          items: {type: array, items: {type: number}}
        rho: {type: [number, "null"]}
        shape:
          description: E = (d + rho) P; the set is {x ; (x - xhat)' E^-1 (x - xhat) <= 1}.
          type: [array, "null"]
          items: {type: array, items: {type: number}}
        bounds:
          description: "[lo, hi] per state."
          type: [array, "null"]
          items:
            type: array
            items: {type: number}
            minItems: 2
            maxItems: 2
        semi_axes:
          type: [array, "null"]
          items: {type: number}
        axes:
          type: [array, "null"]
          items: {type: array, items: {type: number}}
        volume: {type: [number, "null"]}
        realizable: {type: boolean, description: "d + rho >= 0: the data do not invalidate the model."}
        verifiable: {type: boolean, description: P finite and positive definite.}
        identification: {$ref: "#/components/schemas/IdentificationOutput"}
        gated: {type: boolean, description: "The outlier gate refused this sample's measurement (models with a gate only)."}
        diagnostics: {$ref: "#/components/schemas/Diagnostics"}
        truth:
          description: The plant's true state at t, one entry per state, like centre (simulation sessions only).
          type: array
          items: {type: number}
    IdentificationOutput:
      description: >-
        MMAE outputs, where identification is on: an HTS model's (rider
        masses, alpha and beta) or a parametric model's (theta, each term's
        coefficient). The two have no field in common but the MMAE's own
        (probabilities, mmae_centre, mmae_p), so a reader tells them apart
        by their fields (`mass_mean` or `parameter_mean`).
      oneOf:
        - $ref: "#/components/schemas/HtsIdentificationOutput"
        - $ref: "#/components/schemas/ParametricIdentificationOutput"
    HtsIdentificationOutput:
      type: object
      description: The HTS's identification outputs (docs/estimator.md section 4).
      required: [probabilities, mass_mean, mass_std, mass_interval, alpha, beta, k_alpha, k_beta, mmae_centre, mmae_p]
      additionalProperties: false
      properties:
        probabilities:
          description: Posterior probability of each mass of the grid (identification.masses), in order.
          type: array
          items: {type: number}
        mass_mean: {type: number, description: "mu, kg."}
        mass_std: {type: number, description: "sigma, kg."}
        mass_interval: {$ref: "#/components/schemas/Interval"}
        alpha: {type: number, description: Nominal alpha set for the next interval.}
        beta: {type: number, description: Nominal beta.}
        k_alpha: {type: number}
        k_beta: {type: number}
        mmae_centre: {$ref: "#/components/schemas/Vector"}
        mmae_p: {$ref: "#/components/schemas/Matrix"}
    ParametricIdentificationOutput:
      type: object
      description: A parametric model's identification outputs (docs/estimator.md section 8).
      required: [probabilities, parameter_mean, parameter_std, parameter_interval, coefficients, half_widths, mmae_centre, mmae_p]
      additionalProperties: false
      properties:
        probabilities:
          description: Posterior probability of each point of parameter.grid, in order.
          type: array
          items: {type: number}
        parameter_mean: {type: number, description: "mu of theta."}
        parameter_std: {type: number, description: "sigma of theta."}
        parameter_interval:
          description: The identified interval [lo, hi] of theta, within the grid.
          $ref: "#/components/schemas/Interval"
        coefficients:
          description: Each term's nominal coefficient c_k over the interval (the mid-point of its min and max), a_terms first, then b2_terms.
          type: array
          items: {type: number}
        half_widths:
          description: Each term's half-width h_k over the interval, same order; the uncertainty the set covers.
          type: array
          items: {type: number, minimum: 0}
        mmae_centre: {$ref: "#/components/schemas/Vector"}
        mmae_p: {$ref: "#/components/schemas/Matrix"}
    SessionRequest:
      type: object
      description: >-
        A new session of `model`; with `state` (what `GET .../state`
        exports), one that continues from that state bit for bit, its
        `last_t` the state's `t` (422 `invalid_state` if the state does not
        parse or fit the model).
      required: [model]
      additionalProperties: false
      properties:
        model: {$ref: "#/components/schemas/Model"}
        label: {type: [string, "null"], maxLength: 200}
        state:
          description: The estimator state to continue from (`GET .../state`'s); null or absent = the model's initial set.
          oneOf:
            - $ref: "#/components/schemas/EstimatorState"
            - type: "null"
        diagnostics: {type: boolean, default: false, description: "Per-sample diagnostics in each Estimate (kept through resets, model changes and restarts)."}
        reorder_window:
          type: number
          minimum: 0
          maximum: 3600
          default: 0
          description: >-
            Seconds: a sample up to this much before the session's last_t is
            put in its place (the estimator goes back to a checkpoint before it
            and re-applies the later samples, whose estimates are revised);
            earlier ones are `stale_sample`. 0: every sample before last_t is
            stale. At most 2048 samples are held for it (a window at a higher
            rate is shortened to them).
    ResetRequest:
      type: object
      description: >-
        Where the estimator restarts; what is not given (absent or null)
        comes from the model. Give at most one of p0 and p0_inv;
        `probabilities` only for a model that identifies.
      additionalProperties: false
      properties:
        t: {type: [number, "null"], description: "The restart time, not before the session's last_t (default: last_t; before any sample, the model's t0)."}
        x0:
          description: The centre, one entry per state.
          oneOf:
            - $ref: "#/components/schemas/Vector"
            - type: "null"
        p0:
          description: P0, positive definite.
          oneOf:
            - $ref: "#/components/schemas/Matrix"
            - type: "null"
        p0_inv:
          description: P0's inverse, positive definite.
          oneOf:
            - $ref: "#/components/schemas/Matrix"
            - type: "null"
        probabilities:
          description: The MMAE's probabilities, one per grid point, each >= 0, summing to 1 (within 1e-6).
          type: [array, "null"]
          items: {type: number, minimum: 0}
    ExactNumber:
      description: A number in its shortest exact form; one that is not finite as the string "NaN", "inf" or "-inf".
      oneOf:
        - type: number
        - type: string
          enum: [NaN, inf, "-inf"]
    ExactVector:
      type: array
      items: {$ref: "#/components/schemas/ExactNumber"}
    EstimatorState:
      type: object
      description: >-
        What an estimator has learnt from its samples, every number exact:
        the set (`sve`: P column-major, its centre, rho, d, whether P is
        still verifiable), the time of the last sample, the held control and,
        where the model identifies, the MMAE's bank and the identified
        interval. Opaque to most clients: read it with `GET .../state` and
        hand it back whole.
      required: [sve, t, u]
      additionalProperties: false
      properties:
        sve:
          type: object
          required: [p, xhat, rho, d, verifiable]
          additionalProperties: false
          properties:
            p: {$ref: "#/components/schemas/ExactVector"}
            xhat: {$ref: "#/components/schemas/ExactVector"}
            rho: {$ref: "#/components/schemas/ExactNumber"}
            d: {$ref: "#/components/schemas/ExactNumber"}
            verifiable: {type: boolean}
        t: {$ref: "#/components/schemas/ExactNumber"}
        u: {$ref: "#/components/schemas/ExactVector"}
        identification:
          oneOf:
            - type: "null"
            - type: object
              required: [mmae, mean, std, interval, bounds]
              additionalProperties: false
              properties:
                mmae:
                  type: object
                  required: [filters, log_p, probabilities, mean, cov, cached_intervals]
                  additionalProperties: false
                  properties:
                    filters:
                      description: Each filter's centre and covariance (column-major).
                      type: array
                      items:
                        type: array
                        minItems: 2
                        maxItems: 2
                        items: {$ref: "#/components/schemas/ExactVector"}
                    log_p: {$ref: "#/components/schemas/ExactVector"}
                    probabilities: {$ref: "#/components/schemas/ExactVector"}
                    mean: {$ref: "#/components/schemas/ExactVector"}
                    cov: {$ref: "#/components/schemas/ExactVector"}
                    cached_intervals: {$ref: "#/components/schemas/ExactVector"}
                mean: {$ref: "#/components/schemas/ExactNumber"}
                std: {$ref: "#/components/schemas/ExactNumber"}
                interval:
                  type: array
                  minItems: 2
                  maxItems: 2
                  items: {$ref: "#/components/schemas/ExactNumber"}
                bounds: {$ref: "#/components/schemas/ExactVector"}
    StateExport:
      type: object
      description: A session's model and its estimator's state (`GET .../state`), the body of a session that continues from them.
      required: [model, state, diagnostics]
      additionalProperties: false
      properties:
        model: {$ref: "#/components/schemas/Model"}
        state: {$ref: "#/components/schemas/EstimatorState"}
        diagnostics: {type: boolean}
    ControlEvent:
      type: object
      description: >-
        Sent to subscribers when the session is reset (`event: reset`) or
        its model changes (`event: model`, with whether the estimator was
        reset): the estimator's time and its estimate as it now stands.
      required: [event, t, estimate]
      additionalProperties: false
      properties:
        event: {type: string, enum: [reset, model]}
        t: {type: number}
        reset: {type: boolean}
        estimate: {$ref: "#/components/schemas/Estimate"}
    SimulationRequest:
      type: object
      description: >-
        A simulation (see `createSimulation`): the plant, its noise and input,
        and the estimator's model. Which fields apply depends on the model's
        kind; a field for the other kind of plant is refused (400).
      additionalProperties: false
      properties:
        mass: {type: number, exclusiveMinimum: 0, description: "True rider mass M2, kg: required for an HTS simulation (one the plant can carry, m0(M2) < 0), refused for the others."}
        theta: {type: number, description: "True value of a parametric model's parameter, within its grid [theta_1, theta_N]: required for a parametric simulation, refused for the others."}
        duration: {type: number, exclusiveMinimum: 0, maximum: 86400, default: 20, description: Length of the run, s.}
        speed: {type: number, minimum: 0, maximum: 10000, default: 1, description: "Simulated seconds per wall-clock second, 0.01 to 10000; 0 = as fast as possible."}
        seed: {type: integer, minimum: 0, default: 1, description: Seed of the noise; a run is reproducible from its request.}
        model:
          description: The estimator's model, any kind; its kind chooses the plant. Default the paper's HTS with identification matched to `noise` (HTS only, not together with `identification`).
          $ref: "#/components/schemas/Model"
        noise:
          description: >-
            Measurement-noise standard deviations, one per output. The HTS has
            2, [sd_theta, sd_rate] (default [0.002, 0.01]); a linear or
            parametric model one per row of c (default the square roots of the
            diagonal of a parametric model's identification.measurement_noise,
            else 0.01 each).
          type: array
          items: {type: number, minimum: 0}
          maxItems: 32
        process_noise:
          description: >-
            Standard deviations of the white process noise w, one per column
            of b1 (E[w w'] = diag(sd^2) delta); linear and parametric only.
            Default the square roots of the diagonal of a parametric model's
            identification.process_noise, else 0 (none).
          type: array
          items: {type: number, minimum: 0}
          maxItems: 32
        input:
          description: The control on every input channel (linear and parametric only); default the multi-sine of amplitude 1.
          $ref: "#/components/schemas/SimulationInput"
        period: {type: number, minimum: 0.001, default: 0.01, description: "Sample period, s (linear and parametric only; the HTS samples at 0.01 s)."}
        disturbance:
          type: object
          description: Sinusoidal disturbance on the measured angle, amplitude sin(2 pi frequency t) (HTS only).
          required: [amplitude, frequency]
          additionalProperties: false
          properties:
            amplitude: {type: number, minimum: 0, description: rad.}
            frequency: {type: number, minimum: 0, description: Hz.}
        identification: {type: boolean, default: true, description: Online identification (HTS only, and only without `model`; a model sets its own).}
        diagnostics: {type: boolean, default: false, description: The estimator's per-sample diagnostics.}
        initial_state:
          description: >-
            True x(0), one entry per state. The HTS: [theta, theta_dot]
            (default [0, 0]), |theta| < 1.4; a linear or parametric model:
            default the model's x0.
          type: array
          items: {type: number}
          maxItems: 32
        label: {type: [string, "null"], maxLength: 200}
    SimulationInput:
      description: The control of a simulated linear or parametric plant, the same signal on every input channel (the multi-sine with its frequencies in a different order on each, so that channels are not collinear).
      oneOf:
        - $ref: "#/components/schemas/MultisineInput"
        - $ref: "#/components/schemas/SineInput"
        - $ref: "#/components/schemas/StepInput"
        - $ref: "#/components/schemas/ZeroInput"
      discriminator:
        propertyName: kind
        mapping:
          multisine: "#/components/schemas/MultisineInput"
          sine: "#/components/schemas/SineInput"
          step: "#/components/schemas/StepInput"
          zero: "#/components/schemas/ZeroInput"
    MultisineInput:
      type: object
      description: "A sum of sines at 0.1, 0.23, 0.51, 1.1 and 2.3 Hz (Schroeder phases) peaking near `amplitude`: it excites a plant over two decades of frequency, which identification needs."
      required: [kind]
      additionalProperties: false
      properties:
        kind: {const: multisine}
        amplitude: {type: number, default: 1}
    SineInput:
      type: object
      description: u = amplitude sin(2 pi frequency t).
      required: [kind, amplitude, frequency]
      additionalProperties: false
      properties:
        kind: {const: sine}
        amplitude: {type: number}
        frequency: {type: number, minimum: 0, description: Hz.}
    StepInput:
      type: object
      description: u = amplitude from the start on.
      required: [kind, amplitude]
      additionalProperties: false
      properties:
        kind: {const: step}
        amplitude: {type: number}
    ZeroInput:
      type: object
      description: u = 0 (the plant driven by its noise and initial state only).
      required: [kind]
      additionalProperties: false
      properties:
        kind: {const: zero}
    SimulationInfo:
      description: The run as configured (the request with its defaults filled in), for either kind of plant.
      oneOf:
        - $ref: "#/components/schemas/HtsSimulationInfo"
        - $ref: "#/components/schemas/LinearSimulationInfo"
    HtsSimulationInfo:
      type: object
      description: An HTS run.
      required: [mass, duration, speed, seed, noise, disturbance, initial_state, period, samples]
      additionalProperties: false
      properties:
        mass: {type: number}
        duration: {type: number}
        speed: {type: number}
        seed: {type: integer}
        noise: {$ref: "#/components/schemas/Vector"}
        disturbance:
          type: object
          required: [amplitude, frequency]
          properties:
            amplitude: {type: number}
            frequency: {type: number}
        initial_state: {$ref: "#/components/schemas/Vector"}
        period: {type: number, description: Sample period, s.}
        samples: {type: integer, description: Samples in the whole run.}
    LinearSimulationInfo:
      type: object
      description: A linear or parametric model's run; `theta` and `input` as the request gave them (absent when it gave none).
      required: [duration, speed, seed, noise, process_noise, initial_state, period, samples]
      additionalProperties: false
      properties:
        theta: {type: number, description: The true parameter of a parametric model.}
        input: {$ref: "#/components/schemas/SimulationInput"}
        duration: {type: number}
        speed: {type: number}
        seed: {type: integer}
        noise: {$ref: "#/components/schemas/Vector"}
        process_noise: {$ref: "#/components/schemas/Vector"}
        initial_state: {$ref: "#/components/schemas/Vector"}
        period: {type: number, description: Sample period, s.}
        samples: {type: integer, description: "Samples in the whole run, floor(duration / period)."}
    Session:
      type: object
      required: [id, kind, label, created_at, status, model, diagnostics, reorder_window, epoch, seq, samples, rejected, last_t, producers, subscribers, links]
      properties:
        id: {type: string, pattern: "^[0-9a-f]{16}$"}
        kind: {type: string, enum: [estimator, simulation]}
        label: {type: [string, "null"]}
        created_at: {type: string, format: date-time}
        status:
          type: string
          enum: [running, finished, fallen, interrupted]
          description: Simulations are `finished` or `fallen` after their run, or `interrupted` when the server restarted (with `--data-dir`) during their run (a simulation is not resumed; its samples and history so far are kept); estimator sessions are always `running`.
        model: {$ref: "#/components/schemas/Model"}
        diagnostics: {type: boolean, description: Whether its estimates carry the per-sample diagnostics.}
        reorder_window: {type: number, minimum: 0, description: How late (seconds before last_t) a sample may come and still be put in its place.}
        epoch: {type: string, description: "The epoch of its seqs: it changes only when its history is lost; a resuming subscriber gives it with since_seq."}
        seq: {type: integer, minimum: 0, description: The seq of its latest estimate (0 before any).}
        samples: {type: integer, minimum: 0, description: Samples processed.}
        rejected: {type: integer, minimum: 0, description: Batches rejected.}
        last_t: {type: [number, "null"], description: "Time of the last applied sample (or of a reset, or the state a session was created from); null before any. After a restart (`--data-dir`) a producer resumes with samples strictly after it."}
        producers: {type: integer, minimum: 0, description: Open producer WebSockets.}
        subscribers: {type: integer, minimum: 0, description: Open subscriber WebSockets.}
        simulation: {$ref: "#/components/schemas/SimulationInfo"}
        node: {type: string, description: "The cluster's node serving it (in the session list of a cluster's node)."}
        links: {$ref: "#/components/schemas/SessionLinks"}
    StoredSession:
      type: object
      description: What the session list of a cluster's node shows of a session another node serves (or none does), as its creation record shows it; the counters live on its node.
      required: [id, kind, label, created_at, status, model, diagnostics, reorder_window, epoch, node, links]
      properties:
        id: {type: string, pattern: "^[0-9a-f]{16}$"}
        kind: {type: string, enum: [estimator, simulation]}
        label: {type: [string, "null"]}
        created_at: {type: string, format: date-time}
        status:
          type: string
          enum: [running, finished, fallen, interrupted]
          description: A simulation's is its latest snapshot's, and `interrupted` when no node runs it.
        model: {$ref: "#/components/schemas/Model"}
        diagnostics: {type: boolean}
        reorder_window: {type: number, minimum: 0}
        epoch: {type: string}
        node: {type: [string, "null"], description: "The node whose lease on it runs; null: none (the next request for it takes it)."}
        simulation: {$ref: "#/components/schemas/SimulationInfo"}
        links: {$ref: "#/components/schemas/SessionLinks"}
    SessionLinks:
      type: object
      description: Where a session's resources are.
      required: [self, samples, estimates, stream, subscribe, reset, model, state, predict]
      properties:
        self: {type: string}
        samples: {type: string}
        estimates: {type: string}
        stream: {type: string}
        subscribe: {type: string}
        reset: {type: string}
        model: {type: string}
        state: {type: string}
        predict: {type: string}
    SessionSummary:
      type: object
      description: What `GET /v1/sessions` shows of a session with `--read-access token`.
      required: [id, kind, created_at, status, links]
      additionalProperties: false
      properties:
        id: {type: string, pattern: "^[0-9a-f]{16}$"}
        kind: {type: string, enum: [estimator, simulation]}
        created_at: {type: string, format: date-time}
        status: {type: string, enum: [running, finished, fallen, interrupted]}
        links:
          type: object
          required: [self, samples, estimates, stream, subscribe]
          properties:
            self: {type: string}
            samples: {type: string}
            estimates: {type: string}
            stream: {type: string}
            subscribe: {type: string}
    SessionDetail:
      description: A session with its latest estimate.
      allOf:
        - $ref: "#/components/schemas/Session"
        - type: object
          required: [latest]
          properties:
            latest:
              oneOf:
                - $ref: "#/components/schemas/Estimate"
                - type: "null"
    CreatedSession:
      description: A new session with its write token (shown only here).
      allOf:
        - $ref: "#/components/schemas/Session"
        - type: object
          required: [token]
          properties:
            token: {type: string, pattern: "^[0-9a-f]{64}$"}
    ExampleSummary:
      type: object
      description: One ready model of `GET /v1/examples`.
      required: [name, kind, description, links]
      additionalProperties: false
      properties:
        name: {type: string, description: "The model file's name, without .json (e.g. `dc_motor`)."}
        kind: {type: string, enum: [hts, linear, parametric], description: The model's kind.}
        description: {type: string, description: What the model is.}
        links:
          type: object
          required: [model]
          additionalProperties: false
          properties:
            model: {type: string, description: "Its path, `/v1/examples/{name}`."}
