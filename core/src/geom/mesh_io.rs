//! Mesh and point-cloud files: OBJ (via `tobj`) and PLY (via `ply-rs`),
//! ASCII or binary.

use super::TriMesh;
use nalgebra::Point3;
use ply_rs::ply::Property;

/// A file that could not be read as a mesh or a point cloud.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeshIoError {
    /// The OBJ parser refused the data.
    #[error("not a valid OBJ file: {0}")]
    Obj(String),
    /// The PLY parser refused the data.
    #[error("not a valid PLY file: {0}")]
    Ply(String),
    /// The file parsed but holds no usable geometry.
    #[error("{0}")]
    Content(String),
}

/// Reads a triangle mesh from OBJ bytes; polygons are triangulated and all
/// objects in the file are merged. Faces index positions by the positions'
/// own indices: texture and normal indices play no part in the topology
/// (a file whose corners carry their own texture coordinates keeps one
/// vertex per position).
pub fn read_obj(data: &[u8]) -> Result<TriMesh, MeshIoError> {
    let mut reader = std::io::BufReader::new(data);
    let opts = tobj::LoadOptions { triangulate: true, single_index: false, ..Default::default() };
    let (models, _materials) = tobj::load_obj_buf(&mut reader, &opts, |_| Err(tobj::LoadError::OpenFileFailed))
        .map_err(|e| MeshIoError::Obj(e.to_string()))?;
    let mut mesh = TriMesh::default();
    for m in models {
        let base = mesh.vertices.len() as u32;
        let pos = &m.mesh.positions;
        mesh.vertices.extend(pos.chunks_exact(3).map(|c| Point3::new(c[0], c[1], c[2])));
        mesh.triangles.extend(m.mesh.indices.chunks_exact(3).map(|c| [base + c[0], base + c[1], base + c[2]]));
    }
    if mesh.vertices.is_empty() {
        return Err(MeshIoError::Content("OBJ file has no vertices".into()));
    }
    Ok(mesh)
}

fn scalar(p: &Property) -> Option<f64> {
    Some(match *p {
        Property::Char(v) => v as f64,
        Property::UChar(v) => v as f64,
        Property::Short(v) => v as f64,
        Property::UShort(v) => v as f64,
        Property::Int(v) => v as f64,
        Property::UInt(v) => v as f64,
        Property::Float(v) => v as f64,
        Property::Double(v) => v,
        _ => return None,
    })
}

fn index_list(p: &Property) -> Option<Vec<i64>> {
    Some(match p {
        Property::ListChar(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListUChar(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListShort(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListUShort(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListInt(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListUInt(v) => v.iter().map(|&x| x as i64).collect(),
        _ => return None,
    })
}

type Ply = ply_rs::ply::Ply<ply_rs::ply::DefaultElement>;

/// Most elements of one kind a PLY file may declare.
pub const MAX_PLY_ELEMENTS: u64 = 10_000_000;

/// Checks the header before ply-rs sees it: ply-rs 0.1 panics on an
/// element count its integer type cannot hold and reserves what a count
/// promises, so every `element NAME COUNT` must parse, be at most
/// [`MAX_PLY_ELEMENTS`], and fit in the bytes after the header (one byte
/// an element at least, as no element is smaller).
fn check_ply_header(data: &[u8]) -> Result<(), MeshIoError> {
    let end = data.windows(10).position(|w| w == b"end_header").ok_or_else(|| MeshIoError::Ply("no end_header line".into()))?;
    let body = data.len().saturating_sub(end + 10) as u64;
    let header = String::from_utf8_lossy(&data[..end]);
    let mut total = 0u64;
    for line in header.lines().map(str::trim) {
        let mut words = line.split_whitespace();
        if words.next() != Some("element") {
            continue;
        }
        let (name, count) = (words.next().unwrap_or(""), words.next().unwrap_or(""));
        let n: u64 = count.parse().map_err(|_| MeshIoError::Ply(format!("element '{name}' has count '{count}', not a whole number")))?;
        if n > MAX_PLY_ELEMENTS {
            return Err(MeshIoError::Ply(format!("element '{name}' declares {n} items; at most {MAX_PLY_ELEMENTS} are read")));
        }
        total += n;
    }
    if total > body {
        return Err(MeshIoError::Ply(format!("the header declares {total} items but only {body} bytes follow it")));
    }
    Ok(())
}

fn parse_ply(data: &[u8]) -> Result<Ply, MeshIoError> {
    check_ply_header(data)?;
    let mut reader = std::io::BufReader::new(data);
    // ply-rs unwraps inside its grammar; a panic there is a refused file,
    // not a dead server.
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| ply_rs::parser::Parser::<ply_rs::ply::DefaultElement>::new().read_ply(&mut reader)))
        .map_err(|_| MeshIoError::Ply("the PLY parser failed on this file".into()))?
        .map_err(|e| MeshIoError::Ply(e.to_string()))
}

fn ply_vertices(ply: &Ply) -> Result<Vec<Point3<f64>>, MeshIoError> {
    let verts = ply.payload.get("vertex").ok_or_else(|| MeshIoError::Content("PLY file has no vertex element".into()))?;
    verts
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let get = |k: &str| {
                v.get(k).and_then(scalar).ok_or_else(|| MeshIoError::Content(format!("PLY vertex {i} has no numeric '{k}' property")))
            };
            Ok(Point3::new(get("x")?, get("y")?, get("z")?))
        })
        .collect()
}

/// Reads a triangle mesh from PLY bytes; polygons are fanned into triangles.
pub fn read_ply_mesh(data: &[u8]) -> Result<TriMesh, MeshIoError> {
    let ply = parse_ply(data)?;
    let vertices = ply_vertices(&ply)?;
    let faces = ply.payload.get("face").ok_or_else(|| MeshIoError::Content("PLY file has no face element".into()))?;
    let mut triangles = Vec::with_capacity(faces.len());
    for (f, face) in faces.iter().enumerate() {
        let list = face
            .get("vertex_indices")
            .or_else(|| face.get("vertex_index"))
            .and_then(index_list)
            .ok_or_else(|| MeshIoError::Content(format!("PLY face {f} has no vertex_indices list")))?;
        if list.len() < 3 {
            return Err(MeshIoError::Content(format!("PLY face {f} has {} vertices; a face needs 3", list.len())));
        }
        for k in 1..list.len() - 1 {
            let tri = [list[0], list[k], list[k + 1]];
            if tri.iter().any(|&i| i < 0 || i as usize >= vertices.len()) {
                return Err(MeshIoError::Content(format!("PLY face {f} refers to a vertex out of range")));
            }
            triangles.push([tri[0] as u32, tri[1] as u32, tri[2] as u32]);
        }
    }
    Ok(TriMesh { vertices, triangles })
}

/// Reads the vertices of a PLY file as a point cloud (faces are ignored).
pub fn read_ply_points(data: &[u8]) -> Result<Vec<Point3<f64>>, MeshIoError> {
    ply_vertices(&parse_ply(data)?)
}

/// Writes points as an ASCII PLY point cloud.
pub fn write_ply_points(points: &[Point3<f64>]) -> String {
    use std::fmt::Write;
    let mut s = format!(
        "ply\nformat ascii 1.0\ncomment cairn point cloud, metres\nelement vertex {}\nproperty double x\nproperty double y\nproperty double z\nend_header\n",
        points.len()
    );
    for p in points {
        let _ = writeln!(s, "{} {} {}", p.x, p.y, p.z);
    }
    s
}

/// Writes a mesh as an OBJ file.
pub fn write_obj(mesh: &TriMesh) -> String {
    use std::fmt::Write;
    let mut s = String::from("# cairn mesh, metres\n");
    for p in &mesh.vertices {
        let _ = writeln!(s, "v {} {} {}", p.x, p.y, p.z);
    }
    for t in &mesh.triangles {
        let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn obj_round_trip_keeps_the_solid() {
        let cube = TriMesh::cuboid(0.01, 0.02, 0.03);
        let back = read_obj(write_obj(&cube).as_bytes()).unwrap();
        back.validate_closed().unwrap();
        assert!((back.signed_volume() - cube.signed_volume()).abs() < 1e-12);
    }

    #[test]
    fn ply_mesh_with_quads_is_triangulated() {
        let ply = "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nelement face 6\nproperty list uchar int vertex_indices\nend_header\n\
            0 0 0\n1 0 0\n0 1 0\n1 1 0\n0 0 1\n1 0 1\n0 1 1\n1 1 1\n\
            4 0 2 3 1\n4 4 5 7 6\n4 0 1 5 4\n4 2 6 7 3\n4 0 4 6 2\n4 1 3 7 5\n";
        let m = read_ply_mesh(ply.as_bytes()).unwrap();
        assert_eq!(m.triangles.len(), 12);
        m.validate_closed().unwrap();
        assert!((m.signed_volume() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn ply_points_round_trip() {
        let pts = vec![Point3::new(0.1, 0.2, 0.3), Point3::new(-1.0, 2.5, 1e-3)];
        assert_eq!(read_ply_points(write_ply_points(&pts).as_bytes()).unwrap(), pts);
    }

    #[test]
    fn garbage_is_an_error_not_a_panic() {
        assert!(read_obj(b"v 1 2\nf 1 2 3\n").is_err() || read_obj(b"v 1 2\nf 1 2 3\n").unwrap().validate_closed().is_err());
        assert!(read_ply_mesh(b"hello").is_err());
    }

    /// A cube written the ways tools write OBJ files: each face corner with
    /// its own texture coordinate (`v/vt/vn`), quads, negative (relative)
    /// indices, two objects, groups, comments and CRLF line ends. Faces
    /// index positions only, so the 8 positions stay 8 vertices.
    #[test]
    fn obj_files_as_tools_write_them() {
        let mut s = String::from("# exported by a tool\r\nmtllib none.mtl\r\no first\r\n");
        for z in [-1, 1] {
            for y in [-1, 1] {
                for x in [-1, 1] {
                    s += &format!("v {x} {y} {z}\r\n");
                }
            }
        }
        for k in 0..24 {
            s += &format!("vt {} {}\r\n", k as f64 / 24.0, 1.0 - k as f64 / 24.0);
        }
        s += "vn 0 0 1\r\n";
        // Quads (outward), corners 1-based; the first three with v/vt/vn,
        // the next in a second object with negative indices.
        let quads = [[1, 3, 4, 2], [5, 6, 8, 7], [1, 2, 6, 5], [3, 7, 8, 4], [1, 5, 7, 3], [2, 4, 8, 6]];
        for (f, q) in quads.iter().enumerate() {
            if f == 3 {
                s += "o second\r\ng side\r\n";
            }
            let corner = |k: usize| {
                let v = q[k];
                let vt = 4 * f + k + 1;
                if f < 3 { format!("{v}/{vt}/1") } else { format!("{}/{}", v as i64 - 9, vt as i64 - 25) }
            };
            s += &format!("f {} {} {} {}\r\n", corner(0), corner(1), corner(2), corner(3));
        }
        let m = read_obj(s.as_bytes()).unwrap();
        // Each object keeps its own copy of the positions it uses (8 each),
        // and texture indices split none of them.
        assert_eq!(m.vertices.len(), 16, "texture indices must not split positions");
        assert_eq!(m.triangles.len(), 12);
        let (fixed, notes) = crate::geom::repair::repair(&m);
        assert_eq!(fixed.vertices.len(), 8);
        assert!(notes[0].starts_with("welded 8 vertices"), "{notes:?}");
        fixed.validate_closed().unwrap();
        assert!((fixed.signed_volume() - 8.0).abs() < 1e-9, "{notes:?}");
    }
}

/// Property tests: the readers never panic, whatever the bytes. A fixed
/// budget (proptest's default 256 cases a property, or `PROPTEST_CASES`)
/// keeps them in the normal test run; `PROPTEST_CASES=100000 cargo test
/// -p cairn-core --lib fuzz` runs longer.
#[cfg(test)]
mod fuzz {
    use super::*;
    use proptest::prelude::*;

    use crate::fuzz::mutate;

    fn cube_obj() -> Vec<u8> {
        let mut s = write_obj(&TriMesh::cuboid(0.02, 0.015, 0.01));
        s += "vt 0.5 0.5\nvn 0 0 1\nf 1/1/1 2/1/1 3/1/1 4/1/1\nf -1 -2 -3\n";
        s.into_bytes()
    }

    fn cube_ply_binary() -> Vec<u8> {
        let m = TriMesh::cuboid(0.02, 0.015, 0.01);
        let mut out = format!(
            "ply\nformat binary_little_endian 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
            m.vertices.len(),
            m.triangles.len()
        )
        .into_bytes();
        for p in &m.vertices {
            for c in [p.x, p.y, p.z] {
                out.extend((c as f32).to_le_bytes());
            }
        }
        for t in &m.triangles {
            out.push(3);
            for &i in t {
                out.extend((i as i32).to_le_bytes());
            }
        }
        out
    }

    fn check_mesh(r: Result<TriMesh, MeshIoError>) {
        if let Ok(m) = r {
            // Whatever parsed can be repaired and checked without a panic.
            let (fixed, _) = crate::geom::repair::repair(&m);
            let _ = fixed.validate_closed();
            let _ = crate::geom::repair::describe_hole(&fixed);
        }
    }

    fn edits() -> impl Strategy<Value = Vec<(usize, u8, u8)>> {
        proptest::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 1..12)
    }

    /// Headers that promise more than the file holds: an error, not an
    /// allocation of the promise.
    #[test]
    fn huge_counts_in_a_header_are_an_error() {
        for count in ["4000000000", "18446744073709551615", "99999999999999999999"] {
            for format in ["ascii", "binary_little_endian"] {
                let head = format!("ply\nformat {format} 1.0\nelement vertex {count}\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n");
                assert!(read_ply_points(head.as_bytes()).is_err(), "{format} {count}");
                assert!(read_ply_mesh(head.as_bytes()).is_err());
            }
        }
    }

    /// A binary face list whose count promises four billion indices.
    #[test]
    fn a_huge_list_count_is_an_error() {
        let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uint int vertex_indices\nend_header\n".to_vec();
        b.extend([0u8; 36]);
        b.extend(u32::MAX.to_le_bytes());
        b.extend([0u8; 12]);
        assert!(read_ply_mesh(&b).is_err());
    }

    proptest! {
        #[test]
        fn obj_reader_never_panics_on_mutated_files(e in edits()) {
            check_mesh(read_obj(&mutate(&cube_obj(), &e)));
        }

        #[test]
        fn ply_readers_never_panic_on_mutated_files(e in edits(), ascii in any::<bool>()) {
            let seed = if ascii {
                let mut s = write_ply_points(&TriMesh::cuboid(0.02, 0.015, 0.01).vertices).into_bytes();
                s.extend(b"3 0 1 2\n");
                s
            } else {
                cube_ply_binary()
            };
            let bytes = mutate(&seed, &e);
            check_mesh(read_ply_mesh(&bytes));
            let _ = read_ply_points(&bytes);
        }

        #[test]
        fn readers_never_panic_on_random_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
            check_mesh(read_obj(&bytes));
            check_mesh(read_ply_mesh(&bytes));
            let _ = read_ply_points(&bytes);
        }

        /// Random small meshes, indices in or out of range, coordinates
        /// anything finite or not: repair and the checks never panic, and a
        /// repaired mesh that passes the check encloses a positive volume.
        #[test]
        fn repair_never_panics(
            verts in proptest::collection::vec((-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0), 0..12),
            tris in proptest::collection::vec((0u32..14, 0u32..14, 0u32..14), 0..24),
            nan in any::<bool>(),
        ) {
            let mut m = TriMesh {
                vertices: verts.iter().map(|&(x, y, z)| nalgebra::Point3::new(x, y, z)).collect(),
                triangles: tris.iter().map(|&(a, b, c)| [a, b, c]).collect(),
            };
            if nan && !m.vertices.is_empty() {
                m.vertices[0].x = f64::NAN;
            }
            let (fixed, _) = crate::geom::repair::repair(&m);
            if fixed.validate_closed().is_ok() {
                prop_assert!(fixed.signed_volume() > 0.0);
            }
            let _ = crate::geom::repair::describe_hole(&fixed);
        }
    }
}
