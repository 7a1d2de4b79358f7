//! The collision shape of a true stone: its real mesh, concave where the
//! mesh is.
//!
//! A convex hull fills a stone's notches and hollows, so a stone (or a
//! wheel) resting in a notch sits higher on the hull than on the stone, and
//! two stones that would interlock slide apart instead. The shape is
//! therefore a convex decomposition of the mesh (parry's VHACD) where the
//! mesh is concave, and the hull only where that costs nothing:
//!
//! - A mesh whose hull's volume is within [`NEARLY_CONVEX`] (3 %) of its own
//!   volume is its hull: a decomposition would change contacts by less than
//!   the release noise.
//! - Otherwise the planner's own decomposition
//!   ([`cairn_core::physics::compound`]: VHACD at a voxel resolution of 24
//!   over the stone's longest side, concavity 0.002, [`MAX_PARTS`] parts
//!   asked for and up to twice as many given, each the exact hull of the
//!   mesh in its voxels), so that a
//!   concave stone the planner simulates as a compound meets the same
//!   parts here. The parts may overlap a little and reach a few voxels
//!   into a notch (a 2 cm notch in a 6 cm test U is about 5 mm shallower
//!   than the mesh's): the shape is between the mesh and its hull, never
//!   kinder than the hull.
//! - When VHACD fails (fewer than two parts, or a panic, which has been
//!   seen in this project on some meshes: it is caught) the shape is the
//!   hull.
//!
//! The stone's mass properties come from the mesh itself (see
//! [`super::World`]), not from the parts.
//!
//! Each shape is computed once per mesh: the cache is keyed by the mesh's
//! exact content (vertex bits and triangles), so the lowering and the
//! release of one stone, which both ask for it, share one decomposition.
//!
//! Cost: see [`COST_NOTE`] and docs/BENCHMARKS.md (`cargo bench -p
//! cairn-sim --bench world`).

use cairn_core::geom::TriMesh;
use cairn_core::physics::compound;
use parry3d_f64::shape::SharedShape;
use std::collections::HashMap;
use std::sync::{Mutex, OnceLock};

/// A mesh whose hull is at most this much larger (by volume) is its hull.
pub const NEARLY_CONVEX: f64 = 0.03;

/// Convex parts asked of VHACD per stone (parry gives up to twice as
/// many); the planner's `search.compound_parts` at 8 asks the same.
pub const MAX_PARTS: u32 = 8;

/// The measured cost of the shapes; kept in the docs.
pub const COST_NOTE: &str = "all 32 shipped stones are concave (hull 8-21 % over the mesh) and are decomposed, into 8-15 parts, \
    in 0.06-0.29 s each (median 0.16 s); see docs/BENCHMARKS.md for `cargo bench -p cairn-sim --bench world`";

/// Why a shape is what it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// The hull: the mesh is nearly convex.
    NearlyConvex,
    /// The convex parts of a decomposition.
    Decomposed,
    /// The hull because the decomposition failed or panicked.
    Fallback,
}

/// The shape of `mesh` and why; `None` when it has no hull (degenerate).
pub fn compute(mesh: &TriMesh) -> Option<(SharedShape, Kind)> {
    let hull = SharedShape::convex_hull(&mesh.vertices)?;
    let volume = mesh.signed_volume().abs();
    let hull_volume = hull.mass_properties(1.0).mass();
    if volume <= 0.0 || hull_volume <= volume * (1.0 + NEARLY_CONVEX) {
        return Some((hull, Kind::NearlyConvex));
    }
    match compound::decompose(mesh, MAX_PARTS) {
        Some(parts) => Some((compound::compound(&parts), Kind::Decomposed)),
        None => Some((hull, Kind::Fallback)),
    }
}

type Cache = Mutex<HashMap<u64, Option<SharedShape>>>;

fn cache() -> &'static Cache {
    static CACHE: OnceLock<Cache> = OnceLock::new();
    CACHE.get_or_init(|| Mutex::new(HashMap::new()))
}

/// [`compute`]'s shape, computed once per mesh content.
pub fn cached(mesh: &TriMesh) -> Option<SharedShape> {
    let k = compound::mesh_key(mesh);
    if let Some(s) = cache().lock().unwrap_or_else(std::sync::PoisonError::into_inner).get(&k) {
        return s.clone();
    }
    let s = compute(mesh).map(|(s, _)| s);
    cache().lock().unwrap_or_else(std::sync::PoisonError::into_inner).insert(k, s.clone());
    s
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use nalgebra::Point3;

    /// The test U ([`TriMesh::notched_block`]), checked.
    pub(crate) fn u_mesh(a: f64, depth: f64) -> TriMesh {
        let mesh = TriMesh::notched_block(a, depth);
        assert!(mesh.validate_closed().is_ok());
        assert!((mesh.signed_volume() - 5.0 * a * a * depth).abs() < 1e-12, "{}", mesh.signed_volume());
        mesh
    }

    #[test]
    fn a_u_is_decomposed_and_a_box_is_its_hull() {
        let u = u_mesh(0.02, 0.04);
        let (s, kind) = compute(&u).unwrap();
        assert_eq!(kind, Kind::Decomposed);
        // The union of the parts has about the U's volume, far from the
        // hull's 6 a^2 d (the notch filled): over the parts, a ray down the
        // notch's middle meets the notch's floor.
        let ray = parry3d_f64::query::Ray::new(Point3::new(0.03, 0.02, 0.1), -nalgebra::Vector3::z());
        let t = s.cast_ray(&nalgebra::Isometry3::identity(), &ray, 1.0, true).unwrap();
        assert!((0.1 - t - 0.02).abs() < 2e-3, "the notch's floor at {}", 0.1 - t);
        let (_, kind) = compute(&TriMesh::cuboid(0.02, 0.01, 0.01)).unwrap();
        assert_eq!(kind, Kind::NearlyConvex);
    }

    #[test]
    fn the_shape_is_computed_once_per_mesh() {
        let u = u_mesh(0.021, 0.04);
        let a = cached(&u).unwrap();
        let b = cached(&u).unwrap();
        assert!(std::ptr::addr_eq(&*a.0, &*b.0));
    }
}
