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
use serde::Serialize;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use tonic::transport::Channel;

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
/// corridor 1 cm wider than the rover on each side (default 2 cm), and
/// [`RISE_TOLERANCE`].
pub fn fast_parameters() -> pb::Parameters {
    pb::Parameters {
        search: Some(pb::SearchParameters { point_stride: Some(0.02), pose_inits: Some(2), ..Default::default() }),
        filter: Some(pb::FilterParameters { dyn_samples: Some(4), ..Default::default() }),
        mars: Some(pb::MarsParameters { rise_tolerance: Some(RISE_TOLERANCE), corridor_margin: Some(0.01), ..Default::default() }),
        ..Default::default()
    }
}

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
            budget: Budget { max_steps: 200, max_time: Duration::from_secs(1800), ..Budget::default() },
            report_dir: None,
            placement_pictures: false,
        }
    }
}

/// One step of a finished run.
#[derive(Debug, Clone, Serialize)]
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
    pub mass: f64,
    /// Planner time, ms.
    pub plan_ms: f64,
    /// The gap volume before the step, litres.
    pub gap_litres: f64,
    /// Success share at level 5 of the chosen pose.
    pub success: f64,
    /// Wall-clock ms: gap and navigability, registering, planning, robot,
    /// report.
    pub wall_ms: [f64; 5],
}

/// The outcome of a run, for Table I.
#[derive(Debug, Clone, Serialize)]
pub struct Outcome {
    /// Experiment number.
    pub experiment: u32,
    /// Terrain and robot seed.
    pub seed: u64,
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
    /// MARS-gap lower bound on stones at the start.
    pub stone_lower_bound: f64,
    /// Initial gap volume, litres.
    pub initial_gap_litres: f64,
    /// Median planner time per step, ms.
    pub plan_ms_median: f64,
    /// Wall-clock time of the run, s.
    pub wall_s: f64,
    /// The robot's counts.
    pub stats: SimStats,
    /// Every step.
    pub steps: Vec<StepRow>,
}

impl Outcome {
    /// Depositions over the lower bound.
    pub fn ratio(&self) -> f64 {
        if self.stone_lower_bound > 0.0 { self.depositions as f64 / self.stone_lower_bound } else { f64::NAN }
    }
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
async fn find_site(c: &mut PlannerClient<Channel>, name: &str) -> Result<Option<pb::Site>> {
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
pub async fn run(c: &mut PlannerClient<Channel>, spec: &Spec, progress: &mut (dyn FnMut(&Progress) + Send)) -> Result<Outcome> {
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
                        pb::PlacementOutcome::Placed => "placed",
                        pb::PlacementOutcome::FailedPickup => "failed pickup",
                        pb::PlacementOutcome::FailedDeposition => "failed deposition",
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
    let stats = robot.stats();
    let goal_reached = report.stop == Stop::GoalReached;
    let outcome = Outcome {
        experiment: spec.terrain.kind.number(),
        seed: spec.sim.seed,
        site_id: site.id.clone(),
        stop: format!("{:?}", report.stop),
        goal_reached,
        drive_failure: robot.drive_failure(),
        depositions: stats.placed + stats.failed_depositions,
        total_weight: stats.deposited_mass,
        failed_pickups: stats.failed_pickups,
        failed_depositions: stats.failed_depositions,
        target_height: spec.terrain.target_height,
        stone_lower_bound: first_gap.stone_lower_bound,
        initial_gap_litres: first_gap.gap_volume * 1e3,
        plan_ms_median: median(&rows.iter().map(|r| r.plan_ms).collect::<Vec<_>>()),
        wall_s: t0.elapsed().as_secs_f64(),
        stats,
        steps: rows,
    };

    if let Some(d) = &spec.report_dir {
        let latest = c.get_structure(pb::GetStructureRequest { site_id: site.id.clone(), version: None }).await?.into_inner();
        let map = latest.height_map.as_ref().context("structure without a map")?;
        let ov = Overlays { gap: last_gap.as_ref(), nav: last_nav.as_ref(), start: site.start.as_ref(), poses: &[] };
        site_picture(&d.join("after.png"), map, &ov)?;
        site_picture(&d.join("after-true.png"), &pb::HeightMap::from(&robot.true_surface()), &Overlays { nav: last_nav.as_ref(), ..Overlays::default() })?;
        if spec.placement_pictures {
            let placed = cairn_client::construct::placements(c, &site.id).await?;
            for (seq, plan, gap) in &pending {
                let version = placed.iter().find(|p| p.sequence == *seq).map(|p| p.structure_version);
                let map = c.get_structure(pb::GetStructureRequest { site_id: site.id.clone(), version }).await?.into_inner();
                let ov = Overlays { gap: Some(gap), nav: None, start: site.start.as_ref(), poses: &plan.poses };
                site_picture(&d.join(format!("step-{seq:03}.png")), map.height_map.as_ref().context("structure without a map")?, &ov)?;
            }
        }
        std::fs::write(d.join("summary.md"), summary(spec, &outcome, spec.placement_pictures))?;
        std::fs::write(d.join("outcome.json"), serde_json::to_vec_pretty(&outcome)?)?;
    }
    Ok(outcome)
}

/// The report's markdown.
pub fn summary(spec: &Spec, o: &Outcome, pictures: bool) -> String {
    let mut s = String::new();
    let k = spec.terrain.kind;
    let _ = writeln!(s, "# Cairn: experiment {} ({}), seed {}\n", o.experiment, k.describe(), o.seed);
    let _ = writeln!(s, "Site `{}`. Stopped: **{}**. Goal reached: **{}**.\n", o.site_id, o.stop, if o.goal_reached { "yes" } else { "no" });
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
        "- Initial MARS gap: {:.2} l; lower bound on stones: {:.1}; depositions over the bound: {:.2}.",
        o.initial_gap_litres,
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
