//! PlanDeposition: the site state and MARS gap, then Valid Pose Search and
//! hierarchical filtering for each candidate stone in turn, on the planner
//! pool, cancellable; the plan is stored and returned.

use super::planning::{self, SiteState};
use super::{compute, convert, validate};
use crate::error::ServiceError;
use crate::geom::TriMesh;
use crate::model::Pose2D;
use crate::nav::PoseChecker;
use crate::search::{self, CancelToken, Cancelled, PlanInput, StoneShapes};
use crate::store::Store;
use cairn_proto::v1 as pb;
use nalgebra::Matrix3;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Most stone candidates in one request.
pub const MAX_STONE_CANDIDATES: usize = 32;
/// Most candidates (sample points x pose inits x mesh samples) one stone's
/// search may simulate; more is RESOURCE_EXHAUSTED.
pub const MAX_CANDIDATES: usize = 200_000;
/// Most terrain sample grid points scanned (map area / stride^2).
pub const MAX_SAMPLE_GRID: f64 = 4.0e6;
/// Most poses returned.
pub const MAX_RESULTS: u32 = 100;

/// Fires the token when dropped: tonic drops a handler's future when the
/// client cancels or its deadline passes, and the planner jobs stop.
struct CancelOnDrop(CancelToken);

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        self.0.cancel();
    }
}

/// The request's deadline from its `grpc-timeout` header. tonic enforces
/// that header itself and answers CANCELLED ("Timeout expired"), so the
/// planner stops a little earlier — by a quarter of the budget, at most
/// 50 ms — and answers DEADLINE_EXCEEDED, as gRPC means it.
pub fn deadline(metadata: &tonic::metadata::MetadataMap, start: Instant) -> Option<Instant> {
    let v = metadata.get("grpc-timeout")?.to_str().ok()?;
    let (num, unit) = v.split_at(v.len().checked_sub(1)?);
    let n: u64 = num.parse().ok()?;
    let budget = match unit {
        "H" => Duration::from_secs(n.saturating_mul(3600)),
        "M" => Duration::from_secs(n.saturating_mul(60)),
        "S" => Duration::from_secs(n),
        "m" => Duration::from_millis(n),
        "u" => Duration::from_micros(n),
        "n" => Duration::from_nanos(n),
        _ => return None,
    };
    let margin = (budget / 4).min(Duration::from_millis(50));
    Some(start + budget - margin)
}

fn stone_shapes(stone: &pb::Stone) -> Result<StoneShapes, ServiceError> {
    let samples: Vec<TriMesh> = stone.samples.iter().map(|m| TriMesh::from_flat(&m.vertices, &m.triangles)).filter(|m| !m.triangles.is_empty()).collect();
    if samples.is_empty() || stone.inertia.len() != 9 {
        return Err(ServiceError::Internal(format!("stored stone '{}' has no mesh samples or no inertia", stone.id)));
    }
    Ok(StoneShapes { samples, mass: stone.mass, inertia: Matrix3::from_row_slice(&stone.inertia) })
}

fn pose_to_pb(p: &search::RankedPose) -> pb::RankedPose {
    let v = &p.pose;
    let q = v.rotation.into_inner();
    pb::RankedPose {
        rank: p.rank,
        pose: Some(pb::Pose {
            position: Some(pb::Vec3 { x: v.position.x, y: v.position.y, z: v.position.z }),
            orientation: Some(pb::Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }),
        }),
        score: p.score,
        success_probability: p.success_probability,
        mean_error: Some(pb::Vec3 { x: p.mean_error.x, y: p.mean_error.y, z: p.mean_error.z }),
        mars_clearance: v.mars_clearance,
        distance_to_target: v.distance_to_target,
        distance_to_centerline: v.distance_to_centerline,
        robot_pose: v.robot_pose.as_ref().map(convert::pose2d_to_pb),
        sample_point: Some(pb::Vec2 { x: v.sample_point.0, y: v.sample_point.1 }),
        init_index: v.init_index,
        mesh_sample: v.mesh_sample,
        mean_rotation_error: p.mean_rotation_error,
    }
}

fn search_counts_to_pb(c: &search::SearchCounts) -> pb::SearchCounts {
    let search::SearchCounts {
        sample_points,
        candidates,
        settled,
        valid,
        rejected_above_mars,
        rejected_outside_corridor,
        rejected_off_map,
        rejected_unsettled,
        rejected_fell_through,
        rejected_no_contact,
        physics_steps,
    } = *c;
    pb::SearchCounts {
        sample_points,
        candidates,
        settled,
        valid,
        rejected_above_mars,
        rejected_outside_corridor,
        rejected_off_map,
        rejected_unsettled,
        rejected_fell_through,
        rejected_no_contact,
        physics_steps,
    }
}

fn filter_counts_to_pb(c: &search::FilterCounts) -> pb::FilterCounts {
    let search::FilterCounts { input, after_kinematics, after_distance, after_functionality, after_mars, after_dynamics, dyn_simulations } = *c;
    pb::FilterCounts { input, after_kinematics, after_distance, after_functionality, after_mars, after_dynamics, dyn_simulations }
}

fn timings_to_pb(t: &search::PhaseTimings, mars_ms: f64) -> pb::PhaseTimings {
    let search::PhaseTimings { mars_ms: _, search_ms, kinematics_ms, distance_ms, functionality_ms, mars_filter_ms, dynamics_ms, total_ms } = *t;
    pb::PhaseTimings { mars_ms, search_ms, kinematics_ms, distance_ms, functionality_ms, mars_filter_ms, dynamics_ms, total_ms: total_ms + mars_ms }
}

fn cancelled(c: Cancelled) -> ServiceError {
    match c {
        Cancelled::Cancelled => ServiceError::Cancelled,
        Cancelled::DeadlineExceeded => ServiceError::DeadlineExceeded,
    }
}

/// Plans a deposition for the request; see the module docs.
pub async fn plan_deposition(
    store: &Store,
    pool: &Arc<rayon::ThreadPool>,
    request: pb::PlanDepositionRequest,
    deadline: Option<Instant>,
) -> Result<pb::DepositionPlan, ServiceError> {
    let t0 = Instant::now();
    let token = match deadline {
        Some(d) => CancelToken::with_deadline(d),
        None => CancelToken::new(),
    };
    let _guard = CancelOnDrop(token.clone());
    let pb::PlanDepositionRequest { site_id, stone_ids, overrides, seed, max_results, expected_structure_version } = &request;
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
    let max_results = match *max_results {
        0 => 10,
        n => validate::count("max_results", n, 1, MAX_RESULTS)?,
    };
    let st = SiteState::load(store, site_id, None, overrides.as_ref()).await?;
    if let Some(e) = expected_structure_version
        && *e != st.version
    {
        return Err(ServiceError::FailedPrecondition(format!("structure version {e} is stale: the latest version is {}", st.version)));
    }
    let mut stones = Vec::with_capacity(stone_ids.len());
    for (i, id) in stone_ids.iter().enumerate() {
        let s = store.get_stone(id).await?;
        if s.site_id != st.site.id {
            return Err(ServiceError::NotFound(format!("stone '{id}' in site '{}' (stone_ids[{i}])", st.site.id)));
        }
        if s.placed {
            return Err(ServiceError::FailedPrecondition(format!("stone '{id}' (stone_ids[{i}]) is already placed")));
        }
        stones.push(s);
    }

    // Bound the work before starting it.
    let sp = &st.params.search;
    let (x0, y0, x1, y1) = st.map.bounds();
    let grid = ((x1 - x0) / sp.point_stride) * ((y1 - y0) / sp.point_stride);
    if grid > MAX_SAMPLE_GRID {
        return Err(ServiceError::ResourceExhausted(format!(
            "parameters.search.point_stride {} m over this {:.2} x {:.2} m map scans {grid:.0} grid points; the limit is {MAX_SAMPLE_GRID}",
            sp.point_stride,
            x1 - x0,
            y1 - y0
        )));
    }

    let g = planning::gap(store, pool, &st).await?;
    let mars_ms = g.elapsed_ms;
    // Stones go in the corridor, but never under the robot's start nor on
    // the target area: the ramp leads to the target, and a stone on it
    // would raise the goal itself.
    let mut search_corridor = search::vps::clear_of_start(&g.selection.corridor.mask, &st.map, &st.robot, &st.start, search::vps::START_CLEARANCE);
    for &k in &st.targets {
        search_corridor[k] = false;
    }
    let search_corridor = Arc::new(search_corridor);
    let points = search::vps::sample_points(&st.map, &g.selection.u, &search_corridor, sp.point_stride, st.params.mars.gap_tolerance).len();
    let candidates = points * sp.pose_inits as usize * sp.mesh_samples as usize;
    if candidates > MAX_CANDIDATES {
        return Err(ServiceError::ResourceExhausted(format!(
            "{points} sample points x {} pose inits x {} mesh samples = {candidates} candidates; the limit is {MAX_CANDIDATES} (raise parameters.search.point_stride)",
            sp.pose_inits, sp.mesh_samples
        )));
    }
    let threads = st.params.search.threads as usize;
    let run_pool = if threads == 0 || threads == pool.current_num_threads() {
        pool.clone()
    } else {
        Arc::new(search::planner_pool(threads).map_err(|e| ServiceError::Internal(format!("planner pool: {e}")))?)
    };

    let st = Arc::new(st);
    let sel = Arc::new(g.selection.clone());
    let mut attempts = Vec::new();
    let mut chosen: Option<(String, search::PlanOutput)> = None;
    let mut last: Option<search::PlanOutput> = None;
    for stone in &stones {
        token.check().map_err(cancelled)?;
        if stone.mass > st.robot.arm.max_payload {
            attempts.push(pb::StoneAttempt {
                stone_id: stone.id.clone(),
                search: None,
                filter: None,
                outcome: format!("{:.0} g is over the arm's {:.0} g payload", stone.mass * 1e3, st.robot.arm.max_payload * 1e3),
            });
            continue;
        }
        let shapes = stone_shapes(stone)?;
        let (st2, sel2, pool2, token2, corridor2) = (st.clone(), sel.clone(), run_pool.clone(), token.clone(), search_corridor.clone());
        let (seed, max_results) = (*seed, max_results as usize);
        let out = compute::on_pool(pool, move || {
            let checker = PoseChecker::new(&st2.robot, st2.map.cell);
            let map = st2.map.clone();
            let stand_ok = move |p: &Pose2D| checker.check(&map, p).navigable;
            let input = PlanInput {
                h: &st2.map,
                u: &sel2.u,
                corridor: &corridor2,
                centerline: &sel2.corridor.centerline,
                target: sel2.target,
                stone: &shapes,
                robot: &st2.robot,
                stand_ok: &stand_ok,
                params: &st2.params,
                seed,
                max_results,
            };
            search::plan(&input, &pool2, &token2)
        })
        .await?
        .map_err(cancelled)?;
        let found = !out.poses.is_empty();
        attempts.push(pb::StoneAttempt {
            stone_id: stone.id.clone(),
            search: Some(search_counts_to_pb(&out.search)),
            filter: Some(filter_counts_to_pb(&out.filter)),
            outcome: if found { String::new() } else { "no valid deposition pose".into() },
        });
        if found {
            chosen = Some((stone.id.clone(), out));
            break;
        }
        last = Some(out);
    }
    let (stone_id, out) = match chosen {
        Some((id, out)) => (id, Some(out)),
        None => (String::new(), last),
    };
    let mut timings = out.as_ref().map(|o| timings_to_pb(&o.timings, mars_ms)).unwrap_or_default();
    timings.mars_ms = mars_ms;
    timings.total_ms = t0.elapsed().as_secs_f64() * 1e3;
    let plan = pb::DepositionPlan {
        id: String::new(),
        site_id: st.site.id.clone(),
        structure_version: st.version,
        stone_id,
        poses: out.as_ref().map(|o| o.poses.iter().map(pose_to_pb).collect()).unwrap_or_default(),
        search: out.as_ref().map(|o| search_counts_to_pb(&o.search)),
        filter: out.as_ref().map(|o| filter_counts_to_pb(&o.filter)),
        timings: Some(timings),
        seed: *seed,
        parameters: Some(convert::params_to_pb(&st.params)),
        attempts,
        target: Some(pb::Vec2 { x: sel.target.0, y: sel.target.1 }),
        gap_volume: sel.gap_volume,
        created_at_unix_ms: 0,
        threads: run_pool.current_num_threads() as u32,
    };
    // A plan whose client has gone is not stored.
    token.check().map_err(cancelled)?;
    Ok(store.insert_plan(plan, &request).await?)
}
