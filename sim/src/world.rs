//! The true world: the terrain and every placed stone in one rapier world.
//!
//! The physics is finer than the planner's: a step of 10 ms (the planner's
//! is 90 ms), 8 solver iterations, 2 mm of contact prediction, and every
//! placed stone stays a dynamic body, so a stone dropped onto the pile can
//! push the ones already there (and they settle again). A stone that falls
//! off the map is taken out. Stones meet rolling resistance, a 1 mm lever
//! ([`ROLLING_RESISTANCE`], `cairn_core::physics::sim::resist_rolling`):
//! the meshes are smoother and rounder than broken stone, which without it
//! rolls on where a real one catches (docs/ALGORITHMS.md, "Rolling
//! resistance").
//!
//! - [`bodies`]: [`World`] itself: the terrain, the stones as dynamic
//!   bodies, releases, settling, the rasterised surface.
//! - [`shape`]: each stone collides as its real mesh: a convex
//!   decomposition where the mesh is concave, its hull where it is nearly
//!   convex; its mass properties are the mesh's own.
//! - [`rover`]: [`World::drive`], the rover as a rigid body that drives on
//!   the true pile, its weight on the stones.
//! - [`camera`]: [`World::camera_scan`], the structure rescanned from a
//!   depth camera, cells hidden behind stones keeping what was last known.

pub mod bodies;
pub mod camera;
pub mod rover;
pub mod shape;

pub use bodies::{CALM_STEPS, DT, FRICTION, GRAVITY, MAX_SETTLE_S, REST_ANGULAR, REST_LINEAR, ROLLING_RESISTANCE, Release, World};
pub use camera::{Camera, CameraScan, camera_for};
pub use rover::{DriveOutcome, Standing};
