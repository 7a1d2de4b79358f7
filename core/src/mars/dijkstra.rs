//! MARS in max-plus form over the 16-neighbour stencil: raster sweeps,
//! with a Dijkstra pass as the fallback.
//!
//! The result is `u(x) = max_y [h(y) - s * d_stencil(x, y)]`, with
//! `d_stencil` the graph shortest path inside the region (edge lengths `L`
//! in metres), i.e. the least fixed point above h of
//! `u(x) = max(h(x), max over edges (x, n) of u(n) - s L(x, n))`.
//!
//! - Sweeps: each cell, in raster order and then in reverse, pulls
//!   `u(n) - s L` from the neighbours already visited in that order, until
//!   a forward and a backward sweep both change nothing (see
//!   `Window::mars`).
//! - Dijkstra (after `MAX_SWEEPS` sweeps): every cell starts at its current
//!   value; the highest tentative value is finalised first and pushes
//!   `u(c) - s L(c, n)` on to its neighbours. Values only decrease along
//!   edges, so a popped value is final, as in Dijkstra's shortest paths.
//!   O(N log N) for N region cells.
//!
//! Both only raise u from h, never past the MARS, so where they stop is the
//! MARS.
//!
//! The pass runs on a `Window`: the region's bounding box padded by two
//! cells of "outside", so that neighbour lookups are plain index offsets
//! with no bounds tests, and so that a corridor costs memory in proportion
//! to its box, not to the whole map.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::geom::polyline::point_segment_distance;
use super::stencil::{OFFSETS, edge_length, side_cells};
use crate::geom::HeightMap;

/// Padding around a window's box: the stencil reaches two cells.
const PAD: usize = 2;

/// Raster sweeps before the Dijkstra pass takes over.
pub const MAX_SWEEPS: usize = 12;

/// A region cut out of a height map's grid: its bounding box plus padding,
/// with local row-major indices (which keep the global order).
#[derive(Debug, Clone)]
pub(crate) struct Window {
    /// Global (ix, iy) of local (0, 0); may be negative in the padding.
    x0: i64,
    y0: i64,
    /// Local width (cells along x).
    w: usize,
    /// Local membership, padding false.
    mask: Vec<bool>,
    /// Member cells, local indices, ascending (so global ascending too).
    cells: Vec<u32>,
    /// Their global indices, same order.
    pub(crate) global: Vec<u32>,
}

impl Window {
    fn with_box(ix0: usize, iy0: usize, ix1: usize, iy1: usize) -> Self {
        let w = ix1 - ix0 + 1 + 2 * PAD;
        let ht = iy1 - iy0 + 1 + 2 * PAD;
        Self { x0: ix0 as i64 - PAD as i64, y0: iy0 as i64 - PAD as i64, w, mask: vec![false; w * ht], cells: Vec::new(), global: Vec::new() }
    }

    fn empty() -> Self {
        Self { x0: 0, y0: 0, w: 0, mask: Vec::new(), cells: Vec::new(), global: Vec::new() }
    }

    fn local(&self, ix: usize, iy: usize) -> usize {
        (iy as i64 - self.y0) as usize * self.w + (ix as i64 - self.x0) as usize
    }

    /// Lists the member cells after the mask is set.
    fn collect(&mut self, nx: usize) {
        for l in 0..self.mask.len() {
            if self.mask[l] {
                let gx = (l % self.w) as i64 + self.x0;
                let gy = (l / self.w) as i64 + self.y0;
                self.cells.push(l as u32);
                self.global.push((gy as usize * nx + gx as usize) as u32);
            }
        }
    }

    /// The window of a grid-shaped region.
    pub(crate) fn from_mask(h: &HeightMap, region: &[bool]) -> Self {
        let mut bbox: Option<(usize, usize, usize, usize)> = None;
        for i in (0..h.len()).filter(|&i| region[i]) {
            let (ix, iy) = h.coords(i);
            bbox = Some(match bbox {
                None => (ix, iy, ix, iy),
                Some((a, b, c, d)) => (a.min(ix), b.min(iy), c.max(ix), d.max(iy)),
            });
        }
        let Some((ix0, iy0, ix1, iy1)) = bbox else { return Self::empty() };
        let mut win = Self::with_box(ix0, iy0, ix1, iy1);
        for iy in iy0..=iy1 {
            for ix in ix0..=ix1 {
                if region[h.index(ix, iy)] {
                    let l = win.local(ix, iy);
                    win.mask[l] = true;
                }
            }
        }
        win.collect(h.nx);
        win
    }

    /// The window of the cells whose centres lie within `half_width`
    /// (inclusive, to 1e-12 m) of the polyline; see `Corridor`.
    pub(crate) fn from_polyline(h: &HeightMap, polyline: &[(f64, f64)], half_width: f64) -> Self {
        let segments: Vec<((f64, f64), (f64, f64))> = match polyline {
            [] => Vec::new(),
            [p] => vec![(*p, *p)],
            _ => polyline.windows(2).map(|w| (w[0], w[1])).collect(),
        };
        let tol = half_width + 1e-12;
        let boxes: Vec<_> = segments
            .iter()
            .map(|&(a, b)| (a, b, cell_range(h, a.0.min(b.0) - tol, a.1.min(b.1) - tol, a.0.max(b.0) + tol, a.1.max(b.1) + tol)))
            .collect();
        let Some((ix0, iy0, ix1, iy1)) = boxes.iter().filter_map(|b| b.2).reduce(|p, q| (p.0.min(q.0), p.1.min(q.1), p.2.max(q.2), p.3.max(q.3))) else {
            return Self::empty();
        };
        let mut win = Self::with_box(ix0, iy0, ix1, iy1);
        for &(a, b, range) in &boxes {
            let Some((x0, y0, x1, y1)) = range else { continue };
            // The distance to the segment is convex along a row, so each
            // row's members form one run around the row's closest point:
            // scan outwards from it and stop at the first cell outside.
            let (dx, dy) = (b.0 - a.0, b.1 - a.1);
            for iy in y0..=y1 {
                let y = h.origin_y + iy as f64 * h.cell;
                let xm = if dy.abs() > 1e-15 { a.0 + ((y - a.1) / dy).clamp(0.0, 1.0) * dx } else { 0.5 * (a.0 + b.0) };
                let g = ((xm - h.origin_x) / h.cell).floor();
                let g = if g.is_finite() { g.clamp(-1.0, h.nx as f64) as i64 } else { continue };
                let inside = |ix: i64| point_segment_distance(h.cell_center(ix as usize, iy), a, b) <= tol;
                let mut ix = g.min(x1 as i64);
                while ix >= x0 as i64 && inside(ix) {
                    let l = win.local(ix as usize, iy);
                    win.mask[l] = true;
                    ix -= 1;
                }
                let mut ix = (g + 1).max(x0 as i64);
                while ix <= x1 as i64 && inside(ix) {
                    let l = win.local(ix as usize, iy);
                    win.mask[l] = true;
                    ix += 1;
                }
            }
        }
        win.collect(h.nx);
        win
    }

    /// Bit k set when stencil edge k from member `q` lies in the region.
    /// Only the edges in `ks` are tested: a sweep needs half of them.
    fn edge_bits(&self, delta: &[isize; 16], ks: std::ops::Range<usize>) -> Vec<u16> {
        let w = self.w as isize;
        let sides: [[isize; 2]; 16] = std::array::from_fn(|k| side_cells(k).map(|(dx, dy)| dy as isize * w + dx as isize));
        let m = |i: isize| self.mask[i as usize];
        self.cells
            .iter()
            .map(|&c| {
                let i = c as isize;
                // Members sit at least PAD cells inside the window, so every
                // offset stays in it.
                ks.clone().filter(|&k| m(i + delta[k]) && (OFFSETS[k].0 == 0 || OFFSETS[k].1 == 0 || (m(i + sides[k][0]) && m(i + sides[k][1])))).fold(0u16, |b, k| b | 1 << k)
            })
            .collect()
    }

    /// The max-plus MARS on this window; see the module docs. Returns u for
    /// the member cells, in the order of `global`.
    ///
    /// It first sweeps the cells in raster order and back, each cell pulling
    /// `u(n) - s L` from the neighbours already visited in that direction,
    /// until a sweep changes nothing: on a rectangle an optimal path's moves
    /// can be reordered into one backward run and one forward run, so three
    /// sweeps and a quiet fourth suffice, and corridors take a few more.
    /// The sweeps only raise u towards the MARS from below, so their fixed
    /// point is the MARS. After [`MAX_SWEEPS`] sweeps (odd, non-convex
    /// regions) a Dijkstra pass seeded with the current values finishes the
    /// job, bounding the worst case at O(N log N) more.
    ///
    /// `forward_first` picks the first sweep's direction. Starting with the
    /// direction in which material flows (from the high target down to the
    /// start) makes the first sweep's volume nearly final, so pruning can
    /// stop a hopeless candidate after one sweep.
    ///
    /// With `abort_above = Some(v)`: u only grows, so the running volume
    /// `sum (u - h) * cell^2` (m^3) during the sweeps, and that of the
    /// Dijkstra pass's finalised cells, are lower bounds on the final gap
    /// volume; the pass returns `None` as soon as one exceeds `v`.
    pub(crate) fn mars(&self, h: &HeightMap, slope: f64, forward_first: bool, abort_above: Option<f64>) -> Option<Vec<f64>> {
        let w = self.w as isize;
        let delta: [isize; 16] = std::array::from_fn(|k| OFFSETS[k].1 as isize * w + OFFSETS[k].0 as isize);
        let weights: [f64; 16] = std::array::from_fn(|k| slope * edge_length(k) * h.cell);
        // Offsets 8..16 point to earlier cells in raster order, 0..8 later;
        // each half's edge bits are found when first needed.
        let mut bits_fwd: Option<Vec<u16>> = None;
        let mut bits_bwd: Option<Vec<u16>> = None;
        let area = h.cell * h.cell;
        let base: Vec<f64> = self.global.iter().map(|&g| h.heights[g as usize]).collect();
        let mut u = vec![0.0; self.mask.len()];
        for (&l, &z) in self.cells.iter().zip(&base) {
            u[l as usize] = z;
        }
        // The running gap total, sum of (u - h), kept up to date as u grows,
        // is a lower bound on the final one at every moment.
        let limit = abort_above.map(|v| v / area);
        let mut total = 0.0;
        let sweep = |u: &mut [f64], bits: &[u16], forward: bool, total: &mut f64| -> Option<bool> {
            let mut changed = false;
            let ks = if forward { 8..16 } else { 0..8 };
            let n = self.cells.len();
            for t in 0..n {
                let q = if forward { t } else { n - 1 - t };
                let i = self.cells[q] as isize;
                let mut best = u[i as usize];
                for k in ks.clone() {
                    if bits[q] & (1 << k) != 0 {
                        best = best.max(u[(i + delta[k]) as usize] - weights[k]);
                    }
                }
                if best > u[i as usize] {
                    *total += best - u[i as usize];
                    u[i as usize] = best;
                    changed = true;
                    if limit.is_some_and(|l| *total > l) {
                        return None;
                    }
                }
            }
            Some(changed)
        };
        let mut quiet = 0;
        let mut sweeps = 0;
        while quiet < 2 && sweeps < MAX_SWEEPS {
            let forward = (sweeps % 2 == 0) == forward_first;
            let bits = if forward { bits_fwd.get_or_insert_with(|| self.edge_bits(&delta, 8..16)) } else { bits_bwd.get_or_insert_with(|| self.edge_bits(&delta, 0..8)) };
            let changed = sweep(&mut u, bits, forward, &mut total)?;
            sweeps += 1;
            quiet = if changed { 0 } else { quiet + 1 };
        }
        if quiet < 2 {
            let f = bits_fwd.unwrap_or_else(|| self.edge_bits(&delta, 8..16));
            let b = bits_bwd.unwrap_or_else(|| self.edge_bits(&delta, 0..8));
            let bits: Vec<u16> = f.iter().zip(&b).map(|(x, y)| x | y).collect();
            if !self.dijkstra(&mut u, &bits, &delta, &weights, &base, area, abort_above) {
                return None;
            }
        }
        Some(self.cells.iter().map(|&l| u[l as usize]).collect())
    }

    /// The max-plus Dijkstra pass from the current `u` (each member at or
    /// above its height). False when aborted.
    #[allow(clippy::too_many_arguments)]
    fn dijkstra(&self, u: &mut [f64], bits: &[u16], delta: &[isize; 16], weights: &[f64; 16], base: &[f64], area: f64, abort_above: Option<f64>) -> bool {
        // Member position of each local cell, for the edge bits.
        let mut pos = vec![u32::MAX; self.mask.len()];
        for (q, &l) in self.cells.iter().enumerate() {
            pos[l as usize] = q as u32;
        }
        let mut done = vec![false; self.mask.len()];
        let mut heap: BinaryHeap<Entry> = self.cells.iter().map(|&c| Entry { value: u[c as usize], cell: c }).collect();
        let mut volume = 0.0;
        while let Some(Entry { value, cell }) = heap.pop() {
            let i = cell as usize;
            if done[i] || value != u[i] {
                continue;
            }
            done[i] = true;
            let q = pos[i] as usize;
            if let Some(limit) = abort_above {
                volume += (value - base[q]) * area;
                if volume > limit {
                    return false;
                }
            }
            for k in 0..16 {
                if bits[q] & (1 << k) == 0 {
                    continue;
                }
                let j = (i as isize + delta[k]) as usize;
                let cand = value - weights[k];
                if !done[j] && cand > u[j] {
                    u[j] = cand;
                    heap.push(Entry { value: cand, cell: j as u32 });
                }
            }
        }
        true
    }

    /// Sum over the members, in ascending cell order, of `(u - h) * cell^2`.
    pub(crate) fn volume(&self, h: &HeightMap, u: &[f64]) -> f64 {
        self.global.iter().zip(u).map(|(&g, &v)| v - h.heights[g as usize]).sum::<f64>() * h.cell * h.cell
    }

    /// Scatters member values into a full-grid copy of the heights.
    pub(crate) fn scatter(&self, h: &HeightMap, u: &[f64]) -> Vec<f64> {
        let mut full = h.heights.clone();
        for (&g, &v) in self.global.iter().zip(u) {
            full[g as usize] = v;
        }
        full
    }
}

/// Whether the first sweep over a corridor along `centerline` should run
/// forward (in raster order): material flows from the far end (the target)
/// back to the first point (the start), and a forward sweep carries values
/// to later cells, so forward first when the start comes later in raster
/// order than the target.
pub(crate) fn forward_first(centerline: &[(f64, f64)]) -> bool {
    match (centerline.first(), centerline.last()) {
        (Some(s), Some(t)) if (s.1 - t.1).abs() > 1e-12 => s.1 > t.1,
        (Some(s), Some(t)) => s.0 > t.0,
        _ => true,
    }
}

/// The cell index box covering the world box, clipped to the map; `None`
/// when they do not overlap.
fn cell_range(h: &HeightMap, min_x: f64, min_y: f64, max_x: f64, max_y: f64) -> Option<(usize, usize, usize, usize)> {
    let fx0 = ((min_x - h.origin_x) / h.cell).ceil().max(0.0);
    let fy0 = ((min_y - h.origin_y) / h.cell).ceil().max(0.0);
    let fx1 = ((max_x - h.origin_x) / h.cell).floor().min(h.nx as f64 - 1.0);
    let fy1 = ((max_y - h.origin_y) / h.cell).floor().min(h.ny as f64 - 1.0);
    if !(fx0 <= fx1 && fy0 <= fy1) {
        return None;
    }
    Some((fx0 as usize, fy0 as usize, fx1 as usize, fy1 as usize))
}

/// A heap entry: the highest value first, then the lowest cell index, so
/// that the pass is deterministic.
#[derive(Clone, Copy, PartialEq)]
struct Entry {
    value: f64,
    cell: u32,
}

impl Eq for Entry {}

impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        self.value.total_cmp(&other.value).then_with(|| other.cell.cmp(&self.cell))
    }
}

impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// MARS of `h` on a region with slope bound `slope` (rise over run).
///
/// `region` is grid-shaped (`h.len()` flags); outside it `u = h`. The
/// result satisfies `u >= h`, `|u(a) - u(b)| <= slope * L(a, b)` for every
/// stencil edge inside the region, and is the smallest such function.
/// `slope` must be finite and non-negative, and the heights finite (the
/// service validates both).
///
/// # Panics
/// When `region.len() != h.len()`.
pub fn mars(h: &HeightMap, region: &[bool], slope: f64) -> Vec<f64> {
    assert_eq!(region.len(), h.len(), "region must have one flag per cell");
    let win = Window::from_mask(h, region);
    let u = win.mars(h, slope, true, None).expect("no abort bound given");
    win.scatter(h, &u)
}
