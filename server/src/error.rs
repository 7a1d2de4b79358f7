//! The service layer's error, and its mapping onto gRPC status codes.

use crate::store::StoreError;
use tonic::{Code, Status};

/// Everything an RPC can fail with.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// A request field is missing or wrong; the message names the field.
    #[error("{field}: {problem}")]
    InvalidArgument {
        /// Path of the field, e.g. `height_map.cell`.
        field: String,
        /// What is wrong with it.
        problem: String,
    },
    /// An id does not exist.
    #[error("{0} not found")]
    NotFound(String),
    /// The request is valid but the state does not allow it (stale version).
    #[error("{0}")]
    FailedPrecondition(String),
    /// The request asks for more than the server allows.
    #[error("{0}")]
    ResourceExhausted(String),
    /// The RPC is not built yet.
    #[error("{0}")]
    Unimplemented(String),
    /// The client went away or cancelled.
    #[error("request cancelled")]
    Cancelled,
    /// The request's deadline passed.
    #[error("deadline exceeded")]
    DeadlineExceeded,
    /// Anything else: logged in full, shown to the client as "internal
    /// error".
    #[error("internal error: {0}")]
    Internal(String),
}

impl ServiceError {
    /// An invalid-argument error for `field`.
    pub fn invalid(field: impl Into<String>, problem: impl Into<String>) -> Self {
        Self::InvalidArgument { field: field.into(), problem: problem.into() }
    }
}

impl From<StoreError> for ServiceError {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::NotFound(what) => Self::NotFound(what),
            StoreError::Conflict(msg) => Self::FailedPrecondition(msg),
            StoreError::Database(e) => Self::Internal(format!("database: {e}")),
            StoreError::Corrupt(e) => Self::Internal(format!("stored value does not decode: {e}")),
            StoreError::Migrate(e) => Self::Internal(format!("migration: {e}")),
        }
    }
}

impl From<ServiceError> for Status {
    fn from(e: ServiceError) -> Self {
        let code = match &e {
            ServiceError::InvalidArgument { .. } => Code::InvalidArgument,
            ServiceError::NotFound(_) => Code::NotFound,
            ServiceError::FailedPrecondition(_) => Code::FailedPrecondition,
            ServiceError::ResourceExhausted(_) => Code::ResourceExhausted,
            ServiceError::Unimplemented(_) => Code::Unimplemented,
            ServiceError::Cancelled => Code::Cancelled,
            ServiceError::DeadlineExceeded => Code::DeadlineExceeded,
            ServiceError::Internal(detail) => {
                tracing::error!(%detail, "internal error");
                return Status::internal("internal error");
            }
        };
        Status::new(code, e.to_string())
    }
}
