//! The rover as a rigid body that drives in the true physics.
//!
//! [`World::drive`] puts a rigid rover at the path's first pose and drives
//! it along the path on the true pile: the stones are the world's dynamic
//! bodies, so the rover's weight presses on them and its wheels push them
//! (the paper's experiment 4 saw stones move outwards under the rover).
//!
//! The body is what the planner assumes ([`RobotModel`]) and no more:
//!
//! - A chassis box of the footprint (`length` x `width`, [`CHASSIS_HEIGHT`]
//!   thick) whose underside is `ground_clearance` above the wheels' lowest
//!   points, over the whole footprint.
//! - A sphere wheel of `wheel_radius` at each wheel contact, its lowest
//!   point on the body's base plane; a zero radius (point contacts) gets a
//!   sphere of [`MIN_WHEEL_RADIUS`]. A sphere reaches `r` beyond the contact
//!   sideways, so the rover is wider at its wheels than its footprint; a
//!   point-contact model's 5 mm spheres cannot climb a step higher than
//!   about 5 mm at all. Both are harder than the planner's model, not
//!   kinder.
//! - Its `mass`, [`WHEEL_MASS_FRACTION`] of it in the wheels and the rest in
//!   the chassis box (a centre of mass `ground_clearance` + 2.5 cm up,
//!   which a real rover with its arm and mast has higher, not lower).
//! - Rigid: the wheels are fixed to the chassis, so on twisted ground the
//!   body rests on three of four wheels and tilts more than the planner's
//!   suspended, wheel-averaging plane ([`cairn_core::nav::PoseChecker`]).
//!   Harder.
//!
//! How it moves: each wheel is driven through its contacts, like a
//! conveyor belt (rapier's solver-contact tangent velocity): at every
//! contact of a wheel the solver aims for the relative velocity that the
//! wheel's point would have if the body moved as commanded, along the
//! wheel's rolling direction only (sideways the wheel grips). The traction
//! is therefore what friction gives ([`crate::world::FRICTION`] times the
//! normal force): on a slope too steep for the friction, or a stone that
//! slides away, the wheels slip and the rover falls behind; a stone under a
//! wheel feels the wheel's weight and its traction, backwards, as under a
//! real wheel. The command is a pure-pursuit follower: a carrot
//! [`LOOKAHEAD`] ahead along the path, forward speed [`SPEED`] (less when
//! the heading is off), skid steering by the yaw rate. Turning on the spot
//! scrubs the wheels sideways as a skid-steered rover does.
//!
//! The drive fails, naming where, at the first of:
//!
//! - pitch or roll (of the body's forward and left axes above the
//!   horizontal, as the planner measures them) over `max_pitch` or
//!   `max_roll`, at any step, with no averaging: a transient rock over the
//!   limit counts, as it would tip a real rover past what it was built for;
//! - the chassis in contact (within [`TOUCH`]) with the terrain or a stone;
//! - a wheel's lowest point rising more than `max_step_height` (plus
//!   [`STEP_TOLERANCE`] for the solver's penetration) over [`STEP_RUN`] of
//!   its horizontal travel: the planner's step between neighbouring cells
//!   on the wheel surface, measured on the wheel's true track;
//! - the body more than [`MAX_STRAY`] from the path, or more than
//!   [`MAX_LAG`] behind a schedule at [`SPEED`] (stalled, slipping);
//! - the body leaving the map.
//!
//! It arrives when it has come within [`ARRIVE`] of the path's end and
//! stopped there ([`STOP_S`] of braking) without failing.
//!
//! Simplified: the rover appears at the path's first pose, lowered
//! straight down onto whatever is under it (its drive there from the
//! previous pose is not simulated); the motors have unlimited torque (the
//! friction limits the traction); there is no suspension; the arm is
//! folded into the chassis box. After the drive the rover is taken out of
//! the world and the stones settle again: the stones it moved stay moved.
//!
//! While the arm releases a stone the rover stands at its stand pose in
//! the world ([`World::stand_rover`]): settled on its wheels, then held
//! still. The stone meets its chassis and wheels; once the rover backs
//! away ([`World::take_rover`]) the stones settle again, so a stone that
//! leaned on it falls where the robot stood.
//!
//! Cost (dev profile, dependencies at opt-level 3, this machine shared
//! with other builds): see [`COST_NOTE`].

use super::bodies::{DISTURBED, DT, FRICTION, Release, World};
use cairn_core::model::{Pose2D, RobotModel};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::query::{self, ShapeCastOptions};
use parry3d_f64::shape::SharedShape;
use rapier3d_f64::prelude::{
    ActiveHooks, ColliderBuilder, ColliderHandle, ContactModificationContext, PhysicsHooks, RigidBodyBuilder, RigidBodyHandle, RigidBodyType,
};
use std::collections::HashMap;

/// Forward speed, m/s.
pub const SPEED: f64 = 0.1;
/// Pure-pursuit lookahead along the path, m.
pub const LOOKAHEAD: f64 = 0.04;
/// Yaw-rate gain, 1/s, and the largest commanded yaw rate, rad/s.
pub const YAW_GAIN: f64 = 4.0;
/// rad/s.
pub const MAX_YAW_RATE: f64 = 1.5;
/// The body may be this far from the path, m.
pub const MAX_STRAY: f64 = 0.03;
/// ... and this far behind the schedule at [`SPEED`], m.
pub const MAX_LAG: f64 = 0.10;
/// Arrived: within this of the path's end, m.
pub const ARRIVE: f64 = 0.02;
/// Braking at the end, s.
pub const STOP_S: f64 = 0.3;
/// Settling on the start pose before driving, s.
pub const START_S: f64 = 0.3;
/// The chassis touches something when a contact is closer than this, m.
pub const TOUCH: f64 = 0.0005;
/// A wheel's rise is measured over this much horizontal travel (the
/// planner's cell), m.
pub const STEP_RUN: f64 = 0.01;
/// Allowance on the step for the solver's penetration, m.
pub const STEP_TOLERANCE: f64 = 0.0005;
/// Chassis box thickness, m.
pub const CHASSIS_HEIGHT: f64 = 0.05;
/// Radius of a point-contact wheel, m.
pub const MIN_WHEEL_RADIUS: f64 = 0.005;
/// Share of the mass in the wheels.
pub const WHEEL_MASS_FRACTION: f64 = 0.2;
/// Stones that moved more than this during a drive are reported, m.
pub const MOVED: f64 = 0.005;

/// The measured cost of a drive; kept in the docs.
pub const COST_NOTE: &str = "flat ground, 0.5 m: 0.37 s wall for 5.9 s simulated; over a pile of 60 shipped stones: 2.3 s wall for 4.1 s simulated \
    (about 0.55 s per simulated second, so a 1 m drive at 0.1 m/s, about 11 s simulated, takes about 6 s)";

/// How a drive went.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveOutcome {
    /// It reached the path's end and stopped there.
    pub arrived: bool,
    /// Why not, naming where; `None` when it arrived.
    pub reason: Option<String>,
    /// Where the body ended (its base under the chassis centre), yaw of its
    /// forward axis.
    pub final_pose: Pose2D,
    /// Handles of stones that moved more than [`MOVED`] (or fell off the
    /// map) during the drive and the settling after it.
    pub moved_stones: Vec<String>,
    /// The worst |pitch| seen, rad.
    pub max_pitch: f64,
    /// The worst |roll| seen, rad.
    pub max_roll: f64,
    /// Simulated time, s.
    pub sim_s: f64,
}

/// The wheels' drive: per wheel collider, the commanded velocity of the
/// wheel's body point relative to what it touches (world frame).
struct Traction {
    wheels: HashMap<ColliderHandle, Vector3<f64>>,
}

impl PhysicsHooks for Traction {
    fn modify_solver_contacts(&self, ctx: &mut ContactModificationContext) {
        // The solver drives (v1 - v2) along each tangent to
        // -tangent_velocity.
        let (u, sign) = if let Some(u) = self.wheels.get(&ctx.collider1) {
            (*u, -1.0)
        } else if let Some(u) = self.wheels.get(&ctx.collider2) {
            (*u, 1.0)
        } else {
            return;
        };
        let n = *ctx.normal;
        let t = (u - n * u.dot(&n)) * sign;
        for c in ctx.solver_contacts.iter_mut() {
            c.tangent_velocity = t;
        }
    }
}

/// The rover standing in the world ([`World::stand_rover`]) until it is
/// taken out ([`World::take_rover`]).
#[derive(Debug)]
#[must_use = "a standing rover stays in the world until it is taken out"]
pub struct Standing {
    body: RigidBodyHandle,
}

/// The rover in the world during a drive.
struct Body {
    body: RigidBodyHandle,
    chassis: ColliderHandle,
    /// Collider and centre in the body frame.
    wheels: Vec<(ColliderHandle, Vector3<f64>)>,
    radius: f64,
}

/// The path as a polyline with arc lengths.
struct Track {
    points: Vec<(f64, f64)>,
    yaws: Vec<f64>,
    s: Vec<f64>,
}

impl Track {
    fn new(path: &[Pose2D]) -> Self {
        let points: Vec<(f64, f64)> = path.iter().map(|p| (p.x, p.y)).collect();
        let mut s = vec![0.0];
        for w in points.windows(2) {
            let l = s[s.len() - 1] + (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1);
            s.push(l);
        }
        Self { points, yaws: path.iter().map(|p| p.yaw).collect(), s }
    }

    fn length(&self) -> f64 {
        self.s[self.s.len() - 1]
    }

    /// The nearest point's arc length and the distance to it, searching
    /// segments from `from`; returns the segment too.
    fn project(&self, x: f64, y: f64, from: usize) -> (f64, f64, usize) {
        if self.points.len() == 1 {
            let p = self.points[0];
            return (0.0, (x - p.0).hypot(y - p.1), 0);
        }
        let mut best = (0.0, f64::INFINITY, from);
        for i in from.min(self.points.len() - 2)..self.points.len() - 1 {
            let (a, b) = (self.points[i], self.points[i + 1]);
            let (dx, dy) = (b.0 - a.0, b.1 - a.1);
            let l2 = dx * dx + dy * dy;
            let t = if l2 > 0.0 { (((x - a.0) * dx + (y - a.1) * dy) / l2).clamp(0.0, 1.0) } else { 0.0 };
            let d = (x - a.0 - t * dx).hypot(y - a.1 - t * dy);
            if d < best.1 - 1e-12 {
                best = (self.s[i] + t * l2.sqrt(), d, i);
            }
        }
        best
    }

    /// The point and the path's yaw at arc length `s`.
    fn at(&self, s: f64) -> ((f64, f64), f64) {
        let s = s.clamp(0.0, self.length());
        let i = self.s.partition_point(|&v| v <= s).saturating_sub(1).min(self.points.len() - 1);
        if i + 1 >= self.points.len() {
            return (self.points[i], self.yaws[i]);
        }
        let l = self.s[i + 1] - self.s[i];
        let t = if l > 0.0 { (s - self.s[i]) / l } else { 0.0 };
        let (a, b) = (self.points[i], self.points[i + 1]);
        ((a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1)), if t < 0.5 { self.yaws[i] } else { self.yaws[i + 1] })
    }
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// Pitch and roll of a body rotation: the forward and left axes' angles
/// above the horizontal, rad.
pub fn pitch_roll(r: &UnitQuaternion<f64>) -> (f64, f64) {
    let f = r * Vector3::x();
    let l = r * Vector3::y();
    (f.z.clamp(-1.0, 1.0).asin(), l.z.clamp(-1.0, 1.0).asin())
}

fn yaw_of(r: &UnitQuaternion<f64>) -> f64 {
    let f = r * Vector3::x();
    f.y.atan2(f.x)
}

impl World {
    /// The rover's colliders in its body frame (origin on the wheels'
    /// base plane under the chassis centre), for lowering it.
    fn rover_shape(rover: &RobotModel) -> SharedShape {
        let r = rover.wheel_radius.max(MIN_WHEEL_RADIUS);
        let mut parts = vec![(
            Isometry3::translation(0.0, 0.0, rover.ground_clearance + 0.5 * CHASSIS_HEIGHT),
            SharedShape::cuboid(0.5 * rover.length, 0.5 * rover.width, 0.5 * CHASSIS_HEIGHT),
        )];
        for w in &rover.wheel_contacts {
            parts.push((Isometry3::translation(w.x, w.y, r), SharedShape::ball(r)));
        }
        SharedShape::compound(parts)
    }

    /// Where the rover's body frame first touches the terrain or a stone
    /// when lowered level at `pose` from above everything.
    fn rover_start(&self, rover: &RobotModel, pose: &Pose2D) -> Isometry3<f64> {
        let shape = Self::rover_shape(rover);
        let top = self.colliders.iter().map(|(_, c)| c.compute_aabb().maxs.z).fold(f64::NEG_INFINITY, f64::max) + 0.05;
        let start = Isometry3::from_parts(Translation3::new(pose.x, pose.y, top), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), pose.yaw));
        let down = -Vector3::z();
        let options = ShapeCastOptions { max_time_of_impact: 10.0, target_distance: 0.0005, stop_at_penetration: true, compute_impact_geometry_on_penetration: false };
        let mut toi = f64::INFINITY;
        for (_, c) in self.colliders.iter() {
            if let Ok(Some(hit)) = query::cast_shapes(c.position(), &Vector3::zeros(), c.shape(), &start, &down, &*shape, options) {
                toi = toi.min(hit.time_of_impact);
            }
        }
        let mut p = start;
        p.translation.vector.z -= if toi.is_finite() { toi } else { top - self.ground.sample(pose.x, pose.y) };
        p
    }

    fn add_rover(&mut self, rover: &RobotModel, at: &Isometry3<f64>) -> Body {
        let r = rover.wheel_radius.max(MIN_WHEEL_RADIUS);
        let n = rover.wheel_contacts.len().max(1) as f64;
        let body = self.bodies.insert(RigidBodyBuilder::dynamic().pose(*at).can_sleep(false).build());
        let chassis = self.colliders.insert_with_parent(
            ColliderBuilder::cuboid(0.5 * rover.length, 0.5 * rover.width, 0.5 * CHASSIS_HEIGHT)
                .translation(Vector3::new(0.0, 0.0, rover.ground_clearance + 0.5 * CHASSIS_HEIGHT))
                .mass(rover.mass * (1.0 - WHEEL_MASS_FRACTION))
                .friction(FRICTION)
                .build(),
            body,
            &mut self.bodies,
        );
        let wheels = rover
            .wheel_contacts
            .iter()
            .map(|w| {
                let centre = Vector3::new(w.x, w.y, r);
                let c = self.colliders.insert_with_parent(
                    ColliderBuilder::ball(r)
                        .translation(centre)
                        .mass(rover.mass * WHEEL_MASS_FRACTION / n)
                        .friction(FRICTION)
                        .active_hooks(ActiveHooks::MODIFY_SOLVER_CONTACTS)
                        .build(),
                    body,
                    &mut self.bodies,
                );
                (c, centre)
            })
            .collect();
        Body { body, chassis, wheels, radius: r }
    }

    /// Stands the rover at `pose` while its arm works: lowered level onto
    /// whatever is under it, left [`START_S`] on its wheels under gravity
    /// (its weight on the stones there), then held still (brakes on) as a
    /// fixed body. A stone released beside it meets its chassis and wheels
    /// and cannot settle into the space the robot takes up.
    pub fn stand_rover(&mut self, rover: &RobotModel, pose: &Pose2D) -> Standing {
        let start = self.rover_start(rover, pose);
        let rb = self.add_rover(rover, &start);
        for _ in 0..(START_S / DT).round() as u32 {
            self.step(&());
            self.drop_lost();
        }
        self.bodies[rb.body].set_body_type(RigidBodyType::Fixed, true);
        Standing { body: rb.body }
    }

    /// Takes the standing rover out of the world (it backs away) and lets
    /// the stones settle again: a stone that leaned on it falls. Returns
    /// the simulated settling time, s.
    pub fn take_rover(&mut self, standing: Standing) -> f64 {
        self.bodies.remove(standing.body, &mut self.islands, &mut self.colliders, &mut self.joints, &mut self.multibody, true);
        self.settle()
    }

    /// A stone released by the robot standing at `stood`
    /// ([`World::stand_rover`]): the arm lowers the stone, held with its
    /// mesh frame at `held`, straight down, stopping early where it first
    /// touches something (the rover included), and opens; the world
    /// settles; the rover backs away ([`World::take_rover`]) and the world
    /// settles again. The rest pose and the disturbed stones are those
    /// after both. Also returns the pose of the mesh frame where the
    /// gripper opened.
    pub fn release_from_stand(
        &mut self,
        rover: &RobotModel,
        stood: &Pose2D,
        (handle, mesh, density): (&str, &cairn_core::geom::TriMesh, f64),
        held: &Isometry3<f64>,
    ) -> (Release, Isometry3<f64>) {
        let before = self.positions();
        let standing = self.stand_rover(rover, stood);
        let opened = match World::shape(mesh) {
            Some(shape) => {
                let contact = self.lower_to_contact(&shape, held);
                if contact.translation.vector.z > held.translation.vector.z { contact } else { *held }
            }
            None => *held,
        };
        let first = self.release(handle, mesh, density, &opened);
        let settle_s = first.settle_s + self.take_rover(standing);
        (Release { rest: self.pose(handle), disturbed: self.moved_since(&before, DISTURBED), settle_s }, opened)
    }

    /// Drives `rover` along `path` in the physics; see the module docs.
    /// The rover is taken out of the world afterwards; the stones it moved
    /// stay where it left them.
    pub fn drive(&mut self, rover: &RobotModel, path: &[Pose2D]) -> DriveOutcome {
        let before = self.positions();
        let Some(first) = path.first() else {
            return DriveOutcome {
                arrived: false,
                reason: Some("an empty path".into()),
                final_pose: Pose2D { x: 0.0, y: 0.0, yaw: 0.0 },
                moved_stones: Vec::new(),
                max_pitch: 0.0,
                max_roll: 0.0,
                sim_s: 0.0,
            };
        };
        let start = self.rover_start(rover, first);
        let rb = self.add_rover(rover, &start);
        let (reason, arrived, worst, steps) = self.run_drive(rover, path, &rb);
        let pose = *self.bodies[rb.body].position();
        let final_pose = Pose2D { x: pose.translation.x, y: pose.translation.y, yaw: yaw_of(&pose.rotation) };
        self.bodies.remove(rb.body, &mut self.islands, &mut self.colliders, &mut self.joints, &mut self.multibody, true);
        let settle_s = self.settle();
        let moved_stones = self.moved_since(&before, MOVED);
        DriveOutcome { arrived, reason, final_pose, moved_stones, max_pitch: worst.0, max_roll: worst.1, sim_s: steps as f64 * DT + settle_s }
    }

    /// The drive loop: (why it failed, arrived, worst (pitch, roll), steps).
    fn run_drive(&mut self, rover: &RobotModel, path: &[Pose2D], rb: &Body) -> (Option<String>, bool, (f64, f64), u32) {
        let track = Track::new(path);
        let length = track.length();
        let (x0, y0, x1, y1) = self.ground.bounds();
        let start_steps = (START_S / DT).round() as u32;
        let stop_steps = (STOP_S / DT).round() as u32;
        let max_steps = start_steps + stop_steps + ((length / SPEED + MAX_LAG / SPEED + 2.0) / DT) as u32;
        let mut worst = (0.0f64, 0.0f64);
        let mut segment = 0usize;
        // Per wheel: (horizontal travel, base height) samples.
        let mut tracks: Vec<Vec<(f64, f64)>> = vec![Vec::new(); rb.wheels.len()];
        let mut last_xy: Vec<Option<(f64, f64)>> = vec![None; rb.wheels.len()];
        let mut braking: Option<u32> = None;
        let mut traction = Traction { wheels: HashMap::new() };
        for step in 0..max_steps {
            let pose = *self.bodies[rb.body].position();
            let com = *self.bodies[rb.body].center_of_mass();
            let (x, y) = (pose.translation.x, pose.translation.y);
            let (pitch, roll) = pitch_roll(&pose.rotation);
            worst = (worst.0.max(pitch.abs()), worst.1.max(roll.abs()));
            let here = format!("({x:.3}, {y:.3})");
            if pitch.abs() > rover.max_pitch + 1e-12 {
                return (Some(format!("pitch {:.1} deg exceeds max pitch {:.1} deg at {here}", pitch.to_degrees(), rover.max_pitch.to_degrees())), false, worst, step);
            }
            if roll.abs() > rover.max_roll + 1e-12 {
                return (Some(format!("roll {:.1} deg exceeds max roll {:.1} deg at {here}", roll.to_degrees(), rover.max_roll.to_degrees())), false, worst, step);
            }
            if !(x0..=x1).contains(&x) || !(y0..=y1).contains(&y) {
                return (Some(format!("the rover left the map at {here}")), false, worst, step);
            }
            if let Some((what, at)) = self.chassis_contact(rb) {
                return (Some(format!("the chassis touches {what} at ({:.3}, {:.3}) (ground clearance)", at.x, at.y)), false, worst, step);
            }
            // Wheel steps.
            let up = pose.rotation * Vector3::z();
            for (k, (_, centre)) in rb.wheels.iter().enumerate() {
                let c = pose * Point3::from(*centre);
                let base = c - up * rb.radius;
                let travelled = match last_xy[k] {
                    Some((px, py)) => tracks[k].last().map_or(0.0, |t| t.0) + (base.x - px).hypot(base.y - py),
                    None => 0.0,
                };
                last_xy[k] = Some((base.x, base.y));
                tracks[k].push((travelled, base.z));
                let back = tracks[k].partition_point(|t| t.0 <= travelled - STEP_RUN);
                let lowest = tracks[k][back.saturating_sub(1)..].iter().map(|t| t.1).fold(f64::INFINITY, f64::min);
                if step >= start_steps && base.z - lowest > rover.max_step_height + STEP_TOLERANCE {
                    return (
                        Some(format!(
                            "a wheel faces a {:.1} mm step (over {:.0} mm of its travel) at ({:.3}, {:.3}), more than max step {:.1} mm",
                            (base.z - lowest) * 1e3,
                            STEP_RUN * 1e3,
                            base.x,
                            base.y,
                            rover.max_step_height * 1e3
                        )),
                        false,
                        worst,
                        step,
                    );
                }
            }
            // Progress along the path.
            let (s, off, seg) = track.project(x, y, segment);
            segment = seg;
            if off > MAX_STRAY {
                return (Some(format!("the rover strays {:.1} cm from the path at {here}", off * 1e2)), false, worst, step);
            }
            let driving_t = (step as f64 - start_steps as f64).max(0.0) * DT;
            let expected = (driving_t * SPEED).min(length);
            if braking.is_none() && expected - s > MAX_LAG {
                return (
                    Some(format!("the rover falls {:.1} cm behind (stalled or slipping) at {here}, {:.2} of {:.2} m along the path", (expected - s) * 1e2, s, length)),
                    false,
                    worst,
                    step,
                );
            }
            let ((ex, ey), _) = track.at(length);
            if braking.is_none() && step >= start_steps && s >= length - ARRIVE && (x - ex).hypot(y - ey) <= ARRIVE {
                braking = Some(step);
            }
            if braking.is_some_and(|b| step >= b + stop_steps) {
                let arrived = (x - ex).hypot(y - ey) <= ARRIVE;
                let reason = (!arrived).then(|| format!("the rover slid off the path's end to {here}"));
                return (reason, arrived, worst, step);
            }
            // The command.
            let yaw = yaw_of(&pose.rotation);
            let (v, w) = if step < start_steps || braking.is_some() {
                (0.0, 0.0)
            } else {
                let ((cx, cy), path_yaw) = track.at(s + LOOKAHEAD);
                let (dx, dy) = (cx - x, cy - y);
                if dx.hypot(dy) < 0.005 {
                    // Turning on the spot (or at the end): to the path's yaw.
                    (0.0, (YAW_GAIN * wrap(path_yaw - yaw)).clamp(-MAX_YAW_RATE, MAX_YAW_RATE))
                } else {
                    let bearing = dy.atan2(dx);
                    let reverse = wrap(path_yaw - bearing).cos() < 0.0;
                    let alpha = wrap(bearing - yaw - if reverse { std::f64::consts::PI } else { 0.0 });
                    let v = SPEED * alpha.cos().max(0.0) * if reverse { -1.0 } else { 1.0 };
                    (v, (YAW_GAIN * alpha).clamp(-MAX_YAW_RATE, MAX_YAW_RATE))
                }
            };
            let fwd = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
            traction.wheels.clear();
            for (h, centre) in &rb.wheels {
                let p = pose * Point3::from(*centre);
                let r = p - com;
                let u = fwd * v + Vector3::z().cross(&r) * w;
                // Wheels roll along the heading only; sideways they grip.
                let along = pose.rotation * Vector3::x();
                traction.wheels.insert(*h, along * u.dot(&along));
            }
            self.step(&traction);
            self.drop_lost();
        }
        let p = self.bodies[rb.body].translation();
        (Some(format!("the drive ran out of time at ({:.3}, {:.3})", p.x, p.y)), false, worst, max_steps)
    }

    /// The first contact of the chassis with the terrain or a stone:
    /// (what, where).
    fn chassis_contact(&self, rb: &Body) -> Option<(String, Point3<f64>)> {
        for pair in self.narrow.contact_pairs_with(rb.chassis) {
            let other = if pair.collider1 == rb.chassis { pair.collider2 } else { pair.collider1 };
            if rb.wheels.iter().any(|(h, _)| *h == other) {
                continue;
            }
            for m in &pair.manifolds {
                if let Some(c) = m.data.solver_contacts.iter().find(|c| c.dist < TOUCH) {
                    let what = if other == self.terrain {
                        "the terrain".to_string()
                    } else {
                        self.stones.iter().find(|s| s.collider == other).map_or("something".into(), |s| format!("stone {}", s.handle))
                    };
                    return Some((what, c.point));
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cairn_core::geom::{HeightMap, TriMesh};

    fn straight(x0: f64, x1: f64, y: f64) -> Vec<Pose2D> {
        let n = ((x1 - x0) / 0.01).round() as usize;
        (0..=n).map(|i| Pose2D { x: x0 + (x1 - x0) * i as f64 / n as f64, y, yaw: 0.0 }).collect()
    }

    fn rover() -> RobotModel {
        crate::experiment::sim_rover()
    }

    #[test]
    fn on_flat_ground_it_drives_a_straight_half_metre_and_arrives() {
        let mut w = World::new(HeightMap::flat(100, 50, 0.01, 0.0));
        let path = straight(0.2, 0.7, 0.25);
        let t = std::time::Instant::now();
        let out = w.drive(&rover(), &path);
        eprintln!("flat 0.5 m: {:.2} s wall, {:.1} s simulated", t.elapsed().as_secs_f64(), out.sim_s);
        assert!(out.arrived, "{out:?}");
        let end = path.last().unwrap();
        assert!((out.final_pose.x - end.x).hypot(out.final_pose.y - end.y) < 0.02, "{out:?}");
        assert!(out.max_pitch < 0.02 && out.max_roll < 0.02, "{out:?}");
        // The rover is gone: only the terrain remains.
        assert_eq!(w.colliders.len(), 1);
    }

    #[test]
    fn a_slope_steeper_than_the_pitch_limit_fails_on_pitch() {
        let rover = rover();
        let slope = (rover.max_pitch + 5f64.to_radians()).tan();
        let ground = HeightMap::from_fn(100, 50, 0.01, |x, _| (x - 0.35).max(0.0) * slope);
        let mut w = World::new(ground);
        let out = w.drive(&rover, &straight(0.15, 0.6, 0.25));
        assert!(!out.arrived, "{out:?}");
        assert!(out.reason.as_deref().unwrap().contains("pitch"), "{out:?}");
        assert!(out.max_pitch > rover.max_pitch);
    }

    #[test]
    fn the_same_slope_under_the_limit_is_climbed() {
        // The oracle of the test above: the limit, not the slope's
        // steepness for the friction, stops it.
        let rover = rover();
        let slope = (rover.max_pitch - 5f64.to_radians()).tan();
        let ground = HeightMap::from_fn(100, 50, 0.01, |x, _| (x - 0.35).max(0.0) * slope);
        let mut w = World::new(ground);
        let out = w.drive(&rover, &straight(0.15, 0.6, 0.25));
        assert!(out.arrived, "{out:?}");
        assert!(out.max_pitch > rover.max_pitch - 7f64.to_radians() && out.max_pitch <= rover.max_pitch, "{out:?}");
    }

    #[test]
    fn the_rover_presses_on_the_stones_under_its_wheels() {
        let rover = rover();
        // A 2 degree slope down towards -x, so a loose stone pushed by a
        // wheel's traction keeps going.
        let ground = HeightMap::from_fn(100, 50, 0.01, |x, _| 0.035 * x);
        let mut w = World::new(ground.clone());
        let mesh = TriMesh::cuboid(0.015, 0.015, 0.004);
        let y = 0.25;
        let wheel_y = y + rover.wheel_contacts[0].y;
        for (h, sy) in [("under", wheel_y), ("beside", wheel_y + 0.10)] {
            let held = Isometry3::translation(0.45, sy, ground.sample(0.45, sy) + 0.02);
            let shape = World::shape(&mesh).unwrap();
            let p = w.lower_to_contact(&shape, &held);
            w.release(h, &mesh, 2300.0, &p);
        }
        let before = [w.pose("under").unwrap(), w.pose("beside").unwrap()];
        let out = w.drive(&rover, &straight(0.2, 0.7, y));
        let moved = |h: &str, b: &Isometry3<f64>| (w.pose(h).unwrap().translation.vector - b.translation.vector).norm();
        let (under, beside) = (moved("under", &before[0]), moved("beside", &before[1]));
        assert!(under > 0.005 && beside < 0.001, "under {under}, beside {beside}: {out:?}");
        assert_eq!(out.moved_stones, ["under".to_string()], "{out:?}");
    }

    #[test]
    fn a_block_higher_than_the_clearance_between_the_wheels_hits_the_chassis() {
        let rover = rover();
        let h = rover.ground_clearance + 0.01;
        let ground = HeightMap::from_fn(100, 50, 0.01, |x, y| if (0.40..0.45).contains(&x) && (y - 0.25).abs() < 0.02 { h } else { 0.0 });
        let mut w = World::new(ground);
        let out = w.drive(&rover, &straight(0.2, 0.7, 0.25));
        assert!(!out.arrived, "{out:?}");
        assert!(out.reason.as_deref().unwrap().contains("chassis"), "{out:?}");
        // The oracle: lower than the clearance, it passes between the wheels.
        let low = rover.ground_clearance - 0.01;
        let ground = HeightMap::from_fn(100, 50, 0.01, |x, y| if (0.40..0.45).contains(&x) && (y - 0.25).abs() < 0.02 { low } else { 0.0 });
        let out = World::new(ground).drive(&rover, &straight(0.2, 0.7, 0.25));
        assert!(out.arrived, "{out:?}");
    }

    /// The standing rover is a body: a stone lowered towards a target
    /// inside its chassis stops on the chassis top (the oracle: the same
    /// lowering without the rover reaches the ground), and falls to the ground inside the
    /// footprint once the rover backs away. A stone released beyond its
    /// front does not touch it and rests where it was released.
    #[test]
    fn a_stone_released_over_the_standing_rover_meets_it_and_falls_when_it_backs_away() {
        let rover = rover();
        let ground = HeightMap::flat(100, 50, 0.01, 0.0);
        let mesh = TriMesh::cuboid(0.015, 0.015, 0.01);
        let stood = Pose2D { x: 0.3, y: 0.25, yaw: 0.0 };
        // The target: 1.5 cm below the chassis top, inside the chassis
        // (the arm starts 3 cm above its target, above the chassis).
        let top = rover.ground_clearance + CHASSIS_HEIGHT + 0.01;
        let held = Isometry3::translation(0.3, 0.25, top - 0.015);
        let shape = World::shape(&mesh).unwrap();
        assert!(World::new(ground.clone()).lower_to_contact(&shape, &held).translation.z < 0.0115);
        let mut w = World::new(ground.clone());
        let (r, opened) = w.release_from_stand(&rover, &stood, ("on-top", &mesh, 2300.0), &held);
        assert!((opened.translation.z - top).abs() < 2e-3, "opened at {opened:?}, chassis top {top}");
        let rest = r.rest.unwrap();
        assert!(rest.translation.z < 0.02 && (rest.translation.x - 0.3).abs() < 0.05, "on the ground: {rest:?}");
        assert_eq!(w.colliders.len(), 2, "the terrain and the stone: the rover is gone");
        // Beyond the front (the footprint ends 12 cm ahead of the centre).
        let mut w = World::new(ground);
        let ahead = Isometry3::translation(0.3 + 0.12 + 0.05, 0.25, 0.0105);
        let (r, opened) = w.release_from_stand(&rover, &stood, ("ahead", &mesh, 2300.0), &ahead);
        assert!((opened.translation.vector - ahead.translation.vector).norm() < 1e-3, "{opened:?}");
        assert!((r.rest.unwrap().translation.vector - ahead.translation.vector).norm() < 2e-3, "{r:?}");
    }

    #[test]
    fn a_terrain_step_over_the_limit_stops_a_wheel() {
        let rover = rover();
        let ground = HeightMap::from_fn(100, 50, 0.01, |x, _| if x >= 0.45 { 0.05 } else { 0.0 });
        let out = World::new(ground).drive(&rover, &straight(0.2, 0.7, 0.25));
        assert!(!out.arrived, "{out:?}");
        let why = out.reason.unwrap();
        assert!(why.contains("step") || why.contains("chassis") || why.contains("behind"), "{why}");
    }
}
