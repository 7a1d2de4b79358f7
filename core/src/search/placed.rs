//! The stones already placed on a site, as bodies in the planner's world.
//!
//! The planner's structure is the scanned height map, and the stones placed
//! so far are part of it. To predict a stone that rests on a loose stone,
//! pushes one or leans on one, those stones must be bodies that can move on
//! a terrain without them. [`PlacedWorld::build`] splits the scan so:
//!
//! - **Which stones.** Each stone a placement report saw come to rest (its
//!   registered shape at the report's observed pose), in report order
//!   ([`KnownStone`]).
//! - **Its footprint.** The cells whose centre lies under its hull at that
//!   pose, with the hull's top and bottom there (vertical rays).
//! - **Still there?** The current scan must show it: over its footprint,
//!   the median of (scan - hull top) must be above `-tolerance`. A stone
//!   the scan shows lower than that has been moved since (pushed by a
//!   later stone, say) and its report is stale: it stays part of the map,
//!   frozen, as before ([`LeftInMap::NotSeen`]).
//! - **The terrain without them** (`base`). Under a modelled stone's
//!   footprint, each cell takes the height of the structure the earliest
//!   modelled stone over it was planned on (the scan before it was
//!   placed), never above the current scan, and never above the bottom of
//!   any modelled hull over it less [`BASE_CLEARANCE`]: a stone never
//!   starts inside the terrain (it would be thrown out as soon as it
//!   woke). Where the registered lower half reaches deeper than
//!   the old scan, the base is dug out to fit it: the stone's own shape
//!   wins, so its top, which the scan saw, stays where it is.
//! - **Where scan and stones disagree the other way.** A cell the current
//!   scan shows higher than every modelled hull over it by more than
//!   `tolerance` has something on it that no report explains (a stone the
//!   split left in the map, or one no report mentions). A stone more than
//!   [`COVERED_SHARE`] of whose footprint is such cells is left in the map
//!   too ([`LeftInMap::Covered`]), and the split is made again without it,
//!   until it holds: an unexplained thing on a stone keeps both frozen, as
//!   today, rather than cutting a hole under it.
//! - **Settled first.** The modelled stones are then let settle together
//!   on the base, as the planner's physics has them (one world of the
//!   whole map, the search's settings). Registered shapes are estimates
//!   (the unseen lower half is mirrored), so two stones' hulls may
//!   overlap where the real stones touch, and a stone woken by a candidate
//!   would jump apart from its neighbour and read as pushed. A stone that
//!   moves further than `tolerance` while settling does not rest where its
//!   report saw it on that shape: it stays in the map
//!   ([`LeftInMap::Unstable`]) and the split is made again, up to
//!   [`SETTLE_PASSES`] rounds. The others are bodies at their settled
//!   poses, and a candidate's effect on them is measured from there.
//!
//! A stone that moved after a later stone was placed on it leaves its old
//! shape in the base under that later stone (the old scan is all there
//! is); the check above catches it only where its move shows at its top.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::query::Ray;

use crate::geom::heightmap::HeightMap;
use crate::physics::frame::TerrainPatch;
use crate::physics::sim::{Neighbour, SimSettings, StoneBody, cast_among, displacement, settle_together};

/// A modelled stone more than this share of whose footprint cells the scan
/// shows higher than every modelled hull over them (by more than the
/// tolerance) is covered by something no report explains, and stays in
/// the map. Under a smaller share, those cells are lowered with the rest
/// of its footprint: the few centimetres of the thing there leave the
/// world (a scan's blur of a neighbour's flank, as a rule).
pub const COVERED_SHARE: f64 = 0.25;

/// The first settling steps at the search's step divided by this.
pub const SETTLE_SUBSTEPS: u32 = 3;

/// The first settling runs at most this long, s: a stone that has not come
/// to rest by then is moving, and it is measured where it got to.
pub const SETTLE_SECONDS: f64 = 2.0;

/// At most this many rounds of settling the placed stones and leaving in
/// the map those that moved.
pub const SETTLE_PASSES: usize = 3;

/// The base stays this far under a modelled stone's hull bottom at each
/// cell centre, m: the heightfield's triangles between cell centres may
/// rise a little above the centres' heights, and a hull resting exactly on
/// the heightfield (touching, not overlapping) slides off sideways in
/// rapier (a box on flat ground moved 11 mm). The stones drop onto the
/// base when they settle first.
pub const BASE_CLEARANCE: f64 = 0.001;

/// A stone a placement report saw come to rest.
#[derive(Clone)]
pub struct KnownStone {
    /// The stone's id.
    pub id: String,
    /// Its registered shape as simulated.
    pub body: StoneBody,
    /// Where the report saw it rest, body frame.
    pub pose: Isometry3<f64>,
    /// The structure its placement was planned on (the scan before it was
    /// placed), on the current map's grid.
    pub before: Arc<HeightMap>,
}

/// A stone in the planner's world.
#[derive(Clone)]
pub struct PlacedStone {
    /// The stone's id.
    pub id: String,
    /// Its body.
    pub body: StoneBody,
    /// Where it rests, body frame.
    pub pose: Isometry3<f64>,
    /// The least rectangle of the map cells under it, world x and y, m:
    /// `(min_x, min_y, max_x, max_y)` of its hull's vertices.
    pub bounds: (f64, f64, f64, f64),
}

/// Why a known stone stays part of the map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LeftInMap {
    /// Off the map, or no cell centre under it.
    OffMap,
    /// The current scan does not show it where the report saw it.
    NotSeen,
    /// The scan shows something on it that no report explains.
    Covered,
    /// Settled on the terrain without the placed stones, it moved further
    /// than the tolerance: its registered shape does not rest there.
    Unstable,
}

/// The split of a scan into the placed stones and the terrain without them.
#[derive(Clone)]
pub struct PlacedWorld {
    /// The terrain without the modelled stones, on the map's grid.
    pub base: HeightMap,
    /// The modelled stones, in report order.
    pub stones: Vec<PlacedStone>,
    /// The known stones left in the map, and why.
    pub left_in_map: Vec<(String, LeftInMap)>,
}

/// A hull's footprint on the grid: (cell index, top z, bottom z) of each
/// cell centre under it.
type Footprint = Vec<(usize, f64, f64)>;

/// The footprint of `body` at `pose` on `h`'s grid.
fn footprint(h: &HeightMap, body: &StoneBody, pose: &Isometry3<f64>) -> Footprint {
    let (lo, hi) = bounds(body, pose);
    let (x0, y0) = (h.origin_x, h.origin_y);
    let first = |v: f64, o: f64| ((v - o) / h.cell).ceil().max(0.0) as usize;
    let last = |v: f64, o: f64, n: usize| ((v - o) / h.cell).floor().min(n as f64 - 1.0).max(-1.0) as isize;
    let shape = &*body.shape;
    let (top, bottom) = (pose.translation.vector.z + body.radius + 1.0, pose.translation.vector.z - body.radius - 1.0);
    let mut out = Vec::new();
    let (ix0, iy0) = (first(lo.x, x0), first(lo.y, y0));
    let (ix1, iy1) = (last(hi.x, x0, h.nx), last(hi.y, y0, h.ny));
    for iy in iy0 as isize..=iy1 {
        for ix in ix0 as isize..=ix1 {
            let (x, y) = h.cell_center(ix as usize, iy as usize);
            let down = Ray::new(Point3::new(x, y, top), -Vector3::z());
            let up = Ray::new(Point3::new(x, y, bottom), Vector3::z());
            if let (Some(a), Some(b)) = (shape.cast_ray(pose, &down, f64::MAX, true), shape.cast_ray(pose, &up, f64::MAX, true)) {
                out.push((h.index(ix as usize, iy as usize), top - a, bottom + b));
            }
        }
    }
    out
}

/// The hull's world bounding box at `pose`.
fn bounds(body: &StoneBody, pose: &Isometry3<f64>) -> (Point3<f64>, Point3<f64>) {
    let mut lo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
    let mut hi = -lo;
    for v in body.world_vertices(pose) {
        lo = lo.inf(&v);
        hi = hi.sup(&v);
    }
    (lo, hi)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

impl std::fmt::Debug for KnownStone {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KnownStone").field("id", &self.id).field("pose", &self.pose).finish_non_exhaustive()
    }
}

impl std::fmt::Debug for PlacedWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlacedWorld")
            .field("stones", &self.stones.iter().map(|s| &s.id).collect::<Vec<_>>())
            .field("left_in_map", &self.left_in_map)
            .finish_non_exhaustive()
    }
}

impl PlacedWorld {
    /// Split `h` (the current scan) into the `known` stones (in report
    /// order) and the terrain without them; `tolerance` is how far the
    /// scan and a stone's hull may disagree, m (the module's docs). Known
    /// stones whose `before` map has another grid than `h` stay in the map
    /// as off it.
    pub fn build(h: &HeightMap, known: &[KnownStone], tolerance: f64, settings: &SimSettings) -> Self {
        let same_grid = |m: &HeightMap| m.nx == h.nx && m.ny == h.ny && m.cell == h.cell && m.origin_x == h.origin_x && m.origin_y == h.origin_y;
        let mut left = Vec::new();
        let mut feet: Vec<Option<Footprint>> = known
            .iter()
            .map(|k| {
                let f = footprint(h, &k.body, &k.pose);
                if f.is_empty() || !same_grid(&k.before) {
                    left.push((k.id.clone(), LeftInMap::OffMap));
                    return None;
                }
                if median(f.iter().map(|&(i, top, _)| h.heights[i] - top).collect()) < -tolerance {
                    left.push((k.id.clone(), LeftInMap::NotSeen));
                    return None;
                }
                Some(f)
            })
            .collect();
        let mut pass = 0;
        loop {
            pass += 1;
            Self::uncover(h, known, &mut feet, &mut left, tolerance);
            let base = Self::base(h, known, &feet);
            let modelled: Vec<usize> = (0..known.len()).filter(|&k| feet[k].is_some()).collect();
            let settled = if modelled.is_empty() || h.nx < 2 || h.ny < 2 {
                Vec::new()
            } else {
                let patch = TerrainPatch::from_cells(&base, 0, h.nx - 1, 0, h.ny - 1);
                // In report order, each stone lowered from above onto the
                // base and the stones before it, as the arm set it down:
                // registered shapes overlap where the real stones touch.
                let mut at: Vec<(&StoneBody, Isometry3<f64>)> = Vec::with_capacity(modelled.len());
                for &k in &modelled {
                    let (body, pose) = (&known[k].body, known[k].pose);
                    let lift = 2.0 * body.radius + 0.01;
                    let above = Isometry3::from_parts((pose.translation.vector + Vector3::new(0.0, 0.0, lift)).into(), pose.rotation);
                    let under: Vec<Neighbour> = at.iter().map(|(b, p)| Neighbour { body: b, pose: *p, loose: true }).collect();
                    let down = cast_among(body, &above, &-Vector3::z_axis(), 2.0 * lift, &patch, &under).unwrap_or(pose);
                    at.push((body, down));
                }
                // A stone the others lift further than the tolerance does
                // not fit where it was seen: measured from the report's
                // pose, it moved as much as if it had rolled.
                settle_together(&at, &patch, &Self::settle_settings(settings))
            };
            let unstable: Vec<usize> =
                modelled.iter().zip(&settled).filter(|(k, p)| displacement(&known[**k].body, &known[**k].pose, p) > tolerance).map(|(k, _)| *k).collect();
            if unstable.is_empty() || pass == SETTLE_PASSES {
                let stones = modelled
                    .iter()
                    .zip(&settled)
                    .map(|(&k, pose)| {
                        let (lo, hi) = bounds(&known[k].body, pose);
                        PlacedStone { id: known[k].id.clone(), body: known[k].body.clone(), pose: *pose, bounds: (lo.x, lo.y, hi.x, hi.y) }
                    })
                    .collect();
                return Self { base, stones, left_in_map: left };
            }
            for k in unstable {
                feet[k] = None;
                left.push((known[k].id.clone(), LeftInMap::Unstable));
            }
        }
    }

    /// The settings of the first settling: the search's, at a third of its
    /// step, for at most [`SETTLE_SECONDS`]. A pile of estimated shapes
    /// settles with many contacts at once, and at the search's 0.09 s
    /// stones dropped a few centimetres pass through the terrain (in the
    /// demo's pile of 42, 18 fell out of the world); this runs once per
    /// plan, and with the search's 300 steps it cost 14 s on a pile of 35.
    fn settle_settings(settings: &SimSettings) -> SimSettings {
        let mut fine = settings.clone();
        fine.search.sim_time_step /= SETTLE_SUBSTEPS as f64;
        fine.search.sim_iters = (SETTLE_SECONDS / fine.search.sim_time_step).ceil().clamp(1.0, 1e6) as u32;
        fine.search.settle_steps = fine.search.settle_steps.saturating_mul(SETTLE_SUBSTEPS);
        fine
    }

    /// Leave in the map every modelled stone more than [`COVERED_SHARE`]
    /// of whose footprint the scan shows higher than every modelled hull
    /// over it, until none is.
    fn uncover(h: &HeightMap, known: &[KnownStone], feet: &mut [Option<Footprint>], left: &mut Vec<(String, LeftInMap)>, tolerance: f64) {
        loop {
            let mut top = vec![f64::NEG_INFINITY; h.len()];
            for f in feet.iter().flatten() {
                for &(i, t, _) in f {
                    top[i] = top[i].max(t);
                }
            }
            let covered: Vec<usize> = feet
                .iter()
                .enumerate()
                .filter(|(_, f)| {
                    f.as_ref().is_some_and(|f| {
                        let over = f.iter().filter(|&&(i, _, _)| h.heights[i] > top[i] + tolerance).count();
                        over as f64 > COVERED_SHARE * f.len() as f64
                    })
                })
                .map(|(k, _)| k)
                .collect();
            if covered.is_empty() {
                return;
            }
            for k in covered {
                feet[k] = None;
                left.push((known[k].id.clone(), LeftInMap::Covered));
            }
        }
    }

    /// The terrain without the modelled stones (the module's docs).
    fn base(h: &HeightMap, known: &[KnownStone], feet: &[Option<Footprint>]) -> HeightMap {
        let mut base = h.clone();
        let mut set = vec![false; h.len()];
        for (k, f) in feet.iter().enumerate() {
            for &(i, _, _) in f.iter().flatten() {
                // The footprint and the ring of cells around it: the scan
                // blurs a stone's flank a cell beyond the centres under it.
                let (ix, iy) = h.coords(i);
                for jy in iy.saturating_sub(1)..(iy + 2).min(h.ny) {
                    for jx in ix.saturating_sub(1)..(ix + 2).min(h.nx) {
                        let j = h.index(jx, jy);
                        if !set[j] {
                            // Report order: the first stone over a cell has
                            // the earliest scan before it.
                            base.heights[j] = base.heights[j].min(known[k].before.heights[j]);
                            set[j] = true;
                        }
                    }
                }
            }
        }
        for f in feet.iter().flatten() {
            for &(i, _, bottom) in f {
                base.heights[i] = base.heights[i].min(bottom - BASE_CLEARANCE);
            }
        }
        base
    }

    /// The modelled stones over the rectangle `(min, max)` (world x, y):
    /// loose where the stone's whole extent lies inside it, so that its
    /// support is all on a patch of that extent; fixed where it crosses
    /// the edge.
    pub fn neighbours(&self, min: (f64, f64), max: (f64, f64)) -> Vec<Neighbour<'_>> {
        self.stones
            .iter()
            .filter(|s| s.bounds.2 >= min.0 && s.bounds.0 <= max.0 && s.bounds.3 >= min.1 && s.bounds.1 <= max.1)
            .map(|s| Neighbour {
                body: &s.body,
                pose: s.pose,
                loose: s.bounds.0 >= min.0 && s.bounds.2 <= max.0 && s.bounds.1 >= min.1 && s.bounds.3 <= max.1,
            })
            .collect()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::geom::mesh::TriMesh;

    /// The search's default engine settings.
    pub(crate) fn settings() -> SimSettings {
        SimSettings::from(&crate::params::SearchParams::default())
    }

    /// A box of half extents (m) of stone (2300 kg/m^3) as a body.
    pub(crate) fn box_body(hx: f64, hy: f64, hz: f64) -> StoneBody {
        let mesh = TriMesh::cuboid(hx, hy, hz);
        let mp = mesh.mass_properties(2300.0);
        StoneBody::from_mesh(&mesh, mp.mass, mp.inertia).unwrap()
    }

    /// A box on flat ground, and the scan with it: a plateau over its
    /// footprint.
    fn scene(hx: f64, hy: f64, hz: f64, at: (f64, f64)) -> (HeightMap, KnownStone) {
        let ground = HeightMap::flat(40, 40, 0.005, 0.0);
        let body = box_body(hx, hy, hz);
        let pose = Isometry3::translation(at.0, at.1, hz);
        let scan = HeightMap::from_fn(40, 40, 0.005, |x, y| if (x - at.0).abs() < hx && (y - at.1).abs() < hy { 2.0 * hz } else { 0.0 });
        (scan, KnownStone { id: "s".into(), body, pose, before: Arc::new(ground) })
    }

    /// The base is the scan before the stone (here the flat ground, kept
    /// [`BASE_CLEARANCE`] under the hull's bottom) under the box's
    /// footprint, the scan elsewhere; the box is modelled.
    #[test]
    fn the_base_is_the_scan_before_the_stone_under_it() {
        let (scan, k) = scene(0.02, 0.015, 0.01, (0.1025, 0.1025));
        let w = PlacedWorld::build(&scan, &[k], 0.01, &settings());
        assert_eq!(w.stones.len(), 1);
        assert!(w.left_in_map.is_empty());
        let mut under = 0;
        for i in 0..scan.len() {
            if scan.heights[i] > 0.0 {
                under += 1;
                assert!((w.base.heights[i] + BASE_CLEARANCE).abs() < 1e-12, "cell {i}: {}", w.base.heights[i]);
            } else {
                assert_eq!(w.base.heights[i], 0.0);
            }
        }
        // 0.04 x 0.03 m of 5 mm cells: 8 x 6 centres under the box.
        assert_eq!(under, 48);
        let b = w.stones[0].bounds;
        assert!((b.0 - 0.0825).abs() < 1e-4 && (b.3 - 0.1175).abs() < 1e-4, "{b:?}");
    }

    /// A stone the scan no longer shows (it was pushed away) stays in the
    /// map, and the map stays as it is.
    #[test]
    fn a_stone_the_scan_does_not_show_stays_in_the_map() {
        let (_, k) = scene(0.02, 0.015, 0.01, (0.1025, 0.1025));
        let scan = HeightMap::flat(40, 40, 0.005, 0.0);
        let w = PlacedWorld::build(&scan, &[k], 0.01, &settings());
        assert!(w.stones.is_empty());
        assert_eq!(w.left_in_map, vec![("s".to_string(), LeftInMap::NotSeen)]);
        assert_eq!(w.base.heights, scan.heights);
    }

    /// Something on a stone that no report explains keeps the stone in the
    /// map, rather than cutting a hole under that thing, when it covers
    /// more than a quarter of its footprint (a 2 x 2 cm thing on the 4 x 3
    /// cm box). Over one cell, the box is a body and that cell is lowered
    /// with the rest of its footprint.
    #[test]
    fn an_unexplained_thing_on_a_stone_keeps_it_in_the_map() {
        let (scan, k) = scene(0.02, 0.015, 0.01, (0.1025, 0.1025));
        let mut on = scan.clone();
        for i in 0..on.len() {
            let (x, y) = on.cell_center(on.coords(i).0, on.coords(i).1);
            if (x - 0.1025).abs() < 0.01 && (y - 0.1025).abs() < 0.01 {
                on.heights[i] += 0.03;
            }
        }
        let w = PlacedWorld::build(&on, std::slice::from_ref(&k), 0.01, &settings());
        assert!(w.stones.is_empty());
        assert_eq!(w.left_in_map, vec![("s".to_string(), LeftInMap::Covered)]);
        assert_eq!(w.base.heights, on.heights);
        let mut one = scan.clone();
        let i = one.index(20, 20);
        one.heights[i] += 0.03;
        let w = PlacedWorld::build(&one, &[k], 0.01, &settings());
        assert_eq!((w.stones.len(), w.left_in_map.len()), (1, 0));
        assert!((w.base.heights[i] + BASE_CLEARANCE).abs() < 1e-12);
    }

    /// A stone on top of an earlier one: both modelled, and the base
    /// under both is the scan before the first.
    #[test]
    fn a_stone_on_a_stone_takes_the_scan_before_the_first() {
        let (scan1, first) = scene(0.02, 0.015, 0.01, (0.1025, 0.1025));
        let top = box_body(0.01, 0.01, 0.005);
        let second = KnownStone { id: "t".into(), body: top, pose: Isometry3::translation(0.1025, 0.1025, 0.025), before: Arc::new(scan1.clone()) };
        let mut scan2 = scan1.clone();
        for i in 0..scan2.len() {
            let (x, y) = scan2.cell_center(scan2.coords(i).0, scan2.coords(i).1);
            if (x - 0.1025).abs() < 0.01 && (y - 0.1025).abs() < 0.01 {
                scan2.heights[i] = 0.03;
            }
        }
        let w = PlacedWorld::build(&scan2, &[first, second], 0.01, &settings());
        assert_eq!(w.stones.len(), 2, "{:?}", w.left_in_map);
        assert!(w.base.heights.iter().all(|z| (-BASE_CLEARANCE - 1e-12..=0.0).contains(z)));
        // Over a rectangle that holds the lower box: both loose; over a
        // smaller one, fixed.
        let n = w.neighbours((0.05, 0.05), (0.15, 0.15));
        assert!(n.len() == 2 && n.iter().all(|n| n.loose));
        let n = w.neighbours((0.09, 0.05), (0.15, 0.15));
        assert_eq!(n.iter().filter(|n| n.loose).count(), 1);
        assert!(w.neighbours((0.0, 0.0), (0.05, 0.05)).is_empty());
    }
}
