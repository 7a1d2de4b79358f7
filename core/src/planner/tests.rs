//! The deposition plan on a small ledge site: the gap, the stone loop, the
//! bounds on the work and the errors.

use super::*;
use crate::nav::{PoseChecker, find_path, wheel_step};
use crate::search::scenario;
use crate::search::RankedPose;

/// A 0.6 x 0.3 m site of 1 cm cells with a 4 cm platform from x = 0.45 m,
/// the default rover at (0.15, 0.15) facing +x, and the target on the
/// platform; a sparse search so that a plan takes well under a second.
fn ledge() -> SiteState {
    let map = HeightMap::from_fn(60, 30, 0.01, |x, _| if x >= 0.45 { 0.04 } else { 0.0 });
    let targets = (0..map.len())
        .filter(|&k| {
            let (ix, iy) = map.coords(k);
            let (x, y) = map.cell_center(ix, iy);
            (0.5..=0.55).contains(&x) && (0.12..=0.18).contains(&y)
        })
        .collect();
    let mut params = Params::default();
    params.search.point_stride = 0.03;
    params.search.pose_inits = 2;
    params.filter.dyn_samples = 2;
    // A 4 cm gap is only a stone high: let the stone rise a little above
    // u, as the simulated sites do.
    params.mars.rise_tolerance = 0.012;
    // Level 5's fine pass stays off (the default): at 0.01 s steps none of
    // the ledge's few poses keeps a valid sample (the stone rolls off the
    // foot of the step); stone.rs tests the pass.
    SiteState {
        site_id: "site-test".into(),
        version: 1,
        map,
        robot: RobotModel::default(),
        start: Pose2D { x: 0.15, y: 0.15, yaw: 0.0 },
        targets,
        params,
        stones_mean_volume: None,
        known_stones: Vec::new(),
    }
}

fn candidate(id: &str) -> StoneCandidate {
    StoneCandidate { id: id.into(), shapes: scenario::stone(scenario::BENCHMARK_SEED, 80) }
}

fn request(stones: Vec<StoneCandidate>) -> DepositionRequest {
    DepositionRequest { stones, seed: 7, max_results: 5, robot_pose: None, max_steps: None }
}

#[test]
fn the_gap_of_a_ledge_is_not_empty_and_bounds_the_stones() {
    let st = ledge();
    let g = gap(&st).unwrap();
    assert!(!g.empty && g.selection.gap_volume > 0.0);
    assert!(g.selection.u.iter().zip(&st.map.heights).all(|(u, h)| u >= h));
    assert!(st.targets.contains(&g.selection.target_cell));
    // No stones registered and no parameter: the paper's mean stone.
    assert_eq!(g.mean_stone_volume, PAPER_MEAN_STONE_VOLUME);
    let bound = g.selection.gap_volume / (PAPER_MEAN_STONE_VOLUME * st.params.mars.packing_density);
    assert!((g.stone_lower_bound - bound).abs() < 1e-9 * bound);
}

#[test]
fn the_mean_stone_volume_is_the_parameter_then_the_sites_then_the_papers() {
    let mut st = ledge();
    assert_eq!(st.mean_stone_volume(), PAPER_MEAN_STONE_VOLUME);
    st.stones_mean_volume = Some(2e-5);
    assert_eq!(st.mean_stone_volume(), 2e-5);
    st.stones_mean_volume = Some(0.0);
    assert_eq!(st.mean_stone_volume(), PAPER_MEAN_STONE_VOLUME);
    st.params.mars.mean_stone_volume = Some(3e-5);
    assert_eq!(st.mean_stone_volume(), 3e-5);
}

#[test]
fn a_target_nobody_can_evaluate_is_unplannable() {
    let mut st = ledge();
    st.targets = vec![st.map.len() + 5];
    assert!(matches!(gap(&st), Err(PlannerError::Unplannable(_))));
}

/// A stone over the payload is skipped, the next one is planned; its
/// poses lie in the search corridor (not under the start, not on the
/// target) and each has a navigable stand pose; 1 and 2 threads agree.
#[test]
fn plans_the_first_stone_that_has_a_pose_and_skips_heavy_ones() {
    let st = ledge();
    let mut heavy = candidate("stone-heavy");
    heavy.shapes.mass = 1.0;
    let req = request(vec![heavy, candidate("stone-ok")]);
    let one = plan_deposition(&st, &req, &planner_pool(1).unwrap(), &CancelToken::new()).unwrap();
    assert_eq!(one.stone_id.as_deref(), Some("stone-ok"), "{:?}", one.attempts);
    assert_eq!(one.attempts.len(), 2);
    assert!(matches!(one.attempts[0].outcome, AttemptOutcome::OverPayload { mass: 1.0, payload } if payload == st.robot.arm.max_payload));
    let AttemptOutcome::Searched { search, found: true, .. } = one.attempts[1].outcome else { panic!("{:?}", one.attempts[1]) };
    let plan = one.plan.as_ref().unwrap();
    assert_eq!(search, plan.search);
    assert!(!plan.poses.is_empty() && plan.poses.len() <= 5);
    let corridor = corridor::search_corridor(&one.gap.selection.corridor.mask, &st.map, &st.robot, &st.start, &st.targets);
    let checker = PoseChecker::new(&st.robot, st.map.cell);
    for p in &plan.poses {
        let (ix, iy) = st.map.cell_of(p.pose.position.x, p.pose.position.y).unwrap();
        assert!(corridor[st.map.index(ix, iy)], "pose {:?} outside the search corridor", p.pose.position);
        let stand = p.pose.stand.expect("level 1 records the stand pose").pose;
        assert!(checker.check(&st.map, &stand).navigable);
    }
    assert!(one.timings.mars_ms > 0.0 && one.timings.total_ms >= one.timings.mars_ms + one.timings.search_ms);
    let two = plan_deposition(&st, &req, &planner_pool(2).unwrap(), &CancelToken::new()).unwrap();
    assert_eq!(format!("{:?}", plan.poses), format!("{:?}", two.plan.unwrap().poses));
    assert_eq!(one.attempts, two.attempts);
}

/// `filter.accept_success`: the plan searches on past a stone whose best
/// pose is less likely to succeed and takes the best of the stones it
/// searched. The oracle: each stone planned alone (the same seed gives a
/// stone the same search in a longer request).
#[test]
fn a_stone_below_the_accepted_success_lets_the_next_stones_compete() {
    let mut st = ledge();
    st.params.filter.dyn_samples = 4;
    let pool = planner_pool(2).unwrap();
    let stones: Vec<StoneCandidate> = [81, 82, 80, 83]
        .into_iter()
        .map(|k| StoneCandidate { id: format!("stone-{k}"), shapes: scenario::stone(scenario::BENCHMARK_SEED, k) })
        .collect();
    let alone: Vec<RankedPose> = stones
        .iter()
        .map(|s| plan_deposition(&st, &request(vec![s.clone()]), &pool, &CancelToken::new()).unwrap().plan.unwrap().poses[0].clone())
        .collect();
    let best_of = |upto: usize| (0..upto).min_by(|&a, &b| crate::filter::level5_order(&alone[a], &alone[b]).then(a.cmp(&b))).unwrap();
    // With 4 samples the success probability is (k + 1) / 6. Alone, the
    // stones reach 3, 2, 4 and 4 of 4 valid here: 0.6 takes the first;
    // 0.7 searches on to the third; 0.9 is reached by none, so all are
    // searched and the best wins on its score among equal success
    // probabilities (the fourth of four, the third of three).
    let valid: Vec<u32> = alone.iter().map(|p| p.valid_samples).collect();
    assert_eq!(valid, [3, 2, 4, 4]);
    for (accept, n) in [(0.0, 4), (0.6, 4), (0.7, 4), (0.9, 4), (0.9, 3)] {
        st.params.filter.accept_success = accept;
        let d = plan_deposition(&st, &request(stones[..n].to_vec()), &pool, &CancelToken::new()).unwrap();
        // Searched up to the first stone good enough (all when none is),
        // and the best of those taken.
        let searched = alone[..n].iter().position(|p| p.success_probability >= accept).map_or(n, |i| i + 1);
        let want = best_of(searched);
        assert_eq!(d.attempts.len(), searched, "accept {accept}: {:?}", alone.iter().map(|p| p.success_probability).collect::<Vec<_>>());
        assert_eq!(d.stone_id.as_deref(), Some(stones[want].id.as_str()), "accept {accept}");
        assert_eq!(format!("{:?}", d.plan.unwrap().poses[0]), format!("{:?}", alone[want]));
    }
    eprintln!("alone: {:?}", alone.iter().map(|p| (p.success_probability, p.score)).collect::<Vec<_>>());
}

#[test]
fn no_stone_with_a_pose_reports_every_attempt() {
    let st = ledge();
    let mut heavy = candidate("stone-heavy");
    heavy.shapes.mass = 0.5;
    let out = plan_deposition(&st, &request(vec![heavy]), &planner_pool(1).unwrap(), &CancelToken::new()).unwrap();
    assert_eq!(out.stone_id, None);
    assert!(out.plan.is_none());
    assert_eq!(out.attempts.len(), 1);
}

#[test]
fn too_much_work_is_refused_before_any_search() {
    let mut st = ledge();
    st.params.search.point_stride = 0.0002;
    let e = plan_deposition(&st, &request(vec![candidate("a")]), &planner_pool(1).unwrap(), &CancelToken::new()).unwrap_err();
    assert!(matches!(&e, PlannerError::TooMuchWork(m) if m.contains("point_stride")), "{e}");
    let mut st = ledge();
    st.params.search.point_stride = 0.001;
    st.params.search.pose_inits = 64;
    st.params.search.mesh_samples = 64;
    let e = plan_deposition(&st, &request(vec![candidate("a")]), &planner_pool(1).unwrap(), &CancelToken::new()).unwrap_err();
    assert!(matches!(&e, PlannerError::TooMuchWork(m) if m.contains("candidates")), "{e}");
}

/// The step budget counts the worst case of every stone sent, before any
/// search: a budget one step under the bound of two stones refuses them,
/// the bound itself does not, and one stone fits under it.
#[test]
fn the_step_budget_is_the_worst_case_of_every_stone() {
    let mut st = ledge();
    st.params.filter.refine_poses = 4;
    let pool = planner_pool(1).unwrap();
    // The candidates of this site, from a plan's own count.
    let out = plan_deposition(&st, &request(vec![candidate("a")]), &pool, &CancelToken::new()).unwrap();
    let candidates = out.plan.as_ref().map(|p| p.search.candidates as usize).unwrap();
    let two = work_bound(&st.params, 2, candidates);
    assert_eq!(two, 2 * work_bound(&st.params, 1, candidates));
    let f = &st.params.filter;
    let kept = (candidates as f64 * f.keep_kinematics * f.keep_distance * f.keep_functionality * f.keep_mars).ceil();
    // Level 5's fine pass: at most twice refine_poses poses, each with its
    // nominal release and its noise samples, in 0.01 s steps for the
    // search's 300 x 0.09 s.
    assert_eq!((f.refine_poses, f.refine_time_step, st.params.search.sim_time_step), (4, 0.01, 0.09));
    let fine = 8f64.min(kept) * (1.0 + f.dyn_samples as f64) * 2700.0;
    assert_eq!(
        work_bound(&st.params, 1, candidates),
        ((candidates as f64 + kept * f.dyn_samples as f64) * st.params.search.sim_iters as f64 + fine) as u64
    );
    let mut off = st.params.clone();
    off.filter.refine_poses = 0;
    assert_eq!(work_bound(&off, 1, candidates), ((candidates as f64 + kept * f.dyn_samples as f64) * st.params.search.sim_iters as f64) as u64);
    let ask = |max: u64, n: usize| {
        let stones = (0..n).map(|k| candidate(&format!("s{k}"))).collect();
        plan_deposition(&st, &DepositionRequest { max_steps: Some(max), ..request(stones) }, &pool, &CancelToken::new())
    };
    let e = ask(two - 1, 2).unwrap_err();
    assert!(matches!(&e, PlannerError::TooMuchWork(m) if m.contains("--max-plan-steps") && m.contains("2 stone(s)")), "{e}");
    assert!(ask(two, 2).is_ok());
    assert!(ask(two - 1, 1).is_ok());
    // What the plan really simulated is within the bound.
    assert!(out.plan.unwrap().search.physics_steps <= work_bound(&st.params, 1, candidates));
}

#[test]
fn a_stone_without_a_hull_is_inconsistent_not_poseless() {
    let st = ledge();
    let mut broken = candidate("stone-broken");
    broken.shapes.samples.clear();
    let e = plan_deposition(&st, &request(vec![broken]), &planner_pool(1).unwrap(), &CancelToken::new()).unwrap_err();
    assert!(matches!(&e, PlannerError::Inconsistent(m) if m.contains("stone-broken")), "{e}");
}

#[test]
fn a_fired_token_stops_the_plan() {
    let st = ledge();
    let token = CancelToken::new();
    token.cancel();
    let e = plan_deposition(&st, &request(vec![candidate("a")]), &planner_pool(1).unwrap(), &token).unwrap_err();
    assert_eq!(e, PlannerError::Cancelled(Cancelled::Cancelled));
}

/// An independent check of a plan's stand poses from `from`: each is
/// navigable, A* ([`find_path`]) finds the robot a way to its cell, and
/// the plan's drive starts at the robot's lattice pose, ends at the stand
/// pose, makes only moves the robot can (navigable poses, no step over the
/// limit) and is as long as its `drive_length`.
fn assert_reachable(st: &SiteState, d: &Deposition, from: Pose2D) {
    let checker = PoseChecker::new(&st.robot, st.map.cell);
    let plan = d.plan.as_ref().expect("a plan");
    assert!(!plan.poses.is_empty());
    for p in &plan.poses {
        let stand = p.pose.stand.expect("level 1 records the stand pose");
        assert!(checker.check(&st.map, &stand.pose).navigable);
        let cell = st.map.cell_of(stand.pose.x, stand.pose.y).map(|(ix, iy)| st.map.index(ix, iy)).unwrap();
        let astar = find_path(&st.map, &st.robot, from, &[cell], &NavOptions::default());
        assert!(astar.reachable, "stand pose {:?} unreachable by A*: {}", stand.pose, astar.reason);
        let path = &p.drive_path;
        assert_eq!(path.first(), Some(&d.robot_pose));
        assert_eq!(path.last(), Some(&stand.pose));
        let mut length = 0.0;
        for w in path.windows(2) {
            assert!(checker.check(&st.map, &w[1]).navigable);
            assert!(wheel_step(&st.map, &st.robot, &w[0], &w[1]).0 <= st.robot.max_step_height + 1e-12);
            length += (w[1].x - w[0].x).hypot(w[1].y - w[0].y);
        }
        assert!((length - stand.drive_length).abs() < 1e-9, "{length} vs {}", stand.drive_length);
        // No pose of the drive has the stone, at rest, under the robot: it
        // can back out the way it came.
        let mesh = &candidate("a").shapes.samples[p.pose.mesh_sample as usize];
        let rest = crate::physics::frame::isometry(p.pose.position, p.pose.rotation);
        for w in path {
            let (s, c) = w.yaw.sin_cos();
            for v in &mesh.vertices {
                let q = rest * v;
                let (dx, dy) = (q.x - w.x, q.y - w.y);
                let inside = (c * dx + s * dy).abs() <= 0.5 * st.robot.length && (-s * dx + c * dy).abs() <= 0.5 * st.robot.width;
                assert!(!inside, "the stone at rest lies under the robot at {w:?} on its drive");
            }
        }
    }
}

/// A 0.9 x 0.3 m site: the ledge site's 4 cm platform (twice the robot's
/// step limit) runs on to x = 0.9 m, room for the robot up there.
fn long_ledge() -> SiteState {
    let mut st = ledge();
    st.map = HeightMap::from_fn(90, 30, 0.01, |x, _| if x >= 0.45 { 0.04 } else { 0.0 });
    st.targets = (0..st.map.len())
        .filter(|&k| {
            let (x, y) = st.map.cell_center(st.map.coords(k).0, st.map.coords(k).1);
            (0.5..=0.55).contains(&x) && (0.12..=0.18).contains(&y)
        })
        .collect();
    st
}

/// Every stand pose of a plan is reachable from the robot's pose (checked
/// by A*), from the start and from the platform: a robot up on the
/// platform cannot get down the 4 cm step, so all its stand poses are on
/// the platform, and all of the start's below it.
#[test]
fn every_stand_pose_is_reachable_from_the_robots_pose() {
    let st = long_ledge();
    let below = plan_deposition(&st, &request(vec![candidate("a")]), &planner_pool(2).unwrap(), &CancelToken::new()).unwrap();
    assert_reachable(&st, &below, st.start);
    assert!(below.plan.as_ref().unwrap().poses.iter().all(|p| p.pose.stand.unwrap().pose.x + 0.5 * st.robot.length < 0.45));
    let up = Pose2D { x: 0.75, y: 0.15, yaw: std::f64::consts::PI };
    let mut req = request(vec![candidate("a")]);
    req.robot_pose = Some(up);
    let above = plan_deposition(&st, &req, &planner_pool(2).unwrap(), &CancelToken::new()).unwrap();
    assert_reachable(&st, &above, up);
    assert!(above.plan.as_ref().unwrap().poses.iter().all(|p| p.pose.stand.unwrap().pose.x - 0.5 * st.robot.length >= 0.45));
    // The reach search's size: at most 16 headings on every cell the robot
    // can be on: the half of the map below the step from below (it can
    // drive up the step nowhere), the platform from above.
    let (n_below, n_above) = (below.plan.as_ref().unwrap().filter.reachable_poses, above.plan.as_ref().unwrap().filter.reachable_poses);
    let platform_cells = (0..st.map.len()).filter(|&k| st.map.cell_center(st.map.coords(k).0, st.map.coords(k).1).0 >= 0.45).count() as u32;
    assert!(n_above > 1 && n_above <= 16 * platform_cells, "{n_above} of {platform_cells} cells");
    assert!(n_below > 1 && n_below <= 16 * (st.map.len() as u32 - platform_cells), "{n_below}");
    // A robot off the map: no plan, and why.
    req.robot_pose = Some(Pose2D { x: 2.0, y: 0.15, yaw: 0.0 });
    let e = plan_deposition(&st, &req, &planner_pool(1).unwrap(), &CancelToken::new()).unwrap_err();
    assert!(matches!(&e, PlannerError::Unplannable(m) if m.starts_with("robot_pose")), "{e}");
}

/// Placed stones as bodies in a whole plan: three boxes set down in front
/// of the ledge, in the scan and reported. With the tolerance set, all
/// three are bodies, the plan is the same on one thread and on two, and
/// it differs from the frozen map's; with it 0 they are part of the map.
#[test]
fn placed_stones_are_bodies_and_the_plan_is_deterministic() {
    use crate::physics::sim::StoneBody;
    use crate::search::placed::KnownStone;
    let mut st = ledge();
    let before = std::sync::Arc::new(st.map.clone());
    let body = StoneBody::from_mesh(&crate::geom::mesh::TriMesh::cuboid(0.014, 0.014, 0.01), 0.02, nalgebra::Matrix3::identity() * 3e-6).unwrap();
    for (k, &(x, y)) in [(0.405, 0.125), (0.405, 0.175), (0.365, 0.15)].iter().enumerate() {
        for i in 0..st.map.len() {
            let (cx, cy) = st.map.cell_center(st.map.coords(i).0, st.map.coords(i).1);
            if (cx - x).abs() < 0.015 && (cy - y).abs() < 0.015 {
                st.map.heights[i] = 0.02;
            }
        }
        st.known_stones.push(KnownStone { id: format!("b{k}"), body: body.clone(), pose: nalgebra::Isometry3::translation(x, y, 0.01), before: before.clone() });
    }
    st.params.search.placed_move_tolerance = 0.01;
    let req = request(vec![candidate("a")]);
    let one = plan_deposition(&st, &req, &planner_pool(1).unwrap(), &CancelToken::new()).unwrap();
    let two = plan_deposition(&st, &req, &planner_pool(2).unwrap(), &CancelToken::new()).unwrap();
    let w = one.placed.as_ref().expect("placed stones as bodies");
    assert_eq!((w.stones.len(), w.left_in_map.len()), (3, 0), "{w:?}");
    let (a, b) = (one.plan.as_ref().unwrap(), two.plan.as_ref().unwrap());
    assert!(!a.poses.is_empty(), "{:?}", a.search);
    assert_eq!(format!("{:?}{:?}{:?}", a.poses, a.search, a.filter), format!("{:?}{:?}{:?}", b.poses, b.search, b.filter));
    assert!(one.timings.placed_ms > 0.0);
    st.params.search.placed_move_tolerance = 0.0;
    let frozen = plan_deposition(&st, &req, &planner_pool(2).unwrap(), &CancelToken::new()).unwrap();
    assert!(frozen.placed.is_none());
    let f = frozen.plan.as_ref().unwrap();
    assert_eq!(f.search.rejected_moved_stone, 0);
    assert_ne!(format!("{:?}", a.search), format!("{:?}", f.search), "the bodies change the search");
}

/// A 0.9 m site whose ledge is out of the arm's reach (0.25 m here) from
/// the start, with a pit `pit` deep on the way there (x 0.42 to 0.5 m),
/// and searches that keep every pose past level 1.
fn far_ledge(pit: f64) -> SiteState {
    let mut st = ledge();
    st.map = HeightMap::from_fn(90, 30, 0.01, |x, _| match x {
        x if x >= 0.75 => 0.04,
        x if (0.42..0.50).contains(&x) => -pit,
        _ => 0.0,
    });
    st.targets = (0..st.map.len())
        .filter(|&k| {
            let (x, y) = st.map.cell_center(st.map.coords(k).0, st.map.coords(k).1);
            (0.8..=0.85).contains(&x) && (0.12..=0.18).contains(&y)
        })
        .collect();
    st.robot.arm.max_reach = 0.25;
    st.params.mars.stand_footprint_margin = 0.01;
    st.params.search.point_stride = 0.02;
    st.params.filter.keep_distance = 1.0;
    st.params.filter.keep_functionality = 1.0;
    st.params.filter.keep_mars = 1.0;
    st
}

/// The share of the gap the arm reaches from `st`'s start that it no
/// longer reaches with the ground under `disc` a wall the robot cannot
/// pass over (an independent oracle for [`access::GapInReach::loss`]: the
/// wall goes into the height map, every cell's reach is brute force over
/// the mounts of every pose one reach search finds).
fn oracle_loss(st: &SiteState, disc: (f64, f64, f64)) -> f64 {
    let g = gap(st).unwrap();
    let corridor = corridor::search_corridor(&g.selection.corridor.mask, &st.map, &st.robot, &st.start, &st.targets);
    let arm = &st.robot.arm;
    let centre = |k: usize| st.map.cell_center(st.map.coords(k).0, st.map.coords(k).1);
    let in_reach = |map: &HeightMap| -> Vec<bool> {
        let surface = nav_surface(map, &st.robot);
        let Ok(reach) = ReachMap::new(&surface, &st.robot, &st.start, &st.reach_options()) else { return vec![false; map.len()] };
        let mounts: Vec<(f64, f64)> = reach
            .reached_poses()
            .filter_map(|p| {
                let (x, y) = PoseChecker::to_world(&p, arm.mount[0], arm.mount[1]);
                map.cell_of(x, y).map(|(i, j)| map.cell_center(i, j))
            })
            .collect();
        (0..map.len())
            .map(|k| {
                let (x, y) = centre(k);
                mounts.iter().any(|&(mx, my)| (arm.min_reach - 1e-9..=arm.max_reach + 1e-9).contains(&(x - mx).hypot(y - my)))
            })
            .collect()
    };
    let inside = |k: usize| {
        let (x, y) = centre(k);
        (x - disc.0).hypot(y - disc.1) <= disc.2
    };
    let mut walled = st.map.clone();
    for k in (0..walled.len()).filter(|&k| inside(k)) {
        walled.heights[k] += 1.0;
    }
    let (before, after) = (in_reach(&st.map), in_reach(&walled));
    let (mut lost, mut total) = (0.0, 0.0);
    for k in (0..st.map.len()).filter(|&k| corridor[k] && !inside(k) && before[k]) {
        let depth = g.selection.u[k] - st.map.heights[k];
        if depth > st.params.mars.gap_tolerance {
            total += depth;
            lost += if after[k] { 0.0 } else { depth };
        }
    }
    if total > 0.0 { lost / total } else { 0.0 }
}

/// `filter.max_reach_loss`: with it off (1) the plan ranks every pose;
/// below that it keeps exactly those of them whose stone at rest cuts the
/// arm off from no more than that share of the gap it reaches
/// ([`oracle_loss`]), in the same order, ranks closed up, and counts the
/// rest. On the far ledge with a shallow pit the poses are at the ledge
/// and cut nothing off; with a deep pit (the robot cannot cross) they are
/// in the pit, and each pushes the robot's nearest stand pose back.
#[test]
fn poses_that_cut_the_robot_off_from_the_gap_are_dropped() {
    let pool = planner_pool(2).unwrap();
    let mut req = request(vec![candidate("stone-a")]);
    req.max_results = 64;
    let (mut kept_any, mut dropped_any) = (false, false);
    for pit in [0.015, 0.03] {
        let mut st = far_ledge(pit);
        st.params.filter.max_reach_loss = 1.0;
        let off = plan_deposition(&st, &req, &pool, &CancelToken::new()).unwrap();
        let all = off.plan.as_ref().unwrap().poses.clone();
        assert_eq!(off.plan.as_ref().unwrap().filter.cut_off_reach, 0);
        let shares: Vec<f64> = all.iter().map(|p| oracle_loss(&st, access::rest_disc(&candidate("x").shapes, &p.pose))).collect();
        for max in [0.0, 0.05, 0.1] {
            // No share within 1 % of the threshold: the oracle's walled
            // cells and the lattice's disc test may differ by a cell.
            assert!(shares.iter().all(|s| (s - max).abs() > 0.01 || *s < 1e-9), "pit {pit}: {shares:?} too near {max}");
            st.params.filter.max_reach_loss = max;
            let on = plan_deposition(&st, &req, &pool, &CancelToken::new()).unwrap();
            let kept = on.plan.as_ref().map(|p| p.poses.clone()).unwrap_or_default();
            let counted = on.attempts.iter().find_map(|a| match &a.outcome {
                AttemptOutcome::Searched { filter, .. } => Some(filter.cut_off_reach),
                AttemptOutcome::OverPayload { .. } => None,
            });
            let want: Vec<String> = all.iter().zip(&shares).filter(|(_, s)| **s <= max + 1e-9).map(|(p, _)| format!("{:?}", p.pose.position)).collect();
            let got: Vec<String> = kept.iter().map(|p| format!("{:?}", p.pose.position)).collect();
            assert_eq!(got, want, "pit {pit}, max {max}: shares {shares:?}");
            assert_eq!(counted, Some((all.len() - kept.len()) as u32));
            assert!(kept.iter().enumerate().all(|(i, p)| p.rank == i as u32 + 1));
            // The candidate records say the same.
            if let Some(plan) = &on.plan {
                let cut = plan.candidates.iter().filter(|c| c.stage == crate::search::candidate::CandidateStage::CutOffReach).count();
                assert_eq!(cut, all.len() - kept.len());
                assert!(kept.iter().all(|p| plan.candidates[p.pose.index as usize].stage == crate::search::candidate::CandidateStage::Ranked(p.rank)));
            }
            kept_any |= !kept.is_empty();
            dropped_any |= kept.len() < all.len();
            // Asked for one pose, the plan returns the first that passes
            // among level 5's first 1 + REACH_SPARES (the first poses of
            // its order are the same whatever it is asked for), on 1 and
            // 2 threads alike, counting the ones before it.
            let mut one = req.clone();
            one.max_results = 1;
            let first = all.iter().zip(&shares).take(1 + super::REACH_SPARES).position(|(_, s)| *s <= max + 1e-9);
            for threads in [1, 2] {
                let on = plan_deposition(&st, &one, &planner_pool(threads).unwrap(), &CancelToken::new()).unwrap();
                let got: Vec<String> = on.plan.as_ref().map(|p| p.poses.iter().map(|p| format!("{:?} {}", p.pose.position, p.rank)).collect()).unwrap_or_default();
                let want: Vec<String> = first.map(|i| format!("{:?} 1", all[i].pose.position)).into_iter().collect();
                assert_eq!(got, want, "pit {pit}, max {max}, {threads} thread(s): shares {shares:?}");
                let counted = on.attempts.iter().find_map(|a| match &a.outcome {
                    AttemptOutcome::Searched { filter, .. } => Some(filter.cut_off_reach),
                    AttemptOutcome::OverPayload { .. } => None,
                });
                assert_eq!(counted, Some(first.unwrap_or(all.len().min(1 + super::REACH_SPARES)) as u32));
            }
        }
    }
    assert!(kept_any && dropped_any, "the sites must have poses of both kinds");

    // Mixed poses: with the deep pit each pose cuts off 7.7 to 7.9 % of the
    // gap, and a bound between the least and the first pose's share drops
    // the first. Asked for one pose, the plan returns the first of level
    // 5's spares that the same check keeps when every pose is ranked.
    let mut st = far_ledge(0.03);
    st.params.filter.max_reach_loss = 1.0;
    let all = plan_deposition(&st, &req, &pool, &CancelToken::new()).unwrap().plan.unwrap().poses;
    let shares: Vec<f64> = all.iter().map(|p| oracle_loss(&st, access::rest_disc(&candidate("x").shapes, &p.pose))).collect();
    let least = shares.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(least < shares[0] && shares.iter().take(1 + super::REACH_SPARES).any(|s| *s == least), "{shares:?}");
    st.params.filter.max_reach_loss = (least + shares[0]) / 2.0;
    let every = plan_deposition(&st, &req, &pool, &CancelToken::new()).unwrap();
    let passing: Vec<String> = every.plan.as_ref().map(|p| p.poses.iter().map(|p| format!("{:?}", p.pose.position)).collect()).unwrap_or_default();
    let first = all.iter().take(1 + super::REACH_SPARES).position(|p| passing.contains(&format!("{:?}", p.pose.position)));
    assert!(first.is_some_and(|i| i > 0), "the first pose must be cut and a spare kept: {passing:?} {shares:?}");
    let mut one = req.clone();
    one.max_results = 1;
    let spared = plan_deposition(&st, &one, &pool, &CancelToken::new()).unwrap();
    let p = spared.plan.as_ref().unwrap();
    assert_eq!(p.poses.iter().map(|p| (format!("{:?}", p.pose.position), p.rank)).collect::<Vec<_>>(), vec![(format!("{:?}", all[first.unwrap()].pose.position), 1)]);
    assert_eq!(p.filter.cut_off_reach, first.unwrap() as u32);
}

/// `search.compound_parts`: a concave stone (a small U, registered as
/// such) is planned as its convex parts through every level, among a
/// placed concave stone as a body, and the plan is the same on 1 and 2
/// threads; as its hull (`compound_parts` 0) the search differs.
#[test]
fn a_concave_stone_is_planned_as_its_parts_among_placed_parts() {
    use crate::geom::mesh::TriMesh;
    use crate::search::placed::KnownStone;
    use crate::stone::model::CollisionKind;
    let mut st = ledge();
    let shapes = StoneShapes::solid(&TriMesh::notched_block(0.01, 0.02), 2300.0, CollisionKind::ConvexDecomposition);
    st.params.search.compound_parts = 8;
    // One U already placed at the ledge's foot, as a body.
    let before = std::sync::Arc::new(st.map.clone());
    let (x, y) = (0.405, 0.15);
    for i in 0..st.map.len() {
        let (cx, cy) = st.map.cell_center(st.map.coords(i).0, st.map.coords(i).1);
        if (cx - x).abs() < 0.015 && (cy - y).abs() < 0.01 {
            // Its notch (the middle centimetre) is 1 cm deep.
            st.map.heights[i] = if (cx - x).abs() < 0.005 { 0.01 } else { 0.02 };
        }
    }
    let body = shapes.body(0, 8).unwrap();
    assert!(body.is_compound());
    let lift = -body.lowest_z(&nalgebra::Isometry3::identity());
    st.known_stones.push(KnownStone { id: "u0".into(), body, pose: nalgebra::Isometry3::translation(x, y, lift), before });
    st.params.search.placed_move_tolerance = 0.01;
    let req = request(vec![StoneCandidate { id: "u".into(), shapes }]);
    let one = plan_deposition(&st, &req, &planner_pool(1).unwrap(), &CancelToken::new()).unwrap();
    let two = plan_deposition(&st, &req, &planner_pool(2).unwrap(), &CancelToken::new()).unwrap();
    let w = one.placed.as_ref().expect("placed stones as bodies");
    assert_eq!((w.stones.len(), w.left_in_map.len()), (1, 0), "{w:?}");
    let (a, b) = (one.plan.as_ref().expect("a plan"), two.plan.as_ref().unwrap());
    assert!(!a.poses.is_empty(), "{:?} {:?}", a.search, a.filter);
    assert_eq!(format!("{:?}{:?}{:?}", a.poses, a.search, a.filter), format!("{:?}{:?}{:?}", b.poses, b.search, b.filter));
    st.params.search.compound_parts = 0;
    let hull = plan_deposition(&st, &req, &planner_pool(2).unwrap(), &CancelToken::new()).unwrap();
    assert_ne!(format!("{:?}", a.search), format!("{:?}", hull.plan.as_ref().map(|p| p.search)), "the parts change the search");
}
