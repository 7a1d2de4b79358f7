//! The `cairn` client binary drives every foundation RPC against the real
//! server; a virtual scan by the `cairn-sim` binary registers as a stone.

use cairn_proto::v1 as pb;
use cairn_tests::{binary, TestServer};
use std::process::Command;

/// Runs the workspace binary `bin` with `--server` and `--json`, and parses
/// what it printed.
fn run_json(bin: &str, server: &TestServer, args: &[&str]) -> serde_json::Value {
    let out = Command::new(binary(bin)).args(["--server", &server.url, "--json"]).args(args).output().unwrap_or_else(|e| panic!("run {bin}: {e}"));
    assert!(out.status.success(), "{bin} {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{bin} {args:?} printed no JSON ({e}): {}", String::from_utf8_lossy(&out.stdout)))
}

fn cairn(server: &TestServer, args: &[&str]) -> serde_json::Value {
    run_json("cairn", server, args)
}

fn cairn_sim(server: &TestServer, args: &[&str]) -> serde_json::Value {
    run_json("cairn-sim", server, args)
}

fn cairn_fails(server: &TestServer, args: &[&str]) -> String {
    let out = Command::new(binary("cairn")).args(["--server", &server.url]).args(args).output().expect("run cairn");
    assert!(!out.status.success(), "cairn {args:?} should fail");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

const CUBE_OBJ: &str = "v 0 0 0\nv 0.02 0 0\nv 0 0.02 0\nv 0.02 0.02 0\nv 0 0 0.02\nv 0.02 0 0.02\nv 0 0.02 0.02\nv 0.02 0.02 0.02\n\
f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n";

#[tokio::test]
async fn client_binary_round_trip() {
    let server = TestServer::start();
    let dir = tempfile::tempdir().unwrap();
    let npy = dir.path().join("h.npy");
    let (nx, ny) = (50u32, 24u32);
    let hm = pb::HeightMap { nx, ny, cell: 0.01, origin_x: 0.0, origin_y: 0.0, heights: (0..nx * ny).map(|i| (i % nx) as f64 * 0.002).collect() };
    cairn_client::files::write_npy_height_map(&npy, &hm).unwrap();
    let npy_s = npy.to_str().unwrap();

    let site = cairn(&server, &["site", "create", "--name", "cli", "--heights", npy_s, "--cell", "0.01", "--start", "0.13,0.12", "--target", "0.30,0.09,0.36,0.15"]);
    let id = site["id"].as_str().unwrap().to_string();
    assert_eq!(site["nx"], 50);
    assert_eq!(site["ny"], 24);
    assert_eq!(site["structure_version"], 1);

    let list = cairn(&server, &["site", "list"]);
    assert_eq!(list.as_array().unwrap().len(), 1);
    assert_eq!(cairn(&server, &["site", "show", &id])["name"], "cli");

    let mut raised = hm.clone();
    raised.heights[25] += 0.03;
    cairn_client::files::write_npy_height_map(&npy, &raised).unwrap();
    let st = cairn(&server, &["structure", "update", &id, "--heights", npy_s, "--expected-version", "1"]);
    assert_eq!(st["version"], 2);
    let out = dir.path().join("v2.npy");
    cairn(&server, &["structure", "show", &id, "--out", out.to_str().unwrap()]);
    let back = cairn_client::files::read_npy_height_map(&out, 0.01, (0.0, 0.0)).unwrap();
    assert_eq!(back, raised);
    let err = cairn_fails(&server, &["structure", "update", &id, "--heights", npy_s, "--expected-version", "1"]);
    assert!(err.contains("FailedPrecondition"), "{err}");

    let obj = dir.path().join("cube.obj");
    std::fs::write(&obj, CUBE_OBJ).unwrap();
    let stone = cairn(&server, &["stone", "add", &id, "--mesh", obj.to_str().unwrap()]);
    assert_eq!(stone["name"], "cube");
    assert!((stone["mass"].as_f64().unwrap() - 2300.0 * 8e-6).abs() < 1e-9);
    let stones = cairn(&server, &["stone", "list", &id]);
    assert_eq!(stones.as_array().unwrap().len(), 1);

    let err = cairn_fails(&server, &["stone", "add", &id, "--mesh", obj.to_str().unwrap(), "--scale", "100"]);
    assert!(err.contains("InvalidArgument") && err.contains("limit"), "{err}");

    // No placements yet: counts, and no estimate.
    let noise = cairn(&server, &["placement", "noise", &id]);
    assert_eq!((noise["reports"].as_u64(), noise["observed"].as_u64()), (Some(0), Some(0)), "{noise}");
    assert!(noise.get("horizontal_sigma").is_none_or(|v| v.is_null()), "{noise}");

    cairn(&server, &["site", "delete", &id]);
    let err = cairn_fails(&server, &["site", "show", &id]);
    assert!(err.contains("NotFound"), "{err}");
}

#[tokio::test]
async fn a_virtual_scan_registers_as_a_stone() {
    let server = TestServer::start();
    let dir = tempfile::tempdir().unwrap();
    let mut c = server.client().await;
    let site = c.create_site(cairn_tests::small_site_request("scan", 8)).await.unwrap().into_inner();
    let ply = dir.path().join("scan.ply");
    let mesh = cairn_tests::data_dir().join("stones/stone_003.obj");
    let scan = cairn_sim(&server, &["scan", "--mesh", mesh.to_str().unwrap(), "--out", ply.to_str().unwrap(), "--seed", "3"]);
    let n = scan["points"].as_u64().unwrap();
    assert!((10..100).contains(&n), "the paper's camera sees fewer than 100 points, got {n}");
    let o = scan["sensor_origin"].as_array().unwrap();
    let sensor = format!("{},{},{}", o[0], o[1], o[2]);
    let stone = cairn(&server, &["stone", "add", &site.id, "--scan", ply.to_str().unwrap(), "--sensor", &sensor, "--seed", "1"]);
    assert_eq!(stone["source"], pb::StoneSource::Scan as i32);
    let m = stone["morphology"].as_object().expect("morphology");
    let e = m["elongation"].as_f64().unwrap();
    assert!(e > 0.0 && e <= 1.0, "elongation {e}");
    // The true stone is 36.3 x 20.9 x 15.1 mm and about 2300 kg/m^3; the
    // reconstruction from 20-odd points of its top is within a factor two.
    let mass = stone["mass"].as_f64().unwrap();
    assert!(mass > 0.0 && mass < 0.05, "mass {mass}");
}

#[tokio::test]
async fn planning_commands_print_json_and_draw_pictures() {
    let server = TestServer::start();
    let dir = tempfile::tempdir().unwrap();
    let mut c = server.client().await;
    let fast = pb::Parameters {
        search: Some(pb::SearchParameters { point_stride: Some(0.02), pose_inits: Some(1), ..Default::default() }),
        filter: Some(pb::FilterParameters { dyn_samples: Some(2), ..Default::default() }),
        ..Default::default()
    };
    // The site's defaults are fast here, so that `cairn plan` (which sends
    // no overrides) finishes quickly.
    let mut req = cairn_tests::platform_site("cli-plan", 0.04);
    req.parameters = Some(fast);
    let site = c.create_site(req).await.unwrap().into_inner();
    let stone = c.register_stone(cairn_tests::box_stone(&site.id, "box", 0.015, 0.012, 0.01)).await.unwrap().into_inner();
    let png = |name: &str| dir.path().join(name).to_str().unwrap().to_string();

    let gap = cairn(&server, &["mars", &site.id, "--png", &png("mars.png")]);
    assert!(gap["gap_volume"].as_f64().unwrap() > 0.0);
    let nav = cairn(&server, &["path", &site.id, "--png", &png("path.png")]);
    assert_eq!(nav["reachable"], false);
    let plan = cairn(&server, &["plan", &site.id, "--stone", &stone.id, "--seed", "3", "--png", &png("plan.png")]);
    assert_eq!(plan["stone_id"], stone.id.as_str());
    assert!(!plan["poses"].as_array().unwrap().is_empty());
    let stats = cairn(&server, &["stone", "stats", &site.id, "--png", &png("stats.png")]);
    assert!(stats["mass (g)"].as_array().is_some());
    for f in ["mars.png", "path.png", "plan.png", "stats.png"] {
        let bytes = std::fs::read(dir.path().join(f)).unwrap();
        assert!(bytes.starts_with(b"\x89PNG") && bytes.len() > 5000, "{f} is a picture");
    }
}
