//! Domain types of a site, shared by the planner core and the service: the
//! robot, planar poses, the target area, and the planner parameters with
//! their documented defaults.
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
        }
    }
}

impl RobotModel {
    /// Half the footprint's width: the corridor is this plus a margin.
    pub fn half_width(&self) -> f64 {
        self.width * 0.5
    }
}

/// Valid Pose Search parameters (paper Algorithm 1, IV-A).
#[derive(Debug, Clone, PartialEq)]
pub struct SearchParams {
    /// c_sim_time, s.
    pub sim_time_step: f64,
    /// c_iters: most steps per candidate.
    pub sim_iters: u32,
    /// c_max_faces.
    pub max_faces: u32,
    /// c_pose_inits.
    pub pose_inits: u32,
    /// c_mesh_samples.
    pub mesh_samples: u32,
    /// Terrain sample spacing, m.
    pub point_stride: f64,
    /// Initial offset along the normal, m.
    pub init_offset: f64,
    /// Solver iterations per step.
    pub solver_iterations: u32,
    /// Settled below this linear speed, m/s ...
    pub settle_linear_speed: f64,
    /// ... and this angular speed, rad/s ...
    pub settle_angular_speed: f64,
    /// ... for this many consecutive steps.
    pub settle_steps: u32,
    /// Coulomb friction coefficient.
    pub friction: f64,
    /// Restitution.
    pub restitution: f64,
    /// Angular damping, 1/s: stands in for rolling resistance.
    pub angular_damping: f64,
    /// Linear damping, 1/s.
    pub linear_damping: f64,
    /// Threads of the planner pool for one request; 0 means all.
    pub threads: u32,
}

impl Default for SearchParams {
    /// The paper's fast setting (0.09 s, 300 iterations, 250 faces), three
    /// pose inits and one mesh sample (IV-A); 16 solver iterations, which
    /// settle a stone in about 8 steps at dt = 0.09 s.
    fn default() -> Self {
        Self {
            sim_time_step: 0.09,
            sim_iters: 300,
            max_faces: 250,
            pose_inits: 3,
            mesh_samples: 1,
            point_stride: 0.01,
            init_offset: 0.02,
            solver_iterations: 16,
            settle_linear_speed: 0.005,
            settle_angular_speed: 0.05,
            settle_steps: 3,
            friction: 0.8,
            restitution: 0.0,
            angular_damping: 2.0,
            linear_damping: 0.1,
            threads: 0,
        }
    }
}

/// Hierarchical filtering parameters (paper II-C).
#[derive(Debug, Clone, PartialEq)]
pub struct FilterParams {
    /// Share kept by level 1 (kinematics), (0, 1].
    pub keep_kinematics: f64,
    /// Level 2 (distance to target).
    pub keep_distance: f64,
    /// Level 3 (stone functionality).
    pub keep_functionality: f64,
    /// Level 4 (MARS proximity).
    pub keep_mars: f64,
    /// c_size_thres, kg.
    pub size_threshold: f64,
    /// c_dyn_samples.
    pub dyn_samples: u32,
    /// Level-5 validity tolerance, m.
    pub dyn_tolerance: f64,
}

impl Default for FilterParams {
    /// c_size_thres = 100 g, half the arm's 200 g payload (IV-A).
    fn default() -> Self {
        Self {
            keep_kinematics: 1.0,
            keep_distance: 0.5,
            keep_functionality: 0.5,
            keep_mars: 0.5,
            size_threshold: 0.1,
            dyn_samples: 8,
            dyn_tolerance: 0.01,
        }
    }
}

/// MARS and target selection parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct MarsParams {
    /// Added to the robot's half-width for the corridor, m.
    pub corridor_margin: f64,
    /// Share of a ramp's volume stones fill.
    pub packing_density: f64,
    /// Mean stone volume for the lower bound, m^3; `None`: from the site's
    /// stones, or the paper's mean stone.
    pub mean_stone_volume: Option<f64>,
    /// Gap below this counts as none, m.
    pub gap_tolerance: f64,
    /// A valid pose's highest point may rise this far above u, m.
    pub rise_tolerance: f64,
}

impl Default for MarsParams {
    /// Packing density 0.6: random packings of irregular convex grains fill
    /// about 0.55-0.65 of space.
    fn default() -> Self {
        Self { corridor_margin: 0.02, packing_density: 0.6, mean_stone_volume: None, gap_tolerance: 0.002, rise_tolerance: 0.001 }
    }
}

/// The robot's release error.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacementNoise {
    /// Horizontal position sigma, m.
    pub position_sigma: f64,
    /// Height sigma, m.
    pub height_sigma: f64,
    /// Orientation sigma, rad.
    pub orientation_sigma: f64,
}

impl Default for PlacementNoise {
    fn default() -> Self {
        Self { position_sigma: 0.003, height_sigma: 0.002, orientation_sigma: 0.05 }
    }
}

/// Every planner parameter, resolved.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Params {
    /// Valid Pose Search.
    pub search: SearchParams,
    /// Hierarchical filtering.
    pub filter: FilterParams,
    /// MARS.
    pub mars: MarsParams,
    /// Placement noise.
    pub noise: PlacementNoise,
}

/// The paper's mean stone (3.628 x 2.764 x 3.1 cm, III-A) as an ellipsoid:
/// pi/6 * L * W * H, m^3. Used for the stone lower bound before a site has
/// stones.
pub const PAPER_MEAN_STONE_VOLUME: f64 = std::f64::consts::PI / 6.0 * 0.03628 * 0.02764 * 0.031;

/// Default stone density, kg/m^3 (dolomite, paper IV-A).
pub const DEFAULT_DENSITY: f64 = 2300.0;
