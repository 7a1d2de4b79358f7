//! Restricted MARS on a corridor, the MARS gap, and the choice of the target
//! point t* (paper I-A).
//!
//! For every candidate target cell t, the corridor C(start, t) is the
//! straight corridor from the start to t's centre, and its restricted-MARS
//! volume is `sum over C of (u - h) * cell^2` with u the MARS of h on C.
//! t* is the candidate with the least volume, ties going to the lowest cell
//! index.
//!
//! The search is exhaustive with pruning: candidates are taken nearest the
//! start first (short corridors tend to need less material, which gives a
//! low incumbent early), in fixed chunks of [`CHUNK`] run in parallel. Each
//! candidate's MARS pass stops as soon as its running volume, a lower bound
//! on its total (u only grows during the pass), exceeds the incumbent from
//! the chunks before; the pass sweeps from the target end first, so the
//! first sweep's volume is nearly final and most candidates stop there. The incumbent only changes between chunks, so the answer and the
//! evaluated/pruned counts do not depend on the number of threads or on
//! scheduling. A small tolerance (relative 1e-9) keeps near-ties from being
//! pruned by rounding, so the result is exactly that of
//! [`select_target_exhaustive`].

use rayon::prelude::*;

use super::corridor::Corridor;
use super::dijkstra::{Window, forward_first};
use crate::geom::HeightMap;

/// Candidates evaluated against the same incumbent, in parallel.
pub const CHUNK: usize = 16;

/// Restricted MARS on one corridor.
#[derive(Debug, Clone, PartialEq)]
pub struct RestrictedMars {
    /// u on the whole grid; `u = h` outside the corridor, m.
    pub u: Vec<f64>,
    /// `u - h` on the corridor, 0 elsewhere, m.
    pub gap: Vec<f64>,
    /// Sum of the gap times the cell area, m^3.
    pub gap_volume: f64,
}

/// The chosen target t* and its MARS gap.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetSelection {
    /// Flat index of t*'s cell.
    pub target_cell: usize,
    /// t*'s cell centre, world metres.
    pub target: (f64, f64),
    /// C(start, t*).
    pub corridor: Corridor,
    /// Restricted MARS on the corridor; `u = h` outside it, m.
    pub u: Vec<f64>,
    /// `u - h` on the corridor, 0 elsewhere, m.
    pub gap: Vec<f64>,
    /// The MARS gap's volume, m^3.
    pub gap_volume: f64,
    /// Candidates whose pass ran to the end.
    pub evaluated: usize,
    /// Candidates dropped once their partial volume exceeded the incumbent.
    pub pruned: usize,
}

impl TargetSelection {
    /// The least number of stones the gap needs; see [`stone_lower_bound`].
    pub fn stone_lower_bound(&self, mean_stone_volume: f64, packing_density: f64) -> f64 {
        stone_lower_bound(self.gap_volume, mean_stone_volume, packing_density)
    }
}

/// MARS of `h` restricted to the corridor, with slope bound `slope`.
pub fn restricted_mars(h: &HeightMap, corridor: &Corridor, slope: f64) -> RestrictedMars {
    let win = Window::from_mask(h, &corridor.mask);
    let uc = win.mars(h, slope, forward_first(&corridor.centerline), None).expect("no abort bound given");
    let gap_volume = win.volume(h, &uc);
    let u = win.scatter(h, &uc);
    let mut gap = vec![0.0; h.len()];
    for &c in &win.global {
        gap[c as usize] = u[c as usize] - h.heights[c as usize];
    }
    RestrictedMars { u, gap, gap_volume }
}

/// The least number of stones a gap of `gap_volume` m^3 needs: the volume
/// over what one stone fills, `mean_stone_volume * packing_density`. Zero
/// when that is not positive.
pub fn stone_lower_bound(gap_volume: f64, mean_stone_volume: f64, packing_density: f64) -> f64 {
    let per_stone = mean_stone_volume * packing_density;
    if per_stone > 0.0 { gap_volume / per_stone } else { 0.0 }
}

/// The valid candidates (indices on the map), deduplicated, ascending.
fn valid_targets(h: &HeightMap, targets: &[usize]) -> Vec<usize> {
    let mut t: Vec<usize> = targets.iter().copied().filter(|&c| c < h.len()).collect();
    t.sort_unstable();
    t.dedup();
    t
}

fn cell_point(h: &HeightMap, cell: usize) -> (f64, f64) {
    let (ix, iy) = h.coords(cell);
    h.cell_center(ix, iy)
}

fn finish(h: &HeightMap, start: (f64, f64), cell: usize, half_width: f64, slope: f64, evaluated: usize, pruned: usize) -> TargetSelection {
    let target = cell_point(h, cell);
    let corridor = Corridor::straight(h, start, target, half_width);
    let RestrictedMars { u, gap, gap_volume } = restricted_mars(h, &corridor, slope);
    TargetSelection { target_cell: cell, target, corridor, u, gap, gap_volume, evaluated, pruned }
}

/// Chooses t* among `targets` (flat cell indices; out-of-range ones are
/// ignored, duplicates count once) for a robot starting at `start` (world
/// metres), corridor half-width `half_width` (m: the robot's half-width plus
/// `MarsParams::corridor_margin`) and slope bound `slope`. Runs in `pool`
/// when given, else in rayon's global pool. `None` when no target is valid.
pub fn select_target(
    h: &HeightMap,
    start: (f64, f64),
    targets: &[usize],
    half_width: f64,
    slope: f64,
    pool: Option<&rayon::ThreadPool>,
) -> Option<TargetSelection> {
    let run = || search_pruned(h, start, targets, half_width, slope);
    let (cell, evaluated, pruned) = match pool {
        Some(p) => p.install(run),
        None => run(),
    }?;
    Some(finish(h, start, cell, half_width, slope, evaluated, pruned))
}

fn search_pruned(h: &HeightMap, start: (f64, f64), targets: &[usize], half_width: f64, slope: f64) -> Option<(usize, usize, usize)> {
    let mut order = valid_targets(h, targets);
    let dist = |c: usize| {
        let p = cell_point(h, c);
        (p.0 - start.0).hypot(p.1 - start.1)
    };
    order.sort_by(|&a, &b| dist(a).total_cmp(&dist(b)).then(a.cmp(&b)));
    let mut best: Option<(f64, usize)> = None;
    let (mut evaluated, mut pruned) = (0, 0);
    for chunk in order.chunks(CHUNK) {
        let bound = best.map(|(v, _)| v + v * 1e-9 + 1e-18);
        let results: Vec<Option<f64>> = chunk
            .par_iter()
            .map(|&c| {
                let line = [start, cell_point(h, c)];
                let win = Window::from_polyline(h, &line, half_width);
                win.mars(h, slope, forward_first(&line), bound).map(|u| win.volume(h, &u))
            })
            .collect();
        for (&c, r) in chunk.iter().zip(results) {
            match r {
                Some(v) => {
                    evaluated += 1;
                    if best.is_none_or(|(bv, bc)| v < bv || (v == bv && c < bc)) {
                        best = Some((v, c));
                    }
                }
                None => pruned += 1,
            }
        }
    }
    best.map(|(_, c)| (c, evaluated, pruned))
}

/// The plain exhaustive search, without pruning or threads: the oracle for
/// [`select_target`]. Every candidate is evaluated (`pruned == 0`).
pub fn select_target_exhaustive(h: &HeightMap, start: (f64, f64), targets: &[usize], half_width: f64, slope: f64) -> Option<TargetSelection> {
    let order = valid_targets(h, targets);
    let mut best: Option<(f64, usize)> = None;
    for &c in &order {
        let corridor = Corridor::straight(h, start, cell_point(h, c), half_width);
        let v = restricted_mars(h, &corridor, slope).gap_volume;
        if best.is_none_or(|(bv, _)| v < bv) {
            best = Some((v, c));
        }
    }
    best.map(|(_, c)| finish(h, start, c, half_width, slope, order.len(), 0))
}
