//! Hierarchical filtering of the valid poses (paper II-C, DESIGN.md), levels
//! 1-5 in order. Each level keeps the share of its input most compliant
//! with its consideration ([`keep_count`]); the sorts break ties by the
//! candidate index, so the result never depends on scheduling.
//!
//! 1. Kinematics: the robot can drive from where it is to a stand pose
//!    from which the arm reaches the release pose.
//! 2. Distance to target: nearest t* first.
//! 3. Stone functionality: heavy stones far from the centre line, light
//!    ones near it.
//! 4. MARS proximity: most clearance under u first.
//! 5. System dynamics: Monte Carlo samples of the robot's stand pose error
//!    and the gripper's release error, propagated to the release and
//!    simulated (a sample resting in the robot's way fails), scored by the
//!    L2 norm of the mean placement error and ranked by the share of
//!    samples that stayed valid, then by score ([`level5_order`]).

pub mod learn;

use std::cmp::Ordering;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

use crate::model::{Pose2D, RobotModel};
use crate::nav::PoseChecker;
use crate::params::{FilterParams, PlacementNoise};
use crate::physics::frame::isometry;
use crate::search::cancel::{CancelToken, Cancelled};
use crate::physics::sim::{StoneBody, cast_among};
use crate::search::candidate::{RankedPose, Stand, ValidPose, success_estimate};
use crate::rng::{rng_for, stream};
use crate::search::vps::{Outcome, SearchContext};

/// How many of `n` poses a level with keep-share `share` keeps:
/// `ceil(share * n)`, at least one of a non-empty input, at most `n`.
pub fn keep_count(n: usize, share: f64) -> usize {
    if n == 0 {
        return 0;
    }
    let share = if share.is_finite() { share.clamp(0.0, 1.0) } else { 1.0 };
    ((share * n as f64).ceil() as usize).clamp(1, n)
}

/// Sort by `key` (ascending, total order) with the candidate index as the
/// tie-break, and keep the share.
fn sort_keep(mut poses: Vec<ValidPose>, share: f64, key: impl Fn(&ValidPose) -> f64) -> Vec<ValidPose> {
    poses.sort_by(|a, b| key(a).total_cmp(&key(b)).then(a.index.cmp(&b.index)));
    let k = keep_count(poses.len(), share);
    poses.truncate(k);
    poses
}

/// Stand-pose radii tried in the arm's reach ring (as fractions of the way
/// from `min_reach` to `max_reach`), middle first.
pub const STAND_RADII: [f64; 3] = [0.5, 0.25, 0.75];

/// Stand-pose directions tried around the deposition point: 12, every 30
/// degrees, starting from the direction of the corridor's start and
/// alternating either side of it. 3 x 12 = 36 stand poses at most per
/// deposition pose, first feasible wins.
pub const STAND_HEADINGS: usize = 12;

/// The gripper's fingers need this much room beyond the stone's horizontal
/// extent, m: under each finger pad the terrain must lie below the stone's
/// top for a top-down approach.
pub const GRIPPER_CLEARANCE: f64 = 0.01;

/// Half the width of a finger pad across the closing direction, m (the
/// paper's gripper has two fingers of five 1-DOF sub-fingers each).
pub const FINGER_HALF_WIDTH: f64 = 0.01;

/// Closing directions tried for a top-down approach, over half a turn.
pub const GRASP_DIRECTIONS: usize = 12;

/// Robot stand poses around a deposition point at `(x, y)`, in the order
/// level 1 tries them: the arm mount at distance r from the point, the robot
/// facing it.
pub fn stand_poses(robot: &RobotModel, x: f64, y: f64, towards: f64) -> Vec<Pose2D> {
    let arm = &robot.arm;
    let mut out = Vec::with_capacity(STAND_RADII.len() * STAND_HEADINGS);
    let step = std::f64::consts::TAU / STAND_HEADINGS as f64;
    for &f in &STAND_RADII {
        let r = arm.min_reach + f * (arm.max_reach - arm.min_reach);
        for k in 0..STAND_HEADINGS {
            // 0, +1, -1, +2, -2, ... steps either side of `towards`.
            let s = k.div_ceil(2) as f64 * if k % 2 == 1 { 1.0 } else { -1.0 };
            let phi = towards + s * step;
            let (mx, my) = (x + r * phi.cos(), y + r * phi.sin());
            let yaw = phi + std::f64::consts::PI;
            let (c, sn) = (yaw.cos(), yaw.sin());
            let (ox, oy) = (arm.mount[0], arm.mount[1]);
            out.push(Pose2D { x: mx - (c * ox - sn * oy), y: my - (sn * ox + c * oy), yaw });
        }
    }
    out
}

/// "The robot can drive from where it is to (near) this stand pose, and
/// no pose of that drive covers this disc (x, y, radius) of the ground":
/// the lattice pose it would stand at and the drive there, or why not. The
/// disc is where the stone will lie: the robot must not have it under its
/// body when it backs out the way it came. The planner answers it from one
/// search over the navigation lattice ([`crate::nav::ReachMap`]).
pub type StandFn<'a> = dyn Fn(&Pose2D, (f64, f64, f64)) -> Result<Stand, NoStand> + Sync + 'a;

pub use crate::search::candidate::NoStand;

/// Why level 1 dropped poses, one reason per pose (proto `FilterCounts`'
/// `kinematics_*`). A pose is counted under the furthest any of its stand
/// poses got: no room for the fingers first, then no stand pose reached,
/// then every reached one with the drive over the stone, then the arm out
/// of reach from every stand pose left; poses beyond the level's keep share
/// are `cut`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct KinematicsDrops {
    /// No closing direction with room for the fingers ([`GRIPPER_CLEARANCE`]).
    pub approach: u32,
    /// No stand pose the robot can drive to.
    pub unreached: u32,
    /// Every stand pose it can drive to has the drive over the stone.
    pub over_stone: u32,
    /// The arm does not reach the release from any stand pose left.
    pub arm: u32,
    /// Beyond `filter.keep_kinematics`.
    pub cut: u32,
}

/// The robot's footprint must stay this far from a stone it has placed,
/// on every pose of its drive, m.
pub const STONE_CLEARANCE: f64 = 0.01;

/// Whether the arm of a robot standing at `stand` reaches a release at
/// `(x, y, z)`: the horizontal distance from the arm's mount within the
/// reach ring, and the height above the ground under the robot within the
/// arm's height range.
pub fn arm_reaches(h: &crate::geom::HeightMap, robot: &RobotModel, stand: &Pose2D, (x, y, z): (f64, f64, f64)) -> bool {
    let arm = &robot.arm;
    let (mx, my) = PoseChecker::to_world(stand, arm.mount[0], arm.mount[1]);
    let r = (x - mx).hypot(y - my);
    let dz = z - h.sample(stand.x, stand.y);
    r >= arm.min_reach - 1e-9 && r <= arm.max_reach + 1e-9 && dz >= arm.min_height && dz <= arm.max_height
}

/// Level 1, kinematics: keep the poses for which the robot can drive
/// (`stand`) to one of the [`stand_poses`] around the release point, or
/// failing those stay where it is (`here`, its own pose), from
/// which the arm reaches the release ([`arm_reaches`], checked at the pose
/// the robot would really stand at), the stone within the arm's payload,
/// with room for a top-down approach ([`GRIPPER_CLEARANCE`]) at the
/// release. Records the stand pose and its drive; keeps the share in
/// search order.
#[allow(clippy::too_many_arguments)]
pub fn level1_kinematics(
    poses: Vec<ValidPose>,
    ctx: &SearchContext,
    robot: &RobotModel,
    stone_mass: f64,
    centerline: &[(f64, f64)],
    stand: &StandFn,
    here: Option<Pose2D>,
    share: f64,
) -> (Vec<ValidPose>, KinematicsDrops) {
    let mut drops = KinematicsDrops::default();
    if stone_mass > robot.arm.max_payload {
        drops.cut = poses.len() as u32;
        return (Vec::new(), drops);
    }
    let start = centerline.first().copied();
    let mut kept: Vec<ValidPose> = poses
        .into_iter()
        .filter_map(|mut v| {
            let (x, y, z) = (v.release_position.x, v.release_position.y, v.release_position.z);
            if !approach_clear(ctx, &v) {
                drops.approach += 1;
                return None;
            }
            let towards = start.map_or(std::f64::consts::PI, |s| (s.1 - y).atan2(s.0 - x));
            let disc = stone_disc(ctx, &v);
            // The furthest a stand pose got: Err(NoStand) before the arm,
            // Ok(()) when one was reached clear of the stone.
            let mut furthest: Result<(), NoStand> = Err(NoStand::Unreached);
            let found = stand_poses(robot, x, y, towards).iter().chain(here.iter()).find_map(|p| match stand(p, disc) {
                Ok(s) if arm_reaches(ctx.h, robot, &s.pose, (x, y, z)) => Some(s),
                Ok(_) => {
                    furthest = Ok(());
                    None
                }
                Err(why) => {
                    if let Err(f) = &mut furthest {
                        *f = (*f).max(why);
                    }
                    None
                }
            });
            let Some(found) = found else {
                *match furthest {
                    Ok(()) => &mut drops.arm,
                    Err(NoStand::OverStone) => &mut drops.over_stone,
                    Err(NoStand::Unreached) => &mut drops.unreached,
                } += 1;
                return None;
            };
            v.stand = Some(found);
            Some(v)
        })
        .collect();
    let k = keep_count(kept.len(), share);
    drops.cut = (kept.len() - k) as u32;
    kept.truncate(k);
    (kept, drops)
}

/// The ground the stone covers, at its release and at rest: a disc
/// around the midpoint of the two positions that holds every hull vertex
/// of both, grown by [`STONE_CLEARANCE`].
fn stone_disc(ctx: &SearchContext, v: &ValidPose) -> (f64, f64, f64) {
    let centre = (0.5 * (v.release_position.x + v.position.x), 0.5 * (v.release_position.y + v.position.y));
    covering_disc(&ctx.stones[v.mesh_sample as usize].vertices, &[isometry(v.release_position, v.release_rotation), isometry(v.position, v.rotation)], centre)
}

/// A disc around `(cx, cy)` that holds every one of a stone's `vertices`
/// (body frame) at each of `poses`, grown by [`STONE_CLEARANCE`].
fn covering_disc(vertices: &[Point3<f64>], poses: &[Isometry3<f64>], (cx, cy): (f64, f64)) -> (f64, f64, f64) {
    let r = poses.iter().flat_map(|pose| vertices.iter().map(move |p| pose * p)).map(|w| (w.x - cx).hypot(w.y - cy)).fold(0.0, f64::max);
    (cx, cy, r + STONE_CLEARANCE)
}

/// The ground a stone with `vertices` (body frame) covers resting at
/// `rest`: the disc about the rest position that holds every vertex, grown
/// by [`STONE_CLEARANCE`]. What level 5 keeps out of the robot's way, and
/// what `planner::access` treats as an obstacle.
pub fn rest_disc(vertices: &[Point3<f64>], rest: &Isometry3<f64>) -> (f64, f64, f64) {
    covering_disc(vertices, std::slice::from_ref(rest), (rest.translation.x, rest.translation.y))
}

/// Top-down approach of the two-finger pinch gripper (paper III-C): for
/// one of [`GRASP_DIRECTIONS`] closing directions through the stone's
/// centre, the terrain under both finger pads lies below the stone's top.
/// A pad spans [`GRIPPER_CLEARANCE`] beyond the stone's horizontal radius
/// along the closing direction and [`FINGER_HALF_WIDTH`] either side of
/// it. So a stone may be set against a ledge: the fingers close along it.
/// Off the map counts as free.
fn approach_clear(ctx: &SearchContext, v: &ValidPose) -> bool {
    let stone = &ctx.stones[v.mesh_sample as usize];
    let pose = isometry(v.release_position, v.release_rotation);
    let c = v.release_position;
    let mut top = f64::NEG_INFINITY;
    let mut reach: f64 = 0.0;
    for w in stone.world_vertices(&pose) {
        top = top.max(w.z);
        reach = reach.max((w.x - c.x).hypot(w.y - c.y));
    }
    let h = ctx.h;
    let step = h.cell * 0.5;
    let along = (GRIPPER_CLEARANCE / step).ceil() as usize;
    let across = (FINGER_HALF_WIDTH / step).ceil() as i64;
    let pad_clear = |ux: f64, uy: f64| {
        (0..=along).all(|i| {
            let d = reach + i as f64 * step;
            (-across..=across).all(|j| {
                let l = j as f64 * step;
                let (x, y) = (c.x + d * ux - l * uy, c.y + d * uy + l * ux);
                h.cell_of(x, y).is_none_or(|(ix, iy)| h.at(ix, iy) <= top)
            })
        })
    };
    (0..GRASP_DIRECTIONS).any(|k| {
        let theta = std::f64::consts::PI * k as f64 / GRASP_DIRECTIONS as f64;
        let (uy, ux) = theta.sin_cos();
        pad_clear(ux, uy) && pad_clear(-ux, -uy)
    })
}

/// Level 2, distance to target: nearest t* first, keep the share.
pub fn level2_distance(poses: Vec<ValidPose>, share: f64) -> Vec<ValidPose> {
    sort_keep(poses, share, |v| v.distance_to_target)
}

/// Level 3, stone functionality: a stone heavier than `size_threshold` kg
/// keeps the share farthest from the centre line (it retains the sides);
/// a lighter one the share nearest it.
pub fn level3_functionality(poses: Vec<ValidPose>, stone_mass: f64, size_threshold: f64, share: f64) -> Vec<ValidPose> {
    let heavy = stone_mass > size_threshold;
    sort_keep(poses, share, |v| if heavy { -v.distance_to_centerline } else { v.distance_to_centerline })
}

/// Level 4, MARS proximity: drop the poses with least clearance under u;
/// keep the share with most.
pub fn level4_mars(poses: Vec<ValidPose>, share: f64) -> Vec<ValidPose> {
    sort_keep(poses, share, |v| -v.mars_clearance)
}

/// Level 5's result: every input pose scored and sorted, and the number of
/// simulations run.
#[derive(Debug, Clone, PartialEq)]
pub struct Level5 {
    /// Scored poses, best first (ranks not yet assigned: 0).
    pub poses: Vec<RankedPose>,
    /// Noise samples simulated.
    pub simulations: u32,
    /// Samples that came to rest in the robot's way
    /// ([`ReleaseSample::in_the_way`]), counted as failures.
    pub in_the_way: u32,
    /// Samples that moved a placed stone ([`ReleaseSample::moved_stone`]),
    /// counted as failures.
    pub moved_stone: u32,
    /// Poses not sampled to the end and left out of `poses`: part way,
    /// at least `keep` others already had more valid samples than they
    /// could still reach ([`level5_dynamics`]).
    pub raced_out: u32,
}

/// One noisy release of a pose, simulated to rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReleaseSample {
    /// Settled minus nominal position, m (`None` when the stone found no
    /// contact).
    pub error: Option<Vector3<f64>>,
    /// Rotation between settled and nominal orientation, rad.
    pub rotation_error: f64,
    /// Valid: under u, in the corridor, settled, within `dyn_tolerance`
    /// of the nominal position, and (in [`level5_dynamics`]) not in the
    /// robot's way.
    pub valid: bool,
    /// Where the stone came to rest (body frame), if it found contact.
    pub rest: Option<Isometry3<f64>>,
    /// Set by [`level5_dynamics`]: the stone came to rest where the robot's
    /// footprint covers it, at the stand pose or on the drive back
    /// ([`StandFn`] with the rest's disc), so the robot would run into it
    /// backing out, or would have stopped it (the planner's world has no
    /// robot in it).
    pub in_the_way: bool,
    /// It moved a placed stone further than `search.placed_move_tolerance`
    /// (not valid).
    pub moved_stone: bool,
    /// Physics steps.
    pub steps: u32,
    /// The mesh sample the stone was simulated as.
    pub mesh_sample: u32,
}

/// The release for noise sample `k` of pose `v`, sampled where the errors
/// arise:
/// - the stone is one of its mesh samples, drawn at random (uniform, its
///   own stream), not the sample the search settled: the robot carries
///   the real stone, whose unseen side is any of them, so the release
///   error and the success rate average over the shape uncertainty as
///   well as the robot's (all samples share the body frame);
/// - the robot stands off its planned stand pose by N(0,
///   stand_position_sigma) per axis and N(0, stand_yaw_sigma) in heading;
///   the arm moves in the robot's frame, so the release pose moves rigidly
///   with the robot (turned about the stand pose);
/// - the gripper misses that release by N(0, position_sigma) per horizontal
///   axis and N(0, height_sigma) in height, and tilts the stone by a
///   rotation vector of N(0, orientation_sigma) per axis;
///
/// then the arm lowers the stone to that pose from above and opens there,
/// or earlier if the stone touches something first (it cannot push a stone
/// into the ground). The error is measured against the predicted rest pose.
pub fn release_sample(
    ctx: &SearchContext,
    v: &ValidPose,
    noise: &PlacementNoise,
    seed: u64,
    k: u32,
    tolerance: f64,
    cancel: &CancelToken,
) -> ReleaseSample {
    let mut rng = rng_for(seed, stream::RELEASE_NOISE, &[v.index as u64, k as u64]);
    let mesh_sample = match ctx.stones.len() {
        0 | 1 => 0,
        n => rng_for(seed, stream::RELEASE_SHAPE, &[v.index as u64, k as u64]).random_range(0..n),
    };
    let stone = &ctx.stones[mesh_sample];
    let mesh_sample = mesh_sample as u32;
    let planned = isometry(v.release_position, v.release_rotation);
    let target = noisy_release(&mut rng, &planned, v.stand.as_ref().map(|s| &s.pose), noise);
    let nominal = isometry(v.position, v.rotation);
    let miss = ReleaseSample { error: None, rotation_error: 0.0, valid: false, rest: None, in_the_way: false, moved_stone: false, steps: 0, mesh_sample };
    let c = target.translation.vector;
    let Some(patch) = ctx.patch(c.x, c.y, stone) else { return miss };
    let lift = 2.0 * stone.radius;
    let above = isometry(c + Vector3::new(0.0, 0.0, lift), target.rotation);
    let neighbours = ctx.neighbours(&patch);
    let at = cast_among(stone, &above, &-Vector3::z_axis(), lift, &patch, &neighbours).unwrap_or(target);
    let r = ctx.settle_from(stone, &at, &patch, &neighbours, cancel);
    match r.pose {
        Some(p) if r.outcome != Outcome::OffMap => {
            let error = p.translation.vector - nominal.translation.vector;
            ReleaseSample {
                error: Some(error),
                rotation_error: p.rotation.angle_to(&nominal.rotation),
                valid: matches!(r.outcome, Outcome::Valid { .. }) && error.norm() <= tolerance,
                rest: Some(p),
                in_the_way: false,
                moved_stone: r.outcome == Outcome::MovedStone,
                steps: r.steps,
                mesh_sample,
            }
        }
        _ => ReleaseSample { steps: r.steps, ..miss },
    }
}

/// A draw of N(0, `sigma`); 0 when `sigma` is not positive (or is NaN).
pub fn gauss(rng: &mut impl Rng, sigma: f64) -> f64 {
    if sigma > 0.0 { Normal::new(0.0, sigma).map_or(0.0, |d| d.sample(rng)) } else { 0.0 }
}

/// One draw of where a robot really takes the `planned` release of the
/// stone's body frame (see [`release_sample`]): its stand pose off `stand`
/// by N(0, stand_position_sigma) per axis and N(0, stand_yaw_sigma) in
/// heading, the release moving rigidly with it (`stand` `None`: no stand
/// error); then the gripper's miss, N(0, position_sigma) per horizontal
/// axis and N(0, height_sigma) in height, and a tilt about the centre of
/// mass by a rotation vector of N(0, orientation_sigma) per axis. Draws in
/// that order. The planner's level 5 and the simulated robot both use it.
pub fn noisy_release(rng: &mut impl Rng, planned: &Isometry3<f64>, stand: Option<&Pose2D>, noise: &PlacementNoise) -> Isometry3<f64> {
    noisy_stand_and_release(rng, planned, stand, noise).1
}

/// [`noisy_release`], and where the robot really stood: `stand` moved by
/// the same draw of its error (`None` without a stand pose). The same
/// draws in the same order, so both give the same release for one seed.
pub fn noisy_stand_and_release(
    rng: &mut impl Rng,
    planned: &Isometry3<f64>,
    stand: Option<&Pose2D>,
    noise: &PlacementNoise,
) -> (Option<Pose2D>, Isometry3<f64>) {
    let (sx, sy, syaw) = (gauss(rng, noise.stand_position_sigma), gauss(rng, noise.stand_position_sigma), gauss(rng, noise.stand_yaw_sigma));
    let (dx, dy, dz) = (gauss(rng, noise.position_sigma), gauss(rng, noise.position_sigma), gauss(rng, noise.height_sigma));
    let w = Vector3::new(gauss(rng, noise.orientation_sigma), gauss(rng, noise.orientation_sigma), gauss(rng, noise.orientation_sigma));
    let (stood, moved) = match stand {
        Some(s) => {
            let about = Vector3::new(s.x, s.y, 0.0);
            let moved = Translation3::from(about + Vector3::new(sx, sy, 0.0))
                * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), syaw)
                * Translation3::from(-about)
                * planned;
            (Some(Pose2D { x: s.x + sx, y: s.y + sy, yaw: s.yaw + syaw }), moved)
        }
        None => (None, *planned),
    };
    (stood, isometry(moved.translation.vector + Vector3::new(dx, dy, dz), UnitQuaternion::from_scaled_axis(w) * moved.rotation))
}

/// Level 5, system dynamics: `dyn_samples` noisy releases per pose
/// ([`release_sample`]), all run in parallel on the current pool (call
/// inside `pool.install`). score = |mean error| over the samples that found
/// contact (infinity if none did); success probability =
/// [`success_estimate`]`(valid samples, dyn_samples)`, (k + 1) / (n + 2).
/// A sample is not valid when its stone came to rest in the robot's way
/// ([`ReleaseSample::in_the_way`]: `stand` asked of the pose's stand pose
/// with the rest's disc): the planner's world has no robot in it, so such
/// a stone would have been stopped by a wheel, or be under the robot when
/// it backs out. Sorted by [`level5_order`]. With `dyn_samples = 0` level 5 is off:
/// score 0, success probability 1 and no samples for all.
///
/// Only the first `keep` poses of the order are wanted (the plan's
/// `max_results`), so level 5 races: the samples run in rounds, sample k
/// of every pose still in the race in round k, and after each round a pose
/// whose valid samples so far plus those still to run are fewer than the
/// `keep`-th most valid samples so far leaves the race
/// ([`Level5::raced_out`]). At least `keep` poses then end with more valid
/// samples than it can, and the order ranks the success probability, which
/// grows with the valid count, first: it could not have been among the
/// first `keep`. So the first `keep` poses, their samples and scores are
/// exactly those of sampling every pose to the end; `usize::MAX` samples
/// every pose to the end. Each sample has its own seeded streams, so the
/// result is the same on any pool.
#[allow(clippy::too_many_arguments)]
pub fn level5_dynamics(
    ctx: &SearchContext,
    poses: Vec<ValidPose>,
    noise: &PlacementNoise,
    fp: &FilterParams,
    stand: &StandFn,
    seed: u64,
    keep: usize,
    cancel: &CancelToken,
) -> Result<Level5, Cancelled> {
    let n = fp.dyn_samples as usize;
    if n == 0 {
        let poses = poses
            .into_iter()
            .map(|pose| RankedPose { rank: 0, pose, score: 0.0, success_probability: 1.0, valid_samples: 0, samples: 0, mean_error: Vector3::zeros(), mean_rotation_error: 0.0, drive_path: Vec::new() })
            .collect();
        return Ok(Level5 { poses, simulations: 0, in_the_way: 0, moved_stone: 0, raced_out: 0 });
    }
    let keep = keep.max(1);
    let mut runs: Vec<Vec<ReleaseSample>> = vec![Vec::with_capacity(n); poses.len()];
    let mut live: Vec<usize> = (0..poses.len()).collect();
    let valid = |r: &[ReleaseSample]| r.iter().filter(|s| s.valid).count();
    for k in 0..n {
        let round: Vec<ReleaseSample> = live
            .par_iter()
            .with_max_len(1)
            .map(|&i| {
                cancel.check()?;
                let v = &poses[i];
                let mut s = release_sample(ctx, v, noise, seed, k as u32, fp.dyn_tolerance, cancel);
                if let (Some(rest), Some(at)) = (s.rest, v.stand) {
                    s.in_the_way = in_the_way(&ctx.stones[s.mesh_sample as usize], &rest, &at.pose, stand);
                    s.valid &= !s.in_the_way;
                }
                Ok(s)
            })
            .collect::<Result<_, Cancelled>>()?;
        for (&i, s) in live.iter().zip(round) {
            runs[i].push(s);
        }
        // Racing: a pose that cannot end with as many valid samples as the
        // keep-th best has already can no longer be among the first keep
        // (success first in the order), so it is not sampled on.
        let left = n - k - 1;
        if left > 0 && live.len() > keep {
            let mut lows: Vec<usize> = live.iter().map(|&i| valid(&runs[i])).collect();
            lows.sort_unstable_by(|a, b| b.cmp(a));
            let bar = lows[keep - 1];
            live.retain(|&i| valid(&runs[i]) + left >= bar);
        }
    }
    cancel.check()?;
    let raced_out = (poses.len() - live.len()) as u32;
    let all = || runs.iter().flatten();
    let (simulations, in_the_way, moved_stone) =
        (all().count() as u32, all().filter(|s| s.in_the_way).count() as u32, all().filter(|s| s.moved_stone).count() as u32);
    // The poses still in the race are those sampled to the end.
    let mut out: Vec<RankedPose> = poses
        .into_iter()
        .zip(&runs)
        .filter(|(_, mine)| mine.len() == n)
        .map(|(pose, mine)| {
            let hit: Vec<&ReleaseSample> = mine.iter().filter(|s| s.error.is_some()).collect();
            let (mean_error, mean_rot, score) = if hit.is_empty() {
                (Vector3::zeros(), 0.0, f64::INFINITY)
            } else {
                let m = hit.iter().filter_map(|s| s.error).sum::<Vector3<f64>>() / hit.len() as f64;
                let r = hit.iter().map(|s| s.rotation_error).sum::<f64>() / hit.len() as f64;
                (m, r, m.norm())
            };
            let valid = valid(mine) as u32;
            let success_probability = success_estimate(valid, n as u32);
            RankedPose { rank: 0, pose, score, success_probability, valid_samples: valid, samples: n as u32, mean_error, mean_rotation_error: mean_rot, drive_path: Vec::new() }
        })
        .collect();
    out.sort_by(level5_order);
    Ok(Level5 { poses: out, simulations, in_the_way, moved_stone, raced_out })
}

/// Level 5's fine pass: the result of [`level5_fine_step`].
#[derive(Debug, Clone, PartialEq)]
pub struct FinePass {
    /// The poses kept, scored at the fine step and sorted by
    /// [`level5_order`] (ranks not yet assigned).
    pub poses: Vec<RankedPose>,
    /// Poses simulated again.
    pub tried: u32,
    /// Simulations: each tried pose's nominal release and the noise
    /// samples of those whose nominal release stayed valid.
    pub simulations: u32,
}

/// Level 5's fine pass. The search and level 5 simulate at
/// `search.sim_time_step` (0.09 s), where a third of the valid candidates
/// of the benchmark scenario come to rest more than 2 cm from where 0.01 s
/// steps put them (docs/BENCHMARKS.md): a prediction the robot's stone
/// does not follow. So the best poses of level 5's `ranked` (in its order,
/// a valid sample) are simulated again on `ctx` at
/// `fp.refine_time_step` ([`SearchContext::at_time_step`]), in batches,
/// until `fp.refine_poses` are kept or twice as many were tried:
/// - the nominal release, as the candidate's mesh sample: where it rests
///   at the fine step is the pose's predicted rest (and MARS clearance);
///   a pose whose fine rest is not valid (above u, outside the corridor,
///   off its patch, unsettled ...) or lies in the robot's way at its stand
///   pose is dropped;
/// - then level 5 again ([`level5_dynamics`]: the same noise samples, the
///   same seed), against the fine rest; a pose with no valid sample is
///   dropped.
///
/// Deterministic for a seed whatever the pool's size (each batch is a
/// parallel map in order). Call inside `pool.install`.
#[allow(clippy::too_many_arguments)]
pub fn level5_fine_step(
    ctx: &SearchContext,
    ranked: Vec<RankedPose>,
    noise: &PlacementNoise,
    fp: &FilterParams,
    stand: &StandFn,
    seed: u64,
    cancel: &CancelToken,
) -> Result<FinePass, Cancelled> {
    let want = fp.refine_poses as usize;
    let fine = ctx.at_time_step(fp.refine_time_step);
    let mut out = FinePass { poses: Vec::new(), tried: 0, simulations: 0 };
    let mut queue = ranked.into_iter();
    while out.poses.len() < want && (out.tried as usize) < 2 * want {
        let room = (want - out.poses.len()).min(2 * want - out.tried as usize);
        let batch: Vec<ValidPose> = queue.by_ref().take(room).map(|r| r.pose).collect();
        if batch.is_empty() {
            break;
        }
        out.tried += batch.len() as u32;
        out.simulations += batch.len() as u32;
        let nominal: Vec<Option<ValidPose>> = batch
            .into_par_iter()
            .with_max_len(1)
            .map(|v| {
                cancel.check()?;
                Ok(fine_rest(&fine, v, stand, cancel))
            })
            .collect::<Result<_, Cancelled>>()?;
        cancel.check()?;
        let scored = level5_dynamics(&fine, nominal.into_iter().flatten().collect(), noise, fp, stand, seed, usize::MAX, cancel)?;
        out.simulations += scored.simulations;
        out.poses.extend(scored.poses.into_iter().filter(RankedPose::has_valid_sample));
    }
    out.poses.sort_by(level5_order);
    Ok(out)
}

/// `v`'s nominal release simulated on `fine`: `v` with the fine rest as its
/// pose and MARS clearance, or `None` when that rest is not valid or in
/// the robot's way at `v`'s stand pose.
fn fine_rest(fine: &SearchContext, v: ValidPose, stand: &StandFn, cancel: &CancelToken) -> Option<ValidPose> {
    let stone = fine.stones.get(v.mesh_sample as usize)?;
    let release = isometry(v.release_position, v.release_rotation);
    let c = release.translation.vector;
    let patch = fine.patch(c.x, c.y, stone)?;
    let neighbours = fine.neighbours(&patch);
    let Outcome::Valid { pose, clearance, .. } = fine.settle_from(stone, &release, &patch, &neighbours, cancel).outcome else { return None };
    if v.stand.is_some_and(|at| in_the_way(stone, &pose, &at.pose, stand)) {
        return None;
    }
    Some(ValidPose { position: pose.translation.vector, rotation: pose.rotation, mars_clearance: clearance, ..v })
}

/// True when `stone` resting at `rest` lies in the robot's way at `at`: the
/// robot cannot stand there beside the disc that covers the rest's hull.
fn in_the_way(stone: &StoneBody, rest: &Isometry3<f64>, at: &Pose2D, stand: &StandFn) -> bool {
    stand(at, rest_disc(&stone.vertices, rest)).is_err()
}

/// Level 5's ranking: the higher success probability first, then the lower
/// score, then the lower candidate index.
///
/// The paper ranks by the score alone. Here the success probability comes
/// first because it is what predicts a failure: in simulated experiments 1
/// to 4 at 8a2f074, the chosen pose failed in 57 % of the depositions
/// whose level-5 success was 0.25 (39 of 68) and in 26 % of those where it
/// was 1 (9 of 35) (docs/ALGORITHMS.md). A low mean error can hide samples that scatter
/// both ways; the share that stayed valid cannot.
pub fn level5_order(a: &RankedPose, b: &RankedPose) -> Ordering {
    b.success_probability
        .total_cmp(&a.success_probability)
        .then(a.score.total_cmp(&b.score))
        .then(a.pose.index.cmp(&b.pose.index))
}

/// The nominal pose of a valid pose as an isometry.
pub fn pose_isometry(v: &ValidPose) -> Isometry3<f64> {
    isometry(v.position, v.rotation)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::heightmap::HeightMap;
    use crate::search::scenario::{open_ground, stand_anywhere};
    use nalgebra::{Point3, Unit};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn synthetic(n: usize) -> Vec<ValidPose> {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        (0..n)
            .map(|i| ValidPose {
                index: i as u32,
                sample_point: (0.0, 0.0),
                point_index: i as u32,
                init_index: 0,
                mesh_sample: 0,
                position: Vector3::new(rng.random(), rng.random(), 0.0),
                rotation: UnitQuaternion::identity(),
                // Rounded values force ties, which the index must break.
                mars_clearance: (rng.random::<f64>() * 10.0).round() / 100.0,
                distance_to_target: (rng.random::<f64>() * 10.0).round() / 10.0,
                distance_to_centerline: rng.random(),
                release_position: Vector3::zeros(),
                release_rotation: UnitQuaternion::identity(),
                stand: None,
            })
            .collect()
    }

    #[test]
    fn keep_count_rounds_up_and_keeps_one() {
        assert_eq!(keep_count(0, 0.5), 0);
        assert_eq!(keep_count(10, 0.5), 5);
        assert_eq!(keep_count(11, 0.5), 6);
        assert_eq!(keep_count(10, 0.0), 1);
        assert_eq!(keep_count(10, 2.0), 10);
        assert_eq!(keep_count(7, f64::NAN), 7);
    }

    /// Levels 2-4 keep exactly the k best by their key, ties by index.
    #[test]
    fn levels_two_to_four_keep_the_best_share() {
        let poses = synthetic(41);
        let check = |kept: Vec<ValidPose>, key: &dyn Fn(&ValidPose) -> f64| {
            assert_eq!(kept.len(), 21);
            let worst_kept = kept.iter().map(|v| (key(v), v.index)).fold((f64::NEG_INFINITY, 0), |a, b| if (b.0, b.1) > a { b } else { a });
            for v in &poses {
                let in_kept = kept.iter().any(|k| k.index == v.index);
                let better = (key(v), v.index) <= worst_kept;
                assert_eq!(in_kept, better, "pose {}", v.index);
            }
        };
        check(level2_distance(poses.clone(), 0.5), &|v| v.distance_to_target);
        check(level4_mars(poses.clone(), 0.5), &|v| -v.mars_clearance);
        check(level3_functionality(poses.clone(), 0.15, 0.1, 0.5), &|v| -v.distance_to_centerline);
        check(level3_functionality(poses.clone(), 0.05, 0.1, 0.5), &|v| v.distance_to_centerline);
    }

    #[test]
    fn stand_poses_put_the_arm_in_its_reach_ring() {
        let robot = RobotModel::default();
        let poses = stand_poses(&robot, 0.3, 0.1, 1.0);
        assert_eq!(poses.len(), 36);
        for (k, p) in poses.iter().enumerate() {
            let (c, s) = (p.yaw.cos(), p.yaw.sin());
            let (mx, my) = (p.x + c * robot.arm.mount[0] - s * robot.arm.mount[1], p.y + s * robot.arm.mount[0] + c * robot.arm.mount[1]);
            let r = (mx - 0.3).hypot(my - 0.1);
            assert!(r >= robot.arm.min_reach - 1e-9 && r <= robot.arm.max_reach + 1e-9);
            // Facing the point.
            let dir = (0.1 - my).atan2(0.3 - mx);
            assert!(((dir - p.yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI).abs() < 1e-9, "{k}");
        }
        // The first one lies towards the given direction.
        let (c, s) = (poses[0].yaw.cos(), poses[0].yaw.sin());
        let mx = poses[0].x + c * robot.arm.mount[0] - s * robot.arm.mount[1];
        let my = poses[0].y + s * robot.arm.mount[0] + c * robot.arm.mount[1];
        assert!(((my - 0.1).atan2(mx - 0.3) - 1.0).abs() < 1e-9);
    }

    /// Level 1 on flat ground: keeps a pose only when the robot can drive
    /// to some stand pose from which the arm reaches the release, records that stand pose, and drops
    /// everything for a stone over the arm's payload or in a narrow pit;
    /// keeps a stone set against a ledge.
    #[test]
    fn level_one_needs_a_stand_pose_the_arm_reaches() {
        let h = HeightMap::flat(80, 80, 0.005, 0.0);
        let s = open_ground(h, 0.05);
        let ctx = SearchContext::new(&s.h, &s.u, &s.corridor, &s.stone, &s.params).unwrap();
        let z = 0.012;
        let mut poses = synthetic(6);
        for (i, v) in poses.iter_mut().enumerate() {
            v.position = Vector3::new(0.1 + 0.04 * i as f64, 0.2, z);
            v.release_position = v.position;
        }
        let robot = RobotModel::default();
        let line = [(0.0, 0.2), (0.4, 0.2)];
        let level1 = |poses: &[ValidPose], ctx: &SearchContext, mass: f64, stand: &StandFn, here: Option<Pose2D>, share: f64| {
            let n = poses.len() as u32;
            let (kept, d) = level1_kinematics(poses.to_vec(), ctx, &robot, mass, &line, stand, here, share);
            // Every pose is kept or dropped for exactly one reason.
            assert_eq!(kept.len() as u32 + d.approach + d.unreached + d.over_stone + d.arm + d.cut, n, "{d:?}");
            (kept, d)
        };
        let (all, drops) = level1(&poses, &ctx, 0.031, &stand_anywhere, None, 1.0);
        assert_eq!(all.len(), 6);
        assert_eq!(drops, KinematicsDrops::default());
        // The first stand pose tried lies towards the corridor's start (-x).
        assert!(all.iter().all(|v| v.stand.unwrap().pose.x < v.position.x));
        let (kept, drops) = level1(&poses, &ctx, 0.031, &|_: &Pose2D, _| Err(NoStand::Unreached), None, 1.0);
        assert!(kept.is_empty());
        assert_eq!(drops.unreached, 6);
        // Reached, but every drive passes over the stone.
        let over = |p: &Pose2D, (cx, _, _): (f64, f64, f64)| if cx < 0.2 { Err(NoStand::OverStone) } else { stand_anywhere(p, (0.0, 0.0, 0.0)) };
        let (kept, drops) = level1(&poses, &ctx, 0.031, &over, None, 1.0);
        assert_eq!((kept.len(), drops.over_stone), (3, 3), "{drops:?}");
        let (kept, drops) = level1(&poses, &ctx, 0.25, &stand_anywhere, None, 1.0);
        assert!(kept.is_empty());
        assert_eq!(drops.cut, 6);
        // The robot would really stand 1 m further off (the drive ends
        // at another lattice pose): out of the arm's reach, so dropped.
        let far = |p: &Pose2D, _| Ok(Stand { pose: Pose2D { x: p.x - 1.0, ..*p }, drive_length: 1.0 });
        let (kept, drops) = level1(&poses, &ctx, 0.031, &far, None, 1.0);
        assert!(kept.is_empty());
        assert_eq!(drops.arm, 6);
        // None of the ring's stand poses can be reached, but the robot
        // reaches the first pose from where it already is: kept, standing
        // there with no drive.
        let here = Pose2D { x: poses[0].release_position.x - 0.25, y: 0.2, yaw: 0.0 };
        let only_here = |p: &Pose2D, _| if *p == here { Ok(Stand { pose: *p, drive_length: 0.0 }) } else { Err(NoStand::Unreached) };
        let (kept, _) = level1(&poses[..1], &ctx, 0.031, &only_here, Some(here), 1.0);
        assert_eq!(kept.len(), 1);
        assert_eq!(kept[0].stand.unwrap().pose, here);
        assert!(level1(&poses[..1], &ctx, 0.031, &only_here, None, 1.0).0.is_empty());
        // Only stand poses with y > 0.3 allowed: found, and recorded.
        let north = |p: &Pose2D, _| if p.y > 0.3 { Ok(Stand { pose: *p, drive_length: 0.0 }) } else { Err(NoStand::Unreached) };
        let (kept, _) = level1(&poses, &ctx, 0.031, &north, None, 1.0);
        assert_eq!(kept.len(), 6);
        assert!(kept.iter().all(|v| v.stand.unwrap().pose.y > 0.3));
        // Out of the arm's height range: a deposition 0.5 m up.
        let mut high = poses.clone();
        high.iter_mut().for_each(|v| v.release_position.z = 0.5);
        let (kept, drops) = level1(&high, &ctx, 0.031, &stand_anywhere, None, 1.0);
        assert!(kept.is_empty());
        assert_eq!(drops.arm, 6);
        // A stone at the bottom of a narrow shaft: no room for the fingers.
        let shaft = HeightMap::from_fn(80, 80, 0.005, |x, y| if (x - 0.2).hypot(y - 0.2) < 0.025 { 0.0 } else { 0.1 });
        let s2 = open_ground(shaft, 0.05);
        let ctx2 = SearchContext::new(&s2.h, &s2.u, &s2.corridor, &s2.stone, &s2.params).unwrap();
        let mut deep = poses[..1].to_vec();
        deep[0].release_position = Vector3::new(0.2, 0.2, z);
        let (kept, drops) = level1(&deep, &ctx2, 0.031, &stand_anywhere, None, 1.0);
        assert!(kept.is_empty());
        assert_eq!(drops.approach, 1);
        assert_eq!(level1(&deep, &ctx, 0.031, &stand_anywhere, None, 1.0).0.len(), 1);
        // Against a ledge (higher than the stone, right beside it on +x):
        // the fingers close along the ledge, so the pose is kept.
        let ledge = HeightMap::from_fn(80, 80, 0.005, |x, _| if x > 0.222 { 0.1 } else { 0.0 });
        let s3 = open_ground(ledge, 0.05);
        let ctx3 = SearchContext::new(&s3.h, &s3.u, &s3.corridor, &s3.stone, &s3.params).unwrap();
        assert_eq!(level1(&deep, &ctx3, 0.031, &stand_anywhere, None, 1.0).0.len(), 1);
        // In a trench as narrow as the shaft across x but long along y: the
        // fingers close along the trench.
        let slot = HeightMap::from_fn(80, 80, 0.005, |x, y| if (x - 0.2).abs() < 0.025 && (y - 0.2).abs() < 0.1 { 0.0 } else { 0.1 });
        let s4 = open_ground(slot, 0.05);
        let ctx4 = SearchContext::new(&s4.h, &s4.u, &s4.corridor, &s4.stone, &s4.params).unwrap();
        assert_eq!(level1(&deep, &ctx4, 0.031, &stand_anywhere, None, 1.0).0.len(), 1);
        // The share applies after the check.
        let (kept, drops) = level1(&poses, &ctx, 0.031, &stand_anywhere, None, 0.5);
        assert_eq!((kept.len(), drops.cut), (3, 3));
    }

    /// A V-shaped valley (slopes 0.4) and a ridge (a 2 cm wide crest, less
    /// than the stone's length, with flanks of slope 0.8), with a stone
    /// settled at the bottom of one and on the crest of the other, and a
    /// 1 cm release noise: level 5 ranks the valley pose first.
    #[test]
    fn level_five_ranks_a_valley_above_a_ridge() {
        let (xv, xr) = (0.08, 0.22);
        let h = HeightMap::from_fn(60, 40, 0.005, |x, _| {
            if x < 0.15 { 0.4 * (x - xv).abs() } else { (0.04 - 0.8 * ((x - xr).abs() - 0.01).max(0.0)).max(0.0) }
        });
        let mut s = open_ground(h, 0.2);
        s.params.filter.dyn_samples = 16;
        s.params.noise.position_sigma = 0.01;
        let ctx = SearchContext::new(&s.h, &s.u, &s.corridor, &s.stone, &s.params).unwrap();
        let stone = &ctx.stones[0];
        let n = Unit::new_normalize(Vector3::z());
        let settle_at = |x: f64, index: u32| {
            let t = crate::search::vps::SamplePoint { t: Point3::new(x, 0.1, s.h.sample(x, 0.1)), normal: n };
            let start = crate::search::vps::initial_pose(&t, UnitQuaternion::identity(), stone.radius, 0.0);
            let r = ctx.settle(stone, &start, &-n, 1.0, 0.0, (x, 0.1), &CancelToken::new());
            let Outcome::Valid { release, pose, clearance } = r.outcome else { panic!("{:?} at {x}: {:?} {} steps, low {}", r.outcome, r.pose, r.steps, r.pose.map_or(0.0, |p| stone.lowest_z(&p))) };
            ValidPose::settled(index, (index, 0, 0), (x, 0.1), &release, &pose, clearance)
        };
        // The ridge pose first, so that the index tie-break cannot help the valley.
        let poses = vec![settle_at(xr, 0), settle_at(xv, 1)];
        let out = level5_dynamics(&ctx, poses, &s.params.noise, &s.params.filter, &stand_anywhere, 11, usize::MAX, &CancelToken::new()).unwrap();
        assert_eq!(out.simulations, 32);
        let (best, worst) = (&out.poses[0], &out.poses[1]);
        assert_eq!(best.pose.index, 1, "valley {best:?} ridge {worst:?}");
        assert!(best.score < worst.score);
        assert!(best.success_probability >= worst.success_probability);
    }

    /// The ranking puts success first: of two poses, the one whose samples
    /// stayed valid more often wins even with a larger mean error; at equal
    /// success the lower score wins, and at equal both the lower index.
    #[test]
    fn level_five_ranks_success_then_score_then_index() {
        let base = RankedPose { rank: 0, pose: synthetic(1).remove(0), score: 0.0, success_probability: 0.0, valid_samples: 0, samples: 8, mean_error: Vector3::zeros(), mean_rotation_error: 0.0, drive_path: Vec::new() };
        let mk = |index: u32, success: f64, score: f64| {
            let mut p = base.clone();
            p.pose.index = index;
            (p.success_probability, p.score) = (success, score);
            p
        };
        let mut v = [mk(0, 0.5, 0.001), mk(1, 1.0, 0.004), mk(2, 1.0, 0.002), mk(3, 0.5, 0.001), mk(4, 0.875, f64::INFINITY), mk(5, 0.0, 0.0)];
        v.sort_by(level5_order);
        let order: Vec<u32> = v.iter().map(|p| p.pose.index).collect();
        assert_eq!(order, vec![2, 1, 4, 0, 3, 5]);
        // A brute-force check of the same order: every pair agrees with
        // the lexicographic key (-success, score, index).
        for w in v.windows(2) {
            let key = |p: &RankedPose| (-p.success_probability, p.score, p.pose.index);
            assert!(key(&w[0]) <= key(&w[1]));
        }
    }

    /// The stone (its first mesh sample) released at (0.1, 0.1) on the
    /// ground of `ctx` and settled: candidate 0.
    fn settled_at_01(ctx: &SearchContext) -> ValidPose {
        let stone = &ctx.stones[0];
        let n = Unit::new_normalize(Vector3::z());
        let t = crate::search::vps::SamplePoint { t: Point3::new(0.1, 0.1, ctx.h.sample(0.1, 0.1)), normal: n };
        let start = crate::search::vps::initial_pose(&t, UnitQuaternion::identity(), stone.radius, 0.0);
        let r = ctx.settle(stone, &start, &-n, 1.0, 0.0, (0.1, 0.1), &CancelToken::new());
        let Outcome::Valid { release, pose, clearance } = r.outcome else { panic!("{:?}", r.outcome) };
        ValidPose::settled(0, (0, 0, 0), (0.1, 0.1), &release, &pose, clearance)
    }

    /// A sample whose stone comes to rest where the robot's footprint
    /// covers it fails, whatever its error: with the footprint far off no
    /// sample is in the way; with it just past the nominal rest every
    /// sample is; with it in between, the samples in the way are exactly
    /// those whose resting hull (plus the clearance) reaches it, counted
    /// from the samples' own rest poses.
    #[test]
    fn level_five_fails_a_sample_that_rests_in_the_robots_way() {
        let h = HeightMap::from_fn(40, 40, 0.005, |_, _| 0.0);
        let mut s = open_ground(h, 0.2);
        s.params.filter.dyn_samples = 16;
        s.params.noise.position_sigma = 0.01;
        let ctx = SearchContext::new(&s.h, &s.u, &s.corridor, &s.stone, &s.params).unwrap();
        let stone = &ctx.stones[0];
        let mut v = settled_at_01(&ctx);
        let pose = pose_isometry(&v);
        v.stand = Some(Stand { pose: Pose2D { x: 0.4, y: 0.1, yaw: std::f64::consts::PI }, drive_length: 0.0 });
        // The robot covers the half plane x > wall.
        let run = |wall: f64| {
            let blocked = move |_: &Pose2D, (cx, _, r): (f64, f64, f64)| if cx + r <= wall { Ok(Stand { pose: Pose2D { x: 0.4, y: 0.1, yaw: 0.0 }, drive_length: 0.0 }) } else { Err(NoStand::OverStone) };
            level5_dynamics(&ctx, vec![v.clone()], &s.params.noise, &s.params.filter, &blocked, 5, usize::MAX, &CancelToken::new()).unwrap()
        };
        let free = run(1.0);
        let anywhere = level5_dynamics(&ctx, vec![v.clone()], &s.params.noise, &s.params.filter, &stand_anywhere, 5, usize::MAX, &CancelToken::new()).unwrap();
        assert_eq!(free.in_the_way, 0);
        assert_eq!(free.poses[0].success_probability, anywhere.poses[0].success_probability);
        assert!(free.poses[0].valid_samples > 0, "{:?}", free.poses[0]);
        let near = run(pose.translation.x + 0.02);
        assert_eq!((near.in_the_way, near.poses[0].valid_samples, near.poses[0].samples), (16, 0, 16));
        assert!(!near.poses[0].has_valid_sample());
        assert_eq!(near.poses[0].success_probability, 1.0 / 18.0);
        // In between: the oracle from each sample's own rest.
        let draws: Vec<ReleaseSample> = (0..16).map(|k| release_sample(&ctx, &v, &s.params.noise, 5, k, s.params.filter.dyn_tolerance, &CancelToken::new())).collect();
        let reach: Vec<f64> = draws
            .iter()
            .filter_map(|d| d.rest)
            .map(|p| p.translation.x + stone.world_vertices(&p).map(|w| (w.x - p.translation.x).hypot(w.y - p.translation.y)).fold(0.0, f64::max) + STONE_CLEARANCE)
            .collect();
        assert_eq!(reach.len(), 16);
        let mut sorted = reach.clone();
        sorted.sort_by(f64::total_cmp);
        let wall = 0.5 * (sorted[7] + sorted[8]);
        let mid = run(wall);
        assert_eq!(mid.in_the_way as usize, reach.iter().filter(|&&x| x > wall).count());
        assert!(mid.in_the_way > 0 && mid.in_the_way < 16);
        let valid_clear = draws.iter().zip(&reach).filter(|(d, x)| d.valid && **x <= wall).count();
        assert_eq!(mid.poses[0].valid_samples as usize, valid_clear);
        assert_eq!(mid.poses[0].success_probability, (valid_clear as f64 + 1.0) / 18.0);
    }

    /// Racing gives the first `keep` poses exactly as sampling every pose
    /// to the end does (the oracle: `keep` = usize::MAX), with fewer
    /// simulations, on the benchmark scenario's valid poses with a noisy
    /// gripper; on one thread as on two.
    #[test]
    fn level_five_races_to_the_same_first_poses() {
        use crate::search::vps::{collect_valid, run_search, sample_points};
        let mut s = crate::search::scenario::benchmark();
        s.params.search.point_stride = 0.04;
        s.params.filter.dyn_samples = 8;
        s.params.noise.position_sigma = 0.008;
        let p = &s.params;
        let ctx = SearchContext::new(&s.h, &s.u, &s.corridor, &s.stone, p).unwrap();
        let pts = sample_points(&s.h, &s.u, &s.corridor, p.search.point_stride, p.mars.gap_tolerance);
        let cancel = CancelToken::new();
        let (valid, _) = collect_valid(&run_search(&ctx, &pts, p.search.pose_inits, p.search.mesh_samples, s.seed, &cancel).unwrap(), &pts);
        assert!(valid.len() >= 20, "{}", valid.len());
        let run = |keep: usize, threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| level5_dynamics(&ctx, valid.clone(), &p.noise, &p.filter, &stand_anywhere, 3, keep, &cancel)).unwrap()
        };
        let full = run(usize::MAX, 2);
        assert_eq!((full.raced_out, full.simulations as usize, full.poses.len()), (0, 8 * valid.len(), valid.len()));
        let counts: Vec<u32> = full.poses.iter().map(|r| r.valid_samples).collect();
        assert!(counts.first() > counts.last(), "no spread of valid counts to race on: {counts:?}");
        let mut saved = 0;
        for keep in [1, 3, 10] {
            for threads in [1, 2] {
                let raced = run(keep, threads);
                assert_eq!(format!("{:?}", &raced.poses[..keep]), format!("{:?}", &full.poses[..keep]), "keep {keep}, {threads} thread(s)");
                assert_eq!(raced.poses.len() + raced.raced_out as usize, valid.len());
                assert!(raced.simulations <= full.simulations);
                saved += full.simulations - raced.simulations;
            }
        }
        assert!(saved > 0, "nothing was raced out: {counts:?}");
    }

    /// The success estimate is calibrated where the raw share is not. An
    /// independent oracle: poses whose true success rates are uniform on
    /// [0, 1], each released n = 4 times (Bernoulli draws). Among the poses
    /// with k valid samples, the mean true rate is what
    /// [`success_estimate`] says, (k + 1) / (n + 2), and not k / n (4 of 4
    /// valid is 5/6, not certain). And the best of a plan's 20 poses,
    /// chosen by its count, succeeds less often than its raw share says,
    /// about as often as the estimate says.
    #[test]
    fn the_success_estimate_is_the_mean_true_rate_of_poses_with_that_count() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 4u32;
        let (mut sum, mut count) = ([0.0f64; 5], [0u32; 5]);
        let (mut chosen_true, mut chosen_raw, mut chosen_est) = (0.0, 0.0, 0.0);
        let plans = 4000;
        for _ in 0..plans {
            let mut best = (0u32, 0.0f64);
            for _ in 0..20 {
                let p: f64 = rng.random();
                let k = (0..n).filter(|_| rng.random::<f64>() < p).count() as u32;
                sum[k as usize] += p;
                count[k as usize] += 1;
                if k > best.0 {
                    best = (k, p);
                }
            }
            chosen_true += best.1;
            chosen_raw += f64::from(best.0) / f64::from(n);
            chosen_est += success_estimate(best.0, n);
        }
        for k in 0..=n {
            let mean = sum[k as usize] / f64::from(count[k as usize]);
            assert!((mean - success_estimate(k, n)).abs() < 0.01, "k {k}: mean true rate {mean}, estimate {}", success_estimate(k, n));
        }
        let (t, raw, est) = (chosen_true / plans as f64, chosen_raw / plans as f64, chosen_est / plans as f64);
        assert!(raw - t > 0.08, "raw {raw} true {t}");
        assert!((est - t).abs() < 0.03, "estimate {est} true {t}");
        assert_eq!(success_estimate(0, 0), 1.0);
        assert_eq!(success_estimate(9, 8), success_estimate(8, 8));
    }

    /// Level 5 simulates the stone as a random one of its mesh samples,
    /// not only the one the search settled: with a second sample 1.6 times
    /// as large (it touches down early and rests higher), draws use both
    /// samples and the mean error grows past the first sample's alone;
    /// with one sample every draw is sample 0.
    #[test]
    fn level_five_draws_the_stone_from_its_mesh_samples() {
        let h = HeightMap::from_fn(40, 40, 0.005, |_, _| 0.0);
        let mut s = open_ground(h, 0.2);
        s.params.filter.dyn_samples = 16;
        let settled = |s: &crate::search::scenario::Scenario| {
            let ctx = SearchContext::new(&s.h, &s.u, &s.corridor, &s.stone, &s.params).unwrap();
            let v = settled_at_01(&ctx);
            let draws: Vec<ReleaseSample> = (0..16).map(|k| release_sample(&ctx, &v, &s.params.noise, 5, k, s.params.filter.dyn_tolerance, &CancelToken::new())).collect();
            let ranked = level5_dynamics(&ctx, vec![v], &s.params.noise, &s.params.filter, &stand_anywhere, 5, usize::MAX, &CancelToken::new()).unwrap();
            (draws, ranked.poses[0].score)
        };
        let (one, score_one) = settled(&s);
        assert!(one.iter().all(|d| d.mesh_sample == 0));
        let big = s.stone.samples[0].scaled(1.6);
        s.stone.samples.push(big);
        let (two, score_two) = settled(&s);
        let used: std::collections::BTreeSet<u32> = two.iter().map(|d| d.mesh_sample).collect();
        assert_eq!(used.into_iter().collect::<Vec<_>>(), vec![0, 1]);
        // The large sample rests about 0.6 x its half height higher.
        let big_z: Vec<f64> = two.iter().filter(|d| d.mesh_sample == 1).filter_map(|d| d.error.map(|e| e.z)).collect();
        assert!(!big_z.is_empty() && big_z.iter().all(|z| *z > 0.004), "{big_z:?}");
        assert!(score_two > score_one + 0.002, "one sample {score_one}, two {score_two}");
    }
}
