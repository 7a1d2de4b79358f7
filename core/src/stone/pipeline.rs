//! Registration: a stone model from a full mesh ([`from_mesh`]) or from a
//! partial scan ([`from_scan`]); see the module docs of [`super`].

use super::error::{StoneError, limits};
use super::model::{Scan, StoneModel};
use super::morphology::morphology;
use super::{cloud, extrude, reconstruct};
use crate::geom::{MassProperties, TriMesh};
use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// Faces of a seed mesh after simplification: detailed enough for mass
/// properties and morphology (within 1 %), small enough to store.
pub const SEED_MAX_FACES: usize = 2000;

/// Log-normal sigma of the extrusion's expansion shared by a whole sample
/// (0.3: the run is known to within a factor of about 1.35).
pub const EXPANSION_SIGMA: f64 = 0.3;
/// Log-normal sigma of the expansion at each contour point on top of it.
pub const EXPANSION_LOCAL_SIGMA: f64 = 0.1;

fn check_common(density: f64, max_faces: usize) -> Result<(), StoneError> {
    if !(density.is_finite() && density > 0.0) {
        return Err(StoneError::BadDensity(density));
    }
    if max_faces < limits::MIN_MAX_FACES {
        return Err(StoneError::BadMaxFaces(max_faces));
    }
    Ok(())
}

fn check_size(field: &'static str, extents: Vector3<f64>) -> Result<(), StoneError> {
    let size = extents.max();
    if !(limits::MIN_STONE_SIZE_M..=limits::MAX_STONE_SIZE_M).contains(&size) {
        return Err(StoneError::BadSize { field, size, min: limits::MIN_STONE_SIZE_M, max: limits::MAX_STONE_SIZE_M });
    }
    Ok(())
}

/// A stone from a full closed mesh (z up for the morphology). The seed mesh
/// is the mesh itself; the single sample is it simplified to at most
/// `max_faces` faces (its convex hull if simplification fails).
pub fn from_mesh(mesh: &TriMesh, density: f64, max_faces: usize) -> Result<StoneModel, StoneError> {
    check_common(density, max_faces)?;
    if mesh.triangles.len() > limits::MAX_MESH_TRIANGLES {
        return Err(StoneError::TooManyTriangles { count: mesh.triangles.len(), max: limits::MAX_MESH_TRIANGLES });
    }
    mesh.validate_closed()?;
    check_size("mesh", mesh.extents())?;
    let mut notes = Vec::new();
    let (sample, fell_back) = simplified_or_hull(mesh, max_faces, "mesh", "the mesh", &mut notes)?;
    Ok(assemble(mesh, vec![sample], density, &Frame::identity(), fell_back, notes))
}

/// A stone from a partial scan: extrusion, implicit-surface seed mesh, and
/// `mesh_samples` Monte Carlo samples of at most `max_faces` faces, all
/// drawn from ChaCha8 streams seeded by `seed`.
pub fn from_scan(scan: &Scan, density: f64, mesh_samples: usize, max_faces: usize, seed: u64) -> Result<StoneModel, StoneError> {
    check_common(density, max_faces)?;
    if mesh_samples == 0 || mesh_samples > limits::MAX_MESH_SAMPLES {
        return Err(StoneError::BadMeshSamples(mesh_samples));
    }
    let sigma = scan.noise_sigma;
    if !(sigma.is_finite() && (0.0..=limits::MAX_NOISE_SIGMA_M).contains(&sigma)) {
        return Err(StoneError::BadNoiseSigma(sigma));
    }
    let frame = Frame::from_ground(scan.ground)?;
    let count = scan.points.len();
    if count < limits::MIN_POINTS {
        return Err(StoneError::TooFewPoints { count, min: limits::MIN_POINTS });
    }
    if count > limits::MAX_POINTS {
        return Err(StoneError::TooManyPoints { count, max: limits::MAX_POINTS });
    }
    if let Some(index) = scan.points.iter().position(|p| !p.coords.iter().all(|c| c.is_finite())) {
        return Err(StoneError::NonFinitePoint { index });
    }
    let sensor = match scan.sensor_origin {
        Some(s) if !s.coords.iter().all(|c| c.is_finite()) => return Err(StoneError::BadSensorOrigin),
        Some(s) => Some(frame.to_ground(&s)),
        None => None,
    };
    let mut points: Vec<Point3<f64>> = Vec::with_capacity(count);
    for (index, p) in scan.points.iter().enumerate() {
        let mut g = frame.to_ground(p);
        if g.z < -limits::BELOW_GROUND_TOLERANCE_M {
            return Err(StoneError::BelowGround { index, depth: -g.z, tolerance: limits::BELOW_GROUND_TOLERANCE_M });
        }
        g.z = g.z.max(0.0);
        points.push(g);
    }
    let (lo, hi) = points.iter().fold((points[0], points[0]), |(lo, hi), p| (lo.inf(p), hi.sup(p)));
    check_size("scan.points", hi - lo)?;
    let pr = cloud::principal(&points);
    if pr.sigma[1] <= limits::FLATNESS_RATIO * pr.sigma[0] {
        return Err(StoneError::Collinear);
    }
    if pr.sigma[2] <= limits::FLATNESS_RATIO * pr.sigma[0] {
        return Err(StoneError::Coplanar);
    }

    let analysis = extrude::analyse(&points, sensor);
    // The seed mesh and the samples are independent (each sample has its
    // own random stream), so they run in parallel; results, notes and the
    // first error are taken in the sequential order (seed, then samples).
    let seed_of = || -> Result<(TriMesh, bool, Vec<String>), StoneError> {
        let mut notes = Vec::new();
        let ones = vec![1.0; analysis.contour.len()];
        let seed_points = extrude::extrude(&analysis, &analysis.points, &ones);
        let (seed_full, hull) = surface(&seed_points, "seed mesh", &mut notes)?;
        Ok((reconstruct::simplify(&seed_full, SEED_MAX_FACES).unwrap_or(seed_full), hull, notes))
    };
    let sample_of = |s: usize| -> Result<(TriMesh, bool, Vec<String>), StoneError> {
        let mut notes = Vec::new();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(sample_seed(seed, s as u64));
        let noise = Normal::new(0.0, sigma).expect("sigma checked finite and >= 0");
        let jitter = Normal::new(0.0, 1.0).expect("unit normal");
        let observed: Vec<Point3<f64>> = analysis
            .points
            .iter()
            .zip(&analysis.normals)
            .map(|(p, n)| {
                let dir = match sensor {
                    Some(o) if (p - o).norm() > 0.0 => (p - o).normalize(),
                    _ => *n,
                };
                let mut q = p + dir * noise.sample(&mut rng);
                q.z = q.z.max(0.0);
                q
            })
            .collect();
        let global = (EXPANSION_SIGMA * jitter.sample(&mut rng)).exp();
        let factors: Vec<f64> =
            analysis.contour.iter().map(|_| global * (EXPANSION_LOCAL_SIGMA * jitter.sample(&mut rng)).exp()).collect();
        let oriented = extrude::extrude(&analysis, &observed, &factors);
        let what = format!("sample {s}");
        let (full, hull) = surface(&oriented, &what, &mut notes)?;
        let (sample, simplified_to_hull) = simplified_or_hull(&full, max_faces, "scan.points", &what, &mut notes)?;
        Ok((sample, hull || simplified_to_hull, notes))
    };
    use rayon::prelude::*;
    let (seed_result, sample_results) =
        rayon::join(seed_of, || (0..mesh_samples).into_par_iter().map(sample_of).collect::<Vec<_>>());
    let (seed_mesh, mut fell_back, mut notes) = seed_result?;
    let mut samples = Vec::with_capacity(mesh_samples);
    for r in sample_results {
        let (sample, hull, sample_notes) = r?;
        fell_back |= hull;
        notes.extend(sample_notes);
        samples.push(sample);
    }
    Ok(assemble(&seed_mesh, samples, density, &frame, fell_back, notes))
}

/// The seed of sample `s` from the request seed (SplitMix64 of both), so
/// that samples are independent streams and the same for the same seed.
fn sample_seed(seed: u64, s: u64) -> u64 {
    crate::rng::mix64(seed ^ s.wrapping_add(1).wrapping_mul(crate::rng::GOLDEN_GAMMA))
}

/// A closed surface through oriented points: the implicit surface, or
/// their convex hull when it is not closed (noted). Returns the mesh and whether
/// it is the hull.
fn surface(oriented: &extrude::Oriented, what: &str, notes: &mut Vec<String>) -> Result<(TriMesh, bool), StoneError> {
    if let Some(m) = reconstruct::implicit_surface(&oriented.points, &oriented.normals, &reconstruct::ImplicitParams::default()) {
        return Ok((m, false));
    }
    notes.push(format!("{what}: the implicit surface is not closed; using the convex hull of the extruded points"));
    let hull = reconstruct::convex_hull(&oriented.points)
        .ok_or_else(|| StoneError::Reconstruction { field: "scan.points", reason: format!("{what}: no convex hull") })?;
    Ok((hull, true))
}

/// The mesh simplified to `max_faces`, or its convex hull within the
/// budget when simplification fails (noted). Returns whether it is the hull.
fn simplified_or_hull(
    mesh: &TriMesh,
    max_faces: usize,
    field: &'static str,
    what: &str,
    notes: &mut Vec<String>,
) -> Result<(TriMesh, bool), StoneError> {
    let why = match reconstruct::simplify(mesh, max_faces) {
        Ok(s) => return Ok((s, false)),
        Err(why) => why,
    };
    notes.push(format!("{what}: simplification to {max_faces} faces failed: {why}; using the convex hull"));
    reconstruct::convex_hull_at_most(&mesh.vertices, max_faces)
        .map(|h| (h, true))
        .ok_or_else(|| StoneError::Reconstruction { field, reason: format!("{what}: no convex hull") })
}

/// The rigid map between the input coordinates and the ground frame.
struct Frame {
    /// Input to ground rotation.
    rot: Rotation3<f64>,
    /// Height of the ground plane along its unit normal, m.
    offset: f64,
}

impl Frame {
    fn identity() -> Self {
        Self { rot: Rotation3::identity(), offset: 0.0 }
    }

    fn from_ground((normal, offset): (Vector3<f64>, f64)) -> Result<Self, StoneError> {
        let len = normal.norm();
        if !(len.is_finite() && len > 0.0 && offset.is_finite()) {
            return Err(StoneError::BadGround);
        }
        let n = normal / len;
        let rot = Rotation3::rotation_between(&n, &Vector3::z()).unwrap_or_else(|| Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
        Ok(Self { rot, offset: offset / len })
    }

    fn to_ground(&self, p: &Point3<f64>) -> Point3<f64> {
        self.rot * p - Vector3::z() * self.offset
    }

    fn to_input(&self, p: &Point3<f64>) -> Point3<f64> {
        self.rot.inverse() * (p + Vector3::z() * self.offset)
    }
}

/// The model from a seed mesh and samples in the ground frame.
fn assemble(seed: &TriMesh, samples: Vec<TriMesh>, density: f64, frame: &Frame, hull_fallback: bool, notes: Vec<String>) -> StoneModel {
    let ground_props = seed.mass_properties(density);
    let com_g = ground_props.center_of_mass;
    let inv = frame.rot.inverse();
    let to_body = |m: &TriMesh| TriMesh {
        vertices: m.vertices.iter().map(|v| Point3::from(inv * (v - com_g))).collect(),
        triangles: m.triangles.clone(),
    };
    let r: Matrix3<f64> = *inv.matrix();
    let props = MassProperties {
        center_of_mass: frame.to_input(&com_g),
        inertia: r * ground_props.inertia * r.transpose(),
        ..ground_props
    };
    let concavity = reconstruct::concavity(seed);
    let collision = reconstruct::collision_kind(concavity);
    let samples: Vec<TriMesh> = samples.iter().map(to_body).collect();
    let seed_mesh = to_body(seed);
    StoneModel {
        extents: seed_mesh.extents(),
        morphology: morphology(seed),
        seed_mesh,
        samples,
        props,
        collision,
        concavity,
        hull_fallback,
        notes,
    }
}
