//! A virtual depth camera: ray-casts a true stone mesh lying on the ground
//! plane z = 0 and returns the visible surface as a noisy point cloud.
//!
//! Shared by the tests, the quality command and the simulated world. The
//! paper's camera (III-B, IV-A) is 1.5 m from the pick area, looking at
//! the stones at -30 deg, and sees fewer than 100 points per stone.
//! [`Camera::paper`] reads the -30 deg as the tilt of the optical axis from
//! the vertical (an "angled top view", 60 deg below the horizon), and takes
//! the depth resolution of a Kinect v1 (320 x 240 over 57 x 43 deg, 4.7 mm
//! per pixel at 1.5 m), which gives 20 to 90 points on the paper's 2 to
//! 7 cm stones.

use super::model::Scan;
use crate::geom::TriMesh;
use nalgebra::{Point3, Vector3};
use parry3d_f64::query::{Ray, RayCast};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// A pinhole depth camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// Optical centre, m.
    pub position: Point3<f64>,
    /// A point on the optical axis.
    pub look_at: Point3<f64>,
    /// Roughly up in the image (must not be parallel to the axis).
    pub up: Vector3<f64>,
    /// Horizontal field of view, rad.
    pub h_fov: f64,
    /// Vertical field of view, rad.
    pub v_fov: f64,
    /// Pixels per row.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Longest range the sensor reports, m.
    pub max_range: f64,
}

/// Distance from the paper's camera to the pick area, m (IV-A).
pub const PAPER_DISTANCE_M: f64 = 1.5;
/// Tilt of the paper's optical axis from the vertical, rad (IV-A's
/// -30 deg, read as an angled top view).
pub const PAPER_TILT_RAD: f64 = std::f64::consts::PI / 6.0;
/// Range noise sigma of the virtual sensor by default, m.
pub const DEFAULT_NOISE_SIGMA_M: f64 = 0.001;

impl Camera {
    /// The paper's camera: [`PAPER_DISTANCE_M`] from `target`, its axis
    /// [`PAPER_TILT_RAD`] from the vertical, seen from the horizontal
    /// direction `azimuth` (rad from +x: the camera stands on that side of
    /// the target), 320 x 240 pixels over 57 x 43 deg.
    pub fn paper(target: Point3<f64>, azimuth: f64) -> Self {
        let (s, c) = PAPER_TILT_RAD.sin_cos();
        let offset = Vector3::new(s * azimuth.cos(), s * azimuth.sin(), c) * PAPER_DISTANCE_M;
        Self {
            position: target + offset,
            look_at: target,
            up: Vector3::z(),
            h_fov: 57f64.to_radians(),
            v_fov: 43f64.to_radians(),
            width: 320,
            height: 240,
            max_range: 4.0,
        }
    }

    /// Unit ray directions of every pixel, row by row.
    fn rays(&self) -> impl Iterator<Item = Vector3<f64>> + '_ {
        let forward = (self.look_at - self.position).normalize();
        let right = forward.cross(&self.up).normalize();
        let up = right.cross(&forward);
        let (tx, ty) = ((self.h_fov * 0.5).tan(), (self.v_fov * 0.5).tan());
        (0..self.height).flat_map(move |j| {
            (0..self.width).map(move |i| {
                let x = (2.0 * (i as f64 + 0.5) / self.width as f64 - 1.0) * tx;
                let y = (1.0 - 2.0 * (j as f64 + 0.5) / self.height as f64) * ty;
                (forward + right * x + up * y).normalize()
            })
        })
    }
}

/// A noise-free ray hit on the mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Where the ray met the surface, m.
    pub point: Point3<f64>,
    /// The ray's unit direction.
    pub dir: Vector3<f64>,
    /// Range from the camera, m.
    pub range: f64,
    /// Outward unit normal of the triangle hit.
    pub normal: Vector3<f64>,
}

/// The first hit of every pixel ray on `mesh` (which should lie on the
/// ground, z >= 0); rays that meet the ground first or miss are dropped.
pub fn hits(mesh: &TriMesh, camera: &Camera) -> Vec<Hit> {
    let Ok(shape) = parry3d_f64::shape::TriMesh::new(mesh.vertices.clone(), mesh.triangles.clone()) else {
        return Vec::new();
    };
    // Bounding sphere, to skip the rays that cannot hit.
    let (lo, hi) = mesh.aabb();
    let centre = nalgebra::center(&lo, &hi);
    let radius = (hi - lo).norm() * 0.5;
    let origin = camera.position;
    camera
        .rays()
        .filter_map(|dir| {
            let oc = centre - origin;
            let along = oc.dot(&dir);
            if oc.norm_squared() - along * along > radius * radius {
                return None;
            }
            let hit = shape.cast_local_ray_and_get_normal(&Ray::new(origin, dir), camera.max_range, false)?;
            let range = hit.time_of_impact;
            let point = origin + dir * range;
            // The ground (z = 0) occludes what is below it.
            if dir.z < 0.0 && origin.z > 0.0 && point.z < -1e-12 {
                return None;
            }
            let normal = if hit.normal.dot(&dir) > 0.0 { -hit.normal } else { hit.normal };
            Some(Hit { point, dir, range, normal })
        })
        .collect()
}

/// A scan of `mesh` lying on the ground z = 0: every hit moved along its
/// ray by Gaussian range noise of `noise_sigma` (m), drawn from a ChaCha8
/// stream seeded by `seed`. The scan records the ground, the sensor origin
/// and the noise.
pub fn scan(mesh: &TriMesh, camera: &Camera, noise_sigma: f64, seed: u64) -> Scan {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, noise_sigma.max(0.0)).unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("zero sigma"));
    let points = hits(mesh, camera).into_iter().map(|h| camera.position + h.dir * (h.range + noise.sample(&mut rng))).collect();
    Scan { points, ground: (Vector3::z(), 0.0), sensor_origin: Some(camera.position), noise_sigma }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sees_only_the_surfaces_facing_the_camera() {
        // A 3 cm cube resting on the ground, camera on the +x side.
        let cube = TriMesh::cuboid(0.015, 0.015, 0.015).translated(Vector3::new(0.0, 0.0, 0.015));
        let cam = Camera::paper(Point3::new(0.0, 0.0, 0.015), 0.0);
        let h = hits(&cube, &cam);
        assert!(h.len() >= 20 && h.len() < 100, "{} hits", h.len());
        let mut top = 0;
        let mut side = 0;
        for hit in &h {
            // Front-facing only.
            assert!(hit.normal.dot(&(cam.position - hit.point)) > 0.0);
            if hit.normal.z > 0.9 {
                top += 1;
            } else {
                // The only visible side faces +x; -x, +-y and the bottom are hidden.
                assert!(hit.normal.x > 0.9, "{:?}", hit.normal);
                side += 1;
            }
            assert!(hit.point.x > -0.015 - 1e-9 && hit.point.z > -1e-9);
        }
        assert!(top > 0 && side > 0 && top > side, "top {top}, side {side}");
    }

    #[test]
    fn noise_is_seeded_and_along_the_rays() {
        let sphere = TriMesh::uv_sphere(0.02, 24, 48).translated(Vector3::new(0.0, 0.0, 0.02));
        let cam = Camera::paper(Point3::new(0.0, 0.0, 0.02), 1.0);
        let a = scan(&sphere, &cam, 0.001, 5);
        let b = scan(&sphere, &cam, 0.001, 5);
        let c = scan(&sphere, &cam, 0.001, 6);
        assert_eq!(a, b);
        assert_ne!(a.points, c.points);
        let clean = scan(&sphere, &cam, 0.0, 5);
        let mut sq = 0.0;
        for (p, q) in a.points.iter().zip(&clean.points) {
            let d = p - q;
            // Along the ray: parallel to (q - camera).
            assert!(d.cross(&(q - cam.position).normalize()).norm() < 1e-9);
            sq += d.norm_squared();
        }
        let rms = (sq / a.points.len() as f64).sqrt();
        assert!(rms > 0.0005 && rms < 0.0015, "rms {rms}");
    }
}
