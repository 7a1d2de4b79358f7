//! Cooperative cancellation for planner jobs.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Why a plan stopped early.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Cancelled {
    /// The token was cancelled (the client went away).
    #[error("the plan was cancelled")]
    Cancelled,
    /// The deadline passed.
    #[error("the plan's deadline passed")]
    DeadlineExceeded,
}

/// A shared flag plus an optional deadline. The planner checks it before
/// each candidate and every few physics steps
/// ([`crate::physics::sim::STOP_CHECK_STEPS`]), so a cancelled plan stops
/// within about one candidate's time per worker thread.
#[derive(Debug, Clone, Default)]
pub struct CancelToken {
    flag: Arc<AtomicBool>,
    deadline: Option<Instant>,
}

impl CancelToken {
    /// A token that fires only when [`CancelToken::cancel`] is called.
    pub fn new() -> Self {
        Self::default()
    }

    /// A token that also fires once `deadline` has passed.
    pub fn with_deadline(deadline: Instant) -> Self {
        Self { flag: Arc::default(), deadline: Some(deadline) }
    }

    /// Fire the token; every clone sees it.
    pub fn cancel(&self) {
        self.flag.store(true, Ordering::Relaxed);
    }

    /// `Err` once the token fired or the deadline passed.
    pub fn check(&self) -> Result<(), Cancelled> {
        if self.flag.load(Ordering::Relaxed) {
            return Err(Cancelled::Cancelled);
        }
        match self.deadline {
            Some(d) if Instant::now() >= d => Err(Cancelled::DeadlineExceeded),
            _ => Ok(()),
        }
    }

    /// True once the token fired or the deadline passed.
    pub fn is_cancelled(&self) -> bool {
        self.check().is_err()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn clones_share_the_flag_and_deadlines_fire() {
        let t = CancelToken::new();
        let c = t.clone();
        assert_eq!(c.check(), Ok(()));
        t.cancel();
        assert_eq!(c.check(), Err(Cancelled::Cancelled));
        let d = CancelToken::with_deadline(Instant::now() - Duration::from_millis(1));
        assert_eq!(d.check(), Err(Cancelled::DeadlineExceeded));
        let later = CancelToken::with_deadline(Instant::now() + Duration::from_secs(60));
        assert!(!later.is_cancelled());
    }
}
