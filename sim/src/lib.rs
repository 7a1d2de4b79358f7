//! Cairn's simulated robot and its world: ground truth that the server
//! never sees directly, a robot that works in it for the construction loop
//! of `cairn_client::construct`, and the server embedded for the demo. The
//! `cairn-sim` binary runs it (`demo`, `experiments`, `scan`).
//!
//! - [`terrain`]: the initial terrains of the paper's five experiments.
//! - [`quarry`]: real stone meshes scaled to the paper's stones.
//! - [`world`]: the true physics, every placed stone a dynamic body.
//! - [`SimRobot`]: the virtual scanners (partial clouds of quarry stones,
//!   noisy height maps of the structure), the gripper (pickups that fail
//!   more often for large and elongated stones, releases with position and
//!   orientation noise) and the drive (the path checked on the true
//!   surface).
//! - [`experiment`]: one experiment end to end, with its report.
//! - [`EmbeddedServer`]: the server library on a local port.
//!
//! Frames. A quarry stone's mesh lies in the frame of its quarry spot,
//! which is also the frame of its scan; the server's body frame for the
//! stone is that frame shifted to the estimated centre of mass `c` (the
//! registered stone's `center_of_mass`). A planned pose P (body to world)
//! therefore puts the true mesh at `P * translation(-c)`.

#![warn(missing_docs)]

pub mod experiment;
pub mod quarry;
pub mod terrain;
pub mod world;

use anyhow::{Context, Result};
use cairn_client::construct::{Deposition, Pickup, Placement, QuarryStone, Robot};
use cairn_core::geom::HeightMap;
use cairn_core::model::{DEFAULT_DENSITY, Pose2D, RobotModel};
use cairn_core::filter::noisy_stand_and_release;
use cairn_core::nav::{PoseChecker, PoseFailure, wheel_step};
use cairn_core::params::PlacementNoise;
use cairn_core::stone::scanner;
use cairn_proto::domain::{isometry_from_pb, isometry_to_pb};
use cairn_proto::v1 as pb;
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use quarry::{Quarry, TrueStone};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use terrain::Terrain;
use world::World;

/// The simulated robot's noise and quarry settings.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// Seed of every random draw (quarry, scanners, gripper).
    pub seed: u64,
    /// Folder of stone meshes; `None` for the shipped `data/stones`.
    pub quarry_dir: Option<PathBuf>,
    /// Unplaced stones kept in view in the quarry.
    pub visible: usize,
    /// Most stones the quarry supplies in all.
    pub max_stones: usize,
    /// Stone size relative to the paper's (1).
    pub stone_scale: f64,
    /// A stone in view for this many quarry scans without being picked is
    /// left behind for a fresh one.
    pub pass_over: u32,
    /// Height-map scanner noise sigma, m.
    pub structure_noise: f64,
    /// The height margin the robot plans its own drives with on its scans
    /// (the way back when the way it came is blocked), m; the sim sites
    /// store the same as the planner's `mars.nav_height_margin`
    /// ([`NAV_HEIGHT_MARGIN`]).
    pub nav_height_margin: f64,
    /// Stone scanner range noise sigma, m.
    pub stone_noise: f64,
    /// Gripper: release position noise sigma per horizontal axis, m.
    pub release_position_sigma: f64,
    /// Gripper: release height noise sigma, m (above the release pose the
    /// stone drops; below it the arm stops at contact).
    pub release_height_sigma: f64,
    /// Gripper: release orientation noise sigma, rad.
    pub release_rotation_sigma: f64,
    /// Robot: stand pose position error sigma per axis after a drive, m.
    pub stand_position_sigma: f64,
    /// Robot: stand pose heading error sigma after a drive, rad.
    pub stand_yaw_sigma: f64,
    /// A stone that comes to rest further than this from the predicted
    /// rest pose is a failed deposition, m.
    pub deposition_tolerance: f64,
    /// Drive the final path in physics as well: the rover as a rigid body
    /// on the true pile ([`World::drive`]), its weight on the stones, as
    /// the goal test. Off by default: the body has no suspension, so on
    /// twisted ground it rests on three wheels and its chassis dips, which
    /// is harsher than the robot the planner is told about (whose pose
    /// check averages the wheels as the paper's suspension does); a world
    /// harsher than the planner's model is as wrong as a kinder one.
    pub physics_drive: bool,
    /// The world's rolling resistance for the stones, as a lever arm, m
    /// ([`world::ROLLING_RESISTANCE`]; 0: the world before issue 17, only
    /// the angular damping).
    pub rolling_resistance: f64,
    /// Diagnosis only, off by default: parts of the robot's knowledge
    /// replaced by the truth, to measure what not knowing them costs.
    pub ablation: Ablation,
}

/// What an ablation gives the robot that it cannot have (`cairn-sim demo
/// --ablate`): a world kinder than the real one, for diagnosis only. The
/// experiments (docs/EXPERIMENTS.md) never use it, and a run with one says
/// so in its summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Ablation {
    /// Every structure scan is the true surface: no noise, nothing hidden
    /// from the camera.
    pub true_map: bool,
    /// Every quarry stone is registered from its true mesh instead of a
    /// partial scan.
    pub true_shapes: bool,
}

impl Ablation {
    /// What is given away, in words; empty for none.
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if self.true_map {
            parts.push("the true surface as every structure scan");
        }
        if self.true_shapes {
            parts.push("the true stone meshes instead of scans");
        }
        parts.join(", ")
    }
}

impl Default for SimConfig {
    /// 1 mm scanners (IV-A's sensor), 2 mm and 3 deg gripper noise, 3 mm
    /// and 0.6 deg of stand pose error after each drive, 24
    /// stones in view (the overhead camera sees a patch of the quarry),
    /// each left behind after 8 scans, 2000 in all; a deposition fails beyond 2 cm, about
    /// half a stone.
    fn default() -> Self {
        Self {
            seed: 1,
            quarry_dir: None,
            visible: 24,
            max_stones: 2000,
            pass_over: 8,
            stone_scale: 1.0,
            structure_noise: 0.001,
            nav_height_margin: NAV_HEIGHT_MARGIN,
            stone_noise: scanner::DEFAULT_NOISE_SIGMA_M,
            release_position_sigma: 0.002,
            release_height_sigma: 0.002,
            release_rotation_sigma: 3f64.to_radians(),
            stand_position_sigma: 0.003,
            stand_yaw_sigma: 0.01,
            deposition_tolerance: 0.02,
            physics_drive: false,
            rolling_resistance: world::ROLLING_RESISTANCE,
            ablation: Ablation::default(),
        }
    }
}

/// The height margin for navigation on a scan from the 1 mm structure
/// scanner, m: 3 sigma. Without it, paths planned on the scan met the true
/// surface 0.2 to 1.3 mm too high under the body (experiments 3 and 4 at
/// commit f2ec254 were stranded so).
pub const NAV_HEIGHT_MARGIN: f64 = 0.003;

/// How far from the site's start the robot may wait by the quarry, m: when
/// a stone comes to rest where the start footprint was, it stops within
/// this distance of the start instead (the quarry beside the start is
/// still within the arm's reach; a simplification: the quarry is not
/// modelled as a place). Beyond it, the robot is stranded.
pub const HOME_RADIUS: f64 = 0.06;

/// The probability that the gripper fails to pick up `stone`: 1 %, plus
/// 10 % per unit of length over the paper's mean (3.6 cm) and 5 % per unit
/// of elongation over 1.5, at most 50 %. (The paper saw 1 to 3 failed
/// pickups in 21 to 74 depositions with its largest-first stones.)
pub fn pickup_failure_probability(stone: &TrueStone) -> f64 {
    let length = stone.extents.x.max(stone.extents.y).max(stone.extents.z);
    let over = (length / cairn_core::model::PAPER_MEAN_STONE_EXTENTS[0] - 1.0).max(0.0);
    (0.01 + 0.1 * over + 0.05 * (stone.elongation() - 1.5).max(0.0)).min(0.5)
}

/// What the simulated robot counted.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct SimStats {
    /// Stones placed and at rest near their intended pose.
    pub placed: u32,
    /// Pickups that failed.
    pub failed_pickups: u32,
    /// Depositions that ended away from the intended pose or off the map.
    pub failed_depositions: u32,
    /// Mass of every stone deposited (placed or failed), kg.
    pub deposited_mass: f64,
    /// Placements that moved an earlier stone by more than 5 mm.
    pub disturbing_placements: u32,
    /// Distance from the predicted rest pose to where the stone came to
    /// rest, m, per deposition.
    pub deviations: Vec<f64>,
    /// Drives that did not arrive: to a stand pose (the stone went back to
    /// the quarry) or to the target.
    #[serde(default)]
    pub failed_drives: u32,
    /// Stones that moved more than 5 mm under the rover on its final
    /// drive to the target.
    #[serde(default)]
    pub moved_by_final_drive: u32,
}

/// A placed stone in the robot's saved state.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct SavedStone {
    handle: String,
    /// Mesh-frame pose: translation xyz then quaternion ijkw.
    pose: [f64; 7],
}

/// The robot's memory, saved after each acknowledged report so that a
/// killed client can carry on.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Saved {
    site_id: String,
    drawn: usize,
    step: u64,
    stones: Vec<SavedStone>,
    /// The stones in view, with the scans each has been in view for.
    in_quarry: Vec<(String, u32)>,
    stats: SimStats,
    /// The robot's last view of the structure (heights on the site grid).
    #[serde(default)]
    last_known: Option<Vec<f64>>,
    /// Why the robot cannot get back to its quarry, if it cannot.
    #[serde(default)]
    stranded: Option<String>,
    /// Where the robot waits by the quarry (x, y, yaw); unset: the start.
    #[serde(default)]
    home: Option<(f64, f64, f64)>,
}

/// The simulated robot.
///
/// Its world sits behind a mutex, and every [`Robot`] call does its work
/// (the rapier stepping of a placement, the ray casts of a rescan, the
/// drive check, the virtual stone scans, restoring a saved run) on
/// [`tokio::task::spawn_blocking`], never on a runtime worker. The loop
/// awaits each call before the next, so the random draws come in the same
/// order as on one thread.
pub struct SimRobot {
    state: Arc<Mutex<State>>,
}

/// The simulated robot's state: what each call works on.
struct State {
    cfg: SimConfig,
    terrain: Terrain,
    rover: RobotModel,
    quarry: Quarry,
    world: World,
    /// Every stone drawn, by handle.
    stones: HashMap<String, TrueStone>,
    /// Drawn and not deposited, in draw order.
    in_quarry: Vec<String>,
    held: Option<String>,
    /// Why the last drive failed.
    drive_failure: Option<String>,
    /// Where the last stone was let go (its body frame), for checks.
    last_release: Option<Isometry3<f64>>,
    /// Why the robot cannot get back to the quarry, if it cannot.
    stranded: Option<String>,
    /// Where the robot waits by the quarry between depositions: the
    /// site's start, or where it stopped within [`HOME_RADIUS`] of it
    /// when a stone came to rest where the start footprint was.
    home: Pose2D,
    /// The structure as the robot last saw it: what its camera cannot see
    /// keeps this height.
    last_known: HeightMap,
    /// Quarry scans each stone has been in view for.
    passed: HashMap<String, u32>,
    /// Each stone's partial scan, taken once: a stone in the quarry does not
    /// move, and its scan is seeded by its handle.
    scans: HashMap<String, QuarryStone>,
    stats: SimStats,
    rng: ChaCha8Rng,
    step: u64,
    state_file: Option<PathBuf>,
    site_id: String,
}

impl std::fmt::Debug for SimRobot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.state.try_lock() {
            Ok(s) => f.debug_struct("SimRobot").field("world", &s.world).field("stats", &s.stats).finish(),
            Err(_) => f.debug_struct("SimRobot").finish_non_exhaustive(),
        }
    }
}

fn iso_to_array(p: &Isometry3<f64>) -> [f64; 7] {
    let t = p.translation.vector;
    let q = p.rotation.coords;
    [t.x, t.y, t.z, q.x, q.y, q.z, q.w]
}

fn array_to_iso(a: &[f64; 7]) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(a[0], a[1], a[2]), UnitQuaternion::from_quaternion(Quaternion::new(a[6], a[3], a[4], a[5])))
}

/// The registered stone's centre of mass (its body frame's origin in the
/// scan frame).
fn centre(stone: &pb::Stone) -> Vector3<f64> {
    stone.center_of_mass.map(|c| Vector3::new(c.x, c.y, c.z)).unwrap_or_default()
}

/// The true world while the robot's state is locked.
struct WorldGuard<'a>(MutexGuard<'a, State>);

impl std::ops::Deref for WorldGuard<'_> {
    type Target = World;
    fn deref(&self) -> &World {
        &self.0.world
    }
}

impl SimRobot {
    /// A robot at the terrain's start with a quarry from `cfg`. Reads the
    /// quarry's meshes: from async code, call it on a blocking thread.
    pub fn new(terrain: Terrain, rover: RobotModel, cfg: SimConfig) -> Result<Self> {
        Ok(Self { state: Arc::new(Mutex::new(State::new(terrain, rover, cfg)?)) })
    }

    /// The state for a quick look (accessors); poisoned or not, it is only
    /// read.
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Runs `f` on the state on a blocking thread.
    async fn blocking<T: Send + 'static>(&self, f: impl FnOnce(&mut State) -> Result<T> + Send + 'static) -> Result<T> {
        let state = Arc::clone(&self.state);
        tokio::task::spawn_blocking(move || {
            let mut s = state.lock().map_err(|_| anyhow::anyhow!("the simulated robot's state is poisoned: an earlier call panicked"))?;
            f(&mut s)
        })
        .await
        .context("the simulated robot's call panicked")?
    }

    /// Saves the robot's state to `path` after every acknowledged report,
    /// for the site `site_id`; loads it first if it is there and for the
    /// same site (on a blocking thread: restoring replays the quarry and
    /// the world). Returns true when it loaded a state.
    pub async fn persist_to(&mut self, path: PathBuf, site_id: &str) -> Result<bool> {
        let site_id = site_id.to_string();
        self.blocking(move |s| s.persist_to(path, &site_id)).await
    }

    /// What the robot counted.
    pub fn stats(&self) -> SimStats {
        self.lock().stats.clone()
    }

    /// Why the last drive failed on the true surface, if it did.
    pub fn drive_failure(&self) -> Option<String> {
        self.lock().drive_failure.clone()
    }

    /// Where the gripper let the last stone go: the pose of its registered
    /// body frame (in the plan's terms), after the robot's and the
    /// gripper's errors and the arm stopping at contact.
    pub fn last_release(&self) -> Option<Isometry3<f64>> {
        self.lock().last_release
    }

    /// The terrain it started from.
    pub fn terrain(&self) -> Terrain {
        self.lock().terrain.clone()
    }

    /// The true world, the robot's state locked while the guard lives (do
    /// not hold it across an await).
    pub fn world(&self) -> impl std::ops::Deref<Target = World> + '_ {
        WorldGuard(self.lock())
    }

    /// The rover it drives.
    pub fn rover(&self) -> RobotModel {
        self.lock().rover.clone()
    }

    /// A true stone by handle.
    pub fn stone(&self, handle: &str) -> Option<TrueStone> {
        self.lock().stones.get(handle).cloned()
    }

    /// The true surface, no noise.
    pub fn true_surface(&self) -> HeightMap {
        self.lock().true_surface()
    }

    /// True when the robot can drive `path` on the true surface: every pose
    /// stands, no wheel faces a step over the limit between poses, and the
    /// last pose is over the target area.
    pub fn drivable(&self, path: &[Pose2D]) -> bool {
        self.why_not_drivable(path).is_none()
    }

    /// Why the robot cannot drive `path` on the true surface; `None` when
    /// it can.
    pub fn why_not_drivable(&self, path: &[Pose2D]) -> Option<String> {
        self.lock().why_not_drivable(path)
    }
}

impl State {
    fn new(terrain: Terrain, rover: RobotModel, cfg: SimConfig) -> Result<Self> {
        let quarry = match &cfg.quarry_dir {
            Some(d) => Quarry::open(d, cfg.seed)?,
            None => Quarry::shipped(cfg.seed)?,
        }
        .with_scale(cfg.stone_scale);
        let mut world = World::new(terrain.ground.clone());
        world.rolling_resistance = cfg.rolling_resistance;
        let last_known = world.ground().clone();
        let home = terrain.start;
        let rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x005E_ED0F_5100);
        Ok(Self {
            cfg,
            terrain,
            rover,
            quarry,
            world,
            stones: HashMap::new(),
            in_quarry: Vec::new(),
            held: None,
            drive_failure: None,
            last_release: None,
            stranded: None,
            home,
            last_known,
            passed: HashMap::new(),
            scans: HashMap::new(),
            stats: SimStats::default(),
            rng,
            step: 0,
            state_file: None,
            site_id: String::new(),
        })
    }

    fn persist_to(&mut self, path: PathBuf, site_id: &str) -> Result<bool> {
        self.site_id = site_id.to_string();
        let mut loaded = false;
        if path.exists() {
            let saved: Saved = serde_json::from_slice(&std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?)
                .with_context(|| format!("parsing {}", path.display()))?;
            if saved.site_id == site_id {
                self.restore(&saved)?;
                loaded = true;
            }
        }
        self.state_file = Some(path);
        Ok(loaded)
    }

    fn restore(&mut self, saved: &Saved) -> Result<()> {
        while self.quarry.drawn() < saved.drawn {
            self.draw();
        }
        for s in &saved.stones {
            let stone = self.stones.get(&s.handle).with_context(|| format!("saved stone {} is not in the quarry", s.handle))?.clone();
            self.in_quarry.retain(|h| *h != s.handle);
            self.world.insert_at_rest(&s.handle, &stone.mesh, DEFAULT_DENSITY, &array_to_iso(&s.pose));
        }
        self.in_quarry = saved.in_quarry.iter().map(|(h, _)| h.clone()).collect();
        self.passed = saved.in_quarry.iter().cloned().collect();
        self.stats = saved.stats.clone();
        self.stranded = saved.stranded.clone();
        self.home = saved.home.map_or(self.terrain.start, |(x, y, yaw)| Pose2D { x, y, yaw });
        self.step = saved.step;
        match &saved.last_known {
            Some(h) if h.len() == self.last_known.heights.len() => self.last_known.heights.clone_from(h),
            // An older state file: the robot looks again from scratch.
            _ => self.last_known = self.world.surface(),
        }
        self.rng = ChaCha8Rng::seed_from_u64(self.cfg.seed ^ saved.step.wrapping_mul(0x9E37_79B9));
        Ok(())
    }

    fn save(&self) -> Result<()> {
        let Some(path) = &self.state_file else { return Ok(()) };
        let stones = self
            .world
            .handles()
            .into_iter()
            .filter_map(|h| self.world.pose(&h).map(|p| SavedStone { handle: h, pose: iso_to_array(&p) }))
            .collect();
        let in_quarry = self.in_quarry.iter().map(|h| (h.clone(), self.passed.get(h).copied().unwrap_or(0))).collect();
        let saved = Saved {
            site_id: self.site_id.clone(),
            drawn: self.quarry.drawn(),
            step: self.step,
            stones,
            in_quarry,
            stats: self.stats.clone(),
            last_known: Some(self.last_known.heights.clone()),
            stranded: self.stranded.clone(),
            home: Some((self.home.x, self.home.y, self.home.yaw)),
        };
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, serde_json::to_vec_pretty(&saved)?)?;
        std::fs::rename(&tmp, path)?;
        Ok(())
    }

    fn draw(&mut self) -> Option<String> {
        if self.quarry.drawn() >= self.cfg.max_stones {
            return None;
        }
        let s = self.quarry.draw();
        let h = s.handle.clone();
        self.stones.insert(h.clone(), s);
        self.in_quarry.push(h.clone());
        Some(h)
    }

    /// The stone's partial scan (see [`Self::take_scan`]), taken the first
    /// time it is asked for.
    fn scan_stone(&mut self, handle: &str) -> QuarryStone {
        if let Some(s) = self.scans.get(handle) {
            return s.clone();
        }
        let s = self.take_scan(handle);
        self.scans.insert(handle.to_string(), s.clone());
        s
    }

    /// A partial scan of a quarry stone from the paper's overhead camera,
    /// from a side that depends on the stone.
    fn take_scan(&self, handle: &str) -> QuarryStone {
        let s = &self.stones[handle];
        if self.cfg.ablation.true_shapes {
            return QuarryStone { handle: handle.to_string(), shape: pb::register_stone_request::Shape::Mesh(pb::Mesh::from(&s.mesh)) };
        }
        let salt = handle.bytes().fold(self.cfg.seed, |a, b| a.wrapping_mul(31).wrapping_add(b as u64));
        let azimuth = (salt % 360) as f64 * std::f64::consts::PI / 180.0;
        let camera = scanner::Camera::paper(Point3::new(0.0, 0.0, 0.5 * s.extents.z), azimuth);
        let scan = scanner::scan(&s.mesh, &camera, self.cfg.stone_noise, salt);
        let xyz = scan.points.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
        let o = camera.position;
        QuarryStone {
            handle: handle.to_string(),
            shape: pb::register_stone_request::Shape::Scan(pb::StoneScan {
                points: Some(pb::PointCloud { xyz }),
                ground: Some(pb::Plane { normal: Some(pb::Vec3 { x: 0.0, y: 0.0, z: 1.0 }), offset: 0.0 }),
                sensor_origin: Some(pb::Vec3 { x: o.x, y: o.y, z: o.z }),
                noise_sigma: Some(self.cfg.stone_noise),
            }),
        }
    }

    /// The true surface, no noise.
    fn true_surface(&self) -> HeightMap {
        self.world.surface()
    }

    fn why_not_drivable(&self, path: &[Pose2D]) -> Option<String> {
        let Some(last) = path.last() else { return Some("an empty path".into()) };
        let (x0, y0, x1, y1) = self.terrain.target;
        let half = 0.5 * self.terrain.ground.cell + 1e-9;
        if !(last.x >= x0 - half && last.x <= x1 + half && last.y >= y0 - half && last.y <= y1 + half) {
            return Some(format!("the path ends at ({:.3}, {:.3}), not over the target", last.x, last.y));
        }
        self.blocked(path).map(|(_, why)| why)
    }

    /// Where the rover cannot follow `path` on the true surface, with
    /// exactly the planner's capability (its own robot model): the index
    /// of the first pose it cannot stand at or move to, and why.
    fn blocked(&self, path: &[Pose2D]) -> Option<(usize, String)> {
        self.blocked_after(path, 0)
    }

    /// [`State::blocked`] for a robot already standing at `path[0]` when
    /// `standing` is 1: that pose is not checked again (the robot was in
    /// the world as a body there, so nothing can have settled into it),
    /// the moves off it are. A stone that settled against the robot's
    /// body while it stood there (its clearance check fails at `path[0]`)
    /// does not hold it: while the body's clearance is the only fault, gets
    /// no worse from pose to pose, and either the point it touches gets
    /// further from the robot's centre (a stone under it) or the overlap
    /// shrinks (a stone against its edge, where the deepest point moves
    /// with the body), the robot is backing out of a contact it is
    /// already in.
    fn blocked_after(&self, path: &[Pose2D], standing: usize) -> Option<(usize, String)> {
        let surface = cairn_core::nav::wheel_surface(&self.true_surface(), self.rover.wheel_radius);
        let checker = PoseChecker::new(&self.rover, surface.cell);
        // (clearance, distance from the robot's centre to the deepest
        // point) where the body touches, while it backs out of a contact.
        let touching = |p: &Pose2D, reason: &Option<PoseFailure>| match reason {
            Some(PoseFailure::Clearance { clearance, at }) => Some((*clearance, (at.0 - p.x).hypot(at.1 - p.y))),
            _ => None,
        };
        let mut leaving = if standing == 1 { path.first().and_then(|p| touching(p, &checker.check(&surface, p).reason)) } else { None };
        for (i, p) in path.iter().enumerate() {
            let c = checker.check(&surface, p);
            if i >= standing && c.navigable {
                leaving = None;
            }
            if i >= standing && !c.navigable {
                match (leaving, touching(p, &c.reason)) {
                    (Some(was), Some(now)) if now.0 >= was.0 - 1e-12 && (now.1 > was.1 + 1e-9 || now.0 > was.0 + 1e-9) => leaving = Some(now),
                    _ => return Some((i, format!("the robot cannot stand at ({:.3}, {:.3}): {:?}", p.x, p.y, c.reason))),
                }
            }
            if i > 0 {
                let (step, at) = wheel_step(&surface, &self.rover, &path[i - 1], p);
                if step > self.rover.max_step_height + 1e-12 {
                    return Some((i, format!("a wheel faces a {:.1} mm step at ({:.3}, {:.3})", step * 1e3, at.0, at.1)));
                }
            }
        }
        None
    }

    fn scan_quarry(&mut self) -> Result<Vec<QuarryStone>> {
        // The robot works along the quarry: a stone passed over in
        // `pass_over` scans is left behind and a fresh one comes into view.
        for h in &self.in_quarry {
            *self.passed.entry(h.clone()).or_default() += 1;
        }
        let limit = self.cfg.pass_over;
        let passed = &self.passed;
        self.in_quarry.retain(|h| passed.get(h).copied().unwrap_or(0) <= limit);
        while self.in_quarry.len() < self.cfg.visible {
            if self.draw().is_none() {
                break;
            }
        }
        let view = self.in_quarry.clone();
        Ok(view.iter().map(|h| self.scan_stone(h)).collect())
    }

    fn more_stones(&mut self) -> Result<Vec<QuarryStone>> {
        let fresh: Vec<String> = (0..self.cfg.visible).filter_map(|_| self.draw()).collect();
        Ok(fresh.iter().map(|h| self.scan_stone(h)).collect())
    }

    /// The rescan from the robot's own camera, where it stands (at the
    /// quarry beside the start, facing the site): cells it sees get the
    /// true height plus the scanner's noise; cells it cannot see (hidden
    /// behind stones or the terrain, out of the field of view or range)
    /// keep the height the robot last knew.
    ///
    /// When that view shows the robot cannot stand where it waits (a stone
    /// rolled back against its body and stopped there, so the planner
    /// would refuse to start from this pose), it first backs away
    /// ([`State::step_away`]) and looks again from where it stopped.
    fn scan_structure(&mut self) -> Result<pb::HeightMap> {
        let at = self.home;
        self.look_from(&at, self.terrain.ground.sample(at.x, at.y))?;
        if self.stranded.is_none() && !self.stands_on_view(&at) {
            self.step_away(at)?;
        }
        Ok(pb::HeightMap::from(&self.last_known))
    }

    /// Whether the robot can stand at `p` by its own limits on what it
    /// last saw: the check the planner makes of the pose it starts from.
    fn stands_on_view(&self, p: &Pose2D) -> bool {
        let view = cairn_core::nav::wheel_surface(&self.last_known, self.rover.wheel_radius);
        PoseChecker::new(&self.rover, view.cell).check(&view, p).navigable
    }

    /// The robot waits at `at` and cannot stand there on its view: it
    /// drives straight back (or else on) along its heading, one lattice
    /// move at a time, to the nearest pose within [`HOME_RADIUS`] of the
    /// start where it can stand on that view. Every move is checked on the
    /// true surface as a robot leaving a contact it is in
    /// ([`State::blocked_after`]). That pose is its home from now on, and
    /// it looks again from there. With no such pose it is stranded.
    fn step_away(&mut self, at: Pose2D) -> Result<()> {
        let cell = self.last_known.cell;
        // The lattice move along the heading (the planner's lattice has
        // the 16-neighbour directions): a robot pose off those headings
        // has none.
        let step = cairn_core::mars::stencil::OFFSETS
            .iter()
            .filter(|(dx, dy)| cairn_core::nav::angle_diff((*dy as f64).atan2(*dx as f64), at.yaw).abs() < 1e-6)
            .map(|&(dx, dy)| (dx as f64 * cell, dy as f64 * cell))
            .min_by(|a, b| a.0.hypot(a.1).total_cmp(&b.0.hypot(b.1)));
        let start = self.terrain.start;
        // The nearest pose each way (back first on a tie) where it can
        // stand, before that way is blocked or leaves HOME_RADIUS.
        let found = step.and_then(|(sx, sy)| {
            let along = |sign: f64, i: usize| Pose2D { x: at.x + sign * i as f64 * sx, y: at.y + sign * i as f64 * sy, ..at };
            let nearest = |sign: f64| {
                (1..)
                    .take_while(|&k| {
                        let p = along(sign, k);
                        (p.x - start.x).hypot(p.y - start.y) <= HOME_RADIUS + 1e-9
                    })
                    .take_while(|&k| self.blocked_after(&(0..=k).map(|i| along(sign, i)).collect::<Vec<_>>(), 1).is_none())
                    .find(|&k| self.stands_on_view(&along(sign, k)))
                    .map(|k| (k, along(sign, k)))
            };
            [nearest(-1.0), nearest(1.0)].into_iter().flatten().min_by_key(|&(k, _)| k).map(|(_, p)| p)
        });
        match found {
            Some(p) => {
                tracing::info!(x = p.x, y = p.y, "a stone rests against the robot where it waits: it backed away and waits there");
                self.home = p;
                self.look_from(&p, self.terrain.ground.sample(p.x, p.y))
            }
            None => {
                self.stranded = Some(format!(
                    "a stone came to rest against the robot where it waits by the quarry, at ({:.3}, {:.3}), and it cannot back away from it",
                    at.x, at.y
                ));
                Ok(())
            }
        }
    }

    /// One view of the robot's camera, the robot standing at `at` on
    /// ground at height `ground_z`: what it sees replaces what it knew.
    fn look_from(&mut self, at: &Pose2D, ground_z: f64) -> Result<()> {
        if self.cfg.ablation.true_map {
            self.last_known = self.true_surface();
            return Ok(());
        }
        let camera = world::camera_for(at, ground_z);
        let scan = self.world.camera_scan(&camera, &self.last_known, self.cfg.structure_noise.max(0.0), &mut self.rng)?;
        self.last_known = scan.map;
        Ok(())
    }

    fn pick(&mut self, handle: &str) -> Result<Pickup> {
        if let Some(why) = &self.stranded {
            anyhow::bail!("the robot is stranded away from the quarry: {why}");
        }
        anyhow::ensure!(self.held.is_none(), "the gripper already holds {:?}", self.held);
        anyhow::ensure!(self.in_quarry.iter().any(|h| h == handle), "stone '{handle}' is not in the quarry");
        let p = pickup_failure_probability(&self.stones[handle]);
        if self.rng.random_bool(p) {
            self.stats.failed_pickups += 1;
            return Ok(Pickup::Failed);
        }
        self.in_quarry.retain(|h| h != handle);
        self.held = Some(handle.to_string());
        Ok(Pickup::Picked)
    }

    /// Carries out a plan with the held stone, its registered centre of
    /// mass `c` (see the crate docs for frames):
    /// 1. drives from the quarry (the start) along the plan's drive path,
    ///    every pose and move checked on the true surface with the
    ///    planner's own robot model; where it cannot go on, it backs out
    ///    the way it came and puts the stone back in the quarry;
    /// 2. stands at the stand pose with its localisation error, as a body
    ///    in the true world (chassis and wheels, its weight on what is
    ///    under it), and moves the arm to the planned release pose in its
    ///    own frame, so the release moves rigidly with the robot's error;
    ///    the gripper adds its own error (horizontal, height, orientation);
    ///    the arm lowers the stone from above to that pose, stopping early
    ///    at contact (with the pile or the robot), and opens: physics
    ///    settles the stone on the true pile, against the robot where it
    ///    touches it; the robot backs away and the stones settle again;
    /// 3. compares where it came to rest with the predicted rest pose, and
    ///    drives back to the quarry along the reversed path (every move
    ///    off the stand pose checked again: the new stone may now be in
    ///    the way, and then the robot is stranded).
    fn place(&mut self, c: Vector3<f64>, plan: &pb::RankedPose) -> Result<Placement> {
        let handle = self.held.clone().context("place without a stone in the gripper")?;
        let path: Vec<Pose2D> = plan.drive_path.as_ref().map(|p| p.poses.iter().map(Pose2D::from).collect()).unwrap_or_default();
        let stand = plan.stand_pose.as_ref().map(Pose2D::from).context("a plan without a stand pose")?;
        let release = isometry_from_pb(plan.release_pose.as_ref().context("a plan without a release pose")?);
        let predicted = isometry_from_pb(plan.rest_pose.as_ref().context("a plan without a rest pose")?);
        let path = if path.is_empty() { vec![stand] } else { path };
        if let Some((i, why)) = self.blocked(&path) {
            // It stopped before the move it cannot make, backs out along the
            // poses it drove (drivable, as it just drove them) and returns
            // the stone to the quarry.
            let why = format!("on the way to the stand pose, after {i} of {} poses: {why}", path.len());
            tracing::warn!(%why, "the drive to the stand pose failed on the true surface");
            self.held = None;
            self.in_quarry.push(handle);
            self.stats.failed_drives += 1;
            self.drive_failure = Some(why.clone());
            return Ok(Placement::NotReached(why));
        }
        self.held = None;
        let truth = self.stones[&handle].clone();
        let noise = PlacementNoise {
            position_sigma: self.cfg.release_position_sigma,
            height_sigma: self.cfg.release_height_sigma,
            orientation_sigma: self.cfg.release_rotation_sigma,
            stand_position_sigma: self.cfg.stand_position_sigma,
            stand_yaw_sigma: self.cfg.stand_yaw_sigma,
            learn_min_reports: 0,
        };
        let (stood, target) = noisy_stand_and_release(&mut self.rng, &release, Some(&stand), &noise);
        World::shape(&truth.mesh).context("a stone without a collision shape")?;
        let target_mesh = target * Translation3::from(-c);
        // The robot stands where it really is (its localisation error) as
        // a body in the world; the arm goes down to the target and no
        // further, stopping early where the true stone touches something
        // first (the robot too); the robot backs away after the release.
        let (outcome, opened) =
            self.world.release_from_stand(&self.rover, &stood.unwrap_or(stand), (&handle, &truth.mesh, DEFAULT_DENSITY), &target_mesh);
        self.last_release = Some(opened * Translation3::from(c));
        self.stats.deposited_mass += truth.mass;
        if !outcome.disturbed.is_empty() {
            self.stats.disturbing_placements += 1;
        }
        let deposition = match outcome.rest {
            None => {
                self.stats.failed_depositions += 1;
                Deposition { observed: None, outcome: pb::PlacementOutcome::FailedDeposition }
            }
            Some(rest) => {
                let observed = rest * Translation3::from(c);
                let deviation = (observed.translation.vector - predicted.translation.vector).norm();
                self.stats.deviations.push(deviation);
                let outcome = if deviation > self.cfg.deposition_tolerance {
                    self.stats.failed_depositions += 1;
                    pb::PlacementOutcome::FailedDeposition
                } else {
                    self.stats.placed += 1;
                    pb::PlacementOutcome::Placed
                };
                Deposition { observed: Some(isometry_to_pb(&observed)), outcome }
            }
        };
        let back: Vec<Pose2D> = path.iter().rev().copied().collect();
        self.way_home(stand, stood.unwrap_or(stand), &back)?;
        Ok(Placement::Released(deposition))
    }

    /// Back to the quarry from the stand pose `stand` (where the robot
    /// really is: `here`) along `back`, the reversed drive. When a move off
    /// the stand pose is blocked on the true surface (the new stone rolled
    /// into the way), the robot looks again with its camera from where it
    /// stands, ahead and (turned in place, where it can turn) behind, and
    /// plans a way back on that view, with its height margin,
    /// to any pose within [`HOME_RADIUS`] of the start, which must then
    /// hold on the true surface: it waits there from now on (its home).
    /// With no such way it is stranded.
    fn way_home(&mut self, stand: Pose2D, here: Pose2D, back: &[Pose2D]) -> Result<()> {
        let Some((i, why)) = self.blocked_after(back, 1) else { return Ok(()) };
        // It looks ahead, and behind too when it can turn in place where
        // it stands (the pose check on the true surface): its camera
        // faces forward, and the way back is behind it.
        let surface = cairn_core::nav::wheel_surface(&self.true_surface(), self.rover.wheel_radius);
        let turned = Pose2D { yaw: here.yaw + std::f64::consts::PI, ..here };
        let can_turn = PoseChecker::new(&self.rover, surface.cell).check(&surface, &turned).navigable;
        for view in [Some(here), can_turn.then_some(turned)].into_iter().flatten() {
            self.look_from(&view, self.last_known.sample(view.x, view.y))?;
        }
        let start = self.terrain.start;
        let m = &self.last_known;
        let goal: Vec<usize> = (0..m.len())
            .filter(|&k| {
                let (ix, iy) = m.coords(k);
                let (x, y) = m.cell_center(ix, iy);
                (x - start.x).hypot(y - start.y) <= HOME_RADIUS
            })
            .collect();
        let opts = cairn_core::nav::NavOptions { height_margin: self.cfg.nav_height_margin, ..Default::default() };
        let replanned = cairn_core::nav::find_path(&self.last_known, &self.rover, stand, &goal, &opts);
        match replanned.path.last() {
            Some(end) if replanned.reachable && self.blocked_after(&replanned.path, 1).is_none() => {
                tracing::info!(x = end.x, y = end.y, "the robot took another way back and waits there");
                self.home = *end;
            }
            _ => self.stranded = Some(format!("driving back from the stand pose, after {i} of {} poses: {why}; no other way back", back.len())),
        }
        Ok(())
    }

    /// The final drive to the target, and the goal test: the path must
    /// pass the pose and step checks on the true surface with the
    /// planner's own robot model; with [`SimConfig::physics_drive`], the
    /// rover, a rigid body with its weight on the pile, must also drive it
    /// in physics, and stones that move under it are counted (and stay
    /// moved).
    fn drive(&mut self, poses: &[Pose2D]) -> Result<bool> {
        let why = match self.why_not_drivable(poses) {
            Some(why) => Some(why),
            None if !self.cfg.physics_drive => None,
            None => {
                let out = self.world.drive(&self.rover, poses);
                self.stats.moved_by_final_drive += out.moved_stones.len() as u32;
                if !out.moved_stones.is_empty() {
                    tracing::info!(moved = out.moved_stones.len(), "stones moved under the rover");
                }
                out.reason.filter(|_| !out.arrived).or_else(|| (!out.arrived).then(|| "the rover did not arrive".to_string()))
            }
        };
        match why {
            None => Ok(true),
            Some(why) => {
                tracing::warn!(%why, "the drive failed in the true world");
                self.drive_failure = Some(why);
                self.stats.failed_drives += 1;
                Ok(false)
            }
        }
    }

    fn reported(&mut self, sequence: u64) -> Result<()> {
        self.step = self.step.max(sequence);
        self.save()
    }

    fn resume(&mut self, placements: &[pb::PlacementReport], stones: &[pb::Stone]) -> Result<()> {
        // Reports the server holds beyond the saved state (the client died
        // after the report was acknowledged, before saving): the stone is
        // where the report says it came to rest.
        let saved_step = self.step;
        for p in placements.iter().filter(|p| p.sequence > saved_step) {
            let Some(stone) = stones.iter().find(|s| s.id == p.stone_id) else { continue };
            if p.outcome == pb::PlacementOutcome::FailedPickup as i32 {
                self.step = p.sequence;
                continue;
            }
            self.in_quarry.retain(|h| *h != stone.name);
            if let (Some(observed), Some(truth)) = (&p.observed, self.stones.get(&stone.name).cloned()) {
                let mesh_pose = isometry_from_pb(observed) * Translation3::from(-centre(stone));
                self.world.insert_at_rest(&stone.name, &truth.mesh, DEFAULT_DENSITY, &mesh_pose);
            }
            self.step = p.sequence;
        }
        self.save()
    }
}

impl Robot for SimRobot {
    async fn scan_quarry(&mut self) -> Result<Vec<QuarryStone>> {
        self.blocking(State::scan_quarry).await
    }

    async fn more_stones(&mut self) -> Result<Vec<QuarryStone>> {
        self.blocking(State::more_stones).await
    }

    async fn scan_structure(&mut self) -> Result<pb::HeightMap> {
        self.blocking(State::scan_structure).await
    }

    async fn pick(&mut self, handle: &str) -> Result<Pickup> {
        let handle = handle.to_string();
        self.blocking(move |s| s.pick(&handle)).await
    }

    async fn place(&mut self, stone: &pb::Stone, plan: &pb::RankedPose) -> Result<Placement> {
        let (c, plan) = (centre(stone), plan.clone());
        self.blocking(move |s| s.place(c, &plan)).await
    }

    /// At the quarry beside the start: it picks there, and comes back there
    /// after every placement.
    async fn pose(&mut self) -> Result<Option<pb::Pose2D>> {
        let home = self.lock().home;
        Ok(Some(pb::Pose2D::from(&home)))
    }

    async fn drive(&mut self, path: &pb::Path) -> Result<bool> {
        let poses: Vec<Pose2D> = path.poses.iter().map(Pose2D::from).collect();
        self.blocking(move |s| s.drive(&poses)).await
    }

    async fn stranded(&mut self) -> Result<Option<String>> {
        Ok(self.lock().stranded.clone())
    }

    async fn reported(&mut self, report: &pb::PlacementReport) -> Result<()> {
        let sequence = report.sequence;
        self.blocking(move |s| s.reported(sequence)).await
    }

    async fn resume(&mut self, placements: &[pb::PlacementReport], stones: &[pb::Stone]) -> Result<()> {
        let (placements, stones) = (placements.to_vec(), stones.to_vec());
        self.blocking(move |s| s.resume(&placements, &stones)).await
    }
}

/// A Cairn server run in this process on a free local port: the demo's
/// server when no `--server` is given.
#[derive(Debug)]
pub struct EmbeddedServer {
    /// `http://127.0.0.1:PORT`.
    pub addr: String,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<Result<()>>,
}

impl EmbeddedServer {
    /// Starts a server on `database` (created if missing).
    pub async fn start(database: PathBuf) -> Result<Self> {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.context("binding a local port")?;
        let addr = format!("http://{}", listener.local_addr()?);
        let config = cairn_server::config::Config { database: database.into(), shutdown_grace: std::time::Duration::from_secs(2), ..cairn_server::config::Config::defaults() };
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(async move {
            cairn_server::run(listener, config, async move {
                let _ = rx.await;
            })
            .await
        });
        Ok(Self { addr, stop: Some(tx), task })
    }

    /// Stops it and waits for the store to close.
    pub async fn stop(mut self) -> Result<()> {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        self.task.await.context("the embedded server panicked")?
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cairn_core::geom::mesh::TriMesh;

    fn stone_msg(handle: &str, c: Vector3<f64>) -> pb::Stone {
        pb::Stone { name: handle.into(), center_of_mass: Some(pb::Vec3 { x: c.x, y: c.y, z: c.z }), ..Default::default() }
    }

    fn quiet() -> SimConfig {
        SimConfig {
            structure_noise: 0.0,
            release_position_sigma: 0.0,
            release_height_sigma: 0.0,
            release_rotation_sigma: 0.0,
            stand_position_sigma: 0.0,
            stand_yaw_sigma: 0.0,
            ..SimConfig::default()
        }
    }

    #[test]
    fn pickups_fail_more_often_for_large_and_elongated_stones() {
        let mut q = Quarry::shipped(2).unwrap();
        let s = q.draw();
        let mut big = s.clone();
        big.extents *= 1.5;
        let mut long = s.clone();
        long.extents.x = 3.0 * long.extents.x.max(long.extents.y);
        assert!(pickup_failure_probability(&big) > pickup_failure_probability(&s));
        assert!(pickup_failure_probability(&long) > pickup_failure_probability(&s));
        assert!((0.0..=0.5).contains(&pickup_failure_probability(&long)));
    }

    /// A plan for a robot standing at `stand` (no drive) with the given
    /// release and predicted rest poses.
    fn plan_at(stand: Pose2D, release: &Isometry3<f64>, rest: &Isometry3<f64>) -> pb::RankedPose {
        pb::RankedPose {
            release_pose: Some(isometry_to_pb(release)),
            rest_pose: Some(isometry_to_pb(rest)),
            stand_pose: Some(pb::Pose2D::from(&stand)),
            drive_path: Some(pb::Path { poses: vec![pb::Pose2D::from(&stand)], length: 0.0 }),
            ..Default::default()
        }
    }

    async fn pick_one(robot: &mut SimRobot, handle: &str) {
        while robot.pick(handle).await.unwrap() == Pickup::Failed {
            robot.lock().in_quarry.push(handle.to_string());
        }
    }

    /// The frame mapping and the release: with no noise, the gripper opens
    /// exactly at the plan's release pose (the stone's body frame, origin
    /// at its centre of mass c, scan axes), 5 mm above flat ground, and the
    /// stone falls and rests below it. A deposition is judged against the
    /// plan's predicted rest pose: placed when that is where it rests, and
    /// failed when the plan predicted a rest 5 cm away, although the
    /// release was the same.
    #[tokio::test]
    async fn the_stone_is_released_at_the_release_pose_and_judged_against_the_rest_pose() {
        let terrain = terrain::small(0.04);
        let start = terrain.start;
        let mut robot = SimRobot::new(terrain, RobotModel::default(), quiet()).unwrap();
        let view = robot.scan_quarry().await.unwrap();
        assert_eq!(view.len(), robot.lock().cfg.visible);
        let (a, b) = (view[0].handle.clone(), view[1].handle.clone());
        // Beyond the robot's front (it stands at x = 0.12, 12 cm long each
        // way), so that it can drive back to the quarry.
        for (handle, y, offset, expect) in [(&a, 0.1, 0.0, pb::PlacementOutcome::Placed), (&b, 0.2, 0.05, pb::PlacementOutcome::FailedDeposition)] {
            let truth = robot.stone(handle).unwrap();
            let c = truth.mesh.mass_properties(DEFAULT_DENSITY).center_of_mass.coords;
            pick_one(&mut robot, handle).await;
            let release = Isometry3::translation(0.3, y, 0.005) * Translation3::from(c);
            let rest = Isometry3::translation(0.3 + offset, y, 0.0) * Translation3::from(c);
            let Placement::Released(d) = robot.place(&stone_msg(handle, c), &plan_at(start, &release, &rest)).await.unwrap() else { panic!("not reached") };
            let at = robot.last_release().unwrap();
            assert!((at.translation.vector - release.translation.vector).norm() < 1e-9 && at.rotation.angle_to(&release.rotation) < 1e-9, "{at:?}");
            assert_eq!(d.outcome, expect, "{d:?} lost {:?}", robot.world().lost());
            let observed = isometry_from_pb(&d.observed.unwrap());
            let fell = observed.translation.vector - release.translation.vector;
            assert!(fell.xy().norm() < 3e-3 && (-0.02..0.0).contains(&fell.z), "fell by {fell:?}");
        }
        // The rescan shows the first stone's top over its centre.
        let truth = robot.stone(&a).unwrap();
        let m = robot.scan_structure().await.unwrap();
        let ix = ((0.3 - m.origin_x) / m.cell).round() as usize;
        let iy = ((0.1 - m.origin_y) / m.cell).round() as usize;
        let top = m.heights[iy * m.nx as usize + ix];
        assert!(top > 0.5 * truth.extents.z && top < truth.extents.z + 2e-3, "{top} vs {}", truth.extents.z);
        assert!(robot.pick(&a).await.is_err(), "a deposited stone is no longer in the quarry");
    }

    /// A drive to a stand pose that the true surface does not allow (up a
    /// 4 cm step, where the body grounds first): not reached, counted, and the stone is back in the
    /// quarry, nothing deposited.
    #[tokio::test]
    async fn a_stand_pose_the_robot_cannot_reach_sends_the_stone_back() {
        let terrain = terrain::small(0.04);
        let start = terrain.start;
        let mut robot = SimRobot::new(terrain, RobotModel::default(), quiet()).unwrap();
        let handle = robot.scan_quarry().await.unwrap()[0].handle.clone();
        pick_one(&mut robot, &handle).await;
        let mut plan = plan_at(start, &Isometry3::translation(0.4, 0.15, 0.05), &Isometry3::translation(0.4, 0.15, 0.05));
        let up: Vec<pb::Pose2D> = (0..=38).map(|i| pb::Pose2D { x: 0.12 + 0.01 * i as f64, y: 0.15, yaw: 0.0 }).collect();
        plan.stand_pose = up.last().copied();
        plan.drive_path = Some(pb::Path { poses: up, length: 0.38 });
        let r = robot.place(&stone_msg(&handle, Vector3::zeros()), &plan).await.unwrap();
        assert!(matches!(&r, Placement::NotReached(why) if why.contains("stand pose")), "{r:?}");
        assert_eq!(robot.stats().failed_drives, 1);
        assert_eq!(robot.world().stone_count(), 0);
        assert!(robot.lock().in_quarry.contains(&handle) && robot.lock().held.is_none());
    }

    /// A stone that settled under the nose of the standing robot, into its
    /// clearance: backing away from it is allowed while the overlap shrinks,
    /// driving on into it is not.
    #[test]
    fn a_robot_backs_out_of_a_stone_under_its_nose() {
        let terrain = terrain::small(0.04);
        let start = terrain.start;
        let robot = SimRobot::new(terrain, RobotModel::default(), quiet()).unwrap();
        let mut s = robot.lock();
        let stand = Pose2D { x: start.x + 0.1, ..start };
        let block = TriMesh::cuboid(0.01, 0.01, 0.015);
        s.world.insert_at_rest("nose", &block, DEFAULT_DENSITY, &Isometry3::translation(stand.x + 0.11, stand.y, 0.015));
        let surface = cairn_core::nav::wheel_surface(&s.true_surface(), s.rover.wheel_radius);
        let at_stand = PoseChecker::new(&s.rover, surface.cell).check(&surface, &stand);
        assert!(matches!(at_stand.reason, Some(PoseFailure::Clearance { .. })), "{at_stand:?}");
        let back: Vec<Pose2D> = (0..=10).rev().map(|i| Pose2D { x: start.x + 0.01 * i as f64, ..start }).collect();
        assert!(s.blocked_after(&back, 1).is_none(), "{:?}", s.blocked_after(&back, 1));
        // Not from a standing start, and not onwards into the stone.
        assert!(s.blocked_after(&back, 0).is_some());
        let on = vec![stand, Pose2D { x: stand.x + 0.01, ..stand }, Pose2D { x: stand.x + 0.02, ..stand }];
        assert!(s.blocked_after(&on, 1).is_some());
    }

    /// A stone that lies where the start footprint was blocks the way
    /// back: the robot, 10 cm ahead, replans from a fresh look to a pose
    /// within HOME_RADIUS of the start clear of it, and plans and scans
    /// from there; with every pose near the start blocked it is stranded.
    #[tokio::test]
    async fn a_blocked_start_sends_the_robot_to_another_home_by_the_quarry() {
        let terrain = terrain::small(0.04);
        let start = terrain.start;
        let mut robot = SimRobot::new(terrain, RobotModel::default(), quiet()).unwrap();
        let stand = Pose2D { x: start.x + 0.1, ..start };
        let back: Vec<Pose2D> = (0..=10).rev().map(|i| Pose2D { x: start.x + 0.01 * i as f64, ..start }).collect();
        {
            let mut s = robot.lock();
            assert!(s.blocked_after(&back, 1).is_none());
            // A 4 cm block under the rear of the start footprint, off its
            // centre line.
            let block = TriMesh::cuboid(0.01, 0.01, 0.02);
            s.world.insert_at_rest("block", &block, DEFAULT_DENSITY, &Isometry3::translation(start.x - 0.1, start.y + 0.05, 0.02));
            assert!(s.blocked_after(&back, 1).is_some());
            s.way_home(stand, stand, &back).unwrap();
            assert!(s.stranded.is_none(), "{:?}", s.stranded);
            let home = s.home;
            assert!(home != start && (home.x - start.x).hypot(home.y - start.y) <= HOME_RADIUS + 1e-9, "{home:?}");
            let surface = cairn_core::nav::wheel_surface(&s.true_surface(), s.rover.wheel_radius);
            assert!(PoseChecker::new(&s.rover, surface.cell).check(&surface, &home).navigable);
        }
        let home = robot.lock().home;
        assert_eq!(robot.pose().await.unwrap(), Some(pb::Pose2D::from(&home)));
        // A 6 cm block at the start: no pose near it is clear.
        {
            let mut s = robot.lock();
            s.home = start;
            let block = TriMesh::cuboid(0.03, 0.03, 0.02);
            s.world.insert_at_rest("wide", &block, DEFAULT_DENSITY, &Isometry3::translation(start.x - 0.04, start.y, 0.02));
            s.way_home(stand, stand, &back).unwrap();
            assert!(s.stranded.as_deref().is_some_and(|w| w.contains("no other way back")), "{:?}", s.stranded);
        }
    }

    /// A stone that rolled back against the front of the waiting robot, so
    /// that the planner would refuse to start from its pose: the scan
    /// after the placement shows it, and the robot backs away to the
    /// nearest pose where it can stand (the planner's own start check
    /// passes there, and at no pose between), and plans and scans from
    /// there. With the edge of the map behind it, it is stranded.
    #[tokio::test]
    async fn a_stone_against_the_waiting_robot_makes_it_back_away() {
        let rover = experiment::sim_rover();
        // The planner's start check, on the view the scan returned.
        let planner_starts = |map: &HeightMap, p: &Pose2D| {
            let surface = cairn_core::nav::nav_surface(map, &rover);
            cairn_core::nav::ReachMap::new(&surface, &rover, p, &cairn_core::nav::NavOptions::default()).is_ok()
        };
        // A 5 cm stone 2 cm ahead of the body's front, where the mast
        // camera sees it: the wheels' surface puts it into the body.
        let nose = |s: &mut State, start: Pose2D| {
            let block = TriMesh::cuboid(0.01, 0.01, 0.025);
            s.world.insert_at_rest("nose", &block, DEFAULT_DENSITY, &Isometry3::translation(start.x + 0.5 * s.rover.length + 0.03, start.y, 0.025));
        };
        let terrain = Terrain { start: Pose2D { x: 0.2, y: 0.15, yaw: 0.0 }, ..terrain::small(0.04) };
        let start = terrain.start;
        let mut robot = SimRobot::new(terrain, rover.clone(), quiet()).unwrap();
        // Nothing against it: it stays.
        let sent = robot.scan_structure().await.unwrap();
        let map = robot.lock().last_known.clone();
        assert_eq!(sent, pb::HeightMap::from(&map));
        assert_eq!(robot.lock().home, start);
        assert!(planner_starts(&map, &start));
        nose(&mut robot.lock(), start);
        let sent = robot.scan_structure().await.unwrap();
        let map = robot.lock().last_known.clone();
        assert_eq!(sent, pb::HeightMap::from(&map));
        let home = robot.lock().home;
        assert!(robot.lock().stranded.is_none(), "{:?}", robot.lock().stranded);
        assert!(!planner_starts(&map, &start), "the stone is in the robot's way at the start");
        assert!(home.x < start.x && home.y == start.y && home.yaw == start.yaw && start.x - home.x <= HOME_RADIUS + 1e-9, "{home:?}");
        assert!(planner_starts(&map, &home), "{home:?}");
        let cell = map.cell;
        let between = ((start.x - home.x) / cell).round() as usize;
        assert!((1..between).all(|i| !planner_starts(&map, &Pose2D { x: start.x - i as f64 * cell, ..start })), "not the nearest: {home:?}");
        assert_eq!(robot.pose().await.unwrap(), Some(pb::Pose2D::from(&home)));
        // On the small site the start's footprint ends at the map's edge:
        // it can go neither back nor on.
        let terrain = terrain::small(0.04);
        let start = terrain.start;
        let mut robot = SimRobot::new(terrain, rover.clone(), quiet()).unwrap();
        nose(&mut robot.lock(), start);
        robot.scan_structure().await.unwrap();
        assert!(!planner_starts(&robot.lock().last_known, &start));
        assert_eq!(robot.lock().home, start);
        assert!(robot.stranded().await.unwrap().is_some_and(|w| w.contains("cannot back away")), "{:?}", robot.lock().stranded);
    }

    /// The construction loop with the simulated robot can run on a
    /// multi-threaded runtime (`tokio::spawn`): its future is `Send`.
    #[allow(dead_code)]
    fn the_loop_with_a_sim_robot_is_send(
        c: &mut cairn_proto::v1::planner_client::PlannerClient<cairn_client::Conn>,
        robot: &mut SimRobot,
        budget: &cairn_client::construct::Budget,
    ) {
        fn send<T: Send>(_: T) {}
        send(cairn_client::construct::build(c, "site", robot, budget, 0));
    }

    /// Without an ablation the rescan is the camera's (noisy, with hidden
    /// cells) and a quarry stone is a partial scan; with one, the rescan is
    /// the true surface exactly and the stone its true mesh.
    #[test]
    fn an_ablation_gives_the_robot_the_truth_and_nothing_else_does() {
        let honest = SimRobot::new(terrain::small(0.04), RobotModel::default(), SimConfig::default()).unwrap();
        let mut s = honest.lock();
        s.world.insert_at_rest("pebble", &TriMesh::cuboid(0.02, 0.015, 0.01), DEFAULT_DENSITY, &Isometry3::translation(0.4, 0.15, 0.01));
        let truth = s.true_surface();
        let scan = s.scan_structure().unwrap();
        assert_ne!(scan.heights, truth.heights);
        let handle = s.more_stones().unwrap()[0].handle.clone();
        assert!(matches!(s.scan_stone(&handle).shape, pb::register_stone_request::Shape::Scan(_)));
        drop(s);
        let cfg = SimConfig { ablation: Ablation { true_map: true, true_shapes: true }, ..SimConfig::default() };
        assert_eq!(cfg.ablation.describe(), "the true surface as every structure scan, the true stone meshes instead of scans");
        let ablated = SimRobot::new(terrain::small(0.04), RobotModel::default(), cfg).unwrap();
        let mut s = ablated.lock();
        s.world.insert_at_rest("pebble", &TriMesh::cuboid(0.02, 0.015, 0.01), DEFAULT_DENSITY, &Isometry3::translation(0.4, 0.15, 0.01));
        let truth = s.true_surface();
        assert_eq!(s.scan_structure().unwrap().heights, truth.heights);
        let handle = s.more_stones().unwrap()[0].handle.clone();
        let pb::register_stone_request::Shape::Mesh(m) = s.scan_stone(&handle).shape else { panic!("not a mesh") };
        assert_eq!(m.triangles.len(), 3 * s.stones[&handle].mesh.triangles.len());
        assert_eq!(Ablation::default().describe(), "");
    }

    #[test]
    fn the_drive_is_checked_on_the_true_surface() {
        let robot = SimRobot::new(terrain::small(0.04), RobotModel::default(), quiet()).unwrap();
        let flat = [Pose2D { x: 0.12, y: 0.15, yaw: 0.0 }, Pose2D { x: 0.2, y: 0.15, yaw: 0.0 }];
        // Not over the target.
        assert!(!robot.drivable(&flat));
        // Straight up the 4 cm step onto the target: the wheels face it.
        let up: Vec<Pose2D> = (0..=38).map(|i| Pose2D { x: 0.12 + 0.01 * i as f64, y: 0.15, yaw: 0.0 }).collect();
        assert!(!robot.drivable(&up));
    }

    /// The noise learned from the record ([`cairn_core::filter::learn`])
    /// recovers the robot's own noise where the prediction is exact: a box
    /// let go flat on flat ground rests where it was let go, so the
    /// deviations of its rest from the planned release are the stand's and
    /// the gripper's errors alone (the small tilt only rocks it back flat).
    #[test]
    fn the_record_recovers_the_robots_noise_where_the_prediction_is_exact() {
        let noise = PlacementNoise {
            position_sigma: 0.002,
            height_sigma: 0.002,
            orientation_sigma: 3f64.to_radians(),
            stand_position_sigma: 0.003,
            stand_yaw_sigma: 0.01,
            learn_min_reports: 0,
        };
        let (hx, hy, hz) = (0.02, 0.015, 0.01);
        let mesh = TriMesh::cuboid(hx, hy, hz);
        let shape = World::shape(&mesh).unwrap();
        let reach = 0.2;
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut deviations = Vec::new();
        for k in 0..80 {
            let mut world = World::new(HeightMap::flat(40, 40, 0.01, 0.0));
            let yaw = rng.random_range(-3.0..3.0);
            let planned = Isometry3::from_parts(Translation3::new(0.2, 0.2, hz), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw));
            let stand = Pose2D { x: 0.2 - reach, y: 0.2, yaw: 0.0 };
            let (_, target) = noisy_stand_and_release(&mut rng, &planned, Some(&stand), &noise);
            let contact = world.lower_to_contact(&shape, &target);
            let opened = if contact.translation.z > target.translation.z { contact } else { target };
            let rest = world.release(&format!("box{k}"), &mesh, DEFAULT_DENSITY, &opened).rest.expect("the box rests on the ground");
            deviations.push(cairn_core::filter::learn::Deviation::between(&planned, &rest));
        }
        let e = cairn_core::filter::learn::estimate(&deviations).unwrap();
        // Per horizontal axis: the gripper's and the stand's errors, and
        // the stand's heading error times the 0.2 m reach (tangential
        // only: half of it per axis in the mean square).
        let horizontal = (0.002f64.powi(2) + 0.003f64.powi(2) + 0.5 * (reach * 0.01f64).powi(2)).sqrt();
        let yaw = (3f64.to_radians().powi(2) + 0.01f64.powi(2)).sqrt();
        // 80 draws: standard errors of about 6 % (horizontal) and 8 % (yaw).
        assert!((e.horizontal_sigma / horizontal - 1.0).abs() < 0.25, "{e:?} against {horizontal}");
        assert!((e.yaw_sigma / yaw - 1.0).abs() < 0.25, "{e:?} against {yaw}");
        assert!(e.bias.0.abs() < 0.002 && e.bias.1.abs() < 0.002 && e.yaw_bias.abs() < 0.02, "{e:?}");
        eprintln!("{e:?}: truth {horizontal} m, {yaw} rad");
    }
}
