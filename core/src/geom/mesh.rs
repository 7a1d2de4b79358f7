//! Closed triangle meshes and their mass properties.

use nalgebra::{Matrix3, Point3, Vector3};
use rustc_hash::FxHashMap as HashMap;

/// Why a mesh cannot be used as a solid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeshError {
    /// No triangles, or fewer than four vertices.
    #[error("mesh is empty: it needs at least 4 vertices and 4 triangles")]
    Empty,
    /// A coordinate is NaN or infinite.
    #[error("vertex {0} has a NaN or infinite coordinate")]
    NonFinite(usize),
    /// A triangle refers to a vertex that does not exist.
    #[error("triangle {triangle} refers to vertex {vertex}, but there are {count} vertices")]
    IndexOutOfRange {
        /// The triangle.
        triangle: usize,
        /// The bad index.
        vertex: u32,
        /// How many vertices there are.
        count: usize,
    },
    /// A triangle repeats a vertex.
    #[error("triangle {0} repeats a vertex")]
    DegenerateTriangle(usize),
    /// An edge is not shared by exactly two triangles of opposite direction.
    #[error("mesh is not closed: edge ({0}, {1}) is used by {2} triangle(s) in one direction and {3} in the other")]
    NotClosed(u32, u32, usize, usize),
    /// The enclosed volume is zero or negative (inside out).
    #[error("mesh encloses no volume (signed volume {0:.3e} m^3); it may be flat or inside out")]
    NoVolume(f64),
}

/// A triangle mesh with counter-clockwise (outward) winding.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TriMesh {
    /// Vertex positions, metres.
    pub vertices: Vec<Point3<f64>>,
    /// Triangles as vertex indices.
    pub triangles: Vec<[u32; 3]>,
}

/// Mass properties of a solid of uniform density.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassProperties {
    /// m^3.
    pub volume: f64,
    /// kg.
    pub mass: f64,
    /// In the mesh's coordinates.
    pub center_of_mass: Point3<f64>,
    /// About the centre of mass, kg m^2.
    pub inertia: Matrix3<f64>,
    /// Surface area, m^2.
    pub area: f64,
}

impl TriMesh {
    /// A mesh from flat coordinate and index arrays.
    pub fn from_flat(vertices: &[f64], triangles: &[u32]) -> Self {
        Self {
            vertices: vertices.chunks_exact(3).map(|c| Point3::new(c[0], c[1], c[2])).collect(),
            triangles: triangles.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        }
    }

    /// Flat coordinates, xyz per vertex.
    pub fn flat_vertices(&self) -> Vec<f64> {
        self.vertices.iter().flat_map(|p| [p.x, p.y, p.z]).collect()
    }

    /// Flat indices, three per triangle.
    pub fn flat_triangles(&self) -> Vec<u32> {
        self.triangles.iter().flatten().copied().collect()
    }

    /// Checks that the mesh is a closed, consistently oriented surface with
    /// finite coordinates enclosing a positive volume.
    pub fn validate_closed(&self) -> Result<(), MeshError> {
        if self.vertices.len() < 4 || self.triangles.len() < 4 {
            return Err(MeshError::Empty);
        }
        if let Some(i) = self.vertices.iter().position(|p| !p.coords.iter().all(|c| c.is_finite())) {
            return Err(MeshError::NonFinite(i));
        }
        let n = self.vertices.len();
        // Directed edge counts: a closed oriented manifold uses every edge
        // once in each direction.
        let mut edges: HashMap<(u32, u32), usize> = HashMap::with_capacity_and_hasher(self.triangles.len() * 3, Default::default());
        for (t, tri) in self.triangles.iter().enumerate() {
            for &v in tri {
                if v as usize >= n {
                    return Err(MeshError::IndexOutOfRange { triangle: t, vertex: v, count: n });
                }
            }
            if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
                return Err(MeshError::DegenerateTriangle(t));
            }
            for k in 0..3 {
                *edges.entry((tri[k], tri[(k + 1) % 3])).or_default() += 1;
            }
        }
        let mut bad: Vec<(u32, u32, usize, usize)> = Vec::new();
        for (&(a, b), &count) in &edges {
            let back = edges.get(&(b, a)).copied().unwrap_or(0);
            if count != 1 || back != 1 {
                bad.push((a.min(b), a.max(b), count, back));
            }
        }
        if let Some(&(a, b, c, r)) = bad.iter().min() {
            return Err(MeshError::NotClosed(a, b, c, r));
        }
        let v = self.signed_volume();
        if v.is_nan() || v <= 1e-15 {
            return Err(MeshError::NoVolume(v));
        }
        Ok(())
    }

    /// Signed enclosed volume (positive for outward winding), m^3.
    pub fn signed_volume(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = self.corners(t);
                a.coords.dot(&b.coords.cross(&c.coords)) / 6.0
            })
            .sum()
    }

    /// The three corners of a triangle.
    #[inline]
    pub fn corners(&self, t: &[u32; 3]) -> [Point3<f64>; 3] {
        [self.vertices[t[0] as usize], self.vertices[t[1] as usize], self.vertices[t[2] as usize]]
    }

    /// Surface area, m^2.
    pub fn area(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = self.corners(t);
                (b - a).cross(&(c - a)).norm() * 0.5
            })
            .sum()
    }

    /// Mass properties for a uniform density (kg/m^3), from the divergence
    /// theorem over the signed tetrahedra (origin, a, b, c). The mesh should
    /// have passed [`TriMesh::validate_closed`].
    pub fn mass_properties(&self, density: f64) -> MassProperties {
        // Second moment of the canonical tetrahedron (0, e1, e2, e3) about
        // the origin, per unit determinant.
        let canonical = Matrix3::new(2.0, 1.0, 1.0, 1.0, 2.0, 1.0, 1.0, 1.0, 2.0) / 120.0;
        // Integrate about the vertex mean, not the origin, so that a mesh far
        // from the origin loses no precision to cancellation.
        let reference = self.vertices.iter().fold(Vector3::zeros(), |acc, p| acc + p.coords) / self.vertices.len().max(1) as f64;
        let mut volume = 0.0;
        let mut first = Vector3::zeros();
        let mut second = Matrix3::zeros();
        for t in &self.triangles {
            let [a, b, c] = self.corners(t).map(|p| p - reference);
            let (a, b, c) = (Point3::from(a), Point3::from(b), Point3::from(c));
            let m = Matrix3::from_columns(&[a.coords, b.coords, c.coords]);
            let det = m.determinant();
            volume += det / 6.0;
            first += det / 6.0 * (a.coords + b.coords + c.coords) / 4.0;
            second += det * m * canonical * m.transpose();
        }
        let com = if volume.abs() > 0.0 { first / volume } else { Vector3::zeros() };
        let mass = density * volume;
        // Covariance about the centre of mass, then inertia = tr(C) I - C.
        let cov = density * second - mass * com * com.transpose();
        let inertia = Matrix3::identity() * cov.trace() - cov;
        MassProperties { volume, mass, center_of_mass: Point3::from(com + reference), inertia, area: self.area() }
    }

    /// Axis-aligned bounds as (min, max).
    pub fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        let mut lo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
        let mut hi = Point3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in &self.vertices {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        (lo, hi)
    }

    /// Axis-aligned extents, metres.
    pub fn extents(&self) -> Vector3<f64> {
        let (lo, hi) = self.aabb();
        hi - lo
    }

    /// The mesh moved by `offset`.
    pub fn translated(&self, offset: Vector3<f64>) -> Self {
        Self { vertices: self.vertices.iter().map(|p| p + offset).collect(), triangles: self.triangles.clone() }
    }

    /// The mesh with every coordinate multiplied by `s`.
    pub fn scaled(&self, s: f64) -> Self {
        Self { vertices: self.vertices.iter().map(|p| Point3::from(p.coords * s)).collect(), triangles: self.triangles.clone() }
    }

    /// A U (a concave test shape): a `3a` x `2a` block in x and z with an
    /// `a` x `a` notch in the middle of its top, `depth` long along y; its
    /// lowest face on z = 0, its corner at the origin, outward winding.
    pub fn notched_block(a: f64, depth: f64) -> Self {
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
        Self { vertices, triangles }
    }

    /// An axis-aligned box centred on the origin, outward winding.
    pub fn cuboid(hx: f64, hy: f64, hz: f64) -> Self {
        let vertices = (0..8)
            .map(|i| {
                Point3::new(
                    if i & 1 == 0 { -hx } else { hx },
                    if i & 2 == 0 { -hy } else { hy },
                    if i & 4 == 0 { -hz } else { hz },
                )
            })
            .collect();
        let triangles = vec![
            [0, 2, 1], [1, 2, 3], // -z
            [4, 5, 6], [5, 7, 6], // +z
            [0, 1, 4], [1, 5, 4], // -y
            [2, 6, 3], [3, 6, 7], // +y
            [0, 4, 2], [2, 4, 6], // -x
            [1, 3, 5], [3, 7, 5], // +x
        ];
        Self { vertices, triangles }
    }

    /// A UV sphere of radius `r` with `stacks` latitude bands and `slices`
    /// longitude sectors, outward winding.
    pub fn uv_sphere(r: f64, stacks: usize, slices: usize) -> Self {
        Self::ellipsoid(r, r, r, stacks, slices)
    }

    /// An ellipsoid with semi-axes `(a, b, c)`, triangulated like
    /// [`TriMesh::uv_sphere`].
    pub fn ellipsoid(a: f64, b: f64, c: f64, stacks: usize, slices: usize) -> Self {
        let stacks = stacks.max(2);
        let slices = slices.max(3);
        let mut vertices = vec![Point3::new(0.0, 0.0, c)];
        for i in 1..stacks {
            let theta = std::f64::consts::PI * i as f64 / stacks as f64;
            for j in 0..slices {
                let phi = 2.0 * std::f64::consts::PI * j as f64 / slices as f64;
                vertices.push(Point3::new(a * theta.sin() * phi.cos(), b * theta.sin() * phi.sin(), c * theta.cos()));
            }
        }
        vertices.push(Point3::new(0.0, 0.0, -c));
        let bottom = (vertices.len() - 1) as u32;
        let ring = |i: usize, j: usize| (1 + (i - 1) * slices + j % slices) as u32;
        let mut triangles = Vec::new();
        for j in 0..slices {
            triangles.push([0, ring(1, j), ring(1, j + 1)]);
            triangles.push([bottom, ring(stacks - 1, j + 1), ring(stacks - 1, j)]);
        }
        for i in 1..stacks - 1 {
            for j in 0..slices {
                triangles.push([ring(i, j), ring(i + 1, j), ring(i + 1, j + 1)]);
                triangles.push([ring(i, j), ring(i + 1, j + 1), ring(i, j + 1)]);
            }
        }
        Self { vertices, triangles }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_mass_properties_are_analytic() {
        let (hx, hy, hz) = (0.02, 0.015, 0.01);
        let m = TriMesh::cuboid(hx, hy, hz).translated(Vector3::new(1.0, -2.0, 0.5));
        m.validate_closed().unwrap();
        let p = m.mass_properties(2300.0);
        let v = 8.0 * hx * hy * hz;
        assert!((p.volume - v).abs() < 1e-15);
        assert!((p.mass - 2300.0 * v).abs() < 1e-12);
        assert!((p.center_of_mass - Point3::new(1.0, -2.0, 0.5)).norm() < 1e-12);
        // I_xx = m/12 (y^2 + z^2) with full edge lengths.
        let (lx, ly, lz) = (2.0 * hx, 2.0 * hy, 2.0 * hz);
        let ixx = p.mass / 12.0 * (ly * ly + lz * lz);
        let iyy = p.mass / 12.0 * (lx * lx + lz * lz);
        let izz = p.mass / 12.0 * (lx * lx + ly * ly);
        assert!((p.inertia[(0, 0)] - ixx).abs() < 1e-12 * ixx.max(1e-9) * 1e3);
        assert!((p.inertia[(1, 1)] - iyy).abs() < 1e-9 * iyy);
        assert!((p.inertia[(2, 2)] - izz).abs() < 1e-9 * izz);
        assert!(p.inertia[(0, 1)].abs() < 1e-12 * ixx);
        let area = 2.0 * (lx * ly + ly * lz + lx * lz);
        assert!((p.area - area).abs() < 1e-12);
    }

    #[test]
    fn sphere_volume_converges() {
        let m = TriMesh::uv_sphere(0.02, 64, 128);
        m.validate_closed().unwrap();
        let p = m.mass_properties(1.0);
        let exact = 4.0 / 3.0 * std::f64::consts::PI * 0.02f64.powi(3);
        assert!((p.volume - exact).abs() / exact < 2e-3, "{} vs {}", p.volume, exact);
        let i = 0.4 * p.mass * 0.02 * 0.02;
        assert!((p.inertia[(2, 2)] - i).abs() / i < 5e-3);
    }

    #[test]
    fn open_and_inside_out_meshes_are_refused() {
        let mut m = TriMesh::cuboid(1.0, 1.0, 1.0);
        m.triangles.pop();
        assert!(matches!(m.validate_closed(), Err(MeshError::NotClosed(..))));
        let mut inv = TriMesh::cuboid(1.0, 1.0, 1.0);
        for t in &mut inv.triangles {
            t.swap(1, 2);
        }
        assert!(matches!(inv.validate_closed(), Err(MeshError::NoVolume(_))));
        let mut nan = TriMesh::cuboid(1.0, 1.0, 1.0);
        nan.vertices[3].x = f64::NAN;
        assert_eq!(nan.validate_closed(), Err(MeshError::NonFinite(3)));
    }
}
