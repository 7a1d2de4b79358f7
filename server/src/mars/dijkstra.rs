//! MARS by a max-plus Dijkstra pass over the 16-neighbour stencil.
//!
//! Every cell of the region starts at its height; the highest tentative
//! value is finalised first and pushes `u(c) - s * L(c, n)` on to each
//! stencil neighbour `n` in the region (edge length `L` in metres). Because
//! values only decrease along edges, a popped value is final, exactly as in
//! Dijkstra's shortest paths: the result is
//! `u(x) = max_y [h(y) - s * d_stencil(x, y)]`, with `d_stencil` the graph
//! shortest path inside the region. O(N log N) for N region cells.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use super::stencil::{Grid, edge_length};
use crate::geom::HeightMap;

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
///
/// # Panics
/// When `region.len() != h.len()`.
pub fn mars(h: &HeightMap, region: &[bool], slope: f64) -> Vec<f64> {
    assert_eq!(region.len(), h.len(), "region must have one flag per cell");
    let cells: Vec<u32> = (0..h.len() as u32).filter(|&i| region[i as usize]).collect();
    mars_on_cells(h, region, &cells, slope, None).expect("no abort bound given")
}

/// The pass behind [`mars`], on the region `mask` whose cells are listed in
/// `cells`, with an optional early abort.
///
/// With `abort_above = Some(v)`, the running volume of finalised cells,
/// sum of `(u - h) * cell^2` in m^3, is a lower bound on the region's final
/// gap volume; the pass returns `None` as soon as it exceeds `v`.
pub fn mars_on_cells(h: &HeightMap, mask: &[bool], cells: &[u32], slope: f64, abort_above: Option<f64>) -> Option<Vec<f64>> {
    let grid = Grid { nx: h.nx, ny: h.ny, mask };
    let weights: [f64; 16] = std::array::from_fn(|k| slope * edge_length(k) * h.cell);
    let area = h.cell * h.cell;
    let mut u = h.heights.clone();
    let mut done = vec![false; h.len()];
    let mut heap: BinaryHeap<Entry> = cells.iter().map(|&c| Entry { value: h.heights[c as usize], cell: c }).collect();
    let mut volume = 0.0;
    while let Some(Entry { value, cell }) = heap.pop() {
        let i = cell as usize;
        if done[i] || value != u[i] {
            continue;
        }
        done[i] = true;
        if let Some(limit) = abort_above {
            volume += (value - h.heights[i]) * area;
            if volume > limit {
                return None;
            }
        }
        for (k, w) in weights.iter().enumerate() {
            if let Some(j) = grid.neighbour(i, k) {
                let cand = value - w;
                if !done[j] && cand > u[j] {
                    u[j] = cand;
                    heap.push(Entry { value: cand, cell: j as u32 });
                }
            }
        }
    }
    Some(u)
}
