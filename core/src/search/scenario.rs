//! The seeded benchmark scenario "ramp-0.4m-64" shared by benches, tests
//! and the service's examples.
//!
//! - Terrain: 0.4 m x 0.4 m on a 64 x 64 grid (6.25 mm cells), an overall
//!   slope of 0.15 along +x, twelve Gaussian bumps of 1-4 cm, 1 mm uniform
//!   noise, and a 5 cm ledge at x >= 0.36 m holding t*.
//! - Corridor: the strip |y - 0.2| <= robot half-width + margin (0.1 m)
//!   along x; centre line from (0, 0.2) to t* = (0.38, 0.2).
//! - u: the exact restricted MARS on the strip (it is convex, so the
//!   shortest path inside it is the straight line): u(x) = max over y in C
//!   of h(y) - s |x - y|, brute force; u = h outside the corridor.
//! - Stone: a convex stone of 3.6 x 2.8 x 3.1 cm (the paper's mean), 80
//!   vertices on a lumpy ellipsoid, 31 g.
//! - Sampling: a 1.25 cm stride ([`BENCHMARK_STRIDE`]) gives about 440
//!   points in the gap, times 3 inits: about 1320 candidates.

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::candidate::{NoStand, Stand, StoneShapes};
use crate::stone::model::CollisionKind;
use crate::geom::heightmap::HeightMap;
use crate::geom::mesh::TriMesh;
use crate::model::{Pose2D, RobotModel};
use crate::params::Params;

/// The scenario's seed.
pub const BENCHMARK_SEED: u64 = 20200531;

/// Terrain sample stride of the scenario, m: 1.25 cm gives about 440
/// points in the gap (1 cm, the default, gives about 690).
pub const BENCHMARK_STRIDE: f64 = 0.0125;

/// Grid cells per side.
pub const GRID: usize = 64;
/// Side of the square area, m.
pub const SIDE: f64 = 0.4;
/// Stone mass, kg.
pub const STONE_MASS: f64 = 0.031;
/// Semi-axes of the stone's base ellipsoid, m (3.6 x 2.8 x 3.1 cm).
pub const STONE_SEMI_AXES: [f64; 3] = [0.018, 0.014, 0.0155];

/// A complete plan setting, owning its data.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The structure.
    pub h: HeightMap,
    /// Restricted MARS on h's grid.
    pub u: Vec<f64>,
    /// Corridor mask.
    pub corridor: Vec<bool>,
    /// Centre line.
    pub centerline: Vec<(f64, f64)>,
    /// t*.
    pub target: (f64, f64),
    /// The stone.
    pub stone: StoneShapes,
    /// The robot.
    pub robot: RobotModel,
    /// Parameters.
    pub params: Params,
    /// Request seed.
    pub seed: u64,
}

/// "The robot can drive anywhere": every stand pose is reachable as it is,
/// with no drive, for scenarios that test the planner alone.
pub fn stand_anywhere(p: &Pose2D, _stone: (f64, f64, f64)) -> Result<Stand, NoStand> {
    Ok(Stand { pose: *p, drive_length: 0.0 })
}

/// Open ground: the structure `h`, u = h + `headroom` m everywhere, the
/// whole map as the corridor, the centre line along x through the middle,
/// t* at its end; the benchmark stone, default parameters.
pub fn open_ground(h: HeightMap, headroom: f64) -> Scenario {
    let u = h.heights.iter().map(|z| z + headroom).collect();
    let corridor = vec![true; h.len()];
    let (x0, y0, x1, y1) = h.bounds();
    let ym = 0.5 * (y0 + y1);
    Scenario {
        u,
        corridor,
        centerline: vec![(x0, ym), (x1, ym)],
        target: (x1, ym),
        stone: stone(BENCHMARK_SEED, 80),
        robot: RobotModel::default(),
        params: Params::default(),
        seed: BENCHMARK_SEED,
        h,
    }
}

/// The benchmark scenario (see the module docs), with the default
/// parameters.
pub fn benchmark() -> Scenario {
    let mut rng = ChaCha8Rng::seed_from_u64(BENCHMARK_SEED);
    let cell = SIDE / GRID as f64;
    let bumps: Vec<(f64, f64, f64, f64)> = (0..12)
        .map(|_| {
            (
                rng.random_range(0.02..0.34),
                rng.random_range(0.02..0.38),
                rng.random_range(0.01..0.04),
                rng.random_range(0.015..0.035),
            )
        })
        .collect();
    let mut h = HeightMap::from_fn(GRID, GRID, cell, |x, y| {
        let ledge = if x >= 0.36 { 0.05 } else { 0.0 };
        let b: f64 = bumps.iter().map(|&(bx, by, a, s)| a * (-((x - bx).powi(2) + (y - by).powi(2)) / (2.0 * s * s)).exp()).sum();
        0.15 * x + ledge + b
    });
    for z in &mut h.heights {
        *z += rng.random_range(-0.001..0.001);
    }
    let robot = RobotModel::default();
    let mut params = Params::default();
    params.search.point_stride = BENCHMARK_STRIDE;
    let half = robot.half_width() + params.mars.corridor_margin;
    let corridor: Vec<bool> = (0..h.len())
        .map(|k| {
            let (ix, iy) = h.coords(k);
            let (_, y) = h.cell_center(ix, iy);
            (y - 0.2).abs() <= half
        })
        .collect();
    let u = strip_mars(&h, &corridor, robot.max_slope);
    let stone = stone(BENCHMARK_SEED, 80);
    Scenario {
        h,
        u,
        corridor,
        centerline: vec![(0.0, 0.2), (0.38, 0.2)],
        target: (0.38, 0.2),
        stone,
        robot,
        params,
        seed: BENCHMARK_SEED,
    }
}

/// MARS on a convex region by brute force: u(x) = max over corridor cells y
/// of h(y) - slope |x - y|; h outside the corridor.
pub fn strip_mars(h: &HeightMap, corridor: &[bool], slope: f64) -> Vec<f64> {
    let cells: Vec<(f64, f64, f64)> = (0..h.len())
        .filter(|&k| corridor[k])
        .map(|k| {
            let (ix, iy) = h.coords(k);
            let (x, y) = h.cell_center(ix, iy);
            (x, y, h.heights[k])
        })
        .collect();
    (0..h.len())
        .map(|k| {
            if !corridor[k] {
                return h.heights[k];
            }
            let (ix, iy) = h.coords(k);
            let (x, y) = h.cell_center(ix, iy);
            cells.iter().map(|&(cx, cy, z)| z - slope * (x - cx).hypot(y - cy)).fold(h.heights[k], f64::max)
        })
        .collect()
}

/// A convex stone: the convex hull of `vertices` points on a lumpy
/// ellipsoid with [`STONE_SEMI_AXES`] (Fibonacci directions, radius
/// perturbed by a smooth seeded field of +-8%), centred on its centre of
/// mass, [`STONE_MASS`] kg. The same seed with more vertices gives a finer
/// mesh of the same stone (the accuracy study's reference).
pub fn stone(seed: u64, vertices: usize) -> StoneShapes {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5709E);
    let lobes: Vec<(Vector3<f64>, f64)> = (0..6)
        .map(|_| {
            let d = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            (d.try_normalize(1e-9).unwrap_or(Vector3::z()), rng.random_range(-0.04..0.04))
        })
        .collect();
    let n = vertices.max(8);
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let [a, b, c] = STONE_SEMI_AXES;
    let points: Vec<Point3<f64>> = (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let th = golden * i as f64;
            let d = Vector3::new(r * th.cos(), r * th.sin(), z);
            let bump: f64 = lobes.iter().map(|(l, amp)| amp * (2.0 * d.dot(l).powi(2) - 1.0)).sum();
            Point3::new(a * d.x, b * d.y, c * d.z) * (1.0 + bump)
        })
        .collect();
    let (vs, tris) = parry3d_f64::transformation::convex_hull(&points);
    let mesh = TriMesh { vertices: vs, triangles: tris };
    let mp = mesh.mass_properties(1.0);
    let mesh = mesh.translated(-mp.center_of_mass.coords);
    let inertia = mp.inertia * (STONE_MASS / mp.mass);
    StoneShapes { samples: vec![mesh], mass: STONE_MASS, inertia, collision: CollisionKind::ConvexHull }
}
