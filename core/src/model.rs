//! Domain types of a site, shared by the planner core and the service: the
//! robot, planar poses, and the paper's constants. The planner parameters
//! are in [`crate::params`].
//!
//! Plain data: no tokio, no SQL, no protobuf.

use nalgebra::Vector2;


/// A planar robot pose: position on the ground plane (m) and heading (rad,
/// counter-clockwise from +x).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose2D {
    /// m.
    pub x: f64,
    /// m.
    pub y: f64,
    /// rad.
    pub yaw: f64,
}

/// The arm on the robot (filter level 1).
#[derive(Debug, Clone, PartialEq)]
pub struct ArmModel {
    /// Arm base in the robot frame (x forward, y left, z up from the ground
    /// under the robot's centre), m.
    pub mount: [f64; 3],
    /// Horizontal reach ring around the mount, m.
    pub min_reach: f64,
    /// m.
    pub max_reach: f64,
    /// Deposition height range relative to the ground under the robot, m.
    pub min_height: f64,
    /// m.
    pub max_height: f64,
    /// The heaviest stone the arm can carry, kg.
    pub max_payload: f64,
}

impl Default for ArmModel {
    /// A small arm like the paper's: 0.2 kg safe payload (IV-A).
    fn default() -> Self {
        Self { mount: [0.10, 0.0, 0.12], min_reach: 0.08, max_reach: 0.35, min_height: -0.10, max_height: 0.30, max_payload: 0.2 }
    }
}

/// What the gripper's wrist can do to the orientation of the stone it
/// holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Wrist {
    /// Only turn it about the vertical: the paper's robot grasps a stone
    /// from above with a two-finger gripper, so the stone keeps the
    /// orientation it had when it was picked up (its registered frame),
    /// turned about the vertical.
    #[default]
    YawOnly,
    /// Any orientation (a 6-DOF arm that can regrasp).
    Free,
}

/// The robot that builds and climbs the ramp.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotModel {
    /// Footprint length (along x), m.
    pub length: f64,
    /// Footprint width (along y), m.
    pub width: f64,
    /// Wheel contact points in the robot frame, m.
    pub wheel_contacts: Vec<Vector2<f64>>,
    /// No part of the body may come closer than this to the terrain, m.
    pub ground_clearance: f64,
    /// rad.
    pub max_pitch: f64,
    /// rad.
    pub max_roll: f64,
    /// The largest step a wheel can climb between neighbouring cells, m.
    pub max_step_height: f64,
    /// kg.
    pub mass: f64,
    /// Navigable ramp slope (rise over run) for MARS.
    pub max_slope: f64,
    /// The arm.
    pub arm: ArmModel,
    /// Wheel radius, m; 0 for point contacts (see [`crate::nav::wheel_surface`]).
    pub wheel_radius: f64,
    /// The gripper's wrist: which orientations a release can have.
    pub wrist: Wrist,
}

impl Default for RobotModel {
    /// A small four-wheeled rover sized for the paper's 13 cm targets: a
    /// 24 x 16 cm body, 2.5 cm clearance, 20 deg pitch, 15 deg roll, 2 cm
    /// steps; MARS slope tan(20 deg).
    fn default() -> Self {
        let max_pitch = 20f64.to_radians();
        Self {
            length: 0.24,
            width: 0.16,
            wheel_contacts: vec![
                Vector2::new(0.09, 0.07),
                Vector2::new(0.09, -0.07),
                Vector2::new(-0.09, 0.07),
                Vector2::new(-0.09, -0.07),
            ],
            ground_clearance: 0.025,
            max_pitch,
            max_roll: 15f64.to_radians(),
            max_step_height: 0.02,
            mass: 2.0,
            max_slope: max_pitch.tan(),
            arm: ArmModel::default(),
            wheel_radius: 0.0,
            wrist: Wrist::YawOnly,
        }
    }
}

impl RobotModel {
    /// Half the footprint's width: the corridor is this plus a margin.
    pub fn half_width(&self) -> f64 {
        self.width * 0.5
    }

    /// The robot planned for on a map whose heights may be off by up to
    /// `margin` metres: terrain that may be `margin` higher than mapped
    /// must stay under the body, so the clearance it keeps is `margin`
    /// less, and it climbs steps `margin` lower (neither below zero).
    /// Pitch and roll are unchanged. A negative or NaN margin counts as
    /// none.
    pub fn with_height_margin(&self, margin: f64) -> Self {
        let m = if margin > 0.0 { margin } else { 0.0 };
        Self { ground_clearance: (self.ground_clearance - m).max(0.0), max_step_height: (self.max_step_height - m).max(0.0), ..self.clone() }
    }

    /// The robot planned for with its footprint `margin` metres wider on
    /// every side: the body must clear the terrain that far beyond its
    /// edges, so it keeps that distance from anything it could not pass
    /// over. The wheels stay where they are. A negative or NaN margin
    /// counts as none.
    pub fn with_footprint_margin(&self, margin: f64) -> Self {
        let m = if margin > 0.0 { margin } else { 0.0 };
        Self { length: self.length + 2.0 * m, width: self.width + 2.0 * m, ..self.clone() }
    }
}

/// The paper's mean stone: 3.628 x 2.764 x 3.1 cm (length, width, height;
/// III-A), m.
pub const PAPER_MEAN_STONE_EXTENTS: [f64; 3] = [0.03628, 0.02764, 0.031];

/// The paper's mean stone as an ellipsoid: pi/6 * L * W * H, m^3. Used for
/// the stone lower bound before a site has stones.
pub const PAPER_MEAN_STONE_VOLUME: f64 =
    std::f64::consts::PI / 6.0 * PAPER_MEAN_STONE_EXTENTS[0] * PAPER_MEAN_STONE_EXTENTS[1] * PAPER_MEAN_STONE_EXTENTS[2];

/// Default stone density, kg/m^3 (dolomite, paper IV-A).
pub const DEFAULT_DENSITY: f64 = 2300.0;
