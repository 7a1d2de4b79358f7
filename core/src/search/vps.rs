//! Valid Pose Search, exactly as the paper's Algorithm 1:
//!
//! ```text
//! for t in grid samples of h inside the target volume (stride c_stride):
//!   for i in 0..c_pose_inits:
//!     q ~ psi_pose_init(t)          offset along n_t; the stone as held
//!                                   turned about the vertical (yaw-only
//!                                   wrist), or a random orientation turned
//!                                   about n_t (free wrist)
//!     for j in 0..c_mesh_samples:
//!       M ~ psi_obj_shape            one of the stone's registered samples
//!       cast M along -n_t to contact (parry shape cast, not a step loop):
//!         the release pose, where the gripper opens
//!       step up to c_iters steps of c_sim_time, stop once settled
//!       keep the pose if it is valid (below u, in the corridor, ...)
//! ```
//!
//! Candidates are numbered `(point * c_pose_inits + i) * c_mesh_samples + j`
//! and run in parallel; results are collected in that order.

use nalgebra::{Isometry3, Matrix3, Point3, Unit, UnitQuaternion, Vector3};
use rand::Rng;
use rayon::prelude::*;

use super::cancel::{CancelToken, Cancelled};
use super::candidate::{CandidateRecord, CandidateStage, SearchCounts, StoneShapes, ValidPose};
use crate::rng::{rng_for, stream};
use crate::geom::heightmap::HeightMap;
use crate::physics::frame::{TerrainPatch, isometry};
use super::placed::PlacedWorld;
use crate::physics::sim::{Neighbour, SimEnd, SimSettings, StoneBody, cast_among, penetration_depth, simulate_among};
use crate::model::Wrist;
use crate::params::Params;

/// A resting hull vertex may sit this far below the lowest height map
/// cell centre around it (solver slop) before the stone counts as fallen
/// through, m. The lowest corner, not the bilinear height: beside a cliff
/// (a wall edge, a stone's flank) the bilinear surface and the
/// heightfield's triangles differ by up to a quarter of the cliff, and a
/// stone resting against the triangles must not read as sunk. The exact
/// test against the triangles is [`PENETRATION_TOLERANCE`]'s.
pub const FALL_TOLERANCE: f64 = 0.005;

/// The default `mars.rise_tolerance`: a hull vertex may rise this far
/// above u before the pose counts as above the MARS bound, m (height-map
/// interpolation error at 6 mm cells).
pub const MARS_TOLERANCE: f64 = 0.001;

/// A settled stone may sink this far into the heightfield's surface (the
/// deepest hull vertex under the heightfield's triangles) before it counts
/// as fallen through, m: a stone that tipped through the surface within one
/// step and got stuck inside it must not pass as a resting pose.
pub const PENETRATION_TOLERANCE: f64 = 0.001;

/// The terrain patch around a sample point spans this many stone radii
/// each way, plus the initial offset: room to tip and roll a little, small
/// enough to stay cheap. A stone that rolls off it is rejected as fallen
/// through (it did not come to rest near its sample point).
pub const PATCH_RADII: f64 = 3.0;

/// Everything a candidate needs, shared read-only by the workers.
pub struct SearchContext<'a> {
    /// The structure.
    pub h: &'a HeightMap,
    /// The restricted MARS u as a height map on h's grid.
    pub u: HeightMap,
    /// The corridor mask on h's grid.
    pub corridor: &'a [bool],
    /// One simulation body per mesh sample.
    pub stones: Vec<StoneBody>,
    /// Engine settings.
    pub settings: SimSettings,
    /// Initial offset along the normal, m.
    pub init_offset: f64,
    /// How far a valid pose may rise above u, m (`mars.rise_tolerance`).
    pub rise_tolerance: f64,
    /// The orientations the gripper can make (the default: yaw only).
    pub wrist: Wrist,
    /// The stones already placed, as bodies on the terrain without them
    /// (`search.placed_move_tolerance` > 0); `None`: they are part of h,
    /// frozen.
    pub placed: Option<std::sync::Arc<PlacedWorld>>,
    /// A candidate that moves a placed stone's hull further than this is
    /// rejected ([`Outcome::MovedStone`]), m.
    pub move_tolerance: f64,
}

impl<'a> SearchContext<'a> {
    /// Build the context: every mesh sample as simulated
    /// ([`StoneShapes::body`]), and u as a map.
    /// `None` when a mesh sample has no valid hull or the grids disagree.
    pub fn new(h: &'a HeightMap, u: &[f64], corridor: &'a [bool], stone: &StoneShapes, params: &Params) -> Option<Self> {
        if u.len() != h.len() || corridor.len() != h.len() || stone.samples.is_empty() {
            return None;
        }
        let stones = stone.bodies(params.search.compound_parts)?;
        let mut umap = h.clone();
        umap.heights.copy_from_slice(u);
        Some(Self {
            h,
            u: umap,
            corridor,
            stones,
            settings: SimSettings::from(&params.search),
            init_offset: params.search.init_offset,
            rise_tolerance: params.mars.rise_tolerance,
            wrist: Wrist::default(),
            placed: None,
            move_tolerance: params.search.placed_move_tolerance,
        })
    }

    /// This context with physics steps of `dt` s for the same simulated
    /// time: the most steps and the calm steps before "settled" scale by
    /// the ratio of the steps (rounded up, at least one). Level 5's fine
    /// pass ([`crate::filter::level5_fine_step`]) runs on it.
    pub fn at_time_step(&self, dt: f64) -> SearchContext<'a> {
        let mut settings = self.settings.clone();
        let sp = &mut settings.search;
        let ratio = sp.sim_time_step / dt;
        sp.sim_iters = fine_steps(sp.sim_iters, ratio);
        sp.settle_steps = fine_steps(sp.settle_steps, ratio);
        sp.sim_time_step = dt;
        SearchContext {
            h: self.h,
            u: self.u.clone(),
            corridor: self.corridor,
            stones: self.stones.clone(),
            settings,
            init_offset: self.init_offset,
            rise_tolerance: self.rise_tolerance,
            wrist: self.wrist,
            placed: self.placed.clone(),
            move_tolerance: self.move_tolerance,
        }
    }

    /// The terrain the stone is simulated on: h, or the terrain without
    /// the placed stones when they are bodies.
    pub fn ground(&self) -> &HeightMap {
        self.placed.as_ref().map_or(self.h, |w| &w.base)
    }

    /// The terrain patch for a stone near `(x, y)`.
    pub fn patch(&self, x: f64, y: f64, stone: &StoneBody) -> Option<TerrainPatch> {
        TerrainPatch::around(self.ground(), x, y, PATCH_RADII * stone.radius + self.init_offset)
    }

    /// The placed stones over `patch`, as bodies (none when they are part
    /// of h).
    pub fn neighbours(&self, patch: &TerrainPatch) -> Vec<Neighbour<'_>> {
        self.placed.as_ref().map(|w| w.neighbours(patch.min, patch.max)).unwrap_or_default()
    }

    /// Classify a simulated stone: the rejection reasons in a fixed order
    /// (off map, fell through, unsettled, outside corridor, above u).
    /// `penetration` is the stone's depth inside the patch surface, m;
    /// `moved` how far it moved a placed stone, m. The fall-through tests
    /// are against the terrain simulated ([`Self::ground`]).
    #[allow(clippy::too_many_arguments)]
    pub fn classify(
        &self,
        stone: &StoneBody,
        release: &Isometry3<f64>,
        pose: &Isometry3<f64>,
        end: SimEnd,
        penetration: f64,
        moved: f64,
    ) -> Outcome {
        let c = pose.translation.vector;
        if end == SimEnd::Stopped {
            return Outcome::Stopped;
        }
        let ground = self.ground();
        let Some((ix, iy)) = self.h.cell_of(c.x, c.y) else { return Outcome::OffMap };
        if end == SimEnd::FellBelow || c.z < ground.sample(c.x, c.y) {
            return Outcome::FellThrough;
        }
        if end == SimEnd::LeftPatch {
            return Outcome::LeftPatch;
        }
        let mut lowest_gap = f64::INFINITY;
        let mut clearance = f64::INFINITY;
        for v in stone.world_vertices(pose) {
            lowest_gap = lowest_gap.min(v.z - ground.lowest_corner(v.x, v.y));
            clearance = clearance.min(self.u.sample(v.x, v.y) - v.z);
        }
        if lowest_gap < -FALL_TOLERANCE || penetration > PENETRATION_TOLERANCE {
            return Outcome::FellThrough;
        }
        if end == SimEnd::Unsettled {
            return Outcome::Unsettled;
        }
        if !self.corridor[self.h.index(ix, iy)] {
            return Outcome::OutsideCorridor;
        }
        if clearance < -self.rise_tolerance {
            return Outcome::AboveMars;
        }
        if moved > self.move_tolerance {
            return Outcome::MovedStone;
        }
        Outcome::Valid { release: *release, pose: *pose, clearance }
    }

    /// Cast `stone` from `start` along `dir` (at most `max_cast` m) to
    /// contact, back it off by `lift` m against `dir`, and simulate it to
    /// rest on the patch around `(px, py)`.
    #[allow(clippy::too_many_arguments)]
    pub fn settle(
        &self,
        stone: &StoneBody,
        start: &Isometry3<f64>,
        dir: &Unit<Vector3<f64>>,
        max_cast: f64,
        lift: f64,
        (px, py): (f64, f64),
        cancel: &CancelToken,
    ) -> Settle {
        let Some(patch) = self.patch(px, py, stone) else { return Settle { outcome: Outcome::OffMap, pose: None, steps: 0 } };
        let no_contact = Settle { outcome: Outcome::NoContact, pose: None, steps: 0 };
        let neighbours = self.neighbours(&patch);
        let (mut contact, dir) = match cast_among(stone, start, dir, max_cast, &patch, &neighbours) {
            None => return no_contact,
            Some(c) if c.translation.vector != start.translation.vector => (c, *dir),
            // The start already overlaps the terrain: not at t (the offset
            // along n_t clears it) but beside it, a neighbouring stone or
            // a wall within the stone's reach. Simulated from there, the
            // stone fell through the one-sided heightfield (a third of the
            // candidates late in a build). The gripper comes from above:
            // the start is raised until its bounding sphere clears every
            // cell under it, and lowered vertically into contact.
            Some(_) => {
                let c = start.translation.vector;
                let top = highest_within(self.h, c.x, c.y, stone.radius + self.h.cell);
                let mut up = *start;
                up.translation.vector.z = c.z.max(top + stone.radius + self.init_offset);
                let down = -Vector3::z_axis();
                let reach = up.translation.vector.z - c.z + max_cast;
                match cast_among(stone, &up, &down, reach, &patch, &neighbours) {
                    Some(contact) if contact.translation.vector != up.translation.vector => (contact, down),
                    _ => return no_contact,
                }
            }
        };
        contact.translation.vector -= dir.into_inner() * lift;
        self.settle_from(stone, &contact, &patch, &neighbours, cancel)
    }

    /// Simulate `stone` released at `release` to rest on `patch` among
    /// `neighbours`, the placed stones over it ([`Self::neighbours`] of the
    /// patch, which the caller's cast to contact used too), and classify
    /// the result.
    pub fn settle_from(
        &self,
        stone: &StoneBody,
        release: &Isometry3<f64>,
        patch: &TerrainPatch,
        neighbours: &[Neighbour],
        cancel: &CancelToken,
    ) -> Settle {
        let r = simulate_among(stone, release, patch, neighbours, &self.settings, &|| cancel.is_cancelled());
        let depth = if r.end == SimEnd::Stopped { 0.0 } else { penetration_depth(stone, &r.pose, patch) };
        Settle { outcome: self.classify(stone, release, &r.pose, r.end, depth, r.moved), pose: Some(r.pose), steps: r.steps }
    }
}

/// `steps` scaled by `ratio` (old step over new), rounded up, at least 1
/// and at most `u32::MAX`.
pub fn fine_steps(steps: u32, ratio: f64) -> u32 {
    (steps as f64 * ratio).ceil().clamp(1.0, u32::MAX as f64) as u32
}

/// The highest cell centre of `h` within `r` of `(x, y)` in x and y (a
/// square), m; minus infinity when none is on the map.
fn highest_within(h: &HeightMap, x: f64, y: f64, r: f64) -> f64 {
    let (x0, y0, _, _) = h.bounds();
    let lo = |v: f64, o: f64| ((v - r - o) / h.cell).floor().max(0.0) as usize;
    let hi = |v: f64, o: f64, n: usize| (((v + r - o) / h.cell).ceil().max(0.0) as usize).min(n);
    let mut top = f64::NEG_INFINITY;
    for iy in lo(y, y0)..hi(y, y0, h.ny) {
        for ix in lo(x, x0)..hi(x, x0, h.nx) {
            top = top.max(h.at(ix, iy));
        }
    }
    top
}

/// Result of [`SearchContext::settle`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settle {
    /// How it ended.
    pub outcome: Outcome,
    /// The final pose, when the stone found contact.
    pub pose: Option<Isometry3<f64>>,
    /// Physics steps.
    pub steps: u32,
}

/// How one candidate ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outcome {
    /// At rest, on the map, in the corridor, under u.
    Valid {
        /// Where the stone was let go.
        release: Isometry3<f64>,
        /// The settled pose.
        pose: Isometry3<f64>,
        /// Least clearance between the hull and u, m (>= -rise_tolerance).
        clearance: f64,
    },
    /// Some hull vertex above u.
    AboveMars,
    /// The centre of mass's cell is outside the corridor.
    OutsideCorridor,
    /// The centre of mass left the height map.
    OffMap,
    /// Still moving after c_iters steps.
    Unsettled,
    /// Below the terrain: the centre under the height map or the patch,
    /// a hull vertex under the lowest cell corner beyond
    /// [`FALL_TOLERANCE`], or sunk into the heightfield beyond
    /// [`PENETRATION_TOLERANCE`].
    FellThrough,
    /// Rolled or slid off the terrain patch around its sample point: it
    /// did not come to rest near where it was put.
    LeftPatch,
    /// The shape cast never touched the terrain.
    NoContact,
    /// Otherwise valid, but it moved a placed stone's hull further than
    /// `search.placed_move_tolerance` (only with placed stones as bodies).
    MovedStone,
    /// The cancel token fired.
    Stopped,
}

/// A terrain sample point t of the grid sampling inside the target volume.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SamplePoint {
    /// t, m (z from the bilinear height map).
    pub t: Point3<f64>,
    /// Unit surface normal n_t.
    pub normal: Unit<Vector3<f64>>,
}

/// Grid sampling of h inside the target volume: points every `stride` m in
/// x and y from the map's lower edge (offset by half a stride), kept where
/// the cell is in the corridor and u exceeds h there by more than
/// `gap_tolerance` m. Row-major (y outer, x inner), so the order is fixed.
/// Grids of another size than h give no points.
pub fn sample_points(h: &HeightMap, u: &[f64], corridor: &[bool], stride: f64, gap_tolerance: f64) -> Vec<SamplePoint> {
    let (x0, y0, x1, y1) = h.bounds();
    if stride.is_nan() || stride <= 0.0 || h.is_empty() || u.len() != h.len() || corridor.len() != h.len() {
        return Vec::new();
    }
    let nx = ((x1 - x0) / stride).floor() as usize;
    let ny = ((y1 - y0) / stride).floor() as usize;
    let mut out = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let x = x0 + (i as f64 + 0.5) * stride;
            let y = y0 + (j as f64 + 0.5) * stride;
            let Some((ix, iy)) = h.cell_of(x, y) else { continue };
            let k = h.index(ix, iy);
            if !corridor[k] || u[k] - h.heights[k] <= gap_tolerance {
                continue;
            }
            let n = h.normal(ix, iy);
            out.push(SamplePoint {
                t: Point3::new(x, y, h.sample(x, y)),
                normal: Unit::new_normalize(Vector3::new(n[0], n[1], n[2])),
            });
        }
    }
    out
}

/// A uniformly random rotation (Shoemake's method).
pub fn random_rotation(rng: &mut impl Rng) -> UnitQuaternion<f64> {
    let (u1, u2, u3): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
    let tau = std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let q = nalgebra::Quaternion::new(b * (tau * u3).cos(), a * (tau * u2).sin(), a * (tau * u2).cos(), b * (tau * u3).sin());
    UnitQuaternion::from_quaternion(q)
}

/// psi_pose_init(t) for (point, init): the orientation the gripper holds
/// the stone in at the start of the push. With the yaw-only wrist, the
/// held orientation (the body frame's own axes: the stone as it lay when
/// scanned, or the mesh's axes) turned about the vertical by a random
/// angle; with the free wrist, a random orientation turned about n_t (the
/// paper's psi_pose_init). The position is set per mesh sample (see
/// [`initial_pose`]), since the offset must clear that sample's hull.
pub fn pose_init_rotation(seed: u64, point: u32, init: u32, normal: &Unit<Vector3<f64>>, wrist: Wrist) -> UnitQuaternion<f64> {
    let mut rng = rng_for(seed, stream::POSE_INIT, &[point as u64, init as u64]);
    match wrist {
        Wrist::YawOnly => {
            let turn: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn)
        }
        Wrist::Free => {
            let base = random_rotation(&mut rng);
            let turn: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            UnitQuaternion::from_axis_angle(normal, turn) * base
        }
    }
}

/// The initial pose: the centre of mass at t + n_t (radius + init_offset),
/// so that no rotation of the hull starts inside the terrain at t, and the
/// shape cast then moves it back along -n_t into contact.
pub fn initial_pose(p: &SamplePoint, rotation: UnitQuaternion<f64>, radius: f64, init_offset: f64) -> Isometry3<f64> {
    isometry(p.t.coords + p.normal.into_inner() * (radius + init_offset), rotation)
}

/// The outcome of one candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CandidateResult {
    /// Terrain sample point index.
    pub point: u32,
    /// Pose init index i.
    pub init: u32,
    /// Mesh sample index drawn (into `StoneShapes::samples`).
    pub mesh_sample: u32,
    /// How it ended.
    pub outcome: Outcome,
    /// Physics steps.
    pub steps: u32,
}

/// Run one candidate: (point, init, j) with its own seeds.
pub fn run_candidate(
    ctx: &SearchContext,
    points: &[SamplePoint],
    seed: u64,
    (point, init, j): (u32, u32, u32),
    cancel: &CancelToken,
) -> Result<CandidateResult, Cancelled> {
    cancel.check()?;
    let p = &points[point as usize];
    let rotation = pose_init_rotation(seed, point, init, &p.normal, ctx.wrist);
    let mut rng = rng_for(seed, stream::MESH_SAMPLE, &[point as u64, init as u64, j as u64]);
    let mesh_sample = rng.random_range(0..ctx.stones.len()) as u32;
    let stone = &ctx.stones[mesh_sample as usize];
    let start = initial_pose(p, rotation, stone.radius, ctx.init_offset);
    let max_cast = 3.0 * stone.radius + ctx.init_offset;
    let Settle { outcome, steps, .. } = ctx.settle(stone, &start, &-p.normal, max_cast, 0.0, (p.t.x, p.t.y), cancel);
    if outcome == Outcome::Stopped {
        cancel.check()?;
    }
    Ok(CandidateResult { point, init, mesh_sample, outcome, steps })
}

/// Run every candidate on the current rayon pool (call inside
/// `pool.install`), in candidate order. Stops with `Err` once the token
/// fires.
pub fn run_search(
    ctx: &SearchContext,
    points: &[SamplePoint],
    inits: u32,
    mesh_samples: u32,
    seed: u64,
    cancel: &CancelToken,
) -> Result<Vec<CandidateResult>, Cancelled> {
    let per_point = inits as usize * mesh_samples as usize;
    let n = points.len() * per_point;
    let results: Result<Vec<_>, Cancelled> = (0..n)
        .into_par_iter()
        .with_max_len(1)
        .map(|k| {
            let point = (k / per_point) as u32;
            let rest = k % per_point;
            let init = (rest / mesh_samples as usize) as u32;
            let j = (rest % mesh_samples as usize) as u32;
            run_candidate(ctx, points, seed, (point, init, j), cancel)
        })
        .collect();
    let results = results?;
    cancel.check()?;
    Ok(results)
}

/// Tally the candidates and turn the valid ones into [`ValidPose`]s, in
/// candidate order.
pub fn collect_valid(results: &[CandidateResult], points: &[SamplePoint]) -> (Vec<ValidPose>, SearchCounts) {
    let mut counts = SearchCounts { sample_points: points.len() as u32, candidates: results.len() as u32, ..Default::default() };
    let mut valid = Vec::new();
    for (k, r) in results.iter().enumerate() {
        counts.physics_steps += r.steps as u64;
        match r.outcome {
            Outcome::Valid { release, pose, clearance } => {
                let p = points[r.point as usize].t;
                valid.push(ValidPose::settled(k as u32, (r.point, r.init, r.mesh_sample), (p.x, p.y), &release, &pose, clearance));
            }
            Outcome::AboveMars => counts.rejected_above_mars += 1,
            Outcome::OutsideCorridor => counts.rejected_outside_corridor += 1,
            Outcome::OffMap => counts.rejected_off_map += 1,
            Outcome::Unsettled => counts.rejected_unsettled += 1,
            Outcome::FellThrough => counts.rejected_fell_through += 1,
            Outcome::LeftPatch => counts.rejected_left_patch += 1,
            Outcome::NoContact => counts.rejected_no_contact += 1,
            Outcome::MovedStone => counts.rejected_moved_stone += 1,
            Outcome::Stopped => {}
        }
    }
    counts.valid = valid.len() as u32;
    counts.settled = counts.valid + counts.rejected_above_mars + counts.rejected_outside_corridor + counts.rejected_moved_stone;
    (valid, counts)
}

/// One record per candidate, in candidate order: its sample point and the
/// search's verdict. Valid candidates come out as `Filtered(1)` (not yet
/// through level 1) with their rest position; the plan moves them on. A
/// search that ran to the end has no `Stopped` candidate.
pub fn candidate_records(results: &[CandidateResult], points: &[SamplePoint]) -> Vec<CandidateRecord> {
    results
        .iter()
        .map(|r| {
            let (stage, rest_position) = match r.outcome {
                Outcome::Valid { pose, .. } => (CandidateStage::Filtered(1), Some(pose.translation.vector)),
                Outcome::AboveMars => (CandidateStage::AboveMars, None),
                Outcome::OutsideCorridor => (CandidateStage::OutsideCorridor, None),
                Outcome::OffMap => (CandidateStage::OffMap, None),
                Outcome::Unsettled => (CandidateStage::Unsettled, None),
                Outcome::FellThrough => (CandidateStage::FellThrough, None),
                Outcome::LeftPatch => (CandidateStage::LeftPatch, None),
                Outcome::MovedStone => (CandidateStage::MovedStone, None),
                Outcome::NoContact | Outcome::Stopped => (CandidateStage::NoContact, None),
            };
            CandidateRecord {
                sample_point: points[r.point as usize].t.coords,
                init_index: r.init,
                mesh_sample: r.mesh_sample,
                stage,
                steps: r.steps,
                rest_position,
            }
        })
        .collect()
}

/// Inertia of a body about its centre of mass, from a mesh at unit density
/// scaled to `mass` kg: a helper for callers holding only a mesh.
pub fn inertia_for_mass(mesh: &crate::geom::mesh::TriMesh, mass: f64) -> Matrix3<f64> {
    let mp = mesh.mass_properties(1.0);
    if mp.mass > 0.0 { mp.inertia * (mass / mp.mass) } else { Matrix3::zeros() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::sim::simulate;
    use crate::search::scenario::{self, open_ground};

    fn ctx_of(s: &scenario::Scenario) -> SearchContext<'_> {
        SearchContext::new(&s.h, &s.u, &s.corridor, &s.stone, &s.params).unwrap()
    }

    fn search(s: &scenario::Scenario) -> (Vec<ValidPose>, SearchCounts) {
        let ctx = ctx_of(s);
        let p = &s.params;
        let pts = sample_points(&s.h, &s.u, &s.corridor, p.search.point_stride, p.mars.gap_tolerance);
        let r = run_search(&ctx, &pts, p.search.pose_inits, p.search.mesh_samples, s.seed, &CancelToken::new()).unwrap();
        collect_valid(&r, &pts)
    }

    #[test]
    fn sample_points_follow_the_grid_and_the_gap() {
        let h = HeightMap::flat(40, 40, 0.005, 0.0);
        let mut s = open_ground(h, 0.05);
        // No gap on the left half.
        for k in 0..s.h.len() {
            let (ix, _) = s.h.coords(k);
            if ix < 20 {
                s.u[k] = s.h.heights[k];
            }
        }
        let pts = sample_points(&s.h, &s.u, &s.corridor, 0.02, 0.002);
        // 0.2 m / 0.02 = 10 per row, half of them in the gap, 10 rows.
        assert_eq!(pts.len(), 50);
        assert!(pts.iter().all(|p| p.t.x > 0.0975 && p.normal.z > 0.999_999));
    }

    /// A start that overlaps a wall beside its sample point (the offset
    /// along n_t clears t, not the wall) is raised clear and lowered from
    /// above: the stone ends on the wall's top or at its foot, never
    /// inside the terrain.
    #[test]
    fn a_start_inside_a_wall_beside_t_is_raised_clear_first() {
        let h = HeightMap::from_fn(60, 60, 0.005, |x, _| if x > 0.15 { 0.1 } else { 0.0 });
        let s = open_ground(h, 0.2);
        let ctx = ctx_of(&s);
        let stone = &ctx.stones[0];
        let p = SamplePoint { t: Point3::new(0.15 - 0.3 * stone.radius, 0.15, 0.0), normal: Vector3::z_axis() };
        let start = initial_pose(&p, UnitQuaternion::identity(), stone.radius, ctx.init_offset);
        let patch = ctx.patch(p.t.x, p.t.y, stone).unwrap();
        // The start overlaps the wall: a cast from it does not move.
        let stuck = crate::physics::sim::cast_to_contact(stone, &start, &-p.normal, 1.0, &patch).unwrap();
        assert_eq!(stuck.translation.vector, start.translation.vector);
        let r = ctx.settle(stone, &start, &-p.normal, 3.0 * stone.radius + ctx.init_offset, 0.0, (p.t.x, p.t.y), &CancelToken::new());
        let pose = r.pose.expect("a start above the wall");
        assert!(!matches!(r.outcome, Outcome::FellThrough | Outcome::NoContact), "{:?}", r.outcome);
        assert!(penetration_depth(stone, &pose, &patch) < PENETRATION_TOLERANCE);
        let low = stone.lowest_z(&pose);
        assert!(low.abs() < 2e-3 || (low - 0.1).abs() < 2e-3, "rests with its lowest point at {low}");
    }

    /// A stone registered as concave is simulated as its convex parts: an
    /// arch (the test U upside down, a 2 cm notch between 2 cm legs) let
    /// down over a 1 cm ridge that fits in its notch stands on its legs on
    /// the ground; as its hull (a convex stone, or `compound_parts` 0) it
    /// lies on the ridge's top. Analytic: the lowest point at 0 against
    /// the ridge's 1 cm.
    #[test]
    fn a_concave_stone_straddles_a_ridge_its_hull_lies_on() {
        use crate::geom::mesh::TriMesh;
        use crate::stone::model::CollisionKind;
        let (ridge_x, ridge) = (0.12, 0.01);
        let h = HeightMap::from_fn(60, 60, 0.004, |x, _| if (x - ridge_x).abs() < 0.0025 { ridge } else { 0.0 });
        let mut s = open_ground(h, 0.2);
        let u = TriMesh::notched_block(0.02, 0.04);
        // Turned half a turn about x: (x, y, z) -> (x, -y, -z).
        let arch = TriMesh { vertices: u.vertices.iter().map(|p| Point3::new(p.x, -p.y, -p.z)).collect(), triangles: u.triangles };
        let com = arch.mass_properties(1.0).center_of_mass;
        let mut rest = |collision: CollisionKind, parts: u32| {
            s.stone = StoneShapes::solid(&arch, 2300.0, collision);
            s.params.search.compound_parts = parts;
            let ctx = ctx_of(&s);
            let stone = &ctx.stones[0];
            let compound = stone.is_compound();
            // The notch's middle (x = 1.5 a in the U's frame) over the ridge.
            let start = Isometry3::translation(ridge_x - (0.03 - com.x), 0.12, 0.08);
            let r = ctx.settle(stone, &start, &-Vector3::z_axis(), 0.2, 0.0, (ridge_x, 0.12), &CancelToken::new());
            let pose = r.pose.expect("contact");
            assert!(matches!(r.outcome, Outcome::Valid { .. }), "{:?} at {pose:?}", r.outcome);
            (compound, stone.lowest_z(&pose))
        };
        let (compound, low) = rest(CollisionKind::ConvexDecomposition, 8);
        assert!(compound && low.abs() < 2e-3, "as parts: lowest point at {low}");
        let (compound, low) = rest(CollisionKind::ConvexDecomposition, 0);
        assert!(!compound && (low - ridge).abs() < 2e-3, "as its hull: lowest point at {low}");
        let (compound, low) = rest(CollisionKind::ConvexHull, 8);
        assert!(!compound && (low - ridge).abs() < 2e-3, "a convex stone: lowest point at {low}");
    }

    /// A 55 deg plane is steeper than any friction cone of the default
    /// friction: every stone slides off its patch, and that is counted as
    /// leaving the patch, not as falling through the terrain.
    #[test]
    fn stones_sliding_off_a_steep_plane_leave_their_patch() {
        let t = 55f64.to_radians().tan();
        let h = HeightMap::from_fn(80, 48, 0.005, |x, _| t * x);
        let mut s = open_ground(h, 0.05);
        s.params.search.point_stride = 0.05;
        let (valid, counts) = search(&s);
        assert!(valid.is_empty(), "{counts:?}");
        assert!(counts.rejected_left_patch + counts.rejected_off_map >= counts.candidates * 9 / 10, "{counts:?}");
        assert!(counts.rejected_left_patch > 0 && counts.rejected_fell_through <= counts.candidates / 10, "{counts:?}");
    }

    /// Flat ground: every valid pose rests on z = 0 (lowest vertex within
    /// 1 mm), and one more second of simulation at 60 Hz moves it < 1 mm.
    #[test]
    fn flat_ground_poses_rest_on_the_ground() {
        let h = HeightMap::flat(48, 48, 0.005, 0.0);
        let mut s = open_ground(h, 0.05);
        s.params.search.point_stride = 0.05;
        let (valid, counts) = search(&s);
        assert_eq!(counts.candidates, 16 * 3);
        assert!(valid.len() as u32 >= counts.candidates * 3 / 4, "{counts:?}");
        let ctx = ctx_of(&s);
        let stone = &ctx.stones[0];
        let mut fine = ctx.settings.clone();
        fine.search.sim_time_step = 1.0 / 60.0;
        fine.search.sim_iters = 60;
        fine.search.settle_linear_speed = -1.0; // never count as calm: run the whole second
        for (k, v) in valid.iter().enumerate() {
            let pose = isometry(v.position, v.rotation);
            let low = stone.lowest_z(&pose);
            assert!(low.abs() < 1e-3, "pose {} rests with its lowest vertex at {low}", v.index);
            // The second of further simulation on every third pose keeps
            // the test fast.
            if k % 3 != 0 {
                continue;
            }
            let patch = ctx.patch(v.position.x, v.position.y, stone).unwrap();
            let r = simulate(stone, &pose, &patch, &fine, &|| false);
            let moved = (r.pose.translation.vector - v.position).norm();
            assert!(moved < 1e-3, "pose {} moved {moved} m in 1 s", v.index);
        }
    }

    /// No valid pose rises above u or leaves the corridor, on the bumpy
    /// benchmark terrain with a sparse stride.
    #[test]
    fn valid_poses_stay_under_u_and_in_the_corridor() {
        let mut s = scenario::benchmark();
        s.params.search.point_stride = 0.04;
        s.params.search.pose_inits = 2;
        let (valid, counts) = search(&s);
        assert!(counts.valid > 0 && counts.rejected_above_mars > 0, "{counts:?}");
        let sum = counts.valid
            + counts.rejected_above_mars
            + counts.rejected_outside_corridor
            + counts.rejected_off_map
            + counts.rejected_unsettled
            + counts.rejected_fell_through
            + counts.rejected_left_patch
            + counts.rejected_no_contact;
        assert_eq!(sum, counts.candidates);
        let ctx = ctx_of(&s);
        for v in &valid {
            let pose = isometry(v.position, v.rotation);
            for w in ctx.stones[0].world_vertices(&pose) {
                assert!(w.z <= ctx.u.sample(w.x, w.y) + MARS_TOLERANCE, "pose {} above u", v.index);
            }
            let (ix, iy) = s.h.cell_of(v.position.x, v.position.y).unwrap();
            assert!(s.corridor[s.h.index(ix, iy)]);
            assert!(v.mars_clearance >= -MARS_TOLERANCE);
        }
    }

    /// `mars.rise_tolerance` moves the bound exactly: with u a few
    /// millimetres over flat ground (thinner than the stone), no pose is
    /// valid at the default, and with the tolerance raised past the
    /// stone's height every settled pose is, each rising above u by no
    /// more than the tolerance.
    #[test]
    fn rise_tolerance_lets_a_stone_fill_a_thin_gap() {
        let h = HeightMap::flat(48, 48, 0.005, 0.0);
        let mut s = open_ground(h, 0.004);
        s.params.search.point_stride = 0.05;
        let (valid, counts) = search(&s);
        assert!(valid.is_empty() && counts.rejected_above_mars > 0, "{counts:?}");
        s.params.mars.rise_tolerance = 0.05;
        let (valid, counts) = search(&s);
        assert_eq!(valid.len() as u32, counts.settled, "{counts:?}");
        assert!(!valid.is_empty());
        for v in &valid {
            assert!(v.mars_clearance >= -0.05 && v.mars_clearance < 0.0, "{}", v.mars_clearance);
        }
    }

    /// A stone started over a conical pit (2 cm deep, 5 cm radius) off its
    /// centre settles into it.
    #[test]
    fn a_stone_over_a_pit_settles_into_it() {
        let (cx, cy) = (0.1, 0.1);
        let h = HeightMap::from_fn(40, 40, 0.005, |x, y| {
            let r = (x - cx).hypot(y - cy);
            if r < 0.05 { -0.02 * (1.0 - r / 0.05) } else { 0.0 }
        });
        let s = open_ground(h, 0.05);
        let ctx = ctx_of(&s);
        let stone = &ctx.stones[0];
        let n = Unit::new_normalize(Vector3::z());
        for init in 0..3 {
            let t = SamplePoint { t: Point3::new(cx + 0.02, cy + 0.01, 0.0), normal: n };
            let start = initial_pose(&t, pose_init_rotation(9, 0, init, &n, Wrist::Free), stone.radius, ctx.init_offset);
            let r = ctx.settle(stone, &start, &-n, 1.0, 0.0, (t.t.x, t.t.y), &CancelToken::new());
            let Outcome::Valid { pose, .. } = r.outcome else { panic!("{:?}", r.outcome) };
            let c = pose.translation.vector;
            assert!((c.x - cx).hypot(c.y - cy) < 0.015, "rests at {c:?}, off the pit's centre");
            assert!(stone.lowest_z(&pose) < -0.01, "not down in the pit: {c:?}");
        }
    }

    /// The benchmark scenario is what its module docs say.
    #[test]
    fn benchmark_matches_its_description() {
        let s = scenario::benchmark();
        assert_eq!((s.h.nx, s.h.ny), (scenario::GRID, scenario::GRID));
        let m = &s.stone.samples[0];
        m.validate_closed().unwrap();
        let e = m.extents();
        assert!((e.x - 0.036).abs() < 0.004 && (e.y - 0.028).abs() < 0.004 && (e.z - 0.031).abs() < 0.004, "{e:?}");
        assert!((70..=80).contains(&m.vertices.len()), "{} hull vertices", m.vertices.len());
        assert!(m.mass_properties(1.0).center_of_mass.coords.norm() < 1e-9);
        // MARS: above h, and h where there is no gap.
        assert!(s.u.iter().zip(&s.h.heights).all(|(u, h)| u >= h));
        let pts = sample_points(&s.h, &s.u, &s.corridor, s.params.search.point_stride, s.params.mars.gap_tolerance);
        assert!((380..=500).contains(&pts.len()), "{} sample points", pts.len());
    }
}

/// A candidate among placed stones as bodies ([`super::placed`]).
#[cfg(test)]
mod placed_tests {
    use super::*;
    use crate::physics::sim::simulate_among;
    use crate::search::placed::tests::{box_body, settings};
    use crate::search::placed::{KnownStone, PlacedWorld};
    use crate::search::scenario::open_ground;
    use nalgebra::Isometry3;
    use std::sync::Arc;

    /// A box standing on flat ground as a placed stone: the scan with it
    /// (a plateau over its footprint), the ground before it, and the
    /// context of a search on that scan with placed stones as bodies.
    fn standing(hx: f64, hy: f64, hz: f64, settings: &SimSettings) -> (crate::search::scenario::Scenario, PlacedWorld) {
        let at = (0.1525, 0.1525);
        let ground = HeightMap::flat(60, 60, 0.005, 0.0);
        let scan = HeightMap::from_fn(60, 60, 0.005, |x, y| if (x - at.0).abs() < hx && (y - at.1).abs() < hy { 2.0 * hz } else { 0.0 });
        let k = KnownStone { id: "b".into(), body: box_body(hx, hy, hz), pose: Isometry3::translation(at.0, at.1, hz), before: Arc::new(ground) };
        let w = PlacedWorld::build(&scan, &[k], 0.01, settings);
        assert_eq!(w.stones.len(), 1, "{:?}", w.left_in_map);
        (open_ground(scan, 0.1), w)
    }

    fn with_placed<'a>(s: &'a crate::search::scenario::Scenario, w: &PlacedWorld, settings: &SimSettings) -> SearchContext<'a> {
        let mut ctx = SearchContext::new(&s.h, &s.u, &s.corridor, &s.stone, &s.params).unwrap();
        ctx.settings = settings.clone();
        ctx.placed = Some(Arc::new(w.clone()));
        ctx.move_tolerance = 0.01;
        ctx
    }

    fn drop_at(ctx: &SearchContext, x: f64, y: f64) -> crate::search::vps::Settle {
        let stone = &ctx.stones[0];
        let start = Isometry3::translation(x, y, 0.12);
        ctx.settle(stone, &start, &-Vector3::z_axis(), 0.2, 0.0, (x, y), &CancelToken::new())
    }

    /// A plank (8 x 2 x 0.6 cm, 22 g) placed over a 3 cm step down, its
    /// centre of mass 7.5 mm short of the edge: it rests there alone. A
    /// 30 g stone let go on its overhanging end, 2.5 cm past the edge,
    /// turns the plank over the edge (75 g cm against 16 g cm about the
    /// edge): with placed stones as bodies the plank moves by centimetres
    /// and the candidate is not a valid pose. Frozen in the map, the plank
    /// is a solid shelf and the stone rests on it.
    #[test]
    fn a_stone_that_tips_a_placed_plank_over_an_edge_is_not_valid() {
        // At the fast setting's 0.09 s a stone that falls off the edge
        // passes through the ground within one step (the 4 mm contact
        // prediction; docs/BENCHMARKS.md, "What fell through"), which
        // rejects it too; 0.03 s, the reference setting's step, follows
        // the fall.
        let mut fine = settings();
        fine.search.sim_time_step = 0.03;
        let (edge, drop) = (0.15, 0.03);
        let step = |x: f64| if x < edge { 0.0 } else { -drop };
        let (px, py, hx, hy, hz) = (0.1375, 0.1525, 0.04, 0.01, 0.003);
        let before = HeightMap::from_fn(60, 60, 0.005, |x, _| step(x));
        let scan = HeightMap::from_fn(60, 60, 0.005, |x, y| if (x - px).abs() < hx && (y - py).abs() < hy { 2.0 * hz } else { step(x) });
        let k = KnownStone { id: "plank".into(), body: box_body(hx, hy, hz), pose: Isometry3::translation(px, py, hz), before: Arc::new(before) };
        let w = PlacedWorld::build(&scan, &[k], 0.01, &fine);
        assert_eq!(w.stones.len(), 1, "alone, the plank rests on the edge: {:?}", w.left_in_map);
        let s = open_ground(scan, 0.1);
        let ctx = with_placed(&s, &w, &fine);
        // The heightfield's last cell centre on the upper level is at
        // 0.145 m: its triangles slope down from there.
        let x = edge - 0.005 + 0.025;
        let r = drop_at(&ctx, x, py);
        assert!(!matches!(r.outcome, Outcome::Valid { .. }), "{:?}", r.outcome);
        let stone = &ctx.stones[0];
        let patch = ctx.patch(x, py, stone).unwrap();
        let neighbours = ctx.neighbours(&patch);
        assert!(neighbours.len() == 1 && neighbours[0].loose);
        let start = crate::physics::sim::cast_among(stone, &Isometry3::translation(x, py, 0.12), &-Vector3::z_axis(), 0.2, &patch, &neighbours).unwrap();
        assert!((stone.lowest_z(&start) - 2.0 * hz).abs() < 2e-3, "the cast stops on the plank: {start:?}");
        let moved = simulate_among(stone, &start, &patch, &neighbours, &ctx.settings, &|| false).moved;
        assert!(moved > 0.02, "the plank moved {moved} m");

        let mut frozen = SearchContext::new(&s.h, &s.u, &s.corridor, &s.stone, &s.params).unwrap();
        frozen.settings = fine.clone();
        let r = drop_at(&frozen, x, py);
        let Outcome::Valid { pose, .. } = r.outcome else { panic!("on the frozen shelf: {:?}", r.outcome) };
        assert!((stone.lowest_z(&pose) - 2.0 * hz).abs() < 2e-3);

        // Let go on the ground 4 cm beside the plank, the stone never
        // touches it: no load phase, and the plank does not move at all.
        let beside = (0.1, py - 0.05);
        assert!(matches!(drop_at(&ctx, beside.0, beside.1).outcome, Outcome::Valid { .. }));
        let patch = ctx.patch(beside.0, beside.1, stone).unwrap();
        let neighbours = ctx.neighbours(&patch);
        assert_eq!(neighbours.len(), 1);
        let start = crate::physics::sim::cast_among(stone, &Isometry3::translation(beside.0, beside.1, 0.12), &-Vector3::z_axis(), 0.2, &patch, &neighbours).unwrap();
        assert_eq!(simulate_among(stone, &start, &patch, &neighbours, &ctx.settings, &|| false).moved, 0.0);
    }

    /// A stone let go on the middle of a low, wide placed stone (6 x 6 x
    /// 1.2 cm) rests on it, as on the frozen map: valid, at the plate's
    /// top, and the plate moves less than a millimetre.
    #[test]
    fn a_stone_on_a_firm_placed_stone_rests_on_it() {
        let (s, w) = standing(0.03, 0.03, 0.006, &settings());
        let ctx = with_placed(&s, &w, &settings());
        let r = drop_at(&ctx, 0.1525, 0.1525);
        let Outcome::Valid { pose, .. } = r.outcome else { panic!("{:?}", r.outcome) };
        let stone = &ctx.stones[0];
        let low = stone.lowest_z(&pose);
        assert!((low - 0.012).abs() < 2e-3, "rests with its lowest point at {low}");
        let patch = ctx.patch(0.1525, 0.1525, stone).unwrap();
        let neighbours = ctx.neighbours(&patch);
        let start = crate::physics::sim::cast_among(stone, &Isometry3::translation(0.1525, 0.1525, 0.12), &-Vector3::z_axis(), 0.2, &patch, &neighbours).unwrap();
        let moved = simulate_among(stone, &start, &patch, &neighbours, &ctx.settings, &|| false).moved;
        assert!(moved < 1e-3, "the plate moved {moved} m");
    }
}
