//! The plan of a deposition, from a site's state: the MARS gap, the search
//! corridor, the bounds on the work, then Valid Pose Search and the
//! filters for each candidate stone in turn until one has poses.
//!
//! - [`SiteState`]: a site at one structure version, in domain types.
//! - [`gap`]: t*, the corridor, u and the gap (GetMarsGap, and the first
//!   step of a plan).
//! - [`plan_deposition`]: PlanDeposition's work.
//! - [`stone`]: one stone's plan (search, then levels 1-5).
//! - [`corridor`]: where stones may go.
//!
//! Run it on the planner's pool ([`planner_pool`]); it checks the
//! [`CancelToken`] before every stone, every candidate and every few
//! physics steps.

pub mod access;
pub mod corridor;
pub mod stone;

use std::sync::Arc;
use std::time::Instant;

use crate::geom::HeightMap;
use crate::mars::{self, TargetSelection};
use crate::model::{PAPER_MEAN_STONE_VOLUME, Pose2D, RobotModel};
use crate::nav::{NavOptions, ReachMap, nav_surface};
use crate::params::Params;
use crate::physics::sim::SimSettings;
use crate::search::placed::{KnownStone, PlacedWorld};
use crate::search::candidate::{NoStand, SearchCounts, Stand, StoneShapes};
use crate::search::vps::sample_points;
use crate::search::{CancelToken, Cancelled};
pub use stone::{FilterCounts, PhaseTimings, PlanError, PlanInput, PlanOutput, plan, plan_on, planner_pool};

/// Most stone candidates in one request.
pub const MAX_STONE_CANDIDATES: usize = 32;
/// Most candidates (sample points x pose inits x mesh samples) one stone's
/// search may simulate; more is refused before any work.
pub const MAX_CANDIDATES: usize = 200_000;
/// Most terrain sample grid points scanned (map area / stride^2).
pub const MAX_SAMPLE_GRID: f64 = 4.0e6;
/// Most poses returned.
pub const MAX_RESULTS: u32 = 100;

/// Why a plan or a gap could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlannerError {
    /// The request asks for more work than the planner allows; the message
    /// names the parameter to change.
    #[error("{0}")]
    TooMuchWork(String),
    /// The site's state does not allow it (no target cell can be reached).
    #[error("{0}")]
    Unplannable(String),
    /// The token fired: the client went away or the deadline passed.
    #[error(transparent)]
    Cancelled(#[from] Cancelled),
    /// The input is inconsistent (a stored stone without a valid hull,
    /// say): a fault of the caller's data, not of the request.
    #[error("{0}")]
    Inconsistent(String),
}

impl From<PlanError> for PlannerError {
    fn from(e: PlanError) -> Self {
        match e {
            PlanError::Cancelled(c) => Self::Cancelled(c),
            PlanError::Invalid(why) => Self::Inconsistent(why.to_string()),
        }
    }
}

/// A site's state at one structure version, in domain types.
#[derive(Debug, Clone)]
pub struct SiteState {
    /// The site's id.
    pub site_id: String,
    /// The structure version.
    pub version: u64,
    /// Its height map.
    pub map: HeightMap,
    /// The robot.
    pub robot: RobotModel,
    /// The start pose.
    pub start: Pose2D,
    /// Target area cells, ascending.
    pub targets: Vec<usize>,
    /// The site's parameters with the request's overrides.
    pub params: Params,
    /// Mean volume of the site's registered stones, m^3 (`None` when it
    /// has none).
    pub stones_mean_volume: Option<f64>,
    /// The stones the placement reports saw come to rest, in report order
    /// (read only when `search.placed_move_tolerance` > 0): a plan makes
    /// them bodies on the terrain without them ([`PlacedWorld::build`]).
    pub known_stones: Vec<KnownStone>,
}

impl SiteState {
    /// The corridor's half-width: the robot's half-width plus the margin.
    pub fn half_width(&self) -> f64 {
        self.robot.half_width() + self.params.mars.corridor_margin
    }

    /// The navigation lattice's options: the defaults with the site's
    /// `mars.nav_height_margin`.
    pub fn nav_options(&self) -> NavOptions {
        NavOptions { height_margin: self.params.mars.nav_height_margin, ..NavOptions::default() }
    }

    /// Level 1's reach search's options: [`Self::nav_options`] with the
    /// site's `mars.stand_footprint_margin`.
    pub fn reach_options(&self) -> NavOptions {
        NavOptions { footprint_margin: self.params.mars.stand_footprint_margin, ..self.nav_options() }
    }

    /// The mean stone volume for the lower bound, m^3: the parameter if
    /// set, else the mean of the site's stones, else the paper's mean
    /// stone.
    pub fn mean_stone_volume(&self) -> f64 {
        match self.params.mars.mean_stone_volume {
            Some(v) => v,
            None => self.stones_mean_volume.filter(|v| *v > 0.0).unwrap_or(PAPER_MEAN_STONE_VOLUME),
        }
    }
}

/// The MARS gap of a site state.
#[derive(Debug, Clone)]
pub struct Gap {
    /// t*, the corridor, u, the gap and its volume.
    pub selection: TargetSelection,
    /// Mean stone volume used for the bound, m^3.
    pub mean_stone_volume: f64,
    /// The stone lower bound.
    pub stone_lower_bound: f64,
    /// True when no cell's gap exceeds the tolerance.
    pub empty: bool,
    /// Wall time, ms.
    pub elapsed_ms: f64,
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// The MARS gap: t* over the site's target cells, its corridor, u, the gap
/// and the stone lower bound. Runs on the current rayon pool.
pub fn gap(st: &SiteState) -> Result<Gap, PlannerError> {
    let t0 = Instant::now();
    let selection = mars::select_target(&st.map, (st.start.x, st.start.y), &st.targets, st.half_width(), st.robot.max_slope, None)
        .ok_or_else(|| PlannerError::Unplannable("no target cell of the site can be evaluated".into()))?;
    let tol = st.params.mars.gap_tolerance;
    let empty = selection.gap.iter().all(|&g| g <= tol);
    let mean_stone_volume = st.mean_stone_volume();
    let stone_lower_bound = selection.stone_lower_bound(mean_stone_volume, st.params.mars.packing_density);
    Ok(Gap { selection, mean_stone_volume, stone_lower_bound, empty, elapsed_ms: ms(t0) })
}

/// A stone the request offers, as the planner simulates it.
#[derive(Debug, Clone)]
pub struct StoneCandidate {
    /// Its id, reported back.
    pub id: String,
    /// Its mesh samples, mass and inertia.
    pub shapes: StoneShapes,
}

/// What PlanDeposition asks for.
#[derive(Debug, Clone)]
pub struct DepositionRequest {
    /// Candidates in order: the first with a pose is planned.
    pub stones: Vec<StoneCandidate>,
    /// The Monte Carlo seed.
    pub seed: u64,
    /// Most poses returned.
    pub max_results: usize,
    /// Where the robot is now; `None` means the site's start.
    pub robot_pose: Option<Pose2D>,
    /// The most physics steps the request may simulate, counted as the
    /// worst case before any search ([`work_bound`]); `None`: no limit.
    pub max_steps: Option<u64>,
}

/// The most physics steps a plan of `stones` stones can take with
/// `candidates` candidates each: every candidate runs `sim_iters` steps,
/// and level 5 runs `dyn_samples` releases of `sim_iters` steps for each
/// pose the shares of levels 1 to 4 keep of them; level 5's fine pass
/// tries at most twice `refine_poses` of those, each with its nominal
/// release and `dyn_samples` releases of the fine step's steps for the
/// same simulated time.
pub fn work_bound(params: &crate::params::Params, stones: usize, candidates: usize) -> u64 {
    let f = &params.filter;
    let sp = &params.search;
    let kept = (candidates as f64 * f.keep_kinematics * f.keep_distance * f.keep_functionality * f.keep_mars).ceil();
    let fine_iters = crate::search::vps::fine_steps(sp.sim_iters, sp.sim_time_step / f.refine_time_step) as f64;
    let fine = if f.refine_poses > 0 && f.dyn_samples > 0 { (2.0 * f.refine_poses as f64).min(kept) * (1.0 + f.dyn_samples as f64) * fine_iters } else { 0.0 };
    let per_stone = (candidates as f64 + kept * f.dyn_samples as f64) * sp.sim_iters as f64 + fine;
    (per_stone * stones as f64).min(u64::MAX as f64) as u64
}

/// How one candidate stone fared.
#[derive(Debug, Clone, PartialEq)]
pub enum AttemptOutcome {
    /// Heavier than the arm's payload: not searched.
    OverPayload {
        /// The stone, kg.
        mass: f64,
        /// The arm's payload, kg.
        payload: f64,
    },
    /// Searched and filtered.
    Searched {
        /// The search's counts.
        search: SearchCounts,
        /// The filters' counts.
        filter: FilterCounts,
        /// At least one ranked pose.
        found: bool,
    },
}

/// One candidate stone's attempt.
#[derive(Debug, Clone, PartialEq)]
pub struct StoneAttempt {
    /// The stone's id.
    pub stone_id: String,
    /// How it fared.
    pub outcome: AttemptOutcome,
}

/// A deposition plan.
#[derive(Debug, Clone)]
pub struct Deposition {
    /// The stone the poses are for; `None` when no candidate had one.
    pub stone_id: Option<String>,
    /// The chosen stone's plan, or the last searched stone's (no poses),
    /// or `None` when no stone was searched.
    pub plan: Option<PlanOutput>,
    /// One per stone tried, in order.
    pub attempts: Vec<StoneAttempt>,
    /// The MARS gap the plan was made for.
    pub gap: Gap,
    /// MARS, the chosen (or last) stone's phases, and the whole plan's
    /// total, ms.
    pub timings: PhaseTimings,
    /// Threads of the pool that ran the search.
    pub threads: usize,
    /// The robot's pose the plan was made from (the lattice pose its
    /// drives start at).
    pub robot_pose: Pose2D,
    /// The placed stones as the plan simulated them (`None`: part of the
    /// map).
    pub placed: Option<Arc<PlacedWorld>>,
}

/// The bound on the sample grid, checked before MARS.
fn check_sample_grid(map: &HeightMap, stride: f64) -> Result<(), PlannerError> {
    let (x0, y0, x1, y1) = map.bounds();
    let grid = ((x1 - x0) / stride) * ((y1 - y0) / stride);
    if grid > MAX_SAMPLE_GRID {
        return Err(PlannerError::TooMuchWork(format!(
            "parameters.search.point_stride {stride} m over this {:.2} x {:.2} m map scans {grid:.0} grid points; the limit is {MAX_SAMPLE_GRID}",
            x1 - x0,
            y1 - y0
        )));
    }
    Ok(())
}

/// Plans a deposition on the current rayon pool (`pool`, or a pool of
/// `params.search.threads` threads when that differs): the MARS gap; the
/// search corridor ([`corridor::search_corridor`]); the bounds on the work
/// ([`MAX_SAMPLE_GRID`] grid points, [`MAX_CANDIDATES`] candidates per
/// stone), refused before any search; then for each candidate in order
/// the stone's plan ([`stone::plan_on`], level 1 standing the robot where
/// [`PoseChecker`] says it can), until one has poses. A stone over the
/// arm's payload is skipped. Deterministic for a state, request and seed,
/// whatever the pool's size.
pub fn plan_deposition(st: &SiteState, req: &DepositionRequest, pool: &rayon::ThreadPool, cancel: &CancelToken) -> Result<Deposition, PlannerError> {
    let t0 = Instant::now();
    let sp = &st.params.search;
    check_sample_grid(&st.map, sp.point_stride)?;
    let gap = pool.install(|| gap(st))?;
    let sel = &gap.selection;
    let robot_pose = req.robot_pose.unwrap_or(st.start);
    let mut search_corridor = corridor::search_corridor(&sel.corridor.mask, &st.map, &st.robot, &st.start, &st.targets);
    if robot_pose != st.start {
        search_corridor = corridor::clear_of_start(&search_corridor, &st.map, &st.robot, &robot_pose, corridor::START_CLEARANCE);
    }
    let points = sample_points(&st.map, &sel.u, &search_corridor, sp.point_stride, st.params.mars.gap_tolerance);
    let candidates = points.len() * sp.pose_inits.max(1) as usize * sp.mesh_samples.max(1) as usize;
    if candidates > MAX_CANDIDATES {
        return Err(PlannerError::TooMuchWork(format!(
            "{} sample points x {} pose inits x {} mesh samples = {candidates} candidates; the limit is {MAX_CANDIDATES} (raise parameters.search.point_stride)",
            points.len(),
            sp.pose_inits,
            sp.mesh_samples
        )));
    }
    if let Some(max) = req.max_steps {
        let stones = req.stones.len();
        let bound = work_bound(&st.params, stones, candidates);
        if bound > max {
            return Err(PlannerError::TooMuchWork(format!(
                "this plan may simulate up to {bound} physics steps ({stones} stone(s) x {candidates} candidates x {} steps, and level 5's {} releases of the poses kept), \
                 over the server's limit of {max} (--max-plan-steps); send fewer stones or raise parameters.search.point_stride",
                sp.sim_iters,
                st.params.filter.dyn_samples
            )));
        }
    }
    let own_pool;
    let run_pool = match sp.threads as usize {
        0 => pool,
        n if n == pool.current_num_threads() => pool,
        n => {
            own_pool = planner_pool(n).map_err(|e| PlannerError::Inconsistent(format!("planner pool of {n} threads: {e}")))?;
            &own_pool
        }
    };
    // The placed stones as bodies, once for every stone of the request.
    let t_placed = Instant::now();
    let tolerance = sp.placed_move_tolerance;
    let placed = (tolerance > 0.0 && !st.known_stones.is_empty())
        .then(|| Arc::new(run_pool.install(|| PlacedWorld::build(&st.map, &st.known_stones, tolerance, &SimSettings::from(sp)))));
    let placed_ms = ms(t_placed);
    cancel.check()?;
    // Level 1's stand poses: everything the robot can drive to from where
    // it is, in one search.
    let t_reach = Instant::now();
    let surface = nav_surface(&st.map, &st.robot);
    let reach = ReachMap::new(&surface, &st.robot, &robot_pose, &st.reach_options())
        .map_err(|why| PlannerError::Unplannable(format!("robot_pose: {why}")))?;
    let reach_ms = ms(t_reach);
    // Why not is asked only of a pose that fails.
    let stand = |p: &Pose2D, stone: (f64, f64, f64)| {
        reach.reach_clear_of(p, stone).map(|r| Stand { pose: r.pose, drive_length: r.length }).ok_or_else(|| if reach.reach(p).is_some() { NoStand::OverStone } else { NoStand::Unreached })
    };

    // The gap the arm reaches now, for `filter.max_reach_loss`: made on
    // the first stone with poses.
    let mut in_reach: Option<access::GapInReach> = None;
    let max_loss = st.params.filter.max_reach_loss;
    let reach_check = max_loss < 1.0;
    let mut attempts = Vec::with_capacity(req.stones.len());
    let mut chosen: Option<(String, stone::PlanOutput)> = None;
    let mut last = None;
    for stone in &req.stones {
        cancel.check()?;
        let payload = st.robot.arm.max_payload;
        if stone.shapes.mass > payload {
            attempts.push(StoneAttempt { stone_id: stone.id.clone(), outcome: AttemptOutcome::OverPayload { mass: stone.shapes.mass, payload } });
            continue;
        }
        let input = PlanInput {
            h: &st.map,
            u: &sel.u,
            corridor: &search_corridor,
            centerline: &sel.corridor.centerline,
            target: sel.target,
            stone: &stone.shapes,
            robot: &st.robot,
            stand: &stand,
            here: Some(reach.start()),
            params: &st.params,
            seed: req.seed,
            // With the reach check on, level 5 ranks a few spares, so that
            // a plan whose first poses cut the robot off still returns
            // the next ones that do not.
            max_results: if reach_check { req.max_results.saturating_add(REACH_SPARES) } else { req.max_results },
            placed: placed.clone(),
        };
        let mut out = stone::plan_on(&input, &points, run_pool, cancel).map_err(|e| match e {
            PlanError::Invalid(why) => PlannerError::Inconsistent(format!("stone '{}': {why}", stone.id)),
            other => other.into(),
        })?;
        out.filter.reachable_poses = reach.reached as u32;
        if !out.poses.is_empty() && reach_check {
            let t_access = Instant::now();
            let gap_in_reach = in_reach.get_or_insert_with(|| access::GapInReach::new(&reach, &st.map, &sel.u, &search_corridor, &st.robot, st.params.mars.gap_tolerance));
            let check = access::ReachCheck { gap: gap_in_reach, reach: &reach, h: &st.map, robot: &st.robot, max_loss };
            run_pool.install(|| access::drop_cutting_poses(&mut out, &check, &stone.shapes, req.max_results));
            out.timings.access_ms = ms(t_access);
        }
        let found = !out.poses.is_empty();
        attempts.push(StoneAttempt { stone_id: stone.id.clone(), outcome: AttemptOutcome::Searched { search: out.search, filter: out.filter, found } });
        if !found {
            last = Some(out);
            continue;
        }
        // The best pose of the stones so far: a stone whose best pose is
        // likely enough to succeed ends the search.
        let good = out.poses[0].success_probability >= st.params.filter.accept_success;
        let better = chosen.as_ref().is_none_or(|(_, best)| crate::filter::level5_order(&out.poses[0], &best.poses[0]).is_lt());
        if better {
            chosen = Some((stone.id.clone(), out));
        }
        if good {
            break;
        }
    }
    let (stone_id, mut plan) = match chosen {
        Some((id, out)) => (Some(id), Some(out)),
        None => (None, last),
    };
    for r in plan.iter_mut().flat_map(|o| o.poses.iter_mut()) {
        if let Some(s) = r.pose.stand {
            r.drive_path = reach.path_to(&s.pose);
        }
    }
    let mut timings = plan.as_ref().map(|o| o.timings).unwrap_or_default();
    timings.mars_ms = gap.elapsed_ms;
    timings.reach_ms = reach_ms;
    timings.placed_ms = placed_ms;
    timings.total_ms = ms(t0);
    Ok(Deposition { stone_id, plan, attempts, gap, timings, threads: run_pool.current_num_threads(), robot_pose: reach.start(), placed })
}

/// The poses beyond the request's `max_results` that level 5 ranks when
/// `filter.max_reach_loss` is on, for the reach check to fall back on
/// when it drops some of the first ones. Level 5's race keeps its first
/// poses exact whatever it is asked for, so a plan whose first poses pass
/// the check is the same with or without the spares.
pub const REACH_SPARES: usize = 3;

#[cfg(test)]
mod tests;
