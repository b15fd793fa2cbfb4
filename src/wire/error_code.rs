//! The API's stable error codes: the `code` of every error body
//! `{"error": {"code": "...", "message": "..."}}` and WebSocket error frame
//! (docs/api.md, "Errors"), shared by the server and its clients.

/// The stable, machine-readable kinds of failure (the `code` of an error body).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ErrorCode {
    /// The body or frame is not valid JSON (or an NDJSON line is not, or a
    /// binary frame is not valid CBOR).
    InvalidJson,
    /// Valid JSON of the wrong shape: unknown or missing request fields, bad query.
    InvalidRequest,
    /// The model does not parse or fails validation.
    InvalidModel,
    /// A sample does not parse or the estimator refuses it (or a
    /// prediction's `t`).
    InvalidSample,
    /// A reset's body does not fit the session's model (`x0`, `p0`,
    /// `probabilities`, `t` before `last_t`, ...).
    InvalidReset,
    /// An estimator state to start a session from does not parse or does
    /// not fit its model.
    InvalidState,
    /// A sample's `t` is before the session's last applied sample.
    StaleSample,
    /// More samples in one batch than the server allows.
    BatchTooLarge,
    /// Request body or WebSocket frame larger than the server allows.
    PayloadTooLarge,
    /// Content-Type not accepted by the endpoint.
    UnsupportedMediaType,
    /// A binary WebSocket frame on a socket that did not ask for
    /// `?encoding=cbor`.
    UnsupportedFrame,
    /// No credentials (session token or API key) were given.
    Unauthorized,
    /// Credentials were given but are wrong.
    Forbidden,
    /// No such session or route.
    NotFound,
    /// The route exists but not with this method.
    MethodNotAllowed,
    /// Samples sent to a simulator session (its samples come from the simulator).
    ReadOnlySession,
    /// A new model that cannot take over the session's estimator state
    /// (another kind, other dimensions, another identification grid):
    /// `?reset=true` restarts the estimator with it.
    IncompatibleModel,
    /// The estimates after a `since_seq` are no longer held (the history
    /// moved on, or the session's epoch changed).
    HistoryGap,
    /// The server holds as many sessions as it allows.
    TooManySessions,
    /// The session has as many subscribers as the server allows.
    TooManySubscribers,
    /// The session has as many WebSockets (producers and subscribers) as the server allows.
    TooManySockets,
    /// A WebSocket endpoint was requested without a WebSocket upgrade.
    UpgradeRequired,
    /// The request names a host this server does not answer for (its
    /// `Host`: DNS rebinding; see `--allowed-host`).
    MisdirectedRequest,
    /// The request's body did not arrive within `--body-read-timeout`.
    RequestTimeout,
    /// The request target is longer than the server reads (hyper's limit).
    UriTooLong,
    /// The request's headers are larger than the server reads (hyper's limit).
    HeadersTooLarge,
    /// The durable store could not record the samples (`--data-dir`):
    /// nothing was applied; retry later.
    StorageUnavailable,
    /// A cluster's node does not serve this session now: another node holds
    /// its lease, or this node has just lost it. Nothing was applied; retry
    /// (the proxy's routing, or the other node's release, moves it).
    SessionMoved,
    /// The request was not answered within `--request-timeout`; whether a
    /// write took effect is unknown: read before sending it again.
    Timeout,
    /// A bug or an unexpected failure on the server.
    Internal,
}

impl ErrorCode {
    /// Every code, in a fixed order (metrics, documentation, tests).
    pub const ALL: [ErrorCode; 30] = [
        ErrorCode::InvalidJson,
        ErrorCode::InvalidRequest,
        ErrorCode::InvalidModel,
        ErrorCode::InvalidSample,
        ErrorCode::InvalidReset,
        ErrorCode::InvalidState,
        ErrorCode::StaleSample,
        ErrorCode::BatchTooLarge,
        ErrorCode::PayloadTooLarge,
        ErrorCode::UnsupportedMediaType,
        ErrorCode::UnsupportedFrame,
        ErrorCode::Unauthorized,
        ErrorCode::Forbidden,
        ErrorCode::NotFound,
        ErrorCode::MethodNotAllowed,
        ErrorCode::ReadOnlySession,
        ErrorCode::IncompatibleModel,
        ErrorCode::HistoryGap,
        ErrorCode::TooManySessions,
        ErrorCode::TooManySubscribers,
        ErrorCode::TooManySockets,
        ErrorCode::UpgradeRequired,
        ErrorCode::MisdirectedRequest,
        ErrorCode::RequestTimeout,
        ErrorCode::UriTooLong,
        ErrorCode::HeadersTooLarge,
        ErrorCode::StorageUnavailable,
        ErrorCode::SessionMoved,
        ErrorCode::Timeout,
        ErrorCode::Internal,
    ];

    /// The snake_case code of the error body.
    pub fn as_str(self) -> &'static str {
        match self {
            ErrorCode::InvalidJson => "invalid_json",
            ErrorCode::InvalidRequest => "invalid_request",
            ErrorCode::InvalidModel => "invalid_model",
            ErrorCode::InvalidSample => "invalid_sample",
            ErrorCode::InvalidReset => "invalid_reset",
            ErrorCode::InvalidState => "invalid_state",
            ErrorCode::StaleSample => "stale_sample",
            ErrorCode::BatchTooLarge => "batch_too_large",
            ErrorCode::PayloadTooLarge => "payload_too_large",
            ErrorCode::UnsupportedMediaType => "unsupported_media_type",
            ErrorCode::UnsupportedFrame => "unsupported_frame",
            ErrorCode::Unauthorized => "unauthorized",
            ErrorCode::Forbidden => "forbidden",
            ErrorCode::NotFound => "not_found",
            ErrorCode::MethodNotAllowed => "method_not_allowed",
            ErrorCode::ReadOnlySession => "read_only_session",
            ErrorCode::IncompatibleModel => "incompatible_model",
            ErrorCode::HistoryGap => "history_gap",
            ErrorCode::TooManySessions => "too_many_sessions",
            ErrorCode::TooManySubscribers => "too_many_subscribers",
            ErrorCode::TooManySockets => "too_many_sockets",
            ErrorCode::UpgradeRequired => "upgrade_required",
            ErrorCode::MisdirectedRequest => "misdirected_request",
            ErrorCode::RequestTimeout => "request_timeout",
            ErrorCode::UriTooLong => "uri_too_long",
            ErrorCode::HeadersTooLarge => "headers_too_large",
            ErrorCode::StorageUnavailable => "storage_unavailable",
            ErrorCode::SessionMoved => "session_moved",
            ErrorCode::Timeout => "timeout",
            ErrorCode::Internal => "internal",
        }
    }
}
