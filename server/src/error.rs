//! The service layer's error, and its mapping onto gRPC status codes: the
//! one place where errors of the store, the planner core and validation
//! become a `tonic::Status`.

use crate::store::StoreError;
use cairn_core::planner::PlannerError;
use cairn_core::search::Cancelled;
use cairn_core::stone::StoneError;
use tonic::{Code, Status};

/// Everything an RPC can fail with.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// A request field is missing or wrong.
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
    /// The planner is too busy to take the request now (its queue is
    /// full, or it could not start before its deadline): RESOURCE_EXHAUSTED
    /// with a `grpc-retry-pushback-ms` trailer.
    #[error("{message}")]
    Overloaded {
        /// Why.
        message: String,
        /// When to retry, ms.
        retry_after_ms: u64,
    },
    /// The state cannot be reached now (the database is down or
    /// unreachable): UNAVAILABLE, which clients may retry. The detail is
    /// logged, not sent.
    #[error("the database is unavailable; retry later")]
    Unavailable(String),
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

    /// The same error for a field nested under `prefix` (`robot` +
    /// `arm.max_reach` is `robot.arm.max_reach`); other errors unchanged.
    pub fn under(self, prefix: &str) -> Self {
        match self {
            Self::InvalidArgument { field, problem } => Self::InvalidArgument { field: format!("{prefix}.{field}"), problem },
            other => other,
        }
    }

    /// An error in data the server stored itself, which validated when it
    /// was written: a fault of the server, not of the request.
    pub fn stored(what: &str, e: ServiceError) -> Self {
        Self::Internal(format!("stored {what} does not validate: {e}"))
    }
}

impl From<StoreError> for ServiceError {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::NotFound(what) => Self::NotFound(what),
            StoreError::Conflict(msg) => Self::FailedPrecondition(msg),
            StoreError::Unavailable(e) => Self::Unavailable(e.to_string()),
            StoreError::Database(e) => Self::Internal(format!("database: {e}")),
            StoreError::NewerSchema(v) => Self::Internal(format!("database schema: migration {v} unknown")),
            StoreError::Corrupt(e) => Self::Internal(format!("stored value does not decode: {e}")),
            StoreError::Migrate(e) => Self::Internal(format!("migration: {e}")),
        }
    }
}

impl From<Cancelled> for ServiceError {
    fn from(c: Cancelled) -> Self {
        match c {
            Cancelled::Cancelled => Self::Cancelled,
            Cancelled::DeadlineExceeded => Self::DeadlineExceeded,
        }
    }
}

impl From<PlannerError> for ServiceError {
    fn from(e: PlannerError) -> Self {
        match e {
            PlannerError::TooMuchWork(msg) => Self::ResourceExhausted(msg),
            PlannerError::Unplannable(msg) => Self::FailedPrecondition(msg),
            PlannerError::Cancelled(c) => c.into(),
            PlannerError::Inconsistent(msg) => Self::Internal(format!("planner input: {msg}")),
        }
    }
}

impl From<StoneError> for ServiceError {
    /// A stone that cannot be registered is the request's fault: the error
    /// names the field.
    fn from(e: StoneError) -> Self {
        Self::invalid(e.field(), e.problem())
    }
}

impl From<ServiceError> for Status {
    fn from(e: ServiceError) -> Self {
        let code = match &e {
            ServiceError::InvalidArgument { .. } => Code::InvalidArgument,
            ServiceError::NotFound(_) => Code::NotFound,
            ServiceError::FailedPrecondition(_) => Code::FailedPrecondition,
            ServiceError::ResourceExhausted(_) => Code::ResourceExhausted,
            ServiceError::Overloaded { message, retry_after_ms } => {
                let mut md = tonic::metadata::MetadataMap::new();
                md.insert("grpc-retry-pushback-ms", tonic::metadata::MetadataValue::from(*retry_after_ms));
                return Status::with_metadata(Code::ResourceExhausted, message.clone(), md);
            }
            ServiceError::Unavailable(detail) => {
                tracing::warn!(%detail, "database unavailable");
                Code::Unavailable
            }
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
