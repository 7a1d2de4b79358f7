//! Why a stone cannot be registered, and the limits that decide it.

use crate::geom::MeshError;

/// Limits on what a stone registration accepts.
///
/// They keep one registration to well under a second and refuse data that
/// cannot be a stone this robot handles.
pub mod limits {
    /// Fewest points in a scan: a closed surface through fewer than 10
    /// noisy points says nothing about the stone's shape.
    pub const MIN_POINTS: usize = 10;
    /// Most points in a scan. The paper's scans hold fewer than 100; a
    /// denser sensor is welcome up to this many, beyond which normal
    /// estimation and surface reconstruction stop being interactive.
    pub const MAX_POINTS: usize = 5_000;
    /// Most triangles in a registered mesh (a full scan or CAD model).
    pub const MAX_MESH_TRIANGLES: usize = 200_000;
    /// Longest bounding-box edge of a stone, m. The arm carries 0.2 kg, a
    /// 6 cm stone at 2300 kg/m^3; 0.3 m leaves room for light materials
    /// and refuses clouds that hold the ground or another object.
    pub const MAX_STONE_SIZE_M: f64 = 0.3;
    /// Smallest stone, m: below 1 mm the data are noise, not a stone.
    pub const MIN_STONE_SIZE_M: f64 = 1e-3;
    /// How far below the ground plane a point may lie, m: five times the
    /// default 1 mm range noise. Points within it are clamped onto the
    /// ground; points further down mean a wrong ground plane.
    pub const BELOW_GROUND_TOLERANCE_M: f64 = 0.005;
    /// Largest sensor range-noise sigma, m.
    pub const MAX_NOISE_SIGMA_M: f64 = 0.01;
    /// Most Monte Carlo mesh samples per stone.
    pub const MAX_MESH_SAMPLES: usize = 64;
    /// Fewest faces a simplified mesh may be asked for (a tetrahedron).
    pub const MIN_MAX_FACES: usize = 4;
    /// A cloud whose thickness (smallest principal standard deviation) is
    /// below this share of its largest one is coplanar; the same test on
    /// the middle one finds collinear clouds.
    pub const FLATNESS_RATIO: f64 = 1e-3;
}

/// Why a stone cannot be registered: the offending field as the gRPC API
/// spells it ([`StoneError::field`]) and what is wrong with it
/// ([`StoneError::problem`]); displayed as `field: problem`.
#[derive(Debug, Clone, PartialEq)]
pub enum StoneError {
    /// Fewer than [`limits::MIN_POINTS`] points.
    TooFewPoints {
        /// Points given.
        count: usize,
        /// The limit.
        min: usize,
    },
    /// More than [`limits::MAX_POINTS`] points.
    TooManyPoints {
        /// Points given.
        count: usize,
        /// The limit.
        max: usize,
    },
    /// A coordinate is NaN or infinite.
    NonFinitePoint {
        /// The point.
        index: usize,
    },
    /// All points lie on one line.
    Collinear,
    /// All points lie in one plane.
    Coplanar,
    /// A point lies below the ground beyond the tolerance.
    BelowGround {
        /// The point.
        index: usize,
        /// How far below, m.
        depth: f64,
        /// [`limits::BELOW_GROUND_TOLERANCE_M`].
        tolerance: f64,
    },
    /// The stone is longer than [`limits::MAX_STONE_SIZE_M`] or smaller
    /// than [`limits::MIN_STONE_SIZE_M`].
    BadSize {
        /// `scan.points` or `mesh`.
        field: &'static str,
        /// Longest bounding-box edge, m.
        size: f64,
        /// The lower limit.
        min: f64,
        /// The upper limit.
        max: f64,
    },
    /// The ground plane's normal is zero or not finite, or its offset is
    /// not finite.
    BadGround,
    /// The sensor origin is not finite.
    BadSensorOrigin,
    /// The noise sigma is negative, not finite or over the limit.
    BadNoiseSigma(f64),
    /// The density is not a positive finite number.
    BadDensity(f64),
    /// Too many or zero mesh samples.
    BadMeshSamples(usize),
    /// Too few faces allowed.
    BadMaxFaces(usize),
    /// The registered mesh is not a closed solid.
    Mesh(MeshError),
    /// The registered mesh has more than [`limits::MAX_MESH_TRIANGLES`].
    TooManyTriangles {
        /// Triangles given.
        count: usize,
        /// The limit.
        max: usize,
    },
    /// A mesh file could not be read.
    File(String),
    /// No closed surface could be made, not even a convex hull.
    Reconstruction {
        /// `scan.points` or `mesh`.
        field: &'static str,
        /// What failed.
        reason: String,
    },
}

impl StoneError {
    /// The API field at fault, for INVALID_ARGUMENT details.
    pub fn field(&self) -> &'static str {
        match self {
            StoneError::TooFewPoints { .. }
            | StoneError::TooManyPoints { .. }
            | StoneError::NonFinitePoint { .. }
            | StoneError::Collinear
            | StoneError::Coplanar
            | StoneError::BelowGround { .. } => "scan.points",
            StoneError::BadSize { field, .. } | StoneError::Reconstruction { field, .. } => field,
            StoneError::BadGround => "scan.ground",
            StoneError::BadSensorOrigin => "scan.sensor_origin",
            StoneError::BadNoiseSigma(_) => "scan.noise_sigma",
            StoneError::BadDensity(_) => "density",
            StoneError::BadMeshSamples(_) => "mesh_samples",
            StoneError::BadMaxFaces(_) => "max_faces",
            StoneError::Mesh(_) | StoneError::TooManyTriangles { .. } => "mesh",
            StoneError::File(_) => "mesh_file",
        }
    }
}

impl StoneError {
    /// What is wrong with [`StoneError::field`], e.g. "3 points, at least
    /// 10 are needed".
    pub fn problem(&self) -> String {
        match self {
            StoneError::TooFewPoints { count, min } => format!("{count} points, at least {min} are needed"),
            StoneError::TooManyPoints { count, max } => format!("{count} points, at most {max} are accepted"),
            StoneError::NonFinitePoint { index } => format!("point {index} has a NaN or infinite coordinate"),
            StoneError::Collinear => "the points are collinear; a stone needs a surface".into(),
            StoneError::Coplanar => "the points are coplanar; a flat patch does not show the stone's shape".into(),
            StoneError::BelowGround { index, depth, tolerance } => {
                format!("point {index} lies {depth:.4} m below the ground plane (tolerance {tolerance} m)")
            }
            StoneError::BadSize { size, min, max, .. } => format!("the stone is {size:.4} m long; it must be between {min} m and {max} m"),
            StoneError::BadGround => "the ground plane needs a finite non-zero normal and a finite offset".into(),
            StoneError::BadSensorOrigin => "not finite".into(),
            StoneError::BadNoiseSigma(v) => format!("{v} m; it must be finite, >= 0 and at most {} m", limits::MAX_NOISE_SIGMA_M),
            StoneError::BadDensity(v) => format!("{v} kg/m^3; it must be positive and finite"),
            StoneError::BadMeshSamples(n) => format!("{n}; it must be between 1 and {}", limits::MAX_MESH_SAMPLES),
            StoneError::BadMaxFaces(n) => format!("{n}; it must be at least {}", limits::MIN_MAX_FACES),
            StoneError::Mesh(e) => e.to_string(),
            StoneError::TooManyTriangles { count, max } => format!("{count} triangles, at most {max} are accepted"),
            StoneError::File(what) => what.clone(),
            StoneError::Reconstruction { reason, .. } => format!("no closed surface could be built from the data ({reason})"),
        }
    }
}

impl std::fmt::Display for StoneError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.field(), self.problem())
    }
}

impl std::error::Error for StoneError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            StoneError::Mesh(e) => Some(e),
            _ => None,
        }
    }
}

impl From<MeshError> for StoneError {
    fn from(e: MeshError) -> Self {
        StoneError::Mesh(e)
    }
}
