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
#[cfg(feature = "rerun")]
pub mod recording;
pub mod render;

use cairn_proto::v1 as pb;
use cairn_proto::v1::planner_client::PlannerClient;
use std::path::PathBuf;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint, Identity};

/// Whether this build writes Rerun recordings (the `rerun` feature;
/// the `recording` module).
pub const RERUN: bool = cfg!(feature = "rerun");

/// The error of `--rerun` in a build without the `rerun` feature: `binary`
/// (`cairn`, `cairn-sim`) was built without it, and `package` is the
/// crate to rebuild.
pub fn without_rerun(binary: &str, package: &str) -> anyhow::Error {
    anyhow::anyhow!("this {binary} was built without Rerun support: rebuild with `cargo build --release -p {package} --features rerun`")
}

/// The default server address.
pub const DEFAULT_SERVER: &str = "http://127.0.0.1:50051";

/// Largest message the client accepts, bytes (the server's default).
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;

/// A connection to the server, carrying the bearer token (if any) on
/// every request: what every stub here runs over.
pub type Conn = InterceptedService<Channel, Bearer>;

/// Puts `authorization: Bearer TOKEN` on every request (nothing without a
/// token).
#[derive(Clone, Default)]
pub struct Bearer(Option<tonic::metadata::MetadataValue<tonic::metadata::Ascii>>);

impl std::fmt::Debug for Bearer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.is_some() { "Bearer(<token>)" } else { "Bearer(none)" })
    }
}

impl tonic::service::Interceptor for Bearer {
    fn call(&mut self, mut request: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(v) = &self.0 {
            request.metadata_mut().insert("authorization", v.clone());
        }
        Ok(request)
    }
}

/// How to reach a server: its address, TLS trust and credentials, and a
/// bearer token. `cairn`, `cairn loadtest` and `cairn-sim` take these as
/// flags (or `CAIRN_*` variables); docs/SECURITY.md shows them in use.
#[derive(Clone, Default, clap::Args)]
pub struct Connection {
    /// Server address: http://HOST:PORT, or https://HOST:PORT for TLS
    /// (HOST:PORT alone means http://) [default: http://127.0.0.1:50051].
    /// Several, comma-separated (or a name with several addresses): calls
    /// are balanced over the replicas that report SERVING.
    #[arg(long, global = true, env = "CAIRN_SERVER")]
    pub server: Option<String>,
    /// For an https:// server: trust this CA certificate (PEM) instead of
    /// the system's roots.
    #[arg(long, global = true, env = "CAIRN_TLS_CA", value_name = "PEM")]
    pub tls_ca: Option<PathBuf>,
    /// For a server with mutual TLS: this client's certificate (PEM);
    /// needs --client-key.
    #[arg(long, global = true, env = "CAIRN_CLIENT_CERT", value_name = "PEM")]
    pub client_cert: Option<PathBuf>,
    /// The private key of --client-cert (PEM).
    #[arg(long, global = true, env = "CAIRN_CLIENT_KEY", value_name = "PEM")]
    pub client_key: Option<PathBuf>,
    /// Bearer token sent with every request, for a server with
    /// --auth-tokens. Prefer the environment variable: a flag shows in the
    /// process list.
    #[arg(long, global = true, env = "CAIRN_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
}

impl std::fmt::Debug for Connection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Connection")
            .field("server", &self.address())
            .field("tls_ca", &self.tls_ca)
            .field("client_cert", &self.client_cert)
            .field("token", &self.token.as_ref().map(|_| "<token>"))
            .finish()
    }
}

impl Connection {
    /// Plaintext, no token, to `server`.
    pub fn new(server: impl Into<String>) -> Self {
        Self { server: Some(server.into()), ..Self::default() }
    }

    /// The address with its scheme (`http://` when it had none); several
    /// comma-separated.
    pub fn address(&self) -> String {
        self.addresses().join(",")
    }

    /// Each address, with its scheme.
    pub fn addresses(&self) -> Vec<String> {
        let s = self.server.as_deref().unwrap_or(DEFAULT_SERVER);
        s.split(',')
            .map(str::trim)
            .filter(|a| !a.is_empty())
            .map(|a| if a.contains("://") { a.to_string() } else { format!("http://{a}") })
            .collect()
    }

    /// The endpoint of one address, with TLS settings for https:// (the
    /// certificate checked against `tls_name` when given).
    fn endpoint(&self, addr: &str, tls_name: Option<&str>) -> anyhow::Result<Endpoint> {
        let mut endpoint = Endpoint::from_shared(addr.to_string())
            .map_err(|e| anyhow::anyhow!("bad server address '{addr}': {e}"))?
            .connect_timeout(std::time::Duration::from_secs(5));
        if let Some(mut tls) = self.tls(addr)? {
            if let Some(name) = tls_name {
                tls = tls.domain_name(name);
            }
            endpoint = endpoint.tls_config(tls).map_err(|e| anyhow::anyhow!("TLS settings for {addr}: {e}"))?;
        }
        Ok(endpoint)
    }

    /// Every endpoint to balance over: each address, and each of the
    /// addresses a name resolves to when it has more than one of one
    /// family (IPv4 first: `localhost`, with one IPv4 and one IPv6
    /// address, stays one endpoint).
    async fn endpoints(&self) -> anyhow::Result<Vec<(String, Endpoint)>> {
        let mut out = Vec::new();
        for addr in self.addresses() {
            let uri: http::Uri = addr.parse().map_err(|e| anyhow::anyhow!("bad server address '{addr}': {e}"))?;
            let (host, port) = (uri.host().unwrap_or_default().to_string(), uri.port_u16().unwrap_or(if addr.starts_with("https://") { 443 } else { 80 }));
            let mut ips: Vec<std::net::SocketAddr> = match tokio::net::lookup_host((host.trim_matches(['[', ']']), port)).await {
                Ok(found) => found.collect(),
                Err(_) => Vec::new(),
            };
            ips.sort();
            ips.dedup();
            let v4: Vec<_> = ips.iter().copied().filter(std::net::SocketAddr::is_ipv4).collect();
            if !v4.is_empty() {
                ips = v4;
            }
            if ips.len() > 1 && host.parse::<std::net::IpAddr>().is_err() {
                let scheme = uri.scheme_str().unwrap_or("http");
                for ip in ips {
                    let one = format!("{scheme}://{ip}");
                    out.push((format!("{addr} ({ip})"), self.endpoint(&one, Some(&host))?));
                }
            } else {
                out.push((addr.clone(), self.endpoint(&addr, None)?));
            }
        }
        anyhow::ensure!(!out.is_empty(), "no server address given");
        Ok(out)
    }

    /// The TLS settings for an https:// address; `None` for http://. The
    /// files are read now, so a bad path is named before any connection.
    fn tls(&self, addr: &str) -> anyhow::Result<Option<ClientTlsConfig>> {
        let read = |flag: &str, p: &PathBuf| std::fs::read(p).map_err(|e| anyhow::anyhow!("{flag} {}: {e}", p.display()));
        if !addr.starts_with("https://") {
            if self.tls_ca.is_some() || self.client_cert.is_some() || self.client_key.is_some() {
                anyhow::bail!("--tls-ca, --client-cert and --client-key are for TLS: give an https:// server address, not {addr}");
            }
            return Ok(None);
        }
        let mut tls = ClientTlsConfig::new();
        tls = match &self.tls_ca {
            Some(ca) => tls.ca_certificate(Certificate::from_pem(read("--tls-ca", ca)?)),
            None => tls.with_native_roots(),
        };
        match (&self.client_cert, &self.client_key) {
            (Some(cert), Some(key)) => tls = tls.identity(Identity::from_pem(read("--client-cert", cert)?, read("--client-key", key)?)),
            (None, None) => {}
            _ => anyhow::bail!("--client-cert and --client-key go together"),
        }
        Ok(Some(tls))
    }

    fn bearer(&self) -> anyhow::Result<Bearer> {
        let Some(t) = self.token.as_deref().map(str::trim).filter(|t| !t.is_empty()) else {
            return Ok(Bearer(None));
        };
        let v = format!("Bearer {t}").parse().map_err(|_| anyhow::anyhow!("--token (CAIRN_TOKEN): a token must be printable ASCII"))?;
        Ok(Bearer(Some(v)))
    }

    /// A connection (5 s to connect), for any stub. With several
    /// endpoints ([`Connection::addresses`], or a name with several
    /// addresses), a channel balanced over those whose health is SERVING
    /// ([`balanced`]).
    pub async fn channel(&self) -> anyhow::Result<Conn> {
        let bearer = self.bearer()?;
        let mut endpoints = self.endpoints().await?;
        let channel = if endpoints.len() == 1 {
            let (addr, endpoint) = endpoints.remove(0);
            endpoint.connect().await.map_err(|e| anyhow::anyhow!("cannot reach the Cairn server at {addr}: {}", error_chain(&e)))?
        } else {
            balanced(endpoints).await?
        };
        Ok(InterceptedService::new(channel, bearer))
    }

    /// The Planner stub on a new connection.
    pub async fn connect(&self) -> anyhow::Result<PlannerClient<Conn>> {
        Ok(planner(self.channel().await?))
    }
}

/// How often a balanced channel checks each replica's health.
pub const HEALTH_EVERY: std::time::Duration = std::time::Duration::from_secs(1);

/// Whether the server at `endpoint` reports `cairn.v1.Planner` SERVING.
async fn serving(channel: &Channel) -> bool {
    let mut h = tonic_health::pb::health_client::HealthClient::new(channel.clone());
    let req = tonic_health::pb::HealthCheckRequest { service: "cairn.v1.Planner".into() };
    let check = tokio::time::timeout(std::time::Duration::from_secs(2), h.check(req)).await;
    matches!(check, Ok(Ok(r)) if r.get_ref().status == tonic_health::pb::health_check_response::ServingStatus::Serving as i32)
}

/// A channel balanced over `endpoints` (tonic's power-of-two-choices
/// balancer) that holds the replicas whose health is SERVING: each is
/// checked now and then every [`HEALTH_EVERY`], and the balancer's set
/// follows (a replica whose database is down says NOT_SERVING). When none
/// is SERVING the set is every replica, so that calls fail at once with
/// the replicas' own UNAVAILABLE instead of waiting for one to come back.
/// Fails when no replica answers at all now.
pub async fn balanced(endpoints: Vec<(String, Endpoint)>) -> anyhow::Result<Channel> {
    use tonic::transport::channel::Change;
    let (channel, tx) = Channel::balance_channel::<usize>(endpoints.len().max(1) * 2);
    let names: Vec<String> = endpoints.iter().map(|(a, _)| a.clone()).collect();
    let probes: Vec<Channel> = endpoints.iter().map(|(_, e)| e.connect_lazy()).collect();
    let endpoints: Vec<Endpoint> = endpoints.into_iter().map(|(_, e)| e).collect();
    // The members the health says the balancer should hold.
    async fn wanted(probes: &[Channel]) -> (Vec<bool>, bool) {
        let mut up = Vec::with_capacity(probes.len());
        for p in probes {
            up.push(serving(p).await);
        }
        let any = up.iter().any(|&u| u);
        (if any { up } else { vec![true; probes.len()] }, any)
    }
    let (mut members, any) = wanted(&probes).await;
    if !any {
        // None SERVING: is any there at all?
        let mut reachable = false;
        for p in &probes {
            let mut h = tonic_health::pb::health_client::HealthClient::new(p.clone());
            reachable |= tokio::time::timeout(std::time::Duration::from_secs(2), h.check(tonic_health::pb::HealthCheckRequest::default())).await.is_ok_and(|r| r.is_ok());
        }
        anyhow::ensure!(reachable, "none of the Cairn servers {} answers", names.join(", "));
    }
    for (i, &m) in members.iter().enumerate() {
        if m {
            tx.send(Change::Insert(i, endpoints[i].clone())).await.map_err(|_| anyhow::anyhow!("the balancer stopped"))?;
        }
    }
    tokio::spawn(async move {
        loop {
            tokio::time::sleep(HEALTH_EVERY).await;
            if tx.is_closed() {
                return;
            }
            let (now, _) = wanted(&probes).await;
            for (i, (&was, &is)) in members.iter().zip(&now).enumerate() {
                let change = match (was, is) {
                    (false, true) => Change::Insert(i, endpoints[i].clone()),
                    (true, false) => Change::Remove(i),
                    _ => continue,
                };
                if tx.send(change).await.is_err() {
                    return;
                }
            }
            members = now;
        }
    });
    Ok(channel)
}

/// An error with its sources, which is where TLS failures say what was
/// wrong ("invalid peer certificate: UnknownIssuer").
fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(c) = src {
        s.push_str(": ");
        s.push_str(&c.to_string());
        src = c.source();
    }
    s
}

/// Connects to a Cairn server in plaintext without a token, e.g.
/// `http://127.0.0.1:50051` ([`Connection`] for TLS and tokens).
pub async fn connect(addr: &str) -> anyhow::Result<PlannerClient<Conn>> {
    Connection::new(addr).connect().await
}

/// A plaintext connection to the server at `addr` (5 s to connect), for
/// any stub.
pub async fn channel(addr: &str) -> anyhow::Result<Conn> {
    Connection::new(addr).channel().await
}

/// The Planner stub on `channel`, with the message size limits.
pub fn planner(channel: Conn) -> PlannerClient<Conn> {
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
/// # async fn f(c: &mut cairn_proto::v1::planner_client::PlannerClient<cairn_client::Conn>) -> anyhow::Result<()> {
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
pub async fn list_sites(c: &mut PlannerClient<Conn>, page_size: u32) -> anyhow::Result<Vec<pb::Site>> {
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
pub async fn list_stones(c: &mut PlannerClient<Conn>, site: &str, unplaced_only: bool) -> anyhow::Result<Vec<pb::Stone>> {
    all_pages(|page_token| {
        let (mut c, req) = (c.clone(), pb::ListStonesRequest { site_id: site.to_string(), page_size: 1000, page_token, unplaced_only, include_meshes: false });
        async move {
            let r = c.list_stones(req).await?.into_inner();
            Ok((r.stones, r.next_page_token))
        }
    })
    .await
}
