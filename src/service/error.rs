//! The service's errors: one stable `code` per kind of failure, and the body
//! `{"error": {"code": "...", "message": "..."}}` of every 4xx/5xx answer and
//! of every WebSocket error frame.

use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};

/// The stable, machine-readable kinds of failure (the `code` of an error body).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ErrorCode {
    /// The body or frame is not valid JSON (or an NDJSON line is not).
    InvalidJson,
    /// Valid JSON of the wrong shape: unknown or missing request fields, bad query.
    InvalidRequest,
    /// The model does not parse or fails validation.
    InvalidModel,
    /// A sample does not parse or the estimator refuses it.
    InvalidSample,
    /// A sample's `t` is before the session's last applied sample.
    StaleSample,
    /// More samples in one batch than the server allows.
    BatchTooLarge,
    /// Request body or WebSocket frame larger than the server allows.
    PayloadTooLarge,
    /// Content-Type not accepted by the endpoint.
    UnsupportedMediaType,
    /// A binary WebSocket frame (only text frames carry JSON).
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
    /// A bug or an unexpected failure on the server.
    Internal,
}

impl ErrorCode {
    /// Every code, in a fixed order (metrics, documentation, tests).
    pub const ALL: [ErrorCode; 24] = [
        ErrorCode::InvalidJson,
        ErrorCode::InvalidRequest,
        ErrorCode::InvalidModel,
        ErrorCode::InvalidSample,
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
        ErrorCode::TooManySessions,
        ErrorCode::TooManySubscribers,
        ErrorCode::TooManySockets,
        ErrorCode::UpgradeRequired,
        ErrorCode::MisdirectedRequest,
        ErrorCode::RequestTimeout,
        ErrorCode::UriTooLong,
        ErrorCode::HeadersTooLarge,
        ErrorCode::StorageUnavailable,
        ErrorCode::Internal,
    ];

    /// The snake_case code of the error body.
    pub fn as_str(self) -> &'static str {
        match self {
            ErrorCode::InvalidJson => "invalid_json",
            ErrorCode::InvalidRequest => "invalid_request",
            ErrorCode::InvalidModel => "invalid_model",
            ErrorCode::InvalidSample => "invalid_sample",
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
            ErrorCode::TooManySessions => "too_many_sessions",
            ErrorCode::TooManySubscribers => "too_many_subscribers",
            ErrorCode::TooManySockets => "too_many_sockets",
            ErrorCode::UpgradeRequired => "upgrade_required",
            ErrorCode::MisdirectedRequest => "misdirected_request",
            ErrorCode::RequestTimeout => "request_timeout",
            ErrorCode::UriTooLong => "uri_too_long",
            ErrorCode::HeadersTooLarge => "headers_too_large",
            ErrorCode::StorageUnavailable => "storage_unavailable",
            ErrorCode::Internal => "internal",
        }
    }

    /// The HTTP status that goes with the code.
    pub fn status(self) -> StatusCode {
        match self {
            ErrorCode::InvalidJson | ErrorCode::InvalidRequest => StatusCode::BAD_REQUEST,
            ErrorCode::InvalidModel | ErrorCode::InvalidSample => StatusCode::UNPROCESSABLE_ENTITY,
            ErrorCode::StaleSample | ErrorCode::ReadOnlySession => StatusCode::CONFLICT,
            ErrorCode::BatchTooLarge | ErrorCode::PayloadTooLarge => StatusCode::PAYLOAD_TOO_LARGE,
            ErrorCode::UnsupportedMediaType | ErrorCode::UnsupportedFrame => {
                StatusCode::UNSUPPORTED_MEDIA_TYPE
            }
            ErrorCode::Unauthorized => StatusCode::UNAUTHORIZED,
            ErrorCode::Forbidden => StatusCode::FORBIDDEN,
            ErrorCode::NotFound => StatusCode::NOT_FOUND,
            ErrorCode::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            ErrorCode::TooManySessions
            | ErrorCode::TooManySubscribers
            | ErrorCode::TooManySockets
            | ErrorCode::StorageUnavailable => StatusCode::SERVICE_UNAVAILABLE,
            ErrorCode::UpgradeRequired => StatusCode::UPGRADE_REQUIRED,
            ErrorCode::MisdirectedRequest => StatusCode::MISDIRECTED_REQUEST,
            ErrorCode::RequestTimeout => StatusCode::REQUEST_TIMEOUT,
            ErrorCode::UriTooLong => StatusCode::URI_TOO_LONG,
            ErrorCode::HeadersTooLarge => StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
            ErrorCode::Internal => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }
}

/// A failed request or frame: what went wrong, and where.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// See [`ErrorCode::InvalidJson`].
    #[error("{0}")]
    InvalidJson(String),
    /// See [`ErrorCode::InvalidRequest`].
    #[error("{0}")]
    InvalidRequest(String),
    /// See [`ErrorCode::InvalidModel`].
    #[error("{0}")]
    InvalidModel(String),
    /// See [`ErrorCode::InvalidSample`].
    #[error("{0}")]
    InvalidSample(String),
    /// See [`ErrorCode::StaleSample`].
    #[error("{0}")]
    StaleSample(String),
    /// See [`ErrorCode::BatchTooLarge`].
    #[error("batch has more than {max} samples (the server's --max-batch)")]
    BatchTooLarge {
        /// The limit.
        max: usize,
    },
    /// See [`ErrorCode::BatchTooLarge`]: the answer would not fit in `--max-answer-bytes`.
    #[error(
        "the answer to {samples} samples of this model could take {} MB ({estimate_bytes} bytes \
         per estimate), over the server's --max-answer-bytes: send at most {fits} samples per batch",
        (samples * estimate_bytes) >> 20
    )]
    AnswerTooLarge {
        /// Samples in the batch.
        samples: usize,
        /// The most bytes one estimate of the model takes.
        estimate_bytes: usize,
        /// The most samples that fit.
        fits: usize,
    },
    /// See [`ErrorCode::TooManySessions`]: the sessions' memory budget is reached.
    #[error(
        "the server's memory budget for sessions ({max_mb} MiB, --max-sessions-memory-mb) is \
         reached (this session would hold up to {needs_kib} KiB); delete a session first"
    )]
    MemoryBudget {
        /// The budget.
        max_mb: u64,
        /// What the new session would hold.
        needs_kib: u64,
    },
    /// See [`ErrorCode::PayloadTooLarge`].
    #[error("{what} is larger than {max} bytes")]
    PayloadTooLarge {
        /// "request body" or "frame".
        what: &'static str,
        /// The limit.
        max: usize,
    },
    /// See [`ErrorCode::UnsupportedMediaType`].
    #[error("{0}")]
    UnsupportedMediaType(String),
    /// See [`ErrorCode::UnsupportedFrame`].
    #[error("binary frames are not accepted; send JSON in text frames")]
    UnsupportedFrame,
    /// See [`ErrorCode::Unauthorized`].
    #[error("{0}")]
    Unauthorized(String),
    /// See [`ErrorCode::Forbidden`].
    #[error("{0}")]
    Forbidden(String),
    /// See [`ErrorCode::NotFound`].
    #[error("{0}")]
    NotFound(String),
    /// See [`ErrorCode::MethodNotAllowed`].
    #[error("method {method} is not allowed on {path}")]
    MethodNotAllowed {
        /// The request's method.
        method: String,
        /// The request's path.
        path: String,
    },
    /// See [`ErrorCode::ReadOnlySession`].
    #[error("session {0} is a simulation: its samples come from the simulator")]
    ReadOnlySession(String),
    /// See [`ErrorCode::TooManySessions`].
    #[error("the server already holds {0} sessions (its --max-sessions); delete one first")]
    TooManySessions(usize),
    /// See [`ErrorCode::TooManySubscribers`].
    #[error("session already has {0} subscribers (the server's --max-subscribers)")]
    TooManySubscribers(usize),
    /// See [`ErrorCode::TooManySockets`].
    #[error("session already has {0} WebSockets open (the server's --max-session-sockets)")]
    TooManySockets(usize),
    /// See [`ErrorCode::UpgradeRequired`].
    #[error("{0}")]
    UpgradeRequired(String),
    /// See [`ErrorCode::MisdirectedRequest`].
    #[error("{0}")]
    MisdirectedRequest(String),
    /// See [`ErrorCode::RequestTimeout`].
    #[error("{0}")]
    RequestTimeout(String),
    /// See [`ErrorCode::StorageUnavailable`].
    #[error("the store could not record this; nothing was applied: {0}")]
    StorageUnavailable(String),
    /// See [`ErrorCode::Internal`].
    #[error("internal error: {0}")]
    Internal(String),
}

impl ApiError {
    /// The stable code of this error.
    pub fn code(&self) -> ErrorCode {
        match self {
            ApiError::InvalidJson(_) => ErrorCode::InvalidJson,
            ApiError::InvalidRequest(_) => ErrorCode::InvalidRequest,
            ApiError::InvalidModel(_) => ErrorCode::InvalidModel,
            ApiError::InvalidSample(_) => ErrorCode::InvalidSample,
            ApiError::StaleSample(_) => ErrorCode::StaleSample,
            ApiError::BatchTooLarge { .. } | ApiError::AnswerTooLarge { .. } => {
                ErrorCode::BatchTooLarge
            }
            ApiError::PayloadTooLarge { .. } => ErrorCode::PayloadTooLarge,
            ApiError::UnsupportedMediaType(_) => ErrorCode::UnsupportedMediaType,
            ApiError::UnsupportedFrame => ErrorCode::UnsupportedFrame,
            ApiError::Unauthorized(_) => ErrorCode::Unauthorized,
            ApiError::Forbidden(_) => ErrorCode::Forbidden,
            ApiError::NotFound(_) => ErrorCode::NotFound,
            ApiError::MethodNotAllowed { .. } => ErrorCode::MethodNotAllowed,
            ApiError::ReadOnlySession(_) => ErrorCode::ReadOnlySession,
            ApiError::TooManySessions(_) | ApiError::MemoryBudget { .. } => {
                ErrorCode::TooManySessions
            }
            ApiError::TooManySubscribers(_) => ErrorCode::TooManySubscribers,
            ApiError::TooManySockets(_) => ErrorCode::TooManySockets,
            ApiError::UpgradeRequired(_) => ErrorCode::UpgradeRequired,
            ApiError::MisdirectedRequest(_) => ErrorCode::MisdirectedRequest,
            ApiError::RequestTimeout(_) => ErrorCode::RequestTimeout,
            ApiError::StorageUnavailable(_) => ErrorCode::StorageUnavailable,
            ApiError::Internal(_) => ErrorCode::Internal,
        }
    }

    /// No session with this id.
    pub fn no_session(id: &str) -> Self {
        ApiError::NotFound(format!("no session with id {id:?}"))
    }

    /// The error body: `{"error": {"code": "...", "message": "..."}}`.
    pub fn body(&self) -> String {
        serde_json::json!({
            "error": {"code": self.code().as_str(), "message": self.to_string()}
        })
        .to_string()
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let code = self.code();
        let mut response = (
            code.status(),
            [(header::CONTENT_TYPE, "application/json")],
            self.body(),
        )
            .into_response();
        // Read back by the metrics layer (errors by code).
        response.extensions_mut().insert(code);
        response
    }
}
