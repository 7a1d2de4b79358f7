//! `cairn`: the command-line client of the Cairn planner.

use anyhow::Context;
use cairn_client::{files, render};
use cairn_proto::v1 as pb;
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "cairn",
    version,
    about = "Client of the Cairn ramp-building planner",
    after_help = "The simulated robot (demo, experiments, virtual stone scans) is the cairn-sim binary: cairn-sim demo."
)]
struct Cli {
    #[command(flatten)]
    connection: cairn_client::Connection,
    /// Print responses as JSON, for scripts.
    #[arg(long, global = true)]
    json: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Sites: create, list, show, delete.
    #[command(subcommand)]
    Site(SiteCmd),
    /// Structure versions of a site.
    #[command(subcommand)]
    Structure(StructureCmd),
    /// Stones of a site.
    #[command(subcommand)]
    Stone(StoneCmd),
    /// Load the server with many robot clients and report latency,
    /// throughput, codes and fairness (closed loop, or open loop with
    /// --rate).
    Loadtest(LoadtestArgs),
    /// Placements of a site: report what the robot did with a plan, list
    /// them.
    #[command(subcommand)]
    Placement(PlacementCmd),
    /// The MARS gap of a site's structure: t*, the corridor, the gap volume
    /// and the lower bound on stones.
    Mars {
        /// Site id.
        site: String,
        /// Structure version (default the latest).
        #[arg(long)]
        version: Option<u64>,
        /// Draw the height map, gap, corridor and t* to this PNG.
        #[arg(long)]
        png: Option<PathBuf>,
    },
    /// Can the robot drive from its start to the target area now?
    Path {
        /// Site id.
        site: String,
        /// Structure version (default the latest).
        #[arg(long)]
        version: Option<u64>,
        /// Draw the height map, the gap, t* and the path to this PNG.
        #[arg(long)]
        png: Option<PathBuf>,
    },
    /// Plan a deposition: ranked poses for the first stone that has one.
    Plan {
        /// Site id.
        site: String,
        /// Stone ids to try, in order (repeat the flag).
        #[arg(long = "stone", required = true)]
        stones: Vec<String>,
        /// Seed of the Monte Carlo search.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Most poses to return.
        #[arg(long, default_value_t = 10)]
        max_results: u32,
        /// Draw the ranked poses on the gap map to this PNG.
        #[arg(long)]
        png: Option<PathBuf>,
        /// Where the robot is now, "x,y,yaw" (m, m, rad); default the
        /// site's start.
        #[arg(long, value_parser = parse_pose2d, allow_hyphen_values = true)]
        robot_pose: Option<pb::Pose2D>,
        /// Write a Rerun recording of the plan to this file (.rrd): the
        /// site, its MARS gap, the stone, the ranked poses and every
        /// candidate of the search (docs/VISUALIZE.md). Needs a cairn built
        /// with `--features rerun`.
        #[arg(long, value_name = "FILE.rrd")]
        rerun: Option<PathBuf>,
    },
}


#[derive(Subcommand)]
enum SiteCmd {
    /// Create a site from a numpy height map.
    Create(SiteCreate),
    /// List sites.
    List {
        /// Sites per page.
        #[arg(long, default_value_t = 100)]
        page_size: u32,
    },
    /// Show one site.
    Show {
        /// Site id.
        site: String,
    },
    /// Delete a site and everything recorded for it.
    Delete {
        /// Site id.
        site: String,
    },
}

#[derive(Args)]
struct SiteCreate {
    /// Site name.
    #[arg(long)]
    name: String,
    /// Height map: a 2-D float32/float64 .npy array, shape (ny, nx), metres.
    #[arg(long)]
    heights: PathBuf,
    /// Cell size, metres.
    #[arg(long)]
    cell: f64,
    /// x,y of cell (0, 0)'s centre, metres.
    #[arg(long, value_parser = parse_xy, default_value = "0,0")]
    origin: (f64, f64),
    /// Robot start pose `x,y[,yaw]`.
    #[arg(long, value_parser = parse_pose2d)]
    start: pb::Pose2D,
    /// Target area, a rectangle x0,y0,x1,y1 in metres.
    #[arg(long, value_parser = parse_rect)]
    target: [f64; 4],
}

#[derive(Subcommand)]
enum StructureCmd {
    /// Add a new height-map version (a rescan).
    Update {
        /// Site id.
        site: String,
        /// The new height map (.npy), same grid as the site.
        #[arg(long)]
        heights: PathBuf,
        /// Apply only if the latest version is this one.
        #[arg(long)]
        expected_version: Option<u64>,
    },
    /// Show a version (default the latest); --out writes its heights as .npy.
    Show {
        /// Site id.
        site: String,
        /// Version.
        #[arg(long)]
        version: Option<u64>,
        /// Write the heights to this .npy file.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

#[derive(Args)]
struct LoadtestArgs {
    /// Robot clients, each on its own connection.
    #[arg(long, default_value_t = 4)]
    clients: usize,
    /// How long to send requests (e.g. 30s, 2m).
    #[arg(long, default_value = "30s", value_parser = parse_duration)]
    duration: std::time::Duration,
    /// Open loop: requests per second over all clients, each sent when due
    /// (latency counted from then); without it, closed loop.
    #[arg(long)]
    rate: Option<f64>,
    /// RPC mix with weights: plan, mars, nav, register, report, health,
    /// site (GetSite).
    #[arg(long, default_value = "plan=1", value_parser = cairn_client::loadtest::parse_mix)]
    mix: std::vec::Vec<(cairn_client::loadtest::Op, u32)>,
    /// Load this existing site (its first unplaced stone) instead of a
    /// new 64 x 48 cm yard with a 4 cm ledge.
    #[arg(long)]
    site: Option<String>,
    /// Each request's deadline.
    #[arg(long, default_value = "60s", value_parser = parse_duration)]
    timeout: std::time::Duration,
    /// Seed of the mix's draws and of the plans.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Beside the load, one more connection sends a health check and a
    /// GetSite, alternately, one every this long; their latency shows
    /// whether cheap RPCs wait behind planning (0s: no probe).
    #[arg(long, default_value = "100ms", value_parser = parse_duration)]
    probe: std::time::Duration,
    /// Client names: client k sends `x-cairn-client: NAME-k` (default
    /// `loadtest-<process id>`, so that two runs at once are told apart).
    #[arg(long)]
    name: Option<String>,
    /// Draw latency over time and the throughput to this PNG.
    #[arg(long)]
    png: Option<PathBuf>,
}

fn parse_duration(s: &str) -> Result<std::time::Duration, String> {
    let (num, unit) = s.find(|c: char| c.is_ascii_alphabetic()).map(|i| s.split_at(i)).unwrap_or((s, "s"));
    let v: f64 = num.trim().parse().map_err(|_| format!("'{s}' is not a duration like 30s, 500ms or 2m"))?;
    let secs = match unit {
        "ms" => v / 1000.0,
        "s" => v,
        "m" | "min" => v * 60.0,
        _ => return Err(format!("'{s}': the unit must be ms, s or m")),
    };
    std::time::Duration::try_from_secs_f64(secs).map_err(|e| format!("'{s}': {e}"))
}

#[derive(Subcommand)]
enum PlacementCmd {
    /// Report the outcome of a plan's pose: the stone and the intended
    /// (rest) pose come from the plan, the rescan after the placement
    /// becomes a new structure version.
    Report {
        /// Site id.
        site: String,
        /// The plan the robot carried out.
        #[arg(long)]
        plan: String,
        /// Which of the plan's ranked poses (1 is the best).
        #[arg(long, default_value_t = 1)]
        rank: u32,
        /// What happened.
        #[arg(long, value_enum, default_value_t = Outcome::Placed)]
        outcome: Outcome,
        /// The rescan after the placement (.npy, the site's grid).
        #[arg(long)]
        heights: Option<PathBuf>,
        /// Where the stone came to rest, x,y,z in metres (its orientation
        /// taken as planned); default not observed.
        #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
        observed: Option<pb::Vec3>,
        /// Idempotency key: a retried report with the same key is written
        /// once (default `cli/PLAN/RANK`).
        #[arg(long)]
        request_id: Option<String>,
    },
    /// List a site's placements, in order.
    List {
        /// Site id.
        site: String,
    },
    /// The release error the site's placement reports show, and the noise
    /// level 5 learns from it (EstimatePlacementNoise).
    Noise {
        /// Site id.
        site: String,
    },
}

/// A placement's outcome, as typed on the command line.
#[derive(Clone, Copy, clap::ValueEnum)]
enum Outcome {
    /// The stone was deposited.
    Placed,
    /// The gripper did not pick the stone up.
    FailedPickup,
    /// The stone did not come to rest where it should.
    FailedDeposition,
}

impl From<Outcome> for pb::PlacementOutcome {
    fn from(o: Outcome) -> Self {
        match o {
            Outcome::Placed => pb::PlacementOutcome::Placed,
            Outcome::FailedPickup => pb::PlacementOutcome::FailedPickup,
            Outcome::FailedDeposition => pb::PlacementOutcome::FailedDeposition,
        }
    }
}

fn show_placement(p: &pb::PlacementReport) {
    let outcome = pb::PlacementOutcome::try_from(p.outcome).map(|o| o.as_str_name()).unwrap_or("?");
    let at = p.intended.as_ref().and_then(|q| q.position).unwrap_or_default();
    let deviation = p.position_deviation.map_or(String::new(), |d| format!(", {:.1} mm from the intended pose", d * 1e3));
    println!(
        "placement {} #{}: stone {} {outcome} at ({:.3}, {:.3}, {:.3}){deviation}; structure v{}",
        p.id, p.sequence, p.stone_id, at.x, at.y, at.z, p.structure_version
    );
}

fn show_noise(e: &pb::PlacementNoiseEstimate) {
    println!("site {}: {} placement report(s), {} with an observed pose", e.site_id, e.reports, e.observed);
    let (Some(h), Some(yaw), Some(b)) = (e.horizontal_sigma, e.yaw_sigma, e.bias) else {
        println!("  no estimate: it needs at least 3 observed poses");
        return;
    };
    println!("  horizontal  sigma {:.2} mm per axis, bias ({:.2}, {:.2}) mm, {} outlier(s)", h * 1e3, b.x * 1e3, b.y * 1e3, e.outliers.unwrap_or(0));
    println!(
        "  yaw         sigma {:.2} deg, bias {:.2} deg, {} outlier(s)",
        yaw.to_degrees(),
        e.yaw_bias.unwrap_or(0.0).to_degrees(),
        e.yaw_outliers.unwrap_or(0)
    );
    if let Some(n) = &e.learned {
        println!(
            "  learned     gripper position sigma {:.2} mm, orientation sigma {:.2} deg",
            n.position_sigma.unwrap_or(0.0) * 1e3,
            n.orientation_sigma.unwrap_or(0.0).to_degrees()
        );
    }
    let used = if e.used_by_plans { "used by plans" } else { "not used by plans" };
    println!("  noise.learn_min_reports {}: {used}", e.learn_min_reports);
}

#[derive(Subcommand)]
enum StoneCmd {
    /// Register a stone from a full mesh (OBJ or PLY) or a partial scan.
    Add {
        /// Site id.
        site: String,
        /// Mesh file, .obj or .ply.
        #[arg(long, required_unless_present = "scan", conflicts_with = "scan")]
        mesh: Option<PathBuf>,
        /// A partial scan: a PLY point cloud in metres (`cairn-sim scan`
        /// makes one from a mesh).
        #[arg(long)]
        scan: Option<PathBuf>,
        /// Ground plane of the scan, nx,ny,nz,offset (n . p = offset).
        #[arg(long, default_value = "0,0,1,0", value_parser = parse_plane)]
        ground: pb::Plane,
        /// Sensor position of the scan, x,y,z.
        #[arg(long, value_parser = parse_vec3)]
        sensor: Option<pb::Vec3>,
        /// Seed of the mesh samples.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Multiply coordinates by this (for files not in metres).
        #[arg(long)]
        scale: Option<f64>,
        /// Density, kg/m^3 (default 2300).
        #[arg(long)]
        density: Option<f64>,
        /// Stone name.
        #[arg(long, default_value = "")]
        name: String,
    },
    /// Morphology distribution over a site's stones (paper Fig. 5).
    Stats {
        /// Site id.
        site: String,
        /// Draw histograms to this PNG.
        #[arg(long)]
        png: Option<PathBuf>,
    },
    /// List a site's stones.
    List {
        /// Site id.
        site: String,
        /// Only stones not yet placed.
        #[arg(long)]
        unplaced: bool,
    },
}

fn parse_floats(s: &str, n: &[usize]) -> Result<Vec<f64>, String> {
    let v: Result<Vec<f64>, _> = s.split(',').map(|p| p.trim().parse::<f64>()).collect();
    let v = v.map_err(|e| format!("'{s}': {e}"))?;
    if !n.contains(&v.len()) {
        return Err(format!("'{s}': expected {n:?} comma-separated numbers"));
    }
    Ok(v)
}

fn parse_xy(s: &str) -> Result<(f64, f64), String> {
    let v = parse_floats(s, &[2])?;
    Ok((v[0], v[1]))
}

fn parse_pose2d(s: &str) -> Result<pb::Pose2D, String> {
    let v = parse_floats(s, &[2, 3])?;
    Ok(pb::Pose2D { x: v[0], y: v[1], yaw: v.get(2).copied().unwrap_or(0.0) })
}

fn parse_plane(s: &str) -> Result<pb::Plane, String> {
    let v = parse_floats(s, &[4])?;
    Ok(pb::Plane { normal: Some(pb::Vec3 { x: v[0], y: v[1], z: v[2] }), offset: v[3] })
}

fn parse_vec3(s: &str) -> Result<pb::Vec3, String> {
    let v = parse_floats(s, &[3])?;
    Ok(pb::Vec3 { x: v[0], y: v[1], z: v[2] })
}

fn parse_rect(s: &str) -> Result<[f64; 4], String> {
    let v = parse_floats(s, &[4])?;
    Ok([v[0], v[1], v[2], v[3]])
}

/// A list as JSON, or one line each and a count (`N noun(s)`).
fn print_all<T: serde::Serialize>(json: bool, items: &[T], show: fn(&T), noun: &str) -> anyhow::Result<()> {
    if json {
        return print_json(&items);
    }
    items.iter().for_each(show);
    println!("{} {noun}(s)", items.len());
    Ok(())
}

fn print_json<T: serde::Serialize>(v: &T) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string_pretty(v)?);
    Ok(())
}

fn show_site(s: &pb::Site) {
    println!("site {}  '{}'", s.id, s.name);
    println!("  grid        {} x {} cells of {} m, origin ({}, {})", s.nx, s.ny, s.cell, s.origin_x, s.origin_y);
    if let Some(p) = &s.start {
        println!("  start       ({:.3}, {:.3}) yaw {:.0} deg", p.x, p.y, p.yaw.to_degrees());
    }
    println!("  structure   version {}", s.structure_version);
}

fn show_stone(s: &pb::Stone) {
    let e = s.extents.unwrap_or_default();
    println!(
        "stone {}  '{}'  {:.1} g  {:.2} cm^3  extents {:.1} x {:.1} x {:.1} mm{}",
        s.id,
        s.name,
        s.mass * 1e3,
        s.volume * 1e6,
        e.x * 1e3,
        e.y * 1e3,
        e.z * 1e3,
        if s.placed { "  (placed)" } else { "" }
    );
}

/// min, p10, median, p90, max.
fn stats(v: &[f64]) -> [f64; 5] {
    if v.is_empty() {
        return [f64::NAN; 5];
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let q = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
    [s[0], q(0.1), q(0.5), q(0.9), s[s.len() - 1]]
}

fn show_plan(p: &pb::DepositionPlan) {
    let sc = p.search.unwrap_or_default();
    let fc = p.filter.unwrap_or_default();
    let t = p.timings.unwrap_or_default();
    if p.stone_id.is_empty() {
        println!("plan {}: no valid pose for any of the {} stone(s) tried", p.id, p.attempts.len());
    } else {
        println!("plan {} for stone {} on structure v{} (seed {})", p.id, p.stone_id, p.structure_version, p.seed);
    }
    println!(
        "  search   {} points, {} candidates, {} settled, {} valid  (above u {}, outside corridor {}, off map {}, unsettled {}, fell through {}, left its patch {}, no contact {}, moved a placed stone {})",
        sc.sample_points,
        sc.candidates,
        sc.settled,
        sc.valid,
        sc.rejected_above_mars,
        sc.rejected_outside_corridor,
        sc.rejected_off_map,
        sc.rejected_unsettled,
        sc.rejected_fell_through,
        sc.rejected_left_patch,
        sc.rejected_no_contact,
        sc.rejected_moved_stone
    );
    println!(
        "  filters  {} -> L1 {} -> L2 {} -> L3 {} -> L4 {} -> L5 {} ({} level-5 samples, {} in the robot's way, {} moved a placed stone, {} poses raced out) -> fine step {} of {} ({} simulations)",
        fc.input,
        fc.after_kinematics,
        fc.after_distance,
        fc.after_functionality,
        fc.after_mars,
        fc.after_dynamics,
        fc.dyn_simulations,
        fc.dyn_in_the_way,
        fc.dyn_moved_stone,
        fc.dyn_raced_out,
        fc.after_fine,
        fc.fine_tried,
        fc.fine_simulations
    );
    if fc.settle_drop_waived {
        println!("  release  no pose within max_settle_drop came through the levels: they ran again on every valid pose");
    }
    if fc.settle_drop > 0 {
        println!("  release  {} valid poses dropped before level 1: their stone falls more than max_settle_drop from the release to its rest", fc.settle_drop);
    }
    if fc.cut_off_reach > 0 {
        println!("  reach    {} ranked poses dropped: their stone would put more than max_reach_loss of the gap out of the arm's reach", fc.cut_off_reach);
    }
    println!(
        "  level 1  {} lattice poses reachable; dropped {} without room for the fingers, {} with no stand pose the robot reaches, {} with every drive over the stone, {} out of the arm's reach, {} cut by keep_kinematics",
        fc.kinematics_reachable_poses,
        fc.kinematics_no_approach, fc.kinematics_unreachable, fc.kinematics_drive_over_stone, fc.kinematics_out_of_reach, fc.kinematics_cut
    );
    let left = p.placed_not_seen + p.placed_covered + p.placed_unstable;
    if p.placed_bodies + left > 0 {
        println!(
            "  placed   {} placed stones simulated as bodies, {left} left in the map ({} not seen where reported, {} covered, {} unstable)",
            p.placed_bodies, p.placed_not_seen, p.placed_covered, p.placed_unstable
        );
    }
    println!("  time     {:.0} ms total (search {:.0} ms, dynamics {:.0} ms) on {} thread(s)", t.total_ms, t.search_ms, t.dynamics_ms, p.threads);
    for r in &p.poses {
        let pos = r.rest_pose.as_ref().and_then(|q| q.position).unwrap_or_default();
        let rel = r.release_pose.as_ref().and_then(|q| q.position).unwrap_or_default();
        let stand = r.stand_pose.unwrap_or_default();
        println!(
            "  #{:<2} rest ({:.3}, {:.3}, {:.3})  release ({:.3}, {:.3}, {:.3})  score {:.2} mm  success {:.0}% ({} of {} valid)  clearance {:.1} mm  to t* {:.3} m",
            r.rank,
            pos.x,
            pos.y,
            pos.z,
            rel.x,
            rel.y,
            rel.z,
            r.score * 1e3,
            r.success_probability * 100.0,
            r.valid_samples,
            r.samples,
            r.mars_clearance * 1e3,
            r.distance_to_target
        );
        println!(
            "      stand ({:.3}, {:.3}, yaw {:.0} deg) after a {:.2} m drive",
            stand.x,
            stand.y,
            stand.yaw.to_degrees(),
            r.drive_length
        );
    }
}

/// A gRPC status in the CLI's format; other errors as they are.
fn status_or_other(e: anyhow::Error) -> anyhow::Error {
    match e.downcast::<tonic::Status>() {
        Ok(s) => status_error(s),
        Err(e) => e,
    }
}

fn status_error(e: tonic::Status) -> anyhow::Error {
    anyhow::anyhow!("{:?}: {}", e.code(), e.message())
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    if let Command::Plan { rerun: Some(_), .. } = &cli.command
        && !cairn_client::RERUN
    {
        return Err(cairn_client::without_rerun("cairn", "cairn-client"));
    }
    if let Command::Loadtest(a) = &cli.command {
        return loadtest(&cli.connection, a, cli.json).await;
    }
    let mut c = cli.connection.connect().await?;
    match cli.command {
        Command::Loadtest(_) => unreachable!("handled above"),
        Command::Site(SiteCmd::Create(a)) => {
            let hm = files::read_npy_height_map(&a.heights, a.cell, a.origin)?;
            let [x0, y0, x1, y1] = a.target;
            let target = pb::TargetArea {
                area: Some(pb::target_area::Area::Polygon(pb::Polygon {
                    vertices: vec![pb::Vec2 { x: x0, y: y0 }, pb::Vec2 { x: x1, y: y0 }, pb::Vec2 { x: x1, y: y1 }, pb::Vec2 { x: x0, y: y1 }],
                })),
            };
            let req = pb::CreateSiteRequest { name: a.name, height_map: Some(hm), robot: None, start: Some(a.start), target: Some(target), parameters: None };
            let s = c.create_site(req).await.map_err(status_error)?.into_inner();
            if cli.json { print_json(&s)? } else { show_site(&s) }
        }
        Command::Site(SiteCmd::List { page_size }) => {
            let all = cairn_client::list_sites(&mut c, page_size).await.map_err(status_or_other)?;
            if cli.json {
                print_json(&all)?
            } else {
                for s in &all {
                    println!("{}  {:>4} x {:<4}  v{:<4} {}", s.id, s.nx, s.ny, s.structure_version, s.name);
                }
                println!("{} site(s)", all.len());
            }
        }
        Command::Site(SiteCmd::Show { site }) => {
            let s = c.get_site(pb::GetSiteRequest { site_id: site }).await.map_err(status_error)?.into_inner();
            if cli.json { print_json(&s)? } else { show_site(&s) }
        }
        Command::Site(SiteCmd::Delete { site }) => {
            c.delete_site(pb::DeleteSiteRequest { site_id: site.clone() }).await.map_err(status_error)?;
            if cli.json { print_json(&serde_json::json!({ "deleted": site }))? } else { println!("deleted {site}") }
        }
        Command::Structure(StructureCmd::Update { site, heights, expected_version }) => {
            let s = c.get_site(pb::GetSiteRequest { site_id: site.clone() }).await.map_err(status_error)?.into_inner();
            let hm = files::read_npy_height_map(&heights, s.cell, (s.origin_x, s.origin_y))?;
            let req = pb::UpdateStructureRequest { site_id: site, height_map: Some(hm), cause: pb::StructureCause::Rescan as i32, expected_version };
            let st = c.update_structure(req).await.map_err(status_error)?.into_inner();
            if cli.json { print_json(&st)? } else { println!("site {} now at structure version {}", st.site_id, st.version) }
        }
        Command::Structure(StructureCmd::Show { site, version, out }) => {
            let st = c.get_structure(pb::GetStructureRequest { site_id: site, version }).await.map_err(status_error)?.into_inner();
            let hm = st.height_map.clone().context("server sent a structure without a height map")?;
            if let Some(path) = &out {
                files::write_npy_height_map(path, &hm)?;
            }
            if cli.json {
                print_json(&st)?
            } else {
                let (lo, hi) = hm.heights.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &h| (a.min(h), b.max(h)));
                let cause = pb::StructureCause::try_from(st.cause).map(|c| c.as_str_name()).unwrap_or("?");
                println!("site {} version {} ({cause}): {} x {} cells, heights {:.1} .. {:.1} mm", st.site_id, st.version, hm.nx, hm.ny, lo * 1e3, hi * 1e3);
                if let Some(path) = out {
                    println!("wrote {}", path.display());
                }
            }
        }
        Command::Stone(StoneCmd::Add { site, mesh, scan, ground, sensor, seed, scale, density, name }) => {
            let (shape, stem) = match (mesh, scan) {
                (Some(mesh), _) => (pb::register_stone_request::Shape::MeshFile(files::read_mesh_file(&mesh, scale)?), mesh),
                (None, Some(scan)) => {
                    let points = files::read_ply_points(&scan)?;
                    let s = pb::StoneScan { points: Some(points), ground: Some(ground), sensor_origin: sensor, noise_sigma: None };
                    (pb::register_stone_request::Shape::Scan(s), scan)
                }
                (None, None) => unreachable!("clap requires --mesh or --scan"),
            };
            let name = if name.is_empty() { stem.file_stem().and_then(|s| s.to_str()).unwrap_or_default().to_string() } else { name };
            let req = pb::RegisterStoneRequest { site_id: site, name, shape: Some(shape), density, seed, mesh_samples: None };
            let s = c.register_stone(req).await.map_err(status_error)?.into_inner();
            if cli.json { print_json(&s)? } else { show_stone(&s) }
        }
        Command::Stone(StoneCmd::Stats { site, png }) => {
            let all = cairn_client::list_stones(&mut c, &site, false).await.map_err(status_or_other)?;
            let morph: Vec<pb::Morphology> = all.iter().filter_map(|s| s.morphology).collect();
            let series: Vec<(&str, Vec<f64>)> = vec![
                ("elongation W/L", morph.iter().map(|m| m.elongation).collect()),
                ("Riley sphericity", morph.iter().map(|m| m.riley_sphericity).collect()),
                ("Wadell roundness", morph.iter().map(|m| m.wadell_roundness).collect()),
                ("true sphericity", morph.iter().map(|m| m.true_sphericity).collect()),
                ("mass (g)", all.iter().map(|s| s.mass * 1e3).collect()),
            ];
            if cli.json {
                let obj: serde_json::Map<String, serde_json::Value> = series.iter().map(|(k, v)| (k.to_string(), serde_json::json!(stats(v)))).collect();
                print_json(&obj)?;
            } else {
                println!("{} stone(s), {} with morphology", all.len(), morph.len());
                println!("{:<18} {:>8} {:>8} {:>8} {:>8} {:>8}", "", "min", "p10", "median", "p90", "max");
                for (k, v) in &series {
                    let st = stats(v);
                    println!("{k:<18} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3}", st[0], st[1], st[2], st[3], st[4]);
                }
            }
            if let Some(p) = png {
                let hist: Vec<(&str, Vec<f64>)> = series.into_iter().take(3).collect();
                render::histograms(&p, &hist, 12)?;
                if !cli.json {
                    println!("wrote {}", p.display());
                }
            }
        }
        Command::Mars { site, version, png } => {
            let gap = c.get_mars_gap(pb::GetMarsGapRequest { site_id: site.clone(), structure_version: version, overrides: None }).await.map_err(status_error)?.into_inner();
            if cli.json {
                print_json(&gap)?
            } else {
                let t = gap.target.unwrap_or_default();
                println!("site {} structure v{}: t* = ({:.3}, {:.3}) (cell {})", gap.site_id, gap.structure_version, t.x, t.y, gap.target_cell);
                println!("  gap volume   {:.1} cm^3{}", gap.gap_volume * 1e6, if gap.empty { " (empty: nothing to build)" } else { "" });
                println!("  stones       >= {:.1}  (mean stone {:.2} cm^3, packing {:.2})", gap.stone_lower_bound, gap.mean_stone_volume * 1e6, gap.packing_density);
                println!("  corridor     {} cells, half-width {:.3} m; slope {:.3}", gap.corridor.as_ref().map_or(0, |c| c.cells.len()), gap.corridor.as_ref().map_or(0.0, |c| c.half_width), gap.slope);
                println!("  targets      {} evaluated, {} pruned, {:.1} ms", gap.targets_evaluated, gap.targets_pruned, gap.elapsed_ms);
            }
            if let Some(p) = png {
                let st = c.get_structure(pb::GetStructureRequest { site_id: site.clone(), version: Some(gap.structure_version) }).await.map_err(status_error)?.into_inner();
                let s = c.get_site(pb::GetSiteRequest { site_id: site }).await.map_err(status_error)?.into_inner();
                let hm = st.height_map.context("structure without height map")?;
                render::site_picture(&p, &hm, &render::Overlays { gap: Some(&gap), start: s.start.as_ref(), ..Default::default() })?;
                if !cli.json {
                    println!("wrote {}", p.display());
                }
            }
        }
        Command::Path { site, version, png } => {
            let nav = c
                .check_navigability(pb::CheckNavigabilityRequest { site_id: site.clone(), structure_version: version, from: None })
                .await
                .map_err(status_error)?
                .into_inner();
            if cli.json {
                print_json(&nav)?
            } else {
                let p = nav.path.clone().unwrap_or_default();
                if nav.reachable {
                    println!("reachable: a {:.3} m path of {} poses", p.length, p.poses.len());
                } else {
                    println!("not reachable: {}", nav.reason);
                    let b = nav.blocked_at.unwrap_or_default();
                    println!("  highest step {:.1} mm at ({:.3}, {:.3}); best partial path {:.3} m", nav.highest_step * 1e3, b.x, b.y, p.length);
                }
                println!("  {} of {} lattice poses navigable ({} headings), {:.1} ms", nav.navigable_poses, nav.lattice_poses, nav.headings, nav.elapsed_ms);
            }
            if let Some(png) = png {
                let st = c.get_structure(pb::GetStructureRequest { site_id: site.clone(), version: Some(nav.structure_version) }).await.map_err(status_error)?.into_inner();
                let s = c.get_site(pb::GetSiteRequest { site_id: site.clone() }).await.map_err(status_error)?.into_inner();
                let gap = c
                    .get_mars_gap(pb::GetMarsGapRequest { site_id: site, structure_version: Some(nav.structure_version), overrides: None })
                    .await
                    .map_err(status_error)?
                    .into_inner();
                let hm = st.height_map.context("structure without height map")?;
                render::site_picture(&png, &hm, &render::Overlays { gap: Some(&gap), nav: Some(&nav), start: s.start.as_ref(), poses: &[] })?;
                if !cli.json {
                    println!("wrote {}", png.display());
                }
            }
        }
        Command::Plan { site, stones, seed, max_results, png, robot_pose, rerun } => {
            let req = pb::PlanDepositionRequest {
                site_id: site.clone(),
                stone_ids: stones,
                overrides: None,
                seed,
                max_results,
                expected_structure_version: None,
                robot_pose,
                include_candidates: rerun.is_some(),
            };
            let plan = c.plan_deposition(req).await.map_err(status_error)?.into_inner();
            if cli.json {
                print_json(&plan)?
            } else {
                show_plan(&plan);
            }
            if let Some(png) = png {
                let gap = c
                    .get_mars_gap(pb::GetMarsGapRequest { site_id: site.clone(), structure_version: Some(plan.structure_version), overrides: None })
                    .await
                    .map_err(status_error)?
                    .into_inner();
                let st = c.get_structure(pb::GetStructureRequest { site_id: site, version: Some(plan.structure_version) }).await.map_err(status_error)?.into_inner();
                let hm = st.height_map.context("structure without height map")?;
                render::site_picture(&png, &hm, &render::Overlays { gap: Some(&gap), poses: &plan.poses, ..Default::default() })?;
                if !cli.json {
                    println!("wrote {}", png.display());
                }
            }
            if let Some(path) = rerun {
                record_plan(&mut c, &plan, &path).await?;
                if !cli.json {
                    println!("wrote {} ({} candidates)", path.display(), plan.candidates.len());
                }
            }
        }
        Command::Placement(PlacementCmd::Report { site, plan, rank, outcome, heights, observed, request_id }) => {
            let p = c.get_plan(pb::GetPlanRequest { plan_id: plan.clone() }).await.map_err(status_error)?.into_inner();
            anyhow::ensure!(p.site_id == site, "plan {plan} is for site {}, not {site}", p.site_id);
            let pose = p.poses.iter().find(|r| r.rank == rank).with_context(|| format!("plan {plan} has no pose of rank {rank} ({} ranked)", p.poses.len()))?;
            let intended = pose.rest_pose.context("the plan's pose has no rest pose")?;
            let structure = match heights {
                Some(path) => {
                    let s = c.get_site(pb::GetSiteRequest { site_id: site.clone() }).await.map_err(status_error)?.into_inner();
                    Some(files::read_npy_height_map(&path, s.cell, (s.origin_x, s.origin_y))?)
                }
                None => None,
            };
            let observed = observed.map(|at| pb::Pose { position: Some(at), orientation: intended.orientation });
            let req = pb::ReportPlacementRequest {
                site_id: site,
                stone_id: p.stone_id.clone(),
                plan_id: p.id.clone(),
                outcome: pb::PlacementOutcome::from(outcome) as i32,
                intended: Some(intended),
                observed,
                structure,
                expected_structure_version: Some(p.structure_version),
                request_id: request_id.unwrap_or_else(|| format!("cli/{}/{rank}", p.id)),
            };
            let r = c.report_placement(req).await.map_err(status_error)?.into_inner();
            if cli.json { print_json(&r)? } else { show_placement(&r) }
        }
        Command::Placement(PlacementCmd::List { site }) => {
            let all = cairn_client::construct::placements(&mut c, &site).await.map_err(status_or_other)?;
            print_all(cli.json, &all, show_placement, "placement")?;
        }
        Command::Placement(PlacementCmd::Noise { site }) => {
            let e = c.estimate_placement_noise(pb::EstimatePlacementNoiseRequest { site_id: site }).await.map_err(status_error)?.into_inner();
            if cli.json {
                print_json(&e)?;
            } else {
                show_noise(&e);
            }
        }
        Command::Stone(StoneCmd::List { site, unplaced }) => {
            let all = cairn_client::list_stones(&mut c, &site, unplaced).await.map_err(status_or_other)?;
            print_all(cli.json, &all, show_stone, "stone")?;
        }
    }
    Ok(())
}

/// `cairn plan --rerun`: fetches the site, the structure and MARS gap the
/// plan was made on and its stone, and writes the recording.
#[cfg(feature = "rerun")]
async fn record_plan(c: &mut cairn_proto::v1::planner_client::PlannerClient<cairn_client::Conn>, plan: &pb::DepositionPlan, path: &std::path::Path) -> anyhow::Result<()> {
    let (site_id, version) = (plan.site_id.clone(), Some(plan.structure_version));
    let site = c.get_site(pb::GetSiteRequest { site_id: site_id.clone() }).await.map_err(status_error)?.into_inner();
    let st = c.get_structure(pb::GetStructureRequest { site_id: site_id.clone(), version }).await.map_err(status_error)?.into_inner();
    let gap = c.get_mars_gap(pb::GetMarsGapRequest { site_id, structure_version: version, overrides: None }).await.map_err(status_error)?.into_inner();
    let stone = match plan.stone_id.as_str() {
        "" => None,
        id => Some(c.get_stone(pb::GetStoneRequest { stone_id: id.to_string(), summary_only: false }).await.map_err(status_error)?.into_inner()),
    };
    let hm = st.height_map.context("structure without height map")?;
    cairn_client::recording::save_plan(path, &site, &hm, &gap, stone.as_ref(), plan)
}

/// Without the `rerun` feature `main` refuses `--rerun` before any RPC.
#[cfg(not(feature = "rerun"))]
async fn record_plan(_: &mut cairn_proto::v1::planner_client::PlannerClient<cairn_client::Conn>, _: &pb::DepositionPlan, _: &std::path::Path) -> anyhow::Result<()> {
    Err(cairn_client::without_rerun("cairn", "cairn-client"))
}

async fn loadtest(connection: &cairn_client::Connection, a: &LoadtestArgs, json: bool) -> anyhow::Result<()> {
    use cairn_client::loadtest;
    let spec = loadtest::LoadSpec {
        connection: connection.clone(),
        clients: a.clients,
        duration: a.duration,
        rate: a.rate,
        mix: a.mix.clone(),
        site: a.site.clone(),
        timeout: a.timeout,
        seed: a.seed,
        probe: (!a.probe.is_zero()).then_some(a.probe),
        name: a.name.clone().unwrap_or_else(|| format!("loadtest-{}", std::process::id())),
    };
    let bar = if json { indicatif::ProgressBar::hidden() } else { indicatif::ProgressBar::new_spinner() };
    bar.set_style(indicatif::ProgressStyle::with_template("{spinner} {elapsed} {msg}").unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()));
    let total = a.duration.as_secs_f64();
    let t0 = std::time::Instant::now();
    let progress = |n: u64| {
        bar.set_message(format!("{n} answers, {:.0} of {total:.0} s", t0.elapsed().as_secs_f64().min(total)));
        bar.tick();
    };
    let report = loadtest::run(&spec, &progress).await.map_err(status_or_other)?;
    bar.finish_and_clear();
    if json { print_json(&report)? } else { print!("{}", loadtest::text(&report)) }
    if let Some(png) = &a.png {
        loadtest::picture(png, &report)?;
        if !json {
            println!("wrote {}", png.display());
        }
    }
    Ok(())
}
