//! Initial terrains for the paper's five experiment kinds (Table I, IV-C).
//!
//! Every terrain is a 1.0 x 0.5 m area on 1 cm cells: the robot starts on
//! the ground at x = 0.15 m facing +x, and the target area is on top of a
//! raised platform that begins near x = 0.70 m. The platform's front face
//! is a vertical step of the target height, which the robot cannot climb;
//! the robot has to build a ramp up to it. The kinds differ in what lies in
//! between and beside:
//!
//! 1. [`Kind::Unstructured`]: smooth random bumps (about +-1.5 cm) with
//!    millimetre roughness and a ragged platform edge; target 13 cm.
//! 2. [`Kind::UnstructuredOther`]: another draw of the same, with larger
//!    bumps and a few embedded rocks; target 13 cm.
//! 3. [`Kind::RampAndPit`]: a small natural ramp up to 6 cm, then a pit
//!    4 cm deep in front of a platform at 18 cm.
//! 4. [`Kind::FlatNoSupport`]: flat ground, nothing beside the ramp to hold
//!    stones in; target 13 cm.
//! 5. [`Kind::UnevenWithSupports`]: rougher ground with a wall on either
//!    side of the approach that stones can lean on; 13 cm. See
//!    [`wall_height`]: each wall's foot is on the edge of the ramp's
//!    corridor (the rover's half-width plus the 1 cm margin of the
//!    experiment sites, 9 cm off the approach's centre line y = 0.25 m),
//!    so stones deposited at the corridor's edge rest against the wall,
//!    as in the paper's experiment 5. The wall rises at 45 deg from its
//!    foot to 4 cm, 13 cm off the centre line, and from there is a
//!    vertical face 2 cm above the target: the rover's 16 cm footprint
//!    fits between the feet with 1 cm either side, and the sim rover's
//!    4 cm sphere wheels (at 7 cm off its centre line) clear the 45 deg
//!    faces by 2.4 mm when it drives on the centre line, and the vertical
//!    faces always. A rover off the centre line rubs a wheel on a wall.
//!
//! The terrain is deterministic under its seed.

use cairn_core::geom::HeightMap;
use cairn_core::model::Pose2D;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// One of the paper's experiment kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kind {
    /// Experiment 1: unstructured ground, target 13 cm.
    Unstructured,
    /// Experiment 2: another unstructured ground, target 13 cm.
    UnstructuredOther,
    /// Experiment 3: a small ramp, then a pit, target 18 cm.
    RampAndPit,
    /// Experiment 4: flat ground without side support, target 13 cm.
    FlatNoSupport,
    /// Experiment 5: uneven ground with side supports, target 13 cm.
    UnevenWithSupports,
}

impl Kind {
    /// All five, in the paper's order.
    pub const ALL: [Kind; 5] = [Kind::Unstructured, Kind::UnstructuredOther, Kind::RampAndPit, Kind::FlatNoSupport, Kind::UnevenWithSupports];

    /// The paper's experiment number, 1 to 5.
    pub fn number(self) -> u32 {
        Self::ALL.iter().position(|k| *k == self).map(|i| i as u32 + 1).unwrap_or(0)
    }

    /// The kind of experiment `n` (1 to 5).
    pub fn from_number(n: u32) -> Option<Kind> {
        Self::ALL.get((n as usize).checked_sub(1)?).copied()
    }

    /// The target's height above the ground plane, m.
    pub fn target_height(self) -> f64 {
        match self {
            Kind::RampAndPit => 0.18,
            _ => 0.13,
        }
    }

    /// A short description.
    pub fn describe(self) -> &'static str {
        match self {
            Kind::Unstructured => "unstructured ground",
            Kind::UnstructuredOther => "another unstructured ground",
            Kind::RampAndPit => "a small ramp followed by a pit, higher target",
            Kind::FlatNoSupport => "flat ground, no side support",
            Kind::UnevenWithSupports => "uneven ground with side supports",
        }
    }
}

/// An initial terrain with the robot's start and the target area.
#[derive(Debug, Clone)]
pub struct Terrain {
    /// Which experiment.
    pub kind: Kind,
    /// The true ground, 1 cm cells.
    pub ground: HeightMap,
    /// The robot's start on the ground.
    pub start: Pose2D,
    /// The target area, an axis-aligned rectangle (x0, y0, x1, y1), m.
    pub target: (f64, f64, f64, f64),
    /// The target's height, m.
    pub target_height: f64,
}

/// Map size: 100 x 50 cells of 1 cm.
pub const NX: usize = 100;
/// Cells along y.
pub const NY: usize = 50;
/// Cell edge, m.
pub const CELL: f64 = 0.01;
/// Where the platform's front face is (before the ragged edge), m.
pub const PLATFORM_X: f64 = 0.70;

/// The centre line of experiment 5's approach between its walls, m.
pub const WALL_CENTRE_Y: f64 = 0.25;
/// Where each wall's foot is off the centre line, m: the default rover's
/// half-width (8 cm) plus the experiment sites' 1 cm corridor margin.
pub const WALL_FOOT: f64 = 0.09;
/// Where the 45 deg foot of a wall meets its vertical face, m off the
/// centre line: beyond the sim rover's sphere wheels (7 + 4 cm).
pub const WALL_FACE: f64 = 0.13;

/// Experiment 5's side walls: their height `d` metres off the approach's
/// centre line, for a target `target_height` high. Zero inside the foot,
/// then 45 deg up to [`WALL_FACE`], then 2 cm above the target.
pub fn wall_height(d: f64, target_height: f64) -> f64 {
    if d <= WALL_FOOT {
        0.0
    } else if d < WALL_FACE {
        d - WALL_FOOT
    } else {
        target_height + 0.02
    }
}

/// A sum of Gaussian bumps: (x, y, amplitude, radius).
fn bumps(rng: &mut ChaCha8Rng, count: usize, amplitude: f64, radius: (f64, f64)) -> Vec<(f64, f64, f64, f64)> {
    (0..count)
        .map(|_| {
            let x = rng.random_range(0.0..PLATFORM_X);
            let y = rng.random_range(0.0..NY as f64 * CELL);
            let a = rng.random_range(-amplitude..amplitude);
            let r = rng.random_range(radius.0..radius.1);
            (x, y, a, r)
        })
        .collect()
}

fn bump_height(b: &[(f64, f64, f64, f64)], x: f64, y: f64) -> f64 {
    b.iter().map(|&(bx, by, a, r)| a * (-((x - bx).powi(2) + (y - by).powi(2)) / (2.0 * r * r)).exp()).sum()
}

/// The terrain of `kind` drawn with `seed`.
pub fn generate(kind: Kind, seed: u64) -> Terrain {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (kind.number() as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let h = kind.target_height();
    let rough: f64 = match kind {
        Kind::FlatNoSupport => 0.0,
        Kind::UnevenWithSupports => 0.002,
        _ => 0.001,
    };
    let noise = Normal::new(0.0, rough.max(1e-12)).expect("finite sigma");
    let (count, amplitude): (usize, f64) = match kind {
        Kind::Unstructured => (14, 0.015),
        Kind::UnstructuredOther => (20, 0.02),
        Kind::RampAndPit => (8, 0.01),
        Kind::FlatNoSupport => (0, 0.0),
        Kind::UnevenWithSupports => (30, 0.025),
    };
    let b = bumps(&mut rng, count, amplitude.max(1e-9), (0.03, 0.08));
    // Embedded rocks: flat-topped discs (experiment 2).
    let rocks: Vec<(f64, f64, f64, f64)> = if kind == Kind::UnstructuredOther {
        (0..4)
            .map(|_| (rng.random_range(0.30..0.65), rng.random_range(0.05..0.45), rng.random_range(0.015..0.03), rng.random_range(0.02..0.04)))
            .collect()
    } else {
        Vec::new()
    };
    // The platform edge: x of the face as a function of y.
    let ragged = !matches!(kind, Kind::FlatNoSupport);
    let edge_phase = rng.random_range(0.0..std::f64::consts::TAU);
    let edge = |y: f64| if ragged { PLATFORM_X + 0.015 * (y * 17.0 + edge_phase).sin() + 0.008 * (y * 41.0).cos() } else { PLATFORM_X };
    let mut ground = HeightMap::flat(NX, NY, CELL, 0.0);
    for iy in 0..NY {
        for ix in 0..NX {
            let (x, y) = ground.cell_center(ix, iy);
            let mut z = if x >= edge(y) {
                h
            } else {
                let mut z = bump_height(&b, x, y);
                for &(rx, ry, rh, rr) in &rocks {
                    if (x - rx).hypot(y - ry) < rr {
                        z = z.max(rh);
                    }
                }
                match kind {
                    // A natural ramp rising to 6 cm over x 0.32..0.47, then
                    // a pit 4 cm deep up to the platform.
                    Kind::RampAndPit => {
                        if (0.32..0.47).contains(&x) {
                            z += 0.06 * (x - 0.32) / 0.15;
                        } else if (0.47..0.52).contains(&x) {
                            z += 0.06;
                        } else if x >= 0.52 {
                            z -= 0.04;
                        }
                    }
                    // Walls either side of the approach, from x = 0.35.
                    Kind::UnevenWithSupports if x >= 0.35 => {
                        z = z.max(wall_height((y - WALL_CENTRE_Y).abs(), h));
                    }
                    _ => {}
                }
                z
            };
            z += noise.sample(&mut rng) * if rough > 0.0 { 1.0 } else { 0.0 };
            ground.heights[iy * NX + ix] = z;
        }
    }
    // Keep the start area level so the robot stands at the start.
    let start = Pose2D { x: 0.15, y: 0.25, yaw: 0.0 };
    Terrain { kind, ground, start, target: (0.80, 0.18, 0.92, 0.32), target_height: h }
}

/// The flat indices of the cells of `map` whose centres lie in the target.
pub fn target_cells(map: &HeightMap, target: (f64, f64, f64, f64)) -> Vec<usize> {
    (0..map.len())
        .filter(|&i| {
            let (ix, iy) = map.coords(i);
            let (x, y) = map.cell_center(ix, iy);
            x >= target.0 && x <= target.2 && y >= target.1 && y <= target.3
        })
        .collect()
}

/// A small test terrain: a 0.6 x 0.3 m flat area with a platform of
/// `height` from x = 0.40 m and the target on it.
pub fn small(height: f64) -> Terrain {
    let ground = HeightMap::from_fn(60, 30, CELL, |x, _| if x >= 0.40 { height } else { 0.0 });
    Terrain {
        kind: Kind::FlatNoSupport,
        ground,
        start: Pose2D { x: 0.12, y: 0.15, yaw: 0.0 },
        target: (0.46, 0.10, 0.54, 0.20),
        target_height: height,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_has_its_target_height_and_a_level_start() {
        for kind in Kind::ALL {
            let t = generate(kind, 7);
            let cells = target_cells(&t.ground, t.target);
            assert!(!cells.is_empty());
            for &c in &cells {
                assert!((t.ground.heights[c] - t.target_height).abs() < 0.01, "{kind:?}: {}", t.ground.heights[c]);
            }
            let (ix, iy) = t.ground.cell_of(t.start.x, t.start.y).unwrap();
            assert!(t.ground.at(ix, iy).abs() < 0.05, "{kind:?}");
            assert_eq!(Kind::from_number(kind.number()), Some(kind));
        }
    }

    #[test]
    fn deterministic_under_the_seed_and_different_across_seeds() {
        let a = generate(Kind::Unstructured, 1);
        let b = generate(Kind::Unstructured, 1);
        let c = generate(Kind::Unstructured, 2);
        assert_eq!(a.ground.heights, b.ground.heights);
        assert_ne!(a.ground.heights, c.ground.heights);
        assert_ne!(generate(Kind::Unstructured, 1).ground.heights, generate(Kind::UnstructuredOther, 1).ground.heights);
    }

    #[test]
    fn side_supports_stand_beside_the_approach_only() {
        let t = generate(Kind::UnevenWithSupports, 3);
        let (ix, _) = t.ground.cell_of(0.5, 0.25).unwrap();
        assert!(t.ground.at(ix, 2) > 0.14);
        assert!(t.ground.at(ix, 25) < 0.06);
    }

    /// The walls are within the corridor's reach: the ramp's corridor
    /// (the rover's half-width plus the sites' 1 cm margin) includes the
    /// last cell before each wall's foot, and the next cell out is wall;
    /// and the rover's footprint fits between the feet, at every x along
    /// the walls, at any ramp height.
    #[test]
    fn the_side_walls_are_at_the_corridors_edge_and_the_rover_fits_between_them() {
        let rover = cairn_core::model::RobotModel::default();
        let corridor = rover.half_width() + 0.01;
        let t = generate(Kind::UnevenWithSupports, 3);
        let g = &t.ground;
        let mut checked = 0;
        for ix in 0..g.nx {
            let (x, _) = g.cell_center(ix, 0);
            if !(0.36..PLATFORM_X - 0.03).contains(&x) {
                continue;
            }
            for side in [-1.0, 1.0] {
                // The cell centres just inside and just outside the
                // corridor's edge.
                let inside = WALL_CENTRE_Y + side * (corridor - 0.5 * CELL);
                let outside = WALL_CENTRE_Y + side * (corridor + 0.5 * CELL);
                let (_, i_in) = g.cell_of(x, inside).unwrap();
                let (_, i_out) = g.cell_of(x, outside).unwrap();
                assert!((g.cell_center(ix, i_in).1 - WALL_CENTRE_Y).abs() <= corridor + 1e-9);
                assert!(wall_height((g.cell_center(ix, i_in).1 - WALL_CENTRE_Y).abs(), t.target_height) == 0.0);
                assert!(g.at(ix, i_out) >= wall_height(corridor + 0.5 * CELL, t.target_height) - 0.01);
                assert!(wall_height(corridor + 0.5 * CELL, t.target_height) > 0.0);
                // Far out, the wall stands 2 cm above the target.
                let (_, i_far) = g.cell_of(x, WALL_CENTRE_Y + side * (WALL_FACE + 0.02)).unwrap();
                assert!(g.at(ix, i_far) > t.target_height + 0.01, "{}", g.at(ix, i_far));
                checked += 1;
            }
        }
        assert!(checked > 50);
        // The footprint's half-width is inside the feet, and the wall is
        // zero under the whole footprint.
        assert!(rover.half_width() < WALL_FOOT);
        assert!((0..=80).all(|k| wall_height(k as f64 * 0.001, 0.13) == 0.0));
        // The sim rover's sphere wheels (4 cm, 7 cm off its centre line)
        // clear the 45 deg face: distance from the wheel's centre to the
        // face's plane.
        // The experiment sites' rover body (`experiment::sim_rover`): the
        // default footprint and wheels, on 4 cm wheels.
        let r = cairn_core::model::RobotModel { wheel_radius: 0.04, ..cairn_core::model::RobotModel::default() };
        let (wy, wr) = (r.wheel_contacts[0].y.abs(), r.wheel_radius);
        let gap = (wr - wy + WALL_FOOT) / std::f64::consts::SQRT_2 - wr;
        assert!(gap > 0.0 && wy + wr < WALL_FACE, "gap {gap}");
    }

}
