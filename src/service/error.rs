//! The service's errors: one stable `code` per kind of failure, and the body
//! `{"error": {"code": "...", "message": "..."}}` of every 4xx/5xx answer and
//! of every WebSocket error frame.

use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};

use crate::core::StepError;
use crate::service::app::CreateError;
use crate::service::app::cluster::LookupError;
use crate::service::app::list::ListError;
use crate::service::report::chain;
use crate::service::session::view::Gap;
use crate::service::session::{ControlError, RegistryError, SessionError};
use crate::service::store::StoreError;
use crate::service::tasks::simulation::SimulationError;
pub use crate::wire::ErrorCode;
use crate::wire::batch::BatchError;
use crate::wire::model::ModelInputError;
use crate::wire::state::StateInputError;

/// The HTTP status that goes with `code`.
pub fn status(code: ErrorCode) -> StatusCode {
    match code {
        ErrorCode::InvalidJson | ErrorCode::InvalidRequest => StatusCode::BAD_REQUEST,
        ErrorCode::InvalidModel
        | ErrorCode::InvalidSample
        | ErrorCode::InvalidReset
        | ErrorCode::InvalidState => StatusCode::UNPROCESSABLE_ENTITY,
        ErrorCode::StaleSample | ErrorCode::ReadOnlySession | ErrorCode::IncompatibleModel => {
            StatusCode::CONFLICT
        }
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
        | ErrorCode::StorageUnavailable
        | ErrorCode::SessionMoved
        | ErrorCode::Timeout => StatusCode::SERVICE_UNAVAILABLE,
        ErrorCode::UpgradeRequired => StatusCode::UPGRADE_REQUIRED,
        ErrorCode::HistoryGap => StatusCode::GONE,
        ErrorCode::MisdirectedRequest => StatusCode::MISDIRECTED_REQUEST,
        ErrorCode::RequestTimeout => StatusCode::REQUEST_TIMEOUT,
        ErrorCode::UriTooLong => StatusCode::URI_TOO_LONG,
        ErrorCode::HeadersTooLarge => StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
        ErrorCode::Internal => StatusCode::INTERNAL_SERVER_ERROR,
    }
}

/// A failed request or frame: what went wrong, and where.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// A batch of samples, a frame or a request body that does not parse.
    #[error(transparent)]
    Batch(#[from] BatchError),
    /// A model that does not parse or validate (`invalid_model`).
    #[error(transparent)]
    Model(#[from] ModelInputError),
    /// A batch the session refused.
    #[error(transparent)]
    Session(#[from] SessionError),
    /// A reset, a model change or a prediction the session refused.
    #[error(transparent)]
    Control(#[from] ControlError),
    /// An estimator state to start from that does not parse.
    #[error(transparent)]
    State(#[from] StateInputError),
    /// No such session, or no room for a new one.
    #[error(transparent)]
    Registry(#[from] RegistryError),
    /// A session this cluster node does not serve now, or could not take over.
    #[error(transparent)]
    Lookup(#[from] LookupError),
    /// A session that could not be created.
    #[error(transparent)]
    Create(#[from] CreateError),
    /// A simulation that could not be started.
    #[error(transparent)]
    Simulation(#[from] SimulationError),
    /// The session list could not be read from the store (a cluster's node).
    #[error(transparent)]
    List(#[from] ListError),
    /// The store could not record a write (`storage_unavailable`).
    #[error("the store could not record this; nothing was applied")]
    Storage(#[from] StoreError),
    /// See [`ErrorCode::InvalidJson`].
    #[error("{0}")]
    InvalidJson(String),
    /// See [`ErrorCode::InvalidRequest`].
    #[error("{0}")]
    InvalidRequest(String),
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
    #[error(
        "binary frames are CBOR, on a socket opened with ?encoding=cbor; send JSON in text frames"
    )]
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
    /// See [`ErrorCode::Timeout`].
    #[error(
        "the request was not answered within the server's --request-timeout of {0:?}; \
         whether it took effect is unknown: read the session before sending it again"
    )]
    Timeout(std::time::Duration),
    /// See [`ErrorCode::HistoryGap`].
    #[error(transparent)]
    HistoryGap(#[from] Gap),
    /// See [`ErrorCode::Internal`].
    #[error("internal error: {0}")]
    Internal(String),
}

impl ApiError {
    /// The stable code of this error.
    pub fn code(&self) -> ErrorCode {
        match self {
            ApiError::Batch(e) => e.code(),
            ApiError::Model(_) => ErrorCode::InvalidModel,
            ApiError::Session(e) => session_code(e),
            ApiError::Control(e) => control_code(e),
            ApiError::State(StateInputError::Model(_)) => ErrorCode::InvalidModel,
            ApiError::State(_) => ErrorCode::InvalidState,
            ApiError::Registry(e) => registry_code(e),
            ApiError::Lookup(e) => lookup_code(e),
            ApiError::Create(e) => create_code(e),
            ApiError::Simulation(SimulationError::Request(_)) => ErrorCode::InvalidRequest,
            ApiError::Simulation(SimulationError::Model(_)) => ErrorCode::InvalidModel,
            ApiError::Simulation(SimulationError::Create(e)) => create_code(e),
            ApiError::Storage(_) | ApiError::List(_) => ErrorCode::StorageUnavailable,
            ApiError::InvalidJson(_) => ErrorCode::InvalidJson,
            ApiError::InvalidRequest(_) => ErrorCode::InvalidRequest,
            ApiError::PayloadTooLarge { .. } => ErrorCode::PayloadTooLarge,
            ApiError::UnsupportedMediaType(_) => ErrorCode::UnsupportedMediaType,
            ApiError::UnsupportedFrame => ErrorCode::UnsupportedFrame,
            ApiError::Unauthorized(_) => ErrorCode::Unauthorized,
            ApiError::Forbidden(_) => ErrorCode::Forbidden,
            ApiError::NotFound(_) => ErrorCode::NotFound,
            ApiError::MethodNotAllowed { .. } => ErrorCode::MethodNotAllowed,
            ApiError::ReadOnlySession(_) => ErrorCode::ReadOnlySession,
            ApiError::TooManySubscribers(_) => ErrorCode::TooManySubscribers,
            ApiError::TooManySockets(_) => ErrorCode::TooManySockets,
            ApiError::UpgradeRequired(_) => ErrorCode::UpgradeRequired,
            ApiError::MisdirectedRequest(_) => ErrorCode::MisdirectedRequest,
            ApiError::RequestTimeout(_) => ErrorCode::RequestTimeout,
            ApiError::Timeout(_) => ErrorCode::Timeout,
            ApiError::HistoryGap(_) => ErrorCode::HistoryGap,
            ApiError::Internal(_) => ErrorCode::Internal,
        }
    }

    /// The error body: `{"error": {"code": "...", "message": "..."}}`, the
    /// message the error and its sources.
    pub fn body(&self) -> String {
        serde_json::json!({
            "error": {"code": self.code().as_str(), "message": chain(self)}
        })
        .to_string()
    }
}

fn session_code(e: &SessionError) -> ErrorCode {
    match e {
        SessionError::AnswerTooLarge { .. } => ErrorCode::BatchTooLarge,
        SessionError::Step {
            source: StepError::TimeWentBack { .. },
            ..
        }
        | SessionError::Late { .. } => ErrorCode::StaleSample,
        SessionError::Step { .. }
        | SessionError::Sensor { .. }
        | SessionError::StepsOverBudget { .. }
        | SessionError::OverBudget { .. } => ErrorCode::InvalidSample,
        SessionError::NotLogged(StoreError::Fenced) | SessionError::Moved => {
            ErrorCode::SessionMoved
        }
        SessionError::NotLogged(_) | SessionError::LogBroken | SessionError::Stopping => {
            ErrorCode::StorageUnavailable
        }
        SessionError::Pool(_) => ErrorCode::Internal,
    }
}

fn control_code(e: &ControlError) -> ErrorCode {
    match e {
        ControlError::Reset(_) | ControlError::SimulationTime => ErrorCode::InvalidReset,
        ControlError::Model(_) | ControlError::TooCostly(_) => ErrorCode::InvalidModel,
        ControlError::Incompatible(_) | ControlError::Plant { .. } => ErrorCode::IncompatibleModel,
        ControlError::Memory(e) => registry_code(e),
        ControlError::Session(e) | ControlError::Predict { source: e, .. } => session_code(e),
        ControlError::Broken => ErrorCode::StorageUnavailable,
        ControlError::PredictBefore { .. } => ErrorCode::InvalidSample,
    }
}

fn lookup_code(e: &LookupError) -> ErrorCode {
    match e {
        LookupError::NotFound(e) => registry_code(e),
        LookupError::Held { .. } | LookupError::Lapsed(_) => ErrorCode::SessionMoved,
        LookupError::Store { .. } => ErrorCode::StorageUnavailable,
        LookupError::Damaged { .. } => ErrorCode::Internal,
    }
}

fn registry_code(e: &RegistryError) -> ErrorCode {
    match e {
        RegistryError::Full(_) | RegistryError::MemoryBudget { .. } => ErrorCode::TooManySessions,
        RegistryError::Collision => ErrorCode::Internal,
        RegistryError::NotFound(_) => ErrorCode::NotFound,
    }
}

fn create_code(e: &CreateError) -> ErrorCode {
    match e {
        CreateError::Label => ErrorCode::InvalidRequest,
        CreateError::TooCostly(_) => ErrorCode::InvalidModel,
        CreateError::State(_) => ErrorCode::InvalidState,
        CreateError::Registry(e) => registry_code(e),
        CreateError::NotStored(_) => ErrorCode::StorageUnavailable,
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let code = self.code();
        let mut response = (
            status(code),
            [(header::CONTENT_TYPE, "application/json")],
            self.body(),
        )
            .into_response();
        // Read back by the metrics layer (errors by code).
        response.extensions_mut().insert(code);
        response
    }
}
