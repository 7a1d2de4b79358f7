//! The search corridor: the MARS corridor where stones may go.
//!
//! Stones go in the corridor C(start, t*), but never under the robot's
//! start nor on the target area: the ramp leads to the target, and a stone
//! on it would raise the goal itself.

use crate::geom::HeightMap;
use crate::model::{Pose2D, RobotModel};

/// Margin around the robot's start footprint kept free of stones, m:
/// more than a stone's half-length, so a stone resting just outside the
/// cleared cells does not reach under the robot.
pub const START_CLEARANCE: f64 = 0.03;

/// The corridor without the cells under the robot at `start` (its
/// footprint grown by `margin` on every side): a stone there would lie
/// under the robot before it moves, and the ramp could never be driven.
pub fn clear_of_start(corridor: &[bool], h: &HeightMap, robot: &RobotModel, start: &Pose2D, margin: f64) -> Vec<bool> {
    let (hl, hw) = (0.5 * robot.length + margin, 0.5 * robot.width + margin);
    let (s, c) = start.yaw.sin_cos();
    corridor
        .iter()
        .enumerate()
        .map(|(k, &inside)| {
            let (ix, iy) = h.coords(k);
            let (x, y) = h.cell_center(ix, iy);
            let (dx, dy) = (x - start.x, y - start.y);
            let (fx, fy) = (c * dx + s * dy, -s * dx + c * dy);
            inside && !(fx.abs() <= hl && fy.abs() <= hw)
        })
        .collect()
}

/// The search corridor of a site: the MARS corridor `mask` without the
/// start footprint (grown by [`START_CLEARANCE`]) and without the target
/// cells.
pub fn search_corridor(mask: &[bool], h: &HeightMap, robot: &RobotModel, start: &Pose2D, targets: &[usize]) -> Vec<bool> {
    let mut corridor = clear_of_start(mask, h, robot, start, START_CLEARANCE);
    for &k in targets {
        corridor[k] = false;
    }
    corridor
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cells under the start footprint (grown by the margin) leave the
    /// corridor, and only those: checked cell by cell against the rotated
    /// rectangle, at a 90 degree start where length and width swap.
    #[test]
    fn clear_of_start_removes_exactly_the_footprint() {
        let h = HeightMap::flat(60, 60, 0.01, 0.0);
        let robot = RobotModel::default();
        let start = Pose2D { x: 0.3, y: 0.3, yaw: std::f64::consts::FRAC_PI_2 };
        let all = vec![true; h.len()];
        let m = clear_of_start(&all, &h, &robot, &start, 0.03);
        for (k, &keep) in m.iter().enumerate() {
            let (x, y) = h.cell_center(h.coords(k).0, h.coords(k).1);
            // Rotated by 90 degrees: the length runs along y.
            let (ex, ey) = ((x - 0.3).abs() - 0.11, (y - 0.3).abs() - 0.15);
            if ex.abs() < 1e-6 || ey.abs() < 1e-6 {
                continue; // on the edge: either answer is right
            }
            assert_eq!(keep, !(ex < 0.0 && ey < 0.0), "cell at ({x}, {y})");
        }
        // Cells already outside the corridor stay outside.
        let none = vec![false; h.len()];
        assert!(clear_of_start(&none, &h, &robot, &start, 0.03).iter().all(|k| !k));
    }

    /// The target cells leave the corridor too, and the rest is
    /// `clear_of_start`'s.
    #[test]
    fn the_search_corridor_leaves_out_the_target() {
        let h = HeightMap::flat(60, 60, 0.01, 0.0);
        let robot = RobotModel::default();
        let start = Pose2D { x: 0.15, y: 0.3, yaw: 0.0 };
        let all = vec![true; h.len()];
        let targets = vec![h.index(50, 30), h.index(51, 30)];
        let c = search_corridor(&all, &h, &robot, &start, &targets);
        let cleared = clear_of_start(&all, &h, &robot, &start, START_CLEARANCE);
        for k in 0..h.len() {
            assert_eq!(c[k], cleared[k] && !targets.contains(&k), "cell {k}");
        }
        assert!(!c[targets[0]] && c[h.index(49, 30)]);
    }
}
