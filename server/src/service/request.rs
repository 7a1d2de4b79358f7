//! Requests, validated: each `TryFrom<pb::...Request>` destructures every
//! field (a new proto field breaks the build here) and checks everything
//! that can be checked without the store; the first problem is an
//! INVALID_ARGUMENT naming the field. What needs the stored state (the
//! site's grid, its structure version) is checked by the handler.

use super::{params, validate};
use crate::error::ServiceError;
use crate::limits::{MAX_DENSITY, MAX_ID_BYTES, MAX_MESH_SAMPLES, MIN_DENSITY};
use cairn_core::geom::{HeightMap, TriMesh, mesh_io};
use cairn_core::model::{DEFAULT_DENSITY, Pose2D, RobotModel};
use cairn_core::nav::PoseChecker;
use cairn_core::params::Params;
use cairn_core::planner::{MAX_RESULTS, MAX_STONE_CANDIDATES};
use cairn_core::stone::{self, Scan};
use cairn_proto::v1 as pb;
use nalgebra::Point3;

type Result<T> = std::result::Result<T, ServiceError>;

/// CreateSite: the site as it will be stored, and its first height map.
#[derive(Debug)]
pub struct CreateSite {
    /// Every field resolved (the robot and the parameters in full).
    pub site: pb::Site,
    /// Version 1 of the structure.
    pub height_map: pb::HeightMap,
}

impl TryFrom<pb::CreateSiteRequest> for CreateSite {
    type Error = ServiceError;

    fn try_from(r: pb::CreateSiteRequest) -> Result<Self> {
        let pb::CreateSiteRequest { name, height_map, robot, start, target, parameters } = r;
        validate::name("name", &name, true)?;
        let height_map = height_map.ok_or_else(|| ServiceError::invalid("height_map", "is required"))?;
        let map = validate::height_map("height_map", &height_map)?;
        let (robot, model) = validate::robot("robot", robot.as_ref())?;
        let start = validate::pose2d_on_map("start", validate::required("start", start.as_ref())?, &map)?;
        let cells = validate::target_cells("target", target.as_ref(), &map)?;
        standable(&model, &map, &start, &cells)?;
        let over = parameters.unwrap_or_default();
        params::validate("parameters", &over)?;
        let site = pb::Site {
            id: String::new(),
            name,
            robot: Some(robot),
            start: Some(pb::Pose2D::from(&start)),
            target,
            parameters: Some(params::to_pb(&params::apply_overrides(&Params::default(), &over))),
            structure_version: 1,
            created_at_unix_ms: 0,
            created_by: String::new(),
            nx: height_map.nx,
            ny: height_map.ny,
            cell: height_map.cell,
            origin_x: height_map.origin_x,
            origin_y: height_map.origin_y,
        };
        Ok(Self { site, height_map })
    }
}

/// Headings tried when asking whether the robot's footprint fits in the
/// target area at all.
const TARGET_HEADINGS: usize = 16;

/// A site's start must be a pose the robot can stand at on its first
/// structure (footprint on the map, wheels on the ground, pitch, roll and
/// clearance within the robot's limits), and the robot's footprint must
/// fit on the map at some cell of the target area, at some heading: else
/// no structure could ever let it arrive.
fn standable(robot: &RobotModel, map: &HeightMap, start: &Pose2D, target: &[usize]) -> Result<()> {
    let checker = PoseChecker::new(robot, map.cell);
    let at = checker.check(map, start);
    if let Some(why) = at.reason {
        return Err(ServiceError::invalid(
            "start",
            format!(
                "the robot ({:.3} x {:.3} m) cannot stand at ({:.3}, {:.3}, yaw {:.0} deg): {why}",
                robot.length,
                robot.width,
                start.x,
                start.y,
                start.yaw.to_degrees()
            ),
        ));
    }
    let fits = target.iter().any(|&k| {
        let (ix, iy) = map.coords(k);
        let (x, y) = map.cell_center(ix, iy);
        (0..TARGET_HEADINGS).any(|i| checker.on_map(map, &Pose2D { x, y, yaw: std::f64::consts::TAU * i as f64 / TARGET_HEADINGS as f64 }))
    });
    if !fits {
        return Err(ServiceError::invalid(
            "target",
            format!(
                "the robot's footprint ({:.3} x {:.3} m) fits on the map at no cell of the target area, at any heading: it could never arrive",
                robot.length, robot.width
            ),
        ));
    }
    Ok(())
}

/// A page request: the size (0 is the default) and the token.
#[derive(Debug)]
pub struct Page {
    /// Items per page.
    pub size: u32,
    /// Where the previous page ended; empty for the first.
    pub token: String,
}

impl Page {
    /// A page of ids with `prefix` (`site`, `stone`): the token is the
    /// last id of the previous page, `{prefix}-` and 32 lowercase hex
    /// digits, or empty for the first page.
    pub fn of_ids(size: u32, token: String, prefix: &str) -> Result<Self> {
        let size = validate::page_size("page_size", size)?;
        let issued = token.is_empty()
            || token
                .strip_prefix(prefix)
                .and_then(|t| t.strip_prefix('-'))
                .is_some_and(|hex| hex.len() == 32 && hex.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b)));
        if token.len() > MAX_ID_BYTES || !issued {
            return Err(ServiceError::invalid("page_token", "is not a token this server issued (pass the next_page_token of the previous page, or empty)"));
        }
        Ok(Self { size, token })
    }

    /// A page of placements: the token is the last sequence number.
    pub fn of_sequences(size: u32, token: &str) -> Result<(u32, u64)> {
        let size = validate::page_size("page_size", size)?;
        let after = if token.is_empty() {
            0
        } else {
            token.parse::<u64>().map_err(|_| ServiceError::invalid("page_token", "is not a token this server issued (pass the next_page_token of the previous page, or empty)"))?
        };
        Ok((size, after))
    }
}

/// UpdateStructure.
#[derive(Debug)]
pub struct UpdateStructure {
    /// The site.
    pub site_id: String,
    /// The new height map as sent, and as a domain map for the grid check.
    pub height_map: (pb::HeightMap, HeightMap),
    /// INITIAL_SCAN or RESCAN (unspecified means RESCAN).
    pub cause: pb::StructureCause,
    /// The optimistic version check.
    pub expected_version: Option<u64>,
}

impl TryFrom<pb::UpdateStructureRequest> for UpdateStructure {
    type Error = ServiceError;

    fn try_from(r: pb::UpdateStructureRequest) -> Result<Self> {
        let pb::UpdateStructureRequest { site_id, height_map, cause, expected_version } = r;
        validate::id("site_id", &site_id)?;
        let cause = match pb::StructureCause::try_from(cause) {
            Ok(c @ (pb::StructureCause::InitialScan | pb::StructureCause::Rescan)) => c,
            Ok(pb::StructureCause::Unspecified) => pb::StructureCause::Rescan,
            Ok(pb::StructureCause::Placement) => {
                return Err(ServiceError::invalid("cause", "PLACEMENT versions come from ReportPlacement; use RESCAN or INITIAL_SCAN"));
            }
            Err(_) => return Err(ServiceError::invalid("cause", format!("unknown cause {cause}"))),
        };
        let height_map = height_map.ok_or_else(|| ServiceError::invalid("height_map", "is required"))?;
        let map = validate::height_map("height_map", &height_map)?;
        Ok(Self { site_id, height_map: (height_map, map), cause, expected_version })
    }
}

/// What a RegisterStone request carries, parsed and validated.
#[derive(Debug)]
pub enum StoneInput {
    /// A closed mesh (from a message or a file) and the repairs it needed.
    Mesh(TriMesh, Vec<String>),
    /// A partial scan.
    Scan(Scan),
}

/// RegisterStone.
#[derive(Debug)]
pub struct RegisterStone {
    /// The site.
    pub site_id: String,
    /// The stone's name (may be empty).
    pub name: String,
    /// kg/m^3.
    pub density: f64,
    /// Seed of the Monte Carlo mesh samples.
    pub seed: u64,
    /// Mesh samples; `None` takes the site's `search.mesh_samples`.
    pub mesh_samples: Option<u32>,
    /// The shape.
    pub input: StoneInput,
}

impl TryFrom<pb::RegisterStoneRequest> for RegisterStone {
    type Error = ServiceError;

    fn try_from(r: pb::RegisterStoneRequest) -> Result<Self> {
        let pb::RegisterStoneRequest { site_id, name, shape, density, seed, mesh_samples } = r;
        validate::id("site_id", &site_id)?;
        validate::name("name", &name, false)?;
        let density = match density {
            Some(d) => validate::in_range("density", d, MIN_DENSITY, MAX_DENSITY)?,
            None => DEFAULT_DENSITY,
        };
        if let Some(n) = mesh_samples {
            validate::count("mesh_samples", n, 1, MAX_MESH_SAMPLES)?;
        }
        let shape = shape.ok_or_else(|| ServiceError::invalid("shape", "needs a mesh, a mesh_file or a scan"))?;
        Ok(Self { site_id, name, density, seed, mesh_samples, input: stone_input(shape)? })
    }
}

fn stone_input(shape: pb::register_stone_request::Shape) -> Result<StoneInput> {
    use pb::register_stone_request::Shape;
    match shape {
        Shape::Mesh(m) => {
            let (mesh, repairs) = validate::mesh("mesh", &m)?;
            Ok(StoneInput::Mesh(mesh, repairs))
        }
        Shape::MeshFile(f) => {
            let pb::MeshFile { format, data, scale } = f;
            let scale = match scale {
                Some(s) => validate::positive("mesh_file.scale", s, 1.0e6)?,
                None => 1.0,
            };
            if data.is_empty() {
                return Err(ServiceError::invalid("mesh_file.data", "is empty"));
            }
            let parsed = match pb::mesh_file::Format::try_from(format) {
                Ok(pb::mesh_file::Format::Obj) => mesh_io::read_obj(&data),
                Ok(pb::mesh_file::Format::Ply) => mesh_io::read_ply_mesh(&data),
                _ => return Err(ServiceError::invalid("mesh_file.format", format!("must be FORMAT_OBJ or FORMAT_PLY, got {format}"))),
            }
            .map_err(|e| ServiceError::invalid("mesh_file.data", e.to_string()))?;
            // `solid` refuses NaN and infinite vertices (`validate_closed`).
            let (mesh, repairs) = validate::solid("mesh_file.data", parsed.scaled(scale))?;
            Ok(StoneInput::Mesh(mesh, repairs))
        }
        Shape::Scan(scan) => {
            let pb::StoneScan { points, ground, sensor_origin, noise_sigma } = scan;
            let points = points.ok_or_else(|| ServiceError::invalid("scan.points", "is required"))?;
            if !points.xyz.len().is_multiple_of(3) {
                return Err(ServiceError::invalid("scan.points.xyz", format!("has {} values, not a multiple of 3", points.xyz.len())));
            }
            let n = points.xyz.len() / 3;
            if n > stone::limits::MAX_POINTS {
                return Err(ServiceError::invalid("scan.points", format!("{n} points, at most {} are accepted", stone::limits::MAX_POINTS)));
            }
            let ground = validate::required("scan.ground", ground.as_ref())?;
            let normal = validate::vec3("scan.ground.normal", validate::required("scan.ground.normal", ground.normal.as_ref())?)?;
            let offset = validate::finite("scan.ground.offset", ground.offset)?;
            let sensor_origin = match sensor_origin {
                Some(o) => Some(validate::vec3("scan.sensor_origin", &o)?),
                None => None,
            };
            let noise_sigma = match noise_sigma {
                Some(s) => validate::in_range("scan.noise_sigma", s, 0.0, stone::limits::MAX_NOISE_SIGMA_M)?,
                None => 0.001,
            };
            Ok(StoneInput::Scan(Scan {
                points: points.xyz.chunks_exact(3).map(|c| Point3::new(c[0], c[1], c[2])).collect(),
                ground: (normal.coords, offset),
                sensor_origin,
                noise_sigma,
            }))
        }
    }
}

/// A planning RPC's view of a site: which structure version and which
/// parameter overrides.
#[derive(Debug)]
pub struct SiteView {
    /// The site.
    pub site_id: String,
    /// The structure version; `None` is the latest.
    pub version: Option<u64>,
    /// Overrides of the site's parameters.
    pub overrides: Option<pb::Parameters>,
}

impl SiteView {
    /// Checks the id, the version (from 1) and every override.
    pub fn new(site_id: String, version: Option<u64>, overrides: Option<pb::Parameters>) -> Result<Self> {
        validate::id("site_id", &site_id)?;
        if version == Some(0) {
            return Err(ServiceError::invalid("structure_version", "versions start at 1"));
        }
        if let Some(o) = &overrides {
            params::validate("overrides", o)?;
        }
        Ok(Self { site_id, version, overrides })
    }
}

impl TryFrom<pb::GetMarsGapRequest> for SiteView {
    type Error = ServiceError;

    fn try_from(r: pb::GetMarsGapRequest) -> Result<Self> {
        let pb::GetMarsGapRequest { site_id, structure_version, overrides } = r;
        Self::new(site_id, structure_version, overrides)
    }
}

/// CheckNavigability: the view, and where to start (default the site's
/// start; on the map, which the handler checks).
#[derive(Debug)]
pub struct CheckNavigability {
    /// The site at a version.
    pub view: SiteView,
    /// The start, if not the site's.
    pub from: Option<pb::Pose2D>,
}

impl TryFrom<pb::CheckNavigabilityRequest> for CheckNavigability {
    type Error = ServiceError;

    fn try_from(r: pb::CheckNavigabilityRequest) -> Result<Self> {
        let pb::CheckNavigabilityRequest { site_id, structure_version, from } = r;
        Ok(Self { view: SiteView::new(site_id, structure_version, None)?, from })
    }
}

/// PlanDeposition.
#[derive(Debug)]
pub struct PlanDeposition {
    /// The site's latest structure, with overrides.
    pub view: SiteView,
    /// Candidate stones, in order, distinct.
    pub stone_ids: Vec<String>,
    /// The Monte Carlo seed.
    pub seed: u64,
    /// 1 to [`MAX_RESULTS`] (0 in the request means 10).
    pub max_results: u32,
    /// Plan only on this structure version.
    pub expected_structure_version: Option<u64>,
    /// Where the robot is (checked against the map once it is loaded).
    pub robot_pose: Option<pb::Pose2D>,
    /// Return the search's candidates with the plan.
    pub include_candidates: bool,
}

impl TryFrom<pb::PlanDepositionRequest> for PlanDeposition {
    type Error = ServiceError;

    fn try_from(r: pb::PlanDepositionRequest) -> Result<Self> {
        let pb::PlanDepositionRequest { site_id, stone_ids, overrides, seed, max_results, expected_structure_version, robot_pose, include_candidates } = r;
        if stone_ids.is_empty() {
            return Err(ServiceError::invalid("stone_ids", "name at least one stone"));
        }
        if stone_ids.len() > MAX_STONE_CANDIDATES {
            return Err(ServiceError::invalid("stone_ids", format!("at most {MAX_STONE_CANDIDATES} candidates, got {}", stone_ids.len())));
        }
        for (i, id) in stone_ids.iter().enumerate() {
            validate::id(&format!("stone_ids[{i}]"), id)?;
            if stone_ids[..i].contains(id) {
                return Err(ServiceError::invalid(format!("stone_ids[{i}]"), format!("'{id}' is listed twice")));
            }
        }
        let max_results = match max_results {
            0 => 10,
            n => validate::count("max_results", n, 1, MAX_RESULTS)?,
        };
        let view = SiteView::new(site_id, None, overrides)?;
        Ok(Self { view, stone_ids, seed, max_results, expected_structure_version, robot_pose, include_candidates })
    }
}

/// ReportPlacement.
#[derive(Debug)]
pub struct ReportPlacement {
    /// The report as it will be stored (id, version and sequence to come).
    pub report: pb::PlacementReport,
    /// The rescan, if any: as sent, and as a domain map for the grid check.
    pub structure: Option<(pb::HeightMap, HeightMap)>,
    /// The optimistic version check.
    pub expected_structure_version: Option<u64>,
}

impl TryFrom<pb::ReportPlacementRequest> for ReportPlacement {
    type Error = ServiceError;

    fn try_from(r: pb::ReportPlacementRequest) -> Result<Self> {
        let pb::ReportPlacementRequest {
            site_id,
            stone_id,
            plan_id,
            outcome,
            intended,
            observed,
            structure,
            expected_structure_version,
            request_id,
        } = r;
        validate::id("site_id", &site_id)?;
        validate::id("stone_id", &stone_id)?;
        if !plan_id.is_empty() {
            validate::id("plan_id", &plan_id)?;
        }
        if request_id.len() > MAX_ID_BYTES {
            return Err(ServiceError::invalid("request_id", format!("is {} bytes; at most {MAX_ID_BYTES}", request_id.len())));
        }
        let outcome = match pb::PlacementOutcome::try_from(outcome) {
            Ok(pb::PlacementOutcome::Unspecified) | Err(_) => {
                return Err(ServiceError::invalid("outcome", "must be PLACED, FAILED_PICKUP or FAILED_DEPOSITION"));
            }
            Ok(o) => o,
        };
        let (ip, iq) = validate::pose("intended", validate::required("intended", intended.as_ref())?)?;
        let (position_deviation, rotation_deviation) = match &observed {
            Some(o) => {
                let (op, oq) = validate::pose("observed", o)?;
                (Some((op - ip).norm()), Some(iq.angle_to(&oq)))
            }
            None => (None, None),
        };
        let structure = match structure {
            Some(hm) => {
                let map = validate::height_map("structure", &hm)?;
                Some((hm, map))
            }
            None => None,
        };
        let report = pb::PlacementReport {
            id: String::new(),
            site_id,
            stone_id,
            plan_id,
            outcome: outcome as i32,
            intended,
            observed,
            structure_version: 0,
            position_deviation,
            rotation_deviation,
            request_id,
            created_at_unix_ms: 0,
            created_by: String::new(),
            sequence: 0,
        };
        Ok(Self { report, structure, expected_structure_version })
    }
}
