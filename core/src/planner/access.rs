//! Keeping the rest of the gap within the robot's reach.
//!
//! The robot reaches the gap with its arm from the stand poses it can drive
//! to, and a stone it sets down is an obstacle on every later drive. A
//! stone at the foot of the ramp, in front of a robot with the map's edge
//! behind it, shortens every later drive along the ramp, and the gap near
//! the target then lies out of the arm's reach for good: the robot has
//! walled itself in. (In experiment 1 at seed 1, commit 1e4aafa, the last
//! 18 plans found no pose because every valid pose was 0.38 to 0.45 m from
//! the arm's mount, against a 0.35 m reach, with stones at the foot
//! stopping the robot 15 cm short of its earlier stand poses.)
//!
//! So a ranked pose is checked against the gap it would cut off: the gap
//! cells (under u by more than `mars.gap_tolerance`, in the search
//! corridor) within the arm's reach ring from some pose the robot can drive
//! to now, against the same from the poses it could drive to with the
//! stone at rest there (one more lattice search, [`ReachMap::avoiding`],
//! the footprint kept off the stone's disc). The cells under the stone
//! itself count in neither. A pose that cuts off more than
//! `filter.max_reach_loss` of that gap's volume is dropped.
//!
//! A simplification: a cell counts as reached when the horizontal distance
//! from some reachable pose's arm mount (rounded to its cell) is within the
//! reach ring; the arm's height range is not checked, so the count is an
//! upper bound on what the arm reaches.

use rayon::prelude::*;

use super::stone::PlanOutput;
use crate::geom::HeightMap;
use crate::model::RobotModel;
use crate::nav::{PoseChecker, ReachMap};
use crate::physics::frame::isometry;
use crate::search::candidate::{CandidateStage, RankedPose, StoneShapes, ValidPose};

/// What [`drop_cutting_poses`] checks a pose against: the gap the arm
/// reaches now, the reach search it came from, the map, the robot, and
/// the largest share of that gap a pose may cut off.
pub struct ReachCheck<'a> {
    /// The gap the arm reaches now.
    pub gap: &'a GapInReach,
    /// The reach search from the robot's pose.
    pub reach: &'a ReachMap<'a>,
    /// The structure's height map.
    pub h: &'a HeightMap,
    /// The robot.
    pub robot: &'a RobotModel,
    /// `filter.max_reach_loss`.
    pub max_loss: f64,
}

impl ReachCheck<'_> {
    /// Whether the stone at rest at `r` cuts off no more than `max_loss`.
    fn passes(&self, stone: &StoneShapes, r: &RankedPose) -> bool {
        let disc = rest_disc(stone, &r.pose);
        self.gap.loss(&self.reach.avoiding(disc), self.h, self.robot, disc) <= self.max_loss
    }
}

/// Keeps, in order, the first `want` ranked poses of `out` whose stone at
/// rest cuts the arm off from no more than `check.max_loss` of the gap
/// ([`GapInReach::loss`]) and drops the poses before them that cut off
/// more (counted in `out.filter.cut_off_reach`, their records marked
/// `CutOffReach`). The poses after the `want`-th kept one are not
/// returned (their records stay level 5's, `Filtered(5)`, as when
/// `max_results` cuts them). Ranks are closed up. The poses are checked
/// in chunks of the current rayon pool's size, in parallel, until `want`
/// pass; what is kept and counted does not depend on the pool.
pub fn drop_cutting_poses(out: &mut PlanOutput, check: &ReachCheck<'_>, stone: &StoneShapes, want: usize) {
    let poses = std::mem::take(&mut out.poses);
    let chunk = rayon::current_num_threads().max(1);
    let (mut passes, mut passing) = (Vec::with_capacity(poses.len()), 0);
    while passes.len() < poses.len() && passing < want {
        let start = passes.len();
        let end = (start + chunk).min(poses.len());
        let more: Vec<bool> = poses[start..end].par_iter().map(|r| check.passes(stone, r)).collect();
        passing += more.iter().filter(|p| **p).count();
        passes.extend(more);
    }
    // Until `want` poses are kept, every pose met has been checked.
    let mut cut = 0;
    for (j, r) in poses.into_iter().enumerate() {
        let record = out.candidates.get_mut(r.pose.index as usize);
        if out.poses.len() >= want {
            if let Some(c) = record {
                c.stage = CandidateStage::Filtered(5);
            }
        } else if passes.get(j) == Some(&true) {
            let rank = out.poses.len() as u32 + 1;
            if let Some(c) = record {
                c.stage = CandidateStage::Ranked(rank);
            }
            out.poses.push(RankedPose { rank, ..r });
        } else {
            cut += 1;
            if let Some(c) = record {
                c.stage = CandidateStage::CutOffReach;
            }
        }
    }
    out.filter.cut_off_reach = cut;
}

/// The ground a stone covers at its rest `v` (its body frame): the
/// [`crate::filter::rest_disc`] of its mesh sample's vertices.
pub fn rest_disc(stone: &StoneShapes, v: &ValidPose) -> (f64, f64, f64) {
    let vertices = stone.samples.get(v.mesh_sample as usize).or(stone.samples.first()).map_or(&[][..], |m| &m.vertices[..]);
    crate::filter::rest_disc(vertices, &isometry(v.position, v.rotation))
}

/// The gap the arm reaches from the poses of one reach search.
#[derive(Debug, Clone)]
pub struct GapInReach {
    /// Gap cells and their depth (u - h), m.
    cells: Vec<(usize, f64)>,
    /// Per entry of `cells`: within the arm's reach.
    reached: Vec<bool>,
}

impl GapInReach {
    /// The gap cells of `h` under `u` by more than `tolerance`, in
    /// `corridor`, and which of them the arm of `robot` reaches from the
    /// poses of `reach`.
    pub fn new(reach: &ReachMap<'_>, h: &HeightMap, u: &[f64], corridor: &[bool], robot: &RobotModel, tolerance: f64) -> Self {
        let cells: Vec<(usize, f64)> = (0..h.len()).filter(|&k| corridor[k]).map(|k| (k, u[k] - h.heights[k])).filter(|&(_, d)| d > tolerance).collect();
        let all = vec![true; cells.len()];
        let reached = within_reach(reach, h, robot, &cells, &all);
        Self { cells, reached }
    }

    /// The share of the reached gap's volume, outside the disc `(x, y, r)`,
    /// that the arm no longer reaches from the poses of `after` (the same
    /// search with a stone on the disc): 0 when nothing is cut off, or when
    /// no gap outside the disc was in reach.
    pub fn loss(&self, after: &ReachMap<'_>, h: &HeightMap, robot: &RobotModel, (cx, cy, r): (f64, f64, f64)) -> f64 {
        let outside: Vec<bool> = self
            .cells
            .iter()
            .zip(&self.reached)
            .map(|(&(k, _), &was)| {
                let (ix, iy) = h.coords(k);
                let (x, y) = h.cell_center(ix, iy);
                was && (x - cx).hypot(y - cy) > r
            })
            .collect();
        let total: f64 = self.cells.iter().zip(&outside).filter(|(_, o)| **o).map(|(c, _)| c.1).sum();
        if total <= 0.0 {
            return 0.0;
        }
        let still = within_reach(after, h, robot, &self.cells, &outside);
        let lost: f64 = self.cells.iter().zip(outside.iter().zip(&still)).filter(|(_, (o, s))| **o && !**s).map(|(c, _)| c.1).sum();
        lost / total
    }

    /// The gap's cells and depths, and whether each is in reach.
    pub fn cells(&self) -> impl Iterator<Item = (usize, f64, bool)> + '_ {
        self.cells.iter().zip(&self.reached).map(|(&(k, d), &r)| (k, d, r))
    }
}

/// For each of `cells` where `ask` is set: whether the horizontal distance
/// from the arm's mount of some pose of `reach` (the mount rounded to its
/// cell's centre) lies within the reach ring.
fn within_reach(reach: &ReachMap<'_>, h: &HeightMap, robot: &RobotModel, cells: &[(usize, f64)], ask: &[bool]) -> Vec<bool> {
    let arm = &robot.arm;
    let mut seen = vec![false; h.len()];
    let mut mounts = Vec::new();
    for p in reach.reached_poses() {
        let (mx, my) = PoseChecker::to_world(&p, arm.mount[0], arm.mount[1]);
        if let Some((ix, iy)) = h.cell_of(mx, my) {
            let k = h.index(ix, iy);
            if !std::mem::replace(&mut seen[k], true) {
                mounts.push(h.cell_center(ix, iy));
            }
        }
    }
    let (lo, hi) = (arm.min_reach - 1e-9, arm.max_reach + 1e-9);
    cells
        .iter()
        .zip(ask)
        .map(|(&(k, _), &ask)| {
            let (ix, iy) = h.coords(k);
            let (x, y) = h.cell_center(ix, iy);
            ask && mounts.iter().any(|&(mx, my)| {
                let d = (x - mx).hypot(y - my);
                d >= lo && d <= hi
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Pose2D;
    use crate::nav::{NavOptions, nav_surface};

    /// A robot on flat ground at the left end of a 1 m corridor, the map's
    /// edge 4 cm behind it, the gap a uniform 5 cm everywhere. The arm
    /// reaches the cells within its ring of some mount it can drive to
    /// (brute force over the lattice poses: every cell), and a wall of
    /// stone across the corridor in front of it cuts off the gap beyond the
    /// wall's reach, while a stone beside its way cuts off nothing.
    #[test]
    fn a_stone_across_the_way_cuts_off_the_gap_beyond_it() {
        let cell = 0.01;
        let h = HeightMap::flat(100, 30, cell, 0.0);
        let robot = RobotModel::default();
        let u = vec![0.05; h.len()];
        let corridor = vec![true; h.len()];
        let opts = NavOptions::default();
        let surface = nav_surface(&h, &robot);
        let start = Pose2D { x: 0.16, y: 0.15, yaw: 0.0 };
        let reach = ReachMap::new(&surface, &robot, &start, &opts).unwrap();
        let gap = GapInReach::new(&reach, &h, &u, &corridor, &robot, 0.002);
        // Open ground: the robot drives the whole corridor, the arm reaches
        // every cell.
        assert!(gap.cells().all(|(_, d, r)| (d - 0.05).abs() < 1e-12 && r));
        assert_eq!(gap.cells().count(), h.len());
        // A stone beside the way (a disc the robot's footprint never needs):
        // an empty lattice still has ways round it, nothing is lost.
        let aside = (0.5, 0.02, 0.01);
        assert!(gap.loss(&reach.avoiding(aside), &h, &robot, aside) < 1e-12);
        // A disc as wide as the corridor, 6 cm ahead of the robot's nose:
        // no pose beyond it is reached, and the cells beyond the reach of
        // the mounts short of it are lost.
        let wall = (0.50, 0.15, 0.16);
        let after = reach.avoiding(wall);
        assert!(after.reached < reach.reached);
        let furthest_mount = after.reached_poses().map(|p| PoseChecker::to_world(&p, robot.arm.mount[0], robot.arm.mount[1]).0).fold(f64::MIN, f64::max);
        assert!(furthest_mount < 0.50, "{furthest_mount}");
        // The oracle: the cells outside the disc with no reached mount in
        // the ring, counted directly.
        let mounts: Vec<(f64, f64)> = after
            .reached_poses()
            .map(|p| PoseChecker::to_world(&p, robot.arm.mount[0], robot.arm.mount[1]))
            .map(|(x, y)| h.cell_of(x, y).map(|(i, j)| h.cell_center(i, j)).unwrap())
            .collect();
        let (mut lost, mut total) = (0usize, 0usize);
        for k in 0..h.len() {
            let (x, y) = h.cell_center(h.coords(k).0, h.coords(k).1);
            if (x - wall.0).hypot(y - wall.1) <= wall.2 {
                continue;
            }
            total += 1;
            let near = mounts.iter().any(|&(mx, my)| {
                let d = (x - mx).hypot(y - my);
                d >= robot.arm.min_reach - 1e-9 && d <= robot.arm.max_reach + 1e-9
            });
            lost += usize::from(!near);
        }
        let share = gap.loss(&after, &h, &robot, wall);
        assert!(lost > 0 && (share - lost as f64 / total as f64).abs() < 1e-9, "{share} against {lost}/{total}");
    }

    /// Cells outside the corridor or within the gap tolerance are no gap.
    #[test]
    fn only_corridor_cells_deeper_than_the_tolerance_are_gap() {
        let h = HeightMap::flat(40, 20, 0.01, 0.0);
        let robot = RobotModel::default();
        let mut u = vec![0.001; h.len()];
        u[h.index(30, 10)] = 0.02;
        u[h.index(31, 10)] = 0.02;
        let mut corridor = vec![true; h.len()];
        corridor[h.index(31, 10)] = false;
        let surface = nav_surface(&h, &robot);
        let reach = ReachMap::new(&surface, &robot, &Pose2D { x: 0.15, y: 0.1, yaw: 0.0 }, &NavOptions::default()).unwrap();
        let gap = GapInReach::new(&reach, &h, &u, &corridor, &robot, 0.002);
        let cells: Vec<usize> = gap.cells().map(|(k, _, _)| k).collect();
        assert_eq!(cells, vec![h.index(30, 10)]);
    }
}
