//! The candidate types Valid Pose Search produces and the filters refine:
//! the stone as simulated, a valid pose, a ranked pose, and the search's
//! counts (mirroring `proto/cairn/v1/plan.proto`). A leaf of the search
//! (it imports only geometry, physics and the stone model), so that the
//! search, the filters and the plan all import it and not each other.

use nalgebra::{Isometry3, Matrix3, UnitQuaternion, Vector3};

use crate::geom::mesh::TriMesh;
use crate::physics::sim::StoneBody;
use crate::stone::model::CollisionKind;
use crate::model::Pose2D;

/// A stone as the planner simulates it.
#[derive(Debug, Clone)]
pub struct StoneShapes {
    /// Mesh samples M_o of psi_obj_shape, body frame, centre of mass at the
    /// origin; at least one.
    pub samples: Vec<TriMesh>,
    /// kg.
    pub mass: f64,
    /// Inertia about the centre of mass, body frame, kg m^2.
    pub inertia: Matrix3<f64>,
    /// How each sample is simulated: its convex hull, or (a concave stone)
    /// a compound of convex parts ([`Self::body`]).
    pub collision: CollisionKind,
}

impl StoneShapes {
    /// A stone of one mesh sample, `mesh` of uniform `density` (kg/m^3)
    /// moved into its body frame (centre of mass at the origin), simulated
    /// as `collision` says.
    pub fn solid(mesh: &TriMesh, density: f64, collision: CollisionKind) -> Self {
        let mp = mesh.mass_properties(density);
        Self { samples: vec![mesh.translated(-mp.center_of_mass.coords)], mass: mp.mass, inertia: mp.inertia, collision }
    }

    /// Sample `sample` as the planner simulates it: a compound of convex
    /// parts (`compound_parts` asked for) when the stone is registered as
    /// concave (`search.compound_parts`; [`StoneBody::compound`]), its
    /// convex hull otherwise. `None` for a missing sample or a degenerate
    /// hull.
    pub fn body(&self, sample: usize, compound_parts: u32) -> Option<StoneBody> {
        let mesh = self.samples.get(sample)?;
        match self.collision {
            CollisionKind::ConvexDecomposition => StoneBody::compound(mesh, compound_parts, self.mass, self.inertia),
            CollisionKind::ConvexHull => StoneBody::from_mesh(mesh, self.mass, self.inertia),
        }
    }

    /// Every sample's [`Self::body`].
    pub fn bodies(&self, compound_parts: u32) -> Option<Vec<StoneBody>> {
        (0..self.samples.len()).map(|s| self.body(s, compound_parts)).collect()
    }
}

/// A valid pose found by the search, with what the filters add to it.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidPose {
    /// Candidate index `(point * inits + init) * mesh_samples + sample`:
    /// the final tie-break everywhere.
    pub index: u32,
    /// Terrain sample point t (x, y), m.
    pub sample_point: (f64, f64),
    /// Index of t among the sample points.
    pub point_index: u32,
    /// Pose init index.
    pub init_index: u32,
    /// Mesh sample index into `StoneShapes::samples`.
    pub mesh_sample: u32,
    /// Settled (predicted rest) position of the centre of mass, m.
    pub position: Vector3<f64>,
    /// Settled orientation.
    pub rotation: UnitQuaternion<f64>,
    /// Least clearance between the hull and u, m.
    pub mars_clearance: f64,
    /// Horizontal distance to t*, m (level 2).
    pub distance_to_target: f64,
    /// Horizontal distance to the centre line, m (level 3).
    pub distance_to_centerline: f64,
    /// Release position of the centre of mass: where the gripper opens
    /// (Algorithm 1's pose after the push to contact, before settling), m.
    pub release_position: Vector3<f64>,
    /// Release orientation: the held orientation (the registered frame)
    /// turned as the wrist allows.
    pub release_rotation: UnitQuaternion<f64>,
    /// Where the robot stands to place it, and the drive there (level 1).
    pub stand: Option<Stand>,
}

/// A stand pose the robot can drive to from where it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stand {
    /// The pose, m and rad.
    pub pose: Pose2D,
    /// Metres driven to get there from the robot's pose.
    pub drive_length: f64,
}

/// Why a `filter::StandFn` has no stand pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum NoStand {
    /// The robot cannot drive to (near) the pose from where it is.
    Unreached,
    /// It can, but some pose of the drive has its footprint over the disc.
    OverStone,
}

impl ValidPose {
    /// A settled pose from candidate `index` = (point, init, mesh sample),
    /// with its sample point, release pose, rest pose and clearance under
    /// u; the filter fields start empty.
    pub fn settled(
        index: u32,
        (point_index, init_index, mesh_sample): (u32, u32, u32),
        sample_point: (f64, f64),
        release: &Isometry3<f64>,
        pose: &Isometry3<f64>,
        mars_clearance: f64,
    ) -> Self {
        Self {
            index,
            sample_point,
            point_index,
            init_index,
            mesh_sample,
            position: pose.translation.vector,
            rotation: pose.rotation,
            mars_clearance,
            distance_to_target: 0.0,
            distance_to_centerline: 0.0,
            release_position: release.translation.vector,
            release_rotation: release.rotation,
            stand: None,
        }
    }
}

/// A ranked deposition pose (proto `RankedPose`).
#[derive(Debug, Clone, PartialEq)]
pub struct RankedPose {
    /// 1 is best.
    pub rank: u32,
    /// The pose found by the search and its filter data.
    pub pose: ValidPose,
    /// L2 norm of the mean level-5 placement error, m.
    pub score: f64,
    /// Level 5's estimate of the chance that the release succeeds:
    /// [`success_estimate`] of `valid_samples` of `samples` (1 when level 5
    /// is off).
    pub success_probability: f64,
    /// Level-5 samples that stayed valid.
    pub valid_samples: u32,
    /// Level-5 samples simulated (`filter.dyn_samples`; 0 when level 5 is
    /// off).
    pub samples: u32,
    /// Mean level-5 placement error (settled noisy minus nominal), m.
    pub mean_error: Vector3<f64>,
    /// Mean level-5 rotation error, rad.
    pub mean_rotation_error: f64,
    /// The lattice poses of the drive from the robot's pose to the stand
    /// pose (filled by the deposition plan; empty otherwise).
    pub drive_path: Vec<Pose2D>,
}

impl RankedPose {
    /// False when level 5 simulated this pose and no sample stayed valid:
    /// such a pose is dropped.
    pub fn has_valid_sample(&self) -> bool {
        self.samples == 0 || self.valid_samples > 0
    }
}

/// The success probability of a pose of which `valid` of `samples` noisy
/// releases stayed valid: the posterior mean (valid + 1) / (samples + 2)
/// under a uniform prior on the pose's true success rate (Laplace's rule
/// of succession). The raw share valid / samples claims certainty from a
/// handful of samples: 4 of 4 is not a sure success, and the pose a plan
/// chooses is the best of many such shares, so the raw share of the
/// chosen pose is biased upwards (docs/ALGORITHMS.md, "Level 5's success
/// probability"). 1 when nothing was simulated (level 5 off).
pub fn success_estimate(valid: u32, samples: u32) -> f64 {
    if samples == 0 {
        return 1.0;
    }
    (f64::from(valid.min(samples)) + 1.0) / (f64::from(samples) + 2.0)
}

/// How far one candidate of a plan got (proto `CandidateStage`): the
/// search's rejection, or for a valid pose the filter level that dropped
/// it, or ranked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum CandidateStage {
    NoContact,
    OffMap,
    FellThrough,
    LeftPatch,
    Unsettled,
    OutsideCorridor,
    AboveMars,
    /// Otherwise valid, but it moved a placed stone.
    MovedStone,
    /// Valid, dropped before level 1: its stone falls more than
    /// `filter.max_settle_drop` from the release to its rest.
    SettleDrop,
    /// Valid, dropped by filter level 1..=5 (5: no level-5 sample stayed
    /// valid, or cut by `max_results`).
    Filtered(u8),
    /// Valid and returned with this rank.
    Ranked(u32),
    /// Ranked, then dropped by the deposition plan: its stone at rest
    /// would cut the arm off from more than `filter.max_reach_loss` of the
    /// gap (`planner::access`).
    CutOffReach,
}

/// One candidate of a plan, for looking at the search (proto `Candidate`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CandidateRecord {
    /// The terrain sample point t it started from, m.
    pub sample_point: Vector3<f64>,
    /// Pose init index.
    pub init_index: u32,
    /// Mesh sample index.
    pub mesh_sample: u32,
    /// Where it got to.
    pub stage: CandidateStage,
    /// Physics steps it took.
    pub steps: u32,
    /// Its predicted rest position (centre of mass), m: for valid
    /// candidates only (the search keeps no pose for the rejected ones,
    /// even those that settled outside the corridor or above u).
    pub rest_position: Option<Vector3<f64>>,
}

/// Valid Pose Search counts (proto `SearchCounts`). Rejections are
/// exclusive, checked in the order no contact, off map, fell through,
/// left its patch, unsettled, outside corridor, above u, moved a placed
/// stone; `settled` = valid + outside corridor + above u + moved a stone
/// (at rest on the terrain).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[allow(missing_docs)]
pub struct SearchCounts {
    pub sample_points: u32,
    pub candidates: u32,
    pub settled: u32,
    pub valid: u32,
    pub rejected_above_mars: u32,
    pub rejected_outside_corridor: u32,
    pub rejected_off_map: u32,
    pub rejected_unsettled: u32,
    pub rejected_fell_through: u32,
    pub rejected_no_contact: u32,
    pub rejected_left_patch: u32,
    /// Otherwise valid, but moved a placed stone further than
    /// `search.placed_move_tolerance` (0 while placed stones are part of
    /// the map).
    pub rejected_moved_stone: u32,
    /// Total physics steps.
    pub physics_steps: u64,
}
