//! One stone's plan: Valid Pose Search on given sample points, then filter
//! levels 1-5, with counts and timings that mirror
//! `proto/cairn/v1/plan.proto` (`FilterCounts`, `PhaseTimings`).

use std::time::Instant;

use crate::filter::{self, StandFn};
use crate::geom::heightmap::HeightMap;
use crate::geom::polyline::distance_to_polyline;
use crate::model::{Pose2D, RobotModel};
use crate::params::Params;
use crate::search::cancel::{CancelToken, Cancelled};
use crate::search::candidate::{CandidateRecord, CandidateStage, RankedPose, SearchCounts, StoneShapes, ValidPose};
use crate::search::scenario::Scenario;
use crate::search::vps::{SamplePoint, SearchContext, candidate_records, collect_valid, run_search, sample_points};

/// One plan request, resolved.
pub struct PlanInput<'a> {
    /// The current structure h.
    pub h: &'a HeightMap,
    /// Restricted MARS u on h's grid (u = h outside the corridor).
    pub u: &'a [f64],
    /// Corridor C(start, t*) mask on h's grid.
    pub corridor: &'a [bool],
    /// Polyline from the start to t*, m.
    pub centerline: &'a [(f64, f64)],
    /// t*, m.
    pub target: (f64, f64),
    /// The stone.
    pub stone: &'a StoneShapes,
    /// The robot (its arm for level 1, its wrist for the search).
    pub robot: &'a RobotModel,
    /// "The robot can drive from where it is to (near) this stand pose"
    /// (level 1).
    pub stand: &'a StandFn<'a>,
    /// Where the robot is (a stand pose it needs no drive for), if known.
    pub here: Option<Pose2D>,
    /// Search, filter and noise parameters (`mars.gap_tolerance` decides
    /// which cells are inside the target volume).
    pub params: &'a Params,
    /// Request seed.
    pub seed: u64,
    /// Most poses returned.
    pub max_results: usize,
    /// The stones already placed, as bodies on the terrain without them;
    /// `None`: part of h.
    pub placed: Option<std::sync::Arc<crate::search::placed::PlacedWorld>>,
}

/// The plan input of a scenario.
impl Scenario {
    /// The plan input for this scenario.
    pub fn input<'a>(&'a self, stand: &'a StandFn<'a>, max_results: usize) -> PlanInput<'a> {
        PlanInput {
            h: &self.h,
            u: &self.u,
            corridor: &self.corridor,
            centerline: &self.centerline,
            target: self.target,
            stone: &self.stone,
            robot: &self.robot,
            stand,
            here: None,
            params: &self.params,
            seed: self.seed,
            max_results,
            placed: None,
        }
    }
}

/// Poses left after each level (proto `FilterCounts`). `after_dynamics`
/// counts the poses with at least one valid level-5 sample (success
/// probability > 0); the others are dropped from the ranking.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[allow(missing_docs)]
pub struct FilterCounts {
    /// Valid poses whose stone falls more than `filter.max_settle_drop`
    /// from the release to its rest, dropped before level 1 (not in
    /// `input`).
    pub settle_drop: u32,
    /// No pose within `filter.max_settle_drop` came through the levels,
    /// so they ran again on every valid pose (`settle_drop` 0, `input` the
    /// search's valid poses): the bound is a preference, and never empties
    /// a plan on its own.
    pub settle_drop_waived: bool,
    pub input: u32,
    pub after_kinematics: u32,
    pub after_distance: u32,
    pub after_functionality: u32,
    pub after_mars: u32,
    pub after_dynamics: u32,
    /// Level-5 simulations run.
    pub dyn_simulations: u32,
    /// Level-5 samples that came to rest in the robot's way (counted as
    /// failures: see `filter::ReleaseSample::in_the_way`).
    pub dyn_in_the_way: u32,
    /// Level-5 samples that moved a placed stone further than
    /// `search.placed_move_tolerance` (failures).
    pub dyn_moved_stone: u32,
    /// Level 5's fine pass: poses simulated again at
    /// `filter.refine_time_step` ...
    pub fine_tried: u32,
    /// ... those kept (a valid sample at the fine step; `after_dynamics`
    /// without the pass) ...
    pub after_fine: u32,
    /// ... and its simulations (nominal releases and noise samples).
    pub fine_simulations: u32,
    /// Poses level 5 stopped sampling part way because they could no
    /// longer be among the plan's first `max_results` (not in
    /// `after_dynamics`; `filter::level5_dynamics`).
    pub dyn_raced_out: u32,
    /// Why level 1 dropped the poses it dropped.
    pub kinematics: filter::KinematicsDrops,
    /// Lattice poses level 1's reach search found the robot can drive to
    /// from where it is, its own pose included (set by `planner::plan`; 0
    /// from `plan_on` alone).
    pub reachable_poses: u32,
    /// Ranked poses the deposition plan dropped because the stone at rest
    /// there would cut the robot off from more than
    /// `filter.max_reach_loss` of the gap its arm reaches
    /// ([`super::access`]; 0 from `plan_on` alone).
    pub cut_off_reach: u32,
}

/// How far the stone of `v` falls from the release to its rest: the drop
/// of its centre of mass, m (negative when it rests higher).
pub fn settle_drop(v: &ValidPose) -> f64 {
    v.release_position.z - v.position.z
}

/// Wall-clock time of each phase, ms (proto `PhaseTimings`). One stone's
/// plan leaves `mars_ms` at 0; the deposition plan sets it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[allow(missing_docs)]
pub struct PhaseTimings {
    pub mars_ms: f64,
    /// Making the placed stones bodies ([`crate::search::placed`]): the
    /// split of the scan and the first settling (0 when they are part of
    /// the map).
    pub placed_ms: f64,
    /// Level 1's one lattice search from the robot's pose.
    pub reach_ms: f64,
    pub search_ms: f64,
    pub kinematics_ms: f64,
    pub distance_ms: f64,
    pub functionality_ms: f64,
    pub mars_filter_ms: f64,
    pub dynamics_ms: f64,
    /// Of `dynamics_ms`, level 5's fine pass.
    pub fine_ms: f64,
    /// The deposition plan's check of the ranked poses against
    /// `filter.max_reach_loss` ([`super::access`]).
    pub access_ms: f64,
    pub total_ms: f64,
}

/// A plan's result.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanOutput {
    /// Ranked poses, best first, at most `max_results`.
    pub poses: Vec<RankedPose>,
    /// Search counts.
    pub search: SearchCounts,
    /// Filter counts.
    pub filter: FilterCounts,
    /// Phase timings.
    pub timings: PhaseTimings,
    /// The request seed.
    pub seed: u64,
    /// The parameters used.
    pub params: Params,
    /// Threads of the pool that ran it.
    pub threads: usize,
    /// Every candidate, in candidate order, with how far it got.
    pub candidates: Vec<CandidateRecord>,
}

/// Why a plan could not run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PlanError {
    /// Stopped by the token.
    #[error(transparent)]
    Cancelled(#[from] Cancelled),
    /// Inconsistent input, naming the problem: grids of the wrong size, no
    /// mesh samples, a degenerate hull.
    #[error("invalid plan input: {0}")]
    Invalid(&'static str),
}

/// The planner's own rayon pool, threads named `cairn-planner-{i}`; 0
/// threads means one per available core. Never the global pool, so plans
/// never compete with anything else on it and tokio's workers never run
/// physics.
pub fn planner_pool(threads: usize) -> Result<rayon::ThreadPool, rayon::ThreadPoolBuildError> {
    rayon::ThreadPoolBuilder::new().num_threads(threads).thread_name(|i| format!("cairn-planner-{i}")).build()
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// The terrain sample points of a plan input (the grid sampling of h
/// inside the target volume).
pub fn input_points(input: &PlanInput) -> Vec<SamplePoint> {
    sample_points(input.h, input.u, input.corridor, input.params.search.point_stride, input.params.mars.gap_tolerance)
}

/// Plan one stone: Valid Pose Search, then filter levels 1-5, on `pool`.
/// Deterministic for a given input and seed, whatever the pool's size.
/// Returns `Err(Cancelled)` as soon as the token fires (every candidate and
/// every few physics steps check it), and `Err(Invalid)` for inconsistent
/// input rather than a panic. `pose_inits` and `mesh_samples` below 1
/// count as 1.
pub fn plan(input: &PlanInput, pool: &rayon::ThreadPool, cancel: &CancelToken) -> Result<PlanOutput, PlanError> {
    plan_on(input, &input_points(input), pool, cancel)
}

/// Set `v`'s distances to the input's target and centerline from its
/// predicted rest (after the search, and again after the fine pass moves
/// the rest).
fn measure_to_target(v: &mut ValidPose, input: &PlanInput) {
    v.distance_to_target = (v.position.x - input.target.0).hypot(v.position.y - input.target.1);
    v.distance_to_centerline = distance_to_polyline((v.position.x, v.position.y), input.centerline);
}

/// [`plan`] on sample points the caller already has ([`input_points`]).
pub fn plan_on(input: &PlanInput, points: &[SamplePoint], pool: &rayon::ThreadPool, cancel: &CancelToken) -> Result<PlanOutput, PlanError> {
    let total = Instant::now();
    let p = input.params;
    let mut ctx = SearchContext::new(input.h, input.u, input.corridor, input.stone, p)
        .ok_or(PlanError::Invalid("grids must match h and the stone needs a valid hull"))?;
    ctx.wrist = input.robot.wrist;
    ctx.placed = input.placed.clone();
    let mut timings = PhaseTimings::default();

    let t = Instant::now();
    let (inits, samples) = (p.search.pose_inits.max(1), p.search.mesh_samples.max(1));
    let results = pool.install(|| run_search(&ctx, points, inits, samples, input.seed, cancel))?;
    let (mut poses, search) = collect_valid(&results, points);
    let mut candidates = candidate_records(&results, points);
    for v in &mut poses {
        measure_to_target(v, input);
    }
    timings.search_ms = ms(t);

    let fp = &p.filter;
    let valid = poses.len();
    let gentle = |v: &ValidPose| settle_drop(v) <= fp.max_settle_drop;
    // Every valid pose in the search's order, for the levels to run on
    // again if no pose within the bound comes through them.
    let all = if poses.iter().all(gentle) { Vec::new() } else { poses.clone() };
    poses.retain(|v| {
        let keep = gentle(v);
        if let (false, Some(c)) = (keep, candidates.get_mut(v.index as usize)) {
            c.stage = CandidateStage::SettleDrop;
        }
        keep
    });
    let mut fc = FilterCounts { settle_drop: (valid - poses.len()) as u32, input: poses.len() as u32, ..Default::default() };
    let mut ranked = filter_levels(input, &ctx, poses, &mut candidates, &mut fc, &mut timings, pool, cancel)?;
    if ranked.is_empty() && !all.is_empty() {
        for v in &all {
            if let Some(c) = candidates.get_mut(v.index as usize) {
                c.stage = CandidateStage::Filtered(1);
            }
        }
        fc = FilterCounts { input: valid as u32, settle_drop_waived: true, ..Default::default() };
        ranked = filter_levels(input, &ctx, all, &mut candidates, &mut fc, &mut timings, pool, cancel)?;
    }
    ranked.truncate(input.max_results);
    for (i, r) in ranked.iter_mut().enumerate() {
        r.rank = i as u32 + 1;
        if let Some(c) = candidates.get_mut(r.pose.index as usize) {
            c.stage = CandidateStage::Ranked(r.rank);
        }
    }
    timings.total_ms = ms(total);

    Ok(PlanOutput {
        poses: ranked,
        search,
        filter: fc,
        timings,
        seed: input.seed,
        params: p.clone(),
        threads: pool.current_num_threads(),
        candidates,
    })
}

/// Filter levels 1 to 5 (and level 5's fine pass) on `poses`, the valid
/// poses `fc.input` counts: fills the rest of `fc`, adds each phase's
/// time to `timings`, moves each candidate's stage on past every level
/// that keeps it, and returns level 5's poses in order (not yet cut to
/// `max_results` or ranked).
#[allow(clippy::too_many_arguments)]
fn filter_levels(
    input: &PlanInput,
    ctx: &SearchContext,
    poses: Vec<ValidPose>,
    candidates: &mut [CandidateRecord],
    fc: &mut FilterCounts,
    timings: &mut PhaseTimings,
    pool: &rayon::ThreadPool,
    cancel: &CancelToken,
) -> Result<Vec<RankedPose>, PlanError> {
    let (p, fp) = (input.params, &input.params.filter);
    // Move each valid candidate on past every level that keeps it.
    let passed = |candidates: &mut [CandidateRecord], poses: &[ValidPose], level: u8| {
        for v in poses {
            if let Some(c) = candidates.get_mut(v.index as usize) {
                c.stage = CandidateStage::Filtered(level + 1);
            }
        }
    };
    let t = Instant::now();
    let (poses, drops) = filter::level1_kinematics(poses, ctx, input.robot, input.stone.mass, input.centerline, input.stand, input.here, fp.keep_kinematics);
    fc.after_kinematics = poses.len() as u32;
    fc.kinematics = drops;
    passed(candidates, &poses, 1);
    timings.kinematics_ms += ms(t);
    cancel.check()?;

    let t = Instant::now();
    let poses = filter::level2_distance(poses, fp.keep_distance);
    fc.after_distance = poses.len() as u32;
    passed(candidates, &poses, 2);
    timings.distance_ms += ms(t);

    let t = Instant::now();
    let poses = filter::level3_functionality(poses, input.stone.mass, fp.size_threshold, fp.keep_functionality);
    fc.after_functionality = poses.len() as u32;
    passed(candidates, &poses, 3);
    timings.functionality_ms += ms(t);

    let t = Instant::now();
    let poses = filter::level4_mars(poses, fp.keep_mars);
    fc.after_mars = poses.len() as u32;
    passed(candidates, &poses, 4);
    timings.mars_filter_ms += ms(t);
    cancel.check()?;

    let t = Instant::now();
    // The first max_results poses of level 5's order are returned; the fine
    // pass takes up to twice refine_poses of them in turn.
    let keep = if fp.refine_poses > 0 { input.max_results.max(2 * fp.refine_poses as usize) } else { input.max_results };
    let scored = pool.install(|| filter::level5_dynamics(ctx, poses, &p.noise, fp, input.stand, input.seed, keep, cancel))?;
    fc.dyn_raced_out = scored.raced_out;
    fc.dyn_simulations = scored.simulations;
    fc.dyn_in_the_way = scored.in_the_way;
    fc.dyn_moved_stone = scored.moved_stone;
    let mut ranked: Vec<RankedPose> = scored.poses.into_iter().filter(RankedPose::has_valid_sample).collect();
    fc.after_dynamics = ranked.len() as u32;
    fc.after_fine = fc.after_dynamics;
    if fp.refine_poses > 0 && fp.dyn_samples > 0 {
        let t_fine = Instant::now();
        let fine = pool.install(|| filter::level5_fine_step(ctx, ranked, &p.noise, fp, input.stand, input.seed, cancel))?;
        ranked = fine.poses;
        for r in &mut ranked {
            measure_to_target(&mut r.pose, input);
        }
        fc.fine_tried = fine.tried;
        fc.after_fine = ranked.len() as u32;
        fc.fine_simulations = fine.simulations;
        timings.fine_ms += ms(t_fine);
    }
    timings.dynamics_ms += ms(t);
    Ok(ranked)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::search::scenario::{self, stand_anywhere};
    use std::time::Duration;

    fn small() -> scenario::Scenario {
        let mut s = scenario::benchmark();
        s.params.search.point_stride = 0.04;
        s.params.search.pose_inits = 2;
        s.params.filter.dyn_samples = 4;
        // Level 5's fine pass on, so that the thread-count test covers it.
        s.params.filter.refine_poses = 4;
        s
    }

    /// Everything but the timings and the thread count, bit for bit (Debug
    /// prints f64 in shortest round-trip form).
    fn fingerprint(o: &PlanOutput) -> String {
        format!("{:?}|{:?}|{:?}|{}", o.poses, o.search, o.filter, o.seed)
    }

    #[test]
    fn one_and_two_threads_give_the_same_plan() {
        let s = small();
        let input = s.input(&stand_anywhere, 10);
        let a = plan(&input, &planner_pool(1).unwrap(), &CancelToken::new()).unwrap();
        let b = plan(&input, &planner_pool(2).unwrap(), &CancelToken::new()).unwrap();
        assert!(!a.poses.is_empty(), "{:?} {:?}", a.search, a.filter);
        assert_eq!((a.threads, b.threads), (1, 2));
        assert_eq!(fingerprint(&a), fingerprint(&b));
        // Ranks are 1.., in level 5's order, and the counts chain down.
        assert!(a.poses.iter().enumerate().all(|(i, p)| p.rank == i as u32 + 1));
        assert!(a.poses.windows(2).all(|w| crate::filter::level5_order(&w[0], &w[1]).is_le()));
        let f = a.filter;
        assert_eq!(f.input, a.search.valid);
        assert!(f.after_kinematics <= f.input && f.after_distance <= f.after_kinematics);
        assert!(f.after_functionality <= f.after_distance && f.after_mars <= f.after_functionality);
        assert!(f.after_dynamics <= f.after_mars);
        assert_eq!(f.dyn_simulations, f.after_mars * 4);
        // A different seed gives a different search.
        let mut s2 = small();
        s2.seed += 1;
        let c = plan(&s2.input(&stand_anywhere, 10), &planner_pool(2).unwrap(), &CancelToken::new()).unwrap();
        assert_ne!(fingerprint(&a), fingerprint(&c));
    }

    /// Level 5's fine pass ranks at most `refine_poses` poses, and each
    /// one's predicted rest is its release settled at the fine step: the
    /// oracle is a context built from scratch with 0.01 s steps for the
    /// same simulated time. Off, the ranking is level 5's first pass and
    /// each rest the search's.
    #[test]
    fn the_fine_pass_ranks_the_rests_the_fine_step_predicts() {
        let s = small();
        let pool = planner_pool(2).unwrap();
        let on = plan(&s.input(&stand_anywhere, 10), &pool, &CancelToken::new()).unwrap();
        let f = on.filter;
        assert!(!on.poses.is_empty(), "{f:?}");
        assert!(f.after_fine <= f.fine_tried && f.fine_tried <= 8 && f.fine_tried <= f.after_dynamics, "{f:?}");
        assert_eq!(on.poses.len() as u32, f.after_fine.min(4));
        // Each tried pose's nominal release, and 4 samples of each kept.
        assert!(f.fine_simulations >= f.fine_tried + 4 * f.after_fine && f.fine_simulations <= 5 * f.fine_tried, "{f:?}");
        let mut fine = s.params.clone();
        (fine.search.sim_time_step, fine.search.sim_iters, fine.search.settle_steps) = (0.01, 2700, 18);
        let ctx = SearchContext::new(&s.h, &s.u, &s.corridor, &s.stone, &fine).unwrap();
        let mut moved = 0;
        for r in &on.poses {
            let v = &r.pose;
            let stone = &ctx.stones[v.mesh_sample as usize];
            let release = crate::physics::frame::isometry(v.release_position, v.release_rotation);
            let patch = ctx.patch(v.release_position.x, v.release_position.y, stone).unwrap();
            let settled = ctx.settle_from(stone, &release, &patch, &[], &CancelToken::new());
            let crate::search::vps::Outcome::Valid { pose, clearance, .. } = settled.outcome else { panic!("{:?}", settled.outcome) };
            assert_eq!((pose.translation.vector, pose.rotation, clearance), (v.position, v.rotation, v.mars_clearance));
            let searched = on.candidates[v.index as usize].rest_position.unwrap();
            moved += usize::from((searched - v.position).norm() > 1e-4);
        }
        assert!(moved > 0, "the fine step moved no rest of {} by 0.1 mm", on.poses.len());
        let mut s = s;
        s.params.filter.refine_poses = 0;
        let off = plan(&s.input(&stand_anywhere, 10), &pool, &CancelToken::new()).unwrap();
        let g = off.filter;
        assert_eq!((g.fine_tried, g.fine_simulations, g.after_fine), (0, 0, g.after_dynamics));
        assert_eq!(off.poses.len() as u32, g.after_dynamics.min(10));
        assert!(off.poses.iter().all(|r| off.candidates[r.pose.index as usize].rest_position == Some(r.pose.position)));
        assert!(off.timings.fine_ms == 0.0 && on.timings.fine_ms > 0.0);
    }

    /// `filter.max_settle_drop` drops, before level 1, exactly the valid
    /// poses whose stone falls further from the release to its rest: the
    /// oracle counts them over the search's valid poses on their own.
    #[test]
    fn poses_whose_stone_falls_too_far_are_dropped_before_level_one() {
        use crate::search::vps::{collect_valid, run_search, sample_points};
        let mut s = small();
        s.params.filter.refine_poses = 0;
        let p = &s.params;
        let ctx = SearchContext::new(&s.h, &s.u, &s.corridor, &s.stone, p).unwrap();
        let pts = sample_points(&s.h, &s.u, &s.corridor, p.search.point_stride, p.mars.gap_tolerance);
        let (valid, _) = collect_valid(&run_search(&ctx, &pts, p.search.pose_inits, p.search.mesh_samples, s.seed, &CancelToken::new()).unwrap(), &pts);
        let mut drops: Vec<f64> = valid.iter().map(settle_drop).collect();
        drops.sort_by(f64::total_cmp);
        let max = drops[drops.len() / 2];
        let oracle = drops.iter().filter(|d| **d > max).count() as u32;
        assert!(oracle > 0 && drops[0] < max, "{drops:?}");
        let pool = planner_pool(2).unwrap();
        let off = plan(&s.input(&stand_anywhere, 10), &pool, &CancelToken::new()).unwrap();
        assert_eq!((off.filter.settle_drop, off.filter.input), (0, valid.len() as u32));
        s.params.filter.max_settle_drop = max;
        let on = plan(&s.input(&stand_anywhere, 10), &pool, &CancelToken::new()).unwrap();
        assert_eq!((on.filter.settle_drop, on.filter.input), (oracle, valid.len() as u32 - oracle));
        assert!(!on.poses.is_empty());
        assert!(on.poses.iter().all(|r| settle_drop(&r.pose) <= max));
        let dropped = on.candidates.iter().filter(|c| c.stage == CandidateStage::SettleDrop).count() as u32;
        assert_eq!(dropped, oracle);
        assert!(!on.filter.settle_drop_waived && !off.filter.settle_drop_waived);
        // A bound below every pose's fall leaves the levels nothing: they
        // run again on every valid pose, and the plan is the one without
        // the bound, stage for stage.
        s.params.filter.max_settle_drop = drops[0] - 1e-6;
        let waived = plan(&s.input(&stand_anywhere, 10), &pool, &CancelToken::new()).unwrap();
        assert!(waived.filter.settle_drop_waived);
        assert_eq!(FilterCounts { settle_drop_waived: false, ..waived.filter }, off.filter);
        assert_eq!(format!("{:?}", waived.poses), format!("{:?}", off.poses));
        let stages = |o: &PlanOutput| o.candidates.iter().map(|c| c.stage).collect::<Vec<_>>();
        assert_eq!(stages(&waived), stages(&off));
    }

    #[test]
    fn every_candidate_is_recorded_with_the_stage_the_counts_give_it() {
        let s = small();
        let out = plan(&s.input(&stand_anywhere, 3), &planner_pool(2).unwrap(), &CancelToken::new()).unwrap();
        let (c, f) = (&out.candidates, out.filter);
        assert_eq!(c.len() as u32, out.search.candidates);
        let count = |st: CandidateStage| c.iter().filter(|r| r.stage == st).count() as u32;
        assert_eq!(count(CandidateStage::AboveMars), out.search.rejected_above_mars);
        assert_eq!(count(CandidateStage::OutsideCorridor), out.search.rejected_outside_corridor);
        assert_eq!(count(CandidateStage::OffMap), out.search.rejected_off_map);
        assert_eq!(count(CandidateStage::FellThrough), out.search.rejected_fell_through);
        assert_eq!(count(CandidateStage::LeftPatch), out.search.rejected_left_patch);
        assert_eq!(count(CandidateStage::MovedStone), out.search.rejected_moved_stone);
        assert_eq!(count(CandidateStage::Filtered(1)), f.input - f.after_kinematics);
        assert_eq!(count(CandidateStage::Filtered(2)), f.after_kinematics - f.after_distance);
        assert_eq!(count(CandidateStage::Filtered(3)), f.after_distance - f.after_functionality);
        assert_eq!(count(CandidateStage::Filtered(4)), f.after_functionality - f.after_mars);
        // Level 5 drops some, max_results cuts the rest down to the 3 ranked.
        assert_eq!(count(CandidateStage::Filtered(5)), f.after_mars - out.poses.len() as u32);
        for p in &out.poses {
            let r = &c[p.pose.index as usize];
            assert_eq!(r.stage, CandidateStage::Ranked(p.rank));
            // The search's rest (the ranked pose's is the fine pass's).
            assert!(r.rest_position.is_some());
            assert_eq!((r.sample_point.x, r.sample_point.y), p.pose.sample_point);
            assert_eq!((r.init_index, r.mesh_sample), (p.pose.init_index, p.pose.mesh_sample));
        }
        assert_eq!(c.iter().map(|r| r.steps as u64).sum::<u64>(), out.search.physics_steps);
        assert!(c.iter().all(|r| r.rest_position.is_some() == matches!(r.stage, CandidateStage::SettleDrop | CandidateStage::Filtered(_) | CandidateStage::Ranked(_) | CandidateStage::CutOffReach)));
    }

    #[test]
    fn a_cancelled_search_stops_promptly() {
        let mut s = scenario::benchmark();
        s.params.search.point_stride = 0.004; // about 4000 points, 12000 candidates
        let input = s.input(&stand_anywhere, 10);
        let pool = planner_pool(2).unwrap();
        let token = CancelToken::new();
        let t2 = token.clone();
        let canceller = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(100));
            t2.cancel();
        });
        let start = Instant::now();
        let r = plan(&input, &pool, &token);
        canceller.join().unwrap();
        assert_eq!(r.unwrap_err(), PlanError::Cancelled(Cancelled::Cancelled));
        // The full search takes tens of seconds; a cancelled one returns
        // within about one candidate per worker of the 100 ms mark.
        assert!(start.elapsed() < Duration::from_secs(3), "took {:?}", start.elapsed());
        // A deadline in the past cancels before any candidate runs.
        let late = CancelToken::with_deadline(Instant::now());
        assert_eq!(plan(&input, &pool, &late).unwrap_err(), PlanError::Cancelled(Cancelled::DeadlineExceeded));
    }

    #[test]
    fn level_three_puts_heavy_stones_farther_from_the_centre_line() {
        let mean_offset = |mass: f64| {
            let mut s = small();
            s.params.filter.keep_distance = 1.0;
            s.params.filter.keep_mars = 1.0;
            s.params.filter.dyn_samples = 0;
            let k = mass / s.stone.mass;
            s.stone.mass = mass;
            s.stone.inertia *= k;
            let out = plan(&s.input(&stand_anywhere, 1000), &planner_pool(2).unwrap(), &CancelToken::new()).unwrap();
            assert!(out.poses.len() > 3);
            out.poses.iter().map(|p| p.pose.distance_to_centerline).sum::<f64>() / out.poses.len() as f64
        };
        let heavy = mean_offset(0.150);
        let light = mean_offset(0.050);
        assert!(heavy > light + 0.01, "150 g at {heavy} m, 50 g at {light} m from the centre line");
    }

    /// With the yaw-only wrist (the default), every release orientation is
    /// the held orientation (the body frame's axes) turned about the
    /// vertical: its quaternion has no x or y part, to 1e-9. The rest
    /// orientation is the physics' own, and some stones do tip as they
    /// settle. With the free wrist, releases are tilted.
    #[test]
    fn a_yaw_only_wrist_releases_the_stone_as_held_turned_about_the_vertical() {
        let s = small();
        assert_eq!(s.robot.wrist, crate::model::Wrist::YawOnly);
        let mut input = s.input(&stand_anywhere, 1000);
        let mut params = s.params.clone();
        params.filter.dyn_samples = 0;
        (params.filter.keep_distance, params.filter.keep_functionality, params.filter.keep_mars) = (1.0, 1.0, 1.0);
        input.params = &params;
        let out = plan(&input, &planner_pool(2).unwrap(), &CancelToken::new()).unwrap();
        assert!(out.poses.len() > 5, "{:?}", out.filter);
        let tilt = |q: &nalgebra::UnitQuaternion<f64>| q.i.hypot(q.j);
        for p in &out.poses {
            assert!(tilt(&p.pose.release_rotation) < 1e-9, "release {:?}", p.pose.release_rotation);
        }
        assert!(out.poses.iter().any(|p| tilt(&p.pose.rotation) > 1e-3), "no stone tipped as it settled");
        let mut free = s.robot.clone();
        free.wrist = crate::model::Wrist::Free;
        input.robot = &free;
        let out = plan(&input, &planner_pool(2).unwrap(), &CancelToken::new()).unwrap();
        assert!(out.poses.iter().any(|p| tilt(&p.pose.release_rotation) > 0.1));
    }

    /// Inconsistent input is an error, not an empty plan: a broken stored
    /// stone must not reach the client as "no valid pose".
    #[test]
    fn bad_input_is_an_error() {
        let s = small();
        let mut input = s.input(&stand_anywhere, 10);
        let short = vec![0.0; 3];
        input.u = &short;
        assert!(matches!(plan(&input, &planner_pool(1).unwrap(), &CancelToken::new()), Err(PlanError::Invalid(_))));
        let mut s = small();
        s.stone.samples.clear();
        assert!(matches!(plan(&s.input(&stand_anywhere, 10), &planner_pool(1).unwrap(), &CancelToken::new()), Err(PlanError::Invalid(_))));
    }
}
