//! The `cairn.v1.Planner` gRPC service. Handlers are thin: validate,
//! convert, call the planner core or the store, convert back.

pub mod compute;
pub mod convert;
pub mod deposition;
pub mod planning;
pub mod validate;

use crate::error::ServiceError;
use crate::geom::{mesh_io, TriMesh};
use crate::model::{Params, DEFAULT_DENSITY};
use crate::store::Store;
use cairn_proto::v1 as pb;
use cairn_proto::v1::planner_server::Planner;
use std::sync::Arc;
use tonic::{Request, Response, Status};

type Reply<T> = Result<Response<T>, Status>;

/// The planner service: shared state behind every RPC.
#[derive(Clone)]
pub struct PlannerService {
    store: Arc<Store>,
    pool: Arc<rayon::ThreadPool>,
}

impl std::fmt::Debug for PlannerService {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlannerService").field("planner_threads", &self.pool.current_num_threads()).finish()
    }
}

impl PlannerService {
    /// A service over an open store, running CPU work on `pool`.
    pub fn new(store: Arc<Store>, pool: Arc<rayon::ThreadPool>) -> Self {
        Self { store, pool }
    }

    /// The site, after checking the id.
    async fn load_site(&self, site_id: &str) -> Result<pb::Site, ServiceError> {
        validate::id("site_id", site_id)?;
        Ok(self.store.get_site(site_id).await?)
    }
}

fn ok<T>(r: Result<T, ServiceError>) -> Reply<T> {
    r.map(Response::new).map_err(Status::from)
}

/// What a RegisterStone request carries, parsed and validated.
enum StoneInput {
    Mesh(TriMesh),
    Scan(crate::stone::Scan),
}

fn request_shape(shape: &pb::register_stone_request::Shape) -> Result<StoneInput, ServiceError> {
    use pb::register_stone_request::Shape;
    match shape {
        Shape::Mesh(m) => Ok(StoneInput::Mesh(validate::mesh("mesh", m)?)),
        Shape::MeshFile(f) => {
            let scale = match f.scale {
                Some(s) => validate::positive("mesh_file.scale", s, 1.0e6)?,
                None => 1.0,
            };
            if f.data.is_empty() {
                return Err(ServiceError::invalid("mesh_file.data", "is empty"));
            }
            let parsed = match pb::mesh_file::Format::try_from(f.format) {
                Ok(pb::mesh_file::Format::Obj) => mesh_io::read_obj(&f.data),
                Ok(pb::mesh_file::Format::Ply) => mesh_io::read_ply_mesh(&f.data),
                _ => return Err(ServiceError::invalid("mesh_file.format", format!("must be FORMAT_OBJ or FORMAT_PLY, got {}", f.format))),
            }
            .map_err(|e| ServiceError::invalid("mesh_file.data", e.to_string()))?;
            // `solid` refuses NaN and infinite vertices (`validate_closed`).
            Ok(StoneInput::Mesh(validate::solid("mesh_file.data", parsed.scaled(scale))?))
        }
        Shape::Scan(scan) => {
            let pb::StoneScan { points, ground, sensor_origin, noise_sigma } = scan;
            let points = validate::required("scan.points", points.as_ref())?;
            if !points.xyz.len().is_multiple_of(3) {
                return Err(ServiceError::invalid("scan.points.xyz", format!("has {} values, not a multiple of 3", points.xyz.len())));
            }
            let n = points.xyz.len() / 3;
            if n > crate::stone::limits::MAX_POINTS {
                return Err(ServiceError::invalid("scan.points", format!("{n} points, at most {} are accepted", crate::stone::limits::MAX_POINTS)));
            }
            let ground = validate::required("scan.ground", ground.as_ref())?;
            let normal = validate::vec3("scan.ground.normal", validate::required("scan.ground.normal", ground.normal.as_ref())?)?;
            let offset = validate::finite("scan.ground.offset", ground.offset)?;
            let sensor_origin = match sensor_origin {
                Some(o) => Some(validate::vec3("scan.sensor_origin", o)?),
                None => None,
            };
            let noise_sigma = match noise_sigma {
                Some(s) => validate::in_range("scan.noise_sigma", *s, 0.0, crate::stone::limits::MAX_NOISE_SIGMA_M)?,
                None => 0.001,
            };
            Ok(StoneInput::Scan(crate::stone::Scan {
                points: points.xyz.chunks_exact(3).map(|c| nalgebra::Point3::new(c[0], c[1], c[2])).collect(),
                ground: (normal.coords, offset),
                sensor_origin,
                noise_sigma,
            }))
        }
    }
}

fn stone_error(e: crate::stone::StoneError) -> ServiceError {
    let field = e.field();
    let msg = e.to_string();
    let problem = msg.strip_prefix(&format!("{field}: ")).unwrap_or(&msg).to_string();
    ServiceError::invalid(field, problem)
}

fn mesh_pb(m: &TriMesh) -> pb::Mesh {
    pb::Mesh { vertices: m.flat_vertices(), triangles: m.flat_triangles() }
}

/// A stone message from a reconstructed stone model (meshes in the body
/// frame, origin at the centre of mass).
fn stone_to_pb(site_id: &str, name: &str, density: f64, source: pb::StoneSource, m: &crate::stone::StoneModel) -> pb::Stone {
    let crate::stone::Morphology {
        elongation,
        riley_sphericity,
        wadell_roundness,
        true_sphericity,
        zingg_intermediate_long,
        zingg_short_intermediate,
        inscribed_diameter,
        circumscribed_diameter,
        corner_radius,
    } = m.morphology;
    let com = m.props.center_of_mass;
    pb::Stone {
        id: String::new(),
        site_id: site_id.to_string(),
        name: name.to_string(),
        source: source as i32,
        density,
        volume: m.props.volume,
        mass: m.props.mass,
        center_of_mass: Some(pb::Vec3 { x: com.x, y: com.y, z: com.z }),
        extents: Some(pb::Vec3 { x: m.extents.x, y: m.extents.y, z: m.extents.z }),
        inertia: m.props.inertia.transpose().iter().copied().collect(),
        mesh: Some(mesh_pb(&m.seed_mesh)),
        samples: m.samples.iter().map(mesh_pb).collect(),
        morphology: Some(pb::Morphology {
            elongation,
            riley_sphericity,
            wadell_roundness,
            true_sphericity,
            zingg_intermediate_long,
            zingg_short_intermediate,
            inscribed_diameter,
            circumscribed_diameter,
            corner_radius,
        }),
        collision: match m.collision {
            crate::stone::CollisionKind::ConvexHull => pb::CollisionKind::ConvexHull,
            crate::stone::CollisionKind::ConvexDecomposition => pb::CollisionKind::ConvexDecomposition,
        } as i32,
        hull_fallback: m.hull_fallback,
        notes: m.notes.clone(),
        created_at_unix_ms: 0,
        placed: false,
    }
}

/// One page of a list fetched with `n + 1` rows: at most `n` items, and the
/// token of the last one when more follow.
fn page<T>(mut items: Vec<T>, n: u32, token: impl Fn(&T) -> String) -> (Vec<T>, String) {
    if items.len() > n as usize {
        items.truncate(n as usize);
        let next = items.last().map(token).unwrap_or_default();
        (items, next)
    } else {
        (items, String::new())
    }
}

fn strip_meshes(mut s: pb::Stone) -> pb::Stone {
    s.mesh = None;
    s.samples.clear();
    s
}

#[tonic::async_trait]
impl Planner for PlannerService {
    #[tracing::instrument(skip_all, fields(name = %request.get_ref().name))]
    async fn create_site(&self, request: Request<pb::CreateSiteRequest>) -> Reply<pb::Site> {
        let pb::CreateSiteRequest { name, height_map, robot, start, target, parameters } = request.into_inner();
        ok(async {
            validate::name("name", &name, true)?;
            let hm_pb = validate::required("height_map", height_map.as_ref())?;
            let map = validate::height_map("height_map", hm_pb)?;
            let (robot_pb, _robot) = validate::robot("robot", robot.as_ref())?;
            let start = validate::pose2d_on_map("start", validate::required("start", start.as_ref())?, &map)?;
            validate::target_cells("target", target.as_ref(), &map)?;
            let over = parameters.unwrap_or_default();
            validate::parameters("parameters", &over)?;
            let params = convert::params_to_pb(&convert::apply_overrides(&Params::default(), &over));
            let site = pb::Site {
                id: String::new(),
                name,
                robot: Some(robot_pb),
                start: Some(convert::pose2d_to_pb(&start)),
                target,
                parameters: Some(params),
                structure_version: 1,
                created_at_unix_ms: 0,
                nx: hm_pb.nx,
                ny: hm_pb.ny,
                cell: hm_pb.cell,
                origin_x: hm_pb.origin_x,
                origin_y: hm_pb.origin_y,
            };
            let site = self.store.create_site(site, hm_pb).await?;
            tracing::info!(site_id = %site.id, nx = site.nx, ny = site.ny, "site created");
            Ok(site)
        }
        .await)
    }

    async fn get_site(&self, request: Request<pb::GetSiteRequest>) -> Reply<pb::Site> {
        let pb::GetSiteRequest { site_id } = request.into_inner();
        ok(self.load_site(&site_id).await)
    }

    async fn list_sites(&self, request: Request<pb::ListSitesRequest>) -> Reply<pb::ListSitesResponse> {
        let pb::ListSitesRequest { page_size, page_token } = request.into_inner();
        ok(async {
            let n = validate::page_size("page_size", page_size)?;
            if page_token.len() > crate::limits::MAX_ID_BYTES {
                return Err(ServiceError::invalid("page_token", "is not a token this server issued"));
            }
            let (sites, next_page_token) = page(self.store.list_sites(&page_token, n + 1).await?, n, |s| s.id.clone());
            Ok(pb::ListSitesResponse { sites, next_page_token })
        }
        .await)
    }

    #[tracing::instrument(skip_all, fields(site_id = %request.get_ref().site_id))]
    async fn delete_site(&self, request: Request<pb::DeleteSiteRequest>) -> Reply<pb::DeleteSiteResponse> {
        let pb::DeleteSiteRequest { site_id } = request.into_inner();
        ok(async {
            validate::id("site_id", &site_id)?;
            self.store.delete_site(&site_id).await?;
            tracing::info!("site deleted");
            Ok(pb::DeleteSiteResponse {})
        }
        .await)
    }

    #[tracing::instrument(skip_all, fields(site_id = %request.get_ref().site_id))]
    async fn update_structure(&self, request: Request<pb::UpdateStructureRequest>) -> Reply<pb::Structure> {
        let pb::UpdateStructureRequest { site_id, height_map, cause, expected_version } = request.into_inner();
        ok(async {
            let site = self.load_site(&site_id).await?;
            let cause = match pb::StructureCause::try_from(cause) {
                Ok(c @ (pb::StructureCause::InitialScan | pb::StructureCause::Rescan)) => c,
                Ok(pb::StructureCause::Unspecified) => pb::StructureCause::Rescan,
                Ok(pb::StructureCause::Placement) => {
                    return Err(ServiceError::invalid("cause", "PLACEMENT versions come from ReportPlacement; use RESCAN or INITIAL_SCAN"));
                }
                Err(_) => return Err(ServiceError::invalid("cause", format!("unknown cause {cause}"))),
            };
            let hm_pb = validate::required("height_map", height_map.as_ref())?;
            let map = validate::height_map("height_map", hm_pb)?;
            validate::same_grid("height_map", &map, &site)?;
            let s = self.store.add_structure(&site_id, hm_pb, cause, expected_version).await?;
            tracing::info!(version = s.version, "structure updated");
            Ok(s)
        }
        .await)
    }

    async fn get_structure(&self, request: Request<pb::GetStructureRequest>) -> Reply<pb::Structure> {
        let pb::GetStructureRequest { site_id, version } = request.into_inner();
        ok(async {
            validate::id("site_id", &site_id)?;
            if version == Some(0) {
                return Err(ServiceError::invalid("version", "versions start at 1"));
            }
            Ok(self.store.get_structure(&site_id, version).await?)
        }
        .await)
    }

    #[tracing::instrument(skip_all, fields(site_id = %request.get_ref().site_id))]
    async fn register_stone(&self, request: Request<pb::RegisterStoneRequest>) -> Reply<pb::Stone> {
        let pb::RegisterStoneRequest { site_id, name, shape, density, seed, mesh_samples } = request.into_inner();
        ok(async {
            let site = self.load_site(&site_id).await?;
            validate::name("name", &name, false)?;
            let density = match density {
                Some(d) => validate::in_range("density", d, crate::limits::MIN_DENSITY, crate::limits::MAX_DENSITY)?,
                None => DEFAULT_DENSITY,
            };
            if let Some(n) = mesh_samples {
                validate::count("mesh_samples", n, 1, crate::limits::MAX_MESH_SAMPLES)?;
            }
            let shape = shape.ok_or_else(|| ServiceError::invalid("shape", "needs a mesh, a mesh_file or a scan"))?;
            let input = request_shape(&shape)?;
            let params = convert::site_params(&site);
            let max_faces = params.search.max_faces as usize;
            let samples = mesh_samples.unwrap_or(params.search.mesh_samples) as usize;
            let (source, model) = match input {
                StoneInput::Mesh(mesh) => (
                    pb::StoneSource::Mesh,
                    compute::on_pool(&self.pool, move || crate::stone::from_mesh(&mesh, density, max_faces)).await?.map_err(stone_error)?,
                ),
                StoneInput::Scan(scan) => (
                    pb::StoneSource::Scan,
                    compute::on_pool(&self.pool, move || crate::stone::from_scan(&scan, density, samples, max_faces, seed)).await?.map_err(stone_error)?,
                ),
            };
            let stone = stone_to_pb(&site_id, &name, density, source, &model);
            let stone = self.store.insert_stone(stone).await?;
            tracing::info!(stone_id = %stone.id, mass = stone.mass, "stone registered");
            Ok(stone)
        }
        .await)
    }

    async fn get_stone(&self, request: Request<pb::GetStoneRequest>) -> Reply<pb::Stone> {
        let pb::GetStoneRequest { stone_id, summary_only } = request.into_inner();
        ok(async {
            validate::id("stone_id", &stone_id)?;
            let s = self.store.get_stone(&stone_id).await?;
            Ok(if summary_only { strip_meshes(s) } else { s })
        }
        .await)
    }

    async fn list_stones(&self, request: Request<pb::ListStonesRequest>) -> Reply<pb::ListStonesResponse> {
        let pb::ListStonesRequest { site_id, page_size, page_token, unplaced_only, include_meshes } = request.into_inner();
        ok(async {
            validate::id("site_id", &site_id)?;
            let n = validate::page_size("page_size", page_size)?;
            if page_token.len() > crate::limits::MAX_ID_BYTES {
                return Err(ServiceError::invalid("page_token", "is not a token this server issued"));
            }
            let (mut stones, next_page_token) = page(self.store.list_stones(&site_id, &page_token, n + 1, unplaced_only).await?, n, |s| s.id.clone());
            if !include_meshes {
                stones = stones.into_iter().map(strip_meshes).collect();
            }
            Ok(pb::ListStonesResponse { stones, next_page_token })
        }
        .await)
    }

    #[tracing::instrument(skip_all, fields(site_id = %request.get_ref().site_id))]
    async fn get_mars_gap(&self, request: Request<pb::GetMarsGapRequest>) -> Reply<pb::MarsGap> {
        let pb::GetMarsGapRequest { site_id, structure_version, overrides } = request.into_inner();
        ok(async {
            let st = planning::SiteState::load(&self.store, &site_id, structure_version, overrides.as_ref()).await?;
            let g = planning::gap(&self.store, &self.pool, &st).await?;
            tracing::info!(version = st.version, gap_cm3 = g.selection.gap_volume * 1e6, ms = g.elapsed_ms, "MARS gap");
            Ok(planning::gap_to_pb(&st, &g))
        }
        .await)
    }

    #[tracing::instrument(skip_all, fields(site_id = %request.get_ref().site_id))]
    async fn check_navigability(&self, request: Request<pb::CheckNavigabilityRequest>) -> Reply<pb::Navigability> {
        let pb::CheckNavigabilityRequest { site_id, structure_version, from } = request.into_inner();
        ok(async {
            let st = planning::SiteState::load(&self.store, &site_id, structure_version, None).await?;
            let start = match &from {
                Some(p) => validate::pose2d_on_map("from", p, &st.map)?,
                None => st.start,
            };
            let (map, robot, targets) = (st.map.clone(), st.robot.clone(), st.targets.clone());
            let t0 = std::time::Instant::now();
            let r = compute::on_pool(&self.pool, move || crate::nav::find_path(&map, &robot, start, &targets, &crate::nav::NavOptions::default())).await?;
            let elapsed_ms = t0.elapsed().as_secs_f64() * 1e3;
            tracing::info!(version = st.version, reachable = r.reachable, ms = elapsed_ms, "navigability");
            Ok(pb::Navigability {
                site_id: st.site.id.clone(),
                structure_version: st.version,
                reachable: r.reachable,
                path: Some(pb::Path { poses: r.path.iter().map(convert::pose2d_to_pb).collect(), length: r.length }),
                reason: r.reason,
                highest_step: r.highest_step,
                blocked_at: Some(pb::Vec2 { x: r.blocked_at.0, y: r.blocked_at.1 }),
                navigable_poses: r.navigable_poses as u32,
                lattice_poses: r.lattice_poses as u32,
                elapsed_ms,
                headings: r.headings as u32,
            })
        }
        .await)
    }

    #[tracing::instrument(skip_all, fields(site_id = %request.get_ref().site_id))]
    async fn plan_deposition(&self, request: Request<pb::PlanDepositionRequest>) -> Reply<pb::DepositionPlan> {
        let deadline = deposition::deadline(request.metadata(), std::time::Instant::now());
        let r = deposition::plan_deposition(&self.store, &self.pool, request.into_inner(), deadline).await;
        match &r {
            Ok(p) => tracing::info!(plan_id = %p.id, stone_id = %p.stone_id, poses = p.poses.len(), ms = p.timings.map(|t| t.total_ms).unwrap_or_default(), "plan"),
            Err(e) => tracing::info!(error = %e, "plan failed"),
        }
        ok(r)
    }

    async fn get_plan(&self, request: Request<pb::GetPlanRequest>) -> Reply<pb::DepositionPlan> {
        let pb::GetPlanRequest { plan_id } = request.into_inner();
        ok(async {
            validate::id("plan_id", &plan_id)?;
            Ok(self.store.get_plan(&plan_id).await?)
        }
        .await)
    }

    #[tracing::instrument(skip_all, fields(site_id = %request.get_ref().site_id))]
    async fn report_placement(&self, request: Request<pb::ReportPlacementRequest>) -> Reply<pb::PlacementReport> {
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
        } = request.into_inner();
        ok(async {
            let site = self.load_site(&site_id).await?;
            validate::id("stone_id", &stone_id)?;
            if !plan_id.is_empty() {
                validate::id("plan_id", &plan_id)?;
            }
            if request_id.len() > crate::limits::MAX_ID_BYTES {
                return Err(ServiceError::invalid("request_id", format!("is {} bytes; at most {}", request_id.len(), crate::limits::MAX_ID_BYTES)));
            }
            let outcome = match pb::PlacementOutcome::try_from(outcome) {
                Ok(pb::PlacementOutcome::Unspecified) | Err(_) => {
                    return Err(ServiceError::invalid("outcome", "must be PLACED, FAILED_PICKUP or FAILED_DEPOSITION"));
                }
                Ok(o) => o,
            };
            let intended_pb = validate::required("intended", intended.as_ref())?;
            let (ip, iq) = validate::pose("intended", intended_pb)?;
            let (position_deviation, rotation_deviation) = match &observed {
                Some(o) => {
                    let (op, oq) = validate::pose("observed", o)?;
                    (Some((op - ip).norm()), Some(iq.angle_to(&oq)))
                }
                None => (None, None),
            };
            if let Some(hm) = &structure {
                let map = validate::height_map("structure", hm)?;
                validate::same_grid("structure", &map, &site)?;
            }
            let report = pb::PlacementReport {
                id: String::new(),
                site_id: site_id.clone(),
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
                sequence: 0,
            };
            let r = self.store.report_placement(report, structure.as_ref(), expected_structure_version).await?;
            tracing::info!(placement_id = %r.id, sequence = r.sequence, version = r.structure_version, "placement reported");
            Ok(r)
        }
        .await)
    }

    async fn list_placements(&self, request: Request<pb::ListPlacementsRequest>) -> Reply<pb::ListPlacementsResponse> {
        let pb::ListPlacementsRequest { site_id, page_size, page_token } = request.into_inner();
        ok(async {
            validate::id("site_id", &site_id)?;
            let n = validate::page_size("page_size", page_size)?;
            let after = if page_token.is_empty() {
                0
            } else {
                page_token.parse::<u64>().map_err(|_| ServiceError::invalid("page_token", "is not a token this server issued"))?
            };
            let (placements, next_page_token) = page(self.store.list_placements(&site_id, after, n + 1).await?, n, |p| p.sequence.to_string());
            Ok(pb::ListPlacementsResponse { placements, next_page_token })
        }
        .await)
    }
}
