//! Rerun recordings (`.rrd`) of sites, MARS gaps, stones, plans and whole
//! builds, in the entity layout of docs/VISUALIZE.md (the Python side,
//! `cairn.viz`, writes the same entities in the same colours). Only with
//! the `rerun` feature.
//!
//! The `log_*` functions log one API message each to a
//! [`RecordingStream`]; each sets the [`TIMELINE`] sequence itself, right
//! before it logs and with no await in between (Rerun keeps the time per
//! thread), but for stones, which are static. Colours, labels and sizes
//! are those of `python/cairn/viz.py`. [`save_plan`] writes the recording of `cairn plan --rerun`,
//! [`BuildRecorder`] that of a whole construction run (`cairn-sim demo
//! --rerun`).
//!
//! Height maps are meshed with a vertex at each cell centre (the API's
//! convention: cell `(ix, iy)` is centred at `(origin_x + ix * cell,
//! origin_y + iy * cell)`), two triangles per quad of neighbouring
//! centres.

use crate::Conn;
use crate::construct::Event;
use anyhow::{Context, Result, bail, ensure};
use cairn_proto::v1 as pb;
use cairn_proto::v1::planner_client::PlannerClient;
use re_sdk::{RecordingStream, RecordingStreamBuilder};
use re_sdk_types::archetypes::{AnnotationContext, Boxes3D, Clear, LineStrips3D, Mesh3D, Points3D, Transform3D, ViewCoordinates};
use re_sdk_types::components::FillMode;
use re_sdk_types::datatypes::{Angle, Quaternion, Rgba32, RotationAxisAngle};
use std::collections::{HashMap, HashSet};
use std::path::Path;

/// The sequence timeline that carries terrains, gaps, plans and
/// placements: the site's structure version.
pub const TIMELINE: &str = "structure_version";

/// The Rerun application id of Cairn's recordings.
pub const APPLICATION_ID: &str = "cairn";

/// How far lines and points drawn on a surface (the target area, the
/// corridor) are lifted above it, metres.
pub const LIFT: f64 = 0.002;

/// How far a drive path is drawn above the terrain, metres.
pub const DRIVE_LIFT: f64 = 0.01;

/// Height of the robot's footprint box, metres.
pub const FOOTPRINT_HEIGHT: f64 = 0.05;

/// Candidates of the same sample point are drawn this much higher per
/// pose init, metres, so that they do not overlap.
pub const INIT_STEP: f64 = 0.002;

/// Radius of a candidate's point, metres.
pub const CANDIDATE_RADIUS: f32 = 0.0015;

/// Gap cells shallower than this are not drawn, metres (`cairn.viz`'s
/// `GAP_DRAW_TOLERANCE`).
pub const GAP_DRAW_TOLERANCE: f64 = 1e-3;

/// The colours and line sizes of the recordings (RGBA; for a mesh in one
/// colour the alpha is its opacity), the same as `cairn.viz`'s.
pub mod colours {
    /// The terrain's height ramp (viridis at 0, 1/4, 1/2, 3/4, 1), from
    /// the map's lowest to its highest cell, linear between stops.
    pub const TERRAIN_RAMP: [[u8; 3]; 5] = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
    /// `site/target`.
    pub const TARGET: [u8; 4] = [255, 80, 80, 255];
    /// Radius of `site/target`'s polygon line, metres (its cells' points
    /// are a third of a cell).
    pub const TARGET_RADIUS: f32 = 0.001;
    /// `site/start` and `site/plan/pose_<rank>/stand`: wireframe boxes
    /// (lines of 1.5 mm radius).
    pub const ROBOT: [u8; 4] = [200, 200, 220, 255];
    /// `site/gap/mars`: translucent blue.
    pub const GAP_MARS: [u8; 4] = [60, 120, 255, 90];
    /// `site/gap/corridor`.
    pub const CORRIDOR: [u8; 4] = [255, 255, 255, 255];
    /// Radius of the corridor's line, metres.
    pub const CORRIDOR_RADIUS: f32 = 0.0015;
    /// `site/gap/target` (t*).
    pub const GAP_TARGET: [u8; 4] = [255, 40, 40, 255];
    /// Radius of t*'s point, metres.
    pub const GAP_TARGET_RADIUS: f32 = 0.006;
    /// `stones/<id>/seed`, and a placement observed after a PLACED report.
    pub const STONE: [u8; 4] = [170, 160, 150, 255];
    /// `stones/<id>/samples/<k>`: translucent, so that the seed shows
    /// through.
    pub const STONE_SAMPLE: [u8; 4] = [150, 150, 200, 110];
    /// Opacity of a release pose's ghost (its colour the rank's).
    pub const RELEASE_ALPHA: u8 = 70;
    /// Radius of a drive's line, metres.
    pub const DRIVE_RADIUS: f32 = 0.002;
    /// `site/placements/<sequence>/intended`: a white ghost.
    pub const INTENDED: [u8; 4] = [255, 255, 255, 60];
    /// `site/placements/<sequence>/observed` of a report that is not
    /// PLACED.
    pub const OBSERVED_FAILED: [u8; 4] = [230, 60, 60, 255];
}

/// A new recording written to `path` (created or truncated).
pub fn create(path: &Path) -> Result<RecordingStream> {
    RecordingStreamBuilder::new(APPLICATION_ID).save(path).with_context(|| format!("opening the Rerun recording {}", path.display()))
}

/// Sets [`TIMELINE`] to `version` on this thread.
pub fn set_version(rec: &RecordingStream, version: u64) {
    rec.set_time_sequence(TIMELINE, i64::try_from(version).unwrap_or(i64::MAX));
}

// --- meshes ---------------------------------------------------------------

/// A triangle mesh as Rerun takes it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    /// Vertex positions, metres.
    pub positions: Vec<[f32; 3]>,
    /// Vertex indices, counter-clockwise seen from outside (from above,
    /// for a height map).
    pub triangles: Vec<[u32; 3]>,
    /// Unit vertex normals (area-weighted over the triangles around).
    pub normals: Vec<[f32; 3]>,
    /// Vertex colours; empty for a mesh of one colour.
    pub colors: Vec<[u8; 4]>,
}

impl TriMesh {
    /// The mesh as a Rerun archetype.
    pub fn archetype(&self) -> Mesh3D {
        let mut m = Mesh3D::new(self.positions.iter().copied()).with_triangle_indices(self.triangles.iter().copied());
        if self.normals.len() == self.positions.len() {
            m = m.with_vertex_normals(self.normals.iter().copied());
        }
        if !self.colors.is_empty() {
            m = m.with_vertex_colors(self.colors.iter().map(|&c| Rgba32::from(c)));
        }
        m
    }

    /// The mesh in one colour: `colour`'s alpha is its opacity.
    pub fn archetype_in(&self, colour: [u8; 4]) -> Mesh3D {
        TriMesh { colors: Vec::new(), ..self.clone() }.archetype().with_albedo_factor(Rgba32::from(colour))
    }
}

/// Unit vertex normals of a mesh, each the area-weighted mean of its
/// triangles' normals (`[0, 0, 1]` for a vertex of no triangle).
pub fn vertex_normals(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> Vec<[f32; 3]> {
    let mut acc = vec![[0.0f64; 3]; positions.len()];
    for t in triangles {
        let [a, b, c] = t.map(|i| positions.get(i as usize).map(|p| p.map(f64::from)));
        let (Some(a), Some(b), Some(c)) = (a, b, c) else { continue };
        let (u, v) = ([b[0] - a[0], b[1] - a[1], b[2] - a[2]], [c[0] - a[0], c[1] - a[1], c[2] - a[2]]);
        // Twice the triangle's area times its unit normal.
        let n = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
        for &i in t {
            let s = &mut acc[i as usize];
            (0..3).for_each(|k| s[k] += n[k]);
        }
    }
    acc.into_iter()
        .map(|n| {
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            if len > 0.0 && len.is_finite() { [(n[0] / len) as f32, (n[1] / len) as f32, (n[2] / len) as f32] } else { [0.0, 0.0, 1.0] }
        })
        .collect()
}

/// The colour of `t` in [0, 1] on [`colours::TERRAIN_RAMP`] (clamped; NaN
/// is 0), opaque.
pub fn ramp(t: f64) -> [u8; 4] {
    let ramp = &colours::TERRAIN_RAMP;
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let x = t * (ramp.len() - 1) as f64;
    let i = (x.floor() as usize).min(ramp.len() - 2);
    let f = x - i as f64;
    let (a, b) = (ramp[i], ramp[i + 1]);
    let mix = |k: usize| (f64::from(a[k]) + (f64::from(b[k]) - f64::from(a[k])) * f).round() as u8;
    [mix(0), mix(1), mix(2), 255]
}

/// Checks a height map's shape and values; `what` names it in errors.
fn check_map(h: &pb::HeightMap, what: &str) -> Result<()> {
    ensure!(h.nx > 0 && h.ny > 0, "{what}: a height map of {} x {} cells", h.nx, h.ny);
    ensure!(h.cell.is_finite() && h.cell > 0.0, "{what}: cell size {} m (must be > 0)", h.cell);
    ensure!(h.origin_x.is_finite() && h.origin_y.is_finite(), "{what}: origin ({}, {}) is not finite", h.origin_x, h.origin_y);
    let n = u64::from(h.nx) * u64::from(h.ny);
    ensure!(n <= u64::from(u32::MAX), "{what}: {} x {} cells are too many for one mesh", h.nx, h.ny);
    ensure!(h.heights.len() as u64 == n, "{what}: {} heights for {} x {} cells", h.heights.len(), h.nx, h.ny);
    if let Some(i) = h.heights.iter().position(|z| !z.is_finite()) {
        bail!("{what}: height {i} is {}", h.heights[i]);
    }
    Ok(())
}

/// The centre of cell `(ix, iy)`, metres.
pub fn cell_centre(h: &pb::HeightMap, ix: u32, iy: u32) -> (f64, f64) {
    (h.origin_x + f64::from(ix) * h.cell, h.origin_y + f64::from(iy) * h.cell)
}

/// The height map's height at `(x, y)`, bilinear between cell centres
/// (clamped to the outermost centres); `None` for a map without heights
/// for its cells.
pub fn height_at(h: &pb::HeightMap, x: f64, y: f64) -> Option<f64> {
    let (nx, ny) = (h.nx as usize, h.ny as usize);
    if nx == 0 || ny == 0 || h.heights.len() != nx * ny || h.cell.is_nan() || h.cell <= 0.0 || !x.is_finite() || !y.is_finite() {
        return None;
    }
    let gx = ((x - h.origin_x) / h.cell).clamp(0.0, (nx - 1) as f64);
    let gy = ((y - h.origin_y) / h.cell).clamp(0.0, (ny - 1) as f64);
    let (ix, iy) = ((gx.floor() as usize).min(nx.saturating_sub(2)), (gy.floor() as usize).min(ny.saturating_sub(2)));
    let (fx, fy) = (gx - ix as f64, gy - iy as f64);
    let at = |i: usize, j: usize| h.heights[j.min(ny - 1) * nx + i.min(nx - 1)];
    let low = at(ix, iy) * (1.0 - fx) + at(ix + 1, iy) * fx;
    let high = at(ix, iy + 1) * (1.0 - fx) + at(ix + 1, iy + 1) * fx;
    Some(low * (1.0 - fy) + high * fy)
}

/// The vertices of a height map (one per cell centre, in cell order) and
/// the triangles of the quads between neighbouring centres that `keep`
/// accepts (given the quad's lower-left cell `(ix, iy)`), counter-clockwise
/// from above.
fn grid_mesh(h: &pb::HeightMap, keep: impl Fn(u32, u32) -> bool) -> TriMesh {
    let mut positions = Vec::with_capacity(h.heights.len());
    for iy in 0..h.ny {
        for ix in 0..h.nx {
            let (x, y) = cell_centre(h, ix, iy);
            positions.push([x as f32, y as f32, h.heights[(iy * h.nx + ix) as usize] as f32]);
        }
    }
    let mut triangles = Vec::new();
    for iy in 0..h.ny.saturating_sub(1) {
        for ix in 0..h.nx.saturating_sub(1) {
            if !keep(ix, iy) {
                continue;
            }
            let a = iy * h.nx + ix;
            let (b, c, d) = (a + 1, a + h.nx + 1, a + h.nx);
            triangles.push([a, b, c]);
            triangles.push([a, c, d]);
        }
    }
    let normals = vertex_normals(&positions, &triangles);
    TriMesh { positions, triangles, normals, colors: Vec::new() }
}

/// The terrain mesh of a height map: a vertex at each cell centre,
/// `2 (nx - 1) (ny - 1)` triangles, vertex colours on
/// [`colours::TERRAIN_RAMP`] from the map's lowest height to its highest
/// (a flat map is all the lowest colour).
pub fn terrain_mesh(h: &pb::HeightMap) -> Result<TriMesh> {
    check_map(h, "the terrain")?;
    let mut m = grid_mesh(h, |_, _| true);
    let (lo, hi) = h.heights.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &z| (a.min(z), b.max(z)));
    let span = hi - lo;
    m.colors = h.heights.iter().map(|&z| ramp(if span > 0.0 { (z - lo) / span } else { 0.0 })).collect();
    Ok(m)
}

/// The MARS surface u over the gap: the mesh of `gap.mars` with the quads
/// whose four corner cells all have a gap above [`GAP_DRAW_TOLERANCE`]
/// (as `cairn.viz` draws it). No triangles when the gap is empty.
pub fn gap_mesh(gap: &pb::MarsGap) -> Result<TriMesh> {
    let u = gap.mars.as_ref().context("the MARS gap has no mars height map")?;
    let g = gap.gap.as_ref().context("the MARS gap has no gap height map")?;
    check_map(u, "the MARS surface u")?;
    check_map(g, "the gap u - h")?;
    ensure!((u.nx, u.ny) == (g.nx, g.ny), "the MARS surface is {} x {} cells but the gap {} x {}", u.nx, u.ny, g.nx, g.ny);
    let deep = |ix: u32, iy: u32| g.heights[(iy * g.nx + ix) as usize] > GAP_DRAW_TOLERANCE;
    Ok(grid_mesh(u, |ix, iy| deep(ix, iy) && deep(ix + 1, iy) && deep(ix, iy + 1) && deep(ix + 1, iy + 1)))
}

/// An API mesh (flat xyz, flat triangle indices) as a [`TriMesh`] in one
/// colour; `what` names it in errors (an index out of range, a length not
/// a multiple of 3, a coordinate not finite).
pub fn api_mesh(m: &pb::Mesh, what: &str) -> Result<TriMesh> {
    ensure!(m.vertices.len().is_multiple_of(3), "{what}: {} vertex coordinates, not a multiple of 3", m.vertices.len());
    ensure!(m.triangles.len().is_multiple_of(3), "{what}: {} triangle indices, not a multiple of 3", m.triangles.len());
    if let Some(i) = m.vertices.iter().position(|v| !v.is_finite()) {
        bail!("{what}: coordinate {i} of the vertices is {}", m.vertices[i]);
    }
    let positions: Vec<[f32; 3]> = m.vertices.chunks_exact(3).map(|v| [v[0] as f32, v[1] as f32, v[2] as f32]).collect();
    let n = positions.len();
    let mut triangles = Vec::with_capacity(m.triangles.len() / 3);
    for (k, t) in m.triangles.chunks_exact(3).enumerate() {
        if let Some(&bad) = t.iter().find(|&&i| i as usize >= n) {
            bail!("{what}: triangle {k} indexes vertex {bad}, but the mesh has {n} vertices");
        }
        triangles.push([t[0], t[1], t[2]]);
    }
    let normals = vertex_normals(&positions, &triangles);
    Ok(TriMesh { positions, triangles, normals, colors: Vec::new() })
}

// --- small geometry -------------------------------------------------------

/// A pose as a Rerun transform; `what` names it in errors. An unset
/// orientation is the identity; a quaternion is normalised, and one of
/// norm zero (or not finite) is an error.
pub fn transform(pose: &pb::Pose, what: &str) -> Result<Transform3D> {
    let p = pose.position.unwrap_or_default();
    ensure!(p.x.is_finite() && p.y.is_finite() && p.z.is_finite(), "{what}: position ({}, {}, {}) is not finite", p.x, p.y, p.z);
    let q = pose.orientation.unwrap_or(pb::Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 });
    let norm = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
    ensure!(norm.is_finite() && norm > 1e-9, "{what}: orientation ({}, {}, {}, {}) is not a rotation", q.x, q.y, q.z, q.w);
    let xyzw = [q.x / norm, q.y / norm, q.z / norm, q.w / norm].map(|v| v as f32);
    Ok(Transform3D::from_translation_rotation([p.x as f32, p.y as f32, p.z as f32], Quaternion::from_xyzw(xyzw)))
}

/// The robot's footprint, a wireframe box (it hides nothing) of `length`
/// x `width` x [`FOOTPRINT_HEIGHT`] at a planar pose, standing on `ground`
/// (the terrain there when known, else 0); `None` for a robot without a
/// footprint.
fn footprint(robot: Option<&pb::RobotModel>, pose: &pb::Pose2D, ground: Option<&pb::HeightMap>) -> Option<Boxes3D> {
    let r = robot?;
    if !(r.length > 0.0 && r.width > 0.0 && pose.x.is_finite() && pose.y.is_finite() && pose.yaw.is_finite()) {
        return None;
    }
    let z = ground.and_then(|g| height_at(g, pose.x, pose.y)).unwrap_or(0.0) + 0.5 * FOOTPRINT_HEIGHT;
    let half = [0.5 * r.length, 0.5 * r.width, 0.5 * FOOTPRINT_HEIGHT].map(|v| v as f32);
    let yaw = RotationAxisAngle::new([0.0, 0.0, 1.0], Angle::from_radians(pose.yaw as f32));
    Some(
        Boxes3D::from_centers_and_half_sizes([[pose.x as f32, pose.y as f32, z as f32]], [half])
            .with_rotation_axis_angles([yaw])
            .with_colors([Rgba32::from(colours::ROBOT)])
            .with_radii([0.0015])
            .with_fill_mode(FillMode::MajorWireframe),
    )
}

/// A polyline on a surface: the points, with points added so that no
/// piece is longer than one cell, each at the surface's height there plus
/// `lift` (or at `lift` without a surface).
fn draped(points: &[(f64, f64)], surface: Option<&pb::HeightMap>, lift: f64) -> Vec<[f32; 3]> {
    let step = surface.map_or(f64::INFINITY, |s| s.cell);
    let z = |x: f64, y: f64| surface.and_then(|s| height_at(s, x, y)).unwrap_or(0.0) + lift;
    let mut out = Vec::new();
    for (k, &(x, y)) in points.iter().enumerate() {
        if let Some(&(x0, y0)) = k.checked_sub(1).and_then(|j| points.get(j)) {
            let pieces = ((x - x0).hypot(y - y0) / step).ceil();
            let pieces = if pieces.is_finite() { (pieces as usize).clamp(1, 10_000) } else { 1 };
            for i in 1..pieces {
                let f = i as f64 / pieces as f64;
                let (px, py) = (x0 + (x - x0) * f, y0 + (y - y0) * f);
                out.push([px as f32, py as f32, z(px, py) as f32]);
            }
        }
        out.push([x as f32, y as f32, z(x, y) as f32]);
    }
    out
}

/// The colour of rank `rank` of a plan of `n` poses: green for rank 1 to
/// red for rank `n`, `[40 + 200 f, 220 - 180 f, 40]` with `f = (rank - 1)
/// / max(n - 1, 1)` (`cairn.viz.rank_color`); `alpha` its opacity.
pub fn rank_colour(rank: u32, n: usize, alpha: u8) -> [u8; 4] {
    let f = ((f64::from(rank.max(1)) - 1.0) / n.saturating_sub(1).max(1) as f64).clamp(0.0, 1.0);
    [(40.0 + 200.0 * f).round() as u8, (220.0 - 180.0 * f).round() as u8, 40, alpha]
}

/// The label and colour of a candidate stage in the annotation context on
/// `site/plan` (`cairn.viz.STAGE_CLASSES`); `None` for UNSPECIFIED, which
/// has no class.
pub fn stage_class(stage: pb::CandidateStage) -> Option<(&'static str, [u8; 3])> {
    use pb::CandidateStage as S;
    Some(match stage {
        S::Unspecified => return None,
        S::NoContact => ("no contact", [120, 120, 120]),
        S::OffMap => ("off map", [90, 90, 90]),
        S::FellThrough => ("fell through", [140, 70, 20]),
        S::LeftPatch => ("left its patch", [200, 120, 40]),
        S::Unsettled => ("unsettled", [230, 160, 0]),
        S::OutsideCorridor => ("outside the corridor", [160, 60, 160]),
        S::AboveMars => ("above u", [220, 40, 40]),
        S::MovedStone => ("moved a placed stone", [250, 110, 170]),
        S::Filter1 => ("dropped at level 1 (kinematics)", [80, 140, 230]),
        S::Filter2 => ("dropped at level 2 (distance)", [60, 170, 230]),
        S::Filter3 => ("dropped at level 3 (functionality)", [40, 200, 220]),
        S::Filter4 => ("dropped at level 4 (MARS)", [40, 210, 170]),
        S::Filter5 => ("dropped at level 5 (dynamics)", [60, 200, 110]),
        S::Ranked => ("ranked", [30, 230, 30]),
        S::CutOffReach => ("ranked, then dropped: would cut off the arm's reach", [150, 150, 40]),
        S::SettleDrop => ("dropped before level 1: falls too far from the release", [110, 90, 200]),
    })
}

/// Every candidate stage: the values the proto defines, ascending.
pub fn stages() -> Vec<pb::CandidateStage> {
    (0..=255).filter_map(|v| pb::CandidateStage::try_from(v).ok()).collect()
}

// --- logging --------------------------------------------------------------

/// Logs the site at `structure_version`: `site` (right-handed, z up;
/// static), `site/terrain` (the structure's height map), `site/target`
/// (the target polygon as a closed line on the terrain, or the target
/// cells as points) and `site/start` (the robot's footprint at the start).
pub fn log_site(rec: &RecordingStream, site: &pb::Site, structure: &pb::HeightMap, structure_version: u64) -> Result<()> {
    let terrain = terrain_mesh(structure).with_context(|| format!("site {} structure v{structure_version}", site.id))?;
    rec.log_static("site", &ViewCoordinates::RIGHT_HAND_Z_UP())?;
    set_version(rec, structure_version);
    rec.log("site/terrain", &terrain.archetype())?;
    let colour = [Rgba32::from(colours::TARGET)];
    match site.target.as_ref().and_then(|t| t.area.as_ref()) {
        Some(pb::target_area::Area::Polygon(p)) if !p.vertices.is_empty() => {
            let mut corners: Vec<(f64, f64)> = p.vertices.iter().map(|v| (v.x, v.y)).collect();
            corners.push(corners[0]);
            let line = draped(&corners, Some(structure), LIFT);
            rec.log("site/target", &LineStrips3D::new([line]).with_colors(colour).with_radii([colours::TARGET_RADIUS]))?;
        }
        Some(pb::target_area::Area::Cells(c)) => {
            let n = structure.heights.len();
            let points: Vec<[f32; 3]> = c
                .indices
                .iter()
                .filter(|&&i| (i as usize) < n)
                .map(|&i| {
                    let (x, y) = cell_centre(structure, i % structure.nx, i / structure.nx);
                    [x as f32, y as f32, (structure.heights[i as usize] + LIFT) as f32]
                })
                .collect();
            if points.len() < c.indices.len() {
                tracing::warn!(site = %site.id, "{} target cell(s) outside the map left out of the recording", c.indices.len() - points.len());
            }
            rec.log("site/target", &Points3D::new(points).with_colors(colour).with_radii([(structure.cell / 3.0) as f32]))?;
        }
        _ => {}
    }
    if let Some(b) = site.start.as_ref().and_then(|s| footprint(site.robot.as_ref(), s, Some(structure))) {
        rec.log("site/start", &b)?;
    }
    Ok(())
}

/// Logs a MARS gap at its structure version: `site/gap/mars` (u over the
/// gap, translucent; cleared when there is no gap to draw),
/// `site/gap/corridor` (its centre line on u) and `site/gap/target` (t* on
/// u).
pub fn log_gap(rec: &RecordingStream, gap: &pb::MarsGap) -> Result<()> {
    let mesh = gap_mesh(gap).with_context(|| format!("the MARS gap of site {} structure v{}", gap.site_id, gap.structure_version))?;
    let u = gap.mars.as_ref();
    set_version(rec, gap.structure_version);
    if mesh.triangles.is_empty() {
        rec.log("site/gap/mars", &Clear::flat())?;
    } else {
        rec.log("site/gap/mars", &mesh.archetype_in(colours::GAP_MARS))?;
    }
    match gap.corridor.as_ref().filter(|c| c.centerline.len() >= 2) {
        Some(c) => {
            let line = draped(&c.centerline.iter().map(|p| (p.x, p.y)).collect::<Vec<_>>(), u, LIFT);
            let strips = LineStrips3D::new([line]).with_colors([Rgba32::from(colours::CORRIDOR)]).with_radii([colours::CORRIDOR_RADIUS]);
            rec.log("site/gap/corridor", &strips)?;
        }
        None => rec.log("site/gap/corridor", &Clear::flat())?,
    }
    if let Some(t) = gap.target {
        let z = u.and_then(|u| height_at(u, t.x, t.y)).unwrap_or(0.0);
        let point = Points3D::new([[t.x as f32, t.y as f32, z as f32]]).with_colors([Rgba32::from(colours::GAP_TARGET)]).with_radii([colours::GAP_TARGET_RADIUS]);
        rec.log("site/gap/target", &point)?;
    }
    Ok(())
}

/// Logs a stone, static (a stone does not change): `stones/<id>` (z up),
/// `stones/<id>/seed` (its seed mesh) and `stones/<id>/samples/<k>` (its
/// mesh samples), in its body frame. A stone fetched without meshes
/// (`summary_only`) is an error.
pub fn log_stone(rec: &RecordingStream, stone: &pb::Stone) -> Result<()> {
    let seed = seed_mesh(stone)?;
    let samples = stone.samples.iter().enumerate().map(|(k, m)| api_mesh(m, &format!("stone {} mesh sample {k}", stone.id))).collect::<Result<Vec<_>>>()?;
    rec.log_static(format!("stones/{}", stone.id), &ViewCoordinates::RIGHT_HAND_Z_UP())?;
    rec.log_static(format!("stones/{}/seed", stone.id), &seed.archetype_in(colours::STONE))?;
    for (k, m) in samples.iter().enumerate() {
        rec.log_static(format!("stones/{}/samples/{k}", stone.id), &m.archetype_in(colours::STONE_SAMPLE))?;
    }
    Ok(())
}

/// A stone's seed mesh; an error for a stone without one.
fn seed_mesh(stone: &pb::Stone) -> Result<TriMesh> {
    let mesh = stone.mesh.as_ref().filter(|m| !m.vertices.is_empty());
    let mesh = mesh.with_context(|| format!("stone {} came without its mesh (fetch it with summary_only false)", stone.id))?;
    api_mesh(mesh, &format!("stone {} seed mesh", stone.id))
}

/// Logs a plan at its structure version, replacing the one before it:
/// the annotation context of the candidate stages on `site/plan`; for each
/// ranked pose, `site/plan/pose_<rank>/release` (the stone's seed mesh at
/// the release pose, a translucent ghost), `.../rest` (at the rest pose,
/// solid), `.../stand` (the robot's footprint at the stand pose) and
/// `.../drive` (the drive, 1 cm over `terrain` when given, else at 1 cm);
/// and `site/plan/candidates`, each candidate at its sample point
/// (`init_index` x 2 mm higher) of its stage's class.
///
/// `stone` is the plan's stone (with meshes), needed when the plan has
/// poses; `terrain` the structure the plan was made on; `previous_poses`
/// how many ranked poses the plan logged before this one in the same
/// recording drew, whose entities beyond this plan's are cleared. (Not
/// one recursive clear of `site/plan`: the 0.36 viewer applies a clear to
/// the transforms logged at the same time after it, and would draw the
/// stones at the origin; `cairn.viz` does the same.)
pub fn log_plan(rec: &RecordingStream, plan: &pb::DepositionPlan, stone: Option<&pb::Stone>, site: &pb::Site, terrain: Option<&pb::HeightMap>, previous_poses: usize) -> Result<()> {
    let what = format!("plan {}", plan.id);
    let seed = match (plan.poses.is_empty(), stone) {
        (true, _) => TriMesh::default(),
        (false, None) => bail!("{what} has poses for stone {}, but no stone was given to draw", plan.stone_id),
        (false, Some(s)) => {
            ensure!(s.id == plan.stone_id, "{what} is for stone {}, not for stone {}", plan.stone_id, s.id);
            seed_mesh(s)?
        }
    };
    let mut poses = Vec::with_capacity(plan.poses.len());
    for r in &plan.poses {
        let release = transform(r.release_pose.as_ref().unwrap_or(&pb::Pose::default()), &format!("{what} rank {} release pose", r.rank))?;
        let rest = transform(r.rest_pose.as_ref().unwrap_or(&pb::Pose::default()), &format!("{what} rank {} rest pose", r.rank))?;
        poses.push((r, release, rest));
    }
    let classes: Vec<(u16, &str, Rgba32)> =
        stages().into_iter().filter_map(|s| stage_class(s).map(|(label, [r, g, b])| (s as i32 as u16, label, Rgba32::from([r, g, b, 255])))).collect();

    set_version(rec, plan.structure_version);
    for rank in plan.poses.len() + 1..=previous_poses {
        rec.log(format!("site/plan/pose_{rank}"), &Clear::recursive())?;
    }
    rec.log("site/plan", &AnnotationContext::new(classes))?;
    let n = plan.poses.len();
    for (r, release, rest) in poses {
        let base = format!("site/plan/pose_{}", r.rank);
        rec.log(format!("{base}/release"), &release)?;
        rec.log(format!("{base}/release"), &seed.archetype_in(rank_colour(r.rank, n, colours::RELEASE_ALPHA)))?;
        rec.log(format!("{base}/rest"), &rest)?;
        rec.log(format!("{base}/rest"), &seed.archetype_in(rank_colour(r.rank, n, 255)))?;
        match r.stand_pose.as_ref().and_then(|s| footprint(site.robot.as_ref(), s, terrain)) {
            Some(b) => rec.log(format!("{base}/stand"), &b)?,
            None => rec.log(format!("{base}/stand"), &Clear::flat())?,
        }
        match r.drive_path.as_ref().filter(|p| p.poses.len() >= 2) {
            Some(path) => {
                let points: Vec<(f64, f64)> = path.poses.iter().map(|p| (p.x, p.y)).collect();
                let strips = LineStrips3D::new([draped(&points, terrain, DRIVE_LIFT)])
                    .with_colors([Rgba32::from(rank_colour(r.rank, n, 255))])
                    .with_radii([colours::DRIVE_RADIUS]);
                rec.log(format!("{base}/drive"), &strips)?;
            }
            None => rec.log(format!("{base}/drive"), &Clear::flat())?,
        }
    }
    if plan.candidates.is_empty() {
        rec.log("site/plan/candidates", &Clear::flat())?;
    } else {
        let positions = plan.candidates.iter().map(|c| {
            let p = c.sample_point.unwrap_or_default();
            [p.x as f32, p.y as f32, (p.z + f64::from(c.init_index) * INIT_STEP) as f32]
        });
        let class_ids = plan.candidates.iter().map(|c| u16::try_from(c.stage).unwrap_or(0));
        rec.log("site/plan/candidates", &Points3D::new(positions).with_class_ids(class_ids).with_radii([CANDIDATE_RADIUS]))?;
    }
    Ok(())
}

/// Logs a placement report at its structure version:
/// `site/placements/<sequence>/intended` (a ghost) and, when the report
/// has one, `.../observed` (solid; red unless PLACED), each the stone's
/// seed mesh at that pose.
pub fn log_placement(rec: &RecordingStream, report: &pb::PlacementReport, stone: &pb::Stone) -> Result<()> {
    ensure!(report.stone_id == stone.id, "placement {} is of stone {}, not of stone {}", report.id, report.stone_id, stone.id);
    let mesh = seed_mesh(stone)?;
    let what = format!("placement {} (#{})", report.id, report.sequence);
    let intended = transform(report.intended.as_ref().unwrap_or(&pb::Pose::default()), &format!("{what} intended pose"))?;
    let observed = report.observed.as_ref().map(|p| transform(p, &format!("{what} observed pose"))).transpose()?;
    let placed = report.outcome == pb::PlacementOutcome::Placed as i32;
    set_version(rec, report.structure_version);
    let base = format!("site/placements/{}", report.sequence);
    rec.log(format!("{base}/intended"), &intended)?;
    rec.log(format!("{base}/intended"), &mesh.archetype_in(colours::INTENDED))?;
    if let Some(t) = observed {
        rec.log(format!("{base}/observed"), &t)?;
        rec.log(format!("{base}/observed"), &mesh.archetype_in(if placed { colours::STONE } else { colours::OBSERVED_FAILED }))?;
    }
    Ok(())
}

/// Writes the recording of one plan (`cairn plan --rerun`) to `path`: the
/// site on `structure` (the structure the plan was made on), its MARS gap,
/// the plan's stone (when it has one) and the plan.
pub fn save_plan(path: &Path, site: &pb::Site, structure: &pb::HeightMap, gap: &pb::MarsGap, stone: Option<&pb::Stone>, plan: &pb::DepositionPlan) -> Result<()> {
    let rec = create(path)?;
    log_site(&rec, site, structure, plan.structure_version)?;
    log_gap(&rec, gap)?;
    if let Some(s) = stone {
        log_stone(&rec, s)?;
    }
    log_plan(&rec, plan, stone, site, Some(structure), 0)?;
    rec.flush_blocking().with_context(|| format!("writing the Rerun recording {}", path.display()))?;
    Ok(())
}

// --- a whole build --------------------------------------------------------

/// What a [`BuildRecorder`] recorded.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BuildCounts {
    /// Structure versions (terrains).
    pub versions: usize,
    /// MARS gaps.
    pub gaps: usize,
    /// Plans (second tries included).
    pub plans: usize,
    /// Stones.
    pub stones: usize,
    /// Placement reports.
    pub placements: usize,
}

/// What the recorder takes from the loop's events (owned: the logging
/// runs on its own task).
enum Logged {
    Gap(Box<pb::MarsGap>),
    Plan(Box<pb::DepositionPlan>),
    Report(Box<pb::PlacementReport>),
}

/// Records a construction run ([`crate::construct::build_observed`]) as it
/// goes: pass it every [`Event`] ([`BuildRecorder::observe`]) and call
/// [`BuildRecorder::finish`] at the end. A task of its own fetches what the
/// events do not carry (the site, each new structure version, each
/// planned-for stone with its meshes) and logs: the site and terrain at
/// the first gap and at every new structure version, every gap, plan,
/// stone and placement report. Set [`crate::construct::Budget`]'s
/// `include_candidates` to record the plans' candidates.
#[derive(Debug)]
pub struct BuildRecorder {
    tx: tokio::sync::mpsc::UnboundedSender<Logged>,
    task: tokio::task::JoinHandle<(RecordingStream, Result<BuildCounts>)>,
}

impl std::fmt::Debug for Logged {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Logged::Gap(g) => write!(f, "Gap(v{})", g.structure_version),
            Logged::Plan(p) => write!(f, "Plan({})", p.id),
            Logged::Report(r) => write!(f, "Report(#{})", r.sequence),
        }
    }
}

impl BuildRecorder {
    /// Starts recording to `path` (created or truncated), fetching with
    /// `client` (a clone of the loop's is fine). Needs a tokio runtime.
    pub fn start(client: PlannerClient<Conn>, path: &Path) -> Result<Self> {
        let rec = create(path)?;
        let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
        let task = tokio::spawn(async move {
            let r = record(client, &rec, rx).await;
            (rec, r)
        });
        Ok(Self { tx, task })
    }

    /// Takes one event of the loop (for its own task to log). Events after
    /// the recorder failed are dropped: [`BuildRecorder::finish`] says why.
    pub fn observe(&self, event: &Event<'_>) {
        let logged = match event {
            Event::Gap { gap, .. } => Logged::Gap(Box::new((*gap).clone())),
            Event::Planned { plan, .. } => Logged::Plan(Box::new((*plan).clone())),
            Event::Step { report, .. } => Logged::Report(Box::new((*report).clone())),
            Event::MoreStones(_) | Event::DriveFailed { .. } | Event::Done(_) => return,
        };
        let _ = self.tx.send(logged);
    }

    /// Logs what is left, writes the file out and says what it holds; the
    /// first error of the recording, if any (what was logged before it is
    /// in the file).
    pub async fn finish(self) -> Result<BuildCounts> {
        drop(self.tx);
        let (rec, result) = self.task.await.context("the Rerun recorder panicked")?;
        // Dropping the last handle joins the file writer: off the runtime.
        tokio::task::spawn_blocking(move || {
            let flushed = rec.flush_blocking();
            drop(rec);
            flushed
        })
        .await
        .context("writing the Rerun recording panicked")?
        .context("writing the Rerun recording")?;
        result
    }
}

/// The recorder's task: logs each event in turn, fetching what it needs.
async fn record(mut c: PlannerClient<Conn>, rec: &RecordingStream, mut rx: tokio::sync::mpsc::UnboundedReceiver<Logged>) -> Result<BuildCounts> {
    let mut counts = BuildCounts::default();
    let mut site: Option<pb::Site> = None;
    // The latest structure version logged and its height map (plans and
    // reports come after the gap of their version).
    let mut terrain: Option<(u64, pb::HeightMap)> = None;
    let mut gaps: HashSet<u64> = HashSet::new();
    let mut stones: HashMap<String, pb::Stone> = HashMap::new();
    // Ranked poses the last plan drew.
    let mut drawn_poses = 0;
    while let Some(event) = rx.recv().await {
        let (site_id, version) = match &event {
            Logged::Gap(g) => (&g.site_id, g.structure_version),
            Logged::Plan(p) => (&p.site_id, p.structure_version),
            Logged::Report(r) => (&r.site_id, r.structure_version),
        };
        let site = match site.take() {
            Some(s) if &s.id == site_id => site.insert(s),
            _ => {
                let s = c.get_site(pb::GetSiteRequest { site_id: site_id.clone() }).await.with_context(|| format!("recording: GetSite {site_id}"))?;
                site.insert(s.into_inner())
            }
        };
        if terrain.as_ref().is_none_or(|(v, _)| *v != version) {
            let st = c
                .get_structure(pb::GetStructureRequest { site_id: site.id.clone(), version: Some(version) })
                .await
                .with_context(|| format!("recording: GetStructure {} v{version}", site.id))?
                .into_inner();
            let map = st.height_map.with_context(|| format!("recording: structure v{version} of site {} has no height map", site.id))?;
            log_site(rec, site, &map, version)?;
            terrain = Some((version, map));
            counts.versions += 1;
        }
        let map = terrain.as_ref().map(|(_, m)| m);
        match event {
            Logged::Gap(g) => {
                if gaps.insert(g.structure_version) {
                    log_gap(rec, &g)?;
                    counts.gaps += 1;
                }
            }
            Logged::Plan(p) => {
                let stone = match p.stone_id.as_str() {
                    "" => None,
                    id => {
                        let (s, new) = stone(&mut c, &mut stones, id).await?;
                        if new {
                            log_stone(rec, s)?;
                            counts.stones += 1;
                        }
                        Some(s)
                    }
                };
                log_plan(rec, &p, stone, site, map, drawn_poses)?;
                drawn_poses = p.poses.len();
                counts.plans += 1;
            }
            Logged::Report(r) => {
                // The loop reports only on plans it made, so the stone is
                // known (and logged) already.
                let (s, _) = stone(&mut c, &mut stones, &r.stone_id).await?;
                log_placement(rec, &r, s)?;
                counts.placements += 1;
            }
        }
    }
    Ok(counts)
}

/// Stone `id` with its meshes, fetched the first time it is asked for
/// (then `true`).
async fn stone<'a>(c: &mut PlannerClient<Conn>, stones: &'a mut HashMap<String, pb::Stone>, id: &str) -> Result<(&'a pb::Stone, bool)> {
    let new = !stones.contains_key(id);
    if new {
        let s = c.get_stone(pb::GetStoneRequest { stone_id: id.to_string(), summary_only: false }).await.with_context(|| format!("recording: GetStone {id}"))?;
        stones.insert(id.to_string(), s.into_inner());
    }
    let s = stones.get(id).with_context(|| format!("recording: stone {id} went missing"))?;
    Ok((s, new))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(nx: u32, ny: u32, cell: f64, origin: (f64, f64), f: impl Fn(u32, u32) -> f64) -> pb::HeightMap {
        let heights = (0..ny).flat_map(|iy| (0..nx).map(move |ix| (ix, iy))).map(|(ix, iy)| f(ix, iy)).collect();
        pb::HeightMap { nx, ny, cell, origin_x: origin.0, origin_y: origin.1, heights }
    }

    #[test]
    fn the_terrain_mesh_has_a_vertex_at_each_cell_centre_and_two_triangles_a_quad() {
        let h = map(5, 4, 0.1, (1.0, -2.0), |ix, iy| 0.01 * f64::from(ix) + 0.02 * f64::from(iy));
        let m = terrain_mesh(&h).unwrap();
        assert_eq!(m.positions.len(), 20);
        assert_eq!(m.triangles.len(), 2 * 4 * 3);
        assert_eq!(m.normals.len(), 20);
        assert_eq!(m.colors.len(), 20);
        for iy in 0..4 {
            for ix in 0..5 {
                let p = m.positions[(iy * 5 + ix) as usize];
                let want = [1.0 + 0.1 * f64::from(ix), -2.0 + 0.1 * f64::from(iy), h.heights[(iy * 5 + ix) as usize]];
                for k in 0..3 {
                    assert!((f64::from(p[k]) - want[k]).abs() < 1e-6, "vertex ({ix}, {iy}) at {p:?}, want {want:?}");
                }
            }
        }
        // Every index in range, every triangle counter-clockwise from above.
        for t in &m.triangles {
            assert!(t.iter().all(|&i| (i as usize) < m.positions.len()));
            let [a, b, c] = t.map(|i| m.positions[i as usize]);
            let cross_z = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
            assert!(cross_z > 0.0, "triangle {t:?} is clockwise from above");
        }
        // A plane tilted up along +x and +y: normals lean back.
        assert!(m.normals.iter().all(|n| n[2] > 0.9 && n[0] < 0.0 && n[1] < 0.0));
    }

    #[test]
    fn terrain_colours_run_from_the_lowest_to_the_highest_cell() {
        let h = map(4, 3, 0.05, (0.0, 0.0), |ix, iy| f64::from(ix * 3 + iy) * 0.01 - 0.03);
        let m = terrain_mesh(&h).unwrap();
        let lo = h.heights.iter().position(|&z| z == -0.03).unwrap();
        let hi = h.heights.iter().position(|&z| (z - 0.08).abs() < 1e-12).unwrap();
        let ramp_colour = |c: [u8; 3]| [c[0], c[1], c[2], 255];
        assert_eq!(m.colors[lo], ramp_colour(colours::TERRAIN_RAMP[0]));
        assert_eq!(m.colors[hi], ramp_colour(colours::TERRAIN_RAMP[4]));
        // Every colour between the ramp's stops, channel by channel.
        for c in &m.colors {
            assert_eq!(c[3], 255);
            for k in 0..3 {
                let (min, max) = colours::TERRAIN_RAMP.iter().fold((255, 0), |(a, b), s| (a.min(s[k]), b.max(s[k])));
                assert!((min..=max).contains(&c[k]), "colour {c:?} outside the ramp");
            }
        }
        assert_eq!(ramp(0.5), ramp_colour(colours::TERRAIN_RAMP[2]));
        assert_eq!(ramp(-1.0), ramp(0.0));
        assert_eq!(ramp(2.0), ramp(1.0));
        assert_eq!(ramp(f64::NAN), ramp(0.0));
        // A flat map is one colour, and a single row has no triangles.
        let flat = terrain_mesh(&map(3, 3, 0.1, (0.0, 0.0), |_, _| 0.2)).unwrap();
        assert!(flat.colors.iter().all(|&c| c == flat.colors[0]));
        assert_eq!(terrain_mesh(&map(6, 1, 0.1, (0.0, 0.0), |_, _| 0.0)).unwrap().triangles.len(), 0);
    }

    #[test]
    fn bad_height_maps_and_meshes_are_errors_not_panics() {
        let mut h = map(3, 3, 0.1, (0.0, 0.0), |_, _| 0.0);
        h.heights.pop();
        assert!(terrain_mesh(&h).unwrap_err().to_string().contains("8 heights for 3 x 3"));
        let mut h = map(3, 3, 0.1, (0.0, 0.0), |_, _| 0.0);
        h.heights[4] = f64::NAN;
        assert!(terrain_mesh(&h).is_err());
        assert!(terrain_mesh(&map(3, 3, 0.0, (0.0, 0.0), |_, _| 0.0)).is_err());
        let m = pb::Mesh { vertices: vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0], triangles: vec![0, 1, 3] };
        let e = api_mesh(&m, "stone s seed mesh").unwrap_err().to_string();
        assert!(e.contains("triangle 0 indexes vertex 3") && e.contains("3 vertices"), "{e}");
        assert!(api_mesh(&pb::Mesh { vertices: vec![0.0; 4], triangles: vec![] }, "m").is_err());
        assert!(api_mesh(&pb::Mesh { vertices: vec![0.0; 9], triangles: vec![0, 1] }, "m").is_err());
        let zero = pb::Pose { position: None, orientation: Some(pb::Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 0.0 }) };
        assert!(transform(&zero, "pose").is_err());
        assert!(height_at(&pb::HeightMap::default(), 0.0, 0.0).is_none());
    }

    #[test]
    fn the_gap_mesh_covers_the_quads_whose_four_cells_have_a_gap() {
        // u = h + 5 cm over cells 1..=3 x 1..=2 of a 6 x 5 map: the 2 x 1
        // quads between their centres, at the height of u.
        let h = map(6, 5, 0.1, (0.0, 0.0), |ix, _| 0.01 * f64::from(ix));
        let gap = map(6, 5, 0.1, (0.0, 0.0), |ix, iy| if (1..=3).contains(&ix) && (1..=2).contains(&iy) { 0.05 } else { 0.0 });
        let mars = pb::HeightMap { heights: h.heights.iter().zip(&gap.heights).map(|(a, b)| a + b).collect(), ..h.clone() };
        let g = pb::MarsGap { mars: Some(mars.clone()), gap: Some(gap.clone()), ..Default::default() };
        let m = gap_mesh(&g).unwrap();
        assert_eq!(m.triangles.len(), 2 * 2);
        for &i in m.triangles.iter().flatten() {
            let (ix, iy) = (i % 6, i / 6);
            assert!((1..=3).contains(&ix) && (1..=2).contains(&iy), "vertex ({ix}, {iy}) outside the gap");
            assert!((f64::from(m.positions[i as usize][2]) - mars.heights[i as usize]).abs() < 1e-6);
        }
        // One cell alone, or a gap below the drawing tolerance: nothing.
        let one = map(6, 5, 0.1, (0.0, 0.0), |ix, iy| if (ix, iy) == (2, 2) { 0.05 } else { 0.0 });
        assert!(gap_mesh(&pb::MarsGap { gap: Some(one), ..g.clone() }).unwrap().triangles.is_empty());
        let thin = pb::HeightMap { heights: gap.heights.iter().map(|z| z * 0.01).collect(), ..gap };
        assert!(gap_mesh(&pb::MarsGap { gap: Some(thin), ..g.clone() }).unwrap().triangles.is_empty());
        // Grids that differ are refused.
        let small = map(5, 5, 0.1, (0.0, 0.0), |_, _| 0.0);
        assert!(gap_mesh(&pb::MarsGap { gap: Some(small), ..g }).is_err());
    }

    #[test]
    fn heights_between_centres_are_bilinear_and_clamped_outside() {
        let h = map(3, 2, 0.1, (0.0, 0.0), |ix, iy| f64::from(ix) * 0.1 + f64::from(iy) * 0.01);
        let z = |x, y| height_at(&h, x, y).unwrap();
        assert!((z(0.05, 0.0) - 0.05).abs() < 1e-12);
        assert!((z(0.2, 0.1) - 0.21).abs() < 1e-12);
        assert!((z(0.15, 0.05) - 0.155).abs() < 1e-12);
        assert!((z(-1.0, -1.0) - 0.0).abs() < 1e-12);
        assert!((z(9.0, 9.0) - 0.21).abs() < 1e-12);
    }

    #[test]
    fn ranks_go_from_green_to_red_and_every_stage_has_a_class() {
        assert_eq!(rank_colour(1, 5, 255), [40, 220, 40, 255]);
        assert_eq!(rank_colour(5, 5, 255), [240, 40, 40, 255]);
        assert_eq!(rank_colour(1, 1, 255), [40, 220, 40, 255]);
        assert_eq!(rank_colour(3, 5, 10), [140, 130, 40, 10]);
        let all = stages();
        assert_eq!(all.len(), 17);
        assert_eq!(all.first(), Some(&pb::CandidateStage::Unspecified));
        assert_eq!(all.last(), Some(&pb::CandidateStage::SettleDrop));
        assert!(stage_class(pb::CandidateStage::Unspecified).is_none());
        assert!(all[1..].iter().all(|&s| stage_class(s).is_some()));
        assert_eq!(stage_class(pb::CandidateStage::Ranked), Some(("ranked", [30, 230, 30])));
    }

    /// A unit tetrahedron, as the API sends a stone.
    fn tetra() -> pb::Mesh {
        pb::Mesh { vertices: vec![0.0, 0.0, 0.0, 0.02, 0.0, 0.0, 0.0, 0.02, 0.0, 0.0, 0.0, 0.02], triangles: vec![0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3] }
    }

    #[test]
    fn a_small_recording_is_written_as_an_rrd_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("plan.rrd");
        let h = map(6, 5, 0.05, (0.0, 0.0), |ix, _| 0.01 * f64::from(ix));
        let site = pb::Site {
            id: "site-1".into(),
            robot: Some(pb::RobotModel { length: 0.1, width: 0.08, ..Default::default() }),
            start: Some(pb::Pose2D { x: 0.05, y: 0.1, yaw: 0.3 }),
            target: Some(pb::TargetArea {
                area: Some(pb::target_area::Area::Polygon(pb::Polygon {
                    vertices: vec![pb::Vec2 { x: 0.2, y: 0.05 }, pb::Vec2 { x: 0.25, y: 0.05 }, pb::Vec2 { x: 0.25, y: 0.15 }],
                })),
            }),
            nx: 6,
            ny: 5,
            cell: 0.05,
            structure_version: 2,
            ..Default::default()
        };
        let gap_heights = map(6, 5, 0.05, (0.0, 0.0), |ix, iy| if ix == 3 && iy == 2 { 0.01 } else { 0.0 });
        let gap = pb::MarsGap {
            site_id: "site-1".into(),
            structure_version: 2,
            target: Some(pb::Vec2 { x: 0.15, y: 0.1 }),
            target_cell: 2 * 6 + 3,
            corridor: Some(pb::Corridor { centerline: vec![pb::Vec2 { x: 0.05, y: 0.1 }, pb::Vec2 { x: 0.15, y: 0.1 }], half_width: 0.05, cells: vec![] }),
            mars: Some(pb::HeightMap { heights: h.heights.iter().zip(&gap_heights.heights).map(|(a, b)| a + b).collect(), ..h.clone() }),
            gap: Some(gap_heights),
            ..Default::default()
        };
        let stone = pb::Stone { id: "stone-1".into(), mesh: Some(tetra()), samples: vec![tetra(), tetra()], ..Default::default() };
        let pose = pb::Pose { position: Some(pb::Vec3 { x: 0.15, y: 0.1, z: 0.04 }), orientation: Some(pb::Quaternion { x: 0.0, y: 0.0, z: 0.38268343, w: 0.92387953 }) };
        let plan = pb::DepositionPlan {
            id: "plan-1".into(),
            site_id: "site-1".into(),
            structure_version: 2,
            stone_id: "stone-1".into(),
            poses: vec![pb::RankedPose {
                rank: 1,
                rest_pose: Some(pose),
                release_pose: Some(pose),
                stand_pose: Some(pb::Pose2D { x: 0.08, y: 0.1, yaw: 0.0 }),
                drive_path: Some(pb::Path { poses: vec![pb::Pose2D { x: 0.05, y: 0.1, yaw: 0.3 }, pb::Pose2D { x: 0.08, y: 0.1, yaw: 0.0 }], length: 0.03 }),
                ..Default::default()
            }],
            candidates: vec![
                pb::Candidate { sample_point: Some(pb::Vec3 { x: 0.15, y: 0.1, z: 0.03 }), init_index: 0, stage: pb::CandidateStage::Ranked as i32, rank: 1, ..Default::default() },
                pb::Candidate { sample_point: Some(pb::Vec3 { x: 0.15, y: 0.1, z: 0.03 }), init_index: 1, stage: pb::CandidateStage::AboveMars as i32, ..Default::default() },
            ],
            ..Default::default()
        };
        save_plan(&path, &site, &h, &gap, Some(&stone), &plan).unwrap();
        let report = pb::PlacementReport { id: "placement-1".into(), stone_id: "stone-1".into(), sequence: 1, structure_version: 3, intended: Some(pose), observed: Some(pose), ..Default::default() };
        let path2 = dir.path().join("placement.rrd");
        {
            let rec = create(&path2).unwrap();
            log_placement(&rec, &report, &stone).unwrap();
            // A plan with poses needs its stone; a mismatched one is refused.
            assert!(log_plan(&rec, &plan, None, &site, None, 0).is_err());
            let other = pb::Stone { id: "stone-2".into(), ..stone.clone() };
            assert!(log_plan(&rec, &plan, Some(&other), &site, None, 0).is_err());
            // A plan without poses (none found) needs no stone, and clears
            // the poses drawn before.
            let empty = pb::DepositionPlan { poses: vec![], stone_id: String::new(), ..plan.clone() };
            log_plan(&rec, &empty, None, &site, Some(&h), 1).unwrap();
        }
        for p in [&path, &path2] {
            let bytes = std::fs::read(p).unwrap();
            assert!(bytes.len() > 100, "{} holds {} bytes", p.display(), bytes.len());
            // The RRD stream header starts with the FourCC of re_log_encoding.
            assert_eq!(&bytes[..4], b"RRF2", "{} does not start with Rerun's magic", p.display());
        }
    }
}
