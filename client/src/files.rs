//! Files: numpy `.npy` height maps, OBJ/PLY meshes (sent to the server as
//! they are), PLY point clouds.

use anyhow::{bail, Context};
use cairn_proto::v1 as pb;
use npyz::WriterBuilder;
use std::path::Path;

/// Reads a 2-D float32 or float64 `.npy` array of shape `(ny, nx)` (row
/// `iy`, column `ix`, C order) as a height map with the given cell size
/// and origin.
pub fn read_npy_height_map(path: &Path, cell: f64, origin: (f64, f64)) -> anyhow::Result<pb::HeightMap> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    parse_npy_height_map(&bytes, cell, origin).with_context(|| format!("{} is not a height map .npy file", path.display()))
}

/// Most cells a height map file may hold (the server's grid limit is far
/// below it).
pub const MAX_NPY_CELLS: u64 = 1 << 26;

/// [`read_npy_height_map`] on the bytes of a file. The shape must be 2-D,
/// C order, float32 or float64, at most [`MAX_NPY_CELLS`] cells, and the
/// data must be as long as the shape says (checked before anything is
/// allocated for it).
pub fn parse_npy_height_map(bytes: &[u8], cell: f64, origin: (f64, f64)) -> anyhow::Result<pb::HeightMap> {
    let npy = npyz::NpyFile::new(bytes).context("not a .npy file")?;
    let shape = npy.shape().to_vec();
    if shape.len() != 2 {
        bail!("expected a 2-D array (ny, nx), got shape {shape:?}");
    }
    if npy.order() != npyz::Order::C {
        bail!("expected C (row-major) order; save with np.ascontiguousarray");
    }
    let cells = shape[0].checked_mul(shape[1]).filter(|&n| n <= MAX_NPY_CELLS && shape[0] <= u32::MAX as u64 && shape[1] <= u32::MAX as u64);
    let Some(cells) = cells else { bail!("shape {shape:?} has more than {MAX_NPY_CELLS} cells") };
    let (ny, nx) = (shape[0] as u32, shape[1] as u32);
    let size = match npy.dtype() {
        npyz::DType::Plain(t) if t.type_char() == npyz::TypeChar::Float && matches!(t.size_field(), 4 | 8) => t.size_field(),
        other => bail!("expected float32 or float64 data, got {other:?}"),
    };
    if cells * size > bytes.len() as u64 {
        bail!("shape {shape:?} needs {} bytes of data, but the file has {}", cells * size, bytes.len());
    }
    let heights: Vec<f64> = if size == 8 {
        npy.into_vec::<f64>().context("reading float64 data")?
    } else {
        npy.into_vec::<f32>().context("reading float32 data")?.into_iter().map(f64::from).collect()
    };
    Ok(pb::HeightMap { nx, ny, cell, origin_x: origin.0, origin_y: origin.1, heights })
}

/// Writes a height map as a float64 `.npy` array of shape `(ny, nx)`.
pub fn write_npy_height_map(path: &Path, m: &pb::HeightMap) -> anyhow::Result<()> {
    let file = std::io::BufWriter::new(std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?);
    let mut w = npyz::WriteOptions::new().default_dtype().shape(&[m.ny as u64, m.nx as u64]).writer(file).begin_nd()?;
    w.extend(m.heights.iter().copied())?;
    w.finish()?;
    Ok(())
}

/// A mesh file as a message, its format from the extension (`.obj`,
/// `.ply`).
pub fn read_mesh_file(path: &Path, scale: Option<f64>) -> anyhow::Result<pb::MeshFile> {
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).unwrap_or_default();
    let format = match ext.as_str() {
        "obj" => pb::mesh_file::Format::Obj,
        "ply" => pb::mesh_file::Format::Ply,
        _ => bail!("{}: mesh files must end in .obj or .ply", path.display()),
    };
    let data = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(pb::MeshFile { format: format as i32, data, scale })
}

/// Reads the vertices of a PLY file (ASCII or binary; faces ignored) as a
/// point cloud in metres.
pub fn read_ply_points(path: &Path) -> anyhow::Result<pb::PointCloud> {
    use ply_rs::ply::Property;
    let data = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let ply = ply_rs::parser::Parser::<ply_rs::ply::DefaultElement>::new()
        .read_ply(&mut &data[..])
        .map_err(|e| anyhow::anyhow!("{} is not a PLY file: {e}", path.display()))?;
    let verts = ply.payload.get("vertex").with_context(|| format!("{} has no vertex element", path.display()))?;
    let mut xyz = Vec::with_capacity(verts.len() * 3);
    for (i, v) in verts.iter().enumerate() {
        for k in ["x", "y", "z"] {
            let c = match v.get(k) {
                Some(Property::Float(f)) => *f as f64,
                Some(Property::Double(d)) => *d,
                _ => bail!("{}: vertex {i} has no float '{k}'", path.display()),
            };
            xyz.push(c);
        }
    }
    Ok(pb::PointCloud { xyz })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("h.npy");
        let m = pb::HeightMap { nx: 3, ny: 2, cell: 0.1, origin_x: 1.0, origin_y: 2.0, heights: vec![0.0, 0.1, 0.2, 0.3, 0.4, 0.5] };
        write_npy_height_map(&p, &m).unwrap();
        assert_eq!(read_npy_height_map(&p, 0.1, (1.0, 2.0)).unwrap(), m);
    }

    fn npy_bytes(m: &pb::HeightMap) -> Vec<u8> {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("h.npy");
        write_npy_height_map(&p, m).unwrap();
        std::fs::read(p).unwrap()
    }

    /// A header whose shape promises far more data than follows: an
    /// error, before anything is allocated for it.
    #[test]
    fn a_shape_larger_than_the_data_is_an_error() {
        let m = pb::HeightMap { nx: 3, ny: 2, cell: 0.1, origin_x: 0.0, origin_y: 0.0, heights: vec![0.0; 6] };
        let good = npy_bytes(&m);
        let text = String::from_utf8_lossy(&good).into_owned();
        for shape in ["(200000, 300000)", "(2000, 3000)", "(18446744073709551615, 2)"] {
            let bad = text.replacen("(2, 3)", shape, 1);
            let e = parse_npy_height_map(bad.as_bytes(), 0.1, (0.0, 0.0));
            assert!(e.is_err(), "{shape}");
        }
    }

    proptest::proptest! {
        /// Mutated .npy files (replace, insert, delete bytes): an error or
        /// a height map whose cells match its shape, never a panic. The
        /// budget is proptest's (256 cases, or `PROPTEST_CASES`).
        #[test]
        fn npy_reader_never_panics_on_mutated_files(
            edits in proptest::collection::vec((proptest::prelude::any::<usize>(), proptest::prelude::any::<u8>(), 0u8..3), 1..10),
        ) {
            let m = pb::HeightMap { nx: 4, ny: 3, cell: 0.1, origin_x: 0.0, origin_y: 0.0, heights: (0..12).map(f64::from).collect() };
            let mut b = npy_bytes(&m);
            for (at, byte, kind) in edits {
                let i = at % (b.len() + 1);
                match kind {
                    0 if i < b.len() => b[i] = byte,
                    1 => b.insert(i, byte),
                    _ if i < b.len() => { b.remove(i); }
                    _ => b.push(byte),
                }
            }
            if let Ok(h) = parse_npy_height_map(&b, 0.1, (0.0, 0.0)) {
                proptest::prop_assert_eq!(h.heights.len() as u64, h.nx as u64 * h.ny as u64);
            }
        }
    }
}
