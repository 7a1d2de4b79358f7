//! Brute-force MARS, the test oracles for the Dijkstra pass.
//!
//! Which oracle checks what:
//! - [`brute_force_euclidean`] is the continuous definition sampled at the
//!   cell centres, `u(x) = max_y [h(y) - s |x - y|]`: the true MARS when the
//!   region is convex (a full rectangle; a straight corridor up to its
//!   staircase border), since then `d_C` is the Euclidean distance. The
//!   stencil pass lies below it by at most `s * STENCIL_MAX_RELATIVE_ERROR *
//!   |x - y*|` on a full rectangle (the stencil's monotone paths stay inside
//!   the bounding box of their ends).
//! - [`brute_force_geodesic`] is the discrete definition on any region,
//!   convex or not: `u(x) = max_y [h(y) - s d(x, y)]` with `d` from one
//!   plain (min-plus) Dijkstra per source on the same stencil graph. The
//!   max-plus pass must match it to rounding. O(N^2 log N).

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use super::stencil::{Grid, edge_length};
use crate::geom::HeightMap;

/// Stencil shortest-path distances, in cells, from `source` to every cell
/// of the region `mask` on an `nx` by `ny` grid; infinity where unreachable
/// or outside.
pub fn stencil_distances(nx: usize, ny: usize, mask: &[bool], source: usize) -> Vec<f64> {
    let grid = Grid { nx, ny, mask };
    let mut d = vec![f64::INFINITY; nx * ny];
    if !mask[source] {
        return d;
    }
    d[source] = 0.0;
    // Distances are non-negative, so their bit patterns order like them.
    let mut heap = BinaryHeap::from([Reverse((0u64, source))]);
    while let Some(Reverse((bits, i))) = heap.pop() {
        let di = f64::from_bits(bits);
        if di > d[i] {
            continue;
        }
        for k in 0..16 {
            if let Some(j) = grid.neighbour(i, k) {
                let cand = di + edge_length(k);
                if cand < d[j] {
                    d[j] = cand;
                    heap.push(Reverse((cand.to_bits(), j)));
                }
            }
        }
    }
    d
}

/// The continuous MARS with Euclidean distances between cell centres,
/// O(N^2); `u = h` outside the region.
pub fn brute_force_euclidean(h: &HeightMap, region: &[bool], slope: f64) -> Vec<f64> {
    let mut u = h.heights.clone();
    let inside: Vec<usize> = (0..h.len()).filter(|&i| region[i]).collect();
    for &x in &inside {
        let (xx, xy) = h.coords(x);
        u[x] = inside
            .iter()
            .map(|&y| {
                let (yx, yy) = h.coords(y);
                let d = (xx as f64 - yx as f64).hypot(xy as f64 - yy as f64) * h.cell;
                h.heights[y] - slope * d
            })
            .fold(f64::NEG_INFINITY, f64::max);
    }
    u
}

/// The discrete MARS with stencil geodesics inside the region, by one
/// shortest-path search per source cell; `u = h` outside the region.
pub fn brute_force_geodesic(h: &HeightMap, region: &[bool], slope: f64) -> Vec<f64> {
    let mut u = h.heights.clone();
    for y in (0..h.len()).filter(|&i| region[i]) {
        let d = stencil_distances(h.nx, h.ny, region, y);
        for x in (0..h.len()).filter(|&i| region[i]) {
            u[x] = u[x].max(h.heights[y] - slope * d[x] * h.cell);
        }
    }
    u
}
