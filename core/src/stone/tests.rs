//! Tests of the whole registration: analytic shapes, bad input, seeds and
//! the shipped real stones.

use super::*;
use crate::geom::TriMesh;
use crate::model::DEFAULT_DENSITY;
use nalgebra::{Point3, Rotation3, Vector3};

fn scan_of(mesh: &TriMesh, azimuth: f64, seed: u64) -> Scan {
    let (lo, hi) = mesh.aabb();
    scanner::scan(mesh, &scanner::Camera::paper(nalgebra::center(&lo, &hi), azimuth), 0.001, seed)
}

#[test]
fn from_mesh_box_is_analytic() {
    let m = TriMesh::cuboid(0.02, 0.015, 0.01).translated(Vector3::new(0.1, 0.2, 0.01));
    let s = from_mesh(&m, 2300.0, 250).unwrap();
    let v = 0.04 * 0.03 * 0.02;
    assert!((s.props.volume - v).abs() < 1e-12 && (s.props.mass - 2300.0 * v).abs() < 1e-9);
    assert!((s.props.center_of_mass - Point3::new(0.1, 0.2, 0.01)).norm() < 1e-12);
    assert!((s.extents - Vector3::new(0.04, 0.03, 0.02)).norm() < 1e-12);
    assert_eq!(s.collision, CollisionKind::ConvexHull);
    assert!(!s.hull_fallback && s.samples.len() == 1 && s.samples[0].triangles.len() <= 250);
    // Body frame: the centre of mass at the origin.
    assert!(s.seed_mesh.mass_properties(1.0).center_of_mass.coords.norm() < 1e-12);
    assert!((s.morphology.elongation - 0.75).abs() < 1e-9);
}

#[test]
fn from_mesh_simplifies_a_fine_sphere() {
    let r = 0.02;
    let s = from_mesh(&TriMesh::uv_sphere(r, 40, 80), 2300.0, 250).unwrap();
    let exact = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    assert!((s.props.volume - exact).abs() / exact < 0.01);
    let sample = &s.samples[0];
    sample.validate_closed().unwrap();
    assert!(sample.triangles.len() <= 250);
    assert!((sample.signed_volume() - exact).abs() / exact < 0.06);
    let m = s.morphology;
    assert!((m.riley_sphericity - 1.0).abs() < 0.01 && (m.true_sphericity - 1.0).abs() < 0.01);
}

#[test]
fn scanned_ellipsoid_is_reconstructed() {
    // Semi-axes 2 x 1.4 x 1 cm resting on the ground.
    let (a, b, c) = (0.02, 0.014, 0.01);
    let truth = TriMesh::ellipsoid(a, b, c, 32, 64).translated(Vector3::new(0.0, 0.0, c));
    let scan = scan_of(&truth, 0.7, 1);
    assert!(scan.points.len() >= 20 && scan.points.len() < 100, "{}", scan.points.len());
    let s = from_scan(&scan, DEFAULT_DENSITY, 1, 250, 9).unwrap();
    let exact = 4.0 / 3.0 * std::f64::consts::PI * a * b * c;
    // The extruded bottom is flat where the ellipsoid curves in, so the
    // volume is overestimated; 40 % bounds it.
    assert!((s.props.volume - exact).abs() / exact < 0.4, "{} vs {exact}", s.props.volume);
    assert!((s.morphology.elongation - b / a).abs() < 0.15, "{:?}", s.morphology);
    let rebuilt = s.seed_mesh.translated(s.props.center_of_mass.coords);
    let cmp = compare::compare(&rebuilt, &truth);
    assert!(cmp.mean_distance < 0.06, "{cmp:?}");
    s.samples[0].validate_closed().unwrap();
    assert!(s.samples[0].triangles.len() <= 250);
    // Without the sensor origin: normals face away from the footprint.
    let blind = Scan { sensor_origin: None, ..scan };
    let b = from_scan(&blind, DEFAULT_DENSITY, 1, 250, 9).unwrap();
    assert!((b.props.volume - exact).abs() / exact < 0.5, "{} vs {exact}", b.props.volume);
}

#[test]
fn samples_are_deterministic_under_a_seed() {
    let truth = TriMesh::ellipsoid(0.018, 0.012, 0.009, 16, 32).translated(Vector3::new(0.0, 0.0, 0.009));
    let scan = scan_of(&truth, 2.0, 3);
    let a = from_scan(&scan, DEFAULT_DENSITY, 2, 150, 42).unwrap();
    let b = from_scan(&scan, DEFAULT_DENSITY, 2, 150, 42).unwrap();
    let c = from_scan(&scan, DEFAULT_DENSITY, 2, 150, 43).unwrap();
    assert_eq!(a.samples, b.samples);
    assert_eq!(a.seed_mesh, b.seed_mesh);
    assert_ne!(a.samples, c.samples);
    // The seed mesh does not depend on the sample seed.
    assert_eq!(a.seed_mesh, c.seed_mesh);
    assert_ne!(a.samples[0], a.samples[1]);
}

#[test]
fn a_tilted_ground_gives_the_same_stone() {
    let truth = TriMesh::ellipsoid(0.018, 0.012, 0.009, 16, 32).translated(Vector3::new(0.0, 0.0, 0.009));
    let scan = scan_of(&truth, 0.3, 4);
    let flat = from_scan(&scan, DEFAULT_DENSITY, 1, 250, 1).unwrap();
    // The same scene turned by 0.4 rad about x and moved.
    let rot = Rotation3::from_axis_angle(&Vector3::x_axis(), 0.4);
    let shift = Vector3::new(1.0, -2.0, 0.5);
    let moved = Scan {
        points: scan.points.iter().map(|p| rot * p + shift).collect(),
        ground: (rot * Vector3::z() * 2.0, 2.0 * (rot * Vector3::z()).dot(&shift)),
        sensor_origin: scan.sensor_origin.map(|p| rot * p + shift),
        noise_sigma: scan.noise_sigma,
    };
    let turned = from_scan(&moved, DEFAULT_DENSITY, 1, 250, 1).unwrap();
    // The reconstruction grid follows the ground frame, so the meshes differ
    // by a re-meshing: 2 % of the volume, 0.3 mm, 0.02 in elongation.
    assert!((flat.props.volume - turned.props.volume).abs() < 0.02 * flat.props.volume);
    assert!(((rot * flat.props.center_of_mass + shift) - turned.props.center_of_mass).norm() < 3e-4);
    assert!((flat.morphology.elongation - turned.morphology.elongation).abs() < 0.02);
}

#[test]
fn bad_input_is_refused_by_name() {
    let truth = TriMesh::ellipsoid(0.018, 0.012, 0.009, 16, 32).translated(Vector3::new(0.0, 0.0, 0.009));
    let good = scan_of(&truth, 0.0, 5);
    let run = |s: &Scan| from_scan(s, DEFAULT_DENSITY, 1, 250, 0).unwrap_err();

    let few = Scan { points: good.points[..9].to_vec(), ..good.clone() };
    assert!(matches!(run(&few), StoneError::TooFewPoints { count: 9, .. }));
    let many = Scan { points: vec![Point3::new(0.0, 0.0, 0.01); limits::MAX_POINTS + 1], ..good.clone() };
    assert!(matches!(run(&many), StoneError::TooManyPoints { .. }));
    let mut nan = good.clone();
    nan.points[3].y = f64::NAN;
    let e = run(&nan);
    assert_eq!(e, StoneError::NonFinitePoint { index: 3 });
    assert!(e.to_string().contains("scan.points") && e.to_string().contains("NaN"));
    let line = Scan { points: (0..20).map(|i| Point3::new(i as f64 * 1e-3, 0.0, 0.01)).collect(), ..good.clone() };
    assert_eq!(run(&line), StoneError::Collinear);
    let plane = Scan {
        points: (0..25).map(|i| Point3::new((i % 5) as f64 * 2e-3, (i / 5) as f64 * 2e-3, 0.01)).collect(),
        ..good.clone()
    };
    assert_eq!(run(&plane), StoneError::Coplanar);
    let mut below = good.clone();
    below.points[7].z = -0.02;
    assert!(matches!(run(&below), StoneError::BelowGround { index: 7, .. }));
    // Within the tolerance, a point is clamped onto the ground.
    let mut slightly = good.clone();
    slightly.points[7].z = -0.5 * limits::BELOW_GROUND_TOLERANCE_M;
    assert!(from_scan(&slightly, DEFAULT_DENSITY, 1, 250, 0).is_ok());
    let big = Scan { points: good.points.iter().map(|p| Point3::from(p.coords * 20.0)).collect(), ..good.clone() };
    let e = run(&big);
    assert!(matches!(e, StoneError::BadSize { .. }) && e.field() == "scan.points", "{e}");
    let no_ground = Scan { ground: (Vector3::zeros(), 0.0), ..good.clone() };
    assert_eq!(run(&no_ground).field(), "scan.ground");
    let noisy = Scan { noise_sigma: -1.0, ..good.clone() };
    assert_eq!(run(&noisy).field(), "scan.noise_sigma");
    assert_eq!(from_scan(&good, 0.0, 1, 250, 0).unwrap_err().field(), "density");
    assert_eq!(from_scan(&good, DEFAULT_DENSITY, 0, 250, 0).unwrap_err().field(), "mesh_samples");
    assert_eq!(from_scan(&good, DEFAULT_DENSITY, 1, 2, 0).unwrap_err().field(), "max_faces");
    // Meshes: open, too big.
    let mut open = TriMesh::cuboid(0.01, 0.01, 0.01);
    open.triangles.pop();
    assert!(matches!(from_mesh(&open, DEFAULT_DENSITY, 250), Err(StoneError::Mesh(_))));
    let e = from_mesh(&TriMesh::cuboid(1.0, 0.1, 0.1), DEFAULT_DENSITY, 250).unwrap_err();
    assert!(matches!(e, StoneError::BadSize { field: "mesh", .. }), "{e}");
}

#[test]
fn shipped_stones_beat_the_naive_baseline() {
    // Four shipped stones spread over the sizes (every eighth by name).
    // On the 132 stones (docs/STONES.md) the full method's median mean
    // surface distance is 0.037 L (p90 0.050 L) against the baseline's
    // 0.039 L, its median extents error 0.067 (p90 0.12) against 0.11, its
    // volume error p90 0.31 and Hausdorff p90 0.23 L. The bounds below sit
    // at or above those p90s, for four stones are a small sample.
    let files = real::list(&real::shipped_dir()).unwrap();
    let (mut full, mut base) = (Vec::new(), Vec::new());
    for (i, f) in files.iter().enumerate().filter(|(i, _)| i % 8 == 2) {
        let truth = real::load_rested(f, real::DATASET_UNIT_M).unwrap();
        let ev = compare::evaluate(&truth, 0.001, 250, i as u64).unwrap();
        assert!(ev.model.samples[0].triangles.len() <= 250);
        ev.model.samples[0].validate_closed().unwrap();
        assert!(ev.full.volume_error < 0.5, "{}: {:?}", f.display(), ev.full);
        assert!(ev.full.hausdorff < 0.35, "{}: {:?}", f.display(), ev.full);
        full.push(ev.full);
        base.push(ev.baseline);
    }
    let mean = |v: &[compare::Comparison], g: fn(&compare::Comparison) -> f64| v.iter().map(g).sum::<f64>() / v.len() as f64;
    let (fm, bm) = (mean(&full, |c| c.mean_distance), mean(&base, |c| c.mean_distance));
    assert!(fm < 0.05, "mean surface distance {fm}");
    assert!(fm < bm, "full {fm} vs baseline {bm}");
    let (fe, be) = (mean(&full, |c| c.extents_error), mean(&base, |c| c.extents_error));
    assert!(fe < be && fe < 0.12, "extents full {fe} vs baseline {be}");
}
