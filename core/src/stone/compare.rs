//! How close a reconstruction is to the true stone: volume, extents and
//! surface distances, and the scan-reconstruct-compare loop of the quality
//! command (`server/examples/stone_quality.rs`) and the tests.

use super::error::StoneError;
use super::model::{Scan, StoneModel};
use super::pipeline::from_scan;
use super::{extrude, reconstruct, scanner};
use crate::geom::TriMesh;
use nalgebra::Point3;
use parry3d_f64::query::PointQuery;
use rand::{Rng, SeedableRng};

/// Errors of a reconstruction against the truth, all relative.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Comparison {
    /// |V - V_true| / V_true.
    pub volume_error: f64,
    /// V / V_true: above 1 where the volume is overestimated.
    pub volume_ratio: f64,
    /// |V_hull - V_hull,true| / V_hull,true for the convex hulls: the
    /// planner simulates the hulls of a stone's mesh samples.
    pub hull_error: f64,
    /// Mean over x, y, z of |e - e_true| / e_true, axis-aligned extents.
    pub extents_error: f64,
    /// Symmetric Hausdorff distance over the true longest extent.
    pub hausdorff: f64,
    /// Mean surface distance (both directions) over the true longest extent.
    pub mean_distance: f64,
}

/// Surface points sampled per mesh for the distances.
pub const SURFACE_SAMPLES: usize = 2000;

/// `count` points uniformly distributed on the surface (by area), from a
/// ChaCha8 stream seeded by `seed`; the vertices are added so that the
/// Hausdorff distance sees the corners.
pub fn sample_surface(mesh: &TriMesh, count: usize, seed: u64) -> Vec<Point3<f64>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut cumulative = Vec::with_capacity(mesh.triangles.len());
    let mut total = 0.0;
    for t in &mesh.triangles {
        let [a, b, c] = mesh.corners(t);
        total += (b - a).cross(&(c - a)).norm() * 0.5;
        cumulative.push(total);
    }
    let mut out = mesh.vertices.clone();
    if total <= 0.0 {
        return out;
    }
    for _ in 0..count {
        let x = rng.random::<f64>() * total;
        let k = cumulative.partition_point(|&c| c < x).min(mesh.triangles.len() - 1);
        let [a, b, c] = mesh.corners(&mesh.triangles[k]);
        let (mut u, mut v) = (rng.random::<f64>(), rng.random::<f64>());
        if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        out.push(a + (b - a) * u + (c - a) * v);
    }
    out
}

/// (max, mean) distance from the points to the surface of `mesh`.
fn one_sided(points: &[Point3<f64>], mesh: &TriMesh) -> (f64, f64) {
    let Ok(shape) = parry3d_f64::shape::TriMesh::new(mesh.vertices.clone(), mesh.triangles.clone()) else {
        return (f64::INFINITY, f64::INFINITY);
    };
    let (mut max, mut sum) = (0.0f64, 0.0);
    for p in points {
        let d = shape.distance_to_local_point(p, false);
        max = max.max(d);
        sum += d;
    }
    (max, sum / points.len().max(1) as f64)
}

fn hull_volume(mesh: &TriMesh) -> Option<f64> {
    reconstruct::convex_hull(&mesh.vertices).map(|h| h.signed_volume())
}

/// Compares `mesh` with `truth`, both in the same frame.
pub fn compare(mesh: &TriMesh, truth: &TriMesh) -> Comparison {
    let (v, vt) = (mesh.signed_volume(), truth.signed_volume());
    let (et, e) = (truth.extents(), mesh.extents());
    let size = et.max();
    let a = sample_surface(mesh, SURFACE_SAMPLES, 1);
    let b = sample_surface(truth, SURFACE_SAMPLES, 2);
    let (max_ab, mean_ab) = one_sided(&a, truth);
    let (max_ba, mean_ba) = one_sided(&b, mesh);
    Comparison {
        volume_error: (v - vt).abs() / vt,
        volume_ratio: v / vt,
        hull_error: hull_volume(mesh).zip(hull_volume(truth)).map_or(f64::NAN, |(h, ht)| (h - ht).abs() / ht),
        extents_error: (0..3).map(|i| (e[i] - et[i]).abs() / et[i]).sum::<f64>() / 3.0,
        hausdorff: max_ab.max(max_ba) / size,
        mean_distance: 0.5 * (mean_ab + mean_ba) / size,
    }
}

/// One stone's evaluation: a virtual scan, the full reconstruction and the
/// naive baseline, each compared with the truth.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// Points in the scan.
    pub points: usize,
    /// The full method's seed mesh against the truth.
    pub full: Comparison,
    /// The convex hull of the observed points extruded straight down.
    pub baseline: Comparison,
    /// Whether the full method fell back to a hull.
    pub hull_fallback: bool,
    /// Wall time of `from_scan`, s.
    pub seconds: f64,
    /// The registered stone.
    pub model: StoneModel,
}

/// Scans `truth` (at rest on z = 0) with the paper's camera from the
/// azimuth that `seed` picks, registers the scan with one mesh sample of
/// at most `max_faces` faces, and compares the seed mesh and the baseline
/// with the truth.
pub fn evaluate(truth: &TriMesh, noise_sigma: f64, max_faces: usize, seed: u64) -> Result<Evaluation, StoneError> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let scan = paper_scan(truth, noise_sigma, &mut rng);
    let start = std::time::Instant::now();
    let model = from_scan(&scan, crate::model::DEFAULT_DENSITY, 1, max_faces, rng.random())?;
    let seconds = start.elapsed().as_secs_f64();
    let rebuilt = model.seed_mesh.translated(model.props.center_of_mass.coords);
    let baseline_mesh = baseline(&scan.points)
        .ok_or_else(|| StoneError::Reconstruction { field: "scan.points", reason: "baseline hull".into() })?;
    Ok(Evaluation {
        points: scan.points.len(),
        full: compare(&rebuilt, truth),
        baseline: compare(&baseline_mesh, truth),
        hull_fallback: model.hull_fallback,
        seconds,
        model,
    })
}

/// The scan of [`evaluate`]: `truth` (at rest on z = 0) seen by the
/// paper's camera from an azimuth drawn from `rng`, with range noise of
/// `noise_sigma` seeded by the next draw.
pub fn paper_scan(truth: &TriMesh, noise_sigma: f64, rng: &mut impl Rng) -> Scan {
    let azimuth = rng.random::<f64>() * std::f64::consts::TAU;
    let (lo, hi) = truth.aabb();
    let camera = scanner::Camera::paper(nalgebra::center(&lo, &hi), azimuth);
    scanner::scan(truth, &camera, noise_sigma, rng.random())
}

/// The naive baseline shape of a scan on the ground z = 0: the convex hull
/// of the observed points and their projections straight down.
pub fn baseline(points: &[Point3<f64>]) -> Option<TriMesh> {
    reconstruct::convex_hull(&extrude::straight_down(points))
}
