//! The real stone meshes (`data/stones/`, 32 of the 132 in
//! `shared/data/stones`), scaled to metres and laid at rest on the ground.
//!
//! Scale rule: the meshes are in arbitrary units; the longest edge of
//! their sorted bounding boxes averages 18.0 units over the 132 stones
//! (`shared/data/stones/README.md`). The paper's stones average 3.628 cm
//! long (III-A), so [`DATASET_UNIT_M`] maps 18.0 units to 3.628 cm: one
//! global factor, so that the set keeps its spread of sizes (2 to 7 cm
//! long) around the paper's mean length. (After [`rest`], the longest
//! principal extent of the 132 averages 3.7 cm.) [`load_scaled`] instead fixes one
//! stone's length. The meshes are flatter than the paper's pebbles (height
//! about 0.4 of the length instead of 0.85); the scale keeps their shape.
//!
//! Resting orientation: the principal axis with the smallest extent is
//! vertical, the longest one along x, the centre of mass above the origin
//! and the lowest vertex on z = 0. A flat stone lies on its broad side,
//! which is where it comes to rest when dropped.

use super::error::StoneError;
use crate::geom::{TriMesh, mesh_io};
use crate::model::PAPER_MEAN_STONE_EXTENTS;
use nalgebra::{Matrix3, Rotation3, Vector3};
use std::path::Path;

/// Metres per dataset unit: 3.628 cm over the mean longest bounding-box
/// edge, 18.0 units.
pub const DATASET_UNIT_M: f64 = PAPER_MEAN_STONE_EXTENTS[0] / 18.0;

/// Reads an OBJ or PLY mesh file (by extension; OBJ otherwise).
pub fn read_mesh(path: &Path) -> Result<TriMesh, StoneError> {
    let data = std::fs::read(path).map_err(|e| StoneError::File(format!("{}: {e}", path.display())))?;
    let is_ply = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("ply"));
    let mesh = if is_ply { mesh_io::read_ply_mesh(&data) } else { mesh_io::read_obj(&data) };
    mesh.map_err(|e| StoneError::File(format!("{}: {e}", path.display())))
}

/// A closed mesh turned so that its principal axes are x (longest), y and
/// z (shortest), then moved so that its centre of mass is above the origin
/// and its lowest point on z = 0.
pub fn rest(mesh: &TriMesh) -> Result<TriMesh, StoneError> {
    mesh.validate_closed()?;
    let props = mesh.mass_properties(1.0);
    let eig = props.inertia.symmetric_eigen();
    // Extent along each inertia axis; sort longest first.
    let extent = |axis: &Vector3<f64>| {
        let (lo, hi) = mesh.vertices.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            let t = p.coords.dot(axis);
            (lo.min(t), hi.max(t))
        });
        hi - lo
    };
    let mut axes: Vec<Vector3<f64>> = (0..3).map(|k| eig.eigenvectors.column(k).normalize()).collect();
    axes.sort_by(|a, b| extent(b).total_cmp(&extent(a)));
    let z = axes[0].cross(&axes[1]);
    let rows = Matrix3::from_rows(&[axes[0].transpose(), axes[1].transpose(), z.transpose()]);
    let rot = Rotation3::from_matrix_unchecked(rows);
    let com = props.center_of_mass;
    let turned: Vec<_> = mesh.vertices.iter().map(|p| nalgebra::Point3::from(rot * (p - com))).collect();
    let zmin = turned.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
    let offset = Vector3::new(0.0, 0.0, -zmin);
    Ok(TriMesh { vertices: turned.into_iter().map(|p| p + offset).collect(), triangles: mesh.triangles.clone() })
}

/// The mesh as it lies when it has settled from its pose: on the face of
/// its convex hull that is stable (the centre of mass above it) and faces
/// most nearly straight down, turned onto the ground z = 0 by the
/// smallest rotation, its centre of mass above the origin. A quasi-static
/// stand-in for a drop: a stone laid by [`rest`] touches the ground at
/// its lowest vertex only, which no stone at rest does; this one stands
/// on three points or more, as the simulated quarry's stones do after
/// their drop in the physics (`cairn-sim`'s quarry). A hull always has a
/// stable face; should rounding leave none, the mesh comes back as it was.
pub fn settle(mesh: &TriMesh) -> Result<TriMesh, StoneError> {
    use super::{geom2d, reconstruct};
    use nalgebra::{Point2, Point3};
    mesh.validate_closed()?;
    let hull = reconstruct::convex_hull(&mesh.vertices).ok_or_else(|| StoneError::File("the mesh has no convex hull".into()))?;
    let com = mesh.mass_properties(1.0).center_of_mass;
    let tolerance = 1e-6 * mesh.extents().max();
    let mut best: Option<(f64, Vector3<f64>)> = None;
    for t in &hull.triangles {
        let [a, b, c] = hull.corners(t);
        let Some(n) = (b - a).cross(&(c - a)).try_normalize(1e-30) else { continue };
        if best.is_some_and(|(down, _)| -n.z <= down) {
            continue;
        }
        // The whole face (coplanar hull triangles together) in its plane.
        let u = if n.x.abs() < 0.9 { Vector3::x().cross(&n) } else { Vector3::y().cross(&n) }.normalize();
        let v = n.cross(&u);
        let offset = n.dot(&a.coords);
        let face: Vec<Point2<f64>> = hull
            .vertices
            .iter()
            .filter(|p| (n.dot(&p.coords) - offset).abs() <= tolerance)
            .map(|p| Point2::new(p.coords.dot(&u), p.coords.dot(&v)))
            .collect();
        let q = Point2::new(com.coords.dot(&u), com.coords.dot(&v));
        if geom2d::convex_side(&geom2d::convex_hull(&face), &q) >= 0.0 {
            best = Some((-n.z, n));
        }
    }
    let Some((_, n)) = best else { return Ok(mesh.clone()) };
    let rot = Rotation3::rotation_between(&n, &-Vector3::z()).unwrap_or_else(|| Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
    let turned: Vec<Point3<f64>> = mesh.vertices.iter().map(|p| Point3::from(rot * (p - com))).collect();
    let zmin = turned.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
    Ok(TriMesh { vertices: turned.into_iter().map(|p| p + Vector3::new(0.0, 0.0, -zmin)).collect(), triangles: mesh.triangles.clone() })
}

/// A mesh file scaled by `unit_m` metres per file unit and laid at rest
/// (see [`rest`]). Use [`DATASET_UNIT_M`] for the shipped stones.
pub fn load_rested(path: &Path, unit_m: f64) -> Result<TriMesh, StoneError> {
    rest(&read_mesh(path)?.scaled(unit_m))
}

/// A mesh file at rest, scaled so that its longest principal extent is
/// `longest_axis_m` metres.
pub fn load_scaled(path: &Path, longest_axis_m: f64) -> Result<TriMesh, StoneError> {
    let rested = rest(&read_mesh(path)?)?;
    let length = rested.extents().x;
    if length <= 0.0 {
        return Err(StoneError::File(format!("{}: the mesh has no extent", path.display())));
    }
    Ok(rested.scaled(longest_axis_m / length))
}

/// The stone files (`*.obj`, `*.ply`) of a folder, sorted by name.
pub fn list(dir: &Path) -> Result<Vec<std::path::PathBuf>, StoneError> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .map_err(|e| StoneError::File(format!("{}: {e}", dir.display())))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("obj") || e.eq_ignore_ascii_case("ply")))
        .collect();
    files.sort();
    Ok(files)
}

/// The folder of the shipped stones, `data/stones` in the workspace.
pub fn shipped_dir() -> std::path::PathBuf {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../data/stones")).to_path_buf()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Oracles: a box tipped by 20 degrees about x falls back onto its
    /// bottom face (turned back by 20 degrees, flat on the ground); a
    /// shipped stone settles onto three hull vertices or more, its centre
    /// of mass above their hull, the ground below everything.
    #[test]
    fn a_settled_mesh_stands_on_a_stable_face() {
        let tipped = Rotation3::from_axis_angle(&Vector3::x_axis(), 20f64.to_radians());
        let b = TriMesh::cuboid(0.02, 0.01, 0.005);
        let b = TriMesh { vertices: b.vertices.iter().map(|p| tipped * p).collect(), triangles: b.triangles.clone() };
        let s = settle(&b).unwrap();
        let e = s.extents();
        assert!((e.x - 0.04).abs() < 1e-9 && (e.y - 0.02).abs() < 1e-9 && (e.z - 0.01).abs() < 1e-9, "{e:?}");
        for f in list(&shipped_dir()).unwrap().iter().take(6) {
            let m = settle(&load_rested(f, DATASET_UNIT_M).unwrap()).unwrap();
            let size = m.extents().max();
            let contact: Vec<nalgebra::Point2<f64>> =
                m.vertices.iter().filter(|p| p.z < 1e-6 * size).map(|p| nalgebra::Point2::new(p.x, p.y)).collect();
            assert!(contact.len() >= 3, "{}: {} contact vertices", f.display(), contact.len());
            assert!(m.vertices.iter().all(|p| p.z >= -1e-12));
            let c = m.mass_properties(1.0).center_of_mass;
            let poly = super::super::geom2d::convex_hull(&contact);
            assert!(super::super::geom2d::convex_side(&poly, &nalgebra::Point2::new(c.x, c.y)) >= -1e-12, "{}", f.display());
        }
    }

    #[test]
    fn shipped_stones_load_at_rest_and_scale() {
        let files = list(&shipped_dir()).unwrap();
        assert_eq!(files.len(), 32);
        for f in files.iter().take(4) {
            let m = load_rested(f, DATASET_UNIT_M).unwrap();
            m.validate_closed().unwrap();
            let e = m.extents();
            assert!(m.aabb().0.z.abs() < 1e-12);
            assert!(e.z <= e.y + 1e-9 && e.y <= e.x * 1.2, "{e:?}");
            assert!(e.x > 0.015 && e.x < 0.08, "{e:?}");
            let c = m.mass_properties(1.0).center_of_mass;
            assert!(c.x.abs() < 1e-9 && c.y.abs() < 1e-9);
            let s = load_scaled(f, 0.05).unwrap();
            assert!((s.extents().x - 0.05).abs() < 1e-9);
            // Full-mesh registration: one closed sample within the budget.
            let model = super::super::pipeline::from_mesh(&m, 2300.0, 250).unwrap();
            assert!(!model.hull_fallback, "{:?}", model.notes);
            assert!(model.samples[0].triangles.len() <= 250);
            let v = m.signed_volume();
            assert!((model.samples[0].signed_volume() - v).abs() < 0.05 * v);
        }
    }
}
