//! A request's cancellation token: it fires when the client goes away
//! (tonic drops the handler's future) and when the request's deadline
//! passes, and the planner jobs stop.

use cairn_core::search::CancelToken;
use std::time::{Duration, Instant};

/// Fires the token when dropped: tonic drops a handler's future when the
/// client cancels or its deadline passes.
#[derive(Debug)]
pub struct CancelOnDrop(pub CancelToken);

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        self.0.cancel();
    }
}

/// The request's token, with the deadline of its `grpc-timeout` header.
pub fn token(metadata: &tonic::metadata::MetadataMap) -> CancelToken {
    match deadline(metadata, Instant::now()) {
        Some(d) => CancelToken::with_deadline(d),
        None => CancelToken::new(),
    }
}

/// The request's deadline from its `grpc-timeout` header. tonic enforces
/// that header itself and answers CANCELLED ("Timeout expired"), so the
/// planner stops a little earlier — by a quarter of the budget, at most
/// 50 ms — and answers DEADLINE_EXCEEDED, as gRPC means it.
pub fn deadline(metadata: &tonic::metadata::MetadataMap, start: Instant) -> Option<Instant> {
    let v = metadata.get("grpc-timeout")?.to_str().ok()?;
    let (num, unit) = v.split_at(v.len().checked_sub(1)?);
    let n: u64 = num.parse().ok()?;
    let budget = match unit {
        "H" => Duration::from_secs(n.saturating_mul(3600)),
        "M" => Duration::from_secs(n.saturating_mul(60)),
        "S" => Duration::from_secs(n),
        "m" => Duration::from_millis(n),
        "u" => Duration::from_micros(n),
        "n" => Duration::from_nanos(n),
        _ => return None,
    };
    let margin = (budget / 4).min(Duration::from_millis(50));
    Some(start + budget - margin)
}
