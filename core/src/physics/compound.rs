//! Concave stones as compounds of convex parts.
//!
//! A convex hull fills a stone's notches and hollows: a stone (or another
//! stone's corner) resting in a notch sits higher on the hull than on the
//! stone, and two stones that would interlock slide apart instead. A
//! concave stone can therefore be simulated as a convex decomposition of
//! its mesh (parry's VHACD): in the planner ([`crate::physics::sim::StoneBody`],
//! when `search.compound_parts` >= 2) and always in the simulated world
//! (`cairn-sim`), with the same parameters:
//!
//! - a voxel resolution of 24 over the stone's longest side (about 1.5 mm
//!   for a paper stone), concavity 0.002 (relative to the stone's size),
//!   `max_parts` parts asked for (`search.compound_parts`, 0 by default,
//!   off; 8 in the simulated world): parry's VHACD splits to the depth
//!   that count calls for plus one and does not merge the parts back, so
//!   it gives up to twice as many (8 to 15 for the shipped stones at 8);
//! - each part the exact hull of the mesh in the part's voxels (parry's
//!   `compute_exact_convex_hulls`: a triangle wholly inside one part whole,
//!   one that crosses parts clipped to the voxels), a part whose points
//!   span no volume left out;
//!   the parts may overlap a little and reach a few voxels into a notch, so
//!   the compound lies between the mesh and its hull, never kinder than
//!   the hull;
//! - `None` when VHACD gives fewer than two parts or panics (seen on some
//!   meshes in this project: it is caught); the caller then uses the hull.
//!
//! A decomposition costs 0.06-0.29 s for a shipped stone's true mesh and
//! 37 ms (median) for a registered 250-face sample, about a registration's
//! time, so each one is computed once per mesh content and kept
//! ([`convex_parts`]): a plan asks for the same stored stone's samples
//! every time it is a candidate.

use nalgebra::{Isometry3, Point3};
use parry3d_f64::shape::SharedShape;
use parry3d_f64::transformation::vhacd::{VHACD, VHACDParameters};
use std::collections::HashMap;
use std::hash::{Hash, Hasher};
use std::sync::{Arc, Mutex, OnceLock, PoisonError};

use crate::geom::mesh::TriMesh;

/// The VHACD parameters for `max_parts` parts asked for (parry gives up to
/// twice as many).
pub fn params(max_parts: u32) -> VHACDParameters {
    VHACDParameters { resolution: 24, concavity: 0.002, max_convex_hulls: max_parts, ..VHACDParameters::default() }
}

/// The convex parts of `mesh`, body frame; `None` when it has fewer than
/// two or VHACD failed. Uncached: see [`convex_parts`].
pub fn decompose(mesh: &TriMesh, max_parts: u32) -> Option<Vec<SharedShape>> {
    if max_parts < 2 || mesh.vertices.len() < 4 || mesh.triangles.is_empty() {
        return None;
    }
    let params = params(max_parts);
    let run = || {
        let d = VHACD::decompose(&params, &mesh.vertices, &mesh.triangles, true);
        d.compute_exact_convex_hulls(&mesh.vertices, &mesh.triangles)
            .into_iter()
            .filter_map(|(points, _)| SharedShape::convex_hull(&points))
            .collect::<Vec<_>>()
    };
    let parts = std::panic::catch_unwind(std::panic::AssertUnwindSafe(run)).ok()?;
    (parts.len() >= 2).then_some(parts)
}

/// The compound shape of `parts` (each at the body origin).
pub fn compound(parts: &[SharedShape]) -> SharedShape {
    SharedShape::compound(parts.iter().map(|p| (Isometry3::identity(), p.clone())).collect())
}

/// Every part's hull vertices, body frame: the points a vertex test over
/// the compound (lowest point, clearance under u, penetration) must see.
pub fn vertices(parts: &[SharedShape]) -> Vec<Point3<f64>> {
    parts.iter().filter_map(|p| p.as_convex_polyhedron()).flat_map(|c| c.points().iter().copied()).collect()
}

/// Decompositions kept at most; the cache is emptied when it is full (a
/// long-running server sees stones come and go).
pub const CACHE_CAPACITY: usize = 4096;

type Parts = Option<Arc<Vec<SharedShape>>>;
type Cache = Mutex<HashMap<(u64, u32), Parts>>;

fn cache() -> &'static Cache {
    static CACHE: OnceLock<Cache> = OnceLock::new();
    CACHE.get_or_init(|| Mutex::new(HashMap::new()))
}

/// A hash of the mesh's exact content: vertex bits and triangles.
pub fn mesh_key(mesh: &TriMesh) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    for p in &mesh.vertices {
        for c in [p.x, p.y, p.z] {
            c.to_bits().hash(&mut h);
        }
    }
    mesh.triangles.hash(&mut h);
    h.finish()
}

/// [`decompose`], computed once per mesh content and `max_parts` (two
/// threads asking at once may both compute it; the results are equal).
pub fn convex_parts(mesh: &TriMesh, max_parts: u32) -> Parts {
    let k = (mesh_key(mesh), max_parts);
    if let Some(p) = cache().lock().unwrap_or_else(PoisonError::into_inner).get(&k) {
        return p.clone();
    }
    let parts = decompose(mesh, max_parts).map(Arc::new);
    let mut c = cache().lock().unwrap_or_else(PoisonError::into_inner);
    if c.len() >= CACHE_CAPACITY {
        c.clear();
    }
    c.insert(k, parts.clone());
    parts
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use parry3d_f64::query::Ray;

    #[test]
    fn a_u_keeps_its_notch_and_one_part_is_no_decomposition() {
        let u = TriMesh::notched_block(0.02, 0.04);
        let parts = decompose(&u, 8).unwrap();
        assert!(parts.len() >= 2 && parts.len() <= 16, "{} parts", parts.len());
        // Over the parts a ray down the notch's middle meets the notch's
        // floor (z = a), where the hull's top is at 2a.
        let ray = Ray::new(Point3::new(0.03, 0.02, 0.1), -Vector3::z());
        let t = compound(&parts).cast_ray(&Isometry3::identity(), &ray, 1.0, true).unwrap();
        assert!((0.1 - t - 0.02).abs() < 2e-3, "the notch's floor at {}", 0.1 - t);
        // Every part vertex is a mesh point's hull vertex: inside the U's
        // bounding box.
        for v in vertices(&parts) {
            assert!(v.x > -1e-9 && v.x < 0.06 + 1e-9 && v.z > -1e-9 && v.z < 0.04 + 1e-9, "{v}");
        }
        // At most one part asked for: no decomposition.
        assert!(decompose(&u, 1).is_none());
    }

    #[test]
    fn a_decomposition_is_computed_once_per_mesh_and_part_count() {
        let u = TriMesh::notched_block(0.021, 0.04);
        let a = convex_parts(&u, 8).unwrap();
        let b = convex_parts(&u, 8).unwrap();
        assert!(Arc::ptr_eq(&a, &b));
        let c = convex_parts(&u, 4).unwrap();
        assert!(!Arc::ptr_eq(&a, &c) && c.len() <= 8 && c.len() < a.len(), "{} and {} parts", c.len(), a.len());
    }
}
