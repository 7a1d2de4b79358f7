//! The adaptive construction loop (paper Algorithm 2) over gRPC, for any
//! [`Robot`]: compute the MARS gap; while it is not empty and the robot
//! cannot reach t*, take the largest stone (falling back to the next
//! largest when no pose is found, and asking for more stones when none
//! fits), plan, pick, place, rescan, report; then drive.
//!
//! The server keeps the state, so the loop is resumable: a restarted
//! client lists the site's stones and placements and carries on. Each
//! report carries a deterministic idempotency key (site and step), so a
//! report retried after a crash is recorded once.

use anyhow::{Context, Result};
use cairn_proto::v1 as pb;
use cairn_proto::v1::planner_client::PlannerClient;
use std::collections::HashMap;
use std::time::{Duration, Instant};
use tonic::transport::Channel;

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

/// What the construction loop needs of a robot (real or simulated).
pub trait Robot {
    /// The stones the robot can see in its quarry now.
    fn scan_quarry(&mut self) -> Result<Vec<QuarryStone>>;
    /// Asks for more stones; empty when there are none.
    fn more_stones(&mut self) -> Result<Vec<QuarryStone>>;
    /// A fresh height map of the structure, on the site's grid.
    fn scan_structure(&mut self) -> Result<pb::HeightMap>;
    /// Picks up the stone with this handle.
    fn pick(&mut self, handle: &str) -> Result<Pickup>;
    /// Places the held stone at `pose` (its centre of mass).
    fn place(&mut self, pose: &pb::Pose) -> Result<Deposition>;
    /// Drives along the path; true when the robot arrived over the target.
    fn drive(&mut self, path: &pb::Path) -> Result<bool>;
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
}

impl Default for Budget {
    fn default() -> Self {
        Self { max_steps: 200, max_time: Duration::from_secs(3600), max_pickup_failures: 2, candidates_per_plan: 4 }
    }
}

/// Why the loop stopped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Stop {
    /// The robot drove over the target.
    GoalReached,
    /// A path existed but the drive did not arrive.
    DriveFailed,
    /// The MARS gap is empty but the target is still not reachable.
    GapFilledButUnreachable(String),
    /// No stone had a valid pose and no more stones came.
    NoPose,
    /// The quarry is empty.
    OutOfStones,
    /// The step budget ran out.
    StepBudget,
    /// The time budget ran out.
    TimeBudget,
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
    /// The intended pose.
    pub intended: pb::Pose,
    /// The structure version after the report.
    pub structure_version: u64,
    /// The planner's time for this step, ms.
    pub plan_ms: f64,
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
}

async fn all_placements(c: &mut PlannerClient<Channel>, site: &str) -> Result<Vec<pb::PlacementReport>> {
    let mut out = Vec::new();
    let mut token = String::new();
    loop {
        let r = c.list_placements(pb::ListPlacementsRequest { site_id: site.into(), page_size: 1000, page_token: token }).await?.into_inner();
        out.extend(r.placements);
        if r.next_page_token.is_empty() {
            return Ok(out);
        }
        token = r.next_page_token;
    }
}

async fn register(c: &mut PlannerClient<Channel>, site: &str, known: &[pb::Stone], stones: Vec<QuarryStone>, seed: u64) -> Result<usize> {
    let mut n = 0;
    for s in stones {
        if known.iter().any(|k| k.name == s.handle) {
            continue;
        }
        let req = pb::RegisterStoneRequest { site_id: site.into(), name: s.handle.clone(), shape: Some(s.shape), density: None, seed, mesh_samples: None };
        c.register_stone(req).await.with_context(|| format!("registering stone '{}'", s.handle))?;
        n += 1;
    }
    Ok(n)
}

/// Runs Algorithm 2 on `site` with `robot` until the goal is reached or a
/// budget or the quarry runs out. Resumes where an earlier run stopped.
pub async fn build(c: &mut PlannerClient<Channel>, site: &str, robot: &mut dyn Robot, budget: &Budget, seed: u64) -> Result<Report> {
    let t0 = Instant::now();
    let known = crate::list_stones(c, site, false).await?;
    register(c, site, &known, robot.scan_quarry()?, seed).await?;
    let mut steps = Vec::new();
    let mut initial_stone_lower_bound = None;
    loop {
        let gap = c.get_mars_gap(pb::GetMarsGapRequest { site_id: site.into(), structure_version: None, overrides: None }).await?.into_inner();
        initial_stone_lower_bound.get_or_insert(gap.stone_lower_bound);
        let nav = c.check_navigability(pb::CheckNavigabilityRequest { site_id: site.into(), structure_version: None, from: None }).await?.into_inner();
        let finish = |stop| Report { stop, steps: steps.clone(), initial_stone_lower_bound: initial_stone_lower_bound.unwrap_or_default() };
        if nav.reachable {
            let arrived = robot.drive(nav.path.as_ref().context("a reachable answer without a path")?)?;
            return Ok(finish(if arrived { Stop::GoalReached } else { Stop::DriveFailed }));
        }
        if gap.empty {
            return Ok(finish(Stop::GapFilledButUnreachable(nav.reason)));
        }
        let placements = all_placements(c, site).await?;
        if steps.len() as u32 >= budget.max_steps {
            return Ok(finish(Stop::StepBudget));
        }
        if t0.elapsed() > budget.max_time {
            return Ok(finish(Stop::TimeBudget));
        }
        // Largest first, skipping stones that keep slipping out of the gripper.
        let mut failures: HashMap<&str, u32> = HashMap::new();
        for p in &placements {
            if p.outcome == pb::PlacementOutcome::FailedPickup as i32 {
                *failures.entry(p.stone_id.as_str()).or_default() += 1;
            }
        }
        let stones = crate::list_stones(c, site, false).await?;
        let mut candidates: Vec<&pb::Stone> =
            stones.iter().filter(|s| !s.placed && failures.get(s.id.as_str()).copied().unwrap_or(0) < budget.max_pickup_failures).collect();
        candidates.sort_by(|a, b| b.mass.total_cmp(&a.mass).then(a.id.cmp(&b.id)));
        candidates.truncate(budget.candidates_per_plan.max(1));
        if candidates.is_empty() {
            let more = robot.more_stones()?;
            if register(c, site, &stones, more, seed).await? == 0 {
                return Ok(finish(Stop::OutOfStones));
            }
            continue;
        }
        let step = placements.len() as u64 + 1;
        let plan = c
            .plan_deposition(pb::PlanDepositionRequest {
                site_id: site.into(),
                stone_ids: candidates.iter().map(|s| s.id.clone()).collect(),
                overrides: None,
                seed: seed.wrapping_add(step),
                max_results: 1,
                expected_structure_version: Some(gap.structure_version),
            })
            .await?
            .into_inner();
        let Some(best) = plan.poses.first() else {
            let more = robot.more_stones()?;
            if register(c, site, &stones, more, seed).await? == 0 {
                return Ok(finish(Stop::NoPose));
            }
            continue;
        };
        let intended = best.pose.context("a ranked pose without a pose")?;
        let handle = stones.iter().find(|s| s.id == plan.stone_id).map(|s| s.name.clone()).context("the plan's stone is not in the site")?;
        let (outcome, observed, structure) = match robot.pick(&handle)? {
            Pickup::Failed => (pb::PlacementOutcome::FailedPickup, None, None),
            Pickup::Picked => {
                let d = robot.place(&intended)?;
                (d.outcome, d.observed, Some(robot.scan_structure()?))
            }
        };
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
        steps.push(StepLog {
            step: r.sequence,
            stone_id: plan.stone_id.clone(),
            plan_id: plan.id.clone(),
            outcome,
            intended,
            structure_version: r.structure_version,
            plan_ms: plan.timings.map(|t| t.total_ms).unwrap_or_default(),
        });
    }
}
