//! Analytic navigability cases.
//!
//! What "correctly" means for gaps narrower than the footprint: wheels are
//! point contacts (the robot model has no wheel radius), and the body's
//! underside only fails where terrain rises into it, so a trench never
//! touches the body. A trench running between the left and right wheel
//! tracks is straddled: reachable. A trench across the path, however
//! narrow next to the footprint or the wheel base, is entered by every
//! wheel in turn: it is passable exactly when its depth is within the step
//! limit (and the tilt it causes within pitch and roll).

use super::*;
use crate::geom::HeightMap;
use crate::model::{Pose2D, RobotModel};

const CELL: f64 = 0.01;

/// A 1 cm map `nx` by 40 cells (0.4 m wide) with heights `f(x, y)`; the
/// target is every cell with x >= `target_x`.
fn site(nx: usize, target_x: f64, f: impl FnMut(f64, f64) -> f64) -> (HeightMap, Vec<usize>) {
    let h = HeightMap::from_fn(nx, 40, CELL, f);
    let targets = (0..h.len()).filter(|&i| h.cell_center(h.coords(i).0, 0).0 >= target_x - 1e-9).collect();
    (h, targets)
}

fn start() -> Pose2D {
    Pose2D { x: 0.15, y: 0.2, yaw: 0.0 }
}

fn run(h: &HeightMap, targets: &[usize]) -> NavResult {
    find_path(h, &RobotModel::default(), start(), targets, &NavOptions::default())
}

/// Every pose of a path is navigable and every move within the step limit.
fn assert_valid_path(h: &HeightMap, r: &NavResult) {
    let robot = RobotModel::default();
    for p in &r.path {
        let c = pose_check(h, &robot, *p);
        assert!(c.navigable, "path pose {p:?}: {:?}", c.reason);
    }
    for w in r.path.windows(2) {
        assert!(wheel_step(h, &robot, &w[0], &w[1]).0 <= robot.max_step_height + 1e-12);
    }
}

#[test]
fn pose_check_on_flat_and_tilted_planes() {
    let robot = RobotModel::default();
    let flat = HeightMap::flat(60, 60, CELL, 0.05);
    let c = pose_check(&flat, &robot, Pose2D { x: 0.3, y: 0.3, yaw: 0.7 });
    assert!(c.navigable && c.reason.is_none());
    assert!((c.z - 0.05).abs() < 1e-12 && c.pitch.abs() < 1e-12 && c.roll.abs() < 1e-12);
    assert!((c.min_clearance - robot.ground_clearance).abs() < 1e-12);

    let t = 10f64.to_radians().tan();
    let tilted = HeightMap::from_fn(60, 60, CELL, |x, _| 0.1 + t * x);
    let ahead = pose_check(&tilted, &robot, Pose2D { x: 0.3, y: 0.3, yaw: 0.0 });
    assert!((ahead.pitch.to_degrees() - 10.0).abs() < 1e-9 && ahead.roll.abs() < 1e-12 && ahead.navigable);
    let side = pose_check(&tilted, &robot, Pose2D { x: 0.3, y: 0.3, yaw: std::f64::consts::FRAC_PI_2 });
    assert!(side.pitch.abs() < 1e-9 && (side.roll.to_degrees() + 10.0).abs() < 1e-9 && side.navigable);

    let steep = HeightMap::from_fn(60, 60, CELL, |x, _| 25f64.to_radians().tan() * x);
    assert!(matches!(pose_check(&steep, &robot, Pose2D { x: 0.3, y: 0.3, yaw: 0.0 }).reason, Some(PoseFailure::Pitch { .. })));
    assert!(matches!(pose_check(&steep, &robot, Pose2D { x: 0.3, y: 0.3, yaw: std::f64::consts::FRAC_PI_2 }).reason, Some(PoseFailure::Roll { .. })));
    assert_eq!(pose_check(&flat, &robot, Pose2D { x: 0.05, y: 0.3, yaw: 0.0 }).reason, Some(PoseFailure::OffMap));

    // A 3 cm bump under the belly, between the wheels: 0.5 cm into the body.
    let bump = HeightMap::from_fn(60, 60, CELL, |x, y| if (x - 0.3).abs() < 0.025 && (y - 0.3).abs() < 0.025 { 0.03 } else { 0.0 });
    let b = pose_check(&bump, &robot, Pose2D { x: 0.3, y: 0.3, yaw: 0.0 });
    match b.reason {
        Some(PoseFailure::Clearance { clearance, at }) => {
            assert!((clearance + 0.005).abs() < 1e-12 && (at.0 - 0.3).abs() < 0.03 && (at.1 - 0.3).abs() < 0.03);
        }
        other => panic!("{other:?}"),
    }

    let two = RobotModel { wheel_contacts: robot.wheel_contacts[..2].to_vec(), ..robot.clone() };
    assert_eq!(pose_check(&flat, &two, Pose2D { x: 0.3, y: 0.3, yaw: 0.0 }).reason, Some(PoseFailure::DegenerateWheels));
}

#[test]
fn wheel_step_sees_a_one_cell_step() {
    let robot = RobotModel::default();
    let h = HeightMap::from_fn(80, 40, CELL, |x, _| if x > 0.405 { 0.13 } else { 0.0 });
    let a = Pose2D { x: 0.30, y: 0.2, yaw: 0.0 };
    let b = Pose2D { x: 0.32, y: 0.2, yaw: 0.0 };
    let (s, at) = wheel_step(&h, &robot, &a, &b);
    assert!((s - 0.13).abs() < 1e-12 && (at.0 - 0.405).abs() < 1e-9, "{s} at {at:?}");
    let c = Pose2D { x: 0.28, y: 0.2, yaw: 0.0 };
    assert_eq!(wheel_step(&h, &robot, &c, &a).0, 0.0);
}

#[test]
fn flat_ground_is_reachable_along_the_straight_line() {
    let (h, targets) = site(100, 0.85, |_, _| 0.02);
    let r = run(&h, &targets);
    assert!(r.reachable, "{}", r.reason);
    assert!(r.reason.is_empty() && r.highest_step == 0.0);
    assert!((r.length - 0.70).abs() < 1e-9, "length {}", r.length);
    assert_eq!(r.path.first().map(|p| (p.x, p.y)), Some((0.15, 0.2)));
    assert_eq!(r.headings, 16);
    assert_eq!(r.lattice_poses, 100 * 40 * 16);
    assert!(r.navigable_poses <= r.checked_poses && r.checked_poses < r.lattice_poses);
    assert_valid_path(&h, &r);
}

#[test]
fn a_13_cm_step_is_not_reachable() {
    let (h, targets) = site(100, 0.85, |x, _| if x > 0.505 { 0.13 } else { 0.0 });
    let robot = RobotModel::default();
    // Both sides alone are fine: the step is what blocks.
    assert!(pose_check(&h, &robot, Pose2D { x: 0.3, y: 0.2, yaw: 0.0 }).navigable);
    assert!(pose_check(&h, &robot, Pose2D { x: 0.8, y: 0.2, yaw: 0.0 }).navigable);
    let r = run(&h, &targets);
    assert!(!r.reachable);
    assert!(r.reason.contains("highest step 0.130 m") && r.reason.contains("exceeds max step 0.020 m"), "{}", r.reason);
    assert!((r.highest_step - 0.13).abs() < 1e-12 && (r.blocked_at.0 - 0.505).abs() < 1e-9);
    let last = r.path.last().unwrap();
    assert!(last.x < 0.505 - 0.09, "the best partial pose stays below the step: {last:?}");
    assert_valid_path(&h, &r);
}

#[test]
fn a_step_under_the_limit_is_reachable() {
    let (h, targets) = site(100, 0.85, |x, _| if x > 0.505 { 0.015 } else { 0.0 });
    let r = run(&h, &targets);
    assert!(r.reachable, "{}", r.reason);
    assert!((r.highest_step - 0.015).abs() < 1e-12);
    assert_valid_path(&h, &r);
}

/// Flat to x = 0.35, then a ramp at `deg` up to 13 cm, then a plateau.
fn ramp(deg: f64) -> (HeightMap, Vec<usize>) {
    let t = deg.to_radians().tan();
    site(120, 1.0, move |x, _| (t * (x - 0.35)).clamp(0.0, 0.13))
}

#[test]
fn a_ramp_under_the_slope_limit_is_reachable() {
    let (h, targets) = ramp(15.0);
    let r = run(&h, &targets);
    assert!(r.reachable, "{}", r.reason);
    let robot = RobotModel::default();
    let pitch = r.path.iter().map(|p| pose_check(&h, &robot, *p).pitch.abs()).fold(0.0, f64::max);
    assert!(pitch.to_degrees() > 14.0 && pitch.to_degrees() < 15.0 + 1e-6, "max pitch {}", pitch.to_degrees());
    assert_valid_path(&h, &r);
}

#[test]
fn a_ramp_over_the_slope_limit_is_not_reachable() {
    let (h, targets) = ramp(25.0);
    let r = run(&h, &targets);
    assert!(!r.reachable);
    assert!(r.reason.contains("max pitch") || r.reason.contains("max roll"), "{}", r.reason);
    assert!(r.highest_step < 0.02, "no step blocks, the tilt does: {}", r.highest_step);
    assert_valid_path(&h, &r);
}

#[test]
fn a_trench_between_the_wheel_tracks_is_straddled() {
    // 6 cm wide, 10 cm deep, along the path; wheels run at y = 0.2 +- 0.07.
    let (h, targets) = site(100, 0.85, |_, y| if (y - 0.2).abs() < 0.03 { -0.10 } else { 0.0 });
    let r = run(&h, &targets);
    assert!(r.reachable, "{}", r.reason);
    assert!(r.path.iter().all(|p| (p.y - 0.2).abs() < 1e-9 && p.yaw == 0.0), "drives straight over it");
    assert_valid_path(&h, &r);
}

#[test]
fn a_trench_across_the_path_is_entered_by_every_wheel() {
    // 6 cm wide, narrower than the 18 cm wheel base and the 24 cm body.
    let deep = site(100, 0.85, |x, _| if (x - 0.5).abs() < 0.03 { -0.10 } else { 0.0 });
    let r = run(&deep.0, &deep.1);
    assert!(!r.reachable);
    assert!(r.reason.contains("highest step 0.100 m"), "{}", r.reason);
    let shallow = site(100, 0.85, |x, _| if (x - 0.5).abs() < 0.03 { -0.015 } else { 0.0 });
    let r = run(&shallow.0, &shallow.1);
    assert!(r.reachable, "{}", r.reason);
    assert_valid_path(&shallow.0, &r);
}

#[test]
fn target_poses_that_all_fail_are_named() {
    // The target sits on a 30 deg slope: no pose there is within the limits.
    let t = 30f64.to_radians().tan();
    let (h, targets) = site(100, 0.75, move |x, y| if x >= 0.6 { t * (y - 0.2) } else { 0.0 });
    let r = run(&h, &targets);
    assert!(!r.reachable);
    assert!(r.reason.starts_with("no pose over the target is navigable"), "{}", r.reason);
}

#[test]
fn start_off_the_map_or_unnavigable() {
    let (h, targets) = site(100, 0.85, |_, _| 0.0);
    let r = find_path(&h, &RobotModel::default(), Pose2D { x: -1.0, y: 0.2, yaw: 0.0 }, &targets, &NavOptions::default());
    assert!(!r.reachable && r.reason.contains("off the map"));
    let r = find_path(&h, &RobotModel::default(), Pose2D { x: 0.02, y: 0.2, yaw: 0.0 }, &targets, &NavOptions::default());
    assert!(!r.reachable && r.reason.contains("not navigable") && r.path.is_empty(), "{}", r.reason);
    let empty = HeightMap::flat(0, 0, CELL, 0.0);
    let r = find_path(&empty, &RobotModel::default(), start(), &[0], &NavOptions::default());
    assert!(!r.reachable && r.reason.contains("no cells"));
    assert_eq!(pose_check(&empty, &RobotModel::default(), start()).reason, Some(PoseFailure::OffMap));
}

#[test]
fn diagonal_path_on_a_larger_map_with_eight_headings() {
    let h = HeightMap::flat(128, 128, CELL, 0.0);
    let goal: Vec<usize> = vec![h.index(100, 100)];
    let s = Pose2D { x: 0.2, y: 0.2, yaw: std::f64::consts::FRAC_PI_4 };
    let r = find_path(&h, &RobotModel::default(), s, &goal, &NavOptions { headings: 8, ..NavOptions::default() });
    assert!(r.reachable && r.headings == 8);
    assert!((r.length - 0.8 * 2f64.sqrt()).abs() < 1e-9, "{}", r.length);
    assert_valid_path(&h, &r);
}

/// The pose check against a brute-force one on rough terrain: an
/// independent least-squares plane (nalgebra's SVD solve), every cell centre
/// of the map tested for lying in the footprint, and the border sampled
/// eight times finer.
#[test]
fn pose_check_matches_a_brute_force_check() {
    use nalgebra::{DMatrix, DVector};
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let robot = RobotModel::default();
    let h = HeightMap::from_fn(70, 70, CELL, |_, _| rng.random_range(0.0..0.03));
    let (hl, hw) = (robot.length / 2.0, robot.width / 2.0);
    for _ in 0..40 {
        let pose = Pose2D { x: rng.random_range(0.2..0.5), y: rng.random_range(0.2..0.5), yaw: rng.random_range(-3.2..3.2) };
        let world = |px: f64, py: f64| PoseChecker::to_world(&pose, px, py);
        let w = &robot.wheel_contacts;
        let a = DMatrix::from_fn(w.len(), 3, |r, c| [1.0, w[r].x, w[r].y][c]);
        let z = DVector::from_fn(w.len(), |r, _| {
            let (x, y) = world(w[r].x, w[r].y);
            h.sample(x, y)
        });
        let p = a.svd(true, true).solve(&z, 1e-12).unwrap();
        let under = |px: f64, py: f64| p[0] + p[1] * px + p[2] * py + robot.ground_clearance;
        let mut cells = f64::INFINITY;
        for i in 0..h.len() {
            let (x, y) = h.cell_center(h.coords(i).0, h.coords(i).1);
            let (dx, dy) = (x - pose.x, y - pose.y);
            let (px, py) = (pose.yaw.cos() * dx + pose.yaw.sin() * dy, -pose.yaw.sin() * dx + pose.yaw.cos() * dy);
            if px.abs() <= hl - 1e-9 && py.abs() <= hw - 1e-9 {
                cells = cells.min(under(px, py) - h.heights[i]);
            }
        }
        let mut dense = cells;
        let n = 8 * 24;
        for t in 0..=n {
            let f = t as f64 / n as f64;
            for (px, py) in [(-hl + 2.0 * hl * f, -hw), (-hl + 2.0 * hl * f, hw), (-hl, -hw + 2.0 * hw * f), (hl, -hw + 2.0 * hw * f)] {
                let (x, y) = world(px, py);
                dense = dense.min(under(px, py) - h.sample(x, y));
            }
        }
        let c = pose_check(&h, &robot, pose);
        assert!((c.z - p[0]).abs() < 1e-12 && (c.pitch - p[1].atan()).abs() < 1e-12, "{pose:?}");
        assert!(c.min_clearance <= cells + 1e-12, "{pose:?}: {} > cells {cells}", c.min_clearance);
        assert!(c.min_clearance >= dense - 1e-12 && c.min_clearance - dense < 0.002, "{pose:?}: {} vs dense {dense}", c.min_clearance);
    }
}

/// The search's shortcuts (skipping the clearance scan under a terrain
/// bound, skipping wheel traces where no step nearby exceeds the limit)
/// agree with the full checks: every path on rough terrain passes them.
#[test]
fn fast_paths_agree_with_the_full_checks_on_rough_terrain() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    let robot = RobotModel::default();
    let mut reached = 0;
    for case in 0..3 {
        // Smooth around the start, rough beyond x = 0.3 m.
        let mut h = HeightMap::from_fn(100, 40, CELL, |x, _| if x < 0.3 { 0.0 } else { rng.random_range(0.0..0.012) });
        for _ in 0..30 {
            let i = h.index(rng.random_range(30..100), rng.random_range(0..40));
            h.heights[i] += rng.random_range(0.0..0.04);
        }
        let checker = PoseChecker::new(&robot, CELL);
        let top = h.heights.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        for _ in 0..200 {
            let pose = Pose2D { x: rng.random_range(0.1..0.9), y: rng.random_range(0.1..0.3), yaw: rng.random_range(-3.2..3.2) };
            let full = pose_check(&h, &robot, pose).navigable;
            assert_eq!(checker.navigable_below(&h, &pose, top), full);
            assert_eq!(checker.navigable_below(&h, &pose, f64::INFINITY), full);
        }
        let targets: Vec<usize> = (0..h.len()).filter(|&i| h.coords(i).0 >= 85).collect();
        let r = run(&h, &targets);
        assert!(r.path.len() > 10, "case {case}: {}", r.reason);
        reached += usize::from(r.reachable);
        assert_valid_path(&h, &r);
    }
    assert!(reached > 0, "no case reached the target");
}

#[test]
fn a_coarser_lattice_with_four_headings_still_finds_the_way() {
    let (h, targets) = site(100, 0.85, |_, _| 0.0);
    let opts = NavOptions { headings: 4, stride: 2, ..NavOptions::default() };
    let r = find_path(&h, &RobotModel::default(), start(), &targets, &opts);
    assert!(r.reachable && r.headings == 4 && r.lattice_poses == 50 * 20 * 4, "{}", r.reason);
    assert!((r.length - 0.70).abs() < 1e-9);
    assert_valid_path(&h, &r);
}

/// A one-cell (1 cm) trench across the path: poses on either side are fine
/// and knight moves could hop a wheel over it, but each wheel's track
/// crosses it, so the step check blocks the way.
#[test]
fn a_one_cell_trench_cannot_be_hopped() {
    let (h, targets) = site(100, 0.85, |x, _| if (x - 0.5).abs() < 0.004 { -0.10 } else { 0.0 });
    let r = run(&h, &targets);
    assert!(!r.reachable);
    assert!(r.reason.contains("highest step 0.100 m"), "{}", r.reason);
    assert_valid_path(&h, &r);
}

/// The wheel surface against its definition and its properties: w >= h,
/// w = h on flat ground, a slot narrower than the wheel is bridged (the
/// surface over it stays within the cap's sag of the sides), and a wheel
/// of radius 0 sees the terrain itself.
#[test]
fn wheel_surface_bridges_narrow_slots() {
    use super::wheel_surface;
    let r = 0.04;
    // Flat at 5 cm with a slot 2 cells wide, 5 cm deep, at x = 0.30.
    let h = HeightMap::from_fn(60, 20, 0.01, |x, _| if (0.295..0.315).contains(&x) { 0.0 } else { 0.05 });
    let w = wheel_surface(&h, r);
    for i in 0..h.len() {
        assert!(w.heights[i] >= h.heights[i] - 1e-12);
    }
    // Brute force at one cell in the slot.
    let (ix, iy) = h.cell_of(0.30, 0.10).unwrap();
    let mut brute = f64::NEG_INFINITY;
    for j in 0..h.len() {
        let (jx, jy) = h.coords(j);
        let d = ((jx as f64 - ix as f64).hypot(jy as f64 - iy as f64)) * h.cell;
        if d <= r {
            brute = brute.max(h.heights[j] + (r * r - d * d).sqrt() - r);
        }
    }
    assert!((w.at(ix, iy) - brute).abs() < 1e-12);
    // One cell from each side: the sag of a 4 cm cap at 1 cm is 1.3 mm.
    assert!(w.at(ix, iy) > 0.05 - 0.0015, "{}", w.at(ix, iy));
    // Far from the slot, flat: unchanged.
    assert_eq!(w.at(10, 10), 0.05);
    assert_eq!(wheel_surface(&h, 0.0).heights, h.heights);
    // The robot crosses the slot on wheels, not on points.
    let mut robot = RobotModel::default();
    let start = Pose2D { x: 0.14, y: 0.10, yaw: 0.0 };
    let goal: Vec<usize> = (0..h.len()).filter(|&i| (40..=45).contains(&h.coords(i).0) && h.coords(i).1 == 10).collect();
    assert!(!find_path(&h, &robot, start, &goal, &NavOptions::default()).reachable);
    robot.wheel_radius = r;
    assert!(find_path(&h, &robot, start, &goal, &NavOptions::default()).reachable);
}

#[test]
fn a_height_margin_lowers_the_step_limit_and_raises_the_clearance() {
    // An 18 mm step: within the 20 mm limit, not within it less 3 mm.
    let (h, targets) = site(100, 0.85, |x, _| if x > 0.505 { 0.018 } else { 0.0 });
    let with = |m: f64| find_path(&h, &RobotModel::default(), start(), &targets, &NavOptions { height_margin: m, ..NavOptions::default() });
    assert!(run(&h, &targets).reachable);
    assert!(with(0.001).reachable);
    let r = with(0.003);
    assert!(!r.reachable && r.reason.contains("max step 0.017"), "{}", r.reason);

    // A 23.5 mm bump under the rear edge of the start footprint: within the
    // 25 mm clearance, not within 28 mm. The robot stands there already,
    // so it may start; every pose after the start keeps the margin.
    let robot = RobotModel::default();
    let (flat, _) = site(100, 0.85, |_, _| 0.0);
    let s0 = run(&flat, &targets).path[0];
    let rear = s0.x - 0.5 * robot.length;
    let (h, targets) = site(100, 0.85, |x, y| if (x - rear).abs() < 0.004 && (y - s0.y).abs() < 0.004 { 0.0235 } else { 0.0 });
    let strict = robot.with_height_margin(0.003);
    assert!(pose_check(&h, &robot, s0).navigable);
    assert!(!pose_check(&h, &strict, s0).navigable, "{s0:?} {:?}", pose_check(&h, &strict, s0));
    let r = find_path(&h, &robot, start(), &targets, &NavOptions { height_margin: 0.003, ..NavOptions::default() });
    assert!(r.reachable, "{}", r.reason);
    assert_eq!(r.path[0], s0);
    for p in &r.path[1..] {
        assert!(pose_check(&h, &strict, *p).navigable, "{p:?}");
    }
    let reach = ReachMap::new(&h, &robot, &start(), &NavOptions { height_margin: 0.003, ..NavOptions::default() }).unwrap();
    assert!(reach.reach(r.path.last().unwrap()).is_some());
    // Where the robot could not stand even without the margin, it cannot
    // start.
    let (h, targets) = site(100, 0.85, |x, y| if (x - rear).abs() < 0.004 && (y - s0.y).abs() < 0.004 { 0.03 } else { 0.0 });
    let r = find_path(&h, &robot, start(), &targets, &NavOptions { height_margin: 0.003, ..NavOptions::default() });
    assert!(!r.reachable && r.reason.contains("not navigable"), "{}", r.reason);
}

/// The distance from point `(x, y)` to the robot's footprint rectangle at
/// `p` (0 inside it).
fn distance_to_footprint(robot: &RobotModel, p: &Pose2D, (x, y): (f64, f64)) -> f64 {
    let (s, c) = p.yaw.sin_cos();
    let (dx, dy) = (x - p.x, y - p.y);
    let (fx, fy) = ((c * dx + s * dy).abs(), (-s * dx + c * dy).abs());
    (fx - 0.5 * robot.length).max(0.0).hypot((fy - 0.5 * robot.width).max(0.0))
}

#[test]
fn a_footprint_margin_keeps_the_body_that_far_from_what_it_cannot_pass_over() {
    // Walls 5 cm tall, over the body's clearance, leave a passage 18 cm
    // wide (19 cm between the walls' cell centres) for 0.4 <= x <= 0.6;
    // the body is 16 cm wide.
    let wall = |x: f64, y: f64| (0.4..=0.6).contains(&x) && !(0.11..=0.29).contains(&y);
    let (h, targets) = site(100, 0.85, |x, y| if wall(x, y) { 0.05 } else { 0.0 });
    let robot = RobotModel::default();
    let walls: Vec<(f64, f64)> = (0..h.len())
        .map(|k| {
            let (ix, iy) = h.coords(k);
            h.cell_center(ix, iy)
        })
        .filter(|&(x, y)| wall(x, y))
        .collect();
    let gap = |p: &Pose2D| walls.iter().map(|&w| distance_to_footprint(&robot, p, w)).fold(f64::INFINITY, f64::min);
    let with = |m: f64| find_path(&h, &robot, start(), &targets, &NavOptions { footprint_margin: m, ..NavOptions::default() });
    // Without a margin the path passes within 2 cm of a wall.
    let r = with(0.0);
    assert!(r.reachable, "{}", r.reason);
    assert!(r.path.iter().map(&gap).fold(f64::INFINITY, f64::min) < 0.02);
    // With 8 mm, every pose keeps 8 mm from every wall (the start is far
    // from them anyway), and the reach search finds the same end.
    let r = with(0.008);
    assert!(r.reachable, "{}", r.reason);
    for p in &r.path {
        assert!(gap(p) >= 0.008 - 1e-9, "{p:?}: {}", gap(p));
    }
    let opts = NavOptions { footprint_margin: 0.008, ..NavOptions::default() };
    assert!(ReachMap::new(&h, &robot, &start(), &opts).unwrap().reach(r.path.last().unwrap()).is_some());
    // With 2 cm the body would need 20 cm: no way through.
    let r = with(0.02);
    assert!(!r.reachable, "{:?}", r.path);
    let opts = NavOptions { footprint_margin: 0.02, ..NavOptions::default() };
    let reach = ReachMap::new(&h, &robot, &start(), &opts).unwrap();
    assert!(reach.reach(&Pose2D { x: 0.8, y: 0.2, yaw: 0.0 }).is_none());
    assert!(reach.reach(&Pose2D { x: 0.2, y: 0.2, yaw: 0.0 }).is_some());
}

/// The footprint margin may hang over the map's edge, the robot's own
/// footprint may not: with the default rover (24 x 16 cm) 3 cm from the
/// left edge, a 2 cm margin's corners are off the map at a quarter turn
/// (the half-diagonal 14.4 cm plus 2 cm is more than 15 cm), yet the robot
/// can turn in place there. Analytic: a pose is on the map exactly when the
/// real footprint's corners and the wheels are.
#[test]
fn the_footprint_margin_may_hang_over_the_edge_of_the_map() {
    let h = HeightMap::flat(60, 40, CELL, 0.0);
    let robot = RobotModel::default();
    let margin = 0.02;
    let grown = robot.with_footprint_margin(margin);
    let strict = PoseChecker::new(&grown, CELL);
    let slack = PoseChecker::new(&grown, CELL).with_edge_slack(margin);
    let own = PoseChecker::new(&robot, CELL);
    // The map's cell centres run from 0 to 0.59 m in x.
    for (x, yaw) in [(0.15, 0.0), (0.15, 0.4), (0.15, 0.8), (0.13, 0.0), (0.125, 0.0), (0.11, 0.0), (0.145, 0.6)] {
        let p = Pose2D { x, y: 0.2, yaw };
        assert_eq!(slack.check(&h, &p).navigable, own.check(&h, &p).navigable, "{p:?}");
    }
    let turned = Pose2D { x: 0.15, y: 0.2, yaw: 0.6 };
    assert!(!strict.check(&h, &turned).navigable && slack.check(&h, &turned).navigable);
    assert!(!slack.check(&h, &Pose2D { x: 0.11, y: 0.2, yaw: 0.0 }).navigable);
    // The reach search with that margin: every heading at the start.
    let opts = NavOptions { footprint_margin: margin, ..Default::default() };
    let reach = ReachMap::new(&h, &robot, &Pose2D { x: 0.15, y: 0.2, yaw: 0.0 }, &opts).unwrap();
    for k in 0..16 {
        let p = Pose2D { x: 0.15, y: 0.2, yaw: std::f64::consts::TAU * k as f64 / 16.0 };
        assert!(reach.reach(&p).is_some(), "heading {k}");
    }
    // But the margin still keeps the body off a wall on the map: a 5 cm
    // wall 1 cm behind the robot's back blocks the turn.
    let mut walled = h.clone();
    for k in 0..walled.len() {
        if walled.cell_center(walled.coords(k).0, 0).0 <= 0.02 + 1e-9 {
            walled.heights[k] = 0.05;
        }
    }
    let p = Pose2D { x: 0.15, y: 0.2, yaw: 0.0 };
    assert!(own.check(&walled, &p).navigable);
    let reach = ReachMap::new(&walled, &robot, &p, &opts).unwrap();
    assert!(reach.reach(&Pose2D { yaw: std::f64::consts::FRAC_PI_2, ..p }).is_none());
}
