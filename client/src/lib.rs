//! Cairn's robot-side client library: connecting to the planner, and
//! reading the files a robot team has at hand (numpy height maps, mesh
//! files).
//!
//! Without the `sim` feature this crate holds no physics and no SQL: only
//! gRPC and file formats.

#![warn(missing_docs)]

pub mod construct;
pub mod files;
pub mod render;
#[cfg(feature = "sim")]
pub mod sim;

use cairn_proto::v1 as pb;
use cairn_proto::v1::planner_client::PlannerClient;
use tonic::transport::{Channel, Endpoint};

/// The default server address.
pub const DEFAULT_SERVER: &str = "http://127.0.0.1:50051";

/// Largest message the client accepts, bytes (the server's default).
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;

/// Connects to a Cairn server, e.g. `http://127.0.0.1:50051`.
pub async fn connect(addr: &str) -> anyhow::Result<PlannerClient<Channel>> {
    let endpoint = Endpoint::from_shared(addr.to_string())
        .map_err(|e| anyhow::anyhow!("bad server address '{addr}': {e}"))?
        .connect_timeout(std::time::Duration::from_secs(5));
    let channel = endpoint.connect().await.map_err(|e| anyhow::anyhow!("cannot reach the Cairn server at {addr}: {e}"))?;
    Ok(PlannerClient::new(channel).max_decoding_message_size(MAX_MESSAGE_BYTES).max_encoding_message_size(MAX_MESSAGE_BYTES))
}

/// Every stone of a site, following the pages (meshes left out); with
/// `unplaced_only`, only the stones not yet placed.
pub async fn list_stones(c: &mut PlannerClient<Channel>, site: &str, unplaced_only: bool) -> anyhow::Result<Vec<pb::Stone>> {
    let mut out = Vec::new();
    let mut token = String::new();
    loop {
        let req = pb::ListStonesRequest { site_id: site.to_string(), page_size: 1000, page_token: token, unplaced_only, include_meshes: false };
        let r = c.list_stones(req).await?.into_inner();
        out.extend(r.stones);
        if r.next_page_token.is_empty() {
            return Ok(out);
        }
        token = r.next_page_token;
    }
}
