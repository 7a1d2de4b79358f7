//! The site state the planning RPCs share: a site's structure, robot,
//! target cells and resolved parameters, and the MARS gap computed from
//! them.

use super::{compute, convert, validate};
use crate::error::ServiceError;
use crate::geom::HeightMap;
use crate::mars::{self, TargetSelection};
use crate::model::{Params, Pose2D, RobotModel, PAPER_MEAN_STONE_VOLUME};
use crate::store::Store;
use cairn_proto::v1 as pb;
use std::sync::Arc;
use std::time::Instant;

/// A site's state at one structure version, resolved into domain types.
#[derive(Debug, Clone)]
pub struct SiteState {
    /// The site as stored.
    pub site: pb::Site,
    /// The structure version.
    pub version: u64,
    /// Its height map.
    pub map: Arc<HeightMap>,
    /// The robot.
    pub robot: RobotModel,
    /// The start pose.
    pub start: Pose2D,
    /// Target area cells, ascending.
    pub targets: Vec<usize>,
    /// The site's parameters with the request's overrides.
    pub params: Params,
}

impl SiteState {
    /// Loads and resolves a site at `version` (default the latest).
    pub async fn load(store: &Store, site_id: &str, version: Option<u64>, overrides: Option<&pb::Parameters>) -> Result<Self, ServiceError> {
        validate::id("site_id", site_id)?;
        if version == Some(0) {
            return Err(ServiceError::invalid("structure_version", "versions start at 1"));
        }
        if let Some(o) = overrides {
            validate::parameters("overrides", o)?;
        }
        let site = store.get_site(site_id).await?;
        let structure = store.get_structure(site_id, version).await?;
        let map = validate::height_map("structure.height_map", structure.height_map.as_ref().unwrap_or(&pb::HeightMap::default()))
            .map_err(|e| ServiceError::Internal(format!("stored structure does not validate: {e}")))?;
        let (_, robot) = validate::robot("robot", site.robot.as_ref()).map_err(|e| ServiceError::Internal(format!("stored robot: {e}")))?;
        let start = convert::pose2d(site.start.as_ref().unwrap_or(&pb::Pose2D::default()));
        let targets = validate::target_cells("target", site.target.as_ref(), &map).map_err(|e| ServiceError::Internal(format!("stored target: {e}")))?;
        let base = convert::site_params(&site);
        let params = match overrides {
            Some(o) => convert::apply_overrides(&base, o),
            None => base,
        };
        Ok(Self { version: structure.version, site, map: Arc::new(map), robot, start, targets, params })
    }

    /// The corridor's half-width: the robot's half-width plus the margin.
    pub fn half_width(&self) -> f64 {
        self.robot.half_width() + self.params.mars.corridor_margin
    }
}

/// The MARS gap of a site state, with what the response reports.
#[derive(Debug, Clone)]
pub struct Gap {
    /// t*, the corridor, u, the gap and its volume.
    pub selection: TargetSelection,
    /// Mean stone volume used for the bound, m^3.
    pub mean_stone_volume: f64,
    /// The stone lower bound.
    pub stone_lower_bound: f64,
    /// True when no cell's gap exceeds the tolerance.
    pub empty: bool,
    /// Wall time, ms.
    pub elapsed_ms: f64,
}

/// Computes the MARS gap on the planner pool.
pub async fn gap(store: &Store, pool: &Arc<rayon::ThreadPool>, st: &SiteState) -> Result<Gap, ServiceError> {
    let mean_stone_volume = match st.params.mars.mean_stone_volume {
        Some(v) => v,
        None => store.mean_stone_volume(&st.site.id).await?.filter(|v| *v > 0.0).unwrap_or(PAPER_MEAN_STONE_VOLUME),
    };
    let (map, targets) = (st.map.clone(), st.targets.clone());
    let (start, half_width, slope) = ((st.start.x, st.start.y), st.half_width(), st.robot.max_slope);
    let t0 = Instant::now();
    let selection = compute::on_pool(pool, move || mars::select_target(&map, start, &targets, half_width, slope, None))
        .await?
        .ok_or_else(|| ServiceError::FailedPrecondition("no target cell of the site can be evaluated".into()))?;
    let elapsed_ms = t0.elapsed().as_secs_f64() * 1e3;
    let tol = st.params.mars.gap_tolerance;
    let empty = selection.gap.iter().all(|&g| g <= tol);
    let stone_lower_bound = mars::stone_lower_bound(selection.gap_volume, mean_stone_volume, st.params.mars.packing_density);
    Ok(Gap { selection, mean_stone_volume, stone_lower_bound, empty, elapsed_ms })
}

/// The MARS gap as a message.
pub fn gap_to_pb(st: &SiteState, g: &Gap) -> pb::MarsGap {
    let s = &g.selection;
    pb::MarsGap {
        site_id: st.site.id.clone(),
        structure_version: st.version,
        target: Some(pb::Vec2 { x: s.target.0, y: s.target.1 }),
        target_cell: s.target_cell as u32,
        corridor: Some(pb::Corridor {
            centerline: s.corridor.centerline.iter().map(|&(x, y)| pb::Vec2 { x, y }).collect(),
            half_width: s.corridor.half_width,
            cells: s.corridor.cells.clone(),
        }),
        mars: Some(convert::grid_to_pb(&st.map, s.u.clone())),
        gap: Some(convert::grid_to_pb(&st.map, s.gap.clone())),
        gap_volume: s.gap_volume,
        stone_lower_bound: g.stone_lower_bound,
        mean_stone_volume: g.mean_stone_volume,
        packing_density: st.params.mars.packing_density,
        slope: st.robot.max_slope,
        empty: g.empty,
        targets_evaluated: s.evaluated as u32,
        targets_pruned: s.pruned as u32,
        elapsed_ms: g.elapsed_ms,
        parameters: convert::params_to_pb(&st.params).mars,
    }
}
