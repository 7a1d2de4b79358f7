//! A table of bad inputs: each gets its gRPC code, a message naming the
//! field, and writes nothing.

use cairn_proto::v1 as pb;
use cairn_proto::v1::planner_client::PlannerClient;
use cairn_tests::{box_mesh, small_site_request, TestServer};
use cairn_client::Conn;
use tonic::Code;

type Rpc = Box<dyn Fn(PlannerClient<Conn>, String) -> std::pin::Pin<Box<dyn std::future::Future<Output = tonic::Status> + Send>>>;

fn create(f: impl Fn(&mut pb::CreateSiteRequest) + Send + Sync + 'static) -> Rpc {
    let f = std::sync::Arc::new(f);
    Box::new(move |mut c, _| {
        let f = f.clone();
        Box::pin(async move {
            let mut r = small_site_request("bad", 8);
            f(&mut r);
            c.create_site(r).await.expect_err("bad CreateSite must fail")
        })
    })
}

fn stone(f: impl Fn(&mut pb::RegisterStoneRequest) + Send + Sync + 'static) -> Rpc {
    let f = std::sync::Arc::new(f);
    Box::new(move |mut c, site| {
        let f = f.clone();
        Box::pin(async move {
            let mut r = pb::RegisterStoneRequest {
                site_id: site,
                name: "s".into(),
                shape: Some(pb::register_stone_request::Shape::Mesh(box_mesh(0.01, 0.01, 0.01))),
                density: None,
                seed: 0,
                mesh_samples: None,
            };
            f(&mut r);
            c.register_stone(r).await.expect_err("bad RegisterStone must fail")
        })
    })
}

fn update(f: impl Fn(&mut pb::UpdateStructureRequest) + Send + Sync + 'static) -> Rpc {
    let f = std::sync::Arc::new(f);
    Box::new(move |mut c, site| {
        let f = f.clone();
        Box::pin(async move {
            let mut r = pb::UpdateStructureRequest {
                site_id: site,
                height_map: small_site_request("x", 8).height_map,
                cause: pb::StructureCause::Rescan as i32,
                expected_version: None,
            };
            f(&mut r);
            c.update_structure(r).await.expect_err("bad UpdateStructure must fail")
        })
    })
}

/// A complete robot message (the server's default rover).
fn default_robot() -> pb::RobotModel {
    pb::RobotModel {
        length: 0.24,
        width: 0.16,
        wheel_contacts: [(0.09, 0.07), (0.09, -0.07), (-0.09, 0.07), (-0.09, -0.07)].iter().map(|&(x, y)| pb::Vec2 { x, y }).collect(),
        ground_clearance: 0.025,
        max_pitch: 0.3,
        max_roll: 0.25,
        max_step_height: 0.02,
        mass: 2.0,
        ..Default::default()
    }
}

fn mesh_file(data: &str) -> pb::register_stone_request::Shape {
    pb::register_stone_request::Shape::MeshFile(pb::MeshFile { format: pb::mesh_file::Format::Obj as i32, data: data.as_bytes().to_vec(), scale: None })
}

fn hm(r: &mut pb::CreateSiteRequest) -> &mut pb::HeightMap {
    r.height_map.as_mut().unwrap()
}

#[tokio::test]
async fn bad_inputs_get_their_codes_and_write_nothing() {
    let server = TestServer::start();
    let mut c = server.client().await;
    let site = c.create_site(small_site_request("good", 8)).await.unwrap().into_inner();

    let rows: Vec<(&str, Rpc, Code, &str)> = vec![
        ("empty name", create(|r| r.name = "  ".into()), Code::InvalidArgument, "name"),
        ("long name", create(|r| r.name = "n".repeat(129)), Code::InvalidArgument, "name"),
        ("no height map", create(|r| r.height_map = None), Code::InvalidArgument, "height_map"),
        ("NaN height", create(|r| hm(r).heights[5] = f64::NAN), Code::InvalidArgument, "height_map.heights[5]"),
        ("infinite height", create(|r| hm(r).heights[0] = f64::INFINITY), Code::InvalidArgument, "height_map.heights[0]"),
        ("length != nx*ny", create(|r| { hm(r).heights.pop(); }), Code::InvalidArgument, "height_map.heights"),
        ("zero cell", create(|r| hm(r).cell = 0.0), Code::InvalidArgument, "height_map.cell"),
        ("negative cell", create(|r| hm(r).cell = -0.01), Code::InvalidArgument, "height_map.cell"),
        ("NaN cell", create(|r| hm(r).cell = f64::NAN), Code::InvalidArgument, "height_map.cell"),
        ("grid over the cell limit", create(|r| { hm(r).nx = 2048; hm(r).ny = 1024; }), Code::InvalidArgument, "height_map.nx"),
        ("NaN origin", create(|r| hm(r).origin_x = f64::NAN), Code::InvalidArgument, "height_map.origin_x"),
        ("start off the map", create(|r| r.start = Some(pb::Pose2D { x: 1.0, y: 0.0, yaw: 0.0 })), Code::InvalidArgument, "start"),
        ("NaN start", create(|r| r.start = Some(pb::Pose2D { x: f64::NAN, y: 0.0, yaw: 0.0 })), Code::InvalidArgument, "start.x"),
        ("no start", create(|r| r.start = None), Code::InvalidArgument, "start"),
        ("no target", create(|r| r.target = None), Code::InvalidArgument, "target"),
        ("start where the footprint leaves the map", create(|r| r.start = Some(pb::Pose2D { x: 0.005, y: 0.02, yaw: 0.0 })), Code::InvalidArgument, "start"),
        (
            "start where the rover cannot stand (default rover on an 8 cm map)",
            create(|r| r.robot = None),
            Code::InvalidArgument,
            "start",
        ),
        (
            "start on a step the body touches",
            create(|r| {
                let m = hm(r);
                for i in 0..m.heights.len() {
                    m.heights[i] = if i % 8 == 2 { 0.01 } else { 0.0 };
                }
            }),
            Code::InvalidArgument,
            "start",
        ),
        (
            "a target the footprint never fits in",
            create(|r| {
                r.robot = Some(pb::RobotModel { length: 0.06, width: 0.02, wheel_contacts: [(0.02, 0.008), (0.02, -0.008), (-0.02, 0.008), (-0.02, -0.008)].iter().map(|&(x, y)| pb::Vec2 { x, y }).collect(), ..cairn_tests::small_robot() });
                r.start = Some(pb::Pose2D { x: 0.035, y: 0.035, yaw: 0.0 });
                r.target = Some(pb::TargetArea { area: Some(pb::target_area::Area::Cells(pb::CellSet { indices: vec![0] })) });
            }),
            Code::InvalidArgument,
            "target",
        ),
        (
            "unknown wrist",
            create(|r| r.robot = Some(pb::RobotModel { wrist: 7, ..r.robot.clone().unwrap_or_else(default_robot) })),
            Code::InvalidArgument,
            "robot.wrist",
        ),
        (
            "robot pose off the map",
            Box::new(|mut c, s| {
                Box::pin(async move {
                    let req = pb::PlanDepositionRequest {
                        site_id: s,
                        stone_ids: vec!["stone-x".into()],
                        robot_pose: Some(pb::Pose2D { x: 5.0, y: 0.0, yaw: 0.0 }),
                        ..Default::default()
                    };
                    c.plan_deposition(req).await.unwrap_err()
                })
            }),
            Code::InvalidArgument,
            "robot_pose",
        ),
        (
            "target off the map",
            create(|r| {
                r.target = Some(pb::TargetArea {
                    area: Some(pb::target_area::Area::Polygon(pb::Polygon {
                        vertices: vec![pb::Vec2 { x: 0.0, y: 0.0 }, pb::Vec2 { x: 2.0, y: 0.0 }, pb::Vec2 { x: 2.0, y: 2.0 }],
                    })),
                })
            }),
            Code::InvalidArgument,
            "target.polygon.vertices[1]",
        ),
        (
            "target cell off the map",
            create(|r| r.target = Some(pb::TargetArea { area: Some(pb::target_area::Area::Cells(pb::CellSet { indices: vec![3, 64] })) })),
            Code::InvalidArgument,
            "target.cells.indices[1]",
        ),
        (
            "robot with two wheels",
            create(|r| {
                let mut robot = pb::RobotModel { length: 0.2, width: 0.1, max_pitch: 0.3, max_roll: 0.3, mass: 1.0, ..Default::default() };
                robot.wheel_contacts = vec![pb::Vec2 { x: 0.05, y: 0.0 }, pb::Vec2 { x: -0.05, y: 0.0 }];
                r.robot = Some(robot);
            }),
            Code::InvalidArgument,
            "robot.wheel_contacts",
        ),
        (
            "bad parameter",
            create(|r| {
                r.parameters = Some(pb::Parameters {
                    search: Some(pb::SearchParameters { sim_time_step: Some(-1.0), ..Default::default() }),
                    ..Default::default()
                })
            }),
            Code::InvalidArgument,
            "parameters.search.sim_time_step",
        ),
        (
            "keep share over 1",
            create(|r| {
                r.parameters = Some(pb::Parameters { filter: Some(pb::FilterParameters { keep_mars: Some(1.5), ..Default::default() }), ..Default::default() })
            }),
            Code::InvalidArgument,
            "parameters.filter.keep_mars",
        ),
        ("open mesh", stone(|r| {
            let mut m = box_mesh(0.01, 0.01, 0.01);
            m.triangles.truncate(33);
            r.shape = Some(pb::register_stone_request::Shape::Mesh(m));
        }), Code::InvalidArgument, "has a hole"),
        ("flat mesh", stone(|r| r.shape = Some(pb::register_stone_request::Shape::Mesh(box_mesh(0.01, 0.01, 0.0)))), Code::InvalidArgument, "mesh"),
        ("NaN vertex", stone(|r| {
            let mut m = box_mesh(0.01, 0.01, 0.01);
            m.vertices[4] = f64::NAN;
            r.shape = Some(pb::register_stone_request::Shape::Mesh(m));
        }), Code::InvalidArgument, "mesh.vertices[4]"),
        ("index out of range", stone(|r| {
            let mut m = box_mesh(0.01, 0.01, 0.01);
            m.triangles[0] = 99;
            r.shape = Some(pb::register_stone_request::Shape::Mesh(m));
        }), Code::InvalidArgument, "mesh"),
        ("stone too large", stone(|r| r.shape = Some(pb::register_stone_request::Shape::Mesh(box_mesh(1.0, 0.1, 0.1)))), Code::InvalidArgument, "limit"),
        ("mesh over the vertex limit", stone(|r| {
            let mut m = box_mesh(0.01, 0.01, 0.01);
            m.vertices.extend(std::iter::repeat_n(0.0, 3 * 100_001));
            r.shape = Some(pb::register_stone_request::Shape::Mesh(m));
        }), Code::InvalidArgument, "vertices"),
        ("garbage OBJ", stone(|r| r.shape = Some(mesh_file("this is not a mesh"))), Code::InvalidArgument, "mesh_file.data"),
        ("no shape", stone(|r| r.shape = None), Code::InvalidArgument, "shape"),
        ("bad density", stone(|r| r.density = Some(f64::NAN)), Code::InvalidArgument, "density"),
        ("unknown site for stone", stone(|r| r.site_id = "site-nope".into()), Code::NotFound, "site-nope"),
        ("wrong grid", update(|r| r.height_map.as_mut().unwrap().cell = 0.02), Code::InvalidArgument, "height_map"),
        ("NaN in update", update(|r| r.height_map.as_mut().unwrap().heights[2] = f64::NAN), Code::InvalidArgument, "height_map.heights[2]"),
        ("stale version", update(|r| r.expected_version = Some(7)), Code::FailedPrecondition, "stale"),
        ("unknown site for update", update(|r| r.site_id = "site-x".into()), Code::NotFound, "site-x"),
        ("placement cause", update(|r| r.cause = pb::StructureCause::Placement as i32), Code::InvalidArgument, "cause"),
        (
            "unknown stone",
            Box::new(|mut c, _| Box::pin(async move { c.get_stone(pb::GetStoneRequest { stone_id: "stone-x".into(), summary_only: false }).await.unwrap_err() })),
            Code::NotFound,
            "stone-x",
        ),
        (
            "unknown structure version",
            Box::new(|mut c, s| Box::pin(async move { c.get_structure(pb::GetStructureRequest { site_id: s, version: Some(99) }).await.unwrap_err() })),
            Code::NotFound,
            "version 99",
        ),
        (
            "empty site id",
            Box::new(|mut c, _| Box::pin(async move { c.get_site(pb::GetSiteRequest { site_id: String::new() }).await.unwrap_err() })),
            Code::InvalidArgument,
            "site_id",
        ),
        (
            "page too large",
            Box::new(|mut c, _| Box::pin(async move { c.list_sites(pb::ListSitesRequest { page_size: 5000, page_token: String::new() }).await.unwrap_err() })),
            Code::InvalidArgument,
            "page_size",
        ),
        (
            "garbage site page token",
            Box::new(|mut c, _| Box::pin(async move { c.list_sites(pb::ListSitesRequest { page_size: 0, page_token: "garbage".into() }).await.unwrap_err() })),
            Code::InvalidArgument,
            "page_token",
        ),
        (
            "a site id as a stone page token",
            Box::new(|mut c, s| {
                Box::pin(async move {
                    let r = pb::ListStonesRequest { site_id: s.clone(), page_size: 0, page_token: s, unplaced_only: false, include_meshes: false };
                    c.list_stones(r).await.unwrap_err()
                })
            }),
            Code::InvalidArgument,
            "page_token",
        ),
        (
            "noise estimate without a site",
            Box::new(|mut c, _| Box::pin(async move { c.estimate_placement_noise(pb::EstimatePlacementNoiseRequest { site_id: String::new() }).await.unwrap_err() })),
            Code::InvalidArgument,
            "site_id",
        ),
        (
            "noise estimate of an unknown site",
            Box::new(|mut c, _| Box::pin(async move { c.estimate_placement_noise(pb::EstimatePlacementNoiseRequest { site_id: "site-gone".into() }).await.unwrap_err() })),
            Code::NotFound,
            "site-gone",
        ),
        (
            "garbage placement page token",
            Box::new(|mut c, s| Box::pin(async move { c.list_placements(pb::ListPlacementsRequest { site_id: s, page_size: 0, page_token: "-1".into() }).await.unwrap_err() })),
            Code::InvalidArgument,
            "page_token",
        ),
    ];

    let count_state = |mut c: PlannerClient<Conn>, site: String| async move {
        let sites = c.list_sites(pb::ListSitesRequest { page_size: 1000, page_token: String::new() }).await.unwrap().into_inner().sites.len();
        let stones = c
            .list_stones(pb::ListStonesRequest { site_id: site.clone(), page_size: 1000, page_token: String::new(), unplaced_only: false, include_meshes: false })
            .await
            .unwrap()
            .into_inner()
            .stones
            .len();
        let version = c.get_site(pb::GetSiteRequest { site_id: site }).await.unwrap().into_inner().structure_version;
        (sites, stones, version)
    };
    let before = count_state(c.clone(), site.id.clone()).await;
    let mut failures = Vec::new();
    for (what, rpc, code, needle) in rows {
        let status = rpc(c.clone(), site.id.clone()).await;
        if status.code() != code || !status.message().contains(needle) {
            failures.push(format!("{what}: got {:?} '{}', want {code:?} containing '{needle}'", status.code(), status.message()));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert_eq!(count_state(c.clone(), site.id.clone()).await, before, "failed requests wrote nothing");
    // The server is still healthy after all of that.
    c.get_site(pb::GetSiteRequest { site_id: site.id }).await.unwrap();
}

#[tokio::test]
async fn a_message_over_the_size_limit_is_resource_exhausted() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start_with_args(&dir.path().join("c.db"), &["--max-message-bytes", "100000"]);
    let mut c = server.client().await;
    let mut r = small_site_request("big", 8);
    let n = 200u32;
    r.height_map = Some(pb::HeightMap { nx: n, ny: n, cell: 0.01, origin_x: 0.0, origin_y: 0.0, heights: vec![0.0; (n * n) as usize] });
    let e = c.create_site(r).await.unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
    let sites = c.list_sites(pb::ListSitesRequest { page_size: 0, page_token: String::new() }).await.unwrap().into_inner();
    assert!(sites.sites.is_empty());
}
