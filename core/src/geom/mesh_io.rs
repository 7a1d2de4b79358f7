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

fn parse_ply(data: &[u8]) -> Result<Ply, MeshIoError> {
    let mut reader = std::io::BufReader::new(data);
    ply_rs::parser::Parser::<ply_rs::ply::DefaultElement>::new()
        .read_ply(&mut reader)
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
