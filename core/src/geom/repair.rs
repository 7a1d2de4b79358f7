//! Meshes as scanners and modelling tools write them, made into the
//! closed, outward-wound surfaces the planner needs, with a note for each
//! repair.
//!
//! Files from MeshLab, Blender, Open3D and photogrammetry tools describe
//! closed surfaces in ways [`TriMesh::validate_closed`] refuses: the same
//! position under several indices at texture seams, faces listed twice,
//! zero-area slivers, patches wound the other way, or the whole surface
//! wound inward. [`repair`], in order:
//!
//! 1. welds vertices closer than [`WELD_RELATIVE`] of the bounding-box
//!    diagonal (a grid of that cell size; the first of a cluster is kept);
//! 2. drops faces that repeat a vertex after welding, faces of (almost)
//!    no area, and faces that use the same three vertices as an earlier
//!    one;
//! 3. drops the vertices no face uses;
//! 4. makes the winding consistent across every edge two faces share
//!    (breadth first from the first face of each connected part), then
//!    turns each closed part outward (positive volume).
//!
//! It never fills a hole: a surface with one is still refused by
//! [`TriMesh::validate_closed`], and [`describe_hole`] says where.

use super::TriMesh;
use nalgebra::{Point3, Vector3};
use std::collections::{HashMap, HashSet, VecDeque};

/// Vertices closer than this fraction of the bounding-box diagonal are one
/// vertex.
pub const WELD_RELATIVE: f64 = 1e-6;

/// The repaired mesh and one note per kind of repair made (empty when the
/// mesh needed none).
pub fn repair(mesh: &TriMesh) -> (TriMesh, Vec<String>) {
    let mut notes = Vec::new();
    if mesh.vertices.is_empty() || mesh.vertices.iter().any(|p| !p.coords.iter().all(|c| c.is_finite())) {
        return (mesh.clone(), notes);
    }
    let n = mesh.vertices.len();
    if mesh.triangles.iter().flatten().any(|&v| v as usize >= n) {
        return (mesh.clone(), notes);
    }
    let (lo, hi) = mesh.aabb();
    let tol = WELD_RELATIVE * (hi - lo).norm();

    // 1. Weld.
    let (map, welded) = weld(&mesh.vertices, tol);
    if welded > 0 {
        notes.push(format!("welded {welded} vertices that repeat another's position (within {tol:.1e} m)"));
    }

    // 2. Degenerate and duplicate faces.
    let mut seen = HashSet::new();
    let (mut degenerate, mut duplicate) = (0, 0);
    let mut triangles = Vec::with_capacity(mesh.triangles.len());
    for t in &mesh.triangles {
        let t = [map[t[0] as usize], map[t[1] as usize], map[t[2] as usize]];
        let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] || (b - a).cross(&(c - a)).norm() <= tol * tol {
            degenerate += 1;
            continue;
        }
        let mut key = t;
        key.sort_unstable();
        if !seen.insert(key) {
            duplicate += 1;
            continue;
        }
        triangles.push(t);
    }
    if degenerate > 0 {
        notes.push(format!("dropped {degenerate} degenerate faces (a repeated vertex or no area)"));
    }
    if duplicate > 0 {
        notes.push(format!("dropped {duplicate} faces that repeat another face's vertices"));
    }

    // 3. Unused vertices.
    let mut used = vec![false; n];
    for &v in triangles.iter().flatten() {
        used[v as usize] = true;
    }
    let mut new_index = vec![u32::MAX; n];
    let mut vertices = Vec::new();
    for (i, p) in mesh.vertices.iter().enumerate().filter(|(i, _)| used[*i]) {
        new_index[i] = vertices.len() as u32;
        vertices.push(*p);
    }
    for v in triangles.iter_mut().flatten() {
        *v = new_index[*v as usize];
    }
    let unused = n - welded - vertices.len();
    if unused > 0 {
        notes.push(format!("dropped {unused} vertices no face uses"));
    }
    let mut out = TriMesh { vertices, triangles };

    // 4. Winding.
    let (flipped, reversed) = orient(&mut out);
    if flipped > 0 {
        notes.push(format!("turned {flipped} faces whose winding disagreed with their neighbours'"));
    }
    if reversed > 0 {
        notes.push(format!("reversed the winding of {reversed} closed part(s) that faced inward"));
    }
    (out, notes)
}

/// For each vertex the index of the vertex it is welded to (the first of
/// its cluster), and how many were welded away.
fn weld(vertices: &[Point3<f64>], tol: f64) -> (Vec<u32>, usize) {
    let mut map = Vec::with_capacity(vertices.len());
    let mut welded = 0;
    if tol <= 0.0 {
        // A single point, repeated: every vertex is the first.
        let mut exact: HashMap<[u64; 3], u32> = HashMap::new();
        for (i, p) in vertices.iter().enumerate() {
            let key = [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
            let k = *exact.entry(key).or_insert(i as u32);
            welded += usize::from(k != i as u32);
            map.push(k);
        }
        return (map, welded);
    }
    let cell = |p: &Point3<f64>| [(p.x / tol).floor() as i64, (p.y / tol).floor() as i64, (p.z / tol).floor() as i64];
    let mut grid: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
    for (i, p) in vertices.iter().enumerate() {
        let c = cell(p);
        let mut found = None;
        'search: for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(list) = grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz])
                        && let Some(&k) = list.iter().find(|&&k| (vertices[k as usize] - p).norm() <= tol)
                    {
                        found = Some(k);
                        break 'search;
                    }
                }
            }
        }
        match found {
            Some(k) => {
                welded += 1;
                map.push(k);
            }
            None => {
                grid.entry(c).or_default().push(i as u32);
                map.push(i as u32);
            }
        }
    }
    (map, welded)
}

/// Makes the winding agree across every edge exactly two faces share,
/// part by part, then turns each closed part with negative volume
/// outward. Returns (faces turned to agree, closed parts reversed).
fn orient(mesh: &mut TriMesh) -> (usize, usize) {
    let m = mesh.triangles.len();
    let mut by_edge: HashMap<(u32, u32), Vec<usize>> = HashMap::with_capacity(3 * m);
    for (f, t) in mesh.triangles.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            by_edge.entry((a.min(b), a.max(b))).or_default().push(f);
        }
    }
    let has_directed = |t: &[u32; 3], a: u32, b: u32| (0..3).any(|k| t[k] == a && t[(k + 1) % 3] == b);
    let mut done = vec![false; m];
    let (mut flipped, mut reversed) = (0, 0);
    for start in 0..m {
        if done[start] {
            continue;
        }
        done[start] = true;
        let mut part = vec![start];
        let mut closed = true;
        let mut queue = VecDeque::from([start]);
        while let Some(f) = queue.pop_front() {
            let t = mesh.triangles[f];
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                let faces = &by_edge[&(a.min(b), a.max(b))];
                if faces.len() != 2 {
                    closed = false;
                    continue;
                }
                let g = if faces[0] == f { faces[1] } else { faces[0] };
                if done[g] {
                    continue;
                }
                done[g] = true;
                // A neighbour agreeing with f runs the shared edge b -> a.
                if has_directed(&mesh.triangles[g], a, b) {
                    mesh.triangles[g].swap(1, 2);
                    flipped += 1;
                }
                part.push(g);
                queue.push_back(g);
            }
        }
        if closed {
            let volume: f64 = part
                .iter()
                .map(|&f| {
                    let [a, b, c] = mesh.triangles[f].map(|i| mesh.vertices[i as usize].coords);
                    a.dot(&b.cross(&c))
                })
                .sum();
            if volume < 0.0 {
                for &f in &part {
                    mesh.triangles[f].swap(1, 2);
                }
                reversed += 1;
            }
        }
    }
    (flipped, reversed)
}

/// Where a mesh is open, if it is: its edges used by one face only, how
/// long they are together, and a vertex on one of them. `None` when every
/// edge has two faces.
pub fn describe_hole(mesh: &TriMesh) -> Option<String> {
    let mut count: HashMap<(u32, u32), usize> = HashMap::new();
    for t in &mesh.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *count.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let mut open: Vec<(u32, u32)> = count.into_iter().filter(|&(_, c)| c == 1).map(|(e, _)| e).collect();
    if open.is_empty() {
        return None;
    }
    open.sort_unstable();
    let at = |i: u32| mesh.vertices.get(i as usize).copied().unwrap_or(Point3::origin());
    let length: f64 = open.iter().map(|&(a, b)| (at(a) - at(b)).norm()).sum();
    let p = at(open[0].0);
    let span = open.iter().flat_map(|&(a, b)| [at(a), at(b)]).fold((p, p), |(lo, hi), q| (lo.inf(&q), hi.sup(&q)));
    let size: Vector3<f64> = span.1 - span.0;
    Some(format!(
        "the surface has a hole: {} edge(s) with a face on one side only, {:.4} m of edge in all, within a box of {:.4} x {:.4} x {:.4} m, \
         one at vertex {} ({:.6}, {:.6}, {:.6})",
        open.len(),
        length,
        size.x,
        size.y,
        size.z,
        open[0].0,
        p.x,
        p.y,
        p.z
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 2 x 1 x 1 box whose six faces each have their own four vertices,
    /// as a file with per-face normals or texture seams stores it.
    fn box_with_seams() -> TriMesh {
        let clean = TriMesh::cuboid(1.0, 0.5, 0.5);
        let mut out = TriMesh::default();
        for t in &clean.triangles {
            let base = out.vertices.len() as u32;
            out.vertices.extend(t.iter().map(|&i| clean.vertices[i as usize]));
            out.triangles.push([base, base + 1, base + 2]);
        }
        out
    }

    #[test]
    fn seams_are_welded_and_the_volume_kept() {
        let clean = TriMesh::cuboid(1.0, 0.5, 0.5);
        let seams = box_with_seams();
        assert!(seams.validate_closed().is_err());
        let (fixed, notes) = repair(&seams);
        fixed.validate_closed().unwrap();
        assert_eq!(fixed.vertices.len(), 8);
        assert!((fixed.signed_volume() - clean.signed_volume()).abs() < 1e-12);
        assert_eq!(notes.len(), 1, "{notes:?}");
        assert!(notes[0].starts_with(&format!("welded {} vertices", 3 * clean.triangles.len() - 8)), "{notes:?}");
        // A clean mesh needs nothing.
        let (same, none) = repair(&clean);
        assert!(none.is_empty(), "{none:?}");
        assert_eq!(same, clean);
    }

    #[test]
    fn winding_is_made_consistent_and_outward() {
        let clean = TriMesh::cuboid(1.0, 0.5, 0.5);
        let mut mixed = clean.clone();
        for t in mixed.triangles.iter_mut().step_by(3) {
            t.swap(0, 1);
        }
        assert!(mixed.validate_closed().is_err());
        let (fixed, notes) = repair(&mixed);
        fixed.validate_closed().unwrap();
        assert!((fixed.signed_volume() - clean.signed_volume()).abs() < 1e-12);
        assert!(notes.iter().any(|n| n.contains("winding disagreed")), "{notes:?}");
        // Inside out: every face reversed.
        let mut inside_out = clean.clone();
        for t in &mut inside_out.triangles {
            t.swap(1, 2);
        }
        let (fixed, notes) = repair(&inside_out);
        fixed.validate_closed().unwrap();
        assert!((fixed.signed_volume() - clean.signed_volume()).abs() < 1e-12);
        assert_eq!(notes, vec!["reversed the winding of 1 closed part(s) that faced inward".to_string()]);
    }

    #[test]
    fn degenerate_duplicate_faces_and_stray_vertices_go() {
        let clean = TriMesh::cuboid(1.0, 0.5, 0.5);
        let mut m = clean.clone();
        m.triangles.push(m.triangles[0]);
        let r = m.triangles[1];
        m.triangles.push([r[2], r[0], r[1]]);
        m.triangles.push([0, 0, 1]);
        m.vertices.push(Point3::new(5.0, 5.0, 5.0));
        let (fixed, notes) = repair(&m);
        fixed.validate_closed().unwrap();
        assert_eq!(fixed.triangles.len(), clean.triangles.len());
        assert_eq!(fixed.vertices.len(), 8);
        for want in ["dropped 1 degenerate", "dropped 2 faces that repeat", "dropped 1 vertices no face uses"] {
            assert!(notes.iter().any(|n| n.starts_with(want)), "{want}: {notes:?}");
        }
    }

    #[test]
    fn a_hole_is_not_filled_and_is_located() {
        let clean = TriMesh::cuboid(1.0, 0.5, 0.5);
        assert!(describe_hole(&clean).is_none());
        // Without the two triangles of one face: a 1 x 1 square hole.
        let top: Vec<usize> = (0..clean.triangles.len())
            .filter(|&f| clean.triangles[f].iter().all(|&i| clean.vertices[i as usize].x > 0.99))
            .collect();
        assert_eq!(top.len(), 2);
        let open = TriMesh {
            vertices: clean.vertices.clone(),
            triangles: clean.triangles.iter().enumerate().filter(|(f, _)| !top.contains(f)).map(|(_, t)| *t).collect(),
        };
        let (fixed, _) = repair(&open);
        assert!(fixed.validate_closed().is_err());
        let why = describe_hole(&fixed).unwrap();
        assert!(why.contains("4 edge(s)") && why.contains("4.0000 m of edge") && why.contains("(1.000000,"), "{why}");
    }
}
