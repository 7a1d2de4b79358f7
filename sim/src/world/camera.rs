//! The structure rescan from a depth camera, with occlusion.
//!
//! The paper (IV-A) keeps its map of the construction area from a single
//! overhead Kinect, fixed above the site, and the robot carries only a
//! downward camera on the arm for pickups. An overhead view sees nearly
//! every cell. Here the rescan comes from a depth camera on a mast on the
//! rover instead ([`camera_for`]), which is the harder of the two: from
//! half a metre up and behind the structure, the stones hide the cells
//! behind them, the far side of a ramp is not seen, and nothing behind the
//! rover or beyond the range is. [`Camera::overhead`] is the paper's fixed
//! camera, for comparison.
//!
//! The mast camera is a short-range depth camera of the RealSense class
//! (87 x 58 deg, 0.15 to 3.0 m; [`Camera::depth`]) tilted 45 deg down, so
//! that the robot, standing at the quarry beside the start, sees the
//! ground from about 15 cm ahead of it to beyond the target; a Kinect
//! ([`Camera::kinect`], 57 x 43 deg, 0.4 to 3.0 m) on the mast would not
//! see the first 33 cm, where the first stones go on a short site. For each cell centre, the true surface point (the
//! top of the terrain or of the stone over the centre, [`World::surface`])
//! is seen when it lies in the field of view and range and a ray from the
//! camera to it first meets the terrain or a stone within [`SEEN_TOLERANCE`]
//! of it; a seen cell gets the true height plus N(0, sigma) noise, and any
//! other cell keeps what the robot last knew of it.
//!
//! Simplified: one depth sample per cell at its centre (a real camera's
//! pixels are finer near it and coarser far away, and mix the edges of
//! stones); the noise does not grow with the distance (the Kinect's does:
//! a real far cell is worse); no missing returns on dark or steep faces.

use super::bodies::World;
use anyhow::{Result, ensure};
use cairn_core::geom::HeightMap;
use cairn_core::model::Pose2D;
use nalgebra::{Point3, Vector3};
use parry3d_f64::query::{Ray, RayCast};
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// A cell is seen when the ray meets something this close to its surface
/// point, m.
pub const SEEN_TOLERANCE: f64 = 0.003;
/// The mast camera's height above the ground under the rover, m.
pub const MAST_HEIGHT: f64 = 0.5;
/// The mast camera's tilt below the horizontal, rad (45 deg: with the
/// depth camera's 58 deg, the view starts about 0.14 m ahead of the rover
/// on flat ground).
pub const MAST_TILT: f64 = 45.0 * std::f64::consts::PI / 180.0;

/// A depth camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// Optical centre, world m.
    pub position: Point3<f64>,
    /// Heading of the optical axis, rad from +x.
    pub yaw: f64,
    /// Angle of the optical axis below the horizontal, rad.
    pub tilt: f64,
    /// Full horizontal field of view, rad.
    pub hfov: f64,
    /// Full vertical field of view, rad.
    pub vfov: f64,
    /// Nearest and farthest depth, m.
    pub min_range: f64,
    /// m.
    pub max_range: f64,
}

impl Camera {
    /// A Kinect (57 x 43 deg, 0.4 to 3.0 m) at `position` looking along
    /// `yaw`, tilted `tilt` below the horizontal.
    pub fn kinect(position: Point3<f64>, yaw: f64, tilt: f64) -> Self {
        Self { position, yaw, tilt, hfov: 57f64.to_radians(), vfov: 43f64.to_radians(), min_range: 0.4, max_range: 3.0 }
    }

    /// A short-range depth camera (87 x 58 deg, 0.15 to 3.0 m, the
    /// RealSense D435's depth stream) at `position` looking along `yaw`,
    /// tilted `tilt` below the horizontal.
    pub fn depth(position: Point3<f64>, yaw: f64, tilt: f64) -> Self {
        Self { position, yaw, tilt, hfov: 87f64.to_radians(), vfov: 58f64.to_radians(), min_range: 0.15, max_range: 3.0 }
    }

    /// The paper's fixed overhead Kinect: `height` above (x, y), looking
    /// straight down.
    pub fn overhead(x: f64, y: f64, height: f64) -> Self {
        Self::kinect(Point3::new(x, y, height), 0.0, std::f64::consts::FRAC_PI_2)
    }

    /// The optical axis and the camera's left and up axes.
    fn axes(&self) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let (sy, cy) = self.yaw.sin_cos();
        let (st, ct) = self.tilt.sin_cos();
        let f = Vector3::new(cy * ct, sy * ct, -st);
        let l = Vector3::new(-sy, cy, 0.0);
        (f, l, f.cross(&l))
    }

    /// True when the point is in the field of view and range.
    pub fn in_view(&self, p: &Point3<f64>) -> bool {
        let d = p - self.position;
        let r = d.norm();
        if !(self.min_range..=self.max_range).contains(&r) {
            return false;
        }
        let (f, l, u) = self.axes();
        let z = d.dot(&f);
        z > 0.0 && (d.dot(&l) / z).atan().abs() <= 0.5 * self.hfov && (d.dot(&u) / z).atan().abs() <= 0.5 * self.vfov
    }
}

/// The mast depth camera of a rover at `rover_pose` standing on ground at
/// `ground_z`: [`MAST_HEIGHT`] over the rover's centre, looking along its
/// heading, [`MAST_TILT`] down.
pub fn camera_for(rover_pose: &Pose2D, ground_z: f64) -> Camera {
    Camera::depth(Point3::new(rover_pose.x, rover_pose.y, ground_z + MAST_HEIGHT), rover_pose.yaw, MAST_TILT)
}

/// A rescan.
#[derive(Debug, Clone)]
pub struct CameraScan {
    /// The height map: seen cells measured, the others as last known.
    pub map: HeightMap,
    /// Per cell (the map's flat index), whether the camera saw it.
    pub seen: Vec<bool>,
}

impl CameraScan {
    /// How many cells the camera saw.
    pub fn seen_count(&self) -> usize {
        self.seen.iter().filter(|s| **s).count()
    }
}

impl World {
    /// The structure as `camera` sees it; cells it does not see keep
    /// `last_known`'s heights (which must be on the terrain's grid). See
    /// the module docs.
    pub fn camera_scan(&self, camera: &Camera, last_known: &HeightMap, noise_sigma: f64, rng: &mut impl Rng) -> Result<CameraScan> {
        let g = &self.ground;
        ensure!(
            last_known.nx == g.nx && last_known.ny == g.ny && (last_known.cell - g.cell).abs() < 1e-12,
            "the last known map is not on the terrain's grid"
        );
        let noise = Normal::new(0.0, noise_sigma.max(0.0))?;
        let truth = self.surface();
        let mut map = last_known.clone();
        let mut seen = vec![false; truth.len()];
        let colliders: Vec<_> = self.colliders.iter().map(|(_, c)| (c, c.compute_aabb())).collect();
        for (i, s) in seen.iter_mut().enumerate() {
            let (ix, iy) = truth.coords(i);
            let (x, y) = truth.cell_center(ix, iy);
            let target = Point3::new(x, y, truth.heights[i]);
            if !camera.in_view(&target) {
                continue;
            }
            let d = target - camera.position;
            let dist = d.norm();
            let ray = Ray::new(camera.position, d / dist);
            let reach = dist + 2.0 * SEEN_TOLERANCE;
            let mut first = f64::INFINITY;
            for (c, aabb) in &colliders {
                if aabb.cast_local_ray(&ray, first.min(reach), true).is_none() {
                    continue;
                }
                if let Some(t) = c.shape().cast_ray(c.position(), &ray, first.min(reach), true) {
                    first = first.min(t);
                }
            }
            // Nothing in the way (a ray through a mesh's edge may slip by the
            // target itself) or the first hit at the target: seen.
            if first >= dist - SEEN_TOLERANCE {
                *s = true;
                map.heights[i] = truth.heights[i] + noise.sample(rng);
            }
        }
        Ok(CameraScan { map, seen })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cairn_core::geom::TriMesh;
    use nalgebra::Isometry3;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    const UNKNOWN: f64 = -1.0;

    fn cell(m: &HeightMap, x: f64, y: f64) -> usize {
        let (ix, iy) = m.cell_of(x, y).unwrap();
        m.index(ix, iy)
    }

    #[test]
    fn a_tall_box_hides_the_cells_behind_it_and_nothing_behind_the_camera_is_seen() {
        let mut w = World::new(HeightMap::flat(100, 50, 0.01, 0.0));
        // A box 2 cm deep, 10 cm wide, 10 cm tall, its back face at x = 0.51.
        let mesh = TriMesh::cuboid(0.01, 0.05, 0.05);
        let shape = World::shape(&mesh).unwrap();
        let p = w.lower_to_contact(&shape, &Isometry3::translation(0.5, 0.25, 0.06));
        w.release("box", &mesh, 2300.0, &p);
        let camera = camera_for(&Pose2D { x: 0.1, y: 0.25, yaw: 0.0 }, 0.0);
        let last = HeightMap::flat(100, 50, 0.01, UNKNOWN);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let scan = w.camera_scan(&camera, &last, 0.0, &mut rng).unwrap();
        let m = &scan.map;
        // The shadow: the ray over the box's top back edge (0.51, 0.1) from
        // (0.1, 0.5) meets the ground at x = 0.51 + 0.1 * 0.41 / 0.4.
        let shadow_end = 0.51 + 0.1 * 0.41 / 0.4;
        for x in [0.525, 0.545, 0.565, 0.585, shadow_end - 0.01] {
            let i = cell(m, x, 0.245);
            assert!(!scan.seen[i] && m.heights[i] == UNKNOWN, "x {x}: {}", m.heights[i]);
        }
        // In front of the box and beyond the shadow, seen.
        for x in [0.455, 0.475, shadow_end + 0.015, 0.80] {
            let i = cell(m, x, 0.245);
            assert!(scan.seen[i] && m.heights[i].abs() < 1e-9, "x {x}: {}", m.heights[i]);
        }
        // The box's top is seen, at its height.
        let i = cell(m, 0.505, 0.245);
        assert!(scan.seen[i] && (m.heights[i] - 0.1).abs() < 2e-3, "{}", m.heights[i]);
        // Behind and right under the camera: nothing.
        for x in [0.005, 0.055, 0.095, 0.155] {
            let i = cell(m, x, 0.245);
            assert!(!scan.seen[i] && m.heights[i] == UNKNOWN, "x {x}");
        }
        assert!(scan.seen_count() > 500 && scan.seen_count() < m.len(), "{}", scan.seen_count());
    }

    #[test]
    fn the_noise_is_on_the_seen_cells_only() {
        let w = World::new(HeightMap::flat(100, 50, 0.01, 0.0));
        let camera = camera_for(&Pose2D { x: 0.1, y: 0.25, yaw: 0.0 }, 0.0);
        let last = HeightMap::flat(100, 50, 0.01, UNKNOWN);
        let scan = w.camera_scan(&camera, &last, 0.002, &mut ChaCha8Rng::seed_from_u64(2)).unwrap();
        let seen: Vec<f64> = (0..last.len()).filter(|&i| scan.seen[i]).map(|i| scan.map.heights[i]).collect();
        let mean = seen.iter().sum::<f64>() / seen.len() as f64;
        let sd = (seen.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / seen.len() as f64).sqrt();
        assert!(mean.abs() < 3e-4 && (sd / 0.002 - 1.0).abs() < 0.1, "mean {mean}, sd {sd}");
        assert!((0..last.len()).filter(|&i| !scan.seen[i]).all(|i| scan.map.heights[i] == UNKNOWN));
    }

    #[test]
    fn the_overhead_camera_sees_the_flat_site_below_it() {
        let w = World::new(HeightMap::flat(100, 50, 0.01, 0.0));
        let last = HeightMap::flat(100, 50, 0.01, UNKNOWN);
        let scan = w.camera_scan(&Camera::overhead(0.5, 0.25, 1.5), &last, 0.0, &mut ChaCha8Rng::seed_from_u64(3)).unwrap();
        // 57 deg at 1.5 m covers 1.63 m, 43 deg 1.18 m: the whole map.
        assert_eq!(scan.seen_count(), last.len());
    }
}
