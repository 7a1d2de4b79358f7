//! Property tests of request validation: valid requests of every kind,
//! encoded, with bytes replaced, inserted and deleted, then decoded and
//! validated as the service does. Whatever decodes must be accepted or
//! refused with INVALID_ARGUMENT naming one of the request's own fields,
//! and nothing may panic. The budget is proptest's (256 cases a
//! property, or `PROPTEST_CASES`); `PROPTEST_CASES=100000 cargo test -p
//! cairn-server --lib fuzz` runs longer.

use super::request::{CheckNavigability, CreateSite, PlanDeposition, RegisterStone, ReportPlacement, SiteView, UpdateStructure};
use crate::error::ServiceError;
use cairn_proto::v1 as pb;
use cairn_core::fuzz::mutate;
use prost::Message;
use proptest::prelude::*;

fn height_map(n: u32) -> pb::HeightMap {
    pb::HeightMap { nx: n, ny: n, cell: 0.01, origin_x: 0.0, origin_y: 0.0, heights: (0..n * n).map(|i| (i % n) as f64 * 0.001).collect() }
}

fn pose() -> pb::Pose {
    pb::Pose { position: Some(pb::Vec3 { x: 0.1, y: 0.1, z: 0.01 }), orientation: Some(pb::Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }) }
}

fn box_mesh() -> pb::Mesh {
    let (hx, hy, hz) = (0.01, 0.008, 0.006);
    let vertices = (0..8).flat_map(|i| [if i & 1 == 0 { -hx } else { hx }, if i & 2 == 0 { -hy } else { hy }, if i & 4 == 0 { -hz } else { hz }]).collect();
    let triangles = vec![0, 2, 1, 1, 2, 3, 4, 5, 6, 5, 7, 6, 0, 1, 4, 1, 5, 4, 2, 6, 3, 3, 6, 7, 0, 4, 2, 2, 4, 6, 1, 3, 5, 3, 7, 5];
    pb::Mesh { vertices, triangles }
}

fn create_site() -> pb::CreateSiteRequest {
    let v = |x, y| pb::Vec2 { x, y };
    pb::CreateSiteRequest {
        name: "fuzz".into(),
        height_map: Some(height_map(12)),
        robot: Some(pb::RobotModel {
            length: 0.03,
            width: 0.02,
            wheel_contacts: vec![v(0.01, 0.008), v(0.01, -0.008), v(-0.01, 0.008), v(-0.01, -0.008)],
            ground_clearance: 0.003,
            max_pitch: 0.3,
            max_roll: 0.25,
            max_step_height: 0.005,
            mass: 0.2,
            ..Default::default()
        }),
        start: Some(pb::Pose2D { x: 0.02, y: 0.02, yaw: 0.0 }),
        target: Some(pb::TargetArea { area: Some(pb::target_area::Area::Polygon(pb::Polygon { vertices: vec![v(0.08, 0.08), v(0.1, 0.08), v(0.1, 0.1)] })) }),
        parameters: Some(pb::Parameters {
            search: Some(pb::SearchParameters { point_stride: Some(0.02), pose_inits: Some(2), ..Default::default() }),
            ..Default::default()
        }),
    }
}

fn scan_stone() -> pb::RegisterStoneRequest {
    let xyz = (0..40).flat_map(|i| {
        let a = i as f64 * 0.7;
        [0.01 * a.cos(), 0.01 * a.sin(), 0.0005 * (i % 7) as f64]
    });
    pb::RegisterStoneRequest {
        site_id: "site-0".into(),
        name: "scan".into(),
        shape: Some(pb::register_stone_request::Shape::Scan(pb::StoneScan {
            points: Some(pb::PointCloud { xyz: xyz.collect() }),
            ground: Some(pb::Plane { normal: Some(pb::Vec3 { x: 0.0, y: 0.0, z: 1.0 }), offset: 0.0 }),
            sensor_origin: Some(pb::Vec3 { x: 0.0, y: 0.0, z: 0.5 }),
            noise_sigma: Some(0.001),
        })),
        density: Some(2600.0),
        seed: 3,
        mesh_samples: Some(2),
    }
}

fn mesh_stone() -> pb::RegisterStoneRequest {
    pb::RegisterStoneRequest { shape: Some(pb::register_stone_request::Shape::Mesh(box_mesh())), name: "box".into(), ..scan_stone() }
}

fn obj_stone() -> pb::RegisterStoneRequest {
    let m = box_mesh();
    let mut obj = String::new();
    for v in m.vertices.chunks(3) {
        obj += &format!("v {} {} {}\n", v[0], v[1], v[2]);
    }
    for t in m.triangles.chunks(3) {
        obj += &format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    let file = pb::MeshFile { format: pb::mesh_file::Format::Obj as i32, data: obj.into_bytes(), scale: Some(1.0) };
    pb::RegisterStoneRequest { shape: Some(pb::register_stone_request::Shape::MeshFile(file)), name: "obj".into(), ..scan_stone() }
}

fn plan() -> pb::PlanDepositionRequest {
    pb::PlanDepositionRequest {
        site_id: "site-0".into(),
        stone_ids: vec!["stone-1".into(), "stone-2".into()],
        overrides: Some(pb::Parameters { filter: Some(pb::FilterParameters { dyn_samples: Some(4), ..Default::default() }), ..Default::default() }),
        seed: 9,
        max_results: 3,
        expected_structure_version: Some(2),
        robot_pose: Some(pb::Pose2D { x: 0.03, y: 0.03, yaw: 0.5 }),
        include_candidates: true,
    }
}

fn report() -> pb::ReportPlacementRequest {
    pb::ReportPlacementRequest {
        site_id: "site-0".into(),
        stone_id: "stone-1".into(),
        plan_id: "plan-1".into(),
        outcome: pb::PlacementOutcome::Placed as i32,
        intended: Some(pose()),
        observed: Some(pose()),
        structure: Some(height_map(12)),
        expected_structure_version: Some(1),
        request_id: "robot-1/7".into(),
    }
}

fn update() -> pb::UpdateStructureRequest {
    pb::UpdateStructureRequest { site_id: "site-0".into(), height_map: Some(height_map(12)), cause: pb::StructureCause::Rescan as i32, expected_version: Some(1) }
}

fn nav() -> pb::CheckNavigabilityRequest {
    pb::CheckNavigabilityRequest { site_id: "site-0".into(), structure_version: Some(1), from: Some(pb::Pose2D { x: 0.02, y: 0.02, yaw: 0.0 }) }
}

fn mars() -> pb::GetMarsGapRequest {
    pb::GetMarsGapRequest { site_id: "site-0".into(), structure_version: None, overrides: Some(pb::Parameters::default()) }
}

/// Accepted, or INVALID_ARGUMENT naming a field whose first segment is one
/// of `fields`.
fn named<T>(r: Result<T, ServiceError>, fields: &[&str]) -> Result<(), String> {
    match r {
        Ok(_) => Ok(()),
        Err(ServiceError::InvalidArgument { field, problem }) => {
            let head = field.split(['.', '[']).next().unwrap_or("");
            if fields.contains(&head) && !problem.is_empty() { Ok(()) } else { Err(format!("field '{field}' ({problem}) is not one of {fields:?}")) }
        }
        Err(other) => Err(format!("not INVALID_ARGUMENT: {other:?}")),
    }
}

/// Decodes `bytes` as `M` and validates it as `V`; the property.
fn check<M: Message + Default, V: TryFrom<M, Error = ServiceError>>(bytes: &[u8], fields: &[&str]) -> Result<(), TestCaseError> {
    if let Ok(m) = M::decode(bytes) {
        named(V::try_from(m), fields).map_err(TestCaseError::fail)?;
    }
    Ok(())
}

fn edits() -> impl Strategy<Value = Vec<(usize, u8, u8)>> {
    // Few edits, so that most mutated buffers still decode and reach the
    // validation (about a third with up to four edits).
    proptest::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 1..5)
}

proptest! {
    #[test]
    fn create_site_validation(e in edits()) {
        check::<pb::CreateSiteRequest, CreateSite>(&mutate(&create_site().encode_to_vec(), &e), &["name", "height_map", "robot", "start", "target", "parameters"])?;
    }

    #[test]
    fn register_stone_validation(e in edits(), which in 0usize..3) {
        let seed = [scan_stone, mesh_stone, obj_stone][which]().encode_to_vec();
        check::<pb::RegisterStoneRequest, RegisterStone>(&mutate(&seed, &e), &["site_id", "name", "shape", "density", "seed", "mesh_samples", "mesh", "mesh_file", "scan"])?;
    }

    #[test]
    fn plan_deposition_validation(e in edits()) {
        check::<pb::PlanDepositionRequest, PlanDeposition>(&mutate(&plan().encode_to_vec(), &e), &["site_id", "stone_ids", "overrides", "seed", "max_results", "expected_structure_version", "robot_pose", "include_candidates"])?;
    }

    #[test]
    fn report_placement_validation(e in edits()) {
        check::<pb::ReportPlacementRequest, ReportPlacement>(&mutate(&report().encode_to_vec(), &e), &["site_id", "stone_id", "plan_id", "outcome", "intended", "observed", "structure", "expected_structure_version", "request_id"])?;
    }

    #[test]
    fn structure_and_view_validation(e in edits(), which in 0usize..3) {
        match which {
            0 => check::<pb::UpdateStructureRequest, UpdateStructure>(&mutate(&update().encode_to_vec(), &e), &["site_id", "height_map", "cause", "expected_version"])?,
            1 => check::<pb::CheckNavigabilityRequest, CheckNavigability>(&mutate(&nav().encode_to_vec(), &e), &["site_id", "structure_version", "from"])?,
            _ => check::<pb::GetMarsGapRequest, SiteView>(&mutate(&mars().encode_to_vec(), &e), &["site_id", "structure_version", "overrides"])?,
        }
    }
}

/// The seeds themselves are valid: the properties start from requests the
/// service accepts.
#[test]
fn the_seeds_are_valid() {
    named(CreateSite::try_from(create_site()), &[]).unwrap();
    for r in [scan_stone(), mesh_stone(), obj_stone()] {
        named(RegisterStone::try_from(r), &[]).unwrap();
    }
    named(PlanDeposition::try_from(plan()), &[]).unwrap();
    named(ReportPlacement::try_from(report()), &[]).unwrap();
    named(UpdateStructure::try_from(update()), &[]).unwrap();
    named(CheckNavigability::try_from(nav()), &[]).unwrap();
    named(SiteView::try_from(mars()), &[]).unwrap();
}
