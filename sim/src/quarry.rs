//! The quarry: real scanned stone meshes, scaled to the paper's stones.
//!
//! The source is a folder of OBJ/PLY meshes: the shipped `data/stones/` by
//! default. Each quarry stone is one of them (drawn with replacement, so
//! meshes repeat), laid at rest on its broad face, possibly flipped, and
//! turned by a random yaw, then scaled per axis to a size drawn around the
//! paper's mean of 3.628 x 2.764 x 3.1 cm (III-A): a common log-normal size
//! factor (median [`SIZE_MEDIAN`], sigma [`SIZE_SIGMA`]) times a per-axis
//! one (sigma 0.1), and dropped onto
//! flat ground in the true physics to rest as it would. A stone over the
//! arm's 200 g payload is scaled down to it. The shipped meshes are flatter
//! than the paper's pebbles, so the per-axis scale makes them rounder: the
//! set's mean extents match the paper's, the shapes keep their outlines.
//!
//! Masses: Table I's depositions weigh 80 to 99 g each
//! ([`PAPER_MASS_PER_DEPOSITION`]), more than a box of the mean extents
//! (71 g): the robot took the largest stones first. The shipped meshes
//! fill 41 % of their boxes, so with the size factor at the paper's mean
//! (median 1, sigma 0.2) the quarry's stones averaged 37 g and the sim's
//! deposited ones 63 g. The size factor is now a little larger (median
//! 1.06) and wider (sigma 0.3), which keeps the mean extents within 10 %
//! of the paper's and puts the quarry's mean mass at Table I's
//! per-deposition mass over the deposited-to-quarry ratio the sim showed
//! ([`DEPOSITED_OVER_QUARRY`]); the payload cap still holds.

use crate::world::World;
use anyhow::{Context, Result};
use cairn_core::geom::{HeightMap, TriMesh};
use cairn_core::model::{DEFAULT_DENSITY, PAPER_MEAN_STONE_EXTENTS};
use cairn_core::stone::real;
use nalgebra::{Isometry3, Point3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, LogNormal};
use std::path::Path;

/// The common size factor's median over the paper's mean extents.
pub const SIZE_MEDIAN: f64 = 1.06;
/// The common size factor's log-normal sigma.
pub const SIZE_SIGMA: f64 = 0.3;

/// Table I: kg per deposition in the paper's five experiments (7.0 / 72,
/// 4.37 / 44, 7.2 / 74, 4.028 / 45, 1.691 / 21), kg.
pub const PAPER_MASS_PER_DEPOSITION: [f64; 5] = [7.0 / 72.0, 4.37 / 44.0, 7.2 / 74.0, 4.028 / 45.0, 1.691 / 21.0];

/// The sim's deposited stones weighed 1.7 times the quarry's mean (63 g
/// deposited from a quarry of 37 g stones before these sizes): the
/// planner prefers large stones and the robot passes over small ones.
/// The quarry's mean is aimed at Table I's per-deposition mass over this.
pub const DEPOSITED_OVER_QUARRY: f64 = 63.0 / 36.7;

/// The arm's safe payload, kg (IV-A).
pub const PAYLOAD_KG: f64 = 0.2;

/// One true stone: the ground truth the server never sees.
#[derive(Debug, Clone)]
pub struct TrueStone {
    /// The robot's handle for it.
    pub handle: String,
    /// Which mesh file it came from.
    pub source: String,
    /// The mesh as it lies in the quarry: on z = 0, centred over the
    /// origin of its quarry spot, m.
    pub mesh: TriMesh,
    /// kg.
    pub mass: f64,
    /// Extents along x, y, z as it lies, m.
    pub extents: Vector3<f64>,
}

impl TrueStone {
    /// Longest over shortest horizontal extent.
    pub fn elongation(&self) -> f64 {
        let (a, b) = (self.extents.x.max(self.extents.y), self.extents.x.min(self.extents.y));
        if b > 0.0 { a / b } else { 1.0 }
    }
}

/// An endless supply of stones from a folder of meshes.
#[derive(Debug)]
pub struct Quarry {
    meshes: Vec<(String, TriMesh)>,
    rng: ChaCha8Rng,
    drawn: usize,
    scale: f64,
}

impl Quarry {
    /// The stones of `dir` (at least one mesh), drawn with `seed`.
    pub fn open(dir: &Path, seed: u64) -> Result<Self> {
        let files = real::list(dir).with_context(|| format!("listing stone meshes in {}", dir.display()))?;
        anyhow::ensure!(!files.is_empty(), "no .obj or .ply stone meshes in {}", dir.display());
        let mut meshes = Vec::with_capacity(files.len());
        for f in files {
            let mesh = real::load_rested(&f, real::DATASET_UNIT_M).with_context(|| format!("loading {}", f.display()))?;
            let name = f.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            meshes.push((name, mesh));
        }
        Ok(Self { meshes, rng: ChaCha8Rng::seed_from_u64(seed), drawn: 0, scale: 1.0 })
    }

    /// Scales every stone by `s` (1 for the paper's sizes): small test
    /// scenarios use smaller stones.
    pub fn with_scale(mut self, s: f64) -> Self {
        self.scale = s;
        self
    }

    /// The shipped stones of `data/stones`.
    pub fn shipped(seed: u64) -> Result<Self> {
        Self::open(&real::shipped_dir(), seed)
    }

    /// Stones drawn so far.
    pub fn drawn(&self) -> usize {
        self.drawn
    }

    /// The next stone.
    pub fn draw(&mut self) -> TrueStone {
        let rng = &mut self.rng;
        let (source, rested) = &self.meshes[rng.random_range(0..self.meshes.len())];
        let size = self.scale * SIZE_MEDIAN * LogNormal::new(0.0, SIZE_SIGMA).expect("finite").sample(rng);
        let axis = LogNormal::new(0.0, 0.1).expect("finite");
        let e = rested.extents();
        let s = Vector3::new(
            PAPER_MEAN_STONE_EXTENTS[0] * size * axis.sample(rng) / e.x,
            PAPER_MEAN_STONE_EXTENTS[1] * size * axis.sample(rng) / e.y,
            PAPER_MEAN_STONE_EXTENTS[2] * size * axis.sample(rng) / e.z,
        );
        let flip = rng.random_bool(0.5);
        let yaw = rng.random_range(0.0..std::f64::consts::TAU);
        let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
            * if flip { Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI) } else { Rotation3::identity() };
        let mut mesh = TriMesh {
            vertices: rested.vertices.iter().map(|p| Point3::from(rot * p.coords.component_mul(&s))).collect(),
            triangles: rested.triangles.clone(),
        };
        let props = mesh.mass_properties(DEFAULT_DENSITY);
        if props.mass > PAYLOAD_KG {
            let k = (PAYLOAD_KG * 0.98 / props.mass).cbrt();
            mesh = mesh.scaled(k);
        }
        // Let it fall onto flat ground and come to rest, as a stone in
        // the quarry lies: the flipped or rescaled shape may not be stable
        // as it is.
        let mesh = settle_on_flat_ground(&mesh);
        let props = mesh.mass_properties(DEFAULT_DENSITY);
        // On the ground, centred over the spot.
        let (lo, _) = mesh.aabb();
        let c = props.center_of_mass;
        let mesh = mesh.translated(Vector3::new(-c.x, -c.y, -lo.z));
        self.drawn += 1;
        TrueStone { handle: format!("q{:04}-{source}", self.drawn), source: source.clone(), extents: mesh.extents(), mass: props.mass, mesh }
    }
}

/// The mesh as it comes to rest when dropped (from 5 mm up) onto flat
/// ground in the true world.
fn settle_on_flat_ground(mesh: &TriMesh) -> TriMesh {
    let (lo, _) = mesh.aabb();
    let c = mesh.mass_properties(DEFAULT_DENSITY).center_of_mass;
    let start = Isometry3::translation(0.15 - c.x, 0.15 - c.y, 0.005 - lo.z);
    let mut world = World::new(HeightMap::flat(30, 30, 0.01, 0.0));
    let rest = world.release_as_hull("q", mesh, DEFAULT_DENSITY, &start).rest.unwrap_or(start);
    TriMesh { vertices: mesh.vertices.iter().map(|p| rest * p).collect(), triangles: mesh.triangles.clone() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stones_match_the_papers_sizes_within_the_payload() {
        let mut q = Quarry::shipped(5).unwrap();
        let stones: Vec<TrueStone> = (0..200).map(|_| q.draw()).collect();
        let mut sorted = [0.0; 3];
        for s in &stones {
            assert!(s.mass <= PAYLOAD_KG, "{} kg", s.mass);
            assert!(s.mesh.validate_closed().is_ok());
            let (lo, _) = s.mesh.aabb();
            assert!(lo.z.abs() < 1e-9);
            // Longest, middle, shortest, as the paper measures them.
            let mut e = [s.extents.x, s.extents.y, s.extents.z];
            e.sort_by(|a, b| b.total_cmp(a));
            for k in 0..3 {
                sorted[k] += e[k] / stones.len() as f64;
            }
        }
        // The paper's L >= W, H sorted: 3.6, 3.1, 2.8 cm; within 15 %.
        let mut paper = PAPER_MEAN_STONE_EXTENTS;
        paper.sort_by(|a, b| b.total_cmp(a));
        for k in 0..3 {
            assert!((sorted[k] / paper[k] - 1.0).abs() < 0.15, "axis {k}: {} vs {}", sorted[k], paper[k]);
        }
        // The mean mass: Table I's per-deposition range (80.5 to 99.3 g)
        // over the sim's deposited-to-quarry ratio, within 10 %.
        let mean = stones.iter().map(|s| s.mass).sum::<f64>() / stones.len() as f64;
        let lo = PAPER_MASS_PER_DEPOSITION.iter().copied().fold(f64::INFINITY, f64::min) / DEPOSITED_OVER_QUARRY;
        let hi = PAPER_MASS_PER_DEPOSITION.iter().copied().fold(0.0, f64::max) / DEPOSITED_OVER_QUARRY;
        assert!(mean > 0.9 * lo && mean < 1.1 * hi, "mean {:.1} g, not in {:.1}..{:.1} g", mean * 1e3, lo * 1e3, hi * 1e3);
        let handles: std::collections::HashSet<_> = stones.iter().map(|s| s.handle.clone()).collect();
        assert_eq!(handles.len(), stones.len());
    }

    #[test]
    fn deterministic_under_the_seed() {
        let a = Quarry::shipped(9).unwrap().draw();
        let b = Quarry::shipped(9).unwrap().draw();
        assert_eq!(a.mesh.vertices, b.mesh.vertices);
    }

    /// The quarry offers stones on both sides of level 3's c_size_thres
    /// (100 g), as the paper's did (Table I: 81 to 99 g per deposited
    /// stone, the largest stones in view first): 300 draws have a mean of
    /// 40 to 70 g (51.8 g for seed 5), and 5 to 30 % of them weigh more
    /// than 100 g. Deposited stones average 106 g in the demo, since the
    /// loop sends the largest first.
    #[test]
    fn quarry_masses_straddle_the_size_threshold() {
        let mut q = Quarry::shipped(5).unwrap();
        let stones: Vec<TrueStone> = (0..300).map(|_| q.draw()).collect();
        let mean = stones.iter().map(|s| s.mass).sum::<f64>() / stones.len() as f64;
        let heavy = stones.iter().filter(|s| s.mass > 0.1).count() as f64 / stones.len() as f64;
        assert!((0.04..0.07).contains(&mean), "mean {:.1} g", mean * 1e3);
        assert!((0.05..0.30).contains(&heavy), "{:.0} % over 100 g", heavy * 1e2);
    }
}
