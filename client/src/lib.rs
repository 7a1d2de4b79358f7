//! Cairn's robot-side client library: connecting to the planner, and
//! reading the files a robot team has at hand (numpy height maps, mesh
//! files).
//!
//! This crate holds no physics and no SQL: only gRPC and file formats. The
//! simulated robot (and `cairn-sim demo`) is the `cairn-sim` crate.

#![warn(missing_docs)]

pub mod construct;
pub mod files;
pub mod loadtest;
pub mod render;

use cairn_proto::v1 as pb;
use cairn_proto::v1::planner_client::PlannerClient;
use tonic::transport::{Channel, Endpoint};

/// The default server address.
pub const DEFAULT_SERVER: &str = "http://127.0.0.1:50051";

/// Largest message the client accepts, bytes (the server's default).
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;

/// Connects to a Cairn server, e.g. `http://127.0.0.1:50051`.
pub async fn connect(addr: &str) -> anyhow::Result<PlannerClient<Channel>> {
    Ok(planner(channel(addr).await?))
}

/// A connection to the server at `addr` (5 s to connect), for any stub.
pub async fn channel(addr: &str) -> anyhow::Result<Channel> {
    let endpoint = Endpoint::from_shared(addr.to_string())
        .map_err(|e| anyhow::anyhow!("bad server address '{addr}': {e}"))?
        .connect_timeout(std::time::Duration::from_secs(5));
    endpoint.connect().await.map_err(|e| anyhow::anyhow!("cannot reach the Cairn server at {addr}: {e}"))
}

/// The Planner stub on `channel`, with the message size limits.
pub fn planner(channel: Channel) -> PlannerClient<Channel> {
    PlannerClient::new(channel).max_decoding_message_size(MAX_MESSAGE_BYTES).max_encoding_message_size(MAX_MESSAGE_BYTES)
}

/// Every item of a paged List RPC: calls `page` with a page token (empty
/// for the first page) for a future that fetches that page and returns its
/// items and the next page token, and follows the tokens until one is
/// empty.
///
/// The futures own what they use (a clone of the client is cheap: it
/// shares the connection), so that the whole stays `Send`.
///
/// ```no_run
/// # async fn f(c: &mut cairn_proto::v1::planner_client::PlannerClient<tonic::transport::Channel>) -> anyhow::Result<()> {
/// use cairn_proto::v1 as pb;
/// let sites = cairn_client::all_pages(|page_token| {
///     let mut c = c.clone();
///     async move {
///         let r = c.list_sites(pb::ListSitesRequest { page_size: 1000, page_token }).await?.into_inner();
///         Ok((r.sites, r.next_page_token))
///     }
/// })
/// .await?;
/// # Ok(()) }
/// ```
pub async fn all_pages<T, F, Fut>(mut page: F) -> anyhow::Result<Vec<T>>
where
    F: FnMut(String) -> Fut,
    Fut: Future<Output = anyhow::Result<(Vec<T>, String)>>,
{
    let mut out = Vec::new();
    let mut token = String::new();
    loop {
        let (items, next) = page(token).await?;
        out.extend(items);
        if next.is_empty() {
            return Ok(out);
        }
        token = next;
    }
}

/// Every site on the server, following the pages (`page_size` a page).
pub async fn list_sites(c: &mut PlannerClient<Channel>, page_size: u32) -> anyhow::Result<Vec<pb::Site>> {
    all_pages(|page_token| {
        let (mut c, req) = (c.clone(), pb::ListSitesRequest { page_size, page_token });
        async move {
            let r = c.list_sites(req).await?.into_inner();
            Ok((r.sites, r.next_page_token))
        }
    })
    .await
}

/// Every stone of a site, following the pages (meshes left out); with
/// `unplaced_only`, only the stones not yet placed.
pub async fn list_stones(c: &mut PlannerClient<Channel>, site: &str, unplaced_only: bool) -> anyhow::Result<Vec<pb::Stone>> {
    all_pages(|page_token| {
        let (mut c, req) = (c.clone(), pb::ListStonesRequest { site_id: site.to_string(), page_size: 1000, page_token, unplaced_only, include_meshes: false });
        async move {
            let r = c.list_stones(req).await?.into_inner();
            Ok((r.stones, r.next_page_token))
        }
    })
    .await
}
