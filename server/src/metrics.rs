//! Metrics in the Prometheus text format, on their own HTTP listener
//! (`--metrics-listen`, off by default), through the `metrics` facade and
//! `metrics-exporter-prometheus`. The names follow the gRPC ecosystem's
//! Prometheus interceptors (`grpc_server_*`, labelled `grpc_type`,
//! `grpc_service`, `grpc_method`, `grpc_code`) and add Cairn's own
//! `cairn_*`; docs/METRICS.md lists each.

use metrics::{counter, describe_counter, describe_gauge, describe_histogram, gauge, histogram, Unit};
use metrics_exporter_prometheus::{Matcher, PrometheusBuilder};
use std::future::Future;
use std::net::SocketAddr;
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Instant;

/// Buckets of every `*_seconds` histogram: 1 ms to 2 min.
const SECONDS_BUCKETS: [f64; 16] = [0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0];

/// RPCs started.
pub const STARTED: &str = "grpc_server_started_total";
/// RPCs finished, by code.
pub const HANDLED: &str = "grpc_server_handled_total";
/// RPC latency.
pub const HANDLING: &str = "grpc_server_handling_seconds";
/// Planner jobs waiting for admission.
pub const QUEUE_DEPTH: &str = "cairn_admission_queue_depth";
/// Planner jobs holding a permit.
pub const RUNNING: &str = "cairn_admission_running";
/// Time from arrival to permit.
pub const QUEUE_WAIT: &str = "cairn_admission_wait_seconds";
/// Requests refused by admission, by reason.
pub const REFUSED: &str = "cairn_admission_refused_total";
/// Queued requests that left without running.
pub const ABANDONED: &str = "cairn_admission_abandoned_total";
/// Queued requests whose turn came too close to their deadline to finish.
pub const SHED: &str = "cairn_admission_shed_total";
/// How long each planner job held its permit (the `_sum` is the pool's
/// busy time).
pub const POOL_JOB: &str = "cairn_pool_job_seconds";
/// Plans running now.
pub const PLANS_RUNNING: &str = "cairn_plans_running";
/// Valid Pose Search candidates simulated.
pub const CANDIDATES: &str = "cairn_planner_candidates_total";
/// Physics steps of Valid Pose Search.
pub const PHYSICS_STEPS: &str = "cairn_planner_physics_steps_total";
/// Requests refused with UNAUTHENTICATED, by reason.
pub const AUTH_REFUSED: &str = "cairn_auth_refused_total";
/// Token file reloads (SIGHUP), by result.
pub const AUTH_RELOADS: &str = "cairn_auth_reloads_total";
/// Store operation latency, by operation.
pub const STORE: &str = "cairn_store_operation_seconds";

/// Installs the recorder and serves `/metrics` on `addr`. Fails when
/// another recorder is installed in this process (an embedding program
/// that runs two servers gets metrics from the first).
pub fn install(addr: SocketAddr) -> anyhow::Result<()> {
    let builder = PrometheusBuilder::new()
        .with_http_listener(addr)
        .set_buckets_for_metric(Matcher::Suffix("_seconds".into()), &SECONDS_BUCKETS)?;
    let (recorder, exporter) = builder.build()?;
    metrics::set_global_recorder(recorder).map_err(|e| anyhow::anyhow!("installing the metrics recorder: {e}"))?;
    tokio::spawn(async move {
        if let Err(e) = exporter.await {
            tracing::error!(error = ?e, "the metrics listener stopped");
        }
    });
    describe();
    Ok(())
}

fn describe() {
    describe_counter!(STARTED, "RPCs started on the server.");
    describe_counter!(HANDLED, "RPCs completed on the server, whatever their code.");
    describe_histogram!(HANDLING, Unit::Seconds, "Time from the request's arrival to the response (headers), by method.");
    describe_gauge!(QUEUE_DEPTH, "Planner jobs waiting for admission now.");
    describe_gauge!(RUNNING, "Planner jobs holding an admission permit now.");
    describe_histogram!(QUEUE_WAIT, Unit::Seconds, "Time a planner job waited for admission (0 when it started at once).");
    describe_counter!(REFUSED, "Planner jobs refused by admission with RESOURCE_EXHAUSTED, by reason (queue_full, deadline).");
    describe_counter!(ABANDONED, "Queued planner jobs that left without running (client gone, deadline passed).");
    describe_counter!(SHED, "Queued planner jobs whose turn came too close to their deadline to finish; they left with DEADLINE_EXCEEDED without running.");
    describe_histogram!(POOL_JOB, Unit::Seconds, "Time each planner job held its admission permit; rate(_sum) is the pool's busy time per second.");
    describe_counter!(AUTH_REFUSED, "Requests refused with UNAUTHENTICATED, by reason (missing, malformed, unknown token).");
    describe_counter!(AUTH_RELOADS, "Token file reloads on SIGHUP, by result (ok, error: the previous tokens stay).");
    describe_gauge!(PLANS_RUNNING, "PlanDeposition jobs running now.");
    describe_counter!(CANDIDATES, "Valid Pose Search candidates simulated (rate: candidates per second).");
    describe_counter!(PHYSICS_STEPS, "Physics steps of Valid Pose Search (rate: steps per second).");
    describe_histogram!(STORE, Unit::Seconds, "Store (SQL) operation latency, by operation.");
}

/// [`PLANS_RUNNING`] up while it lives.
#[derive(Debug)]
pub struct PlansRunning(());

impl PlansRunning {
    /// One more plan running.
    pub fn start() -> Self {
        gauge!(PLANS_RUNNING).increment(1.0);
        Self(())
    }
}

impl Drop for PlansRunning {
    fn drop(&mut self) {
        gauge!(PLANS_RUNNING).decrement(1.0);
    }
}

/// Counts a plan's work ([`CANDIDATES`], [`PHYSICS_STEPS`]) over every
/// stone it searched.
pub fn plan_work(d: &cairn_core::planner::Deposition) {
    let (mut candidates, mut steps) = (0u64, 0u64);
    for a in &d.attempts {
        if let cairn_core::planner::AttemptOutcome::Searched { search, .. } = &a.outcome {
            candidates += u64::from(search.candidates);
            steps += search.physics_steps;
        }
    }
    counter!(CANDIDATES).increment(candidates);
    counter!(PHYSICS_STEPS).increment(steps);
}

/// The gRPC code's name as the gRPC ecosystem's interceptors label it.
fn code_name(code: i32) -> &'static str {
    match code {
        0 => "OK",
        1 => "Canceled",
        2 => "Unknown",
        3 => "InvalidArgument",
        4 => "DeadlineExceeded",
        5 => "NotFound",
        6 => "AlreadyExists",
        7 => "PermissionDenied",
        8 => "ResourceExhausted",
        9 => "FailedPrecondition",
        10 => "Aborted",
        11 => "OutOfRange",
        12 => "Unimplemented",
        13 => "Internal",
        14 => "Unavailable",
        15 => "DataLoss",
        16 => "Unauthenticated",
        _ => "Unknown",
    }
}

/// The method's kind (`grpc_type`): the streaming RPCs this server has,
/// else unary.
fn rpc_type(service: &str, method: &str) -> &'static str {
    match (service, method) {
        ("grpc.health.v1.Health", "Watch") => "server_stream",
        (s, "ServerReflectionInfo") if s.starts_with("grpc.reflection.") => "bidi_stream",
        _ => "unary",
    }
}

/// A tower layer counting and timing every RPC ([`STARTED`], [`HANDLED`],
/// [`HANDLING`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct RpcMetricsLayer;

impl<S> tower::Layer<S> for RpcMetricsLayer {
    type Service = RpcMetrics<S>;
    fn layer(&self, inner: S) -> Self::Service {
        RpcMetrics { inner }
    }
}

/// See [`RpcMetricsLayer`].
#[derive(Debug, Clone)]
pub struct RpcMetrics<S> {
    inner: S,
}

impl<S, B, R> tower::Service<http::Request<B>> for RpcMetrics<S>
where
    S: tower::Service<http::Request<B>, Response = http::Response<R>>,
    S::Future: Send + 'static,
{
    type Response = S::Response;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<S::Response, S::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: http::Request<B>) -> Self::Future {
        let path = req.uri().path().trim_start_matches('/');
        let (service, method) = path.split_once('/').unwrap_or((path, ""));
        let (service, method) = (service.to_string(), method.to_string());
        let kind = rpc_type(&service, &method);
        counter!(STARTED, "grpc_type" => kind, "grpc_service" => service.clone(), "grpc_method" => method.clone()).increment(1);
        let t0 = Instant::now();
        let fut = self.inner.call(req);
        Box::pin(async move {
            let r = fut.await;
            // A unary error is a trailers-only response: its status is in
            // the headers. Without one the call went on to send a message.
            let code = match &r {
                Ok(resp) => resp.headers().get("grpc-status").and_then(|v| v.to_str().ok()).and_then(|v| v.parse().ok()).unwrap_or(0),
                Err(_) => 2,
            };
            histogram!(HANDLING, "grpc_type" => kind, "grpc_service" => service.clone(), "grpc_method" => method.clone()).record(t0.elapsed().as_secs_f64());
            counter!(HANDLED, "grpc_type" => kind, "grpc_service" => service, "grpc_method" => method, "grpc_code" => code_name(code)).increment(1);
            r
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_and_kinds_are_named_as_the_ecosystem_names_them() {
        assert_eq!(code_name(0), "OK");
        assert_eq!(code_name(8), "ResourceExhausted");
        assert_eq!(code_name(99), "Unknown");
        assert_eq!(rpc_type("cairn.v1.Planner", "PlanDeposition"), "unary");
        assert_eq!(rpc_type("grpc.health.v1.Health", "Watch"), "server_stream");
        assert_eq!(rpc_type("grpc.reflection.v1.ServerReflection", "ServerReflectionInfo"), "bidi_stream");
    }
}
