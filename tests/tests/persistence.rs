//! Data survives a restart, byte for byte; placement reports are atomic and
//! idempotent.

use cairn_proto::v1 as pb;
use cairn_tests::{box_mesh, box_stone, small_site_request, TestServer};
use prost::Message;

#[tokio::test]
async fn everything_survives_a_restart_byte_for_byte() {
    let mut server = TestServer::start();
    let mut c = server.client().await;
    let site = c.create_site(small_site_request("restart", 16)).await.unwrap().into_inner();
    assert_eq!(site.structure_version, 1);
    let stone = c
        .register_stone(box_stone(&site.id, "box", 0.018, 0.014, 0.015))
        .await
        .unwrap()
        .into_inner();
    let v1 = c.get_structure(pb::GetStructureRequest { site_id: site.id.clone(), version: None }).await.unwrap().into_inner();
    let mut hm = v1.height_map.clone().unwrap();
    hm.heights[17] += 0.031;
    let v2 = c
        .update_structure(pb::UpdateStructureRequest {
            site_id: site.id.clone(),
            height_map: Some(hm),
            cause: pb::StructureCause::Rescan as i32,
            expected_version: Some(1),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(v2.version, 2);
    let site_now = c.get_site(pb::GetSiteRequest { site_id: site.id.clone() }).await.unwrap().into_inner();
    assert_eq!(site_now.structure_version, 2);

    let dir = server.take_dir();
    let db = server.database.clone();
    let t0 = std::time::Instant::now();
    assert!(server.stop().await.success(), "server exits cleanly on SIGTERM");

    // With the client idle, graceful shutdown does not wait out the grace
    // period.
    assert!(t0.elapsed() < std::time::Duration::from_secs(5), "shutdown took {:?}", t0.elapsed());
    drop(c);
    let server = TestServer::start_on(&db);
    let mut c = server.client().await;
    let site_after = c.get_site(pb::GetSiteRequest { site_id: site.id.clone() }).await.unwrap().into_inner();
    assert_eq!(site_after.encode_to_vec(), site_now.encode_to_vec());
    let stone_after = c.get_stone(pb::GetStoneRequest { stone_id: stone.id.clone(), summary_only: false }).await.unwrap().into_inner();
    assert_eq!(stone_after.encode_to_vec(), stone.encode_to_vec());
    for (v, want) in [(1, &v1), (2, &v2)] {
        let got = c.get_structure(pb::GetStructureRequest { site_id: site.id.clone(), version: Some(v) }).await.unwrap().into_inner();
        assert_eq!(got.encode_to_vec(), want.encode_to_vec(), "structure version {v}");
    }
    let latest = c.get_structure(pb::GetStructureRequest { site_id: site.id.clone(), version: None }).await.unwrap().into_inner();
    assert_eq!(latest.version, 2);
    drop(dir);
}

#[tokio::test]
async fn stone_mass_properties_are_those_of_the_mesh() {
    let server = TestServer::start();
    let mut c = server.client().await;
    let site = c.create_site(small_site_request("mass", 8)).await.unwrap().into_inner();
    let (hx, hy, hz) = (0.02, 0.015, 0.01);
    let mut mesh = box_mesh(hx, hy, hz);
    for (i, v) in mesh.vertices.iter_mut().enumerate() {
        *v += [0.5, -0.25, 0.125][i % 3];
    }
    let s = c
        .register_stone(pb::RegisterStoneRequest {
            site_id: site.id,
            name: String::new(),
            shape: Some(pb::register_stone_request::Shape::Mesh(mesh)),
            density: Some(2000.0),
            seed: 0,
            mesh_samples: None,
        })
        .await
        .unwrap()
        .into_inner();
    let v = 8.0 * hx * hy * hz;
    assert!((s.volume - v).abs() < 1e-12);
    assert!((s.mass - 2000.0 * v).abs() < 1e-9);
    let com = s.center_of_mass.unwrap();
    assert!((com.x - 0.5).abs() < 1e-12 && (com.y + 0.25).abs() < 1e-12 && (com.z - 0.125).abs() < 1e-12);
    let e = s.extents.unwrap();
    assert!((e.x - 2.0 * hx).abs() < 1e-12 && (e.y - 2.0 * hy).abs() < 1e-12 && (e.z - 2.0 * hz).abs() < 1e-12);
    // The stored mesh is in the body frame: centred on the centre of mass.
    let m = s.mesh.unwrap();
    let mean_x: f64 = m.vertices.iter().step_by(3).sum::<f64>() / 8.0;
    assert!(mean_x.abs() < 1e-12);
    assert_eq!(s.inertia.len(), 9);
    let ixx = s.mass / 12.0 * ((2.0 * hy).powi(2) + (2.0 * hz).powi(2));
    assert!((s.inertia[0] - ixx).abs() < 1e-9 * ixx.max(1e-12) * 1e3);
}

#[tokio::test]
async fn placement_reports_are_recorded_once_with_their_rescan() {
    let server = TestServer::start();
    let mut c = server.client().await;
    let site = c.create_site(small_site_request("placements", 8)).await.unwrap().into_inner();
    let stone = c
        .register_stone(box_stone(&site.id, "s", 0.01, 0.01, 0.01))
        .await
        .unwrap()
        .into_inner();
    let pose = |x: f64| pb::Pose {
        position: Some(pb::Vec3 { x, y: 0.03, z: 0.01 }),
        orientation: Some(pb::Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }),
    };
    let mut hm = c.get_structure(pb::GetStructureRequest { site_id: site.id.clone(), version: None }).await.unwrap().into_inner().height_map.unwrap();
    hm.heights[3] += 0.02;
    let req = pb::ReportPlacementRequest {
        site_id: site.id.clone(),
        stone_id: stone.id.clone(),
        plan_id: String::new(),
        outcome: pb::PlacementOutcome::Placed as i32,
        intended: Some(pose(0.03)),
        observed: Some(pose(0.034)),
        structure: Some(hm),
        expected_structure_version: Some(1),
        request_id: "robot-7-step-1".into(),
    };
    let first = c.report_placement(req.clone()).await.unwrap().into_inner();
    assert_eq!(first.structure_version, 2);
    assert_eq!(first.sequence, 1);
    assert!((first.position_deviation.unwrap() - 0.004).abs() < 1e-12);
    // A retry with the same key returns the first report and writes nothing.
    let again = c.report_placement(req.clone()).await.unwrap().into_inner();
    assert_eq!(again.encode_to_vec(), first.encode_to_vec());
    let list = c.list_placements(pb::ListPlacementsRequest { site_id: site.id.clone(), page_size: 0, page_token: String::new() }).await.unwrap().into_inner();
    assert_eq!(list.placements.len(), 1);
    let latest = c.get_structure(pb::GetStructureRequest { site_id: site.id.clone(), version: None }).await.unwrap().into_inner();
    assert_eq!(latest.version, 2);
    assert_eq!(latest.cause, pb::StructureCause::Placement as i32);
    assert_eq!(latest.placement_id, first.id);
    let st = c.get_stone(pb::GetStoneRequest { stone_id: stone.id.clone(), summary_only: true }).await.unwrap().into_inner();
    assert!(st.placed);
    // A stale expected version is refused and writes nothing.
    let mut stale = req;
    stale.request_id = "robot-7-step-2".into();
    stale.outcome = pb::PlacementOutcome::FailedPickup as i32;
    let e = c.report_placement(stale).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::FailedPrecondition, "{e:?}");
    let list = c.list_placements(pb::ListPlacementsRequest { site_id: site.id.clone(), page_size: 0, page_token: String::new() }).await.unwrap().into_inner();
    assert_eq!(list.placements.len(), 1);
}

#[tokio::test]
async fn list_sites_pages_through_everything_once() {
    let server = TestServer::start();
    let mut c = server.client().await;
    let mut ids = Vec::new();
    for i in 0..7 {
        ids.push(c.create_site(small_site_request(&format!("s{i}"), 8)).await.unwrap().into_inner().id);
    }
    let seen: Vec<String> = cairn_client::all_pages(|page_token| {
        let mut c = c.clone();
        async move {
            let r = c.list_sites(pb::ListSitesRequest { page_size: 3, page_token }).await.unwrap().into_inner();
            assert!(r.sites.len() <= 3);
            Ok((r.sites.into_iter().map(|s| s.id).collect(), r.next_page_token))
        }
    })
    .await
    .unwrap();
    assert_eq!(seen, ids);
    c.delete_site(pb::DeleteSiteRequest { site_id: ids[2].clone() }).await.unwrap();
    let e = c.get_site(pb::GetSiteRequest { site_id: ids[2].clone() }).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::NotFound);
    let all = c.list_sites(pb::ListSitesRequest { page_size: 0, page_token: String::new() }).await.unwrap().into_inner();
    assert_eq!(all.sites.len(), 6);
}
