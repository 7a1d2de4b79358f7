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
    /// SQLite database file, created and migrated at start.
    #[arg(long, env = "CAIRN_DATABASE", default_value = "cairn.db")]
    pub database: PathBuf,
    /// Log as JSON lines instead of human-readable text.
    #[arg(long, env = "CAIRN_LOG_JSON")]
    pub log_json: bool,
    /// Log filter (tracing-subscriber EnvFilter syntax).
    #[arg(long, env = "CAIRN_LOG", default_value = "info")]
    pub log: String,
    /// Threads of the planner's physics pool; 0 means one per core.
    #[arg(long, env = "CAIRN_PLANNER_THREADS", default_value_t = 0)]
    pub planner_threads: usize,
    /// Largest request or response message, bytes. Larger requests get
    /// RESOURCE_EXHAUSTED.
    #[arg(long, env = "CAIRN_MAX_MESSAGE_BYTES", default_value_t = 32 * 1024 * 1024)]
    pub max_message_bytes: usize,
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
            database: PathBuf::from("cairn.db"),
            log_json: false,
            log: "info".into(),
            planner_threads: 0,
            max_message_bytes: 32 * 1024 * 1024,
            shutdown_grace: Duration::from_secs(10),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn flag_defaults_match_documented_defaults() {
        // Without CAIRN_* in the environment, parsing no flags gives the
        // documented defaults.
        if std::env::vars().any(|(k, _)| k.starts_with("CAIRN_")) {
            return;
        }
        let parsed = Config::parse_from(["cairn-server"]);
        let d = Config::defaults();
        assert_eq!(parsed.listen, d.listen);
        assert_eq!(parsed.database, d.database);
        assert_eq!(parsed.max_message_bytes, d.max_message_bytes);
        assert!(!parsed.log_json);
        assert_eq!(parsed.shutdown_grace, d.shutdown_grace);
        assert_eq!(parse_duration("500ms"), Ok(Duration::from_millis(500)));
        assert!(parse_duration("ten").is_err());
    }
}
