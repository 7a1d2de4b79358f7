//! The adaptive construction loop (paper Algorithm 2) over gRPC, for any
//! [`Robot`]: compute the MARS gap; while it is not empty and the robot
//! cannot reach t*, take the largest stone (falling back to the next
//! largest when no pose is found, and asking for more stones when none
//! fits), plan from where the robot is, pick, drive to the stand pose and
//! release at the release pose, rescan, report; then drive to the target.
//! A drive that does not arrive (to a stand pose or to the target) sends
//! the robot back to building: it rescans, the server gets the new
//! structure, and the loop plans again.
//!
//! The server keeps the state, so the loop is resumable: a restarted
//! client lists the site's stones and placements and carries on. Each
//! report carries a deterministic idempotency key (site and step), so a
//! report retried after a crash is recorded once.

use anyhow::{Context, Result};
use cairn_proto::v1 as pb;
use cairn_proto::v1::planner_client::PlannerClient;
use std::collections::{HashMap, HashSet};
use std::time::{Duration, Instant};
use crate::Conn;

/// A stone the robot can fetch, as it will be registered: its robot-side
/// handle becomes the stone's name on the server.
#[derive(Debug, Clone)]
pub struct QuarryStone {
    /// The robot's name for the stone; unique within the site.
    pub handle: String,
    /// What the robot saw of it (a scan) or knows of it (a mesh).
    pub shape: pb::register_stone_request::Shape,
}

/// How a pickup went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pickup {
    /// The stone is in the gripper.
    Picked,
    /// The gripper failed to pick it up.
    Failed,
}

/// How a deposition went.
#[derive(Debug, Clone, PartialEq)]
pub struct Deposition {
    /// Where the stone ended up, if seen.
    pub observed: Option<pb::Pose>,
    /// PLACED or FAILED_DEPOSITION.
    pub outcome: pb::PlacementOutcome,
}

/// How carrying out a plan went.
#[derive(Debug, Clone, PartialEq)]
pub enum Placement {
    /// The robot reached the stand pose and released the stone.
    Released(Deposition),
    /// The robot could not drive to the stand pose; it brought the stone
    /// back to the quarry, and nothing was deposited. Why, in words.
    NotReached(String),
}

/// What the construction loop needs of a robot (real or simulated).
///
/// The methods are async, so that the loop can run on a tokio runtime: an
/// implementor does its slow work (sensors, motion, physics) without
/// blocking a runtime worker, e.g. on [`tokio::task::spawn_blocking`].
/// Implementors write `async fn`; the futures must be `Send`.
pub trait Robot {
    /// The stones the robot can see in its quarry now.
    fn scan_quarry(&mut self) -> impl Future<Output = Result<Vec<QuarryStone>>> + Send;
    /// Asks for more stones; empty when there are none.
    fn more_stones(&mut self) -> impl Future<Output = Result<Vec<QuarryStone>>> + Send;
    /// A fresh height map of the structure, on the site's grid.
    fn scan_structure(&mut self) -> impl Future<Output = Result<pb::HeightMap>> + Send;
    /// Picks up the stone with this handle.
    fn pick(&mut self, handle: &str) -> impl Future<Output = Result<Pickup>> + Send;
    /// Carries out `plan` with the held stone: drives to `plan.stand_pose`
    /// along `plan.drive_path` and opens the gripper at
    /// `plan.release_pose`; the stone should then come to rest near
    /// `plan.rest_pose`. Poses are of the registered stone's body frame
    /// (origin at its `center_of_mass` in the frame it was scanned or
    /// meshed in).
    fn place(&mut self, stone: &pb::Stone, plan: &pb::RankedPose) -> impl Future<Output = Result<Placement>> + Send;
    /// Drives along the path; true when the robot arrived over the target.
    fn drive(&mut self, path: &pb::Path) -> impl Future<Output = Result<bool>> + Send;
    /// Where the robot is now, sent with every plan (`robot_pose`) and
    /// every navigability check (`from`); `None` lets the server assume the
    /// site's start.
    fn pose(&mut self) -> impl Future<Output = Result<Option<pb::Pose2D>>> + Send {
        async { Ok(None) }
    }
    /// Why the robot cannot go on building (stuck on the structure, away
    /// from its quarry), asked after every report; `None` while it can.
    fn stranded(&mut self) -> impl Future<Output = Result<Option<String>>> + Send {
        async { Ok(None) }
    }
    /// The server acknowledged a report: a robot that keeps state saves it
    /// here.
    fn reported(&mut self, _report: &pb::PlacementReport) -> impl Future<Output = Result<()>> + Send {
        async { Ok(()) }
    }
    /// Called once when a run starts, with what the server holds of the
    /// site, so that a restarted robot can catch up with reports it made
    /// before it stopped.
    fn resume(&mut self, _placements: &[pb::PlacementReport], _stones: &[pb::Stone]) -> impl Future<Output = Result<()>> + Send {
        async { Ok(()) }
    }
}

/// What the loop tells an observer (a progress bar, a report writer).
#[derive(Debug, Clone)]
pub enum Event<'a> {
    /// The gap and navigability at the top of an iteration.
    Gap {
        /// The MARS gap now.
        gap: &'a pb::MarsGap,
        /// Whether the target is reachable now.
        nav: &'a pb::Navigability,
    },
    /// A step was reported.
    Step {
        /// The step as logged.
        log: &'a StepLog,
        /// The plan it followed.
        plan: &'a pb::DepositionPlan,
        /// The server's record of it.
        report: &'a pb::PlacementReport,
    },
    /// A plan came back (with or without poses).
    Planned {
        /// The plan.
        plan: &'a pb::DepositionPlan,
        /// The second try, with [`Budget::fallback`].
        second_try: bool,
    },
    /// The robot asked for more stones and got this many.
    MoreStones(usize),
    /// A drive did not arrive; the robot goes back to building.
    DriveFailed {
        /// To the target (else to a stand pose).
        final_drive: bool,
        /// Why, from the robot.
        why: String,
    },
    /// The loop stopped.
    Done(&'a Stop),
}

/// Limits on one construction run.
#[derive(Debug, Clone)]
pub struct Budget {
    /// Most placement attempts (pickups included).
    pub max_steps: u32,
    /// Wall-clock limit.
    pub max_time: Duration,
    /// A stone that failed pickup this often is not tried again.
    pub max_pickup_failures: u32,
    /// Stone candidates sent per plan, largest first.
    pub candidates_per_plan: usize,
    /// Plans in a row that find no pose (each followed by asking for more
    /// stones) before the run stops with [`Stop::NoPose`].
    pub max_fruitless_plans: u32,
    /// Drives in a row that do not arrive (to a stand pose or to the
    /// target), each followed by a rescan and more building, before the
    /// run stops with [`Stop::DriveFailed`].
    pub max_failed_drives: u32,
    /// Parameter overrides for a second try: when a plan finds no pose
    /// with the site's own settings, the same stones are planned once more
    /// with these (a finer search, say) before the plan counts as
    /// fruitless. `None`: no second try.
    pub fallback: Option<pb::Parameters>,
    /// Mesh samples each scanned stone is registered with (its unseen
    /// side drawn this many ways; the search and level 5 draw from them).
    /// `None`: the site's `search.mesh_samples`.
    pub mesh_samples: Option<u32>,
    /// Ask every plan for its candidates
    /// (`PlanDepositionRequest.include_candidates`), for an observer that
    /// records them (a Rerun recording of the build).
    pub include_candidates: bool,
}

impl Default for Budget {
    fn default() -> Self {
        Self {
            max_steps: 200,
            max_time: Duration::from_secs(3600),
            max_pickup_failures: 2,
            candidates_per_plan: 4,
            max_fruitless_plans: 3,
            max_failed_drives: 5,
            fallback: None,
            mesh_samples: None,
            include_candidates: false,
        }
    }
}

/// Why the loop stopped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Stop {
    /// The robot drove over the target.
    GoalReached,
    /// Drives kept failing ([`Budget::max_failed_drives`] in a row), or
    /// the final drive failed with the gap already filled.
    DriveFailed,
    /// The MARS gap is empty but the target is still not reachable.
    GapFilledButUnreachable(String),
    /// No stone had a valid pose, and no more stones came or the plans in
    /// a row without a pose reached the budget.
    NoPose,
    /// The quarry is empty.
    OutOfStones,
    /// The step budget ran out.
    StepBudget,
    /// The time budget ran out.
    TimeBudget,
    /// The robot cannot go on (it released a stone and found no way back
    /// to its quarry): [`Robot::stranded`]'s reason.
    Stranded(String),
}

/// One step of the loop, as the client saw it.
#[derive(Debug, Clone)]
pub struct StepLog {
    /// 1-based, the placement sequence on the server.
    pub step: u64,
    /// The stone's id.
    pub stone_id: String,
    /// The plan's id.
    pub plan_id: String,
    /// The outcome reported.
    pub outcome: pb::PlacementOutcome,
    /// The intended (predicted rest) pose.
    pub intended: pb::Pose,
    /// The structure version after the report.
    pub structure_version: u64,
    /// The planner's time for this step, ms.
    pub plan_ms: f64,
    /// Wall-clock time of this step's parts as the client saw them, ms:
    /// gap and navigability, registering stones, planning (round trip),
    /// the robot (pick, place, rescan) and the report.
    pub wall_ms: StepWall,
}

/// Where a step's wall-clock time went, ms.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepWall {
    /// GetMarsGap and CheckNavigability.
    pub gap_nav: f64,
    /// Scanning the quarry and RegisterStone.
    pub register: f64,
    /// PlanDeposition, round trip.
    pub plan: f64,
    /// Pick, place and rescan.
    pub robot: f64,
    /// ReportPlacement and the robot's save.
    pub report: f64,
}

/// The result of a run.
#[derive(Debug, Clone)]
pub struct Report {
    /// Why it stopped.
    pub stop: Stop,
    /// Steps taken in this run (not those of earlier runs on the site).
    pub steps: Vec<StepLog>,
    /// The MARS-gap lower bound on stones when the run started.
    pub initial_stone_lower_bound: f64,
    /// Drives that did not arrive, in this run: to a stand pose (the
    /// stone went back to the quarry) or to the target.
    pub failed_drives: u32,
}

/// Every placement report of a site, in order.
pub async fn placements(c: &mut PlannerClient<Conn>, site: &str) -> Result<Vec<pb::PlacementReport>> {
    crate::all_pages(|page_token| {
        let (mut c, req) = (c.clone(), pb::ListPlacementsRequest { site_id: site.into(), page_size: 1000, page_token });
        async move {
            let r = c.list_placements(req).await?.into_inner();
            Ok((r.placements, r.next_page_token))
        }
    })
    .await
}

async fn register(c: &mut PlannerClient<Conn>, site: &str, known: &[pb::Stone], stones: Vec<QuarryStone>, seed: u64, mesh_samples: Option<u32>) -> Result<usize> {
    let mut n = 0;
    for s in stones {
        if known.iter().any(|k| k.name == s.handle) {
            continue;
        }
        let req = pb::RegisterStoneRequest { site_id: site.into(), name: s.handle.clone(), shape: Some(s.shape), density: None, seed, mesh_samples };
        match c.register_stone(req).await {
            Ok(_) => n += 1,
            // A scan the server cannot make a stone of (too few points, say):
            // the robot leaves that stone in the quarry.
            Err(e) if e.code() == tonic::Code::InvalidArgument => {
                tracing::warn!(stone = %s.handle, error = %e.message(), "stone not registered; skipping it");
            }
            Err(e) => return Err(e).with_context(|| format!("registering stone '{}'", s.handle)),
        }
    }
    Ok(n)
}

/// Asks the robot for more stones and registers them; tells `observe`
/// how many came.
async fn ask_for_more<R: Robot>(
    c: &mut PlannerClient<Conn>,
    site: &str,
    robot: &mut R,
    known: &[pb::Stone],
    (seed, mesh_samples): (u64, Option<u32>),
    observe: &mut (dyn FnMut(Event) + Send),
) -> Result<usize> {
    let more = robot.more_stones().await?;
    let n = register(c, site, known, more, seed, mesh_samples).await?;
    observe(Event::MoreStones(n));
    Ok(n)
}

/// Runs Algorithm 2 on `site` with `robot` until the goal is reached or a
/// budget or the quarry runs out. Resumes where an earlier run stopped.
pub async fn build<R: Robot>(c: &mut PlannerClient<Conn>, site: &str, robot: &mut R, budget: &Budget, seed: u64) -> Result<Report> {
    build_observed(c, site, robot, budget, seed, &mut |_| {}).await
}

/// [`build`], telling `observe` what happens.
pub async fn build_observed<R: Robot>(
    c: &mut PlannerClient<Conn>,
    site: &str,
    robot: &mut R,
    budget: &Budget,
    seed: u64,
    observe: &mut (dyn FnMut(Event) + Send),
) -> Result<Report> {
    let t0 = Instant::now();
    robot.resume(&placements(c, site).await?, &crate::list_stones(c, site, false).await?).await?;
    let mut steps = Vec::new();
    let mut initial_stone_lower_bound = None;
    let mut fruitless = 0u32;
    let (mut failed_drives, mut failed_in_a_row) = (0u32, 0u32);
    // After a failed final drive, build at least once more before trying
    // again.
    let mut must_build = false;
    // Stones that found no pose, with the structure version they found
    // none on: not sent again until the structure changes (the paper's
    // robot moves on to the next largest stone).
    let mut no_pose: HashMap<String, u64> = HashMap::new();
    let stop = loop {
        let mut wall = StepWall::default();
        let mut mark = Instant::now();
        let mut lap = || {
            let ms = mark.elapsed().as_secs_f64() * 1e3;
            mark = Instant::now();
            ms
        };
        let gap = c.get_mars_gap(pb::GetMarsGapRequest { site_id: site.into(), structure_version: None, overrides: None }).await?.into_inner();
        initial_stone_lower_bound.get_or_insert(gap.stone_lower_bound);
        // From where the robot is (unset: the site's start).
        let from = robot.pose().await?;
        let nav = c.check_navigability(pb::CheckNavigabilityRequest { site_id: site.into(), structure_version: None, from }).await?.into_inner();
        observe(Event::Gap { gap: &gap, nav: &nav });
        wall.gap_nav = lap();
        if nav.reachable && !must_build {
            if robot.drive(nav.path.as_ref().context("a reachable answer without a path")?).await? {
                break Stop::GoalReached;
            }
            failed_drives += 1;
            failed_in_a_row += 1;
            observe(Event::DriveFailed { final_drive: true, why: "the drive to the target did not arrive".into() });
            if failed_in_a_row >= budget.max_failed_drives.max(1) || gap.empty {
                break Stop::DriveFailed;
            }
            rescan(c, site, robot).await?;
            must_build = true;
            continue;
        }
        if gap.empty {
            break if must_build { Stop::DriveFailed } else { Stop::GapFilledButUnreachable(nav.reason) };
        }
        let placements = placements(c, site).await?;
        if steps.len() as u32 >= budget.max_steps {
            break Stop::StepBudget;
        }
        if t0.elapsed() > budget.max_time {
            break Stop::TimeBudget;
        }
        // The quarry as the robot sees it now (new stones registered).
        let known = crate::list_stones(c, site, false).await?;
        let view = robot.scan_quarry().await?;
        let in_view: HashSet<String> = view.iter().map(|s| s.handle.clone()).collect();
        let registered = register(c, site, &known, view, seed, budget.mesh_samples).await?;
        wall.register = lap();
        // Largest first among the stones in view, skipping stones that keep
        // slipping out of the gripper and stones already deposited (a failed
        // deposition leaves the stone on the structure or off the map).
        let mut failures: HashMap<&str, u32> = HashMap::new();
        let mut deposited: HashSet<&str> = HashSet::new();
        for p in &placements {
            if p.outcome == pb::PlacementOutcome::FailedPickup as i32 {
                *failures.entry(p.stone_id.as_str()).or_default() += 1;
            } else {
                deposited.insert(p.stone_id.as_str());
            }
        }
        let stones = if registered > 0 { crate::list_stones(c, site, false).await? } else { known };
        let usable: Vec<&pb::Stone> = stones
            .iter()
            .filter(|s| {
                !s.placed
                    && !deposited.contains(s.id.as_str())
                    && in_view.contains(&s.name)
                    && failures.get(s.id.as_str()).copied().unwrap_or(0) < budget.max_pickup_failures
            })
            .collect();
        let mut candidates: Vec<&pb::Stone> =
            usable.iter().copied().filter(|s| no_pose.get(&s.id) != Some(&gap.structure_version)).collect();
        candidates.sort_by(|a, b| b.mass.total_cmp(&a.mass).then(a.id.cmp(&b.id)));
        candidates.truncate(budget.candidates_per_plan.max(1));
        if candidates.is_empty() {
            if ask_for_more(c, site, robot, &stones, (seed, budget.mesh_samples), observe).await? == 0 {
                // Stones are left, but none has a pose on this structure.
                break if usable.is_empty() { Stop::OutOfStones } else { Stop::NoPose };
            }
            continue;
        }
        let step = placements.len() as u64 + 1;
        let mut request = pb::PlanDepositionRequest {
            site_id: site.into(),
            stone_ids: candidates.iter().map(|s| s.id.clone()).collect(),
            overrides: None,
            seed: seed.wrapping_add(step),
            max_results: 1,
            expected_structure_version: Some(gap.structure_version),
            robot_pose: robot.pose().await?,
            include_candidates: budget.include_candidates,
        };
        let mut plan = match c.plan_deposition(request.clone()).await {
            Ok(p) => p.into_inner(),
            // The planner cannot start from where the robot is (a stone
            // came to rest against it there, as the rescan shows): the
            // robot cannot go on, and the run stops as stranded rather
            // than failing.
            Err(e) if e.code() == tonic::Code::FailedPrecondition && e.message().starts_with("robot_pose") => {
                break Stop::Stranded(format!("the planner cannot start from where the robot is: {}", e.message()));
            }
            Err(e) => return Err(e.into()),
        };
        observe(Event::Planned { plan: &plan, second_try: false });
        if plan.poses.is_empty()
            && let Some(fallback) = budget.fallback
        {
            request.overrides = Some(fallback);
            plan = c.plan_deposition(request).await?.into_inner();
            observe(Event::Planned { plan: &plan, second_try: true });
        }
        wall.plan = lap();
        for a in plan.attempts.iter().filter(|a| !a.outcome.is_empty()) {
            no_pose.insert(a.stone_id.clone(), plan.structure_version);
        }
        let Some(best) = plan.poses.first() else {
            fruitless += 1;
            if fruitless >= budget.max_fruitless_plans.max(1) {
                break Stop::NoPose;
            }
            if ask_for_more(c, site, robot, &stones, (seed, budget.mesh_samples), observe).await? == 0 {
                break Stop::NoPose;
            }
            continue;
        };
        fruitless = 0;
        let intended = best.rest_pose.context("a ranked pose without a rest pose")?;
        let stone = stones.iter().find(|s| s.id == plan.stone_id).context("the plan's stone is not in the site")?;
        let (outcome, observed, structure) = match robot.pick(&stone.name).await? {
            Pickup::Failed => (pb::PlacementOutcome::FailedPickup, None, None),
            Pickup::Picked => match robot.place(stone, best).await? {
                Placement::Released(d) => (d.outcome, d.observed, Some(robot.scan_structure().await?)),
                Placement::NotReached(why) => {
                    failed_drives += 1;
                    failed_in_a_row += 1;
                    observe(Event::DriveFailed { final_drive: false, why });
                    if failed_in_a_row >= budget.max_failed_drives.max(1) {
                        break Stop::DriveFailed;
                    }
                    rescan(c, site, robot).await?;
                    continue;
                }
            },
        };
        if outcome != pb::PlacementOutcome::FailedPickup {
            failed_in_a_row = 0;
            must_build = false;
        }
        wall.robot = lap();
        let r = c
            .report_placement(pb::ReportPlacementRequest {
                site_id: site.into(),
                stone_id: plan.stone_id.clone(),
                plan_id: plan.id.clone(),
                outcome: outcome as i32,
                intended: Some(intended),
                observed,
                structure,
                expected_structure_version: Some(plan.structure_version),
                request_id: format!("{site}/step-{step}"),
            })
            .await?
            .into_inner();
        robot.reported(&r).await?;
        wall.report = lap();
        let log = StepLog {
            step: r.sequence,
            stone_id: plan.stone_id.clone(),
            plan_id: plan.id.clone(),
            outcome,
            intended,
            structure_version: r.structure_version,
            plan_ms: plan.timings.map(|t| t.total_ms).unwrap_or_default(),
            wall_ms: wall,
        };
        observe(Event::Step { log: &log, plan: &plan, report: &r });
        steps.push(log);
        if let Some(why) = robot.stranded().await? {
            break Stop::Stranded(why);
        }
    };
    observe(Event::Done(&stop));
    Ok(Report { stop, steps, initial_stone_lower_bound: initial_stone_lower_bound.unwrap_or_default(), failed_drives })
}

/// A fresh scan of the structure from the robot, sent as a new structure
/// version (after a drive that did not arrive: the world may differ from
/// what the server last saw).
async fn rescan<R: Robot>(c: &mut PlannerClient<Conn>, site: &str, robot: &mut R) -> Result<()> {
    let map = robot.scan_structure().await?;
    c.update_structure(pb::UpdateStructureRequest {
        site_id: site.into(),
        height_map: Some(map),
        cause: pb::StructureCause::Rescan as i32,
        expected_version: None,
    })
    .await
    .context("sending the rescan after a failed drive")?;
    Ok(())
}
