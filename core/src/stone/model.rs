//! The stone types: a partial scan, the collision kind, and the model a
//! registration produces.

use super::morphology::Morphology;
use crate::geom::{MassProperties, TriMesh};
use nalgebra::{Point3, Vector3};

/// A partial scan of a stone lying on the ground.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// Points on the visible surface, m.
    pub points: Vec<Point3<f64>>,
    /// The ground plane { p : normal . p = offset }, normal pointing up
    /// into the free space (need not be unit length).
    pub ground: (Vector3<f64>, f64),
    /// Where the sensor was, if known: normals face it and the noise model
    /// acts along its rays.
    pub sensor_origin: Option<Point3<f64>>,
    /// Range noise sigma, m (the API's default is 0.001).
    pub noise_sigma: f64,
}

/// The collision shape a stone's concavity calls for. The planner
/// simulates each mesh sample as it when `search.compound_parts` >= 2
/// (`search::StoneShapes::body`, `physics::compound`), else as its hull.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CollisionKind {
    /// One convex hull.
    ConvexHull,
    /// A VHACD convex decomposition, for markedly concave stones (see
    /// [`super::reconstruct::CONCAVITY_THRESHOLD`]).
    ConvexDecomposition,
}

/// A registered stone: its seed mesh, its shape samples and what the
/// planner needs to simulate them.
#[derive(Debug, Clone)]
pub struct StoneModel {
    /// The seed mesh, body frame.
    pub seed_mesh: TriMesh,
    /// Mesh samples M_o ~ psi_obj_shape, body frame, each closed and of at
    /// most `max_faces` faces. From a full mesh: the simplified mesh.
    pub samples: Vec<TriMesh>,
    /// Mass properties of the seed mesh: `center_of_mass` in the input
    /// coordinates, inertia about it in the input axes.
    pub props: MassProperties,
    /// Axis-aligned extents of the seed mesh in the body frame, m.
    pub extents: Vector3<f64>,
    /// How the stone is simulated.
    pub collision: CollisionKind,
    /// Concavity of the seed mesh, 1 - V / V_hull.
    pub concavity: f64,
    /// True when a reconstruction (the seed or a sample) fell back to the
    /// convex hull; `notes` says which and why.
    pub hull_fallback: bool,
    /// Human-readable notes on the reconstruction.
    pub notes: Vec<String>,
    /// Shape descriptors of the seed mesh, seen along the ground normal.
    pub morphology: Morphology,
}
