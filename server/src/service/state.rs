//! What the planning RPCs read from the store, resolved into the core's
//! domain types: a site at a structure version ([`SiteState`]) and the
//! candidate stones of a plan. Stored data validated when it was written,
//! so a stored value that no longer validates is an internal error.

use super::request::SiteView;
use super::{params, validate};
use crate::error::ServiceError;
use crate::store::Store;
use cairn_core::filter::learn::{self, Deviation};
use cairn_core::geom::TriMesh;
use cairn_core::model::Pose2D;
use cairn_core::planner::{SiteState, StoneCandidate};
use cairn_core::search::StoneShapes;
use cairn_proto::v1 as pb;
use cairn_core::geom::HeightMap;
use cairn_core::stone::CollisionKind;
use cairn_core::search::placed::KnownStone;
use nalgebra::{Isometry3, Matrix3, Translation3};
use std::collections::HashMap;
use std::sync::Arc;

/// The site of `view` at its structure version (default the latest), with
/// the view's overrides over the site's parameters.
pub async fn load(store: &Store, view: &SiteView) -> Result<SiteState, ServiceError> {
    let site = store.get_site(&view.site_id).await?;
    let structure = store.get_structure(&view.site_id, view.version).await?;
    let stones_mean_volume = store.mean_stone_volume(&view.site_id).await?;
    let map = stored_map(&structure)?;
    let (_, robot) = validate::robot("robot", site.robot.as_ref()).map_err(|e| ServiceError::stored("robot", e))?;
    let start = Pose2D::from(site.start.as_ref().unwrap_or(&pb::Pose2D::default()));
    let targets = validate::target_cells("target", site.target.as_ref(), &map).map_err(|e| ServiceError::stored("target", e))?;
    let base = params::site_params(&site);
    let params = match &view.overrides {
        Some(o) => params::apply_overrides(&base, o),
        None => base,
    };
    Ok(SiteState { site_id: site.id, version: structure.version, map, robot, start, targets, params, stones_mean_volume, known_stones: Vec::new() })
}

/// The stored stones `ids` of the site as plan candidates, in order: each
/// must belong to the site and not be placed yet.
pub async fn stone_candidates(store: &Store, st: &SiteState, ids: &[String]) -> Result<Vec<StoneCandidate>, ServiceError> {
    let mut out = Vec::with_capacity(ids.len());
    for (i, id) in ids.iter().enumerate() {
        let s = store.get_stone(id).await?;
        if s.site_id != st.site_id {
            return Err(ServiceError::NotFound(format!("stone '{id}' in site '{}' (stone_ids[{i}])", st.site_id)));
        }
        if s.placed {
            return Err(ServiceError::FailedPrecondition(format!("stone '{id}' (stone_ids[{i}]) is already placed")));
        }
        out.push(StoneCandidate { id: s.id.clone(), shapes: stone_shapes(&s)? });
    }
    Ok(out)
}

/// A stored stone as the planner simulates it.
fn stone_shapes(stone: &pb::Stone) -> Result<StoneShapes, ServiceError> {
    let samples: Vec<TriMesh> = stone.samples.iter().map(|m| TriMesh::from_flat(&m.vertices, &m.triangles)).filter(|m| !m.triangles.is_empty()).collect();
    if samples.is_empty() || stone.inertia.len() != 9 {
        return Err(ServiceError::Internal(format!("stored stone '{}' has no mesh samples or no inertia", stone.id)));
    }
    Ok(StoneShapes { samples, mass: stone.mass, inertia: Matrix3::from_row_slice(&stone.inertia), collision: collision_kind(stone.collision()) })
}

/// How the planner simulates a stored stone's samples; a stone stored
/// before the kind was recorded is simulated as its hull.
fn collision_kind(kind: pb::CollisionKind) -> CollisionKind {
    match kind {
        pb::CollisionKind::ConvexDecomposition => CollisionKind::ConvexDecomposition,
        pb::CollisionKind::ConvexHull | pb::CollisionKind::Unspecified => CollisionKind::ConvexHull,
    }
}

/// FAILED_PRECONDITION unless the site is at `expected` (when given).
pub fn expect_version(st: &SiteState, expected: Option<u64>) -> Result<(), ServiceError> {
    match expected {
        Some(e) if e != st.version => {
            Err(ServiceError::FailedPrecondition(format!("structure version {e} is stale: the latest version is {}", st.version)))
        }
        _ => Ok(()),
    }
}

/// Placement reports read per store call when learning the noise.
const REPORT_PAGE: u32 = 1000;

/// A site's placement reports up to structure version `version` (all when
/// `None`), in order, read page by page.
async fn placements_up_to(store: &Store, site_id: &str, version: Option<u64>) -> Result<Vec<pb::PlacementReport>, ServiceError> {
    let (mut out, mut after) = (Vec::new(), 0u64);
    loop {
        let page = store.list_placements(site_id, after, REPORT_PAGE).await?;
        let next = match page.last() {
            Some(last) if page.len() == REPORT_PAGE as usize => Some(last.sequence),
            _ => None,
        };
        out.extend(page.into_iter().filter(|r| version.is_none_or(|v| r.structure_version <= v)));
        match next {
            Some(n) => after = n,
            None => return Ok(out),
        }
    }
}

/// A site's placement reports up to structure version `version` (all when
/// `None`): how many there are, and the deviation of each observed rest
/// pose from its intended one, in order.
pub async fn placement_deviations(store: &Store, site_id: &str, version: Option<u64>) -> Result<(u32, Vec<Deviation>), ServiceError> {
    let reports = placements_up_to(store, site_id, version).await?;
    let mut out = Vec::new();
    for r in &reports {
        if let (Some(i), Some(o)) = (&r.intended, &r.observed) {
            out.push(Deviation::between(&stored_pose("placement.intended", i)?, &stored_pose("placement.observed", o)?));
        }
    }
    Ok((reports.len() as u32, out))
}

/// A stored structure's height map; one that no longer validates is
/// INTERNAL.
fn stored_map(structure: &pb::Structure) -> Result<HeightMap, ServiceError> {
    validate::height_map("structure.height_map", structure.height_map.as_ref().unwrap_or(&pb::HeightMap::default()))
        .map_err(|e| ServiceError::stored("structure", e))
}

/// Structure `version` of the site: the placement that produced it (empty
/// when none did) and its height map, read once per version into `cache`.
async fn cached_structure(
    store: &Store,
    site_id: &str,
    version: u64,
    cache: &mut HashMap<u64, (String, Arc<HeightMap>)>,
) -> Result<(String, Arc<HeightMap>), ServiceError> {
    if let Some(hit) = cache.get(&version) {
        return Ok(hit.clone());
    }
    let s = store.get_structure(site_id, Some(version)).await?;
    let entry = (s.placement_id.clone(), Arc::new(stored_map(&s)?));
    cache.insert(version, entry.clone());
    Ok(entry)
}

fn stored_pose(what: &str, p: &pb::Pose) -> Result<Isometry3<f64>, ServiceError> {
    let (v, q) = validate::pose(what, p).map_err(|e| ServiceError::stored(what, e))?;
    Ok(Isometry3::from_parts(Translation3::from(v), q))
}

/// The stones placed on the site up to `st`'s structure version, for the
/// plan to make bodies of ([`PlacedWorld::build`]), when
/// `search.placed_move_tolerance` > 0: every placement report with an
/// observed pose (placed, or a failed deposition that came to rest on the
/// map), the stone's first registered mesh sample at that pose, and the
/// structure the report's placement was made on: the version before the
/// one the report produced, or the one it saw when it carried no rescan.
/// A later report of the same stone replaces an earlier one.
pub async fn known_stones(store: &Store, st: &mut SiteState) -> Result<(), ServiceError> {
    if st.params.search.placed_move_tolerance <= 0.0 {
        return Ok(());
    }
    let mut known: Vec<KnownStone> = Vec::new();
    // A report with a rescan produced its version, and the report before
    // it usually the version before: each is read once.
    let mut structures = HashMap::new();
    for r in placements_up_to(store, &st.site_id, Some(st.version)).await? {
        let Some(observed) = &r.observed else { continue };
        let pose = stored_pose("placement.observed", observed)?;
        let stone = store.get_stone(&r.stone_id).await?;
        let shapes = stone_shapes(&stone)?;
        // A concave stone's first decomposition takes up to 0.3 s: off
        // the async threads.
        let parts = st.params.search.compound_parts;
        let body = tokio::task::spawn_blocking(move || shapes.body(0, parts))
            .await
            .map_err(|e| ServiceError::Internal(format!("stone body of '{}': {e}", stone.id)))?;
        let Some(body) = body else {
            return Err(ServiceError::Internal(format!("stored stone '{}' has no valid hull", stone.id)));
        };
        let (produced_by, seen) = cached_structure(store, &st.site_id, r.structure_version, &mut structures).await?;
        let before = if produced_by == r.id {
            cached_structure(store, &st.site_id, r.structure_version.saturating_sub(1).max(1), &mut structures).await?.1
        } else {
            seen
        };
        known.retain(|k| k.id != stone.id);
        known.push(KnownStone { id: stone.id, body, pose, before });
    }
    st.known_stones = known;
    Ok(())
}

/// Level 5's noise for a plan on `st`: when [`learn::plans_learn`] holds
/// for the reports with an observed pose up to the plan's structure
/// version, the learned noise ([`learn::learned_noise`]) replaces the fixed one in
/// `st.params`. How many reports it was learned from; 0: the fixed noise.
pub async fn learn_noise(store: &Store, st: &mut SiteState) -> Result<u32, ServiceError> {
    if st.params.noise.learn_min_reports == 0 {
        return Ok(0);
    }
    let (_, deviations) = placement_deviations(store, &st.site_id, Some(st.version)).await?;
    if !learn::plans_learn(&st.params.noise, deviations.len()) {
        return Ok(0);
    }
    match learn::estimate(&deviations) {
        Some(e) => {
            st.params.noise = learn::learned_noise(&st.params.noise, &e);
            Ok(deviations.len() as u32)
        }
        None => Ok(0),
    }
}
