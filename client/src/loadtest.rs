//! `cairn loadtest`: load on a Cairn server, the way people who load-test
//! gRPC services measure it (ghz for gRPC, wrk2 for open-loop load).
//!
//! - Closed loop: `clients` robots, each on its own connection and with
//!   its own `x-cairn-client` name, send one request after another for
//!   `duration`.
//! - Open loop (`rate`): requests are due at a fixed total arrival rate,
//!   spread round robin over the clients, and each is sent at its due time
//!   whether or not the earlier ones have answered. Latency counts from the
//!   due time, so queueing in the client or the server is not hidden
//!   (coordinated omission).
//! - The requests are a weighted mix of PlanDeposition, GetMarsGap,
//!   CheckNavigability, RegisterStone and ReportPlacement, on a site the
//!   tool creates (a 64 x 48 cm yard with a 4 cm ledge, and the shipped
//!   scan `stone_003` at scale 0.002) or
//!   on an existing `--site` (its first unplaced stone).
//!
//! Beside the load, a probe on one more connection sends a health check
//! and a GetSite alternately, at a fixed rate, and reports them apart: do
//! cheap RPCs wait behind planning?
//!
//! The report has, per RPC, the count, throughput, latency percentiles
//! (HdrHistogram, microseconds), the status codes, and fairness across
//! clients: the fewest and most completions of any client and Jain's
//! index `(sum x)^2 / (n sum x^2)` (1 when every client got as many).

use crate::render;
use anyhow::{Context, Result, anyhow};
use cairn_proto::v1 as pb;
use cairn_proto::v1::planner_client::PlannerClient;
use hdrhistogram::Histogram;
use rand::{Rng, SeedableRng};
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use crate::Conn;
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_client::HealthClient;

/// The RPCs a mix can hold, as `--mix` names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Op {
    /// PlanDeposition for the site's stone.
    Plan,
    /// GetMarsGap.
    Mars,
    /// CheckNavigability.
    Nav,
    /// RegisterStone from a mesh (a small box).
    Register,
    /// ReportPlacement of a failed pickup (no new structure version).
    Report,
    /// gRPC health check (`grpc.health.v1.Health/Check`).
    Health,
    /// GetSite.
    Site,
}

impl Op {
    fn name(self) -> &'static str {
        match self {
            Op::Plan => "plan",
            Op::Mars => "mars",
            Op::Nav => "nav",
            Op::Register => "register",
            Op::Report => "report",
            Op::Health => "health",
            Op::Site => "site",
        }
    }
}

/// Parses `plan=8,mars=1,...` into weights (names: plan, mars, nav,
/// register, report, health, site).
pub fn parse_mix(s: &str) -> Result<Vec<(Op, u32)>, String> {
    let mut out = Vec::new();
    for part in s.split(',').filter(|p| !p.trim().is_empty()) {
        let (name, w) = part.split_once('=').unwrap_or((part, "1"));
        let op = match name.trim() {
            "plan" => Op::Plan,
            "mars" => Op::Mars,
            "nav" => Op::Nav,
            "register" => Op::Register,
            "report" => Op::Report,
            "health" => Op::Health,
            "site" => Op::Site,
            other => return Err(format!("unknown RPC '{other}' in the mix; use plan, mars, nav, register, report, health, site")),
        };
        let w: u32 = w.trim().parse().map_err(|_| format!("weight of {name} must be a whole number, got '{w}'"))?;
        if out.iter().any(|(o, _)| *o == op) {
            return Err(format!("{name} appears twice in the mix"));
        }
        out.push((op, w));
    }
    if out.iter().all(|(_, w)| *w == 0) {
        return Err("the mix needs at least one RPC with a weight above 0".into());
    }
    Ok(out)
}

/// How to load the server.
#[derive(Debug, Clone)]
pub struct LoadSpec {
    /// The server and how to reach it (TLS, token). Every client shares
    /// the token, so on a server with --auth-tokens they are one client to
    /// its fair queue.
    pub connection: crate::Connection,
    /// Clients (connections), at least 1.
    pub clients: usize,
    /// How long requests are sent.
    pub duration: Duration,
    /// Open loop: requests per second over all clients; `None` is closed
    /// loop.
    pub rate: Option<f64>,
    /// The RPC mix.
    pub mix: Vec<(Op, u32)>,
    /// An existing site; `None` creates one.
    pub site: Option<String>,
    /// Each request's deadline.
    pub timeout: Duration,
    /// Seed of the mix's draws and the plans.
    pub seed: u64,
    /// Client `k` sends `x-cairn-client: {name}-{k}` (the probe
    /// `{name}-probe`), so that two runs at once are different clients.
    pub name: String,
    /// A probe beside the load: one more connection sends a health check
    /// and a GetSite, alternately, one every this long (open loop, latency
    /// from the due time), to show whether cheap RPCs wait behind
    /// planning. `None` sends none.
    pub probe: Option<Duration>,
}

/// One RPC's figures.
#[derive(Debug, Clone, Serialize)]
pub struct OpReport {
    /// The RPC.
    pub rpc: Op,
    /// Requests answered (any code).
    pub count: u64,
    /// Answers per second, from the start to the last answer.
    pub throughput: f64,
    /// Latency, ms.
    pub p50_ms: f64,
    /// Latency, ms.
    pub p90_ms: f64,
    /// Latency, ms.
    pub p99_ms: f64,
    /// Latency, ms.
    pub max_ms: f64,
    /// Answers by status code name (`Ok`, `ResourceExhausted`, ...).
    pub codes: BTreeMap<String, u64>,
    /// The slowest answer of each code, ms: how long a refusal took.
    pub max_ms_by_code: BTreeMap<String, f64>,
}

/// Completions per client.
#[derive(Debug, Clone, Serialize)]
pub struct Fairness {
    /// Fewest requests any client completed.
    pub min: u64,
    /// Most.
    pub max: u64,
    /// Mean.
    pub mean: f64,
    /// Jain's index over the clients' completions.
    pub jain: f64,
}

/// The result of a run.
#[derive(Debug, Clone, Serialize)]
pub struct LoadReport {
    /// The server.
    pub server: String,
    /// The site loaded.
    pub site_id: String,
    /// Clients.
    pub clients: usize,
    /// `closed` or `open`.
    pub mode: String,
    /// Open loop's rate, requests per second.
    pub rate: Option<f64>,
    /// Seconds requests were sent.
    pub duration_s: f64,
    /// Seconds from the start to the last answer (of the load, not the
    /// probe), over which the throughputs count.
    pub elapsed_s: f64,
    /// Per RPC, in mix order, then the probe's health and site.
    pub rpcs: Vec<OpReport>,
    /// The probe's health checks and GetSites, apart from the load's.
    pub probe: Vec<OpReport>,
    /// Across clients.
    pub fairness: Fairness,
    /// Every answer to the load (not the probe): (seconds since the start
    /// it was due, latency ms, op, ok), for the picture.
    #[serde(skip)]
    pub samples: Vec<(f64, f64, Op, bool)>,
}

/// Jain's fairness index of `x` (1 when all equal; 1/n when one gets all).
pub fn jain(x: &[u64]) -> f64 {
    let (s, s2) = x.iter().fold((0.0, 0.0), |(a, b), &v| (a + v as f64, b + (v as f64).powi(2)));
    if s2 == 0.0 { 1.0 } else { s * s / (x.len() as f64 * s2) }
}

/// A closed box mesh (2 x 1.6 x 1.2 cm) for RegisterStone, outward
/// winding.
fn box_mesh() -> pb::Mesh {
    let (hx, hy, hz) = (0.01, 0.008, 0.006);
    let vertices = (0..8).flat_map(|i| [if i & 1 == 0 { -hx } else { hx }, if i & 2 == 0 { -hy } else { hy }, if i & 4 == 0 { -hz } else { hz }]).collect();
    let triangles = vec![0, 2, 1, 1, 2, 3, 4, 5, 6, 5, 7, 6, 0, 1, 4, 1, 5, 4, 2, 6, 3, 3, 6, 7, 0, 4, 2, 2, 4, 6, 1, 3, 5, 3, 7, 5];
    pb::Mesh { vertices, triangles }
}

/// The yard the tool creates: 64 x 48 cells of 1 cm, a 4 cm ledge at
/// x = 0.34 m, the default rover at (0.14, 0.24), the target on the ledge.
fn yard() -> pb::CreateSiteRequest {
    let (nx, ny, cell) = (64u32, 48u32, 0.01);
    let heights = (0..nx * ny).map(|i| if (i % nx) >= 34 { 0.04 } else { 0.0 }).collect();
    let v = |x, y| pb::Vec2 { x, y };
    pb::CreateSiteRequest {
        name: "loadtest".into(),
        height_map: Some(pb::HeightMap { nx, ny, cell, origin_x: 0.0, origin_y: 0.0, heights }),
        robot: None,
        start: Some(pb::Pose2D { x: 0.14, y: 0.24, yaw: 0.0 }),
        target: Some(pb::TargetArea {
            area: Some(pb::target_area::Area::Polygon(pb::Polygon { vertices: vec![v(0.40, 0.18), v(0.48, 0.18), v(0.48, 0.30), v(0.40, 0.30)] })),
        }),
        parameters: None,
    }
}

/// The stone the tool registers on a new yard: shipped scan `stone_003`
/// (MIT, see data/stones/LICENSE) at scale 0.002, about 4 x 3 x 2 cm.
const STONE_OBJ: &[u8] = include_bytes!("../../data/stones/stone_003.obj");
const STONE_SCALE: f64 = 0.002;

/// The site and a stone to plan for.
async fn prepare(c: &mut PlannerClient<Conn>, spec: &LoadSpec) -> Result<(String, String)> {
    let site = match &spec.site {
        Some(id) => id.clone(),
        None => c.create_site(yard()).await.map_err(status)?.into_inner().id,
    };
    let stones = crate::list_stones(c, &site, true).await?;
    let stone = match stones.first() {
        Some(s) => s.id.clone(),
        None => {
            let r = pb::RegisterStoneRequest {
                site_id: site.clone(),
                name: "stone_003".into(),
                shape: Some(pb::register_stone_request::Shape::MeshFile(pb::MeshFile {
                    format: pb::mesh_file::Format::Obj as i32,
                    data: STONE_OBJ.to_vec(),
                    scale: Some(STONE_SCALE),
                })),
                density: None,
                seed: 0,
                mesh_samples: None,
            };
            c.register_stone(r).await.map_err(status)?.into_inner().id
        }
    };
    Ok((site, stone))
}

fn register_request(site: &str, name: &str) -> pb::RegisterStoneRequest {
    pb::RegisterStoneRequest {
        site_id: site.into(),
        name: name.into(),
        shape: Some(pb::register_stone_request::Shape::Mesh(box_mesh())),
        density: None,
        seed: 0,
        mesh_samples: None,
    }
}

fn status(s: tonic::Status) -> anyhow::Error {
    anyhow!("{:?}: {}", s.code(), s.message())
}

/// Sends one `op` as `client`; the status code.
#[allow(clippy::too_many_arguments)]
async fn send(c: &mut PlannerClient<Conn>, h: &mut HealthClient<Conn>, op: Op, site: &str, stone: &str, client: &str, seed: u64, timeout: Duration) -> tonic::Code {
    fn req<T>(m: T, client: &str, timeout: Duration) -> tonic::Request<T> {
        let mut r = tonic::Request::new(m);
        r.set_timeout(timeout);
        if let Ok(v) = client.parse() {
            r.metadata_mut().insert("x-cairn-client", v);
        }
        r
    }
    let code = |r: Result<(), tonic::Status>| r.map_or_else(|s| s.code(), |()| tonic::Code::Ok);
    match op {
        Op::Plan => code(
            c.plan_deposition(req(
                pb::PlanDepositionRequest {
                    site_id: site.into(),
                    stone_ids: vec![stone.into()],
                    overrides: None,
                    seed,
                    max_results: 1,
                    expected_structure_version: None,
                    robot_pose: None,
                    include_candidates: false,
                },
                client,
                timeout,
            ))
            .await
            .map(drop),
        ),
        Op::Mars => code(c.get_mars_gap(req(pb::GetMarsGapRequest { site_id: site.into(), structure_version: None, overrides: None }, client, timeout)).await.map(drop)),
        Op::Nav => code(c.check_navigability(req(pb::CheckNavigabilityRequest { site_id: site.into(), structure_version: None, from: None }, client, timeout)).await.map(drop)),
        Op::Register => code(c.register_stone(req(register_request(site, &format!("{client}-{seed}")), client, timeout)).await.map(drop)),
        Op::Report => {
            let at = pb::Pose { position: Some(pb::Vec3 { x: 0.3, y: 0.24, z: 0.01 }), orientation: Some(pb::Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }) };
            let r = pb::ReportPlacementRequest {
                site_id: site.into(),
                stone_id: stone.into(),
                plan_id: String::new(),
                outcome: pb::PlacementOutcome::FailedPickup as i32,
                intended: Some(at),
                observed: None,
                structure: None,
                expected_structure_version: None,
                request_id: format!("loadtest/{client}/{seed}"),
            };
            code(c.report_placement(req(r, client, timeout)).await.map(drop))
        }
        Op::Health => code(h.check(req(HealthCheckRequest { service: String::new() }, client, timeout)).await.map(drop)),
        Op::Site => code(c.get_site(req(pb::GetSiteRequest { site_id: site.into() }, client, timeout)).await.map(drop)),
    }
}

/// The mix's draw for a uniform `u` in [0, 1).
fn pick(mix: &[(Op, u32)], u: f64) -> Op {
    let total: u32 = mix.iter().map(|(_, w)| w).sum();
    let mut at = u * total as f64;
    for &(op, w) in mix {
        if at < w as f64 {
            return op;
        }
        at -= w as f64;
    }
    mix.iter().rev().find(|(_, w)| *w > 0).map_or(Op::Plan, |(o, _)| *o)
}

/// One answer: seconds after the start it was due, latency ms, the RPC,
/// whether it was OK, its code, and the client's index (`PROBE` for the
/// probe).
type Sample = (f64, f64, Op, bool, tonic::Code, usize);

#[derive(Default)]
struct Shared {
    samples: Vec<Sample>,
}

/// Runs the load; `progress` gets the answers so far, about every 100 ms.
pub async fn run(spec: &LoadSpec, progress: &(dyn Fn(u64) + Sync)) -> Result<LoadReport> {
    anyhow::ensure!(spec.clients >= 1, "--clients must be at least 1");
    anyhow::ensure!(spec.rate.is_none_or(|r| r > 0.0 && r.is_finite()), "--rate must be a positive number of requests per second");
    let mut c = spec.connection.connect().await?;
    let (site, stone) = prepare(&mut c, spec).await.context("preparing the site")?;
    // One connection per client, so the server sees them apart.
    let mut conns = Vec::with_capacity(spec.clients);
    for _ in 0..spec.clients {
        conns.push(connect_both(&spec.connection).await?);
    }
    let shared = Arc::new(Mutex::new(Shared::default()));
    let t0 = Instant::now();
    let end = t0 + spec.duration;
    let mut tasks = Vec::new();
    if let Some(every) = spec.probe {
        let name = format!("{}-probe", spec.name);
        tasks.push(probe(connect_both(&spec.connection).await?, every, (t0, end), site.clone(), name, shared.clone()));
    }
    match spec.rate {
        None => {
            for (k, conn) in conns.into_iter().enumerate() {
                let (shared, mix, site, stone, timeout, prefix) = (shared.clone(), spec.mix.clone(), site.clone(), stone.clone(), spec.timeout, spec.name.clone());
                let seed = spec.seed.wrapping_add(k as u64 * 1_000_003);
                tasks.push(tokio::spawn(async move {
                    let (mut c, mut h) = conn;
                    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                    let name = format!("{prefix}-{k}");
                    let mut n = 0u64;
                    while Instant::now() < end {
                        let op = pick(&mix, rng.random());
                        let due = Instant::now();
                        let code = send(&mut c, &mut h, op, &site, &stone, &name, seed + n, timeout).await;
                        n += 1;
                        let ms = due.elapsed().as_secs_f64() * 1e3;
                        let at = (due - t0).as_secs_f64();
                        shared.lock().unwrap_or_else(|p| p.into_inner()).samples.push((at, ms, op, code == tonic::Code::Ok, code, k));
                    }
                }));
            }
        }
        Some(rate) => {
            let interval = Duration::from_secs_f64(1.0 / rate);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(spec.seed);
            let mut i = 0u64;
            loop {
                let due = t0 + interval.mul_f64(i as f64);
                if due >= end {
                    break;
                }
                tokio::time::sleep_until(due.into()).await;
                let k = (i as usize) % spec.clients;
                let ((mut c, mut h), sink, site, stone, timeout, prefix) = (conns[k].clone(), shared.clone(), site.clone(), stone.clone(), spec.timeout, spec.name.clone());
                let op = pick(&spec.mix, rng.random());
                let seed = spec.seed.wrapping_add(i);
                tasks.push(tokio::spawn(async move {
                    let code = send(&mut c, &mut h, op, &site, &stone, &format!("{prefix}-{k}"), seed, timeout).await;
                    let ms = due.elapsed().as_secs_f64() * 1e3;
                    sink.lock().unwrap_or_else(|p| p.into_inner()).samples.push(((due - t0).as_secs_f64(), ms, op, code == tonic::Code::Ok, code, k));
                }));
                i += 1;
                if i.is_multiple_of(16) {
                    progress(shared.lock().unwrap_or_else(|p| p.into_inner()).samples.len() as u64);
                }
            }
        }
    }
    let ticker = {
        let shared = shared.clone();
        async move {
            loop {
                progress(shared.lock().unwrap_or_else(|p| p.into_inner()).samples.len() as u64);
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
    };
    tokio::select! {
        _ = futures_join(tasks) => {},
        _ = ticker => {},
    }
    let samples = std::mem::take(&mut shared.lock().unwrap_or_else(|p| p.into_inner()).samples);
    Ok(summarise(spec, site, samples))
}

/// Both stubs on one connection.
async fn connect_both(connection: &crate::Connection) -> Result<(PlannerClient<Conn>, HealthClient<Conn>)> {
    let ch = connection.channel().await?;
    Ok((crate::planner(ch.clone()), HealthClient::new(ch)))
}

/// The client index of the probe's samples (outside the fairness count).
const PROBE: usize = usize::MAX;

/// Health checks and GetSites, alternately, one due every `every` from
/// `t0` to `end`, each sent when due on its own task.
fn probe(
    conn: (PlannerClient<Conn>, HealthClient<Conn>),
    every: Duration,
    (t0, end): (Instant, Instant),
    site: String,
    name: String,
    sink: Arc<Mutex<Shared>>,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let mut sent = Vec::new();
        let mut i = 0u64;
        loop {
            let due = t0 + every.mul_f64(i as f64);
            if due >= end {
                break;
            }
            tokio::time::sleep_until(due.into()).await;
            let ((mut c, mut h), site, sink, name) = (conn.clone(), site.clone(), sink.clone(), name.clone());
            let op = if i.is_multiple_of(2) { Op::Health } else { Op::Site };
            sent.push(tokio::spawn(async move {
                let code = send(&mut c, &mut h, op, &site, "", &name, 0, Duration::from_secs(10)).await;
                let ms = due.elapsed().as_secs_f64() * 1e3;
                sink.lock().unwrap_or_else(|p| p.into_inner()).samples.push(((due - t0).as_secs_f64(), ms, op, code == tonic::Code::Ok, code, PROBE));
            }));
            i += 1;
        }
        futures_join(sent).await;
    })
}

async fn futures_join(tasks: Vec<tokio::task::JoinHandle<()>>) {
    for t in tasks {
        let _ = t.await;
    }
}

fn summarise(spec: &LoadSpec, site_id: String, samples: Vec<Sample>) -> LoadReport {
    // Throughput counts from the start to the last answer, not to the end
    // of sending: in a closed loop every client's last request, and in an
    // open loop the backlog, are answered after it, by the same server.
    let elapsed = samples.iter().filter(|s| s.5 != PROBE).map(|s| s.0 + s.1 / 1e3).fold(spec.duration.as_secs_f64(), f64::max);
    let ops: Vec<Op> = spec.mix.iter().filter(|(_, w)| *w > 0).map(|(o, _)| *o).collect();
    let figures = |op: Op, probe: bool| op_report(op, samples.iter().filter(|s| s.2 == op && (s.5 == PROBE) == probe), elapsed);
    let rpcs = ops.iter().map(|&op| figures(op, false)).collect();
    let probe = if spec.probe.is_some() { vec![figures(Op::Health, true), figures(Op::Site, true)] } else { Vec::new() };
    let mut per = vec![0u64; spec.clients];
    for s in samples.iter().filter(|s| s.5 != PROBE) {
        per[s.5] += 1;
    }
    let fairness = Fairness {
        min: per.iter().copied().min().unwrap_or(0),
        max: per.iter().copied().max().unwrap_or(0),
        mean: per.iter().sum::<u64>() as f64 / per.len().max(1) as f64,
        jain: jain(&per),
    };
    LoadReport {
        server: spec.connection.address(),
        site_id,
        clients: spec.clients,
        mode: if spec.rate.is_some() { "open" } else { "closed" }.into(),
        rate: spec.rate,
        duration_s: spec.duration.as_secs_f64(),
        elapsed_s: elapsed,
        rpcs,
        probe,
        fairness,
        samples: samples.into_iter().filter(|s| s.5 != PROBE).map(|s| (s.0, s.1, s.2, s.3)).collect(),
    }
}

/// One RPC's figures from its samples.
fn op_report<'a>(op: Op, mine: impl Iterator<Item = &'a Sample>, elapsed: f64) -> OpReport {
    let mine: Vec<_> = mine.collect();
    let mut h = Histogram::<u64>::new_with_bounds(1, 3_600_000_000, 3).expect("valid histogram bounds");
    let (mut codes, mut max_ms_by_code) = (BTreeMap::new(), BTreeMap::new());
    for s in &mine {
        let _ = h.record(((s.1 * 1e3) as u64).max(1));
        *codes.entry(format!("{:?}", s.4)).or_insert(0) += 1;
        let m = max_ms_by_code.entry(format!("{:?}", s.4)).or_insert(0.0f64);
        *m = m.max(s.1);
    }
    let q = |p: f64| if mine.is_empty() { 0.0 } else { h.value_at_quantile(p) as f64 / 1e3 };
    OpReport {
        rpc: op,
        count: mine.len() as u64,
        throughput: mine.len() as f64 / elapsed.max(1e-9),
        p50_ms: q(0.5),
        p90_ms: q(0.9),
        p99_ms: q(0.99),
        max_ms: if mine.is_empty() { 0.0 } else { h.max() as f64 / 1e3 },
        codes,
        max_ms_by_code,
    }
}

/// The report as a table.
pub fn text(r: &LoadReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let mode = match r.rate {
        Some(rate) => format!("open loop at {rate} requests/s"),
        None => "closed loop".into(),
    };
    let _ = writeln!(s, "{} client(s), {mode}, sent for {:.1} s, answered in {:.1} s, on {} (site {})", r.clients, r.duration_s, r.elapsed_s, r.server, r.site_id);
    let _ = writeln!(s, "{:<16} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9}  codes", "rpc", "count", "per s", "p50 ms", "p90 ms", "p99 ms", "max ms");
    for (o, probe) in r.rpcs.iter().map(|o| (o, "")).chain(r.probe.iter().map(|o| (o, " (probe)"))) {
        let codes = o.codes.iter().map(|(k, v)| format!("{k} {v}")).collect::<Vec<_>>().join(", ");
        let _ = writeln!(s, "{:<16} {:>7} {:>9.2} {:>9.1} {:>9.1} {:>9.1} {:>9.1}  {codes}", format!("{}{probe}", o.rpc.name()), o.count, o.throughput, o.p50_ms, o.p90_ms, o.p99_ms, o.max_ms);
    }
    let f = &r.fairness;
    let _ = writeln!(s, "fairness: completions per client min {} max {} mean {:.1}; Jain's index {:.3}", f.min, f.max, f.mean, f.jain);
    s
}

/// Latency over time (one dot per answer, by RPC; refused answers in red)
/// above the throughput per second.
pub fn picture(path: &std::path::Path, r: &LoadReport) -> Result<()> {
    let points: Vec<(f64, f64, bool)> = r.samples.iter().map(|s| (s.0, s.1, s.3)).collect();
    let seconds = r.elapsed_s.ceil().max(1.0) as usize;
    let mut per_second = vec![0u32; seconds];
    for s in &r.samples {
        per_second[((s.0 + s.1 / 1e3) as usize).min(seconds - 1)] += 1;
    }
    render::load_picture(path, &points, &per_second)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mixes_parse_and_draw_by_weight() {
        let mix = parse_mix("plan=8,mars=1,nav=1").unwrap();
        assert_eq!(mix, vec![(Op::Plan, 8), (Op::Mars, 1), (Op::Nav, 1)]);
        assert_eq!(pick(&mix, 0.0), Op::Plan);
        assert_eq!(pick(&mix, 0.79), Op::Plan);
        assert_eq!(pick(&mix, 0.85), Op::Mars);
        assert_eq!(pick(&mix, 0.95), Op::Nav);
        assert!(parse_mix("plan=x").is_err());
        assert!(parse_mix("walk=1").is_err());
        assert!(parse_mix("plan=0").is_err());
        assert!(parse_mix("plan=1,plan=2").is_err());
        assert_eq!(parse_mix("plan").unwrap(), vec![(Op::Plan, 1)]);
    }

    #[test]
    fn jains_index() {
        assert!((jain(&[5, 5, 5, 5]) - 1.0).abs() < 1e-12);
        assert!((jain(&[10, 0, 0, 0]) - 0.25).abs() < 1e-12);
        assert!((jain(&[2, 1]) - 0.9).abs() < 1e-12);
    }
}
