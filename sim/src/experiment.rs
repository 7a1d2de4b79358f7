//! One experiment end to end: a terrain, a simulated robot, a site on the
//! server, Algorithm 2 until the robot drives up (or a budget runs out),
//! and a report folder with a markdown summary and pictures.

use crate::terrain::{self, Kind, Terrain};
use crate::{SimConfig, SimRobot, SimStats};
use anyhow::{Context, Result};
use cairn_client::construct::{Budget, Event, Robot as _, Stop, build_observed};
use cairn_client::render::{Overlays, site_picture};
use cairn_core::model::RobotModel;
use cairn_proto::v1 as pb;
use cairn_proto::v1::planner_client::PlannerClient;
use serde::{Deserialize, Deserializer, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use cairn_client::Conn;

/// What to run.
#[derive(Debug, Clone)]
pub struct Spec {
    /// The terrain.
    pub terrain: Terrain,
    /// The site's name on the server (a site of this name with a saved
    /// robot state in `report_dir` is resumed).
    pub site_name: String,
    /// The simulated robot.
    pub sim: SimConfig,
    /// The rover as the site describes it to the planner.
    pub rover: RobotModel,
    /// What the simulated rover can really do when it drives: by default
    /// exactly what the site tells the planner ([`sim_rover`]), no hidden
    /// margin.
    pub true_rover: RobotModel,
    /// The planner parameters stored as the site's defaults.
    pub parameters: pb::Parameters,
    /// Limits.
    pub budget: Budget,
    /// Where the report goes; `None` for no report and no saved state.
    pub report_dir: Option<PathBuf>,
    /// Draw a picture of every placement.
    pub placement_pictures: bool,
}

/// The planner settings the demo and the experiments store on their sites:
/// a 2 cm terrain stride, 2 pose inits, 4 release-noise samples at level 5
/// (the IV-A defaults of 1 cm, 3 and 8 cost about 6x more per plan), a
/// corridor 1 cm wider than the rover on each side (default 2 cm),
/// [`RISE_TOLERANCE`], and navigation planned with
/// [`crate::NAV_HEIGHT_MARGIN`] for the scanner's noise.
pub fn fast_parameters() -> pb::Parameters {
    pb::Parameters {
        search: Some(pb::SearchParameters {
            point_stride: Some(0.02),
            pose_inits: Some(2),
            placed_move_tolerance: Some(PLACED_MOVE_TOLERANCE),
            ..Default::default()
        }),
        filter: Some(pb::FilterParameters {
            dyn_samples: Some(4),
            accept_success: Some(ACCEPT_SUCCESS),
            max_settle_drop: Some(MAX_SETTLE_DROP),
            ..Default::default()
        }),
        mars: Some(pb::MarsParameters {
            rise_tolerance: Some(RISE_TOLERANCE),
            corridor_margin: Some(0.01),
            nav_height_margin: Some(crate::NAV_HEIGHT_MARGIN),
            stand_footprint_margin: Some(STAND_FOOTPRINT_MARGIN),
            ..Default::default()
        }),
        ..Default::default()
    }
}

/// How far the sim sites keep the rover's body from the pile on its way
/// to a stand pose and back (`mars.stand_footprint_margin`), m. In the demo
/// at b4b0723 the robot was stranded backing out: a stone placed four
/// steps earlier beside its way in had moved 2 cm towards it.
pub const STAND_FOOTPRINT_MARGIN: f64 = 0.02;

/// The sim sites' `search.placed_move_tolerance`, m: 0, placed stones are
/// part of the frozen map, as in the paper. With them as bodies (`cairn-sim
/// demo --placed-move-tolerance 0.01`), experiment 1 at seed 1 failed more
/// depositions, not fewer (docs/BENCHMARKS.md, "Placed stones as bodies"),
/// so the sites leave it off.
pub const PLACED_MOVE_TOLERANCE: f64 = 0.0;

/// The level-5 success probability the sim sites accept a stone's best
/// pose at (`filter.accept_success`): below it the plan searches the
/// request's next stones too and takes the best. With the sites' 4
/// level-5 samples the probability is (k + 1) / 6 for k valid samples, so
/// 0.65 accepts 3 of 4 (0.667) and 4 of 4 (0.833): the rule the sites
/// used when the probability was the raw share and this was 0.75. In the
/// demo at c377f22 (46 depositions), the chosen poses succeeded 10 of 10
/// times at 4 of 4, 8 of 10 at 3 of 4, 7 of 12 at 2 of 4 and 5 of 14 at 1
/// of 4.
pub const ACCEPT_SUCCESS: f64 = 0.65;

/// How far the sim sites let a stone's centre of mass fall from its
/// release to its predicted rest (`filter.max_settle_drop`), m: 15 mm. In
/// three demo runs without the bound, chosen poses whose stone fell 15 mm
/// or more failed 20 of 57 times (35 %) against 9 of 64 (14 %) below it;
/// with the bound the same seeds failed 20 of 103 depositions against 39
/// of 137 (docs/ALGORITHMS.md, "Gentle releases").
pub const MAX_SETTLE_DROP: f64 = 0.015;

/// Mesh samples the sim robot registers each scanned stone with: four
/// ways its unseen side may look, which the search draws from for each
/// candidate and level 5 for each release (one sample would let level 5
/// assume the candidate's guess at the unseen side is the truth).
pub const SCAN_MESH_SAMPLES: u32 = 4;

/// How far the sim sites let a stone rise above u, m: about 0.4 of a
/// stone's height, so the last stones can fill a gap thinner than a stone.
pub const RISE_TOLERANCE: f64 = 0.012;

/// The simulated rover: the default body and arm, on wheels of 4 cm
/// radius with suspension (the paper's rover has it, III): 2.5 cm steps on
/// the wheel surface (about a 4 cm step on the terrain), 3 cm of
/// clearance, 30 deg of pitch and 20 deg of roll, and ramps planned at 24
/// deg so that a stony surface keeps a margin under the pitch limit.
pub fn sim_rover() -> RobotModel {
    RobotModel {
        wheel_radius: 0.04,
        max_step_height: 0.025,
        ground_clearance: 0.03,
        max_pitch: 30f64.to_radians(),
        max_roll: 20f64.to_radians(),
        max_slope: 24f64.to_radians().tan(),
        ..RobotModel::default()
    }
}

/// Plans in a row that may find no pose before a run stops with NoPose:
/// with 4 stones a plan, 32 stones, more than the 24 in view. Late in a
/// build only the smaller stones fit, and largest first they come last;
/// with the loop's default of 3 (12 stones) experiment 4 (seed 1, commit
/// fce715c) stopped with 1.6 l of gap left and half the stones in view
/// never tried on that structure.
pub const FRUITLESS_PLANS: u32 = 8;

/// The most time an experiment run may take ([`Spec::experiment`]).
pub const RUN_TIME_BUDGET: Duration = Duration::from_secs(1800);

impl Spec {
    /// Experiment `kind` with terrain seed `seed`, fast planner settings.
    pub fn experiment(kind: Kind, seed: u64) -> Self {
        Self {
            terrain: terrain::generate(kind, seed),
            site_name: format!("experiment-{}-seed-{seed}", kind.number()),
            sim: SimConfig { seed, ..SimConfig::default() },
            rover: sim_rover(),
            true_rover: sim_rover(),
            parameters: fast_parameters(),
            budget: Budget {
                max_steps: 200,
                max_time: RUN_TIME_BUDGET,
                fallback: Some(fine_search()),
                mesh_samples: Some(SCAN_MESH_SAMPLES),
                max_fruitless_plans: FRUITLESS_PLANS,
                ..Budget::default()
            },
            report_dir: None,
            placement_pictures: false,
        }
    }
}

/// The second try of a plan that found nothing with [`fast_parameters`]:
/// the paper's IV-A search (a 1 cm terrain stride, 3 pose inits), about 6x
/// the candidates. Late in a build the gap left is a thin wedge against
/// the target and the 2 cm grid has few points in it.
pub fn fine_search() -> pb::Parameters {
    pb::Parameters { search: Some(pb::SearchParameters { point_stride: Some(0.01), pose_inits: Some(3), ..Default::default() }), ..Default::default() }
}

/// serde_json writes NaN as `null`: read it back as NaN.
fn null_is_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// One step of a finished run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StepRow {
    /// Placement sequence.
    pub step: u64,
    /// The stone's id on the server.
    pub stone_id: String,
    /// The stone's handle.
    pub stone: String,
    /// The intended position, m.
    pub intended: [f64; 3],
    /// placed, failed pickup, failed deposition.
    pub outcome: String,
    /// kg.
    #[serde(deserialize_with = "null_is_nan")]
    pub mass: f64,
    /// Planner time, ms.
    #[serde(deserialize_with = "null_is_nan")]
    pub plan_ms: f64,
    /// The gap volume before the step, litres.
    #[serde(deserialize_with = "null_is_nan")]
    pub gap_litres: f64,
    /// Success share at level 5 of the chosen pose.
    #[serde(deserialize_with = "null_is_nan")]
    pub success: f64,
    /// Wall-clock ms: gap and navigability, registering, planning, robot,
    /// report.
    pub wall_ms: [f64; 5],
}

/// The outcome of a run, for Table I.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Outcome {
    /// Experiment number.
    pub experiment: u32,
    /// Terrain and robot seed.
    pub seed: u64,
    /// The commit the binary was built from (`CAIRN_GIT_COMMIT`).
    pub commit: String,
    /// The code's id (`CAIRN_CODE_ID`: the crates' git trees, docs left
    /// out).
    #[serde(default)]
    pub code: String,
    /// The run's step budget.
    pub max_steps: u32,
    /// The quarry's stone folder, or `shipped`.
    pub quarry: String,
    /// The site.
    pub site_id: String,
    /// Why it stopped.
    pub stop: String,
    /// True when the robot drove over the target on the true surface.
    pub goal_reached: bool,
    /// Why the drive failed on the true surface, when it did.
    pub drive_failure: Option<String>,
    /// Depositions (placed or failed, pickups excluded).
    pub depositions: u32,
    /// Their mass, kg.
    pub total_weight: f64,
    /// Failed pickups.
    pub failed_pickups: u32,
    /// Failed depositions.
    pub failed_depositions: u32,
    /// Target height, m.
    pub target_height: f64,
    /// MARS-gap lower bound on stones at the start: the initial
    /// structure's gap volume over ([`Self::mean_deposited_volume`] x
    /// [`Self::packing_density`]), from the server's GetMarsGap on structure
    /// version 1 after the run; NaN when nothing was deposited.
    #[serde(deserialize_with = "null_is_nan")]
    pub stone_lower_bound: f64,
    /// Mean volume of the stones this site's placements deposited (placed
    /// or failed depositions; failed pickups are not depositions), m^3;
    /// NaN when there were none.
    #[serde(deserialize_with = "null_is_nan")]
    pub mean_deposited_volume: f64,
    /// The packing density of the bound.
    #[serde(deserialize_with = "null_is_nan")]
    pub packing_density: f64,
    /// Drives that did not arrive, after which the robot went back to
    /// building ([`drive_counters`]).
    pub failed_drives: u32,
    /// Stones moved under the final drive ([`drive_counters`]).
    pub moved_by_final_drive: u32,
    /// Initial gap volume, litres.
    pub initial_gap_litres: f64,
    /// Median planner time per step, ms.
    #[serde(deserialize_with = "null_is_nan")]
    pub plan_ms_median: f64,
    /// Wall-clock time of the run, s.
    pub wall_s: f64,
    /// The robot's counts.
    pub stats: SimStats,
    /// Every step.
    pub steps: Vec<StepRow>,
    /// The release error the site's placement reports show
    /// (EstimatePlacementNoise), when there is an estimate.
    #[serde(default)]
    pub record_noise: Option<RecordNoise>,
}

/// What EstimatePlacementNoise reads from a run's placement reports.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RecordNoise {
    /// Reports with an observed pose.
    pub observed: u32,
    /// Of those, horizontal outliers.
    pub outliers: u32,
    /// Median horizontal offset (x, y), m.
    pub bias: (f64, f64),
    /// Per horizontal axis, m.
    pub horizontal_sigma: f64,
    /// About the vertical, rad.
    pub yaw_sigma: f64,
}

impl Outcome {
    /// Depositions over the lower bound.
    pub fn ratio(&self) -> f64 {
        if self.stone_lower_bound > 0.0 { self.depositions as f64 / self.stone_lower_bound } else { f64::NAN }
    }
}

/// The quarry of a spec in words: its stone folder, or `shipped`.
fn quarry_words(spec: &Spec) -> String {
    spec.sim.quarry_dir.as_ref().map_or_else(|| "shipped".to_string(), |d| d.display().to_string())
}

/// The finished run in `dir` (its `outcome.json`) when it is the run `spec`
/// asks for, made by this very code (`CAIRN_CODE_ID`: the same crates,
/// committed; docs may differ): the same kind, seed, step budget and
/// quarry. An interrupted `experiments --reuse` carries on from it
/// instead of running it again; dirty or unknown code is never reused,
/// since it cannot be named.
pub fn finished_run(dir: &Path, spec: &Spec) -> Option<Outcome> {
    let code = env!("CAIRN_CODE_ID");
    if code == "unknown" || code.ends_with("-dirty") {
        return None;
    }
    let o: Outcome = serde_json::from_slice(&std::fs::read(dir.join("outcome.json")).ok()?).ok()?;
    (o.code == code
        && o.experiment == spec.terrain.kind.number()
        && o.seed == spec.sim.seed
        && o.max_steps == spec.budget.max_steps
        && o.quarry == quarry_words(spec))
    .then_some(o)
}

/// The counters of the drives: (failed drives, stones moved under the
/// final drive). A failed drive is one that did not arrive (to a stand
/// pose or to the target), after which the robot went back to building.
pub fn drive_counters(stats: &SimStats) -> (u32, u32) {
    (stats.failed_drives, stats.moved_by_final_drive)
}

/// The `p`-th percentile (0 to 100) of a list by nearest rank: the
/// smallest value with at least `p` % of the list at or below it (NaN when
/// empty; non-finite values are left out).
pub fn percentile(v: &[f64], p: f64) -> f64 {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return f64::NAN;
    }
    s.sort_by(f64::total_cmp);
    // (Less a hair, so that 90 % of 20 is rank 18 despite rounding.)
    let rank = (p * s.len() as f64 / 100.0 - 1e-9).ceil().max(0.0) as usize;
    s[rank.clamp(1, s.len()) - 1]
}

/// Median of a list (NaN when empty).
pub fn median(v: &[f64]) -> f64 {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return f64::NAN;
    }
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 { s[n / 2] } else { 0.5 * (s[n / 2 - 1] + s[n / 2]) }
}

/// The first site called `name`, in the server's order.
async fn find_site(c: &mut PlannerClient<Conn>, name: &str) -> Result<Option<pb::Site>> {
    Ok(cairn_client::list_sites(c, 1000).await?.into_iter().find(|s| s.name == name))
}

/// Progress as the run goes: the step, the gap left and the last plan.
#[derive(Debug, Clone, Default)]
pub struct Progress {
    /// Steps reported in this run.
    pub steps: u64,
    /// Gap volume now, litres.
    pub gap_litres: f64,
    /// Gap volume at the start, litres.
    pub initial_gap_litres: f64,
    /// The last plan's time, ms.
    pub last_plan_ms: f64,
    /// A line on the last event.
    pub message: String,
}

/// Runs `spec` against the server behind `c`, calling `progress` after
/// every event.
pub async fn run(c: &mut PlannerClient<Conn>, spec: &Spec, progress: &mut (dyn FnMut(&Progress) + Send)) -> Result<Outcome> {
    run_observed(c, spec, progress, &mut |_| {}).await
}

/// [`run`], also passing every event of the construction loop to
/// `on_event` (a recorder of the build), before `progress` hears of it.
pub async fn run_observed(
    c: &mut PlannerClient<Conn>,
    spec: &Spec,
    progress: &mut (dyn FnMut(&Progress) + Send),
    on_event: &mut (dyn FnMut(&Event) + Send),
) -> Result<Outcome> {
    let t0 = Instant::now();
    // Opening the quarry reads and settles its meshes: off the runtime.
    let (terrain, rover, sim) = (spec.terrain.clone(), spec.true_rover.clone(), spec.sim.clone());
    let mut robot = tokio::task::spawn_blocking(move || SimRobot::new(terrain, rover, sim)).await.context("opening the simulated robot panicked")??;
    let (x0, y0, x1, y1) = spec.terrain.target;
    let target = pb::TargetArea {
        area: Some(pb::target_area::Area::Polygon(pb::Polygon {
            vertices: vec![pb::Vec2 { x: x0, y: y0 }, pb::Vec2 { x: x1, y: y0 }, pb::Vec2 { x: x1, y: y1 }, pb::Vec2 { x: x0, y: y1 }],
        })),
    };
    let existing = find_site(c, &spec.site_name).await?;
    let state_file = spec.report_dir.as_ref().map(|d| d.join("robot-state.json"));
    let site = match existing {
        Some(s) if state_file.as_ref().is_some_and(|f| f.exists()) => s,
        other => {
            if let Some(old) = other {
                // A site of this name with no robot state to go with it
                // cannot be resumed: start it afresh.
                c.delete_site(pb::DeleteSiteRequest { site_id: old.id }).await?;
            }
            let scan = robot.scan_structure().await?;
            c.create_site(pb::CreateSiteRequest {
                name: spec.site_name.clone(),
                height_map: Some(scan),
                robot: Some(cairn_proto::v1::RobotModel::from(&spec.rover)),
                start: Some(pb::Pose2D::from(&spec.terrain.start)),
                target: Some(target),
                parameters: Some(spec.parameters),
            })
            .await
            .context("creating the site")?
            .into_inner()
        }
    };
    if let Some(d) = &spec.report_dir {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    if let Some(f) = &state_file {
        robot.persist_to(f.clone(), &site.id).await?;
    }

    let first_gap = c.get_mars_gap(pb::GetMarsGapRequest { site_id: site.id.clone(), structure_version: Some(1), overrides: None }).await?.into_inner();
    let first_nav =
        c.check_navigability(pb::CheckNavigabilityRequest { site_id: site.id.clone(), structure_version: Some(1), from: None }).await?.into_inner();
    let first_map = c.get_structure(pb::GetStructureRequest { site_id: site.id.clone(), version: Some(1) }).await?.into_inner();
    if let Some(d) = &spec.report_dir {
        let ov = Overlays { gap: Some(&first_gap), nav: Some(&first_nav), start: site.start.as_ref(), poses: &[] };
        site_picture(&d.join("before.png"), first_map.height_map.as_ref().context("structure without a map")?, &ov)?;
        site_picture(&d.join("before-true.png"), &pb::HeightMap::from(&robot.terrain().ground), &Overlays::default())?;
    }

    let mut state = Progress { initial_gap_litres: first_gap.gap_volume * 1e3, gap_litres: first_gap.gap_volume * 1e3, ..Progress::default() };
    let mut rows: Vec<StepRow> = Vec::new();
    let mut pending: Vec<(u64, pb::DepositionPlan, pb::MarsGap)> = Vec::new();
    let mut last_gap: Option<pb::MarsGap> = None;
    let mut last_nav: Option<pb::Navigability> = None;
    let report = {
        let robot_ref = &mut robot;
        let mut observe = |e: Event| {
            on_event(&e);
            match e {
                Event::Gap { gap, nav } => {
                    state.gap_litres = gap.gap_volume * 1e3;
                    state.message = if nav.reachable { "path found, driving".into() } else { format!("gap {:.2} l", gap.gap_volume * 1e3) };
                    last_gap = Some(gap.clone());
                    last_nav = Some(nav.clone());
                }
                Event::DriveFailed { final_drive, why } => {
                    state.message = format!("{} drive failed, back to building: {why}", if final_drive { "the final" } else { "a" });
                }
                Event::Step { log, plan, report } => {
                    state.steps += 1;
                    state.last_plan_ms = log.plan_ms;
                    let outcome = match log.outcome {
                        pb::PlacementOutcome::Placed => PLACED,
                        pb::PlacementOutcome::FailedPickup => "failed pickup",
                        pb::PlacementOutcome::FailedDeposition => FAILED_DEPOSITION,
                        _ => "unknown",
                    };
                    state.message = format!("step {}: {outcome}", report.sequence);
                    rows.push(StepRow {
                        step: report.sequence,
                        stone_id: log.stone_id.clone(),
                        stone: String::new(),
                        intended: log.intended.position.map(|p| [p.x, p.y, p.z]).unwrap_or_default(),
                        outcome: outcome.into(),
                        mass: 0.0,
                        plan_ms: log.plan_ms,
                        gap_litres: state.gap_litres,
                        success: plan.poses.first().map(|p| p.success_probability).unwrap_or_default(),
                        wall_ms: [log.wall_ms.gap_nav, log.wall_ms.register, log.wall_ms.plan, log.wall_ms.robot, log.wall_ms.report],
                    });
                    if let Some(g) = &last_gap {
                        pending.push((report.sequence, plan.clone(), g.clone()));
                    }
                }
                Event::Planned { plan, second_try } if plan.poses.is_empty() => {
                    state.message = format!("no pose for {} stone(s){}", plan.attempts.len(), if second_try { " (second try)" } else { "" });
                }
                Event::Planned { .. } => {}
                Event::MoreStones(n) => state.message = format!("asked for more stones: {n} came"),
                Event::Done(stop) => state.message = format!("{stop:?}"),
            }
            progress(&state);
        };
        build_observed(c, &site.id, robot_ref, &spec.budget, spec.sim.seed, &mut observe).await?
    };

    // Fill in the stones' names and masses from the server.
    let stones = cairn_client::list_stones(c, &site.id, false).await?;
    for (row, log) in rows.iter_mut().zip(&report.steps) {
        if let Some(s) = stones.iter().find(|s| s.id == log.stone_id) {
            row.stone = s.name.clone();
            row.mass = s.mass;
        }
    }
    // The lower bound in the stones this run deposited: the site's
    // placements name them (resumed runs included), the server's stones
    // carry their volumes, and GetMarsGap on the initial structure with
    // that mean gives the bound.
    let placed = cairn_client::construct::placements(c, &site.id).await?;
    let deposited: Vec<f64> = placed
        .iter()
        .filter(|p| matches!(p.outcome(), pb::PlacementOutcome::Placed | pb::PlacementOutcome::FailedDeposition))
        .filter_map(|p| stones.iter().find(|s| s.id == p.stone_id))
        .map(|s| s.volume)
        .collect();
    let mean_deposited_volume = if deposited.is_empty() { f64::NAN } else { deposited.iter().sum::<f64>() / deposited.len() as f64 };
    let (stone_lower_bound, packing_density) = if mean_deposited_volume > 0.0 {
        let overrides = pb::Parameters {
            mars: Some(pb::MarsParameters { mean_stone_volume: Some(mean_deposited_volume), ..Default::default() }),
            ..Default::default()
        };
        let g = c
            .get_mars_gap(pb::GetMarsGapRequest { site_id: site.id.clone(), structure_version: Some(1), overrides: Some(overrides) })
            .await
            .context("the lower bound in the deposited stones")?
            .into_inner();
        (g.stone_lower_bound, g.packing_density)
    } else {
        (f64::NAN, first_gap.packing_density)
    };
    let e = c.estimate_placement_noise(pb::EstimatePlacementNoiseRequest { site_id: site.id.clone() }).await?.into_inner();
    let record_noise = match (e.horizontal_sigma, e.yaw_sigma, e.bias) {
        (Some(horizontal_sigma), Some(yaw_sigma), Some(b)) => {
            Some(RecordNoise { observed: e.observed, outliers: e.outliers.unwrap_or(0), bias: (b.x, b.y), horizontal_sigma, yaw_sigma })
        }
        _ => None,
    };
    let stats = robot.stats();
    let (failed_drives, moved_by_final_drive) = drive_counters(&stats);
    let goal_reached = report.stop == Stop::GoalReached;
    let outcome = Outcome {
        experiment: spec.terrain.kind.number(),
        seed: spec.sim.seed,
        commit: env!("CAIRN_GIT_COMMIT").to_string(),
        code: env!("CAIRN_CODE_ID").to_string(),
        max_steps: spec.budget.max_steps,
        quarry: quarry_words(spec),
        site_id: site.id.clone(),
        stop: format!("{:?}", report.stop),
        goal_reached,
        drive_failure: robot.drive_failure(),
        depositions: stats.placed + stats.failed_depositions,
        total_weight: stats.deposited_mass,
        failed_pickups: stats.failed_pickups,
        failed_depositions: stats.failed_depositions,
        target_height: spec.terrain.target_height,
        stone_lower_bound,
        mean_deposited_volume,
        packing_density,
        failed_drives,
        moved_by_final_drive,
        initial_gap_litres: first_gap.gap_volume * 1e3,
        plan_ms_median: median(&rows.iter().map(|r| r.plan_ms).collect::<Vec<_>>()),
        wall_s: t0.elapsed().as_secs_f64(),
        stats,
        steps: rows,
        record_noise,
    };

    if let Some(d) = &spec.report_dir {
        let latest = c.get_structure(pb::GetStructureRequest { site_id: site.id.clone(), version: None }).await?.into_inner();
        let map = latest.height_map.as_ref().context("structure without a map")?;
        let ov = Overlays { gap: last_gap.as_ref(), nav: last_nav.as_ref(), start: site.start.as_ref(), poses: &[] };
        site_picture(&d.join("after.png"), map, &ov)?;
        site_picture(&d.join("after-true.png"), &pb::HeightMap::from(&robot.true_surface()), &Overlays { nav: last_nav.as_ref(), ..Overlays::default() })?;
        if spec.placement_pictures {
            for (seq, plan, gap) in &pending {
                let version = placed.iter().find(|p| p.sequence == *seq).map(|p| p.structure_version);
                let map = c.get_structure(pb::GetStructureRequest { site_id: site.id.clone(), version }).await?.into_inner();
                let ov = Overlays { gap: Some(gap), nav: None, start: site.start.as_ref(), poses: &plan.poses };
                site_picture(&d.join(format!("step-{seq:03}.png")), map.height_map.as_ref().context("structure without a map")?, &ov)?;
            }
        }
        reliability_picture(&d.join("reliability.png"), &calibration(&outcome.steps))?;
        std::fs::write(d.join("summary.md"), summary(spec, &outcome, spec.placement_pictures))?;
        std::fs::write(d.join("outcome.json"), serde_json::to_vec_pretty(&outcome)?)?;
    }
    Ok(outcome)
}

/// [`StepRow::outcome`] of a placed stone.
const PLACED: &str = "placed";
/// [`StepRow::outcome`] of a failed deposition.
const FAILED_DEPOSITION: &str = "failed deposition";

/// Bins of the reliability diagram of level 5's success probability.
pub const CALIBRATION_BINS: usize = 10;

/// One bin of the reliability diagram: the depositions whose chosen pose
/// had a level-5 success probability in `[lo, hi)` (the last bin closed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationBin {
    /// The bin's bounds.
    pub lo: f64,
    /// The bin's upper bound.
    pub hi: f64,
    /// Depositions in it.
    pub n: usize,
    /// Of those, placed (within the deposition tolerance).
    pub placed: usize,
    /// Their mean predicted success probability.
    pub predicted: f64,
}

impl CalibrationBin {
    /// The observed success share.
    pub fn observed(&self) -> f64 {
        self.placed as f64 / self.n as f64
    }
}

/// How well level 5's success probability predicts the depositions that
/// succeed: its reliability diagram and the expected calibration error,
/// `sum over bins of n_b / N * |observed_b - predicted_b|`.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// The non-empty bins, in order.
    pub bins: Vec<CalibrationBin>,
    /// Depositions with a success probability.
    pub n: usize,
    /// The expected calibration error; NaN without depositions.
    pub ece: f64,
}

/// The calibration over every deposition (placed or failed; pickups are
/// not depositions) of `steps` whose plan had a success probability.
pub fn calibration<'a>(steps: impl IntoIterator<Item = &'a StepRow>) -> Calibration {
    let mut bins: Vec<(usize, usize, f64)> = vec![(0, 0, 0.0); CALIBRATION_BINS];
    for r in steps {
        let placed = match r.outcome.as_str() {
            PLACED => true,
            FAILED_DEPOSITION => false,
            _ => continue,
        };
        if !(0.0..=1.0).contains(&r.success) {
            continue;
        }
        let b = ((r.success * CALIBRATION_BINS as f64) as usize).min(CALIBRATION_BINS - 1);
        bins[b].0 += 1;
        bins[b].1 += placed as usize;
        bins[b].2 += r.success;
    }
    let n: usize = bins.iter().map(|b| b.0).sum();
    let bins: Vec<CalibrationBin> = bins
        .into_iter()
        .enumerate()
        .filter(|(_, b)| b.0 > 0)
        .map(|(i, (count, placed, sum))| CalibrationBin {
            lo: i as f64 / CALIBRATION_BINS as f64,
            hi: (i + 1) as f64 / CALIBRATION_BINS as f64,
            n: count,
            placed,
            predicted: sum / count as f64,
        })
        .collect();
    let ece = if n == 0 { f64::NAN } else { bins.iter().map(|b| b.n as f64 / n as f64 * (b.observed() - b.predicted).abs()).sum() };
    Calibration { bins, n, ece }
}

/// [`Calibration`] as a reliability diagram (PNG), its error in the caption.
pub fn reliability_picture(path: &std::path::Path, cal: &Calibration) -> Result<()> {
    let bins: Vec<(f64, f64, f64, f64, usize)> = cal.bins.iter().map(|b| (b.lo, b.hi, b.predicted, b.observed(), b.n)).collect();
    let caption = format!("level 5 success probability, {} depositions: expected calibration error {}", cal.n, num(cal.ece, 3));
    cairn_client::render::reliability_picture(path, &bins, &caption)
}

/// The report's markdown.
pub fn summary(spec: &Spec, o: &Outcome, pictures: bool) -> String {
    let mut s = String::new();
    let k = spec.terrain.kind;
    let _ = writeln!(s, "# Cairn: experiment {} ({}), seed {}\n", o.experiment, k.describe(), o.seed);
    let _ = writeln!(s, "Site `{}`. Stopped: **{}**. Goal reached: **{}**.\n", o.site_id, o.stop, if o.goal_reached { "yes" } else { "no" });
    let ablated = spec.sim.ablation.describe();
    if !ablated.is_empty() {
        let _ = writeln!(s, "**Ablation** (diagnosis only, a world kinder than the real one): the robot was given {ablated}.\n");
    }
    if let Some(why) = &o.drive_failure {
        let _ = writeln!(s, "The path the planner found failed on the true surface: {why}.\n");
    }
    let _ = writeln!(s, "| depositions | total weight (kg) | failed pickups | failed depositions | target height (cm) | goal reached |");
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    let _ = writeln!(
        s,
        "| {} | {:.3} | {} | {} | {:.0} | {} |\n",
        o.depositions,
        o.total_weight,
        o.failed_pickups,
        o.failed_depositions,
        o.target_height * 100.0,
        if o.goal_reached { "yes" } else { "no" }
    );
    let _ = writeln!(
        s,
        "- Initial MARS gap: {:.2} l; lower bound on stones in the mean deposited stone ({:.1} cm^3): {:.1}; depositions over the bound: {:.2}.",
        o.initial_gap_litres,
        o.mean_deposited_volume * 1e6,
        o.stone_lower_bound,
        o.ratio()
    );
    let _ = writeln!(s, "- Median planning time per step: {:.0} ms. Wall clock: {:.0} s.", o.plan_ms_median, o.wall_s);
    let dev = median(&o.stats.deviations);
    let _ = writeln!(
        s,
        "- Median distance from the intended to the resting pose: {:.1} mm; placements that moved an earlier stone: {}.\n",
        dev * 1e3,
        o.stats.disturbing_placements
    );
    let cal = calibration(&o.steps);
    if cal.n > 0 {
        let _ = writeln!(
            s,
            "- Level 5's success probability against what happened ({} depositions): expected calibration error {:.3}; {} ([reliability.png](reliability.png)).\n",
            cal.n,
            cal.ece,
            cal.bins.iter().map(|b| format!("{}/{} placed at {:.2}", b.placed, b.n, b.predicted)).collect::<Vec<_>>().join(", ")
        );
    }
    if let Some(n) = &o.record_noise {
        let sim = &spec.sim;
        let own = sim.release_position_sigma.hypot(sim.stand_position_sigma);
        let own_yaw = sim.release_rotation_sigma.hypot(sim.stand_yaw_sigma);
        let _ = writeln!(
            s,
            "- The release error the placement reports show (EstimatePlacementNoise, {} observed, {} outliers): {:.1} mm per axis about a bias of ({:.1}, {:.1}) mm, and {:.1} deg of yaw. \
             The robot's own errors (gripper and stand) make at least {:.1} mm and {:.1} deg: the rest is the planner's prediction error.\n",
            n.observed,
            n.outliers,
            n.horizontal_sigma * 1e3,
            n.bias.0 * 1e3,
            n.bias.1 * 1e3,
            n.yaw_sigma.to_degrees(),
            own * 1e3,
            own_yaw.to_degrees()
        );
    }
    let _ = writeln!(s, "## Pictures\n");
    let _ = writeln!(s, "Before (as scanned, with the MARS gap, t* and the best partial path):\n\n![before](before.png)\n");
    let _ = writeln!(s, "After (as scanned, with the final gap and the path):\n\n![after](after.png)\n");
    let _ = writeln!(s, "The true surface before and after, with the path driven:\n\n![before](before-true.png) ![after](after-true.png)\n");
    let _ = writeln!(s, "## Steps\n");
    let col = |k: usize| median(&o.steps.iter().map(|r| r.wall_ms[k]).collect::<Vec<_>>());
    let _ = writeln!(
        s,
        "Median wall-clock time of a step's parts, ms: gap and navigability {:.0}, registering stones {:.0}, planning {:.0}, robot (pick, place, physics, rescan) {:.0}, report {:.0}.\n",
        col(0),
        col(1),
        col(2),
        col(3),
        col(4)
    );
    let _ = writeln!(s, "| step | stone | mass (g) | outcome | plan (ms) | gap before (l) | level-5 success |{}", if pictures { " picture |" } else { "" });
    let _ = writeln!(s, "|---|---|---|---|---|---|---|{}", if pictures { "---|" } else { "" });
    for r in &o.steps {
        let pic = if pictures { format!(" [png](step-{:03}.png) |", r.step) } else { String::new() };
        let _ = writeln!(s, "| {} | {} | {:.0} | {} | {:.0} | {:.3} | {:.2} |{pic}", r.step, r.stone, r.mass * 1e3, r.outcome, r.plan_ms, r.gap_litres, r.success);
    }
    s
}

// docs/EXPERIMENTS.md, from the outcomes of `cairn-sim experiments`.

/// One row of the paper's Table I.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperRow {
    /// Depositions.
    pub depositions: u32,
    /// Their total weight, kg.
    pub total_weight: f64,
    /// Failed pickups.
    pub failed_pickups: u32,
    /// Failed depositions.
    pub failed_depositions: u32,
    /// Target height, cm.
    pub target_cm: u32,
    /// Whether the robot reached the target.
    pub goal_reached: bool,
}

impl PaperRow {
    /// Total weight over depositions, kg.
    pub fn kg_per_stone(&self) -> f64 {
        self.total_weight / self.depositions as f64
    }
}

const fn paper(depositions: u32, total_weight: f64, failed_pickups: u32, failed_depositions: u32, target_cm: u32, goal_reached: bool) -> PaperRow {
    PaperRow { depositions, total_weight, failed_pickups, failed_depositions, target_cm, goal_reached }
}

/// The paper's Table I, experiments 1 to 5.
pub const PAPER: [PaperRow; 5] =
    [paper(72, 7.0, 2, 2, 13, true), paper(44, 4.37, 1, 4, 13, true), paper(74, 7.2, 1, 6, 18, false), paper(45, 4.028, 2, 2, 13, true), paper(21, 1.691, 3, 2, 13, true)];

/// How the runs of a doc were made, besides their outcomes.
#[derive(Debug, Clone, Default)]
pub struct DocMeta {
    /// The command as run, `cairn-sim experiments --runs 3`.
    pub command: String,
    /// The git commit the binary was built from: `abc1234`, `abc1234-dirty`
    /// or `unknown`.
    pub commit: String,
    /// The build profile, `release` or `dev`.
    pub profile: String,
    /// Cores the process could use.
    pub cores: usize,
    /// The processor and the system, in words.
    pub machine: String,
    /// When the runs started, UTC.
    pub date: String,
    /// Wall-clock time of the runs, s (the sum of their own times, so
    /// that runs carried on with `--reuse` count once).
    pub wall_s: f64,
    /// Runs per kind (seeds 1..=runs).
    pub runs: u32,
    /// Most placement attempts per run.
    pub max_steps: u32,
    /// The server the runs used, in words.
    pub server: String,
}

/// The median and the range (min to max) of a quantity over runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spread {
    /// Median.
    pub median: f64,
    /// Smallest.
    pub min: f64,
    /// Largest.
    pub max: f64,
}

impl Spread {
    /// Over the finite values of `v` (all NaN when there are none).
    pub fn of(v: &[f64]) -> Self {
        let f: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        if f.is_empty() {
            return Self { median: f64::NAN, min: f64::NAN, max: f64::NAN };
        }
        Self { median: median(&f), min: f.iter().copied().fold(f64::INFINITY, f64::min), max: f.iter().copied().fold(f64::NEG_INFINITY, f64::max) }
    }
}

impl Outcome {
    /// Total weight over depositions, kg (NaN without depositions).
    pub fn kg_per_stone(&self) -> f64 {
        if self.depositions > 0 { self.total_weight / self.depositions as f64 } else { f64::NAN }
    }
}

/// One kind's runs, summarised.
#[derive(Debug, Clone, PartialEq)]
pub struct KindSummary {
    /// Experiment number.
    pub experiment: u32,
    /// Runs of the kind.
    pub runs: usize,
    /// Runs that reached the goal.
    pub reached: usize,
    /// Target height, m.
    pub target_height: f64,
    /// Depositions.
    pub depositions: Spread,
    /// Total weight, kg.
    pub total_weight: Spread,
    /// Each run's kg per deposition.
    pub kg_per_stone: Spread,
    /// Failed depositions.
    pub failed_depositions: Spread,
    /// Failed pickups.
    pub failed_pickups: Spread,
    /// Each run's median plan time per step, s.
    pub plan_s: Spread,
    /// Failed drives.
    pub failed_drives: Spread,
    /// Placements that moved an earlier stone (more than 5 mm).
    pub moved_earlier: Spread,
    /// Stones moved under the final drive.
    pub moved_by_final_drive: Spread,
    /// Median distance from the intended to the resting pose over all the
    /// kind's depositions, m.
    pub deviation_median: f64,
    /// Its 90th percentile, m.
    pub deviation_p90: f64,
}

/// The outcomes by kind, in experiment order.
pub fn kind_summaries(outcomes: &[Outcome]) -> Vec<KindSummary> {
    let mut kinds: Vec<u32> = outcomes.iter().map(|o| o.experiment).collect();
    kinds.sort_unstable();
    kinds.dedup();
    kinds
        .into_iter()
        .map(|k| {
            let os: Vec<&Outcome> = outcomes.iter().filter(|o| o.experiment == k).collect();
            let over = |f: &dyn Fn(&Outcome) -> f64| Spread::of(&os.iter().map(|o| f(o)).collect::<Vec<_>>());
            let deviations: Vec<f64> = os.iter().flat_map(|o| o.stats.deviations.iter().copied()).collect();
            KindSummary {
                experiment: k,
                runs: os.len(),
                reached: os.iter().filter(|o| o.goal_reached).count(),
                target_height: os[0].target_height,
                depositions: over(&|o| o.depositions as f64),
                total_weight: over(&|o| o.total_weight),
                kg_per_stone: over(&|o| o.kg_per_stone()),
                failed_depositions: over(&|o| o.failed_depositions as f64),
                failed_pickups: over(&|o| o.failed_pickups as f64),
                plan_s: over(&|o| o.plan_ms_median / 1e3),
                failed_drives: over(&|o| o.failed_drives as f64),
                moved_earlier: over(&|o| o.stats.disturbing_placements as f64),
                moved_by_final_drive: over(&|o| o.moved_by_final_drive as f64),
                deviation_median: median(&deviations),
                deviation_p90: percentile(&deviations, 90.0),
            }
        })
        .collect()
}

/// The numbers of the doc's Overall line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Overall {
    /// Depositions over all runs.
    pub depositions: u32,
    /// Runs.
    pub runs: usize,
    /// Failed depositions over all runs.
    pub failed_depositions: u32,
    /// Runs that reached the goal.
    pub reached: usize,
}

impl Overall {
    /// Over `outcomes`.
    pub fn of(outcomes: &[Outcome]) -> Self {
        Self {
            depositions: outcomes.iter().map(|o| o.depositions).sum(),
            runs: outcomes.len(),
            failed_depositions: outcomes.iter().map(|o| o.failed_depositions).sum(),
            reached: outcomes.iter().filter(|o| o.goal_reached).count(),
        }
    }

    /// Failed depositions over depositions, % (0 without depositions).
    pub fn failed_percent(&self) -> f64 {
        if self.depositions > 0 { 100.0 * self.failed_depositions as f64 / self.depositions as f64 } else { 0.0 }
    }

    /// `Overall: N depositions over R runs, M failed depositions (X %), G of R reached the goal`.
    pub fn line(&self) -> String {
        format!(
            "Overall: {} depositions over {} runs, {} failed depositions ({:.1} %), {} of {} reached the goal",
            self.depositions,
            self.runs,
            self.failed_depositions,
            self.failed_percent(),
            self.reached,
            self.runs
        )
    }
}

/// A goal of the issue, what was measured against it, and whether it was met.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// The goal, in words.
    pub goal: String,
    /// The measurement, in words.
    pub measured: String,
    /// Met.
    pub met: bool,
}

/// The goals: every kind reaches its goal in at least 2 of 3 seeds (two
/// thirds of its runs, rounded up, for other counts); failed depositions
/// at most 10 % over all runs; per kind median depositions at most the
/// paper's in at least 3 of 5 kinds (three fifths of the kinds run,
/// rounded up, when fewer ran).
pub fn goals(outcomes: &[Outcome]) -> Vec<Verdict> {
    let kinds = kind_summaries(outcomes);
    let mut out = Vec::new();

    let per_kind = |k: &KindSummary| (2 * k.runs).div_ceil(3);
    let all_three = kinds.iter().all(|k| k.runs == 3);
    out.push(Verdict {
        goal: format!(
            "every kind reaches its goal in at least 2 of 3 seeds{}",
            if all_three || kinds.is_empty() { String::new() } else { " (two thirds of its runs, rounded up)".to_string() }
        ),
        measured: if kinds.is_empty() {
            "no runs".to_string()
        } else {
            kinds.iter().map(|k| format!("{}: {} of {}", k.experiment, k.reached, k.runs)).collect::<Vec<_>>().join(", ")
        },
        met: !kinds.is_empty() && kinds.iter().all(|k| k.reached >= per_kind(k)),
    });

    let all = Overall::of(outcomes);
    let (paper_failed, paper_deps) = PAPER.iter().fold((0, 0), |(f, d), p| (f + p.failed_depositions, d + p.depositions));
    out.push(Verdict {
        goal: format!(
            "failed depositions at most 10 % over all runs (paper: {paper_failed} of {paper_deps}, {:.1} %)",
            100.0 * paper_failed as f64 / paper_deps as f64
        ),
        measured: if all.depositions > 0 {
            format!("{} of {} = {:.1} %", all.failed_depositions, all.depositions, all.failed_percent())
        } else {
            "no depositions".to_string()
        },
        met: all.depositions > 0 && 10 * all.failed_depositions <= all.depositions,
    });

    let compared: Vec<(u32, f64, u32)> = kinds
        .iter()
        .filter_map(|k| PAPER.get((k.experiment as usize).checked_sub(1)?).map(|p| (k.experiment, k.depositions.median, p.depositions)))
        .collect();
    let within = compared.iter().filter(|(_, m, p)| *m <= *p as f64).count();
    let need = (3 * compared.len()).div_ceil(5);
    out.push(Verdict {
        goal: format!(
            "stones used at most the paper's count in at least 3 of 5 kinds (per kind median depositions vs the paper's){}",
            if compared.len() == 5 || compared.is_empty() { String::new() } else { format!("; {} kind(s) ran: at least {need}", compared.len()) }
        ),
        measured: if compared.is_empty() {
            "no runs".to_string()
        } else {
            format!(
                "{within} of {} kinds: {}",
                compared.len(),
                compared.iter().map(|(k, m, p)| format!("{k}: {} {} {p}", count(*m), if *m <= *p as f64 { "<=" } else { ">" })).collect::<Vec<_>>().join(", ")
            )
        },
        met: !compared.is_empty() && within >= need,
    });

    // Issue 17's: the plans' predictions.
    out.push(Verdict {
        goal: "failed depositions at most 6 % over all runs (the paper's rate: how well the plans predict)".to_string(),
        measured: if all.depositions > 0 {
            format!("{} of {} = {:.1} %", all.failed_depositions, all.depositions, all.failed_percent())
        } else {
            "no depositions".to_string()
        },
        met: all.depositions > 0 && 100 * all.failed_depositions <= 6 * all.depositions,
    });
    let cal = calibration(outcomes.iter().flat_map(|o| &o.steps));
    out.push(Verdict {
        goal: "expected calibration error of level 5's success probability at most 0.1".to_string(),
        measured: if cal.n > 0 { format!("{} over {} depositions", num(cal.ece, 3), cal.n) } else { "no depositions".to_string() },
        met: cal.n > 0 && cal.ece <= 0.1,
    });
    out
}

/// `x` with `d` decimals, or `-` when it is not finite.
fn num(x: f64, d: usize) -> String {
    if x.is_finite() { format!("{x:.d$}") } else { "-".to_string() }
}

/// A count, or a median of counts (one decimal when it falls between).
fn count(x: f64) -> String {
    if !x.is_finite() {
        "-".to_string()
    } else if x.fract() == 0.0 {
        format!("{x:.0}")
    } else {
        format!("{x:.1}")
    }
}

/// `median (min-max)`, or the median alone when the runs agree (as
/// written).
fn spread(s: Spread, f: &dyn Fn(f64) -> String) -> String {
    let (lo, hi) = (f(s.min), f(s.max));
    if !s.median.is_finite() || lo == hi { f(s.median) } else { format!("{} ({lo}-{hi})", f(s.median)) }
}

fn yes(b: bool) -> &'static str {
    if b { "Yes" } else { "No" }
}

/// `cairn-sim experiments`'s command as `cargo run` gives it from a checkout.
fn cargo_command(command: &str, profile: &str) -> String {
    let release = if profile == "release" { "--release " } else { "" };
    match command.strip_prefix("cairn-sim ") {
        Some(rest) => format!("cargo run {release}-p cairn-sim -- {rest}"),
        None => command.to_string(),
    }
}

/// docs/EXPERIMENTS.md: the runs, per kind the median and the range, the
/// paper's Table I beside it, the goals' verdicts and the Overall line,
/// then how to read it. A pure function of the outcomes and `meta`.
pub fn experiments_doc(outcomes: &[Outcome], meta: &DocMeta) -> String {
    let mut s = String::new();
    let mut rows: Vec<&Outcome> = outcomes.iter().collect();
    rows.sort_by_key(|o| (o.experiment, o.seed));
    let kinds = kind_summaries(outcomes);
    let kind_list = kinds.iter().map(|k| k.experiment.to_string()).collect::<Vec<_>>().join(", ");

    let _ = writeln!(s, "# Experiments: the simulated Table I\n");
    let _ = writeln!(s, "Written by `cairn-sim experiments` (`experiment::experiments_doc`); rerun the command below rather than edit it.\n");
    let _ = writeln!(s, "- Command: `{}` ({} build; from a checkout: `{}`)", meta.command, meta.profile, cargo_command(&meta.command, &meta.profile));
    let _ = writeln!(s, "- Commit: `{}`", meta.commit);
    let mut others: Vec<&str> = outcomes.iter().map(|o| o.commit.as_str()).filter(|c| *c != meta.commit).collect();
    others.sort_unstable();
    others.dedup();
    if !others.is_empty() {
        let list = others.iter().map(|c| format!("`{c}`")).collect::<Vec<_>>().join(", ");
        let _ = writeln!(s, "- Runs carried on with `--reuse` from commit(s) {list}, built from the same code (`CAIRN_CODE_ID`; they differ only outside the crates)");
    }
    let _ = writeln!(s, "- Machine: {} cores; {}", meta.cores, meta.machine);
    let _ = writeln!(s, "- Date: {} (start)", meta.date);
    let _ = writeln!(
        s,
        "- Total wall time: {:.1} min ({} run(s): kind(s) {kind_list}, {} each, at most {} placement attempts per run)",
        meta.wall_s / 60.0,
        outcomes.len(),
        if meta.runs == 1 { "seed 1".to_string() } else { format!("seeds 1 to {}", meta.runs) },
        meta.max_steps
    );
    let _ = writeln!(s, "- Server: {}\n", meta.server);

    let sim = crate::SimConfig::default();
    let p = fast_parameters();
    let search = p.search.unwrap_or_default();
    let filter = p.filter.unwrap_or_default();
    let mars = p.mars.unwrap_or_default();
    let rover = sim_rover();
    let _ = writeln!(
        s,
        "Each run is a fresh site with the simulated robot of `sim/src` (docs/ARCHITECTURE.md): real stone meshes from \
         `data/stones` scaled to the paper's sizes and scanned by the virtual camera, {} stones in view with the largest \
         tried first, placed with gripper noise ({:.0} mm, {:.0} deg) into a rapier world at 10 ms steps, rescanned with \
         {:.0} mm noise; the rover on {:.0} cm wheels. The planner uses the sites' stored settings (`point_stride` {:.0} cm, \
         {} pose inits, {} level-5 samples, level 5's fine pass on {} poses at {} s steps, `filter.accept_success` {}, `filter.max_settle_drop` {:.0} mm, `search.placed_move_tolerance` {} m, {} mesh samples per scanned stone, `mars.rise_tolerance` {:.0} mm, \
         `mars.nav_height_margin` {:.0} mm, ramps at {:.0} deg). A run stops when the robot \
         reaches the goal, after {} placement attempts, after {:.0} min, or when {} plans in a row (4 stones each) find no pose.\n",
        sim.visible,
        sim.release_position_sigma * 1e3,
        sim.release_rotation_sigma.to_degrees(),
        sim.structure_noise * 1e3,
        rover.wheel_radius * 1e2,
        search.point_stride.unwrap_or(f64::NAN) * 1e2,
        search.pose_inits.map_or("-".to_string(), |n| n.to_string()),
        filter.dyn_samples.map_or("-".to_string(), |n| n.to_string()),
        filter.refine_poses.unwrap_or(cairn_core::params::Params::default().filter.refine_poses),
        filter.refine_time_step.unwrap_or(cairn_core::params::Params::default().filter.refine_time_step),
        filter.accept_success.map_or("-".to_string(), |a| a.to_string()),
        filter.max_settle_drop.unwrap_or(cairn_core::params::Params::default().filter.max_settle_drop) * 1e3,
        search.placed_move_tolerance.map_or("0".to_string(), |t| t.to_string()),
        SCAN_MESH_SAMPLES,
        mars.rise_tolerance.unwrap_or(f64::NAN) * 1e3,
        mars.nav_height_margin.unwrap_or(f64::NAN) * 1e3,
        rover.max_slope.atan().to_degrees(),
        meta.max_steps,
        RUN_TIME_BUDGET.as_secs_f64() / 60.0,
        FRUITLESS_PLANS
    );

    let _ = writeln!(s, "## Runs\n");
    let _ = writeln!(
        s,
        "| exp | seed | depositions | total weight (kg) | kg per stone | failed pickups | failed depositions | failed drives | \
         moved an earlier stone | moved by final drive | rest deviation, median (mm) | rest deviation, p90 (mm) | target height (cm) | goal reached | \
         plan time per step, median (s) | mean deposited stone (cm^3) | MARS lower bound (stones) | depositions / bound | \
         wall clock (s) | stop |"
    );
    let _ = writeln!(s, "|{}", "---|".repeat(20));
    for o in &rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.3} | {} | {} | {} | {} | {} | {} | {} | {} | {:.0} | {} | {} | {} | {} | {} | {:.0} | {} |",
            o.experiment,
            o.seed,
            o.depositions,
            o.total_weight,
            num(o.kg_per_stone(), 3),
            o.failed_pickups,
            o.failed_depositions,
            o.failed_drives,
            o.stats.disturbing_placements,
            o.moved_by_final_drive,
            num(median(&o.stats.deviations) * 1e3, 1),
            num(percentile(&o.stats.deviations, 90.0) * 1e3, 1),
            o.target_height * 100.0,
            yes(o.goal_reached),
            num(o.plan_ms_median / 1e3, 2),
            num(o.mean_deposited_volume * 1e6, 1),
            num(o.stone_lower_bound, 1),
            num(o.ratio(), 2),
            o.wall_s,
            o.stop
        );
    }

    let _ = writeln!(s, "\n## Per kind: median (min-max over the seeds)\n");
    let _ = writeln!(
        s,
        "| exp | runs | depositions | total weight (kg) | kg per stone | failed depositions | failed pickups | goal reached | \
         plan time per step (s) | failed drives | moved an earlier stone | moved by final drive | rest deviation, median (mm) | \
         rest deviation, p90 (mm) |"
    );
    let _ = writeln!(s, "|{}", "---|".repeat(14));
    let kg = |x: f64| num(x, 3);
    let secs = |x: f64| num(x, 2);
    for k in &kinds {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} of {} | {} | {} | {} | {} | {} | {} |",
            k.experiment,
            k.runs,
            spread(k.depositions, &count),
            spread(k.total_weight, &kg),
            spread(k.kg_per_stone, &kg),
            spread(k.failed_depositions, &count),
            spread(k.failed_pickups, &count),
            k.reached,
            k.runs,
            spread(k.plan_s, &secs),
            spread(k.failed_drives, &count),
            spread(k.moved_earlier, &count),
            spread(k.moved_by_final_drive, &count),
            num(k.deviation_median * 1e3, 1),
            num(k.deviation_p90 * 1e3, 1)
        );
    }

    let _ = writeln!(s, "\n## Beside the paper's Table I\n");
    let _ = writeln!(s, "Cairn's figures are the per-kind medians above; the paper ran each experiment once.\n");
    let _ = writeln!(
        s,
        "| exp | target height (cm) | depositions: paper | Cairn | total weight (kg): paper | Cairn | kg per stone: paper | Cairn | \
         failed pickups: paper | Cairn | failed depositions: paper | Cairn | goal reached: paper | Cairn |"
    );
    let _ = writeln!(s, "|{}", "---|".repeat(14));
    for (i, p) in PAPER.iter().enumerate() {
        let k = kinds.iter().find(|k| k.experiment as usize == i + 1);
        let c = |f: &dyn Fn(&KindSummary) -> String| k.map_or("-".to_string(), f);
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {:.3} | {} | {} | {} | {} | {} | {} | {} |",
            i + 1,
            p.target_cm,
            p.depositions,
            c(&|k| count(k.depositions.median)),
            p.total_weight,
            c(&|k| kg(k.total_weight.median)),
            p.kg_per_stone(),
            c(&|k| kg(k.kg_per_stone.median)),
            p.failed_pickups,
            c(&|k| count(k.failed_pickups.median)),
            p.failed_depositions,
            c(&|k| count(k.failed_depositions.median)),
            yes(p.goal_reached),
            c(&|k| format!("{} of {}", k.reached, k.runs))
        );
    }

    let cal = calibration(outcomes.iter().flat_map(|o| &o.steps));
    let _ = writeln!(s, "\n## Calibration of level 5\n");
    let _ = writeln!(
        s,
        "Every deposition of the runs, binned by the level-5 success probability of its chosen pose, against the share that \
         came to rest within {:.0} cm (level 5 counts a sample valid within `filter.dyn_tolerance`, {:.0} cm by default). \
         The probability is (k + 1) / (n + 2) for k of the n level-5 samples valid (docs/ALGORITHMS.md, \"Level 5's success \
         probability\"). The reliability diagram is [images/reliability.png](images/reliability.png).\n",
        sim.deposition_tolerance * 1e2,
        filter.dyn_tolerance.unwrap_or(0.01) * 1e2
    );
    let _ = writeln!(s, "| success probability | depositions | mean predicted | placed | observed share |\n|---|---|---|---|---|");
    for b in &cal.bins {
        let _ = writeln!(s, "| {:.1}-{:.1} | {} | {:.3} | {} | {:.3} |", b.lo, b.hi, b.n, b.predicted, b.placed, b.observed());
    }
    let _ = writeln!(s, "\nExpected calibration error: {}", num(cal.ece, 3));
    let _ = writeln!(s, "\n## Against the goals\n");
    let _ = writeln!(s, "| goal | measured | verdict |\n|---|---|---|");
    for g in goals(outcomes) {
        let _ = writeln!(s, "| {} | {} | {} |", g.goal, g.measured, if g.met { "met" } else { "not met" });
    }
    let _ = writeln!(s, "\n{}\n", Overall::of(outcomes).line());

    let _ = writeln!(s, "## Reading the tables\n");
    let _ = writeln!(
        s,
        "- A deposition is a stone put on the structure; a **failed deposition** is one that came to rest more than {:.0} cm \
         from its intended pose (or off the map) in the true physics. Failed pickups are not depositions. **Goal reached**: \
         the robot drove over the target on the true surface.\n\
         - **Spread**: per kind, the median of the runs and in brackets the smallest and the largest run (min-max, not an IQR: \
         with 3 seeds an IQR would say little more); a lone figure when the runs agree or there is one. A median of counts \
         over an even number of runs can end in .5.\n\
         - **kg per stone** is the total weight over the depositions, per run (per kind, the median of the runs'; the \
         paper's from its Table I).\n\
         - **Rest deviation** is the distance from the intended (predicted rest) pose to where the stone came to rest in \
         the true physics, per deposition; the median and the 90th percentile (nearest rank) of a run's depositions, per \
         kind of all its runs' depositions pooled.\n\
         - **Failed drives**: drives that did not arrive on the true surface (to a stand pose, after which the stone went \
         back to the quarry, or to the target), after each of which the robot went back to building. **Moved by final \
         drive**: stones the final drive moved, counted only when it runs in physics (`--physics-drive`, off for these \
         runs: the rigid rover has no suspension; `SimConfig::physics_drive`), so 0 here. **Moved an earlier \
         stone**: placements after which a stone placed before had moved more than 5 mm in the true physics.\n\
         - **MARS lower bound** is the server's `stone_lower_bound` for the initial structure in the stones this run \
         deposited: the gap volume over (the mean volume of the deposited stones x packing {}). The target can become \
         reachable before the gap is filled to u, so a ratio under 1 is no contradiction: the bound estimates the material \
         for the full MARS, not what this loop needs.\n\
         - **Plan time** is the server's PlanDeposition total per step, the median of a run (per kind, the median and range \
         of the runs' medians); the per-step wall-clock split (gap and navigability, registration, planning, robot, report) \
         is in each run's `summary.md` in the report folder.",
        sim.deposition_tolerance * 1e2,
        rows.iter().map(|o| o.packing_density).find(|p| p.is_finite() && *p > 0.0).map_or("-".to_string(), |p| format!("{p}"))
    );
    s
}

/// `unix_s` seconds after 1970 as `YYYY-MM-DD HH:MM UTC`.
pub fn utc_datetime(unix_s: i64) -> String {
    let (days, secs) = (unix_s.div_euclid(86_400), unix_s.rem_euclid(86_400));
    // Days to the civil date (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02} {:02}:{:02} UTC", secs / 3600, secs % 3600 / 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hand-made outcome: `deps` depositions of 50 g, `failed` of them failed.
    fn outcome(experiment: u32, seed: u64, deps: u32, failed: u32, reached: bool) -> Outcome {
        Outcome {
            experiment,
            seed,
            commit: "abc1234".into(),
            code: "0123456789ab".into(),
            max_steps: 200,
            quarry: "shipped".into(),
            site_id: format!("site-{experiment}-{seed}"),
            stop: if reached { "GoalReached".into() } else { "MaxSteps".into() },
            goal_reached: reached,
            drive_failure: None,
            depositions: deps,
            total_weight: 0.05 * deps as f64,
            failed_pickups: seed as u32,
            failed_depositions: failed,
            target_height: if experiment == 3 { 0.18 } else { 0.13 },
            stone_lower_bound: 100.0,
            mean_deposited_volume: 2e-5,
            packing_density: 0.6,
            failed_drives: 0,
            moved_by_final_drive: 0,
            initial_gap_litres: 1.2,
            plan_ms_median: 1000.0 * seed as f64,
            wall_s: 60.0,
            stats: SimStats { deviations: (1..=10).map(|i| i as f64 * 1e-3).collect(), disturbing_placements: seed as u32 + 2, ..SimStats::default() },
            steps: Vec::new(),
            record_noise: None,
        }
    }

    fn meta() -> DocMeta {
        DocMeta {
            command: "cairn-sim experiments --runs 3".into(),
            commit: "abc1234".into(),
            profile: "release".into(),
            cores: 2,
            machine: "test cpu; linux x86_64".into(),
            date: "2024-01-02 03:04 UTC".into(),
            wall_s: 600.0,
            runs: 3,
            max_steps: 200,
            server: "embedded".into(),
        }
    }

    /// Five kinds, three seeds each. Kind 1: 50, 60, 70 depositions, all
    /// reached; kind 2: 40, 45, 50, one reached; kinds 3 to 5: 80, 80, 80,
    /// all reached. Failed: 2 per run.
    fn fifteen() -> Vec<Outcome> {
        let mut v = Vec::new();
        // Out of order on purpose: the doc sorts by kind and seed.
        for k in (1..=5).rev() {
            for seed in [3, 1, 2] {
                let (deps, reached) = match k {
                    1 => (40 + 10 * seed as u32, true),
                    2 => (35 + 5 * seed as u32, seed == 2),
                    _ => (80, true),
                };
                v.push(outcome(k, seed, deps, 2, reached));
            }
        }
        v
    }

    #[test]
    fn percentile_is_by_nearest_rank() {
        let v: Vec<f64> = (1..=20).map(f64::from).collect();
        assert_eq!(percentile(&v, 90.0), 18.0);
        assert_eq!(percentile(&v, 50.0), 10.0);
        assert_eq!(percentile(&v, 100.0), 20.0);
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert_eq!(percentile(&[3.0], 90.0), 3.0);
        assert!(percentile(&[], 90.0).is_nan());
    }

    #[test]
    fn the_overall_line_counts_every_run() {
        let o = Overall::of(&fifteen());
        // 50+60+70 + 40+45+50 + 3*3*80 = 180 + 135 + 720 = 1035; 30 failed.
        assert_eq!(o, Overall { depositions: 1035, runs: 15, failed_depositions: 30, reached: 13 });
        assert_eq!(o.line(), "Overall: 1035 depositions over 15 runs, 30 failed depositions (2.9 %), 13 of 15 reached the goal");
        assert_eq!(Overall::of(&[]).line(), "Overall: 0 depositions over 0 runs, 0 failed depositions (0.0 %), 0 of 0 reached the goal");
    }

    #[test]
    fn kinds_have_medians_and_ranges() {
        let k = kind_summaries(&fifteen());
        assert_eq!(k.iter().map(|k| k.experiment).collect::<Vec<_>>(), [1, 2, 3, 4, 5]);
        assert_eq!(k[0].depositions, Spread { median: 60.0, min: 50.0, max: 70.0 });
        assert_eq!(k[1].depositions, Spread { median: 45.0, min: 40.0, max: 50.0 });
        assert_eq!((k[0].reached, k[0].runs, k[1].reached), (3, 3, 1));
        assert_eq!(k[0].failed_pickups, Spread { median: 2.0, min: 1.0, max: 3.0 });
        assert_eq!(k[0].plan_s, Spread { median: 2.0, min: 1.0, max: 3.0 });
        assert!((k[0].kg_per_stone.median - 0.05).abs() < 1e-12);
        // Deviations 1..=10 mm in each of 3 runs, pooled: median 5.5 mm, p90 9 mm.
        assert!((k[0].deviation_median - 5.5e-3).abs() < 1e-12);
        assert!((k[0].deviation_p90 - 9e-3).abs() < 1e-12);
        assert_eq!(k[2].target_height, 0.18);
    }

    #[test]
    fn goals_give_verdicts() {
        let g = goals(&fifteen());
        assert_eq!(g.len(), 5);
        // Kind 2 reached its goal in 1 of 3.
        assert!(!g[0].met, "{:?}", g[0]);
        assert!(g[0].measured.contains("2: 1 of 3"), "{}", g[0].measured);
        // 30 of 1035 failed.
        assert!(g[1].met);
        assert_eq!(g[1].measured, "30 of 1035 = 2.9 %");
        assert!(g[1].goal.contains("16 of 256"), "{}", g[1].goal);
        // Medians 60 <= 72, 45 > 44, 80 > 74, 80 > 45, 80 > 21: 1 of 5.
        assert!(!g[2].met);
        assert!(g[2].measured.starts_with("1 of 5 kinds: 1: 60 <= 72, 2: 45 > 44"), "{}", g[2].measured);

        // Every kind 2 of 3, 10 % failed exactly, 3 kinds within the paper's.
        let mut v = Vec::new();
        for k in 1..=5u32 {
            for seed in 1..=3u64 {
                let deps = if k <= 3 { PAPER[k as usize - 1].depositions } else { 100 };
                v.push(outcome(k, seed, deps, deps / 10, seed != 3));
            }
        }
        let total: u32 = v.iter().map(|o| o.depositions).sum();
        let failed: u32 = v.iter().map(|o| o.failed_depositions).sum();
        assert!(10 * failed <= total);
        let g = goals(&v);
        assert!(g[..3].iter().all(|g| g.met), "{g:?}");
        assert!(g[2].measured.starts_with("3 of 5 kinds"), "{}", g[2].measured);
        // 10 % is over the paper's 6 %; no deposition has a probability.
        assert!(!g[3].met && g[3].goal.contains("6 %"), "{:?}", g[3]);
        assert!(!g[4].met && g[4].measured == "no depositions", "{:?}", g[4]);
        // 1 of 20 failed (5 %), and a calibrated record (7 of 10 at 0.7).
        let mut o = outcome(1, 1, 20, 1, true);
        o.steps = (0..10).map(|i| row(if i < 7 { "placed" } else { "failed deposition" }, 0.7)).collect();
        let g = goals(&[o]);
        assert!(g[3].met && g[3].measured == "1 of 20 = 5.0 %", "{:?}", g[3]);
        assert!(g[4].met && g[4].measured == "0.000 over 10 depositions", "{:?}", g[4]);

        // Over 10 % fails.
        let g = goals(&[outcome(1, 1, 10, 2, true)]);
        assert!(!g[1].met);
        // One seed of one kind: 1 of 1 is enough, and 1 of 1 kinds within.
        assert!(g[0].met && g[2].met, "{g:?}");
        assert!(g[2].goal.contains("1 kind(s) ran: at least 1"), "{}", g[2].goal);
        assert!(goals(&[]).iter().all(|g| !g.met));
    }

    #[test]
    fn the_doc_has_a_row_per_run_medians_the_paper_and_one_overall_line() {
        let doc = experiments_doc(&fifteen(), &meta());
        assert!(doc.contains("- Command: `cairn-sim experiments --runs 3` (release build; from a checkout: `cargo run --release -p cairn-sim -- experiments --runs 3`)"));
        assert!(doc.contains("- Commit: `abc1234`"));
        assert!(doc.contains("- Machine: 2 cores; test cpu"));
        assert!(doc.contains("- Date: 2024-01-02 03:04 UTC"));
        assert!(doc.contains("- Total wall time: 10.0 min (15 run(s): kind(s) 1, 2, 3, 4, 5, seeds 1 to 3 each, at most 200 placement attempts per run)"), "{doc}");

        let section = |title: &str| -> Vec<String> {
            let start = doc.find(title).unwrap_or_else(|| panic!("no {title}"));
            doc[start..].lines().skip(1).skip_while(|l| !l.starts_with('|')).take_while(|l| l.starts_with('|')).skip(2).map(String::from).collect()
        };
        let runs = section("## Runs");
        assert_eq!(runs.len(), 15);
        // Sorted by kind, then seed; kind 1 seed 1: 50 depositions, 2.5 kg.
        assert!(runs[0].starts_with("| 1 | 1 | 50 | 2.500 | 0.050 | 1 | 2 | 0 | 3 | 0 | 5.5 | 9.0 | 13 | Yes | 1.00 | 20.0 | 100.0 | 0.50 | 60 | GoalReached |"), "{}", runs[0]);
        assert!(runs[1].starts_with("| 1 | 2 | 60 |"), "{}", runs[1]);
        assert!(runs[14].starts_with("| 5 | 3 | 80 |"), "{}", runs[14]);
        for r in &runs {
            assert_eq!(r.matches('|').count(), 21, "{r}");
        }

        let kinds = section("## Per kind");
        assert_eq!(kinds.len(), 5);
        assert!(kinds[0].starts_with("| 1 | 3 | 60 (50-70) | 3.000 (2.500-3.500) | 0.050 | 2 | 2 (1-3) | 3 of 3 | 2.00 (1.00-3.00) | 0 | 4 (3-5) | 0 | 5.5 | 9.0 |"), "{}", kinds[0]);
        assert!(kinds[1].starts_with("| 2 | 3 | 45 (40-50) |"), "{}", kinds[1]);
        assert!(kinds[1].contains("| 1 of 3 |"), "{}", kinds[1]);

        let paper = section("## Beside the paper");
        assert_eq!(paper.len(), 5);
        assert!(paper[0].starts_with("| 1 | 13 | 72 | 60 | 7 | 3.000 | 0.097 | 0.050 | 2 | 2 | 2 | 2 | Yes | 3 of 3 |"), "{}", paper[0]);
        assert!(paper[2].starts_with("| 3 | 18 | 74 | 80 |"), "{}", paper[2]);

        let goals = section("## Against the goals");
        assert_eq!(goals.len(), 5);
        assert!(goals[0].ends_with("| not met |") && goals[1].ends_with("| met |") && goals[2].ends_with("| not met |"), "{goals:?}");
        // 2.9 % failed is within the paper's 6 %; no probabilities recorded.
        assert!(goals[3].ends_with("| met |") && goals[4].ends_with("| no depositions | not met |"), "{goals:?}");

        assert_eq!(doc.matches("Overall:").count(), 1);
        let overall = doc.lines().find(|l| l.starts_with("Overall:")).unwrap_or_default();
        assert_eq!(overall, "Overall: 1035 depositions over 15 runs, 30 failed depositions (2.9 %), 13 of 15 reached the goal");
        // The Overall line ends the results: only the notes follow it.
        let after = &doc[doc.find("Overall:").unwrap_or_default()..];
        assert!(after.contains("## Reading the tables") && !after.contains("\n|"), "{after}");
    }

    #[test]
    fn kinds_not_run_leave_the_paper_row_and_dashes() {
        let doc = experiments_doc(&[outcome(2, 1, 10, 0, true)], &DocMeta { runs: 1, command: "cairn-sim experiments --runs 1 --kind 2".into(), profile: "dev".into(), ..meta() });
        assert!(doc.contains("from a checkout: `cargo run -p cairn-sim -- experiments --runs 1 --kind 2`"));
        assert!(doc.contains("| 1 | 13 | 72 | - | 7 | - | 0.097 | - |"), "{doc}");
        assert!(doc.contains("| 2 | 13 | 44 | 10 | 4.37 | 0.500 |"), "{doc}");
        assert!(doc.contains("Overall: 10 depositions over 1 runs, 0 failed depositions (0.0 %), 1 of 1 reached the goal"));
    }

    #[test]
    fn no_depositions_make_dashes_not_nan() {
        let mut o = outcome(1, 1, 0, 0, false);
        o.stats.deviations.clear();
        o.mean_deposited_volume = f64::NAN;
        o.stone_lower_bound = f64::NAN;
        let doc = experiments_doc(&[o], &meta());
        assert!(!doc.contains("NaN") && !doc.contains("inf"), "{doc}");
    }

    /// A finished run's outcome.json reads back as written (NaN included),
    /// and is reused only for the same kind, seed, budget and quarry, and
    /// only when the code is committed.
    #[test]
    fn a_finished_run_is_reused_only_for_the_same_run_and_code() {
        let dir = tempfile::tempdir().unwrap();
        let spec = Spec::experiment(Kind::ALL[1], 2);
        let mut o = outcome(spec.terrain.kind.number(), 2, 12, 1, true);
        o.stone_lower_bound = f64::NAN;
        o.code = env!("CAIRN_CODE_ID").to_string();
        o.max_steps = spec.budget.max_steps;
        std::fs::write(dir.path().join("outcome.json"), serde_json::to_vec_pretty(&o).unwrap()).unwrap();
        let back: Outcome = serde_json::from_slice(&std::fs::read(dir.path().join("outcome.json")).unwrap()).unwrap();
        assert!(back.stone_lower_bound.is_nan());
        assert_eq!((back.depositions, back.failed_depositions, back.seed), (12, 1, 2));
        let clean = !(o.code == "unknown" || o.code.ends_with("-dirty"));
        assert_eq!(finished_run(dir.path(), &spec).is_some(), clean, "code id {}", o.code);
        assert!(finished_run(dir.path(), &Spec::experiment(Kind::ALL[1], 3)).is_none());
        assert!(finished_run(dir.path(), &Spec::experiment(Kind::ALL[2], 2)).is_none());
        let mut fewer = Spec::experiment(Kind::ALL[1], 2);
        fewer.budget.max_steps = 10;
        assert!(finished_run(dir.path(), &fewer).is_none());
        o.code = "another-code".into();
        std::fs::write(dir.path().join("outcome.json"), serde_json::to_vec_pretty(&o).unwrap()).unwrap();
        assert!(finished_run(dir.path(), &spec).is_none());
    }

    /// CreateSite refuses a start the robot cannot stand at: every kind's
    /// start is a pose the sim rover stands at on the true ground.
    #[test]
    fn every_start_is_a_pose_the_rover_stands_at() {
        let rover = sim_rover();
        for kind in Kind::ALL {
            for seed in 1..=5 {
                let t = terrain::generate(kind, seed);
                let at = cairn_core::nav::pose_check(&t.ground, &rover, t.start);
                assert!(at.navigable, "{kind:?} seed {seed}: {:?}", at.reason);
            }
        }
    }

    #[test]
    fn utc_dates() {
        assert_eq!(utc_datetime(0), "1970-01-01 00:00 UTC");
        assert_eq!(utc_datetime(951_782_400), "2000-02-29 00:00 UTC");
        assert_eq!(utc_datetime(1_700_000_000), "2023-11-14 22:13 UTC");
        assert_eq!(utc_datetime(1_709_251_199), "2024-02-29 23:59 UTC");
    }

    #[test]
    fn drive_counters_come_from_the_robots_stats() {
        assert_eq!(drive_counters(&SimStats::default()), (0, 0));
        let stats = SimStats { failed_drives: 3, moved_by_final_drive: 2, ..SimStats::default() };
        assert_eq!(drive_counters(&stats), (3, 2));
    }

    fn row(outcome: &str, success: f64) -> StepRow {
        StepRow {
            step: 0,
            stone_id: String::new(),
            stone: String::new(),
            intended: [0.0; 3],
            outcome: outcome.into(),
            mass: 0.0,
            plan_ms: 0.0,
            gap_litres: 0.0,
            success,
            wall_ms: [0.0; 5],
        }
    }

    #[test]
    fn calibration_bins_the_depositions_and_weighs_each_bins_gap() {
        // At 0.25: 4 depositions, 1 placed (observed 0.25, no gap); at 1.0:
        // 4, 2 placed (gap 0.5); the pickup and the NaN are not counted.
        let mut steps: Vec<StepRow> = ["placed", "failed deposition", "failed deposition", "failed deposition"].iter().map(|o| row(o, 0.25)).collect();
        steps.extend(["placed", "placed", "failed deposition", "failed deposition"].iter().map(|o| row(o, 1.0)));
        steps.push(row("failed pickup", 0.5));
        steps.push(row("placed", f64::NAN));
        let c = calibration(&steps);
        assert_eq!(c.n, 8);
        assert_eq!(c.bins.len(), 2);
        assert_eq!((c.bins[0].lo, c.bins[0].n, c.bins[0].placed), (0.2, 4, 1));
        assert_eq!((c.bins[1].hi, c.bins[1].n, c.bins[1].placed, c.bins[1].predicted), (1.0, 4, 2, 1.0));
        assert!((c.ece - 0.25).abs() < 1e-12, "{c:?}");
        // A calibrated record has none; an empty one has no figure.
        let fair: Vec<StepRow> = (0..10).map(|i| row(if i < 7 { "placed" } else { "failed deposition" }, 0.7)).collect();
        assert!(calibration(&fair).ece.abs() < 1e-12);
        assert!(calibration(&[]).ece.is_nan());
        let dir = tempfile::tempdir().unwrap();
        reliability_picture(&dir.path().join("r.png"), &c).unwrap();
    }
}
