//! Stone shape descriptors (paper IV-B), from a closed mesh at rest with
//! z up.
//!
//! The 2D descriptors come from the top-view silhouette: the convex hull
//! of the vertices projected onto the ground plane (the paper measures
//! them on photographs of stones lying on the ground; a pebble's outline is
//! convex). The 3D ones come from the mesh itself.

use super::geom2d;
use crate::geom::TriMesh;
use nalgebra::{Point2, Point3};

/// Shape descriptors of one stone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Morphology {
    /// Elongation E = W / L: silhouette width over length, measured along
    /// the silhouette's principal axes (1 for a disc, 0.5 for a 2:1
    /// ellipse).
    pub elongation: f64,
    /// Riley sphericity (D_i / D_c)^0.5 of the silhouette (1 for a disc).
    pub riley_sphericity: f64,
    /// Roundness r_s / D_i as the paper writes it, with D_i a diameter:
    /// 0.5 for a disc, b / 2a for an ellipse, near 0 for a square. (Wadell
    /// divides by the inscribed radius instead; double this to compare.)
    pub wadell_roundness: f64,
    /// Wadell's true sphericity: the surface of the sphere of equal volume
    /// over the surface (1 for a sphere, 0.806 for a cube).
    pub true_sphericity: f64,
    /// Zingg I / L from the extents along the mesh's principal axes,
    /// L >= I >= S.
    pub zingg_intermediate_long: f64,
    /// Zingg S / I.
    pub zingg_short_intermediate: f64,
    /// D_i: diameter of the largest circle inscribed in the silhouette, m.
    pub inscribed_diameter: f64,
    /// D_c: diameter of the smallest circle enclosing the silhouette, m.
    pub circumscribed_diameter: f64,
    /// r_s: radius of the silhouette's sharpest corner, m (see
    /// [`geom2d::smallest_corner_radius`]).
    pub corner_radius: f64,
}

/// The descriptors of a closed mesh whose z axis is vertical.
pub fn morphology(mesh: &TriMesh) -> Morphology {
    let projected: Vec<Point2<f64>> = mesh.vertices.iter().map(|p| Point2::new(p.x, p.y)).collect();
    let silhouette = geom2d::convex_hull(&projected);
    let (elongation, d_i, d_c, r_s) = if silhouette.len() >= 3 {
        let axes = geom2d::principal_axes(&silhouette);
        let length = geom2d::width_along(&silhouette, &axes[0]);
        let width = geom2d::width_along(&silhouette, &axes[1]);
        let (_, ri) = geom2d::max_inscribed_circle(&silhouette);
        let (_, rc) = geom2d::min_enclosing_circle(&silhouette);
        let (l, w) = if width > length { (width, length) } else { (length, width) };
        (if l > 0.0 { w / l } else { 0.0 }, 2.0 * ri, 2.0 * rc, geom2d::smallest_corner_radius(&silhouette))
    } else {
        (0.0, 0.0, 0.0, 0.0)
    };
    let volume = mesh.signed_volume().max(0.0);
    let area = mesh.area();
    let true_sphericity = if area > 0.0 { std::f64::consts::PI.cbrt() * (6.0 * volume).powf(2.0 / 3.0) / area } else { 0.0 };
    let [l, i, s] = principal_extents(mesh);
    Morphology {
        elongation,
        riley_sphericity: if d_c > 0.0 { (d_i / d_c).sqrt() } else { 0.0 },
        wadell_roundness: if d_i > 0.0 { r_s / d_i } else { 0.0 },
        true_sphericity,
        zingg_intermediate_long: if l > 0.0 { i / l } else { 0.0 },
        zingg_short_intermediate: if i > 0.0 { s / i } else { 0.0 },
        inscribed_diameter: d_i,
        circumscribed_diameter: d_c,
        corner_radius: r_s,
    }
}

/// Extents of the mesh along its principal axes of inertia, sorted
/// L >= I >= S, m. They do not change when the stone turns.
pub fn principal_extents(mesh: &TriMesh) -> [f64; 3] {
    let props = mesh.mass_properties(1.0);
    let eig = props.inertia.symmetric_eigen();
    let mut e: Vec<f64> = (0..3)
        .map(|k| {
            let axis = eig.eigenvectors.column(k).into_owned();
            let (lo, hi) = mesh.vertices.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p: &Point3<f64>| {
                let t = p.coords.dot(&axis);
                (lo.min(t), hi.max(t))
            });
            hi - lo
        })
        .collect();
    e.sort_by(|a, b| b.total_cmp(a));
    [e[0], e[1], e[2]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sphere_descriptors() {
        let r = 0.02;
        let m = morphology(&TriMesh::uv_sphere(r, 48, 96));
        assert!((m.elongation - 1.0).abs() < 0.01, "{m:?}");
        assert!((m.riley_sphericity - 1.0).abs() < 0.01, "{m:?}");
        assert!((m.wadell_roundness - 0.5).abs() < 0.01, "{m:?}");
        assert!((m.true_sphericity - 1.0).abs() < 0.01, "{m:?}");
        assert!((m.inscribed_diameter - 2.0 * r).abs() < 0.01 * r);
        assert!((m.circumscribed_diameter - 2.0 * r).abs() < 1e-9);
        assert!((m.zingg_intermediate_long - 1.0).abs() < 0.01 && (m.zingg_short_intermediate - 1.0).abs() < 0.01);
    }

    #[test]
    fn box_descriptors() {
        // 4 x 2 x 1 cm box.
        let m = morphology(&TriMesh::cuboid(0.02, 0.01, 0.005));
        assert!((m.elongation - 0.5).abs() < 1e-9, "{m:?}");
        assert!((m.inscribed_diameter - 0.02).abs() < 1e-6);
        assert!((m.circumscribed_diameter - (0.04f64.powi(2) + 0.02f64.powi(2)).sqrt()).abs() < 1e-9);
        let riley = (0.02 / (0.04f64.powi(2) + 0.02f64.powi(2)).sqrt()).sqrt();
        assert!((m.riley_sphericity - riley).abs() < 1e-4);
        // Sharp corners: the fitted radius is a fraction of the window.
        assert!(m.wadell_roundness < 0.2, "{m:?}");
        let (v, a): (f64, f64) = (0.04 * 0.02 * 0.01, 2.0 * (0.04 * 0.02 + 0.02 * 0.01 + 0.04 * 0.01));
        let psi = std::f64::consts::PI.cbrt() * (6.0 * v).powf(2.0 / 3.0) / a;
        assert!((m.true_sphericity - psi).abs() < 1e-9);
        assert!((m.zingg_intermediate_long - 0.5).abs() < 1e-9 && (m.zingg_short_intermediate - 0.5).abs() < 1e-9);
    }

    #[test]
    fn ellipsoid_descriptors() {
        // Semi-axes 2 x 1 x 0.8 cm.
        let (a, b, c) = (0.02, 0.01, 0.008);
        let m = morphology(&TriMesh::ellipsoid(a, b, c, 64, 128));
        assert!((m.elongation - b / a).abs() < 0.01, "{m:?}");
        assert!((m.riley_sphericity - (b / a).sqrt()).abs() < 0.01, "{m:?}");
        // r_s = b^2 / a at the ends of the major axis; the fit window
        // widens it somewhat, so 25 %.
        assert!((m.corner_radius - b * b / a).abs() < 0.25 * b * b / a, "{m:?}");
        assert!((m.wadell_roundness - b / (2.0 * a)).abs() < 0.25 * b / (2.0 * a), "{m:?}");
        assert!((m.zingg_intermediate_long - b / a).abs() < 0.01 && (m.zingg_short_intermediate - c / b).abs() < 0.01);
        // Knud Thomsen's surface approximation (error < 1.1 %).
        let p = 1.6075f64;
        let area = 4.0 * std::f64::consts::PI * (((a * b).powf(p) + (a * c).powf(p) + (b * c).powf(p)) / 3.0).powf(1.0 / p);
        let psi = std::f64::consts::PI.cbrt() * (6.0 * 4.0 / 3.0 * std::f64::consts::PI * a * b * c).powf(2.0 / 3.0) / area;
        assert!((m.true_sphericity - psi).abs() < 0.015, "{} vs {psi}", m.true_sphericity);
    }
}
