//! Server configuration: flags with `CAIRN_*` environment equivalents.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

/// How `cairn-server` runs.
#[derive(Debug, Clone, clap::Parser)]
#[command(name = "cairn-server", version, about = "Cairn: the ramp-building planner service (gRPC)")]
pub struct Config {
    /// Address to listen on.
    #[arg(long, env = "CAIRN_LISTEN", default_value = "127.0.0.1:50051")]
    pub listen: SocketAddr,
    /// The state: a SQLite file (`cairn.db`, `sqlite://cairn.db`), created
    /// if missing, or a PostgreSQL URL (`postgres://user@host/db`) that
    /// several replicas share (docs/SCALING.md). Migrated at start.
    #[arg(long, env = "CAIRN_DATABASE", default_value = "cairn.db")]
    pub database: crate::store::Location,
    /// Log as JSON lines instead of human-readable text.
    #[arg(long, env = "CAIRN_LOG_JSON")]
    pub log_json: bool,
    /// Log filter (tracing-subscriber EnvFilter syntax).
    #[arg(long, env = "CAIRN_LOG", default_value = "info")]
    pub log: String,
    /// Threads of the planner's physics pool; 0 means one per core.
    #[arg(long, env = "CAIRN_PLANNER_THREADS", default_value_t = 0)]
    pub planner_threads: usize,
    /// Planner jobs (plans, MARS gaps, navigability, stone registrations)
    /// run at once; the rest wait in a queue fair across clients. Each job
    /// already spreads over every planner thread, so the default, 1, gives
    /// the most plans per second (docs/LOAD.md); 0 means one per planner
    /// thread.
    #[arg(long, env = "CAIRN_MAX_RUNNING", default_value_t = 1)]
    pub max_running: usize,
    /// Planner jobs that may wait; more get RESOURCE_EXHAUSTED at once,
    /// with a `grpc-retry-pushback-ms` trailer.
    #[arg(long, env = "CAIRN_MAX_QUEUED", default_value_t = 64)]
    pub max_queued: usize,
    /// Planner jobs one client may have running or waiting at once; more
    /// get RESOURCE_EXHAUSTED at once, so that one client's burst cannot
    /// fill the queue others need. 0 means no limit.
    #[arg(long, env = "CAIRN_MAX_PER_CLIENT", default_value_t = 16)]
    pub max_per_client: usize,
    /// The most physics steps one PlanDeposition may simulate, counted as
    /// its worst case before any search (every stone sent, every candidate
    /// at `search.sim_iters`, level 5's releases); more is refused with
    /// RESOURCE_EXHAUSTED. `cairn loadtest`'s plan (one stone, default
    /// parameters, a 64 x 48 cm yard) counts 144 000 and takes 0.4 s on 2
    /// cores. 0 means no limit.
    #[arg(long, env = "CAIRN_MAX_PLAN_STEPS", default_value_t = 50_000_000)]
    pub max_plan_steps: u64,
    /// Serve Prometheus metrics (text format, `/metrics`) on this address,
    /// e.g. 127.0.0.1:9464; off when not given.
    #[arg(long, env = "CAIRN_METRICS_LISTEN")]
    pub metrics_listen: Option<SocketAddr>,
    /// Largest request or response message, bytes. Larger requests get
    /// RESOURCE_EXHAUSTED.
    #[arg(long, env = "CAIRN_MAX_MESSAGE_BYTES", default_value_t = 32 * 1024 * 1024)]
    pub max_message_bytes: usize,
    /// Bearer tokens, one a line as `TOKEN [NAME]` (docs/SECURITY.md).
    /// With it, every RPC but health checks needs `authorization: Bearer
    /// TOKEN`, else UNAUTHENTICATED; the token's name is the client's
    /// identity and is recorded on what it writes. SIGHUP reloads the
    /// file. Off when not given.
    #[arg(long, env = "CAIRN_AUTH_TOKENS")]
    pub auth_tokens: Option<PathBuf>,
    /// With --auth-tokens, serve gRPC reflection without a token too.
    #[arg(long, env = "CAIRN_OPEN_REFLECTION")]
    pub open_reflection: bool,
    /// Serve TLS only, with this certificate chain (PEM); needs --tls-key.
    #[arg(long, env = "CAIRN_TLS_CERT", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// The private key of --tls-cert (PEM).
    #[arg(long, env = "CAIRN_TLS_KEY", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Mutual TLS: accept only clients with a certificate signed by this
    /// CA (PEM); needs --tls-cert.
    #[arg(long, env = "CAIRN_TLS_CLIENT_CA", requires = "tls_cert")]
    pub tls_client_ca: Option<PathBuf>,
    /// After SIGINT or SIGTERM, how long in-flight requests may take to
    /// finish before open connections are dropped (e.g. `10s`, `500ms`).
    #[arg(long, env = "CAIRN_SHUTDOWN_GRACE", default_value = "10s", value_parser = parse_duration)]
    pub shutdown_grace: Duration,
}

fn parse_duration(s: &str) -> Result<Duration, String> {
    let (num, unit) = s.find(|c: char| c.is_ascii_alphabetic()).map(|i| s.split_at(i)).unwrap_or((s, "s"));
    let v: f64 = num.trim().parse().map_err(|_| format!("'{s}' is not a duration like 10s or 500ms"))?;
    let secs = match unit {
        "ms" => v / 1000.0,
        "s" => v,
        "m" | "min" => v * 60.0,
        _ => return Err(format!("'{s}': unit must be ms, s or m")),
    };
    Duration::try_from_secs_f64(secs).map_err(|e| format!("'{s}': {e}"))
}

impl Config {
    /// The defaults, as if started with no flags and no environment.
    pub fn defaults() -> Self {
        Self {
            listen: SocketAddr::from(([127, 0, 0, 1], 50051)),
            database: crate::store::Location::Sqlite(PathBuf::from("cairn.db")),
            log_json: false,
            log: "info".into(),
            planner_threads: 0,
            max_running: 1,
            max_queued: 64,
            max_per_client: 16,
            max_plan_steps: 50_000_000,
            metrics_listen: None,
            max_message_bytes: 32 * 1024 * 1024,
            shutdown_grace: Duration::from_secs(10),
            auth_tokens: None,
            open_reflection: false,
            tls_cert: None,
            tls_key: None,
            tls_client_ca: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    /// Set in the child process the test below starts.
    const CHILD: &str = "CAIRN_CONFIG_TEST_CHILD_ENV";

    /// Runs this test binary again on one test, with every `CAIRN_*`
    /// variable removed and `extra` set, and asserts that it passed.
    fn run_child(test: &str, extra: &[(&str, &str)]) {
        let mut cmd = std::process::Command::new(std::env::current_exe().expect("test binary"));
        cmd.args(["--exact", test, "--nocapture", "--test-threads", "1"]);
        for (k, _) in std::env::vars().filter(|(k, _)| k.starts_with("CAIRN_")) {
            cmd.env_remove(k);
        }
        cmd.env(CHILD, "1").envs(extra.iter().copied());
        let out = cmd.output().expect("run the test binary");
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{test} failed in a clean environment:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
        assert!(stdout.contains("1 passed"), "{test} did not run:\n{stdout}");
    }

    /// Parsing no flags with no `CAIRN_*` in the environment gives the
    /// documented defaults. Whatever the environment the tests run in, the
    /// check runs in a child process whose environment has none of them.
    #[test]
    fn flag_defaults_match_documented_defaults() {
        if std::env::var_os(CHILD).is_none() {
            return run_child("config::tests::flag_defaults_match_documented_defaults", &[]);
        }
        assert!(std::env::vars().all(|(k, _)| !k.starts_with("CAIRN_") || k == CHILD));
        let parsed = Config::parse_from(["cairn-server"]);
        let d = Config::defaults();
        assert_eq!(parsed.listen, d.listen);
        assert_eq!(parsed.database, d.database);
        assert_eq!(parsed.max_message_bytes, d.max_message_bytes);
        assert!(!parsed.log_json);
        assert_eq!(parsed.shutdown_grace, d.shutdown_grace);
        assert_eq!(parsed.planner_threads, d.planner_threads);
        assert_eq!((parsed.max_running, parsed.max_queued, parsed.max_per_client), (d.max_running, d.max_queued, d.max_per_client));
        assert_eq!(parsed.max_plan_steps, d.max_plan_steps);
        assert_eq!(parsed.metrics_listen, None);
        assert_eq!(parsed.log, d.log);
        assert_eq!((parsed.auth_tokens, parsed.open_reflection), (None, false));
        assert_eq!((parsed.tls_cert, parsed.tls_key, parsed.tls_client_ca), (None, None, None));
        // A certificate without its key, or a client CA without a
        // certificate, is refused when the flags are parsed.
        assert!(Config::try_parse_from(["cairn-server", "--tls-cert", "c.pem"]).is_err());
        assert!(Config::try_parse_from(["cairn-server", "--tls-client-ca", "ca.pem"]).is_err());
        assert!(Config::try_parse_from(["cairn-server", "--tls-cert", "c.pem", "--tls-key", "k.pem", "--tls-client-ca", "ca.pem"]).is_ok());
        assert_eq!(parse_duration("500ms"), Ok(Duration::from_millis(500)));
        assert!(parse_duration("ten").is_err());
    }

    /// Each `CAIRN_*` variable sets its flag (so the defaults above come
    /// from the flags, not from an empty environment by luck).
    #[test]
    fn environment_variables_set_the_flags() {
        if std::env::var_os(CHILD).is_none() {
            return run_child(
                "config::tests::environment_variables_set_the_flags",
                &[("CAIRN_LISTEN", "127.0.0.1:6000"), ("CAIRN_DATABASE", "/tmp/x.db"), ("CAIRN_SHUTDOWN_GRACE", "250ms"), ("CAIRN_PLANNER_THREADS", "3"), ("CAIRN_MAX_RUNNING", "2"), ("CAIRN_MAX_QUEUED", "9"), ("CAIRN_MAX_PER_CLIENT", "5"), ("CAIRN_AUTH_TOKENS", "/etc/cairn/tokens"), ("CAIRN_TLS_CERT", "c.pem"), ("CAIRN_TLS_KEY", "k.pem")],
            );
        }
        let parsed = Config::parse_from(["cairn-server"]);
        assert_eq!(parsed.listen, "127.0.0.1:6000".parse().unwrap());
        assert_eq!(parsed.database, crate::store::Location::Sqlite(PathBuf::from("/tmp/x.db")));
        assert_eq!(parsed.shutdown_grace, Duration::from_millis(250));
        assert_eq!(parsed.planner_threads, 3);
        assert_eq!((parsed.max_running, parsed.max_queued, parsed.max_per_client), (2, 9, 5));
        assert_eq!(parsed.auth_tokens, Some(PathBuf::from("/etc/cairn/tokens")));
        assert_eq!((parsed.tls_cert, parsed.tls_key), (Some(PathBuf::from("c.pem")), Some(PathBuf::from("k.pem"))));
        // A flag beats its variable.
        let flagged = Config::parse_from(["cairn-server", "--listen", "127.0.0.1:7000"]);
        assert_eq!(flagged.listen, "127.0.0.1:7000".parse().unwrap());
    }
}
