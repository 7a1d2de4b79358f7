//! The navigation lattice and the A* search from the start pose to any pose
//! over the target area.
//!
//! Lattice: the cell centres at every `stride`-th cell in x and y, times
//! 4, 8 or 16 headings. The headings are the directions of the grid
//! stencil's offsets (`mars::stencil::OFFSETS`): for 16, the axes, the
//! diagonals and the knight directions (0, 26.6, 45, 63.4, 90 deg, ...),
//! which are not evenly spaced but let every forward move end exactly on a
//! lattice node. Moves: forward or backward by the heading's offset (1,
//! sqrt 2 or sqrt 5 lattice steps), and rotation in place to the
//! neighbouring heading on either side.
//!
//! A move is allowed when both poses pass [`super::pose_check`] and no wheel
//! faces a step over the robot's `max_step_height` along it: each wheel's
//! track, sampled every half cell, crosses from cell to cell, and the
//! height difference between two consecutive cells is the step it faces (up
//! or down: dropping into a hole is as bad as climbing out). This is what
//! stops the robot at a 13 cm step even where both poses, taken alone, are
//! fine; on a smooth ramp the steps are the ramp's rise per cell (0.36 cm
//! per 1 cm cell at 20 deg), so cells should be small next to the step
//! limit.
//!
//! Cost: metres driven plus `turn_cost` metres per radian turned. The
//! heuristic, the Euclidean distance from a node's cell to the nearest
//! target cell on the lattice, never over-estimates, so paths are shortest.
//! Pose checks are cached per lattice node and only done for nodes the
//! search touches.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use super::pose::{PoseCheck, PoseChecker, PoseFailure};
use crate::geom::HeightMap;
use crate::mars::stencil::OFFSETS;
use crate::model::{Pose2D, RobotModel};

/// Options of the lattice search.
#[derive(Debug, Clone, PartialEq)]
pub struct NavOptions {
    /// Headings: 4, 8 or 16 (others round up to the next of these, at most
    /// 16). Default 16: the 16-neighbour stencil's directions.
    pub headings: usize,
    /// Lattice spacing in cells, at least 1. Default 1: every cell centre.
    pub stride: usize,
    /// Cost of turning in place, metres per radian. Default 0.02 m/rad: a
    /// quarter turn costs about 3 cm, enough to prefer straight paths
    /// without detours to avoid turning.
    pub turn_cost: f64,
    /// Stop after this many expansions; `None` for no limit (the lattice
    /// bounds the search anyway).
    pub max_expansions: Option<usize>,
    /// Metres the map's heights may be off by (the scan's error): every
    /// pose and move after the start is checked as if the terrain were
    /// this much higher under the body and every step this much taller
    /// ([`RobotModel::with_height_margin`]). The start pose is where the
    /// robot stands already and needs only the robot's own limits. Default
    /// 0.
    pub height_margin: f64,
    /// Metres the body keeps from anything it could not pass over, on
    /// every side, on every pose and move after the start
    /// ([`RobotModel::with_footprint_margin`]): the stones beside a path
    /// may shift a little after the robot drove it. Default 0.
    pub footprint_margin: f64,
}

impl Default for NavOptions {
    fn default() -> Self {
        Self { headings: 16, stride: 1, turn_cost: 0.02, max_expansions: None, height_margin: 0.0, footprint_margin: 0.0 }
    }
}

impl NavOptions {
    /// The robot every pose and move after the start is checked for: its
    /// model with the height and footprint margins.
    pub fn planned(&self, robot: &RobotModel) -> RobotModel {
        robot.with_height_margin(self.height_margin).with_footprint_margin(self.footprint_margin)
    }
}

/// Whether the robot can start at lattice node `start`: with the margin
/// (the lattice's own check), or else with its own limits (`robot`, no
/// margin): it stands there already. `Err` names the failed check.
pub(crate) fn can_start(lat: &mut Lattice<'_>, start: usize, robot: &RobotModel) -> Result<(), String> {
    if lat.navigable(start) {
        return Ok(());
    }
    let p = lat.pose(start);
    let own = PoseChecker::new(robot, lat.h.cell).check(lat.h, &p);
    match own.reason {
        None => Ok(()),
        Some(why) => Err(why.to_string()),
    }
}

/// The outcome of [`find_path`].
#[derive(Debug, Clone, PartialEq)]
pub struct NavResult {
    /// True when a pose over the target area was reached.
    pub reachable: bool,
    /// Lattice poses from the (snapped) start to the target; when not
    /// reachable, to the reachable pose closest to the target; empty when
    /// the start itself is off the map or not navigable.
    pub path: Vec<Pose2D>,
    /// Metres driven along `path` (turns in place add nothing).
    pub length: f64,
    /// Why not, in words; empty when reachable.
    pub reason: String,
    /// Reachable: the highest step a wheel climbs on the path. Not
    /// reachable: the highest step a wheel faces on the straight way from
    /// the closest reachable pose to the nearest target cell. Metres.
    pub highest_step: f64,
    /// Where that step is, or where the robot is blocked; world metres.
    pub blocked_at: (f64, f64),
    /// Navigable poses among those checked.
    pub navigable_poses: usize,
    /// Poses checked (the search checks only those it touches).
    pub checked_poses: usize,
    /// All poses of the lattice.
    pub lattice_poses: usize,
    /// Headings of the lattice.
    pub headings: usize,
    /// Nodes the search expanded.
    pub expanded: usize,
}

/// The highest step any wheel of `robot` faces while the robot moves from
/// pose `a` to pose `b` (position and yaw interpolated linearly, yaw the
/// short way round), and where it is: world metres, the midpoint between
/// the two cells. Infinity when a wheel leaves the map. See the module docs
/// for what a step is.
pub fn wheel_step(h: &HeightMap, robot: &RobotModel, a: &Pose2D, b: &Pose2D) -> (f64, (f64, f64)) {
    let dyaw = angle_diff(b.yaw, a.yaw);
    let reach = robot.wheel_contacts.iter().map(|p| p.norm()).fold(0.0, f64::max);
    let travel = (b.x - a.x).hypot(b.y - a.y) + reach * dyaw.abs();
    let n = (travel / (h.cell * SUBSTEP)).ceil().max(1.0) as usize;
    // One rotation per substep, shared by the wheels.
    let frames: Vec<(f64, f64, f64, f64)> = (0..=n)
        .map(|t| {
            let f = t as f64 / n as f64;
            let (s, c) = (a.yaw + f * dyaw).sin_cos();
            (a.x + f * (b.x - a.x), a.y + f * (b.y - a.y), s, c)
        })
        .collect();
    let mut best = (0.0, (a.x, a.y));
    for w in &robot.wheel_contacts {
        let mut prev: Option<(usize, usize)> = None;
        for &(px, py, s, c) in &frames {
            let (x, y) = (px + c * w.x - s * w.y, py + s * w.x + c * w.y);
            let Some(cell) = h.cell_of(x, y) else {
                return (f64::INFINITY, (x, y));
            };
            if let Some(p) = prev.filter(|&p| p != cell) {
                let step = (h.at(cell.0, cell.1) - h.at(p.0, p.1)).abs();
                if step > best.0 {
                    let (c0, c1) = (h.cell_center(p.0, p.1), h.cell_center(cell.0, cell.1));
                    best = (step, ((c0.0 + c1.0) * 0.5, (c0.1 + c1.1) * 0.5));
                }
            }
            prev = Some(cell);
        }
    }
    best
}

/// Wheel tracks are sampled every this many cells: consecutive samples
/// then lie in the same or neighbouring cells.
const SUBSTEP: f64 = 0.5;

/// The maximum of `v` (an `nx` by `ny` grid) over the square of half-side
/// `r` cells around each cell; cells off the grid count as `outside`.
fn square_max(v: &[f64], nx: usize, ny: usize, r: usize, outside: f64) -> Vec<f64> {
    let pass = |src: &[f64], along_x: bool| -> Vec<f64> {
        let (n, m) = if along_x { (nx, ny) } else { (ny, nx) };
        let idx = |a: usize, b: usize| if along_x { b * nx + a } else { a * nx + b };
        let mut out = vec![0.0; nx * ny];
        for b in 0..m {
            for a in 0..n {
                let mut best = if a < r || a + r >= n { outside } else { f64::NEG_INFINITY };
                for t in a.saturating_sub(r)..(a + r + 1).min(n) {
                    best = best.max(src[idx(t, b)]);
                }
                out[idx(a, b)] = best;
            }
        }
        out
    };
    pass(&pass(v, true), false)
}

/// `a - b` wrapped to (-pi, pi].
pub fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    if d > std::f64::consts::PI { d - std::f64::consts::TAU } else { d }
}

const UNKNOWN: u8 = 0;
const GOOD: u8 = 1;
const BAD: u8 = 2;

/// The (x, y, yaw) lattice with its pose cache.
#[derive(Clone)]
pub(crate) struct Lattice<'a> {
    h: &'a HeightMap,
    checker: PoseChecker,
    stride: usize,
    k: usize,
    lx: usize,
    ly: usize,
    dirs: Vec<(i32, i32)>,
    yaws: Vec<f64>,
    cache: Vec<u8>,
    /// Per lattice cell: the highest terrain within the footprint's reach
    /// (plus a cell), for the fast pose check.
    terrain_max: Vec<f64>,
    /// Per lattice cell: the largest step between neighbouring cells within
    /// reach of any wheel during a move from there; infinity where that
    /// reach leaves the map. Moves from cells where it is within the limit
    /// need no wheel trace.
    step_max: Vec<f64>,
    checked: usize,
    navigable: usize,
}

impl<'a> Lattice<'a> {
    pub(crate) fn new(h: &'a HeightMap, robot: &RobotModel, opts: &NavOptions) -> Self {
        let k = match opts.headings {
            0..=4 => 4,
            5..=8 => 8,
            _ => 16,
        };
        let stride = opts.stride.max(1);
        let dirs: Vec<(i32, i32)> = (0..k).map(|i| OFFSETS[i * (16 / k)]).collect();
        let yaws = dirs.iter().map(|&(dx, dy)| (dy as f64).atan2(dx as f64)).collect();
        let (lx, ly) = ((h.nx.max(1) - 1) / stride + 1, (h.ny.max(1) - 1) / stride + 1);
        let fp = (robot.length * 0.5).hypot(robot.width * 0.5);
        let reach = robot.wheel_contacts.iter().map(|p| p.norm()).fold(0.0, f64::max);
        let r_terrain = (fp / h.cell).ceil() as usize + 1;
        let r_step = ((reach / h.cell) + 5f64.sqrt() * stride as f64).ceil() as usize + 1;
        let tmax = square_max(&h.heights, h.nx, h.ny, r_terrain, f64::NEG_INFINITY);
        let steps: Vec<f64> = (0..h.len())
            .map(|i| {
                let (ix, iy) = h.coords(i);
                let mut m: f64 = 0.0;
                for (dx, dy) in [(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)] {
                    let (jx, jy) = (ix as i64 + dx, iy as i64 + dy);
                    if jx >= 0 && jy >= 0 && (jx as usize) < h.nx && (jy as usize) < h.ny {
                        m = m.max((h.heights[i] - h.at(jx as usize, jy as usize)).abs());
                    }
                }
                m
            })
            .collect();
        let smax = square_max(&steps, h.nx, h.ny, r_step, f64::INFINITY);
        let at = |v: &[f64]| (0..lx * ly).map(|c| v[h.index(c % lx * stride, c / lx * stride)]).collect::<Vec<f64>>();
        Self {
            h,
            checker: PoseChecker::new(robot, h.cell).with_edge_slack(opts.footprint_margin),
            stride,
            k,
            lx,
            ly,
            dirs,
            yaws,
            cache: vec![UNKNOWN; lx * ly * k],
            terrain_max: at(&tmax),
            step_max: at(&smax),
            checked: 0,
            navigable: 0,
        }
    }

    pub(crate) fn len(&self) -> usize {
        self.cache.len()
    }

    fn node(&self, i: usize, j: usize, k: usize) -> usize {
        (j * self.lx + i) * self.k + k
    }

    fn decode(&self, id: usize) -> (usize, usize, usize) {
        let (cell, k) = (id / self.k, id % self.k);
        (cell % self.lx, cell / self.lx, k)
    }

    fn xy(&self, i: usize, j: usize) -> (f64, f64) {
        self.h.cell_center(i * self.stride, j * self.stride)
    }

    pub(crate) fn pose(&self, id: usize) -> Pose2D {
        let (i, j, k) = self.decode(id);
        let (x, y) = self.xy(i, j);
        Pose2D { x, y, yaw: self.yaws[k] }
    }

    pub(crate) fn check(&self, id: usize) -> PoseCheck {
        self.checker.check(self.h, &self.pose(id))
    }

    pub(crate) fn navigable(&mut self, id: usize) -> bool {
        if self.cache[id] == UNKNOWN {
            let ok = self.checker.navigable_below(self.h, &self.pose(id), self.terrain_max[id / self.k]);
            self.cache[id] = if ok { GOOD } else { BAD };
            self.checked += 1;
            self.navigable += usize::from(ok);
        }
        self.cache[id] == GOOD
    }

    /// The four moves from `id` and their costs: forward, backward, and a
    /// turn in place to either neighbouring heading (`turn_cost` m/rad).
    /// `None` where a move leaves the lattice.
    pub(crate) fn moves(&self, id: usize, turn_cost: f64) -> [(Option<usize>, f64); 4] {
        let k = id % self.k;
        let (dx, dy) = self.dirs[k];
        let step_len = self.h.cell * self.stride as f64 * ((dx * dx + dy * dy) as f64).sqrt();
        let turn = |b: usize| turn_cost * angle_diff(self.yaws[b], self.yaws[k]).abs();
        [
            (self.translate(id, 1), step_len),
            (self.translate(id, -1), step_len),
            (Some(self.rotate(id, 1)), turn((k + 1) % self.k)),
            (Some(self.rotate(id, self.k - 1)), turn((k + self.k - 1) % self.k)),
        ]
    }

    /// Whether the robot may move from node `id` to its neighbour `nb`:
    /// `nb` is navigable and no wheel faces a step over the limit on the
    /// way (traced only where the cell's step bound says it could).
    pub(crate) fn can_move(&mut self, id: usize, nb: usize, robot: &RobotModel) -> bool {
        if !self.navigable(nb) {
            return false;
        }
        self.step_max[id / self.k] <= robot.max_step_height + 1e-12
            || wheel_step(self.h, robot, &self.pose(id), &self.pose(nb)).0 <= robot.max_step_height + 1e-12
    }

    /// The node nearest a pose (cell rounded to the lattice, nearest
    /// heading); `None` off the map.
    pub(crate) fn snap(&self, p: &Pose2D) -> Option<usize> {
        let (sx, sy) = self.h.cell_of(p.x, p.y)?;
        let round = |v: usize, n: usize| (((v as f64) / self.stride as f64).round() as usize).min(n - 1);
        Some(self.node(round(sx, self.lx), round(sy, self.ly), self.heading_of(p.yaw)))
    }

    /// The node one move forward (`sign = 1`) or backward (`-1`).
    fn translate(&self, id: usize, sign: i32) -> Option<usize> {
        let (i, j, k) = self.decode(id);
        let (dx, dy) = self.dirs[k];
        let (ni, nj) = (i as i64 + (sign * dx) as i64, j as i64 + (sign * dy) as i64);
        (ni >= 0 && nj >= 0 && (ni as usize) < self.lx && (nj as usize) < self.ly).then(|| self.node(ni as usize, nj as usize, k))
    }

    fn rotate(&self, id: usize, d: usize) -> usize {
        let (i, j, k) = self.decode(id);
        self.node(i, j, (k + d) % self.k)
    }

    /// The heading nearest `yaw`.
    fn heading_of(&self, yaw: f64) -> usize {
        (0..self.k).min_by(|&a, &b| angle_diff(self.yaws[a], yaw).abs().total_cmp(&angle_diff(self.yaws[b], yaw).abs())).unwrap_or(0)
    }
}

/// Searches a path for `robot` on `h` from `start` (snapped to the nearest
/// lattice node and heading) to any navigable pose whose cell is one of
/// `goal_cells` (flat indices; with a stride over 1 only cells on the
/// lattice count). See the module docs.
pub fn find_path(h: &HeightMap, robot: &RobotModel, start: Pose2D, goal_cells: &[usize], opts: &NavOptions) -> NavResult {
    // With wheels of a radius, everything below runs on the wheel surface.
    let surface = super::wheel::nav_surface(h, robot);
    let h: &HeightMap = &surface;
    let own = robot;
    let planned = opts.planned(robot);
    let robot = &planned;
    if h.is_empty() {
        return NavResult {
            reachable: false,
            path: Vec::new(),
            length: 0.0,
            reason: "the height map has no cells".into(),
            highest_step: 0.0,
            blocked_at: (start.x, start.y),
            navigable_poses: 0,
            checked_poses: 0,
            lattice_poses: 0,
            headings: 0,
            expanded: 0,
        };
    }
    let mut lat = Lattice::new(h, robot, opts);
    let mut res = NavResult {
        reachable: false,
        path: Vec::new(),
        length: 0.0,
        reason: String::new(),
        highest_step: 0.0,
        blocked_at: (start.x, start.y),
        navigable_poses: 0,
        checked_poses: 0,
        lattice_poses: lat.len(),
        headings: lat.k,
        expanded: 0,
    };
    let mut goal = vec![false; lat.lx * lat.ly];
    let mut goal_count = 0usize;
    for &c in goal_cells.iter().filter(|&&c| c < h.len()) {
        let (ix, iy) = h.coords(c);
        if ix % lat.stride == 0 && iy % lat.stride == 0 {
            let (i, j) = (ix / lat.stride, iy / lat.stride);
            if !goal[j * lat.lx + i] {
                goal[j * lat.lx + i] = true;
                goal_count += 1;
            }
        }
    }
    if h.cell_of(start.x, start.y).is_none() {
        res.reason = format!("the start ({:.3}, {:.3}) is off the map", start.x, start.y);
        return res;
    }
    if goal_count == 0 {
        res.reason = "no target cell lies on the navigation lattice".into();
        return res;
    }
    let Some(start_id) = lat.snap(&start) else { return res };
    // The target cell nearest any point outside the target set lies on the
    // set's border (a cell with a 4-neighbour outside the set or the
    // lattice): an inner cell always has a neighbour nearer to the point.
    let border: Vec<(f64, f64)> = (0..lat.lx * lat.ly)
        .filter(|&c| goal[c])
        .filter(|&c| {
            let (i, j) = (c % lat.lx, c / lat.lx);
            i == 0 || j == 0 || i + 1 == lat.lx || j + 1 == lat.ly || !goal[c - 1] || !goal[c + 1] || !goal[c - lat.lx] || !goal[c + lat.lx]
        })
        .map(|c| lat.xy(c % lat.lx, c / lat.lx))
        .collect();
    let (lx, stride) = (lat.lx, lat.stride);
    let nearest = |c: usize| {
        if goal[c] {
            return 0.0;
        }
        let p = h.cell_center(c % lx * stride, c / lx * stride);
        border.iter().map(|g| (g.0 - p.0).hypot(g.1 - p.1)).fold(f64::INFINITY, f64::min)
    };
    let mut heur = vec![f64::NAN; lat.lx * lat.ly];

    if let Err(why) = can_start(&mut lat, start_id, own) {
        let p = lat.pose(start_id);
        res.reason = format!("the start pose ({:.3}, {:.3}, yaw {:.0} deg) is not navigable: {why}", p.x, p.y, p.yaw.to_degrees());
        res.blocked_at = (p.x, p.y);
        res.navigable_poses = lat.navigable;
        res.checked_poses = lat.checked;
        return res;
    }

    let n = lat.len();
    let mut g = vec![f64::INFINITY; n];
    let mut parent = vec![u32::MAX; n];
    let mut closed = vec![false; n];
    let mut heap = BinaryHeap::new();
    g[start_id] = 0.0;
    heap.push(Reverse((0u64, start_id)));
    let mut found = None;
    let mut stopped = false;
    while let Some(Reverse((_, id))) = heap.pop() {
        if closed[id] {
            continue;
        }
        closed[id] = true;
        res.expanded += 1;
        if goal[id / lat.k] {
            found = Some(id);
            break;
        }
        if opts.max_expansions.is_some_and(|m| res.expanded >= m) {
            stopped = true;
            break;
        }
        for (nb, cost) in lat.moves(id, opts.turn_cost) {
            let Some(nb) = nb else { continue };
            let tentative = g[id] + cost;
            if closed[nb] || tentative >= g[nb] || !lat.can_move(id, nb, robot) {
                continue;
            }
            g[nb] = tentative;
            parent[nb] = id as u32;
            let hc = nb / lat.k;
            if heur[hc].is_nan() {
                heur[hc] = nearest(hc);
            }
            heap.push(Reverse(((tentative + heur[hc]).to_bits(), nb)));
        }
    }
    res.navigable_poses = lat.navigable;
    res.checked_poses = lat.checked;

    let trace = |end: usize| {
        let mut ids = vec![end];
        while parent[*ids.last().unwrap()] != u32::MAX {
            ids.push(parent[*ids.last().unwrap()] as usize);
        }
        ids.reverse();
        ids
    };
    if let Some(end) = found {
        let ids = trace(end);
        res.reachable = true;
        res.path = ids.iter().map(|&i| lat.pose(i)).collect();
        res.blocked_at = (res.path[0].x, res.path[0].y);
        for w in res.path.windows(2) {
            res.length += (w[1].x - w[0].x).hypot(w[1].y - w[0].y);
            let (s, at) = wheel_step(h, robot, &w[0], &w[1]);
            if s > res.highest_step {
                (res.highest_step, res.blocked_at) = (s, at);
            }
        }
        return res;
    }

    // Not reachable: the closest pose the search reached, and why it can
    // get no closer.
    let best = (0..n)
        .filter(|&i| closed[i])
        .map(|i| (if heur[i / lat.k].is_nan() { nearest(i / lat.k) } else { heur[i / lat.k] }, g[i], i))
        .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)).then(a.2.cmp(&b.2)))
        .map(|t| t.2)
        .unwrap_or(start_id);
    let ids = trace(best);
    res.path = ids.iter().map(|&i| lat.pose(i)).collect();
    res.length = res.path.windows(2).map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y)).sum();
    let bp = lat.pose(best);
    let target = border.iter().copied().min_by(|a, b| (a.0 - bp.x).hypot(a.1 - bp.y).total_cmp(&(b.0 - bp.x).hypot(b.1 - bp.y))).unwrap_or((bp.x, bp.y));
    let dir = (target.1 - bp.y).atan2(target.0 - bp.x);
    let (sweep, sweep_at) = wheel_step(h, robot, &Pose2D { yaw: dir, ..bp }, &Pose2D { x: target.0, y: target.1, yaw: dir });
    res.highest_step = sweep;
    res.blocked_at = sweep_at;

    let primary = if let Some(why) = goal_failures(&mut lat, &goal) {
        why
    } else if sweep > robot.max_step_height + 1e-12 {
        format!("highest step {:.3} m at ({:.3}, {:.3}) exceeds max step {:.3} m", sweep, sweep_at.0, sweep_at.1, robot.max_step_height)
    } else {
        let (why, at) = next_move_failure(&mut lat, best, dir, robot);
        res.blocked_at = at;
        why
    };
    let stop = if stopped { format!("the search stopped after {} expansions; ", res.expanded) } else { String::new() };
    res.reason = format!(
        "{stop}{primary}; the closest reachable pose ({:.3}, {:.3}, yaw {:.0} deg) is {:.3} m from the target",
        bp.x,
        bp.y,
        bp.yaw.to_degrees(),
        (target.0 - bp.x).hypot(target.1 - bp.y)
    );
    res.navigable_poses = lat.navigable;
    res.checked_poses = lat.checked;
    res
}

/// `Some(reason)` when no pose over the target is navigable, with counts
/// of what fails.
fn goal_failures(lat: &mut Lattice<'_>, goal: &[bool]) -> Option<String> {
    let ids: Vec<usize> = (0..lat.len()).filter(|&i| goal[i / lat.k]).collect();
    if ids.iter().any(|&i| lat.navigable(i)) {
        return None;
    }
    let mut counts = [0usize; 5];
    for &i in &ids {
        counts[match lat.check(i).reason {
            Some(PoseFailure::Pitch { .. }) => 0,
            Some(PoseFailure::Roll { .. }) => 1,
            Some(PoseFailure::Clearance { .. }) => 2,
            Some(PoseFailure::OffMap) => 3,
            _ => 4,
        }] += 1;
    }
    let names = ["exceed max pitch", "exceed max roll", "touch the terrain", "leave the map", "have degenerate wheels"];
    let parts: Vec<String> = counts.iter().zip(names).filter(|(c, _)| **c > 0).map(|(c, n)| format!("{c} {n}")).collect();
    Some(format!("no pose over the target is navigable ({} poses: {})", ids.len(), parts.join(", ")))
}

/// What stops the robot at node `best` from moving one lattice step along
/// the heading nearest `dir`, and where.
fn next_move_failure(lat: &mut Lattice<'_>, best: usize, dir: f64, robot: &RobotModel) -> (String, (f64, f64)) {
    let (i, j, _) = lat.decode(best);
    let turned = lat.node(i, j, lat.heading_of(dir));
    let tp = lat.pose(turned);
    if !lat.navigable(turned) {
        let why = lat.check(turned).reason.map(|r| r.to_string()).unwrap_or_default();
        return (format!("turning towards the target at ({:.3}, {:.3}) fails: {why}", tp.x, tp.y), (tp.x, tp.y));
    }
    let Some(next) = lat.translate(turned, 1) else {
        return ("the lattice ends towards the target".into(), (tp.x, tp.y));
    };
    let np = lat.pose(next);
    if !lat.navigable(next) {
        let why = lat.check(next).reason.map(|r| r.to_string()).unwrap_or_default();
        return (format!("the next pose towards the target ({:.3}, {:.3}, yaw {:.0} deg) fails: {why}", np.x, np.y, np.yaw.to_degrees()), (np.x, np.y));
    }
    let (step, at) = wheel_step(lat.h, robot, &tp, &np);
    if step > robot.max_step_height + 1e-12 {
        return (format!("highest step {:.3} m at ({:.3}, {:.3}) exceeds max step {:.3} m", step, at.0, at.1, robot.max_step_height), at);
    }
    (format!("turning in place towards the target at ({:.3}, {:.3}) is blocked", tp.x, tp.y), (tp.x, tp.y))
}
