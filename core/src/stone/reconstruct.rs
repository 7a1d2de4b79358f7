//! Closed surfaces from oriented points, mesh clean-up, simplification,
//! convex hulls and collision parts.
//!
//! The brief suggested Poisson reconstruction with the
//! `poisson_reconstruction` crate (0.4). Measured on a 349-point extruded
//! scan of a 4 cm stone, it took 3.3 s at octree depth 3, 10.8 s at depth 4
//! and 53 s at depth 5 (dev profile, dependencies at opt-level 3, shared
//! 2-core machine), against a budget of well under a second per
//! registration, and its depth-5 surface carried spurious sheets (volume
//! off by 30 %). Cairn instead takes the implicit surface of the same
//! oriented points that Hoppe et al. (SIGGRAPH 1992) use, the signed
//! distance to the tangent planes of the nearest points, smoothed here by
//! Gaussian weights over the 6 nearest ([`implicit_surface`]); like
//! Poisson it turns points and estimated normals into a closed surface,
//! in milliseconds. Its zero set is extracted by marching tetrahedra on a
//! Kuhn subdivision of the grid, which, unlike table-driven marching cubes,
//! has no ambiguous cases and always yields a closed, oriented manifold.

use super::model::CollisionKind;
use crate::geom::TriMesh;
use nalgebra::{Point3, Vector3};
use rustc_hash::FxHashMap as HashMap;

/// Parameters of [`implicit_surface`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImplicitParams {
    /// Grid cells along the longest side of the points' bounding box: 40
    /// gives 1.25 mm cells on a 4 cm stone, the order of the sensor noise.
    pub resolution: usize,
    /// Nearest points weighted into each grid value.
    pub neighbours: usize,
    /// Gaussian weight radius, in grid cells.
    pub radius_cells: f64,
}

impl Default for ImplicitParams {
    fn default() -> Self {
        Self { resolution: 32, neighbours: 6, radius_cells: 2.0 }
    }
}

/// A closed surface through oriented points (normals pointing out): the
/// zero set of f(x) = sum_i w_i n_i . (x - p_i) / sum_i w_i over the
/// nearest points, w_i = exp(-|x - p_i|^2 / h^2), cleaned (see [`clean`]).
/// The field is intersected with z >= 0, the ground frame's free space.
/// `None` when it yields no closed surface.
pub fn implicit_surface(points: &[Point3<f64>], normals: &[Vector3<f64>], params: &ImplicitParams) -> Option<TriMesh> {
    if points.len() < 4 || points.len() != normals.len() {
        return None;
    }
    let (lo, hi) = points.iter().fold((points[0], points[0]), |(lo, hi), p| (lo.inf(p), hi.sup(p)));
    let size = (hi - lo).max();
    if size.is_nan() || size <= 0.0 {
        return None;
    }
    let cell = size / params.resolution.max(4) as f64;
    let pad = 2.0 * cell;
    let origin = lo - Vector3::repeat(pad);
    let dims: [usize; 3] = std::array::from_fn(|k| (((hi[k] - lo[k]) + 2.0 * pad) / cell).ceil() as usize + 1);
    let radius = params.radius_cells * cell;
    let field_of = PointField::new(points, normals, origin, radius.max(cell), radius, params.neighbours);
    // Grid values are kept at least 1 % of a cell from zero (the surface
    // moves by at most that): every crossing then lies strictly inside its
    // edge, the surface is a manifold, and no two of its vertices coincide
    // in the f32 positions that meshopt simplifies.
    let tiny = 0.01 * cell;
    // Each value depends on its grid point only, so the slices run in
    // parallel and the field is the same whatever the scheduling.
    use rayon::prelude::*;
    let field: Vec<f64> = (0..dims[2])
        .into_par_iter()
        .flat_map_iter(|k| {
            let field_of = &field_of;
            let mut near = Vec::new();
            let mut slice = Vec::with_capacity(dims[0] * dims[1]);
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    let x = origin + Vector3::new(i as f64, j as f64, k as f64) * cell;
                    let boundary = i == 0 || j == 0 || k == 0 || i + 1 == dims[0] || j + 1 == dims[1] || k + 1 == dims[2];
                    // Intersected with the half-space above the ground
                    // (z >= 0): a stone does not reach below its support.
                    let v = if boundary { cell } else { field_of.value(&x, &mut near).max(-x.z) };
                    slice.push(if v.abs() < tiny { if v < 0.0 { -tiny } else { tiny } } else { v });
                }
            }
            slice
        })
        .collect();
    let mesh = marching_tetrahedra(&field, dims, origin, cell);
    let mesh = clean(&mesh)?;
    mesh.validate_closed().ok().map(|_| mesh)
}

/// The field of [`implicit_surface`]: f(x) = sum_i w_i n_i . (x - p_i) /
/// sum_i w_i over the `k` nearest points found in a ring of buckets around
/// x, w_i = exp(-(|x - p_i|^2 - d_0^2) / h^2), d_0 the nearest distance.
///
/// The ring is a cube of buckets (`bucket` m on a side) around x's bucket,
/// 1, 2, 4, ... 128 buckets each way, grown until it holds k points (or
/// all of them). Within it, the k nearest by (squared distance, index), so
/// that the value does not depend on the order the points are visited in.
struct PointField<'a> {
    points: &'a [Point3<f64>],
    normals: &'a [Vector3<f64>],
    origin: Point3<f64>,
    bucket: f64,
    h2: f64,
    k: usize,
    /// A dense grid of buckets over the points (a hash map here cost most
    /// of the reconstruction's time in its lookups).
    dims: [i64; 3],
    buckets: Vec<Vec<usize>>,
    /// Each point's bucket.
    point_bucket: Vec<[i64; 3]>,
}

impl<'a> PointField<'a> {
    /// Buckets of `bucket` m from `origin` (at or below every point) on;
    /// Gaussian weight radius `radius` m; `k` nearest points.
    fn new(points: &'a [Point3<f64>], normals: &'a [Vector3<f64>], origin: Point3<f64>, bucket: f64, radius: f64, k: usize) -> Self {
        let point_bucket: Vec<[i64; 3]> = points.iter().map(|p| bucket_key(&origin, bucket, p)).collect();
        let dims: [i64; 3] = std::array::from_fn(|j| point_bucket.iter().map(|b| b[j]).max().unwrap_or(0).max(0) + 1);
        let mut buckets: Vec<Vec<usize>> = vec![Vec::new(); (dims[0] * dims[1] * dims[2]) as usize];
        for (i, b) in point_bucket.iter().enumerate() {
            // Clamped, should a point lie below `origin`.
            let [x, y, z] = b.map(|v| v.max(0));
            buckets[((z * dims[1] + y) * dims[0] + x) as usize].push(i);
        }
        Self { points, normals, origin, bucket, h2: radius * radius, k: k.max(1), dims, buckets, point_bucket }
    }

    /// Keep `e` in `near` if it is among the k nearest so far.
    fn offer(&self, near: &mut Vec<(f64, usize)>, e: (f64, usize)) {
        let nearer = |a: &(f64, usize), b: &(f64, usize)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
        if near.len() == self.k {
            if nearer(&e, &near[self.k - 1]).is_ge() {
                return;
            }
            near.pop();
        }
        let at = near.partition_point(|x| nearer(x, &e).is_lt());
        near.insert(at, e);
    }

    /// f(x). `near` is the caller's buffer, reused from one call to the next.
    fn value(&self, x: &Point3<f64>, near: &mut Vec<(f64, usize)>) -> f64 {
        let c = bucket_key(&self.origin, self.bucket, x);
        let need = self.k.min(self.points.len());
        // The first ring from its 27 buckets (clamped to the grid: buckets
        // off it hold nothing).
        near.clear();
        let mut seen = 0usize;
        let span = |j: usize| (c[j] - 1).max(0)..=(c[j] + 1).min(self.dims[j] - 1);
        for bx in span(0) {
            for by in span(1) {
                for bz in span(2) {
                    let b = &self.buckets[((bz * self.dims[1] + by) * self.dims[0] + bx) as usize];
                    for &i in b {
                        self.offer(near, ((self.points[i] - x).norm_squared(), i));
                    }
                    seen += b.len();
                }
            }
        }
        if seen < need {
            // Far from the cloud: the wider rings from the points' own
            // buckets in one pass, the same sets without visiting up to
            // 257^3 mostly empty buckets. A point's level is its Chebyshev
            // distance in buckets rounded up to a power of two: level l is
            // in ring 2^l; the search stops at ring 128 (level 7).
            let level = |b: &[i64; 3]| -> usize {
                let d = (0..3).map(|j| (b[j] - c[j]).abs()).max().unwrap_or(0).max(1) as u64;
                d.next_power_of_two().trailing_zeros() as usize
            };
            let mut count = [0usize; 8];
            for b in &self.point_bucket {
                if let Some(n) = count.get_mut(level(b)) {
                    *n += 1;
                }
            }
            let mut total = 0;
            let mut last = count.len() - 1;
            for (l, n) in count.iter().enumerate() {
                total += n;
                if total >= need {
                    last = l;
                    break;
                }
            }
            near.clear();
            for (i, b) in self.point_bucket.iter().enumerate() {
                if level(b) <= last {
                    self.offer(near, ((self.points[i] - x).norm_squared(), i));
                }
            }
        }
        if near.is_empty() {
            for (i, p) in self.points.iter().enumerate() {
                self.offer(near, ((p - x).norm_squared(), i));
            }
        }
        let d0 = near.first().map_or(f64::INFINITY, |e| e.0);
        let (mut num, mut den) = (0.0, 0.0);
        for &(d2, i) in near.iter() {
            // Relative to the nearest, so that far from the cloud the
            // weights do not all underflow.
            let w = (-(d2 - d0) / self.h2).exp();
            num += w * self.normals[i].dot(&(x - self.points[i]));
            den += w;
        }
        num / den
    }
}

/// The bucket of `p` on a grid of `bucket` m cells from `origin`.
fn bucket_key(origin: &Point3<f64>, bucket: f64, p: &Point3<f64>) -> [i64; 3] {
    std::array::from_fn(|j| ((p[j] - origin[j]) / bucket).floor() as i64)
}

/// The zero set of a grid field (negative inside) by marching tetrahedra
/// over the six Kuhn tetrahedra of each cell, outward winding.
fn marching_tetrahedra(field: &[f64], dims: [usize; 3], origin: Point3<f64>, cell: f64) -> TriMesh {
    // Cell corners: bit 0 = +x, bit 1 = +y, bit 2 = +z. The six tetrahedra
    // share the diagonal 0-7, one per monotone path, so neighbouring cells
    // subdivide their common face the same way.
    const TETS: [[usize; 4]; 6] = [[0, 1, 3, 7], [0, 2, 3, 7], [0, 2, 6, 7], [0, 4, 6, 7], [0, 4, 5, 7], [0, 1, 5, 7]];
    let idx = |i: usize, j: usize, k: usize| (k * dims[1] + j) * dims[0] + i;
    let pos = |g: usize| {
        let i = g % dims[0];
        let j = (g / dims[0]) % dims[1];
        let k = g / (dims[0] * dims[1]);
        origin + Vector3::new(i as f64, j as f64, k as f64) * cell
    };
    let mut mesh = TriMesh::default();
    let mut edge_vertex: HashMap<(usize, usize), u32> = HashMap::default();
    let mut vertex = |a: usize, b: usize, mesh: &mut TriMesh| -> u32 {
        let key = (a.min(b), a.max(b));
        *edge_vertex.entry(key).or_insert_with(|| {
            let (va, vb) = (field[a], field[b]);
            let t = va / (va - vb);
            mesh.vertices.push(pos(a) + (pos(b) - pos(a)) * t);
            (mesh.vertices.len() - 1) as u32
        })
    };
    for k in 0..dims[2] - 1 {
        for j in 0..dims[1] - 1 {
            for i in 0..dims[0] - 1 {
                let corner: [usize; 8] = std::array::from_fn(|c| idx(i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1)));
                if corner.iter().all(|&g| field[g] < 0.0) || corner.iter().all(|&g| field[g] >= 0.0) {
                    continue;
                }
                for tet in TETS {
                    let g: [usize; 4] = tet.map(|c| corner[c]);
                    let (inside, outside): (Vec<usize>, Vec<usize>) = g.iter().partition(|&&v| field[v] < 0.0);
                    if inside.is_empty() || outside.is_empty() {
                        continue;
                    }
                    // Outward: from the inside corners towards the outside ones.
                    let centre = |s: &[usize]| s.iter().fold(Vector3::zeros(), |a, &v| a + pos(v).coords) / s.len() as f64;
                    let out_dir = centre(&outside) - centre(&inside);
                    let emit = |tri: [u32; 3], mesh: &mut TriMesh| {
                        let [a, b, c] = tri.map(|v| mesh.vertices[v as usize]);
                        if (b - a).cross(&(c - a)).dot(&out_dir) >= 0.0 {
                            mesh.triangles.push(tri);
                        } else {
                            mesh.triangles.push([tri[0], tri[2], tri[1]]);
                        }
                    };
                    match (inside.len(), outside.len()) {
                        (1, 3) | (3, 1) => {
                            let (lone, others) = if inside.len() == 1 { (inside[0], &outside) } else { (outside[0], &inside) };
                            let t = [vertex(lone, others[0], &mut mesh), vertex(lone, others[1], &mut mesh), vertex(lone, others[2], &mut mesh)];
                            emit(t, &mut mesh);
                        }
                        _ => {
                            let (a, b, c, d) = (inside[0], inside[1], outside[0], outside[1]);
                            let (ac, ad, bd, bc) = (vertex(a, c, &mut mesh), vertex(a, d, &mut mesh), vertex(b, d, &mut mesh), vertex(b, c, &mut mesh));
                            emit([ac, ad, bd], &mut mesh);
                            emit([ac, bd, bc], &mut mesh);
                        }
                    }
                }
            }
        }
    }
    mesh
}

/// Drops degenerate and duplicate triangles, keeps the connected part of
/// largest absolute volume and turns it outward. `None` if nothing is left.
pub fn clean(mesh: &TriMesh) -> Option<TriMesh> {
    if mesh.vertices.is_empty() || mesh.triangles.is_empty() {
        return None;
    }
    let (lo, _) = mesh.aabb();
    let vertices = &mesh.vertices;
    // Triangles on the same three vertices: copies of one orientation are
    // one triangle; a pair of opposite orientations is a fold of zero
    // volume, and both go.
    let mut by_set: HashMap<[u32; 3], Vec<[u32; 3]>> = HashMap::default();
    let mut order = Vec::new();
    for &t in &mesh.triangles {
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            continue;
        }
        let mut s = t;
        s.sort_unstable();
        let e = by_set.entry(s).or_default();
        if e.is_empty() {
            order.push(s);
        }
        e.push(t);
    }
    let even = |t: &[u32; 3]| {
        // Orientation parity: rotate the smallest index first.
        let k = (0..3).min_by_key(|&k| t[k]).unwrap_or(0);
        t[(k + 1) % 3] < t[(k + 2) % 3]
    };
    let mut triangles = Vec::new();
    for s in order {
        let ts = &by_set[&s];
        let pos = ts.iter().filter(|t| even(t)).count();
        let neg = ts.len() - pos;
        if pos > neg {
            triangles.push(*ts.iter().find(|t| even(t)).expect("counted"));
        } else if neg > pos {
            triangles.push(*ts.iter().find(|t| !even(t)).expect("counted"));
        }
    }
    // Connected components over shared vertices (union-find).
    let mut parent: Vec<u32> = (0..vertices.len() as u32).collect();
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            parent[x as usize] = parent[parent[x as usize] as usize];
            x = parent[x as usize];
        }
        x
    }
    for t in &triangles {
        let a = find(&mut parent, t[0]);
        for &v in &t[1..] {
            let b = find(&mut parent, v);
            if a != b {
                parent[b as usize] = a;
            }
        }
    }
    let mut volume: HashMap<u32, f64> = HashMap::default();
    for t in &triangles {
        let root = find(&mut parent, t[0]);
        let [a, b, c] = [vertices[t[0] as usize], vertices[t[1] as usize], vertices[t[2] as usize]];
        let (a, b, c) = (a - lo, b - lo, c - lo);
        *volume.entry(root).or_default() += a.dot(&b.cross(&c)) / 6.0;
    }
    let (&best, &v) = volume.iter().max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()).then(b.0.cmp(a.0)))?;
    let mut keep: Vec<[u32; 3]> = triangles.into_iter().filter(|t| find(&mut parent, t[0]) == best).collect();
    if v < 0.0 {
        for t in &mut keep {
            t.swap(1, 2);
        }
    }
    Some(compact(vertices, &keep))
}

/// The vertices that `triangles` use, renumbered in order of first use.
fn compact(vertices: &[Point3<f64>], triangles: &[[u32; 3]]) -> TriMesh {
    let mut map: HashMap<u32, u32> = HashMap::default();
    let mut out = TriMesh::default();
    for t in triangles {
        let nt = t.map(|v| {
            *map.entry(v).or_insert_with(|| {
                out.vertices.push(vertices[v as usize]);
                (out.vertices.len() - 1) as u32
            })
        });
        out.triangles.push(nt);
    }
    out
}

/// Quadric edge collapse (meshopt) down to at most `max_faces` triangles;
/// an error saying why if no result is closed. meshopt occasionally
/// collapses an edge into a non-manifold pinch; a slightly lower target
/// takes another path, so targets of 100 %, 90 %, ... 50 % of `max_faces`
/// are tried in turn.
pub fn simplify(mesh: &TriMesh, max_faces: usize) -> Result<TriMesh, String> {
    if mesh.triangles.len() <= max_faces {
        return Ok(mesh.clone());
    }
    // meshopt works in f32: move to the centre first so that nothing is
    // lost on a stone far from the origin.
    let (lo, hi) = mesh.aabb();
    let centre = nalgebra::center(&lo, &hi);
    let positions: Vec<[f32; 3]> = mesh
        .vertices
        .iter()
        .map(|p| {
            let d = p - centre;
            [d.x as f32, d.y as f32, d.z as f32]
        })
        .collect();
    let mut why = String::new();
    for tenth in (5..=10).rev() {
        let target = (max_faces * tenth / 10).max(4);
        // A target error of 1 (the whole mesh) lets it collapse until the
        // face count is met; a few passes finish what one pass leaves when
        // it refuses collapses that would fold the surface.
        let mut out = mesh.flat_triangles();
        for _ in 0..4 {
            if out.len() <= target * 3 {
                break;
            }
            out = meshopt::simplify_decoder(&out, &positions, target * 3, 1.0, meshopt::SimplifyOptions::None, None);
        }
        if out.is_empty() || out.len() > max_faces * 3 {
            why = format!("quadric edge collapse stopped at {} faces", out.len() / 3);
            continue;
        }
        let tris: Vec<[u32; 3]> = out.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let Some(simplified) = clean(&compact(&mesh.vertices, &tris)) else {
            why = "nothing left after simplification".into();
            continue;
        };
        match simplified.validate_closed() {
            Ok(()) => return Ok(simplified),
            Err(e) => why = format!("the simplified mesh is not closed ({e})"),
        }
    }
    Err(why)
}

/// The convex hull of points, outward winding (parry); `None` for fewer
/// than four points not in one plane.
pub fn convex_hull(points: &[Point3<f64>]) -> Option<TriMesh> {
    if points.len() < 4 {
        return None;
    }
    let (vertices, triangles) = parry3d_f64::transformation::try_convex_hull(points).ok()?;
    let mesh = TriMesh { vertices, triangles };
    mesh.validate_closed().ok().map(|_| mesh)
}

/// The convex hull of at most `max_faces` faces: the hull of a
/// farthest-point subset of its vertices when the full hull has more (a
/// hull of V vertices has at most 2V - 4 faces).
pub fn convex_hull_at_most(points: &[Point3<f64>], max_faces: usize) -> Option<TriMesh> {
    let hull = convex_hull(points)?;
    if hull.triangles.len() <= max_faces {
        return Some(hull);
    }
    let keep = (max_faces + 4) / 2;
    let v = &hull.vertices;
    // Farthest-point sampling, starting from the vertex farthest from the
    // centroid: spreads the kept vertices over the hull.
    let centroid = Point3::from(v.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / v.len() as f64);
    let first = (0..v.len()).max_by(|&a, &b| (v[a] - centroid).norm_squared().total_cmp(&(v[b] - centroid).norm_squared()))?;
    let mut dist: Vec<f64> = v.iter().map(|p| (p - v[first]).norm_squared()).collect();
    let mut chosen = vec![v[first]];
    while chosen.len() < keep {
        let next = (0..v.len()).max_by(|&a, &b| dist[a].total_cmp(&dist[b]))?;
        chosen.push(v[next]);
        for (d, p) in dist.iter_mut().zip(v) {
            *d = d.min((p - v[next]).norm_squared());
        }
    }
    convex_hull(&chosen)
}

/// Concavity of a closed mesh: 1 - V / V_hull, 0 for a convex solid.
pub fn concavity(mesh: &TriMesh) -> f64 {
    match convex_hull(&mesh.vertices) {
        Some(h) => {
            let vh = h.signed_volume();
            if vh > 0.0 { (1.0 - mesh.signed_volume() / vh).max(0.0) } else { 0.0 }
        }
        None => 0.0,
    }
}

/// Concavity above which a stone is simulated as a convex decomposition
/// instead of its hull: 0.15, so that a stone whose hull adds more than
/// 15 % to its volume (a marked dent or saddle, where another stone could
/// lodge) keeps that dent; rounded pebbles stay well below it.
pub const CONCAVITY_THRESHOLD: f64 = 0.15;

/// Collision kind for a mesh of this [`concavity`]: see
/// [`CONCAVITY_THRESHOLD`].
pub fn collision_kind(concavity: f64) -> CollisionKind {
    if concavity > CONCAVITY_THRESHOLD { CollisionKind::ConvexDecomposition } else { CollisionKind::ConvexHull }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The field against the search it replaced: the ring of buckets
    /// grown 1, 2, 4, ... 128 by visiting every bucket in it, then the k
    /// nearest of the ring. Points in clusters with empty space between
    /// them, so that grid points far from the cloud need the wide rings.
    #[test]
    fn field_equals_the_bucket_ring_scan() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for trial in 0..6 {
            let n = [3usize, 7, 40, 200, 600, 50][trial];
            let centres: Vec<Point3<f64>> =
                (0..3).map(|_| Point3::new(rng.random_range(0.0..0.1), rng.random_range(0.0..0.1), rng.random_range(0.0..0.05))).collect();
            let points: Vec<Point3<f64>> = (0..n)
                .map(|i| centres[i % 3] + Vector3::new(rng.random_range(-0.004..0.004), rng.random_range(-0.004..0.004), rng.random_range(-0.004..0.004)))
                .collect();
            let normals: Vec<Vector3<f64>> =
                (0..n).map(|_| Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)).normalize()).collect();
            let origin = Point3::new(-0.01, -0.01, -0.01);
            let (bucket, k) = (0.0025 * (1 + trial % 3) as f64, 6);
            let field = PointField::new(&points, &normals, origin, bucket, 0.0025, k);
            let key = |p: &Point3<f64>| -> [i64; 3] { std::array::from_fn(|j| ((p[j] - origin[j]) / bucket).floor() as i64) };
            let oracle = |x: &Point3<f64>| -> f64 {
                let c = key(x);
                let mut ring = 1i64;
                let mut near: Vec<(f64, usize)>;
                loop {
                    near = Vec::new();
                    for dx in -ring..=ring {
                        for dy in -ring..=ring {
                            for dz in -ring..=ring {
                                let b = [c[0] + dx, c[1] + dy, c[2] + dz];
                                near.extend((0..n).filter(|&i| key(&points[i]) == b).map(|i| ((points[i] - x).norm_squared(), i)));
                            }
                        }
                    }
                    if near.len() >= k.min(n) || ring > 64 {
                        break;
                    }
                    ring *= 2;
                }
                near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                near.truncate(k);
                let d0 = near[0].0;
                let (mut num, mut den) = (0.0, 0.0);
                for &(d2, i) in &near {
                    let w = (-(d2 - d0) / (0.0025f64 * 0.0025)).exp();
                    num += w * normals[i].dot(&(x - points[i]));
                    den += w;
                }
                num / den
            };
            let mut buf = Vec::new();
            for _ in 0..40 {
                // Near a cluster and up to 3 cm above it: rings of 1 to 64
                // buckets (the other clusters are up to 14 cm away).
                let near_cloud = centres[rng.random_range(0..3)] + Vector3::new(rng.random_range(-0.01..0.01), rng.random_range(-0.01..0.01), 0.0);
                let x = near_cloud + Vector3::new(0.0, 0.0, rng.random_range(0.0..0.03));
                assert_eq!(field.value(&x, &mut buf), oracle(&x), "trial {trial} at {x:?}");
            }
        }
    }

    #[test]
    fn implicit_surface_closes_a_sampled_sphere() {
        // Resting on the ground: the surface is cut at z = 0.
        let lift = Vector3::new(0.0, 0.0, 0.0201);
        let sphere = TriMesh::uv_sphere(0.02, 20, 40).translated(lift);
        let normals: Vec<Vector3<f64>> = sphere.vertices.iter().map(|p| (p - lift).coords.normalize()).collect();
        let m = implicit_surface(&sphere.vertices, &normals, &ImplicitParams::default()).expect("closed");
        let v = m.signed_volume();
        let exact = 4.0 / 3.0 * std::f64::consts::PI * 0.02f64.powi(3);
        assert!((v - exact).abs() / exact < 0.03, "{v} vs {exact}");
        assert!(compare_radius(&m.translated(-lift), 0.02) < 0.001);
    }

    fn compare_radius(m: &TriMesh, r: f64) -> f64 {
        m.vertices.iter().map(|p| (p.coords.norm() - r).abs()).fold(0.0, f64::max)
    }

    #[test]
    fn simplification_keeps_the_mesh_closed() {
        let sphere = TriMesh::uv_sphere(0.02, 30, 60);
        let s = simplify(&sphere, 250).unwrap();
        assert!(s.triangles.len() <= 250);
        s.validate_closed().unwrap();
        let (v0, v1) = (sphere.signed_volume(), s.signed_volume());
        // A 250-face polytope inside the sphere loses about 5 %.
        assert!((v0 - v1).abs() / v0 < 0.08, "{v0} {v1}");
    }

    #[test]
    fn hull_face_budget_and_concavity() {
        let sphere = TriMesh::uv_sphere(0.02, 30, 60);
        let h = convex_hull_at_most(&sphere.vertices, 100).unwrap();
        assert!(h.triangles.len() <= 100);
        h.validate_closed().unwrap();
        assert!(concavity(&sphere) < 1e-9);
        assert_eq!(collision_kind(concavity(&TriMesh::cuboid(1.0, 1.0, 1.0))), CollisionKind::ConvexHull);
        // Two boxes in an L: the hull adds a quarter of the volume.
        let mut l = TriMesh::cuboid(1.0, 0.25, 0.25).translated(Vector3::new(0.0, -0.75, 0.0));
        let arm = TriMesh::cuboid(0.25, 1.0, 0.25).translated(Vector3::new(-0.75, 0.5, 0.0));
        let base = l.vertices.len() as u32;
        l.vertices.extend(arm.vertices);
        l.triangles.extend(arm.triangles.iter().map(|t| t.map(|i| i + base)));
        assert!(concavity(&l) > CONCAVITY_THRESHOLD);
        assert_eq!(collision_kind(concavity(&l)), CollisionKind::ConvexDecomposition);
    }
}
