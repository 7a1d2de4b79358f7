"""3-D recordings of sites, gaps, stones, plans and builds with Rerun.

Needs the optional extra: ``pip install './python[viz]'`` (``rerun-sdk`` and
``rerun-notebook``, version 0.36.3, the same as the Rust side's
``--rerun``). The entity layout is docs/VISUALIZE.md's::

    import cairn, cairn.viz as viz
    rec = viz.recording("my-plan", path="plan.rrd")   # or none: in memory
    viz.log_site(rec, site, client.get_structure(site.id))
    viz.log_gap(rec, client.get_mars_gap(site.id))
    viz.log_stone(rec, stone)
    viz.log_plan(rec, plan, stone, site)
    rec.disconnect()                                    # finishes the file

A recording kept in memory (no ``path``) buffers what is logged until
``rec.notebook_show()`` opens the viewer inline in Jupyter and hands it
everything so far. A recording saved to a file sends nothing to a viewer
opened later, so a notebook that wants both makes two.

:func:`log_history` replays a whole site from the server (every structure
version, plan and placement) on the ``structure_version`` timeline.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import numpy as np

from cairn import convert, pb

try:
    import rerun as rr
except ImportError as e:  # pragma: no cover - exercised without the extra
    raise ImportError(
        "cairn.viz needs Rerun: pip install './python[viz]' (rerun-sdk==0.36.3 and rerun-notebook==0.36.3)"
    ) from e

if TYPE_CHECKING:
    from cairn.client import Client

#: The Rerun version this module and the Rust ``--rerun`` feature write.
RERUN_VERSION = "0.36.3"

#: The timeline every entity is logged on.
TIMELINE = "structure_version"

#: Gap cells shallower than this are not drawn, metres.
GAP_DRAW_TOLERANCE = 1e-3

#: Height of the robot footprint boxes, metres.
ROBOT_BOX_HEIGHT = 0.05

#: Ranked poses drawn by the last plan of each recording (by recording id),
#: so that the next plan clears the ones it does not redraw.
_PLAN_RANKS: dict[str, int] = {}

_VIRIDIS = np.array(
    [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]],
    dtype=np.float64,
)

#: Label and colour of every CandidateStage (class ids are the enum's
#: numbers).
STAGE_CLASSES: dict[int, tuple[str, tuple[int, int, int]]] = {
    pb.CANDIDATE_STAGE_NO_CONTACT: ("no contact", (120, 120, 120)),
    pb.CANDIDATE_STAGE_OFF_MAP: ("off map", (90, 90, 90)),
    pb.CANDIDATE_STAGE_FELL_THROUGH: ("fell through", (140, 70, 20)),
    pb.CANDIDATE_STAGE_LEFT_PATCH: ("left its patch", (200, 120, 40)),
    pb.CANDIDATE_STAGE_UNSETTLED: ("unsettled", (230, 160, 0)),
    pb.CANDIDATE_STAGE_OUTSIDE_CORRIDOR: ("outside the corridor", (160, 60, 160)),
    pb.CANDIDATE_STAGE_ABOVE_MARS: ("above u", (220, 40, 40)),
    pb.CANDIDATE_STAGE_MOVED_STONE: ("moved a placed stone", (250, 110, 170)),
    pb.CANDIDATE_STAGE_FILTER_1: ("dropped at level 1 (kinematics)", (80, 140, 230)),
    pb.CANDIDATE_STAGE_FILTER_2: ("dropped at level 2 (distance)", (60, 170, 230)),
    pb.CANDIDATE_STAGE_FILTER_3: ("dropped at level 3 (functionality)", (40, 200, 220)),
    pb.CANDIDATE_STAGE_FILTER_4: ("dropped at level 4 (MARS)", (40, 210, 170)),
    pb.CANDIDATE_STAGE_FILTER_5: ("dropped at level 5 (dynamics)", (60, 200, 110)),
    pb.CANDIDATE_STAGE_RANKED: ("ranked", (30, 230, 30)),
    pb.CANDIDATE_STAGE_CUT_OFF_REACH: ("ranked, then dropped: would cut off the arm's reach", (150, 150, 40)),
    pb.CANDIDATE_STAGE_SETTLE_DROP: ("dropped before level 1: falls too far from the release", (110, 90, 200)),
}


def recording(name: str = "cairn", path: str | None = None, *, recording_id: str | None = None) -> rr.RecordingStream:
    """A new recording; saved to ``path`` (an ``.rrd`` file) when given,
    otherwise kept in memory for :meth:`rerun.RecordingStream.notebook_show`."""
    rec = rr.RecordingStream(name, recording_id=recording_id)
    if path is not None:
        rec.save(path)
    return rec


def height_colors(z: np.ndarray, lo: float | None = None, hi: float | None = None) -> np.ndarray:
    """RGB ``uint8`` colours ``(n, 3)`` of heights on a viridis ramp from
    ``lo`` (default the lowest) to ``hi`` (default the highest)."""
    z = np.asarray(z, dtype=np.float64).ravel()
    if z.size == 0:
        return np.zeros((0, 3), dtype=np.uint8)
    lo = float(z.min()) if lo is None else lo
    hi = float(z.max()) if hi is None else hi
    s = np.clip((z - lo) / (hi - lo), 0.0, 1.0) if hi > lo else np.zeros_like(z)
    f = s * (len(_VIRIDIS) - 1)
    i = np.minimum(f.astype(int), len(_VIRIDIS) - 2)
    w = (f - i)[:, None]
    return np.round(_VIRIDIS[i] * (1 - w) + _VIRIDIS[i + 1] * w).astype(np.uint8)


def grid_mesh(height_map: pb.HeightMap, keep: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The height map as a triangle mesh: one vertex per cell at its centre,
    two triangles per square of four neighbouring cells (counter-clockwise
    seen from above). ``keep`` (``(ny, nx)`` booleans) keeps only the
    squares whose four cells are all kept. Returns ``(vertices (n, 3),
    triangles (m, 3))``."""
    z = convert.height_map_to_array(height_map)
    ny, nx = z.shape
    if nx < 2 or ny < 2:
        raise ValueError(f"height map {nx} x {ny}: a mesh needs at least 2 x 2 cells")
    xs, ys = convert.height_map_coords(height_map)
    gx, gy = np.meshgrid(xs, ys)
    vertices = np.column_stack([gx.ravel(), gy.ravel(), z.ravel()])
    iy, ix = np.meshgrid(np.arange(ny - 1), np.arange(nx - 1), indexing="ij")
    a = (iy * nx + ix).ravel()
    b, c, d = a + 1, a + nx + 1, a + nx
    if keep is not None:
        k = np.asarray(keep, dtype=bool).reshape(ny, nx)
        sq = (k[:-1, :-1] & k[:-1, 1:] & k[1:, :-1] & k[1:, 1:]).ravel()
        a, b, c, d = a[sq], b[sq], c[sq], d[sq]
    triangles = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return vertices, triangles.astype(np.uint32)


def _height_at(height_map: pb.HeightMap, x: float, y: float) -> float:
    """The height of the cell nearest ``(x, y)`` (clamped to the map)."""
    ix = int(np.clip(round((x - height_map.origin_x) / height_map.cell), 0, height_map.nx - 1))
    iy = int(np.clip(round((y - height_map.origin_y) / height_map.cell), 0, height_map.ny - 1))
    return float(height_map.heights[iy * height_map.nx + ix])


def _time(rec: rr.RecordingStream, version: int | None) -> None:
    if version is not None:
        rec.set_time(TIMELINE, sequence=int(version))


def _height_map(structure: pb.Structure | pb.HeightMap) -> pb.HeightMap:
    return structure.height_map if isinstance(structure, pb.Structure) else structure


def _footprint(robot: pb.RobotModel, pose: pb.Pose2D, ground: float) -> rr.Boxes3D:
    half = [robot.length / 2, robot.width / 2, ROBOT_BOX_HEIGHT / 2]
    return rr.Boxes3D(
        centers=[[pose.x, pose.y, ground + ROBOT_BOX_HEIGHT / 2]],
        half_sizes=[half],
        rotation_axis_angles=[rr.RotationAxisAngle(axis=[0, 0, 1], radians=pose.yaw)],
        colors=[[200, 200, 220]],
        radii=[0.0015],
        fill_mode="majorwireframe",
    )


def log_site(rec: rr.RecordingStream, site: pb.Site, structure: pb.Structure | pb.HeightMap) -> None:
    """The terrain (``site/terrain``), the target area and the robot at its
    start, at the structure's version (a bare HeightMap: the site's
    latest)."""
    hm = _height_map(structure)
    version = structure.version if isinstance(structure, pb.Structure) else site.structure_version
    rec.log("site", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    _time(rec, version)
    vertices, triangles = grid_mesh(hm)
    rec.log("site/terrain", rr.Mesh3D(vertex_positions=vertices, triangle_indices=triangles, vertex_colors=height_colors(vertices[:, 2])))
    which = site.target.WhichOneof("area")
    if which == "polygon":
        v = [(p.x, p.y, _height_at(hm, p.x, p.y) + 0.002) for p in site.target.polygon.vertices]
        rec.log("site/target", rr.LineStrips3D([v + v[:1]], colors=[[255, 80, 80]], radii=[0.001]))
    elif which == "cells":
        xs, ys = convert.height_map_coords(hm)
        pts = [(xs[i % hm.nx], ys[i // hm.nx], hm.heights[i] + 0.002) for i in site.target.cells.indices if i < hm.nx * hm.ny]
        rec.log("site/target", rr.Points3D(pts, colors=[[255, 80, 80]], radii=[hm.cell / 3]))
    rec.log("site/start", _footprint(site.robot, site.start, _height_at(hm, site.start.x, site.start.y)))


def log_gap(rec: rr.RecordingStream, gap: pb.MarsGap) -> None:
    """The MARS surface u over the gap (``site/gap/mars``), the corridor's
    centre line and t*, at the gap's structure version."""
    _time(rec, gap.structure_version)
    g = convert.height_map_to_array(gap.gap)
    vertices, triangles = grid_mesh(gap.mars, g > GAP_DRAW_TOLERANCE)
    if len(triangles):
        rec.log("site/gap/mars", rr.Mesh3D(vertex_positions=vertices, triangle_indices=triangles, albedo_factor=[60, 120, 255, 90]))
    else:
        rec.log("site/gap/mars", rr.Clear(recursive=False))
    line = [(p.x, p.y, _height_at(gap.mars, p.x, p.y) + 0.002) for p in gap.corridor.centerline]
    if len(line) >= 2:
        rec.log("site/gap/corridor", rr.LineStrips3D([line], colors=[[255, 255, 255]], radii=[0.0015]))
    if gap.HasField("target"):
        t = gap.target
        rec.log("site/gap/target", rr.Points3D([(t.x, t.y, _height_at(gap.mars, t.x, t.y))], colors=[[255, 40, 40]], radii=[0.006]))


def _mesh(m: pb.Mesh, **kw: Any) -> rr.Mesh3D:
    vertices, triangles = convert.mesh_to_arrays(m)
    if len(triangles) and (triangles.min() < 0 or triangles.max() >= len(vertices)):
        raise ValueError(f"mesh: a triangle names vertex {int(triangles.max())} of {len(vertices)}")
    return rr.Mesh3D(vertex_positions=vertices, triangle_indices=triangles.astype(np.uint32), **kw)


def log_stone(rec: rr.RecordingStream, stone: pb.Stone) -> None:
    """The stone's seed mesh and its mesh samples (its Monte Carlo shapes),
    body frame, under ``stones/<id>`` (static: a stone does not change)."""
    if not stone.mesh.vertices:
        raise ValueError(f"stone {stone.id}: no mesh (fetch it with summary_only=False)")
    rec.log(f"stones/{stone.id}", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(f"stones/{stone.id}/seed", _mesh(stone.mesh, albedo_factor=[170, 160, 150]), static=True)
    for k, m in enumerate(stone.samples):
        rec.log(f"stones/{stone.id}/samples/{k}", _mesh(m, albedo_factor=[150, 150, 200, 110]), static=True)


def rank_color(fraction: float) -> list[int]:
    """Green (0: the best) to red (1)."""
    f = float(np.clip(fraction, 0.0, 1.0))
    return [int(round(40 + 200 * f)), int(round(220 - 180 * f)), 40]


def _transform(pose: pb.Pose) -> rr.Transform3D:
    q = pose.orientation
    return rr.Transform3D(translation=convert.to_array(pose.position), quaternion=rr.Quaternion(xyzw=[q.x, q.y, q.z, q.w]))


def log_plan(
    rec: rr.RecordingStream,
    plan: pb.DepositionPlan,
    stone: pb.Stone,
    site: pb.Site,
    structure: pb.Structure | pb.HeightMap | None = None,
    *,
    color_by: str = "rank",
) -> None:
    """A plan under ``site/plan`` at the version it was made for, replacing
    the previous one (poses it does not redraw are cleared): each ranked pose's stone at the
    release pose (a ghost) and at the predicted rest pose, the robot at its
    stand pose and the drive there, and the search's candidates coloured
    by how far they got (with ``include_candidates``). ``color_by`` is
    ``"rank"`` or ``"success"`` (level 5's success probability).
    ``structure`` (the map the plan was made on) lifts the drive onto the
    terrain."""
    if color_by not in ("rank", "success"):
        raise ValueError(f"color_by: 'rank' or 'success', not {color_by!r}")
    if plan.stone_id and stone.id != plan.stone_id:
        raise ValueError(f"stone {stone.id}: the plan is for stone {plan.stone_id}")
    _time(rec, plan.structure_version)
    # Clear what the previous plan drew and this one does not overwrite.
    # Not one recursive clear of site/plan: the viewer (0.36) applies a
    # clear to the transforms logged at the same time after it, and the
    # stones would be drawn at the origin.
    key = rec.get_recording_id()
    for rank in range(len(plan.poses) + 1, _PLAN_RANKS.get(key, 0) + 1):
        rec.log(f"site/plan/pose_{rank}", rr.Clear(recursive=True))
    _PLAN_RANKS[key] = len(plan.poses)
    rec.log("site/plan", rr.AnnotationContext([(k, label, color) for k, (label, color) in STAGE_CLASSES.items()]))
    hm = _height_map(structure) if structure is not None else None
    n = max(len(plan.poses) - 1, 1)
    for r in plan.poses:
        f = (r.rank - 1) / n if color_by == "rank" else 1.0 - r.success_probability
        color = rank_color(f)
        base = f"site/plan/pose_{r.rank}"
        rec.log(f"{base}/release", _transform(r.release_pose))
        rec.log(f"{base}/release", _mesh(stone.mesh, albedo_factor=color + [70]))
        rec.log(f"{base}/rest", _transform(r.rest_pose))
        rec.log(f"{base}/rest", _mesh(stone.mesh, albedo_factor=color))
        ground = _height_at(hm, r.stand_pose.x, r.stand_pose.y) if hm is not None else 0.0
        rec.log(f"{base}/stand", _footprint(site.robot, r.stand_pose, ground))
        drive = [(p.x, p.y, (_height_at(hm, p.x, p.y) if hm is not None else 0.0) + 0.01) for p in r.drive_path.poses]
        if len(drive) >= 2:
            rec.log(f"{base}/drive", rr.LineStrips3D([drive], colors=[color], radii=[0.002]))
        else:
            rec.log(f"{base}/drive", rr.Clear(recursive=False))
    if plan.candidates:
        pts = np.array([[c.sample_point.x, c.sample_point.y, c.sample_point.z + 0.002 * c.init_index] for c in plan.candidates])
        rec.log("site/plan/candidates", rr.Points3D(pts, class_ids=[c.stage for c in plan.candidates], radii=[0.0015]))
    else:
        rec.log("site/plan/candidates", rr.Clear(recursive=False))


def log_placement(rec: rr.RecordingStream, report: pb.PlacementReport, stone: pb.Stone) -> None:
    """A placement report's intended and observed poses (the stone's mesh
    at each) under ``site/placements/<sequence>``, at the structure version
    the report made."""
    _time(rec, report.structure_version)
    base = f"site/placements/{report.sequence}"
    placed = report.outcome == pb.PLACEMENT_OUTCOME_PLACED
    rec.log(f"{base}/intended", _transform(report.intended))
    rec.log(f"{base}/intended", _mesh(stone.mesh, albedo_factor=[255, 255, 255, 60]))
    if report.HasField("observed"):
        rec.log(f"{base}/observed", _transform(report.observed))
        rec.log(f"{base}/observed", _mesh(stone.mesh, albedo_factor=[170, 160, 150] if placed else [230, 60, 60]))


def log_history(rec: rr.RecordingStream, client: Client, site_id: str, *, plans: bool = True) -> int:
    """Replay a site from the server on the ``structure_version`` timeline:
    the terrain at every structure version, every placement report with its
    stone, and (``plans``) the plan each report came from, logged at the
    version it was made for. Returns the number of placements logged."""
    site = client.get_site(site_id)
    reports = list(client.iter_placements(site_id))
    stones: dict[str, pb.Stone] = {}
    for report in reports:
        if report.stone_id not in stones:
            stones[report.stone_id] = client.get_stone(report.stone_id)
    made_at: dict[int, list[tuple[pb.DepositionPlan, pb.Stone]]] = {}
    if plans:
        for report in reports:
            if report.plan_id:
                plan = client.get_plan(report.plan_id)
                made_at.setdefault(plan.structure_version, []).append((plan, stones[report.stone_id]))
    # One structure at a time, each fetched once, with the plans made on it.
    for v in range(1, site.structure_version + 1):
        structure = client.get_structure(site_id, v)
        log_site(rec, site, structure)
        for plan, stone in made_at.get(v, []):
            log_plan(rec, plan, stone, site, structure)
    for report in reports:
        log_placement(rec, report, stones[report.stone_id])
    return len(reports)


def record_plan(client: Client, plan: pb.DepositionPlan, path: str | None = None, *, name: str = "cairn-plan") -> rr.RecordingStream:
    """A recording of one plan with everything around it: the site at the
    plan's structure version, the MARS gap, the stone and the plan. Saved
    to ``path`` when given (``disconnect()`` the recording to finish the
    file), else in memory."""
    rec = recording(name, path)
    site = client.get_site(plan.site_id)
    structure = client.get_structure(plan.site_id, plan.structure_version)
    log_site(rec, site, structure)
    log_gap(rec, client.get_mars_gap(plan.site_id, structure_version=plan.structure_version))
    if plan.stone_id:
        stone = client.get_stone(plan.stone_id)
        log_stone(rec, stone)
        log_plan(rec, plan, stone, site, structure)
    return rec


def entity_paths(path: str) -> set[str]:
    """The entity paths of an ``.rrd`` file (read back with Rerun's own
    reader), without the leading slash."""
    from rerun.experimental import RrdReader

    return {p.lstrip("/") for p in RrdReader(path).stream().collect().schema().entity_paths()}


def timeline_values(path: str, entity: str, timeline: str = TIMELINE) -> list[int]:
    """The sorted distinct ``timeline`` values at which ``entity`` was
    logged in an ``.rrd`` file."""
    from rerun.experimental import RrdReader

    want = "/" + entity.lstrip("/")
    values: set[int] = set()
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != want or timeline not in chunk.timeline_names:
            continue
        batch = chunk.to_record_batch()
        values.update(int(x) for x in batch.column(timeline).to_pylist() if x is not None)
    return sorted(values)


__all__: Iterable[str] = [
    "RERUN_VERSION",
    "STAGE_CLASSES",
    "TIMELINE",
    "entity_paths",
    "grid_mesh",
    "height_colors",
    "log_gap",
    "log_history",
    "log_placement",
    "log_plan",
    "log_site",
    "log_stone",
    "rank_color",
    "record_plan",
    "recording",
    "timeline_values",
]
