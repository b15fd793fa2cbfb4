//! Sessions, each an estimator behind its own lock:
//!
//! - [`live`]: the session, its life cycle and counters; [`fit`]: what
//!   follows from its model; [`registry`]: all of them, within the server's
//!   count and memory budget; [`end`]: the signal its sockets and
//!   simulation end on; [`token`]: ids and tokens.
//! - [`step`]: a batch stepped within the request's CPU budget, each
//!   Estimate written once with its seq ([`estimate`]), a late sample put
//!   in its place among those [`reorder`] holds; [`pipeline`]: the write-ahead
//!   path from a batch, or a control change, to its readers ([`shown`]);
//!   [`error`]: why a batch is refused.
//! - [`control`]: a reset and a model change, live and replayed;
//!   [`predict`]: a prediction and the export of the estimator's state.
//! - [`view`]: what reads show; [`snapshot`], [`records`], [`restore`]: the
//!   session in the store and back; [`lease`]: its lease on a cluster's node.

pub mod control;
pub mod end;
pub mod error;
pub mod estimate;
pub mod fit;
pub mod lease;
pub mod live;
pub mod pipeline;
pub mod predict;
pub mod records;
pub mod registry;
pub mod reorder;
pub mod restore;
pub mod shown;
pub mod snapshot;
pub mod step;
pub mod token;
pub mod view;

pub use control::ControlError;
pub use error::SessionError;
pub use estimate::EstimateJson;
pub use fit::SessionLimits;
pub use live::{Session, SessionInit};
pub use pipeline::Applied;
pub use registry::RegistryError;
pub use step::Batch;
pub use view::View;
