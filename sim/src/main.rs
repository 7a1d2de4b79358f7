//! `cairn-sim`: the simulated robot building ramps (`demo`,
//! `experiments`) and the virtual stone scanner (`scan`).

#![warn(missing_docs)]

use anyhow::Context;
use cairn_client::construct::Budget;
use cairn_sim::EmbeddedServer;
use cairn_sim::experiment::{self, DocMeta, Outcome, Progress, Spec};
use cairn_sim::terrain::Kind;
use clap::{Args, Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::Duration;

#[derive(Parser)]
#[command(name = "cairn-sim", version, about = "The simulated robot of the Cairn ramp-building planner")]
struct Cli {
    /// The server (`demo` and `experiments` start an embedded server when
    /// --server is not given) and its TLS and token settings.
    #[command(flatten)]
    connection: cairn_client::Connection,
    /// Print the result as JSON, for scripts (`scan`).
    #[arg(long, global = true)]
    json: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The main job: a simulated robot builds a ramp (experiment 1 by
    /// default) with an embedded server on cairn.db, and writes a report.
    Demo(DemoArgs),
    /// Runs the paper's five experiment kinds and writes docs/EXPERIMENTS.md.
    Experiments(ExperimentsArgs),
    /// A virtual scan of a mesh (the paper's overhead camera, 1.5 m away,
    /// 30 deg from the vertical) to a PLY point cloud.
    Scan(ScanArgs),
}

/// Options of `cairn-sim scan`.
#[derive(Args)]
struct ScanArgs {
    /// Mesh file, .obj or .ply.
    #[arg(long)]
    mesh: PathBuf,
    /// Scale the mesh so its longest principal extent is this many
    /// metres (default the paper's mean stone, 0.03628).
    #[arg(long, default_value_t = cairn_core::model::PAPER_MEAN_STONE_EXTENTS[0])]
    length: f64,
    /// Range noise sigma, metres.
    #[arg(long, default_value_t = 0.001)]
    noise: f64,
    /// Camera azimuth, degrees from +x.
    #[arg(long, default_value_t = 0.0)]
    azimuth: f64,
    /// Noise seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output PLY file.
    #[arg(long)]
    out: PathBuf,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Demo(a) => demo(cli.connection, a).await,
        Command::Experiments(a) => {
            let line = std::iter::once("cairn-sim".to_string()).chain(std::env::args().skip(1).map(|a| shell_word(&a))).collect::<Vec<_>>().join(" ");
            experiments(cli.connection, a, line).await
        }
        Command::Scan(a) => virtual_scan(&a, cli.json),
    }
}

/// `cairn-sim scan`: a virtual scan of a mesh at rest on the ground.
fn virtual_scan(a: &ScanArgs, json: bool) -> anyhow::Result<()> {
    use cairn_core::stone::{real, scanner};
    let (mesh, out) = (&a.mesh, &a.out);
    let m = real::load_scaled(mesh, a.length).map_err(|e| anyhow::anyhow!("{e}"))?;
    let ext = m.extents();
    let target = nalgebra::Point3::new(0.0, 0.0, ext.z * 0.5);
    let camera = scanner::Camera::paper(target, a.azimuth.to_radians());
    let scan = scanner::scan(&m, &camera, a.noise, a.seed);
    std::fs::write(out, cairn_core::geom::mesh_io::write_ply_points(&scan.points)).with_context(|| format!("writing {}", out.display()))?;
    let o = camera.position;
    if json {
        println!("{}", serde_json::to_string_pretty(&serde_json::json!({ "points": scan.points.len(), "out": out, "sensor_origin": [o.x, o.y, o.z], "extents": [ext.x, ext.y, ext.z] }))?);
    } else {
        println!("{} points from a {:.1} x {:.1} x {:.1} mm stone -> {}", scan.points.len(), ext.x * 1e3, ext.y * 1e3, ext.z * 1e3, out.display());
        println!("register it with: cairn stone add SITE --scan {} --sensor {:.3},{:.3},{:.3}", out.display(), o.x, o.y, o.z);
    }
    Ok(())
}

/// Options of `cairn-sim demo`.
#[derive(Args)]
struct DemoArgs {
    /// Experiment kind, 1 to 5 (paper Table I).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=5))]
    experiment: u32,
    /// Seed of the terrain, the quarry and the robot's noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Report folder (summary.md and PNGs). A rerun with the same folder,
    /// server and site name carries on where a stopped run left off.
    #[arg(long, default_value = "cairn-demo")]
    out: PathBuf,
    /// SQLite file of the embedded server (used when --server is not given).
    #[arg(long, default_value = "cairn.db")]
    database: PathBuf,
    /// Folder of stone meshes for the quarry (default: the shipped stones).
    #[arg(long)]
    stones: Option<PathBuf>,
    /// Most placement attempts.
    #[arg(long, default_value_t = 200)]
    max_steps: u32,
    /// Start afresh: forget a saved run in the report folder.
    #[arg(long)]
    fresh: bool,
    /// Small test scenario: a 0.6 x 0.3 m map with a platform this high
    /// (m) instead of an experiment terrain.
    #[arg(long)]
    small: Option<f64>,
    /// Stone size relative to the paper's stones.
    #[arg(long, default_value_t = 1.0)]
    stone_scale: f64,
    /// Site name (default from the experiment and the seed).
    #[arg(long)]
    site_name: Option<String>,
    /// Skip the picture of every placement.
    #[arg(long)]
    no_step_pictures: bool,
    /// Also drive the final path in physics, the rover a rigid body on the
    /// pile (no suspension yet: harsher than the planner's robot).
    #[arg(long)]
    physics_drive: bool,
    /// Diagnosis only: give the robot part of the truth, to measure what
    /// not knowing it costs (`map`: every structure scan is the true
    /// surface; `shapes`: stones registered from their true meshes).
    /// Repeatable. The summary says so; the experiments never do it.
    #[arg(long, value_enum)]
    ablate: Vec<Ablate>,
    /// The site's `search.placed_move_tolerance`, m (default 0: placed
    /// stones are part of the frozen map, as in the paper; 0.01: they are
    /// bodies in the planner's world, and a candidate that moves one
    /// further than that is rejected), to compare the two.
    #[arg(long, value_name = "M")]
    placed_move_tolerance: Option<f64>,
    /// The site's `filter.refine_poses` (default: the server's, 0, off):
    /// how many of level 5's best poses its fine pass simulates again at
    /// 0.01 s steps (4 to turn it on), to compare the two.
    #[arg(long, value_name = "N")]
    refine_poses: Option<u32>,
    /// The site's `filter.max_settle_drop`, m (default: the sim sites'
    /// 0.015, `experiment::MAX_SETTLE_DROP`; 1 is off, as in the paper):
    /// valid poses whose stone falls further from the release to its rest
    /// are dropped, to compare settings.
    #[arg(long, value_name = "M")]
    max_settle_drop: Option<f64>,
    /// The site's `filter.dyn_samples` (default: the sim sites' 4): the
    /// release-noise samples level 5 draws per pose, to compare settings.
    #[arg(long, value_name = "N")]
    dyn_samples: Option<u32>,
    /// The site's `filter.accept_success` (default: the sim sites' 0.65,
    /// `experiment::ACCEPT_SUCCESS`): the level-5 success probability a
    /// stone's best pose is taken at without searching the next stones.
    #[arg(long, value_name = "P")]
    accept_success: Option<f64>,
    /// The site's `search.rolling_resistance`, m (default: the server's,
    /// 0.001): the planner's rolling resistance, to compare settings.
    #[arg(long, value_name = "M")]
    rolling_resistance: Option<f64>,
    /// The simulated world's rolling resistance, m (default 0.001, the
    /// planner's; 0: the world before issue 17), to compare worlds.
    #[arg(long, value_name = "M")]
    world_rolling_resistance: Option<f64>,
    /// The site's `search.tunnel_catches` (default: the server's, 0, off):
    /// how often one simulation of the planner catches a stone that passed
    /// through the terrain in a step (8 to turn it on), to compare.
    #[arg(long, value_name = "N")]
    tunnel_catches: Option<u32>,
    /// The site's `search.compound_parts` (default: the server's, 0, off):
    /// the convex parts the planner asks of a concave stone's
    /// decomposition (8 to turn it on; 0: every stone simulated as its
    /// hull), to compare.
    #[arg(long, value_name = "N")]
    compound_parts: Option<u32>,
    /// Write a Rerun recording of the build to this file (.rrd): the site
    /// and its terrain at every structure version, every MARS gap, plan
    /// (with its candidates), stone and placement (docs/VISUALIZE.md).
    /// Needs a cairn-sim built with `--features rerun`.
    #[arg(long, value_name = "FILE.rrd")]
    rerun: Option<PathBuf>,
}

/// What `--ablate` gives away.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Ablate {
    /// Every structure scan is the true surface.
    Map,
    /// Every stone registered from its true mesh.
    Shapes,
}

/// Options of `cairn-sim experiments`.
#[derive(Args)]
struct ExperimentsArgs {
    /// Runs of each kind (seeds 1..=N).
    #[arg(long, default_value_t = 1)]
    runs: u32,
    /// Only these kinds (repeat the flag), default all five; run in
    /// ascending order.
    #[arg(long = "kind")]
    kinds: Vec<u32>,
    /// Where the doc goes (the run table, the medians per kind, the
    /// paper's Table I, the goals).
    #[arg(long, default_value = "docs/EXPERIMENTS.md")]
    out: PathBuf,
    /// Report folders of the runs.
    #[arg(long, default_value = "target/experiments")]
    reports: PathBuf,
    /// SQLite file of the embedded server (used when --server is not given).
    #[arg(long, default_value = "target/experiments/experiments.db")]
    database: PathBuf,
    /// Folder of stone meshes for the quarry (default: the shipped stones).
    #[arg(long)]
    stones: Option<PathBuf>,
    /// Most placement attempts per run.
    #[arg(long, default_value_t = 200)]
    max_steps: u32,
    /// Carry on an interrupted run of the same command: a run whose
    /// report folder holds a finished outcome made by this same clean
    /// commit (same kind, seed, step budget and quarry) is read back
    /// instead of run again.
    #[arg(long)]
    reuse: bool,
}

struct Server {
    addr: String,
    connection: cairn_client::Connection,
    embedded: Option<EmbeddedServer>,
}

async fn server(connection: cairn_client::Connection, database: &Path) -> anyhow::Result<Server> {
    match connection.server {
        Some(_) => Ok(Server { addr: connection.address(), connection, embedded: None }),
        None => {
            if let Some(dir) = database.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)?;
            }
            let e = EmbeddedServer::start(database.to_path_buf()).await?;
            Ok(Server { addr: e.addr.clone(), connection: cairn_client::Connection::new(e.addr.clone()), embedded: Some(e) })
        }
    }
}

fn bar(label: &str) -> ProgressBar {
    let pb = ProgressBar::new(1000);
    pb.set_style(
        ProgressStyle::with_template("{prefix} [{elapsed_precise}] {bar:30} {percent:>3}% of the gap  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb.set_prefix(label.to_string());
    pb.enable_steady_tick(Duration::from_millis(500));
    pb
}

fn update(pb: &ProgressBar, p: &Progress) {
    let filled = if p.initial_gap_litres > 0.0 { (1.0 - p.gap_litres / p.initial_gap_litres).clamp(0.0, 1.0) } else { 1.0 };
    pb.set_position((filled * 1000.0) as u64);
    pb.set_message(format!("{} steps, last plan {:.1} s, {}", p.steps, p.last_plan_ms / 1e3, p.message));
}

/// `cairn-sim demo`.
async fn demo(addr: cairn_client::Connection, a: DemoArgs) -> anyhow::Result<()> {
    if a.rerun.is_some() && !cairn_client::RERUN {
        return Err(cairn_client::without_rerun("cairn-sim", "cairn-sim"));
    }
    let kind = Kind::from_number(a.experiment).ok_or_else(|| anyhow::anyhow!("--experiment must be 1 to 5"))?;
    let mut spec = Spec::experiment(kind, a.seed);
    if let Some(h) = a.small {
        anyhow::ensure!(h > 0.0 && h <= 0.1, "--small must be a platform height in (0, 0.1] m, got {h}");
        spec.terrain = cairn_sim::terrain::small(h);
        spec.site_name = format!("small-{:.0}mm-seed-{}", h * 1e3, a.seed);
    }
    if let Some(n) = a.site_name {
        spec.site_name = n;
    }
    spec.sim.quarry_dir = a.stones;
    anyhow::ensure!(a.stone_scale > 0.2 && a.stone_scale <= 2.0, "--stone-scale must be in (0.2, 2], got {}", a.stone_scale);
    spec.sim.stone_scale = a.stone_scale;
    spec.budget = Budget { max_steps: a.max_steps, include_candidates: a.rerun.is_some(), ..spec.budget };
    spec.report_dir = Some(a.out.clone());
    spec.placement_pictures = !a.no_step_pictures;
    spec.sim.physics_drive = a.physics_drive;
    spec.sim.ablation = cairn_sim::Ablation { true_map: a.ablate.contains(&Ablate::Map), true_shapes: a.ablate.contains(&Ablate::Shapes) };
    if let Some(t) = a.placed_move_tolerance {
        anyhow::ensure!((0.0..=0.1).contains(&t), "--placed-move-tolerance must be in [0, 0.1] m, got {t}");
        spec.parameters.search.get_or_insert_default().placed_move_tolerance = Some(t);
    }
    if let Some(n) = a.refine_poses {
        anyhow::ensure!(n <= 64, "--refine-poses must be in [0, 64], got {n}");
        spec.parameters.filter.get_or_insert_default().refine_poses = Some(n);
    }
    if let Some(d) = a.max_settle_drop {
        anyhow::ensure!((0.0..=1.0).contains(&d), "--max-settle-drop must be in [0, 1] m, got {d}");
        spec.parameters.filter.get_or_insert_default().max_settle_drop = Some(d);
    }
    if let Some(n) = a.dyn_samples {
        anyhow::ensure!((1..=1024).contains(&n), "--dyn-samples must be in [1, 1024], got {n}");
        spec.parameters.filter.get_or_insert_default().dyn_samples = Some(n);
    }
    if let Some(p) = a.accept_success {
        anyhow::ensure!((0.0..=1.0).contains(&p), "--accept-success must be in [0, 1], got {p}");
        spec.parameters.filter.get_or_insert_default().accept_success = Some(p);
    }
    if let Some(r) = a.rolling_resistance {
        anyhow::ensure!((0.0..=0.05).contains(&r), "--rolling-resistance must be in [0, 0.05] m, got {r}");
        spec.parameters.search.get_or_insert_default().rolling_resistance = Some(r);
    }
    if let Some(r) = a.world_rolling_resistance {
        anyhow::ensure!((0.0..=0.05).contains(&r), "--world-rolling-resistance must be in [0, 0.05] m, got {r}");
        spec.sim.rolling_resistance = r;
    }
    if let Some(n) = a.tunnel_catches {
        anyhow::ensure!(n <= 64, "--tunnel-catches must be in [0, 64], got {n}");
        spec.parameters.search.get_or_insert_default().tunnel_catches = Some(n);
    }
    if let Some(n) = a.compound_parts {
        anyhow::ensure!(n <= 64, "--compound-parts must be in [0, 64], got {n}");
        spec.parameters.search.get_or_insert_default().compound_parts = Some(n);
    }
    if a.fresh {
        let _ = std::fs::remove_file(a.out.join("robot-state.json"));
    }
    let srv = server(addr, &a.database).await?;
    let mut c = srv.connection.connect().await?;
    let what = if a.small.is_some() { "the small test scenario".to_string() } else { format!("experiment {} ({})", kind.number(), kind.describe()) };
    println!(
        "Cairn demo: {what}, target {:.0} cm, server {}{}",
        spec.terrain.target_height * 100.0,
        srv.addr,
        if srv.embedded.is_some() { format!(" (embedded, {})", a.database.display()) } else { String::new() }
    );
    let recorder = Recorder::start(a.rerun.as_deref(), &c)?;
    let pb = bar(&format!("experiment {}", kind.number()));
    let result = experiment::run_observed(&mut c, &spec, &mut |p| update(&pb, p), &mut |e| recorder.observe(e)).await;
    pb.finish_and_clear();
    let recorded = recorder.finish().await;
    if let Some(e) = srv.embedded {
        e.stop().await?;
    }
    let o = result?;
    println!("{}", one_line(&o));
    if let Some(why) = &o.drive_failure {
        println!("the drive failed on the true surface: {why}");
    }
    println!("report: {}", a.out.join("summary.md").display());
    if let Some(line) = recorded? {
        println!("{line}");
    }
    Ok(())
}

/// `demo --rerun`: the recorder of the build, or nothing.
struct Recorder {
    #[cfg(feature = "rerun")]
    inner: Option<(cairn_client::recording::BuildRecorder, PathBuf)>,
}

type Client = cairn_proto::v1::planner_client::PlannerClient<cairn_client::Conn>;

#[cfg(feature = "rerun")]
impl Recorder {
    /// Starts recording to `path`, if given.
    fn start(path: Option<&Path>, c: &Client) -> anyhow::Result<Self> {
        let inner = match path {
            Some(p) => Some((cairn_client::recording::BuildRecorder::start(c.clone(), p)?, p.to_path_buf())),
            None => None,
        };
        Ok(Self { inner })
    }

    fn observe(&self, event: &cairn_client::construct::Event) {
        if let Some((r, _)) = &self.inner {
            r.observe(event);
        }
    }

    /// Writes the recording out; a line on what it holds.
    async fn finish(self) -> anyhow::Result<Option<String>> {
        let Some((r, path)) = self.inner else { return Ok(None) };
        let n = r.finish().await.with_context(|| format!("the Rerun recording {} stopped early (what came before is in it)", path.display()))?;
        Ok(Some(format!(
            "recording: {} ({} structure versions, {} plans, {} stones, {} placements)",
            path.display(),
            n.versions,
            n.plans,
            n.stones,
            n.placements
        )))
    }
}

/// Without the `rerun` feature: nothing to record (`demo` has refused
/// `--rerun`).
#[cfg(not(feature = "rerun"))]
impl Recorder {
    fn start(path: Option<&Path>, _: &Client) -> anyhow::Result<Self> {
        match path {
            Some(_) => Err(cairn_client::without_rerun("cairn-sim", "cairn-sim")),
            None => Ok(Self {}),
        }
    }

    fn observe(&self, _: &cairn_client::construct::Event) {}

    async fn finish(self) -> anyhow::Result<Option<String>> {
        Ok(None)
    }
}

fn one_line(o: &Outcome) -> String {
    format!(
        "experiment {} seed {}: {} ({}); {} depositions, {:.3} kg, {} failed pickups, {} failed depositions; lower bound {:.1} stones (ratio {:.2}); median plan {:.1} s; {:.0} s",
        o.experiment,
        o.seed,
        if o.goal_reached { "goal reached" } else { "goal NOT reached" },
        o.stop,
        o.depositions,
        o.total_weight,
        o.failed_pickups,
        o.failed_depositions,
        o.stone_lower_bound,
        o.ratio(),
        o.plan_ms_median / 1e3,
        o.wall_s
    )
}

/// `cairn-sim experiments`.
async fn experiments(addr: cairn_client::Connection, a: ExperimentsArgs, command_line: String) -> anyhow::Result<()> {
    let kinds: Vec<Kind> = if a.kinds.is_empty() {
        Kind::ALL.to_vec()
    } else {
        let mut numbers = a.kinds.clone();
        numbers.sort_unstable();
        numbers.dedup();
        numbers.iter().map(|&n| Kind::from_number(n).ok_or_else(|| anyhow::anyhow!("--kind must be 1 to 5, got {n}"))).collect::<anyhow::Result<_>>()?
    };
    anyhow::ensure!(a.runs >= 1, "--runs must be at least 1");
    let started = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs() as i64);
    let srv = server(addr, &a.database).await?;
    let server_words = match &srv.embedded {
        Some(_) => format!("embedded, on {}", a.database.display()),
        None => format!("{} (--server or CAIRN_SERVER)", srv.addr),
    };
    let mut c = srv.connection.connect().await?;
    let mut outcomes = Vec::new();
    for kind in &kinds {
        for seed in 1..=a.runs as u64 {
            let mut spec = Spec::experiment(*kind, seed);
            spec.sim.quarry_dir = a.stones.clone();
            spec.budget = Budget { max_steps: a.max_steps, ..spec.budget };
            let dir = a.reports.join(format!("experiment-{}-seed-{seed}", kind.number()));
            if a.reuse
                && let Some(o) = experiment::finished_run(&dir, &spec)
            {
                println!("{} (reused from {})", one_line(&o), dir.join("outcome.json").display());
                outcomes.push(o);
                continue;
            }
            let _ = std::fs::remove_file(dir.join("robot-state.json"));
            spec.report_dir = Some(dir);
            let pb = bar(&format!("experiment {} seed {seed}", kind.number()));
            let o = experiment::run(&mut c, &spec, &mut |p| update(&pb, p)).await;
            pb.finish_and_clear();
            let o = o?;
            println!("{}", one_line(&o));
            outcomes.push(o);
        }
    }
    if let Some(e) = srv.embedded {
        e.stop().await?;
    }
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let (cores, machine) = machine();
    let meta = DocMeta {
        command: command_line,
        commit: env!("CAIRN_GIT_COMMIT").to_string(),
        profile: if cfg!(debug_assertions) { "dev" } else { "release" }.to_string(),
        cores,
        machine,
        date: experiment::utc_datetime(started),
        wall_s: outcomes.iter().map(|o| o.wall_s).sum(),
        runs: a.runs,
        max_steps: a.max_steps,
        server: server_words,
    };
    std::fs::write(&a.out, experiment::experiments_doc(&outcomes, &meta)).with_context(|| format!("writing {}", a.out.display()))?;
    // The reliability diagram the doc links, beside it in images/.
    let images = a.out.parent().unwrap_or(std::path::Path::new(".")).join("images");
    std::fs::create_dir_all(&images)?;
    experiment::reliability_picture(&images.join("reliability.png"), &experiment::calibration(outcomes.iter().flat_map(|o| &o.steps)))?;
    println!("{}", experiment::Overall::of(&outcomes).line());
    println!("wrote {}", a.out.display());
    Ok(())
}

/// An argument as a shell would need it: single-quoted when it holds
/// anything but plain characters.
fn shell_word(a: &str) -> String {
    if !a.is_empty() && a.chars().all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c)) {
        a.to_string()
    } else {
        format!("'{}'", a.replace('\'', "'\\''"))
    }
}

/// The cores this process may use, and the processor and system in words.
fn machine() -> (usize, String) {
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| t.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split_once(':')).map(|(_, v)| v.trim().to_string()))
        .unwrap_or_else(|| "processor unknown".to_string());
    (cores, format!("{cpu}; {} {}", std::env::consts::OS, std::env::consts::ARCH))
}
