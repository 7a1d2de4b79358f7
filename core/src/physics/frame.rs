//! Frame conversion between Cairn's world (z up) and parry's heightfield.
//!
//! parry 0.25's `HeightField` lives in its own local frame: y is up, the
//! matrix rows run along local z and the columns along local x, and the
//! field is centred on the local origin, spanning `[-scale/2, scale/2]`.
//! Cairn's height maps have z up and are indexed `heights[iy * nx + ix]`.
//!
//! The map from local to world used here is the cyclic permutation
//! `(x_l, y_l, z_l) -> (z_l, x_l, y_l)`: a proper rotation (determinant +1),
//! so rows become world x, columns world y and heights world z with no
//! mirror image. The patch's matrix is therefore filled as
//! `m[(i, j)] = h(ix0 + i, iy0 + j)`.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::na::DMatrix;
use parry3d_f64::shape::{HeightField, SharedShape};

use crate::geom::heightmap::HeightMap;

/// A rectangular piece of a height map as a parry heightfield placed in the
/// world frame.
#[derive(Clone)]
pub struct TerrainPatch {
    /// The heightfield shape, in its local (y up) frame.
    pub shape: SharedShape,
    /// Pose of the heightfield's local frame in the world.
    pub pose: Isometry3<f64>,
    /// World x, y of the patch's lower corner (first cell centre), m.
    pub min: (f64, f64),
    /// World x, y of the patch's upper corner (last cell centre), m.
    pub max: (f64, f64),
    /// Lowest height in the patch, m.
    pub min_z: f64,
}

/// The rotation taking heightfield-local axes to world axes: local x to
/// world y, local y (up) to world z, local z to world x.
pub fn heightfield_rotation() -> UnitQuaternion<f64> {
    let m = Matrix3::new(
        0.0, 0.0, 1.0, //
        1.0, 0.0, 0.0, //
        0.0, 1.0, 0.0,
    );
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

impl TerrainPatch {
    /// The cells of `h` within `half` metres (in x and in y) of `(cx, cy)`,
    /// clamped to the map. `None` when fewer than 2 x 2 cells remain (the
    /// point is off the map or the map is too small).
    pub fn around(h: &HeightMap, cx: f64, cy: f64, half: f64) -> Option<Self> {
        if h.nx < 2 || h.ny < 2 || !(cx.is_finite() && cy.is_finite()) {
            return None;
        }
        let lo_x = ((cx - half - h.origin_x) / h.cell).floor().max(0.0) as usize;
        let hi_x = (((cx + half - h.origin_x) / h.cell).ceil().max(0.0) as usize).min(h.nx - 1);
        let lo_y = ((cy - half - h.origin_y) / h.cell).floor().max(0.0) as usize;
        let hi_y = (((cy + half - h.origin_y) / h.cell).ceil().max(0.0) as usize).min(h.ny - 1);
        if hi_x <= lo_x || hi_y <= lo_y {
            return None;
        }
        Some(Self::from_cells(h, lo_x, hi_x, lo_y, hi_y))
    }

    /// The patch spanning cells `lo_x..=hi_x` by `lo_y..=hi_y` (at least two
    /// of each).
    pub fn from_cells(h: &HeightMap, lo_x: usize, hi_x: usize, lo_y: usize, hi_y: usize) -> Self {
        let rows = hi_x - lo_x + 1;
        let cols = hi_y - lo_y + 1;
        let mut min_z = f64::INFINITY;
        let m = DMatrix::from_fn(rows, cols, |i, j| {
            let z = h.at(lo_x + i, lo_y + j);
            min_z = min_z.min(z);
            z
        });
        let scale = Vector3::new((cols - 1) as f64 * h.cell, 1.0, (rows - 1) as f64 * h.cell);
        let min = h.cell_center(lo_x, lo_y);
        let max = h.cell_center(hi_x, hi_y);
        let centre = Translation3::new(0.5 * (min.0 + max.0), 0.5 * (min.1 + max.1), 0.0);
        Self {
            shape: SharedShape::new(HeightField::new(m, scale)),
            pose: Isometry3::from_parts(centre, heightfield_rotation()),
            min,
            max,
            min_z,
        }
    }

    /// True when `(x, y)` lies over the patch.
    pub fn covers(&self, x: f64, y: f64) -> bool {
        x >= self.min.0 && x <= self.max.0 && y >= self.min.1 && y <= self.max.1
    }
}

/// A pose from a position and a unit quaternion.
pub fn isometry(position: Vector3<f64>, rotation: UnitQuaternion<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(position), rotation)
}

#[cfg(test)]
mod tests {
    use super::*;
    use parry3d_f64::query::Ray;
    use nalgebra::Point3;

    #[test]
    fn rotation_is_the_cyclic_permutation() {
        let r = heightfield_rotation();
        assert!((r * Vector3::x() - Vector3::y()).norm() < 1e-12);
        assert!((r * Vector3::y() - Vector3::z()).norm() < 1e-12);
        assert!((r * Vector3::z() - Vector3::x()).norm() < 1e-12);
    }

    /// On a plane the heightfield's triangles are exact, so a vertical ray
    /// must hit at the plane's height: this checks axes, signs and offsets.
    #[test]
    fn vertical_rays_hit_the_plane_height() {
        let mut h = HeightMap::from_fn(20, 15, 0.01, |x, y| 0.2 * x - 0.5 * y + 0.03);
        h.origin_x = -0.05;
        h.origin_y = 0.02;
        // Re-evaluate after moving the origin.
        for iy in 0..h.ny {
            for ix in 0..h.nx {
                let (x, y) = h.cell_center(ix, iy);
                let i = h.index(ix, iy);
                h.heights[i] = 0.2 * x - 0.5 * y + 0.03;
            }
        }
        let p = TerrainPatch::around(&h, 0.02, 0.08, 0.03).unwrap();
        for &(x, y) in &[(0.0, 0.06), (0.031, 0.095), (0.012, 0.071)] {
            assert!(p.covers(x, y));
            let ray = Ray::new(Point3::new(x, y, 1.0), -Vector3::z());
            let toi = p.shape.cast_ray(&p.pose, &ray, 10.0, true).expect("ray must hit");
            let z = 1.0 - toi;
            assert!((z - (0.2 * x - 0.5 * y + 0.03)).abs() < 1e-9, "hit {z} at ({x}, {y})");
        }
        // Off the patch: no hit.
        let ray = Ray::new(Point3::new(0.2, 0.08, 1.0), -Vector3::z());
        assert!(p.shape.cast_ray(&p.pose, &ray, 10.0, true).is_none());
    }
}
