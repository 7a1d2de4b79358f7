//! CPU work off the tokio runtime: jobs run on the planner's own rayon pool
//! and the handler awaits a oneshot, so no tokio worker ever runs MARS,
//! navigability or physics.

use crate::error::ServiceError;

/// Runs `f` on `pool` and awaits its result. A panic in the job becomes an
/// internal error, not a crashed server.
pub async fn on_pool<T: Send + 'static>(pool: &rayon::ThreadPool, f: impl FnOnce() -> T + Send + 'static) -> Result<T, ServiceError> {
    let (tx, rx) = tokio::sync::oneshot::channel();
    pool.spawn(move || {
        let _ = tx.send(std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)));
    });
    match rx.await {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(panic)) => {
            let what = panic.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| panic.downcast_ref::<String>().cloned()).unwrap_or_default();
            Err(ServiceError::Internal(format!("planner job panicked: {what}")))
        }
        Err(_) => Err(ServiceError::Internal("planner job was dropped".into())),
    }
}
