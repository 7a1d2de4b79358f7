//! The `cairn.v1.Planner` gRPC service. A handler converts its request
//! ([`request`], `TryFrom` with every field destructured and validated),
//! calls the store or the planner core (on the planner pool, [`compute`]),
//! and converts the answer back ([`convert`]); errors become a status in
//! one place ([`crate::error`]).
//!
//! - [`request`]: the validated requests.
//! - [`validate`]: field checks, each error naming its field path.
//! - [`params`]: `cairn.v1.Parameters` from the one parameter schema.
//! - [`state`]: a site's stored state as the core's `SiteState`, and the
//!   plan's candidate stones.
//! - [`convert`]: the core's answers as messages.
//! - [`cancel`]: a request's deadline and cancellation token.
//! - [`compute`]: CPU work on the planner pool.
//! - [`admission`]: the fair, bounded queue in front of the pool.

pub mod admission;
pub mod cancel;
pub mod compute;
pub mod convert;
pub mod params;
pub mod request;
pub mod state;
pub mod validate;
#[cfg(test)]
mod fuzz;

use crate::error::ServiceError;
use crate::store::Store;
use cairn_core::{nav, planner, stone};
use cairn_proto::v1 as pb;
use cairn_proto::v1::planner_server::Planner;
use request::{CheckNavigability, CreateSite, Page, PlanDeposition, RegisterStone, ReportPlacement, SiteView, StoneInput, UpdateStructure};
use std::sync::Arc;
use std::time::Instant;
use tonic::{Request, Response, Status};

type Reply<T> = Result<Response<T>, Status>;

/// The planner service: shared state behind every RPC.
#[derive(Clone)]
pub struct PlannerService {
    store: Arc<Store>,
    pool: Arc<rayon::ThreadPool>,
    admission: Arc<admission::Admission>,
    /// `--max-plan-steps`: the worst-case physics steps one plan may
    /// simulate; `None`: no limit.
    max_plan_steps: Option<u64>,
}

impl std::fmt::Debug for PlannerService {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlannerService").field("planner_threads", &self.pool.current_num_threads()).finish()
    }
}

impl PlannerService {
    /// A service over an open store, running CPU work on `pool` as
    /// `admission` lets it.
    pub fn new(store: Arc<Store>, pool: Arc<rayon::ThreadPool>, admission: Arc<admission::Admission>) -> Self {
        Self { store, pool, admission, max_plan_steps: None }
    }

    /// Plans whose worst case ([`planner::work_bound`]) exceeds `max`
    /// physics steps are refused with RESOURCE_EXHAUSTED before any
    /// search; 0 means no limit.
    pub fn with_max_plan_steps(mut self, max: u64) -> Self {
        self.max_plan_steps = (max > 0).then_some(max);
        self
    }

    /// Waits for the request's turn on the planner pool ([`admission`]).
    async fn admit(&self, who: &Caller) -> Result<admission::Permit, ServiceError> {
        self.admission.admit(&who.client, who.deadline).await
    }

    /// The site, after checking the id.
    async fn load_site(&self, site_id: &str) -> Result<pb::Site, ServiceError> {
        validate::id("site_id", site_id)?;
        Ok(self.store.get_site(site_id).await?)
    }
}

/// Who sent a request and when it must be answered.
struct Caller {
    /// The key of admission's fair queue ([`admission::client_of`]).
    client: String,
    /// Recorded as `created_by` on what the request writes
    /// ([`admission::writer_of`]).
    by: String,
    deadline: Option<Instant>,
}

fn caller<T>(request: &Request<T>) -> Caller {
    Caller {
        client: admission::client_of(request),
        by: admission::writer_of(request),
        deadline: cancel::deadline(request.metadata(), Instant::now()),
    }
}

fn ok<T>(r: Result<T, ServiceError>) -> Reply<T> {
    r.map(Response::new).map_err(Status::from)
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
        let who = caller(&request);
        ok(async {
            let CreateSite { site, height_map } = request.into_inner().try_into()?;
            let site = self.store.create_site(site, &height_map, &who.by).await?;
            tracing::info!(site_id = %site.id, nx = site.nx, ny = site.ny, by = %who.by, "site created");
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
            let Page { size, token } = Page::of_ids(page_size, page_token, "site")?;
            let (sites, next_page_token) = page(self.store.list_sites(&token, size + 1).await?, size, |s| s.id.clone());
            Ok(pb::ListSitesResponse { sites, next_page_token })
        }
        .await)
    }

    #[tracing::instrument(skip_all, fields(site_id = %request.get_ref().site_id))]
    async fn delete_site(&self, request: Request<pb::DeleteSiteRequest>) -> Reply<pb::DeleteSiteResponse> {
        let who = caller(&request);
        let pb::DeleteSiteRequest { site_id } = request.into_inner();
        ok(async {
            validate::id("site_id", &site_id)?;
            self.store.delete_site(&site_id).await?;
            tracing::info!(by = %who.by, "site deleted");
            Ok(pb::DeleteSiteResponse {})
        }
        .await)
    }

    #[tracing::instrument(skip_all, fields(site_id = %request.get_ref().site_id))]
    async fn update_structure(&self, request: Request<pb::UpdateStructureRequest>) -> Reply<pb::Structure> {
        let who = caller(&request);
        ok(async {
            let UpdateStructure { site_id, height_map: (hm, map), cause, expected_version } = request.into_inner().try_into()?;
            let site = self.load_site(&site_id).await?;
            validate::same_grid("height_map", &map, &site)?;
            let s = self.store.add_structure(&site_id, &hm, cause, expected_version, &who.by).await?;
            tracing::info!(version = s.version, by = %who.by, "structure updated");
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
        let who = caller(&request);
        ok(async {
            let RegisterStone { site_id, name, density, seed, mesh_samples, input } = request.into_inner().try_into()?;
            let site = self.load_site(&site_id).await?;
            let p = params::site_params(&site).search;
            let (max_faces, samples) = (p.max_faces as usize, mesh_samples.unwrap_or(p.mesh_samples) as usize);
            let permit = self.admit(&who).await?;
            let (source, model) = match input {
                StoneInput::Mesh(mesh, repairs) => {
                    let model = compute::on_pool(&self.pool, move || stone::from_mesh(&mesh, density, max_faces)).await?;
                    (pb::StoneSource::Mesh, model.map(|mut m| {
                        m.notes.splice(0..0, repairs.into_iter().map(|r| format!("mesh repaired: {r}")));
                        m
                    }))
                }
                StoneInput::Scan(scan) => {
                    (pb::StoneSource::Scan, compute::on_pool(&self.pool, move || stone::from_scan(&scan, density, samples, max_faces, seed)).await?)
                }
            };
            drop(permit);
            let stone = self.store.insert_stone(convert::stone_to_pb(&site_id, &name, density, source, &model?), &who.by).await?;
            tracing::info!(stone_id = %stone.id, mass = stone.mass, by = %who.by, "stone registered");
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
            let Page { size, token } = Page::of_ids(page_size, page_token, "stone")?;
            let (mut stones, next_page_token) = page(self.store.list_stones(&site_id, &token, size + 1, unplaced_only).await?, size, |s| s.id.clone());
            if !include_meshes {
                stones = stones.into_iter().map(strip_meshes).collect();
            }
            Ok(pb::ListStonesResponse { stones, next_page_token })
        }
        .await)
    }

    #[tracing::instrument(skip_all, fields(site_id = %request.get_ref().site_id))]
    async fn get_mars_gap(&self, request: Request<pb::GetMarsGapRequest>) -> Reply<pb::MarsGap> {
        let who = caller(&request);
        ok(async {
            let view = SiteView::try_from(request.into_inner())?;
            let st = Arc::new(state::load(&self.store, &view).await?);
            let st2 = st.clone();
            let permit = self.admit(&who).await?;
            let g = compute::on_pool(&self.pool, move || planner::gap(&st2)).await??;
            drop(permit);
            tracing::info!(version = st.version, gap_cm3 = g.selection.gap_volume * 1e6, ms = g.elapsed_ms, "MARS gap");
            Ok(convert::gap_to_pb(&st, &g))
        }
        .await)
    }

    #[tracing::instrument(skip_all, fields(site_id = %request.get_ref().site_id))]
    async fn check_navigability(&self, request: Request<pb::CheckNavigabilityRequest>) -> Reply<pb::Navigability> {
        let who = caller(&request);
        ok(async {
            let CheckNavigability { view, from } = request.into_inner().try_into()?;
            let st = Arc::new(state::load(&self.store, &view).await?);
            let start = match &from {
                Some(p) => validate::pose2d_on_map("from", p, &st.map)?,
                None => st.start,
            };
            let permit = self.admit(&who).await?;
            let (st2, t0) = (st.clone(), Instant::now());
            let r = compute::on_pool(&self.pool, move || nav::find_path(&st2.map, &st2.robot, start, &st2.targets, &st2.nav_options())).await?;
            drop(permit);
            let elapsed_ms = t0.elapsed().as_secs_f64() * 1e3;
            tracing::info!(version = st.version, reachable = r.reachable, ms = elapsed_ms, "navigability");
            Ok(convert::navigability_to_pb(&st, &r, elapsed_ms))
        }
        .await)
    }

    #[tracing::instrument(skip_all, fields(site_id = %request.get_ref().site_id))]
    async fn plan_deposition(&self, request: Request<pb::PlanDepositionRequest>) -> Reply<pb::DepositionPlan> {
        let token = cancel::token(request.metadata());
        let _guard = cancel::CancelOnDrop(token.clone());
        let who = caller(&request);
        let message = request.into_inner();
        let r = async {
            let req = PlanDeposition::try_from(message.clone())?;
            let mut st = state::load(&self.store, &req.view).await?;
            state::expect_version(&st, req.expected_structure_version)?;
            let learned_from = state::learn_noise(&self.store, &mut st).await?;
            state::known_stones(&self.store, &mut st).await?;
            let robot_pose = req.robot_pose.as_ref().map(|p| validate::pose2d_on_map("robot_pose", p, &st.map)).transpose()?;
            let stones = state::stone_candidates(&self.store, &st, &req.stone_ids).await?;
            let dreq = planner::DepositionRequest { stones, seed: req.seed, max_results: req.max_results as usize, robot_pose, max_steps: self.max_plan_steps };
            let (st, pool, job_token) = (Arc::new(st), self.pool.clone(), token.clone());
            let st2 = st.clone();
            let permit = self.admit(&who).await?;
            let _running = crate::metrics::PlansRunning::start();
            let plan = compute::on_pool(&self.pool, move || planner::plan_deposition(&st2, &dreq, &pool, &job_token)).await??;
            drop(permit);
            crate::metrics::plan_work(&plan);
            // A plan whose client has gone is not stored.
            token.check()?;
            let plan = pb::DepositionPlan { noise_learned_from: learned_from, ..convert::plan_to_pb(&st, &plan, req.seed, req.include_candidates) };
            Ok(self.store.insert_plan(plan, &message, &who.by).await?)
        }
        .await;
        match &r {
            Ok(p) => tracing::info!(plan_id = %p.id, stone_id = %p.stone_id, by = %p.created_by, poses = p.poses.len(), ms = p.timings.map(|t| t.total_ms).unwrap_or_default(), "plan"),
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
        let who = caller(&request);
        ok(async {
            let ReportPlacement { report, structure, expected_structure_version } = request.into_inner().try_into()?;
            let site = self.load_site(&report.site_id).await?;
            if let Some((_, map)) = &structure {
                validate::same_grid("structure", map, &site)?;
            }
            let r = self.store.report_placement(report, structure.as_ref().map(|(hm, _)| hm), expected_structure_version, &who.by).await?;
            tracing::info!(placement_id = %r.id, sequence = r.sequence, version = r.structure_version, by = %who.by, "placement reported");
            Ok(r)
        }
        .await)
    }

    async fn list_placements(&self, request: Request<pb::ListPlacementsRequest>) -> Reply<pb::ListPlacementsResponse> {
        let pb::ListPlacementsRequest { site_id, page_size, page_token } = request.into_inner();
        ok(async {
            validate::id("site_id", &site_id)?;
            let (size, after) = Page::of_sequences(page_size, &page_token)?;
            let (placements, next_page_token) = page(self.store.list_placements(&site_id, after, size + 1).await?, size, |p| p.sequence.to_string());
            Ok(pb::ListPlacementsResponse { placements, next_page_token })
        }
        .await)
    }

    async fn estimate_placement_noise(&self, request: Request<pb::EstimatePlacementNoiseRequest>) -> Reply<pb::PlacementNoiseEstimate> {
        let pb::EstimatePlacementNoiseRequest { site_id } = request.into_inner();
        ok(async {
            let site = self.load_site(&site_id).await?;
            let (reports, deviations) = state::placement_deviations(&self.store, &site_id, None).await?;
            let noise = params::site_params(&site).noise;
            Ok(convert::noise_estimate_to_pb(&site_id, reports, &deviations, &noise))
        }
        .await)
    }
}
