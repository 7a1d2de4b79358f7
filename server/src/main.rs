//! `cairn-server`: parses flags and runs the library's server.

use cairn_server::Config;
use clap::Parser;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let config = Config::parse();
    cairn_server::init_tracing(&config.log, config.log_json);
    let listener = tokio::net::TcpListener::bind(config.listen)
        .await
        .map_err(|e| anyhow::anyhow!("binding {}: {e}", config.listen))?;
    cairn_server::run(listener, config, cairn_server::shutdown_signal()).await
}
