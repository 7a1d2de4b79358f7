//! Navigability (DESIGN.md "Navigability"): whether the robot can stand at a
//! planar pose on a height map ([`pose_check`]), and whether it can drive
//! from its start to any pose over the target area ([`find_path`]), on an
//! (x, y, yaw) lattice with A*.
//!
//! The same pose check serves the planner (filter level 1: where the robot
//! can stand to place a stone) and the simulated world (whether the robot
//! drives up). Plain functions: no tokio, no SQL.

pub mod path;
pub mod pose;
pub mod reach;
pub mod wheel;

pub use path::{NavOptions, NavResult, angle_diff, find_path, wheel_step};
pub use pose::{PoseCheck, PoseChecker, PoseFailure, pose_check};
pub use reach::{ReachMap, Reached};
pub use wheel::{nav_surface, wheel_surface};

#[cfg(test)]
mod tests;
