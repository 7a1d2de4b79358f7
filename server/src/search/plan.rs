//! The plan: Valid Pose Search, then filter levels 1-5, with counts and
//! timings that mirror `proto/cairn/v1/plan.proto` (`RankedPose`,
//! `SearchCounts`, `FilterCounts`, `PhaseTimings`).

use std::time::Instant;

use nalgebra::{Isometry3, Matrix3, UnitQuaternion, Vector3};

use super::cancel::{CancelToken, Cancelled};
use super::vps::{SearchContext, collect_valid, run_search, sample_points};
use crate::filter;
use crate::geom::heightmap::HeightMap;
use crate::geom::mesh::TriMesh;
use crate::model::{Params, Pose2D, RobotModel};

/// A stone as the planner simulates it.
#[derive(Debug, Clone)]
pub struct StoneShapes {
    /// Mesh samples M_o of psi_obj_shape, body frame, centre of mass at the
    /// origin; at least one. Each is simulated as its convex hull.
    pub samples: Vec<TriMesh>,
    /// kg.
    pub mass: f64,
    /// Inertia about the centre of mass, body frame, kg m^2.
    pub inertia: Matrix3<f64>,
}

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
    /// The robot (its arm for level 1).
    pub robot: &'a RobotModel,
    /// "The robot can stand here": the navigability check.
    pub stand_ok: &'a (dyn Fn(&Pose2D) -> bool + Sync),
    /// Search, filter and noise parameters (`mars.gap_tolerance` decides
    /// which cells are inside the target volume).
    pub params: &'a Params,
    /// Request seed.
    pub seed: u64,
    /// Most poses returned.
    pub max_results: usize,
}

/// A valid pose found by the search, with what the filters add to it.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidPose {
    /// Candidate index `(point * inits + init) * mesh_samples + sample`:
    /// the final tie-break everywhere.
    pub index: u32,
    /// Terrain sample point t (x, y), m.
    pub sample_point: (f64, f64),
    /// Index of t among the sample points.
    pub point_index: u32,
    /// Pose init index.
    pub init_index: u32,
    /// Mesh sample index into `StoneShapes::samples`.
    pub mesh_sample: u32,
    /// Settled position of the centre of mass, m.
    pub position: Vector3<f64>,
    /// Settled orientation.
    pub rotation: UnitQuaternion<f64>,
    /// Least clearance between the hull and u, m.
    pub mars_clearance: f64,
    /// Horizontal distance to t*, m (level 2).
    pub distance_to_target: f64,
    /// Horizontal distance to the centre line, m (level 3).
    pub distance_to_centerline: f64,
    /// Where the robot stands to place it (level 1).
    pub robot_pose: Option<Pose2D>,
}

impl ValidPose {
    /// A settled pose from candidate `index` = (point, init, mesh sample),
    /// with its sample point, pose and clearance under u; the filter fields
    /// start empty.
    pub fn settled(
        index: u32,
        (point_index, init_index, mesh_sample): (u32, u32, u32),
        sample_point: (f64, f64),
        pose: &Isometry3<f64>,
        mars_clearance: f64,
    ) -> Self {
        Self {
            index,
            sample_point,
            point_index,
            init_index,
            mesh_sample,
            position: pose.translation.vector,
            rotation: pose.rotation,
            mars_clearance,
            distance_to_target: 0.0,
            distance_to_centerline: 0.0,
            robot_pose: None,
        }
    }
}

/// A ranked deposition pose (proto `RankedPose`).
#[derive(Debug, Clone, PartialEq)]
pub struct RankedPose {
    /// 1 is best.
    pub rank: u32,
    /// The pose found by the search and its filter data.
    pub pose: ValidPose,
    /// L2 norm of the mean level-5 placement error, m.
    pub score: f64,
    /// Share of the level-5 samples that stayed valid.
    pub success_probability: f64,
    /// Mean level-5 placement error (settled noisy minus nominal), m.
    pub mean_error: Vector3<f64>,
    /// Mean level-5 rotation error, rad.
    pub mean_rotation_error: f64,
}

/// Valid Pose Search counts (proto `SearchCounts`). Rejections are
/// exclusive, checked in the order no contact, off map, fell through,
/// unsettled, outside corridor, above u; `settled` = valid + outside
/// corridor + above u (at rest on the terrain).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[allow(missing_docs)]
pub struct SearchCounts {
    pub sample_points: u32,
    pub candidates: u32,
    pub settled: u32,
    pub valid: u32,
    pub rejected_above_mars: u32,
    pub rejected_outside_corridor: u32,
    pub rejected_off_map: u32,
    pub rejected_unsettled: u32,
    pub rejected_fell_through: u32,
    pub rejected_no_contact: u32,
    /// Total physics steps.
    pub physics_steps: u64,
}

/// Poses left after each level (proto `FilterCounts`). `after_dynamics`
/// counts the poses with at least one valid level-5 sample (success
/// probability > 0); the others are dropped from the ranking.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[allow(missing_docs)]
pub struct FilterCounts {
    pub input: u32,
    pub after_kinematics: u32,
    pub after_distance: u32,
    pub after_functionality: u32,
    pub after_mars: u32,
    pub after_dynamics: u32,
    /// Level-5 simulations run.
    pub dyn_simulations: u32,
}

/// Wall-clock time of each phase, ms (proto `PhaseTimings`; `mars_ms` is
/// the service's, not the planner's, and stays 0 here).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[allow(missing_docs)]
pub struct PhaseTimings {
    pub mars_ms: f64,
    pub search_ms: f64,
    pub kinematics_ms: f64,
    pub distance_ms: f64,
    pub functionality_ms: f64,
    pub mars_filter_ms: f64,
    pub dynamics_ms: f64,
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
}

/// Why a plan could not start.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PlanError {
    /// Stopped by the token.
    #[error(transparent)]
    Cancelled(#[from] Cancelled),
    /// Inconsistent input, naming the problem.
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

/// Plan a deposition: Valid Pose Search, then filter levels 1-5, on `pool`.
/// Deterministic for a given input and seed, whatever the pool's size.
/// Returns `Err(Cancelled)` as soon as the token fires (every candidate and
/// every few physics steps check it). Invalid input (grids of the wrong
/// size, no mesh samples, a degenerate hull) gives no poses and zero counts
/// rather than a panic; the service validates input first (use
/// [`try_plan`] to tell that case apart). `pose_inits` and `mesh_samples`
/// below 1 count as 1.
pub fn plan(input: &PlanInput, pool: &rayon::ThreadPool, cancel: &CancelToken) -> Result<PlanOutput, Cancelled> {
    match try_plan(input, pool, cancel) {
        Ok(out) => Ok(out),
        Err(PlanError::Cancelled(c)) => Err(c),
        Err(PlanError::Invalid(_)) => Ok(PlanOutput {
            poses: Vec::new(),
            search: SearchCounts::default(),
            filter: FilterCounts::default(),
            timings: PhaseTimings::default(),
            seed: input.seed,
            params: input.params.clone(),
            threads: pool.current_num_threads(),
        }),
    }
}

/// [`plan`], telling invalid input apart.
pub fn try_plan(input: &PlanInput, pool: &rayon::ThreadPool, cancel: &CancelToken) -> Result<PlanOutput, PlanError> {
    let total = Instant::now();
    let p = input.params;
    let ctx = SearchContext::new(input.h, input.u, input.corridor, input.stone, p)
        .ok_or(PlanError::Invalid("grids must match h and the stone needs a valid hull"))?;
    let mut timings = PhaseTimings::default();

    let t = Instant::now();
    let points = sample_points(input.h, input.u, input.corridor, p.search.point_stride, p.mars.gap_tolerance);
    let (inits, samples) = (p.search.pose_inits.max(1), p.search.mesh_samples.max(1));
    let results = pool.install(|| run_search(&ctx, &points, inits, samples, input.seed, cancel))?;
    let (mut poses, search) = collect_valid(&results, &points);
    for v in &mut poses {
        v.distance_to_target = (v.position.x - input.target.0).hypot(v.position.y - input.target.1);
        v.distance_to_centerline = filter::distance_to_polyline((v.position.x, v.position.y), input.centerline);
    }
    timings.search_ms = ms(t);

    let mut fc = FilterCounts { input: poses.len() as u32, ..Default::default() };
    let fp = &p.filter;

    let t = Instant::now();
    let poses = filter::level1_kinematics(poses, &ctx, input.robot, input.stone.mass, input.centerline, input.stand_ok, fp.keep_kinematics);
    fc.after_kinematics = poses.len() as u32;
    timings.kinematics_ms = ms(t);
    cancel.check()?;

    let t = Instant::now();
    let poses = filter::level2_distance(poses, fp.keep_distance);
    fc.after_distance = poses.len() as u32;
    timings.distance_ms = ms(t);

    let t = Instant::now();
    let poses = filter::level3_functionality(poses, input.stone.mass, fp.size_threshold, fp.keep_functionality);
    fc.after_functionality = poses.len() as u32;
    timings.functionality_ms = ms(t);

    let t = Instant::now();
    let poses = filter::level4_mars(poses, fp.keep_mars);
    fc.after_mars = poses.len() as u32;
    timings.mars_filter_ms = ms(t);
    cancel.check()?;

    let t = Instant::now();
    let scored = pool.install(|| filter::level5_dynamics(&ctx, poses, &p.noise, fp, input.seed, cancel))?;
    fc.dyn_simulations = scored.simulations;
    let mut ranked: Vec<RankedPose> = scored.poses.into_iter().filter(|r| r.success_probability > 0.0).collect();
    fc.after_dynamics = ranked.len() as u32;
    ranked.truncate(input.max_results);
    for (i, r) in ranked.iter_mut().enumerate() {
        r.rank = i as u32 + 1;
    }
    timings.dynamics_ms = ms(t);
    timings.total_ms = ms(total);

    Ok(PlanOutput {
        poses: ranked,
        search,
        filter: fc,
        timings,
        seed: input.seed,
        params: p.clone(),
        threads: pool.current_num_threads(),
    })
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
        // Ranks are 1.., scores ascending, and the counts chain down.
        assert!(a.poses.iter().enumerate().all(|(i, p)| p.rank == i as u32 + 1));
        assert!(a.poses.windows(2).all(|w| w[0].score <= w[1].score));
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
        assert_eq!(r.unwrap_err(), Cancelled::Cancelled);
        // The full search takes tens of seconds; a cancelled one returns
        // within about one candidate per worker of the 100 ms mark.
        assert!(start.elapsed() < Duration::from_secs(3), "took {:?}", start.elapsed());
        // A deadline in the past cancels before any candidate runs.
        let late = CancelToken::with_deadline(Instant::now());
        assert_eq!(plan(&input, &pool, &late).unwrap_err(), Cancelled::DeadlineExceeded);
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

    #[test]
    fn bad_input_gives_an_empty_plan() {
        let s = small();
        let mut input = s.input(&stand_anywhere, 10);
        let short = vec![0.0; 3];
        input.u = &short;
        let out = plan(&input, &planner_pool(1).unwrap(), &CancelToken::new()).unwrap();
        assert!(out.poses.is_empty() && out.search.candidates == 0);
        assert!(matches!(try_plan(&input, &planner_pool(1).unwrap(), &CancelToken::new()), Err(PlanError::Invalid(_))));
    }
}
