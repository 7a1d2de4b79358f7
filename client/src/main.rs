//! `cairn`: the command-line client of the Cairn planner.

use anyhow::Context;
use cairn_client::files;
use cairn_proto::v1 as pb;
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "cairn", version, about = "Client of the Cairn ramp-building planner")]
struct Cli {
    /// Server address.
    #[arg(long, global = true, env = "CAIRN_SERVER", default_value = cairn_client::DEFAULT_SERVER)]
    server: String,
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
    /// Robot start pose x,y[,yaw].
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

#[derive(Subcommand)]
enum StoneCmd {
    /// Register a stone from a full mesh (OBJ or PLY).
    Add {
        /// Site id.
        site: String,
        /// Mesh file, .obj or .ply.
        #[arg(long)]
        mesh: PathBuf,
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

fn parse_rect(s: &str) -> Result<[f64; 4], String> {
    let v = parse_floats(s, &[4])?;
    Ok([v[0], v[1], v[2], v[3]])
}

fn print_json<T: serde::Serialize>(v: &T) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string_pretty(v)?);
    Ok(())
}

fn show_site(s: &pb::Site) {
    println!("site {}  '{}'", s.id, s.name);
    println!("  grid        {} x {} cells of {} m, origin ({}, {})", s.nx, s.ny, s.cell, s.origin_x, s.origin_y);
    if let Some(p) = &s.start {
        println!("  start       ({:.3}, {:.3}) yaw {:.3}", p.x, p.y, p.yaw);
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

fn status_error(e: tonic::Status) -> anyhow::Error {
    anyhow::anyhow!("{:?}: {}", e.code(), e.message())
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let mut c = cairn_client::connect(&cli.server).await?;
    match cli.command {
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
            let mut token = String::new();
            let mut all = Vec::new();
            loop {
                let r = c.list_sites(pb::ListSitesRequest { page_size, page_token: token }).await.map_err(status_error)?.into_inner();
                all.extend(r.sites);
                if r.next_page_token.is_empty() {
                    break;
                }
                token = r.next_page_token;
            }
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
                println!("site {} version {} ({cause}): {} x {} cells, heights {lo:.4} .. {hi:.4} m", st.site_id, st.version, hm.nx, hm.ny);
                if let Some(path) = out {
                    println!("wrote {}", path.display());
                }
            }
        }
        Command::Stone(StoneCmd::Add { site, mesh, scale, density, name }) => {
            let file = files::read_mesh_file(&mesh, scale)?;
            let name = if name.is_empty() { mesh.file_stem().and_then(|s| s.to_str()).unwrap_or_default().to_string() } else { name };
            let req = pb::RegisterStoneRequest {
                site_id: site,
                name,
                shape: Some(pb::register_stone_request::Shape::MeshFile(file)),
                density,
                seed: 0,
                mesh_samples: None,
            };
            let s = c.register_stone(req).await.map_err(status_error)?.into_inner();
            if cli.json { print_json(&s)? } else { show_stone(&s) }
        }
        Command::Stone(StoneCmd::List { site, unplaced }) => {
            let mut token = String::new();
            let mut all = Vec::new();
            loop {
                let req = pb::ListStonesRequest { site_id: site.clone(), page_size: 500, page_token: token, unplaced_only: unplaced, include_meshes: false };
                let r = c.list_stones(req).await.map_err(status_error)?.into_inner();
                all.extend(r.stones);
                if r.next_page_token.is_empty() {
                    break;
                }
                token = r.next_page_token;
            }
            if cli.json {
                print_json(&all)?
            } else {
                for s in &all {
                    show_stone(s);
                }
                println!("{} stone(s)", all.len());
            }
        }
    }
    Ok(())
}
