//! Stone mesh files as scanners and modelling tools write them, registered
//! through the real server: each is repaired (the repair in the stone's
//! notes) to the same solid as the clean file, within 1 % of its volume; a
//! mesh with a hole is refused, saying where; a file in millimetres is
//! refused with the scale to pass.

use cairn_proto::v1 as pb;
use cairn_tests::{TestServer, data_dir, small_site_request};
use tonic::Code;

/// The shipped `stone_003` (positions and triangles, 1-based).
fn stone() -> (Vec<[f64; 3]>, Vec<[usize; 3]>) {
    let text = std::fs::read_to_string(data_dir().join("stones/stone_003.obj")).unwrap();
    let (mut v, mut f) = (Vec::new(), Vec::new());
    for line in text.lines() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let c: Vec<f64> = it.take(3).map(|x| x.parse().unwrap()).collect();
                v.push([c[0], c[1], c[2]]);
            }
            Some("f") => {
                let c: Vec<usize> = it.take(3).map(|x| x.split('/').next().unwrap().parse().unwrap()).collect();
                f.push([c[0], c[1], c[2]]);
            }
            _ => {}
        }
    }
    (v, f)
}

fn obj_clean(v: &[[f64; 3]], f: &[[usize; 3]]) -> String {
    let mut s = String::new();
    for p in v {
        s += &format!("v {} {} {}\n", p[0], p[1], p[2]);
    }
    for t in f {
        s += &format!("f {} {} {}\n", t[0], t[1], t[2]);
    }
    s
}

/// As Open3D writes a mesh with per-triangle attributes: every triangle
/// its own three vertices (seams everywhere), CRLF, a comment.
fn obj_seams(v: &[[f64; 3]], f: &[[usize; 3]]) -> String {
    let mut s = String::from("# written with repeated seam vertices\r\n");
    for t in f {
        for &i in t {
            let p = v[i - 1];
            s += &format!("v {} {} {}\r\n", p[0], p[1], p[2]);
        }
    }
    for k in 0..f.len() {
        s += &format!("f {} {} {}\r\n", 3 * k + 1, 3 * k + 2, 3 * k + 3);
    }
    s
}

/// Each face corner with its own texture coordinate (`v/vt`), and half
/// the triangles wound the other way, in a named object and group.
fn obj_uv_and_flips(v: &[[f64; 3]], f: &[[usize; 3]]) -> String {
    let mut s = String::from("o scanned_stone\ng surface\n");
    for p in v {
        s += &format!("v {} {} {}\n", p[0], p[1], p[2]);
    }
    for k in 0..3 * f.len() {
        s += &format!("vt {} {}\n", (k % 97) as f64 / 97.0, (k % 89) as f64 / 89.0);
    }
    for (k, t) in f.iter().enumerate() {
        let t = if k % 2 == 0 { *t } else { [t[0], t[2], t[1]] };
        s += &format!("f {}/{} {}/{} {}/{}\n", t[0], 3 * k + 1, t[1], 3 * k + 2, t[2], 3 * k + 3);
    }
    s
}

/// A binary little-endian PLY with the vertex properties in another order
/// and extra ones (colour, a confidence), a uchar/int face list and an
/// extra face property.
fn ply_binary(v: &[[f64; 3]], f: &[[usize; 3]]) -> Vec<u8> {
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment from a scanner\nelement vertex {}\nproperty float confidence\nproperty float z\n\
         property uchar red\nproperty float x\nproperty uchar green\nproperty float y\nelement face {}\nproperty uchar flags\n\
         property list uchar int vertex_indices\nend_header\n",
        v.len(),
        f.len()
    );
    let mut out = header.into_bytes();
    for p in v {
        out.extend(0.5f32.to_le_bytes());
        out.extend((p[2] as f32).to_le_bytes());
        out.push(200);
        out.extend((p[0] as f32).to_le_bytes());
        out.push(100);
        out.extend((p[1] as f32).to_le_bytes());
    }
    for t in f {
        out.push(7);
        out.push(3);
        for &i in t {
            out.extend(((i - 1) as i32).to_le_bytes());
        }
    }
    out
}

fn register(site: &str, name: &str, format: pb::mesh_file::Format, data: Vec<u8>, scale: f64) -> pb::RegisterStoneRequest {
    pb::RegisterStoneRequest {
        site_id: site.into(),
        name: name.into(),
        shape: Some(pb::register_stone_request::Shape::MeshFile(pb::MeshFile { format: format as i32, data, scale: Some(scale) })),
        density: None,
        seed: 0,
        mesh_samples: None,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mesh_files_as_tools_write_them_register_and_holes_are_located() {
    let server = TestServer::start();
    let mut c = server.client().await;
    let site = c.create_site(small_site_request("meshes", 40)).await.unwrap().into_inner().id;
    let (v, f) = stone();
    let scale = 0.002;
    use pb::mesh_file::Format::{Obj, Ply};
    let clean = c.register_stone(register(&site, "clean", Obj, obj_clean(&v, &f).into_bytes(), scale)).await.unwrap().into_inner();
    assert!(clean.notes.iter().all(|n| !n.starts_with("mesh repaired")), "{:?}", clean.notes);
    assert!(clean.volume > 0.0);

    let cases: [(&str, pb::mesh_file::Format, Vec<u8>, &[&str]); 3] = [
        ("seams", Obj, obj_seams(&v, &f).into_bytes(), &["mesh repaired: welded 2498 vertices"]),
        ("uv-and-flips", Obj, obj_uv_and_flips(&v, &f).into_bytes(), &["mesh repaired: turned"]),
        ("binary-ply", Ply, ply_binary(&v, &f), &[]),
    ];
    for (name, format, data, want) in cases {
        let s = c
            .register_stone(register(&site, name, format, data, scale))
            .await
            .unwrap_or_else(|e| panic!("{name}: {:?} {}", e.code(), e.message()))
            .into_inner();
        let rel = (s.volume - clean.volume).abs() / clean.volume;
        assert!(rel < 0.01, "{name}: volume {} against {} ({rel})", s.volume, clean.volume);
        for w in want {
            assert!(s.notes.iter().any(|n| n.starts_with(w)), "{name}: {w} not in {:?}", s.notes);
        }
    }

    // A hole: three neighbouring triangles left out.
    let holed: Vec<[usize; 3]> = f.iter().enumerate().filter(|(k, _)| ![10, 11, 12].contains(k)).map(|(_, t)| *t).collect();
    let e = c.register_stone(register(&site, "holed", Obj, obj_clean(&v, &holed).into_bytes(), scale)).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().starts_with("mesh_file.data") && e.message().contains("hole") && e.message().contains("at vertex"), "{}", e.message());

    // Millimetres (the stone is 18 units long at scale 1): the message
    // names the scale to pass.
    let mm: Vec<[f64; 3]> = v.iter().map(|p| [p[0] * 2.0, p[1] * 2.0, p[2] * 2.0]).collect();
    let e = c.register_stone(register(&site, "millimetres", Obj, obj_clean(&mm, &f).into_bytes(), 1.0)).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("if the file is in millimetres, pass mesh_file.scale 0.001"), "{}", e.message());
}
