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
//! - Otherwise VHACD at [`PARAMS`]: a voxel resolution of 24 over the
//!   stone's longest side (about 1.5 mm for a paper stone), concavity 0.002
//!   (relative to the stone's size), [`MAX_PARTS`] parts asked for (VHACD
//!   gives 8 to 15 for the shipped stones), each the
//!   exact hull of the mesh vertices in its voxels. The parts may overlap a
//!   little and reach a few voxels into a notch (a 2 cm notch in a 6 cm
//!   test U is about 5 mm shallower than the mesh's): the shape is between the mesh and its hull, never
//!   kinder than the hull.
//! - When VHACD fails (no parts, or a panic, which has been seen in this
//!   project on some meshes: it is caught) the shape is the hull.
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
use nalgebra::Point3;
use parry3d_f64::shape::SharedShape;
use parry3d_f64::transformation::vhacd::{VHACD, VHACDParameters};
use std::collections::HashMap;
use std::hash::{Hash, Hasher};
use std::sync::{Mutex, OnceLock};

/// A mesh whose hull is at most this much larger (by volume) is its hull.
pub const NEARLY_CONVEX: f64 = 0.03;

/// Most convex parts per stone.
pub const MAX_PARTS: u32 = 8;

/// The measured cost of the shapes; kept in the docs.
pub const COST_NOTE: &str = "all 32 shipped stones are concave (hull 8-21 % over the mesh) and are decomposed, into 8-15 parts, \
    in 0.06-0.29 s each (median 0.16 s); see docs/BENCHMARKS.md for `cargo bench -p cairn-sim --bench world`";

/// The VHACD parameters used for stones.
pub fn params() -> VHACDParameters {
    VHACDParameters { resolution: 24, concavity: 0.002, max_convex_hulls: MAX_PARTS, ..VHACDParameters::default() }
}

/// [`params`], for the docs.
pub const PARAMS: &str = "resolution 24, concavity 0.002, at most 8 parts, flood fill, hull approximation";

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
    match decompose(mesh) {
        Some(parts) if parts.len() >= 2 => Some((SharedShape::compound(parts), Kind::Decomposed)),
        _ => Some((hull, Kind::Fallback)),
    }
}

/// The convex parts, `None` on failure (a panic included).
fn decompose(mesh: &TriMesh) -> Option<Vec<(nalgebra::Isometry3<f64>, SharedShape)>> {
    let params = params();
    let run = || {
        let d = VHACD::decompose(&params, &mesh.vertices, &mesh.triangles, true);
        d.compute_exact_convex_hulls(&mesh.vertices, &mesh.triangles)
            .into_iter()
            .filter_map(|(points, _)| SharedShape::convex_hull(&points))
            .map(|s| (nalgebra::Isometry3::identity(), s))
            .collect::<Vec<_>>()
    };
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(run)).ok()
}

fn key(mesh: &TriMesh) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    for p in &mesh.vertices {
        let p: &Point3<f64> = p;
        p.x.to_bits().hash(&mut h);
        p.y.to_bits().hash(&mut h);
        p.z.to_bits().hash(&mut h);
    }
    mesh.triangles.hash(&mut h);
    h.finish()
}

type Cache = Mutex<HashMap<u64, Option<SharedShape>>>;

fn cache() -> &'static Cache {
    static CACHE: OnceLock<Cache> = OnceLock::new();
    CACHE.get_or_init(|| Mutex::new(HashMap::new()))
}

/// [`compute`]'s shape, computed once per mesh content.
pub fn cached(mesh: &TriMesh) -> Option<SharedShape> {
    let k = key(mesh);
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

    /// A U: a `3a` x `2a` block (x, z) with an `a` x `a` notch in the middle
    /// of its top, `depth` long along y; its lowest face on z = 0.
    pub(crate) fn u_mesh(a: f64, depth: f64) -> TriMesh {
        let outline = [(0.0, 0.0), (3.0, 0.0), (3.0, 2.0), (2.0, 2.0), (2.0, 1.0), (1.0, 1.0), (1.0, 2.0), (0.0, 2.0)];
        let n = outline.len() as u32;
        let mut vertices: Vec<Point3<f64>> = outline.iter().map(|&(x, z)| Point3::new(a * x, 0.0, a * z)).collect();
        vertices.extend(outline.iter().map(|&(x, z)| Point3::new(a * x, depth, a * z)));
        // The cap, counter-clockwise in (x, z): its normal is -y.
        let cap = [[0, 1, 4], [0, 4, 5], [1, 2, 3], [1, 3, 4], [0, 5, 6], [0, 6, 7]];
        let mut triangles: Vec<[u32; 3]> = cap.to_vec();
        triangles.extend(cap.iter().map(|t| [t[0] + n, t[2] + n, t[1] + n]));
        for i in 0..n {
            let j = (i + 1) % n;
            triangles.push([i, i + n, j + n]);
            triangles.push([i, j + n, j]);
        }
        let mesh = TriMesh { vertices, triangles };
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
