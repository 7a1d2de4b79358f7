//! Every pose the robot can drive to from where it is, in one search.
//!
//! Filter level 1 asks of dozens of stand poses per deposition pose, and of
//! thousands of deposition poses, whether the robot can get there from its
//! current pose. One A* per stand pose would repeat the same search; a
//! single Dijkstra search over the navigation lattice of [`super::path`]
//! from the robot's pose marks every reachable lattice node with its cost
//! and its parent, and the questions are then lookups.
//!
//! A stand pose counts as reachable when the lattice node nearest it (its
//! cell rounded to the lattice, the nearest of the lattice's headings) is
//! reached; the robot then stands at that node, exactly, so a plan's stand
//! pose is always a lattice pose the search drove to, and its drive is the
//! traced path.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use super::path::{Lattice, NavOptions, can_start};
use crate::geom::HeightMap;
use crate::model::{Pose2D, RobotModel};

/// A lattice pose the robot can drive to, with the drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reached {
    /// The lattice pose.
    pub pose: Pose2D,
    /// Metres driven from the robot's pose (turns in place add nothing).
    pub length: f64,
}

/// The result of one search from the robot's pose: which lattice poses it
/// reaches, at what cost, and the way there.
pub struct ReachMap<'a> {
    lat: Lattice<'a>,
    robot: RobotModel,
    opts: NavOptions,
    /// Cost (metres plus turn cost) per node; infinity where not reached.
    cost: Vec<f64>,
    /// Metres driven per node.
    length: Vec<f64>,
    parent: Vec<u32>,
    start: usize,
    /// Nodes the search settled.
    pub reached: usize,
}

impl std::fmt::Debug for ReachMap<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReachMap").field("reached", &self.reached).field("start", &self.start).finish()
    }
}

impl<'a> ReachMap<'a> {
    /// Searches from `from` (snapped to the nearest lattice node) over the
    /// whole lattice of `surface` (the [`super::nav_surface`] of the structure).
    /// `Err` names why the robot cannot start: off the map, or not
    /// navigable where it is.
    pub fn new(surface: &'a HeightMap, robot: &RobotModel, from: &Pose2D, opts: &NavOptions) -> Result<Self, String> {
        if surface.is_empty() {
            return Err("the height map has no cells".into());
        }
        let own = robot;
        let planned = opts.planned(robot);
        let robot = &planned;
        let mut lat = Lattice::new(surface, robot, opts);
        let Some(start) = lat.snap(from) else {
            return Err(format!("({:.3}, {:.3}) is off the map", from.x, from.y));
        };
        if let Err(why) = can_start(&mut lat, start, own) {
            let p = lat.pose(start);
            return Err(format!("the robot cannot stand at ({:.3}, {:.3}, yaw {:.0} deg): {why}", p.x, p.y, p.yaw.to_degrees()));
        }
        Ok(Self::search(lat, robot.clone(), start, opts.clone(), None))
    }

    /// The same search from the same pose on the same lattice, with the
    /// robot's footprint kept off the disc `(x, y, radius)` on every pose
    /// after the start: where the robot could still drive if a stone lay
    /// there. The lattice's pose checks are reused, so it costs less than
    /// the first search.
    pub fn avoiding(&self, disc: (f64, f64, f64)) -> ReachMap<'a> {
        Self::search(self.lat.clone(), self.robot.clone(), self.start, self.opts.clone(), Some(disc))
    }

    /// One Dijkstra search over `lat` from node `start`, the footprint of
    /// every node after the start kept off `avoid`, if given.
    fn search(mut lat: Lattice<'a>, robot: RobotModel, start: usize, opts: NavOptions, avoid: Option<(f64, f64, f64)>) -> Self {
        let (hl, hw) = (0.5 * robot.length, 0.5 * robot.width);
        let n = lat.len();
        let mut cost = vec![f64::INFINITY; n];
        let mut length = vec![f64::INFINITY; n];
        let mut parent = vec![u32::MAX; n];
        let mut closed = vec![false; n];
        let mut heap = BinaryHeap::new();
        cost[start] = 0.0;
        length[start] = 0.0;
        heap.push(Reverse((0u64, start)));
        let mut reached = 0;
        while let Some(Reverse((_, id))) = heap.pop() {
            if closed[id] {
                continue;
            }
            closed[id] = true;
            reached += 1;
            if opts.max_expansions.is_some_and(|m| reached >= m) {
                break;
            }
            for (k, (nb, step)) in lat.moves(id, opts.turn_cost).into_iter().enumerate() {
                let Some(nb) = nb else { continue };
                let tentative = cost[id] + step;
                if closed[nb] || tentative >= cost[nb] || avoid.is_some_and(|d| covers(&lat.pose(nb), hl, hw, d)) || !lat.can_move(id, nb, &robot) {
                    continue;
                }
                cost[nb] = tentative;
                // Moves 0 and 1 translate; 2 and 3 turn in place.
                length[nb] = length[id] + if k < 2 { step } else { 0.0 };
                parent[nb] = id as u32;
                heap.push(Reverse((tentative.to_bits(), nb)));
            }
        }
        // Nodes left open have a tentative cost only: not reached.
        for (i, c) in closed.iter().enumerate() {
            if !c {
                cost[i] = f64::INFINITY;
            }
        }
        Self { lat, robot, opts, cost, length, parent, start, reached }
    }

    /// Every lattice pose the robot can drive to, its own included.
    pub fn reached_poses(&self) -> impl Iterator<Item = Pose2D> + '_ {
        self.cost.iter().enumerate().filter(|(_, c)| c.is_finite()).map(|(i, _)| self.lat.pose(i))
    }

    /// The lattice pose the robot starts from.
    pub fn start(&self) -> Pose2D {
        self.lat.pose(self.start)
    }

    /// The lattice pose nearest `p`, if the robot can drive there.
    pub fn reach(&self, p: &Pose2D) -> Option<Reached> {
        let id = self.lat.snap(p)?;
        self.cost[id].is_finite().then(|| Reached { pose: self.lat.pose(id), length: self.length[id] })
    }

    /// The lattice poses from the start to the node nearest `p`, both
    /// included; empty when it is not reached.
    pub fn path_to(&self, p: &Pose2D) -> Vec<Pose2D> {
        let Some(id) = self.lat.snap(p).filter(|&id| self.cost[id].is_finite()) else { return Vec::new() };
        let mut ids = vec![id];
        while let Some(&last) = ids.last() {
            let up = self.parent[last];
            if up == u32::MAX {
                break;
            }
            ids.push(up as usize);
        }
        ids.reverse();
        ids.iter().map(|&i| self.lat.pose(i)).collect()
    }

    /// [`Self::reach`], when no pose of the drive there (the start and the
    /// stand pose included) has the robot's footprint over the disc at
    /// `(cx, cy)` of radius `r`: a stone set down there will not be under
    /// the robot on its way back.
    pub fn reach_clear_of(&self, p: &Pose2D, (cx, cy, r): (f64, f64, f64)) -> Option<Reached> {
        let end = self.lat.snap(p).filter(|&id| self.cost[id].is_finite())?;
        let (hl, hw) = (0.5 * self.robot.length, 0.5 * self.robot.width);
        let mut id = end;
        loop {
            if covers(&self.lat.pose(id), hl, hw, (cx, cy, r)) {
                return None;
            }
            match self.parent[id] {
                u32::MAX => break,
                up => id = up as usize,
            }
        }
        Some(Reached { pose: self.lat.pose(end), length: self.length[end] })
    }

    /// The robot model searched for.
    pub fn robot(&self) -> &RobotModel {
        &self.robot
    }
}

/// Whether the robot's footprint at `q` (half-length `hl`, half-width
/// `hw`) covers any of the disc `(cx, cy, r)`: the distance from the disc's
/// centre to the rectangle is at most `r`.
fn covers(q: &Pose2D, hl: f64, hw: f64, (cx, cy, r): (f64, f64, f64)) -> bool {
    let (s, c) = q.yaw.sin_cos();
    let (dx, dy) = (cx - q.x, cy - q.y);
    let (fx, fy) = ((c * dx + s * dy).abs(), (-s * dx + c * dy).abs());
    (fx - hl).max(0.0).hypot((fy - hw).max(0.0)) <= r
}
