//! Cairn's server library: the gRPC service and the SQLite store around
//! the planner core (crate `cairn_core`).
//!
//! - Service layer: [`service`] (tonic handlers, validated requests,
//!   conversions), [`error`] (the one mapping onto gRPC codes), [`limits`],
//!   [`config`].
//! - In front of every service: [`auth`] (bearer tokens) and
//!   [`metrics`]' RPC counters, as tower layers; TLS through tonic's
//!   rustls ([`tls_config`]).
//! - State: [`store`] (sqlx on SQLite).
//!
//! [`run`] serves the API on a listener that is already bound, so tests can
//! bind port 0.

#![warn(missing_docs)]

pub mod auth;
pub mod config;
pub mod error;
pub mod limits;
pub mod metrics;
pub mod service;
pub mod store;

pub use config::Config;

use cairn_proto::v1::planner_server::PlannerServer;
use std::future::Future;
use std::sync::{Arc, RwLock};
use tokio::net::TcpListener;
use tokio_stream::wrappers::TcpListenerStream;

/// Opens the store, then serves `cairn.v1.Planner`, gRPC health and
/// reflection on `listener` until `shutdown` resolves; in-flight requests
/// finish, then the store is closed.
pub async fn run(listener: TcpListener, config: Config, shutdown: impl Future<Output = ()> + Send) -> anyhow::Result<()> {
    let tokens = match &config.auth_tokens {
        Some(path) => {
            let set = auth::TokenSet::load(path)?;
            tracing::info!(tokens = set.len(), path = %path.display(), open_reflection = config.open_reflection, "bearer-token authentication on");
            let shared: auth::SharedTokens = Arc::new(RwLock::new(Arc::new(set)));
            Some(shared)
        }
        None => None,
    };
    let tls = tls_config(&config)?;
    let addr = listener.local_addr()?;
    if !addr.ip().is_loopback() && (tokens.is_none() || tls.is_none()) {
        tracing::warn!(%addr, auth = tokens.is_some(), tls = tls.is_some(), "listening beyond this machine without both --auth-tokens and TLS (docs/SECURITY.md)");
    }
    let store = Arc::new(
        store::Store::open(&config.database)
            .await
            .map_err(|e| anyhow::anyhow!("opening database {}: {e}", config.database))?,
    );
    if let Some(addr) = config.metrics_listen {
        match metrics::install(addr) {
            Ok(()) => tracing::info!(%addr, "metrics listening"),
            Err(e) => tracing::warn!(%addr, error = %e, "no metrics"),
        }
    }
    if let (Some(path), Some(shared)) = (&config.auth_tokens, &tokens) {
        auth::watch_reloads(path.clone(), shared.clone());
    }
    let pool = Arc::new(cairn_core::planner::planner_pool(config.planner_threads)?);
    let max_running = if config.max_running == 0 { pool.current_num_threads() } else { config.max_running };
    let admission = service::admission::Admission::new(max_running, config.max_queued, config.max_per_client);
    tracing::info!(max_running, max_queued = config.max_queued, max_per_client = config.max_per_client, "admission");
    let service = service::PlannerService::new(store.clone(), pool, admission).with_max_plan_steps(config.max_plan_steps);
    let planner = PlannerServer::new(service)
        .max_decoding_message_size(config.max_message_bytes)
        .max_encoding_message_size(config.max_message_bytes.saturating_mul(2));

    let (health_reporter, health) = tonic_health::server::health_reporter();
    health_reporter.set_serving::<PlannerServer<service::PlannerService>>().await;
    let health_task = tokio::spawn(watch_database(store.clone(), health_reporter));

    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(cairn_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()?;
    let reflection_alpha = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(cairn_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1alpha()?;

    tracing::info!(%addr, database = %config.database, backend = store.backend(), tls = tls.is_some(), auth = tokens.is_some(), "cairn-server listening");
    // After the shutdown signal, in-flight requests get `shutdown_grace`
    // to finish; connections still open after that are dropped.
    let (signalled_tx, signalled_rx) = tokio::sync::oneshot::channel::<()>();
    let shutdown = async move {
        shutdown.await;
        let _ = signalled_tx.send(());
    };
    let mut builder = tonic::transport::Server::builder();
    if let Some(tls) = tls {
        builder = builder.tls_config(tls)?;
    }
    let serve = builder
        .layer(metrics::RpcMetricsLayer)
        .layer(tower::util::MapResponseLayer::new(size_limit_is_resource_exhausted))
        .layer(auth::AuthLayer::new(tokens, config.open_reflection))
        .add_service(health)
        .add_service(reflection)
        .add_service(reflection_alpha)
        .add_service(planner)
        .serve_with_incoming_shutdown(TcpListenerStream::new(listener), shutdown);
    let grace = config.shutdown_grace;
    tokio::select! {
        r = serve => r?,
        _ = async move {
            if signalled_rx.await.is_ok() {
                tokio::time::sleep(grace).await;
            } else {
                std::future::pending::<()>().await;
            }
        } => tracing::warn!(grace_s = grace.as_secs_f64(), "shutdown grace period over; dropping open connections"),
    }
    health_task.abort();
    store.close().await;
    tracing::info!("cairn-server stopped");
    Ok(())
}

/// How often the health status checks the database.
const DATABASE_CHECK_EVERY: std::time::Duration = std::time::Duration::from_secs(1);

/// Keeps the health status true to the database: NOT_SERVING (for `""`
/// and `cairn.v1.Planner`) while a round trip to it fails or takes more
/// than 2 s, SERVING again when it answers. The server itself keeps
/// running; requests that need the database get UNAVAILABLE meanwhile.
async fn watch_database(store: Arc<store::Store>, reporter: tonic_health::server::HealthReporter) {
    use tonic_health::ServingStatus;
    let mut serving = true;
    loop {
        tokio::time::sleep(DATABASE_CHECK_EVERY).await;
        let check = tokio::time::timeout(std::time::Duration::from_secs(2), store.ping()).await;
        let ok = matches!(check, Ok(Ok(())));
        if ok == serving {
            continue;
        }
        serving = ok;
        let status = if ok { ServingStatus::Serving } else { ServingStatus::NotServing };
        reporter.set_service_status("", status).await;
        reporter.set_service_status(<PlannerServer<service::PlannerService> as tonic::server::NamedService>::NAME, status).await;
        if ok {
            tracing::info!("database reachable again: SERVING");
        } else {
            let error = match check {
                Ok(Err(e)) => e.to_string(),
                _ => "no answer within 2 s".to_string(),
            };
            tracing::error!(%error, "database unreachable: NOT_SERVING until it answers");
        }
    }
}

/// The TLS settings of `--tls-cert`, `--tls-key` and `--tls-client-ca`,
/// read now so that a missing or unreadable file stops the start with its
/// flag named; `None` without `--tls-cert`.
pub fn tls_config(config: &Config) -> anyhow::Result<Option<tonic::transport::ServerTlsConfig>> {
    use tonic::transport::{Certificate, Identity, ServerTlsConfig};
    let read = |flag: &str, path: &std::path::Path| {
        std::fs::read(path).map_err(|e| anyhow::anyhow!("{flag} {}: {e}", path.display()))
    };
    let (Some(cert), Some(key)) = (&config.tls_cert, &config.tls_key) else {
        if config.tls_cert.is_some() || config.tls_key.is_some() || config.tls_client_ca.is_some() {
            anyhow::bail!("TLS needs both --tls-cert and --tls-key");
        }
        return Ok(None);
    };
    let (cert_pem, key_pem) = (read("--tls-cert", cert)?, read("--tls-key", key)?);
    for (flag, pem, what) in [("--tls-cert", &cert_pem, "CERTIFICATE"), ("--tls-key", &key_pem, "PRIVATE KEY")] {
        if !String::from_utf8_lossy(pem).contains(&format!("{what}-----")) {
            anyhow::bail!("{flag}: not a PEM file with a {what} block");
        }
    }
    let mut tls = ServerTlsConfig::new().identity(Identity::from_pem(cert_pem, key_pem));
    if let Some(ca) = &config.tls_client_ca {
        let pem = read("--tls-client-ca", ca)?;
        if !String::from_utf8_lossy(&pem).contains("CERTIFICATE-----") {
            anyhow::bail!("--tls-client-ca: not a PEM file with a CERTIFICATE block");
        }
        tls = tls.client_ca_root(Certificate::from_pem(pem));
    }
    Ok(Some(tls))
}

/// tonic answers a request over the decoding limit with OUT_OF_RANGE; gRPC
/// means RESOURCE_EXHAUSTED for that ("some resource has been exhausted ...
/// the request is too large"), so rewrite exactly that status.
fn size_limit_is_resource_exhausted(mut resp: http::Response<tonic::body::Body>) -> http::Response<tonic::body::Body> {
    let h = resp.headers_mut();
    let out_of_range = h.get("grpc-status").is_some_and(|v| v.as_bytes() == b"11");
    let too_large = h
        .get("grpc-message")
        .and_then(|m| m.to_str().ok())
        .is_some_and(|m| m.replace("%20", " ").contains("message length too large"));
    if out_of_range && too_large {
        h.insert("grpc-status", http::HeaderValue::from_static("8"));
    }
    resp
}

/// Installs the tracing subscriber: human-readable, or JSON lines.
pub fn init_tracing(filter: &str, json: bool) {
    let filter = tracing_subscriber::EnvFilter::try_new(filter).unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr);
    let _ = if json { builder.json().try_init() } else { builder.try_init() };
}

/// Resolves on SIGINT or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
    tracing::info!("shutdown signal received; finishing in-flight requests");
}
